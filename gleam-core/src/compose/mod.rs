//! Cubemap composition: sparse radiance samples to a full cubemap.
//!
//! Both composers implement the paper's estimator (section 3.3): for texel
//! `x`, `u(x) = sum_i w_i(x) u_i / sum_i w_i(x)` over the samples within a
//! neighbourhood radius `rho`, with `w_i(x) = r_i s_i / d(x, x_i)`, `r_i` the
//! sample's reliability, `s_i` its sharpness weight ([`sharpness_weight`];
//! 1 in the paper) and `d` the Manhattan distance in texel units; where
//! `d = 0` for some samples (an exact hit, `d < EXACT_HIT` here) the texel takes
//! their reliability-weighted mean alone. Texels no sample reached are then
//! filled.
//!
//! The distance is measured between points on the cube surface:
//! `d(x, x_i) = (R / 2) |c(x) - c(x_i)|_1`, with `c(v) = v / max_k |v_k|`.
//! On one face this is exactly the Manhattan distance in texel units; across
//! an edge it equals the Manhattan distance on the cube unfolded about that
//! edge, so a seam-aware composer uses the same metric everywhere.
//!
//! * [`reference::ReferenceComposer`]: the paper's algorithm written plainly
//!   (each sample splats on its own face only; nearest-sample fill by a
//!   search over all samples per empty texel). The baseline.
//! * [`fast::FastComposer`]: the same estimator, engineered: seam-aware
//!   splatting, f64 accumulation, hole filling in time linear in the
//!   texels by a pyramid of nearest seeds (pulled up, pushed down; at the
//!   finest level a hole beside reached texels takes the nearest of them:
//!   [`FillMode`]), or by the reference's rule exactly through buckets of
//!   samples ([`FillMode::Exact`], `nearest`), and optionally a pass that
//!   gives each hole the geometric mean round it, its light kept in the
//!   brighter texels ([`FillMode::Geometric`], [`geometric`]).
//! * [`detail`]: above a composer, for still views: the fast composer at
//!   the policy's radius where views overlap and at a smaller one where a
//!   single view reaches, with the irradiance of the former.
//!
//! How many threads make [`fast::FastComposer`] fastest on a machine is
//! measured, not assumed: [`plan::plan_threads`].
//!
//! Either averages radiance ([`Blend::Linear`], the paper's) or log radiance
//! with the energy restored per block ([`Blend::Log`], [`blend`]).
//!
//! Both first leave out the clipped samples that an unclipped sample within
//! reach reads at or above ([`bound`]; none for views of one exposure),
//! and count them ([`Composition::clipped_left_out`]).

pub mod blend;
pub mod bound;
pub mod detail;
pub mod fast;
pub mod geometric;
mod nearest;
pub mod plan;
pub mod reference;

use crate::clock::{Clock, StageTimes};
use crate::cubemap::{try_dir_to_face_point, Cubemap, Face};
use crate::sampling::Sample;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Below this distance (texel units) a sample is an exact hit.
pub const EXACT_HIT: f32 = 1e-6;

/// The largest face resolution accepted.
pub const MAX_FACE_RES: usize = 2048;

/// Composition parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComposeParams {
    /// Face resolution in texels.
    pub face_res: usize,
    /// Neighbourhood radius `rho`, texel units (Manhattan). At least 1, so
    /// that every sample reaches at least one texel centre.
    pub radius: f32,
    /// `gamma` of the sharpness weight ([`sharpness_weight`]): each sample's
    /// weight is `r_i (Omega_texel / Omega_i)^gamma / d`. 0 for the paper's
    /// `r_i / d`.
    pub sharpness: f32,
    /// How the fast composer fills the texels no sample reached (the
    /// reference always searches every sample).
    pub fill: FillMode,
    /// How the samples reaching a texel are averaged (both composers).
    pub blend: Blend,
}

/// How the samples reaching a texel are averaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Blend {
    /// The paper's weighted mean of radiance.
    #[default]
    Linear,
    /// The weighted mean of log radiance, each block of texels scaled to the
    /// linear mean's energy there ([`blend`]): lower log error where views
    /// overlap, about the same SH error, about three times the composition
    /// time (docs/results.md).
    Log,
}

