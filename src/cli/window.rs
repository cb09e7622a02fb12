//! `soccerdata window`: one training window, as the model would see it.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use soccerdata::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use soccerdata::recording::TICK_HZ;
use soccerdata::window::{OrientationRep, Padding, WindowSpec, Windows};

use super::rows;

#[derive(clap::Args)]
pub struct Args {
    dataset: PathBuf,
    /// Recording name (or its position in the dataset).
    #[arg(long)]
    recording: String,
    /// Window index (the tick of "now" is index x stride).
    #[arg(long)]
    index: usize,
    /// The whole window as one JSON object; without it, a summary.
    #[arg(long)]
    json: bool,
    /// Also draw the window: its frames with their times, roll and pitch, the game state,
    /// and per joint the history and the target on one time axis.
    #[arg(long)]
    png: Option<PathBuf>,
    #[arg(long, default_value_t = 100)]
    history: usize,
    #[arg(long, default_value_t = 10)]
    target: usize,
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// zeros or edge.
    #[arg(long, default_value = "zeros")]
    padding: Padding,
    /// quaternion, axis-angle, roll-pitch or five-d.
    #[arg(long, default_value = "quaternion")]
    orientation: OrientationRep,
    /// Each shown frame's stored features (`soccerdata embed`) too: `features` in the JSON.
    #[arg(long)]
    features: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let spec = WindowSpec {
        history: args.history,
        target: args.target,
        stride: args.stride,
        padding: args.padding,
        orientation: args.orientation,
        images: false,
        features: args.features,
        ..Default::default()
    };
    let ds = Arc::new(super::open_dataset(&args.dataset)?);
    let r = super::find_recording(&ds, &args.recording)?;
    let windows = Windows::new(ds.clone(), spec.clone())?;
    let tick = args.index * spec.stride;
    let w = windows.window(r, tick)?;
    let name = &ds.recordings()[r].meta.name;
    if args.json {
        let mut out = serde_json::json!({
            "recording": name,
            "index": args.index,
            "tick": tick,
            "tick_time_ns": w.tick_time_ns,
            "joint_names": CANONICAL_JOINTS,
            "joint_state": rows(&w.joint_state, JOINT_COUNT),
            "joint_command_history": rows(&w.joint_command_history, JOINT_COUNT),
            "rotation": rows(&w.orientation, spec.orientation.dims()),
            "game_state": w.game_state.as_str(),
            "image_times_ns": w.image_times_ns,
            "target": rows(&w.target, JOINT_COUNT),
            "pad": w.pad,
        });
        if spec.features {
            out["features"] = serde_json::json!(rows(&w.features, windows.feature_dims().max(1)));
        }
        println!("{}", serde_json::to_string(&out)?);
    } else {
        let padded = w.pad.iter().filter(|p| **p).count();
        println!(
            "{name} window {} (tick {tick}, {} ns): {} history steps ({padded} padded), \
             {} target steps, {} frames{}, game state {}",
            args.index,
            w.tick_time_ns,
            spec.history,
            spec.target,
            w.image_times_ns.len(),
            match spec.features {
                true => format!(" ({} features each)", windows.feature_dims()),
                false => String::new(),
            },
            w.game_state.as_str()
        );
    }
    if let Some(png) = args.png {
        // Drawn with roll and pitch, whatever form the JSON carries; a row of frames only
        // where the recording has frames.
        let spec = WindowSpec {
            orientation: OrientationRep::RollPitch,
            images: !ds.recordings()[r].frame_times_ns.is_empty(),
            ..spec
        };
        let w = Windows::new(ds.clone(), spec.clone())?.window(r, tick)?;
        let title = format!(
            "{name}, window {} (tick {tick}, {:.2} s into the recording)",
            args.index,
            tick as f64 / TICK_HZ
        );
        soccerdata::picture::window_picture(&w, &spec, &title)?
            .image
            .save(&png)
            .with_context(|| format!("writing {}", png.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
