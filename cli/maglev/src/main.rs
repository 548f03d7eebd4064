//! `maglev`: the command-line entry point, and the one binary that carries every
//! service (`maglev plant`, `maglev controller`, `maglev logger`; `maglev run`
//! starts them as child processes of itself). Parses, calls [`cli::run`], maps
//! the result to an exit code. The work is done by the library crates under
//! `crates/`; each subcommand is one file under `cli/`.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // Before any thread or child: a mask inherited from the parent (a Ray
    // worker blocks SIGINT) would keep every service from being stopped.
    if let Err(e) = maglev_runtime::signal::unblock_termination_signals() {
        eprintln!("maglev: warning: could not unblock SIGINT and SIGTERM: {e}");
    }
    let cli = cli::Cli::parse();
    let level = if cli.command.is_service() {
        "info"
    } else {
        "warn"
    };
    init_tracing(level);
    let who = match &cli.command {
        cli::Command::Plant(_) => "maglev plant",
        cli::Command::Controller(_) => "maglev controller",
        cli::Command::Logger(_) => "maglev logger",
        _ => "maglev",
    };
    let mut stdout = std::io::stdout().lock();
    match cli::run(cli, &mut stdout) {
        Ok(code) => ExitCode::from(code),
        // A reader that stops early (`maglev scenarios | head`) is not an error.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{who}: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Diagnostics to stderr at `level` (or `RUST_LOG`), and beside them, with its
/// own filter that `RUST_LOG` cannot lower, the bridge's count of refused TLS
/// connections.
fn init_tracing(level: &str) {
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_filter(filter);
    let refusals =
        maglev_bridge::tls::RefusalCounter.with_filter(maglev_bridge::tls::refusal_filter());
    tracing_subscriber::registry()
        .with(fmt)
        .with(refusals)
        .init();
}

/// Whether `e` is the standard output closed by its reader.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
