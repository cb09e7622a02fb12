//! What a model is: its configuration, the SoccerDiffusion network and its image
//! backbones, the inputs it takes, the weights it loads. It may use `kernels` and `diffusion`.

pub(super) mod backbone;
pub(super) mod config;
pub(super) mod dinov2;
pub(super) mod inputs;
pub(super) mod layers;
pub(super) mod net;
pub(super) mod resnet;
pub(super) mod synthetic;
pub(super) mod weights;
