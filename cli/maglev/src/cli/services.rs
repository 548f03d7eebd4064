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
pub fn bridge(opts: &maglev_bridge::BridgeOptions, out: &mut dyn Write) -> Result<u8> {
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
