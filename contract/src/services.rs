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

/// Version segment of every service name; bump with any incompatible contract change.
pub const CONTRACT_VERSION: &str = "v1";

/// Domain (iceoryx2 file prefix) of a normal run.
pub const DEFAULT_DOMAIN: &str = "rlilc_";

/// Vehicle id of a normal single-vehicle run.
pub const DEFAULT_VEHICLE: &str = "quad0";

/// A publish-subscribe service of `T`.
pub type PubSub<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
/// A request-response service.
pub type ReqRes<Req, Res> =
    iceoryx2::service::port_factory::request_response::PortFactory<ipc::Service, Req, (), Res, ()>;
/// An event service (wake-ups).
pub type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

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

impl Endpoint {
    /// Checks that both parts are usable as file-name and service-name segments.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |s: &str| {
            !s.is_empty()
                && s.len() <= 48
                && s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        };
        if !ok(&self.domain) {
            return Err(format!("domain {:?} must be 1-48 characters of [A-Za-z0-9_-]", self.domain));
        }
        if !ok(&self.vehicle) {
            return Err(format!("vehicle id {:?} must be 1-48 characters of [A-Za-z0-9_-]", self.vehicle));
        }
        Ok(())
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

    /// Creates this process's node. Signals are left to [`crate::signals`], so every loop
    /// decides itself how to stop. Creating a node also sweeps resources that dead processes
    /// of this domain left behind (iceoryx2's `cleanup_dead_nodes_on_creation`).
    pub fn node(&self, role: &str) -> Result<Node<ipc::Service>, IpcError> {
        quiet_iceoryx_logs();
        let config = self.iceoryx_config()?;
        let name = NodeName::new(&format!("rlilc-{role}")).ipc(|| format!("name node for {role}"))?;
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

    /// Process ids of live rlilc nodes in this domain (used to refuse a second launch).
    pub fn live_nodes(&self) -> Result<Vec<(String, u32)>, IpcError> {
        let config = self.iceoryx_config()?;
        let mut alive = Vec::new();
        Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Alive(view) = state
                && let Some(details) = view.details()
            {
                let pid = view.id().pid::<ipc::Service>().map(|p| p.value() as u32).unwrap_or(0);
                alive.push((details.name().to_string(), pid));
            }
            CallbackProgression::Continue
        })
        .ipc(|| format!("list iceoryx2 nodes of domain {}", self.domain))?;
        Ok(alive)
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
    pub state: PubSub<State>,
    /// Controller -> plant: control inputs, one per state.
    pub command: PubSub<Command>,
    /// Controller -> plant: reset / end of run.
    pub reset: ReqRes<ResetRequest, ResetResponse>,
    /// Plant -> all: loop timing at each iteration boundary.
    pub loop_stats: PubSub<LoopStats>,
    /// Controller -> all: metrics per iteration.
    pub iteration_report: PubSub<IterationReport>,
    /// Learner -> controller: new ILC gains.
    pub gains: ReqRes<GainsRequest, GainsResponse>,
    /// Controller -> all: the gains in force.
    pub current_gains: PubSub<CurrentGains>,
    /// Learner -> all: training progress.
    pub learner_progress: PubSub<LearnerProgress>,
    /// Recorder -> lockstep plant: how far the recorder has read (see [`RecorderProgress`]).
    pub recorder_progress: PubSub<RecorderProgress>,
    /// Wakes the controller: notified after each state.
    pub wake_controller: EventService,
    /// Wakes the plant: notified after each command and reset request.
    pub wake_plant: EventService,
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

/// Subscribers a stream service admits: controller, recorder, learner, launcher, two tools
/// (`iox2 service hz`, a bridge), and a margin for a restarted process whose dead predecessor
/// has not been swept yet.
const MAX_SUBSCRIBERS: usize = 8;

/// Publishers a stream service admits: the owner, a restarted owner before the sweep, and a
/// tool (`iox2 service replay` or a tunnel).
const MAX_PUBLISHERS: usize = 3;

