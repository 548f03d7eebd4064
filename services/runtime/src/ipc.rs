//! iceoryx2 plumbing shared by the services: one node per process, and the three
//! publish-subscribe services of a namespace opened with the same attributes by
//! everybody (a mismatch would make `open_or_create` fail).
//!
//! Attributes: one publisher per stream — in particular only one controller may
//! command the plant — up to [`MAX_SUBSCRIBERS`] subscribers, deep subscriber
//! buffers with **safe overflow** (a slow subscriber loses its oldest samples, the
//! publisher never blocks), no history.

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ZeroCopySend, ipc};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use maglev_types::{Stream, service_name};

/// A publisher of one of our streams.
pub type Pub<T> = Publisher<ipc::Service, T, ()>;
/// A subscriber of one of our streams.
pub type Sub<T> = Subscriber<ipc::Service, T, ()>;

/// What our payloads are: plain, copyable, shareable.
pub trait Payload: ZeroCopySend + core::fmt::Debug + Copy + 'static {}
impl<T: ZeroCopySend + core::fmt::Debug + Copy + 'static> Payload for T {}

/// Copies `value` into a loaned shared-memory sample and sends it (no allocation).
#[inline]
pub fn send<T: Payload>(p: &Pub<T>, value: T) -> Result<(), IpcError> {
    p.send_copy(value)
        .map(|_| ())
        .map_err(|e| IpcError::Send(e.to_string()))
}

/// [`send`] for the loop: a failure (e.g. a subscriber whose connection cannot be
/// built) neither allocates nor stops the caller; it returns `false`, to be counted.
#[inline]
pub fn try_send<T: Payload>(p: &Pub<T>, value: T) -> bool {
    p.send_copy(value).is_ok()
}

/// Builds the connections of `port` to every peer present now. iceoryx2 does this
/// lazily on the first send or receive after a peer appears (creating shared
/// memory, formatting names): calling it once before the loop keeps that cost out
/// of the first ticks.
pub fn update_connections(
    port: &impl iceoryx2::port::update_connections::UpdateConnections,
) -> Result<(), IpcError> {
    port.update_connections()
        .map_err(|e| IpcError::Connect(format!("{e:?}")))
}

/// The next queued sample, copied out (`None` when the queue is empty).
#[inline]
pub fn receive<T: Payload>(s: &Sub<T>) -> Result<Option<T>, IpcError> {
    match s.receive() {
        Ok(Some(sample)) => Ok(Some(*sample.payload())),
        Ok(None) => Ok(None),
        Err(e) => Err(IpcError::Receive(e.to_string())),
    }
}

/// The factory of one of our streams.
pub type Factory<T> = PortFactory<ipc::Service, T, ()>;

/// Publishers currently connected to a stream.
pub fn publisher_count<T: Payload>(f: &Factory<T>) -> usize {
    use iceoryx2::service::port_factory::PortFactory as _;
    f.dynamic_config().number_of_publishers()
}

/// Subscribers currently connected to a stream.
pub fn subscriber_count<T: Payload>(f: &Factory<T>) -> usize {
    use iceoryx2::service::port_factory::PortFactory as _;
    f.dynamic_config().number_of_subscribers()
}

/// Removes the stale resources of every dead iceoryx2 node on this host (processes
/// that died without cleaning up); returns how many nodes were cleaned.
pub fn cleanup_dead_nodes() -> usize {
    use iceoryx2::node::NodeState;
    use iceoryx2::prelude::CallbackProgression;
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    dead.into_iter()
        .filter(|v| v.clone().try_remove_stale_resources().is_ok())
        .count()
}

/// Subscribers per stream (controller, logger, spare ones for tools).
pub const MAX_SUBSCRIBERS: usize = 8;
/// Buffer depth of every subscriber, samples (0.4 s of 10 kHz frames).
pub const SUBSCRIBER_BUFFER: usize = 4096;

