//! `bench vs-torch`: our network against a PyTorch implementation of the same network
//! (`bench/torch_reference.py`) loading our weights, on the same inputs, in one run.
//!
//! First every preset's outputs are compared (the interop check); then each row is timed on
//! both sides in alternating rounds (a warm-up round first, not counted), so drifts of the
//! machine's speed hit both alike. Figures, never assertions: the ratio is PyTorch's time
//! over ours (above 1: we are faster).

use std::fmt;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde_json::{json, Value};

use soccerdata::joints::JOINT_COUNT;
use soccerdata::model::{
    cpu, ddim_from_latents, ddim_with, gaussian, host, quantile, Config, FrameEncoder, FrameInput,
    Jitter, ModelState, NoiseSchedule, Noised, Normalization, OneWindow, PackedNet,
    SoccerDiffusion, Trained,
};
use soccerdata::rng::SplitMix;

use super::model::timed;

/// The reference, carried in the binary so the command needs only a Python with torch.
const REFERENCE: &str = include_str!("../../../bench/torch_reference.py");

/// What a row times.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// Forward with dropout, MSE on the noise, backward, AdamW.
    Train,
    /// One decoder pass from fixed latents.
    Decoder,
    /// The teacher's deterministic DDIM from fixed latents (decoder passes and updates).
    Ddim,
    /// One frame through ResNet-18 and its head.
    Frame,
    /// Encoders and one decoder pass: the distilled student's step.
    Student,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Train => "train",
            Kind::Decoder => "decoder",
            Kind::Ddim => "ddim",
            Kind::Frame => "frame",
            Kind::Student => "student",
        }
    }
}

/// How a case hands its frames to the network.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Frames {
    None,
    Pixels,
    /// Frame features already computed (the inference engine's cache).
    Features,
}

/// One network: a preset, with or without its image encoder.
#[derive(Debug, Clone, Copy)]
struct Net {
    preset: &'static str,
    images: bool,
}

impl Net {
    fn key(self) -> String {
        format!(
            "{}{}",
            self.preset,
            if self.images { "" } else { "-no-images" }
        )
    }
}

/// One line of the table.
struct RowSpec {
    id: &'static str,
    label: &'static str,
    net: Net,
    frames: Frames,
    batch: usize,
    kind: Kind,
    /// Calls per side per round.
    reps: usize,
}

fn rows() -> Vec<RowSpec> {
    let sd = |images| Net {
        preset: "sd-default",
        images,
    };
    let larger = Net {
        preset: "sd-larger",
        images: true,
    };
    let row = |id, label, net, frames, batch, kind, reps| RowSpec {
        id,
        label,
        net,
        frames,
        batch,
        kind,
        reps,
    };
    vec![
        row(
            "train",
            "training step, sd-default, batch 16, no images",
            sd(false),
            Frames::None,
            16,
            Kind::Train,
            2,
        ),
        row(
            "train-images",
            "training step, sd-default, batch 16, 10 frames of 224 px",
            sd(true),
            Frames::Pixels,
            16,
            Kind::Train,
            1,
        ),
        row(
            "decoder",
            "one decoder pass, sd-default",
            sd(true),
            Frames::Pixels,
            1,
            Kind::Decoder,
            20,
        ),
        row(
            "ddim",
            "DDIM-30 (decoder only), sd-default",
            sd(true),
            Frames::Pixels,
            1,
            Kind::Ddim,
            3,
        ),
        row(
            "frame",
            "one new 224 px frame through ResNet-18",
            sd(true),
            Frames::Pixels,
            1,
            Kind::Frame,
            5,
        ),
        row(
            "decoder-larger",
            "one decoder pass, sd-larger",
            larger,
            Frames::Pixels,
            1,
            Kind::Decoder,
            10,
        ),
        row(
            "ddim-larger",
            "DDIM-30, sd-larger",
            larger,
            Frames::Pixels,
            1,
            Kind::Ddim,
            1,
        ),
        row(
            "student-paper-table",
            "distilled step, paper-table shape, no images",
            Net {
                preset: "paper",
                images: false,
            },
            Frames::None,
            1,
            Kind::Student,
            20,
        ),
        row(
            "student-paper",
            "distilled step, paper preset, cached frame features",
            Net {
                preset: "paper",
                images: true,
            },
            Frames::Features,
            1,
            Kind::Student,
            40,
        ),
    ]
}

