//! Scene-driven estimation: compute only what the virtual scene can show.
//!
//! Matte objects hide the resolution of the lighting, mirror-like ones
//! reveal it, and dynamic rooms need freshness more than detail (the
//! paper's section 4). A [`Scene`] says what the AR scene holds; [`Plan::for_scene`]
//! derives the outputs, the policy and what is left out, with a reason for
//! each omission; [`Planner`] runs the plan and skips the rest.
//!
//! Rules (the thresholds are this module's constants):
//! * A material with roughness ≥ [`MATTE_ROUGHNESS`] is matte: its specular
//!   lobe is as wide as the order-2 SH resolve, so SH irradiance is enough.
//!   A scene of only matte materials gets **SH only**, fitted from the
//!   samples directly by footprint quadrature ([`FootprintFitter`]): no
//!   cubemap is composed. Its samples are pooled
//!   ([`crate::sampling::SampleOrder::Pooled`]): every ball pixel's light
//!   is in some sample. (The Voronoi fit [`ShFitter`] and the least-squares
//!   fit [`fit_sh_from_samples`] are kept for comparison: both had higher
//!   error, docs/results.md.)
//! * Otherwise the cubemap's face resolution is twice what the smoothest
//!   material's lobe needs ([`SOURCE_OVERSAMPLE`] times
//!   [`crate::prefilter::face_res_for_roughness`], at most 128; 128 for a
//!   mirror): the prefiltered levels are made from it.
//! * Prefiltered GGX levels are made only for roughness values inside the
//!   scene's glossy ranges (between [`MIRROR_ROUGHNESS`] and the matte
//!   threshold), every 0.1; a mirror reads the cubemap itself.
//! * SH are computed when some material has a diffuse part (metalness < 1)
//!   or is matte; the dominant light only when the scene asks for it.
//! * Dynamic rooms get the paper's fresh policy (200 ms age, 33 ms updates);
//!   static rooms a long memory (1500 ms, 100 ms updates). The budget per
//!   list follows the finest output: 500 samples for SH only (at most
//!   [`SH_ONLY_CAPACITY`] held, the newest [`SH_ONLY_LISTS_PER_SOURCE`]
//!   lists of each source fitted), 2000 for glossy, 4000 for a mirror seen by
//!   one device (2000 with more).

use crate::clock::{Clock, Lap};
use crate::compose::{ComposeError, Composer, ComposerKind};
use crate::cubemap::{CubeGeometry, Cubemap};
use crate::light::{dominant_light_cube, DominantLight};
use crate::policy::Policy;
use crate::prefilter::{face_res_for_roughness, mip_chain, prefilter_level};
use crate::sampling::Sample;
use crate::sh::{basis, Sh9};
use crate::sphere::CubeView;
use crate::store::sample_is_valid;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Roughness from which a material counts as matte.
pub const MATTE_ROUGHNESS: f32 = 0.6;
/// Roughness below which a material is a mirror (reads the cubemap directly).
pub const MIRROR_ROUGHNESS: f32 = 0.05;
/// Samples an SH-only plan keeps (the store's capacity).
pub const SH_ONLY_CAPACITY: usize = 4000;
/// Lists (frames) of each source an SH-only plan fits: its newest and the
/// one before. Measured (docs/results.md, scene-driven estimation): with one
/// or two devices the store's 4000 samples are 4 to 8 frames of each, and
/// fitting them all made the plan only 4.7× to 8.2× faster than full
/// composition.
pub const SH_ONLY_LISTS_PER_SOURCE: usize = 2;
/// How many times the resolution its smoothest lobe needs
/// ([`face_res_for_roughness`]) the cubemap of a glossy scene gets: the
/// source of the prefiltered levels. Measured (docs/results.md, mixed scene,
/// roughness 0.3, 4 maps × 8 arrangements): from a 32 px source (1×) the
/// level's log error was 6 to 15 % above prefiltering a 128 px map on three
/// maps; from 64 px (2×) it was below it on all four, at the same time per
/// update (the GGX levels dominate).
pub const SOURCE_OVERSAMPLE: usize = 2;
/// Importance samples a texel of a prefiltered level.
pub const PREFILTER_SAMPLES: u32 = 256;

/// A roughness or metalness: one value or a `[min, max]` range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Range {
    /// One value.
    Value(f32),
    /// From, to.
    Span([f32; 2]),
}

impl Range {
    /// (min, max).
    #[must_use]
    pub fn bounds(self) -> (f32, f32) {
        match self {
            Range::Value(v) => (v, v),
            Range::Span([a, b]) => (a.min(b), a.max(b)),
        }
    }
}

/// A material of the virtual scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// For messages.
    pub name: String,
    /// Perceptual roughness, 0 (mirror) to 1.
    pub roughness: Range,
    /// 0 (dielectric) to 1 (metal).
    #[serde(default = "zero")]
    pub metalness: Range,
}

fn zero() -> Range {
    Range::Value(0.0)
}

/// Whether the room's lighting changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Lighting {
    /// Lights stay as they are.
    Static,
    /// People move, lights switch.
    Dynamic,
}

/// The scene file (JSON), also the library type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The materials in the virtual scene (at least one).
    pub materials: Vec<Material>,
    /// Static or dynamic lighting.
    pub lighting: Lighting,
    /// Devices expected in the room.
    #[serde(default = "one")]
    pub devices: usize,
    /// Whether the renderer wants a dominant light (for shadows).
    #[serde(default)]
    pub dominant_light: bool,
}