impl Blend {
    /// Every blend, the default first.
    pub const ALL: [Blend; 2] = [Blend::Linear, Blend::Log];

    /// Its command-line name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Blend::Linear => "linear",
            Blend::Log => "log",
        }
    }
}

/// The command-line names of `all`, comma-separated: what a refused name's
/// error lists (from the list itself, so a new variant cannot be missing).
fn names_of<T: Copy>(all: &[T], name: fn(T) -> &'static str) -> String {
    all.iter().map(|&t| name(t)).collect::<Vec<_>>().join(", ")
}

/// Why a blend's name was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BlendNameError {
    /// No blend has that name.
    #[error("no blend `{0}`; the blends are {names}", names = names_of(&Blend::ALL, Blend::name))]
    Unknown(String),
}

impl std::str::FromStr for Blend {
    type Err = BlendNameError;

    /// The blend of that name ([`Blend::name`]).
    fn from_str(name: &str) -> Result<Blend, BlendNameError> {
        Blend::ALL.into_iter().find(|b| b.name() == name).ok_or_else(|| BlendNameError::Unknown(name.to_string()))
    }
}

/// How [`fast::FastComposer`] fills the texels no sample reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FillMode {
    /// Each empty texel takes the nearest by angle of its four neighbours on
    /// its face that were reached, else the seed its pyramid of nearest
    /// seeds gives it (the fastest; a few percent higher log error than the
    /// reference's nearest-sample search in some configurations, lower in
    /// others, docs/results.md).
    #[default]
    Pyramid,
    /// As `Pyramid`, but an empty texel takes the reached texel of its face
    /// nearest within two texels (nearest on the face, then by angle): no
    /// more accurate than `Pyramid` on the shared maps' means, a lower
    /// largest excess over the reference, and slower (docs/results.md). (Faces of
    /// 8 texels or fewer have no pyramid: both modes search every reached
    /// texel there.)
    Local,
    /// Each empty texel takes exactly what the reference composer's search
    /// over all samples gives it (the nearest sample's radiance, ties
    /// averaged), found through a quadtree of sample buckets with angular
    /// bounds instead of a search per texel: the reference's accuracy, and
    /// slower than `Pyramid` (docs/results.md).
    Exact,
    /// As `Exact`, then each empty texel takes the geometric mean of the
    /// reached texels round it where that is darker, and the light it gives
    /// up goes to the brighter of them ([`geometric`]): the energy of
    /// `Exact` (so the reference's SH error, up to the seam-aware splat),
    /// lower log error, and the slowest (a window of texels a hole).
    /// `unwrap`'s default for still views (docs/results.md).
    Geometric,
}

impl FillMode {
    /// The fill the composer runs first: [`FillMode::Exact`] for
    /// [`FillMode::Geometric`] (whose pass then runs on its output), else
    /// the mode itself. (Stop 29's pass ran on the pyramid: the nearest
    /// sample's energy, not the pyramid's, gave the lower SH and log error
    /// on every view count, docs/results.md.)
    #[must_use]
    pub fn base(self) -> FillMode {
        match self {
            FillMode::Geometric => FillMode::Exact,
            m => m,
        }
    }

    /// Every fill, the default first.
    pub const ALL: [FillMode; 4] = [FillMode::Pyramid, FillMode::Local, FillMode::Exact, FillMode::Geometric];

    /// Its command-line name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            FillMode::Pyramid => "pyramid",
            FillMode::Local => "local",
            FillMode::Exact => "exact",
            FillMode::Geometric => "geometric",
        }
    }
}

/// Why a fill's name was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FillNameError {
    /// No fill has that name.
    #[error("no fill `{0}`; the fills are {names}", names = names_of(&FillMode::ALL, FillMode::name))]
    Unknown(String),
}

impl std::str::FromStr for FillMode {
    type Err = FillNameError;

    /// The fill of that name ([`FillMode::name`]).
    fn from_str(name: &str) -> Result<FillMode, FillNameError> {
        FillMode::ALL.into_iter().find(|f| f.name() == name).ok_or_else(|| FillNameError::Unknown(name.to_string()))
    }
}

