//! iceoryx2 plumbing shared by the services: one node per process, and the
//! publish-subscribe services of a namespace, which the plant creates
//! ([`create_stream`], refusing a stream that exists already) and every other
//! process opens ([`open_existing`], waiting for it and naming a payload mismatch).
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
/// A process's iceoryx2 node (made by [`node`]).
pub type IpcNode = Node<ipc::Service>;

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

/// The next queued sample, copied out, with the iceoryx2 id of the publisher that
/// sent it (`UniquePublisherId` as a u128, from the sample's header).
#[inline]
pub fn receive_with_origin<T: Payload>(s: &Sub<T>) -> Result<Option<(T, u128)>, IpcError> {
    match s.receive() {
        Ok(Some(sample)) => Ok(Some((
            *sample.payload(),
            sample.header().publisher_id().value(),
        ))),
        Ok(None) => Ok(None),
        Err(e) => Err(IpcError::Receive(e.to_string())),
    }
}

/// Whether `s` has a sample waiting (an error counts as yes: the caller's next
/// receive reports it).
#[inline]
pub fn has_samples<T: Payload>(s: &Sub<T>) -> bool {
    s.has_samples().unwrap_or(true)
}

/// The iceoryx2 id of a publisher (`UniquePublisherId` as a u128).
pub fn publisher_id<T: Payload>(p: &Pub<T>) -> u128 {
    p.id().value()
}

