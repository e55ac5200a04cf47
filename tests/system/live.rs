//! The live view (`launch --live`): a Foxglove WebSocket client sees the pipeline's channels and
//! receives its states while it flies.

use crate::util::*;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, stream::MaybeTlsStream};

/// A Foxglove client (the SDK's protocol, `foxglove.sdk.v1`) connects to a realtime launch's
/// live view, finds `/state` advertised with its JSON Schema, subscribes and receives states.
#[test]
#[cfg_attr(not(feature = "live"), ignore = "needs --features live")]
fn the_live_view_serves_states_to_a_foxglove_client() {
    let sandbox = Sandbox::new("live");
    let scenario = sandbox.file("short.toml", "[trajectory]\nduration_s = 6.0\n");
    let running = sandbox.start_launch(&[
        "--no-learner",
        "--no-recorder",
        "--clock",
        "realtime",
        "--realtime-priority",
        "0",
        "--iterations",
        "1",
        "--scenario",
        scenario.to_str().unwrap(),
        "--live",
        "127.0.0.1:0",
    ]);
    let line = running.wait_for_line("[live] Foxglove live view on ws://", Duration::from_secs(60));
    let url = line.split_whitespace().find(|w| w.starts_with("ws://")).expect("the url").to_string();
    running.wait_for_line("[plant] flying", Duration::from_secs(60));

    let states = foxglove_states(&url, 5, || running.lines().join("\n"));
    assert!(states.windows(2).all(|w| w[0] < w[1]), "states in order: {states:?}");
    let run = running.wait(Duration::from_secs(60));
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert!(run.stderr.iter().any(|l| l.contains("[live] stopped")), "{}", run.log());
}

/// Connects to a live view at `url` as a Foxglove client, checks that `/state` and the other
/// channels are advertised with their schemas, subscribes to `/state` and returns the seqs of
/// the first `count` states received (`log` says what the pipeline printed, for a failure).
pub fn foxglove_states(url: &str, count: usize, log: impl Fn() -> String) -> Vec<u64> {
    let mut request = url.into_client_request().unwrap();
    request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, response) = tungstenite::connect(request).unwrap_or_else(|e| panic!("connect {url}: {e}"));
    assert_eq!(response.headers()["Sec-WebSocket-Protocol"], "foxglove.sdk.v1");
    if let MaybeTlsStream::Plain(tcp) = ws.get_mut() {
        tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut state_channel = None;
    let mut states = Vec::new();
    while states.len() < count {
        assert!(Instant::now() < deadline, "{} states within 20 s:\n{}", states.len(), log());
        match ws.read().unwrap_or_else(|e| panic!("read: {e}")) {
            Message::Text(text) => {
                let json: serde_json::Value = serde_json::from_str(&text).unwrap();
                if json["op"] != "advertise" {
                    continue;
                }
                let channels = json["channels"].as_array().unwrap();
                let Some(state) = channels.iter().find(|c| c["topic"] == "/state") else { continue };
                assert_eq!(state["encoding"], "json");
                assert_eq!(state["schemaEncoding"], "jsonschema");
                assert_eq!(state["schemaName"], "rlilc::State.v1");
                let schema: serde_json::Value =
                    serde_json::from_str(state["schema"].as_str().unwrap()).unwrap();
                assert!(schema["properties"]["true_position_m"].is_object(), "{schema}");
                for topic in ["/command", "/tracking", "/loop_stats", "/iteration_report"] {
                    assert!(channels.iter().any(|c| c["topic"] == topic), "{topic} advertised: {json}");
                }
                // Foxglove's 3D view, on its own schemas, as in a recording.
                for (topic, schema) in
                    [("/transforms", "foxglove.FrameTransform"), ("/scene", "foxglove.SceneUpdate")]
                {
                    let channel = channels.iter().find(|c| c["topic"] == topic);
                    assert_eq!(channel.map(|c| &c["schemaName"]), Some(&schema.into()), "{topic}: {json}");
                }
                let id = state["id"].as_u64().unwrap();
                state_channel = Some(id);
                let subscribe =
                    serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": id}]});
                ws.send(Message::Text(subscribe.to_string().into())).unwrap();
            }
            Message::Binary(data) => {
                // Message data: opcode 1, subscription id (u32 LE), log time (u64 LE), payload.
                assert_eq!(data[0], 1, "message data");
                assert_eq!(u32::from_le_bytes(data[1..5].try_into().unwrap()), 7);
                // The recording's time base: Unix time (wall-clock or simulated), not CLOCK_MONOTONIC.
                let log_ns = u64::from_le_bytes(data[5..13].try_into().unwrap());
                assert!(log_ns > 1_700_000_000_000_000_000, "log time {log_ns}");
                let state: serde_json::Value = serde_json::from_slice(&data[13..]).unwrap();
                states.push(state["seq"].as_u64().expect("a state has its seq"));
                assert_eq!(state["true_position_m"].as_array().map(Vec::len), Some(3), "{state}");
            }
            _ => {}
        }
    }
    assert!(state_channel.is_some());
    states
}

