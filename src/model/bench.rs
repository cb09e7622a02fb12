//! Model benchmarks on synthetic batches (shapes are what matters): training steps per
//! second. Figures, never assertions.

use std::fmt;
use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};

use super::config::Config;
use super::inputs::Normalization;
use super::net::SoccerDiffusion;
use super::schedule::NoiseSchedule;
use super::train::diffusion_loss;
use super::ModelError;
use crate::joints::JOINTS;
use crate::recording::GameState;
use crate::synth::SplitMix;
use crate::window::Batch;

/// A batch of the config's shapes filled with noise; every frame distinct (no sharing).
pub fn synthetic_batch(config: &Config, size: usize, images: bool, seed: u64) -> Batch {
    let m = &config.model;
    let mut rng = SplitMix(seed);
    let mut noise =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.gaussian() as f32 * 0.3).collect() };
    let h = m.history;
    let side = m.image_size as usize;
    let frames = if images { size * m.image_history } else { 0 };
    Batch {
        size,
        joint_state: noise(size * h * JOINTS),
        joint_command_history: noise(size * h * JOINTS),
        rotation: noise(size * h * m.orientation.dims()),
        pad: vec![false; size * h],
        game_state: vec![GameState::Playing; size],
        images: (0..frames * side * side * 3)
            .map(|i| (i * 31 % 251) as u8)
            .collect(),
        image_times_ns: (0..size * m.image_history)
            .map(|i| Some(i as i64))
            .collect(),
        target: noise(size * m.target * JOINTS),
        tick_time_ns: vec![0; size],
        positions: (0..size).map(|i| (i, 0)).collect(),
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainFigures {
    pub config: String,
    pub hidden: usize,
    pub batch: usize,
    pub images: bool,
    pub parameters: usize,
    pub threads: usize,
    pub steps: usize,
    pub steps_per_s: f64,
    pub ms_per_step: f64,
}

impl fmt::Display for TrainFigures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "train {} (hidden {}, {} parameters), batch {}, images {}: {:.3} steps/s ({:.1} ms/step) on {} threads",
            self.config,
            self.hidden,
            self.parameters,
            self.batch,
            self.images,
            self.steps_per_s,
            self.ms_per_step,
            self.threads
        )
    }
}

/// Full training steps (forward, backward, AdamW) of `config`, after one warm-up step.
pub fn train(
    config: &Config,
    batch: usize,
    images: Option<bool>,
    steps: usize,
) -> Result<TrainFigures, ModelError> {
    let mut config = config.clone();
    if let Some(i) = images {
        config.model.use_images = i;
    }
    let images = config.model.use_images;
    let device = super::cpu().autodiff();
    device.seed(0);
    let mut net = SoccerDiffusion::new(&config.model, &device);
    let norm = Normalization::identity(config.model.orientation.dims());
    let schedule = NoiseSchedule::for_model(&config.model);
    let mut optim = AdamWConfig::new().init();
    let b = synthetic_batch(&config, batch, images, 1);
    let mut rng = SplitMix(2);
    let mut began = Instant::now();
    for i in 0..=steps {
        if i == 1 {
            began = Instant::now();
        }
        let loss = diffusion_loss(&net, &norm, &schedule, &b, images, &mut rng, &device);
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(1e-4, net, grads);
    }
    let secs = began.elapsed().as_secs_f64().max(1e-9);
    Ok(TrainFigures {
        config: config.base.clone().unwrap_or_else(|| "custom".into()),
        hidden: config.model.hidden,
        batch,
        images,
        parameters: burn::module::Module::num_params(&net),
        threads: rayon::current_num_threads(),
        steps,
        steps_per_s: steps as f64 / secs,
        ms_per_step: secs * 1e3 / steps.max(1) as f64,
    })
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct InferFigures {
    pub config: String,
    pub hidden: usize,
    pub images: bool,
    pub threads: usize,
    pub repeats: usize,
    /// One distilled prediction with cached frame features: encoders + one decoder pass.
    pub student_ms_p50: f64,
    pub student_ms_p99: f64,
    /// The decoder alone (latents given), batch 1.
    pub decoder_ms_p50: f64,
    /// Encoding one new camera frame through ResNet-18.
    pub frame_encode_ms_p50: Option<f64>,
    pub teacher_steps: usize,
    pub teacher_ms_p50: f64,
}

impl fmt::Display for InferFigures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "infer {} (hidden {}), images {}, {} threads, {} repeats",
            self.config, self.hidden, self.images, self.threads, self.repeats
        )?;
        writeln!(
            f,
            "  distilled step:  p50 {:.2} ms, p99 {:.2} ms ({})",
            self.student_ms_p50,
            self.student_ms_p99,
            if self.student_ms_p99 < 20.0 {
                "real-time at 50 Hz"
            } else {
                "NOT real-time at 50 Hz"
            }
        )?;
        writeln!(f, "  decoder pass:    p50 {:.2} ms", self.decoder_ms_p50)?;
        if let Some(e) = self.frame_encode_ms_p50 {
            writeln!(
                f,
                "  new frame:       p50 {e:.2} ms (ResNet-18, once per frame)"
            )?;
        }
        write!(
            f,
            "  teacher DDIM-{}: p50 {:.1} ms",
            self.teacher_steps, self.teacher_ms_p50
        )
    }
}

