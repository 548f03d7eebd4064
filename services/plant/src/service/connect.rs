//! The plant's streams (it creates every one of its namespace, a command stream
//! per controller of `[[controllers]]`) and the binding of the controllers: the
//! clock starts only once every one has announced itself with the launcher's
//! nonce and a matching contract, from its own process (the pid it claims), with
//! its own command publisher on the command stream of its name (which says which
//! controller it is), as one of the run's processes (`--launcher-pid`:
//! [`maglev_runtime::origin`]), and the expected subscribers are there.

use std::time::Duration;

use anyhow::{Result, bail};
use maglev_runtime::config::RunSection;
use maglev_runtime::controllers::Controllers;
use maglev_runtime::ipc::{Factory, Pub, Sub};
use maglev_runtime::origin::Origin;
use maglev_runtime::telemetry::Telemetry;
use maglev_runtime::{Termination, ipc, now_ns};
use maglev_types::{
    Event, Handshake, LoopStats, Machine, Stream, event_kind, fixed_to_string, refusal, runner,
};

use super::PlantOptions;
use crate::PlantModel;
use crate::model::{Command, Sensor, Truth};

/// A controller the plant accepted.
#[derive(Debug, Clone)]
pub(super) struct Bound {
    pub(super) hello: Handshake,
    pub(super) id: u128,
}

/// The controllers bound, in the order of `[[controllers]]`.
pub(super) type BoundAll = Vec<Bound>;

/// The namespace's streams, which the plant owns (they live as long as the run).
pub(super) struct Streams<M: PlantModel> {
    /// The handshake stream (whose publishers say who announced).
    pub(super) hello: Factory<Handshake>,
    pub(super) sensor: Factory<Sensor<M>>,
    /// One command stream per controller, in the order of `controllers`.
    pub(super) commands: Vec<Factory<Command<M>>>,
    /// `[[controllers]]`.
    pub(super) controllers: Controllers,
    /// The control service (`maglev ctl`), whose clients say who asks.
    pub(super) control: maglev_runtime::control::ControlFactory,
    pub(super) truth: Factory<Truth<M>>,
    pub(super) stats: Factory<LoopStats>,
    pub(super) events: Factory<Event>,
}

/// The plant's own ports on them, which the loop takes.
pub(super) struct Ports<M: PlantModel> {
    pub(super) hello_sub: Sub<Handshake>,
    pub(super) sensor_pub: Pub<Sensor<M>>,
    pub(super) truth_pub: Pub<Truth<M>>,
    /// On each command stream, in the order of `Streams::commands`.
    pub(super) command_subs: Vec<Sub<Command<M>>>,
    /// On each align stream, in the same order.
    pub(super) align_pubs: Vec<Pub<Command<M>>>,
    /// The plant's end of the control service.
    pub(super) control: maglev_runtime::control::ControlServer,
}

/// Creates every stream of `ns` (refusing to start if one exists already). The
/// handshake stream and its subscriber come first, so that no announcement can
/// precede the subscriber.
pub(super) fn create_streams<M: PlantModel>(
    node: &ipc::IpcNode,
    ns: &str,
    controllers: &Controllers,
) -> Result<(Streams<M>, Ports<M>)> {
    let hello = ipc::create_stream::<Handshake>(node, ns, Stream::Handshake)?;
    let hello_sub = ipc::subscriber(&hello, ns, Stream::Handshake)?;
    // Before the sensor stream: a controller that found it finds its align stream.
    let mut align_pubs = Vec::with_capacity(controllers.0.len());
    for c in controllers.iter() {
        let f = ipc::create_align_stream::<Command<M>>(node, ns, &c.name)?;
        // The publisher keeps the stream alive.
        align_pubs.push(ipc::publisher(&f, ns, Stream::Command, "plant")?);
    }
    let sensor = ipc::create_stream::<Sensor<M>>(node, ns, Stream::Sensor)?;
    let mut commands = Vec::with_capacity(controllers.0.len());
    let mut command_subs = Vec::with_capacity(controllers.0.len());
    for c in controllers.iter() {
        let f = ipc::create_command_stream::<Command<M>>(node, ns, &c.name)?;
        command_subs.push(ipc::subscriber(&f, ns, Stream::Command)?);
        commands.push(f);
    }
    let truth = ipc::create_stream::<Truth<M>>(node, ns, Stream::Truth)?;
    let stats = ipc::create_stream::<LoopStats>(node, ns, Stream::Stats)?;
    let events = ipc::create_stream::<Event>(node, ns, Stream::Events)?;
    let (control, control_server) = maglev_runtime::control::create(node, ns)?;
    let sensor_pub = ipc::publisher(&sensor, ns, Stream::Sensor, "plant")?;
    let truth_pub = ipc::publisher(&truth, ns, Stream::Truth, "plant")?;
    let ports = Ports {
        hello_sub,
        sensor_pub,
        truth_pub,
        command_subs,
        align_pubs,
        control: control_server,
    };
    let streams = Streams {
        hello,
        sensor,
        commands,
        controllers: controllers.clone(),
        control,
        truth,
        stats,
        events,
    };
    Ok((streams, ports))
}

