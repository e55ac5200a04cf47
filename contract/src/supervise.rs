//! Child processes and CPU placement, for every rlilc process that starts others (the launcher,
//! `rlilc plant-check`, the benchmarks): start a child so it dies with its parent, pinned and
//! scheduled as asked; reap it with its CPU time; stop it, and never leave it running when its
//! handle is dropped. Each child leads a process group of its own and is stopped as a group, so
//! a wrapper that does not `exec` (a shell script around a bridge) leaves nothing behind; a
//! process of the group that outlives the stop is named, then killed.

use crate::log_line;
use std::ffi::OsString;
use std::os::fd::RawFd;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

/// How long a dropped [`Child`] that still runs gets to stop after SIGTERM before SIGKILL.
const DROP_GRACE: Duration = Duration::from_secs(1);

/// How often a waiting parent looks at its child.
const POLL_PERIOD: Duration = Duration::from_millis(2);

/// A child that could not be started.
#[derive(Debug, thiserror::Error)]
#[error("start the {role} ({exe})")]
pub struct SpawnError {
    /// The role it was to play.
    pub role: &'static str,
    /// The executable.
    pub exe: String,
    /// Why the operating system refused.
    #[source]
    pub source: std::io::Error,
}

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// Exited with this code.
    Code(i32),
    /// Killed by this signal.
    Signal(i32),
}

impl Exit {
    /// True for exit code 0.
    pub fn success(self) -> bool {
        self == Exit::Code(0)
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Exit::Code(c) => write!(f, "exited with code {c}"),
            Exit::Signal(s) => write!(f, "was killed by signal {s} ({})", signal_name(s)),
        }
    }
}

/// The conventional name of a signal number.
pub fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGHUP => "SIGHUP",
        _ => "other",
    }
}

/// What to run for a role.
#[derive(Debug, Clone, Default)]
pub struct Program {
    /// The executable.
    pub exe: PathBuf,
    /// Its arguments.
    pub args: Vec<OsString>,
    /// Pin the process to this CPU (None: let the scheduler choose).
    pub cpu: Option<usize>,
    /// Run at `SCHED_IDLE`: only on CPU time nothing else wants, preempted at once when a
    /// normal process wakes (the learner beside a realtime flight).
    pub background: bool,
    /// A descriptor of this process the child inherits under the same number (close-on-exec
    /// cleared on exactly that one); its number goes into `args`.
    pub inherit_fd: Option<RawFd>,
    /// Give the child a pipe as stdout, for [`Child::take_stdout`] (otherwise it shares this
    /// process's stdout).
    pub pipe_stdout: bool,
    /// Variables added to the environment the child inherits (the commander key: only the
    /// owner can read a process's environment, anyone its command line).
    pub env: Vec<(OsString, OsString)>,
}

/// Puts every thread of process `pid` at `SCHED_FIFO` `priority`, if the system allows it (root,
/// `CAP_SYS_NICE` or an `RLIMIT_RTPRIO` that allows it); [`fifo_priority_of`] says whether it
/// took. The launcher raises a loop process once it is up, not at its start: a process starting
/// up at `SCHED_FIFO` on a CPU it shares with a flying one (a fleet's vehicles) holds that CPU
/// for its whole start (tens of milliseconds of loading and opening services), and the flying
/// one misses its deadlines meanwhile.
pub fn raise_to_fifo(pid: i32, priority: i32) {
    let param = libc::sched_param { sched_priority: priority };
    let threads: Vec<i32> = std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|dir| dir.flatten().filter_map(|t| t.file_name().to_str()?.parse().ok()).collect())
        .unwrap_or_else(|_| vec![pid]);
    for tid in threads {
        // SAFETY: a plain syscall on a thread id with a parameter on the stack; a refusal is
        // read back by the caller.
        unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) };
    }
}

/// The niceness of the pipeline's observers (recorder, live view); the loop runs at 0.
pub const OBSERVER_NICE: libc::c_int = 10;

/// Makes this process an observer that yields to the loop: at [`OBSERVER_NICE`], a plant or
/// controller waking on the CPU it occupies preempts it at once, instead of queueing behind its
/// encoding and writing (a 16 ms loop stall was measured with the recorder at nice 0 in realtime).
pub fn yield_to_the_loop() {
    // SAFETY: setpriority on this process; no memory is passed.
    unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, OBSERVER_NICE) };
}

