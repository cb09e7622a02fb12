//! The `soccerdata` command line: sets up the process and hands the parsed command to
//! [`cli::run`]; each command lives in its own module under `src/cli/`.

mod cli;

use std::process::ExitCode;

use clap::Parser;

/// The system allocator; training has it back large blocks with huge pages
/// (`soccerdata::huge_pages`).
#[global_allocator]
static ALLOCATOR: soccerdata::huge_pages::HugePages = soccerdata::huge_pages::HugePages;

fn main() -> ExitCode {
    // Die quietly on a closed pipe (`soccerdata cat ... | head`), like other Unix tools.
    // SAFETY: restoring the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    // Usage errors exit 1 (clap's own default is 2, which our contract gives to partial imports).
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 1 } else { 0 });
        }
    };
    match cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes, each said once (our errors already quote their source).
fn chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}
