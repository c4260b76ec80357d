//! The engineered composer: the same estimator as
//! [`super::reference::ReferenceComposer`], seam-aware, accurate with many
//! samples per texel, and linear in the texels.
//!
//! * **Splat.** Each sample adds to the texels of its own face within the
//!   radius and, when it lies within the radius of an edge, to the texels of
//!   the adjacent face across that edge, at the unfolded distance (equal to
//!   `(R / 2) |c(x) - c(x_i)|_1`, see [`super`]). Sums are f64 (weights are
//!   computed in f32, relative error 6e-8), so a texel reached by 10⁵
//!   samples keeps its weighted mean to ~1e-7 relative. Only the texels
//!   touched are visited afterwards, and reset.
//! * **Resolve.** As the reference: exact hits win, else `sum w u / sum w`.
//! * **Fill** (pull-push, Gortler et al. 1996). Pull: each coarser level
//!   (faces of `ceil(R / 2)`, down to 8 texels or fewer) holds the mean of
//!   the reached finest texels below it, weighted by their count (level 1 is
//!   built by scattering the touched texels, not by reading every texel). At
//!   the top level a texel with no data takes the value of the nearest texel
//!   that has data (by direction, over all faces: seam-aware). Push: going
//!   back down, each texel with no data takes the value of its parent; the
//!   finest level is written as a streaming copy of the parents, then the
//!   reached texels over it. The parent (not a bilinear blend) keeps every
//!   block's mean equal to the mean of the data inside it, so a bright
//!   sample does not leak into neighbouring blocks (measured: lower log error
//!   than a bilinear push on most shared maps). Cost: about `4/3` of the
//!   texels, plus `(6 x 8²)²` dot products at the top.

use super::{check, place, sharpness_weight, ComposeError, ComposeParams, Composer, Composition, EXACT_HIT};
use crate::clock::{Clock, Lap, StageTimes};
use crate::cubemap::{CubeGeometry, Face};
use crate::sampling::Sample;
use crate::store::sample_is_valid;
use glam::{DVec3, DVec4, Vec3};

/// The top level of the pull-push pyramid has faces of at most this many texels.
const TOP_RES: usize = 8;

/// One pyramid level.
#[derive(Debug, Default, Clone)]
struct Level {
    /// Face resolution.
    res: usize,
    /// Mean value of the data below each texel (after the push: every texel's value).
    value: Vec<Vec3>,
    /// Number of reached finest-level texels below each texel (0: no data).
    weight: Vec<f32>,
}

/// The fast composer. It keeps its buffers between calls.
#[derive(Debug, Default)]
pub struct FastComposer {
    /// Per-resolution tables for the last resolution used.
    geometry: Option<CubeGeometry>,
    /// IDW sums per texel: (sum w u_r, sum w u_g, sum w u_b, sum w). All zero
    /// between calls: only the texels marked in `touched` are reset.
    acc: Vec<DVec4>,
    /// One bit per texel: given a weight by this call (set without a branch;
    /// 12 KiB for 128-texel faces, so it stays in L1).
    touched: Vec<u64>,
    /// Exact hits: (texel, weight, radiance).
    exact: Vec<(u32, f32, Vec3)>,
    /// Resolved values of the reached texels, parallel to `reached_list`.
    resolved: Vec<Vec3>,
    /// The reached texels (touched, plus exact hits), each once.
    reached_list: Vec<u32>,
    /// Pull-push levels above the finest (index 0 is the first coarser one).
    levels: Vec<Level>,
    /// The valid samples placed on the cube, sorted by texel so the splat
    /// walks the accumulator in memory order (sampling orders such as the
    /// stratified one are deliberately incoherent in space).
    order: Vec<(u32, u32)>,
    /// Unit texel directions of the top pyramid level.
    top_dirs: Vec<Vec3>,
    /// For each finest texel, its parent's index in level 1 (no divisions in
    /// the hot loop).
    parent: Vec<u32>,
    /// Solid angle of each finest texel over all faces.
    texel_solid_angle: Vec<f32>,
}

