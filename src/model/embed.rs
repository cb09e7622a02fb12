//! `soccerdata embed`: a frozen backbone run once over every stored frame, its feature
//! vectors stored beside the frames (see [`crate::store::embeddings`]). A 15-hour dataset
//! holds about 540,000 frames; encoding each once, instead of once per window per epoch,
//! is what makes training with images cost what training without them costs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use sha2::Digest;

use super::checkpoint::load_resnet18;
use super::frame_encoder::FrameEncoder;
use super::inputs::frame_chw;
use super::resnet::ResNet18;
use super::ModelError;
use crate::frame::resize;
use crate::store::embeddings::{self, EmbeddingInfo};
use crate::store::Dataset;

/// The frozen backbones `embed` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backbone {
    /// torchvision's ResNet-18 (its state dict's names): the 512 globally average-pooled
    /// features of the frame area-resized to 224 x 224, ImageNet-normalised.
    Resnet18,
}

crate::names::named!(Backbone, "backbone", "resnet18" => Backbone::Resnet18);

impl Backbone {
    pub fn name(self) -> &'static str {
        match self {
            Backbone::Resnet18 => "resnet18",
        }
    }
}

/// The side frames are resized to for ResNet-18.
const RESNET_SIDE: u32 = 224;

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

/// A frozen backbone ready to encode frames.
pub struct FrozenBackbone {
    backbone: Backbone,
    encoder: FrameEncoder,
    info: EmbeddingInfo,
}

impl FrozenBackbone {
    /// `backbone` with the weights in `weights` (a safetensors file).
    pub fn load(backbone: Backbone, weights: &Path) -> Result<FrozenBackbone, ModelError> {
        let bytes = std::fs::read(weights).map_err(|source| ModelError::Io {
            path: weights.to_path_buf(),
            source,
        })?;
        let hash = sha2::Sha256::digest(&bytes);
        let weights_sha256 = hash.iter().map(|b| format!("{b:02x}")).collect();
        match backbone {
            Backbone::Resnet18 => {
                let mut r = ResNet18::new(&super::cpu());
                load_resnet18(&mut r, weights)?;
                Ok(FrozenBackbone {
                    backbone,
                    encoder: FrameEncoder::pooled(&r),
                    info: EmbeddingInfo {
                        backbone: backbone.name().into(),
                        weights_sha256,
                        dims: super::resnet::FEATURES,
                    },
                })
            }
        }
    }

    /// Which backbone and weights these features come from.
    pub fn info(&self) -> &EmbeddingInfo {
        &self.info
    }

    /// One frame (RGB at any size) to its feature vector.
    pub fn features(&self, frame: &crate::frame::Rgb) -> Vec<f32> {
        let chw = self.prepare(frame);
        self.encoder.features(&chw, self.side())
    }

    fn side(&self) -> usize {
        match self.backbone {
            Backbone::Resnet18 => RESNET_SIDE as usize,
        }
    }

    /// The backbone's input: resized, ImageNet-normalised channel planes.
    fn prepare(&self, frame: &crate::frame::Rgb) -> Vec<f32> {
        let side = self.side();
        let resized = resize(frame, side as u32, side as u32);
        let mut chw = vec![0.0; side * side * 3];
        frame_chw(&resized.data, &mut chw);
        chw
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
        let mut features = Vec::with_capacity(frames * backbone.info.dims);
        for first in (0..frames).step_by(batch.max(1)) {
            let ids: Vec<u32> = (first as u32..(first + batch.max(1)).min(frames) as u32).collect();
            let rows: Vec<Vec<f32>> = ids
                .par_iter()
                .map(|&f| Ok(backbone.features(&ds.frame_rgb(r, f)?)))
                .collect::<Result<_, crate::store::StoreError>>()?;
            rows.iter().for_each(|row| features.extend_from_slice(row));
            done += ids.len() as u64;
            encoded += ids.len() as u64;
            progress(done, total);
        }
        embeddings::save(&ds, r, backbone.info(), &features)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    Ok(EmbedReport {
        dataset: dataset.to_path_buf(),
        backbone: backbone.backbone.name(),
        weights_sha256: backbone.info.weights_sha256.clone(),
        dims: backbone.info.dims,
        recordings: ds.recordings().len(),
        unchanged,
        frames: encoded,
        seconds,
        frames_per_second: encoded as f64 / seconds.max(1e-9),
    })
}
