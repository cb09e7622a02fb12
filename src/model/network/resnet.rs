//! ResNet-18 (He et al.), the image backbone: `[N, 3, S, S]` frames to `[N, 512]` features.
//!
//! Field names follow torchvision's (`conv1`, `bn1`, `layer1.0.conv1`, ...), so ImageNet
//! weights exported from PyTorch load with only the `downsample.0/1` renaming.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig, MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;

use crate::model::kernels::batch_norm::batch_norm;
use crate::model::kernels::conv::conv2d;
use crate::model::kernels::max_pool::max_pool2d;
use burn::tensor::{Device, Tensor};

/// Width of the features ResNet-18 hands out.
pub const FEATURES: usize = 512;

fn conv(cin: usize, cout: usize, k: usize, stride: usize, device: &Device) -> Conv2d {
    let p = k / 2;
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(false)
        .init(device)
}

/// The 1x1 strided projection of a block whose shape changes.
#[derive(Module, Debug)]
pub struct Downsample {
    pub conv: Conv2d,
    pub bn: BatchNorm,
}

/// Two 3x3 convolutions with a residual connection.
#[derive(Module, Debug)]
pub struct BasicBlock {
    pub conv1: Conv2d,
    pub bn1: BatchNorm,
    pub conv2: Conv2d,
    pub bn2: BatchNorm,
    pub downsample: Option<Downsample>,
}

impl BasicBlock {
    fn new(cin: usize, cout: usize, stride: usize, device: &Device) -> BasicBlock {
        let downsample = (stride != 1 || cin != cout).then(|| Downsample {
            conv: conv(cin, cout, 1, stride, device),
            bn: BatchNormConfig::new(cout).init(device),
        });
        BasicBlock {
            conv1: conv(cin, cout, 3, stride, device),
            bn1: BatchNormConfig::new(cout).init(device),
            conv2: conv(cout, cout, 3, 1, device),
            bn2: BatchNormConfig::new(cout).init(device),
            downsample,
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(d) => batch_norm(&d.bn, conv2d(&d.conv, x.clone()), false),
            None => x.clone(),
        };
        let y = batch_norm(&self.bn1, conv2d(&self.conv1, x), true);
        let y = batch_norm(&self.bn2, conv2d(&self.conv2, y), false);
        relu(y + identity)
    }
}

#[derive(Module, Debug)]
pub struct ResNet18 {
    pub conv1: Conv2d,
    pub bn1: BatchNorm,
    pub maxpool: MaxPool2d,
    pub layer1: Vec<BasicBlock>,
    pub layer2: Vec<BasicBlock>,
    pub layer3: Vec<BasicBlock>,
    pub layer4: Vec<BasicBlock>,
    pub avgpool: AdaptiveAvgPool2d,
}

impl ResNet18 {
    pub fn new(device: &Device) -> ResNet18 {
        let stage = |cin: usize, cout: usize, stride: usize| {
            vec![
                BasicBlock::new(cin, cout, stride, device),
                BasicBlock::new(cout, cout, 1, device),
            ]
        };
        ResNet18 {
            conv1: conv(3, 64, 7, 2, device),
            bn1: BatchNormConfig::new(64).init(device),
            maxpool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            layer1: stage(64, 64, 1),
            layer2: stage(64, 128, 2),
            layer3: stage(128, 256, 2),
            layer4: stage(256, 512, 2),
            avgpool: AdaptiveAvgPool2dConfig::new([1, 1]).init(),
        }
    }

    /// `[N, 3, S, S]` (ImageNet-normalised) to `[N, 512]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let x = self.feature_map(x);
        let [n, c, _, _] = x.dims();
        self.avgpool.forward(x).reshape([n, c])
    }

    /// The last stage's map before the pool: `[N, 512, S/32, S/32]`.
    pub fn feature_map(&self, x: Tensor<4>) -> Tensor<4> {
        let mut x = max_pool2d(
            &self.maxpool,
            batch_norm(&self.bn1, conv2d(&self.conv1, x), true),
        );
        for block in self
            .layer1
            .iter()
            .chain(&self.layer2)
            .chain(&self.layer3)
            .chain(&self.layer4)
        {
            x = block.forward(x);
        }
        x
    }
}
