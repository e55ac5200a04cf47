//! The vehicle side: the local streams onto Zenoh, the ground's gains requests to the controller.

use crate::health::Presence;
use crate::keys::{self, Downlink, Stamp};
use crate::{Side, open_session};
use anyhow::Result;
use rlilc_contract::layout::{PlainBytes, from_bytes, to_bytes};
use rlilc_contract::log_line;
use rlilc_contract::services::{
    Client, Depth, Endpoint, IpcContext, Payload, PendingResponse, Services, Stream, Subscriber,
};
use rlilc_contract::wire::{
    Command, CurrentGains, GainsRequest, GainsResponse, IterationReport, LoopStats, State, Tracking,
};
use rlilc_contract::{clock, signals};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// Events from Zenoh's threads for the main loop (which alone holds the iceoryx2 ports).
enum Event {
    /// The ground asks vehicle `k` for gains.
    Query(usize, zenoh::query::Query),
    /// The ground's token of vehicle `k` appeared (true) or went away.
    Ground(usize, bool),
}

/// How long the controller has to answer a gains request before the ground is told so.
const GAINS_ANSWER_TIMEOUT: Duration = Duration::from_secs(15);

/// Queue between Zenoh's threads and the main loop: gains requests and link changes only.
const INBOX: usize = 64;

/// One downlink stream: the local subscriber and the Zenoh publisher of its key.
struct Lane<T: Payload> {
    subscriber: Subscriber<T>,
    publisher: zenoh::pubsub::Publisher<'static>,
    sent: u64,
}

impl<T: Payload + PlainBytes> Lane<T> {
    fn open(
        session: &zenoh::Session,
        stream: &Stream<T>,
        endpoint: &Endpoint,
        downlink: Downlink,
    ) -> Result<Self> {
        let key = keys::data(endpoint, downlink.service());
        let publisher = session
            .declare_publisher(key.clone())
            // Each sample on its own, at once: 100 Hz of small messages, latency first.
            .express(true)
            // A congested link makes the put wait rather than drop: the samples wait in this
            // link's own iceoryx2 queue meanwhile (20 s of states), never in the loop. `Drop`
            // lost single samples of a two-vehicle run on a busy 2-core machine (it gives up on a
            // sample not queued within 1 ms). A dead link stops blocking once the lease (1 s)
            // closes the session.
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| anyhow::anyhow!("declare the Zenoh publisher {key}: {e}"))?;
        Ok(Self { subscriber: stream.subscriber(Depth::Every)?, publisher, sent: 0 })
    }

    /// Puts every queued sample on Zenoh; `waited` says how long one has waited since it was
    /// published (states know; 0 for the rest).
    fn forward(&mut self, mut waited: impl FnMut(&T, u64) -> u64) -> Result<()> {
        while let Some(sample) = self.subscriber.receive().ipc(|| "receive a sample to send".into())? {
            let now = clock::now_ns();
            let stamp =
                Stamp { sent_unix_ns: rlilc_contract::clock::unix_ns(), waited_ns: waited(&sample, now) };
            self.publisher
                .put(to_bytes::<T>(&sample).to_vec())
                .attachment(stamp.to_bytes().to_vec())
                .wait()
                .map_err(|e| anyhow::anyhow!("put on {}: {e}", self.publisher.key_expr()))?;
            self.sent += 1;
        }
        Ok(())
    }
}

/// A gains request of the ground, sent to the controller and awaiting its answer.
struct PendingGains {
    query: zenoh::query::Query,
    request: GainsRequest,
    response: PendingResponse<GainsRequest, GainsResponse>,
    give_up: Instant,
}

/// One vehicle's link: its streams, its gains client, its Zenoh declarations.
struct VehicleLink {
    endpoint: Endpoint,
    services: Services,
    state: Lane<State>,
    command: Lane<Command>,
    loop_stats: Lane<LoopStats>,
    iteration_report: Lane<IterationReport>,
    current_gains: Lane<CurrentGains>,
    tracking: Lane<Tracking>,
    gains: Client<GainsRequest, GainsResponse>,
    pending: Vec<PendingGains>,
    ground: Presence,
    answered: u64,
    /// Declared once the controller serves gains ([`VehicleLink::offer_gains`]).
    queryable: Option<zenoh::query::Queryable<()>>,
    // Held for their Drop: undeclared when the link ends.
    _presence: crate::PresenceDeclarations,
}