/// The `SCHED_FIFO` priority process `pid` runs at, if it does.
pub fn fifo_priority_of(pid: i32) -> Option<i32> {
    // SAFETY: plain syscalls on a pid; the parameter is written by the kernel.
    unsafe {
        if libc::sched_getscheduler(pid) != libc::SCHED_FIFO {
            return None;
        }
        let mut param = libc::sched_param { sched_priority: 0 };
        (libc::sched_getparam(pid, &mut param) == 0).then_some(param.sched_priority)
    }
}

/// CPUs this process may run on.
pub fn available_cpus() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// The CPUs this process may run on (its affinity mask), in ascending order.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is an empty set; sched_getaffinity fills it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: valid pointer to a set of the size passed; pid 0 is this thread.
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
        return (0..available_cpus()).collect();
    }
    // SAFETY: CPU_ISSET reads the set in bounds (CPU_SETSIZE).
    (0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect()
}

/// The affinity mask of `cpus` (those beyond the mask's size left out).
fn cpu_set(cpus: &[usize]) -> libc::cpu_set_t {
    // SAFETY: a zeroed cpu_set_t is an empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus.iter().filter(|&&c| c < libc::CPU_SETSIZE as usize) {
        // SAFETY: `c` is within the set (checked above).
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    set
}

/// Restricts the calling thread to `cpus`.
pub fn pin_current_thread(cpus: &[usize]) -> std::io::Result<()> {
    let set = cpu_set(cpus);
    // SAFETY: valid pointer to a set of the size passed; pid 0 is the calling thread.
    if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) } != 0 {
        let e = std::io::Error::last_os_error();
        return Err(std::io::Error::new(e.kind(), format!("pin to CPUs {cpus:?}: {e}")));
    }
    Ok(())
}

/// Prepares `command` so the child dies with this process (SIGTERM via `PR_SET_PDEATHSIG`, also
/// if this process died between fork and prctl), runs on `cpu` if given, and inherits `fd` if
/// given.
fn tie_to_parent(command: &mut Command, cpu: Option<usize>, fd: Option<RawFd>) {
    let parent = std::process::id() as i32;
    // Built before the fork: the child may only make async-signal-safe calls.
    let set = cpu.map(|c| cpu_set(&[c]));
    // SAFETY: only async-signal-safe calls (sched_setaffinity, fcntl, prctl, getppid, kill)
    // between fork and exec; the CPU set is a plain bit mask copied into the closure.
    unsafe {
        command.pre_exec(move || {
            if let Some(set) = &set {
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set);
            }
            if let Some(fd) = fd
                && libc::fcntl(fd, libc::F_SETFD, 0) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            if libc::getppid() != parent {
                libc::kill(libc::getpid(), libc::SIGTERM);
            }
            Ok(())
        });
    }
}

/// A started child process. Dropped while it still runs, it is stopped (SIGTERM, then SIGKILL
/// after a second) and reaped, so an error on the parent's side leaves neither a running child
/// nor a zombie.
#[derive(Debug)]
pub struct Child {
    /// Its role ("plant", "controller", ...).
    pub role: &'static str,
    /// Its process id.
    pub pid: i32,
    /// How it ended, once reaped.
    pub exit: Option<Exit>,
    /// CPU time it used (user + system), once reaped.
    pub cpu: Duration,
    /// Wall time it ran, once reaped.
    pub ran: Duration,
    started: Instant,
    stdout: Option<ChildStdout>,
}

