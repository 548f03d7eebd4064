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
    /// Replay the commands of this controller of the run's `[[controllers]]`
    /// (a shadow, the fallback; each is recorded on its own topic): another than
    /// `main` through its own program (the built-in in this process, or
    /// `--process`), unless `--controller-cmd` names another; `main` as without
    /// this option.
    #[arg(long, value_name = "NAME", default_value = "main")]
    pub controller: String,
    /// Print the outcome as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `maglev replay`; its exit status is the outcome's.
pub fn run(a: &ReplayArgs, out: &mut dyn Write) -> Result<u8> {
    let cfg = maglev_sim::run::read_config(&a.dir)?;
    let Some(entry) = cfg.controllers.get(&a.controller) else {
        let names: Vec<&str> = cfg.controllers.iter().map(|c| c.name.as_str()).collect();
        anyhow::bail!(
            "the run in {} has no controller `{}`; its controllers: {}",
            a.dir.display(),
            a.controller,
            names.join(", ")
        );
    };
    // `main` replays through the built-in unless told otherwise (as before
    // `[[controllers]]`); another controller through its own program.
    let own = (a.controller != maglev_types::MAIN_CONTROLLER)
        .then(|| entry.command())
        .flatten();
    let program = a.controller_cmd.as_deref().or(own);
    let o = if program.is_some() || a.process {
        maglev_harness::replay_process::replay_process_of(&a.dir, program, &a.controller)?
    } else {
        maglev_harness::replay::replay_builtin_of(&a.dir, &a.controller)?
    };
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&o)?)?;
    } else {
        writeln!(out, "{}", o.describe())?;
    }
    Ok(o.exit_code())
}
