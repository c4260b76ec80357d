//! How many threads make the fast composer fastest here, measured.
//!
//! [`FastComposer::with_threads`] splits a composition over threads with the
//! same output bit for bit, but whether that pays depends on the machine: a
//! scoped thread costs tens of microseconds to spawn and join, twice a
//! composition, against parts of 0.1 to 0.3 ms at the SV budget. Measured
//! on this project's machines (docs/results.md, "Threads, planned"): on one
//! two threads took 1.3 times as long as one, on another 0.8 times, and on
//! that one not in every minute. So, as FFTW plans its transforms,
//! [`plan_threads`] times the caller's own workload with each thread count
//! and keeps the fastest: a measurement of that moment, which a caller may
//! repeat.
//!
//! Sans-IO: the caller passes the clock ([`crate::clock::Clock`]). Each
//! burst of compositions is timed by exactly two reads of it, before and
//! after, so a scripted clock decides the plan in tests.

use super::fast::{FastComposer, MAX_THREADS};
use super::{ComposeError, ComposeParams, Composer, Composition};
use crate::clock::{Clock, NoClock};
use crate::sampling::Sample;
use serde::Serialize;

/// More threads are chosen only when their median time is below this share
/// of the best median with fewer threads: a tie, within a shared machine's
/// noise, goes to fewer threads (less spawning, less contention with the
/// rest of the process).
pub const PLAN_MARGIN: f64 = 0.95;

/// A thread count for the fast composer and the times it was chosen by.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ThreadPlan {
    /// The thread count chosen (1 to the `max_threads` asked for).
    pub threads: usize,
    /// Median time of one composition, in milliseconds, with 1, 2, ...
    /// threads (index `n - 1` for `n` threads).
    pub median_ms: Vec<f64>,
    /// Bursts of [`PLAN_BURST`] compositions timed with each thread count.
    pub rounds: usize,
}

/// Why no plan was made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    /// The workload itself does not compose (no valid sample, parameters out
    /// of range).
    #[error("the planning workload does not compose: {0}")]
    Compose(#[from] ComposeError),
    /// The clock did not advance over the bursts of some thread count (a
    /// [`NoClock`], or one too coarse to time them): nothing to compare.
    #[error("the clock did not advance over the compositions of some thread count: no times to compare")]
    Clock,
    /// Zero rounds or zero threads were asked for.
    #[error("a plan needs at least one round and one thread (asked for {rounds} rounds, {max_threads} threads)")]
    Empty {
        /// Rounds asked for.
        rounds: usize,
        /// Threads asked for.
        max_threads: usize,
    },
}

/// Compositions timed together, one after another with the same thread
/// count, after one more that warms that count up: a composer's steady
/// state, as a loop that composes again and again sees it, rather than one
/// composition's (whose time, on a virtual machine, also holds how long the
/// idle core of the helper thread takes to wake).
pub const PLAN_BURST: usize = 8;

/// Times `rounds` bursts of [`PLAN_BURST`] compositions of `samples` with
/// `params` for each thread count from 1 to `max_threads` (at most
/// [`MAX_THREADS`]) and returns the fastest by median time a composition.
///
/// A round times one burst of every count in turn, so a slow spell of a
/// shared machine falls on all counts alike. More threads win only below
/// [`PLAN_MARGIN`] times the best median of fewer. Costs
/// `rounds x max_threads x (PLAN_BURST + 1)` compositions; the output of
/// each is the same whatever the count, so nothing but time depends on the
/// plan. The clock is read twice a burst, before its first timed
/// composition and after its last.
pub fn plan_threads(
    samples: &[Sample],
    params: &ComposeParams,
    max_threads: usize,
    rounds: usize,
    clock: &mut dyn Clock,
) -> Result<ThreadPlan, PlanError> {
    if rounds == 0 || max_threads == 0 {
        return Err(PlanError::Empty { rounds, max_threads });
    }
    let max_threads = max_threads.min(MAX_THREADS);
    // One composer for every count: the same buffers, as warm for each.
    let mut c = FastComposer::with_threads(1);
    let mut out = Composition::empty();
    let mut times: Vec<Vec<f64>> = vec![Vec::with_capacity(rounds); max_threads];
    for _ in 0..rounds {
        for (n, t) in times.iter_mut().enumerate() {
            c.set_threads(n + 1);
            c.compose_into(samples, params, &mut NoClock, &mut out)?;
            let start = clock.now_s();
            for _ in 0..PLAN_BURST {
                c.compose_into(samples, params, &mut NoClock, &mut out)?;
            }
            let end = clock.now_s();
            t.push((end - start).max(0.0) * 1e3 / PLAN_BURST as f64);
        }
    }
    let median_ms: Vec<f64> = times.iter_mut().map(|t| median(t)).collect();
    if median_ms.iter().any(|&m| m.is_nan() || m <= 0.0) {
        return Err(PlanError::Clock);
    }
    Ok(ThreadPlan { threads: choose(&median_ms), median_ms, rounds })
}

/// The thread count for medians `m` (index `n - 1` for `n` threads): the
/// fewest unless more are below [`PLAN_MARGIN`] times the best so far.
fn choose(m: &[f64]) -> usize {
    let mut best = 0;
    for (i, &t) in m.iter().enumerate().skip(1) {
        if t < PLAN_MARGIN * m[best] {
            best = i;
        }
    }
    best + 1
}

/// The median of `t` (the mean of the middle two for an even count); `t`
/// is sorted in place, and not empty.
fn median(t: &mut [f64]) -> f64 {
    t.sort_by(f64::total_cmp);
    let n = t.len();
    if n % 2 == 1 {
        t[n / 2]
    } else {
        0.5 * (t[n / 2 - 1] + t[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn more_threads_only_past_the_margin() {
        assert_eq!(choose(&[1.0]), 1);
        assert_eq!(choose(&[1.0, 0.96]), 1, "within the margin: fewer threads");
        assert_eq!(choose(&[1.0, 0.94]), 2);
        assert_eq!(choose(&[1.0, 1.2]), 1);
        // Three threads are judged against the best of one and two.
        assert_eq!(choose(&[1.0, 0.8, 0.78]), 2);
        assert_eq!(choose(&[1.0, 0.8, 0.7]), 3);
        assert_eq!(choose(&[1.0, 1.1, 0.9]), 3);
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&mut [7.0]), 7.0);
    }
}