fn stream<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    endpoint: &Endpoint,
    service: &str,
    history: usize,
    max_buffer: usize,
) -> Result<PubSub<T>, IpcError> {
    let name = endpoint.service_name(service);
    node.service_builder(&name.as_str().try_into().ipc(|| format!("service name {name}"))?)
        .publish_subscribe::<T>()
        .history_size(history)
        .subscriber_max_buffer_size(max_buffer)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(16)
        // A full subscriber queue overwrites its oldest sample: a slow observer can never block
        // the plant or the controller. The recorder detects such losses from sequence numbers.
        .enable_safe_overflow(true)
        .open_or_create()
        .ipc(|| format!("open service {name} (another rlilc version running in this domain?)"))
}

fn request_response<Req: Debug + ZeroCopySend + 'static, Res: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    endpoint: &Endpoint,
    service: &str,
) -> Result<ReqRes<Req, Res>, IpcError> {
    let name = endpoint.service_name(service);
    node.service_builder(&name.as_str().try_into().ipc(|| format!("service name {name}"))?)
        .request_response::<Req, Res>()
        .max_clients(4)
        .max_servers(2)
        .max_nodes(16)
        .max_active_requests_per_client(2)
        .max_response_buffer_size(2)
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .ipc(|| format!("open service {name} (another rlilc version running in this domain?)"))
}

fn event(node: &Node<ipc::Service>, endpoint: &Endpoint, service: &str) -> Result<EventService, IpcError> {
    let name = endpoint.service_name(service);
    node.service_builder(&name.as_str().try_into().ipc(|| format!("service name {name}"))?)
        .event()
        .max_notifiers(8)
        .max_listeners(8)
        .max_nodes(16)
        .open_or_create()
        .ipc(|| format!("open event service {name}"))
}

impl Services {
    /// Opens (creating where needed) every service of `endpoint`.
    pub fn open(node: &Node<ipc::Service>, endpoint: &Endpoint) -> Result<Self, IpcError> {
        Ok(Self {
            state: stream(node, endpoint, "state", 1, DEEP_BUFFER)?,
            command: stream(node, endpoint, "command", 1, DEEP_BUFFER)?,
            reset: request_response(node, endpoint, "reset")?,
            loop_stats: stream(node, endpoint, "loop_stats", 4, 64)?,
            iteration_report: stream(node, endpoint, "iteration_report", 4, 256)?,
            gains: request_response(node, endpoint, "gains")?,
            current_gains: stream(node, endpoint, "current_gains", 1, 16)?,
            // Bursts of one message per action at the end of each episode: deep, like the streams.
            learner_progress: stream(node, endpoint, "learner_progress", 1, DEEP_BUFFER)?,
            recorder_progress: stream(node, endpoint, "recorder_progress", 1, SHALLOW_BUFFER)?,
            wake_controller: event(node, endpoint, "wake_controller")?,
            wake_plant: event(node, endpoint, "wake_plant")?,
        })
    }

    /// Names of the services, for tools and messages.
    pub fn names(endpoint: &Endpoint) -> Vec<String> {
        [
            "state",
            "command",
            "reset",
            "loop_stats",
            "iteration_report",
            "gains",
            "current_gains",
            "learner_progress",
            "recorder_progress",
            "wake_controller",
            "wake_plant",
        ]
        .iter()
        .map(|s| endpoint.service_name(s))
        .collect()
    }
}

/// Walks a publisher's send path without sending (refresh its connections, loan a sample and
/// give it back), so the next real send runs on warm caches. After 10 ms without a send, the
/// first one costs 5-10 us of cache misses on a small VM; a process about to send calls this
/// while it waits.
pub fn warm_up<T: Debug + ZeroCopySend>(
    publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
) {
    use iceoryx2::port::update_connections::UpdateConnections;
    let _ = publisher.update_connections();
    drop(publisher.loan_uninit());
}

/// Polls of a spinning wait between two [`warm_up`]s of the publisher that answers it (about
/// every 50-100 us: cheap, and often enough that the send path never goes cold).
pub const WARM_UP_EVERY_POLLS: u32 = 1024;

/// A listener on an event service, or an error with context.
pub fn listener(service: &EventService) -> Result<Listener<ipc::Service>, IpcError> {
    service.listener_builder().create().ipc(|| "create event listener".into())
}

/// A notifier on an event service, or an error with context.
pub fn notifier(service: &EventService) -> Result<Notifier<ipc::Service>, IpcError> {
    service.notifier_builder().create().ipc(|| "create event notifier".into())
}