fn one() -> usize {
    1
}

/// Why a scene is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// Not JSON of the scene format.
    #[error("scene: {0}")]
    Json(String),
    /// A field out of its range.
    #[error("scene: {field}: {detail}")]
    Field {
        /// The field, e.g. `materials[1].roughness`.
        field: String,
        /// What is wrong.
        detail: String,
    },
}

impl Scene {
    /// Parses and checks a scene file's text.
    pub fn from_json(text: &str) -> Result<Scene, SceneError> {
        let s: Scene = serde_json::from_str(text).map_err(|e| SceneError::Json(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    /// Checks every range.
    pub fn validate(&self) -> Result<(), SceneError> {
        let bad = |field: String, detail: &str| Err(SceneError::Field { field, detail: detail.into() });
        if self.materials.is_empty() {
            return bad("materials".into(), "at least one material");
        }
        for (i, m) in self.materials.iter().enumerate() {
            for (name, r) in [("roughness", m.roughness), ("metalness", m.metalness)] {
                let (a, b) = r.bounds();
                if !(a.is_finite() && b.is_finite() && (0.0..=1.0).contains(&a) && (0.0..=1.0).contains(&b)) {
                    return bad(format!("materials[{i}].{name}"), "must be within 0 to 1");
                }
            }
        }
        if !(1..=256).contains(&self.devices) {
            return bad("devices".into(), "must be 1 to 256");
        }
        Ok(())
    }
}

/// What to compute.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outputs {
    /// Spherical harmonics of irradiance.
    pub sh: bool,
    /// A cubemap at this face resolution (`None`: not composed).
    pub cubemap_res: Option<usize>,
    /// GGX-prefiltered levels: (roughness, face resolution).
    pub prefiltered: Vec<(f32, usize)>,
    /// A dominant light.
    pub dominant_light: bool,
}

/// A plan for a scene: the outputs, the policy, and what was left out.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    /// What to compute.
    pub outputs: Outputs,
    /// Sampling, age, resolution, update interval.
    pub policy: Policy,
    /// Each omission with its reason, for people.
    pub omitted: Vec<String>,
}

impl Plan {
    /// The plan for `scene` (which must be valid).
    #[must_use]
    pub fn for_scene(scene: &Scene) -> Plan {
        let smooth = scene.materials.iter().map(|m| m.roughness.bounds().0).fold(1.0f32, f32::min);
        let all_matte = smooth >= MATTE_ROUGHNESS;
        let diffuse = scene.materials.iter().any(|m| m.metalness.bounds().0 < 1.0 || m.roughness.bounds().1 >= MATTE_ROUGHNESS);
        let mut omitted = Vec::new();
        let cubemap_res = if all_matte {
            omitted.push(format!(
                "cubemap: every material is matte (roughness from {smooth:.2}, at least {MATTE_ROUGHNESS}); SH irradiance is fitted from the samples directly"
            ));
            None
        } else {
            let full_res = crate::compose::MAX_FACE_RES.min(128);
            let res = (SOURCE_OVERSAMPLE * face_res_for_roughness(smooth, full_res)).min(full_res);
            if res < 128 {
                omitted.push(format!(
                    "face resolution above {res}: the smoothest material (roughness {smooth:.2}) cannot show it (twice what its lobe needs)"
                ));
            }
            Some(res)
        };
        let mut levels: Vec<f32> = Vec::new();
        if let Some(res) = cubemap_res {
            for m in &scene.materials {
                let (a, b) = m.roughness.bounds();
                let (lo, hi) = (a.max(MIRROR_ROUGHNESS), b.min(MATTE_ROUGHNESS));
                if lo > hi {
                    continue;
                }
                let mut r = (lo * 10.0).ceil() / 10.0;
                if r > hi {
                    r = (lo + hi) * 0.5;
                }
                let mut added = false;
                while r <= hi + 1e-6 {
                    levels.push((r * 100.0).round() / 100.0);
                    added = true;
                    r += 0.1;
                }
                if !added {
                    levels.push(((lo + hi) * 50.0).round() / 100.0);
                }
            }
            levels.sort_by(f32::total_cmp);
            levels.dedup();
            if levels.is_empty() {
                omitted.push("prefiltered levels: no glossy material (only mirrors and matte ones)".into());
            } else {
                omitted.push(format!("prefiltered levels at other roughness than the scene's {levels:?}"));
            }
            let _ = res;
        } else {
            omitted.push("prefiltered levels: no cubemap to prefilter".into());
        }
        // A prefiltered level is smooth at the scale of its lobe: half the
        // resolution its roughness needs for the source is enough for it.
        let prefiltered = levels
            .iter()
            .map(|&r| (r, (face_res_for_roughness(r, cubemap_res.unwrap_or(8)) / 2).clamp(8, cubemap_res.unwrap_or(8).max(8))))
            .collect();
        if !diffuse {
            omitted.push("spherical harmonics: every material is a smooth metal (no diffuse part)".into());
        }
        if !scene.dominant_light {
            omitted.push("dominant light: the scene does not ask for one".into());
        }
        let dynamic = scene.lighting == Lighting::Dynamic;
        let samples = if all_matte {
            500
        } else if smooth < MIRROR_ROUGHNESS {
            if scene.devices == 1 {
                4000
            } else {
                2000
            }
        } else {
            2000
        };
        let mut policy = Policy::custom(samples, if dynamic { 200 } else { 1500 }, cubemap_res.unwrap_or(8));
        policy.update_interval_ms = if dynamic { 33 } else { 100 };
        if all_matte {
            // Nine coefficients are fitted well by a few thousand samples;
            // more only cost time. The store keeps the newest.
            policy.capacity = SH_ONLY_CAPACITY;
            // Irradiance needs every pixel's light, not each pixel's own
            // direction: pool the ball pixels not taken into the taken ones.
            policy.order = crate::sampling::SampleOrder::Pooled;
            // Undoing the blur sharpens detail no matte material shows
            // (measured, `gleam-sim scene-bench --only "all matte"`: SH
            // irradiance error 0.0057 with it, 0.0050 without).
            policy.deblur = 0.0;
            omitted.push("deblur: it sharpens detail that no matte material shows".into());
            omitted.push(format!(
                "point samples: each of the {samples} samples a frame pools the ball pixels nearest it (order pooled), so no pixel's light falls between samples"
            ));
            omitted.push(format!(
                "samples beyond the newest {SH_ONLY_CAPACITY}, and lists before each source's newest {SH_ONLY_LISTS_PER_SOURCE}: nine SH coefficients do not need them"
            ));
        }
        Plan {
            outputs: Outputs { sh: diffuse || all_matte, cubemap_res, prefiltered, dominant_light: scene.dominant_light },
            policy,
            omitted,
        }
    }
}

/// Face resolutions of the grids on which [`FootprintFitter`] finds what the
/// samples saw: every one from 2 to 8 (texels of 45° to 11°).
pub const FOOTPRINT_GRIDS: [usize; 7] = [2, 3, 4, 5, 6, 7, 8];

/// Face resolution of the texels the cells of [`FootprintFitter`]'s grids
/// are made of: a cell is the texels of this resolution whose centres fall
/// in it (so one lookup places a sample in every grid), its solid angle
/// and integrals theirs.
pub const FOOTPRINT_TEXELS: usize = 32;

/// The least [`FootprintFitter`]'s reliability density may be, as a
/// fraction of its mean: keeps a weight finite where the order-1 density
/// nears zero (about the last 18° around one view's antipode, which that
/// view barely sees).
pub const DENSITY_FLOOR: f64 = 0.05;

/// SH from the samples directly by footprint quadrature, without a
/// cubemap, the fit of SH-only plans:
///
/// `L_k ≈ Σ_i w_i L_i Y_k(d_i) + (1/G) Σ_g Σ_{c ∈ g unreached} a_g Ω_c L̄_{n(c)} Y_k(u_c)`, with
/// `w_i = f_i r_i / P(d_i)`, `P(d) = Σ_{k<4} p_k Y_k(d)`, `p = M⁻¹ R`,
/// `R_k = Σ_j f_j r_j Y_k(d_j)`, `M_jk = (1/G) Σ_g Σ_{c ∈ g reached} ∫_c Y_j Y_k` (j, k < 4).
///
/// * A sample `i` (direction `d_i`, radiance `L_i`) stands for its
///   footprint `f_i`, the solid angle its pixels saw. Pooled samples
///   ([`crate::sampling::SampleOrder::Pooled`]) tile what each view saw,
///   so each view alone is a quadrature of what it saw.
/// * Where views (or frames) overlap, each direction is shared by
///   reliability: a sample keeps the fraction `r_i / P(d_i)` of its
///   footprint, `P` the summed reliability of every list that sees `d_i`.
///   `P` is of order 1 in SH: exact for the default reliability,
///   `r = cos²(dev / 2) = (1 + d·c) / 2` for a view from direction `c`, and
///   for a uniform one; a smooth fit of any other. It is fitted to the
///   samples' `f r` over what they saw: `R_k` is the projection of `f r`,
///   which is zero where no sample is, so `P` solves `M p = R` with `M` the
///   Gram matrix of the order-1 basis over the reached cells (averaged over
///   the grids [`FOOTPRINT_GRIDS`]); with the whole sphere seen, `M = I` and
///   `p = R`. `P` is floored at [`DENSITY_FLOOR`] of its mean.
/// * So overlapping views count once and the more reliable one counts more,
///   without sharing out cells: a partition into cells weighs a cell's
///   samples by the cell's mean reliability, which leans each cell's light
///   towards where reliability is high (the fit this replaced, on cells of 2
///   to 8 px faces, had apartment's vertical band 1 % of `L00` too high,
///   docs/results.md).
///   A solve that fails (or gives `P` a mean that is not positive) falls
///   back to `p = R`.
/// * What no sample saw: on each grid `g`, the cells no sample direction
///   fell in take the mean radiance `L̄ = Σ w L / Σ w` of the nearest
///   reached cell (by the angle between centres `u`), as a nearest fill
///   would, spread so that they make up what the weights leave of the
///   sphere: `a_g = max(0, 4π − Σ_i w_i) / Σ_{c unreached} Ω_c`.
///
/// Measured on the ten shared maps, 8 arrangements of the devices each
/// (docs/results.md, scene-driven estimation): lower worst SH irradiance
/// error than composing a 128 px cubemap and projecting it, on every map.
/// Reuses its buffers.
#[derive(Debug, Default)]
pub struct FootprintFitter {
    /// One per resolution of [`FOOTPRINT_GRIDS`].
    grids: Vec<FootprintGrid>,
    /// Per texel of [`FOOTPRINT_TEXELS`]: its cell in each grid.
    cells: Vec<[u16; FOOTPRINT_GRIDS.len()]>,
    /// Per valid sample: its cell in each grid, what its weight is made of,
    /// and later its weighted light (the fill needs the cells' radiance).
    placed: Vec<Placed>,
}

/// A valid sample in [`FootprintFitter`].
#[derive(Debug, Clone, Copy)]
struct Placed {
    /// Its cell in each grid (at most 6 * 8 * 8).
    cells: [u16; FOOTPRINT_GRIDS.len()],
    /// `d_i`.
    dir: Vec3,
    /// `L_i`, then `w_i L_i` once weighed.
    light: Vec3,
    /// `f_i r_i`.
    footprint_reliability: f64,
}

/// One grid of [`FootprintFitter`].
#[derive(Debug)]
struct FootprintGrid {
    /// Solid angle `Ω_c` of each cell (the sum of its texels').
    solid_angle: Vec<f64>,
    /// Centre direction `u_c` of each cell (its texels' solid-angle-weighted
    /// mean direction).
    dirs: Vec<Vec3>,
    /// `∫_c Y_j Y_k` for j, k < 4 of each cell, over its texels.
    gram: Vec<[[f64; 4]; 4]>,
    /// Whether a sample fell in each cell, then `Σ w` of its samples.
    weight: Vec<f64>,
    /// `Σ w L`, per cell: summed only on a grid with an unreached cell (for
    /// its fill).
    radiance: Vec<glam::DVec3>,
}

/// The order-1 basis products `Y_j Y_k`, j, k < 4, at `d`.
fn order1_products(d: Vec3) -> [[f64; 4]; 4] {
    let y = basis(d).map(f64::from);
    std::array::from_fn(|j| std::array::from_fn(|k| y[j] * y[k]))
}

/// The Cholesky factor `L` of a symmetric positive definite `a = L Lᵀ`
/// (only its lower triangle is read), in f64; `None` when a pivot is at most
/// `min_pivot` (not positive definite, or too near singular to trust).
#[allow(clippy::needless_range_loop)] // index loops mirror the factorisation
fn cholesky<const N: usize>(a: &[[f64; N]; N], min_pivot: f64) -> Option<[[f64; N]; N]> {
    let mut l = [[0.0f64; N]; N];
    for i in 0..N {
        for j in 0..=i {
            let mut sum = a[i][j];
            for k in 0..j {
                sum -= l[i][k] * l[j][k];
            }
            if i == j {
                if sum.is_nan() || sum <= min_pivot {
                    return None;
                }
                l[i][i] = sum.sqrt();
            } else {
                l[i][j] = sum / l[j][j];
            }
        }
    }
    Some(l)
}

/// Solves `L Lᵀ x = b` given the factor `l` of [`cholesky`].
#[allow(clippy::needless_range_loop)] // index loops mirror the substitutions
fn cholesky_solve<const N: usize>(l: &[[f64; N]; N], b: &[f64; N]) -> [f64; N] {
    let mut y = [0.0f64; N];
    for i in 0..N {
        let mut sum = b[i];
        for k in 0..i {
            sum -= l[i][k] * y[k];
        }
        y[i] = sum / l[i][i];
    }
    let mut x = [0.0f64; N];
    for i in (0..N).rev() {
        let mut sum = y[i];
        for k in i + 1..N {
            sum -= l[k][i] * x[k];
        }
        x[i] = sum / l[i][i];
    }
    x
}

impl FootprintFitter {
    /// The grids of [`FOOTPRINT_GRIDS`] and each texel's cells.
    fn build(&mut self) {
        let t = FOOTPRINT_TEXELS;
        let texels = CubeGeometry::new(t);
        self.cells = vec![[0; FOOTPRINT_GRIDS.len()]; 6 * t * t];
        self.grids = FOOTPRINT_GRIDS
            .iter()
            .enumerate()
            .map(|(n, &res)| {
                let mut solid_angle = vec![0.0f64; 6 * res * res];
                let mut centroid = vec![glam::DVec3::ZERO; 6 * res * res];
                let mut gram = vec![[[0.0f64; 4]; 4]; 6 * res * res];
                for (k, cells) in self.cells.iter_mut().enumerate() {
                    let (f, j, i) = (k / (t * t), (k / t) % t, k % t);
                    // The cell holding the texel's centre.
                    let (ci, cj) = ((2 * i + 1) * res / (2 * t), (2 * j + 1) * res / (2 * t));
                    let c = (f * res + cj) * res + ci;
                    cells[n] = c as u16; // at most 6 * 8 * 8 cells
                    let o = f64::from(texels.solid_angle[k % (t * t)]);
                    solid_angle[c] += o;
                    centroid[c] += texels.dirs[k].as_dvec3() * o;
                    for (g, p) in gram[c].iter_mut().flatten().zip(order1_products(texels.dirs[k]).iter().flatten()) {
                        *g += p * o;
                    }
                }
                FootprintGrid {
                    solid_angle,
                    dirs: centroid.iter().map(|d| d.normalize_or_zero().as_vec3()).collect(),
                    gram,
                    weight: vec![0.0; 6 * res * res],
                    radiance: vec![glam::DVec3::ZERO; 6 * res * res],
                }
            })
            .collect();
    }
}

impl FootprintFitter {
    /// A fitter over [`FOOTPRINT_GRIDS`], with no buffers yet.
    #[must_use]
    pub fn new() -> FootprintFitter {
        FootprintFitter::default()
    }

