//! `soccerdata config`: a preset or config file, resolved (every field filled in from its base).

use std::fmt;
use std::process::ExitCode;

use anyhow::{Context, Result};
use burn::module::Module;
use soccerdata::model::{cpu, Config, SoccerDiffusion};

#[derive(clap::Args)]
pub struct Args {
    /// A preset (tiny, default, paper, sd-default, sd-larger) or a JSON config file.
    name: String,
    /// The resolved config in the shape of a config file (what `train --config` reads);
    /// without it, a summary of the network it builds.
    #[arg(long)]
    json: bool,
}

/// The network a config builds, in the terms its cost depends on.
struct Summary {
    name: String,
    config: Config,
    parameters: usize,
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let m = &self.config.model;
        let t = &self.config.train;
        writeln!(f, "{}: {} parameters", self.name, self.parameters)?;
        writeln!(
            f,
            "  width {}, feed-forward {}, heads {} ({} over frames), dropout {}",
            m.hidden,
            m.hidden * m.ff_mult,
            m.heads,
            m.image_heads(),
            m.dropout
        )?;
        let on = |b: bool| if b { "" } else { " (off)" };
        writeln!(
            f,
            "  history {} ticks in patches of {} ({} tokens), encoder layers: joints {}{}, commands {}{}, orientation {}{} ({:?})",
            m.history,
            m.patch,
            m.history / m.patch,
            m.joint_layers,
            on(m.use_joints),
            m.command_layers,
            on(m.use_commands),
            m.rotation_layers,
            on(m.use_rotation),
            m.orientation
        )?;
        let backbone = match (m.frozen(), m.frame_channels) {
            (true, _) => format!(
                "frozen {} (features stored by `soccerdata embed`)",
                m.frozen_backbone.name()
            ),
            (false, None) => "ResNet-18 with average pool".to_string(),
            (false, Some(c)) => format!("ResNet-18 with 1x1 conv to {c} channels"),
        };
        writeln!(
            f,
            "  images{}: {} frames of {} px, {backbone} ({} features), encoder layers over frames: {}",
            on(m.use_images),
            m.image_history,
            m.image_size,
            m.frame_features(),
            m.image_layers
        )?;
        writeln!(
            f,
            "  decoder {} layers, target {} ticks, {:?} prediction, {:?} weighting, DDPM {} steps, DDIM {}",
            m.decoder_layers, m.target, m.prediction, m.weighting, m.diffusion_steps, m.sample_steps
        )?;
        write!(
            f,
            "  training: batch {}, lr {}, warm-up {}, {}, EMA {}",
            t.batch_size,
            t.lr,
            t.warmup_steps,
            match t.epochs {
                Some(e) => format!("{e} epochs"),
                None => format!("{} steps", t.max_steps),
            },
            t.ema.map_or("off".to_string(), |e| e.to_string())
        )
    }
}

pub fn run(args: Args) -> Result<ExitCode> {
    let config = Config::resolve(&args.name).with_context(|| format!("config {}", args.name))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&config)?);
        return Ok(ExitCode::SUCCESS);
    }
    let parameters = SoccerDiffusion::new(&config.model, &cpu()).num_params();
    println!(
        "{}",
        Summary {
            name: args.name,
            config,
            parameters,
        }
    );
    Ok(ExitCode::SUCCESS)
}