/// iceoryx2 errors, with the context of what was being set up.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// Node creation failed.
    #[error("creating the iceoryx2 node `{name}`: {message}")]
    Node {
        /// Node name.
        name: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A service could not be opened or created.
    #[error("opening service `{service}`: {message}")]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
    /// The stream already has its one publisher.
    #[error(
        "`{service}` already has a publisher: another {role} is running in namespace `{namespace}` (only one may publish it at a time)"
    )]
    AlreadyPublished {
        /// Service name.
        service: String,
        /// Who publishes this stream (`controller`, `plant`).
        role: &'static str,
        /// Namespace.
        namespace: String,
    },
    /// Sending failed.
    #[error("sending: {0}")]
    Send(String),
    /// Receiving failed.
    #[error("receiving: {0}")]
    Receive(String),
    /// Connecting a port to its peers failed.
    #[error("connecting to the peers: {0}")]
    Connect(String),
    /// Port creation failed.
    #[error("creating a port on `{service}`: {message}")]
    Port {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
}

/// Sets iceoryx2's own log level to errors (its warnings about the default config are noise here).
pub fn quiet_iceoryx() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
}

/// The iceoryx2 configuration of every maglev process: the defaults (no config-file
/// lookup), except that a node does not try to clean up other, dead nodes when it is
/// dropped: exiting services must not wait on each other's clean-up; the launcher
/// reaps dead nodes explicitly ([`cleanup_dead_nodes`]).
pub fn config() -> &'static iceoryx2::prelude::Config {
    static CONFIG: std::sync::OnceLock<iceoryx2::prelude::Config> = std::sync::OnceLock::new();
    CONFIG.get_or_init(|| {
        let mut c = iceoryx2::prelude::Config::default();
        c.global.node.cleanup_dead_nodes_on_destruction = false;
        c
    })
}

/// Creates this process's node.
pub fn node(name: &str) -> Result<Node<ipc::Service>, IpcError> {
    let err = |message: String| IpcError::Node {
        name: name.to_string(),
        message,
    };
    let node_name = name.try_into().map_err(|e| err(format!("{e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config())
        .create::<ipc::Service>()
        .map_err(|e| err(e.to_string()))
}

/// Opens (or creates) `stream` of `namespace` with the shared attributes.
pub fn open_stream<T>(
    node: &Node<ipc::Service>,
    namespace: &str,
    stream: Stream,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + core::fmt::Debug + 'static,
{
    let service = service_name(namespace, stream);
    let err = |message: String| IpcError::Service {
        service: service.clone(),
        message,
    };
    let name = service
        .as_str()
        .try_into()
        .map_err(|e| err(format!("{e:?}")))?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .max_publishers(stream.max_publishers())
        .max_subscribers(MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .history_size(stream.history())
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| err(e.to_string()))
}

/// The one publisher of a stream; a second one gets [`IpcError::AlreadyPublished`].
pub fn publisher<T>(
    factory: &PortFactory<ipc::Service, T, ()>,
    namespace: &str,
    stream: Stream,
    role: &'static str,
) -> Result<Publisher<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + core::fmt::Debug + 'static,
{
    let service = service_name(namespace, stream);
    factory.publisher_builder().create().map_err(|e| match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => IpcError::AlreadyPublished {
            service: service.clone(),
            role,
            namespace: namespace.to_string(),
        },
        other => IpcError::Port {
            service: service.clone(),
            message: other.to_string(),
        },
    })
}

/// A subscriber with the full buffer depth.
pub fn subscriber<T>(
    factory: &PortFactory<ipc::Service, T, ()>,
    namespace: &str,
    stream: Stream,
) -> Result<Subscriber<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + core::fmt::Debug + 'static,
{
    factory
        .subscriber_builder()
        .buffer_size(SUBSCRIBER_BUFFER)
        .create()
        .map_err(|e| IpcError::Port {
            service: service_name(namespace, stream),
            message: e.to_string(),
        })
}
