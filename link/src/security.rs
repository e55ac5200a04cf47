//! Who may talk to whom on the link: mutual TLS from the key directory ([`crate::pki`]), and
//! Zenoh access control with default deny, one policy per side (docs/GROUND.md, "Threat model").
//!
//! TLS with `enable_mtls` admits only a peer whose certificate the link's authority signed, and
//! the authority signs two: the vehicle's and the ground station's. Access control then says
//! what each may do, by the other's certificate common name (Zenoh matches `cert_common_names`
//! per connection):
//!
//! - the vehicle lets the ground's certificate subscribe to its streams, query its gains and see
//!   its presence, and sends it the streams, the gains answers and its own presence; nothing
//!   else, from anyone else (a query from any other peer is dropped before the link sees it);
//! - the ground takes states, commands, loop statistics, reports, gains in force, gains answers
//!   and presence only from the vehicle's certificate, and sends it only its subscription, its
//!   gains queries and its presence.
//!
//! Zenoh's rules match a message's key and type per connection, which is the granularity needed
//! here: nothing is left for the link's own code to check of a peer's identity. The rules use
//! `*` for the vehicle id (one chunk, [`rlilc_contract::services::check_id`]), so one policy
//! serves a fleet.

use crate::Side;
use crate::keys::Downlink;
use crate::pki;
use rlilc_contract::services::{self, CONTRACT_VERSION};
use serde_json::{Value, json};

/// A key of every vehicle's `service`.
fn any_vehicle(service: &str) -> String {
    format!("rlilc/{CONTRACT_VERSION}/*/{service}")
}

/// A side's presence token of every vehicle (`keys::presence`).
fn presence_of(side: Side) -> String {
    any_vehicle(&format!("link/{}", side.name()))
}

/// One rule: a direction, message types and the keys they may carry.
struct Rule {
    id: &'static str,
    flow: &'static str,
    messages: &'static [&'static str],
    keys: Vec<String>,
}

/// What `side` may exchange with the other side's certificate; everything else is denied.
fn rules(side: Side) -> Vec<Rule> {
    let downlink: Vec<String> = Downlink::ALL.iter().map(|d| any_vehicle(d.service())).collect();
    let gains = vec![any_vehicle(services::GAINS)];
    // The ground subscribes to `keys::downlink_selector`, one selector per vehicle.
    let selector = vec![any_vehicle("*")];
    let (mine, theirs) = (presence_of(side), presence_of(side.other()));
    let presence = |id, flow, token: &String, watched: &String| {
        [
            Rule { id, flow, messages: &["liveliness_token"], keys: vec![token.clone()] },
            Rule {
                id,
                flow,
                messages: &["declare_liveliness_subscriber", "liveliness_query"],
                keys: vec![watched.clone()],
            },
        ]
    };
    let mut rules = match side {
        Side::Vehicle => vec![
            Rule {
                id: "ground-subscribes",
                flow: "ingress",
                messages: &["declare_subscriber"],
                keys: selector,
            },
            Rule { id: "ground-asks-gains", flow: "ingress", messages: &["query"], keys: gains.clone() },
            Rule { id: "streams-to-ground", flow: "egress", messages: &["put"], keys: downlink },
            Rule {
                id: "gains-answers-to-ground",
                flow: "egress",
                messages: &["declare_queryable", "reply"],
                keys: gains,
            },
        ],
        Side::Ground => vec![
            Rule { id: "streams-from-vehicle", flow: "ingress", messages: &["put"], keys: downlink },
            Rule {
                id: "gains-answers-from-vehicle",
                flow: "ingress",
                messages: &["declare_queryable", "reply"],
                keys: gains.clone(),
            },
            Rule {
                id: "subscribe-to-vehicle",
                flow: "egress",
                messages: &["declare_subscriber"],
                keys: selector,
            },
            Rule { id: "ask-vehicle-gains", flow: "egress", messages: &["query"], keys: gains },
        ],
    };
    // Each side's own token out, the other's in; each watches the other's.
    rules.extend(presence("my-presence", "egress", &mine, &theirs));
    rules.extend(presence("their-presence", "ingress", &theirs, &mine));
    rules
}

/// The `access_control` block of `side`'s session: enabled, default deny, one subject (the other
/// side's certificate common name) and the rules above for it.
pub fn access_control(side: Side) -> Value {
    let rules: Vec<Value> = rules(side)
        .into_iter()
        .enumerate()
        .map(|(k, r)| {
            json!({
                "id": format!("{}-{k}", r.id),
                "permission": "allow",
                "flows": [r.flow],
                "messages": r.messages,
                "key_exprs": r.keys,
            })
        })
        .collect();
    let rule_ids: Vec<Value> = rules.iter().map(|r| r["id"].clone()).collect();
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{ "id": "peer", "cert_common_names": [pki::common_name(side.other())] }],
        "policies": [{ "id": "peer-policy", "rules": rule_ids, "subjects": ["peer"] }],
    })
}

