//! `maglev-plant`: the plant integrator service. Simulates the self-bearing cone
//! machine, publishes sensor frames and ground truth over iceoryx2 and applies the
//! commands of whichever controller answers. Usually started by `maglev run`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use maglev_plant::service::{PlantOptions, require_file, run};
use maglev_runtime::Mode;

/// The maglev-rt plant integrator service.
#[derive(Debug, Parser)]
#[command(name = "maglev-plant", version, about, long_about = None)]
struct Args {
    /// Run config file (TOML with [run], [plant], [rt.plant]); defaults apply without.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// iceoryx2 namespace: services maglev/<NS>/{sensor,command,truth}.
    #[arg(long, value_name = "NS")]
    namespace: Option<String>,
    /// Control ticks to run (100 µs each at the default 10 kHz).
    #[arg(long)]
    ticks: Option<u64>,
    /// realtime (plant is the clock master) or lockstep (waits for each command).
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    mode: Option<String>,
    /// Seed of every random source.
    #[arg(long)]
    seed: Option<u64>,
    /// Make any refused real-time request (affinity, SCHED_FIFO, mlockall) fatal.
    #[arg(long)]
    require_rt: bool,
    /// Write the service's stats as JSON to this file at exit.
    #[arg(long, value_name = "PATH")]
    stats: Option<PathBuf>,
    /// Sensor subscribers (controller, logger) to wait for before starting the clock.
    #[arg(long, default_value_t = 1)]
    wait_for_subscribers: usize,
    /// Write HdrHistogram interval logs (.hlog) and percentile distributions (.hgrm)
    /// of jitter, execution time and sensor→command latency into DIR.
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
    if let Some(c) = &a.config
        && let Err(e) = require_file(c)
    {
        eprintln!("maglev-plant: error: {e:#}");
        return ExitCode::from(2);
    }
    let opts = PlantOptions {
        config: a.config,
        namespace: a.namespace,
        ticks: a.ticks,
        mode: a.mode.as_deref().map(|m| {
            if m == "lockstep" {
                Mode::Lockstep
            } else {
                Mode::Realtime
            }
        }),
        seed: a.seed,
        require_rt: a.require_rt,
        stats: a.stats,
        wait_for_subscribers: a.wait_for_subscribers,
        hist_dir: a.hist_dir,
    };
    match run(&opts) {
        Ok(s) => {
            eprintln!(
                "maglev-plant: {} ticks, {} deadline misses, jitter p99 {} ns",
                s.ticks, s.deadline_misses, s.period_jitter_ns.p99
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("maglev-plant: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
