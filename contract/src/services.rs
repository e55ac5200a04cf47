//! Service names and QoS: the one place where a service is opened.
//!
//! Every process opens every service through the functions here, so no two processes can ask for
//! different settings (iceoryx2 treats QoS on `open` as minimum requirements and refuses a
//! mismatch). Names are `rlilc/v1/<vehicle>/<service>`: the version segment changes with any
//! incompatible change of the contract, the vehicle id lets several vehicles run side by side.
//! Tests isolate themselves further with their own iceoryx2 *domain* (file prefix).

use crate::wire::*;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use std::fmt::Debug;

/// The iceoryx2 version every process links (the workspace pins it exactly), for metadata.
pub const ICEORYX2_VERSION: &str = "0.10.0";

/// Version segment of every service name; bump with any incompatible contract change.
pub const CONTRACT_VERSION: &str = "v1";

/// Domain (iceoryx2 file prefix) of a normal run.
pub const DEFAULT_DOMAIN: &str = "rlilc_";

/// Vehicle id of a normal single-vehicle run.
pub const DEFAULT_VEHICLE: &str = "quad0";

/// The iceoryx2 types of the contract's ports, named once. Outside the contract crate, code
/// opens and holds ports only through these and [`Services`]: no other module imports iceoryx2
/// (a test checks it), so the transport's API is confined to this crate.
pub type IpcNode = Node<ipc::Service>;
/// A publisher of `T`.
pub type Publisher<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;
/// A subscriber of `T`.
pub type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>;
/// A request-response client.
pub type Client<Req, Res> = iceoryx2::port::client::Client<ipc::Service, Req, (), Res, ()>;
/// A request-response server.
pub type Server<Req, Res> = iceoryx2::port::server::Server<ipc::Service, Req, (), Res, ()>;
/// A request a client sent, awaiting its response.
pub type PendingResponse<Req, Res> =
    iceoryx2::pending_response::PendingResponse<ipc::Service, Req, (), Res, ()>;
/// A request a server received, to be answered.
pub type ActiveRequest<Req, Res> = iceoryx2::active_request::ActiveRequest<ipc::Service, Req, (), Res, ()>;
/// Wakes a waiting peer.
pub type WakeNotifier = Notifier<ipc::Service>;
/// Waits for a peer's wake-up.
pub type WakeListener = Listener<ipc::Service>;
/// What a contract service can carry: a shared-memory-safe wire type.
pub trait Payload: Debug + ZeroCopySend + 'static {}
impl<T: Debug + ZeroCopySend + 'static> Payload for T {}

type PubSubFactory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type ReqResFactory<Req, Res> =
    iceoryx2::service::port_factory::request_response::PortFactory<ipc::Service, Req, (), Res, ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// How many samples a subscriber queues.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Depth {
    /// The newest few ([`SHALLOW_BUFFER`]): loop processes and monitors act on the latest sample.
    Newest,
    /// As many as the service admits (its [`StreamQos::max_buffer`]): observers that must see
    /// every sample (recorder, launcher, learner).
    Every,
}

/// A publish-subscribe service of `T`, opened with the contract's QoS: its ports come from here.
#[derive(Debug)]
pub struct Stream<T: Payload> {
    factory: PubSubFactory<T>,
    name: String,
    qos: StreamQos,
}

impl<T: Payload> Stream<T> {
    /// A publisher.
    pub fn publisher(&self) -> Result<Publisher<T>, IpcError> {
        self.factory.publisher_builder().create().ipc(|| format!("create a publisher of {}", self.name))
    }

    /// A subscriber queueing `depth` samples.
    pub fn subscriber(&self, depth: Depth) -> Result<Subscriber<T>, IpcError> {
        let buffer = match depth {
            Depth::Newest => SHALLOW_BUFFER,
            Depth::Every => self.qos.max_buffer,
        };
        self.factory
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .ipc(|| format!("subscribe to {}", self.name))
    }

