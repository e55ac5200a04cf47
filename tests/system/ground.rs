//! A vehicle and its ground station as two launches in two iceoryx2 domains, joined over Zenoh
//! on loopback with mutual TLS (the keys of `rlilc link keys`): what the ground records, the
//! gains deployed across the link, a cut link, and what a stranger on the network gets.

use crate::util::*;
use rlilc_contract::wire::{State, Tracking};
use rlilc_recorder::read::Recording;
use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A free TCP port on loopback (bound and released: the vehicle's Zenoh listens on it next).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The vehicle side and the ground side of one sandbox: two domains, one scenario, and the link's
/// keys made by `rlilc link keys` in the sandbox, where both launches find them by default.
struct Pair {
    sandbox: Sandbox,
    ground_domain: String,
    scenario: String,
}

impl Pair {
    fn new(name: &str, scenario: &str) -> Self {
        let sandbox = Sandbox::new(name);
        let ground_domain = format!("{}g", sandbox.domain.trim_end_matches('_')) + "_";
        let scenario = sandbox.file("scenario.toml", scenario).to_str().unwrap().to_string();
        let keys = output(Command::new(rlilc()).args(["link", "keys"]).current_dir(&sandbox.dir));
        assert!(keys.status.success(), "rlilc link keys: {}", String::from_utf8_lossy(&keys.stderr));
        Self { sandbox, ground_domain, scenario }
    }

    fn vehicle(&self, listen: &str, args: &[&str]) -> Running {
        let run_dir = self.sandbox.dir.join("vehicle");
        let mut all = vec!["--side", "vehicle", "--scenario", &self.scenario, "--zenoh-listen", listen];
        all.extend(["--run-dir", run_dir.to_str().unwrap()]);
        all.extend_from_slice(args);
        self.sandbox.start_launch(&all)
    }

    fn ground(&self, connect: &str, args: &[&str]) -> Running {
        let run_dir = self.sandbox.dir.join("ground");
        let mut command = Command::new(rlilc());
        command
            .args([
                "launch",
                "--domain",
                &self.ground_domain,
                "--side",
                "ground",
                "--scenario",
                &self.scenario,
            ])
            .args(["--zenoh-connect", connect, "--run-dir", run_dir.to_str().unwrap()])
            .args(args)
            .current_dir(&self.sandbox.dir);
        Running::start(command)
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        // The ground domain's, as the sandbox removes its own.
        remove_domain_files(&self.ground_domain);
    }
}

fn total_errors(summary: &serde_json::Value) -> Vec<f64> {
    summary["iterations"].as_array().unwrap().iter().map(|i| i["total_error_m_s"].as_f64().unwrap()).collect()
}

/// The issue's acceptance run: the learner trains on the ground and deploys across the link (the
/// ground started first, the vehicle a second later), the vehicle's controller acknowledges and
/// flies the gains, the ground's recorder records the vehicle's 100 Hz stream with 0 gaps and its
/// live view streams it to a Foxglove client; the ground's summary is the vehicle's.
#[test]
#[cfg_attr(not(all(feature = "link", feature = "live")), ignore = "needs --features link,live")]
fn the_ground_station_records_the_vehicle_over_zenoh_and_deploys_the_learned_gains() {
    let pair = Pair::new(
        "ground-deploy",
        &format!("[trajectory]\nduration_s = 2.0\n[timing]\nclock = \"realtime\"\n{SMALL_LEARNING}"),
    );
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let vehicle_json = pair.sandbox.dir.join("vehicle.json");
    let ground_json = pair.sandbox.dir.join("ground.json");
    // The ground station first: its learner deploys before the vehicle is up, and the request
    // is offered again until the vehicle's controller serves gains.
    let ground = pair.ground(
        &endpoint,
        &["--iterations", "3", "--summary-json", ground_json.to_str().unwrap(), "--live", "127.0.0.1:0"],
    );
    ground.wait_for_line("[learner] learned", Duration::from_secs(60));
    let vehicle =
        pair.vehicle(&endpoint, &["--iterations", "3", "--summary-json", vehicle_json.to_str().unwrap()]);
    // The monitor on the ground: its live view streams the vehicle's states.
    let line = ground.wait_for_line("[live] Foxglove live view on ws://", Duration::from_secs(60));
    let url = line.split_whitespace().find(|w| w.starts_with("ws://")).expect("the url").to_string();
    let live_states = crate::live::foxglove_states(&url, 5, || ground.lines().join("\n"));
    assert!(live_states.windows(2).all(|w| w[0] < w[1]), "{live_states:?}");
    let (vehicle, ground) = (vehicle.wait(Duration::from_secs(120)), ground.wait(Duration::from_secs(120)));
    let both = format!("VEHICLE {}\n\nGROUND {}", vehicle.log(), ground.log());
    assert_eq!((vehicle.code, ground.code), (Some(0), Some(0)), "{both}");

    // Deployed across the link, acknowledged by the vehicle's controller.
    let has = |run: &Finished, text: &str| run.stderr.iter().any(|l| l.contains(text));
    assert!(
        has(&ground, "[link] quad0: gains (0.7500, 0.0000) acknowledged by the vehicle's controller"),
        "{both}"
    );
    assert!(has(&ground, "[learner] deployed (0.75, 0.00)"), "{both}");
    assert!(has(&vehicle, "[controller] gains (0.7500, 0.0000) accepted"), "{both}");
    assert!(has(&ground, "the vehicle's link ended with its run"), "{both}");
    assert!(!both.contains("LOST"), "{both}");

    // The ground's summary is the vehicle's run, iteration by iteration.
    let (v, g) = (read_json(&vehicle_json), read_json(&ground_json));
    assert_eq!(total_errors(&v).len(), 3, "{v}");
    assert_eq!(total_errors(&g), total_errors(&v), "{both}");
    assert_eq!(g["learned"]["kp"], 0.75, "{g}");

    // Every state from the link's first, in order, none missing; the three reports.
    let recording = Recording::read(&pair.sandbox.dir.join("ground").join("run.mcap")).unwrap();
    let summary = recording.summary().expect("the recorder's summary");
    assert_eq!((summary["gaps"].as_str(), summary["missing"].as_str()), ("0", "0"), "{summary:?}");
    let seqs: Vec<u64> = recording.decode::<State>().unwrap().iter().map(|s| s.value.seq).collect();
    assert!(seqs.len() >= 3 * 201, "{} states", seqs.len());
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "states out of order or missing");
    // The controller's reference and error cross too: the ground can plot the error.
    let tracking = recording.decode::<Tracking>().unwrap();
    assert!(tracking.len() >= 3 * 201, "{} tracking samples on the ground", tracking.len());
    let line = ground.stderr.iter().find(|l| l.contains("states received")).expect("the ground link's count");
    assert!(line.contains(" 0 lost in 0 gap(s)"), "{line}");
}

