//! gleam-host: the classroom host. It relays timestamped, reliability-scored
//! sample batches between peers over QUIC and advertises itself over mDNS.
//! The relaying rules live in the sans-IO [`gleam_proto::relay::Relay`];
//! this crate only drives it.
//!
//! # Layout
//!
//! * [`state`]: the state directory (certificate, key, join secret).
//! * [`server`]: the QUIC endpoint and the tasks that drive the relay.
//! * [`mdns`]: the `_gleam._udp.local.` advertisement.
//! * [`embedded`]: a host on its own thread, for harnesses and tests.
//! * [`HostClock`]: the host clock, milliseconds, that every age is measured in.

pub mod embedded;
pub mod mdns;
pub mod server;
pub mod state;

use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The host clock: Unix milliseconds at start, advanced by a monotonic
/// clock, so it never steps back while the host runs and stays close to
/// wall time across restarts.
#[derive(Debug, Clone, Copy)]
pub struct HostClock {
    /// Unix time at `origin`, ms.
    start_unix_ms: i64,
    /// The monotonic origin.
    origin: Instant,
}

impl HostClock {
    /// A clock starting now.
    #[must_use]
    pub fn new() -> HostClock {
        let unix = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0);
        HostClock { start_unix_ms: unix, origin: Instant::now() }
    }

    /// The time now, ms.
    #[must_use]
    pub fn now_ms(&self) -> i64 {
        self.start_unix_ms + self.origin.elapsed().as_millis() as i64
    }
}

impl Default for HostClock {
    fn default() -> Self {
        HostClock::new()
    }
}
