use crate::util::*;

#[test]
fn unknown_key_is_refused_with_exit_2_naming_it() {
    let sandbox = Sandbox::new("unknown-key");
    let bad = sandbox.file("bad.toml", "[vehicle]\nmas_kg = 1.5\n");
    for sub in ["launch", "plant", "controller"] {
        let out = output(&mut sandbox.command(sub, &["--scenario", bad.to_str().unwrap()]));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{sub}: {err}");
        assert!(err.contains("mas_kg"), "{sub}: {err}");
    }
}

#[test]
fn negative_mass_is_refused_with_exit_2_naming_the_key() {
    let sandbox = Sandbox::new("negative-mass");
    let bad = sandbox.file("bad.toml", "[vehicle]\nmass_kg = -1.5\n");
    for sub in ["launch", "plant", "controller"] {
        let out = output(&mut sandbox.command(sub, &["--scenario", bad.to_str().unwrap()]));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{sub}: {err}");
        assert!(err.contains("vehicle.mass_kg"), "{sub}: {err}");
    }
}

#[test]
fn every_binary_explains_its_options() {
    for (bin, options) in [
        (env!("CARGO_BIN_EXE_rlilc"), &["launch", "config", "plant-check", "replay", "contract"][..]),
        (
            env!("CARGO_BIN_EXE_rlilc-plant"),
            &["--scenario", "--domain", "--vehicle", "--clock", "--wait"][..],
        ),
        (env!("CARGO_BIN_EXE_rlilc-controller"), &["--scenario", "--wait", "--state-file"][..]),
    ] {
        let out = output(std::process::Command::new(bin).arg("--help"));
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{bin} --help");
        for o in options {
            assert!(help.contains(o), "{bin} --help lacks {o}:\n{help}");
        }
    }
    let out = output(std::process::Command::new(rlilc()).args(["launch", "--help"]));
    let help = String::from_utf8_lossy(&out.stdout);
    for o in [
        "--iterations",
        "--clock",
        "--summary-json",
        "--plant-wait",
        "--controller-wait",
        "--plant-exe",
        "PLANT_CONTRACT.md",
        "--plant-arg",
        "Exit codes",
    ] {
        assert!(help.contains(o), "launch --help lacks {o}:\n{help}");
    }
}

fn rlilc_with(args: &[&str]) -> std::process::Output {
    output(std::process::Command::new(rlilc()).args(args))
}

#[test]
fn config_show_prints_a_scenario_that_parses_back() {
    let sandbox = Sandbox::new("config-show");
    let out = rlilc_with(&["config", "show"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("mass_kg = 1.5"), "{text}");
    let file = sandbox.file("shown.toml", &text);
    let check = rlilc_with(&["config", "check", "--scenario", file.to_str().unwrap()]);
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stderr));
}

/// ARCHITECTURE.md's code map names crates by folder (`plant/`): each must exist, and every
/// workspace member must be in the map, so the map cannot drift from the tree.
#[test]
fn architecture_map_matches_the_workspace() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let map = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let named: Vec<&str> = map
        .lines()
        .filter_map(|l| l.strip_prefix("- `")?.split_once("/`").map(|(dir, _)| dir))
        .filter(|d| !d.contains(' '))
        .collect();
    for dir in &named {
        assert!(root.join(dir).is_dir(), "ARCHITECTURE.md names {dir}/, which does not exist");
    }
    let manifest = std::fs::read_to_string(root.join("Cargo.toml")).unwrap();
    let members = manifest.lines().find(|l| l.starts_with("members")).unwrap();
    for member in members.split('"').skip(1).step_by(2) {
        assert!(named.contains(&member), "workspace member {member} is missing from ARCHITECTURE.md");
        assert!(root.join(member).join("Cargo.toml").is_file());
    }
}
