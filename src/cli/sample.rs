//! `soccerdata sample`: a sampled trajectory for one window, next to the recorded target.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use soccerdata::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use soccerdata::model::{cpu, modes, Trained};
use soccerdata::model::{mse, wrap_angle};
use soccerdata::window::Windows;

use super::rows;

#[derive(clap::Args)]
pub struct Args {
    model: PathBuf,
    dataset: PathBuf,
    #[arg(long)]
    recording: String,
    /// Window index, as `window --index` at its default stride 1: the tick of "now" (still
    /// windows are kept).
    #[arg(long)]
    index: usize,
    /// DDIM steps (default: the model's; a distilled model always uses one).
    #[arg(long)]
    steps: Option<usize>,
    /// DDIM's stochasticity (default: the model's `sample_eta`, 0 = deterministic; 1 adds
    /// the DDPM posterior's noise at every step). A distilled model has none.
    #[arg(long)]
    eta: Option<f64>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Draw this many samples of the window, each from its own noise, and report how
    /// they group into modes (`samples` and `modes` in the JSON).
    #[arg(long, default_value_t = 1)]
    samples: usize,
    /// One JSON object (trajectory, target, steps, mse, samples, modes); without it, a
    /// summary.
    #[arg(long)]
    json: bool,
    /// Also draw, per joint, the history, the recorded future and every sample over it.
    #[arg(long)]
    png: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let device = cpu();
    let mut trained = Trained::load(&args.model, &device)
        .with_context(|| format!("loading model {}", args.model.display()))?;
    if let Some(eta) = args.eta {
        trained.config.model.sample_eta = eta;
    }
    let ds = Arc::new(super::open_dataset(&args.dataset)?);
    let r = super::find_recording(&ds, &args.recording)?;
    let mut spec = trained.config.window_spec();
    spec.stride = 1;
    spec.skip_still = false;
    let windows = Windows::new(ds.clone(), spec.clone())?;
    let w = windows.window(r, args.index)?;
    let drawn = trained.samples_of(&w, args.samples, args.steps, args.seed, &device);
    let per = trained.config.model.target * JOINT_COUNT;
    let trajectory = drawn[..per.min(drawn.len())].to_vec();
    let target: Vec<f32> = w.target.iter().map(|&a| wrap_angle(a)).collect();
    let error = mse(&trajectory, &target);
    let steps = trained.steps_for(args.steps);
    let grouped = (args.samples > 1).then(|| modes(&drawn, per));
    if args.json {
        let mut out = serde_json::json!({
            "recording": ds.recordings()[r].meta.name,
            "index": args.index,
            "tick_time_ns": w.tick_time_ns,
            "steps": steps,
            "joint_names": CANONICAL_JOINTS,
            "trajectory": rows(&trajectory, JOINT_COUNT),
            "target": rows(&target, JOINT_COUNT),
            "mse": error,
        });
        if let Some(modes) = &grouped {
            out["samples"] = drawn.chunks(per).map(|s| rows(s, JOINT_COUNT)).collect();
            out["modes"] = serde_json::to_value(modes)?;
        }
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{} tick {}: {} x {JOINT_COUNT} trajectory in {steps} steps, mse {error:.5} rad^2 against the recorded target",
            ds.recordings()[r].meta.name,
            args.index,
            trained.config.model.target
        );
    }
    if let Some(modes) = &grouped {
        eprintln!("{} samples: {modes}", args.samples);
    }
    if let Some(png) = args.png {
        let kind = match trained.state.distilled {
            true => "one step of the distilled model".to_string(),
            false => format!("DDIM, {steps} steps"),
        };
        let title = format!(
            "{}, window {}: {} sample{} ({kind}), mse {error:.5} rad^2 for the first",
            ds.recordings()[r].meta.name,
            args.index,
            args.samples,
            if args.samples == 1 { "" } else { "s" },
        );
        soccerdata::picture::sample_picture(&w, &spec, &drawn, trained.state.distilled, &title)?
            .image
            .save(&png)
            .with_context(|| format!("writing {}", png.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