/// A TCP relay between the ground's Zenoh and the vehicle's: cut, it closes every connection
/// and refuses new ones; restored, it accepts again on the same port.
struct Relay {
    port: u16,
    open: Arc<AtomicBool>,
    connections: Arc<Mutex<Vec<TcpStream>>>,
    stop: Arc<AtomicBool>,
}

impl Relay {
    fn start(target: u16) -> Self {
        let port = free_port();
        let open = Arc::new(AtomicBool::new(true));
        let stop = Arc::new(AtomicBool::new(false));
        let connections = Arc::new(Mutex::new(Vec::new()));
        let (o, s, c) = (open.clone(), stop.clone(), connections.clone());
        std::thread::spawn(move || {
            while !s.load(Ordering::SeqCst) {
                // Closed while cut: a connection attempt is refused, as with a link that is down.
                if !o.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(10));
                    continue;
                }
                let listener = TcpListener::bind(("127.0.0.1", port)).unwrap();
                listener.set_nonblocking(true).unwrap();
                while o.load(Ordering::SeqCst) && !s.load(Ordering::SeqCst) {
                    match listener.accept() {
                        Ok((inbound, _)) => {
                            inbound.set_nonblocking(false).unwrap();
                            // The vehicle gone (its run over): the attempt fails, as it would.
                            let Ok(outbound) = TcpStream::connect(("127.0.0.1", target)) else { continue };
                            let mut conns = c.lock().unwrap();
                            conns.push(inbound.try_clone().unwrap());
                            conns.push(outbound.try_clone().unwrap());
                            pipe(inbound.try_clone().unwrap(), outbound.try_clone().unwrap());
                            pipe(outbound, inbound);
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
            }
        });
        Self { port, open, connections, stop }
    }

    fn cut(&self) {
        self.open.store(false, Ordering::SeqCst);
        for c in self.connections.lock().unwrap().drain(..) {
            let _ = c.shutdown(Shutdown::Both);
        }
    }

    fn restore(&self) {
        self.open.store(true, Ordering::SeqCst);
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.cut();
    }
}

/// Copies one direction of a connection until either end closes.
fn pipe(mut from: TcpStream, mut to: TcpStream) {
    std::thread::spawn(move || {
        let mut buf = [0u8; 16 * 1024];
        while let Ok(n) = from.read(&mut buf) {
            if n == 0 || to.write_all(&buf[..n]).is_err() {
                break;
            }
        }
        let _ = to.shutdown(Shutdown::Both);
    });
}

/// The link cut for two seconds in the middle of a flight: both sides name the loss and the
/// return, the vehicle flies every iteration regardless, and the ground's recording counts the
/// states it missed as a gap.
#[test]
#[cfg_attr(not(feature = "link"), ignore = "needs --features link")]
fn a_cut_link_is_named_on_both_sides_and_its_gap_recorded_while_the_vehicle_flies_on() {
    let pair = Pair::new("ground-cut", "[trajectory]\nduration_s = 4.0\n[timing]\nclock = \"realtime\"\n");
    let vehicle_port = free_port();
    let relay = Relay::start(vehicle_port);
    let vehicle_json = pair.sandbox.dir.join("vehicle.json");
    let vehicle = pair.vehicle(
        &format!("tls/127.0.0.1:{vehicle_port}"),
        &["--no-learner", "--iterations", "3", "--summary-json", vehicle_json.to_str().unwrap()],
    );
    vehicle.wait_for_line("[launch] started controller", Duration::from_secs(60));
    let ground =
        pair.ground(&format!("tls/127.0.0.1:{}", relay.port), &["--no-learner", "--iterations", "3"]);
    ground.wait_for_line("[link] quad0: the vehicle is connected", Duration::from_secs(30));
    pair.sandbox.wait_for_state(0, 100, Duration::from_secs(30));
    relay.cut();
    ground.wait_for_line("link to the vehicle LOST", Duration::from_secs(10));
    vehicle.wait_for_line("link to the ground station LOST", Duration::from_secs(10));
    std::thread::sleep(Duration::from_secs(2));
    relay.restore();
    ground.wait_for_line("link to the vehicle back after", Duration::from_secs(15));
    vehicle.wait_for_line("link to the ground station back after", Duration::from_secs(15));
    let (vehicle, ground) = (vehicle.wait(Duration::from_secs(120)), ground.wait(Duration::from_secs(120)));
    let both = format!("VEHICLE {}\n\nGROUND {}", vehicle.log(), ground.log());
    // The vehicle's run is complete; the link lost is the ground's business.
    assert_eq!(vehicle.code, Some(0), "{both}");
    assert_eq!(total_errors(&read_json(&vehicle_json)).len(), 3, "{both}");
    assert_eq!(ground.code, Some(0), "{both}");

    let recording = Recording::read(&pair.sandbox.dir.join("ground").join("run.mcap")).unwrap();
    let summary = recording.summary().expect("the recorder's summary");
    let gaps: u64 = summary["gaps"].as_str().parse().unwrap();
    let missing: u64 = summary["missing"].as_str().parse().unwrap();
    // At least the two seconds cut: 200 states (and their commands).
    assert!(gaps >= 1 && missing >= 200, "{summary:?}\n{both}");
    let line = ground.stderr.iter().find(|l| l.contains("states received")).expect("the ground link's count");
    assert!(line.contains("link lost 1 time(s)"), "{line}");
}

/// The issue's attack on the link, by strangers with their own Zenoh sessions while a vehicle
/// flies and its ground station records: a plain TCP client without any certificate, one with a
/// certificate of another authority (trusting the link's own, whose certificate is public), and
/// one with a certificate of the link's own authority under the wrong name (the vehicle's pair
/// used against the vehicle, the ground's against the ground: what access control is for).
/// Against the vehicle each subscribes to everything and asks for gains; against the ground
/// (which listens too, here) each publishes fake states and a fake end-of-run. None gets a
/// sample or an answer, the vehicle flies its own gains throughout, and the ground records the
/// whole run without a gap. The ground's own certificate, as a control, does receive states.
#[test]
#[cfg_attr(not(feature = "link"), ignore = "needs --features link")]
fn a_stranger_without_the_grounds_certificate_gets_nothing_and_sets_nothing() {
    #[cfg(feature = "link")]
    stranger::attack_a_flying_link();
}

/// Strangers' Zenoh sessions for [`a_stranger_without_the_grounds_certificate_gets_nothing_and_sets_nothing`].
#[cfg(feature = "link")]
mod stranger {
    use super::*;
    use rlilc_contract::layout::to_bytes;
    use rlilc_contract::wire::{GainsRequest, LoopStats};
    use std::path::Path;
    use std::sync::atomic::AtomicUsize;
    use zenoh::Wait;

