//! Model benchmarks on synthetic batches (shapes are what matters): training steps per
//! second. Figures, never assertions.

use std::fmt;
use std::time::Instant;

use soccerdata::joints::JOINT_COUNT;
use soccerdata::model::Config;
use soccerdata::model::ModelError;
use soccerdata::model::NoiseSchedule;
use soccerdata::model::Noised;
use soccerdata::model::Normalization;
use soccerdata::model::SoccerDiffusion;
use soccerdata::recording::GameState;
use soccerdata::rng::SplitMix;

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
    let device = soccerdata::model::training_device();
    device.seed(0);
    let mut net = SoccerDiffusion::new(&config.model, &device);
    let norm = Normalization::identity(config.model.orientation.dims());
    let schedule = NoiseSchedule::for_model(&config.model);
    let mut optim = soccerdata::model::adamw(1e-4, 0.0);
    let b = soccerdata::model::synthetic_batch(&config, batch, images, 1);
    let mut rng = SplitMix(2);
    let mut began = Instant::now();
    for i in 0..=steps {
        if i == 1 {
            began = Instant::now();
        }
        let noised = Noised::new(&norm, &schedule, &b, images, &mut rng, &device);
        let (_, grads) = noised.gradients(&net, &device);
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

/// Milliseconds `f` takes.
pub fn timed(mut f: impl FnMut()) -> f64 {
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
    use soccerdata::model::{Engine, TickInput};
    use soccerdata::model::{ModelState, Trained};
    let mut config = config.clone();
    if let Some(i) = images {
        config.model.use_images = i;
    }
    let m = config.model.clone();
    let device = soccerdata::model::cpu();
    device.seed(0);
    let make = |distilled: bool| {
        let mut state = ModelState::new(0);
        state.distilled = distilled;
        Trained {
            config: config.clone(),
            norm: Normalization::identity(m.orientation.dims()),
            net: SoccerDiffusion::new(&m, &device),
            state,
            frozen: None,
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
                let frame = soccerdata::frame::Rgb {
                    width: side,
                    height: side,
                    data: (0..side * side * 3)
                        .map(|i| ((i as usize * 7 + k) % 251) as u8)
                        .collect(),
                };
                // 100 ms apart: every frame kept.
                let at = k as i64 * 100_000_000;
                encodes.push(timed(|| {
                    engine.push_frame(&frame, at);
                }));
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
    let b = soccerdata::model::synthetic_batch(&config, 1, m.use_images, 4);
    let inputs = trained.norm.inputs(&b, m.use_images, &device);
    let latents = trained.net.encode(&inputs);
    let mut rng = SplitMix(5);
    let mut dec: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let noise = soccerdata::model::gaussian(&mut rng, [1, m.target, JOINT_COUNT], &device);
            timed(|| {
                let out = soccerdata::model::one_step(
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
        student_ms_p50: soccerdata::model::quantile(&mut lat, 0.5),
        student_ms_p99: soccerdata::model::quantile(&mut lat, 0.99),
        decoder_ms_p50: soccerdata::model::quantile(&mut dec, 0.5),
        frame_encode_ms_p50: (!encodes.is_empty())
            .then(|| soccerdata::model::quantile(&mut encodes, 0.5)),
        teacher_steps: teacher.steps(),
        teacher_ms_p50: soccerdata::model::quantile(&mut tea, 0.5),
    })
}
