//! The Zenoh configuration of a link: the user's file, the pinned endpoints, mutual TLS and
//! access control ([`crate::security`]), and the link's defaults where the file says nothing.

use crate::security;
use crate::{Side, ZenohArgs, pki};
use zenoh::Config;

/// Session lease [ms]: a peer that stops answering is declared gone after this, and with it its
/// liveliness token, which is how each side names a lost link. Zenoh's default (10 s) would leave
/// a silently cut link unnoticed for that long.
pub const LEASE_MS: u64 = 1000;

/// Longest wait between two attempts to reach a `--zenoh-connect` endpoint [ms]: how soon a
/// restored link comes back (Zenoh's default backs off to 4 s).
pub const RETRY_MAX_MS: u64 = 1000;

/// Settings of a `--zenoh` file that this link cannot honour, each with the reason: Zenoh's
/// configuration holds them whatever its build, and a build without their feature (or a link
/// that sets them itself) would otherwise ignore them without a word.
const REFUSED: [(&str, &str); 3] = [
    (
        "transport/auth/usrpwd",
        "user-password authentication is not in this build; the link authenticates both sides by certificate \
         (mutual TLS, `rlilc link keys`)",
    ),
    (
        "transport/auth/pubkey",
        "public-key authentication is not in this build; the link authenticates both sides by certificate \
         (mutual TLS, `rlilc link keys`)",
    ),
    ("access_control", "the link sets its own access control, default deny (docs/GROUND.md)"),
];

