//! The diffusion model: the sampler against the forward process, a finite-difference
//! gradient check, save/load, learning on generated bags, and multimodality.
//!
//! Run with `--nocapture` to see the figures the closing notes quote.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::module::Module;
use burn::nn::attention::{MhaInput, MultiHeadAttentionConfig};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Tensor, TensorData};
use common::{import_fixtures, scratch};
use soccerdata::joints::JOINT_COUNT;
use soccerdata::model::ModelState;
use soccerdata::model::{cpu, Config, NoiseSchedule, SoccerDiffusion, Trained};
use soccerdata::model::{ddim_from_latents, mse};
use soccerdata::model::{gaussian, TrainOptions};
use soccerdata::model::{host, tensor3, Normalization};
use soccerdata::rng::SplitMix;
use soccerdata::synth::Fixture;

#[test]
fn forward_noising_equals_its_closed_form() {
    let s = NoiseSchedule::squared_cosine(1000);
    // The tensor form is exactly sqrt(ab) x0 + sqrt(1 - ab) eps, per sample.
    let d = cpu();
    let x0 = tensor3(vec![0.5, -1.0, 2.0, 0.25], [2, 2, 1], &d);
    let eps = tensor3(vec![1.0, 0.0, -0.5, 0.3], [2, 2, 1], &d);
    let got = host(s.add_noise(x0, eps, &[10, 700]));
    for (i, (x, e)) in [(0.5, 1.0), (-1.0, 0.0), (2.0, -0.5), (0.25, 0.3)]
        .iter()
        .enumerate()
    {
        let ab = s.alphas_cumprod[if i < 2 { 10 } else { 700 }];
        let want = ab.sqrt() * x + (1.0 - ab).sqrt() * e;
        assert!(
            (got[i] as f64 - want).abs() < 1e-6,
            "{i}: {} vs {want}",
            got[i]
        );
    }
}

/// Deterministic DDIM with the true noise `e` walks the forward process's own path: at
/// every timestep it is handed `sqrt(ab_t) x0 + sqrt(1 - ab_t) e` for exactly that `t`, so a
/// wrong spacing or an off-by-one in the alpha indexing shows at the first step, not only
/// at the end (where any sampler returns the oracle's x0).
#[test]
fn ddim_with_the_true_noise_walks_the_forward_path() {
    let s = NoiseSchedule::squared_cosine(1000);
    let d = cpu();
    let mut rng = SplitMix(3);
    let x0 = gaussian(&mut rng, [3, 10, JOINT_COUNT], &d);
    let e = gaussian(&mut rng, [3, 10, JOINT_COUNT], &d);
    let on_path = |t: usize| {
        let ab = s.alphas_cumprod[t];
        x0.clone().mul_scalar(ab.sqrt()) + e.clone().mul_scalar((1.0 - ab).sqrt())
    };
    for steps in [30, 5, 1] {
        let ts = s.ddim_timesteps(steps);
        let mut visited = Vec::new();
        let got = s.ddim(on_path(ts[0]), &ts, |x, t| {
            let err = mse(&host(x), &host(on_path(t)));
            assert!(
                err < 1e-9,
                "{steps} steps: off the path at t {t} (mse {err})"
            );
            visited.push(t);
            e.clone()
        });
        assert_eq!(visited, ts);
        let err = mse(&host(got), &host(x0.clone()));
        assert!(err < 1e-9, "{steps} steps: mse {err}");
    }
}