fn timed(mut f: impl FnMut()) -> f64 {
    let began = Instant::now();
    f();
    began.elapsed().as_secs_f64() * 1e3
}

/// Latency of the inference engine for `config` (random weights: the cost does not depend
/// on them), after filling its buffers.
pub fn infer(
    config: &Config,
    images: Option<bool>,
    repeats: usize,
) -> Result<InferFigures, ModelError> {
    use super::checkpoint::{ModelState, Trained};
    use super::infer::{Engine, TickInput};
    let mut config = config.clone();
    if let Some(i) = images {
        config.model.use_images = i;
    }
    let m = config.model.clone();
    let device = super::cpu();
    device.seed(0);
    let make = |distilled: bool| {
        let mut state = ModelState::new(0);
        state.distilled = distilled;
        Trained {
            config: config.clone(),
            norm: Normalization::identity(m.orientation.dims()),
            net: SoccerDiffusion::new(&m, &device),
            state,
        }
    };
    let fill = |engine: &mut Engine, encodes: &mut Vec<f64>| {
        let mut rng = SplitMix(3);
        for _ in 0..m.history {
            engine.push_tick(TickInput {
                joint_state: std::array::from_fn(|_| rng.gaussian() as f32 * 0.3),
                command: std::array::from_fn(|_| rng.gaussian() as f32 * 0.3),
                orientation: [0.0, 0.0, 0.0, 1.0],
                roll: 0.0,
                pitch: 0.0,
                game_state: GameState::Playing,
            });
        }
        if m.use_images {
            let side = m.image_size;
            for k in 0..m.image_history {
                let frame = crate::import::frame::Rgb {
                    width: side,
                    height: side,
                    data: (0..side * side * 3)
                        .map(|i| ((i as usize * 7 + k) % 251) as u8)
                        .collect(),
                };
                encodes.push(timed(|| engine.push_frame(&frame)));
            }
        }
    };
    let mut encodes = Vec::new();
    let mut student = Engine::new(make(true), None, 1);
    fill(&mut student, &mut encodes);
    student.infer();
    let mut lat: Vec<f64> = (0..repeats.max(1))
        .map(|_| timed(|| drop(student.infer())))
        .collect();
    // The decoder alone, from fixed latents.
    let trained = student.model();
    let schedule = NoiseSchedule::for_model(&m);
    let b = synthetic_batch(&config, 1, m.use_images, 4);
    let inputs = trained.norm.inputs(&b, m.use_images, &device);
    let latents = trained.net.encode(&inputs);
    let mut rng = SplitMix(5);
    let mut dec: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let noise = super::train::gaussian(&mut rng, [1, m.target, JOINTS], &device);
            timed(|| {
                let out = super::sample::one_step(
                    &trained.net,
                    &schedule,
                    latents.as_ref(),
                    noise.clone(),
                );
                drop(out.into_data());
            })
        })
        .collect();
    let mut teacher = Engine::new(make(false), None, 1);
    fill(&mut teacher, &mut Vec::new());
    let mut tea: Vec<f64> = (0..(repeats / 10).clamp(2, 5))
        .map(|_| timed(|| drop(teacher.infer())))
        .collect();
    Ok(InferFigures {
        config: config.base.clone().unwrap_or_else(|| "custom".into()),
        hidden: m.hidden,
        images: m.use_images,
        threads: rayon::current_num_threads(),
        repeats,
        student_ms_p50: super::quantile(&mut lat, 0.5),
        student_ms_p99: super::quantile(&mut lat, 0.99),
        decoder_ms_p50: super::quantile(&mut dec, 0.5),
        frame_encode_ms_p50: (!encodes.is_empty()).then(|| super::quantile(&mut encodes, 0.5)),
        teacher_steps: teacher.steps(),
        teacher_ms_p50: super::quantile(&mut tea, 0.5),
    })
}
