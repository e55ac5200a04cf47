//! The ground side: the vehicle's streams published into the ground domain, and the ground
//! domain's gains service answered by asking the vehicle.

use crate::health::{Presence, Reception};
use crate::keys::{self, Downlink, Stamp};
use crate::{Side, open_session};
use anyhow::Result;
use rlilc_contract::layout::{PlainBytes, from_bytes, to_bytes};
use rlilc_contract::log_line;
use rlilc_contract::services::{ActiveRequest, Endpoint, IpcContext, Payload, Publisher, Server, Services};
use rlilc_contract::signals;
use rlilc_contract::wire::{
    Command, CurrentGains, GainsRequest, GainsResponse, IterationReport, LoopStats, State, Tracking,
};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Events from Zenoh's threads for the main loop (which alone holds the iceoryx2 ports).
enum Event {
    /// A sample of vehicle `k`.
    Sample(usize, zenoh::sample::Sample),
    /// The vehicle's token of vehicle `k` appeared (true) or went away.
    Vehicle(usize, bool),
    /// The answer to gains query `id`.
    Reply(u64, zenoh::query::Reply),
    /// Gains query `id` is over (every answer, if any, came before).
    QueryDone(u64),
}

/// Queue between Zenoh's threads and the main loop: seconds of the 100 Hz streams.
const INBOX: usize = 4096;

/// How long one gains query waits for the vehicle's answer (the controller's answer included):
/// within the learner's own 20 s.
const GAINS_QUERY_TIMEOUT: Duration = Duration::from_secs(16);

/// How long a gains request is offered again while no vehicle answers at all (the link down, or
/// the vehicle not up yet).
const GAINS_GIVE_UP: Duration = Duration::from_secs(18);

/// How soon a gains request that reached no vehicle is offered again.
const GAINS_RETRY: Duration = Duration::from_millis(250);

/// Sends [`Event::QueryDone`] when Zenoh drops a query's callback, i.e. when the query is over.
struct DoneGuard(u64, mpsc::SyncSender<Event>);

impl Drop for DoneGuard {
    fn drop(&mut self) {
        let _ = self.1.try_send(Event::QueryDone(self.0));
    }
}

/// The ground domain's publishers of one vehicle's downlink streams.
struct Uplink {
    state: Publisher<State>,
    command: Publisher<Command>,
    loop_stats: Publisher<LoopStats>,
    iteration_report: Publisher<IterationReport>,
    current_gains: Publisher<CurrentGains>,
    tracking: Publisher<Tracking>,
}

/// Publishes one sample's bytes as a `T`; a wrong length is the error.
fn publish<T: Payload + PlainBytes>(publisher: &Publisher<T>, bytes: &[u8]) -> Result<T, String> {
    let value = from_bytes::<T>(bytes)?;
    publisher.send_copy(value).map_err(|e| format!("publish: {e:?}"))?;
    Ok(value)
}

/// A gains request of a ground process, forwarded to the vehicle.
struct PendingGains {
    id: u64,
    vehicle: usize,
    active: ActiveRequest<GainsRequest, GainsResponse>,
    request: GainsRequest,
    /// When the current query went out.
    asked: Instant,
    /// Until when it is offered again while nobody answers.
    give_up: Instant,
    /// A query is out for it.
    in_flight: bool,
    /// When to send the next query, while none is out.
    ask_at: Instant,
}

/// One vehicle as the ground sees it.
struct GroundLink {
    endpoint: Endpoint,
    uplink: Uplink,
    gains_server: Server<GainsRequest, GainsResponse>,
    vehicle: Presence,
    reception: Reception,
    /// Samples whose bytes did not make a wire value (the first is logged).
    rejected: u64,
    // Held for their Drop.
    _services: Services,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _presence: crate::PresenceDeclarations,
}

