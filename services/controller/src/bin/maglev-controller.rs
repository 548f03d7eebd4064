//! `maglev-controller`: the 10 kHz controller service. Answers each sensor frame of
//! the plant with control currents computed by the thesis's PID controller. Usually
//! started by `maglev run`; any other program speaking the same iceoryx2 services
//! can take its place.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use maglev_controller::service::{ControllerOptions, run};
use maglev_runtime::Mode;

/// The maglev-rt controller service.
#[derive(Debug, Parser)]
#[command(name = "maglev-controller", version, about, long_about = None)]
struct Args {
    /// Run config file (TOML with [run], [controller], [rt.controller]).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// iceoryx2 namespace: services maglev/<NS>/{sensor,command,truth}.
    #[arg(long, value_name = "NS")]
    namespace: Option<String>,
    /// realtime or lockstep (changes only how the controller waits for frames).
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    mode: Option<String>,
    /// Make any refused real-time request fatal.
    #[arg(long)]
    require_rt: bool,
    /// Write the service's stats as JSON to this file at exit.
    #[arg(long, value_name = "PATH")]
    stats: Option<PathBuf>,
    /// Fault injection: abort (like a crash, no clean-up) after answering N frames.
    #[arg(long, value_name = "N", hide = true)]
    die_after_frames: Option<u64>,
    /// Write HdrHistogram interval logs (.hlog) and percentile distributions (.hgrm)
    /// of jitter and execution time into DIR.
    #[arg(long, value_name = "DIR")]
    hist_dir: Option<PathBuf>,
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
    let opts = ControllerOptions {
        config: a.config,
        namespace: a.namespace,
        mode: a.mode.as_deref().map(|m| {
            if m == "lockstep" {
                Mode::Lockstep
            } else {
                Mode::Realtime
            }
        }),
        require_rt: a.require_rt,
        stats: a.stats,
        die_after_frames: a.die_after_frames,
        hist_dir: a.hist_dir,
    };
    match run(&opts) {
        Ok(s) => {
            eprintln!(
                "maglev-controller: {} frames, {} late, exec p99 {} ns",
                s.ticks, s.deadline_misses, s.exec_ns.p99
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("maglev-controller: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
