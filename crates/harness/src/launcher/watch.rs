//! The launcher on the run's events stream: when the plant binds a controller,
//! what the console should say about the plant's events, and the launcher's own
//! events (a controller restart).

use super::ExitRecord;

/// The launcher on the events stream: watches the plant's events for the moment it
/// binds a controller (the stream keeps its recent history), and publishes its own
/// (a controller restart) for the logger to record.
pub(super) struct BindWatch {
    namespace: String,
    node: Option<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>>,
    sub: Option<(
        maglev_runtime::ipc::Factory<maglev_types::Event>,
        maglev_runtime::ipc::Sub<maglev_types::Event>,
    )>,
    publisher: Option<maglev_runtime::ipc::Pub<maglev_types::Event>>,
    /// Only a `controller_bound` of the run's own plant counts.
    publishers: maglev_runtime::origin::RunPublishers,
    pub(super) bound: bool,
    /// The pids of every controller the plant bound (`controller_bound`).
    pub(super) bound_pids: Vec<u32>,
    /// Lines for the console from the plant's events (a lockstep plant still
    /// waiting for its controller, a wall-clock limit), taken by the supervision.
    pub(super) notices: Vec<String>,
}

impl BindWatch {
    pub(super) fn new(namespace: &str) -> Self {
        BindWatch {
            namespace: namespace.to_string(),
            node: maglev_runtime::ipc::node("maglev-launcher").ok(),
            sub: None,
            publisher: None,
            publishers: maglev_runtime::origin::RunPublishers::of_this_process(),
            bound: false,
            bound_pids: Vec::new(),
            notices: Vec::new(),
        }
    }

    /// Looks for the events stream (once the plant created it), the bind event and
    /// the events the console shows, published by the plant (`plant`: its pid).
    pub(super) fn poll(&mut self, plant: u32) {
        use maglev_types::{Stream, event_kind, service_id};
        if self.sub.is_none()
            && let Some(node) = &self.node
        {
            let now = maglev_runtime::now_ns();
            if let Ok(f) = maglev_runtime::ipc::open_existing::<maglev_types::Event>(
                node,
                &self.namespace,
                Stream::Events,
                now,
                &|| true,
            ) {
                self.publisher =
                    maglev_runtime::ipc::publisher(&f, &self.namespace, Stream::Events, "launcher")
                        .ok();
                self.sub = maglev_runtime::ipc::subscriber(&f, &self.namespace, Stream::Events)
                    .ok()
                    .map(|s| (f, s));
            }
        }
        if let Some((f, sub)) = &self.sub {
            self.publishers.learn(f);
            while let Ok(Some((e, from))) = maglev_runtime::ipc::receive_with_origin(sub) {
                if e.service != service_id::PLANT
                    || !self.publishers.is_own_as(f, from, Some(plant))
                {
                    continue;
                }
                match e.kind {
                    event_kind::CONTROLLER_BOUND => {
                        self.bound = true;
                        self.bound_pids.push(e.value as u32);
                    }
                    event_kind::CONTROLLER_WAITING => self.notices.push(format!(
                        "tick {}: waiting for the controller, pid {}, alive, {:.0} s",
                        e.tick, e.a[0], e.value
                    )),
                    event_kind::WALL_LIMIT => self.notices.push(format!(
                        "the wall-clock limit (run.lockstep_wall_limit_ms) ended the run at tick {} after {:.1} s",
                        e.tick, e.value
                    )),
                    _ => {}
                }
            }
        }
    }
}

impl BindWatch {
    /// Drops the ports and keeps the node (to be dropped once the services are
    /// stopped: dropping it while they ran stalled the stop, docs/decisions.md).
    pub(super) fn into_node(self) -> Option<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>> {
        let BindWatch {
            node,
            sub,
            publisher,
            ..
        } = self;
        drop(sub);
        drop(publisher);
        node
    }

    /// Publishes `controller_restarted` (restart `n`, how the previous process
    /// ended, the new pid); the run goes on if it cannot.
    pub(super) fn announce_restart(&self, n: usize, ended: &ExitRecord, pid: u32) {
        use maglev_types::{Event, event_kind, service_id};
        let Some(p) = &self.publisher else {
            return;
        };
        let code = ended
            .code
            .and_then(|c| u64::try_from(c).ok())
            .unwrap_or(u64::MAX);
        let signal = ended
            .signal
            .and_then(|s| u64::try_from(s).ok())
            .unwrap_or(0);
        let e = Event {
            service: service_id::LAUNCHER,
            kind: event_kind::CONTROLLER_RESTARTED,
            publish_time_ns: maglev_runtime::now_ns(),
            value: f64::from(pid),
            a: [n as u64, code, signal, 0],
            ..Event::default()
        };
        if let Err(err) = maglev_runtime::ipc::send(p, e) {
            tracing::warn!("could not publish the controller restart: {err}");
        }
    }
}
