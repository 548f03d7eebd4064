//! The plant's streams (it creates every one of its namespace) and the binding of
//! the controller: the clock starts only once a controller has announced itself
//! with the launcher's nonce and a matching contract, from its own process (the
//! pid it claims), with its own command publisher, as one of the run's processes
//! (`--launcher-pid`: [`maglev_runtime::origin`]), and the expected subscribers are
//! there.

use std::time::Duration;

use anyhow::{Result, bail};
use maglev_runtime::config::RunSection;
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

/// The controller the plant accepted.
#[derive(Debug, Clone)]
pub(super) struct Bound {
    pub(super) hello: Handshake,
    pub(super) id: u128,
}

/// The namespace's streams, which the plant owns (they live as long as the run).
pub(super) struct Streams<M: PlantModel> {
    /// The handshake stream (whose publishers say who announced).
    pub(super) hello: Factory<Handshake>,
    pub(super) sensor: Factory<Sensor<M>>,
    pub(super) command: Factory<Command<M>>,
    pub(super) truth: Factory<Truth<M>>,
    pub(super) stats: Factory<LoopStats>,
    pub(super) events: Factory<Event>,
}

/// The plant's own ports on them, which the loop takes.
pub(super) struct Ports<M: PlantModel> {
    pub(super) hello_sub: Sub<Handshake>,
    pub(super) sensor_pub: Pub<Sensor<M>>,
    pub(super) truth_pub: Pub<Truth<M>>,
    pub(super) command_sub: Sub<Command<M>>,
}

/// Creates every stream of `ns` (refusing to start if one exists already). The
/// handshake stream and its subscriber come first, so that no announcement can
/// precede the subscriber.
pub(super) fn create_streams<M: PlantModel>(
    node: &ipc::IpcNode,
    ns: &str,
) -> Result<(Streams<M>, Ports<M>)> {
    let hello = ipc::create_stream::<Handshake>(node, ns, Stream::Handshake)?;
    let hello_sub = ipc::subscriber(&hello, ns, Stream::Handshake)?;
    let sensor = ipc::create_stream::<Sensor<M>>(node, ns, Stream::Sensor)?;
    let command = ipc::create_stream::<Command<M>>(node, ns, Stream::Command)?;
    let truth = ipc::create_stream::<Truth<M>>(node, ns, Stream::Truth)?;
    let stats = ipc::create_stream::<LoopStats>(node, ns, Stream::Stats)?;
    let events = ipc::create_stream::<Event>(node, ns, Stream::Events)?;
    let sensor_pub = ipc::publisher(&sensor, ns, Stream::Sensor, "plant")?;
    let truth_pub = ipc::publisher(&truth, ns, Stream::Truth, "plant")?;
    let command_sub = ipc::subscriber(&command, ns, Stream::Command)?;
    let ports = Ports {
        hello_sub,
        sensor_pub,
        truth_pub,
        command_sub,
    };
    let streams = Streams {
        hello,
        sensor,
        command,
        truth,
        stats,
        events,
    };
    Ok((streams, ports))
}

/// Waits for the controller's announcement (and its command publisher) and for
/// the expected subscribers, within `connect_timeout_ms`.
pub(super) fn wait_for_controller<M: PlantModel>(
    s: &Streams<M>,
    ports: &Ports<M>,
    tel: &mut Telemetry,
    term: &Termination,
    opts: &PlantOptions,
    run: &RunSection,
) -> Result<Bound> {
    let machine = &M::Machine::DESC;
    let ns = run.namespace.as_str();
    let want_subs = opts.wait_for_subscribers.max(1);
    let timeout_ms = run.connect_timeout_ms;
    let connect_deadline = now_ns().saturating_add(timeout_ms.saturating_mul(1_000_000));
    let mut bound: Option<Bound> = None;
    let mut subscribers_ready = false;
    while now_ns() < connect_deadline && !term.requested() {
        while let Some((h, sender)) = ipc::receive_with_origin(&ports.hello_sub)? {
            let checked = h
                .validate(machine, opts.nonce)
                .and_then(|()| origin(s, sender, &h, opts.launcher_pid).check(&h));
            if let Err(r) = checked {
                refuse(tel, &h, r.reason);
                if r.reason == refusal::CONTRACT_MISMATCH {
                    bail!(
                        "contract mismatch with the controller (pid {}, runner {}): {}",
                        h.pid,
                        runner::name(h.runner),
                        r.detail
                    );
                }
                tracing::warn!("plant: refused an announcement ({}): {r}", describe(&h));
                continue;
            }
            if bound.is_some() {
                refuse(tel, &h, refusal::ALREADY_BOUND);
                tracing::warn!(
                    "plant: a second controller announced itself ({}); refused",
                    describe(&h)
                );
                continue;
            }
            let id = h.publisher_id();
            let [lo, hi] = maglev_types::split_u128(id);
            tel.event(
                event_kind::CONTROLLER_BOUND,
                0,
                0,
                f64::from(h.pid),
                [u64::from(h.runner), u64::from(h.contract_version), lo, hi],
            );
            tracing::info!("plant: bound the controller {}", describe(&h));
            bound = Some(Bound { hello: h, id });
        }
        subscribers_ready = ipc::subscriber_count(&s.sensor) >= want_subs
            && ipc::subscriber_count(&s.truth) + 1 >= want_subs;
        if let Some(b) = &bound
            && ipc::has_publisher(&s.command, b.id)
            && subscribers_ready
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    if term.requested() {
        bail!("interrupted while waiting for the controller");
    }
    let Some(bound) = bound else {
        bail!(
            "no controller announced itself on maglev/{ns}/handshake within {timeout_ms} ms (connect_timeout_ms): \
             a controller must open the plant's streams and publish its Handshake before the plant starts \
             (see docs/controllers.md)"
        );
    };
    if !ipc::has_publisher(&s.command, bound.id) {
        bail!(
            "the controller that announced itself ({}) has no command publisher on maglev/{ns}/command",
            describe(&bound.hello)
        );
    }
    if !subscribers_ready {
        tracing::warn!(
            "plant: fewer than {want_subs} sensor subscribers after {timeout_ms} ms (the logger?); starting anyway"
        );
    }
    for r in [
        ipc::update_connections(&ports.sensor_pub),
        ipc::update_connections(&ports.truth_pub),
        ipc::update_connections(&ports.command_sub),
        tel.update_connections(),
    ] {
        if let Err(e) = r {
            tracing::warn!("plant: {e}; the loop will retry on each send");
        }
    }
    Ok(bound)
}

/// Who stands behind the announcement `h`, sent by the publisher `sender` of the
/// handshake stream.
pub(super) fn origin<M: PlantModel>(
    s: &Streams<M>,
    sender: u128,
    h: &Handshake,
    root: Option<u32>,
) -> Origin {
    Origin::of(&s.hello, &s.command, sender, h, root)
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
