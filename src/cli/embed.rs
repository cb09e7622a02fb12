//! `soccerdata embed`: every stored frame through a frozen backbone once, the features
//! stored beside the frames.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use soccerdata::model::{embed, Backbone, FrozenBackbone};

#[derive(clap::Args)]
pub struct Args {
    /// A Parquet dataset directory or an SQLite file.
    dataset: PathBuf,
    /// `resnet18` (torchvision's state dict names: 512 pooled features) or `dinov2-s14`
    /// (Hugging Face `facebook/dinov2-small`'s `Dinov2Model` names: the 384-float CLS
    /// token).
    #[arg(long)]
    backbone: Backbone,
    /// The backbone's weights, a safetensors file, e.g. torchvision's ImageNet ResNet-18:
    /// `safetensors.torch.save_file(torchvision.models.resnet18(weights="DEFAULT").state_dict(), "resnet18.safetensors")`,
    /// or `model.safetensors` of `facebook/dinov2-small` from the Hugging Face hub.
    /// Nothing is downloaded.
    #[arg(long)]
    weights: PathBuf,
    /// Frames decoded and encoded at a time (ResNet-18: side by side on the cores;
    /// DINOv2: as one batch).
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Overwrite frame features that soccerdata did not make (SoccerDiffusion's own
    /// `Image.embedding`); without it they are an error.
    #[arg(long)]
    replace: bool,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let backbone = FrozenBackbone::load(args.backbone, &args.weights)
        .with_context(|| format!("loading the {} weights", args.backbone.name()))?;
    let bar = soccerdata::model::progress(true, 0, "embed", "frames");
    let report = embed(
        &args.dataset,
        &backbone,
        args.batch,
        args.replace,
        |done, total| {
            bar.set_length(total);
            bar.set_position(done);
        },
    )
    .with_context(|| format!("embedding the frames of {}", args.dataset.display()))?;
    bar.finish_and_clear();
    super::report(args.json, &report)
}
