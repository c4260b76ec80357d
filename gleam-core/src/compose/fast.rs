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
//! * **Fill**: the reference fills each empty texel with the nearest sample
//!   by a search over all samples; this finds (nearly) the same in time
//!   linear in the texels, with a pyramid of nearest seeds. A *seed* is a
//!   reached texel: its value and its direction. Pull: each level (faces of
//!   `ceil(R / 2)`, down to 8 texels or fewer; level 1 is built by scattering
//!   the reached texels, not by reading every texel) keeps, per texel, the
//!   seed of its children nearest to its centre. At the top level a texel
//!   with no seed takes the nearest seed over all faces (brute force over at
//!   most 384 texels). Push: going back down, each texel without a seed takes
//!   the nearest of the seeds of its parent and the parent's three neighbours
//!   on its side, and, on a face edge, of the coarse texels just across the
//!   edge (seeds cross seams at every level);
//!   the finest level copies its parent's seed (a search there would cost
//!   more than the splat). Measured against the brute-force search (test
//!   `fast_fill_finds_the_nearest_sample`): most empty texels get the same
//!   sample and the rest one within a few texel angles as near. A nearest fill
//!   (rather than a mean of the block) keeps a bright sample from leaking into
//!   the empty texels around it: lower log error on the shared maps than the
//!   mean pull-push this replaced (docs/results.md). Cost: about `4/3` of the
//!   texels, up to six dot products per empty texel above the finest level, plus
//!   `(6 x 8²)²` at the top.

use super::{check, check_params, place, sharpness_weight, ComposeError, ComposeParams, Composer, Composition, Placed, EXACT_HIT};
use crate::clock::{Clock, Lap, StageTimes};
use crate::cubemap::{CubeGeometry, Face};
use crate::sampling::Sample;
use crate::store::{sample_is_valid, BatchKey, SampleStore};
use glam::{DVec3, DVec4, Vec3};
use std::collections::BTreeMap;

/// The top level of the pull-push pyramid has faces of at most this many texels.
const TOP_RES: usize = 8;

/// One pyramid level.
#[derive(Debug, Default, Clone)]
struct Level {
    /// Face resolution.
    res: usize,
    /// Unit direction of each texel centre.
    dirs: Vec<Vec3>,
    /// The value of each texel's seed.
    value: Vec<Vec3>,
    /// The direction of each texel's seed: the reached finest texel nearest
    /// to it found so far; zero for none.
    seed: Vec<Vec3>,
}

impl Level {
    fn new(res: usize) -> Level {
        let n = 6 * res * res;
        Level { res, dirs: CubeGeometry::new(res).dirs, value: vec![Vec3::ZERO; n], seed: vec![Vec3::ZERO; n] }
    }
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
    /// Pyramid levels above the finest (index 0 is the first coarser one).
    levels: Vec<Level>,
    /// The valid samples placed on the cube, in input order.
    placed: Vec<(u32, Placed)>,
    /// `texel << 32 | index into placed`, sorted, so the splat walks the
    /// accumulator in memory order (sampling orders such as the stratified
    /// one are deliberately incoherent in space). Plain integers sort several
    /// times faster than the placed records.
    order: Vec<u64>,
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
            self.levels.push(Level::new(r));
        }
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
    /// Bits of the texels given a weight (empty: not kept, as the incremental
    /// composer resolves every texel from its counts).
    touched: &'a mut [u64],
    exact: &'a mut Vec<(u32, f32, Vec3)>,
    /// +1 to add samples, -1 to take them out again (incremental composition).
    sign: f64,
    /// Per-texel count of IDW contributions (incremental composition only;
    /// empty otherwise): whether a texel is reached must not depend on a sum
    /// that additions and subtractions leave at a rounding residue.
    count: &'a mut [i32],
}

/// `floor(x)` for `|x| < 4096` without a libm call.
#[inline]
fn floor_small(x: f32) -> i32 {
    (x + 4096.0) as i32 - 4096
}

