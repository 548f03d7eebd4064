//! The `maglev` command line: the subcommands (clap) and [`run`], which `main`
//! calls. One file per subcommand: [`model`], [`simulate`] (and `scenarios`),
//! [`run`], [`report`], [`replay`], [`ctl`], [`ipc`], [`contract`], and [`services`] for
//! the four services `maglev run` starts; `soak`'s arguments live with the soak
//! (`maglev_harness::soak`). Each parses nothing itself and calls the library
//! crates.

mod contract;
mod ctl;
mod ipc;
mod model;
mod new;
mod replay;
mod report;
mod run;
mod services;
mod simulate;

use std::io::Write;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// maglev-rt: a real-time control testbed for the self-bearing cone-shaped
/// Lorentz-type flywheel machine.
#[derive(Debug, Parser)]
#[command(name = "maglev", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Inspect the machine model.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Run a scenario's closed loop in one process, faster than real time and
    /// bit-exact for a seed.
    Simulate(simulate::SimulateArgs),
    /// List the built-in scenarios.
    Scenarios,
    /// Run the plant, the controller and the logger as separate processes over
    /// iceoryx2, pinned and timed, and write DIR/report.json. With no arguments: the
    /// dynamic-environment scenario for 5 s in realtime mode (deploy/default.toml).
    #[command(
        after_help = "Exit status: 0 every service exited cleanly and the rotor stayed within its limits; \
1 the run completed but the rotor went beyond a limit (NOT STABLE); \
2 a service failed (did not start, could not connect, crashed or exited with an error), or the run could not be set up; \
3 faults occurred and were recovered: the controller failed, was restarted ([run] controller_restart = \"on-failure\") and the rotor re-levitated after every failure, and every service exited cleanly at the end."
    )]
    Run(run::RunArgs),
    /// Regenerate report.json, report.md and the figures of a run folder from its
    /// run.mcap and HdrHistogram logs (a run without run.mcap, --no-logger: report.md
    /// and latency figures from its report.json and HdrHistogram logs). Only the
    /// run's own publishers are used; others are counted as foreign samples.
    #[command(
        after_help = "Exit status: 0 the report was made from a complete recording; 4 run.mcap is damaged (a chunk's checksum does not match) or truncated: the report is of what could be read."
    )]
    Report(report::ReportArgs),
    /// Replay a recording's sensor frames through a controller (the built-in in
    /// this process by default, or a controller process), in the order the
    /// recorded controller answered them, and compare every command bit for bit
    /// with the recorded one (host timestamps excluded).
    #[command(
        after_help = "The recording is replayed in segments, one per controller process (a restart by the launcher starts a fresh controller); a frame the recording lacks ends its segment, and the commands after it are counted as not checked.\n\nExit status: 0 every recorded command reproduced bit-exact; 1 a command diverged (or the recording has no command); 3 none diverged but the recording lacks frames (a hole in the tick sequence, or a frame the controller answered), so the commands after it were not checked; 4 none diverged but run.mcap is damaged (a chunk's checksum, its compression) or truncated: replayed up to the damage, the commands after were not checked; 2 the folder could not be read. Only the run's own publishers are replayed (others are counted as foreign)."
    )]
    Replay(replay::ReplayArgs),
    /// A long run watched live and judged at the end: determinism, resources and
    /// timing verdicts, one row of figures per minute, optional chaos faults.
    #[command(
        after_help = "The duration is wall time. Results land in the run folder beside the run's own files: soak.md, soak.json, soak-timeline.png.\n\nVerdicts that do not apply (timing in lockstep, which has no deadlines, or under --chaos, whose faults cause misses by design) are shown as N/A and do not count.\n\nExit status: 0 every verdict that applies passed; 1 a verdict failed; 3 none failed but one could not be checked (say, resources when fewer than two rows follow the warm-up), or the soak was interrupted before its duration; 2 the run failed."
    )]
    Soak(maglev_harness::soak::SoakArgs),
    /// Evaluate any controller through a suite of scenarios in lockstep, side by
    /// side with others (`--against builtin`): step responses, displacements under
    /// disturbance and noise, cross-axis tilt, loss; a scorecard with the better
    /// figure marked.
    #[command(
        after_help = "Every case runs the plant of `maglev simulate` in lockstep with the controller: the built-in in process, the built-in as a process (--process, or `--against builtin-process`), or any program that speaks the contract (--controller-cmd), started afresh per case. Equal controllers give equal digests. Each case prints the command that runs it again alone.\n\nResults land in --out (default runs/<unix-time>-evaluate): scorecard.md, scorecard.json, and cases/ with each controller process's config and log.\n\nExit status: 0 every case of the controller under test ran to its end within the plant's limits; 1 one did not (beyond a limit, or the controller exited or hung: the other cases still run); 2 the suite could not be read or run."
    )]
    Evaluate(maglev_harness::evaluate::EvaluateArgs),
    /// Write a new project: `maglev new controller NAME --lang python|rust|c`.
    #[command(subcommand)]
    New(new::NewCommand),
    /// Requests to a running run's plant: `maglev ctl switch NAME --run DIR`.
    #[command(subcommand)]
    Ctl(ctl::CtlCommand),
    /// Inspect iceoryx2 resources.
    #[command(subcommand)]
    Ipc(ipc::IpcCommand),
    /// The wire contract: its field tables and the files generated from them.
    #[command(subcommand)]
    Contract(contract::ContractCommand),
    /// Run the plant integrator service alone (`maglev run` starts it for you).
    Plant(maglev_plant::service::PlantOptions),
    /// Run the built-in 10 kHz controller service alone (`maglev run` starts it).
    Controller(maglev_controller::service::ControllerOptions),
    /// Run the logging service alone (`maglev run` starts it).
    Logger(maglev_logger::LoggerOptions),
    /// Forward chosen streams of a namespace between iceoryx2 and Zenoh (mutual TLS
    /// between hosts, plain TCP on loopback only), both ways, as the run config's
    /// `[bridge]` says (streams, directions, decimation, peer or client, endpoints,
    /// certificates); counts what it forwards, drops and refuses. `maglev bridge
    /// certs DIR` makes the certificates.
    #[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
    Bridge(services::BridgeArgs),
}

impl Command {
    /// Whether this subcommand is one of the services (they log at `info` by
    /// default, the user-facing commands at `warn`).
    pub fn is_service(&self) -> bool {
        matches!(
            self,
            Command::Plant(_) | Command::Controller(_) | Command::Logger(_) | Command::Bridge(_)
        )
    }
}

/// Runs the CLI; returns the process exit code.
pub fn run(cli: Cli, out: &mut dyn Write) -> Result<u8> {
    match cli.command {
        Command::Model(c) => model::run(c, out),
        Command::Simulate(args) => simulate::run(&args, out),
        Command::Scenarios => simulate::scenarios(out),
        Command::Run(args) => run::run(&args, out),
        Command::Report(args) => report::run(&args, out),
        Command::Replay(args) => replay::run(&args, out),
        Command::Soak(a) => maglev_harness::soak::soak(&a, out),
        Command::Evaluate(a) => maglev_harness::evaluate::evaluate(&a, out),
        Command::New(c) => new::run(c, out),
        Command::Ctl(c) => ctl::run(c, out),
        Command::Ipc(c) => ipc::run(c, out),
        Command::Contract(c) => contract::run(c, out),
        Command::Plant(opts) => services::plant(&opts),
        Command::Controller(opts) => services::controller(&opts),
        Command::Logger(opts) => services::logger(&opts),
        Command::Bridge(args) => services::bridge(&args, out),
    }
}