/// The row ids `--only` accepts.
pub fn row_ids() -> Vec<&'static str> {
    rows().iter().map(|r| r.id).collect()
}

/// A flat array of a case, as written for the reference.
enum Array {
    F32(Vec<f32>, Vec<usize>),
    I64(Vec<i64>, Vec<usize>),
}

/// The inputs of one row, on the host: written once, read by both sides.
struct Case {
    dir: PathBuf,
    arrays: Vec<(&'static str, Array)>,
    t: Vec<usize>,
}

/// The inputs of a case on a device.
struct Tensors {
    inputs: soccerdata::model::Inputs,
    x_t: Tensor<3>,
    noise: Tensor<3>,
}

fn f32s(t: Tensor<3>) -> Array {
    let shape = t.dims().to_vec();
    Array::F32(
        t.into_data()
            .convert::<f32>()
            .try_to_vec()
            .unwrap_or_default(),
        shape,
    )
}

impl Case {
    fn new(dir: PathBuf, config: &Config, frames: Frames, batch: usize, seed: u64) -> Case {
        let m = &config.model;
        let device = cpu();
        let b = soccerdata::model::synthetic_batch(config, batch, frames == Frames::Pixels, seed);
        let inputs = Normalization::identity(m.orientation.dims()).inputs(
            &b,
            frames == Frames::Pixels,
            &device,
        );
        let mut rng = SplitMix(seed + 1);
        let mut arrays = vec![
            ("joint_state", f32s(inputs.joint_state)),
            ("commands", f32s(inputs.commands)),
            ("rotation", f32s(inputs.rotation)),
        ];
        let game: Vec<i64> = inputs
            .game_state
            .into_data()
            .convert::<i64>()
            .try_to_vec()
            .unwrap_or_default();
        arrays.push(("game_state", Array::I64(game, vec![batch])));
        if let Some(FrameInput::Pixels { pixels, index, .. }) = inputs.frames {
            let shape = pixels.dims().to_vec();
            let px = pixels
                .into_data()
                .convert::<f32>()
                .try_to_vec()
                .unwrap_or_default();
            arrays.push(("pixels", Array::F32(px, shape)));
            let n = index.dims()[0];
            let idx = index
                .into_data()
                .convert::<i64>()
                .try_to_vec()
                .unwrap_or_default();
            arrays.push(("index", Array::I64(idx, vec![n])));
        }
        if frames == Frames::Features {
            let shape = [batch, m.image_history, m.frame_features()];
            arrays.push(("features", f32s(gaussian(&mut rng, shape, &device))));
        }
        let shape = [batch, m.target, JOINT_COUNT];
        arrays.push(("x_t", f32s(gaussian(&mut rng, shape, &device))));
        arrays.push(("noise", f32s(gaussian(&mut rng, shape, &device))));
        // Steps spread over the schedule, as a training batch draws them.
        let t: Vec<usize> = (0..batch)
            .map(|i| (m.diffusion_steps - 1 - i * 137) % m.diffusion_steps)
            .collect();
        arrays.push((
            "t",
            Array::I64(t.iter().map(|&t| t as i64).collect(), vec![batch]),
        ));
        Case { dir, arrays, t }
    }

    /// `DIR/NAME.bin` per array and `case.json` naming them.
    fn write(&self) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        let mut manifest = serde_json::Map::new();
        for (name, a) in &self.arrays {
            let (bytes, dtype, shape): (Vec<u8>, &str, &Vec<usize>) = match a {
                Array::F32(v, s) => (
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    "float32",
                    s,
                ),
                Array::I64(v, s) => (v.iter().flat_map(|x| x.to_le_bytes()).collect(), "int64", s),
            };
            std::fs::write(self.dir.join(format!("{name}.bin")), bytes)?;
            manifest.insert(name.to_string(), json!([dtype, shape]));
        }
        let text = serde_json::to_string(&json!({ "arrays": manifest }))?;
        std::fs::write(self.dir.join("case.json"), text)?;
        Ok(())
    }

    fn get(&self, name: &str) -> Option<&Array> {
        self.arrays.iter().find(|(n, _)| *n == name).map(|(_, a)| a)
    }

    fn tensor3(&self, name: &str, device: &Device) -> Option<Tensor<3>> {
        match self.get(name)? {
            Array::F32(v, s) => Some(Tensor::from_data(
                TensorData::new(v.clone(), [s[0], s[1], s[2]]),
                device,
            )),
            Array::I64(..) => None,
        }
    }