#[test]
fn attention_gradient_matches_finite_differences() {
    let d = cpu().autodiff();
    d.seed(5);
    let mha = MultiHeadAttentionConfig::new(8, 2)
        .with_dropout(0.0)
        .init(&d);
    let mut rng = SplitMix(11);
    let x: Vec<f32> = (0..3 * 8).map(|_| rng.gaussian() as f32).collect();
    let r: Vec<f32> = (0..3 * 8).map(|_| rng.gaussian() as f32).collect();
    let weights = Tensor::<3>::from_data(TensorData::new(r.clone(), [1, 3, 8]), &d);
    let loss_of = |v: &[f32]| -> f64 {
        let inner = cpu();
        let m = mha.valid();
        let t = Tensor::<3>::from_data(TensorData::new(v.to_vec(), [1, 3, 8]), &inner);
        let w = Tensor::<3>::from_data(TensorData::new(r.clone(), [1, 3, 8]), &inner);
        let out = m.forward(MhaInput::self_attn(t)).context;
        (out * w).sum().into_scalar::<f32>() as f64
    };
    let input = Tensor::<3>::from_data(TensorData::new(x.clone(), [1, 3, 8]), &d).require_grad();
    let out = mha.forward(MhaInput::self_attn(input.clone())).context;
    let grads = (out * weights).sum().backward();
    let analytic: Vec<f32> = input
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let h = 1e-2f32;
    for i in 0..x.len() {
        let (mut up, mut down) = (x.clone(), x.clone());
        up[i] += h;
        down[i] -= h;
        let numeric = (loss_of(&up) - loss_of(&down)) / (2.0 * h as f64);
        let a = analytic[i] as f64;
        assert!(
            (a - numeric).abs() <= 1e-2 * a.abs().max(1.0),
            "d loss / d x[{i}]: autodiff {a}, finite difference {numeric}"
        );
    }
}

/// A small model with every modality on, images included (32 px frames).
fn small_config() -> Config {
    let mut c = Config::tiny();
    c.model.hidden = 32;
    c.model.use_images = true;
    c.model.image_size = 32;
    c.model.image_history = 2;
    c
}

#[test]
fn save_then_load_gives_identical_outputs() {
    let config = small_config();
    let d = cpu();
    d.seed(9);
    let net = SoccerDiffusion::new(&config.model, &d).valid();
    let trained = Trained {
        config: config.clone(),
        norm: Normalization::identity(config.model.orientation.dims()),
        net,
        state: ModelState::new(0),
        frozen: None,
    };
    let batch = soccerdata::model::synthetic_batch(&config, 3, true, 4);
    let before = trained.sample_batch(&batch, Some(4), 1, &d);
    let dir = scratch("model-save-load");
    trained.save(&dir).unwrap();
    let loaded = Trained::load(&dir, &d).unwrap();
    let after = loaded.sample_batch(&batch, Some(4), 1, &d);
    assert_eq!(before, after);
    // PyTorch layout: a linear weight is stored [out, in].
    let bytes = std::fs::read(dir.join("model.safetensors")).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + header_len]).unwrap();
    assert_eq!(
        header["traj_out.weight"]["shape"],
        serde_json::json!([JOINT_COUNT, 32])
    );
    assert!(header
        .get("images.backbone.layer2.0.downsample.bn.weight")
        .is_some());
    // A config that does not match the weights is refused, naming the file.
    let mut other = config.clone();
    other.model.hidden = 64;
    std::fs::write(
        dir.join("config.json"),
        serde_json::to_string(&other).unwrap(),
    )
    .unwrap();
    let err = Trained::load(&dir, &d).unwrap_err().to_string();
    assert!(err.contains("model.safetensors"), "{err}");
}

/// Three generated recordings of one robot walking and standing, with different rhythms,
/// imported without images.
fn generated_dataset(name: &str) -> PathBuf {
    let dir = scratch(name);
    let bags: Vec<Fixture> = (1..=3u64)
        .map(|seed| {
            let mut args = Fixture::new(dir.join(format!("walk{seed}.mcap")));
            args.duration = 30.0;
            args.walk_s = 2.0 + seed as f64;
            args.stand_s = 1.0 + 0.5 * seed as f64;
            args.images = soccerdata::synth::ImageKind::None;
            args.start_sec += seed * 1000;
            args
        })
        .collect();
    import_fixtures(&dir, &bags)
}

fn train_tiny(dataset: &Path, out: &Path, steps: usize) -> soccerdata::model::TrainReport {
    let mut config = Config::tiny();
    config.train.eval_every = steps;
    let opts = TrainOptions {
        max_steps: Some(steps),
        seed: 1,
        ..Default::default()
    };
    soccerdata::model::train(dataset, config, out, &opts).unwrap()
}

