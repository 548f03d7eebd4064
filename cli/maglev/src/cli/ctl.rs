//! `maglev ctl`: requests to a running plant (`maglev/<ns>/control`), such as
//! `maglev ctl switch NAME --run DIR`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use maglev_types::{CONTROL_MAGIC, ControlRequest, control_kind, control_refusal};

/// `maglev ctl …`
#[derive(Debug, Subcommand)]
pub enum CtlCommand {
    /// Make the shadow or fallback NAME of a running run the active controller
    /// at the next tick boundary (the active one takes its role). The plant
    /// answers at once; the switch is in the run's report (`switches`).
    #[command(
        after_help = "Exit status: 0 the plant took the request (it says the tick); 1 the plant refused it (the reason: an unknown name, the active one already, a lost controller, a wrong key, a switch already planned for the next tick); 2 no plant answered (none runs in the namespace, or it did not answer within --timeout-ms)."
    )]
    Switch(SwitchArgs),
}

/// `maglev ctl switch …`
#[derive(Debug, Args)]
pub struct SwitchArgs {
    /// The controller to make the active one (`[[controllers]]` name).
    pub name: String,
    /// The run folder (its config.toml gives the namespace, its control.key the
    /// key the plant asks for).
    #[arg(long, value_name = "DIR")]
    pub run: PathBuf,
    /// How long to wait for the plant's answer, ms.
    #[arg(long, default_value_t = 2000)]
    pub timeout_ms: u64,
}

/// Runs `maglev ctl`; its exit status.
pub fn run(c: CtlCommand, out: &mut dyn Write) -> Result<u8> {
    match c {
        CtlCommand::Switch(a) => switch(&a, out),
    }
}

fn switch(a: &SwitchArgs, out: &mut dyn Write) -> Result<u8> {
    let cfg = maglev_sim::run::read_config(&a.run)?;
    if let Some(p) = maglev_types::controller_name_problem(&a.name) {
        bail!("{p}");
    }
    // The plant judges the name (and everything else) itself.
    let key_path = a.run.join("control.key");
    let key: u64 = std::fs::read_to_string(&key_path)
        .with_context(|| format!("reading {} (the run's control key)", key_path.display()))?
        .trim()
        .parse()
        .with_context(|| format!("{}: not a decimal u64", key_path.display()))?;
    let req = ControlRequest {
        magic: CONTROL_MAGIC,
        kind: control_kind::SWITCH,
        pid: std::process::id(),
        key,
        name: maglev_types::fixed_str(&a.name),
    };
    maglev_runtime::ipc::quiet_iceoryx();
    let node = maglev_runtime::ipc::node("maglev-ctl")?;
    let ns = cfg.run.namespace.as_str();
    let answer =
        match maglev_runtime::control::ask(&node, ns, req, Duration::from_millis(a.timeout_ms)) {
            Ok(r) => r,
            Err(e) => {
                writeln!(
                    out,
                    "maglev ctl: no answer from the plant of namespace {ns}: {e}"
                )?;
                return Ok(2);
            }
        };
    if answer.accepted == 1 {
        writeln!(
            out,
            "the plant switches to `{}` at tick {}",
            a.name, answer.tick
        )?;
        Ok(0)
    } else {
        let names: Vec<&str> = cfg.controllers.iter().map(|c| c.name.as_str()).collect();
        writeln!(
            out,
            "the plant refused to switch to `{}` at tick {}: {} (the run's controllers: {})",
            a.name,
            answer.tick,
            control_refusal::name(answer.reason),
            names.join(", ")
        )?;
        Ok(1)
    }
}
