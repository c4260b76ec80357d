//! The exact nearest-sample fill ([`super::FillMode::Exact`]): every texel
//! no sample reached takes what the reference composer gives it, the
//! radiance of the sample nearest by angle (largest `d · s` in f32), the
//! samples equally near averaged with the splat's weights `r_i s_i` (in
//! f64), found without a search over all samples per texel.
//!
//! Samples are kept in buckets: a quadtree on each face, whose leaves are
//! `LEAF x LEAF` texels. Each bucket has a centre direction `c_B` and an
//! angular radius `rho_B` (the largest angle from `c_B` to a corner: the
//! bucket is a spherical quadrilateral within a hemisphere, so no point of
//! it is farther). For each leaf `C` with texels to fill, centre `q`:
//!
//! 1. `a = min_s angle(s, q)`, the nearest sample to `q`, by a depth-first
//!    search nearest child first, skipping a bucket when
//!    `angle(q, c_B) - rho_B > a` (no sample in it can be nearer).
//! 2. The candidates: every sample with `angle(s, q) <= a + 2 rho_C`. For
//!    any texel `x` of `C` and its nearest sample `s*`:
//!    `angle(s*, x) <= angle(s_q, x) <= a + rho_C`, so
//!    `angle(s*, q) <= a + 2 rho_C`; so are all samples tied with `s*`.
//! 3. Each texel to fill takes the reference's rule over the candidates,
//!    in input order (so ties are summed in the reference's order).
//!
//! Both searches look first at a block of leaves around `C`: each face's
//! grid of leaves has a border of [`PAD`] leaves holding the samples of the
//! next faces that project onto its plane there, so a block reaches across
//! edges. Each leaf knows its *clearance* in the blocks of 3x3, 5x5 and
//! 7x7 leaves: the angle from `q` to the nearest great circle bounding the
//! block. A sample nearer `q` than that lies in the block, so when the
//! nearest sample found there is within the 3x3 clearance, or `a + 2
//! rho_C` within a block's clearance, the block alone is searched; else the
//! quadtree. Its cost, measured: docs/results.md.
//!
//! Angles are compared as cosines, with `cos(a + b) = cos a cos b - sin a
//! sin b` (no inverse trigonometry), each bound widened by [`SLACK`] and
//! each clearance narrowed by [`CLEAR_SLACK`], so that f32 rounding can only
//! add candidates or searches, never drop a candidate.

use super::place;
use crate::cubemap::Face;
use crate::sampling::Sample;
use glam::{DVec3, DVec4, Vec3, Vec4};

/// Leaf buckets are this many texels on a side.
const LEAF: usize = 4;

/// Leaves of border around each face's grid of leaves: the samples of the
/// neighbouring faces within `PAD` leaves of the edge, projected onto this
/// face's plane, so that a block of up to `(2 PAD + 1)²` leaves around any
/// leaf is whole, across the edges too.
const PAD: usize = 3;

/// Added to every bound (in cosine, about radians here), far above f32
/// rounding of unit dot products (~1e-7), far below a texel (~1e-2).
const SLACK: f32 = 1e-5;

/// Taken off every clearance, radians: with the cosines of small angles
/// computed in f32 (a cosine's rounding is an angle's error of about
/// `1e-7 / sin`), the clearance must hold with room to spare; 1e-4 rad is
/// 0.006 texels at faces of 128.
const CLEAR_SLACK: f64 = 1e-4;

/// One level of buckets: `res` buckets on a face's side.
#[derive(Debug, Clone, Default)]
struct Level {
    /// Buckets on a side of a face.
    res: usize,
    /// Unit centre direction of each bucket (`(face * res + j) * res + i`).
    centre: Vec<Vec3>,
    /// `cos` and `sin` of each bucket's angular radius (widened).
    radius: Vec<(f32, f32)>,
    /// Samples in each bucket, this composition.
    count: Vec<u32>,
    /// The children of each bucket in the level below (`u32::MAX`: none).
    children: Vec<[u32; 4]>,
}

/// A sample as the fill reads it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Src {
    /// Its unit direction (as given).
    pub dir: Vec3,
    /// Its radiance.
    pub radiance: Vec3,
    /// Its weight `r_i s_i`, as the splat computes it.
    pub w: f32,
}