/// Sets bits `k0..=k1` of `bits`.
#[inline]
fn mark_run(bits: &mut [u64], k0: usize, k1: usize) {
    let (w0, w1) = (k0 >> 6, k1 >> 6);
    let lo = u64::MAX << (k0 & 63);
    let hi = u64::MAX >> (63 - (k1 & 63));
    if w0 == w1 {
        bits[w0] |= lo & hi;
    } else {
        bits[w0] |= lo;
        for w in &mut bits[w0 + 1..w1] {
            *w = u64::MAX;
        }
        bits[w1] |= hi;
    }
}

impl Splat<'_> {
    /// Adds sample `s`, placed at `p`, to its own face and, within reach of an
    /// edge, to the adjacent face unfolded about that edge.
    fn sample(&mut self, s: &Sample, p: &Placed, res: usize, params: &ComposeParams, half: f32) {
        let radius = params.radius;
        let wscale = sharpness_weight(s, res, params);
        self.one(s, wscale, p.face, p.px, p.py, res, radius);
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
            self.one(s, wscale, f2, (sc + 1.0) * half, (tc + 1.0) * half, res, radius);
        }
    }

    /// Adds sample `s` (weight factor `wscale`) to the texels of `face` within
    /// Manhattan distance `radius` of `(px, py)` (texel units; may lie off the
    /// face for an unfolded neighbour), walked as row slices.
    #[allow(clippy::too_many_arguments)]
    fn one(&mut self, s: &Sample, wscale: f32, face: Face, px: f32, py: f32, res: usize, radius: f32) {
        let base = face as usize * res * res;
        let u = s.radiance.as_dvec3().extend(1.0) * self.sign;
        let r = s.reliability * wscale;
        let counting = !self.count.is_empty();
        let step = if self.sign < 0.0 { -1 } else { 1 };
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
                    self.exact.push((k as u32, r * self.sign as f32, s.radiance));
                    continue;
                }
                self.acc[k] += u * f64::from(r / d);
                if counting {
                    self.count[k] += step;
                }
            }
            // Mark the row's run of texels touched, a word at a time (a bit
            // per texel would chain a read-modify-write through one word).
            // An exact hit's texel is marked too: the resolve overrides it.
            if !self.touched.is_empty() {
                mark_run(self.touched, row + i0 as usize, row + i1 as usize);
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
        self.place_sorted(samples, res);
        let mut sp = Splat { acc: &mut self.acc, touched: &mut self.touched, exact: &mut self.exact, sign: 1.0, count: &mut [] };
        for &o in &self.order {
            let (idx, p) = self.placed[(o & 0xffff_ffff) as usize];
            sp.sample(&samples[idx as usize], &p, res, params, half);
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
                // w = 0 only for a texel marked with its row but reached by
                // exact hits alone: the exact pass below sets its value.
                self.resolved.push(if a.w > 0.0 { (a.truncate() * (1.0 / a.w)).as_vec3() } else { Vec3::ZERO });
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
                    // Replace the IDW value of this texel (reached_list is in
                    // texel order: the bitset is walked in order).
                    if let Ok(pos) = self.reached_list.binary_search(&k) {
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
        self.finish(out, res, [splat_ms, resolve_ms], &mut lap);
        Ok(())
    }
}

impl FastComposer {
    /// Places the valid samples on the cube: `placed` in input order, `order`
    /// their indices sorted by texel (ties in input order).
    fn place_sorted(&mut self, samples: &[Sample], res: usize) {
        self.order.clear();
        self.placed.clear();
        for (idx, s) in samples.iter().enumerate() {
            if !sample_is_valid(s) {
                continue;
            }
            if let Some(p) = place(s.dir, res) {
                let key = (p.face as usize * res + (p.py as usize).min(res - 1)) * res + (p.px as usize).min(res - 1);
                self.order.push(((key as u64) << 32) | self.placed.len() as u64);
                self.placed.push((idx as u32, p));
            }
        }
        self.order.sort_unstable();
    }

    /// From the resolved texels (`reached_list`, `resolved`): fills the rest,
    /// writes the map, its coverage and the stage times.
    fn finish(&mut self, out: &mut Composition, res: usize, [splat_ms, resolve_ms]: [f64; 2], lap: &mut Lap<'_>) {
        out.cubemap.res = res;
        out.cubemap.texels.resize(6 * res * res, Vec3::ZERO);
        self.fill(&mut out.cubemap.texels, res);
        for (&k, &v) in self.reached_list.iter().zip(&self.resolved) {
            out.cubemap.texels[k as usize] = v;
        }
        let fill_ms = lap.lap_ms();
        let covered: f64 = self.reached_list.iter().map(|&k| f64::from(self.texel_solid_angle[k as usize])).sum();
        out.coverage = (covered / (4.0 * std::f64::consts::PI)) as f32;
        out.times = StageTimes { splat_ms, resolve_ms, fill_ms, ..StageTimes::default() };
    }
}

/// Each coarse texel takes, of its children's seeds, the one nearest to its
/// own centre.
fn pull(fine: &Level, coarse: &mut Level) {
    let (cr, fr) = (coarse.res, fine.res);
    for f in 0..6 {
        for j in 0..cr {
            for i in 0..cr {
                let c = (f * cr + j) * cr + i;
                let d = coarse.dirs[c];
                let (mut best, mut seed, mut value) = (f32::NEG_INFINITY, Vec3::ZERO, Vec3::ZERO);
                for fj in 2 * j..(2 * j + 2).min(fr) {
                    for fi in 2 * i..(2 * i + 2).min(fr) {
                        let k = (f * fr + fj) * fr + fi;
                        // Selects, not branches: which child is seeded and
                        // which is nearest are unpredictable.
                        let sd = fine.seed[k];
                        let score = if sd == Vec3::ZERO { f32::NEG_INFINITY } else { d.dot(sd) };
                        let b = score > best;
                        best = if b { score } else { best };
                        seed = if b { sd } else { seed };
                        value = if b { fine.value[k] } else { value };
                    }
                }
                coarse.seed[c] = seed;
                coarse.value[c] = value;
            }
        }
    }
}

/// The seed for fine texel `(f, i, j)` (direction `d`) among the seeds of its
/// parent and the parent's three neighbours on the side of the texel
/// (clamped to the face): the one nearest to `d`.
#[inline]
fn best_of_parents(coarse: &Level, f: usize, i: usize, j: usize, d: Vec3) -> (Vec3, Vec3) {
    let cr = coarse.res;
    let (pi, pj) = ((i / 2).min(cr - 1), (j / 2).min(cr - 1));
    let qi = if i % 2 == 1 { (pi + 1).min(cr - 1) } else { pi.saturating_sub(1) };
    let qj = if j % 2 == 1 { (pj + 1).min(cr - 1) } else { pj.saturating_sub(1) };
    let base = f * cr * cr;
    let mut best = f32::NEG_INFINITY;
    let mut out = (Vec3::ZERO, Vec3::ZERO);
    for k in [base + pj * cr + pi, base + pj * cr + qi, base + qj * cr + pi, base + qj * cr + qi] {
        let sd = coarse.seed[k];
        let score = if sd == Vec3::ZERO { f32::NEG_INFINITY } else { d.dot(sd) };
        let b = score > best;
        best = if b { score } else { best };
        out = if b { (coarse.value[k], sd) } else { out };
    }
    out
}

/// For a texel on a face edge: the better of `(value, seed)` and the seeds of
/// the coarse texels just across each edge it touches (on the adjacent faces),
/// so that seeds cross seams at every level.
fn across_seams(coarse: &Level, f: usize, i: usize, j: usize, fr: usize, d: Vec3, mut cur: (Vec3, Vec3)) -> (Vec3, Vec3) {
    let last = fr - 1;
    if i != 0 && j != 0 && i != last && j != last {
        return cur;
    }
    let Some(face) = Face::from_index(f) else { return cur };
    let step = 2.0 / coarse.res as f32;
    let (sc, tc) = crate::cubemap::texel_centre_coords(i, j, fr);
    let mut offsets = [(0.0f32, 0.0f32); 2];
    let mut n = 0;
    if i == 0 || i == last {
        offsets[n] = (if i == 0 { -step } else { step }, 0.0);
        n += 1;
    }
    if j == 0 || j == last {
        offsets[n] = (0.0, if j == 0 { -step } else { step });
        n += 1;
    }
    for &(ds, dt) in &offsets[..n] {
        let beyond = face.point(sc + ds, tc + dt);
        if let Some((f2, s2, t2)) = crate::cubemap::try_dir_to_face(beyond) {
            let (ci, cj) = crate::cubemap::face_texel(s2, t2, coarse.res);
            let k = (f2 as usize * coarse.res + cj) * coarse.res + ci;
            let sd = coarse.seed[k];
            if sd != Vec3::ZERO && (cur.1 == Vec3::ZERO || d.dot(sd) > d.dot(cur.1)) {
                cur = (coarse.value[k], sd);
            }
        }
    }
    cur
}

/// Every texel of `fine` without a seed takes the nearest of the seeds of its
/// parent and the parent's three neighbours on its side (and, on a face edge,
/// of the coarse texels across the edge).
fn push(fine: &mut Level, coarse: &Level) {
    let fr = fine.res;
    for f in 0..6 {
        for j in 0..fr {
            for i in 0..fr {
                let k = (f * fr + j) * fr + i;
                if fine.seed[k] == Vec3::ZERO {
                    let d = fine.dirs[k];
                    let (v, sd) = across_seams(coarse, f, i, j, fr, d, best_of_parents(coarse, f, i, j, d));
                    fine.value[k] = v;
                    fine.seed[k] = sd;
                }
            }
        }
    }
}

impl FastComposer {
    /// Writes every texel from a pyramid of nearest seeds built on the
    /// reached texels; the caller then writes the reached texels over it.
    fn fill(&mut self, texels: &mut [Vec3], res: usize) {
        let Some(geo) = self.geometry.as_ref() else { return };
        if self.levels.is_empty() {
            // The finest level is the top: nearest fill directly.
            let mut seed = vec![Vec3::ZERO; texels.len()];
            for (&k, &v) in self.reached_list.iter().zip(&self.resolved) {
                texels[k as usize] = v;
                seed[k as usize] = geo.dirs[k as usize];
            }
            nearest_fill(texels, &mut seed, &geo.dirs);
            return;
        }
        let mut levels = std::mem::take(&mut self.levels);
        // Level 1 by scattering the reached texels: each coarse texel keeps the
        // child nearest to its centre.
        {
            let l1 = &mut levels[0];
            l1.seed.fill(Vec3::ZERO);
            for (&k, &v) in self.reached_list.iter().zip(&self.resolved) {
                let c = self.parent[k as usize] as usize;
                let d = geo.dirs[k as usize];
                let cur = l1.seed[c];
                // Without a branch (which child wins is unpredictable): an
                // empty seed is zero, so any unit direction scores higher.
                let better = l1.dirs[c].dot(d) > l1.dirs[c].dot(cur) || cur == Vec3::ZERO;
                l1.seed[c] = if better { d } else { cur };
                l1.value[c] = if better { v } else { l1.value[c] };
            }
        }
        for l in 1..levels.len() {
            let (lo, hi) = levels.split_at_mut(l);
            pull(&lo[l - 1], &mut hi[0]);
        }
        if let Some(top) = levels.last_mut() {
            nearest_fill(&mut top.value, &mut top.seed, &top.dirs);
        }
        for l in (0..levels.len().saturating_sub(1)).rev() {
            let (lo, hi) = levels.split_at_mut(l + 1);
            push(&mut lo[l], &hi[0]);
        }
        // The finest level: every texel takes its parent's seed value (a
        // streaming copy without a branch: the parent's seed is within one
        // parent texel of the nearest, and a search here would cost more than
        // the whole splat). The caller then writes the reached texels over it.
        let l1 = &levels[0];
        let cr = l1.res;
        for f in 0..6 {
            for j in 0..res {
                let prow = &l1.value[(f * cr + (j / 2).min(cr - 1)) * cr..][..cr];
                let row = &mut texels[(f * res + j) * res..][..res];
                if res == 2 * cr {
                    for (pair, &p) in row.chunks_exact_mut(2).zip(prow) {
                        pair[0] = p;
                        pair[1] = p;
                    }
                } else {
                    for (i, t) in row.iter_mut().enumerate() {
                        *t = prow[(i / 2).min(cr - 1)];
                    }
                }
            }
        }
        self.levels = levels;
    }
}

/// Texels without a seed take the value and seed of the seeded texel whose
/// seed is nearest to them (over all faces: seam-aware).
fn nearest_fill(values: &mut [Vec3], seed: &mut [Vec3], dirs: &[Vec3]) {
    let have: Vec<usize> = (0..values.len()).filter(|&k| seed[k] != Vec3::ZERO).collect();
    if have.is_empty() {
        return;
    }
    for k in 0..values.len() {
        if seed[k] != Vec3::ZERO {
            continue;
        }
        let d = dirs[k];
        let mut best = f32::NEG_INFINITY;
        let mut src = have[0];
        for &h in &have {
            let c = d.dot(seed[h]);
            if c > best {
                best = c;
                src = h;
            }
        }
        values[k] = values[src];
        seed[k] = seed[src];
    }
}

/// Compositions between rebuilds of an [`IncrementalComposer`] from its held
/// batches (bounds the rounding residue that additions and subtractions
/// leave in the f64 sums).
pub const REBUILD_EVERY: u32 = 64;

/// What changed in a store since an [`IncrementalComposer`] last composed:
/// batches to take out and batches (with their samples) to add. Made under
/// the store's lock by [`IncrementalComposer::delta`], applied outside it.
#[derive(Debug, Default)]
pub struct Delta {
    /// Held batches no longer live (expired, evicted, or shortened).
    pub removed: Vec<BatchKey>,
    /// Live batches not held yet, with their samples.
    pub added: Vec<(BatchKey, Vec<Sample>)>,
}

/// The fast composer, kept up to date batch by batch: each composition adds
/// the batches that arrived and subtracts those that expired since the last
/// one, instead of splatting every live sample again, then resolves and
/// fills as [`FastComposer`] does.
///
/// * The IDW sums are f64 and signed; a per-texel count of contributions
///   says whether a texel is reached (a sum that returned to zero by
///   subtraction may hold a rounding residue); a texel whose count returns to
///   zero has its sums reset to exactly zero.
/// * Every [`REBUILD_EVERY`] compositions, and whenever the parameters
///   change, the sums are rebuilt from the held batches.
/// * The result equals [`FastComposer`] on the same live samples up to the
///   order of floating-point additions (test
///   `compose::incremental_composition_matches_composing_from_scratch`).
#[derive(Debug, Default)]
pub struct IncrementalComposer {
    /// Geometry, pyramid, fill and the reached list of the resolve.
    inner: FastComposer,
    /// The parameters the sums were built with.
    params: Option<ComposeParams>,
    /// Signed IDW sums per texel (sum w u, sum w).
    acc: Vec<DVec4>,
    /// IDW contributions per texel.
    count: Vec<i32>,
    /// Exact-hit sums per texel (sum r u, sum r).
    exact_acc: Vec<DVec4>,
    /// Exact hits per texel.
    exact_count: Vec<i32>,
    /// The batches in the sums, with their samples (the store may drop a
    /// batch before its subtraction).
    held: BTreeMap<BatchKey, Vec<Sample>>,
    /// Compositions since the last rebuild.
    since_rebuild: u32,
    /// Scratch: exact hits of the batch being splatted.
    exact: Vec<(u32, f32, Vec3)>,
}

impl IncrementalComposer {
    /// An empty composer.
    #[must_use]
    pub fn new() -> IncrementalComposer {
        IncrementalComposer::default()
    }

    /// The samples in the composition, batch by batch (oldest first).
    pub fn held(&self) -> impl Iterator<Item = (BatchKey, &[Sample])> + '_ {
        self.held.iter().map(|(k, v)| (*k, v.as_slice()))
    }

    /// What changed in `store` at `now_ms` since the last composition. Cheap
    /// except for copying the new batches' samples.
    #[must_use]
    pub fn delta(&self, store: &SampleStore, now_ms: i64) -> Delta {
        let mut d = Delta::default();
        let mut live: Vec<(BatchKey, usize)> = Vec::new();
        for (k, b) in store.live_batches(now_ms) {
            live.push((k, b.samples.len()));
            if self.held.get(&k).is_none_or(|h| h.len() != b.samples.len()) {
                d.added.push((k, b.samples.clone()));
            }
        }
        for (k, h) in &self.held {
            match live.binary_search_by_key(k, |e| e.0) {
                Ok(i) if live[i].1 == h.len() => {}
                _ => d.removed.push(*k),
            }
        }
        d
    }

    /// Applies `delta` and composes into `out` (whose buffers are reused).
    pub fn apply(
        &mut self,
        delta: Delta,
        params: &ComposeParams,
        clock: &mut dyn Clock,
        out: &mut Composition,
    ) -> Result<(), ComposeError> {
        for k in &delta.removed {
            if let Some(samples) = self.held.remove(k) {
                if self.params == Some(*params) {
                    self.splat_batch(&samples, params, -1.0);
                }
            }
        }
        let mut added = Vec::with_capacity(delta.added.len());
        for (k, samples) in delta.added {
            added.push(k);
            self.held.insert(k, samples);
        }
        check_params(params)?;
        if !self.held.values().any(|b| b.iter().any(sample_is_valid)) {
            return Err(ComposeError::NoSamples);
        }
        let res = params.face_res;
        let mut lap = Lap::start(clock);
        if self.params != Some(*params) || self.since_rebuild >= REBUILD_EVERY {
            // Rebuild from every held batch.
            self.inner.prepare(res);
            let n = 6 * res * res;
            for v in [&mut self.acc, &mut self.exact_acc] {
                v.clear();
                v.resize(n, DVec4::ZERO);
            }
            for v in [&mut self.count, &mut self.exact_count] {
                v.clear();
                v.resize(n, 0);
            }
            self.params = Some(*params);
            self.since_rebuild = 0;
            let held = std::mem::take(&mut self.held);
            for samples in held.values() {
                self.splat_batch(samples, params, 1.0);
            }
            self.held = held;
        } else {
            for k in added {
                if let Some(samples) = self.held.remove(&k) {
                    self.splat_batch(&samples, params, 1.0);
                    self.held.insert(k, samples);
                }
            }
        }
        self.since_rebuild += 1;
        let splat_ms = lap.lap_ms();

        // Resolve every texel: exact hits win, else the IDW mean.
        let n = 6 * res * res;
        out.reached.clear();
        out.reached.resize(n, false);
        self.inner.reached_list.clear();
        self.inner.resolved.clear();
        for k in 0..n {
            // Sums whose contributions are all gone are reset exactly.
            if self.exact_count[k] <= 0 {
                self.exact_acc[k] = DVec4::ZERO;
            }
            if self.count[k] <= 0 {
                self.acc[k] = DVec4::ZERO;
            }
            let e = if self.exact_count[k] > 0 { self.exact_acc[k] } else { self.acc[k] };
            if self.exact_count[k] > 0 || self.count[k] > 0 {
                self.inner.reached_list.push(k as u32);
                self.inner.resolved.push(if e.w > 0.0 { (e.truncate() / e.w).as_vec3().max(Vec3::ZERO) } else { Vec3::ZERO });
                out.reached[k] = true;
            }
        }
        let resolve_ms = lap.lap_ms();
        self.inner.finish(out, res, [splat_ms, resolve_ms], &mut lap);
        Ok(())
    }

    /// Adds (`sign` +1) or subtracts (-1) one batch, in texel order.
    fn splat_batch(&mut self, samples: &[Sample], params: &ComposeParams, sign: f64) {
        let res = params.face_res;
        let half = res as f32 * 0.5;
        self.inner.place_sorted(samples, res);
        self.exact.clear();
        let mut sp = Splat { acc: &mut self.acc, touched: &mut [], exact: &mut self.exact, sign, count: &mut self.count };
        for &o in &self.inner.order {
            let (idx, p) = self.inner.placed[(o & 0xffff_ffff) as usize];
            sp.sample(&samples[idx as usize], &p, res, params, half);
        }
        for &(k, r, v) in &self.exact {
            let k = k as usize;
            self.exact_acc[k] += v.as_dvec3().extend(1.0) * f64::from(r);
            self.exact_count[k] += if r < 0.0 { -1 } else { 1 };
        }
    }
}