    /// Publishers connected now (a process that exits removes its ports; one killed is swept by
    /// the next node created in the domain).
    pub fn publishers(&self) -> usize {
        self.factory.dynamic_config().number_of_publishers()
    }

    /// Subscribers connected now.
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// The payload's type name, size and alignment as the service records them (a peer that
    /// created it with another layout is seen here).
    pub fn payload_layout(&self) -> (String, usize, usize) {
        let payload = &self.factory.static_config().message_type_details().payload;
        (payload.type_name().to_string(), payload.size(), payload.alignment())
    }
}

/// A request-response service, opened with the contract's QoS.
#[derive(Debug)]
pub struct Rpc<Req: Payload, Res: Payload> {
    factory: ReqResFactory<Req, Res>,
    name: String,
}

impl<Req: Payload, Res: Payload> Rpc<Req, Res> {
    /// A client.
    pub fn client(&self) -> Result<Client<Req, Res>, IpcError> {
        self.factory.client_builder().create().ipc(|| format!("create a client of {}", self.name))
    }

    /// A server.
    pub fn server(&self) -> Result<Server<Req, Res>, IpcError> {
        self.factory.server_builder().create().ipc(|| format!("create a server of {}", self.name))
    }

    /// Servers connected now.
    pub fn servers(&self) -> usize {
        self.factory.dynamic_config().number_of_servers()
    }

    /// True while the client with this id ([`ActiveRequest::origin`]'s value) is connected
    /// (a process that exits removes its ports; one killed is swept by the next node created in
    /// the domain).
    pub fn has_client(&self, id: u128) -> bool {
        let mut found = false;
        self.factory.dynamic_config().list_clients(|client| {
            found = client.client_id.value() == id;
            if found { CallbackProgression::Stop } else { CallbackProgression::Continue }
        });
        found
    }
}

/// An event service (wake-ups), opened with the contract's QoS.
#[derive(Debug)]
pub struct Wake {
    factory: EventFactory,
    name: String,
}

impl Wake {
    /// A listener, to wait on.
    pub fn listener(&self) -> Result<WakeListener, IpcError> {
        self.factory.listener_builder().create().ipc(|| format!("listen on {}", self.name))
    }

    /// A notifier, to wake the listeners.
    pub fn notifier(&self) -> Result<WakeNotifier, IpcError> {
        self.factory.notifier_builder().create().ipc(|| format!("notify on {}", self.name))
    }

    /// Listeners connected now.
    pub fn listeners(&self) -> usize {
        self.factory.dynamic_config().number_of_listeners()
    }

    /// Notifiers connected now.
    pub fn notifiers(&self) -> usize {
        self.factory.dynamic_config().number_of_notifiers()
    }
}

/// An iceoryx2 operation that failed, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {detail}")]
pub struct IpcError {
    /// What was being done, e.g. "open service rlilc/v1/quad0/state".
    pub what: String,
    /// iceoryx2's error.
    pub detail: String,
}

/// Converts any iceoryx2 error into an [`IpcError`] with context.
pub trait IpcContext<T> {
    /// Attaches `what` to the error.
    fn ipc(self, what: impl FnOnce() -> String) -> Result<T, IpcError>;
}

impl<T, E: Debug> IpcContext<T> for Result<T, E> {
    fn ipc(self, what: impl FnOnce() -> String) -> Result<T, IpcError> {
        self.map_err(|e| IpcError { what: what(), detail: format!("{e:?}") })
    }
}

/// Where a pipeline's services live: the iceoryx2 domain and the vehicle id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// iceoryx2 file prefix; processes in different domains never see each other.
    pub domain: String,
    /// Vehicle id, the namespace of the service names.
    pub vehicle: String,
}

impl Default for Endpoint {
    fn default() -> Self {
        Self { domain: DEFAULT_DOMAIN.into(), vehicle: DEFAULT_VEHICLE.into() }
    }
}

