//! Status lines on stderr, each written whole in one `write(2)`.
//!
//! The launcher's children inherit its stderr, so every process writes to the same pipe or
//! terminal. `eprintln!` writes each formatted piece separately, and a sibling's line can land
//! between two pieces ("killed by signal [plant] FAILSAFE ... 9 (SIGKILL)"). A line formatted
//! first and written once is atomic on a pipe up to `PIPE_BUF` (4096 bytes), so lines from
//! different processes never mix. Use [`log_line!`](crate::log_line) wherever `eprintln!` would do.
//!
//! Status lines quote what files say (a scenario's values in its errors, a gains file's source,
//! a state file's tuner, a recording's metadata). A control character in such a string would
//! reach the terminal as it is: an ANSI escape recolours or rewrites the screen, a newline forges
//! a line of its own. So [`escape_controls`] is the one rule for a file's string on a terminal,
//! and every status line goes through it whole; what is printed on stdout uses it where a file's
//! string is formatted.

use std::borrow::Cow;
use std::io::Write;
use std::sync::OnceLock;

/// The environment variable whose value a process adds to the role of its status lines:
/// `[plant quad1] ...` for `[plant] ...`. The launcher sets it to the vehicle id for each
/// vehicle's processes in a fleet, where several plants and controllers share one terminal.
pub const TAG_ENV: &str = "RLILC_LOG_TAG";

/// Longest tag kept [chars] (a vehicle id has at most 48).
const MAX_TAG_CHARS: usize = 48;

/// This process's tag, read from [`TAG_ENV`] once.
fn tag() -> Option<&'static str> {
    static TAG: OnceLock<Option<String>> = OnceLock::new();
    TAG.get_or_init(|| {
        let tag = std::env::var(TAG_ENV).ok()?;
        let tag: String = tag.trim().chars().take(MAX_TAG_CHARS).collect();
        (!tag.is_empty()).then_some(tag)
    })
    .as_deref()
}

/// `line` with `tag` added inside its leading `[role]`, if it has one.
fn tagged(line: &str, tag: &str) -> Option<String> {
    let role_end = line.strip_prefix('[')?.find(']')? + 1;
    Some(format!("{} {tag}{}", &line[..role_end], &line[role_end..]))
}

/// `text` with every control character (`char::is_control`: C0, DEL and C1, newlines and tabs
/// included) written as its Rust escape (`\u{1b}`, `\n`), the rest unchanged; borrowed when there
/// is none, which is the usual case.
pub fn escape_controls(text: &str) -> Cow<'_, str> {
    if !text.chars().any(char::is_control) {
        return Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 8);
    for c in text.chars() {
        if c.is_control() {
            out.extend(c.escape_debug());
        } else {
            out.push(c);
        }
    }
    Cow::Owned(out)
}

/// Formats `args` plus a newline and writes it to stderr in one call, control characters
/// escaped ([`escape_controls`]: one status line stays one line, whatever it quotes). A failed
/// write (stderr closed because the launcher is gone) is ignored: a status line is not worth
/// dying for.
#[doc(hidden)]
pub fn write_stderr_line(args: std::fmt::Arguments<'_>) {
    let mut formatted = args.to_string();
    if let Some(with_tag) = tag().and_then(|t| tagged(&formatted, t)) {
        formatted = with_tag;
    }
    let mut line = escape_controls(&formatted).into_owned();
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

#[cfg(test)]
mod tests {
    use super::{escape_controls, tagged};

    #[test]
    fn a_tag_goes_inside_the_role() {
        assert_eq!(tagged("[plant] flying", "quad1").as_deref(), Some("[plant quad1] flying"));
        assert_eq!(tagged("[controller] up: x [m]", "q-2").as_deref(), Some("[controller q-2] up: x [m]"));
        assert_eq!(tagged("rlilc: no role", "quad1"), None);
        assert_eq!(tagged("[unclosed", "quad1"), None);
    }

    #[test]
    fn control_characters_are_escaped_and_the_rest_kept() {
        let check = |text: &str, shown: &str| assert_eq!(escape_controls(text), shown, "{text:?}");
        check("quad0", "quad0");
        check("Grüße, 東京 \"quoted\" back\\slash", "Grüße, 東京 \"quoted\" back\\slash");
        check("\u{1b}[31mred\u{1b}[0m", "\\u{1b}[31mred\\u{1b}[0m");
        check("two\nlines\r", "two\\nlines\\r");
        check("tab\there", "tab\\there");
        check("\u{7f}\u{9b}", "\\u{7f}\\u{9b}");
        check("\0", "\\0");
        assert!(matches!(escape_controls("plain"), std::borrow::Cow::Borrowed(_)));
    }
}
