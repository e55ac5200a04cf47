//! Status lines on stderr, each written whole in one `write(2)`.
//!
//! The launcher's children inherit its stderr, so every process writes to the same pipe or
//! terminal. `eprintln!` writes each formatted piece separately, and a sibling's line can land
//! between two pieces ("killed by signal [plant] FAILSAFE ... 9 (SIGKILL)"). A line formatted
//! first and written once is atomic on a pipe up to `PIPE_BUF` (4096 bytes), so lines from
//! different processes never mix. Use [`log_line!`](crate::log_line) wherever `eprintln!` would do.

use std::io::Write;

/// Formats `args` plus a newline and writes it to stderr in one call. A failed write (stderr
/// closed because the launcher is gone) is ignored: a status line is not worth dying for.
#[doc(hidden)]
pub fn write_stderr_line(args: std::fmt::Arguments<'_>) {
    let mut line = args.to_string();
    line.push('\n');
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

/// `eprintln!` whose line reaches stderr whole, never interleaved with a sibling process's.
#[macro_export]
macro_rules! log_line {
    ($($arg:tt)*) => {
        $crate::log::write_stderr_line(format_args!($($arg)*))
    };
}
