//! Reliability scores of radiance samples.
//!
//! `dev` is the angle between the camera ray and the incoming-light direction
//! (`dev = 2 theta`, `theta` the incidence angle on the ball): 0 at the
//! centre of the ball's image, approaching pi at its rim.

use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

/// The smallest weight any model gives: a sample alone must still count.
pub const MIN_RELIABILITY: f32 = 1e-6;

/// How a sample's deviation becomes its weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Reliability {
    /// The paper's `r = 2 pi / dev`. Singular at the ball's centre: `dev` is
    /// clamped below at `dev_floor` (half a pixel from the centre, see
    /// [`crate::sampling::deviation_floor`]), so `r <= 2 pi / dev_floor`.
    /// It falls only to 2 at the rim, which is where the direction is least
    /// certain.
    Paper,
    /// From how far a small pose error moves the reflected direction. An
    /// error `delta` in where the ball is (relative to the camera ray) moves
    /// the hit point by `delta / cos theta` along the surface, turns the
    /// normal by `delta / (R cos theta)` and the reflected direction by twice
    /// that: `sigma_dir = 2 sigma / (R cos theta)`. The inverse-variance
    /// weight, normalised to 1 at the centre, is
    /// `r = cos² theta = cos²(dev / 2)`, clamped below at [`MIN_RELIABILITY`].
    #[default]
    PoseSensitivity,
    /// Every sample weighs 1 (for comparison).
    Uniform,
}

impl Reliability {
    /// The weight of a sample with deviation `dev` (radians, in `[0, pi]`);
    /// `dev_floor` is the deviation of half a pixel from the ball's centre.
    /// Always finite and at least [`MIN_RELIABILITY`] for finite input;
    /// non-finite `dev` is treated as the rim (`pi`).
    #[must_use]
    pub fn score(self, dev: f32, dev_floor: f32) -> f32 {
        let dev = if dev.is_finite() { dev.clamp(0.0, PI) } else { PI };
        match self {
            Reliability::Paper => {
                let floor = if dev_floor.is_finite() { dev_floor.clamp(1e-6, PI) } else { 1e-6 };
                2.0 * PI / dev.max(floor)
            }
            Reliability::PoseSensitivity => {
                let c = (dev * 0.5).cos();
                (c * c).max(MIN_RELIABILITY)
            }
            Reliability::Uniform => 1.0,
        }
    }

    /// All models, for comparisons.
    pub const ALL: [Reliability; 3] = [Reliability::Paper, Reliability::PoseSensitivity, Reliability::Uniform];

    /// The name used on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Reliability::Paper => "paper",
            Reliability::PoseSensitivity => "pose-sensitivity",
            Reliability::Uniform => "uniform",
        }
    }
}
