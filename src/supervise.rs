//! Child processes: start them so they die with the launcher, reap them with their CPU time,
//! and describe how they ended.

use anyhow::{Context, Result};
use rlilc_contract::log_line;
use std::ffi::OsString;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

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

/// A started child process.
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
}

/// What to run for a role.
#[derive(Debug, Clone)]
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
    /// Run at `SCHED_FIFO` with this priority if the system allows it (otherwise at normal
    /// priority: see [`fifo_priority_of`]).
    pub fifo_priority: Option<i32>,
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

/// Prepares `command` so the child dies with this process (SIGTERM via `PR_SET_PDEATHSIG`, also
/// if this process died between fork and prctl), runs on `cpu` if given, and inherits `fd`
/// (close-on-exec cleared on exactly that descriptor) if given.
pub fn tie_to_parent(command: &mut Command, cpu: Option<usize>, fd: Option<std::os::fd::RawFd>) {
    let parent = std::process::id() as i32;
    // SAFETY: only async-signal-safe calls (sched_setaffinity, fcntl, prctl, getppid, kill)
    // between fork and exec; the CPU set is a plain bit mask on the stack.
    unsafe {
        command.pre_exec(move || {
            if let Some(cpu) = cpu {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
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

impl Child {
    /// Starts `program`. The child gets SIGTERM if the launcher dies (`PR_SET_PDEATHSIG`), so a
    /// killed launcher leaves no orphans; it shares the launcher's terminal and process group, so
    /// a Ctrl-C at the terminal reaches it too.
    pub fn spawn(role: &'static str, program: &Program) -> Result<Self> {
        let mut command = Command::new(&program.exe);
        command.args(&program.args);
        tie_to_parent(&mut command, program.cpu, None);
        if let Some(priority) = program.fifo_priority {
            // SAFETY: sched_setscheduler is async-signal-safe. A refusal (no permission) is not
            // an error: the launcher reads the policy back and says so.
            unsafe {
                command.pre_exec(move || {
                    let param = libc::sched_param { sched_priority: priority };
                    libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
                    Ok(())
                });
            }
        }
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
        let child =
            command.spawn().with_context(|| format!("start the {role} ({})", program.exe.display()))?;
        Ok(Self {
            role,
            pid: child.id() as i32,
            exit: None,
            cpu: Duration::ZERO,
            ran: Duration::ZERO,
            started: Instant::now(),
        })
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

    /// Sends `signal` if the child still runs.
    pub fn signal(&mut self, signal: i32) {
        if self.poll().is_none() {
            // SAFETY: kill with a pid we started and have not reaped: it cannot be recycled yet.
            unsafe { libc::kill(self.pid, signal) };
        }
    }

    /// Asks the child to stop (SIGTERM) and waits up to `grace`, then kills it (SIGKILL).
    pub fn stop(&mut self, grace: Duration) -> Exit {
        self.signal(libc::SIGTERM);
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Some(exit) = self.poll() {
                return exit;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        log_line!("[launch] {} (pid {}) did not stop within {grace:?}; killing it", self.role, self.pid);
        self.signal(libc::SIGKILL);
        loop {
            if let Some(exit) = self.poll() {
                return exit;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}
