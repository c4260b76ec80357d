//! Clock sync, peer side: a sans-IO estimator of the host clock's offset.
//!
//! Each probe is a [`ClockPing`](crate::msg::ClockPing) sent at peer time t0
//! and answered with the host time h; the answer arrives at peer time t1.
//! Assuming the two legs take equal time, the host clock read h at peer time
//! (t0 + t1) / 2, so
//!
//! offset = h − (t0 + t1) / 2, with error at most rtt / 2 where rtt = t1 − t0.
//!
//! The estimate is the offset of the probe with the smallest round trip
//! among the last [`WINDOW`] (NTP's minimum filter): queueing only ever adds
//! delay, so the fastest probe is the least biased.

use crate::msg::ClockPong;
use std::collections::VecDeque;

/// Probes remembered.
pub const WINDOW: usize = 16;
/// Interval between probes once synchronised, ms.
pub const INTERVAL_MS: i64 = 1000;
/// Interval between the first [`WINDOW`] / 2 probes, ms.
pub const FAST_INTERVAL_MS: i64 = 50;

/// One accepted probe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockProbe {
    /// Round trip, ms.
    pub rtt_ms: i64,
    /// Host minus peer clock, ms.
    pub offset_ms: i64,
}

/// The estimator.
#[derive(Debug, Clone, Default)]
pub struct ClockSync {
    /// The last probes, oldest first.
    probes: VecDeque<ClockProbe>,
    /// Peer time of the last ping sent, to pace the next.
    last_ping_ms: Option<i64>,
    /// Pongs rejected (negative round trip: the peer clock stepped back, or a forged echo).
    rejected: u64,
    /// Probes accepted in all.
    accepted: u64,
}

impl ClockSync {
    /// No probes yet.
    #[must_use]
    pub fn new() -> ClockSync {
        ClockSync::default()
    }

    /// Forgets every probe (a new host, or a host restart).
    pub fn reset(&mut self) {
        *self = ClockSync { rejected: self.rejected, accepted: self.accepted, ..ClockSync::default() };
    }

    /// Records that a ping was sent at peer time `now_ms`.
    pub fn handle_ping_sent(&mut self, now_ms: i64) {
        self.last_ping_ms = Some(now_ms);
    }

    /// Takes an answer received at peer time `now_ms`. Returns the probe, or
    /// `None` when it was rejected (round trip negative or over a minute).
    pub fn handle_pong(&mut self, pong: &ClockPong, now_ms: i64) -> Option<ClockProbe> {
        let rtt = now_ms.checked_sub(pong.peer_send_ms).unwrap_or(-1);
        if !(0..=60_000).contains(&rtt) {
            self.rejected += 1;
            return None;
        }
        // h − (t0 + t1)/2 computed as h − t0 − rtt/2 to avoid overflow of t0 + t1.
        let offset = pong.host_ms.checked_sub(pong.peer_send_ms).and_then(|d| d.checked_sub(rtt / 2));
        let Some(offset_ms) = offset else {
            self.rejected += 1;
            return None;
        };
        let p = ClockProbe { rtt_ms: rtt, offset_ms };
        if self.probes.len() == WINDOW {
            self.probes.pop_front();
        }
        self.probes.push_back(p);
        self.accepted += 1;
        Some(p)
    }

    /// The best probe so far (smallest round trip; the latest among equals).
    #[must_use]
    pub fn best(&self) -> Option<ClockProbe> {
        self.probes.iter().copied().rev().min_by_key(|p| p.rtt_ms)
    }

    /// Host minus peer clock, ms, when known.
    #[must_use]
    pub fn offset_ms(&self) -> Option<i64> {
        self.best().map(|p| p.offset_ms)
    }

    /// When the next ping is due, peer time.
    #[must_use]
    pub fn poll_timeout(&self) -> i64 {
        match self.last_ping_ms {
            None => i64::MIN,
            Some(t) if self.probes.len() < WINDOW / 2 => t.saturating_add(FAST_INTERVAL_MS),
            Some(t) => t.saturating_add(INTERVAL_MS),
        }
    }

    /// Pongs rejected so far.
    #[must_use]
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Probes accepted so far.
    #[must_use]
    pub fn accepted(&self) -> u64 {
        self.accepted
    }
}
