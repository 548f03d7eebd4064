//! `maglev`: the command-line entry point, and the one binary that carries every
//! service (`maglev plant`, `maglev controller`, `maglev logger`; `maglev run`
//! starts them as child processes of itself). Parses, calls [`cli::run`], maps
//! the result to an exit code. The work is done by the library crates under
//! `crates/`; each subcommand is one file under `cli/`.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    let level = if cli.command.is_service() {
        "info"
    } else {
        "warn"
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level)),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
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

/// Whether `e` is the standard output closed by its reader.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
