//! Policies: the paper's Table 1 configurations as named presets, plus
//! custom values, validated.
//!
//! | preset | samples per list | age (ms) | face res |
//! |---|---|---|---|
//! | SV  | 4000 | 200  | 128 |
//! | MV1 | 2000 | 1500 | 128 |
//! | MV2 | 500  | 1500 | 128 |
//! | MV3 | 2000 | 300  | 128 |
//! | MV4 | 500  | 300  | 128 |
//! | MV5 | 2000 | 200  | 64  |

use crate::compose::{Blend, ComposeParams, FillMode, MAX_FACE_RES};
use crate::deblur::{DEFAULT_BOXES, MAX_BOXES};
use crate::declip::ClipMode;
use crate::reliability::Reliability;
use crate::sampling::{SampleOrder, SamplingOptions, SourceId};
use crate::store::StoreConfig;
use serde::{Deserialize, Serialize};

/// Everything that sets an estimate's quality factors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Policy {
    /// Samples taken from each frame (one "list").
    pub samples_per_list: usize,
    /// Samples older than this are dropped, milliseconds.
    pub max_age_ms: i64,
    /// Cubemap face resolution, texels.
    pub face_res: usize,
    /// IDW neighbourhood radius, texels.
    pub radius: f32,
    /// Sharpness exponent of the sample weights
    /// ([`ComposeParams::sharpness`]); 0 for the paper's weights.
    pub sharpness: f32,
    /// Reliability model.
    pub reliability: Reliability,
    /// Sample order under the budget.
    pub order: SampleOrder,
    /// The store holds at most this many samples.
    pub capacity: usize,
    /// How often a peer recomposes, milliseconds.
    pub update_interval_ms: u64,
    /// How the fast composer fills the texels no sample reached.
    #[serde(default)]
    pub fill: FillMode,
    /// How the samples reaching a texel are averaged.
    #[serde(default)]
    pub blend: Blend,
    /// What a clipped pixel's value stands for ([`crate::declip`]).
    #[serde(default)]
    pub clip: ClipMode,
    /// Pixel boxes of blur undone before sampling ([`crate::deblur`]; 0:
    /// none).
    #[serde(default = "default_deblur")]
    pub deblur: f32,
    /// The fast composer's radius where at most one source reaches a
    /// texel, the policy's `radius` elsewhere, with the irradiance of the
    /// composition at `radius` (of the blend of each source's own
    /// composition with two or more: [`crate::compose::detail`]); `None` (the
    /// presets'): `radius` everywhere. `unwrap`'s and `demo`'s still views
    /// take 1, at any budget (docs/results.md). [`crate::estimate::Estimator::estimate`]
    /// with the fast composer takes it; the reference composer (the paper's
    /// algorithm) and the batch-by-batch estimate of a peer's stream do not
    /// (`gleam-peer` refuses it there).
    #[serde(default)]
    pub detail_radius: Option<f32>,
    /// The fast composer's blend where an estimate's samples come from two
    /// sources or more, for every composition of that estimate
    /// ([`crate::estimate::Estimator::estimate`]); `None` (the presets'):
    /// [`Policy::blend`] always. `unwrap`'s and `demo`'s still views take
    /// [`Blend::Log`]: where views overlap, their disagreements are what the
    /// linear mean spreads into dark texels (docs/results.md, "The log blend
    /// where views overlap"); one view keeps the linear mean, which the log
    /// blend did not better. The reference composer (the paper's
    /// algorithm) and the batch-by-batch estimate of a peer's stream do not
    /// take it.
    #[serde(default)]
    pub overlap_blend: Option<Blend>,
}

/// [`Policy::deblur`] when a policy's JSON leaves it out.
fn default_deblur() -> f32 {
    DEFAULT_BOXES
}

/// Why a policy was rejected.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PolicyError {
    /// No preset has that name.
    #[error("unknown policy `{0}`; the presets are SV, MV1, MV2, MV3, MV4, MV5")]
    UnknownPreset(String),
    /// A value is out of its range.
    #[error("policy field `{field}` = {value} is out of range ({range})")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The value given.
        value: String,
        /// The accepted range.
        range: &'static str,
    },
}

/// The preset names, in Table 1 order.
pub const PRESETS: [&str; 6] = ["SV", "MV1", "MV2", "MV3", "MV4", "MV5"];

