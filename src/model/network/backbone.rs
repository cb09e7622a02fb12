//! The frozen backbones by name: what a config names and a stored feature records.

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
pub const SIDE: u32 = 224;

/// ViT-S's width.
pub(crate) const DINOV2_S_WIDTH: usize = 384;