/// The rule for a domain or a vehicle id (`what` names which in the error): 1 to 48 characters
/// of `[A-Za-z0-9_-]`, not starting with `-`. Each is a file-name and a service-name segment, and
/// the launcher hands it to its children as an option's value (`--vehicle ID`), where a leading
/// `-` would read as an option of its own.
pub fn check_id(what: &str, id: &str) -> Result<(), String> {
    let ok = !id.is_empty()
        && id.len() <= 48
        && !id.starts_with('-')
        && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        return Ok(());
    }
    Err(format!(
        "{what} {:?} must be 1-48 characters of [A-Za-z0-9_-], not starting with '-'",
        crate::config::shorten(id)
    ))
}

impl Endpoint {
    /// Checks that both parts are usable as file-name and service-name segments
    /// ([`check_id`]).
    pub fn validate(&self) -> Result<(), String> {
        check_id("domain", &self.domain)?;
        check_id("vehicle id", &self.vehicle)
    }

    /// The endpoints of a fleet of `vehicles` with this id, in the same domain: the first is this
    /// one. An id ending in a number counts on from it (`quad0`, `quad1`, `quad2`, the width
    /// kept: `uav07`, `uav08`); any other id gets the vehicle's 1-based number (`alpha`,
    /// `alpha-2`, `alpha-3`). One vehicle is this endpoint alone: a single-vehicle run is a
    /// fleet of one. Each id is validated.
    pub fn fleet(&self, vehicles: u32) -> Result<Vec<Endpoint>, String> {
        let stem = self.vehicle.trim_end_matches(|c: char| c.is_ascii_digit());
        let digits = &self.vehicle[stem.len()..];
        let first: Option<u64> = if digits.len() <= 18 { digits.parse().ok() } else { None };
        (0..vehicles.max(1) as u64)
            .map(|k| {
                let vehicle = match first {
                    _ if k == 0 => self.vehicle.clone(),
                    Some(n) => format!("{stem}{:0width$}", n + k, width = digits.len()),
                    None => format!("{}-{}", self.vehicle, k + 1),
                };
                let member = Endpoint { domain: self.domain.clone(), vehicle };
                member.validate().map(|()| member)
            })
            .collect()
    }

    /// The full name of a service of this vehicle.
    pub fn service_name(&self, service: &str) -> String {
        format!("rlilc/{CONTRACT_VERSION}/{}/{service}", self.vehicle)
    }

    /// The iceoryx2 config of this domain.
    pub fn iceoryx_config(&self) -> Result<Config, IpcError> {
        quiet_iceoryx_logs();
        let mut config = Config::global_config().clone();
        config.global.prefix = FileName::new(self.domain.as_bytes())
            .ipc(|| format!("use {:?} as iceoryx2 prefix", self.domain))?;
        Ok(config)
    }

    /// The iceoryx2 node name of this vehicle's process `role`: `rlilc-<role>@<vehicle>`, so the
    /// processes of several vehicles in one domain tell apart.
    pub fn node_name(&self, role: &str) -> String {
        format!("rlilc-{role}@{}", self.vehicle)
    }

    /// Creates this process's node ([`Endpoint::node_name`]). Signals are left to
    /// [`crate::signals`], so every loop decides itself how to stop. Creating a node also sweeps
    /// resources that dead processes of this domain left behind (iceoryx2's
    /// `cleanup_dead_nodes_on_creation`).
    pub fn node(&self, role: &str) -> Result<IpcNode, IpcError> {
        quiet_iceoryx_logs();
        let config = self.iceoryx_config()?;
        let name = NodeName::new(&self.node_name(role)).ipc(|| format!("name node for {role}"))?;
        NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .ipc(|| format!("create iceoryx2 node for {role} in domain {}", self.domain))
    }

