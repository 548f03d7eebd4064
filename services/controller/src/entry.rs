//! The entry points of a served controller: [`serve`] (the cone machine),
//! [`serve_machine`] (any machine) and [`serve_machine_with`] (a command line
//! and a runner kind of the caller's: the C ABI runner's), each the whole
//! controller service of [`crate::service::run`] behind a command line, with
//! the exit status.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Result;
use maglev_runtime::stats::{ControllerFigures, ControllerStats};
use maglev_types::{Cone, Machine, runner};

use crate::service::{ControllerOptions, Setup, run};
use crate::{Controller, ControllerConfig, ControllerSettings};

/// The command line of a [`serve`]d controller.
#[derive(Debug, clap::Parser)]
#[command(
    version,
    about = "A maglev-rt controller (maglev_controller::serve): answers each sensor frame with a command",
    long_about = None
)]
struct ServeCli {
    #[command(flatten)]
    opts: ControllerOptions,
}

/// The whole controller service for the cone-machine controller `build` makes
/// ([`serve_machine`] for any machine): parses the
/// command line (or the `MAGLEV_*` environment `maglev run --controller-cmd` sets),
/// runs until SIGINT/SIGTERM, and returns the exit code (0 clean, 2 failed). Call it
/// from `main`:
///
/// ```no_run
/// use maglev_controller::{Controller, serve};
/// use maglev_types::{ActuatorCommand, SensorFrame};
///
/// struct Hover;
/// impl Controller for Hover {
///     fn step(&mut self, _frame: &SensorFrame) -> ActuatorCommand {
///         ActuatorCommand::default()
///     }
/// }
///
/// fn main() -> std::process::ExitCode {
///     serve(|_setup| Ok(Hover))
/// }
/// ```
pub fn serve<C, F>(build: F) -> ExitCode
where
    C: Controller,
    F: FnOnce(&Setup) -> Result<C>,
{
    serve_machine::<Cone, ControllerConfig, C, F>(build)
}

/// [`serve`] for a controller of the machine `M`, whose `[controller]` table is
/// `CC` (the machine's built-in controller settings).
pub fn serve_machine<M, CC, C, F>(build: F) -> ExitCode
where
    M: Machine,
    CC: ControllerSettings,
    C: Controller<M>,
    F: FnOnce(&Setup<CC>) -> Result<C>,
{
    ExitCode::from(serve_machine_with::<M, CC, C, F>(
        std::env::args_os(),
        runner::RUST_SDK,
        build,
    ))
}

/// [`serve_machine`] with its command line `args` (the program's name first)
/// and the runner kind it announces ([`maglev_types::runner`]): what the C ABI
/// runner calls with a C program's `argv`. Returns 0 (clean) or 2 (failed, or
/// the controller's own [`Controller::failure`]).
pub fn serve_machine_with<M, CC, C, F>(
    args: impl IntoIterator<Item = std::ffi::OsString>,
    runner_kind: u32,
    build: F,
) -> u8
where
    M: Machine,
    CC: ControllerSettings,
    C: Controller<M>,
    F: FnOnce(&Setup<CC>) -> Result<C>,
{
    use clap::Parser as _;
    let args: Vec<std::ffi::OsString> = args.into_iter().collect();
    let name = args
        .first()
        .and_then(|a| Path::new(a).file_name())
        .map_or_else(|| "controller".into(), |f| f.to_string_lossy().into_owned());
    let cli = match ServeCli::try_parse_from(&args) {
        Ok(c) => c,
        Err(e) => {
            // --help and --version print and succeed; a bad option says why.
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    init_tracing();
    match run::<M, CC, C, F>(&cli.opts, runner_kind, build) {
        Ok(ControllerStats {
            extra: ControllerFigures {
                failure: Some(why), ..
            },
            ..
        }) => {
            eprintln!("{name}: error: {why}");
            2
        }
        Ok(s) => {
            eprintln!(
                "{name}: {} frames, {} late, exec p99 {} ns",
                s.ticks, s.deadline_misses, s.exec_ns.p99
            );
            0
        }
        Err(e) => {
            eprintln!("{name}: error: {e:#}");
            2
        }
    }
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}