/// The weight factor of a sample for its sharpness:
/// `(Omega_texel / Omega_i)^gamma`, with `Omega_i` the sample's footprint,
/// `Omega_texel = (2 / R)²` the solid angle of a face-centre texel and
/// `gamma` = [`ComposeParams::sharpness`]. A sample is the mean radiance over
/// its footprint, so where views overlap the one that resolved the
/// environment more finely (closer, or nearer the ball's centre in a
/// larger image) should count more. `gamma = 0` is the paper's weighting.
#[must_use]
pub fn sharpness_weight(s: &Sample, res: usize, params: &ComposeParams) -> f32 {
    if params.sharpness == 0.0 {
        return 1.0;
    }
    let texel = 4.0 / (res as f32 * res as f32);
    let x = texel / s.footprint_sr;
    let w = if params.sharpness == 2.0 { x * x } else { x.powf(params.sharpness) };
    w.clamp(1e-30, 1e30)
}

/// Which composer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ComposerKind {
    /// The paper's algorithm, plainly.
    Reference,
    /// The engineered composer.
    #[default]
    Fast,
}

impl ComposerKind {
    /// A new composer of this kind.
    #[must_use]
    pub fn build(self) -> Box<dyn Composer + Send> {
        match self {
            ComposerKind::Reference => Box::new(reference::ReferenceComposer::default()),
            ComposerKind::Fast => Box::new(fast::FastComposer::default()),
        }
    }

    /// Its command-line name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            ComposerKind::Reference => "reference",
            ComposerKind::Fast => "fast",
        }
    }
}

/// A composed cubemap.
#[derive(Debug, Clone, PartialEq)]
pub struct Composition {
    /// The cubemap, every texel finite and non-negative.
    pub cubemap: Cubemap,
    /// Whether each texel was reached by a sample (before filling).
    pub reached: Vec<bool>,
    /// Solid-angle fraction of the sphere reached by samples, `[0, 1]`.
    pub coverage: f32,
    /// Stage times (splat, resolve, fill).
    pub times: StageTimes,
    /// Clipped samples left out because an unclipped sample within reach
    /// read at or above them ([`bound`]: views of different exposure).
    pub clipped_left_out: usize,
}

/// Why composition failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ComposeError {
    /// There were no samples to compose.
    #[error("no samples to compose")]
    NoSamples,
    /// The face resolution is out of range.
    #[error("face resolution {0} is out of range (1 to {MAX_FACE_RES})")]
    FaceRes(usize),
    /// The neighbourhood radius is out of range.
    #[error("neighbourhood radius {0} is out of range (1 to 64 texels)")]
    Radius(f32),
    /// The sharpness exponent is out of range.
    #[error("sharpness {0} is out of range (0 to 8)")]
    Sharpness(f32),
}

impl Default for Composition {
    /// [`Composition::empty`].
    fn default() -> Composition {
        Composition::empty()
    }
}

impl Composition {
    /// An empty composition, to be filled by [`Composer::compose_into`].
    #[must_use]
    pub fn empty() -> Composition {
        Composition {
            cubemap: Cubemap { res: 0, texels: Vec::new() },
            reached: Vec::new(),
            coverage: 0.0,
            times: StageTimes::default(),
            clipped_left_out: 0,
        }
    }
}

/// Composes samples into a cubemap.
pub trait Composer {
    /// Composes `samples` into `out` as given, without the bound rule
    /// ([`bound`]: for samples it has already been applied to), reusing
    /// `out`'s buffers; otherwise as [`Composer::compose_into`], and
    /// `out.clipped_left_out` is 0.
    fn compose_as_given(
        &mut self,
        samples: &[Sample],
        params: &ComposeParams,
        clock: &mut dyn Clock,
        out: &mut Composition,
    ) -> Result<(), ComposeError>;

    /// Composes `samples` into `out`, reusing its buffers (a render loop's
    /// steady state allocates nothing): first the bound rule leaves out the
    /// clipped samples that unclipped readings within reach bound
    /// ([`bound`], counted in `out.clipped_left_out`), then
    /// [`Composer::compose_as_given`]. Every sample must satisfy
    /// [`crate::store::sample_is_valid`]; invalid ones are skipped. On error
    /// `out` is unchanged.
    fn compose_into(
        &mut self,
        samples: &[Sample],
        params: &ComposeParams,
        clock: &mut dyn Clock,
        out: &mut Composition,
    ) -> Result<(), ComposeError> {
        let (kept, left_out) = bound::apply(samples, params.face_res, params.radius);
        self.compose_as_given(&kept, params, clock, out)?;
        out.clipped_left_out = left_out;
        Ok(())
    }