    /// Removes what dead processes of this domain left behind; returns how many nodes were
    /// cleaned. The launcher calls it before starting anything, so a launch right after a crash
    /// works.
    pub fn remove_stale_resources(&self) -> Result<usize, IpcError> {
        let config = self.iceoryx_config()?;
        let mut cleaned = 0;
        Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Dead(view) = state
                && view.try_remove_stale_resources().is_ok()
            {
                cleaned += 1;
            }
            CallbackProgression::Continue
        })
        .ipc(|| format!("list iceoryx2 nodes of domain {}", self.domain))?;
        Ok(cleaned)
    }

    /// The live nodes of this vehicle, as (node name, pid). A node whose name says no vehicle (a
    /// plant of an older build, or another program) counts for every vehicle of the domain.
    pub fn live_nodes(&self) -> Result<Vec<(String, u32)>, IpcError> {
        let config = self.iceoryx_config()?;
        let suffix = format!("@{}", self.vehicle);
        let mut alive = Vec::new();
        Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Alive(view) = state
                && let Some(details) = view.details()
            {
                let name = details.name().to_string();
                if name.ends_with(&suffix) || !name.contains('@') {
                    let pid = view.id().pid::<ipc::Service>().map(|p| p.value() as u32).unwrap_or(0);
                    alive.push((name, pid));
                }
            }
            CallbackProgression::Continue
        })
        .ipc(|| format!("list iceoryx2 nodes of domain {}", self.domain))?;
        Ok(alive)
    }

    /// Refuses to start beside other live processes of this vehicle (this process excepted):
    /// two pipelines of one vehicle would fly each other's states. Names them, and what to do.
    pub fn ensure_vacant(&self, what: &str) -> Result<(), IpcError> {
        let me = std::process::id();
        let others: Vec<String> = self
            .live_nodes()?
            .into_iter()
            .filter(|&(_, pid)| pid != me)
            .map(|(name, pid)| format!("{name} (pid {pid})"))
            .collect();
        if others.is_empty() {
            return Ok(());
        }
        Err(IpcError {
            what: format!(
                "another {what} is running for vehicle {:?} in domain {:?}: {}",
                self.vehicle,
                self.domain,
                others.join(", ")
            ),
            detail: "stop it, or pass another --vehicle or --domain".into(),
        })
    }
}

/// iceoryx2 logs warnings (such as "no config file was loaded") to stderr; rlilc reports its own
/// errors with context, so only iceoryx2's errors are shown unless `IOX2_LOG_LEVEL` says otherwise.
fn quiet_iceoryx_logs() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// Every service of one vehicle, opened with the contract's QoS.
#[derive(Debug)]
pub struct Services {
    /// Plant -> all: vehicle state, 100 Hz.
    pub state: Stream<State>,
    /// Controller -> plant: control inputs, one per state.
    pub command: Stream<Command>,
    /// Controller -> plant: reset / end of run.
    pub reset: Rpc<ResetRequest, ResetResponse>,
    /// Plant -> all: loop timing at each iteration boundary.
    pub loop_stats: Stream<LoopStats>,
    /// Controller -> all: metrics per iteration.
    pub iteration_report: Stream<IterationReport>,
    /// Learner -> controller: new ILC gains.
    pub gains: Rpc<GainsRequest, GainsResponse>,
    /// Controller -> all: the gains in force.
    pub current_gains: Stream<CurrentGains>,
    /// Learner -> all: training progress.
    pub learner_progress: Stream<LearnerProgress>,
    /// Controller -> all: the reference and the error of each sample (see [`Tracking`]).
    pub tracking: Stream<Tracking>,
    /// Recorder -> lockstep plant: how far the recorder has read (see [`RecorderProgress`]).
    pub recorder_progress: Stream<RecorderProgress>,
    /// Wakes the controller: notified after each state.
    pub wake_controller: Wake,
    /// Wakes the plant: notified after each command and reset request.
    pub wake_plant: Wake,
}

/// Buffer of a subscriber that must see every sample at full lockstep speed (the recorder,
/// polling every millisecond): the service maximum. About 5 ms of a lockstep flight on a 2-core
/// VM; a lockstep plant keeps within [`RECORDER_WINDOW`] states of the recorder, so it never
/// overflows. 2048 keeps the state service's shared memory near 4 MB (8 subscriber slots).
pub const DEEP_BUFFER: usize = 2048;

