//! The four services as subcommands: `maglev plant`, `maglev controller`,
//! `maglev logger` and `maglev bridge` (what `maglev run` starts as children of
//! itself), each run until told to stop, with one line of figures at the end.

use std::io::Write;

use anyhow::Result;

/// `maglev plant`.
pub fn plant(opts: &maglev_plant::service::PlantOptions) -> Result<u8> {
    if let Some(c) = &opts.config {
        maglev_plant::service::require_file(c)?;
    }
    let s = maglev_plant::service::run(opts)?;
    eprintln!(
        "maglev plant: {} ticks, {} deadline misses, jitter p99 {} ns",
        s.ticks, s.deadline_misses, s.period_jitter_ns.p99
    );
    Ok(0)
}

/// `maglev controller`: the built-in controller of the run config's machine.
pub fn controller(opts: &maglev_controller::service::ControllerOptions) -> Result<u8> {
    let s = maglev_controller::service::run_builtin(opts)?;
    eprintln!(
        "maglev controller: {} frames, {} late, exec p99 {} ns",
        s.ticks, s.deadline_misses, s.exec_ns.p99
    );
    Ok(0)
}

/// `maglev logger`.
pub fn logger(opts: &maglev_logger::LoggerOptions) -> Result<u8> {
    maglev_logger::run(opts)?;
    Ok(0)
}

/// `maglev bridge` (with `--check`: its routes, without starting it).
/// `maglev bridge`: a bridge (`--config`), or `maglev bridge certs`.
#[derive(Debug, clap::Args)]
pub struct BridgeArgs {
    /// `certs`: make the certificates of a two-host set-up.
    #[command(subcommand)]
    pub sub: Option<BridgeSub>,
    /// The bridge to run.
    #[command(flatten)]
    pub opts: Option<maglev_bridge::BridgeOptions>,
}

/// What `maglev bridge` can do besides bridging.
#[derive(Debug, clap::Subcommand)]
pub enum BridgeSub {
    /// Make a CA and the plant side's and remote side's certificates for
    /// `[bridge.tls]` in DIR: ca.pem, plant.pem, plant.key (CN maglev-plant),
    /// remote.pem, remote.key (CN maglev-remote); keys mode 0600. Copy ca.pem and
    /// one side's pair to each host. The CA's key is not kept: run it again to
    /// replace the whole set.
    Certs(CertsArgs),
}

/// `maglev bridge certs`.
#[derive(Debug, clap::Args)]
pub struct CertsArgs {
    /// Folder to write the certificates into (created; a symbolic link is refused).
    #[arg(value_name = "DIR")]
    pub dir: std::path::PathBuf,
    /// An address or DNS name the plant host's bridge is reached at (the remote
    /// side connects to it; repeat for more). Loopback is always included.
    #[arg(long = "plant-host", value_name = "HOST")]
    pub plant_hosts: Vec<String>,
    /// An address or DNS name of the remote host's bridge, if it listens.
    #[arg(long = "remote-host", value_name = "HOST")]
    pub remote_hosts: Vec<String>,
    /// The CA's common name. Default "maglev-rt bridge CA".
    #[arg(long, value_name = "NAME", default_value = "maglev-rt bridge CA")]
    pub ca_name: String,
}

fn certs(a: &CertsArgs, out: &mut dyn Write) -> Result<u8> {
    for h in a.plant_hosts.iter().chain(&a.remote_hosts) {
        let probe = format!("tls/{h}:1");
        if let Err(why) = maglev_bridge::tls::parse_endpoint(&probe) {
            anyhow::bail!("--plant-host/--remote-host {h:?}: {why}");
        }
    }
    let set = maglev_bridge::tls::make_certs(&a.ca_name, &a.plant_hosts, &a.remote_hosts)?;
    for p in maglev_bridge::tls::write_certs(&a.dir, &set)? {
        writeln!(out, "wrote {}", p.display())?;
    }
    Ok(0)
}

pub fn bridge(args: &BridgeArgs, out: &mut dyn Write) -> Result<u8> {
    if let Some(BridgeSub::Certs(a)) = &args.sub {
        return certs(a, out);
    }
    let Some(opts) = &args.opts else {
        anyhow::bail!("maglev bridge needs --config FILE (or: maglev bridge certs DIR)");
    };
    if opts.check {
        writeln!(out, "{}", maglev_bridge::check(opts)?)?;
        return Ok(0);
    }
    for r in maglev_bridge::run(opts)?.extra.routes {
        let (route, c) = (r.route, r.counts);
        eprintln!(
            "maglev bridge: {route}: {} forwarded, {} decimated, {} of another type, {} undecodable, {} not from the bound controller, {} send failures",
            c.forwarded, c.decimated, c.wrong_type, c.undecodable, c.foreign, c.send_failures
        );
    }
    Ok(0)
}