/// Whether the publisher with id `id` is still connected to the stream. Walks the
/// stream's publisher table in shared memory: no allocation, no system call.
pub fn has_publisher<T: Payload>(f: &Factory<T>, id: u128) -> bool {
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::service::port_factory::PortFactory as _;
    let mut found = false;
    f.dynamic_config().list_publishers(|d| {
        if d.publisher_id.value() == id {
            found = true;
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    found
}

/// The process id of the first publisher of a stream (the plant, for the streams it
/// publishes), if it has one.
pub fn publisher_pid<T: Payload>(f: &Factory<T>) -> Option<u32> {
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::service::port_factory::PortFactory as _;
    let mut pid = None;
    f.dynamic_config().list_publishers(|d| {
        pid = d
            .node_id
            .pid::<ipc::Service>()
            .ok()
            .and_then(|p| u32::try_from(p.value()).ok());
        if pid.is_some() {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    pid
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

/// [`cleanup_dead_nodes`], saying on the console how many `service` removed (off
/// the loops: at start and at the end).
pub fn cleanup_dead_nodes_logged(service: &str) -> usize {
    let cleaned = cleanup_dead_nodes();
    if cleaned > 0 {
        tracing::info!("{service}: removed the resources of {cleaned} dead iceoryx2 node(s)");
    }
    cleaned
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
    /// The services of this host could not be listed.
    #[error("listing iceoryx2 services: {0}")]
    List(String),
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
    /// The stream does not exist (its owner, the plant, has not created it).
    #[error("`{service}` was not created in time: is the plant running in this namespace?")]
    NotCreated {
        /// Service name.
        service: String,
    },
    /// The stream exists with another payload type.
    #[error("`{service}`: contract mismatch: {message}")]
    Mismatch {
        /// Service name.
        service: String,
        /// What was expected and found.
        message: String,
    },
    /// The plant found its stream already there.
    #[error(
        "`{service}` exists already, so the plant does not own it and refuses to start: {differences}"
    )]
    AlreadyExists {
        /// Service name.
        service: String,
        /// The attributes that differ.
        differences: String,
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

/// The names of the maglev iceoryx2 services on this host (of one namespace, if
/// given), sorted.
pub fn list_services(namespace: Option<&str>) -> Result<Vec<String>, IpcError> {
    use iceoryx2::prelude::{CallbackProgression, Service as _};
    quiet_iceoryx();
    // The domain is checked as for a node: a bad MAGLEV_IOX_DOMAIN is refused,
    // not silently listed as the default one.
    domain()?;
    let prefix = match namespace {
        Some(n) => format!("maglev/{n}/"),
        None => "maglev/".to_string(),
    };
    let mut found = Vec::new();
    ipc::Service::list(config(), |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&prefix) {
            found.push(name);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List(format!("{e:?}")))?;
    found.sort();
    Ok(found)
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
        if let Ok(Some(domain)) = domain() {
            let prefix = format!("iox2_{domain}_");
            use iceoryx2::prelude::SemanticString as _;
            if let Ok(p) = iceoryx2::prelude::FileName::new(prefix.as_bytes()) {
                c.global.prefix = p;
            }
        }
        c
    })
}

/// Removes what iceoryx2 keeps of the domain `domain` between its processes:
/// its global management segment (a node counter,
/// `/dev/shm/iox2_<domain>_*.global_mgmt`, which iceoryx2 creates mode 0666 and
/// never removes). Only for a domain made for one run (`--via-zenoh`'s
/// `z<launcher pid>`), once every process of it has ended; returns how many files
/// were removed. Its lockstep doorbells: [`crate::doorbell::remove_domain`].
pub fn remove_domain_leftovers(domain: &str) -> usize {
    crate::files::remove_matching(
        std::path::Path::new("/dev/shm"),
        &format!("iox2_{domain}_"),
        ".global_mgmt",
    )
}

/// The environment variable naming this process's iceoryx2 domain.
pub const DOMAIN_ENV: &str = "MAGLEV_IOX_DOMAIN";

/// The iceoryx2 domain of this process, from [`DOMAIN_ENV`]: processes of
/// different domains on one host do not see each other's services (their shared
/// memory and files carry the prefix `iox2_<domain>_`; unset or empty: the default
/// domain, prefix `iox2_`). A name is 1 to 16 characters of a-z, 0-9 and `_`.
pub fn domain() -> Result<Option<String>, IpcError> {
    let Some(v) = std::env::var_os(DOMAIN_ENV) else {
        return Ok(None);
    };
    let v = v.to_string_lossy().into_owned();
    if v.is_empty() {
        return Ok(None);
    }
    let ok = v.len() <= 16
        && v.bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_');
    if ok {
        Ok(Some(v))
    } else {
        Err(IpcError::Node {
            name: DOMAIN_ENV.to_string(),
            message: format!(
                "{DOMAIN_ENV} = {v:?}: an iceoryx2 domain is 1 to 16 characters of a-z, 0-9 and _"
            ),
        })
    }
}

/// Creates this process's node.
pub fn node(name: &str) -> Result<Node<ipc::Service>, IpcError> {
    let err = |message: String| IpcError::Node {
        name: name.to_string(),
        message,
    };
    let node_name = name.try_into().map_err(|e| err(format!("{e:?}")))?;
    // An invalid domain is refused here, before any stream exists.
    domain()?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config())
        .create::<ipc::Service>()
        .map_err(|e| err(e.to_string()))
}

/// The attributes and payload of an existing publish-subscribe service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceAttributes {
    /// iceoryx2 type name of the payload.
    pub type_name: String,
    /// Payload size, bytes.
    pub size: usize,
    /// Payload alignment, bytes.
    pub align: usize,
    /// Maximum publishers.
    pub max_publishers: usize,
    /// Maximum subscribers.
    pub max_subscribers: usize,
    /// Subscriber buffer depth, samples.
    pub subscriber_max_buffer_size: usize,
    /// History, samples.
    pub history_size: usize,
    /// Safe overflow (a slow subscriber loses its oldest samples).
    pub safe_overflow: bool,
}

impl ServiceAttributes {
    /// The attributes every maglev process expects of `stream` carrying `p`.
    pub fn expected(stream: Stream, p: &maglev_types::PayloadDesc) -> Self {
        ServiceAttributes {
            type_name: p.type_name.to_string(),
            size: p.size,
            align: p.align,
            max_publishers: stream.max_publishers(),
            max_subscribers: MAX_SUBSCRIBERS,
            subscriber_max_buffer_size: SUBSCRIBER_BUFFER,
            history_size: stream.history(),
            safe_overflow: true,
        }
    }

    /// The attributes that differ from `want`, as `name: found X, expected Y`.
    pub fn differences(&self, want: &ServiceAttributes) -> Vec<String> {
        let mut d = Vec::new();
        let mut cmp = |name: &str, found: String, expected: String| {
            if found != expected {
                d.push(format!("{name}: found {found}, expected {expected}"));
            }
        };
        cmp(
            "payload type name",
            self.type_name.clone(),
            want.type_name.clone(),
        );
        cmp("payload size", self.size.to_string(), want.size.to_string());
        cmp(
            "payload alignment",
            self.align.to_string(),
            want.align.to_string(),
        );
        cmp(
            "max publishers",
            self.max_publishers.to_string(),
            want.max_publishers.to_string(),
        );
        cmp(
            "max subscribers",
            self.max_subscribers.to_string(),
            want.max_subscribers.to_string(),
        );
        cmp(
            "subscriber buffer",
            self.subscriber_max_buffer_size.to_string(),
            want.subscriber_max_buffer_size.to_string(),
        );
        cmp(
            "history",
            self.history_size.to_string(),
            want.history_size.to_string(),
        );
        cmp(
            "safe overflow",
            self.safe_overflow.to_string(),
            want.safe_overflow.to_string(),
        );
        d
    }
}

/// The attributes of the existing publish-subscribe service `name`, if there is one
/// (set-up code: allocates).
pub fn existing_service(name: &str) -> Option<ServiceAttributes> {
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::service::Service as _;
    use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
    let mut found = None;
    let _ = ipc::Service::list(config(), |s| {
        if s.static_details.name().as_str() == name
            && let MessagingPattern::PublishSubscribe(c) = s.static_details.messaging_pattern()
        {
            let t = &c.message_type_details().payload;
            found = Some(ServiceAttributes {
                type_name: t.type_name().to_string(),
                size: t.size(),
                align: t.alignment(),
                max_publishers: c.max_publishers(),
                max_subscribers: c.max_subscribers(),
                subscriber_max_buffer_size: c.subscriber_max_buffer_size(),
                history_size: c.history_size(),
                safe_overflow: c.has_safe_overflow(),
            });
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    found
}

/// Opens `stream` of `namespace`, which its owner (the plant) creates: waits for it
/// to appear until `deadline_ns` (CLOCK_MONOTONIC) or until `stop()` says so. A
/// stream that exists with another payload fails at once, naming what this process
/// speaks and what it found.
pub fn open_existing<T>(
    node: &Node<ipc::Service>,
    namespace: &str,
    stream: Stream,
    deadline_ns: u64,
    stop: &dyn Fn() -> bool,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    open_existing_at(
        node,
        service_name(namespace, stream),
        stream,
        deadline_ns,
        stop,
    )
}

/// [`open_existing`] of the command stream of the controller `name`
/// ([`maglev_types::command_service_name`]).
pub fn open_command_stream<T>(
    node: &Node<ipc::Service>,
    namespace: &str,
    name: &str,
    deadline_ns: u64,
    stop: &dyn Fn() -> bool,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    let service = maglev_types::command_service_name(namespace, name);
    open_existing_at(node, service, Stream::Command, deadline_ns, stop)
}

/// The align stream of the controller `name`
/// ([`maglev_types::align_service_name`]), if the plant created it: looked for
/// once, not waited for (the plant creates it before the sensor stream, so a
/// controller that found the sensor stream finds it too; a bridge does not
/// forward it, and a controller behind one has none).
pub fn open_align_stream<T>(
    node: &Node<ipc::Service>,
    namespace: &str,
    name: &str,
) -> Result<Option<PortFactory<ipc::Service, T, ()>>, IpcError>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    let service = maglev_types::align_service_name(namespace, name);
    match open_existing_at(node, service, Stream::Command, 0, &|| true) {
        Ok(f) => Ok(Some(f)),
        Err(IpcError::NotCreated { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

/// [`open_existing`] of the service `service`, a stream of the kind `stream`.
fn open_existing_at<T>(
    node: &Node<ipc::Service>,
    service: String,
    stream: Stream,
    deadline_ns: u64,
    stop: &dyn Fn() -> bool,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
    let err = |message: String| IpcError::Service {
        service: service.clone(),
        message,
    };
    let name = service
        .as_str()
        .try_into()
        .map_err(|e| err(format!("{e:?}")))?;
    loop {
        match node.service_builder(&name).publish_subscribe::<T>().open() {
            Ok(f) => return Ok(f),
            Err(E::DoesNotExist) | Err(E::IsMarkedForDestruction) | Err(E::HangsInCreation) => {
                if crate::now_ns() >= deadline_ns || stop() {
                    return Err(IpcError::NotCreated { service });
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            Err(E::IncompatibleTypes) => {
                let want = &T::DESC;
                let found = existing_service(&service);
                let why = match &found {
                    Some(a)
                        if maglev_types::MachineKind::ALL
                            .iter()
                            .any(|m| stream.payload_for(m.desc()).type_name == a.type_name) =>
                    {
                        let theirs = maglev_types::MachineKind::ALL
                            .iter()
                            .find(|m| stream.payload_for(m.desc()).type_name == a.type_name)
                            .map_or("another", |m| m.name());
                        let mine = maglev_types::MachineKind::ALL
                            .iter()
                            .find(|m| stream.payload_for(m.desc()).type_name == want.type_name)
                            .map_or("another", |m| m.name());
                        format!(
                            "this process is for the {mine} machine, the plant simulates the {theirs} machine"
                        )
                    }
                    _ => "the two sides were built against different contract versions".to_string(),
                };
                let found = found.map_or_else(
                    || "a different payload".to_string(),
                    |a| format!("`{}` ({} bytes)", a.type_name, a.size),
                );
                return Err(IpcError::Mismatch {
                    service,
                    message: format!(
                        "this process speaks `{}` ({} bytes), the stream carries {found}: {why}",
                        want.type_name, want.size
                    ),
                });
            }
            Err(e) => return Err(err(e.to_string())),
        }
    }
}

/// Creates `stream` of `namespace` with the shared attributes, as its owner. If the
/// stream exists already (another plant, or a process that pre-created it with
/// other rules), fails naming every attribute that differs.
pub fn create_stream<T>(
    node: &Node<ipc::Service>,
    namespace: &str,
    stream: Stream,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    create_stream_at(node, service_name(namespace, stream), stream)
}

/// [`create_stream`] of the command stream of the controller `name`
/// ([`maglev_types::command_service_name`]).
pub fn create_command_stream<T>(
    node: &Node<ipc::Service>,
    namespace: &str,
    name: &str,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    let service = maglev_types::command_service_name(namespace, name);
    create_stream_at(node, service, Stream::Command)
}

/// [`create_stream`] of the align stream of the controller `name`
/// ([`maglev_types::align_service_name`]), with a command stream's attributes.
pub fn create_align_stream<T>(
    node: &Node<ipc::Service>,
    namespace: &str,
    name: &str,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    let service = maglev_types::align_service_name(namespace, name);
    create_stream_at(node, service, Stream::Command)
}

/// [`create_stream`] of the service `service`, a stream of the kind `stream`.
fn create_stream_at<T>(
    node: &Node<ipc::Service>,
    service: String,
    stream: Stream,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + maglev_types::Described + core::fmt::Debug + 'static,
{
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError as E;
    let err = |message: String| IpcError::Service {
        service: service.clone(),
        message,
    };
    let name = service
        .as_str()
        .try_into()
        .map_err(|e| err(format!("{e:?}")))?;
    match node
        .service_builder(&name)
        .publish_subscribe::<T>()
        .max_publishers(stream.max_publishers())
        .max_subscribers(MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .history_size(stream.history())
        .enable_safe_overflow(true)
        .create()
    {
        Ok(f) => Ok(f),
        Err(E::AlreadyExists) | Err(E::IsBeingCreatedByAnotherInstance) => {
            let want = ServiceAttributes::expected(stream, &T::DESC);
            let diff = existing_service(&service)
                .map(|a| a.differences(&want))
                .unwrap_or_default();
            Err(IpcError::AlreadyExists {
                service,
                differences: if diff.is_empty() {
                    "its attributes are the expected ones: another plant runs in this namespace, or a process created the stream before the plant".to_string()
                } else {
                    diff.join("; ")
                },
            })
        }
        Err(e) => Err(err(e.to_string())),
    }
}

/// The one publisher of a stream; a second one gets [`IpcError::AlreadyPublished`].
pub fn publisher<T>(
    factory: &PortFactory<ipc::Service, T, ()>,
    namespace: &str,
    _stream: Stream,
    role: &'static str,
) -> Result<Publisher<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + core::fmt::Debug + 'static,
{
    let service = factory_name(factory);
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

/// The iceoryx2 service name of a stream's factory.
fn factory_name<T>(factory: &PortFactory<ipc::Service, T, ()>) -> String
where
    T: ZeroCopySend + core::fmt::Debug + 'static,
{
    use iceoryx2::service::port_factory::PortFactory as _;
    factory.name().as_str().to_string()
}

/// A subscriber with the full buffer depth.
pub fn subscriber<T>(
    factory: &PortFactory<ipc::Service, T, ()>,
    _namespace: &str,
    _stream: Stream,
) -> Result<Subscriber<ipc::Service, T, ()>, IpcError>
where
    T: ZeroCopySend + core::fmt::Debug + 'static,
{
    use iceoryx2::port::subscriber::SubscriberCreateError as E;
    factory
        .subscriber_builder()
        .buffer_size(SUBSCRIBER_BUFFER)
        .create()
        .map_err(|e| IpcError::Port {
            service: factory_name(factory),
            message: match e {
                E::ExceedsMaxSupportedSubscribers => format!(
                    "every subscriber slot is taken ({}); a process holding many is not one of the run's (each holds one per stream)",
                    subscriber_holders(factory)
                ),
                other => other.to_string(),
            },
        })
}

/// Who holds a stream's subscriber slots: `pid P holds N, …`, most first (set-up
/// code: allocates).
fn subscriber_holders<T>(f: &PortFactory<ipc::Service, T, ()>) -> String
where
    T: ZeroCopySend + core::fmt::Debug + 'static,
{
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::service::port_factory::PortFactory as _;
    let mut per_pid: std::collections::BTreeMap<Option<u32>, usize> = Default::default();
    f.dynamic_config().list_subscribers(|d| {
        let pid = d
            .node_id
            .pid::<ipc::Service>()
            .ok()
            .and_then(|p| u32::try_from(p.value()).ok());
        *per_pid.entry(pid).or_default() += 1;
        CallbackProgression::Continue
    });
    let mut v: Vec<_> = per_pid.into_iter().collect();
    v.sort_by_key(|e| std::cmp::Reverse(e.1));
    let text: Vec<String> = v
        .iter()
        .map(|(p, n)| match p {
            Some(p) => format!("pid {p} holds {n}"),
            None => format!("an unknown process holds {n}"),
        })
        .collect();
    text.join(", ")
}

mod users;
pub use users::namespace_users;
