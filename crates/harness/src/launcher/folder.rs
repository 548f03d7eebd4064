//! The run folder and the namespace, before anything starts: the request
//! checked, the folder and its `config.toml` made, the namespace claimed.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use maglev_sim::run::ResolvedRun;

use super::{RunRequest, default_out_dir};

/// Checks the request, creates the run folder and writes its `config.toml`;
/// returns the folder and the config's path.
pub(super) fn prepare_folder(
    req: &RunRequest,
    resolved: &ResolvedRun,
) -> Result<(PathBuf, PathBuf)> {
    maglev_sim::run::validate(resolved, req.config.file.as_deref())?;
    if let Some(l) = &req.live {
        let v = maglev_runtime::validate::check(l, "--live");
        if !v.is_empty() {
            let msgs: Vec<String> = v.iter().map(|x| x.to_string()).collect();
            bail!("the live view: {}", msgs.join("; "));
        }
        can_listen(l)?;
    }
    let dir = match &req.out {
        Some(d) => d.clone(),
        None => default_out_dir(resolved.run.mode.as_str()),
    };
    maglev_runtime::files::dir(&dir)?;
    let config_path = dir.join("config.toml");
    maglev_runtime::files::write(&config_path, toml::to_string_pretty(resolved)?)?;
    Ok((dir, config_path))
}

/// Whether the live view's address can be listened on now (resolvable, free, this
/// host's), so that a run asked for a live view does not start without one; the
/// bridge binds it a moment later (if another program takes it between, the
/// bridge's failure is printed and the run goes on).
pub(super) fn can_listen(l: &maglev_bridge::live::LiveConfig) -> Result<()> {
    let Some((host, port)) = l.host_port() else {
        bail!("--live {:?}: not host:port", l.listen);
    };
    let host = host
        .trim_start_matches('[')
        .trim_end_matches(']')
        .to_string();
    std::net::TcpListener::bind((host.as_str(), port))
        .map(drop)
        .with_context(|| format!("--live {}: the live view cannot listen there", l.listen))
}

/// The run's claim on its namespace: an exclusive lock on
/// `$TMPDIR/maglev-<uid>/<domain>.<namespace>.lock`, held as long as the returned
/// file is (the whole run), and released by the kernel however the launcher
/// ends. Of two launchers started together on one namespace, exactly one gets
/// it; the other is refused at once, naming the holder's pid, before anything is
/// created. (Services started without a launcher, as systemd does, are refused by
/// [`refuse_a_live_namespace`] and by the plant itself.)
pub(super) fn claim_namespace(ns: &str) -> Result<std::fs::File> {
    use std::io::{Read as _, Seek as _, Write as _};
    use std::os::unix::fs::MetadataExt as _;
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    let dir = std::env::temp_dir().join(format!("maglev-{uid}"));
    maglev_runtime::files::private_dir(&dir)?;
    let domain = maglev_runtime::ipc::domain()?.unwrap_or_default();
    let path = dir.join(format!("{domain}.{ns}.lock"));
    let mut f = maglev_runtime::files::lock_file(&path)?;
    match f.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = f.read_to_string(&mut holder);
            let holder = holder.trim();
            bail!(
                "namespace `{ns}` is in use by another maglev run ({}), refusing to start a second run on it; choose another --namespace or stop that run",
                if holder.is_empty() {
                    "a launcher starting now".to_string()
                } else {
                    format!("launcher pid {holder}")
                }
            );
        }
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("locking {}", path.display()));
        }
    }
    let mine = (|| -> std::io::Result<()> {
        f.set_len(0)?;
        f.rewind()?;
        writeln!(f, "{}", std::process::id())
    })();
    mine.with_context(|| format!("writing {}", path.display()))?;
    Ok(f)
}

/// A namespace belongs to one run: refuses a live one before anything starts.
pub(super) fn refuse_a_live_namespace(ns: &str) -> Result<()> {
    let Ok(node) = maglev_runtime::ipc::node("maglev-launcher") else {
        return Ok(());
    };
    let users = maglev_runtime::ipc::namespace_users(&node, ns);
    if users.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = users
        .iter()
        .map(|(svc, who)| {
            if who.is_empty() {
                format!("{svc} (no live process attached)")
            } else {
                format!("{svc} used by {}", who.join(", "))
            }
        })
        .collect();
    bail!(
        "namespace `{ns}` is in use, refusing to start a second run on it: {}; choose another --namespace or stop that run",
        list.join("; ")
    );
}
