//! The system tests' small harness: each test gets its own iceoryx2 domain and directory, starts
//! the real `rlilc` binary, and kills every process it started, on every path (Drop).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The binary under test.
pub fn rlilc() -> &'static str {
    env!("CARGO_BIN_EXE_rlilc")
}

/// A test this machine lacks a prerequisite for says so by name and returns, or fails where the
/// prerequisite is required. The line goes straight to the terminal: libtest hides what a passing
/// test prints, and a skip must not read as a pass. `RLILC_TEST_REQUIRE` names the required ones,
/// comma-separated (`.ci/run` sets `python`; `all` requires every one).
pub fn skip(prerequisite: &str, why: &str) {
    use std::io::Write;
    let test = std::thread::current().name().unwrap_or("a system test").to_string();
    let required = std::env::var("RLILC_TEST_REQUIRE").unwrap_or_default();
    if required.split(',').map(str::trim).any(|r| r == prerequisite || r == "all") {
        panic!("{test} needs {prerequisite}, which RLILC_TEST_REQUIRE requires: {why}");
    }
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: needs {prerequisite}: {why}");
}

static NEXT: AtomicU32 = AtomicU32::new(0);

/// A test's private domain and directory.
pub struct Sandbox {
    pub domain: String,
    pub dir: PathBuf,
}