#[test]
fn tiny_learns_generated_walking_and_beats_a_zero_order_hold() {
    let ds = generated_dataset("model-learn");
    let out = ds.with_file_name("model");
    let report = train_tiny(&ds, &out, 600);
    let (first, last) = (
        report.first_validation.unwrap(),
        report.last_validation.unwrap(),
    );
    eprintln!(
        "validation noise-MSE {first:.4} -> {last:.4} after {} steps",
        report.steps
    );
    assert!(last < 0.3 * first, "validation noise-MSE {first} -> {last}");

    let trained = Trained::load(&out, &cpu()).unwrap();
    let split = soccerdata::model::split(&ds, &trained.config, trained.state.seed).unwrap();
    let score = soccerdata::model::score(
        &trained,
        &split.windows,
        &split.validation,
        128,
        None,
        &cpu(),
    )
    .unwrap();
    eprintln!(
        "DDIM-30 sample MSE {:.5} rad^2 vs zero-order hold {:.5} on {} held-out windows",
        score.sample_mse, score.hold_mse, score.windows
    );
    assert!(score.sample_mse < score.hold_mse, "{score:?}");
    for file in [
        "config.json",
        "normalization.json",
        "model.safetensors",
        "optimizer.bpk",
        "state.json",
        "loss.svg",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }

    // Resuming continues from the checkpoint's step instead of starting over.
    let mut config = Config::tiny();
    config.train.eval_every = 50;
    let opts = TrainOptions {
        max_steps: Some(650),
        seed: 1,
        resume: true,
        ..Default::default()
    };
    let resumed = soccerdata::model::train(&ds, config, &out, &opts).unwrap();
    assert_eq!(resumed.steps, 650);
    let state: ModelState =
        serde_json::from_str(&std::fs::read_to_string(out.join("state.json")).unwrap()).unwrap();
    assert_eq!(state.step, 650);
    assert!(state.losses.windows(2).all(|w| w[0].step < w[1].step));

    // The CLI samples a window of it, as JSON, in radians.
    let o = Command::new(env!("CARGO_BIN_EXE_soccerdata"))
        .arg("sample")
        .arg(&out)
        .arg(&ds)
        .args([
            "--recording",
            "0",
            "--index",
            "400",
            "--steps",
            "10",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["steps"], 10);
    assert_eq!(v["trajectory"].as_array().unwrap().len(), 10);
    assert_eq!(v["target"][0].as_array().unwrap().len(), JOINT_COUNT);
    let pi = std::f64::consts::PI;
    for row in v["trajectory"].as_array().unwrap() {
        for a in row.as_array().unwrap() {
            let a = a.as_f64().unwrap();
            assert!(a > -pi && a <= pi, "{a}");
        }
    }
}

/// A synthetic two-mode task: the same (zero) history, followed by `+a` or `-a` on every joint.
fn two_mode_batch(
    rng: &mut SplitMix,
    size: usize,
    config: &Config,
) -> (soccerdata::window::Batch, Vec<f32>) {
    let mut b = soccerdata::model::synthetic_batch(config, size, false, 0);
    b.joint_state.iter_mut().for_each(|v| *v = 0.0);
    b.joint_command_history.iter_mut().for_each(|v| *v = 0.0);
    b.orientation.iter_mut().for_each(|v| *v = 0.0);
    let signs: Vec<f32> = (0..size)
        .map(|_| if rng.below(2) == 0 { 1.0 } else { -1.0 })
        .collect();
    let per = config.model.target * JOINT_COUNT;
    for (w, s) in signs.iter().enumerate() {
        b.target[w * per..(w + 1) * per]
            .iter_mut()
            .for_each(|v| *v = s * MODE);
    }
    (b, signs)
}

const MODE: f32 = 1.0;

/// Fractions of samples nearer `+MODE` than the midpoint, nearer `-MODE`, and in between
/// (by the sample's mean over its steps and joints).
fn mode_fractions(samples: &[f32], per: usize) -> [f64; 3] {
    let mut counts = [0usize; 3];
    for s in samples.chunks(per) {
        let mean = s.iter().sum::<f32>() / per as f32;
        let k = if mean > MODE / 2.0 {
            0
        } else if mean < -MODE / 2.0 {
            1
        } else {
            2
        };
        counts[k] += 1;
    }
    let n = (samples.len() / per).max(1) as f64;
    counts.map(|c| c as f64 / n)
}

#[test]
fn diffusion_keeps_two_modes_where_regression_averages_them() {
    let config = Config::tiny();
    let d = cpu().autodiff();
    d.seed(1);
    let norm = Normalization::identity(config.model.orientation.dims());
    let schedule = NoiseSchedule::for_model(&config.model);
    let mut diffusion = SoccerDiffusion::new(&config.model, &d);
    let mut regression = SoccerDiffusion::new(&config.model, &d);
    let (mut opt_d, mut opt_r) = (AdamWConfig::new().init(), AdamWConfig::new().init());
    let mut rng = SplitMix(21);
    let f = config.model.target;
    for _ in 0..400 {
        let (b, _) = two_mode_batch(&mut rng, 64, &config);
        let loss = soccerdata::model::diffusion_loss(
            &diffusion, &norm, &schedule, &b, false, &mut rng, &d,
        );
        if std::env::var("DBG").is_ok() {
            eprintln!("diffusion loss {}", loss.clone().into_scalar::<f32>());
        }
        let g = GradientsParams::from_grads(loss.backward(), &diffusion);
        diffusion = opt_d.step(2e-3, diffusion, g);
        // The regression head: the same network asked for the future directly (MSE to it).
        let inputs = norm.inputs(&b, false, &d);
        let zeros = Tensor::<3>::zeros([b.size, f, JOINT_COUNT], &d);
        let pred = regression.forward(&inputs, zeros, &vec![0; b.size]);
        let loss = (pred - norm.target(&b, &d)).powi_scalar(2).mean();
        let g = GradientsParams::from_grads(loss.backward(), &regression);
        regression = opt_r.step(2e-3, regression, g);
    }
    let inner = cpu();
    let (b, _) = two_mode_batch(&mut rng, 200, &config);
    let inputs = norm.inputs(&b, false, &inner);
    let diffusion = diffusion.valid();
    let latents = diffusion.encode(&inputs);
    let noise = gaussian(&mut rng, [b.size, f, JOINT_COUNT], &inner);
    let sampled = host(ddim_from_latents(
        &diffusion,
        &schedule,
        latents.as_ref(),
        noise,
        30,
    ));
    let regression = regression.valid();
    let zeros = Tensor::<3>::zeros([b.size, f, JOINT_COUNT], &inner);
    let regressed = host(regression.forward(&inputs, zeros, &vec![0; b.size]));
    if std::env::var("DBG").is_ok() {
        for c in sampled.chunks(f * JOINT_COUNT).take(8) {
            let m = c.iter().sum::<f32>() / c.len() as f32;
            let sd = (c.iter().map(|v| (v - m).powi(2)).sum::<f32>() / c.len() as f32).sqrt();
            eprintln!("sample mean {m:.3} sd {sd:.3}");
        }
    }
    let fd = mode_fractions(&sampled, f * JOINT_COUNT);
    let fr = mode_fractions(&regressed, f * JOINT_COUNT);
    eprintln!(
        "diffusion: {:.2} near +a, {:.2} near -a, {:.2} neither",
        fd[0], fd[1], fd[2]
    );
    eprintln!(
        "regression: {:.2} near +a, {:.2} near -a, {:.2} neither",
        fr[0], fr[1], fr[2]
    );
    assert!(
        fd[0] > 0.25 && fd[1] > 0.25 && fd[2] < 0.1,
        "diffusion {fd:?}"
    );
    assert!(fr[2] > 0.9, "regression {fr:?}");
    let mean_abs = regressed.iter().map(|v| v.abs()).sum::<f32>() / regressed.len() as f32;
    assert!(
        mean_abs < 0.3,
        "regression should sit near the mean 0, |x| = {mean_abs}"
    );
}

/// A "pretrained" ResNet-18 of random weights drawn from `seed`, written to `file` as
/// torchvision names it (downsample.0 / downsample.1, norms as weight/bias, no prefix).
fn torchvision_resnet18(file: &Path, seed: u64) -> soccerdata::model::ResNet18 {
    use burn::store::{BurnToPyTorchAdapter, KeyRemapper, ModuleSnapshot, SafetensorsStore};
    let d = cpu();
    d.seed(seed);
    let source = soccerdata::model::ResNet18::new(&d);
    let mut store = SafetensorsStore::from_file(file)
        .with_to_adapter(BurnToPyTorchAdapter)
        .remap(
            KeyRemapper::from_patterns(vec![
                (r"\.downsample\.conv\.", ".downsample.0."),
                (r"\.downsample\.bn\.", ".downsample.1."),
            ])
            .unwrap(),
        );
    source.save_into(&mut store).unwrap();
    source
}

/// `image_backbone: frozen`: training refuses a dataset without features, or with
/// features of other weights; with the right ones it trains on them, and the engine's
/// feature of a stored frame is the one `embed` stored (the backbone unchanged by training).
#[test]
fn a_frozen_backbone_trains_on_the_features_the_engine_computes_live() {
    use soccerdata::model::{Backbone, Engine, FrozenBackbone, ImageBackbone};
    let dir = scratch("model-frozen");
    let mut bag = Fixture::new(dir.join("frozen.mcap"));
    bag.duration = 6.0;
    bag.camera_rate = 4.0;
    bag.images = soccerdata::synth::ImageKind::Jpeg;
    let ds = import_fixtures(&dir, &[bag]);
    let (ours, theirs) = (dir.join("ours.safetensors"), dir.join("theirs.safetensors"));
    torchvision_resnet18(&ours, 3);
    torchvision_resnet18(&theirs, 4);
    let mut config = Config::tiny();
    config.model.use_images = true;
    config.model.image_size = 224;
    config.model.image_history = 2;
    config.model.image_backbone = ImageBackbone::Frozen;
    config.train.eval_every = 2;
    let opts = TrainOptions {
        max_steps: Some(2),
        image_weights: Some(ours.clone()),
        ..Default::default()
    };
    let train = |config: &Config, opts: &TrainOptions| {
        soccerdata::model::train(&ds, config.clone(), &dir.join("model"), opts)
    };
    let refused = |e: soccerdata::model::ModelError, says: &str| {
        let e = e.to_string();
        assert!(e.contains(says), "{e}");
    };
    refused(train(&config, &opts).unwrap_err(), "soccerdata embed");
    let embed = |weights: &Path| {
        let backbone = FrozenBackbone::load(Backbone::Resnet18, weights).unwrap();
        soccerdata::model::embed(&ds, &backbone, 8, false, |_, _| {}).unwrap()
    };
    let made = embed(&theirs);
    refused(train(&config, &opts).unwrap_err(), &made.weights_sha256);
    let without = TrainOptions {
        image_weights: None,
        ..opts.clone()
    };
    refused(train(&config, &without).unwrap_err(), "--image-weights");
    let made = embed(&ours);
    // A window hands out the stored features of the frames it shows.
    let stored = {
        let dataset = soccerdata::store::Dataset::open(&ds).unwrap();
        soccerdata::store::embeddings::load(&dataset, 0)
            .unwrap()
            .unwrap()
    };
    let w: serde_json::Value = serde_json::from_str(&common::cli(&[
        "window",
        ds.to_str().unwrap(),
        "--recording",
        "0",
        "--index",
        "150",
        "--features",
        "--json",
    ]))
    .unwrap();
    let times = soccerdata::store::Dataset::open(&ds).unwrap().recordings()[0]
        .frame_times_ns
        .clone();
    let shown = w["image_times_ns"].as_array().unwrap();
    let features = w["features"].as_array().unwrap();
    assert_eq!(features.len(), shown.len());
    for (t, row) in shown.iter().zip(features) {
        let row: Vec<f32> = serde_json::from_value(row.clone()).unwrap();
        let want = match t.as_i64() {
            Some(t) => {
                let f = times.iter().position(|&s| s == t).unwrap();
                stored.features[f * stored.dims..(f + 1) * stored.dims].to_vec()
            }
            None => vec![0.0; stored.dims],
        };
        assert_eq!(row, want);
    }
    assert!(shown.iter().any(|t| t.is_i64()), "{w}");
    let mut insisting = config.clone();
    insisting.model.frozen_weights_sha256 = Some("0".repeat(64));
    refused(train(&insisting, &opts).unwrap_err(), &made.weights_sha256);
    train(&config, &opts).unwrap();
    let trained = Trained::load(&dir.join("model"), &cpu()).unwrap();
    assert_eq!(
        trained.config.model.frozen_weights_sha256.as_deref(),
        Some(made.weights_sha256.as_str())
    );
    let dataset = soccerdata::store::Dataset::open(&ds).unwrap();
    let mut engine = Engine::new(trained, None, 0);
    let times = &dataset.recordings()[0].frame_times_ns;
    assert!(times.len() >= 20, "{} frames", times.len());
    for f in [0, times.len() / 2, times.len() - 1] {
        assert!(engine.push_frame(&dataset.frame_rgb(0, f as u32).unwrap(), times[f]));
        let live = engine.frame_features().last().unwrap().to_vec();
        let want = &stored.features[f * stored.dims..(f + 1) * stored.dims];
        let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
        let worst = live
            .iter()
            .zip(want)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(worst <= 1e-6 * scale, "frame {f}: {worst} of {scale}");
    }
}

#[test]
fn imagenet_weights_in_torchvision_names_load_into_the_backbone() {
    use burn::store::{ModuleSnapshot, SafetensorsStore};
    let d = cpu();
    let config = small_config();
    let file = scratch("image-weights").join("resnet18.safetensors");
    let source = torchvision_resnet18(&file, 1);
    let mut net = SoccerDiffusion::new(&config.model, &d);
    let applied = soccerdata::model::load_image_weights(&mut net, &file).unwrap();
    assert!(applied >= 100, "{applied} tensors applied");
    let x = Tensor::<4>::from_data(
        TensorData::new(
            (0..2 * 3 * 32 * 32)
                .map(|i| (i % 17) as f32 / 17.0)
                .collect::<Vec<_>>(),
            [2, 3, 32, 32],
        ),
        &d,
    );
    let want: Vec<f32> = source
        .valid()
        .forward(x.clone())
        .into_data()
        .try_to_vec()
        .unwrap();
    let got: Vec<f32> = net
        .valid()
        .images
        .unwrap()
        .backbone
        .unwrap()
        .forward(x)
        .into_data()
        .try_to_vec()
        .unwrap();
    assert_eq!(want, got);
    // Weights without any ResNet tensor are refused with the file's name.
    let empty = scratch("image-weights-empty").join("other.safetensors");
    let mut store = SafetensorsStore::from_file(&empty);
    burn::nn::LinearConfig::new(2, 2)
        .init(&d)
        .save_into(&mut store)
        .unwrap();
    let err = soccerdata::model::load_image_weights(&mut net, &empty).unwrap_err();
    assert!(err.to_string().contains("other.safetensors"), "{err}");
}

#[test]
fn a_killed_run_resumes_exactly_where_it_stopped() {
    let ds = generated_dataset("model-resume");
    let dir = ds.parent().unwrap().to_path_buf();
    let config = dir.join("small.json");
    std::fs::write(
        &config,
        r#"{"base": "tiny", "model": {"hidden": 32, "dropout": 0.1}, "train": {"eval_every": 20, "ema": 0.9}}"#,
    )
    .unwrap();
    let train = |out: &Path, crash: Option<&str>, resume: bool| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_soccerdata"));
        c.arg("train").arg(&ds).arg("--config").arg(&config);
        c.args(["--max-steps", "40", "--seed", "4", "-o"]).arg(out);
        if resume {
            c.arg("--resume");
        }
        if let Some(at) = crash {
            c.env("SOCCERDATA_CRASH_AT", at);
        }
        c.output().unwrap().status
    };
    let straight = dir.join("straight");
    assert!(train(&straight, None, false).success());
    // Killed at step 27, after the checkpoint of step 20: that checkpoint is whole.
    let killed = dir.join("killed");
    assert!(!train(&killed, Some("train-step:27"), false).success());
    let state: ModelState =
        serde_json::from_str(&std::fs::read_to_string(killed.join("state.json")).unwrap()).unwrap();
    assert_eq!(state.step, 20);
    Trained::load(&killed, &cpu()).unwrap();
    assert!(train(&killed, None, true).success());
    // The EMA weights (what model.safetensors holds here) depend on every step's weights,
    // and those on AdamW's moments: equal only if batches, noise and optimizer state all
    // came back.
    let a = std::fs::read(straight.join("model.safetensors")).unwrap();
    let b = std::fs::read(killed.join("model.safetensors")).unwrap();
    assert!(
        a == b,
        "the resumed run ends with other weights than the straight one"
    );

    // A dataset whose recordings are not the model's is refused on resume, by name.
    let path = killed.join("state.json");
    let mut state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let moved = state["train_recordings"][0].as_str().unwrap().to_string();
    state["train_recordings"][0] = "renamed-recording".into();
    std::fs::write(&path, state.to_string()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_soccerdata"))
        .arg("train")
        .arg(&ds)
        .arg("--config")
        .arg(&config)
        .args(["--max-steps", "60", "--resume", "-o"])
        .arg(&killed)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("renamed-recording") && err.contains(&moved),
        "{err}"
    );
}