impl VehicleLink {
    fn forward(&mut self) -> Result<()> {
        // In the order they were published at the end of a run: the last report, then the
        // plant's final statistics (which tell the ground the run is over).
        self.iteration_report.forward(|_, _| 0)?;
        self.current_gains.forward(|_, _| 0)?;
        // A state's wait since the plant published it, on this host's monotonic clock.
        self.state.forward(|s: &State, now| now.saturating_sub(s.published_ns))?;
        self.command.forward(|_, _| 0)?;
        self.tracking.forward(|_, _| 0)?;
        let ground = &mut self.ground;
        self.loop_stats.forward(|stats: &LoopStats, _| {
            if stats.end_of_run != 0 {
                ground.run_is_over();
            }
            0
        })
    }

    fn sent(&self) -> u64 {
        self.state.sent
            + self.command.sent
            + self.loop_stats.sent
            + self.iteration_report.sent
            + self.current_gains.sent
            + self.tracking.sent
    }

    /// Declares the gains queryable once a controller serves gains here. Until then a ground's
    /// request finds no queryable and is asked again, rather than refused while the vehicle's
    /// processes start (the link starts before them).
    fn offer_gains(
        &mut self,
        session: &zenoh::Session,
        k: usize,
        tx: &mpsc::SyncSender<Event>,
    ) -> Result<()> {
        if self.queryable.is_some() || self.services.gains.servers() == 0 {
            return Ok(());
        }
        let queries = tx.clone();
        let queryable = session
            .declare_queryable(keys::gains(&self.endpoint))
            .callback(move |query| {
                // Full only if the main loop is stuck; the ground then hears nothing and says so.
                let _ = queries.try_send(Event::Query(k, query));
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("declare the gains queryable of {}: {e}", self.endpoint.vehicle))?;
        self.queryable = Some(queryable);
        Ok(())
    }

    /// A gains request from the ground: checked, then sent to the controller.
    fn ask(&mut self, query: zenoh::query::Query) -> Result<()> {
        let vehicle = &self.endpoint.vehicle;
        let request = query
            .payload()
            .ok_or_else(|| "a gains query without a request".to_string())
            .and_then(|p| from_bytes::<GainsRequest>(&p.to_bytes()));
        let refuse = |query: zenoh::query::Query, why: String| {
            log_line!("[link] {vehicle}: gains request from the ground not delivered: {why}");
            if let Err(e) = query.reply_err(why).wait() {
                log_line!("[link] {vehicle}: the ground did not hear it either: {e}");
            }
            Ok(())
        };
        let request = match request {
            Ok(r) => r,
            Err(why) => return refuse(query, why),
        };
        if self.services.gains.servers() == 0 {
            return refuse(query, format!("no controller of {vehicle} serves gains on this host"));
        }
        let most = rlilc_contract::services::qos::MAX_ACTIVE_REQUESTS_PER_CLIENT;
        if self.pending.len() >= most {
            return refuse(query, format!("{most} gains requests are in flight already"));
        }
        let response = self.gains.send_copy(request).ipc(|| "send gains request".into())?;
        self.pending.push(PendingGains {
            query,
            request,
            response,
            give_up: Instant::now() + GAINS_ANSWER_TIMEOUT,
        });
        Ok(())
    }

    /// Sends the controller's answers back to the ground.
    fn answer(&mut self) -> Result<()> {
        let vehicle = self.endpoint.vehicle.clone();
        let mut k = 0;
        while k < self.pending.len() {
            let p = &self.pending[k];
            if let Some(response) = p.response.receive().ipc(|| "receive gains response".into())? {
                let response = *response;
                let p = self.pending.swap_remove(k);
                // The ground may have given up or be gone: said, and the link goes on.
                if let Err(e) = p.query.reply(p.query.key_expr().clone(), to_bytes(&response).to_vec()).wait()
                {
                    log_line!("[link] {vehicle}: the controller's answer did not reach the ground: {e}");
                }
                self.answered += 1;
                log_line!(
                    "[link] {vehicle}: gains ({:.4}, {:.4}) from the ground {}",
                    p.request.kp,
                    p.request.kd,
                    if response.accepted == 1 {
                        format!(
                            "accepted by the controller from iteration {}",
                            response.applies_from_iteration
                        )
                    } else {
                        "refused by the controller".to_string()
                    }
                );
            } else if Instant::now() > p.give_up {
                let p = self.pending.swap_remove(k);
                let why =
                    format!("the controller of {vehicle} did not answer within {GAINS_ANSWER_TIMEOUT:?}");
                log_line!("[link] {why}");
                if let Err(e) = p.query.reply_err(why).wait() {
                    log_line!("[link] {vehicle}: the ground did not hear it either: {e}");
                }
            } else {
                k += 1;
            }
        }
        Ok(())
    }

    fn ground_changed(&mut self, present: bool) {
        if let Some(change) = self.ground.changed(present, Instant::now()) {
            crate::log_change(Side::Vehicle, &self.endpoint.vehicle, change);
        }
    }
}

/// Runs the vehicle side until SIGINT/SIGTERM.
pub fn run(endpoints: &[Endpoint], config: zenoh::Config, poll: Duration) -> Result<()> {
    let session = open_session(config)?;
    let node = endpoints[0].node("link")?;
    let (tx, rx) = mpsc::sync_channel::<Event>(INBOX);
    let mut links = Vec::with_capacity(endpoints.len());
    for (k, endpoint) in endpoints.iter().enumerate() {
        let services = Services::open(&node, endpoint)?;
        let changes = tx.clone();
        let presence = crate::declare_presence(&session, endpoint, Side::Vehicle, move |present| {
            let _ = changes.try_send(Event::Ground(k, present));
        })?;
        // The state lane last: its subscriber is what the launcher waits for.
        let command = Lane::open(&session, &services.command, endpoint, Downlink::Command)?;
        let loop_stats = Lane::open(&session, &services.loop_stats, endpoint, Downlink::LoopStats)?;
        let iteration_report =
            Lane::open(&session, &services.iteration_report, endpoint, Downlink::IterationReport)?;
        let current_gains = Lane::open(&session, &services.current_gains, endpoint, Downlink::CurrentGains)?;
        let tracking = Lane::open(&session, &services.tracking, endpoint, Downlink::Tracking)?;
        let state = Lane::open(&session, &services.state, endpoint, Downlink::State)?;
        let gains = services.gains.client()?;
        links.push(VehicleLink {
            endpoint: endpoint.clone(),
            services,
            state,
            command,
            loop_stats,
            iteration_report,
            current_gains,
            tracking,
            gains,
            pending: Vec::new(),
            ground: Presence::default(),
            answered: 0,
            queryable: None,
            _presence: presence,
        });
    }
    log_line!(
        "[link] vehicle side up (Zenoh id {}): sending {} to the ground, answering its gains requests once a controller serves them",
        session.zid(),
        endpoints.iter().map(keys::downlink_selector).collect::<Vec<_>>().join(", ")
    );
    while !signals::stop_requested() {
        let until = Instant::now() + poll;
        while let Ok(event) = rx.recv_timeout(until.saturating_duration_since(Instant::now())) {
            match event {
                Event::Query(k, query) => links[k].ask(query)?,
                Event::Ground(k, present) => links[k].ground_changed(present),
            }
        }
        for (k, link) in links.iter_mut().enumerate() {
            link.offer_gains(&session, k, &tx)?;
            link.forward()?;
            link.answer()?;
        }
    }
    let now = Instant::now();
    for link in &links {
        log_line!(
            "[link] {}: stopped on {}: {} samples sent ({} states), {} gains request(s) answered; link lost {} time(s), {:.1} s down",
            link.endpoint.vehicle,
            signals::describe(),
            link.sent(),
            link.state.sent,
            link.answered,
            link.ground.losses,
            link.ground.down_until(now).as_secs_f64()
        );
    }
    drop(links);
    session.close().wait().map_err(|e| anyhow::anyhow!("close the Zenoh session: {e}"))
}
