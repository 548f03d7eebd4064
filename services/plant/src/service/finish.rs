//! The plant's final statistics: the last `LoopStats` and the stop event on the
//! streams, and the `plant.json` figures the report reads.

use maglev_runtime::Percentiles;
use maglev_runtime::histlog::HistLog;
use maglev_runtime::rt::RtGrant;
use maglev_runtime::stats::{BoundController, PlantFigures, PlantStats, SwitchFigures};
use maglev_types::{LoopStats, Machine, event_kind, fixed_to_string, runner};
use sha2::Digest;

use super::tick::Loop;
use crate::PlantModel;

/// The final statistics of the loop `lp`, which ran from `started` to `ended`
/// (ns): its last `LoopStats` and stop event published, its figures returned
/// with the percentiles still to fill ([`with_percentiles`]), and its
/// histograms.
pub(super) fn stats<M: PlantModel>(
    mut lp: Loop<'_, M>,
    started: u64,
    ended: u64,
) -> (PlantStats, [HistLog; 5]) {
    let run = lp.run;
    let term = lp.term;
    let machine = &M::Machine::DESC;
    let wall_s = (ended - started) as f64 * 1e-9;
    let digest_bytes: [u8; 32] = lp.hasher.clone().finalize().into();
    let digest: String = digest_bytes.iter().map(|b| format!("{b:02x}")).collect();
    let final_stats = LoopStats {
        is_final: 1,
        digest: digest_bytes,
        ..lp.loop_stats()
    };
    lp.tel.stats(final_stats);
    let tick = lp.plant.tick();
    let sim_ns = lp.sim_ns();
    lp.tel
        .event(event_kind::SERVICE_STOP, tick, sim_ns, 0.0, [tick, 0, 0, 0]);
    let stale_ticks = lp.plant.stale_ticks();
    let sim_s = tick as f64 * lp.plant.period_s();
    let limits = lp.plant.limits();
    // NaN maxima (a non-finite state) compare false: NOT STABLE.
    // Any mechanical contact (a touchdown) is a limit violation.
    let contact = lp.plant.contact();
    let stable = crate::stable(
        &limits,
        &lp.maxima,
        lp.non_finite_at.is_some(),
        contact.contacts,
    );
    let lp_bound_hello = lp.bound_hello;
    let peers = peer_figures(&lp);
    let run_name = lp.active_name.clone();
    let switches = switch_figures(&lp);
    if let Some(b) = lp.waiter.bell() {
        // The plant owns the namespace: its doorbell goes with it.
        b.remove();
    }
    let Loop {
        jitter,
        exec,
        latency,
        response,
        hop,
        misses,
        overruns,
        safe_state_ticks,
        frames,
        truths,
        commands,
        future_tick_commands,
        rejected,
        invalid,
        clamped,
        late_announcements,
        controller_lost_at,
        non_finite_at,
        send_failures,
        bindings,
        losses,
        first_lost_at,
        relevitations,
        n_relevitations,
        maxima,
        waiter,
        longest_wait_ns,
        wall_limit_reached,
        miss_causes,
        ..
    } = lp;
    warn_counts(
        send_failures,
        [rejected.count, invalid.count, clamped.count],
    );
    let h = &lp_bound_hello;
    let controller = BoundController {
        pid: h.pid,
        runner: runner::name(h.runner).into(),
        name: fixed_to_string(&h.runner_name),
        contract_version: h.contract_version,
        command_publisher_id: format!("{:032x}", h.publisher_id()),
        lost_at_tick: first_lost_at.or(controller_lost_at),
        losses,
        bindings,
        run_name,
    };
    let excursions = machine.excursions.iter().enumerate();
    let extra = PlantFigures {
        machine: machine.name.into(),
        peers,
        switches,
        mode: run.mode.as_str().into(),
        namespace: run.namespace.clone(),
        seed: run.seed,
        ticks_requested: run.ticks,
        simulated_s: sim_s,
        wall_s,
        sim_s_per_wall_s: sim_s / wall_s.max(1e-12),
        digest,
        stale_ticks,
        safe_state_ticks,
        controller,
        frames_published: frames,
        truth_published: truths,
        send_failures,
        commands_received: commands,
        rejected_commands: rejected.count,
        invalid_commands: invalid.count,
        clamped_commands: clamped.count,
        future_tick_commands,
        refused_announcements_while_running: late_announcements,
        relevitation_s: relevitations[..n_relevitations].to_vec(),
        sensor_to_command_ns: Percentiles::default(),
        frame_to_command_publish_ns: Percentiles::default(),
        command_hop_ns: Percentiles::default(),
        touchdowns: contact.contacts,
        touchdown_ticks: contact.contact_ticks,
        stable,
        non_finite_at_tick: non_finite_at,
        interrupted: term.requested(),
        wall_limit_reached,
        longest_wait_s: longest_wait_ns as f64 * 1e-9,
        handoff_sleeps: waiter.sleeps,
        misses_by_cause: miss_causes
            .counts()
            .iter()
            .enumerate()
            .map(|(i, n)| (maglev_types::miss_cause::name(i as u32).to_string(), *n))
            .collect(),
        excursions: excursions
            .clone()
            .map(|(i, e)| {
                (
                    e.name.to_string(),
                    Some(maxima.values[i]).filter(|v| v.is_finite()),
                )
            })
            .collect(),
        limits: excursions
            .map(|(i, e)| (e.name.to_string(), limits[i]))
            .collect(),
    };
    let stats = PlantStats {
        service: "plant".into(),
        pid: std::process::id(),
        rt: RtGrant::default(),
        ticks: tick,
        deadline_misses: misses,
        overruns,
        period_jitter_ns: Percentiles::default(),
        exec_ns: Percentiles::default(),
        extra,
    };
    (stats, [jitter, exec, latency, response, hop])
}