    fn tensors(&self, device: &Device) -> Tensors {
        use soccerdata::model::Inputs;
        let need = |name: &str| {
            self.tensor3(name, device)
                .unwrap_or_else(|| panic!("case without {name}"))
        };
        let ints = |name: &str| match self.get(name) {
            Some(Array::I64(v, s)) => {
                Tensor::<1, Int>::from_data(TensorData::new(v.clone(), [s[0]]), device)
            }
            _ => panic!("case without {name}"),
        };
        let frames = match (self.get("pixels"), self.get("features")) {
            (Some(Array::F32(v, s)), _) => Some(FrameInput::Pixels {
                pixels: Tensor::from_data(
                    TensorData::new(v.clone(), [s[0], s[1], s[2], s[3]]),
                    device,
                ),
                index: ints("index"),
                batch: self.t.len(),
            }),
            (_, Some(_)) => Some(FrameInput::Features(need("features"))),
            _ => None,
        };
        Tensors {
            inputs: Inputs {
                joint_state: need("joint_state"),
                commands: need("commands"),
                rotation: need("rotation"),
                game_state: ints("game_state"),
                frames,
            },
            x_t: need("x_t"),
            noise: need("noise"),
        }
    }
}

/// The reference running as a child process.
struct Reference {
    child: Child,
    input: ChildStdin,
    output: BufReader<ChildStdout>,
    version: String,
}

impl Reference {
    fn start(python: &Path, script: &Path, threads: usize) -> Result<Reference> {
        let mut child = Command::new(python)
            .arg(script)
            .arg("serve")
            .env("SOCCERDATA_TORCH_THREADS", threads.to_string())
            .env("OMP_NUM_THREADS", threads.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {} {}", python.display(), script.display()))?;
        let input = child.stdin.take().context("the reference's stdin")?;
        let output = BufReader::new(child.stdout.take().context("the reference's stdout")?);
        Ok(Reference {
            child,
            input,
            output,
            version: String::new(),
        })
    }

    fn ask(&mut self, request: Value) -> Result<Value> {
        writeln!(self.input, "{request}")?;
        self.input.flush()?;
        let mut line = String::new();
        if self.output.read_line(&mut line)? == 0 {
            bail!("the PyTorch reference exited (is torch installed for this Python? see its stderr above); request {request}");
        }
        let answer: Value = serde_json::from_str(&line)
            .with_context(|| format!("the reference answered {line:?}"))?;
        if let Some(e) = answer.get("error") {
            bail!("the PyTorch reference failed on {request}: {e}");
        }
        if let Some(v) = answer.get("torch").and_then(Value::as_str) {
            self.version = v.to_string();
        }
        Ok(answer)
    }

    fn time(&mut self, net: &str, case: &Path, row: Kind, reps: usize) -> Result<Vec<f64>> {
        let a = self.ask(
            json!({"op": "time", "name": net, "case": case, "row": row.name(), "reps": reps}),
        )?;
        let ms = a["ms"].as_array().context("time without ms")?;
        Ok(ms.iter().filter_map(Value::as_f64).collect())
    }
}

impl Drop for Reference {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// How far the reference's outputs are from ours, for one preset.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Check {
    pub preset: String,
    pub images: bool,
    /// Each compared output: its name, the largest |ours - torch|, the largest |ours|.
    pub outputs: Vec<(String, f64, f64)>,
    /// Largest difference over `max(1, largest |ours|)` across the outputs.
    pub worst: f64,
    pub pass: bool,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    pub id: String,
    pub label: String,
    pub torch_ms_p50: f64,
    pub ours_ms_p50: f64,
    pub torch_ms_p99: f64,
    pub ours_ms_p99: f64,
    pub samples: usize,
    /// PyTorch's p50 over ours: above 1, we are faster.
    pub ratio: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct VsTorch {
    pub torch: String,
    pub threads: usize,
    pub rounds: usize,
    /// The outputs must match within this (relative to their scale, at least 1).
    pub tolerance: f64,
    pub checks: Vec<Check>,
    pub rows: Vec<Row>,
}

impl VsTorch {
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.pass)
    }
}