/// How many states a lockstep plant may run ahead of the recorder's last confirmed state
/// ([`RecorderProgress`]): three quarters of [`DEEP_BUFFER`], the rest a margin for the
/// commands (one per state, read after the states) and the progress message in flight.
pub const RECORDER_WINDOW: u64 = DEEP_BUFFER as u64 * 3 / 4;

/// Buffer of a subscriber that only needs the newest samples (controller, monitors).
pub const SHALLOW_BUFFER: usize = 4;

/// The QoS every rlilc service is opened with, beyond the per-service values in [`specs`]. A
/// peer in another language must open its services with exactly these (iceoryx2 treats them as
/// requirements on `open`); `rlilc contract export` writes them out for it.
pub mod qos {
    /// Subscribers a stream service admits: controller, recorder, learner, launcher, two tools
    /// (`iox2 service hz`, a bridge), and a margin for a restarted process whose dead
    /// predecessor has not been swept yet.
    pub const MAX_SUBSCRIBERS: usize = 8;
    /// Publishers a stream service admits: the owner, a restarted owner before the sweep, and a
    /// tool (`iox2 service replay` or a tunnel).
    pub const MAX_PUBLISHERS: usize = 3;
    /// Samples a subscriber may hold at once.
    pub const SUBSCRIBER_MAX_BORROWED_SAMPLES: usize = 2;
    /// Nodes that may open one service.
    pub const MAX_NODES: usize = 16;
    /// A full subscriber queue overwrites its oldest sample: a slow observer can never block the
    /// plant or the controller. The recorder detects such losses from sequence numbers.
    pub const SAFE_OVERFLOW: bool = true;
    /// Request-response: clients per service.
    pub const MAX_CLIENTS: usize = 4;
    /// Request-response: servers per service (the owner and a restarted owner).
    pub const MAX_SERVERS: usize = 2;
    /// Request-response: requests one client may have in flight.
    pub const MAX_ACTIVE_REQUESTS_PER_CLIENT: usize = 2;
    /// Request-response: responses buffered per request.
    pub const MAX_RESPONSE_BUFFER_SIZE: usize = 2;
    /// Request-response: every request expects an answer.
    pub const FIRE_AND_FORGET: bool = false;
    /// Events: notifiers per service.
    pub const MAX_NOTIFIERS: usize = 8;
    /// Events: listeners per service.
    pub const MAX_LISTENERS: usize = 8;
}

/// A publish-subscribe service's own settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamQos {
    /// Samples a late subscriber receives on connecting.
    pub history: usize,
    /// Largest queue a subscriber may ask for.
    pub max_buffer: usize,
}

/// Plant -> all: vehicle state, 100 Hz.
pub const STATE: (&str, StreamQos) = ("state", StreamQos { history: 1, max_buffer: DEEP_BUFFER });
/// Controller -> plant: control inputs, one per state.
pub const COMMAND: (&str, StreamQos) = ("command", StreamQos { history: 1, max_buffer: DEEP_BUFFER });
/// Plant -> all: loop timing at each iteration boundary.
pub const LOOP_STATS: (&str, StreamQos) = ("loop_stats", StreamQos { history: 4, max_buffer: 64 });
/// Controller -> all: metrics per iteration.
pub const ITERATION_REPORT: (&str, StreamQos) =
    ("iteration_report", StreamQos { history: 4, max_buffer: 256 });
/// Controller -> all: the gains in force.
pub const CURRENT_GAINS: (&str, StreamQos) = ("current_gains", StreamQos { history: 1, max_buffer: 16 });
/// Learner -> all: training progress. Bursts of one message per action at the end of each
/// episode: deep, like the streams.
pub const LEARNER_PROGRESS: (&str, StreamQos) =
    ("learner_progress", StreamQos { history: 1, max_buffer: DEEP_BUFFER });
