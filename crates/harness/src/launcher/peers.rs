//! The controllers a run binds beside the active one (`[[controllers]]` with the
//! role `shadow` or `fallback`): each started like the active one, with its own
//! name (`MAGLEV_CONTROLLER_NAME`, which names its command stream), its files in
//! `DIR/controllers/<name>/` (`controller.json`, its interval logs,
//! `machine.json`) and its log in `DIR/controller-<name>.log`. They are not
//! restarted: one that ends during the run is unbound by the plant
//! (`peer_lost`) and the run goes on.

use std::path::Path;

use anyhow::Result;
use maglev_runtime::controllers::Role;

use super::watch::BindWatch;
use super::{ControllerSlot, Proc, exit_record, spawn};

/// The slots of the run's shadows and fallback, beside the active controller's
/// `active`, in the order of `[[controllers]]`; their folders made.
pub(super) fn slots<'a>(
    active: &ControllerSlot<'a>,
    dir: &Path,
) -> Result<Vec<ControllerSlot<'a>>> {
    let resolved = active.resolved;
    let mut out = Vec::new();
    for e in resolved
        .controllers
        .iter()
        .filter(|e| e.role != Role::Active)
    {
        let ctl_dir = dir.join("controllers").join(&e.name);
        maglev_runtime::files::dir(&ctl_dir)?;
        maglev_sim::run::write_machine(&ctl_dir, resolved)?;
        out.push(ControllerSlot {
            req: active.req,
            resolved,
            config_path: active.config_path,
            ctl_dir,
            nonce: active.nonce,
            domain: active.domain,
            name: &e.name,
            program: e.command().map(str::to_string),
            role: e.role,
            switches_in: e.switch_at_tick.is_some(),
        });
    }
    Ok(out)
}

/// Starts the processes of `slots`, each logging to `DIR/controller-<name>.log`.
pub(super) fn start(slots: &[ControllerSlot<'_>], dir: &Path) -> Result<Vec<Proc>> {
    slots
        .iter()
        .map(|s| {
            let (cmd, placement) = s.command()?;
            spawn(format!("controller-{}", s.name), cmd, dir, placement)
        })
        .collect()
}

/// Reaps the peers that ended; one that ended before the plant bound it will
/// never be bound (the plant would wait for it until its connect timeout): the
/// run's early failure, with its status and the tail of its log.
pub(super) fn poll(peers: &mut [Proc], watch: &BindWatch, dir: &Path) -> Result<Option<String>> {
    for p in peers.iter_mut() {
        if p.poll()? && !watch.bound_pids.contains(&p.child.id()) {
            let log = dir.join(format!("{}.log", p.name));
            return Ok(Some(format!(
                "the {} exited before connecting ({}); last lines of {}:\n{}",
                p.name,
                exit_record(p).describe(),
                log.display(),
                maglev_report::files::log_tail(&log, 12)
            )));
        }
    }
    Ok(None)
}
