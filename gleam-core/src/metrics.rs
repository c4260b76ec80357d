//! Ground-truth error of an estimate against the true environment map.
//!
//! Both maps are reduced to a comparison resolution (`W_c x H_c`
//! equirectangular, 64 x 32 by default) by solid-angle-weighted area
//! averaging ([`EquirectMap::area_average`]); an estimated cubemap is first
//! resampled at the true map's pixel centres, so both go through the same
//! quadrature. With cell solid angles `Omega_c`, `sum_c Omega_c = 4 pi`:
//!
//! * `rmse_rel = sqrt(sum_c Omega_c |E_c - T_c|² / (3 * 4 pi)) / mean(T)`:
//!   RMSE of linear RGB radiance relative to the true mean radiance `mean(T)`
//!   (the solid-angle mean over the sphere and the three channels).
//! * `log_rmse = sqrt(sum_c Omega_c (ln(Y(E_c) + eps) - ln(Y(T_c) + eps))² / 4 pi)`,
//!   `Y` the luminance and `eps = 1e-3 mean Y(T)` (so black cells do not
//!   dominate).
//! * `sh_max_rel = max_n |Y(E_sh(n)) - Y(T_sh(n))| / max(Y(T_irr(n)), 1e-3 mean_n Y(T_irr(n)))`
//!   over 2 000 directions `n` evenly spread on the sphere, with `E_sh` and
//!   `T_sh` the irradiance of each map's 9-coefficient SH (the true SH is
//!   projected from the full-resolution true map) and `T_irr(n) =
//!   sum_c T_c max(0, n . w_c) Omega_c` the true irradiance by brute force
//!   over the comparison cells. The denominator is the physical irradiance,
//!   always positive: the order-2 SH of a bright spot rings to zero or below
//!   on the far side, and dividing by it would make the figure meaningless.
//! * `light_angle_deg`: the angle between the dominant lights
//!   ([`crate::light`]) of the estimate and of the true map.

use crate::cubemap::{CubeGeometry, Cubemap};
use crate::geom::{angle_between, fibonacci_sphere, luminance};
use crate::light::{dominant_light, DominantLight};
use crate::sh::Sh9;
use crate::sphere::{CubeView, EquirectMap, SphereMap};
use glam::Vec3;
use serde::Serialize;

/// Default comparison resolution (width; height is half).
pub const COMPARISON_WIDTH: usize = 64;
/// Directions over which the worst SH irradiance error is taken.
pub const SH_DIRECTIONS: usize = 2000;

/// The four error figures (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorMetrics {
    /// RMSE of linear radiance relative to the true mean.
    pub rmse_rel: f32,
    /// RMSE of log luminance.
    pub log_rmse: f32,
    /// Worst relative error of SH irradiance over all directions.
    pub sh_max_rel: f32,
    /// Angle between the dominant lights, degrees (NaN when either map is black).
    pub light_angle_deg: f32,
}

/// Why a ground truth could not be built.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum GroundTruthError {
    /// The map's size is not divisible to the comparison resolution.
    #[error("true map is {width}x{height}; it must be W x W/2 with W a multiple of the comparison width {cmp}")]
    Size {
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// Comparison width.
        cmp: usize,
    },
    /// The map is black everywhere: relative errors are undefined.
    #[error("true map is black everywhere")]
    Black,
}

/// A true map, prepared for comparisons.
#[derive(Debug, Clone)]
pub struct GroundTruth {
    /// The full-resolution true map (non-negative, finite).
    pub map: EquirectMap,
    /// Reduced to the comparison resolution.
    pub reduced: EquirectMap,
    /// SH of the full map.
    pub sh: Sh9,
    /// Dominant light of the full map.
    pub light: Option<DominantLight>,
    /// Irradiance luminance of `sh` at each of the SH directions.
    sh_irr: Vec<f32>,
    /// Brute-force true irradiance luminance at each SH direction (the denominator).
    true_irr: Vec<f32>,
    /// The SH directions.
    sh_dirs: Vec<Vec3>,
    /// Per cubemap resolution seen, how its texels reduce to the comparison
    /// cells (built on first use; shared by clones, which hold the same map).
    reduce_tables: std::sync::Arc<std::sync::Mutex<Vec<std::sync::Arc<ReduceTable>>>>,
}

/// How a cubemap of one resolution reduces to the comparison cells: for each
/// cell, the texels that are nearest to some pixel of the true map inside
/// it, each with the summed solid angle `Σ Ω_p` of those pixels.
#[derive(Debug)]
struct ReduceTable {
    /// Face resolution.
    res: usize,
    /// `cells[c]..cells[c + 1]` index `entries` for cell `c`.
    cells: Vec<usize>,
    /// (texel, weight); texel `u32::MAX` stands for a pixel with no texel (zero radiance).
    entries: Vec<(u32, f64)>,
}

