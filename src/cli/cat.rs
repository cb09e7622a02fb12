//! `soccerdata cat`: every message decoded, in file order.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use soccerdata::bag::{BytesAs, Filter, Flow};

#[derive(clap::Args)]
pub struct Args {
    bag: PathBuf,
    #[arg(long)]
    topic: Vec<String>,
    #[arg(long)]
    limit: Option<u64>,
    /// One JSON object a line (topic, schema, log_time, publish_time, sequence, msg);
    /// without it, one line a message: log time, topic, then the message as JSON.
    #[arg(long)]
    json: bool,
    /// How uint8[] payloads are printed.
    #[arg(long, value_enum, default_value_t = BytesArg::Digest)]
    bytes: BytesArg,
    #[arg(long = "msg-path")]
    msg_path: Vec<PathBuf>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum BytesArg {
    /// `{"len", "sha256"}`
    Digest,
    Base64,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let path = &args.bag;
    let bag = super::open_bag(path, args.msg_path)?;
    for t in &args.topic {
        match bag.topic(t) {
            None => anyhow::bail!("{}: no topic {t}", path.display()),
            Some(topic) => {
                if let Err(why) = &topic.decoder {
                    anyhow::bail!(
                        "{}: topic {t} ({}) cannot be decoded: {why}",
                        path.display(),
                        topic.type_name
                    );
                }
            }
        }
    }
    let filter = Filter {
        topics: (!args.topic.is_empty()).then_some(args.topic),
        ..Filter::default()
    };
    let bytes = match args.bytes {
        BytesArg::Digest => BytesAs::Digest,
        BytesArg::Base64 => BytesAs::Base64,
    };
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut n = 0u64;
    bag.read(&filter, |msg| -> Result<Flow> {
        if args.limit.is_some_and(|l| n >= l) {
            return Ok(Flow::Stop);
        }
        let value = msg.decode()?.to_json(bytes);
        if args.json {
            let line = serde_json::json!({
                "topic": msg.topic.name,
                "schema": msg.topic.type_name,
                "log_time": msg.log_time,
                "publish_time": msg.publish_time,
                "sequence": msg.sequence,
                "msg": value,
            });
            serde_json::to_writer(&mut out, &line)?;
        } else {
            let t = msg.log_time;
            write!(
                out,
                "{}.{:09} {} ",
                t / 1_000_000_000,
                t % 1_000_000_000,
                msg.topic.name
            )?;
            serde_json::to_writer(&mut out, &value)?;
        }
        out.write_all(b"\n")?;
        n += 1;
        Ok(Flow::Continue)
    })?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}
