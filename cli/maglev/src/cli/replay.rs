//! `maglev replay DIR`: a recording's sensor frames replayed through a controller
//! (the built-in in this process, or a controller process), every command
//! compared bit for bit with the recorded one.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

/// `maglev replay …`
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The run folder (written by `maglev run`).
    pub dir: PathBuf,
    /// Replay through this controller program instead of the built-in PID in
    /// this process: it is started as for `maglev run --controller-cmd`, in
    /// lockstep, in a namespace of the replay's own, once per segment.
    #[arg(long, value_name = "CMD", conflicts_with = "process")]
    pub controller_cmd: Option<String>,
    /// Replay through the built-in controller as a process (`maglev controller`,
    /// over iceoryx2 in lockstep) instead of in this process.
    #[arg(long)]
    pub process: bool,
    /// Print the outcome as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `maglev replay`; its exit status is the outcome's.
pub fn run(a: &ReplayArgs, out: &mut dyn Write) -> Result<u8> {
    let o = if a.controller_cmd.is_some() || a.process {
        maglev_harness::replay_process::replay_process(&a.dir, a.controller_cmd.as_deref())?
    } else {
        maglev_harness::replay::replay_builtin(&a.dir)?
    };
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&o)?)?;
    } else {
        writeln!(out, "{}", o.describe())?;
    }
    Ok(o.exit_code())
}
