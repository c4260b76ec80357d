//! gleam-peer: the device side of gleam.
//!
//! For now: reading and writing the files gleam works with, and the
//! commands `unwrap` (views to one map), `render` (a synthetic view) and
//! `demo` (both, on a map shipped in the binary). The networked peer
//! arrives with the classroom-system issue.
//!
//! # Layout
//!
//! * [`files`]: images, environment maps, view metadata and outputs (atomic writes).
//! * [`unwrap`]: sample, store and compose views into one map; the report.
//! * [`render`]: synthetic views written as files.
//! * [`demo`]: the newcomer's first run.
//! * [`net`]: the networked peer (library API [`net::Peer`]), discovery and trust.
//! * [`recording`]: recordings (manifest and frames), and synthetic ones.
//! * [`scene`]: `unwrap --scene`: compute only what a scene needs.
//! * [`replay`]: `gleam-peer run`, a networked peer replaying a recording.
//! * [`InstantClock`]: the monotonic clock handed to gleam-core for stage times.

pub mod demo;
pub mod files;
pub mod net;
pub mod recording;
pub mod render;
pub mod replay;
pub mod scene;
pub mod unwrap;

use std::time::Instant;

/// A monotonic clock for gleam-core's stage timing.
#[derive(Debug, Clone, Copy)]
pub struct InstantClock {
    /// The origin of [`gleam_core::clock::Clock::now_s`].
    origin: Instant,
}

impl InstantClock {
    /// A clock starting now.
    #[must_use]
    pub fn new() -> InstantClock {
        InstantClock { origin: Instant::now() }
    }
}

impl Default for InstantClock {
    fn default() -> Self {
        InstantClock::new()
    }
}

impl gleam_core::clock::Clock for InstantClock {
    fn now_s(&mut self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }
}

/// The default environment map shipped in the binary (CC0, Poly Haven via
/// `@pmndrs/assets`; licence in `gleam-peer/assets/LICENSE-CC0-1.0.txt`).
pub const DEFAULT_ENV_EXR: &[u8] = include_bytes!("../assets/default-env.exr");
/// The name of the default map in messages.
pub const DEFAULT_ENV_NAME: &str = "default-env.exr (embedded)";
