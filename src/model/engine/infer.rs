//! The real-time inference engine: rolling buffers fed by the caller (50 Hz ticks, camera
//! frames at their own times, thinned as import thins them), image features cached per
//! frame, and one decoder pass (a distilled student) or N DDIM steps (a teacher) per
//! prediction.

use std::collections::VecDeque;

use burn::tensor::{Device, Tensor, TensorData};

use super::frame_stage::FrameStage;
use crate::frame::Rgb;
use crate::joints::JOINT_COUNT;
use crate::model::diffusion::noise::gaussian;
use crate::model::diffusion::schedule::NoiseSchedule;
use crate::model::inference::packed_net::{OneWindow, PackedNet};
use crate::model::kernels::host::host;
use crate::model::network::inputs::game_state_index;
use crate::model::policy::checkpoint::Trained;
use crate::recording::GameState;
use crate::rng::SplitMix;

/// One 50 Hz sample of the robot's state, as the caller has it.
#[derive(Debug, Clone, PartialEq)]
pub struct TickInput {
    /// Radians, canonical joint order.
    pub joint_state: [f32; JOINT_COUNT],
    /// The command sent at this tick.
    pub command: [f32; JOINT_COUNT],
    /// (x, y, z, w), yaw-free.
    pub orientation: [f64; 4],
    pub roll: f64,
    pub pitch: f64,
    pub game_state: GameState,
}

impl TickInput {
    /// Tick `i` of a resampled recording.
    pub fn from_ticks(ticks: &crate::recording::Ticks, i: usize) -> TickInput {
        TickInput {
            joint_state: ticks.joint_state[i].map(|v| v as f32),
            command: ticks.joint_command[i].map(|v| v as f32),
            orientation: ticks.orientation[i],
            roll: ticks.roll[i],
            pitch: ticks.pitch[i],
            game_state: ticks.game_state[i],
        }
    }
}

/// Rolling buffers and a loaded model, ready to predict from "now".
pub struct Engine {
    trained: Trained,
    schedule: NoiseSchedule,
    device: Device,
    steps: usize,
    rng: SplitMix,
    ticks: VecDeque<TickInput>,
    /// The network for one window at a time (a copy of `trained.net`'s weights).
    packed: PackedNet,
    /// Thinning and the backbone, for frames offered here (`None` without images, or once
    /// taken by a caller that encodes frames elsewhere).
    stage: Option<FrameStage>,
    /// Frame features of the newest kept frames, oldest first.
    frames: VecDeque<Vec<f32>>,
    /// The features of a window's missing frames.
    padding: Vec<f32>,
}

impl Engine {
    /// `steps`: DDIM steps for a teacher (default: its config's); a student always uses one.
    pub fn new(trained: Trained, steps: Option<usize>, seed: u64) -> Engine {
        let device = crate::model::cpu();
        let steps = trained.steps_for(steps);
        let schedule = NoiseSchedule::for_model(&trained.config.model);
        let packed = PackedNet::new(&trained.net);
        let mut stage = FrameStage::new(&trained);
        let padding = stage.as_mut().map(FrameStage::padding).unwrap_or_default();
        Engine {
            trained,
            schedule,
            device,
            steps,
            rng: SplitMix(seed),
            ticks: VecDeque::new(),
            packed,
            stage,
            frames: VecDeque::new(),
            padding,
        }
    }

    /// Restart the noise stream (predictions from the same buffers then repeat exactly).
    pub fn reseed(&mut self, seed: u64) {
        self.rng = SplitMix(seed);
    }

    pub fn model(&self) -> &Trained {
        &self.trained
    }

    /// Steps each prediction runs.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Append the newest tick; the buffer keeps the model's history length.
    pub fn push_tick(&mut self, tick: TickInput) {
        self.ticks.push_back(tick);
        while self.ticks.len() > self.trained.config.model.history {
            self.ticks.pop_front();
        }
    }

    /// Offer the newest camera frame (any size, RGB) taken at `time_ns`: kept or thinned
    /// as import keeps frames (`FrameThinning`), and a kept frame resized and encoded once,
    /// now. The buffer holds the model's image history of kept frames, as a window does.
    /// Returns whether the frame was kept (never, once the stage is taken).
    pub fn push_frame(&mut self, frame: &Rgb, time_ns: i64) -> bool {
        let features = self.stage.as_mut().and_then(|s| s.offer(frame, time_ns));
        let kept = features.is_some();
        features.into_iter().for_each(|f| self.push_features(f));
        kept
    }

