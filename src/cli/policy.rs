//! The arguments of the commands that run a trained policy on a robot's inputs (`replay`
//! over a bag, `drive` live): the model, the robot's profile and how to sample.

use std::path::PathBuf;

use anyhow::Result;
use soccerdata::import::ImportProfile;

#[derive(clap::Args)]
pub struct PolicyArgs {
    /// The model directory (`train` or `distill` output).
    pub model: PathBuf,
    /// The robot's import profile: a shipped one (bit-bots, generic-ros2) or a profile
    /// .toml file (its topics and joint names).
    #[arg(long)]
    pub profile: String,
    /// DDIM steps for a teacher (a distilled model always uses one).
    #[arg(long)]
    pub steps: Option<usize>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Directories of .msg files for types the bag or the robot uses beyond the built-in ones.
    #[arg(long = "msg-path")]
    pub msg_path: Vec<PathBuf>,
}

impl PolicyArgs {
    pub fn profile(&self) -> Result<ImportProfile> {
        Ok(ImportProfile::load(&self.profile)?)
    }
}
