//! A vehicle and its ground station as two launches in two iceoryx2 domains, joined over Zenoh
//! on loopback: what the ground records, the gains deployed across the link, a cut link.

use crate::util::*;
use rlilc_contract::wire::State;
use rlilc_recorder::read::Recording;
use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A free TCP port on loopback (bound and released: the vehicle's Zenoh listens on it next).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The vehicle side and the ground side of one sandbox: two domains, one scenario.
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
        let mut command = std::process::Command::new(rlilc());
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

/// The acceptance run: the learner trains on the ground and deploys across the link (the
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
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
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
        &format!("tcp/127.0.0.1:{vehicle_port}"),
        &["--no-learner", "--iterations", "3", "--summary-json", vehicle_json.to_str().unwrap()],
    );
    vehicle.wait_for_line("[launch] started controller", Duration::from_secs(60));
    let ground =
        pair.ground(&format!("tcp/127.0.0.1:{}", relay.port), &["--no-learner", "--iterations", "3"]);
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