impl Src {
    /// Sample `s` with its weight `w` (`r_i s_i`, the splat's).
    pub(crate) fn new(s: &Sample, w: f32) -> Src {
        Src { dir: s.dir, radiance: s.radiance, w }
    }
}

/// The buckets and scratch of the exact fill, kept between compositions.
#[derive(Debug, Clone, Default)]
pub(crate) struct NearestFill {
    /// Face resolution (texels) the tables are for; 0 before the first use.
    res: usize,
    /// Levels from the leaves (index 0) up to one bucket a face.
    levels: Vec<Level>,
    /// Per leaf, `cos` of its clearance in the blocks of `(2 n + 1)²`
    /// padded leaves around it (`n` = 1 to 3, reaching across the face's
    /// edges into the border): the angle from the leaf's centre to the
    /// nearest point outside the block, less [`CLEAR_SLACK`]. A sample within that angle of the
    /// centre lies in the block, so the block alone is searched.
    clearance: [Vec<f32>; 3],
    /// The samples to fill from, in input order.
    pub srcs: Vec<Src>,
    /// Sample indices grouped by padded leaf (ascending within a leaf): the
    /// face's grid of leaves with a border of [`PAD`] leaves, index
    /// `(face * E + j) * E + i`, `E = leaves + 2 PAD`. A sample is in its
    /// own face's leaf and, near an edge, in the border of each other face
    /// whose plane it projects onto within the border.
    by_leaf: Vec<u32>,
    /// Start of each padded leaf's indices in `by_leaf` (one more entry at
    /// the end).
    leaf_start: Vec<u32>,
    /// Scratch: `(padded leaf, sample)` of each entry of `by_leaf`.
    leaf_of: Vec<(u32, u32)>,
    /// Centre, `s` and `t` axes of each face's plane (`Face::point(s, t) =
    /// n + s u + t v`).
    axes: [(Vec3, Vec3, Vec3); 6],
    /// Scratch: the search's stack of `(level, bucket)`.
    stack: Vec<(u32, u32)>,
    /// Scratch: the candidates of one leaf.
    cand: Vec<u32>,
    /// Scratch: their directions, four at a time (`x`, `y`, `z` lanes).
    lanes: Vec<[Vec4; 3]>,
}

/// `cos(a + b)` from `(cos a, sin a)` and `(cos b, sin b)`, or `None` when
/// `a + b >= pi` (no bound: every direction is within `a + b`).
#[inline]
fn cos_sum((ca, sa): (f32, f32), (cb, sb): (f32, f32)) -> Option<f32> {
    // a + b >= pi  <=>  a >= pi - b  <=>  cos a <= -cos b.
    if ca <= -cb {
        None
    } else {
        Some(ca * cb - sa * sb)
    }
}

/// `(cos a, sin a)` from `cos a`, `a` in `[0, pi]`.
#[inline]
fn with_sin(c: f32) -> (f32, f32) {
    let c = c.clamp(-1.0, 1.0);
    (c, (1.0 - c * c).max(0.0).sqrt())
}

impl Level {
    fn new(face_res: usize, side: usize) -> Level {
        let res = face_res.div_ceil(side);
        let n = 6 * res * res;
        let mut centre = Vec::with_capacity(n);
        let mut radius = Vec::with_capacity(n);
        let coord = |t: usize| 2.0 * (t.min(face_res) as f64) / face_res as f64 - 1.0;
        let point = |f: Face, s: f64, t: f64| f.point(s as f32, t as f32).as_dvec3().normalize();
        for f in Face::ALL {
            for j in 0..res {
                for i in 0..res {
                    let (s0, s1) = (coord(i * side), coord((i + 1) * side));
                    let (t0, t1) = (coord(j * side), coord((j + 1) * side));
                    let c = point(f, 0.5 * (s0 + s1), 0.5 * (t0 + t1));
                    let mut rho = 0.0f64;
                    for (s, t) in [(s0, t0), (s1, t0), (s0, t1), (s1, t1)] {
                        rho = rho.max(angle(c, point(f, s, t)));
                    }
                    // Widened for the f32 centre and for rounding.
                    let rho = rho + 1e-5;
                    centre.push(c.as_vec3().normalize());
                    radius.push((rho.cos() as f32, rho.sin() as f32));
                }
            }
        }
        Level { res, centre, radius, count: vec![0; n], children: Vec::new() }
    }
}

