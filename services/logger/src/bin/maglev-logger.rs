//! `maglev-logger`: the logging service. Records the sensor, command and truth
//! streams of a namespace without ever blocking their publishers. Usually started by
//! `maglev run`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use maglev_logger::{LoggerOptions, run};

/// The maglev-rt logging service.
#[derive(Debug, Parser)]
#[command(name = "maglev-logger", version, about, long_about = None)]
struct Args {
    /// Run config file (TOML with [run], [rt.logger]).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// iceoryx2 namespace: services maglev/<NS>/{sensor,command,truth}.
    #[arg(long, value_name = "NS")]
    namespace: Option<String>,
    /// Folder for run.mcap and the histogram logs.
    #[arg(long, value_name = "DIR", default_value = ".")]
    out: PathBuf,
    /// Write the service's stats as JSON to this file at exit.
    #[arg(long, value_name = "PATH")]
    stats: Option<PathBuf>,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let a = Args::parse();
    let opts = LoggerOptions {
        config: a.config,
        namespace: a.namespace,
        out: a.out,
        stats: a.stats,
    };
    match run(&opts) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("maglev-logger: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