    /// The features of the newest kept frame, encoded elsewhere (by the [`FrameStage`]
    /// taken from this engine).
    pub fn push_features(&mut self, features: Vec<f32>) {
        self.frames.push_back(features);
        while self.frames.len() > self.trained.config.model.image_history {
            self.frames.pop_front();
        }
    }

    /// The frame stage, for a caller that encodes frames on a thread of its own and hands
    /// the features to [`Engine::push_features`]; `None` without images.
    pub fn take_frame_stage(&mut self) -> Option<FrameStage> {
        self.stage.take()
    }

    /// Frames that went through this engine's backbone (the padding's black frame
    /// included); 0 once the stage is taken.
    pub fn frames_encoded(&self) -> usize {
        self.stage.as_ref().map_or(0, |s| s.frames_encoded)
    }

    /// The features of the kept frames, oldest first, as the backbone gave them: with a
    /// frozen backbone, what `soccerdata embed` stores for the same frame.
    pub fn frame_features(&self) -> impl Iterator<Item = &[f32]> {
        self.frames.iter().map(Vec::as_slice)
    }

    /// The conditioning of "now": the buffers, padded in front as the training windows are
    /// (zeros, the identity orientation, black frames; zeros for a frozen backbone's).
    fn window(&self) -> OneWindow {
        let m = self.trained.config.model.clone();
        let h = m.history;
        let dims = m.orientation.dims();
        let mut js = vec![0f32; h * JOINT_COUNT];
        let mut cs = vec![0f32; h * JOINT_COUNT];
        let mut rs = vec![0f32; h * dims];
        let pad = h - self.ticks.len();
        for p in 0..pad {
            m.orientation.encode(
                [0.0, 0.0, 0.0, 1.0],
                0.0,
                0.0,
                &mut rs[p * dims..(p + 1) * dims],
            );
        }
        for (i, t) in self.ticks.iter().enumerate() {
            let s = pad + i;
            js[s * JOINT_COUNT..(s + 1) * JOINT_COUNT].copy_from_slice(&t.joint_state);
            cs[s * JOINT_COUNT..(s + 1) * JOINT_COUNT].copy_from_slice(&t.command);
            m.orientation.encode(
                t.orientation,
                t.roll,
                t.pitch,
                &mut rs[s * dims..(s + 1) * dims],
            );
        }
        let norm = &self.trained.norm;
        norm.joint_state.apply(&mut js);
        norm.command.apply(&mut cs);
        norm.rotation.apply(&mut rs);
        let game = self
            .ticks
            .back()
            .map_or(GameState::Unknown, |t| t.game_state);
        let frames = m.use_images.then(|| {
            let missing = m.image_history - self.frames.len();
            let mut list = Vec::with_capacity(m.image_history * m.frame_features());
            (0..missing).for_each(|_| list.extend_from_slice(&self.padding));
            self.frames.iter().for_each(|f| list.extend_from_slice(f));
            list
        });
        OneWindow {
            joint_state: js,
            commands: cs,
            rotation: rs,
            game_state: game_state_index(game) as usize,
            frames,
        }
    }

    /// A trajectory from now: `[F * 20]` radians; point k is for tick `newest + 1 + k` (the
    /// window's target, which starts one tick after its history ends).
    pub fn infer(&mut self) -> Vec<f32> {
        let window = self.window();
        let latents = self.packed.encode(&window);
        let memory = self.packed.memory(latents.as_deref());
        let f = self.trained.config.model.target;
        let noise = gaussian(&mut self.rng, [1, f, JOINT_COUNT], &self.device);
        let (packed, device) = (&self.packed, &self.device);
        let x =
            self.trained
                .denoise_with(&self.schedule, noise, self.steps, &mut self.rng, |x, t| {
                    let out = packed.decode_with(&memory, &host(x), t);
                    Tensor::from_data(TensorData::new(out, [1, f, JOINT_COUNT]), device)
                });
        self.trained.radians(x)
    }
}