/// The `transport/link/tls` settings of `side` from a key directory: the authority to trust,
/// the side's own certificate and key for both listening and connecting, and mutual
/// authentication. The peer's name is not checked against the address it is reached at: the
/// addresses are not known when the keys are made, and the authority signs nothing but the two
/// certificates, whose common names access control checks.
pub fn tls_settings(files: &pki::KeyFiles, side: Side) -> Vec<(&'static str, Value)> {
    let (cert, key) = files.pair(side);
    let path = |p: &std::path::Path| Value::String(p.display().to_string());
    vec![
        ("root_ca_certificate", path(&files.ca)),
        ("listen_certificate", path(cert)),
        ("listen_private_key", path(key)),
        ("connect_certificate", path(cert)),
        ("connect_private_key", path(key)),
        ("enable_mtls", Value::Bool(true)),
        ("verify_name_on_connect", Value::Bool(false)),
    ]
}

/// What plain TCP gives away, for the warning `--insecure-plain-tcp` prints.
pub const PLAIN_TCP_WARNING: &str = "WARNING: --insecure-plain-tcp: the link is neither encrypted nor \
    authenticated. Anyone on the network path reads every state, command, report and gain; anyone who \
    reaches an endpoint can ask the vehicle's controller for gains, and can publish states, reports and an \
    end-of-run into the ground station. Use it only on a network that is yours alone (docs/GROUND.md)";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::keys;

    fn allows(side: Side, flow: &str, message: &str, key: &str) -> bool {
        use zenoh::key_expr::KeyExpr;
        let key = KeyExpr::new(key.to_string()).unwrap();
        rules(side).iter().any(|r| {
            r.flow == flow
                && r.messages.contains(&message)
                && r.keys.iter().any(|k| KeyExpr::new(k.clone()).unwrap().includes(&key))
        })
    }

    #[test]
    fn each_side_lets_the_other_do_only_its_part() {
        let endpoint = services::Endpoint { vehicle: "quad1".into(), ..services::Endpoint::default() };
        let state = keys::data(&endpoint, "state");
        let gains = keys::gains(&endpoint);
        let reset = keys::data(&endpoint, "reset");
        let selector = keys::downlink_selector(&endpoint);
        let ground_token = keys::presence(&endpoint, Side::Ground);
        let vehicle_token = keys::presence(&endpoint, Side::Vehicle);
        // The vehicle: the ground's subscription and gains queries in; streams and answers out.
        assert!(allows(Side::Vehicle, "ingress", "declare_subscriber", &selector));
        assert!(allows(Side::Vehicle, "ingress", "query", &gains));
        assert!(allows(Side::Vehicle, "egress", "put", &state));
        assert!(allows(Side::Vehicle, "egress", "reply", &gains));
        assert!(allows(Side::Vehicle, "ingress", "liveliness_token", &ground_token));
        assert!(!allows(Side::Vehicle, "ingress", "put", &state), "nobody publishes states into the vehicle");
        assert!(!allows(Side::Vehicle, "ingress", "query", &reset), "the loop's own services stay home");
        assert!(!allows(Side::Vehicle, "ingress", "liveliness_token", &vehicle_token));
        // The ground: the vehicle's streams and answers in; its subscription and queries out.
        assert!(allows(Side::Ground, "ingress", "put", &state));
        assert!(allows(Side::Ground, "ingress", "put", &keys::data(&endpoint, "loop_stats")));
        assert!(allows(Side::Ground, "ingress", "reply", &gains));
        assert!(allows(Side::Ground, "egress", "query", &gains));
        assert!(allows(Side::Ground, "egress", "declare_subscriber", &selector));
        assert!(!allows(Side::Ground, "ingress", "query", &gains), "the vehicle asks the ground nothing");
        assert!(!allows(Side::Ground, "egress", "put", &state));
        assert!(!allows(Side::Ground, "ingress", "put", &keys::data(&endpoint, "recorder_progress")));
    }

    #[test]
    fn the_policy_denies_by_default_and_names_only_the_other_sides_certificate() {
        let acl = access_control(Side::Vehicle);
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["subjects"][0]["cert_common_names"], json!(["rlilc-ground"]));
        assert_eq!(
            access_control(Side::Ground)["subjects"][0]["cert_common_names"],
            json!(["rlilc-vehicle"])
        );
        let ids: Vec<&Value> = acl["rules"].as_array().unwrap().iter().map(|r| &r["id"]).collect();
        assert_eq!(acl["policies"][0]["rules"].as_array().unwrap().iter().collect::<Vec<_>>(), ids);
        // Zenoh itself takes it.
        let mut config = zenoh::Config::default();
        config.insert_json5("access_control", &acl.to_string()).unwrap();
    }
}