impl GroundTruth {
    /// Prepares `map` (sanitised: finite, non-negative) for comparisons at
    /// comparison width `cmp_width`.
    pub fn new(map: EquirectMap, cmp_width: usize) -> Result<GroundTruth, GroundTruthError> {
        let reduced = Self::reduced(&map, cmp_width)?;
        let sh = Sh9::project(&map);
        let light = dominant_light(&map);
        let sh_dirs = fibonacci_sphere(SH_DIRECTIONS);
        let sh_irr = sh_dirs.iter().map(|&n| luminance(sh.irradiance(n))).collect();
        let mut cells = Vec::with_capacity(reduced.pixels.len());
        reduced.for_each_texel(&mut |d, o, c| cells.push((d, o * luminance(c))));
        let true_irr =
            sh_dirs.iter().map(|&n| cells.iter().map(|&(d, w)| f64::from(w) * f64::from(n.dot(d).max(0.0))).sum::<f64>() as f32).collect();
        Ok(GroundTruth { map, reduced, sh, light, sh_irr, true_irr, sh_dirs, reduce_tables: Default::default() })
    }

    /// Whether `map` can be a ground truth at comparison width `cmp_width`
    /// (what [`GroundTruth::new`] refuses), without preparing it: one pass
    /// of area averaging, no SH or light.
    pub fn check(map: &EquirectMap, cmp_width: usize) -> Result<(), GroundTruthError> {
        Self::reduced(map, cmp_width).map(|_| ())
    }

    /// `map` reduced to the comparison resolution, or why it cannot be a
    /// ground truth.
    fn reduced(map: &EquirectMap, cmp_width: usize) -> Result<EquirectMap, GroundTruthError> {
        let cmp_h = cmp_width / 2;
        let err = GroundTruthError::Size { width: map.width, height: map.height, cmp: cmp_width };
        if map.height * 2 != map.width || cmp_h == 0 {
            return Err(err);
        }
        let reduced = map.area_average(cmp_width, cmp_h).ok_or(err)?;
        if reduced.pixels.iter().all(|&c| luminance(c) <= 0.0) {
            return Err(GroundTruthError::Black);
        }
        Ok(reduced)
    }

    /// Errors of an estimated cubemap.
    #[must_use]
    pub fn evaluate_cubemap(&self, est: &Cubemap) -> ErrorMetrics {
        let geo = CubeGeometry::new(est.res);
        let view = CubeView { map: est, geometry: &geo };
        self.evaluate_parts(&self.reduce_cubemap(est), &Sh9::project_cube(&view), crate::light::dominant_light_cube(&view))
    }

    /// Errors of an estimate, of its own SH and dominant light (an
    /// [`crate::estimate::Estimate`] has them): without a detail radius
    /// they are projected from its cubemap, so these are
    /// [`GroundTruth::evaluate_cubemap`]'s figures without projecting again;
    /// with one the SH is the dense map's
    /// ([`crate::compose::detail::Detailed::irradiance`]), what a renderer is
    /// given for diffuse light.
    #[must_use]
    pub fn evaluate_estimate(&self, est: &crate::estimate::Estimate) -> ErrorMetrics {
        self.evaluate_parts(&self.reduce_cubemap(&est.composition.cubemap), &est.sh, est.light)
    }

    /// `est` resampled (nearest texel) at every pixel of the true map, then
    /// area-averaged to the comparison resolution: the figures of
    /// `EquirectMap::from_fn(w, h, |d| est.sample_nearest(d)).area_average(..)`.
    ///
    /// Computed as `Σ_t W_ct L_t / Σ_t W_ct` with `W_ct` the summed solid angle
    /// of the pixels of cell `c` whose nearest texel is `t` (a table built
    /// once per resolution): the same sums grouped by texel, equal up to the
    /// order of floating-point additions.
    fn reduce_cubemap(&self, est: &Cubemap) -> EquirectMap {
        let table = self.reduce_table(est.res);
        let (w, h) = (self.reduced.width, self.reduced.height);
        let mut pixels = Vec::with_capacity(w * h);
        for c in 0..w * h {
            let (mut acc, mut wsum) = (glam::DVec3::ZERO, 0.0f64);
            for &(t, wt) in &table.entries[table.cells[c]..table.cells[c + 1]] {
                if let Some(v) = est.texels.get(t as usize) {
                    acc += v.as_dvec3() * wt;
                }
                wsum += wt;
            }
            pixels.push(if wsum > 0.0 { (acc / wsum).as_vec3() } else { Vec3::ZERO });
        }
        EquirectMap { width: w, height: h, pixels }
    }

