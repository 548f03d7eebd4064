//! `maglev ipc …`: the iceoryx2 resources of this host.

use std::io::Write;

use anyhow::Result;
use clap::Subcommand;

/// `maglev ipc …`
#[derive(Debug, Subcommand)]
pub enum IpcCommand {
    /// List the maglev iceoryx2 services that exist on this host (optionally of one
    /// namespace); exit code 1 if there are any.
    List {
        /// Only services of this namespace.
        #[arg(long)]
        namespace: Option<String>,
    },
}

/// Runs `maglev ipc`.
pub fn run(c: IpcCommand, out: &mut dyn Write) -> Result<u8> {
    match c {
        IpcCommand::List { namespace } => list(namespace.as_deref(), out),
    }
}

fn list(namespace: Option<&str>, out: &mut dyn Write) -> Result<u8> {
    let found = maglev_runtime::ipc::list_services(namespace)?;
    for n in &found {
        writeln!(out, "{n}")?;
    }
    Ok(u8::from(!found.is_empty()))
}