impl Sandbox {
    pub fn new(name: &str) -> Self {
        let n = NEXT.fetch_add(1, Ordering::SeqCst);
        let domain = format!("rlt{}x{n}_", std::process::id());
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("system-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self { domain, dir }
    }

    /// A command for `rlilc <subcommand>` in this sandbox's domain.
    pub fn command(&self, subcommand: &str, args: &[&str]) -> Command {
        let mut c = self.tool(subcommand, &["--domain", &self.domain]);
        c.args(args);
        c
    }

    /// `rlilc <subcommand> <args>` in the sandbox's directory, for the commands that open no
    /// domain (report, export, compare without --live).
    pub fn tool(&self, subcommand: &str, args: &[&str]) -> Command {
        let mut c = Command::new(rlilc());
        c.arg(subcommand).args(args).current_dir(&self.dir);
        c
    }

    /// `rlilc launch` with a run directory inside the sandbox; waits for it (with a watchdog).
    pub fn launch(&self, args: &[&str]) -> Finished {
        self.start_launch(args).wait(Duration::from_secs(180))
    }

    /// The flight most tests make: `rlilc launch --no-learner --iterations N` with `args`, the
    /// summary written into the sandbox; the run and the summary's path.
    pub fn fly(&self, iterations: u32, args: &[&str]) -> (Finished, PathBuf) {
        let json = self.dir.join("summary.json");
        let iterations = iterations.to_string();
        let mut all =
            vec!["--no-learner", "--iterations", &iterations, "--summary-json", json.to_str().unwrap()];
        all.extend_from_slice(args);
        (self.launch(&all), json)
    }

    /// Starts `rlilc launch` with a run directory inside the sandbox (unless `args` names one).
    pub fn start_launch(&self, args: &[&str]) -> Running {
        let run_dir = self.dir.join(format!("run{}", NEXT.fetch_add(1, Ordering::SeqCst)));
        let mut all = Vec::new();
        if !args.contains(&"--run-dir") {
            all.extend(["--run-dir", run_dir.to_str().unwrap()]);
        }
        all.extend_from_slice(args);
        Running::start(self.command("launch", &all))
    }

    /// Waits until vehicle `quad0` of this domain has published the state of `sample` in
    /// `iteration` (or a later one): a fault injected then lands mid-flight however slow the
    /// machine, where a fixed sleep could land before the flight or after it. The watching node is
    /// gone when this returns, so a later launch finds the domain as it was.
    pub fn wait_for_state(&self, iteration: u32, sample: u32, timeout: Duration) {
        use rlilc_contract::services::{Depth, Endpoint, Services};
        let endpoint = Endpoint { domain: self.domain.clone(), vehicle: "quad0".into() };
        let node = endpoint.node("test-watch").expect("a node in the test's domain");
        let services = Services::open(&node, &endpoint).expect("the domain's services");
        let states = services.state.subscriber(Depth::Newest).expect("a state subscriber");
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(state) = states.receive().expect("receive a state") {
                if (state.iteration, state.sample) >= (iteration, sample) {
                    return;
                }
            }
            assert!(
                Instant::now() < deadline,
                "no state of iteration {iteration}, sample {sample} within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Writes a file into the sandbox and returns its path.
    pub fn file(&self, name: &str, text: &str) -> PathBuf {
        let path = self.dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }
}

/// Removes what iceoryx2 keeps of a domain: shared memory in /dev/shm, files under /tmp/iceoryx2.
pub fn remove_domain_files(domain: &str) {
    for dir in [Path::new("/dev/shm"), Path::new("/tmp/iceoryx2/services"), Path::new("/tmp/iceoryx2/nodes")]
    {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(domain) {
                    let _ = std::fs::remove_file(e.path()).or_else(|_| std::fs::remove_dir_all(e.path()));
                }
            }
        }
    }
}

impl Drop for Sandbox {
    fn drop(&mut self) {
        remove_domain_files(&self.domain);
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A started process whose stderr is collected line by line; killed (with every child it
/// reported starting) when dropped.
pub struct Running {
    child: Child,
    stderr: Arc<Mutex<Vec<String>>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

/// A finished process.
pub struct Finished {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: Vec<String>,
}

impl Finished {
    /// Everything it printed, for assertion messages.
    pub fn log(&self) -> String {
        format!("exit {:?}\n--- stdout\n{}\n--- stderr\n{}", self.code, self.stdout, self.stderr.join("\n"))
    }
}

impl Running {
    pub fn start(mut command: Command) -> Self {
        let mut child = command.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("start rlilc");
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let pipe = child.stderr.take().unwrap();
        let sink = stderr.clone();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                sink.lock().unwrap().push(line);
            }
        });
        Self { child, stderr, reader: Some(reader) }
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Lines printed so far.
    pub fn lines(&self) -> Vec<String> {
        self.stderr.lock().unwrap().clone()
    }

    /// Waits until a stderr line contains `needle`; panics after `timeout`.
    pub fn wait_for_line(&self, needle: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(line) = self.lines().into_iter().find(|l| l.contains(needle)) {
                return line;
            }
            assert!(
                Instant::now() < deadline,
                "no line containing {needle:?} within {timeout:?}:\n{}",
                self.lines().join("\n")
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits until this process has written `path` (its first save, say); panics after
    /// `timeout` with its log.
    pub fn wait_for_file(&self, path: &Path, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while !path.exists() {
            assert!(
                Instant::now() < deadline,
                "no {} within {timeout:?}:\n{}",
                path.display(),
                self.lines().join("\n")
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The pid the launcher reported for a role ("[launch] started plant (pid N)").
    pub fn child_pid(&self, role: &str) -> Option<i32> {
        let prefix = format!("[launch] started {role} (pid ");
        self.lines().iter().find_map(|l| l.strip_prefix(&prefix)?.strip_suffix(')')?.parse().ok())
    }

    /// Waits for exit (killing everything after `timeout`).
    pub fn wait(mut self, timeout: Duration) -> Finished {
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                self.kill_all();
                panic!("rlilc did not finish within {timeout:?}:\n{}", self.lines().join("\n"));
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        let mut stdout = String::new();
        if let Some(mut out) = self.child.stdout.take() {
            use std::io::Read;
            let _ = out.read_to_string(&mut stdout);
        }
        Finished { code: status.code(), stdout, stderr: self.lines() }
    }

    fn kill_all(&mut self) {
        for role in ["controller", "learner", "recorder", "plant", "live", "link"] {
            if let Some(pid) = self.child_pid(role) {
                kill(pid, libc::SIGKILL);
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            self.kill_all();
        }
    }
}

/// Sends a signal.
pub fn kill(pid: i32, signal: i32) {
    // SAFETY: plain kill(2).
    unsafe { libc::kill(pid, signal) };
}

/// True if a process with this pid exists (and is not a zombie).
pub fn alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat.split(") ").nth(1).is_some_and(|rest| rest.starts_with('Z')),
        Err(_) => false,
    }
}

/// Runs a command to completion.
pub fn output(command: &mut Command) -> Output {
    command.output().expect("run rlilc")
}

/// A small learning problem for the main job's tests (the paper's Q-learning on a 5 x 3 grid, 15
/// actions: seconds, not minutes): the `[rl]` section, last in a scenario file so that its keys
/// may follow.
pub const SMALL_LEARNING: &str = "[rl]\ntuner = \"q-learning\"\nkp_max = 1.0\nkd_max = 0.5\nstep = 0.25\nstart_kp = 0.5\nstart_kd = 0.25\nepisodes = 3\nactions_per_episode = 5\n";

/// Parses the launcher's JSON summary.
pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display())),
    )
    .unwrap()
}