impl GroundLink {
    fn sample(&mut self, sample: &zenoh::sample::Sample) {
        let bytes = sample.payload().to_bytes();
        let stamp = sample.attachment().and_then(|a| Stamp::from_bytes(&a.to_bytes()));
        let u = &self.uplink;
        let published = match Downlink::of_key(sample.key_expr().as_str()) {
            Some(Downlink::State) => publish(&u.state, &bytes).map(|state| {
                if let Some(gap) = self.reception.state(state.seq, stamp, rlilc_contract::clock::unix_ns()) {
                    log_line!(
                        "[link] {}: {} state(s) missing after seq {} (the recording shows the gap)",
                        self.endpoint.vehicle,
                        gap.missing,
                        gap.after_seq
                    );
                }
            }),
            Some(Downlink::Command) => publish(&u.command, &bytes).map(drop),
            Some(Downlink::LoopStats) => publish(&u.loop_stats, &bytes).map(|stats| {
                if stats.end_of_run != 0 {
                    self.vehicle.run_is_over();
                }
            }),
            Some(Downlink::IterationReport) => publish(&u.iteration_report, &bytes).map(drop),
            Some(Downlink::CurrentGains) => publish(&u.current_gains, &bytes).map(drop),
            Some(Downlink::Tracking) => publish(&u.tracking, &bytes).map(drop),
            // Not a downlink stream (a newer vehicle's): not ours to publish.
            None => Ok(()),
        };
        if let Err(why) = published {
            if self.rejected == 0 {
                log_line!(
                    "[link] {}: dropped a sample of {} from the link: {why} (further ones are only counted)",
                    self.endpoint.vehicle,
                    sample.key_expr()
                );
            }
            self.rejected += 1;
        }
    }

    fn vehicle_changed(&mut self, present: bool) {
        if let Some(change) = self.vehicle.changed(present, Instant::now()) {
            crate::log_change(Side::Ground, &self.endpoint.vehicle, change);
        }
    }
}

/// The gains requests in flight to the vehicles.
struct Deployments {
    pending: Vec<PendingGains>,
    next_id: u64,
    tx: mpsc::SyncSender<Event>,
}

impl Deployments {
    /// Sends (again) every request that has no query in flight.
    fn ask(&mut self, session: &zenoh::Session, links: &[GroundLink]) -> Result<()> {
        let now = Instant::now();
        for p in self.pending.iter_mut().filter(|p| !p.in_flight && p.ask_at <= now) {
            let (id, tx) = (p.id, self.tx.clone());
            let done = DoneGuard(id, tx.clone());
            session
                .get(keys::gains(&links[p.vehicle].endpoint))
                .payload(to_bytes(&p.request).to_vec())
                .timeout(GAINS_QUERY_TIMEOUT)
                .callback(move |reply| {
                    let _ = &done;
                    let _ = tx.try_send(Event::Reply(id, reply));
                })
                .wait()
                .map_err(|e| anyhow::anyhow!("ask {} for gains: {e}", links[p.vehicle].endpoint.vehicle))?;
            p.in_flight = true;
            p.asked = now;
        }
        Ok(())
    }

    /// The vehicle's answer: to the ground process that asked.
    fn reply(&mut self, id: u64, reply: &zenoh::query::Reply, links: &[GroundLink]) {
        let Some(k) = self.pending.iter().position(|p| p.id == id) else { return };
        let vehicle = &links[self.pending[k].vehicle].endpoint.vehicle;
        match reply.result() {
            Ok(sample) => match from_bytes::<GainsResponse>(&sample.payload().to_bytes()) {
                Ok(response) => {
                    let p = self.pending.swap_remove(k);
                    // The asker may have given up and gone: said, and the link goes on.
                    let sent = match p.active.loan_uninit() {
                        Ok(answer) => {
                            answer.write_payload(response).send().map(drop).map_err(|e| format!("{e:?}"))
                        }
                        Err(e) => Err(format!("{e:?}")),
                    };
                    if let Err(e) = sent {
                        log_line!(
                            "[link] {vehicle}: the gains answer did not reach the ground process that asked: {e}"
                        );
                    }
                    log_line!(
                        "[link] {vehicle}: gains ({:.4}, {:.4}) {} by the vehicle's controller",
                        p.request.kp,
                        p.request.kd,
                        if response.accepted == 1 { "acknowledged" } else { "refused" }
                    );
                }
                Err(why) => {
                    // Answered, though unreadably: not asked again (the controller has decided).
                    log_line!(
                        "[link] {vehicle}: the vehicle's gains answer dropped: {why}; the asker gets no answer"
                    );
                    self.pending.swap_remove(k);
                }
            },
            Err(error) => {
                // The vehicle's link answered that it could not deliver: no retry (it said why).
                let why = String::from_utf8_lossy(&error.payload().to_bytes()).into_owned();
                log_line!("[link] {vehicle}: gains request not delivered: {why}; the asker gets no answer");
                self.pending.swap_remove(k);
            }
        }
    }