    /// Nine SH coefficients of radiance from `samples`; invalid samples are
    /// skipped. `None` when no sample is valid.
    pub fn fit(&mut self, samples: &[Sample]) -> Option<Sh9> {
        if self.grids.is_empty() {
            self.build();
        }
        for g in &mut self.grids {
            g.weight.fill(0.0);
        }
        self.placed.clear();
        // Place the samples; the projection R of f r; the cells reached.
        let mut density = [0.0f64; 4];
        for s in samples.iter().filter(|s| sample_is_valid(s)) {
            let Some((f, sc, tc)) = crate::cubemap::try_dir_to_face(s.dir) else { continue };
            let (i, j) = crate::cubemap::face_texel(sc, tc, FOOTPRINT_TEXELS);
            let cells = self.cells[(f as usize * FOOTPRINT_TEXELS + j) * FOOTPRINT_TEXELS + i];
            for (g, &c) in self.grids.iter_mut().zip(&cells) {
                g.weight[usize::from(c)] = 1.0;
            }
            let footprint_reliability = f64::from(s.footprint_sr) * f64::from(s.reliability);
            for (r, y) in density.iter_mut().zip(basis(s.dir)) {
                *r += footprint_reliability * f64::from(y);
            }
            self.placed.push(Placed { cells, dir: s.dir, light: s.radiance, footprint_reliability });
        }
        if self.placed.is_empty() {
            return None;
        }
        // The order-1 density P over what was seen: M p = R.
        let per_grid = 1.0 / self.grids.len() as f64;
        let mut gram = [[0.0f64; 4]; 4];
        for g in &self.grids {
            for (w, cell) in g.weight.iter().zip(&g.gram) {
                if *w > 0.0 {
                    for (a, b) in gram.iter_mut().flatten().zip(cell.iter().flatten()) {
                        *a += b * per_grid;
                    }
                }
            }
        }
        // A solve that fails, or whose mean is not positive (an ill-posed fit
        // over very few cells), falls back to the projection, whose mean
        // R_00 Y_00 is positive (every valid sample has f r > 0).
        // A pivot at most 1e-9 of the largest diagonal: too near singular.
        let min_pivot = 1e-9 * (0..4).map(|j| gram[j][j]).fold(0.0, f64::max);
        let p = cholesky(&gram, min_pivot).map(|l| cholesky_solve(&l, &density)).filter(|p| p[0] > 0.0).unwrap_or(density);
        // The mean of P over the sphere is p_00 Y_00.
        let floor = DENSITY_FLOOR * p[0] * f64::from(basis(Vec3::Y)[0]);
        for g in &mut self.grids {
            g.weight.fill(0.0);
        }
        let mut acc = [glam::DVec3::ZERO; 9];
        let mut total = 0.0f64;
        // Summed in f32 lanes over blocks of 64 samples and the blocks in f64.
        for block in self.placed.chunks_mut(64) {
            let mut lanes = [glam::Vec4::ZERO; 9];
            for s in block {
                let y = basis(s.dir);
                let at: f64 = p.iter().zip(y).map(|(pk, yk)| pk * f64::from(yk)).sum();
                let w = s.footprint_reliability / at.max(floor);
                total += w;
                for (g, &c) in self.grids.iter_mut().zip(&s.cells) {
                    g.weight[usize::from(c)] += w;
                }
                s.light *= w as f32;
                let l = s.light.extend(0.0);
                for (a, yk) in lanes.iter_mut().zip(y) {
                    *a += l * yk;
                }
            }
            for (a, l) in acc.iter_mut().zip(lanes) {
                *a += l.truncate().as_dvec3();
            }
        }
        // What no sample saw: the unreached cells of each grid make up what
        // the weights leave of the sphere, at the nearest reached cell's
        // mean (the cells' radiance sums are needed only then).
        let unseen = (4.0 * std::f64::consts::PI - total).max(0.0);
        for (n, g) in self.grids.iter_mut().enumerate() {
            let empty: f64 = g.weight.iter().zip(&g.solid_angle).filter(|(w, _)| **w == 0.0).map(|(_, o)| o).sum();
            if empty == 0.0 || unseen == 0.0 {
                continue;
            }
            let scale = unseen / empty * per_grid;
            g.radiance.fill(glam::DVec3::ZERO);
            for s in &self.placed {
                g.radiance[usize::from(s.cells[n])] += s.light.as_dvec3();
            }
            for (c, &sum) in g.weight.iter().enumerate() {
                if sum > 0.0 {
                    continue;
                }
                let u = g.dirs[c];
                let mut best = (f32::NEG_INFINITY, usize::MAX);
                for (m, &wm) in g.weight.iter().enumerate() {
                    let cos = u.dot(g.dirs[m]);
                    if wm > 0.0 && cos > best.0 {
                        best = (cos, m);
                    }
                }
                let Some(&wn) = g.weight.get(best.1) else { continue };
                let l = g.radiance[best.1] / wn * (g.solid_angle[c] * scale);
                for (a, yk) in acc.iter_mut().zip(basis(u)) {
                    *a += l * f64::from(yk);
                }
            }
        }
        Some(Sh9 { coeffs: acc.map(|v| v.as_vec3()) })
    }
}

/// Face resolution of the direction grid on which [`ShFitter`] measures
/// each sample's Voronoi cell (1.9° texels).
pub const VORONOI_GRID_RES: usize = 48;

/// SH from the samples directly by Voronoi quadrature, without a cubemap:
///
/// `L_k ≈ Σ_b Ω_b L̄_b Y_k(c_b)`, over bins `b` of samples: the samples that
/// fall in one texel of a direction grid of [`VORONOI_GRID_RES`] (their
/// reliability-weighted mean radiance `L̄_b`). `Ω_b` is the solid angle of
/// the bin's Voronoi cell, the directions nearer to the bin's sample nearest
/// its texel centre than to any other bin's, and `c_b` the cell's
/// solid-angle-weighted centroid direction (the cell of a sample at the edge
/// of what the views saw reaches far beyond it: its radiance stands for the
/// whole cell, as the nearest fill of a composed map would). Cells are
/// measured on the grid: each grid texel goes to the bin the fast
/// composer's fill pyramid finds nearest (within about a texel of the
/// nearest). Reuses its buffers.
///
/// Measured on the ten shared maps, 8 arrangements of the devices each,
/// against composing a 128 px cubemap and projecting it (docs/results.md,
/// scene-driven estimation): the same mean worst SH irradiance error
/// (lower on 5 of 10 maps) from the same subset of pixels; with pooled
/// samples (their pixels' footprint-weighted direction) 0.0912, higher than
/// the first [`FootprintFitter`] (0.0748), which replaced it in plans. Kept
/// for comparison.
#[derive(Debug)]
pub struct ShFitter {
    /// Face resolution of the direction grid.
    grid_res: usize,
    /// Solid angle of texel `j * res + i` of any face of the grid.
    solid_angle: Vec<f32>,
    /// Nearest-bin search (and the grid's texel directions).
    grid: crate::compose::fast::NearestGrid,
    /// Per grid texel: its bin in `bins`, [`NO_BIN`] where no sample fell
    /// (all [`NO_BIN`] between calls).
    slot: Vec<u32>,
    /// The bins, in the order found (a few thousand: kept dense, so a call
    /// touches little memory).
    bins: Vec<Bin>,
}

/// The samples that fell in one grid texel, and the texel's Voronoi cell.
#[derive(Debug, Clone, Copy)]
struct Bin {
    /// The grid texel.
    texel: u32,
    /// Reliability-weighted radiance sum of its samples.
    sum: glam::DVec3,
    /// Their reliability sum.
    weight: f64,
    /// How near its seed, the sample nearest the texel's centre, is to that
    /// centre: minus the squared distance on the face plane.
    near: f32,
    /// The seed's direction.
    seed: Vec3,
    /// Solid angle of the cell.
    area: f64,
    /// Solid-angle-weighted direction sum of the cell.
    centroid: glam::DVec3,
}

/// No bin (in [`ShFitter::slot`]).
const NO_BIN: u32 = u32::MAX;

impl Default for ShFitter {
    fn default() -> ShFitter {
        ShFitter::with_grid(VORONOI_GRID_RES)
    }
}

impl ShFitter {
    /// A fitter on a grid of [`VORONOI_GRID_RES`], with no buffers yet.
    #[must_use]
    pub fn new() -> ShFitter {
        ShFitter::default()
    }