/// The padded index of leaf `k` (`(face * res + j) * res + i`, `res`
/// leaves a side).
#[inline]
fn padded(k: usize, lr: usize) -> usize {
    let e = lr + 2 * PAD;
    let (f, j, i) = (k / (lr * lr), k / lr % lr, k % lr);
    (f * e + j + PAD) * e + i + PAD
}

/// The texel position (on a face of `res` texels, extended past its edges)
/// where padded column (or row) `e` of `lr` leaves begins: the face's own
/// leaves, then whole leaves of border on each side.
fn padded_bound(e: usize, lr: usize, res: usize) -> i64 {
    let (e, pad, lr, leaf, res) = (e as i64, PAD as i64, lr as i64, LEAF as i64, res as i64);
    // Before the face and on it, whole leaves from its first texel; past
    // it, whole leaves from its last edge (the face's own last leaf may be
    // partial).
    if e < pad + lr {
        (e - pad) * leaf
    } else {
        res + (e - pad - lr) * leaf
    }
}

/// The padded column (or row) holding texel position `x`, if within the
/// border (`band` texels past the edges).
#[inline]
fn padded_index(x: f32, lr: usize, res: usize, band: f32) -> Option<usize> {
    let r = res as f32;
    if !(x >= -band && x < r + band) {
        return None;
    }
    let e = if x < 0.0 {
        PAD - ((-x) / LEAF as f32).ceil().max(1.0) as usize
    } else if x < r {
        (x as usize).min(res - 1) / LEAF + PAD
    } else {
        PAD + lr + ((x - r) / LEAF as f32) as usize
    };
    (e < lr + 2 * PAD).then_some(e)
}

fn angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

impl NearestFill {
    /// Builds the tables for faces of `res` texels (kept while `res` stays).
    fn prepare(&mut self, res: usize) {
        if self.res == res {
            return;
        }
        self.levels.clear();
        let mut side = LEAF;
        loop {
            let l = Level::new(res, side);
            let top = l.res == 1;
            self.levels.push(l);
            if top {
                break;
            }
            side *= 2;
        }
        for l in 1..self.levels.len() {
            let (fr, cr) = (self.levels[l - 1].res, self.levels[l].res);
            let mut children = Vec::with_capacity(6 * cr * cr);
            for f in 0..6 {
                for j in 0..cr {
                    for i in 0..cr {
                        let mut c = [u32::MAX; 4];
                        for (k, (dj, di)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                            let (cj, ci) = (2 * j + dj, 2 * i + di);
                            if cj < fr && ci < fr {
                                c[k] = ((f * fr + cj) * fr + ci) as u32;
                            }
                        }
                        children.push(c);
                    }
                }
            }
            self.levels[l].children = children;
        }
        let lr = self.levels[0].res;
        let plane = |f: Face, s: bool, c: f64| -> DVec3 {
            // The great circle of the directions at face coordinate `c` in
            // `s` (else `t`): spanned by two of its points.
            let p = |u: f64| if s { f.point(c as f32, u as f32) } else { f.point(u as f32, c as f32) }.as_dvec3();
            p(-1.0).cross(p(1.0)).normalize()
        };
        for f in Face::ALL {
            let c = f.point(0.0, 0.0);
            self.axes[f as usize] = (c, f.point(1.0, 0.0) - c, f.point(0.0, 1.0) - c);
        }
        for (n, table) in [1usize, 2, 3].into_iter().zip(self.clearance.iter_mut()) {
            table.clear();
            let coord = |e: usize| 2.0 * padded_bound(e, lr, res) as f64 / res as f64 - 1.0;
            for f in Face::ALL {
                for lj in 0..lr {
                    for li in 0..lr {
                        let q = self.levels[0].centre[(f as usize * lr + lj) * lr + li].as_dvec3();
                        let (s0, s1) = (coord(li + PAD - n), coord(li + PAD + n + 1));
                        let (t0, t1) = (coord(lj + PAD - n), coord(lj + PAD + n + 1));
                        let mut clear = f64::INFINITY;
                        for (is_s, c) in [(true, s0), (true, s1), (false, t0), (false, t1)] {
                            clear = clear.min(q.dot(plane(f, is_s, c)).abs().clamp(0.0, 1.0).asin());
                        }
                        table.push(((clear - CLEAR_SLACK).max(0.0)).cos() as f32);
                    }
                }
            }
        }
        self.res = res;
    }