/// Does the model see? Recordings whose arm moves are announced only by a visual cue
/// (`Task::VisualCue`: a bright square left or right, the arms swing up or down 0.3 s later).
/// `tiny` with 32 px frames and the same `tiny` with images off train on the same windows
/// for the same steps. On the held-out windows where the cue decides the future (the arms
/// still in the history, moving in the recorded future) the model with images must sample
/// it clearly better, or the image path learns nothing.
#[test]
fn the_model_sees_a_visual_cue() {
    let dir = scratch("model-vision");
    let bags: Vec<Fixture> = (1..=3u64)
        .map(|seed| {
            let mut args = Fixture::new(dir.join(format!("cue{seed}.mcap")));
            args.duration = 30.0;
            args.task_seed = seed;
            args.task = soccerdata::synth::Task::VisualCue;
            args.images = soccerdata::synth::ImageKind::Jpeg;
            args.start_sec += seed * 1000;
            args
        })
        .collect();
    let ds = import_fixtures(&dir, &bags);
    let train = |images: bool| {
        let mut config = Config::tiny();
        config.model.use_images = images;
        config.model.image_size = 32;
        config.model.image_history = 1;
        config.train.eval_every = VISION_STEPS;
        let opts = TrainOptions {
            max_steps: Some(VISION_STEPS),
            seed: 2,
            ..Default::default()
        };
        let out = dir.join(if images { "seeing" } else { "blind" });
        soccerdata::model::train(&ds, config, &out, &opts).unwrap();
        Trained::load(&out, &cpu()).unwrap()
    };
    let (seeing, blind) = (train(true), train(false));
    let split = soccerdata::model::split(&ds, &seeing.config, seeing.state.seed).unwrap();
    // The windows where only the image can tell what comes.
    let h = seeing.config.model.history;
    let decided_by_the_cue: Vec<usize> = split
        .validation
        .iter()
        .copied()
        .filter(|&k| {
            let w = split.windows.get(k).unwrap();
            let last = &w.joint_command_history[(h - 1) * JOINT_COUNT..h * JOINT_COUNT];
            let arm = 3;
            let still = (h - 10..h)
                .all(|s| (w.joint_command_history[s * JOINT_COUNT + arm] - last[arm]).abs() < 1e-5);
            let end = w.target[w.target.len() - JOINT_COUNT + arm];
            still && (end - last[arm]).abs() > 0.1
        })
        .collect();
    let score = |m: &Trained| {
        soccerdata::model::score(m, &split.windows, &decided_by_the_cue, 64, None, &cpu()).unwrap()
    };
    let (s, b) = (score(&seeing), score(&blind));
    eprintln!(
        "visual cue, {} held-out windows the cue decides, sample MSE (rad^2): with images {:.5}, without {:.5} (hold {:.5})",
        s.windows, s.sample_mse, b.sample_mse, b.hold_mse
    );
    assert!(s.windows >= 20, "{s:?}");
    assert!(
        s.sample_mse < 0.5 * b.sample_mse,
        "with images {s:?}, without {b:?}"
    );
}

const VISION_STEPS: usize = 400;