    /// The certificate a stranger presents, and the authority it trusts.
    struct Credentials<'a> {
        ca: &'a Path,
        cert: &'a Path,
        key: &'a Path,
    }

    fn session(endpoint: &str, tls: Option<&Credentials>) -> zenoh::Session {
        let mut config = zenoh::Config::default();
        let mut set = |key: &str, value: String| config.insert_json5(key, &value).unwrap();
        set("mode", r#""peer""#.into());
        set("connect/endpoints", format!("[{endpoint:?}]"));
        set("listen/endpoints", "[]".into());
        set("scouting/multicast/enabled", "false".into());
        set("scouting/gossip/enabled", "false".into());
        if let Some(c) = tls {
            let path = |p: &Path| format!("{:?}", p.display().to_string());
            set("transport/link/tls/root_ca_certificate", path(c.ca));
            set("transport/link/tls/connect_certificate", path(c.cert));
            set("transport/link/tls/connect_private_key", path(c.key));
            set("transport/link/tls/enable_mtls", "true".into());
            set("transport/link/tls/verify_name_on_connect", "false".into());
        }
        zenoh::open(config).wait().expect("a stranger's Zenoh session")
    }

    /// What a stranger got from the vehicle.
    #[derive(Debug, Default)]
    struct Loot {
        samples: usize,
        gains_answers: usize,
    }

    /// Listens to every key for `listen` (the ground's selector too) and, with `ask`, asks
    /// vehicle quad0 for gains.
    fn against_the_vehicle(endpoint: &str, tls: Option<&Credentials>, ask: bool, listen: Duration) -> Loot {
        let session = session(endpoint, tls);
        let samples = Arc::new(AtomicUsize::new(0));
        // Everything, and the very selector the ground station subscribes with.
        let _subscribers: Vec<_> = ["rlilc/**", "rlilc/v1/quad0/*"]
            .into_iter()
            .map(|selector| {
                let count = samples.clone();
                session
                    .declare_subscriber(selector)
                    .callback(move |_| {
                        count.fetch_add(1, Ordering::SeqCst);
                    })
                    .wait()
                    .unwrap()
            })
            .collect();
        let mut gains_answers = 0;
        if ask {
            let request = GainsRequest { kp: 0.35, kd: 1.65, ..GainsRequest::default() };
            let replies = session
                .get("rlilc/v1/quad0/gains")
                .payload(to_bytes(&request).to_vec())
                .timeout(listen)
                .wait()
                .unwrap();
            while let Ok(reply) = replies.recv() {
                gains_answers += usize::from(reply.result().is_ok());
            }
        } else {
            std::thread::sleep(listen);
        }
        session.close().wait().unwrap();
        Loot { samples: samples.load(Ordering::SeqCst), gains_answers }
    }

    /// Publishes states from the future and an end-of-run into whatever the session reaches.
    fn into_the_ground(endpoint: &str, tls: Option<&Credentials>) {
        let session = session(endpoint, tls);
        std::thread::sleep(Duration::from_millis(300));
        for k in 0..100u64 {
            let state = State { seq: 1_000_000 + k * 7, ..State::default() };
            session.put("rlilc/v1/quad0/state", to_bytes(&state).to_vec()).wait().unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
        let end = LoopStats { end_of_run: 1, ..LoopStats::default() };
        session.put("rlilc/v1/quad0/loop_stats", to_bytes(&end).to_vec()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(300));
        session.close().wait().unwrap();
    }

    pub fn attack_a_flying_link() {
        let pair =
            Pair::new("ground-stranger", "[trajectory]\nduration_s = 3.0\n[timing]\nclock = \"realtime\"\n");
        let other = output(
            Command::new(rlilc()).args(["link", "keys", "other-authority"]).current_dir(&pair.sandbox.dir),
        );
        assert!(other.status.success(), "{}", String::from_utf8_lossy(&other.stderr));
        // `rlilc link keys`'s default directory, in the sandbox, and the other authority's.
        let (keys, foreign) = (pair.sandbox.dir.join("link-keys"), pair.sandbox.dir.join("other-authority"));
        let (vehicle_port, ground_port) = (free_port(), free_port());
        let (at_vehicle, at_ground) =
            (format!("127.0.0.1:{vehicle_port}"), format!("127.0.0.1:{ground_port}"));
        let vehicle_json = pair.sandbox.dir.join("vehicle.json");
        let ground_json = pair.sandbox.dir.join("ground.json");
        let vehicle = pair.vehicle(
            &format!("tls/{at_vehicle}"),
            &["--no-learner", "--iterations", "3", "--summary-json", vehicle_json.to_str().unwrap()],
        );
        vehicle.wait_for_line("[launch] started controller", Duration::from_secs(60));
        let listen_too = format!("--zenoh-listen=tls/{at_ground}");
        let ground = pair.ground(
            &format!("tls/{at_vehicle}"),
            &[
                "--no-learner",
                "--iterations",
                "3",
                "--summary-json",
                ground_json.to_str().unwrap(),
                &listen_too,
            ],
        );
        ground.wait_for_line("[link] quad0: the vehicle is connected", Duration::from_secs(30));
        pair.sandbox.wait_for_state(0, 50, Duration::from_secs(30));

        let ca = keys.join("ca.pem");
        let pair_of =
            |dir: &Path, side: &str| (dir.join(format!("{side}.pem")), dir.join(format!("{side}.key")));
        let (foreign_cert, foreign_key) = pair_of(&foreign, "ground");
        let (vehicle_cert, vehicle_key) = pair_of(&keys, "vehicle");
        let (ground_cert, ground_key) = pair_of(&keys, "ground");
        let another_authority = Credentials { ca: &ca, cert: &foreign_cert, key: &foreign_key };
        let vehicles_own = Credentials { ca: &ca, cert: &vehicle_cert, key: &vehicle_key };
        let grounds_own = Credentials { ca: &ca, cert: &ground_cert, key: &ground_key };
        let listen = Duration::from_secs(3);
        let (tls_vehicle, tls_ground) = (format!("tls/{at_vehicle}"), format!("tls/{at_ground}"));
        let (loot, control) = std::thread::scope(|s| {
            let strangers = [
                s.spawn(|| against_the_vehicle(&format!("tcp/{at_vehicle}"), None, true, listen)),
                s.spawn(|| against_the_vehicle(&tls_vehicle, Some(&another_authority), true, listen)),
                s.spawn(|| against_the_vehicle(&tls_vehicle, Some(&vehicles_own), true, listen)),
            ];
            let control = s.spawn(|| against_the_vehicle(&tls_vehicle, Some(&grounds_own), false, listen));
            for (endpoint, credentials) in [
                (format!("tcp/{at_ground}"), None),
                (tls_ground.clone(), Some(&another_authority)),
                (tls_ground.clone(), Some(&grounds_own)),
            ] {
                s.spawn(move || into_the_ground(&endpoint, credentials));
            }
            let loot: Vec<Loot> = strangers.into_iter().map(|t| t.join().unwrap()).collect();
            (loot, control.join().unwrap())
        });
        let (vehicle, ground) =
            (vehicle.wait(Duration::from_secs(120)), ground.wait(Duration::from_secs(120)));
        let both = format!("VEHICLE {}\n\nGROUND {}", vehicle.log(), ground.log());
        assert!(
            control.samples > 0,
            "the ground's own certificate receives the streams: {control:?}\n{both}"
        );
        for (who, got) in ["plain TCP", "another authority", "the vehicle's certificate"].iter().zip(&loot) {
            assert_eq!((got.samples, got.gains_answers), (0, 0), "{who} got {got:?}\n{both}");
        }
        assert_eq!((vehicle.code, ground.code), (Some(0), Some(0)), "{both}");
        let has = |run: &Finished, text: &str| run.stderr.iter().any(|l| l.contains(text));
        assert!(
            has(&vehicle, "[link] vehicle side: mutual TLS; only the certificate named rlilc-ground"),
            "{both}"
        );
        assert!(
            has(&ground, "[link] ground side: mutual TLS; only the certificate named rlilc-vehicle"),
            "{both}"
        );

        // The vehicle flew its own gains throughout; no request reached its controller.
        let flown = read_json(&vehicle_json);
        let gains: Vec<(f64, f64)> = flown["iterations"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| (i["kp"].as_f64().unwrap(), i["kd"].as_f64().unwrap()))
            .collect();
        assert_eq!(gains.len(), 3, "{both}");
        assert!(gains.iter().all(|&g| g == gains[0] && g != (0.35, 1.65)), "{gains:?}");
        assert!(!vehicle.stderr.iter().any(|l| l.contains("from the ground")), "{both}");
        assert!(!vehicle.stderr.iter().any(|l| l.contains("[controller] gains")), "{both}");

        // The ground recorded the vehicle's whole run, untouched by the fake states and end-of-run.
        assert_eq!(total_errors(&read_json(&ground_json)), total_errors(&flown), "{both}");
        let recording = Recording::read(&pair.sandbox.dir.join("ground").join("run.mcap")).unwrap();
        let summary = recording.summary().expect("the recorder's summary");
        assert_eq!(
            (summary["gaps"].as_str(), summary["missing"].as_str()),
            ("0", "0"),
            "{summary:?}\n{both}"
        );
        assert!(recording.decode::<State>().unwrap().iter().all(|s| s.value.seq < 1_000_000), "a fake state");
        assert!(!ground.stderr.iter().any(|l| l.contains("dropped a sample")), "{both}");
    }
}