/// The figures of every controller while it was not the active one: the
/// peers', and the active one's if it was a peer before a switch.
fn peer_figures<M: PlantModel>(lp: &Loop<'_, M>) -> Vec<maglev_runtime::stats::PeerFigures> {
    let mut peers: Vec<_> = lp.peers.iter().map(|p| p.figures()).collect();
    if !lp.active_stats.is_empty() {
        let h = &lp.bound_hello;
        peers.push(lp.active_stats.figures(&lp.active_name, "active", h, None));
    }
    peers
}

/// The switches of the loop `lp`, named.
fn switch_figures<M: PlantModel>(lp: &Loop<'_, M>) -> Vec<SwitchFigures> {
    let names = &lp.streams.controllers.0;
    let name = |i: usize| names.get(i).map_or("?".to_string(), |c| c.name.clone());
    let machine = &M::Machine::DESC;
    let unit = <crate::model::Command<M> as maglev_types::Actuated>::ACTUATORS
        .first()
        .map_or("", |a| a.1);
    lp.sw
        .records
        .iter()
        .map(|s| SwitchFigures {
            tick: s.tick,
            from: name(s.from),
            to: name(s.to),
            align_sent: s.align_sent,
            aligned: None,
            command_jump: Some(s.jump).filter(|j| j.is_finite()),
            first_answer_tick: s.jump.is_finite().then_some(s.jump_tick),
            unit: unit.to_string(),
            max_after: machine
                .excursions
                .iter()
                .zip(s.max_after)
                .map(|(e, v)| (e.name.to_string(), v))
                .collect(),
        })
        .collect()
}

/// Warns of samples not sent and of commands not applied as sent, `[rejected,
/// invalid, clamped]`.
fn warn_counts(send_failures: u64, [rejected, invalid, clamped]: [u64; 3]) {
    if send_failures > 0 {
        tracing::warn!("plant: {send_failures} sensor/truth samples could not be sent");
    }
    for (what, n) in [
        ("from a publisher other than the bound controller", rejected),
        ("with a non-finite value", invalid),
        ("beyond the thermal limit (scaled down)", clamped),
    ] {
        if n > 0 {
            tracing::warn!("plant: {n} commands {what}");
        }
    }
}

/// `stats` with the grant and the whole-run percentiles of its histograms
/// (jitter, exec, latency, response, hop).
pub(super) fn with_percentiles(
    mut stats: PlantStats,
    grant: RtGrant,
    p: &[Percentiles],
) -> PlantStats {
    let at = |i: usize| p.get(i).copied().unwrap_or_default();
    stats.rt = grant;
    stats.period_jitter_ns = at(0);
    stats.exec_ns = at(1);
    stats.extra.sensor_to_command_ns = at(2);
    stats.extra.frame_to_command_publish_ns = at(3);
    stats.extra.command_hop_ns = at(4);
    stats
}
