//! `maglev run --via-zenoh`: the controller runs in its own iceoryx2 domain, and
//! two bridges carry its streams over Zenoh on localhost, with mutual TLS
//! (per-run certificates in `certs/`) and access control, as between two hosts. This is what a
//! two-host deployment does (plant and logger on one host, the controller on the
//! other, a bridge on each), on one machine:
//!
//! - the plant side (the launcher's domain): plant, logger and a `side = "plant"`
//!   bridge listening on a free localhost port;
//! - the remote side (domain `z<launcher pid>`): a `side = "remote"` bridge that
//!   connects to it, and the controller, whose statistics and interval logs go to
//!   `remote/` (its host's files: the report takes its row from the bridged
//!   statistics and events, as it would with two hosts).
//!
//! The bridges' configs are written to the run folder (`bridge-plant.toml`,
//! `bridge-remote.toml`): they are the two-host configs with the addresses and
//! the run's certificates (`certs/`, made by [`maglev_bridge::tls::make_certs`])
//! filled in.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result};
use maglev_bridge::{BridgeConfig, BridgeFile, Direction, Route, Side};

use maglev_report::run_report::ViaZenohRecord;
use maglev_sim::run::ResolvedRun;

/// The two sides, ready to start.
pub struct ViaZenoh {
    /// What was set up.
    pub record: ViaZenohRecord,
    /// The remote side's folder (absolute).
    pub remote_dir: PathBuf,
    plant_cfg: PathBuf,
    remote_cfg: PathBuf,
}

/// The streams each side forwards: frames out from the plant, the controller's
/// announcement, commands, statistics and events back.
fn routes(side: Side) -> Vec<Route> {
    let (out, back) = match side {
        Side::Plant => (Direction::ToZenoh, Direction::FromZenoh),
        Side::Remote => (Direction::FromZenoh, Direction::ToZenoh),
    };
    let r = |stream: &str, direction| Route {
        stream: stream.into(),
        direction,
        every: 1,
    };
    vec![
        r("sensor", out),
        r("handshake", back),
        r("command", back),
        r("stats", back),
        r("events", back),
    ]
}

/// A free TCP port on localhost (bound and released: another process could take
/// it in between, and the bridge then fails naming the address).
fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free localhost port")?;
    Ok(l.local_addr()?.port())
}

impl ViaZenoh {
    /// Writes the bridges' configs and the remote side's folder (with its
    /// `machine.json`) into `dir`.
    /// `tls` is false only to measure what TLS costs (`bench/ bridge`): plain
    /// TCP on loopback.
    pub fn prepare(
        dir: &Path,
        resolved: &ResolvedRun,
        live: Option<&maglev_bridge::live::LiveConfig>,
        tls: bool,
    ) -> Result<Self> {
        let domain = format!("z{}", std::process::id());
        // Mutual TLS even on one host: a third Zenoh peer on this machine can
        // neither read the frames nor speak for the controller. The certificates
        // are this run's, made now (the CA's key is not kept).
        let certs = dir.join("certs");
        let set = maglev_bridge::tls::make_certs(
            &format!("maglev run {} CA", std::process::id()),
            &[],
            &[],
        )?;
        maglev_bridge::tls::write_certs(&certs, &set)?;
        let proto = if tls { "tls" } else { "tcp" };
        let endpoint = format!("{proto}/127.0.0.1:{}", free_port()?);
        let remote_dir = dir.join("remote");
        maglev_runtime::files::dir(&remote_dir)?;
        maglev_sim::run::write_machine(&remote_dir, resolved)?;
        let write = |name: &str, side: Side| -> Result<PathBuf> {
            let (listen, connect) = match side {
                Side::Plant => (vec![endpoint.clone()], Vec::new()),
                Side::Remote => (Vec::new(), vec![endpoint.clone()]),
            };
            // The live view, if asked for, is served by the plant side's bridge.
            let live = live
                .filter(|_| side == Side::Plant)
                .map(served)
                .unwrap_or_default();
            let cfg = BridgeConfig {
                side,
                listen,
                connect,
                streams: routes(side),
                live,
                // Relative to the configs' folder (the run folder), as a bridge
                // reads it: the run folder may be given as a relative path.
                tls: tls.then(|| maglev_bridge::tls::side_tls(Path::new("certs"), side)),
                ..bridge_defaults(resolved)
            };
            write_bridge(&dir.join(name), resolved, cfg)
        };
        let plant_cfg = write("bridge-plant.toml", Side::Plant)?;
        let remote_cfg = write("bridge-remote.toml", Side::Remote)?;
        Ok(ViaZenoh {
            record: ViaZenohRecord {
                domain,
                endpoint,
                remote_dir: "remote".into(),
                configs: vec!["bridge-plant.toml".into(), "bridge-remote.toml".into()],
            },
            remote_dir,
            plant_cfg,
            remote_cfg,
        })
    }

