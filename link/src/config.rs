//! The Zenoh configuration of a link: the user's file, the pinned endpoints, and the link's
//! defaults where the file says nothing.

use crate::ZenohArgs;
use zenoh::Config;

/// Session lease [ms]: a peer that stops answering is declared gone after this, and with it its
/// liveliness token, which is how each side names a lost link. Zenoh's default (10 s) would leave
/// a silently cut link unnoticed for that long.
pub const LEASE_MS: u64 = 1000;

/// Longest wait between two attempts to reach a `--zenoh-connect` endpoint [ms]: how soon a
/// restored link comes back (Zenoh's default backs off to 4 s).
pub const RETRY_MAX_MS: u64 = 1000;

/// The session's configuration: `--zenoh FILE` (or Zenoh's defaults), the endpoints given on the
/// command line added, multicast scouting off unless asked for, and the link's lease and retry
/// where the file left Zenoh's defaults. At least one endpoint must be pinned: without one the
/// two hosts can only find each other by scouting. The error names what is wrong.
pub fn zenoh_config(args: &ZenohArgs) -> Result<Config, String> {
    let mut config = match &args.file {
        Some(path) => Config::from_file(path).map_err(|e| format!("--zenoh {}: {e}", path.display()))?,
        None => Config::default(),
    };
    let mut listen = endpoints(&config, "listen/endpoints")?;
    let mut connect = endpoints(&config, "connect/endpoints")?;
    if args.file.is_none() {
        // A peer's default listens on a random port of every interface: only what was asked for.
        listen.clear();
    }
    listen.extend(args.listen.iter().cloned());
    connect.extend(args.connect.iter().cloned());
    if listen.is_empty() && connect.is_empty() && !args.scouting {
        return Err("no Zenoh endpoint: give --zenoh-listen (e.g. tcp/0.0.0.0:7447 on the vehicle) and \
             --zenoh-connect (e.g. tcp/<vehicle address>:7447 on the ground), or a --zenoh file that sets them"
            .into());
    }
    // Zenoh parses any `proto/address`; only TCP is built in (Cargo.toml), so say so now rather
    // than when the session fails to open.
    if let Some(other) = listen.iter().chain(&connect).find(|e| !e.starts_with("tcp/")) {
        return Err(format!(
            "Zenoh endpoint {other:?}: this build speaks TCP only, e.g. tcp/192.168.1.10:7447"
        ));
    }
    let set = |config: &mut Config, key: &str, value: String| {
        config.insert_json5(key, &value).map_err(|e| format!("Zenoh setting {key} = {value}: {e}"))
    };
    set(&mut config, "listen/endpoints", json_list(&listen))?;
    set(&mut config, "connect/endpoints", json_list(&connect))?;
    set(&mut config, "scouting/multicast/enabled", args.scouting.to_string())?;
    set(&mut config, "scouting/gossip/enabled", args.scouting.to_string())?;
    let zenoh_default = Config::default();
    let unchanged =
        |config: &Config, key: &str| config.get_json(key).ok() == zenoh_default.get_json(key).ok();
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

    fn args(listen: &[&str], connect: &[&str]) -> ZenohArgs {
        ZenohArgs {
            listen: listen.iter().map(|s| s.to_string()).collect(),
            connect: connect.iter().map(|s| s.to_string()).collect(),
            ..ZenohArgs::default()
        }
    }

    #[test]
    fn endpoints_are_pinned_scouting_is_off_and_a_cut_is_noticed_within_the_lease() {
        let config = zenoh_config(&args(&["tcp/127.0.0.1:17447"], &[])).unwrap();
        assert_eq!(endpoints(&config, "listen/endpoints").unwrap(), ["tcp/127.0.0.1:17447"]);
        assert!(endpoints(&config, "connect/endpoints").unwrap().is_empty());
        assert_eq!(config.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(config.get_json("scouting/gossip/enabled").unwrap(), "false");
        assert_eq!(config.get_json("transport/link/tx/lease").unwrap(), LEASE_MS.to_string());
        let ground = zenoh_config(&args(&[], &["tcp/127.0.0.1:17447"])).unwrap();
        assert!(endpoints(&ground, "listen/endpoints").unwrap().is_empty(), "no random listening port");
        assert_eq!(endpoints(&ground, "connect/endpoints").unwrap(), ["tcp/127.0.0.1:17447"]);
    }

    #[test]
    fn a_link_without_endpoints_or_with_a_bad_one_is_refused_with_the_reason() {
        let err = zenoh_config(&args(&[], &[])).unwrap_err();
        assert!(err.contains("--zenoh-listen") && err.contains("--zenoh-connect"), "{err}");
        let err = zenoh_config(&args(&["carrier-pigeon/nest"], &[])).unwrap_err();
        assert!(err.contains("\"carrier-pigeon/nest\"") && err.contains("TCP only"), "{err}");
        let err = zenoh_config(&args(&[], &["tcp-without-a-slash"])).unwrap_err();
        assert!(err.contains("TCP only"), "{err}");
        let missing = ZenohArgs { file: Some("/nonexistent/z.json5".into()), ..ZenohArgs::default() };
        assert!(zenoh_config(&missing).unwrap_err().contains("/nonexistent/z.json5"));
    }

    #[test]
    fn the_shipped_configurations_load_with_their_endpoints() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let load = |name: &str| {
            let given = ZenohArgs { file: Some(dir.join(name)), ..ZenohArgs::default() };
            zenoh_config(&given).unwrap_or_else(|e| panic!("{name}: {e}"))
        };
        let vehicle = load("zenoh-vehicle.json5");
        assert_eq!(endpoints(&vehicle, "listen/endpoints").unwrap(), ["tcp/0.0.0.0:7447"]);
        assert_eq!(vehicle.get_json("scouting/multicast/enabled").unwrap(), "false");
        let ground = load("zenoh-ground.json5");
        assert_eq!(endpoints(&ground, "connect/endpoints").unwrap(), ["tcp/192.168.1.10:7447"]);
        assert!(endpoints(&ground, "listen/endpoints").unwrap().is_empty());
        assert_eq!(ground.get_json("transport/link/tx/lease").unwrap(), LEASE_MS.to_string());
    }

    #[test]
    fn a_files_settings_stay_and_the_command_line_adds_to_its_endpoints() {
        let dir = std::env::temp_dir().join(format!("rlilc-link-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("z.json5");
        std::fs::write(
            &file,
            r#"{ connect: { endpoints: ["tcp/10.0.0.2:7447"] }, transport: { link: { tx: { lease: 3000 } } } }"#,
        )
        .unwrap();
        let given = ZenohArgs { file: Some(file), ..args(&[], &["tcp/10.0.0.3:7447"]) };
        let config = zenoh_config(&given).unwrap();
        assert_eq!(
            endpoints(&config, "connect/endpoints").unwrap(),
            ["tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447"]
        );
        assert_eq!(config.get_json("transport/link/tx/lease").unwrap(), "3000");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