    /// A fitter on a grid of faces of `grid_res` texels (clamped to 1 to
    /// [`crate::compose::MAX_FACE_RES`]).
    #[must_use]
    pub fn with_grid(grid_res: usize) -> ShFitter {
        ShFitter {
            grid_res: grid_res.clamp(1, crate::compose::MAX_FACE_RES),
            solid_angle: Vec::new(),
            grid: crate::compose::fast::NearestGrid::default(),
            slot: Vec::new(),
            bins: Vec::new(),
        }
    }

    /// Nine SH coefficients of radiance from `samples`; invalid samples are
    /// skipped. `None` when no sample is valid.
    pub fn fit(&mut self, samples: &[Sample]) -> Option<Sh9> {
        let res = self.grid_res;
        if self.solid_angle.len() != res * res {
            self.solid_angle = CubeGeometry::new(res).solid_angle;
        }
        self.slot.resize(6 * res * res, NO_BIN);
        self.bins.clear();
        for s in samples.iter().filter(|s| sample_is_valid(s)) {
            let Some((f, sc, tc)) = crate::cubemap::try_dir_to_face(s.dir) else { continue };
            let (i, j) = crate::cubemap::face_texel(sc, tc, res);
            let k = (f as usize * res + j) * res + i;
            // Nearness to the texel's centre, on the face plane (monotone
            // in the angle within a texel to a few percent; no table read).
            let (ci, cj) = crate::cubemap::texel_centre_coords(i, j, res);
            let near = -((sc - ci) * (sc - ci) + (tc - cj) * (tc - cj));
            if self.slot[k] == NO_BIN {
                self.slot[k] = self.bins.len() as u32;
                self.bins.push(Bin {
                    texel: k as u32,
                    sum: glam::DVec3::ZERO,
                    weight: 0.0,
                    near: f32::NEG_INFINITY,
                    seed: s.dir,
                    area: 0.0,
                    centroid: glam::DVec3::ZERO,
                });
            }
            let bin = &mut self.bins[self.slot[k] as usize];
            let r = f64::from(s.reliability);
            bin.sum += s.radiance.as_dvec3() * r;
            bin.weight += r;
            if near > bin.near {
                (bin.near, bin.seed) = (near, s.dir);
            }
        }
        for b in &self.bins {
            self.slot[b.texel as usize] = NO_BIN;
        }
        let bins = &mut self.bins;
        let (owner, dirs) = self.grid.fill(res, bins.iter().enumerate().map(|(n, b)| (b.texel as usize, b.seed, n as u32)))?;
        // Each grid texel's solid angle and direction to its bin's cell;
        // neighbouring texels mostly share a bin, so runs are summed before
        // they are stored.
        let per_face = res * res;
        let (mut run, mut o_sum, mut d_sum) = (owner[0], 0.0f64, glam::DVec3::ZERO);
        for (face, face_dirs) in owner.chunks_exact(per_face).zip(dirs.chunks_exact(per_face)) {
            for ((&b, d), &o) in face.iter().zip(face_dirs).zip(&self.solid_angle) {
                if b != run {
                    let bin = &mut bins[run as usize];
                    bin.area += o_sum;
                    bin.centroid += d_sum;
                    (run, o_sum, d_sum) = (b, 0.0, glam::DVec3::ZERO);
                }
                let o = f64::from(o);
                o_sum += o;
                d_sum += d.truncate().as_dvec3() * o;
            }
        }
        let bin = &mut bins[run as usize];
        bin.area += o_sum;
        bin.centroid += d_sum;
        let mut acc = [glam::DVec3::ZERO; 9];
        for b in bins.iter() {
            let Some(dir) = b.centroid.try_normalize() else { continue };
            if b.area == 0.0 || b.weight <= 0.0 {
                continue;
            }
            let l = b.sum / b.weight * b.area;
            let y = basis(dir.as_vec3());
            for (a, yk) in acc.iter_mut().zip(y) {
                *a += l * f64::from(yk);
            }
        }
        Some(Sh9 { coeffs: acc.map(|v| v.as_vec3()) })
    }
}

/// Regularised least-squares SH from the samples directly, without a cubemap:
///
/// `argmin_c Σ_i w_i |L_i − Σ_k c_k Y_k(d_i)|² + λ Σ_k |c_k|²`, with
/// `w_i = Ω_i` (the solid angle each sample stands for), normalised so that
/// `Σ w_i = 4π`, and `λ = 10⁻³`. Normal equations `(A + λI) c = b`,
/// `A = Σ w Y Yᵀ`, solved by Cholesky in f64. With full, even coverage `A ≈ I`
/// and this is the projection; where the sphere is not covered, the
/// regularisation keeps the unobserved modes small instead of letting them
/// swing. `None` when no sample is valid.
#[must_use]
#[allow(clippy::needless_range_loop)] // index loops mirror the normal equations and Cholesky
pub fn fit_sh_from_samples(samples: &[Sample]) -> Option<Sh9> {
    let mut a = [[0.0f64; 9]; 9];
    let mut b = [[0.0f64; 3]; 9];
    let mut wsum = 0.0;
    for s in samples.iter().filter(|s| sample_is_valid(s)) {
        let w = f64::from(s.footprint_sr);
        let y = basis(s.dir);
        wsum += w;
        for i in 0..9 {
            let wy = w * f64::from(y[i]);
            for (j, aij) in a[i].iter_mut().enumerate().skip(i) {
                *aij += wy * f64::from(y[j]);
            }
            b[i][0] += wy * f64::from(s.radiance.x);
            b[i][1] += wy * f64::from(s.radiance.y);
            b[i][2] += wy * f64::from(s.radiance.z);
        }
    }
    if wsum <= 0.0 {
        return None;
    }
    let scale = 4.0 * std::f64::consts::PI / wsum;
    let lambda = 1e-3;
    for i in 0..9 {
        for j in i..9 {
            a[i][j] *= scale;
            a[j][i] = a[i][j];
        }
        a[i][i] += lambda;
        for c in 0..3 {
            b[i][c] *= scale;
        }
    }
    // Cholesky: A = L Lᵀ (A is symmetric positive definite: Gram + λI).
    let l = cholesky(&a, 0.0)?;
    let mut coeffs = [Vec3::ZERO; 9];
    for c in 0..3 {
        let x = cholesky_solve(&l, &b.map(|row| row[c]));
        for i in 0..9 {
            coeffs[i][c] = x[i] as f32;
        }
    }
    Some(Sh9 { coeffs })
}

/// The dominant light from SH alone (no cubemap): the direction of the
/// linear band, `(L11, L1-1, L10)` weighted by luminance; its colour and
/// intensity from the band's magnitude. An approximation for scenes that
/// need a shadow direction but no map.
#[must_use]
pub fn light_from_sh(sh: &Sh9) -> Option<DominantLight> {
    let lum = |c: Vec3| 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
    let d = Vec3::new(lum(sh.coeffs[3]), lum(sh.coeffs[1]), lum(sh.coeffs[2]));
    let dir = d.try_normalize()?;
    let colour_raw = sh.coeffs[3] * dir.x + sh.coeffs[1] * dir.y + sh.coeffs[2] * dir.z;
    let l = lum(colour_raw);
    if l.is_nan() || l <= 0.0 {
        return None;
    }
    let mean = lum(sh.coeffs[0]).max(1e-12);
    Some(DominantLight { direction: dir, colour: colour_raw / l, intensity: l, contrast: (d.length() / mean).max(1.0) })
}

/// What a plan produced.
#[derive(Debug, Clone)]
pub struct PlanEstimate {
    /// The cubemap, when the plan composes one.
    pub cubemap: Option<Cubemap>,
    /// SH, when planned.
    pub sh: Option<Sh9>,
    /// Prefiltered levels: (roughness, map).
    pub prefiltered: Vec<(f32, Cubemap)>,
    /// The dominant light, when planned.
    pub light: Option<DominantLight>,
    /// Coverage of the composed map (`None` without one).
    pub coverage: Option<f32>,
    /// Milliseconds per stage: compose, SH, prefilter, light.
    pub times_ms: [f64; 4],
    /// Samples given to the plan.
    pub samples_used: usize,
    /// Samples given per source.
    pub per_source: std::collections::BTreeMap<crate::sampling::SourceId, usize>,
    /// Timestamp of the oldest sample given, ms (`None` for no samples):
    /// freshness is `now` minus this.
    pub oldest_ms: Option<i64>,
    /// Samples given but left out by design: an SH-only plan fits only the
    /// newest [`SH_ONLY_LISTS_PER_SOURCE`] lists of each source.
    pub samples_left_out: usize,
}

/// The samples of the newest `lists` lists (timestamps) of each source in
/// `samples`, in their order: borrowed when that is all of them. Samples
/// come in runs of one list (batches), so the lists are found run by run.
#[must_use]
pub fn newest_lists(samples: &[Sample], lists: usize) -> std::borrow::Cow<'_, [Sample]> {
    let mut newest: Vec<(crate::sampling::SourceId, Vec<i64>)> = Vec::new();
    let mut all = 0usize;
    let mut last = None;
    for s in samples {
        let list = (s.source, s.timestamp_ms);
        if last == Some(list) {
            continue;
        }
        last = Some(list);
        let at = match newest.iter().position(|(src, _)| *src == s.source) {
            Some(at) => at,
            None => {
                newest.push((s.source, Vec::new()));
                newest.len() - 1
            }
        };
        let v = &mut newest[at].1;
        if !v.contains(&s.timestamp_ms) {
            all += 1;
            v.push(s.timestamp_ms);
            v.sort_unstable_by(|a, b| b.cmp(a));
            v.truncate(lists);
        }
    }
    let kept: usize = newest.iter().map(|(_, v)| v.len()).sum();
    if kept == all {
        return std::borrow::Cow::Borrowed(samples);
    }
    let keep = |s: &Sample| newest.iter().any(|(src, v)| *src == s.source && v.contains(&s.timestamp_ms));
    std::borrow::Cow::Owned(samples.iter().filter(|s| keep(s)).copied().collect())
}