/// The session's configuration for `side`: `--zenoh FILE` (or Zenoh's defaults), the endpoints
/// given on the command line added, multicast scouting off unless asked for, the link's lease and
/// retry where the file left Zenoh's defaults, and mutual TLS with access control unless
/// `--insecure-plain-tcp`. At least one endpoint must be pinned: without one the two hosts can
/// only find each other by scouting. The error names what is wrong.
pub fn zenoh_config(args: &ZenohArgs, side: Side) -> Result<Config, String> {
    let mut config = match &args.file {
        Some(path) => Config::from_file(path).map_err(|e| format!("--zenoh {}: {e}", path.display()))?,
        None => Config::default(),
    };
    let zenoh_default = Config::default();
    let unchanged =
        |config: &Config, key: &str| config.get_json(key).ok() == zenoh_default.get_json(key).ok();
    for (key, why) in REFUSED {
        if !unchanged(&config, key) {
            return Err(format!("Zenoh setting {key} in the --zenoh file: {why}"));
        }
    }
    let mut listen = endpoints(&config, "listen/endpoints")?;
    let mut connect = endpoints(&config, "connect/endpoints")?;
    if unchanged(&config, "listen/endpoints") {
        // A peer's default listens on a random port of every interface: only what was asked for.
        listen.clear();
    }
    listen.extend(args.listen.iter().cloned());
    connect.extend(args.connect.iter().cloned());
    if listen.is_empty() && connect.is_empty() && !args.scouting {
        return Err("no Zenoh endpoint: give --zenoh-listen (e.g. tls/0.0.0.0:7447 on the vehicle) and \
             --zenoh-connect (e.g. tls/<vehicle address>:7447 on the ground), or a --zenoh file that sets them"
            .into());
    }
    // Zenoh parses any `proto/address`; only TLS (and TCP on request) is built in (Cargo.toml),
    // so say so now rather than when the session fails to open.
    let protocol = if args.insecure_plain_tcp { "tcp" } else { "tls" };
    if let Some(other) = listen.iter().chain(&connect).find(|e| !e.starts_with(&format!("{protocol}/"))) {
        return Err(if args.insecure_plain_tcp {
            format!(
                "Zenoh endpoint {other:?}: --insecure-plain-tcp speaks plain TCP only, e.g. tcp/192.168.1.10:7447"
            )
        } else if let Some(address) = other.strip_prefix("tcp/") {
            format!(
                "Zenoh endpoint {other:?}: plain TCP is neither encrypted nor authenticated; give tls/{address} \
                 (the default, with the keys of `rlilc link keys`), or add --insecure-plain-tcp to accept that"
            )
        } else {
            format!(
                "Zenoh endpoint {other:?}: this build speaks TLS (and plain TCP on request) only, e.g. tls/192.168.1.10:7447"
            )
        });
    }
    let set = |config: &mut Config, key: &str, value: String| {
        config.insert_json5(key, &value).map_err(|e| format!("Zenoh setting {key} = {value}: {e}"))
    };
    let protocols = format!("[\"{protocol}\"]");
    if !unchanged(&config, "transport/link/protocols")
        && config.get_json("transport/link/protocols").ok().as_deref() != Some(protocols.as_str())
    {
        return Err(format!(
            "Zenoh setting transport/link/protocols in the --zenoh file: the link accepts {protocols} only"
        ));
    }
    set(&mut config, "transport/link/protocols", protocols)?;
    set(&mut config, "listen/endpoints", json_list(&listen))?;
    set(&mut config, "connect/endpoints", json_list(&connect))?;
    set(&mut config, "scouting/multicast/enabled", args.scouting.to_string())?;
    set(&mut config, "scouting/gossip/enabled", args.scouting.to_string())?;
    if unchanged(&config, "transport/link/tx/lease") {
        set(&mut config, "transport/link/tx/lease", LEASE_MS.to_string())?;
    }
    if unchanged(&config, "connect/retry") {
        set(
            &mut config,
            "connect/retry",
            format!("{{ period_init_ms: 250, period_max_ms: {RETRY_MAX_MS}, period_increase_factor: 2 }}"),
        )?;
    }
    if args.insecure_plain_tcp {
        if !unchanged(&config, "transport/link/tls") {
            return Err(
                "Zenoh setting transport/link/tls in the --zenoh file: --insecure-plain-tcp turns TLS off; \
                 drop one or the other"
                    .into(),
            );
        }
        return Ok(config);
    }
    if config.get_json("transport/link/tls/enable_mtls").ok().as_deref() == Some("false") {
        return Err("Zenoh setting transport/link/tls/enable_mtls = false in the --zenoh file: the link \
             authenticates both sides (its access control knows them by their certificates)"
            .into());
    }
    // The key directory's files, for each TLS setting the file leaves unset.
    let files = pki::KeyFiles::in_dir(args.keys.as_deref().unwrap_or(std::path::Path::new(pki::DEFAULT_DIR)));
    let mut from_dir = false;
    for (key, value) in security::tls_settings(&files, side) {
        let key = format!("transport/link/tls/{key}");
        if unchanged(&config, &key) {
            from_dir |= value.is_string();
            set(&mut config, &key, value.to_string())?;
        }
    }
    if from_dir {
        files.check_for(side)?;
    }
    set(&mut config, "access_control", security::access_control(side).to_string())?;
    Ok(config)
}