    /// The reduce table for face resolution `res` (built on first use).
    fn reduce_table(&self, res: usize) -> std::sync::Arc<ReduceTable> {
        let mut tables = self.reduce_tables.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(t) = tables.iter().find(|t| t.res == res) {
            return t.clone();
        }
        let (w, h) = (self.reduced.width, self.reduced.height);
        let (bx, by) = (self.map.width / w, self.map.height / h);
        // The pixel centres' directions, as `EquirectMap::from_fn` computes them.
        let dirs = EquirectMap::from_fn(self.map.width, self.map.height, |d| d).pixels;
        let mut all: Vec<(usize, u32, f64)> = Vec::with_capacity(dirs.len());
        for j in 0..self.map.height {
            let wt = crate::geom::equirect_row_solid_angle(j, self.map.width, self.map.height);
            for i in 0..self.map.width {
                let c = (j / by) * w + i / bx;
                let t = match crate::cubemap::try_dir_to_face(dirs[j * self.map.width + i]) {
                    Some((face, sc, tc)) => {
                        let (ti, tj) = crate::cubemap::face_texel(sc, tc, res);
                        ((face as usize * res + tj) * res + ti) as u32
                    }
                    None => u32::MAX,
                };
                all.push((c, t, wt));
            }
        }
        all.sort_unstable_by_key(|&(c, t, _)| (c, t));
        let mut cells = vec![0usize; w * h + 1];
        let mut entries: Vec<(u32, f64)> = Vec::new();
        let mut last: Option<(usize, u32)> = None;
        for (c, t, wt) in all {
            match (last, entries.last_mut()) {
                (Some(l), Some(e)) if l == (c, t) => e.1 += wt,
                _ => {
                    entries.push((t, wt));
                    last = Some((c, t));
                }
            }
            cells[c + 1] = entries.len();
        }
        // Cells are visited in order; carry the end index over any empty cell.
        for c in 1..cells.len() {
            cells[c] = cells[c].max(cells[c - 1]);
        }
        let table = std::sync::Arc::new(ReduceTable { res, cells, entries });
        tables.push(table.clone());
        table
    }

    /// Errors of an estimate given as an equirectangular map at the
    /// comparison resolution (as the plain unwrap produces), with its SH and
    /// light computed from that map.
    #[must_use]
    pub fn evaluate_reduced(&self, reduced: &EquirectMap) -> ErrorMetrics {
        self.evaluate_parts(reduced, &Sh9::project(reduced), dominant_light(reduced))
    }

    /// Worst relative error of the SH irradiance of `sh` against the true
    /// map's SH irradiance over the comparison directions, divided by the
    /// brute-force true irradiance (floored at 1e-3 of its mean).
    #[must_use]
    pub fn sh_irradiance_error(&self, sh: &Sh9) -> f32 {
        let mean_irr = self.true_irr.iter().map(|&v| f64::from(v)).sum::<f64>() / self.true_irr.len().max(1) as f64;
        let floor = (1e-3 * mean_irr) as f32;
        let mut worst = 0.0f32;
        for ((n, &ti), &tr) in self.sh_dirs.iter().zip(&self.sh_irr).zip(&self.true_irr) {
            let ei = luminance(sh.irradiance(*n));
            worst = worst.max((ei - ti).abs() / tr.max(floor));
        }
        worst
    }

    /// Errors from an estimate's reduced map, SH and light.
    #[must_use]
    pub fn evaluate_parts(&self, reduced: &EquirectMap, sh: &Sh9, light: Option<DominantLight>) -> ErrorMetrics {
        let t = &self.reduced;
        let mut cells: Vec<(f32, Vec3, Vec3)> = Vec::with_capacity(t.pixels.len());
        let mut k = 0;
        t.for_each_texel(&mut |_, o, c| {
            cells.push((o, c, reduced.pixels.get(k).copied().unwrap_or(Vec3::ZERO)));
            k += 1;
        });
        let four_pi = 4.0 * std::f64::consts::PI;
        let mean_t = cells.iter().map(|&(o, c, _)| f64::from(o) * f64::from(c.x + c.y + c.z) / 3.0).sum::<f64>() / four_pi;
        let mean_y = cells.iter().map(|&(o, c, _)| f64::from(o) * f64::from(luminance(c))).sum::<f64>() / four_pi;
        let eps = 1e-3 * mean_y;
        let mut se = 0.0f64;
        let mut sl = 0.0f64;
        for &(o, tc, ec) in &cells {
            let d = (ec - tc).as_dvec3();
            se += f64::from(o) * d.length_squared();
            let le = (f64::from(luminance(ec)).max(0.0) + eps).ln();
            let lt = (f64::from(luminance(tc)).max(0.0) + eps).ln();
            sl += f64::from(o) * (le - lt) * (le - lt);
        }
        let rmse_rel = ((se / (3.0 * four_pi)).sqrt() / mean_t) as f32;
        let log_rmse = (sl / four_pi).sqrt() as f32;
        let sh_max_rel = self.sh_irradiance_error(sh);
        let light_angle_deg = match (light, self.light) {
            (Some(a), Some(b)) => angle_between(a.direction, b.direction).to_degrees(),
            _ => f32::NAN,
        };
        ErrorMetrics { rmse_rel, log_rmse, sh_max_rel, light_angle_deg }
    }
}