/// The default neighbourhood radius, texels.
pub const DEFAULT_RADIUS: f32 = 2.0;

/// The default sharpness exponent (chosen by measured error, docs/results.md).
pub const DEFAULT_SHARPNESS: f32 = 2.0;

impl Policy {
    /// A policy with the given Table 1 figures and defaults for the rest.
    #[must_use]
    pub fn custom(samples_per_list: usize, max_age_ms: i64, face_res: usize) -> Policy {
        Policy {
            samples_per_list,
            max_age_ms,
            face_res,
            radius: DEFAULT_RADIUS,
            sharpness: DEFAULT_SHARPNESS,
            reliability: Reliability::default(),
            order: SampleOrder::default(),
            capacity: 1 << 20,
            update_interval_ms: 33,
            fill: FillMode::default(),
            blend: Blend::default(),
            clip: ClipMode::default(),
            deblur: DEFAULT_BOXES,
            detail_radius: None,
            overlap_blend: None,
        }
    }

    /// The sampling options of a frame from `source` under this policy.
    #[must_use]
    pub fn sampling(&self, source: SourceId) -> SamplingOptions {
        SamplingOptions {
            budget: self.samples_per_list,
            order: self.order,
            reliability: self.reliability,
            source,
            clip: self.clip,
            deblur: self.deblur,
        }
    }

    /// The named preset (case-insensitive).
    pub fn preset(name: &str) -> Result<Policy, PolicyError> {
        let (n, age, res) = match name.to_ascii_uppercase().as_str() {
            "SV" => (4000, 200, 128),
            "MV1" => (2000, 1500, 128),
            "MV2" => (500, 1500, 128),
            "MV3" => (2000, 300, 128),
            "MV4" => (500, 300, 128),
            "MV5" => (2000, 200, 64),
            _ => return Err(PolicyError::UnknownPreset(name.to_string())),
        };
        Ok(Policy::custom(n, age, res))
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), PolicyError> {
        fn range<T: std::fmt::Display>(ok: bool, field: &'static str, value: T, range: &'static str) -> Result<(), PolicyError> {
            if ok {
                Ok(())
            } else {
                Err(PolicyError::OutOfRange { field, value: value.to_string(), range })
            }
        }
        range((1..=10_000_000).contains(&self.samples_per_list), "samples_per_list", self.samples_per_list, "1 to 10 000 000")?;
        range((0..=86_400_000).contains(&self.max_age_ms), "max_age_ms", self.max_age_ms, "0 to 86 400 000 (a day)")?;
        range((1..=MAX_FACE_RES).contains(&self.face_res), "face_res", self.face_res, "1 to 2048")?;
        range(self.radius >= 1.0 && self.radius <= 64.0, "radius", self.radius, "1 to 64 texels")?;
        range(self.sharpness >= 0.0 && self.sharpness <= 8.0, "sharpness", self.sharpness, "0 to 8")?;
        range((0.0..=MAX_BOXES).contains(&self.deblur), "deblur", self.deblur, "0 to 4 pixel boxes")?;
        if let Some(r) = self.detail_radius {
            range((1.0..=64.0).contains(&r), "detail_radius", r, "1 to 64 texels")?;
        }
        range((1..=100_000_000).contains(&self.capacity), "capacity", self.capacity, "1 to 100 000 000")?;
        range((1..=3_600_000).contains(&self.update_interval_ms), "update_interval_ms", self.update_interval_ms, "1 to 3 600 000")?;
        Ok(())
    }

    /// This policy with `blend` for every composition, where sources
    /// overlap too ([`Policy::overlap_blend`] none): what asking for a blend
    /// (`--blend`) means.
    #[must_use]
    pub fn with_blend(self, blend: Blend) -> Policy {
        Policy { blend, overlap_blend: None, ..self }
    }

    /// The composition parameters.
    #[must_use]
    pub fn compose_params(&self) -> ComposeParams {
        ComposeParams { face_res: self.face_res, radius: self.radius, sharpness: self.sharpness, fill: self.fill, blend: self.blend }
    }

    /// The store limits.
    #[must_use]
    pub fn store_config(&self) -> StoreConfig {
        StoreConfig { max_age_ms: self.max_age_ms, capacity: self.capacity }
    }
}