/// The endpoints a configuration lists under `key`. A mode-dependent value
/// (`{ router: [...], peer: [...] }`, as in Zenoh's defaults) gives the session's mode's list.
fn endpoints(config: &Config, key: &str) -> Result<Vec<String>, String> {
    let read = |key: &str| -> Result<serde_json::Value, String> {
        let json = config.get_json(key).map_err(|e| format!("Zenoh setting {key}: {e}"))?;
        serde_json::from_str(&json).map_err(|e| format!("Zenoh setting {key}: {e}"))
    };
    let value = match read(key)? {
        serde_json::Value::Object(by_mode) => {
            let mode = read("mode").ok().and_then(|m| m.as_str().map(str::to_string));
            by_mode.get(mode.as_deref().unwrap_or("peer")).cloned().unwrap_or_default()
        }
        value => value,
    };
    Ok(value.as_array().into_iter().flatten().filter_map(|v| v.as_str().map(str::to_string)).collect())
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A key directory made once for these tests.
    fn key_dir() -> PathBuf {
        static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
        DIR.get_or_init(|| {
            let dir = std::env::temp_dir().join(format!("rlilc-link-config-keys-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            pki::make_keys(&dir, false).unwrap();
            dir
        })
        .clone()
    }

    fn args(listen: &[&str], connect: &[&str]) -> ZenohArgs {
        ZenohArgs {
            listen: listen.iter().map(|s| s.to_string()).collect(),
            connect: connect.iter().map(|s| s.to_string()).collect(),
            keys: Some(key_dir()),
            ..ZenohArgs::default()
        }
    }

    fn get(config: &Config, key: &str) -> String {
        config.get_json(key).unwrap_or_else(|e| panic!("{key}: {e}"))
    }

    #[test]
    fn endpoints_are_pinned_scouting_is_off_and_a_cut_is_noticed_within_the_lease() {
        let config = zenoh_config(&args(&["tls/127.0.0.1:17447"], &[]), Side::Vehicle).unwrap();
        assert_eq!(endpoints(&config, "listen/endpoints").unwrap(), ["tls/127.0.0.1:17447"]);
        assert!(endpoints(&config, "connect/endpoints").unwrap().is_empty());
        assert_eq!(get(&config, "scouting/multicast/enabled"), "false");
        assert_eq!(get(&config, "scouting/gossip/enabled"), "false");
        assert_eq!(get(&config, "transport/link/tx/lease"), LEASE_MS.to_string());
        let ground = zenoh_config(&args(&[], &["tls/127.0.0.1:17447"]), Side::Ground).unwrap();
        assert!(endpoints(&ground, "listen/endpoints").unwrap().is_empty(), "no random listening port");
        assert_eq!(endpoints(&ground, "connect/endpoints").unwrap(), ["tls/127.0.0.1:17447"]);
    }

    #[test]
    fn tls_is_mutual_from_the_key_directory_and_access_control_denies_by_default() {
        let config = zenoh_config(&args(&[], &["tls/127.0.0.1:17447"]), Side::Ground).unwrap();
        let files = pki::KeyFiles::in_dir(&key_dir());
        let quoted = |p: &std::path::Path| format!("{:?}", p.display().to_string());
        assert_eq!(get(&config, "transport/link/tls/root_ca_certificate"), quoted(&files.ca));
        assert_eq!(get(&config, "transport/link/tls/connect_certificate"), quoted(&files.ground_cert));
        assert_eq!(get(&config, "transport/link/tls/listen_private_key"), quoted(&files.ground_key));
        assert_eq!(get(&config, "transport/link/tls/enable_mtls"), "true");
        assert_eq!(get(&config, "transport/link/protocols"), r#"["tls"]"#);
        assert_eq!(get(&config, "access_control/enabled"), "true");
        assert_eq!(get(&config, "access_control/default_permission"), r#""deny""#);
        // The vehicle's side reads its own pair.
        let vehicle = zenoh_config(&args(&["tls/127.0.0.1:17447"], &[]), Side::Vehicle).unwrap();
        assert_eq!(get(&vehicle, "transport/link/tls/listen_certificate"), quoted(&files.vehicle_cert));
    }

    #[test]
    fn a_link_without_endpoints_or_with_a_bad_one_is_refused_with_the_reason() {
        let refused = |a: ZenohArgs| zenoh_config(&a, Side::Vehicle).unwrap_err();
        let err = refused(args(&[], &[]));
        assert!(err.contains("--zenoh-listen") && err.contains("--zenoh-connect"), "{err}");
        let err = refused(args(&["carrier-pigeon/nest"], &[]));
        assert!(err.contains("\"carrier-pigeon/nest\"") && err.contains("TLS"), "{err}");
        let err = refused(args(&[], &["tcp/10.0.0.2:7447"]));
        assert!(
            err.contains("plain TCP")
                && err.contains("tls/10.0.0.2:7447")
                && err.contains("--insecure-plain-tcp"),
            "{err}"
        );
        let missing = ZenohArgs { file: Some("/nonexistent/z.json5".into()), ..ZenohArgs::default() };
        assert!(refused(missing).contains("/nonexistent/z.json5"));
        let no_keys = ZenohArgs { keys: Some("/nonexistent/keys".into()), ..args(&["tls/127.0.0.1:1"], &[]) };
        let err = refused(no_keys);
        assert!(err.contains("/nonexistent/keys/ca.pem") && err.contains("rlilc link keys"), "{err}");
    }

    #[test]
    fn plain_tcp_only_when_asked_for_and_then_without_tls_or_access_control() {
        let plain = |listen: &[&str]| ZenohArgs { insecure_plain_tcp: true, keys: None, ..args(listen, &[]) };
        let config = zenoh_config(&plain(&["tcp/127.0.0.1:17447"]), Side::Vehicle).unwrap();
        assert_eq!(get(&config, "transport/link/protocols"), r#"["tcp"]"#);
        assert_eq!(get(&config, "access_control/enabled"), "false");
        let err = zenoh_config(&plain(&["tls/127.0.0.1:17447"]), Side::Vehicle).unwrap_err();
        assert!(err.contains("plain TCP only"), "{err}");
    }

    #[test]
    fn the_shipped_configurations_load_with_their_endpoints() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let load = |name: &str, side| {
            let given = ZenohArgs { file: Some(dir.join(name)), ..args(&[], &[]) };
            zenoh_config(&given, side).unwrap_or_else(|e| panic!("{name}: {e}"))
        };
        let vehicle = load("zenoh-vehicle.json5", Side::Vehicle);
        assert_eq!(endpoints(&vehicle, "listen/endpoints").unwrap(), ["tls/0.0.0.0:7447"]);
        assert_eq!(get(&vehicle, "scouting/multicast/enabled"), "false");
        let ground = load("zenoh-ground.json5", Side::Ground);
        assert_eq!(endpoints(&ground, "connect/endpoints").unwrap(), ["tls/192.168.1.10:7447"]);
        assert!(endpoints(&ground, "listen/endpoints").unwrap().is_empty());
        assert_eq!(get(&ground, "transport/link/tx/lease"), LEASE_MS.to_string());
    }

    /// A `--zenoh` file's text, written to a fresh file.
    fn file(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rlilc-link-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join(name);
        std::fs::write(&file, text).unwrap();
        file
    }

    #[test]
    fn a_files_settings_stay_and_the_command_line_adds_to_its_endpoints() {
        let file = file(
            "z.json5",
            r#"{ connect: { endpoints: ["tls/10.0.0.2:7447"] }, transport: { link: { tx: { lease: 3000 } } } }"#,
        );
        let given = ZenohArgs { file: Some(file), ..args(&[], &["tls/10.0.0.3:7447"]) };
        let config = zenoh_config(&given, Side::Ground).unwrap();
        assert_eq!(
            endpoints(&config, "connect/endpoints").unwrap(),
            ["tls/10.0.0.2:7447", "tls/10.0.0.3:7447"]
        );
        assert_eq!(get(&config, "transport/link/tx/lease"), "3000");
    }

    #[test]
    fn a_setting_the_link_cannot_honour_is_an_error_naming_the_key() {
        let check = |name: &str, text: &str, plain: bool, key: &str| {
            let given = ZenohArgs {
                file: Some(file(name, text)),
                insecure_plain_tcp: plain,
                ..args(&[if plain { "tcp/127.0.0.1:1" } else { "tls/127.0.0.1:1" }], &[])
            };
            let err = zenoh_config(&given, Side::Vehicle).unwrap_err();
            assert!(err.contains(key), "{name}: {err}");
        };
        check(
            "usrpwd.json5",
            r#"{ transport: { auth: { usrpwd: { user: "ground", password: "secret" } } } }"#,
            false,
            "transport/auth/usrpwd",
        );
        check(
            "pubkey.json5",
            r#"{ transport: { auth: { pubkey: { key_size: 2048 } } } }"#,
            false,
            "transport/auth/pubkey",
        );
        check("acl.json5", r#"{ access_control: { enabled: true } }"#, false, "access_control");
        check(
            "no-mtls.json5",
            r#"{ transport: { link: { tls: { enable_mtls: false } } } }"#,
            false,
            "transport/link/tls/enable_mtls",
        );
        check(
            "tls-plain.json5",
            r#"{ transport: { link: { tls: { root_ca_certificate: "ca.pem" } } } }"#,
            true,
            "transport/link/tls",
        );
        check(
            "quic.json5",
            r#"{ transport: { link: { protocols: ["quic"] } } }"#,
            false,
            "transport/link/protocols",
        );
    }
}