impl FastComposer {
    fn prepare(&mut self, res: usize) {
        if self.geometry.as_ref().is_some_and(|g| g.res == res) {
            return;
        }
        self.geometry = Some(CubeGeometry::new(res));
        self.acc = vec![DVec4::ZERO; 6 * res * res];
        self.touched = vec![0; (6 * res * res).div_ceil(64)];
        self.levels.clear();
        let mut r = res;
        while r > TOP_RES {
            r = r.div_ceil(2);
            self.levels.push(Level { res: r, value: vec![Vec3::ZERO; 6 * r * r], weight: vec![0.0; 6 * r * r] });
        }
        let top = self.levels.last().map_or(res, |l| l.res);
        self.top_dirs = CubeGeometry::new(top).dirs;
        let cr = self.levels.first().map_or(res, |l| l.res);
        self.parent.clear();
        self.texel_solid_angle.clear();
        for f in 0..6 {
            for j in 0..res {
                for i in 0..res {
                    self.parent.push(((f * cr + j / 2) * cr + i / 2) as u32);
                    self.texel_solid_angle.push(self.geometry.as_ref().map_or(0.0, |g| g.solid_angle[j * res + i]));
                }
            }
        }
    }
}

/// The buffers one splat writes.
struct Splat<'a> {
    acc: &'a mut [DVec4],
    touched: &'a mut [u64],
    exact: &'a mut Vec<(u32, f32, Vec3)>,
}

/// `floor(x)` for `|x| < 4096` without a libm call.
#[inline]
fn floor_small(x: f32) -> i32 {
    (x + 4096.0) as i32 - 4096
}

impl Splat<'_> {
    /// Adds sample `s` (weight factor `wscale`) to the texels of `face` within
    /// Manhattan distance `radius` of `(px, py)` (texel units; may lie off the
    /// face for an unfolded neighbour), walked as row slices.
    #[allow(clippy::too_many_arguments)]
    fn one(&mut self, s: &Sample, wscale: f32, face: Face, px: f32, py: f32, res: usize, radius: f32) {
        let base = face as usize * res * res;
        let u = s.radiance.as_dvec3().extend(1.0);
        let r = s.reliability * wscale;
        let (ix, iy) = (floor_small(px), floor_small(py));
        let (fx, fy) = (px - ix as f32, py - iy as f32);
        let reach = radius as i32 + 1;
        let res_i = res as i32;
        for dj in -reach..=reach {
            let j = iy + dj;
            if j < 0 || j >= res_i {
                continue;
            }
            let dy = (dj as f32 + 0.5 - fy).abs();
            let rest = radius - dy;
            if rest < 0.0 {
                continue;
            }
            // Offsets di with |di + 0.5 - fx| <= rest.
            let lo = -floor_small(-(fx - 0.5 - rest));
            let hi = floor_small(fx - 0.5 + rest);
            let i0 = (ix + lo).max(0);
            let i1 = (ix + hi).min(res_i - 1);
            if i0 > i1 {
                continue;
            }
            let row = base + j as usize * res;
            let mut dx = (i0 - ix) as f32 + 0.5 - fx;
            for i in i0 as usize..=i1 as usize {
                let d = dx.abs() + dy;
                dx += 1.0;
                let k = row + i;
                if d < EXACT_HIT {
                    self.exact.push((k as u32, r, s.radiance));
                    continue;
                }
                self.touched[k >> 6] |= 1 << (k & 63);
                self.acc[k] += u * f64::from(r / d);
            }
        }
    }
}

