//! `soccerdata info`: what a bag holds.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

#[derive(clap::Args)]
pub struct Args {
    /// An .mcap file, a .db3 file or a rosbag2 directory.
    bag: PathBuf,
    #[arg(long)]
    json: bool,
    /// Directories of .msg files for bags that carry no definitions (.db3).
    #[arg(long = "msg-path")]
    msg_path: Vec<PathBuf>,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let bag = super::open_bag(&args.bag, args.msg_path)?;
    let (start, end) = bag.time_range().unwrap_or((0, 0));
    let seconds = (end.saturating_sub(start)) as f64 / 1e9;
    // Over the bag's span; a topic sent once has none (it may be latched, or a one-off).
    let rate = |count: u64| (count >= 2 && seconds > 0.0).then(|| count as f64 / seconds);
    let messages = bag.topics().iter().map(|t| t.count).sum::<u64>();
    if args.json {
        let topics: Vec<_> = bag
            .topics()
            .iter()
            .map(|t| {
                serde_json::json!({
                    "topic": t.name,
                    "type": t.type_name,
                    "count": t.count,
                    "rate_hz": rate(t.count),
                    "latched": t.latched,
                    "decodable": t.decoder.is_ok(),
                })
            })
            .collect();
        let out = serde_json::json!({
            "path": bag.path(),
            "files": bag.files(),
            "size_bytes": bag.size(),
            "compression": bag.compression(),
            "start_ns": bag.time_range().map(|r| r.0),
            "end_ns": bag.time_range().map(|r| r.1),
            "duration_s": seconds,
            "messages": messages,
            "topics": topics,
            "warnings": bag.warnings(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(ExitCode::SUCCESS);
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "path:        {}", bag.path().display())?;
    for f in bag.files() {
        writeln!(out, "file:        {}", f.display())?;
    }
    writeln!(out, "size:        {:.1} MB", bag.size() as f64 / 1e6)?;
    writeln!(out, "compression: {}", bag.compression().join(", "))?;
    writeln!(out, "start:       {start} ns")?;
    writeln!(out, "end:         {end} ns")?;
    writeln!(out, "duration:    {seconds:.3} s")?;
    writeln!(out, "messages:    {messages}")?;
    writeln!(out, "topics:")?;
    let width = bag.topics().iter().map(|t| t.name.len()).max().unwrap_or(0);
    for t in bag.topics() {
        let mut notes = String::new();
        if t.latched {
            notes.push_str("  (latched)");
        }
        if t.decoder.is_err() {
            notes.push_str("  (not decodable)");
        }
        let rate = match rate(t.count) {
            Some(hz) => format!("{hz:>8.1} Hz"),
            None => format!("{:>11}", if t.count == 1 { "once" } else { "-" }),
        };
        writeln!(
            out,
            "  {:width$}  {:>8} msgs  {rate}  {}{notes}",
            t.name, t.count, t.type_name
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