impl fmt::Display for VsTorch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "vs PyTorch {} ({} threads each, {} rounds)",
            self.torch, self.threads, self.rounds
        )?;
        for c in &self.checks {
            writeln!(
                f,
                "  outputs {}{}: worst difference {:.2e} of scale ({})",
                c.preset,
                if c.images { "" } else { " (no images)" },
                c.worst,
                if c.pass { "equal" } else { "DIFFERENT" }
            )?;
        }
        if !self.rows.is_empty() {
            writeln!(f, "| row | PyTorch ms | ours ms | ratio |")?;
            writeln!(f, "|---|---|---|---|")?;
        }
        for r in &self.rows {
            writeln!(
                f,
                "| {} | {:.1} | {:.1} | {:.2} |",
                r.label, r.torch_ms_p50, r.ours_ms_p50, r.ratio
            )?;
        }
        Ok(())
    }
}

/// A network of `net`'s shape with seeded random weights, saved where the reference loads it.
fn make(net: Net, dir: &Path) -> Result<Trained> {
    let mut config = Config::preset(net.preset).context("preset")?;
    config.model.use_images = net.images;
    let device = cpu();
    device.seed(7);
    let trained = Trained {
        norm: Normalization::identity(config.model.orientation.dims()),
        net: SoccerDiffusion::new(&config.model, &device).map(&mut Jitter),
        state: ModelState::new(7),
        config,
        frozen: None,
    };
    trained.save(dir)?;
    Ok(trained)
}

fn read_f32(path: &Path) -> Result<Vec<f32>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

fn compare(ours: Vec<f32>, torch_file: &Path) -> Result<(f64, f64)> {
    let theirs = read_f32(torch_file)?;
    if theirs.len() != ours.len() {
        bail!(
            "{}: {} values, ours {}",
            torch_file.display(),
            theirs.len(),
            ours.len()
        );
    }
    let diff = ours
        .iter()
        .zip(&theirs)
        .map(|(a, b)| (a - b).abs() as f64)
        .fold(0.0, f64::max);
    let scale = ours.iter().map(|a| a.abs() as f64).fold(0.0, f64::max);
    Ok((diff, scale))
}

/// Our outputs for a case next to the reference's.
fn check(
    reference: &mut Reference,
    key: &str,
    trained: &Trained,
    case: &Case,
    tolerance: f64,
) -> Result<Check> {
    reference.ask(json!({"op": "check", "name": key, "case": case.dir}))?;
    let x = case.tensors(&cpu());
    let net = &trained.net;
    let latents = net.encode(&x.inputs);
    let out = net.decode(latents.as_ref(), x.x_t.clone(), &case.t);
    let mut outputs = Vec::new();
    if let Some(l) = &latents {
        outputs.push(("latents", soccerdata::model::host(l.clone())));
    }
    outputs.push(("output", soccerdata::model::host(out)));
    let m = &trained.config.model;
    let sampled = ddim_from_latents(
        net,
        &NoiseSchedule::for_model(m),
        latents.as_ref(),
        x.x_t.clone(),
        m.sample_steps,
    );
    outputs.push(("ddim", soccerdata::model::host(sampled)));
    if let (Some(enc), Some(FrameInput::Pixels { pixels, .. })) = (&net.images, &x.inputs.frames) {
        let f = enc.frame_features(pixels.clone());
        outputs.push((
            "frame_features",
            f.into_data()
                .convert::<f32>()
                .try_to_vec()
                .unwrap_or_default(),
        ));
    }
    let mut compared = Vec::new();
    let mut worst: f64 = 0.0;
    for (name, ours) in outputs {
        let (diff, scale) = compare(ours, &case.dir.join(format!("torch_{name}.bin")))?;
        worst = worst.max(diff / scale.max(1.0));
        compared.push((name.to_string(), diff, scale));
    }
    Ok(Check {
        preset: trained.config.base.clone().unwrap_or_default(),
        images: trained.config.model.use_images,
        outputs: compared,
        worst,
        pass: worst <= tolerance,
    })
}

/// Our side of a row: `reps` calls, in ms each.
struct Ours {
    trained: Trained,
    tensors: Tensors,
    t: Vec<usize>,
    latents: Option<Tensor<3>>,
    /// The inference engine's network and this case's window, for rows of batch one.
    packed: Option<(PackedNet, OneWindow)>,
    /// A network on the training device and its optimizer, for training rows.
    train: Option<(SoccerDiffusion, Tensors, ModuleOptimizer)>,
    /// The frame row's ResNet-18, folded once as the inference engine folds it, and the
    /// frame (`[3, side, side]`) with its side.
    frame: Option<(FrameEncoder, Vec<f32>, usize)>,
}