impl Composer for FastComposer {
    fn compose_into(
        &mut self,
        samples: &[Sample],
        params: &ComposeParams,
        clock: &mut dyn Clock,
        out: &mut Composition,
    ) -> Result<(), ComposeError> {
        check(samples, params)?;
        let res = params.face_res;
        self.prepare(res);
        let mut lap = Lap::start(clock);
        let n = 6 * res * res;
        let half = res as f32 * 0.5;
        self.exact.clear();
        self.order.clear();
        for (idx, s) in samples.iter().enumerate() {
            if !sample_is_valid(s) {
                continue;
            }
            if let Some(p) = place(s.dir, res) {
                let key = (p.face as usize * res + (p.py as usize).min(res - 1)) * res + (p.px as usize).min(res - 1);
                self.order.push((key as u32, idx as u32));
            }
        }
        self.order.sort_unstable();
        let mut sp = Splat { acc: &mut self.acc, touched: &mut self.touched, exact: &mut self.exact };
        for &(_, idx) in &self.order {
            let s = &samples[idx as usize];
            let Some(p) = place(s.dir, res) else { continue };
            let radius = params.radius;
            let wscale = sharpness_weight(s, res, params);
            sp.one(s, wscale, p.face, p.px, p.py, res, radius);
            // Across each edge within reach: unfold about the shared edge.
            let (a, sa) = p.face.axis_sign();
            for f2 in Face::ALL {
                let (a2, s2) = f2.axis_sign();
                if a2 == a {
                    continue;
                }
                let gap = 1.0 - s2 * p.cube[a2]; // cube units from the edge, >= 0
                if (gap * half + 0.5) > radius {
                    continue;
                }
                let mut q = p.cube;
                q[a2] = s2;
                q[a] = sa * (1.0 + gap);
                let (sc, tc) = f2.coords_on_plane(q);
                sp.one(s, wscale, f2, (sc + 1.0) * half, (tc + 1.0) * half, res, radius);
            }
        }
        let splat_ms = lap.lap_ms();

        // Resolve: the touched texels, then exact hits over them.
        out.reached.clear();
        out.reached.resize(n, false);
        self.reached_list.clear();
        self.resolved.clear();
        for (wi, word) in self.touched.iter_mut().enumerate() {
            let mut bits = std::mem::take(word);
            while bits != 0 {
                let k = wi * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let a = std::mem::take(&mut self.acc[k]);
                out.reached[k] = true;
                self.reached_list.push(k as u32);
                self.resolved.push((a.truncate() * (1.0 / a.w)).as_vec3());
            }
        }
        if !self.exact.is_empty() {
            self.exact.sort_unstable_by_key(|e| e.0);
            let mut i = 0;
            while i < self.exact.len() {
                let k = self.exact[i].0;
                let (mut sw, mut su) = (0.0f64, DVec3::ZERO);
                while i < self.exact.len() && self.exact[i].0 == k {
                    sw += f64::from(self.exact[i].1);
                    su += self.exact[i].2.as_dvec3() * f64::from(self.exact[i].1);
                    i += 1;
                }
                let v = (su / sw).as_vec3();
                if out.reached[k as usize] {
                    // Replace the IDW value of this texel.
                    if let Some(pos) = self.reached_list.iter().position(|&t| t == k) {
                        self.resolved[pos] = v;
                    }
                } else {
                    out.reached[k as usize] = true;
                    self.reached_list.push(k);
                    self.resolved.push(v);
                }
            }
        }
        let resolve_ms = lap.lap_ms();

        out.cubemap.res = res;
        out.cubemap.texels.resize(n, Vec3::ZERO);
        self.fill(&mut out.cubemap.texels, res);
        for (&k, &v) in self.reached_list.iter().zip(&self.resolved) {
            out.cubemap.texels[k as usize] = v;
        }
        let fill_ms = lap.lap_ms();
        let covered: f64 = self.reached_list.iter().map(|&k| f64::from(self.texel_solid_angle[k as usize])).sum();
        out.coverage = (covered / (4.0 * std::f64::consts::PI)) as f32;
        out.times = StageTimes { splat_ms, resolve_ms, fill_ms, ..StageTimes::default() };
        Ok(())
    }
}

/// Children of coarse texel `(i, j)`: fine texels `2i..2i+2`, `2j..2j+2`
/// clipped to the fine face. Each coarse texel holds the weight-averaged
/// value of its children and the sum of their weights.
fn pull(fine: &Level, coarse: &mut Level) {
    let (cr, fr) = (coarse.res, fine.res);
    for f in 0..6 {
        for j in 0..cr {
            let row = (f * cr + j) * cr;
            let fj0 = 2 * j;
            let rows = if fj0 + 1 < fr { 2 } else { 1 };
            for i in 0..cr {
                let fi0 = 2 * i;
                let cols = if fi0 + 1 < fr { 2 } else { 1 };
                let mut w = 0.0f32;
                let mut v = Vec3::ZERO;
                for dj in 0..rows {
                    let base = (f * fr + fj0 + dj) * fr + fi0;
                    for di in 0..cols {
                        let wk = fine.weight[base + di];
                        w += wk;
                        v += fine.value[base + di] * wk;
                    }
                }
                coarse.weight[row + i] = w;
                coarse.value[row + i] = if w > 0.0 { v * (1.0 / w) } else { Vec3::ZERO };
            }
        }
    }
}

