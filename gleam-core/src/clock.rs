//! Stage timing without reading a clock: the caller passes one in.
//!
//! `gleam-core` is sans-IO, so it never reads the time itself. Functions that
//! report how long their stages took take a `&mut dyn Clock`; drivers pass a
//! monotonic clock, tests pass [`NoClock`] or a fake.

use serde::Serialize;

/// A monotonic clock read by the caller's code on the core's behalf.
pub trait Clock {
    /// Seconds since an arbitrary fixed origin; never decreasing.
    fn now_s(&mut self) -> f64;
}

/// A clock that always reads 0: stage times come out as 0.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoClock;

impl Clock for NoClock {
    fn now_s(&mut self) -> f64 {
        0.0
    }
}

/// Time of each composition stage, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// Projecting and splatting the samples (IDW accumulation).
    pub splat_ms: f64,
    /// Dividing the sums into texel values (0 where a composer resolves
    /// while it splats, as the fast composer does from scratch: then
    /// `splat_ms` covers both).
    pub resolve_ms: f64,
    /// Filling the texels no sample reached.
    pub fill_ms: f64,
    /// Spherical-harmonic projection.
    pub sh_ms: f64,
    /// Dominant-light extraction.
    pub light_ms: f64,
}

impl StageTimes {
    /// Sum of the composition stages (splat, resolve, fill).
    #[must_use]
    pub fn compose_ms(&self) -> f64 {
        self.splat_ms + self.resolve_ms + self.fill_ms
    }
}

/// Records the time between successive calls.
pub(crate) struct Lap<'a> {
    clock: &'a mut dyn Clock,
    last: f64,
}

impl<'a> Lap<'a> {
    pub(crate) fn start(clock: &'a mut dyn Clock) -> Lap<'a> {
        let last = clock.now_s();
        Lap { clock, last }
    }

    /// Milliseconds since the previous lap (or the start).
    pub(crate) fn lap_ms(&mut self) -> f64 {
        let t = self.clock.now_s();
        let d = (t - self.last) * 1e3;
        self.last = t;
        d.max(0.0)
    }
}