    /// Appends the samples of the block of `(2 n + 1)²` padded leaves around
    /// `leaf` (`n <= PAD`) with `q · s >= min_cos`
    /// to [`Self::cand`], or, with `min_cos` `None`, returns their largest
    /// `q · s` (−2 for none).
    fn scan_block(&mut self, leaf: usize, n: usize, q: Vec3, min_cos: Option<f32>) -> f32 {
        let lr = self.levels[0].res;
        let e = lr + 2 * PAD;
        let (f, lj, li) = (leaf / (lr * lr), leaf / lr % lr, leaf % lr);
        let mut best = -2.0f32;
        for j in lj + PAD - n..=lj + PAD + n {
            let row = (f * e + j) * e;
            let (a, z) = (self.leaf_start[row + li + PAD - n] as usize, self.leaf_start[row + li + PAD + n + 1] as usize);
            for &idx in &self.by_leaf[a..z] {
                let c = q.dot(self.srcs[idx as usize].dir);
                match min_cos {
                    None => best = best.max(c),
                    Some(m) => {
                        if c >= m {
                            self.cand.push(idx);
                        }
                    }
                }
            }
        }
        best
    }

    /// Fills every texel of `texels` (faces of `res`, as the cubemap) with
    /// `reached` false from [`Self::srcs`]; `dirs` are the texel directions.
    pub(crate) fn fill(&mut self, texels: &mut [Vec3], reached: &[bool], dirs: &[Vec3], res: usize) {
        self.prepare(res);
        let Some(leaves) = self.levels.first() else { return };
        let lr = leaves.res;
        let n_leaf = 6 * lr * lr;
        // Group the samples by padded leaf (a stable counting sort).
        let e = lr + 2 * PAD;
        let n_pad = 6 * e * e;
        let band = (PAD * LEAF) as f32;
        self.leaf_of.clear();
        for (idx, s) in self.srcs.iter().enumerate() {
            let Some(p) = place(s.dir, res) else { continue };
            let own = p.face as usize;
            let i = (p.px.max(0.0) as usize).min(res - 1) / LEAF + PAD;
            let j = (p.py.max(0.0) as usize).min(res - 1) / LEAF + PAD;
            self.leaf_of.push((((own * e + j) * e + i) as u32, idx as u32));
            for (f, &(c, u, v)) in self.axes.iter().enumerate() {
                let w = s.dir.dot(c);
                if f == own || w <= 0.0 {
                    continue;
                }
                // Texel position on face f's plane.
                let x = (s.dir.dot(u) / w + 1.0) * 0.5 * res as f32;
                let y = (s.dir.dot(v) / w + 1.0) * 0.5 * res as f32;
                if let (Some(mut i), Some(mut j)) = (padded_index(x, lr, res, band), padded_index(y, lr, res, band)) {
                    let inside = PAD..PAD + lr;
                    if inside.contains(&i) && inside.contains(&j) {
                        // On face f's edge (up to rounding): the border
                        // leaf just across that edge, which holds it too.
                        let r = res as f32;
                        let (dx, dy) = (x.min(r - x), y.min(r - y));
                        let across = |t: f32| if t < 0.5 * r { PAD - 1 } else { PAD + lr };
                        if dx <= dy {
                            i = across(x);
                        } else {
                            j = across(y);
                        }
                    }
                    self.leaf_of.push((((f * e + j) * e + i) as u32, idx as u32));
                }
            }
        }
        self.leaf_start.clear();
        self.leaf_start.resize(n_pad + 1, 0);
        for &(l, _) in &self.leaf_of {
            self.leaf_start[l as usize + 1] += 1;
        }
        for k in 0..n_pad {
            self.leaf_start[k + 1] += self.leaf_start[k];
        }
        self.by_leaf.clear();
        self.by_leaf.resize(self.leaf_of.len(), 0);
        {
            let mut at: Vec<u32> = self.leaf_start[..n_pad].to_vec();
            for &(l, idx) in &self.leaf_of {
                self.by_leaf[at[l as usize] as usize] = idx;
                at[l as usize] += 1;
            }
        }
        // Counts up the levels.
        for k in 0..n_leaf {
            self.levels[0].count[k] = self.leaf_range(k as u32, lr).len() as u32;
        }
        for l in 1..self.levels.len() {
            let (lo, hi) = self.levels.split_at_mut(l);
            let (fine, coarse) = (&lo[l - 1], &mut hi[0]);
            for (c, kids) in coarse.count.iter_mut().zip(&coarse.children) {
                *c = kids.iter().filter(|&&k| k != u32::MAX).map(|&k| fine.count[k as usize]).sum();
            }
        }
        // Each leaf with texels to fill.
        for leaf in 0..n_leaf {
            let (f, lj, li) = (leaf / (lr * lr), leaf / lr % lr, leaf % lr);
            let (i0, i1) = (li * LEAF, ((li + 1) * LEAF).min(res));
            let (j0, j1) = (lj * LEAF, ((lj + 1) * LEAF).min(res));
            let base = f * res * res;
            if (j0..j1).all(|j| reached[base + j * res + i0..base + j * res + i1].iter().all(|&r| r)) {
                continue;
            }
            self.candidates(leaf);
            // The candidates' directions four at a time (lanes past the
            // last candidate score -inf), so that each texel's scores are
            // one vector expression: lane by lane the same sum of products,
            // in the same order, as `Vec3::dot`.
            self.lanes.clear();
            for chunk in self.cand.chunks(4) {
                let mut x = [[0.0f32; 4]; 3];
                for (l, &c) in chunk.iter().enumerate() {
                    let d = self.srcs[c as usize].dir;
                    (x[0][l], x[1][l], x[2][l]) = (d.x, d.y, d.z);
                }
                self.lanes.push([Vec4::from_array(x[0]), Vec4::from_array(x[1]), Vec4::from_array(x[2])]);
            }
            // Lane `l` of the last chunk holds a candidate when `l < rem`
            // (a whole chunk when `rem` is 0).
            let rem = self.cand.len() % 4;
            let held = |l: usize| rem == 0 || l < rem;
            let used = Vec4::select(glam::BVec4A::new(held(0), held(1), held(2), held(3)), Vec4::ZERO, Vec4::NEG_INFINITY);
            let last = self.lanes.len().saturating_sub(1);
            for j in j0..j1 {
                for i in i0..i1 {
                    let k = base + j * res + i;
                    if reached[k] {
                        continue;
                    }
                    let d = dirs[k];
                    let (dx, dy, dz) = (Vec4::splat(d.x), Vec4::splat(d.y), Vec4::splat(d.z));
                    let score = |n: usize, [x, y, z]: [Vec4; 3]| {
                        let v = dx * x + dy * y + dz * z;
                        if n == last {
                            v + used
                        } else {
                            v
                        }
                    };
                    let mut top = Vec4::NEG_INFINITY;
                    for (n, &l) in self.lanes.iter().enumerate() {
                        top = top.max(score(n, l));
                    }
                    let best = top.max_element();
                    // The samples with that score, in input order.
                    let (mut ties, mut first) = (0u32, usize::MAX);
                    for (n, &l) in self.lanes.iter().enumerate() {
                        let m = score(n, l).cmpeq(Vec4::splat(best)).bitmask();
                        if m != 0 && ties == 0 {
                            first = 4 * n + m.trailing_zeros() as usize;
                        }
                        ties += m.count_ones();
                    }
                    // One nearest sample: the reference's `(u w) / w` in f64
                    // is `u` exactly when `w > 0` (the product of two f32 is
                    // exact in f64, and so is the quotient back), so it is
                    // taken as is. (A weight that underflowed to 0 gives 0,
                    // as in the reference, by the general case.)
                    texels[k] = match ties {
                        0 => Vec3::ZERO,
                        1 if self.srcs[self.cand[first] as usize].w > 0.0 => self.srcs[self.cand[first] as usize].radiance,
                        _ => {
                            let mut sum = DVec4::ZERO;
                            for (n, &l) in self.lanes.iter().enumerate() {
                                let mut m = score(n, l).cmpeq(Vec4::splat(best)).bitmask();
                                while m != 0 {
                                    let s = &self.srcs[self.cand[4 * n + m.trailing_zeros() as usize] as usize];
                                    sum += s.radiance.as_dvec3().extend(1.0) * f64::from(s.w);
                                    m &= m - 1;
                                }
                            }
                            if sum.w > 0.0 {
                                (sum.truncate() / sum.w).as_vec3()
                            } else {
                                Vec3::ZERO
                            }
                        }
                    };
                }
            }
        }
    }