/// Runs plans; reuses its buffers.
pub struct Planner {
    /// The plan.
    plan: Plan,
    /// The composer (unused for SH-only plans).
    composer: Box<dyn Composer + Send>,
    /// Texel tables of the plan's resolution.
    geometry: Option<CubeGeometry>,
    /// The SH fit of SH-only plans (its buffers are reused).
    fitter: FootprintFitter,
}

impl std::fmt::Debug for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner").field("plan", &self.plan).finish_non_exhaustive()
    }
}

impl Planner {
    /// A planner for `plan` with `kind` of composer.
    #[must_use]
    pub fn new(plan: Plan, kind: ComposerKind) -> Planner {
        let geometry = plan.outputs.cubemap_res.map(CubeGeometry::new);
        Planner { plan, composer: kind.build(), geometry, fitter: FootprintFitter::new() }
    }

    /// The plan.
    #[must_use]
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Computes exactly the plan's outputs from `samples`.
    pub fn estimate(&mut self, samples: &[Sample], clock: &mut dyn Clock) -> Result<PlanEstimate, ComposeError> {
        let mut lap = Lap::start(clock);
        let given = samples.len();
        let newest;
        let samples = if self.plan.outputs.cubemap_res.is_none() {
            newest = newest_lists(samples, SH_ONLY_LISTS_PER_SOURCE);
            &*newest
        } else {
            samples
        };
        let o = &self.plan.outputs;
        let mut times = [0.0; 4];
        let (cubemap, coverage) = match (o.cubemap_res, &self.geometry) {
            (Some(_), Some(_)) => {
                let c = self.composer.compose(samples, &self.plan.policy.compose_params(), &mut crate::clock::NoClock)?;
                (Some(c.cubemap), Some(c.coverage))
            }
            _ => {
                if !samples.iter().any(sample_is_valid) {
                    return Err(ComposeError::NoSamples);
                }
                (None, None)
            }
        };
        times[0] = lap.lap_ms();
        let sh = if o.sh {
            match (&cubemap, &self.geometry) {
                (Some(m), Some(g)) => Some(Sh9::project_cube(&CubeView { map: m, geometry: g })),
                _ => self.fitter.fit(samples),
            }
        } else {
            None
        };
        times[1] = lap.lap_ms();
        let mut prefiltered = Vec::new();
        if let (Some(m), false) = (&cubemap, o.prefiltered.is_empty()) {
            let chain = mip_chain(m);
            for &(r, res) in &o.prefiltered {
                prefiltered.push((r, prefilter_level(&chain, r, res, PREFILTER_SAMPLES)));
            }
        }
        times[2] = lap.lap_ms();
        let light = if o.dominant_light {
            match (&cubemap, &self.geometry) {
                (Some(m), Some(g)) => dominant_light_cube(&CubeView { map: m, geometry: g }),
                _ => sh.as_ref().and_then(light_from_sh),
            }
        } else {
            None
        };
        times[3] = lap.lap_ms();
        let mut per_source = std::collections::BTreeMap::new();
        crate::estimate::count_per_source(samples, &mut per_source);
        let oldest_ms = samples.iter().map(|s| s.timestamp_ms).min();
        Ok(PlanEstimate {
            cubemap,
            sh,
            prefiltered,
            light,
            coverage,
            times_ms: times,
            samples_used: samples.len(),
            per_source,
            oldest_ms,
            samples_left_out: given - samples.len(),
        })
    }
}