    /// Composes `samples` into a new composition.
    fn compose(&mut self, samples: &[Sample], params: &ComposeParams, clock: &mut dyn Clock) -> Result<Composition, ComposeError> {
        let mut out = Composition::empty();
        self.compose_into(samples, params, clock, &mut out)?;
        Ok(out)
    }
}

pub(crate) fn check(samples: &[Sample], params: &ComposeParams) -> Result<(), ComposeError> {
    check_params(params)?;
    if samples.is_empty() {
        return Err(ComposeError::NoSamples);
    }
    Ok(())
}

/// The parameter checks of [`check`].
pub(crate) fn check_params(params: &ComposeParams) -> Result<(), ComposeError> {
    if params.face_res == 0 || params.face_res > MAX_FACE_RES {
        return Err(ComposeError::FaceRes(params.face_res));
    }
    if !(params.radius >= 1.0 && params.radius <= 64.0) {
        return Err(ComposeError::Radius(params.radius));
    }
    if !(params.sharpness >= 0.0 && params.sharpness <= 8.0) {
        return Err(ComposeError::Sharpness(params.sharpness));
    }
    Ok(())
}

/// A sample placed on the cube: its face, its position in texel units on
/// that face (texel `(i, j)` centred at `(i + 0.5, j + 0.5)`) and its
/// cube-surface point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Placed {
    pub face: Face,
    pub px: f32,
    pub py: f32,
    pub cube: Vec3,
}

#[inline]
pub(crate) fn place(dir: Vec3, res: usize) -> Option<Placed> {
    let (face, sc, tc, cube) = try_dir_to_face_point(dir)?;
    let r = res as f32;
    Some(Placed { face, px: (sc + 1.0) * 0.5 * r, py: (tc + 1.0) * 0.5 * r, cube })
}

/// `floor(x)`, exactly, for finite `|x| < 2^31`, without a libm call:
/// truncation, one less where that rounded up. (Both composers had
/// `(x + 4096) as int - 4096`, which rounds `x` to 2^-11 first: within
/// 0.0005 below an integer it gave that integer, so texels up to 0.0005
/// texel beyond the radius were reached.)
#[inline]
pub(crate) fn floor_exact(x: f32) -> i32 {
    let t = x as i32;
    t - i32::from(t as f32 > x)
}

/// Texels of one face within Manhattan distance `radius` of `(px, py)`:
/// calls `f(i, j, d)` for each.
#[inline]
pub(crate) fn for_window(px: f32, py: f32, radius: f32, res: usize, mut f: impl FnMut(usize, usize, f32)) {
    // Exact bounds, so the inner loop needs no test: texel i of a row at
    // vertical distance dy is inside when |i + 0.5 - px| <= radius - dy, that
    // is ceil(px - 0.5 - rest) <= i <= floor(px - 0.5 + rest) (inputs lie
    // within a face plus 64 texels).
    let fl = |x: f32| i64::from(floor_exact(x));
    let ce = |x: f32| -fl(-x);
    let r = res as i64;
    let j0 = ce(py - 0.5 - radius).max(0);
    let j1 = fl(py - 0.5 + radius).min(r - 1);
    for j in j0..=j1 {
        let dy = (j as f32 + 0.5 - py).abs();
        let rest = radius - dy;
        if rest < 0.0 {
            continue;
        }
        let i0 = ce(px - 0.5 - rest).max(0);
        let i1 = fl(px - 0.5 + rest).min(r - 1);
        for i in i0..=i1 {
            let d = (i as f32 + 0.5 - px).abs() + dy;
            f(i as usize, j as usize, d);
        }
    }
}

/// Solid-angle fraction of the reached texels.
pub(crate) fn coverage(reached: &[bool], res: usize, solid_angle: &[f32]) -> f32 {
    let n = res * res;
    let mut sum = 0.0f64;
    for (k, &r) in reached.iter().enumerate() {
        if r {
            sum += f64::from(solid_angle[k % n]);
        }
    }
    (sum / (4.0 * std::f64::consts::PI)) as f32
}