    /// `maglev bridge` of one side, writing its counts to `DIR/bridge-<side>.json`
    /// (the remote side's into `remote/`) and, on the remote side, in the remote
    /// domain.
    pub fn bridge(&self, dir: &Path, side: Side) -> Result<Command> {
        let (cfg, stats) = match side {
            Side::Plant => (&self.plant_cfg, dir.join("bridge-plant.json")),
            Side::Remote => (&self.remote_cfg, self.remote_dir.join("bridge-remote.json")),
        };
        let mut cmd = bridge_command(cfg, &stats)?;
        if side == Side::Remote {
            self.remote_env(&mut cmd);
        }
        Ok(cmd)
    }

    /// Puts `cmd` in the remote side's iceoryx2 domain.
    pub fn remote_env(&self, cmd: &mut Command) {
        cmd.env(maglev_runtime::ipc::DOMAIN_ENV, &self.record.domain);
    }
}

/// A bridge config of this run: the placement of `[rt.bridge]` for its mode.
fn bridge_defaults(resolved: &ResolvedRun) -> BridgeConfig {
    BridgeConfig {
        rt: maglev_runtime::config::effective_spec(&resolved.rt.bridge, resolved.run.mode),
        ..BridgeConfig::default()
    }
}

/// Writes a bridge's config file for this run (its `machine` and `[run]`).
fn write_bridge(path: &Path, resolved: &ResolvedRun, bridge: BridgeConfig) -> Result<PathBuf> {
    let file = BridgeFile {
        machine: resolved.machine,
        run: resolved.run.clone(),
        bridge,
    };
    maglev_runtime::files::write(path, toml::to_string_pretty(&file)?)?;
    Ok(path.to_path_buf())
}

/// `maglev bridge --config CFG --stats STATS`.
fn bridge_command(cfg: &Path, stats: &Path) -> Result<Command> {
    let mut cmd = Command::new(crate::procs::maglev_exe()?);
    cmd.arg("bridge")
        .arg("--config")
        .arg(cfg)
        .arg("--stats")
        .arg(stats);
    Ok(cmd)
}

/// The name of the file in the run folder where the live view's bridge writes the
/// address it serves, once it listens (the launcher prints it).
pub const LIVE_URL_FILE: &str = "live.url";

/// The live view of a run: `live`, writing its address to [`LIVE_URL_FILE`].
fn served(live: &maglev_bridge::live::LiveConfig) -> maglev_bridge::live::LiveConfig {
    maglev_bridge::live::LiveConfig {
        url_file: Some(PathBuf::from(LIVE_URL_FILE)),
        ..live.clone()
    }
}

/// `maglev run --live` without `--via-zenoh`: a bridge with no Zenoh route that
/// serves the live view of the run's streams (`DIR/bridge-live.toml`, its counts
/// in `DIR/bridge-live.json`).
pub fn live_bridge(
    dir: &Path,
    resolved: &ResolvedRun,
    live: &maglev_bridge::live::LiveConfig,
) -> Result<Command> {
    let cfg = write_bridge(
        &dir.join("bridge-live.toml"),
        resolved,
        // A view, not a link: normal priority, unpinned, polling every ms (it
        // forwards at most a few hundred messages a second, the newest of each).
        BridgeConfig {
            live: served(live),
            poll_us: 1000,
            ..BridgeConfig::default()
        },
    )?;
    bridge_command(&cfg, &dir.join("bridge-live.json"))
}