impl Ours {
    fn new(trained: Trained, case: &Case, kind: Kind) -> Ours {
        let tensors = case.tensors(&cpu());
        let latents = trained.net.encode(&tensors.inputs);
        let train = if kind == Kind::Train {
            // A fresh network on the training device: a step costs the same whatever the
            // weights (the reference trains from the saved ones).
            let device = soccerdata::model::training_device();
            let net = SoccerDiffusion::new(&trained.config.model, &device);
            Some((
                net,
                case.tensors(&device),
                soccerdata::model::adamw(1e-4, 0.0),
            ))
        } else {
            None
        };
        // Rows of batch one time the inference engine's network.
        let packed = (kind != Kind::Train).then(|| {
            let window = one_window(&trained, &tensors.inputs);
            (PackedNet::new(&trained.net), window)
        });
        let frame = match (kind, &trained.net.images, &tensors.inputs.frames) {
            (Kind::Frame, Some(enc), Some(FrameInput::Pixels { pixels, .. })) => {
                let px = pixels.clone().narrow(0, 0, 1);
                let side = px.dims()[2];
                FrameEncoder::new(enc).map(|e| (e, host(px), side))
            }
            _ => None,
        };
        Ours {
            trained,
            tensors,
            t: case.t.clone(),
            latents,
            packed,
            train,
            frame,
        }
    }

    fn time(&mut self, kind: Kind, reps: usize) -> Vec<f64> {
        (0..reps).map(|_| self.once(kind)).collect()
    }

    fn once(&mut self, kind: Kind) -> f64 {
        let x = &self.tensors;
        let t = &self.t;
        match kind {
            Kind::Train => {
                let (net, x, mut optim) = self.train.take().expect("a training row has its copy");
                let began = Instant::now();
                // The batch in halves side by side, as `train` runs it (`model::gradients`).
                let batch =
                    Noised::given(x.inputs.clone(), x.x_t.clone(), t.clone(), x.noise.clone());
                let (_, grads) = batch.gradients(&net, &x.x_t.device());
                let net = optim.step(1e-4, net, grads);
                let ms = began.elapsed().as_secs_f64() * 1e3;
                self.train = Some((net, x, optim));
                ms
            }
            Kind::Decoder => {
                let (packed, _) = self.packed.as_ref().expect("an inference row has it");
                let latents = self.latents.clone().map(host);
                let x_t = host(x.x_t.clone());
                timed(|| {
                    let memory = packed.memory(latents.as_deref());
                    drop(packed.decode_with(&memory, &x_t, t[0]))
                })
            }
            Kind::Ddim => {
                let (packed, _) = self.packed.as_ref().expect("an inference row has it");
                let schedule = NoiseSchedule::for_model(&self.trained.config.model);
                let steps = self.trained.config.model.sample_steps;
                let latents = self.latents.clone().map(host);
                timed(|| {
                    let memory = packed.memory(latents.as_deref());
                    let x = ddim_with(
                        &schedule,
                        x.x_t.clone(),
                        steps,
                        0.0,
                        &mut SplitMix(0),
                        |x, t| {
                            let shape = x.dims();
                            let out = packed.decode_with(&memory, &host(x), t);
                            Tensor::from_data(TensorData::new(out, shape), &cpu())
                        },
                    );
                    drop(x.into_data())
                })
            }
            // The inference engine's path: folded once, then one frame per call.
            Kind::Frame => match &self.frame {
                Some((folded, chw, side)) => timed(|| drop(folded.features(chw, *side))),
                None => f64::NAN,
            },
            Kind::Student => {
                let (packed, window) = self.packed.as_ref().expect("an inference row has it");
                let x_t = host(x.x_t.clone());
                timed(|| {
                    let latents = packed.encode(window);
                    let memory = packed.memory(latents.as_deref());
                    drop(packed.decode_with(&memory, &x_t, t[0]))
                })
            }
        }
    }
}

/// A case's one window on the host, as the inference engine hands it to its network.
fn one_window(trained: &Trained, inputs: &soccerdata::model::Inputs) -> OneWindow {
    let game: Vec<i64> = inputs
        .game_state
        .clone()
        .into_data()
        .convert::<i64>()
        .try_to_vec()
        .unwrap_or_default();
    let frames = match (&inputs.frames, &trained.net.images) {
        (Some(FrameInput::Features(f)), _) => Some(host(f.clone())),
        (Some(FrameInput::Pixels { pixels, index, .. }), Some(enc)) => Some(host(
            enc.frame_features(pixels.clone()).select(0, index.clone()),
        )),
        _ => None,
    };
    OneWindow {
        joint_state: host(inputs.joint_state.clone()),
        commands: host(inputs.commands.clone()),
        rotation: host(inputs.rotation.clone()),
        game_state: game.first().map_or(0, |&g| g as usize),
        frames,
    }
}

