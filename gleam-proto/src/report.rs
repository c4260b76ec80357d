//! How the binaries print an error that ends a command.
//!
//! Many of gleam's errors say their cause in their own message (`"{path}:
//! {source}"`, so that `to_string()` and the logs are complete) and also
//! return it from `source()`. Printed as a chain (anyhow's `{:?}`), such a
//! cause would be said twice:
//!
//! ```text
//! Error: view.json: field `fx` must be positive ..., got 0
//!
//! Caused by:
//!     field `fx` must be positive ..., got 0
//! ```
//!
//! [`error_report`] prints each cause only if the messages before it do not
//! already contain it; a binary's `main` returns `Result<(), Reported>`
//! (`try_main().map_err(|e| Reported::of(e.as_ref()))`), which the standard
//! library prints as `Error: <report>`, exiting with status 1. It lives here
//! because every binary (host, peer, the harness) links this crate; it is
//! pure: it makes the text, the standard library prints it.

use std::error::Error;
use std::fmt::Write as _;

/// The report of `err` and its chain of sources, ending in a newline:
///
/// ```text
/// Error: <err>
///
/// Caused by:
///     <first source not already said>
///     ...
/// ```
///
/// A source whose message is contained in the text already printed is left
/// out; with none left, the report is the first line alone.
#[must_use]
pub fn error_report(err: &(dyn Error + 'static)) -> String {
    let top = err.to_string();
    let mut said = top.clone();
    let mut causes = Vec::new();
    let mut next = err.source();
    // Bounded: a chain is finite, but a faulty `source()` could make a cycle.
    for _ in 0..64 {
        let Some(e) = next else { break };
        let m = e.to_string();
        if !said.contains(&m) {
            said.push('\n');
            said.push_str(&m);
            causes.push(m);
        }
        next = e.source();
    }
    let mut out = format!("Error: {top}\n");
    if !causes.is_empty() {
        out.push_str("\nCaused by:\n");
        for c in causes {
            let _ = writeln!(out, "    {c}");
        }
    }
    out
}

/// An error as a binary's `main` returns it: its [`error_report`], which
/// `Debug` prints without the leading `Error: ` (the standard library's
/// `Termination` for `Result` prints `Error: {:?}`).
pub struct Reported(String);

impl Reported {
    /// The report of `err` (see [`error_report`]).
    #[must_use]
    pub fn of(err: &(dyn Error + 'static)) -> Reported {
        Reported(error_report(err))
    }
}

impl std::fmt::Debug for Reported {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The report's own first line starts with "Error: ", which the
        // caller prints; its final newline is the caller's too.
        let text = self.0.strip_prefix("Error: ").unwrap_or(&self.0);
        f.write_str(text.strip_suffix('\n').unwrap_or(text))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("leaf: {0}")]
    struct Leaf(&'static str);

    /// Says its source in its own message, as `"{path}: {source}"` does.
    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Repeats {
        path: &'static str,
        source: Leaf,
    }

    /// Does not say its source.
    #[derive(Debug, thiserror::Error)]
    #[error("while reading {path}")]
    struct Context {
        path: &'static str,
        source: Repeats,
    }

    #[test]
    fn a_cause_already_said_is_left_out() {
        let e = Repeats { path: "view.json", source: Leaf("fx is 0") };
        assert_eq!(error_report(&e), "Error: view.json: leaf: fx is 0\n");
    }

    #[test]
    fn a_cause_not_said_is_printed_once() {
        let e = Context { path: "rec", source: Repeats { path: "rec/manifest.json", source: Leaf("missing") } };
        assert_eq!(error_report(&e), "Error: while reading rec\n\nCaused by:\n    rec/manifest.json: leaf: missing\n");
    }

    #[test]
    fn main_prints_the_report_once() {
        let e = Context { path: "rec", source: Repeats { path: "rec/manifest.json", source: Leaf("missing") } };
        let printed = format!("Error: {:?}\n", Reported::of(&e));
        assert_eq!(printed, error_report(&e));
    }

    #[test]
    fn an_error_without_sources_is_one_line() {
        assert_eq!(error_report(&Leaf("x")), "Error: leaf: x\n");
    }
}