impl Child {
    /// Starts `program`. The child gets SIGTERM if the parent dies (`PR_SET_PDEATHSIG`), so a
    /// killed parent leaves no orphans; it leads a process group of its own (its pid), which
    /// every signal of [`Self::signal`] and [`Self::stop`] goes to, so whatever it starts
    /// without `exec` is stopped with it. A Ctrl-C at the terminal reaches only the parent,
    /// which forwards it.
    pub fn spawn(role: &'static str, program: &Program) -> Result<Self, SpawnError> {
        let mut command = Command::new(&program.exe);
        command.args(&program.args).process_group(0);
        command.envs(program.env.iter().map(|(k, v)| (k, v)));
        if program.pipe_stdout {
            command.stdout(Stdio::piped());
        }
        tie_to_parent(&mut command, program.cpu, program.inherit_fd);
        if program.background {
            // SAFETY: sched_setscheduler is async-signal-safe; the parameter lives on the stack.
            unsafe {
                command.pre_exec(|| {
                    let param = libc::sched_param { sched_priority: 0 };
                    if libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
        let mut child = command.spawn().map_err(|source| SpawnError {
            role,
            exe: program.exe.display().to_string(),
            source,
        })?;
        // The std handle is dropped here (which neither waits nor kills): this type reaps the
        // child itself, with wait4, to learn its CPU time.
        Ok(Self {
            role,
            pid: child.id() as i32,
            exit: None,
            cpu: Duration::ZERO,
            ran: Duration::ZERO,
            started: Instant::now(),
            stdout: child.stdout.take(),
        })
    }

    /// The read end of the child's stdout, once, if [`Program::pipe_stdout`] asked for one.
    pub fn take_stdout(&mut self) -> Option<ChildStdout> {
        self.stdout.take()
    }

    /// Reaps the child if it has ended (never blocks); returns how it ended.
    pub fn poll(&mut self) -> Option<Exit> {
        if self.exit.is_some() {
            return self.exit;
        }
        let mut status = 0;
        // SAFETY: `rusage` is a plain C struct, zero is a valid value; wait4 writes it.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: valid pointers to locals; WNOHANG makes this non-blocking.
        let rc = unsafe { libc::wait4(self.pid, &mut status, libc::WNOHANG, &mut usage) };
        if rc != self.pid {
            return None;
        }
        let tv =
            |t: libc::timeval| Duration::from_secs(t.tv_sec as u64) + Duration::from_micros(t.tv_usec as u64);
        self.cpu = tv(usage.ru_utime) + tv(usage.ru_stime);
        self.ran = self.started.elapsed();
        self.exit = Some(if libc::WIFSIGNALED(status) {
            Exit::Signal(libc::WTERMSIG(status))
        } else {
            Exit::Code(libc::WEXITSTATUS(status))
        });
        self.exit
    }

    /// Waits up to `timeout` for the child to end; returns how it ended, `None` if it still runs.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<Exit> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(exit) = self.poll() {
                return Some(exit);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(POLL_PERIOD);
        }
    }

    /// Sends `signal` to the child's process group if the child still runs.
    pub fn signal(&mut self, signal: i32) {
        if self.poll().is_none() {
            // SAFETY: kill with the group of a pid we started and have not reaped: it cannot be
            // recycled yet, nor can the group's id while the group has members.
            unsafe { libc::kill(-self.pid, signal) };
        }
    }

    /// Asks the child's process group to stop (SIGTERM), waits up to `grace` for the child,
    /// then kills the group (SIGKILL); then the same for anything of its group that outlived it,
    /// each named. Returns how the child ended.
    pub fn stop(&mut self, grace: Duration) -> Exit {
        self.signal(libc::SIGTERM);
        let exit = match self.wait_timeout(grace) {
            Some(exit) => exit,
            None => {
                log_line!(
                    "[supervise] {} (pid {}) did not stop within {grace:?}; killing it",
                    self.role,
                    self.pid
                );
                self.signal(libc::SIGKILL);
                loop {
                    if let Some(exit) = self.poll() {
                        break exit;
                    }
                    std::thread::sleep(POLL_PERIOD);
                }
            }
        };
        self.sweep_group(grace);
        exit
    }

    /// Stops what is left of the child's process group once the child itself has ended: named,
    /// SIGTERM, SIGKILL after `grace`.
    fn sweep_group(&self, grace: Duration) {
        let left = group_members(self.pid);
        if left.is_empty() {
            return;
        }
        let named: Vec<String> = left.iter().map(|(pid, name)| format!("{name} (pid {pid})")).collect();
        log_line!(
            "[supervise] the {}'s process group outlived it (pid {} ended): {}; stopping them",
            self.role,
            self.pid,
            named.join(", ")
        );
        // SAFETY: kill of a process group that still has members: its id is not reused meanwhile.
        unsafe { libc::kill(-self.pid, libc::SIGTERM) };
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline && !group_members(self.pid).is_empty() {
            std::thread::sleep(POLL_PERIOD);
        }
        let stubborn = group_members(self.pid);
        if !stubborn.is_empty() {
            let named: Vec<String> =
                stubborn.iter().map(|(pid, name)| format!("{name} (pid {pid})")).collect();
            log_line!("[supervise] {} did not stop within {grace:?}; killing them", named.join(", "));
            // SAFETY: as above.
            unsafe { libc::kill(-self.pid, libc::SIGKILL) };
        }
    }
}

/// The processes of process group `pgid` that still run (pid and command name), from /proc
/// (zombies left out: they have ended).
pub fn group_members(pgid: i32) -> Vec<(i32, String)> {
    let Ok(dir) = std::fs::read_dir("/proc") else { return Vec::new() };
    dir.flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<i32>().ok())
        .filter_map(|pid| {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
            // pid (comm) state ppid pgrp ...: comm may hold spaces and parentheses.
            let (head, rest) = stat.rsplit_once(") ")?;
            let name = head.split_once(" (")?.1.to_string();
            let mut fields = rest.split_whitespace();
            let state = fields.next()?;
            let pgrp: i32 = fields.nth(1)?.parse().ok()?;
            (pgrp == pgid && state != "Z").then_some((pid, name))
        })
        .collect()
}

impl Drop for Child {
    fn drop(&mut self) {
        if self.poll().is_none() {
            self.stop(DROP_GRACE);
        } else {
            self.sweep_group(DROP_GRACE);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn program(exe: &str, args: &[&str]) -> Program {
        Program { exe: exe.into(), args: args.iter().map(OsString::from).collect(), ..Program::default() }
    }

    #[test]
    fn reports_how_a_child_ended() {
        let mut child = Child::spawn("test", &program("sh", &["-c", "exit 3"])).unwrap();
        assert_eq!(child.wait_timeout(Duration::from_secs(10)), Some(Exit::Code(3)));
        assert_eq!(child.exit.unwrap().to_string(), "exited with code 3");
        let mut child = Child::spawn("test", &program("sh", &["-c", "kill -9 $$"])).unwrap();
        assert_eq!(child.wait_timeout(Duration::from_secs(10)), Some(Exit::Signal(libc::SIGKILL)));
    }

    /// Issue 29: a wrapper that does not `exec` left its bridge running after the launch had
    /// stopped the wrapper. Stopped as a group, nothing is left; what outlives the stop is named
    /// and killed.
    #[test]
    fn a_wrapper_is_stopped_with_what_it_started() {
        let mut child = Child::spawn("test", &program("sh", &["-c", "sleep 60; true"])).unwrap();
        let pgid = child.pid;
        let deadline = Instant::now() + Duration::from_secs(10);
        while group_members(pgid).len() < 2 {
            assert!(Instant::now() < deadline, "sleep never started: {:?}", group_members(pgid));
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(group_members(pgid).iter().any(|(_, name)| name == "sleep"), "{:?}", group_members(pgid));
        child.stop(Duration::from_secs(5));
        assert!(group_members(pgid).is_empty(), "{:?}", group_members(pgid));

        // The wrapper ends on its own, leaving one that ignores SIGTERM: it is killed.
        let mut child =
            Child::spawn("test", &program("sh", &["-c", "(trap '' TERM; sleep 60) & exit 0"])).unwrap();
        let pgid = child.pid;
        assert_eq!(child.wait_timeout(Duration::from_secs(10)), Some(Exit::Code(0)));
        let deadline = Instant::now() + Duration::from_secs(10);
        while group_members(pgid).is_empty() {
            assert!(Instant::now() < deadline, "the background sleep never started");
            std::thread::sleep(Duration::from_millis(5));
        }
        child.stop(Duration::from_millis(300));
        let deadline = Instant::now() + Duration::from_secs(10);
        while !group_members(pgid).is_empty() {
            assert!(Instant::now() < deadline, "left running: {:?}", group_members(pgid));
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn a_dropped_child_is_stopped_and_reaped() {
        let child = Child::spawn("test", &program("sleep", &["60"])).unwrap();
        let pid = child.pid;
        drop(child);
        // SAFETY: waitpid on a pid of ours; it fails with ECHILD once the child was reaped.
        assert_eq!(unsafe { libc::waitpid(pid, std::ptr::null_mut(), libc::WNOHANG) }, -1);
    }

    #[test]
    fn stdout_is_piped_when_asked() {
        use std::io::Read as _;
        let mut child =
            Child::spawn("test", &Program { pipe_stdout: true, ..program("echo", &["hello"]) }).unwrap();
        let mut said = String::new();
        child.take_stdout().unwrap().read_to_string(&mut said).unwrap();
        assert_eq!(said, "hello\n");
        assert_eq!(child.wait_timeout(Duration::from_secs(10)), Some(Exit::Code(0)));
    }

    #[test]
    fn this_thread_can_be_pinned_to_its_own_cpus() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty());
        pin_current_thread(&cpus).unwrap();
        assert_eq!(allowed_cpus(), cpus);
    }
}
