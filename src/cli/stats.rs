//! `soccerdata stats`: the paper's Table 1 for a dataset.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

#[derive(clap::Args)]
pub struct Args {
    dataset: PathBuf,
    #[arg(long)]
    json: bool,
    /// Also write a self-contained HTML report with plots.
    #[arg(long)]
    html: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let ds = super::open_dataset(&args.dataset)?;
    let stats = soccerdata::tools::stats(&ds);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&stats)?);
    } else {
        print!("{}", stats.dataset.text("dataset"));
        for (k, t) in &stats.by_team {
            print!("{}", t.text(&format!("team {k}")));
        }
        for (k, t) in &stats.by_event {
            print!("{}", t.text(&format!("event {k}")));
        }
        for r in &stats.recordings {
            println!(
                "  {}: {:.2} min, {} frames ({:.1}/s, {:.1}% of ticks with a frame <= {} ms old, longest gap {:.2} s), {:.1}% still",
                r.name,
                r.minutes,
                r.samples.image,
                r.frames.per_second,
                100.0 * r.frames.fresh_share,
                soccerdata::tools::FRESH_NS / 1_000_000,
                r.frames.longest_gap_s,
                100.0 * r.still_share
            );
        }
    }
    if let Some(path) = args.html {
        let page = soccerdata::tools::html_report(&ds, &stats);
        soccerdata::store::write_atomic(&path, page.as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
