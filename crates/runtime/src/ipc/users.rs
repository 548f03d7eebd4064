//! Who uses a namespace: the live processes attached to its streams, for
//! refusing a second run on a live namespace before anything starts.

use iceoryx2::node::Node;
use iceoryx2::prelude::{ZeroCopySend, ipc};
use maglev_types::{Stream, service_name};

use super::{existing_service, open_existing};

/// The live processes attached to stream `stream` of `namespace`, as
/// `node name (pid N)`, if the stream exists (set-up code: allocates).
fn attached<T>(node: &Node<ipc::Service>, namespace: &str, stream: Stream) -> Option<Vec<String>>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    use iceoryx2::node::{NodeState, NodeView as _};
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::service::port_factory::PortFactory as _;
    let f = open_existing::<T>(node, namespace, stream, 0, &|| true).ok()?;
    let mut who = Vec::new();
    let _ = f.nodes(|state| {
        if let NodeState::Alive(view) = state {
            let pid = view
                .id()
                .pid::<ipc::Service>()
                .map_or("?".to_string(), |p| p.value().to_string());
            let name = view
                .details()
                .as_ref()
                .map_or("?".to_string(), |d| d.name().to_string());
            let entry = format!("{name} (pid {pid})");
            if !who.contains(&entry) {
                who.push(entry);
            }
        }
        CallbackProgression::Continue
    });
    Some(who)
}

/// Who uses `namespace` now: every existing maglev stream of it with the live
/// processes attached (empty when the namespace is free). For refusing a second
/// run on a live namespace before anything starts.
pub fn namespace_users(node: &Node<ipc::Service>, namespace: &str) -> Vec<(String, Vec<String>)> {
    use maglev_types::{Event, Handshake, LoopStats, Machine, MachineKind};
    // The machine streams: whichever machine's types they carry.
    let any = |stream: Stream| {
        MachineKind::ALL.iter().find_map(|m| {
            maglev_types::with_machine!(*m, M => match stream {
                Stream::Sensor => attached::<<M as Machine>::Sensor>(node, namespace, stream),
                Stream::Command => attached::<<M as Machine>::Command>(node, namespace, stream),
                _ => attached::<<M as Machine>::Truth>(node, namespace, stream),
            })
        })
    };
    let mut out = Vec::new();
    for stream in Stream::ALL {
        let who = match stream {
            Stream::Sensor | Stream::Command | Stream::Truth => any(stream),
            Stream::Stats => attached::<LoopStats>(node, namespace, stream),
            Stream::Events => attached::<Event>(node, namespace, stream),
            Stream::Handshake => attached::<Handshake>(node, namespace, stream),
        };
        let name = service_name(namespace, stream);
        match who {
            Some(w) => out.push((name, w)),
            // It exists but with another payload (a foreign process made it).
            None if existing_service(&name).is_some() => {
                out.push((name, vec!["a process with another payload type".into()]));
            }
            None => {}
        }
    }
    out
}