    /// A query ended: if nobody answered, ask again while there is time (the vehicle may not be
    /// reachable yet); a query that ran into its timeout is not repeated, since the vehicle may
    /// have applied the gains without its answer arriving.
    fn done(&mut self, id: u64, links: &[GroundLink]) {
        let Some(k) = self.pending.iter().position(|p| p.id == id) else { return };
        let p = &mut self.pending[k];
        let vehicle = &links[p.vehicle].endpoint.vehicle;
        let now = Instant::now();
        if now.duration_since(p.asked) >= GAINS_QUERY_TIMEOUT {
            log_line!(
                "[link] {vehicle}: no answer to gains ({:.4}, {:.4}) within {GAINS_QUERY_TIMEOUT:?}; the vehicle may have \
                 applied them (its current_gains says)",
                p.request.kp,
                p.request.kd
            );
            self.pending.swap_remove(k);
        } else if now > p.give_up {
            log_line!(
                "[link] {vehicle}: gains ({:.4}, {:.4}) not delivered: the vehicle was not reachable for {GAINS_GIVE_UP:?}",
                p.request.kp,
                p.request.kd
            );
            self.pending.swap_remove(k);
        } else {
            p.in_flight = false;
            p.ask_at = now + GAINS_RETRY;
        }
    }
}

/// Runs the ground side until SIGINT/SIGTERM.
pub fn run(endpoints: &[Endpoint], config: zenoh::Config, poll: Duration) -> Result<()> {
    let session = open_session(config)?;
    let node = endpoints[0].node("link")?;
    let (tx, rx) = mpsc::sync_channel::<Event>(INBOX);
    let mut links = Vec::with_capacity(endpoints.len());
    for (k, endpoint) in endpoints.iter().enumerate() {
        let services = Services::open(&node, endpoint)?;
        // The state publisher last: the launcher takes it as "the link is up".
        let uplink = Uplink {
            command: services.command.publisher()?,
            loop_stats: services.loop_stats.publisher()?,
            iteration_report: services.iteration_report.publisher()?,
            current_gains: services.current_gains.publisher()?,
            tracking: services.tracking.publisher()?,
            state: services.state.publisher()?,
        };
        let gains_server = services.gains.server()?;
        let samples = tx.clone();
        let subscriber = session
            .declare_subscriber(keys::downlink_selector(endpoint))
            .callback(move |sample| {
                // Full only when this process falls seconds behind: the sample is lost, and the
                // recorder's sequence check shows it.
                let _ = samples.try_send(Event::Sample(k, sample));
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribe to {}: {e}", keys::downlink_selector(endpoint)))?;
        let changes = tx.clone();
        let presence = crate::declare_presence(&session, endpoint, Side::Ground, move |present| {
            let _ = changes.try_send(Event::Vehicle(k, present));
        })?;
        links.push(GroundLink {
            endpoint: endpoint.clone(),
            uplink,
            gains_server,
            vehicle: Presence::default(),
            reception: Reception::default(),
            rejected: 0,
            _services: services,
            _subscriber: subscriber,
            _presence: presence,
        });
    }
    let mut deployments = Deployments { pending: Vec::new(), next_id: 0, tx };
    log_line!(
        "[link] ground side up (Zenoh id {}): bringing {} into domain {:?}, gains requests to the vehicle",
        session.zid(),
        endpoints.iter().map(keys::downlink_selector).collect::<Vec<_>>().join(", "),
        endpoints[0].domain
    );
    while !signals::stop_requested() {
        let until = Instant::now() + poll;
        while let Ok(event) = rx.recv_timeout(until.saturating_duration_since(Instant::now())) {
            match event {
                Event::Sample(k, sample) => links[k].sample(&sample),
                Event::Vehicle(k, present) => links[k].vehicle_changed(present),
                Event::Reply(id, reply) => deployments.reply(id, &reply, &links),
                Event::QueryDone(id) => deployments.done(id, &links),
            }
        }
        for (k, link) in links.iter().enumerate() {
            while let Some(active) = link.gains_server.receive().ipc(|| "receive gains request".into())? {
                let request = *active.payload();
                let now = Instant::now();
                deployments.pending.push(PendingGains {
                    id: deployments.next_id,
                    vehicle: k,
                    active,
                    request,
                    asked: now,
                    give_up: now + GAINS_GIVE_UP,
                    in_flight: false,
                    ask_at: now,
                });
                deployments.next_id += 1;
            }
        }
        deployments.ask(&session, &links)?;
    }
    let now = Instant::now();
    for link in &links {
        let rejected = if link.rejected > 0 {
            format!("; {} malformed sample(s) dropped", link.rejected)
        } else {
            String::new()
        };
        log_line!(
            "[link] {}: stopped on {}: {}{rejected}; link lost {} time(s), {:.1} s down",
            link.endpoint.vehicle,
            signals::describe(),
            link.reception.describe(),
            link.vehicle.losses,
            link.vehicle.down_until(now).as_secs_f64()
        );
    }
    drop(links);
    session.close().wait().map_err(|e| anyhow::anyhow!("close the Zenoh session: {e}"))
}
