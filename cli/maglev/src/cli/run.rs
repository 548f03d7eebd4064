//! `maglev run`: plant, controller and logger as separate processes over
//! iceoryx2 (`maglev_harness::launcher`), then the summary and the exit status.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

/// `maglev run …`
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Run configuration (TOML: scenario, duration_s, [run], [plant], [controller],
    /// [rt.plant|controller|logger]). Default: deploy/default.toml if found, else
    /// built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Simulated length of the run: seconds, or a number with a unit (250ms, 20s,
    /// 5min, 1h); at most 10 days.
    #[arg(long, value_name = "DURATION", conflicts_with = "ticks", value_parser = maglev_runtime::config::parse_duration_s)]
    pub duration: Option<f64>,
    /// Length of the run in control ticks (100 µs each at 10 kHz).
    #[arg(long)]
    pub ticks: Option<u64>,
    /// realtime: the plant is the clock master, 10 kHz on absolute deadlines.
    /// lockstep: the plant waits for each command; bit-exact, as fast as possible.
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    pub mode: Option<String>,
    /// Output folder (default: runs/<unix-time>-<mode>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of every random source.
    #[arg(long)]
    pub seed: Option<u64>,
    /// iceoryx2 namespace (default: unique per run).
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// Replace the built-in controller by this shell command (see
    /// docs/controllers.md). It starts on the [rt.controller] core and scheduling of
    /// the mode, with MAGLEV_CONFIG, MAGLEV_NAMESPACE, MAGLEV_MODE, MAGLEV_STATS,
    /// MAGLEV_HIST_DIR, MAGLEV_MACHINE and MAGLEV_NONCE in its environment; it must
    /// announce itself on maglev/<NS>/handshake with that nonce, then answer each
    /// SensorFrame on maglev/<NS>/sensor with an ActuatorCommand on
    /// maglev/<NS>/command.
    #[arg(long, value_name = "CMD")]
    pub controller_cmd: Option<String>,
    /// Run this program (`builtin` or a shell command) as a shadow of the active
    /// controller: it gets every frame and answers, its commands are compared
    /// with the applied ones (report: "Controllers side by side"), never applied.
    /// Repeatable; named shadow, shadow-2, … (docs/controllers.md, "Roles").
    #[arg(long, value_name = "CMD")]
    pub shadow_cmd: Vec<String>,
    /// Run this program (`builtin` or a shell command) as the fallback: a shadow
    /// whose answer the plant applies in the same tick when the active controller
    /// has none (missed, invalid, or gone); `[run] fallback_policy` says whether
    /// the active one's answers are applied again once it answers (`return`, the
    /// default) or not (`switch`).
    #[arg(long, value_name = "CMD")]
    pub fallback: Option<String>,
    /// Make any refused real-time request (affinity, SCHED_FIFO, mlockall) fatal.
    #[arg(long)]
    pub require_rt: bool,
    /// Grace period between SIGINT and SIGKILL when stopping the services, ms.
    #[arg(long, default_value_t = 3000)]
    pub grace_ms: u64,
    /// Print report.json instead of the human summary.
    #[arg(long)]
    pub json: bool,
    /// Run without the logger (no recording): to measure the logger's effect on the
    /// plant's timing.
    #[arg(long)]
    pub no_logger: bool,
    /// Run the controller as on another host: in its own iceoryx2 domain
    /// (MAGLEV_IOX_DOMAIN=z<pid>), its streams carried by two `maglev bridge`
    /// processes over Zenoh TCP on localhost. The bridges' configs
    /// (bridge-plant.toml, bridge-remote.toml) and the controller's own files
    /// (remote/) land in the run folder; the report takes the controller's row from
    /// its bridged statistics and events.
    #[arg(long)]
    pub via_zenoh: bool,
    /// Serve a live view of the run for Foxglove (WebSocket, JSON channels with
    /// schemas: /maglev/truth, /maglev/command, /maglev/latency, /maglev/stats) on
    /// ADDR (default 127.0.0.1:8765), decimated to --live-rate-hz; in Foxglove:
    /// "Open connection", ws://ADDR. Port 0: the system chooses; the address
    /// served is printed and written to live.url in the run folder. An address
    /// that cannot be listened on is refused before the run starts. Served by a
    /// `maglev bridge` process (bridge-live.toml in the run folder; with
    /// --via-zenoh, by the plant side's).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<String>,
    /// Messages per second per live-view channel, 1 to 1000.
    #[arg(long, value_name = "HZ", default_value_t = 100.0, requires = "live")]
    pub live_rate_hz: f64,
}

/// Runs `maglev run`; its exit status is the report's.
pub fn run(a: &RunArgs, out: &mut dyn Write) -> Result<u8> {
    let req = maglev_harness::launcher::RunRequest {
        config: maglev_sim::run::ConfigRequest {
            file: a.config.clone(),
            duration_s: a.duration,
            ticks: a.ticks,
            mode: a.mode.as_deref().map(|m| {
                if m == "lockstep" {
                    maglev_runtime::Mode::Lockstep
                } else {
                    maglev_runtime::Mode::Realtime
                }
            }),
            seed: a.seed,
            namespace: a.namespace.clone(),
            require_rt: a.require_rt,
            controller_cmd: a.controller_cmd.clone(),
            shadow_cmds: a.shadow_cmd.clone(),
            fallback: a.fallback.clone(),
        },
        out: a.out.clone(),
        controller_cmd: a.controller_cmd.clone(),
        grace_ms: a.grace_ms,
        quiet: a.json,
        no_logger: a.no_logger,
        via_zenoh: a.via_zenoh,
        live: a.live.as_ref().map(|l| maglev_bridge::live::LiveConfig {
            enabled: true,
            listen: l.clone(),
            rate_hz: a.live_rate_hz,
            url_file: None,
        }),
    };
    let (dir, report) = maglev_harness::launcher::run(&req)?;
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        report.print_summary(&dir, out)?;
    }
    report.print_exit_status(&dir, a.no_logger, out)
}