/// Every texel of `fine` with no data (`weight <= 0`) takes its parent's value.
fn push(fine: &mut Level, coarse: &Level) {
    let (cr, fr) = (coarse.res, fine.res);
    for f in 0..6 {
        for j in 0..fr {
            let prow = (f * cr + (j / 2).min(cr - 1)) * cr;
            let frow = (f * fr + j) * fr;
            for i in 0..fr {
                if fine.weight[frow + i] <= 0.0 {
                    fine.value[frow + i] = coarse.value[prow + (i / 2).min(cr - 1)];
                }
            }
        }
    }
}

impl FastComposer {
    /// Writes every texel of `texels` from the pyramid built on the reached
    /// texels; the caller then writes the reached texels over it.
    fn fill(&mut self, texels: &mut [Vec3], res: usize) {
        if self.levels.is_empty() {
            // The finest level is the top: nearest fill directly.
            let Some(geo) = self.geometry.as_ref() else { return };
            let mut w = vec![0.0f32; texels.len()];
            for (&k, &v) in self.reached_list.iter().zip(&self.resolved) {
                texels[k as usize] = v;
                w[k as usize] = 1.0;
            }
            nearest_fill(texels, &w, &geo.dirs);
            return;
        }
        let mut levels = std::mem::take(&mut self.levels);
        // Level 1 by scattering the reached texels.
        {
            let l1 = &mut levels[0];
            l1.weight.fill(0.0);
            l1.value.fill(Vec3::ZERO);
            for (&k, &v) in self.reached_list.iter().zip(&self.resolved) {
                let c = self.parent[k as usize] as usize;
                l1.weight[c] += 1.0;
                l1.value[c] += v;
            }
            for (v, &w) in l1.value.iter_mut().zip(&l1.weight) {
                if w > 0.0 {
                    *v *= 1.0 / w;
                }
            }
        }
        for l in 1..levels.len() {
            let (lo, hi) = levels.split_at_mut(l);
            pull(&lo[l - 1], &mut hi[0]);
        }
        if let Some(top) = levels.last_mut() {
            nearest_fill(&mut top.value, &top.weight, &self.top_dirs);
        }
        for l in (0..levels.len().saturating_sub(1)).rev() {
            let (lo, hi) = levels.split_at_mut(l + 1);
            push(&mut lo[l], &hi[0]);
        }
        // The finest level: every texel from its parent (streaming); the
        // reached texels are written over it by the caller.
        let l1 = &levels[0];
        let cr = l1.res;
        for f in 0..6 {
            for j in 0..res {
                let prow = &l1.value[(f * cr + (j / 2).min(cr - 1)) * cr..][..cr];
                let row = &mut texels[(f * res + j) * res..][..res];
                let mut pairs = row.chunks_exact_mut(2);
                for (pair, &p) in (&mut pairs).zip(prow) {
                    pair[0] = p;
                    pair[1] = p;
                }
                if let Some(last) = pairs.into_remainder().first_mut() {
                    *last = prow[cr - 1];
                }
            }
        }
        self.levels = levels;
    }
}

/// Texels with weight 0 take the value of the nearest texel with weight > 0.
fn nearest_fill(values: &mut [Vec3], weight: &[f32], dirs: &[Vec3]) {
    let have: Vec<usize> = (0..values.len()).filter(|&k| weight[k] > 0.0).collect();
    if have.is_empty() {
        return;
    }
    for k in 0..values.len() {
        if weight[k] > 0.0 {
            continue;
        }
        let d = dirs[k];
        let mut best = f32::NEG_INFINITY;
        let mut src = have[0];
        for &h in &have {
            let c = d.dot(dirs[h]);
            if c > best {
                best = c;
                src = h;
            }
        }
        values[k] = values[src];
    }
}
