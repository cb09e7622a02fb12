//! A frozen backbone loaded and ready to encode frames: the packed ResNet-18 of the inference
//! path, or DINOv2. `embed` runs one over a dataset; a model with `image_backbone: frozen`
//! encodes its live frames with the same.

use std::path::{Path, PathBuf};

use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;
use sha2::Digest;

use super::frame_encoder::FrameEncoder;
use crate::frame::{resize, Rgb};
use crate::model::kernels::host::host;
use crate::model::network::backbone::{Backbone, DINOV2_S_WIDTH, SIDE};
use crate::model::network::dinov2::Dinov2;
use crate::model::network::inputs::frame_chw;
use crate::model::network::resnet::ResNet18;
use crate::model::network::weights::load_resnet18;
use crate::model::ModelError;
use crate::store::embeddings::EmbeddingInfo;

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
                let mut r = ResNet18::new(&crate::model::cpu());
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
                    &crate::model::cpu(),
                );
                crate::model::on_workers(|| host(d.forward(x)))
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
pub(crate) fn sha256_file(path: &Path) -> Result<String, ModelError> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let hash = sha2::Sha256::digest(&bytes);
    Ok(hash.iter().map(|b| format!("{b:02x}")).collect())
}