/// Controller -> all: the reference and the error of each sample, one per command: deep, like
/// the command stream.
pub const TRACKING: (&str, StreamQos) = ("tracking", StreamQos { history: 1, max_buffer: DEEP_BUFFER });
/// Recorder -> lockstep plant: how far the recorder has read.
pub const RECORDER_PROGRESS: (&str, StreamQos) =
    ("recorder_progress", StreamQos { history: 1, max_buffer: SHALLOW_BUFFER });
/// Controller -> plant: reset / end of run (request-response).
pub const RESET: &str = "reset";
/// Learner -> controller: new ILC gains (request-response).
pub const GAINS: &str = "gains";
/// Wakes the controller: notified after each state (event).
pub const WAKE_CONTROLLER: &str = "wake_controller";
/// Wakes the plant: notified after each command and reset request (event).
pub const WAKE_PLANT: &str = "wake_plant";

/// The messaging pattern of a service, with what travels on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pattern {
    /// Publish-subscribe of one wire type.
    PublishSubscribe {
        /// iceoryx2 type name of the payload.
        payload: &'static str,
        /// History and queue depth.
        qos: StreamQos,
    },
    /// Request-response.
    RequestResponse {
        /// iceoryx2 type name of the request.
        request: &'static str,
        /// iceoryx2 type name of the response.
        response: &'static str,
    },
    /// An event (wake-ups, no payload).
    Event,
}

/// One service of a vehicle, as a peer must open it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSpec {
    /// The last segment of the name (`rlilc/v1/<vehicle>/<name>`).
    pub name: &'static str,
    /// Pattern, payload types and per-service QoS.
    pub pattern: Pattern,
    /// Who writes it (publisher, server, notifier side) and who reads it.
    pub from_to: &'static str,
}

/// Every service of a vehicle, with the types and settings [`Services::open`] uses.
pub fn specs() -> Vec<ServiceSpec> {
    use crate::layout::type_name_of as name;
    let stream = |(service, qos): (&'static str, StreamQos), payload, from_to| ServiceSpec {
        name: service,
        pattern: Pattern::PublishSubscribe { payload, qos },
        from_to,
    };
    let request_response = |service, request, response, from_to| ServiceSpec {
        name: service,
        pattern: Pattern::RequestResponse { request, response },
        from_to,
    };
    let event = |service, from_to| ServiceSpec { name: service, pattern: Pattern::Event, from_to };
    vec![
        stream(STATE, name::<State>(), "plant -> controller, recorder, tools"),
        stream(COMMAND, name::<Command>(), "controller -> plant, recorder"),
        request_response(
            RESET,
            name::<ResetRequest>(),
            name::<ResetResponse>(),
            "controller (client) -> plant (server)",
        ),
        stream(LOOP_STATS, name::<LoopStats>(), "plant -> launcher, recorder"),
        stream(ITERATION_REPORT, name::<IterationReport>(), "controller -> launcher, learner, recorder"),
        request_response(
            GAINS,
            name::<GainsRequest>(),
            name::<GainsResponse>(),
            "learner (client) -> controller (server)",
        ),
        stream(CURRENT_GAINS, name::<CurrentGains>(), "controller -> learner, recorder"),
        stream(LEARNER_PROGRESS, name::<LearnerProgress>(), "learner -> recorder"),
        stream(TRACKING, name::<Tracking>(), "controller -> recorder, live view"),
        stream(RECORDER_PROGRESS, name::<RecorderProgress>(), "recorder -> lockstep plant"),
        event(WAKE_CONTROLLER, "plant (notifier) -> controller (listener)"),
        event(WAKE_PLANT, "controller (notifier) -> plant (listener)"),
    ]
}