/// Options of one run.
pub struct Options {
    pub python: PathBuf,
    pub scratch: PathBuf,
    pub rounds: usize,
    pub only: Vec<String>,
    pub check_only: bool,
    pub threads: usize,
}

/// The presets whose outputs are compared.
const CHECKED: [&str; 5] = ["tiny", "default", "paper", "sd-default", "sd-larger"];

pub fn run(o: &Options) -> Result<VsTorch> {
    let tolerance = 1e-4;
    std::fs::create_dir_all(&o.scratch)
        .with_context(|| format!("creating {}", o.scratch.display()))?;
    let script = o.scratch.join("torch_reference.py");
    std::fs::write(&script, REFERENCE)?;
    let mut reference = Reference::start(&o.python, &script, o.threads)?;
    let mut checks = Vec::new();
    for preset in CHECKED {
        let images = Config::preset(preset).is_some_and(|c| c.model.use_images);
        let net = Net { preset, images };
        let dir = o.scratch.join(net.key());
        let trained = make(net, &dir)?;
        reference.ask(json!({"op": "load", "name": net.key(), "dir": dir}))?;
        let frames = if images { Frames::Pixels } else { Frames::None };
        let case = Case::new(dir.join("check"), &trained.config, frames, 2, 11);
        case.write()?;
        let c = check(&mut reference, &net.key(), &trained, &case, tolerance)
            .with_context(|| format!("comparing {preset}"))?;
        tracing::info!(preset, worst = c.worst, "compared with PyTorch");
        checks.push(c);
    }
    let mut out = VsTorch {
        torch: reference.version.clone(),
        threads: o.threads,
        rounds: o.rounds,
        tolerance,
        checks,
        rows: Vec::new(),
    };
    if o.check_only || !out.passed() {
        return Ok(out);
    }
    let specs: Vec<RowSpec> = rows()
        .into_iter()
        .filter(|r| o.only.is_empty() || o.only.iter().any(|id| id == r.id))
        .collect();
    // Set up every row once: its network (both sides) and its case.
    let mut sides = Vec::new();
    for spec in &specs {
        let dir = o.scratch.join(format!("row-{}", spec.id));
        let trained = make(spec.net, &dir)?;
        reference.ask(json!({"op": "load", "name": spec.id, "dir": dir}))?;
        let case = Case::new(
            dir.join("case"),
            &trained.config,
            spec.frames,
            spec.batch,
            23,
        );
        case.write()?;
        sides.push((Ours::new(trained, &case, spec.kind), case));
    }
    let bar = soccerdata::model::progress(
        true,
        ((o.rounds + 1) * specs.len()) as u64,
        "vs torch",
        "rows",
    );
    let mut ms: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); specs.len()];
    for round in 0..=o.rounds {
        for (i, spec) in specs.iter().enumerate() {
            let (ours, case) = &mut sides[i];
            // Who goes first alternates, so neither always runs on a cache the other warmed.
            let (a, b) = if round % 2 == 0 {
                let a = ours.time(spec.kind, spec.reps);
                (a, reference.time(spec.id, &case.dir, spec.kind, spec.reps)?)
            } else {
                let b = reference.time(spec.id, &case.dir, spec.kind, spec.reps)?;
                (ours.time(spec.kind, spec.reps), b)
            };
            if round > 0 {
                ms[i].0.extend(a);
                ms[i].1.extend(b);
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    for (spec, (mut ours, mut theirs)) in specs.iter().zip(ms) {
        let ours_p50 = quantile(&mut ours, 0.5);
        let torch_p50 = quantile(&mut theirs, 0.5);
        out.rows.push(Row {
            id: spec.id.into(),
            label: spec.label.into(),
            torch_ms_p50: torch_p50,
            ours_ms_p50: ours_p50,
            torch_ms_p99: quantile(&mut theirs, 0.99),
            ours_ms_p99: quantile(&mut ours, 0.99),
            samples: ours.len(),
            ratio: torch_p50 / ours_p50,
        });
    }
    Ok(out)
}