    /// Whether bucket `b` of level `l` holds no sample within angle `a` of
    /// `q` (`within` = `(cos a, sin a)`; `None`: no bound, so only an empty
    /// bucket is out of reach): it is empty, or `angle(q, c_B) - rho_B > a`.
    #[inline]
    fn out_of_reach(&self, l: u32, b: u32, q: Vec3, within: Option<(f32, f32)>) -> bool {
        let level = &self.levels[l as usize];
        level.count[b as usize] == 0
            || within
                .and_then(|a| cos_sum(a, level.radius[b as usize]))
                .is_some_and(|bound| q.dot(level.centre[b as usize]) < bound - SLACK)
    }

    /// The entries of [`Self::by_leaf`] of leaf `b` (unpadded index, `lr`
    /// leaves a side).
    #[inline]
    fn leaf_range(&self, b: u32, lr: usize) -> std::ops::Range<usize> {
        let p = padded(b as usize, lr);
        self.leaf_start[p] as usize..self.leaf_start[p + 1] as usize
    }

    /// The candidates of leaf `leaf` into [`Self::cand`], in input order.
    fn candidates(&mut self, leaf: usize) {
        self.cand.clear();
        let lr = self.levels[0].res;
        let top = self.levels.len() - 1;
        let q = self.levels[0].centre[leaf];
        let rho_c = self.levels[0].radius[leaf];
        // 1. The nearest sample to q: its cosine. The 3x3 block first: a
        // sample there within its clearance is nearer than any outside.
        let mut best = self.scan_block(leaf, 1, q, None);
        self.stack.clear();
        if best < self.clearance[0][leaf] {
            let roots = &self.levels[top];
            let mut order = [(0.0f32, 0u32); 6];
            for (b, o) in order.iter_mut().enumerate() {
                *o = (q.dot(roots.centre[b]), b as u32);
            }
            order.sort_by(|a, b| a.0.total_cmp(&b.0));
            self.stack.extend(order.iter().map(|&(_, b)| (top as u32, b)));
            while let Some((l, b)) = self.stack.pop() {
                if self.out_of_reach(l, b, q, (best > -2.0).then(|| with_sin(best))) {
                    continue;
                }
                if l == 0 {
                    for &idx in &self.by_leaf[self.leaf_range(b, lr)] {
                        best = best.max(q.dot(self.srcs[idx as usize].dir));
                    }
                    continue;
                }
                let level = &self.levels[l as usize];
                let fine = &self.levels[l as usize - 1];
                let mut kids = [(f32::NEG_INFINITY, u32::MAX); 4];
                let mut nk = 0;
                for kb in level.children[b as usize] {
                    if kb != u32::MAX && fine.count[kb as usize] > 0 {
                        kids[nk] = (q.dot(fine.centre[kb as usize]), kb);
                        nk += 1;
                    }
                }
                kids[..nk].sort_by(|a, b| a.0.total_cmp(&b.0));
                self.stack.extend(kids[..nk].iter().map(|&(_, kb)| (l - 1, kb)));
            }
        }
        if best <= -2.0 {
            return;
        }
        // 2. Every sample within a + 2 rho_C of q: from the 3x3, 5x5 or 7x7 block
        // when that angle is within its clearance, else through the tree.
        let (cr, sr) = rho_c;
        let two_rho = (2.0 * cr * cr - 1.0, 2.0 * sr * cr);
        let phi = cos_sum(with_sin(best), two_rho).map(with_sin);
        if let Some((c, _)) = phi {
            for n in [1, 2, 3] {
                if c >= self.clearance[n - 1][leaf] {
                    self.scan_block(leaf, n, q, Some(c - SLACK));
                    self.cand.sort_unstable();
                    return;
                }
            }
        }
        self.stack.clear();
        self.stack.extend((0..6u32).map(|b| (top as u32, b)));
        while let Some((l, b)) = self.stack.pop() {
            if self.out_of_reach(l, b, q, phi) {
                continue;
            }
            if l == 0 {
                for &idx in &self.by_leaf[self.leaf_range(b, lr)] {
                    if phi.is_none_or(|(c, _)| q.dot(self.srcs[idx as usize].dir) >= c - SLACK) {
                        self.cand.push(idx);
                    }
                }
                continue;
            }
            for kb in self.levels[l as usize].children[b as usize] {
                if kb != u32::MAX {
                    self.stack.push((l - 1, kb));
                }
            }
        }
        self.cand.sort_unstable();
    }
}