/// Waits for every controller's announcement (and its command publisher) and
/// for the expected subscribers, within `connect_timeout_ms`.
pub(super) fn wait_for_controllers<M: PlantModel>(
    s: &Streams<M>,
    ports: &Ports<M>,
    tel: &mut Telemetry,
    term: &Termination,
    opts: &PlantOptions,
    run: &RunSection,
) -> Result<BoundAll> {
    let ns = run.namespace.as_str();
    let want_subs = opts.wait_for_subscribers.max(1);
    let timeout_ms = run.connect_timeout_ms;
    let connect_deadline = now_ns().saturating_add(timeout_ms.saturating_mul(1_000_000));
    let mut bound: Vec<Option<Bound>> = vec![None; s.commands.len()];
    let mut subscribers_ready = false;
    while now_ns() < connect_deadline && !term.requested() {
        while let Some((h, sender)) = ipc::receive_with_origin(&ports.hello_sub)? {
            if let Some(i) = admit(s, tel, &h, sender, opts)? {
                if bound[i].is_some() {
                    refuse(tel, &h, refusal::ALREADY_BOUND);
                    tracing::warn!(
                        "plant: a second controller announced itself as `{}` ({}); refused",
                        s.controllers.0[i].name,
                        describe(&h)
                    );
                    continue;
                }
                announce_bound(tel, &h, i, 0, 0);
                tracing::info!(
                    "plant: bound the controller {} as `{}` ({})",
                    describe(&h),
                    s.controllers.0[i].name,
                    s.controllers.0[i].role.as_str(),
                );
                bound[i] = Some(Bound {
                    id: h.publisher_id(),
                    hello: h,
                });
            }
        }
        subscribers_ready = ipc::subscriber_count(&s.sensor) >= want_subs
            && ipc::subscriber_count(&s.truth) + 1 >= want_subs;
        let all_there = bound
            .iter()
            .zip(&s.commands)
            .all(|(b, f)| b.as_ref().is_some_and(|b| ipc::has_publisher(f, b.id)));
        if all_there && subscribers_ready {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    if term.requested() {
        bail!("interrupted while waiting for the controller");
    }
    let missing: Vec<&str> = bound
        .iter()
        .zip(s.controllers.iter())
        .filter(|(b, _)| b.is_none())
        .map(|(_, c)| c.name.as_str())
        .collect();
    if !missing.is_empty() {
        let which = if s.commands.len() == 1 {
            "no controller announced itself".to_string()
        } else {
            format!(
                "the controller(s) {} did not announce themselves",
                missing.join(", ")
            )
        };
        bail!(
            "{which} on maglev/{ns}/handshake within {timeout_ms} ms (connect_timeout_ms): \
             a controller must open the plant's streams and publish its Handshake before the plant starts \
             (see docs/controllers.md)"
        );
    }
    let bound: BoundAll = bound.into_iter().flatten().collect();
    for ((b, f), c) in bound.iter().zip(&s.commands).zip(s.controllers.iter()) {
        if !ipc::has_publisher(f, b.id) {
            bail!(
                "the controller `{}` that announced itself ({}) has no command publisher on {}",
                c.name,
                describe(&b.hello),
                maglev_types::command_service_name(ns, &c.name)
            );
        }
    }
    if !subscribers_ready {
        tracing::warn!(
            "plant: fewer than {want_subs} sensor subscribers after {timeout_ms} ms (the logger?); starting anyway"
        );
    }
    // Each align stream's subscribers (its controller, the logger) are there by
    // now: connected before the clock starts, not at a switch in the loop.
    let subs = ports.command_subs.iter().map(ipc::update_connections);
    let aligns = ports.align_pubs.iter().map(ipc::update_connections);
    for r in [
        ipc::update_connections(&ports.sensor_pub),
        ipc::update_connections(&ports.truth_pub),
        tel.update_connections(),
    ]
    .into_iter()
    .chain(subs)
    .chain(aligns)
    {
        if let Err(e) = r {
            tracing::warn!("plant: {e}; the loop will retry on each send");
        }
    }
    // What a watcher waits for to know that the clock runs (the tests that kill
    // a service mid-run).
    tracing::info!(
        "plant: {} controller(s) bound, {} sensor subscriber(s): the loop starts",
        bound.len(),
        ipc::subscriber_count(&s.sensor)
    );
    Ok(bound)
}

/// Which controller the announcement `h` (sent by the handshake publisher
/// `sender`) is, if it passes every check: the one whose command stream holds
/// its command publisher. A refusal is evented (and logged); a contract mismatch
/// ends the plant.
fn admit<M: PlantModel>(
    s: &Streams<M>,
    tel: &mut Telemetry,
    h: &Handshake,
    sender: u128,
    opts: &PlantOptions,
) -> Result<Option<usize>> {
    let i = slot_of(s, h);
    let checked = h
        .validate(&M::Machine::DESC, opts.nonce)
        .and_then(|()| origin(s, i, sender, h, opts.launcher_pid).check(h));
    match checked {
        Ok(()) => Ok(Some(i)),
        Err(r) => {
            refuse(tel, h, r.reason);
            if r.reason == refusal::CONTRACT_MISMATCH {
                bail!(
                    "contract mismatch with the controller (pid {}, runner {}): {}",
                    h.pid,
                    runner::name(h.runner),
                    r.detail
                );
            }
            tracing::warn!("plant: refused an announcement ({}): {r}", describe(h));
            Ok(None)
        }
    }
}

/// The controller whose command stream holds the command publisher `h`
/// announces (the first, whose check then names the publisher a ghost, if none
/// does).
pub(super) fn slot_of<M: PlantModel>(s: &Streams<M>, h: &Handshake) -> usize {
    let id = h.publisher_id();
    s.commands
        .iter()
        .position(|f| ipc::has_publisher(f, id))
        .unwrap_or(0)
}

/// Publishes `controller_bound` for `h`, the controller number `slot` of
/// `[[controllers]]`, at `tick`.
pub(super) fn announce_bound(tel: &mut Telemetry, h: &Handshake, slot: usize, tick: u64, sim: u64) {
    let [lo, hi] = maglev_types::split_u128(h.publisher_id());
    let version_and_slot = u64::from(h.contract_version) | ((slot as u64) << 32);
    tel.event(
        event_kind::CONTROLLER_BOUND,
        tick,
        sim,
        f64::from(h.pid),
        [u64::from(h.runner), version_and_slot, lo, hi],
    );
}

/// Who stands behind the announcement `h`, sent by the publisher `sender` of the
/// handshake stream.
pub(super) fn origin<M: PlantModel>(
    s: &Streams<M>,
    slot: usize,
    sender: u128,
    h: &Handshake,
    root: Option<u32>,
) -> Origin {
    Origin::of(&s.hello, &s.commands[slot], sender, h, root)
}

/// A readable line about a controller's announcement.
pub(super) fn describe(h: &Handshake) -> String {
    format!(
        "pid {}, runner {} ({}), contract v{}, sensor `{}` ({} B), command `{}` ({} B)",
        h.pid,
        runner::name(h.runner),
        fixed_to_string(&h.runner_name),
        h.contract_version,
        fixed_to_string(&h.sensor_type_name),
        h.sensor_type_size,
        fixed_to_string(&h.command_type_name),
        h.command_type_size,
    )
}

/// Publishes `handshake_refused` for `h` with the `refusal` code `why`.
pub(super) fn refuse(tel: &mut Telemetry, h: &Handshake, why: u32) {
    tel.event(
        event_kind::HANDSHAKE_REFUSED,
        0,
        0,
        f64::from(h.pid),
        [u64::from(why), 0, 0, 0],
    );
}
