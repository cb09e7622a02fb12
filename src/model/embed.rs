//! `soccerdata embed`: a frozen backbone run once over every stored frame, its feature
//! vectors stored beside the frames (see [`crate::store::embeddings`]). A 15-hour dataset
//! holds about 540,000 frames; encoding each once, instead of once per window per epoch,
//! is what makes training with images cost what training without them costs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;
use sha2::Digest;

use super::checkpoint::load_resnet18;
use super::dinov2::Dinov2;
use super::frame_encoder::FrameEncoder;
use super::inputs::frame_chw;
use super::resnet::ResNet18;
use super::ModelError;
use crate::frame::{resize, Rgb};
use crate::store::embeddings::{self, EmbeddingInfo};
use crate::store::Dataset;

/// The frozen backbones `embed` runs (and a model with `image_backbone: frozen` encodes
/// its live frames with). Each sees the frame area-resized to 224 x 224 and normalised
/// with ImageNet's mean and std.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Backbone {
    /// torchvision's ResNet-18 (its state dict's names): the 512 globally average-pooled
    /// features.
    #[default]
    #[serde(rename = "resnet18")]
    Resnet18,
    /// DINOv2 ViT-S/14 (`facebook/dinov2-small`'s `Dinov2Model` names): the 384-float CLS
    /// token after the final layer norm.
    #[serde(rename = "dinov2-s14")]
    Dinov2S14,
}

crate::names::named!(Backbone, "backbone", "resnet18" => Backbone::Resnet18, "dinov2-s14" => Backbone::Dinov2S14);

impl Backbone {
    pub fn name(self) -> &'static str {
        match self {
            Backbone::Resnet18 => "resnet18",
            Backbone::Dinov2S14 => "dinov2-s14",
        }
    }

    /// Floats per frame.
    pub fn dims(self) -> usize {
        match self {
            Backbone::Resnet18 => super::resnet::FEATURES,
            Backbone::Dinov2S14 => DINOV2_S_WIDTH,
        }
    }
}

/// The side frames are resized to for either backbone.
pub(super) const SIDE: u32 = 224;

/// ViT-S's width.
const DINOV2_S_WIDTH: usize = 384;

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
    net: Net,
    info: EmbeddingInfo,
    /// The weights file it was loaded from (a model directory copies it).
    source: PathBuf,
}

impl std::fmt::Debug for FrozenBackbone {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrozenBackbone")
            .field("info", &self.info)
            .field("source", &self.source)
            .finish()
    }
}

/// One per loaded backbone: boxing the larger would only add a hop.
#[allow(clippy::large_enum_variant)]
enum Net {
    /// The inference path's folded ResNet-18.
    Resnet(FrameEncoder),
    Dinov2(Dinov2),
}

impl FrozenBackbone {
    /// `backbone` with the weights in `weights` (a safetensors file).
    pub fn load(backbone: Backbone, weights: &Path) -> Result<FrozenBackbone, ModelError> {
        let weights_sha256 = sha256_file(weights)?;
        let net = match backbone {
            Backbone::Resnet18 => {
                let mut r = ResNet18::new(&super::cpu());
                load_resnet18(&mut r, weights)?;
                Net::Resnet(FrameEncoder::pooled(&r))
            }
            Backbone::Dinov2S14 => {
                let d = Dinov2::load(weights, SIDE as usize)?;
                if d.width() != DINOV2_S_WIDTH {
                    return Err(ModelError::checkpoint(
                        weights,
                        format!(
                            "a DINOv2 {} wide, not ViT-S/14 ({DINOV2_S_WIDTH})",
                            d.width()
                        ),
                    ));
                }
                Net::Dinov2(d)
            }
        };
        Ok(FrozenBackbone {
            backbone,
            net,
            info: EmbeddingInfo {
                backbone: backbone.name().into(),
                weights_sha256,
                dims: backbone.dims(),
            },
            source: weights.to_path_buf(),
        })
    }

    /// Which backbone and weights these features come from.
    pub fn info(&self) -> &EmbeddingInfo {
        &self.info
    }

    pub fn backbone(&self) -> Backbone {
        self.backbone
    }

    /// The weights file it was loaded from.
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// One frame (RGB at any size) to its feature vector.
    pub fn features(&self, frame: &Rgb) -> Vec<f32> {
        self.encode(std::slice::from_ref(frame))
    }

    /// Frames (RGB at any size) to their feature vectors, one after another: ResNet-18
    /// encodes the frames side by side on the cores, DINOv2 as one batch.
    pub fn encode(&self, frames: &[Rgb]) -> Vec<f32> {
        match &self.net {
            Net::Resnet(enc) => frames
                .par_iter()
                .map(|f| enc.features(&prepare(f), SIDE as usize))
                .collect::<Vec<_>>()
                .concat(),
            Net::Dinov2(d) => {
                let side = SIDE as usize;
                let mut chw = Vec::with_capacity(frames.len() * 3 * side * side);
                frames.iter().for_each(|f| chw.extend(prepare(f)));
                let x = Tensor::from_data(
                    TensorData::new(chw, [frames.len(), 3, side, side]),
                    &super::cpu(),
                );
                super::on_workers(|| super::inputs::host(d.forward(x)))
            }
        }
    }
}

/// A backbone's input: resized, ImageNet-normalised channel planes.
fn prepare(frame: &Rgb) -> Vec<f32> {
    let side = SIDE as usize;
    let resized = resize(frame, SIDE, SIDE);
    let mut chw = vec![0.0; side * side * 3];
    frame_chw(&resized.data, &mut chw);
    chw
}

/// The SHA-256 of a file, hex: what names a backbone's weights.
pub(super) fn sha256_file(path: &Path) -> Result<String, ModelError> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let hash = sha2::Sha256::digest(&bytes);
    Ok(hash.iter().map(|b| format!("{b:02x}")).collect())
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