fn stream<T: Payload>(
    node: &IpcNode,
    endpoint: &Endpoint,
    (service, settings): (&str, StreamQos),
) -> Result<Stream<T>, IpcError> {
    let name = endpoint.service_name(service);
    let factory = node
        .service_builder(&name.as_str().try_into().ipc(|| format!("service name {name}"))?)
        .publish_subscribe::<T>()
        .history_size(settings.history)
        .subscriber_max_buffer_size(settings.max_buffer)
        .subscriber_max_borrowed_samples(qos::SUBSCRIBER_MAX_BORROWED_SAMPLES)
        .max_publishers(qos::MAX_PUBLISHERS)
        .max_subscribers(qos::MAX_SUBSCRIBERS)
        .max_nodes(qos::MAX_NODES)
        .enable_safe_overflow(qos::SAFE_OVERFLOW)
        .open_or_create()
        .ipc(|| format!("open service {name} (another rlilc version running in this domain?)"))?;
    Ok(Stream { factory, name, qos: settings })
}

fn request_response<Req: Payload, Res: Payload>(
    node: &IpcNode,
    endpoint: &Endpoint,
    service: &str,
) -> Result<Rpc<Req, Res>, IpcError> {
    let name = endpoint.service_name(service);
    let factory = node
        .service_builder(&name.as_str().try_into().ipc(|| format!("service name {name}"))?)
        .request_response::<Req, Res>()
        .max_clients(qos::MAX_CLIENTS)
        .max_servers(qos::MAX_SERVERS)
        .max_nodes(qos::MAX_NODES)
        .max_active_requests_per_client(qos::MAX_ACTIVE_REQUESTS_PER_CLIENT)
        .max_response_buffer_size(qos::MAX_RESPONSE_BUFFER_SIZE)
        .enable_fire_and_forget_requests(qos::FIRE_AND_FORGET)
        .open_or_create()
        .ipc(|| format!("open service {name} (another rlilc version running in this domain?)"))?;
    Ok(Rpc { factory, name })
}

