//! `soccerdata embed`: a frozen backbone run once over every stored frame, its feature
//! vectors stored beside the frames (see [`crate::store::embeddings`]). A 15-hour dataset
//! holds about 540,000 frames; encoding each once, instead of once per window per epoch,
//! is what makes training with images cost what training without them costs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use crate::frame::Rgb;
use crate::model::inference::frozen::FrozenBackbone;
use crate::model::ModelError;
use crate::store::embeddings;
use crate::store::Dataset;

/// What `embed` did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EmbedReport {
    pub dataset: PathBuf,
    pub backbone: &'static str,
    pub weights_sha256: String,
    pub dims: usize,
    pub recordings: usize,
    /// Recordings whose stored features were made by these weights already: left alone.
    pub unchanged: usize,
    /// Frames encoded by this run.
    pub frames: u64,
    pub seconds: f64,
    pub frames_per_second: f64,
}

impl std::fmt::Display for EmbedReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} frames encoded by {} ({} floats each) in {:.1} s ({:.1} frames/s); {} of {} recordings already had these features",
            self.dataset.display(),
            self.frames,
            self.backbone,
            self.dims,
            self.seconds,
            self.frames_per_second,
            self.unchanged,
            self.recordings
        )
    }
}

/// Encodes every frame of `dataset` with `backbone` and stores the features, recording by
/// recording (one without frames has none); `batch` frames at a time are decoded and
/// encoded side by side on the cores (a frame's convolutions share out their steps too, so
/// a core done early helps with the other's frame). Features these weights made already are kept; features
/// soccerdata did not make (no record of their backbone: SoccerDiffusion's own
/// `Image.embedding`) are an error unless `replace`. `progress` hears the frames done and
/// the total.
pub fn embed(
    dataset: &Path,
    backbone: &FrozenBackbone,
    batch: usize,
    replace: bool,
    progress: impl Fn(u64, u64),
) -> Result<EmbedReport, ModelError> {
    let start = Instant::now();
    let ds = Dataset::open(dataset)?;
    let total: u64 = ds
        .recordings()
        .iter()
        .map(|r| r.frame_times_ns.len() as u64)
        .sum();
    let (mut done, mut encoded, mut unchanged) = (0u64, 0u64, 0usize);
    for (r, rec) in ds.recordings().iter().enumerate() {
        let frames = rec.frame_times_ns.len();
        if frames == 0 {
            continue;
        }
        let stored = embeddings::load(&ds, r)?;
        if let Some(foreign) = stored.as_ref().filter(|s| s.info.is_none() && !replace) {
            return Err(ModelError::ForeignEmbeddings {
                dataset: dataset.to_path_buf(),
                recording: rec.meta.name.clone(),
                dims: foreign.dims,
            });
        }
        if stored.and_then(|s| s.info).as_ref() == Some(backbone.info()) {
            unchanged += 1;
            done += frames as u64;
            progress(done, total);
            continue;
        }
        let mut features = Vec::with_capacity(frames * backbone.info().dims);
        for first in (0..frames).step_by(batch.max(1)) {
            let ids: Vec<u32> = (first as u32..(first + batch.max(1)).min(frames) as u32).collect();
            let rgb: Vec<Rgb> = ids
                .par_iter()
                .map(|&f| ds.frame_rgb(r, f))
                .collect::<Result<_, crate::store::StoreError>>()?;
            features.extend(backbone.encode(&rgb));
            done += ids.len() as u64;
            encoded += ids.len() as u64;
            progress(done, total);
        }
        embeddings::save(&ds, r, backbone.info(), &features)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    Ok(EmbedReport {
        dataset: dataset.to_path_buf(),
        backbone: backbone.backbone().name(),
        weights_sha256: backbone.info().weights_sha256.clone(),
        dims: backbone.info().dims,
        recordings: ds.recordings().len(),
        unchanged,
        frames: encoded,
        seconds,
        frames_per_second: encoded as f64 / seconds.max(1e-9),
    })
}
