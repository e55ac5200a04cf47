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

/// `--vehicle=-x` once passed the launcher and failed in the child it was handed to (read there
/// as an option, exit 3); every process now refuses a bad id where it parses it, naming the
/// option, before anything starts.
#[test]
fn bad_vehicle_ids_are_refused_where_they_are_parsed() {
    let sandbox = Sandbox::new("bad-ids");
    for sub in ["launch", "plant", "controller", "learner", "recorder"] {
        // The sandbox gives every command its own --domain; the unit test of `ProcessArgs`
        // checks --domain alike.
        for option in ["--vehicle=-x", "--vehicle=a/b", "--vehicle="] {
            let out = output(&mut sandbox.command(sub, &[option]));
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{sub} {option}: {err}");
            let name = option.split('=').next().unwrap();
            assert!(
                err.contains(&format!("for '{name} ")) && err.contains("[A-Za-z0-9_-]"),
                "{sub} {option}: {err}"
            );
            assert!(!err.contains("[launch] started"), "{sub} {option}: nothing starts:\n{err}");
        }
    }
}

/// A scenario's strings reach the terminal with their control characters escaped: an ANSI
/// escape in a value is shown as `\u{1b}`, never sent to the terminal as it is.
#[test]
fn a_scenarios_control_characters_are_escaped_on_the_terminal() {
    let sandbox = Sandbox::new("escaped");
    let bad = sandbox.file("bad.toml", "[run]\nmethod = \"\\u001b[31mred\\u001b[0m\\nforged\"\n");
    for sub in ["launch", "plant", "controller", "learner"] {
        let out = output(&mut sandbox.command(sub, &["--scenario", bad.to_str().unwrap()]));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{sub}: {err}");
        assert!(!err.contains('\u{1b}'), "{sub}: an escape reached the terminal: {err:?}");
        assert!(err.contains("\\u{1b}[31mred"), "{sub}: shown escaped: {err}");
        assert_eq!(err.lines().count(), 1, "{sub}: one line, the newline escaped too: {err:?}");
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

/// The main job takes launch's options without the subcommand; commands that fly in-process
/// do not list the endpoint options, which would do nothing there.
#[test]
fn options_are_where_they_act() {
    let out = rlilc_with(&["--help"]);
    let help = String::from_utf8_lossy(&out.stdout);
    for o in ["--iterations", "--domain", "--summary-json", "launch"] {
        assert!(help.contains(o), "rlilc --help lacks {o}:\n{help}");
    }
    // Parsed and validated as launch's: the same error as `rlilc launch --iterations 0`.
    for prefix in [&[][..], &["launch"][..]] {
        let args: Vec<&str> = prefix.iter().copied().chain(["--iterations", "0"]).collect();
        let out = rlilc_with(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("--iterations"), "{args:?}: {err}");
    }
    for command in [&["config", "show"][..], &["config", "check"], &["bench", "lag"]] {
        let args: Vec<&str> = command.iter().copied().chain(["--help"]).collect();
        let help = String::from_utf8_lossy(&rlilc_with(&args).stdout).into_owned();
        assert!(help.contains("--scenario"), "{args:?}:\n{help}");
        for o in ["--domain", "--vehicle"] {
            assert!(!help.contains(o), "{args:?} lists {o}, which does nothing there:\n{help}");
        }
        let args: Vec<&str> = command.iter().copied().chain(["--domain", "x"]).collect();
        assert_eq!(rlilc_with(&args).status.code(), Some(2), "{args:?}");
    }
    // `compare` takes --domain only for --live, its one use.
    let help = String::from_utf8_lossy(&rlilc_with(&["compare", "--help"]).stdout).into_owned();
    assert!(help.contains("--domain <NAME>") && help.contains("With --live"), "{help}");
    assert!(!help.contains("--vehicle"), "{help}");
    assert_eq!(rlilc_with(&["compare", "--domain", "x", "--rows", "pid"]).status.code(), Some(2));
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
    // Each key's description is above it, and the fleet's keys are shown (commented out).
    assert!(text.contains("# Mass m [kg], in [0.01, 1000]. Paper: 1.5.\nmass_kg = 1.5"), "{text}");
    assert!(text.contains("# [fleet]\n") && text.contains("# vehicles = 1\n"), "{text}");
    let file = sandbox.file("shown.toml", &text);
    let check = rlilc_with(&["config", "check", "--scenario", file.to_str().unwrap()]);
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stderr));
}

/// Each crate's bullet of ARCHITECTURE.md's code map names every module of that crate (each
/// `src/*.rs` and `src/*/`), so a new module cannot go unmapped.
#[test]
fn architecture_map_names_every_module() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let map = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let code_map = map.split("## Code map").nth(1).unwrap().split("\n## ").next().unwrap();
    let mut missing = Vec::new();
    for bullet in code_map.split("\n- `").skip(1) {
        let Some((dir, _)) = bullet.split_once("/`") else { continue };
        let src = if dir == "src" { root.join("src") } else { root.join(dir).join("src") };
        let Ok(entries) = std::fs::read_dir(&src) else { continue };
        for entry in entries.map(Result::unwrap) {
            let name = entry.file_name().to_string_lossy().into_owned();
            let module = match name.strip_suffix(".rs") {
                Some("lib" | "main") => continue,
                Some(module) => module.to_string(),
                None if entry.path().is_dir() => name.clone(),
                None => continue,
            };
            let named = bullet.contains(&format!("`{module}`"))
                || bullet.contains(&format!("`{module}::"))
                || bullet.contains(&format!("`{dir}/{module}/`"));
            if !named {
                missing.push(format!("{dir}: {module}"));
            }
        }
    }
    assert!(missing.is_empty(), "ARCHITECTURE.md's code map does not name these modules: {missing:?}");
}

/// The files ARCHITECTURE.md says hold port code are exactly those that open services or make
/// ports: a new port elsewhere (in a control law, say) fails here until the map says so.
#[test]
fn architecture_lists_every_file_with_port_code() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let map = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let paragraph = map.split("Port code lives only in").nth(1).expect("the port-code invariant");
    let paragraph = paragraph.split(';').next().unwrap();
    let mut listed: Vec<String> =
        paragraph.split('`').skip(1).step_by(2).filter(|p| p.ends_with(".rs")).map(str::to_string).collect();
    listed.sort();
    const PORT_CALLS: [&str; 7] = [
        "Services::open",
        ".subscriber(Depth",
        ".publisher()",
        ".client()",
        ".server()",
        ".listener()",
        ".notifier()",
    ];
    let mut found = Vec::new();
    let mut dirs = vec![root.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().map(Result::unwrap) {
            let path = entry.path();
            let relative = path.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            // The contract defines the ports; tests and fuzz targets are not the product.
            let skipped = ["target", "tests", "fuzz", "contract", ".git"];
            if path.is_dir() {
                if !skipped.contains(&relative.as_str()) && !relative.ends_with("/tests") {
                    dirs.push(path);
                }
            } else if relative.ends_with(".rs") {
                let text = std::fs::read_to_string(&path).unwrap();
                if PORT_CALLS.iter().any(|call| text.contains(call)) {
                    found.push(relative);
                }
            }
        }
    }
    found.sort();
    assert_eq!(listed, found, "ARCHITECTURE.md's port-code files (left) against the tree's (right)");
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
