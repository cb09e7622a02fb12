//! AdamW with each parameter's update in one pass (`kernels::adamw`), as a burn
//! `Optimizer`: burn's `ModuleOptimizer` still walks the parameters, clips their gradients
//! and keeps the states. The states are burn `AdamW`'s own, so an optimizer file written
//! by either resumes with the other.

use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer};
use burn::tensor::{Device, Tensor};

use crate::model::kernels::adamw::{adamw_update, Hyper};

/// burn `AdamWConfig`'s defaults, which training takes.
const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;
const EPSILON: f32 = 1e-5;

/// The optimizer of training, distillation and the benchmarks: [`FusedAdamW`] with
/// `weight_decay`, each parameter's gradient clipped to norm `grad_clip` (none at 0).
pub fn adamw(weight_decay: f64, grad_clip: f64) -> ModuleOptimizer {
    let optim = ModuleOptimizer::from(FusedAdamW {
        weight_decay: weight_decay as f32,
    });
    match grad_clip > 0.0 {
        true => optim.with_grad_clipping(GradientClippingConfig::Norm(grad_clip as f32).init()),
        false => optim,
    }
}

/// AdamW (decoupled weight decay), burn's arithmetic in one pass a parameter.
#[derive(Debug, Clone)]
pub struct FusedAdamW {
    pub weight_decay: f32,
}

impl Optimizer for FusedAdamW {
    type State<const D: usize> = AdamWState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let (time, m1, m2) = match state {
            Some(s) => (
                s.momentum.time + 1,
                s.momentum.moment_1,
                s.momentum.moment_2,
            ),
            None => (1, grad.zeros_like(), grad.zeros_like()),
        };
        let hyper = Hyper {
            lr,
            beta_1: BETA_1,
            beta_2: BETA_2,
            epsilon: EPSILON,
            weight_decay: self.weight_decay,
            time: time as i32,
        };
        let (tensor, m1, m2) = adamw_update(tensor, grad, m1, m2, hyper);
        let momentum = AdaptiveMomentumState::new(time, m1, m2);
        (tensor, Some(AdamWState::new(momentum)))
    }

    fn to_device<const D: usize>(mut state: Self::State<D>, device: &Device) -> Self::State<D> {
        state.momentum = state.momentum.to_device(device);
        state
    }
}