fn event(node: &IpcNode, endpoint: &Endpoint, service: &str) -> Result<Wake, IpcError> {
    let name = endpoint.service_name(service);
    let factory = node
        .service_builder(&name.as_str().try_into().ipc(|| format!("service name {name}"))?)
        .event()
        .max_notifiers(qos::MAX_NOTIFIERS)
        .max_listeners(qos::MAX_LISTENERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .ipc(|| format!("open event service {name}"))?;
    Ok(Wake { factory, name })
}

impl Services {
    /// Opens (creating where needed) every service of `endpoint`.
    pub fn open(node: &IpcNode, endpoint: &Endpoint) -> Result<Self, IpcError> {
        Ok(Self {
            state: stream(node, endpoint, STATE)?,
            command: stream(node, endpoint, COMMAND)?,
            reset: request_response(node, endpoint, RESET)?,
            loop_stats: stream(node, endpoint, LOOP_STATS)?,
            iteration_report: stream(node, endpoint, ITERATION_REPORT)?,
            gains: request_response(node, endpoint, GAINS)?,
            current_gains: stream(node, endpoint, CURRENT_GAINS)?,
            learner_progress: stream(node, endpoint, LEARNER_PROGRESS)?,
            tracking: stream(node, endpoint, TRACKING)?,
            recorder_progress: stream(node, endpoint, RECORDER_PROGRESS)?,
            wake_controller: event(node, endpoint, WAKE_CONTROLLER)?,
            wake_plant: event(node, endpoint, WAKE_PLANT)?,
        })
    }

    /// Names of the services, for tools and messages.
    pub fn names(endpoint: &Endpoint) -> Vec<String> {
        specs().iter().map(|s| endpoint.service_name(s.name)).collect()
    }
}

/// Walks a publisher's send path without sending (refresh its connections, loan a sample and
/// give it back), so the next real send runs on warm caches. After 10 ms without a send, the
/// first one costs 5-10 us of cache misses on a small VM; a process about to send calls this
/// while it waits.
pub fn warm_up<T: Payload>(publisher: &Publisher<T>) {
    let _ = update_connections(publisher);
    drop(publisher.loan_uninit());
}

/// Connects a publisher to subscribers that appeared since its last send (a publisher that
/// sends rarely calls it, so a new subscriber gets its history at once).
pub fn update_connections<T: Payload>(publisher: &Publisher<T>) -> Result<(), IpcError> {
    use iceoryx2::port::update_connections::UpdateConnections;
    publisher.update_connections().ipc(|| "update a publisher's connections".into())
}

/// Polls of a spinning wait between two [`warm_up`]s of the publisher that answers it (about
/// every 50-100 us: cheap, and often enough that the send path never goes cold).
pub const WARM_UP_EVERY_POLLS: u32 = 1024;

#[cfg(test)]
mod tests {
    use std::path::Path;

    #[test]
    fn a_fleet_counts_on_from_the_first_vehicle_id() {
        let ids = |vehicle: &str, n: u32| -> Result<Vec<String>, String> {
            let endpoint = super::Endpoint { vehicle: vehicle.into(), ..Default::default() };
            Ok(endpoint.fleet(n)?.into_iter().map(|e| e.vehicle).collect())
        };
        assert_eq!(ids("quad0", 3).unwrap(), ["quad0", "quad1", "quad2"]);
        assert_eq!(ids("uav07", 4).unwrap(), ["uav07", "uav08", "uav09", "uav10"]);
        assert_eq!(ids("alpha", 2).unwrap(), ["alpha", "alpha-2"]);
        assert_eq!(ids("alpha", 1).unwrap(), ["alpha"]);
        let long = "v".repeat(47);
        assert!(ids(&long, 2).unwrap_err().contains("1-48 characters"));
    }

    #[test]
    fn ids_are_segments_and_never_read_as_options() {
        let check = |id: &str, ok: bool| assert_eq!(super::check_id("vehicle id", id).is_ok(), ok, "{id:?}");
        check("quad0", true);
        check("a-b_C9", true);
        check("x-", true);
        check("-x", false);
        check("--vehicle", false);
        check("", false);
        check(&"v".repeat(48), true);
        check(&"v".repeat(49), false);
        check("a/b", false);
        check("a b", false);
        check("\u{1b}[31m", false);
        check("quad\u{e9}", false);
        let e = super::check_id("domain", "-x").unwrap_err();
        assert!(e.starts_with("domain \"-x\"") && e.contains("not starting with '-'"), "{e}");
    }

    fn manifest(path: &Path) -> toml::Table {
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        text.parse().unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    /// The ARCHITECTURE invariant "only the contract crate talks to iceoryx2", checked: no other
    /// package of the workspace (nor the fuzz crate) may depend on it, so the compiler refuses an
    /// import anywhere else. Ports are opened through [`super::Services`] and its typed streams.
    #[test]
    fn only_the_contract_crate_depends_on_iceoryx2() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the workspace root");
        let workspace = manifest(&root.join("Cargo.toml"));
        let members = workspace["workspace"]["members"].as_array().expect("workspace.members");
        let packages = std::iter::once(".").chain(["fuzz"]).chain(members.iter().filter_map(|m| m.as_str()));
        let mut checked = 0;
        for package in packages {
            let table = manifest(&root.join(package).join("Cargo.toml"));
            for section in ["dependencies", "dev-dependencies", "build-dependencies"] {
                let uses =
                    table.get(section).and_then(|d| d.as_table()).is_some_and(|d| d.contains_key("iceoryx2"));
                assert_eq!(
                    uses,
                    package == "contract" && section == "dependencies",
                    "{package}/Cargo.toml [{section}] and iceoryx2"
                );
            }
            checked += 1;
        }
        assert!(checked >= 8, "found only {checked} packages");
        let pin = workspace["workspace"]["dependencies"]["iceoryx2"].as_str();
        assert_eq!(
            pin,
            Some(format!("={}", super::ICEORYX2_VERSION).as_str()),
            "the workspace pins iceoryx2"
        );
    }
}
