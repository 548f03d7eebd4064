//! `maglev`: the command-line entry point. Parses, calls [`maglev::cli::run`], maps
//! the result to an exit code.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = maglev::cli::Cli::parse();
    let mut stdout = std::io::stdout().lock();
    match maglev::cli::run(cli, &mut stdout) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("maglev: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