/// A live view off this machine is refused unless asked for by name (`--live-expose`), before
/// anything starts; asked for, it says in a WARNING line what it serves to whom. Killed
/// mid-flight, it ends the launch like a killed recorder: the flight goes on, then a FAILED line
/// naming it and exit 3.
#[test]
#[cfg_attr(not(feature = "live"), ignore = "needs --features live")]
fn an_exposed_live_view_is_asked_for_by_name_and_its_death_fails_the_launch() {
    let sandbox = Sandbox::new("live-exposed");
    let scenario = sandbox.file("short.toml", "[trajectory]\nduration_s = 4.0\n");
    let mut args = vec![
        "--no-learner",
        "--no-recorder",
        "--clock",
        "realtime",
        "--realtime-priority",
        "0",
        "--iterations",
        "2",
        "--scenario",
        scenario.to_str().unwrap(),
        "--live",
        "0.0.0.0:0",
    ];
    let refused = sandbox.launch(&args);
    assert_eq!(refused.code, Some(2), "{}", refused.log());
    assert!(
        refused.stderr.iter().any(|l| l.contains("--live \"0.0.0.0:0\" is not a loopback address")
            && l.contains("every channel of the pipeline")
            && l.contains("--live-expose")),
        "{}",
        refused.log()
    );
    assert!(
        !refused.stderr.iter().any(|l| l.contains("[launch] started")),
        "nothing started:\n{}",
        refused.log()
    );

    args.push("--live-expose");
    let running = sandbox.start_launch(&args);
    let warning = running.wait_for_line("[live] WARNING: exposed on ws://0.0.0.0:", Duration::from_secs(60));
    assert!(
        warning.contains("every channel of the pipeline")
            && warning.contains("read-only")
            && warning.contains("rlilc/v1/quad0/*")
            && warning.contains("anyone who can reach it"),
        "{warning}"
    );
    running.wait_for_line("[plant] flying", Duration::from_secs(60));
    let live = running.child_pid("live").expect("the live view's pid");
    kill(live, libc::SIGKILL);
    let run = running.wait(Duration::from_secs(120));
    assert_eq!(run.code, Some(3), "a dead live view fails the launch:\n{}", run.log());
    assert!(
        run.stderr
            .iter()
            .any(|l| l.contains("live view") && l.contains("SIGKILL") && l.contains("flight goes on")),
        "{}",
        run.log()
    );
    assert!(
        run.stderr.iter().any(|l| l.contains("[controller] run complete")),
        "the flight went on:\n{}",
        run.log()
    );
    assert!(run.stdout.contains("FAILED: the live view (pid"), "the summary names it:\n{}", run.log());
    assert!(!alive(live));
}
