//! The plant's control service, `maglev/<namespace>/control` (iceoryx2
//! request-response): the plant serves it ([`create`], polled from its loop:
//! no allocation, no blocking), `maglev ctl` asks ([`ask`]).
//!
//! The plant creates it with its other streams; one server, a few clients, one
//! request in flight per client.

use std::time::Duration;

use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::{CallbackProgression, ipc};
use iceoryx2::service::port_factory::request_response::PortFactory;
use maglev_types::{ControlRequest, ControlResponse, control_service_name};

use crate::ipc::IpcError;

/// The control service.
pub type ControlFactory = PortFactory<ipc::Service, ControlRequest, (), ControlResponse, ()>;
/// The plant's end of it.
pub type ControlServer = Server<ipc::Service, ControlRequest, (), ControlResponse, ()>;
/// `maglev ctl`'s end of it.
pub type ControlClient = Client<ipc::Service, ControlRequest, (), ControlResponse, ()>;

/// Clients the service admits at once.
const MAX_CLIENTS: usize = 4;

/// The control service's name in `namespace`, as text and as iceoryx2's.
fn named(namespace: &str) -> Result<(String, iceoryx2::prelude::ServiceName), IpcError> {
    let service = control_service_name(namespace);
    let name = service
        .as_str()
        .try_into()
        .map_err(|e| err(&service, format!("{e:?}")))?;
    Ok((service, name))
}

fn err(service: &str, message: impl std::fmt::Display) -> IpcError {
    IpcError::Service {
        service: service.to_string(),
        message: message.to_string(),
    }
}

/// Creates the control service of `namespace` and the plant's server on it.
pub fn create(
    node: &iceoryx2::node::Node<ipc::Service>,
    namespace: &str,
) -> Result<(ControlFactory, ControlServer), IpcError> {
    let (service, name) = named(namespace)?;
    let f = node
        .service_builder(&name)
        .request_response::<ControlRequest, ControlResponse>()
        .max_servers(1)
        .max_clients(MAX_CLIENTS)
        .max_active_requests_per_client(1)
        .create()
        .map_err(|e| err(&service, format!("creating it: {e:?}")))?;
    let server = f
        .server_builder()
        .create()
        .map_err(|e| err(&service, format!("creating the plant's server: {e:?}")))?;
    Ok((f, server))
}

/// The pid of the process owning the client that sent `req` (its node's), if
/// that client is still on the service.
pub fn sender_pid(
    f: &ControlFactory,
    req: &iceoryx2::active_request::ActiveRequest<
        ipc::Service,
        ControlRequest,
        (),
        ControlResponse,
        (),
    >,
) -> Option<u32> {
    use iceoryx2::service::port_factory::PortFactory as _;
    let origin = req.origin();
    let mut pid = None;
    f.dynamic_config().list_clients(|c| {
        if c.client_id == origin {
            pid = c
                .node_id
                .pid::<ipc::Service>()
                .ok()
                .and_then(|p| u32::try_from(p.value()).ok());
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    pid
}

/// Sends `req` to the plant serving the control service of `namespace` and
/// waits up to `timeout` for its answer (`maglev ctl`; not for a loop).
pub fn ask(
    node: &iceoryx2::node::Node<ipc::Service>,
    namespace: &str,
    req: ControlRequest,
    timeout: Duration,
) -> Result<ControlResponse, IpcError> {
    let (service, name) = named(namespace)?;
    let f = node
        .service_builder(&name)
        .request_response::<ControlRequest, ControlResponse>()
        .open()
        .map_err(|e| {
            err(
                &service,
                format!("opening it: {e:?} (is a plant of this namespace running?)"),
            )
        })?;
    let client: ControlClient = f
        .client_builder()
        .create()
        .map_err(|e| err(&service, format!("creating a client: {e:?}")))?;
    let started = std::time::Instant::now();
    // The server may not have connected to a new client yet: retry the send.
    let pending = loop {
        match client.send_copy(req) {
            Ok(p) => break p,
            Err(e) if started.elapsed() < timeout => {
                tracing::debug!("control: {e:?}; retrying");
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => return Err(err(&service, format!("sending the request: {e:?}"))),
        }
    };
    loop {
        match pending.receive() {
            Ok(Some(r)) => return Ok(*r.payload()),
            Ok(None) if started.elapsed() < timeout => {
                std::thread::sleep(Duration::from_millis(2));
            }
            Ok(None) => {
                return Err(err(
                    &service,
                    format!("the plant did not answer within {timeout:?}"),
                ));
            }
            Err(e) => return Err(err(&service, format!("receiving the answer: {e:?}"))),
        }
    }
}
