//! The engine's per-frame half: which camera frames are kept (thinned as import thins
//! them), and each kept one resized and through the backbone once. Apart from [`Engine`]
//! so that a live node can encode frames on a thread of its own while predictions run on
//! another (a 224 px ResNet-18 frame takes longer than a 50 Hz tick).
//!
//! [`Engine`]: super::Engine

use std::sync::Arc;

use crate::frame::{resize, Rgb};
use crate::model::inference::frame_encoder::FrameEncoder;
use crate::model::inference::frozen::FrozenBackbone;
use crate::model::network::inputs::frame_chw;
use crate::model::policy::checkpoint::Trained;
use crate::recording::FrameThinning;

/// What turns a kept frame into its features (one per stage: boxing the larger would
/// only add a hop).
#[allow(clippy::large_enum_variant)]
enum Backbone {
    /// `image_backbone: frozen`: the stored backbone, on the frame as `embed` sees it.
    Frozen(Arc<FrozenBackbone>),
    /// The model's own trained encoder, on the frame resized to `side`.
    Trained(FrameEncoder),
    /// A model without a per-frame network (features are zeros).
    None,
}

/// Thinning and encoding for one model's camera frames.
pub struct FrameStage {
    side: u32,
    features: usize,
    thinning: FrameThinning,
    backbone: Backbone,
    /// Frames that went through the backbone (each kept frame once).
    pub frames_encoded: usize,
}

impl FrameStage {
    /// `None` for a model that does not see images.
    pub fn new(trained: &Trained) -> Option<FrameStage> {
        let m = &trained.config.model;
        if !m.use_images {
            return None;
        }
        let backbone = match (&trained.frozen, &trained.net.images) {
            (Some(frozen), _) => Backbone::Frozen(frozen.clone()),
            (None, Some(images)) => {
                FrameEncoder::new(images).map_or(Backbone::None, Backbone::Trained)
            }
            (None, None) => Backbone::None,
        };
        Some(FrameStage {
            side: m.image_size,
            features: m.frame_features(),
            thinning: FrameThinning::default(),
            backbone,
            frames_encoded: 0,
        })
    }

    /// The features of the frame at `time_ns` (any size, RGB; not earlier than the last one
    /// offered), or `None` when thinning drops it.
    pub fn offer(&mut self, frame: &Rgb, time_ns: i64) -> Option<Vec<f32>> {
        self.thinning.keep(time_ns).then(|| self.encode(frame))
    }

    /// What a window holds where it has no frame yet: a black frame's features from the
    /// trained encoder, zeros for a frozen backbone's (as `ImageBackbone`'s stored windows
    /// pad).
    pub fn padding(&mut self) -> Vec<f32> {
        match self.backbone {
            Backbone::Frozen(_) => vec![0.0; self.features],
            _ => {
                let side = self.side as usize;
                self.encode_pixels(&vec![0u8; side * side * 3])
            }
        }
    }

    fn encode(&mut self, frame: &Rgb) -> Vec<f32> {
        if let Backbone::Frozen(frozen) = &self.backbone {
            self.frames_encoded += 1;
            return frozen.features(frame);
        }
        let side = self.side;
        if frame.width == side && frame.height == side {
            self.encode_pixels(&frame.data)
        } else {
            self.encode_pixels(&resize(frame, side, side).data)
        }
    }

    /// `side x side` RGB pixels through the trained encoder.
    fn encode_pixels(&mut self, px: &[u8]) -> Vec<f32> {
        let side = self.side as usize;
        self.frames_encoded += 1;
        match &self.backbone {
            Backbone::Trained(enc) => {
                let mut chw = vec![0f32; side * side * 3];
                frame_chw(px, &mut chw);
                enc.features(&chw, side)
            }
            _ => vec![0.0; self.features],
        }
    }
}
