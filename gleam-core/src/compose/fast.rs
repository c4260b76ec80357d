//! The engineered composer: the same estimator as
//! [`super::reference::ReferenceComposer`], seam-aware, accurate with many
//! samples per texel, and linear in the texels.
//!
//! * **Splat.** Each sample adds to the texels of its own face within the
//!   radius and, when it lies within the radius of an edge, to the texels of
//!   the adjacent face across that edge, at the unfolded distance (equal to
//!   `(R / 2) |c(x) - c(x_i)|_1`, see [`super`]). Sums are f64 (weights are
//!   computed in f32, relative error 6e-8), so a texel reached by 10⁵
//!   samples keeps its weighted mean to ~1e-7 relative. For the presets'
//!   radius (2 texels or less) a row's five candidate texels are weighed in
//!   one vector (`splat_face_small`).
//! * **A window of rows.** Composing from scratch, the samples are sorted by
//!   texel (a radix sort) and copied side by side in that order, so the sums
//!   of the sample's own face live in a window of a few rows (a few KiB, in
//!   L1) and a row is resolved as soon as the window has passed it, visiting
//!   only the columns given weight (bits a row); contributions across edges
//!   are collected first and merged into their rows. No sums are kept for
//!   the whole map. (The [`IncrementalComposer`] keeps sums for every texel:
//!   it adds and subtracts batches.)
//! * **Parts, one thread each.** Composing from scratch, the rows of the
//!   map (over all faces) are cut into parts with about as many samples
//!   each ([`FastComposer::with_threads`], default [`DEFAULT_THREADS`]). A
//!   part splats the samples within reach of its rows (some of them also
//!   splatted by the neighbouring part) and resolves only its own rows, so
//!   every texel gets the same contributions in the same order: the output
//!   does not depend on the parts, bit for bit. The fill's small levels are
//!   filled on one thread, level 1 in parts again, the finest level on one
//!   thread. The threads
//!   are scoped to the call.
//! * **Resolve.** As the reference: exact hits win, else `sum w u / sum w`.
//!   Each resolved texel is written to the map, marked reached (also as a
//!   bit), counted in the coverage and seeds its parent in the fill's
//!   pyramid in the same step. A whole word of 64 texels takes each array
//!   it touches as a fixed-size chunk (`Emitter::emit_word`; so does the
//!   fill's last step), and the pyramid's pulls and pushes slice their rows
//!   once a row: their indices need no bounds checks.
//! * **Fill**: the reference fills each empty texel with the nearest sample
//!   by a search over all samples; this finds (nearly) the same in time
//!   linear in the texels, with a pyramid of nearest seeds. A *seed* is a
//!   reached texel: its value and its direction. Pull: each level (faces of
//!   `ceil(R / 2)`, down to 8 texels or fewer) keeps, per texel, the seed of
//!   its children nearest to its centre (level 1 is seeded as the texels
//!   are resolved). At the top level a texel
//!   with no seed takes the nearest seed over all faces (brute force over at
//!   most 384 texels). Push: going back down, each texel without a seed takes
//!   the nearest of the seeds of its parent and the parent's three neighbours
//!   on its side, and, on a face edge, of the coarse texels just across the
//!   edge (seeds cross seams at every level);
//!   at the finest level a texel not reached takes the nearest by angle of
//!   its four neighbours on its face that were, else its parent's seed
//!   (both found by bits, 64 texels at a time: `FastComposer::ring_fill`;
//!   a wider search costs more than the splat, [`FillMode::Local`]).
//!   Seeds and directions are `Vec4` and the nearest
//!   candidate is chosen with selects, not branches (which one wins is
//!   unpredictable); the dot products are summed in `Vec3::dot`'s order,
//!   as the choice must not depend on it (see `dot4`). Measured against the brute-force search (test
//!   `fast_fill_finds_the_nearest_sample`): most empty texels get the same
//!   sample and the rest one within a few texel angles as near. A nearest fill
//!   (rather than a mean of the block) keeps a bright sample from leaking into
//!   the empty texels around it: lower log error on the shared maps than the
//!   mean pull-push this replaced (docs/results.md). Cost: about `4/3` of the
//!   texels, up to six dot products per empty texel above the finest level, plus
//!   `(6 x 8²)²` at the top. ([`FillMode::Exact`] skips the pyramid and finds
//!   exactly the reference's value through buckets of samples,
//!   `super::nearest`: slower, docs/results.md.)

use super::blend::LogBlendScratch;
use super::{
    check, check_params, floor_exact, place, sharpness_weight, Blend, ComposeError, ComposeParams, Composer, Composition, FillMode, Placed,
    EXACT_HIT,
};
use crate::clock::{Clock, Lap, StageTimes};
use crate::cubemap::{CubeGeometry, Face};
use crate::sampling::Sample;
use crate::store::{sample_is_valid, BatchKey, SampleStore};
use glam::{DVec3, DVec4, Vec3, Vec4};
use std::collections::BTreeMap;

/// How far (texels, on one face) the finest level looks for a reached
/// texel before it takes its parent's seed.
const LOCAL: usize = 2;

/// The rings of equal distance on a face around a texel (1, √2, 2, √5,
/// √8 texels), as masks of the 5x5 window, bit `5 (dj + 2) + (di + 2)` for
/// offset `(di, dj)`.
const LOCAL_RINGS: [u32; 5] = {
    let mut rings = [0u32; 5];
    let mut b = 0;
    while b < 25 {
        let (di, dj) = (b % 5 - 2, b / 5 - 2);
        let r = match di * di + dj * dj {
            1 => 0,
            2 => 1,
            4 => 2,
            5 => 3,
            8 => 4,
            _ => 5,
        };
        if r < 5 {
            rings[r] |= 1 << b;
        }
        b += 1;
    }
    rings
};

/// The top level of the pull-push pyramid has faces of at most this many texels.
const TOP_RES: usize = 8;

/// One pyramid level. Directions and values are `Vec4` so that the nearest
/// seed is chosen with SIMD selects.
#[derive(Debug, Default, Clone)]
struct Level {
    /// Face resolution.
    res: usize,
    /// Unit direction of each texel centre, `w = 1`.
    dirs: Vec<Vec4>,
    /// The value of each texel's seed (`w` unused).
    value: Vec<Vec4>,
    /// The direction of each texel's seed (the reached finest texel nearest
    /// to it found so far), `w = 0`; [`NO_SEED`] for none.
    seed: Vec<Vec4>,
    /// For the texels on a face's edges, the texel of the next coarser
    /// level (faces of `ceil(res / 2)`) just across that edge, on the
    /// adjacent face: `[face][side][position along the edge]`, sides left
    /// (`i = 0`), right, top (`j = 0`), bottom; [`NO_TEXEL`] for none. Empty
    /// for a level with no coarser one.
    seams: Vec<u32>,
}

/// A texel without a seed: its dot product with any texel direction
/// (`w = 1`) is [`NO_SEED_SCORE`], below that of any unit seed (≥ −1).
const NO_SEED: Vec4 = Vec4::new(0.0, 0.0, 0.0, -4.0);
/// The score of [`NO_SEED`].
const NO_SEED_SCORE: f32 = -4.0;

/// No texel (in [`Level::seams`]).
const NO_TEXEL: u32 = u32::MAX;

impl Level {
    fn new(res: usize) -> Level {
        let n = 6 * res * res;
        let mut seams = Vec::new();
        if res > TOP_RES {
            let cr = res.div_ceil(2);
            let step = 2.0 / cr as f32;
            seams = vec![NO_TEXEL; 6 * 4 * res];
            for f in Face::ALL {
                for side in 0..4 {
                    for at in 0..res {
                        let (i, j, ds, dt) = match side {
                            0 => (0, at, -step, 0.0),
                            1 => (res - 1, at, step, 0.0),
                            2 => (at, 0, 0.0, -step),
                            _ => (at, res - 1, 0.0, step),
                        };
                        let (sc, tc) = crate::cubemap::texel_centre_coords(i, j, res);
                        if let Some((f2, s2, t2)) = crate::cubemap::try_dir_to_face(f.point(sc + ds, tc + dt)) {
                            let (ci, cj) = crate::cubemap::face_texel(s2, t2, cr);
                            seams[(f as usize * 4 + side) * res + at] = ((f2 as usize * cr + cj) * cr + ci) as u32;
                        }
                    }
                }
            }
        }
        Level {
            res,
            dirs: CubeGeometry::new(res).dirs.iter().map(|d| d.extend(1.0)).collect(),
            value: vec![Vec4::ZERO; n],
            seed: vec![NO_SEED; n],
            seams,
        }
    }
}

/// The fast composer. It keeps its buffers between calls.
#[derive(Debug)]
pub struct FastComposer {
    /// Threads each composition uses (1 to [`MAX_THREADS`]).
    threads: usize,
    /// Per-resolution tables for the last resolution used.
    geometry: Option<CubeGeometry>,
    /// Per part of a composition: its window of sums and its exact hits.
    parts: Vec<PartScratch>,
    /// Solid angle reached in each row (summed in row order, so the
    /// coverage does not depend on the parts).
    row_cover: Vec<f64>,
    /// The reached flags again as bits, [`words`] words a row (all faces'
    /// rows in order): the fill's last step visits only the texels not
    /// reached, by their bits, instead of testing every texel.
    reached_bits: Vec<u64>,
    /// Contributions across face edges: (texel, sums), sorted by texel
    /// before the rows are resolved.
    spill: Vec<(u32, DVec4)>,
    /// Exact hits across face edges: (texel, weight, radiance), sorted by
    /// texel before the rows are resolved.
    exact: Vec<(u32, f32, Vec3)>,
    /// Pyramid levels above the finest (index 0 is the first coarser one).
    levels: Vec<Level>,
    /// Per finest texel, `dot4` of its parent's centre (level 1) with its
    /// own direction: the score it seeds its parent with, the same for
    /// every composition at this resolution (empty without level 1).
    parent_score: Vec<f32>,
    /// Per level-1 texel, the score of its seed so far ([`NO_SEED_SCORE`]
    /// for none): the emitter compares a child's [`Self::parent_score`]
    /// with it, not two dot products.
    l1_best: Vec<f32>,
    /// One face's reached flags as rows of bits, with a border of
    /// [`LOCAL`] texels (the finest level's local search).
    rowbits: Vec<u64>,
    /// Which of two window texels is nearer by angle, per texel position
    /// of a face ([`LocalOrder`]; built at the first fill of a resolution:
    /// the first ring for [`FillMode::Pyramid`], every ring for
    /// [`FillMode::Local`]).
    local_order: LocalOrder,
    /// The valid samples placed on the cube, in input order.
    placed: Vec<Splat>,
    /// `texel << 32 | index into placed`, sorted, so the splat walks the
    /// accumulator in memory order (sampling orders such as the stratified
    /// one are deliberately incoherent in space).
    order: Vec<u64>,
    /// Scratch of the radix sort of [`Self::order`].
    order_tmp: Vec<u64>,
    /// The placed samples in [`Self::order`], side by side in the order the
    /// splat reads them (looking each up by index in the splat took a fifth
    /// of its time, measured: cache misses).
    sorted: Vec<Splat>,
    /// The exact fill's buckets and its samples ([`FillMode::Exact`] only).
    nearest: super::nearest::NearestFill,
    /// Scratch of [`Blend::Log`] (empty until it is asked for).
    log_blend: LogBlendScratch,
    /// Scratch of [`FillMode::Geometric`]'s pass (empty until it is asked
    /// for).
    geometric: super::geometric::GeometricFill,
}

/// A placed sample, as the splat reads it.
#[derive(Debug, Clone, Copy)]
struct Splat {
    /// Where it lies on the cube.
    p: Placed,
    /// Its weight factor: reliability times [`sharpness_weight`].
    r: f32,
    /// Its radiance.
    radiance: Vec3,
}

impl Default for FastComposer {
    /// A composer using [`DEFAULT_THREADS`] threads.
    fn default() -> FastComposer {
        FastComposer::with_threads(DEFAULT_THREADS)
    }
}

impl FastComposer {
    /// A composer with no buffers yet, one thread.
    fn empty() -> FastComposer {
        FastComposer {
            threads: 1,
            geometry: None,
            parts: Vec::new(),
            row_cover: Vec::new(),
            reached_bits: Vec::new(),
            spill: Vec::new(),
            exact: Vec::new(),
            levels: Vec::new(),
            parent_score: Vec::new(),
            l1_best: Vec::new(),
            rowbits: Vec::new(),
            local_order: LocalOrder::default(),
            placed: Vec::new(),
            order: Vec::new(),
            order_tmp: Vec::new(),
            log_blend: LogBlendScratch::default(),
            sorted: Vec::new(),
            nearest: super::nearest::NearestFill::default(),
            geometric: super::geometric::GeometricFill::default(),
        }
    }
}

impl FastComposer {
    fn prepare(&mut self, res: usize) {
        if self.geometry.as_ref().is_some_and(|g| g.res == res) {
            return;
        }
        let geo = CubeGeometry::new(res);
        self.levels = if res > TOP_RES { pyramid(res.div_ceil(2)) } else { Vec::new() };
        self.parent_score.clear();
        self.l1_best.clear();
        if let Some(l1) = self.levels.first() {
            let cr = l1.res;
            self.parent_score = (0..6 * res * res)
                .map(|k| {
                    let (f, j, i) = (k / (res * res), k / res % res, k % res);
                    dot4(l1.dirs[(f * cr + j / 2) * cr + i / 2], geo.dirs[k].extend(0.0))
                })
                .collect();
            self.l1_best = vec![NO_SEED_SCORE; l1.dirs.len()];
        }
        self.geometry = Some(geo);
    }
}

/// The levels of a pyramid from faces of `res` up to the top (faces of
/// [`TOP_RES`] or fewer), each half the previous (rounded up).
fn pyramid(res: usize) -> Vec<Level> {
    let mut levels = vec![Level::new(res)];
    let mut r = res;
    while r > TOP_RES {
        r = r.div_ceil(2);
        levels.push(Level::new(r));
    }
    levels
}

/// Where a splat's weighted contributions go.
trait Sink {
    /// Adds `c = (w u, w)` (signed) to texel `k`, at row `j` and column `i`
    /// of its face; `own`: the sample's own face (else an adjacent face,
    /// reached across an edge).
    fn add(&mut self, own: bool, j: usize, i: usize, k: usize, c: DVec4);
    /// Columns `[i0, i1]` of row `j` of the sample's own face (`own`) or an
    /// adjacent one are about to be given weight (called once a row
    /// segment, before its [`Sink::add`]s).
    fn touch(&mut self, own: bool, j: usize, i0: usize, i1: usize);
    /// [`Sink::touch`] for the columns of the bits of `run`, a run of at
    /// most 64 set bits from bit 0, from column `i0` on.
    #[inline(always)]
    fn touch_run(&mut self, own: bool, j: usize, i0: usize, run: u64) {
        self.touch(own, j, i0, i0 + run.count_ones() as usize - 1);
    }
    /// An exact hit of texel `k`: weight `r` (signed), radiance `v`.
    fn exact(&mut self, k: u32, r: f32, v: Vec3);
}

/// Sums kept for every texel (incremental composition: batches are added
/// and subtracted).
struct AccSink<'a> {
    /// Signed IDW sums per texel.
    acc: &'a mut [DVec4],
    /// IDW contributions per texel: whether a texel is reached must not
    /// depend on a sum that additions and subtractions leave at a rounding
    /// residue.
    count: &'a mut [i32],
    /// +1 when adding, -1 when subtracting.
    step: i32,
    /// Exact hits: (texel, signed weight, radiance).
    exact: &'a mut Vec<(u32, f32, Vec3)>,
}

impl Sink for AccSink<'_> {
    #[inline(always)]
    fn add(&mut self, _own: bool, _j: usize, _i: usize, k: usize, c: DVec4) {
        self.acc[k] += c;
        self.count[k] += self.step;
    }
    #[inline(always)]
    fn touch(&mut self, _own: bool, _j: usize, _i0: usize, _i1: usize) {}
    #[inline(always)]
    fn exact(&mut self, k: u32, r: f32, v: Vec3) {
        self.exact.push((k, r, v));
    }
}

/// Sums for a window of rows of one face (composition from scratch: the
/// samples arrive sorted by texel, so a row is final once the window has
/// passed it). Contributions across an edge go to a list instead.
struct WindowSink<'a> {
    /// `mask + 1` rows of sums; row `j` of the face lives in slot `j & mask`.
    rows: &'a mut [DVec4],
    /// Per slot, the columns given any weight as bits, [`words`] words a
    /// slot (column `i`: bit `i % 64` of word `i / 64`), so a row's resolve
    /// visits only those: a span from the first to the last would cover
    /// most of the row, as about 25 samples reach each one at the SV budget.
    used: &'a mut [u64],
    /// Slots minus one (a power of two minus one).
    mask: usize,
    /// Face resolution.
    res: usize,
    /// Contributions to adjacent faces: (texel, sums).
    spill: &'a mut Vec<(u32, DVec4)>,
    /// Exact hits: (texel, weight, radiance).
    exact: &'a mut Vec<(u32, f32, Vec3)>,
}

impl Sink for WindowSink<'_> {
    #[inline(always)]
    fn add(&mut self, own: bool, j: usize, i: usize, k: usize, c: DVec4) {
        if own {
            self.rows[(j & self.mask) * self.res + i] += c;
        } else {
            self.spill.push((k as u32, c));
        }
    }
    #[inline(always)]
    fn touch(&mut self, own: bool, j: usize, i0: usize, i1: usize) {
        if own {
            set_bits(&mut self.used[(j & self.mask) * words(self.res)..][..words(self.res)], i0, i1);
        }
    }
    #[inline(always)]
    fn touch_run(&mut self, own: bool, j: usize, i0: usize, run: u64) {
        if own {
            // The run shifted into its word, and what crosses into the next
            // (that word exists: the columns are on the face).
            let (at, b) = ((j & self.mask) * words(self.res) + i0 / 64, i0 % 64);
            self.used[at] |= run << b;
            if b > 0 && run >> (64 - b) != 0 {
                self.used[at + 1] |= run >> (64 - b);
            }
        }
    }
    #[inline(always)]
    fn exact(&mut self, k: u32, r: f32, v: Vec3) {
        self.exact.push((k, r, v));
    }
}

/// Which parts of a sample's splat to make.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Parts {
    /// Its own face and across edges.
    All,
    /// Its own face only.
    Own,
    /// Across edges only.
    Across,
}

/// Adds sample `s` to its own face and, within reach of an
/// edge, to the adjacent face unfolded about that edge (or only the `parts`
/// asked for); `sign` +1 adds, -1 takes the sample out again.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn splat_sample<S: Sink>(sink: &mut S, s: &Splat, res: usize, params: &ComposeParams, half: f32, sign: f64, parts: Parts) {
    let (radius, p) = (params.radius, &s.p);
    if parts != Parts::Across {
        splat_face(sink, s, p.face, p.px, p.py, res, radius, sign, true);
    }
    // Far from every edge (the common case) nothing crosses one: each edge
    // is `px`, `py`, `R - px` or `R - py` texels away (the margin covers
    // rounding; nearer samples take the exact test below).
    let r = res as f32;
    if parts == Parts::Own || p.px.min(p.py).min(r - p.px).min(r - p.py) + 0.5 > radius + 1e-3 {
        return;
    }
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
        splat_face(sink, s, f2, (sc + 1.0) * half, (tc + 1.0) * half, res, radius, sign, false);
    }
}

/// Adds sample `s` to the texels of `face` within Manhattan distance
/// `radius` of `(px, py)` (texel units; may lie off the face for an
/// unfolded neighbour).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn splat_face<S: Sink>(sink: &mut S, s: &Splat, face: Face, px: f32, py: f32, res: usize, radius: f32, sign: f64, own: bool) {
    let at = SplatAt::new(s, face, px, py, res, sign);
    if radius <= SMALL_RADIUS {
        splat_face_small(sink, s, &at, res, radius, sign, own);
    } else {
        splat_face_rows(sink, s, &at, res, radius, sign, own);
    }
}

/// Where one splat of a sample lands, as both walks of its texels read it.
#[derive(Clone, Copy)]
struct SplatAt {
    /// The face's first texel.
    base: usize,
    /// `(radiance, 1) * sign`: what one unit of weight adds to a texel's sums.
    u: DVec4,
    /// The texel column and row holding the sample (may lie off the face).
    ix: i32,
    /// See `ix`.
    iy: i32,
    /// The sample's offset within that texel, `[0, 1)` in each axis.
    fx: f32,
    /// See `fx`.
    fy: f32,
    /// The face resolution, signed.
    res_i: i32,
}

impl SplatAt {
    /// Sample `s` at `(px, py)` on `face` (faces of `res`), added with `sign`.
    #[inline(always)]
    fn new(s: &Splat, face: Face, px: f32, py: f32, res: usize, sign: f64) -> SplatAt {
        let (ix, iy) = (floor_exact(px), floor_exact(py));
        SplatAt {
            base: face as usize * res * res,
            u: s.radiance.as_dvec3().extend(1.0) * sign,
            ix,
            iy,
            fx: px - ix as f32,
            fy: py - iy as f32,
            res_i: res as i32,
        }
    }
}

/// [`splat_face`] for any radius, walked as row slices.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn splat_face_rows<S: Sink>(sink: &mut S, s: &Splat, at: &SplatAt, res: usize, radius: f32, sign: f64, own: bool) {
    let SplatAt { base, u, ix, iy, fx, fy, res_i } = *at;
    let r = s.r;
    // Offsets dj with |dj + 0.5 - fy| <= radius.
    for dj in -floor_exact(-(fy - 0.5 - radius))..=floor_exact(fy - 0.5 + radius) {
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
        let lo = -floor_exact(-(fx - 0.5 - rest));
        let hi = floor_exact(fx - 0.5 + rest);
        let i0 = (ix + lo).max(0);
        let i1 = (ix + hi).min(res_i - 1);
        if i0 > i1 {
            continue;
        }
        let row = base + j as usize * res;
        sink.touch(own, j as usize, i0 as usize, i1 as usize);
        let mut dx = (i0 - ix) as f32 + 0.5 - fx;
        for i in i0 as usize..=i1 as usize {
            let d = dx.abs() + dy;
            dx += 1.0;
            if d < EXACT_HIT {
                sink.exact((row + i) as u32, r * sign as f32, s.radiance);
                continue;
            }
            sink.add(own, j as usize, i, row + i, u * f64::from(r / d));
        }
    }
}

/// The largest radius [`splat_face_small`] takes: its texels lie in the
/// 5x5 texels around the sample's own.
const SMALL_RADIUS: f32 = 2.0;

/// [`splat_face`] for a radius of at most [`SMALL_RADIUS`] (the presets'
/// 2): the distances of a row's five candidate columns in one vector, its
/// columns within the radius as a mask (a contiguous run), their weights in
/// one division, instead of a range and a division per texel. The texels
/// and the order of their contributions are those of [`splat_face_rows`]
/// (test `small_splat_reaches_the_texels_of_the_general_one`); a distance
/// is `|dx| + dy` with `dx` computed directly rather than stepped, so a
/// weight may differ from it in the last bit.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn splat_face_small<S: Sink>(sink: &mut S, s: &Splat, at: &SplatAt, res: usize, radius: f32, sign: f64, own: bool) {
    let SplatAt { base, u, ix, iy, fx, fy, res_i } = *at;
    let r = s.r;
    // Columns ix - 2 ..= ix + 1 in `dx4`, ix + 2 in `dx5`.
    let dx4 = (Vec4::new(-1.5, -0.5, 0.5, 1.5) - Vec4::splat(fx)).abs();
    let dx5 = (2.5 - fx).abs();
    // Columns on the face, as a mask of the five: `ix - 2 + n` in
    // `[0, res)` for `lo <= n < hi`.
    let lo = (2 - ix).clamp(0, 5);
    let hi = (res_i + 2 - ix).clamp(0, 5);
    if hi <= lo {
        return;
    }
    let on_face = ((1u32 << hi) - 1) & !((1u32 << lo) - 1);
    // Only the sample's own texel (column `n = 2` of row `dj = 0`) can be
    // an exact hit: every other lies at least half a texel away. Its
    // distance, as the row's vector computes it (`dx4[2] + dy` at `dj = 0`).
    let own_hit = (0.5 - fx).abs() + (0.5 - fy).abs() < EXACT_HIT;
    // Rows `iy + dj` on the face.
    for dj in (-2).max(-iy)..=2.min(res_i - 1 - iy) {
        let j = iy + dj;
        // A row beyond the radius has no column within it (`m == 0`).
        let dy = (dj as f32 + 0.5 - fy).abs();
        let d4 = dx4 + Vec4::splat(dy);
        let d5 = dx5 + dy;
        let m = (d4.cmple(Vec4::splat(radius)).bitmask() | (u32::from(d5 <= radius) << 4)) & on_face;
        if m == 0 {
            continue;
        }
        let row = base + j as usize * res;
        let first = m.trailing_zeros();
        sink.touch_run(own, j as usize, (ix - 2 + first as i32) as usize, u64::from(m >> first));
        let w4 = (Vec4::splat(r) / d4).to_array();
        let w = [w4[0], w4[1], w4[2], w4[3], r / d5];
        let add = |sink: &mut S, n: i32| {
            let i = (ix - 2 + n) as usize;
            sink.add(own, j as usize, i, row + i, u * f64::from(w[n as usize]));
        };
        let near = if dj == 0 && own_hit { m & 1 << 2 } else { 0 };
        let mut bits = m & !near;
        if near != 0 {
            // In column order: the columns before the hit, the hit, the rest.
            let before = bits & (near - 1);
            for_lanes(before, |n| add(sink, n));
            sink.exact((row + ix as usize) as u32, r * sign as f32, s.radiance);
            bits &= !before;
        }
        for_lanes(bits, |n| add(sink, n));
    }
}

/// Calls `f(n)` for each set bit `n` of `bits`, lowest first.
#[inline(always)]
fn for_lanes(mut bits: u32, mut f: impl FnMut(i32)) {
    while bits != 0 {
        let n = bits.trailing_zeros() as i32;
        bits &= bits - 1;
        f(n);
    }
}

impl Composer for FastComposer {
    fn compose_as_given(
        &mut self,
        samples: &[Sample],
        params: &ComposeParams,
        clock: &mut dyn Clock,
        out: &mut Composition,
    ) -> Result<(), ComposeError> {
        if params.blend == Blend::Log {
            // Both passes with the base fill; the geometric pass, if asked
            // for, on the blend (not on the log pass's values).
            let mut blend = std::mem::take(&mut self.log_blend);
            let r = blend.compose(self, samples, &ComposeParams { fill: params.fill.base(), ..*params }, clock, out);
            self.log_blend = blend;
            r?;
            self.geometric_pass(params.fill, clock, out);
            return Ok(());
        }
        check(samples, params)?;
        let res = params.face_res;
        self.prepare(res);
        let mut lap = Lap::start(clock);
        let half = res as f32 * 0.5;
        self.place_sorted(samples, params);
        self.exact.clear();
        self.spill.clear();
        // Contributions across edges first (they may land on any face, in
        // any order): collected, then sorted by texel.
        {
            // Across edges only: no window rows are written.
            let mut sink = WindowSink { rows: &mut [], used: &mut [], mask: 0, res, spill: &mut self.spill, exact: &mut self.exact };
            for s in &self.sorted {
                splat_sample(&mut sink, s, res, params, half, 1.0, Parts::Across);
            }
        }
        self.spill.sort_by_key(|e| e.0);
        self.exact.sort_by_key(|e| e.0);
        let bounds = self.splat_bounds(res);
        let parts = bounds.len() - 1;
        let n = 6 * res * res;
        out.cubemap.res = res;
        out.cubemap.texels.resize(n, Vec3::ZERO);
        out.reached.resize(n, false);
        self.row_cover.resize(6 * res, 0.0);
        self.reached_bits.resize(6 * res * words(res), 0);
        if self.parts.len() < parts {
            self.parts.resize_with(parts, PartScratch::default);
        }
        let Some(geo) = self.geometry.as_ref() else { return Err(ComposeError::FaceRes(res)) };
        // Every per-row buffer split at the parts' bounds: each part owns
        // its rows of the map, of the reached flags, of the row coverage and
        // of pyramid levels 1 and 2.
        let mut l1_best = match self.levels.first().map(|l| l.res) {
            Some(lr) => split_at_bounds(&mut self.l1_best, &bounds.iter().map(|&g| coarse_row(g, res, lr)).collect::<Vec<_>>(), lr),
            None => bounds.windows(2).map(|_| &mut [][..]).collect(),
        }
        .into_iter();
        let (l1, l2) = match self.levels.as_mut_slice() {
            [] => (None, None),
            [a] => (Some(a), None),
            [a, b, ..] => (Some(a), Some(b)),
        };
        let mut l1_parts = level_parts(l1, &bounds, res);
        let mut l2_parts = level_parts(l2, &bounds, res);
        let texels = split_at_bounds(&mut out.cubemap.texels, &bounds, res);
        let reached = split_at_bounds(&mut out.reached, &bounds, res);
        let covers = split_at_bounds(&mut self.row_cover, &bounds, 1);
        let mut bits = split_at_bounds(&mut self.reached_bits, &bounds, words(res)).into_iter();
        let input = SplatInput { params, order: &self.order, sorted: &self.sorted, spill: &self.spill, exact: &self.exact };
        let mut jobs = Vec::with_capacity(parts);
        for ((((w, t), r), c), scratch) in bounds.windows(2).zip(texels).zip(reached).zip(covers).zip(&mut self.parts) {
            jobs.push(SplatJob {
                rows: (w[0], w[1]),
                em: Emitter::new(
                    t,
                    (r, bits.next().unwrap_or_default()),
                    c,
                    w[0],
                    (l1_parts.next().flatten(), l1_best.next().unwrap_or_default()),
                    &self.parent_score,
                    res,
                    geo,
                ),
                l2: l2_parts.next().flatten(),
                scratch,
            });
        }
        run_jobs(jobs, |job| job.run(&input));
        let covered: f64 = self.row_cover.iter().sum();
        let splat_ms = lap.lap_ms();
        self.finish(out, res, params.fill, covered, [splat_ms, 0.0], true, &mut lap);
        out.clipped_left_out = 0;
        Ok(())
    }
}

/// Runs `f` on every job: the first on this thread and each other one on
/// a thread of its own (scoped: all have finished on return). A job whose
/// thread cannot be created (the system's limit) runs on this thread: the
/// output is the same either way.
fn run_jobs<J: Send>(jobs: Vec<J>, f: impl Fn(J) + Sync) {
    let mut jobs = jobs.into_iter();
    let Some(first) = jobs.next() else { return };
    if jobs.len() == 0 {
        f(first);
        return;
    }
    // Each other job waits in a slot; its thread takes it, or this one does
    // if the thread could not be created.
    let slots: Vec<std::sync::Mutex<Option<J>>> = jobs.map(|j| std::sync::Mutex::new(Some(j))).collect();
    let take = |slot: &std::sync::Mutex<Option<J>>| slot.lock().ok().and_then(|mut j| j.take());
    let f = &f;
    std::thread::scope(|s| {
        let mut unspawned = Vec::new();
        for slot in &slots {
            let spawned = std::thread::Builder::new().name("gleam-compose".into()).spawn_scoped(s, move || {
                if let Some(job) = take(slot) {
                    f(job);
                }
            });
            if spawned.is_err() {
                unspawned.push(slot);
            }
        }
        f(first);
        for slot in unspawned {
            if let Some(job) = take(slot) {
                f(job);
            }
        }
    });
}

/// The row of a coarser level (faces of `cr`) holding the parents of the
/// rows from global row `g` of faces of `fr` on: each halving maps local
/// row `j` to `j / 2`. (`g` must be at a face-local row that each halving
/// keeps even, or a face's first row.)
fn coarse_row(g: usize, fr: usize, cr: usize) -> usize {
    let (f, mut j, mut r) = (g / fr, g % fr, fr);
    while r > cr {
        j /= 2;
        r = r.div_ceil(2);
    }
    f * cr + j
}

/// `v`, rows of `width` elements, split at the row `bounds` (the first 0,
/// the last the number of rows).
fn split_at_bounds<'a, T>(v: &'a mut [T], bounds: &[usize], width: usize) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len().saturating_sub(1));
    let mut rest = v;
    for w in bounds.windows(2) {
        let (a, b) = std::mem::take(&mut rest).split_at_mut((w[1] - w[0]) * width);
        out.push(a);
        rest = b;
    }
    out
}

/// The rows of one pyramid level that one part owns.
struct RowsMut<'a> {
    /// Face resolution of the level.
    res: usize,
    /// The level's texel directions (all faces).
    dirs: &'a [Vec4],
    /// First global row held (over all faces).
    g0: usize,
    /// One past the last.
    g1: usize,
    /// Seeds of those rows.
    seed: &'a mut [Vec4],
    /// Values of those rows.
    value: &'a mut [Vec4],
    /// The level's seam table ([`Level::seams`]).
    seams: &'a [u32],
}

/// `level`'s rows split for parts whose finest rows (faces of `res`) are
/// split at `bounds` (`None` for each part without the level).
fn level_parts<'a>(level: Option<&'a mut Level>, bounds: &[usize], res: usize) -> std::vec::IntoIter<Option<RowsMut<'a>>> {
    let Some(Level { res: lr, dirs, value, seed, seams }) = level else {
        return std::iter::repeat_with(|| None).take(bounds.len() - 1).collect::<Vec<_>>().into_iter();
    };
    let lb: Vec<usize> = bounds.iter().map(|&g| coarse_row(g, res, *lr)).collect();
    let s = split_at_bounds(seed, &lb, *lr);
    let v = split_at_bounds(value, &lb, *lr);
    lb.windows(2)
        .zip(s.into_iter().zip(v))
        .map(|(w, (seed, value))| Some(RowsMut { res: *lr, dirs, g0: w[0], g1: w[1], seed, value, seams }))
        .collect::<Vec<_>>()
        .into_iter()
}

/// What every part of the splat reads.
struct SplatInput<'a> {
    /// Composition parameters.
    params: &'a ComposeParams,
    /// Sample order by texel (see [`FastComposer::order`]).
    order: &'a [u64],
    /// The placed samples in that order.
    sorted: &'a [Splat],
    /// Contributions across edges, sorted by texel.
    spill: &'a [(u32, DVec4)],
    /// Exact hits across edges, sorted by texel.
    exact: &'a [(u32, f32, Vec3)],
}

/// One part of the splat: the rows it resolves and where their results go.
struct SplatJob<'a> {
    /// Global rows `[a, b)` of the map (over all faces).
    rows: (usize, usize),
    /// Writes the part's texels, reached flags, coverage and level-1 seeds.
    em: Emitter<'a>,
    /// The part's rows of level 2, pulled from its level-1 rows.
    l2: Option<RowsMut<'a>>,
    /// The part's window of sums and exact hits.
    scratch: &'a mut PartScratch,
}

impl SplatJob<'_> {
    /// Splats and resolves the part's rows, then pulls its level-2 rows.
    fn run(mut self, input: &SplatInput<'_>) {
        window_pass(self.rows, input, self.scratch, &mut self.em);
        if let (Some(l1), Some(l2)) = (self.em.l1.as_ref(), self.l2.as_mut()) {
            pull_rows(l1.seed, l1.value, l1.g0, l1.res, l2);
        }
    }
}

/// Per-part scratch of the window pass.
#[derive(Debug, Default)]
struct PartScratch {
    /// IDW sums, (sum w u_r, sum w u_g, sum w u_b, sum w), for a window of
    /// rows of the face being splatted (a few KiB: it stays in L1, where
    /// sums for every texel would not). All zero between rows.
    rows: Vec<DVec4>,
    /// Per window slot: the columns given any weight, as bits
    /// ([`WindowSink::used`]).
    used: Vec<u64>,
    /// Exact hits on the samples' own faces, made in texel order by the
    /// window pass.
    exact_own: Vec<(u32, f32, Vec3)>,
}

/// Sums the samples of one part's rows `[a, b)` (global) into a window of
/// rows and resolves each row as soon as the window has passed it (the
/// samples are sorted by texel, and a sample reaches rows within `reach` of
/// its own). A part that starts or ends inside a face also splats the
/// samples within reach of its rows from outside them, and throws away the
/// rows that are not its own: each texel gets every contribution in the
/// same order as with a single part, so the output does not depend on the
/// split.
fn window_pass((a, b): (usize, usize), input: &SplatInput<'_>, scratch: &mut PartScratch, em: &mut Emitter<'_>) {
    let params = input.params;
    let res = params.face_res;
    let half = res as f32 * 0.5;
    let reach = params.radius as usize + 1;
    let slots = (2 * reach + 2).next_power_of_two().min(res.next_power_of_two());
    let mask = slots - 1;
    scratch.rows.clear();
    scratch.rows.resize(slots * res, DVec4::ZERO);
    scratch.used.clear();
    scratch.used.resize(slots * words(res), 0);
    scratch.exact_own.clear();
    let PartScratch { rows, used, exact_own } = scratch;
    let mut rr = RowResolver {
        next_spill: input.spill.partition_point(|e| (e.0 as usize) < a * res),
        next_exact: input.exact.partition_point(|e| (e.0 as usize) < a * res),
        next_own: 0,
    };
    let order = input.order;
    for f in a / res..b.div_ceil(res) {
        // Rows [lo, hi) of this face are the part's; samples whose rows are
        // in [from, to) reach them.
        let (lo, hi) = (a.max(f * res) - f * res, b.min((f + 1) * res) - f * res);
        let (from, to) = (lo.saturating_sub(reach), (hi + reach).min(res));
        let key_hi = ((f * res + to) * res) as u64;
        let mut next = order.partition_point(|&o| (o >> 32) < ((f * res + from) * res) as u64);
        let mut flushed = from.saturating_sub(reach); // rows above were never written
        loop {
            // The next sample's row, if any.
            let home = (next < order.len() && (order[next] >> 32) < key_hi).then(|| ((order[next] >> 32) as usize / res) % res);
            // Rows more than `reach` above that sample's are final (all of
            // the part's after the last sample).
            let until = home.map_or(hi, |home| home.saturating_sub(reach).min(hi));
            while flushed < until {
                let slot = flushed & mask;
                if flushed < lo {
                    discard(rows, used, slot, res);
                } else {
                    let w = words(res);
                    resolve_row(&mut rows[slot * res..][..res], &mut used[slot * w..][..w], input, exact_own, &mut rr, (f, flushed), em);
                }
                flushed += 1;
            }
            if home.is_none() {
                break;
            }
            // The sample's own face only: its contributions across edges
            // are in the spill already.
            let mut sink = WindowSink { rows, used, mask, res, spill: &mut Vec::new(), exact: exact_own };
            splat_sample(&mut sink, &input.sorted[next], res, params, half, 1.0, Parts::Own);
            next += 1;
        }
        // Rows below the part's (another part resolves them).
        for slot in 0..slots {
            discard(rows, used, slot, res);
        }
    }
}

/// Clears window slot `slot` (faces of `res`) without resolving it.
fn discard(rows: &mut [DVec4], used: &mut [u64], slot: usize, res: usize) {
    let w = words(res);
    for_bits(&mut used[slot * w..][..w], |i| rows[slot * res + i] = DVec4::ZERO);
}

/// Words of column bits a row of `res` columns takes.
#[inline(always)]
fn words(res: usize) -> usize {
    res.div_ceil(64)
}

/// The `N` elements of `v` from `at` on as an array, if there are that many:
/// indices into it need no bounds check when the compiler can see them
/// below `N` (a bit position masked to 63, say).
#[inline(always)]
fn chunk<T, const N: usize>(v: &[T], at: usize) -> Option<&[T; N]> {
    v.get(at..at + N).and_then(|c| c.try_into().ok())
}

/// [`chunk`], mutable.
#[inline(always)]
fn chunk_mut<T, const N: usize>(v: &mut [T], at: usize) -> Option<&mut [T; N]> {
    v.get_mut(at..at + N).and_then(|c| c.try_into().ok())
}

/// Sets the bits of columns `i0..=i1` (`i0 <= i1`).
#[inline(always)]
fn set_bits(bits: &mut [u64], i0: usize, i1: usize) {
    let (w0, w1) = (i0 / 64, i1 / 64);
    let lo = u64::MAX << (i0 % 64);
    let hi = u64::MAX >> (63 - i1 % 64);
    if w0 == w1 {
        bits[w0] |= lo & hi;
    } else {
        bits[w0] |= lo;
        for b in &mut bits[w0 + 1..w1] {
            *b = u64::MAX;
        }
        bits[w1] |= hi;
    }
}

/// Calls `f` with each set column, in increasing order, and clears the bits.
#[inline(always)]
fn for_bits(bits: &mut [u64], mut f: impl FnMut(usize)) {
    for (w, b) in bits.iter_mut().enumerate() {
        let mut m = std::mem::take(b);
        while m != 0 {
            f(w * 64 + m.trailing_zeros() as usize);
            m &= m - 1;
        }
    }
}

/// Where the row resolves are in the sorted spill and exact-hit lists.
struct RowResolver {
    /// Next entry of the spill.
    next_spill: usize,
    /// Next entry of the exact hits across edges.
    next_exact: usize,
    /// Next entry of the exact hits on the samples' own faces.
    next_own: usize,
}

/// Where resolved texels go, in one pass: the map, the reached flags, the
/// covered solid angle of each row and level 1 of the fill pyramid (each
/// coarse texel keeps its reached child nearest to its centre). It holds
/// the rows from global row `g0` on (all of them, or one part's).
struct Emitter<'a> {
    /// The map's texels, from row `g0` on.
    texels: &'a mut [Vec3],
    /// The composition's reached flags, from row `g0` on.
    reached: &'a mut [bool],
    /// The same as bits ([`FastComposer::reached_bits`]), from row `g0` on.
    bits: &'a mut [u64],
    /// Solid angle emitted in each row, steradians, from row `g0` on.
    row_cover: &'a mut [f64],
    /// Solid angle emitted in the current row so far.
    covered: f64,
    /// The first global row held.
    g0: usize,
    /// Level 1 of the pyramid, the rows of the parents of those held
    /// (`None` when the finest level is the top).
    l1: Option<RowsMut<'a>>,
    /// The score of each of `l1`'s seeds so far (the same rows).
    l1_best: &'a mut [f32],
    /// Per finest texel, the score it seeds its parent with
    /// ([`FastComposer::parent_score`]).
    parent_score: &'a [f32],
    /// Face resolution.
    res: usize,
    /// Each finest texel's direction.
    dirs: &'a [Vec3],
    /// Solid angle of texel `(i, j)` of any face.
    solid_angle: &'a [f32],
}

impl<'a> Emitter<'a> {
    /// An emitter of the rows from global row `g0` on that `texels`,
    /// `reached` and `row_cover` hold, `l1` the rows of their parents;
    /// clears their reached flags and seeds.
    #[allow(clippy::too_many_arguments)]
    fn new(
        texels: &'a mut [Vec3],
        (reached, bits): (&'a mut [bool], &'a mut [u64]),
        row_cover: &'a mut [f64],
        g0: usize,
        (l1, l1_best): (Option<RowsMut<'a>>, &'a mut [f32]),
        parent_score: &'a [f32],
        res: usize,
        geo: &'a CubeGeometry,
    ) -> Emitter<'a> {
        reached.fill(false);
        bits.fill(0);
        row_cover.fill(0.0);
        let mut l1 = l1;
        if let Some(l) = l1.as_mut() {
            l.seed.fill(NO_SEED);
            l1_best.fill(NO_SEED_SCORE);
        }
        Emitter {
            texels,
            reached,
            bits,
            row_cover,
            covered: 0.0,
            g0,
            l1,
            l1_best,
            parent_score,
            res,
            dirs: &geo.dirs,
            solid_angle: &geo.solid_angle,
        }
    }

    /// Texel `k`, column `i` of row `j` of face `f`, is reached, with value `v`.
    #[inline(always)]
    fn emit(&mut self, f: usize, j: usize, i: usize, k: usize, v: Vec3) {
        let w = words(self.res);
        self.bits[(f * self.res + j - self.g0) * w + i / 64] |= 1 << (i % 64);
        self.emit_unmarked(f, j, i, k, v);
    }

    /// [`Self::emit`] but for the reached bit, which the caller sets
    /// ([`Self::mark`]).
    #[inline(always)]
    fn emit_unmarked(&mut self, f: usize, j: usize, i: usize, k: usize, v: Vec3) {
        let local = k - self.g0 * self.res;
        self.texels[local] = v;
        self.reached[local] = true;
        self.covered += f64::from(self.solid_angle[j * self.res + i]);
        if let Some(l1) = self.l1.as_mut() {
            // The reached child nearest to its parent's centre seeds the
            // parent (measured: lower log error than the first reached
            // child, docs/results.md).
            // The scores are `dot4(centre, seed)`, precomputed: the same
            // choice as `consider` makes.
            let cr = l1.res;
            let at = (f * cr + j / 2) * cr + i / 2 - l1.g0 * cr;
            take_if_nearer(
                self.parent_score[k],
                &mut self.l1_best[at],
                &mut l1.seed[at],
                &mut l1.value[at],
                self.dirs[k].extend(0.0),
                v.extend(0.0),
            );
        }
    }

    /// [`Self::emit_unmarked`] for the texels of word `q` of row `j` of face
    /// `f` whose bits are set in `m`, each taking `sum w u / sum w` from
    /// its sums in `row` (the row's window slot, cleared as it is read),
    /// in the same order and with the same arithmetic. Returns the bits of
    /// the texels reached (weight above zero), or `None`, touching
    /// nothing, unless the word is whole, the face even and level 1
    /// present: then every array is taken as a fixed-size chunk, so no
    /// index needs a bounds check (measured: about 30 instructions fewer a
    /// reached texel at the SV budget, 27.5 M over 30 compositions).
    #[inline(always)]
    fn emit_word(&mut self, (f, j, q): (usize, usize, usize), mut m: u64, row: &mut [DVec4]) -> Option<u64> {
        let res = self.res;
        let l1 = self.l1.as_mut()?;
        let cr = l1.res;
        if 2 * cr != res {
            return None;
        }
        let (k0, local0) = ((f * res + j) * res + q * 64, (f * res + j - self.g0) * res + q * 64);
        let at0 = (f * cr + j / 2 - l1.g0) * cr + q * 32;
        let sums: &mut [DVec4; 64] = chunk_mut(row, q * 64)?;
        let texels: &mut [Vec3; 64] = chunk_mut(self.texels, local0)?;
        let reached: &mut [bool; 64] = chunk_mut(self.reached, local0)?;
        let solid_angle: &[f32; 64] = chunk(self.solid_angle, j * res + q * 64)?;
        let parent_score: &[f32; 64] = chunk(self.parent_score, k0)?;
        let dirs: &[Vec3; 64] = chunk(self.dirs, k0)?;
        let best: &mut [f32; 32] = chunk_mut(self.l1_best, at0)?;
        let seed: &mut [Vec4; 32] = chunk_mut(l1.seed, at0)?;
        let value: &mut [Vec4; 32] = chunk_mut(l1.value, at0)?;
        let mut hit = 0u64;
        let mut covered = self.covered;
        while m != 0 {
            let t = m.trailing_zeros() as usize & 63;
            m &= m - 1;
            let a = std::mem::take(&mut sums[t]);
            if a.w > 0.0 {
                hit |= 1 << t;
                let v = (a.truncate() * (1.0 / a.w)).as_vec3();
                texels[t] = v;
                reached[t] = true;
                covered += f64::from(solid_angle[t]);
                let p = t >> 1;
                take_if_nearer(parent_score[t], &mut best[p], &mut seed[p], &mut value[p], dirs[t].extend(0.0), v.extend(0.0));
            }
        }
        self.covered = covered;
        Some(hit)
    }

    /// Sets the reached bits `bits` of word `q` of row `j` of face `f`.
    #[inline(always)]
    fn mark(&mut self, f: usize, j: usize, q: usize, bits: u64) {
        self.bits[(f * self.res + j - self.g0) * words(self.res) + q] |= bits;
    }

    /// Row `g` (global) is complete: records its covered solid angle.
    #[inline]
    fn end_row(&mut self, g: usize) {
        self.row_cover[g - self.g0] = std::mem::take(&mut self.covered);
    }
}

/// Resolves row `j` of face `f` from its window slot `row` (columns `span`
/// given weight), after adding the row's contributions from across edges:
/// each texel with weight takes `sum w u / sum w`, each exact hit the
/// reliability-weighted mean of its hits. Clears the slot. Exact hits on
/// the samples' own faces (`own`) in rows before this one are skipped
/// (rows another part resolves).
fn resolve_row(
    row: &mut [DVec4],
    used: &mut [u64],
    input: &SplatInput<'_>,
    own: &[(u32, f32, Vec3)],
    rr: &mut RowResolver,
    (f, j): (usize, usize),
    em: &mut Emitter<'_>,
) {
    let (spill, exact) = (input.spill, input.exact);
    let res = row.len();
    let k0 = (f * res + j) * res;
    let end = k0 + res;
    while rr.next_spill < spill.len() && (spill[rr.next_spill].0 as usize) < end {
        let (k, c) = spill[rr.next_spill];
        let i = (k - k0 as u32) as usize;
        row[i] += c;
        used[i / 64] |= 1 << (i % 64);
        rr.next_spill += 1;
    }
    while rr.next_own < own.len() && (own[rr.next_own].0 as usize) < k0 {
        rr.next_own += 1;
    }
    let in_row = |list: &[(u32, f32, Vec3)], at: usize| at < list.len() && (list[at].0 as usize) < end;
    if !in_row(exact, rr.next_exact) && !in_row(own, rr.next_own) {
        // The common case: IDW sums only.
        for (q, b) in used.iter_mut().enumerate() {
            let (mut m, mut hit) = (std::mem::take(b), 0u64);
            if let Some(hit) = em.emit_word((f, j, q), m, row) {
                em.mark(f, j, q, hit);
                continue;
            }
            while m != 0 {
                let i = q * 64 + m.trailing_zeros() as usize;
                m &= m - 1;
                let a = std::mem::take(&mut row[i]);
                if a.w > 0.0 {
                    hit |= 1 << (i % 64);
                    em.emit_unmarked(f, j, i, k0 + i, (a.truncate() * (1.0 / a.w)).as_vec3());
                }
            }
            em.mark(f, j, q, hit);
        }
        em.end_row(f * res + j);
        return;
    }
    used.fill(0);
    for (i, a) in row.iter_mut().enumerate() {
        let k = k0 + i;
        let a = std::mem::take(a);
        let (mut sw, mut su, mut hits) = (0.0f64, DVec3::ZERO, false);
        for (list, at) in [(exact, &mut rr.next_exact), (own, &mut rr.next_own)] {
            while *at < list.len() && list[*at].0 as usize == k {
                let (_, r, v) = list[*at];
                sw += f64::from(r);
                su += v.as_dvec3() * f64::from(r);
                hits = true;
                *at += 1;
            }
        }
        if hits {
            em.emit(f, j, i, k, (su / sw).as_vec3());
        } else if a.w > 0.0 {
            em.emit(f, j, i, k, (a.truncate() * (1.0 / a.w)).as_vec3());
        }
    }
    em.end_row(f * res + j);
}

/// Parts of a composition made on threads of their own: at most this many
/// (one part per thread).
pub const MAX_THREADS: usize = 16;

/// Threads a [`FastComposer`] uses by default: one. A scoped thread costs
/// tens of microseconds to spawn and join (`cargo bench -p gleam-core
/// --bench compose -- thread-spawn`: 77 µs on one of this project's
/// machines, 40 µs on another), twice a composition, where each part of an
/// SV composition takes 0.1 to 0.3 ms: on the first machine two threads took
/// longer than one, on the second less (`-- fast-threads`, docs/results.md).
/// So one thread is the default, whose time does not depend on the machine's
/// other cores, and [`super::plan::plan_threads`] measures whether more pay
/// here; [`FastComposer::with_threads`] and [`FastComposer::set_threads`]
/// take the count.
pub const DEFAULT_THREADS: usize = 1;

/// Faces smaller than this are composed in one part (a thread costs more
/// than it saves).
const MIN_RES_FOR_PARTS: usize = 32;

impl FastComposer {
    /// A composer that splits each composition over `threads` threads (the
    /// calling one and `threads - 1` scoped ones; clamped to 1 to
    /// [`MAX_THREADS`]). The output does not depend on the number of threads:
    /// each texel gets the same contributions in the same order (test
    /// `compose::fast_output_does_not_depend_on_threads`).
    #[must_use]
    pub fn with_threads(threads: usize) -> FastComposer {
        FastComposer { threads: threads.clamp(1, MAX_THREADS), ..FastComposer::empty() }
    }

    /// The number of threads each composition uses.
    #[must_use]
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Sets the threads of the next compositions (clamped as in
    /// [`FastComposer::with_threads`]), keeping the buffers.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.clamp(1, MAX_THREADS);
    }

    /// Global row bounds of the splat's parts (the first 0, the last `6 res`):
    /// about the same number of samples in each part, each bound at a
    /// face-local row that is a multiple of 4 (so the parts' rows of levels
    /// 1 and 2 of the pyramid are whole).
    fn splat_bounds(&self, res: usize) -> Vec<usize> {
        let rows = 6 * res;
        if self.threads <= 1 || res < MIN_RES_FOR_PARTS {
            return vec![0, rows];
        }
        // Cost of the rows before global row g: its samples (each splats
        // about a dozen texels) and a little per row.
        let cost = |g: usize| 16 * self.order.partition_point(|&o| ((o >> 32) as usize) < g * res) + g;
        let total = cost(rows);
        let mut bounds = vec![0];
        for t in 1..self.threads {
            let target = total * t / self.threads;
            let mut best = (usize::MAX, 0);
            for g in (0..rows).filter(|g| g % res % 4 == 0) {
                best = best.min((cost(g).abs_diff(target), g));
            }
            if best.1 > *bounds.last().unwrap_or(&0) {
                bounds.push(best.1);
            }
        }
        bounds.push(rows);
        bounds
    }

    /// Level-1 row bounds of the fill's last step (the first 0, the last all
    /// of level 1's rows): as many rows in each part.
    fn fill_bounds(&self, res: usize, l1_res: usize) -> Vec<usize> {
        let rows = 6 * l1_res;
        let parts = if self.threads <= 1 || res < MIN_RES_FOR_PARTS { 1 } else { self.threads };
        let mut bounds: Vec<usize> = (0..=parts).map(|t| rows * t / parts).collect();
        bounds.dedup();
        bounds
    }

    /// Places the valid samples on the cube: `placed` in input order, `order`
    /// their indices sorted by texel (ties in input order).
    fn place_sorted(&mut self, samples: &[Sample], params: &ComposeParams) {
        let res = params.face_res;
        self.order.clear();
        self.placed.clear();
        self.nearest.srcs.clear();
        for s in samples {
            if !sample_is_valid(s) {
                continue;
            }
            let r = s.reliability * sharpness_weight(s, res, params);
            if params.fill.base() == FillMode::Exact {
                self.nearest.srcs.push(super::nearest::Src::new(s, r));
            }
            if let Some(p) = place(s.dir, res) {
                self.placed.push(Splat { p, r, radiance: s.radiance });
            }
        }
        self.order.extend(self.placed.iter().enumerate().map(|(n, s)| {
            let p = &s.p;
            let key = (p.face as usize * res + (p.py as usize).min(res - 1)) * res + (p.px as usize).min(res - 1);
            ((key as u64) << 32) | n as u64
        }));
        radix_sort_by_texel(&mut self.order, &mut self.order_tmp, 6 * res * res);
        self.sorted.clear();
        self.sorted.extend(self.order.iter().map(|&o| self.placed[(o & 0xffff_ffff) as usize]));
    }

    /// After the reached texels were emitted (covering `covered`
    /// steradians; with level 2 of the pyramid pulled already when
    /// `l2_pulled`): fills the rest, writes the coverage and the stage
    /// times.
    #[allow(clippy::too_many_arguments)]
    fn finish(
        &mut self,
        out: &mut Composition,
        res: usize,
        mode: FillMode,
        covered: f64,
        [splat_ms, resolve_ms]: [f64; 2],
        l2_pulled: bool,
        lap: &mut Lap<'_>,
    ) {
        self.fill(&mut out.cubemap.texels, &out.reached, res, mode.base(), l2_pulled);
        if mode == FillMode::Geometric {
            self.geometric.apply(out);
        }
        let fill_ms = lap.lap_ms();
        out.coverage = (covered / (4.0 * std::f64::consts::PI)) as f32;
        out.times = StageTimes { splat_ms, resolve_ms, fill_ms, ..StageTimes::default() };
    }

    /// [`FillMode::Geometric`]'s pass on a finished composition (the log
    /// blend's), its time added to the fill's; nothing for other modes.
    fn geometric_pass(&mut self, mode: FillMode, clock: &mut dyn Clock, out: &mut Composition) {
        if mode == FillMode::Geometric {
            let t0 = clock.now_s();
            self.geometric.apply(out);
            out.times.fill_ms += (clock.now_s() - t0) * 1e3;
        }
    }
}

/// Sorts `order` (`texel << 32 | index`, the indices distinct and
/// increasing, texels below `texels`) as `sort_unstable` would: a stable
/// least-significant-digit radix sort of the texels, 11 bits a pass (two
/// passes up to faces of 836 texels), in time linear in the entries.
/// `tmp` is scratch.
fn radix_sort_by_texel(order: &mut Vec<u64>, tmp: &mut Vec<u64>, texels: usize) {
    const BITS: u32 = 11;
    let key_bits = usize::BITS - texels.saturating_sub(1).leading_zeros();
    tmp.clear();
    tmp.resize(order.len(), 0);
    let mut count = [0usize; 1 << BITS];
    let mut shift = 32;
    while shift < 32 + key_bits {
        count.fill(0);
        for &o in order.iter() {
            count[((o >> shift) & ((1 << BITS) - 1)) as usize] += 1;
        }
        let mut at = 0;
        for c in &mut count {
            at += std::mem::replace(c, at);
        }
        for &o in order.iter() {
            let d = ((o >> shift) & ((1 << BITS) - 1)) as usize;
            tmp[count[d]] = o;
            count[d] += 1;
        }
        std::mem::swap(order, tmp);
        shift += BITS;
    }
}

/// The candidate seed `(s, v)` replaces `(seed, value)` when it is nearer to
/// `d` (`d.w = 1`, so [`NO_SEED`] scores −4, below any seed): selects, not
/// branches, as which candidate wins is unpredictable. Ties keep the first.
#[inline(always)]
fn consider(d: Vec4, best: &mut f32, seed: &mut Vec4, value: &mut Vec4, s: Vec4, v: Vec4) {
    take_if_nearer(dot4(d, s), best, seed, value, s, v);
}

/// The candidate seed `(s, v)`, whose score is `score`, replaces `(seed,
/// value)` when it scores above `best` ([`consider`] with the score given:
/// the level-1 seeding precomputes it).
#[inline(always)]
fn take_if_nearer(score: f32, best: &mut f32, seed: &mut Vec4, value: &mut Vec4, s: Vec4, v: Vec4) {
    let m = Vec4::splat(score).cmpgt(Vec4::splat(*best));
    *best = larger(*best, score);
    *seed = Vec4::select(m, s, *seed);
    *value = Vec4::select(m, v, *value);
}

/// The larger of two scores: `b` when `b > a`, else `a` (one `maxss`;
/// `f32::max` also orders NaN, which no score is, in five more
/// instructions).
#[inline(always)]
fn larger(a: f32, b: f32) -> f32 {
    if b > a {
        b
    } else {
        a
    }
}

/// `d · s`, summed in the order of `Vec3::dot` (then `w`), not as a SIMD
/// horizontal sum: the fill's choices must not depend on the summation order.
/// Measured: with one centre-first view most of the sphere is filled across
/// near-ties, and the SIMD order moved the mean SH error of that case from
/// 1.32 to 1.68 (`gleam-sim compare-models --views 1`).
#[inline(always)]
fn dot4(d: Vec4, s: Vec4) -> f32 {
    d.x * s.x + d.y * s.y + d.z * s.z + d.w * s.w
}

/// [`dot4`] of `d` with each of `s`, four at once: lane `n` is
/// `d.x s[n].x + d.y s[n].y + d.z s[n].z + d.w s[n].w` summed in that
/// order, the same as `dot4(d, s[n])` bit for bit.
#[inline(always)]
fn dot4x4(d: Vec4, s: [Vec4; 4]) -> Vec4 {
    // The seeds' x, y, z and w as four lanes each: a 4x4 transpose (eight
    // shuffles), not sixteen lane inserts.
    let t = glam::Mat4::from_cols(s[0], s[1], s[2], s[3]).transpose();
    Vec4::splat(d.x) * t.x_axis + Vec4::splat(d.y) * t.y_axis + Vec4::splat(d.z) * t.z_axis + Vec4::splat(d.w) * t.w_axis
}

/// Of the four seeds `seed` (values `value`), the one nearest to `d`
/// (ties: the first), as four [`consider`]s in turn from no seed would
/// choose: four independent dot products and a tree of comparisons giving
/// the winner's index, rather than a chain of [`consider`]s (selecting the
/// index, then reading the winner, runs 1 % fewer instructions in the SV
/// composition than selecting the seeds and values themselves, by
/// callgrind, the same output). With no seed among them it returns no seed
/// (`seed[0]`) and `value[0]`, a value nothing reads.
#[inline(always)]
fn nearest_of(d: Vec4, seed: [Vec4; 4], value: [Vec4; 4]) -> (f32, Vec4, Vec4) {
    let score = dot4x4(d, seed).to_array();
    // The winner's index, by integer selects (no branch: which one wins is
    // unpredictable), then one read of each array.
    let i01 = usize::from(score[1] > score[0]);
    let b01 = larger(score[0], score[1]);
    let i23 = 2 + usize::from(score[3] > score[2]);
    let b23 = larger(score[2], score[3]);
    let hi = usize::from(b23 > b01).wrapping_neg();
    let i = (i01 & !hi) | (i23 & hi);
    // An all-empty neighbourhood stays empty.
    (larger(larger(b01, b23), NO_SEED_SCORE), seed[i & 3], value[i & 3])
}

/// Each coarse texel of the rows `out` holds takes, of its children's seeds,
/// the one nearest to its own centre. `fine_seed` and `fine_value` hold the
/// fine level's rows (faces of `fr`) from global row `fg0` on, all the
/// children of `out`'s rows among them.
fn pull_rows(fine_seed: &[Vec4], fine_value: &[Vec4], fg0: usize, fr: usize, out: &mut RowsMut<'_>) {
    let cr = out.res;
    for g in out.g0..out.g1 {
        let (f, j) = (g / cr, g % cr);
        let rows = [2 * j, (2 * j + 1).min(fr - 1)];
        // The two fine rows and this coarse row, sliced once a row, so that
        // a texel's reads and writes need no bounds check.
        let (r0, r1) = ((f * fr + rows[0] - fg0) * fr, (f * fr + rows[1] - fg0) * fr);
        let (s0, s1, v0, v1) = (&fine_seed[r0..][..fr], &fine_seed[r1..][..fr], &fine_value[r0..][..fr], &fine_value[r1..][..fr]);
        let local = (g - out.g0) * cr;
        let (oseed, ovalue) = (&mut out.seed[local..][..cr], &mut out.value[local..][..cr]);
        for (i, &d) in out.dirs[g * cr..][..cr].iter().enumerate() {
            let (mut best, mut seed, mut value) = (NO_SEED_SCORE, NO_SEED, Vec4::ZERO);
            if rows[1] != rows[0] && 2 * i + 1 < fr {
                // All four children: their scores at once, then the same
                // choices as four `consider`s in turn.
                let (a, b) = (2 * i, 2 * i + 1);
                let (_, seed, value) = nearest_of(d, [s0[a], s0[b], s1[a], s1[b]], [v0[a], v0[b], v1[a], v1[b]]);
                (oseed[i], ovalue[i]) = (seed, value);
                continue;
            }
            for (n, &fj) in rows.iter().enumerate() {
                if n == 1 && fj == rows[0] {
                    break;
                }
                let frow = (f * fr + fj - fg0) * fr;
                for fi in 2 * i..(2 * i + 2).min(fr) {
                    consider(d, &mut best, &mut seed, &mut value, fine_seed[frow + fi], fine_value[frow + fi]);
                }
            }
            (oseed[i], ovalue[i]) = (seed, value);
        }
    }
}

/// All rows of `level`.
fn all_rows(level: &mut Level) -> RowsMut<'_> {
    let Level { res, dirs, value, seed, seams } = level;
    RowsMut { res: *res, dirs, g0: 0, g1: 6 * *res, seed, value, seams }
}

/// Each texel of `coarse` takes, of its children's seeds in `fine`, the one
/// nearest to its own centre.
fn pull(fine: &Level, coarse: &mut Level) {
    pull_rows(&fine.seed, &fine.value, 0, fine.res, &mut all_rows(coarse));
}

/// Every texel of the rows `fine` holds without a seed takes the nearest of
/// the seeds of its parent and the parent's three neighbours on its side
/// (clamped to the face) and, on a face edge, of the coarse texels across
/// the edge.
fn push_rows(fine: &mut RowsMut<'_>, coarse: &Level) {
    let fr = fine.res;
    for g in fine.g0..fine.g1 {
        let (f, j) = (g / fr, g % fr);
        let row = (g - fine.g0) * fr;
        let rows = CoarseRows::new(coarse, f, j);
        // The texels without a seed, 64 at a time, by bits (which they are
        // is unpredictable: no branch per texel).
        for i0 in (0..fr).step_by(64) {
            let mut m =
                fine.seed[row + i0..row + (i0 + 64).min(fr)].iter().enumerate().fold(0u64, |m, (n, s)| m | (u64::from(s.w != 0.0) << n));
            while m != 0 {
                let i = i0 + m.trailing_zeros() as usize;
                m &= m - 1;
                let (seed, value) = seed_from_coarse(fine.dirs[g * fr + i], (f, i, j), fr, fine.seams, coarse, rows);
                fine.seed[row + i] = seed;
                fine.value[row + i] = value;
            }
        }
    }
}

/// For texel `(i, j)` of face `f` (faces of `fr`, direction `d`) without a
/// seed: the nearest of the seeds of its parent in `coarse` and the
/// parent's three neighbours on its side (clamped to the face) and, on a
/// face edge, of the coarse texels across the edge (`seams`, the fine
/// level's [`Level::seams`]). Returns the seed and its value.
/// `rows` are [`CoarseRows::new`]`(coarse, f, j)`.
#[inline(always)]
fn seed_from_coarse(
    d: Vec4,
    (f, i, j): (usize, usize, usize),
    fr: usize,
    seams: &[u32],
    coarse: &Level,
    rows: CoarseRows<'_>,
) -> (Vec4, Vec4) {
    let cr = coarse.res;
    let pi = (i / 2).min(cr - 1);
    // The neighbour on the texel's side, chosen by index rather than by a
    // branch: the parity of the next texel without a seed is unpredictable.
    let qi = [pi.saturating_sub(1), (pi + 1).min(cr - 1)][i % 2];
    let CoarseRows { seed: [ps, qs], value: [pv, qv] } = rows;
    let (mut best, mut seed, mut value) = nearest_of(d, [ps[pi], ps[qi], qs[pi], qs[qi]], [pv[pi], pv[qi], qv[pi], qv[qi]]);
    if j == 0 || j == fr - 1 || i == 0 || i == fr - 1 {
        // Seeds cross seams at every level: the coarse texels just across
        // each edge this texel touches.
        let sides = [(i == 0, 0, j), (i == fr - 1, 1, j), (j == 0, 2, i), (j == fr - 1, 3, i)];
        for (on, side, at) in sides {
            let c = if on { seams[(f * 4 + side) * fr + at] } else { NO_TEXEL };
            if c != NO_TEXEL {
                consider(d, &mut best, &mut seed, &mut value, coarse.seed[c as usize], coarse.value[c as usize]);
            }
        }
    }
    (seed, value)
}

/// The rows of a coarse level that the texels of one fine row (row `j` of
/// face `f`) take their seeds from ([`seed_from_coarse`]): their parents'
/// row and the next row on their side (clamped to the face), seeds and
/// values, each a whole row. Sliced once a row, so that a texel's eight
/// reads need no bounds check.
#[derive(Clone, Copy)]
struct CoarseRows<'a> {
    /// The seeds of the parents' row and of the other row.
    seed: [&'a [Vec4]; 2],
    /// Their values.
    value: [&'a [Vec4]; 2],
}

impl<'a> CoarseRows<'a> {
    #[inline(always)]
    fn new(coarse: &'a Level, f: usize, j: usize) -> CoarseRows<'a> {
        let cr = coarse.res;
        let pj = (j / 2).min(cr - 1);
        let qj = if j % 2 == 1 { (pj + 1).min(cr - 1) } else { pj.saturating_sub(1) };
        let (prow, qrow) = ((f * cr + pj) * cr, (f * cr + qj) * cr);
        CoarseRows {
            seed: [&coarse.seed[prow..][..cr], &coarse.seed[qrow..][..cr]],
            value: [&coarse.value[prow..][..cr], &coarse.value[qrow..][..cr]],
        }
    }
}

/// The last step but one of the fill for one part: its rows of level 1
/// take their seeds from level 2 ([`push_rows`]).
struct FillJob<'a> {
    /// The part's rows of level 1.
    l1: RowsMut<'a>,
}

impl FastComposer {
    /// Writes every texel not `reached` from a pyramid of nearest seeds
    /// whose level 1 the emitter built from the reached texels (and level 2
    /// from level 1 already when `l2_pulled`).
    fn fill(&mut self, texels: &mut [Vec3], reached: &[bool], res: usize, mode: FillMode, l2_pulled: bool) {
        let Some(geo) = self.geometry.as_ref() else { return };
        if mode == FillMode::Exact {
            self.nearest.fill(texels, reached, &geo.dirs, res);
            return;
        }
        if self.levels.is_empty() {
            // The finest level is the top: nearest fill directly.
            let n = texels.len();
            let mut top = Level {
                res,
                dirs: geo.dirs.iter().map(|d| d.extend(1.0)).collect(),
                value: vec![Vec4::ZERO; n],
                seed: vec![NO_SEED; n],
                seams: Vec::new(),
            };
            for k in (0..n).filter(|&k| reached[k]) {
                top.value[k] = texels[k].extend(0.0);
                top.seed[k] = geo.dirs[k].extend(0.0);
            }
            nearest_fill(&mut top);
            for (t, v) in texels.iter_mut().zip(&top.value) {
                *t = v.truncate();
            }
            return;
        }
        let mut levels = std::mem::take(&mut self.levels);
        for l in if l2_pulled { 2 } else { 1 }..levels.len() {
            let (lo, hi) = levels.split_at_mut(l);
            pull(&lo[l - 1], &mut hi[0]);
        }
        if let Some(top) = levels.last_mut() {
            nearest_fill(top);
        }
        for l in (1..levels.len().saturating_sub(1)).rev() {
            let (lo, hi) = levels.split_at_mut(l + 1);
            push_rows(&mut all_rows(&mut lo[l]), &hi[0]);
        }
        // Level 1 in parts, then the finest level.
        let (first, rest) = levels.split_at_mut(1);
        let l1 = &mut first[0];
        let l1_res = l1.res;
        let bounds = self.fill_bounds(res, l1_res);
        let l2 = rest.first();
        {
            let Level { res: lr, dirs, value, seed, seams } = &mut *l1;
            let s = split_at_bounds(seed, &bounds, *lr);
            let v = split_at_bounds(value, &bounds, *lr);
            let mut jobs = Vec::with_capacity(bounds.len() - 1);
            for (w, (seed, value)) in bounds.windows(2).zip(s.into_iter().zip(v)) {
                jobs.push(FillJob { l1: RowsMut { res: *lr, dirs, g0: w[0], g1: w[1], seed, value, seams } });
            }
            run_jobs(jobs, |mut job| {
                if let Some(l2) = l2 {
                    push_rows(&mut job.l1, l2);
                }
            });
        }
        // (FillMode::Exact returned above.)
        match mode {
            FillMode::Local => self.local_search(texels, res, &levels[0]),
            _ => self.ring_fill(texels, res, &levels[0]),
        }
        self.levels = levels;
    }

    /// The finest level of [`FillMode::Pyramid`]: a texel not reached takes
    /// the value of the nearest by angle of its four neighbours on its face
    /// that were reached, if any (the first ring of [`FillMode::Local`]'s
    /// search, [`LocalOrder`]), else its parent's seed value, from `l1`.
    /// Decided by bits, 64 texels at a time, as [`Self::local_search`]: the
    /// neighbours are the rows of reached bits shifted by one. (At the SV
    /// budget on a 128 px map 27 473 of 68 003 holes have a reached
    /// neighbour; the parent's seed is within about a parent texel of the
    /// nearest, docs/results.md.)
    fn ring_fill(&mut self, texels: &mut [Vec3], res: usize, l1: &Level) {
        let cr = l1.res;
        if self.local_order.res != res {
            self.local_order = LocalOrder::new(res, 1);
        }
        let beats = &self.local_order.beats;
        let fw = words(res);
        let valid = |q: usize| valid_bits(res, q);
        // The first ring in bit order (up, left, right, down), as texel
        // offsets: codes `0 << 3 | a` of `LocalOrder::offsets`.
        let offsets: [isize; 4] = std::array::from_fn(|a| self.local_order.offsets[a]);
        let none = vec![0u64; fw];
        for f in 0..6 {
            for j in 0..res {
                let g = f * res + j;
                let prow = &l1.value[(f * cr + (j / 2).min(cr - 1)) * cr..][..cr];
                let row = &self.reached_bits[g * fw..][..fw];
                let up = if j > 0 { &self.reached_bits[(g - 1) * fw..][..fw] } else { &none[..] };
                let down = if j + 1 < res { &self.reached_bits[(g + 1) * fw..][..fw] } else { &none[..] };
                let row0 = g * res;
                for q in 0..fw {
                    let b = row[q] & valid(q);
                    let holes = !b & valid(q);
                    if holes == 0 {
                        continue;
                    }
                    // Bit i: texel i - 1 (left), i + 1 (right) reached.
                    let left = (b << 1) | if q > 0 { row[q - 1] >> 63 } else { 0 };
                    let right = (b >> 1) | if q + 1 < fw { (row[q + 1] & valid(q + 1)) << 63 } else { 0 };
                    let cand = [holes & up[q], holes & left, holes & right, holes & down[q]];
                    let (sel, any) = ring_pick::<4>(cand, &beats[(j * fw + q) * LOCAL_PAIRS..][..6]);
                    // Which neighbour, as two bit planes (code `p0 | p1 << 1`),
                    // then the holes of each code in turn: the sources are
                    // reached texels, so the order of the copies is free.
                    let (p0, p1) = (sel[1] | sel[3], sel[2] | sel[3]);
                    let codes = [any & !p0 & !p1, any & p0 & !p1, any & !p0 & p1, any & p0 & p1];
                    for (&m, &off) in codes.iter().zip(&offsets) {
                        let mut m = m;
                        while m != 0 {
                            let k = row0 + q * 64 + m.trailing_zeros() as usize;
                            m &= m - 1;
                            texels[k] = texels[k.wrapping_add_signed(off)];
                        }
                    }
                    copy_parents(&mut texels[row0..row0 + res], q, holes & !any, prow);
                }
            }
        }
    }

    /// The finest level of [`FillMode::Local`]: a texel not reached takes the
    /// value of the reached texel of its face nearest to it by angle within
    /// [`LOCAL`] texels (ring by ring of equal distance on the face; within a
    /// ring by angle, [`LocalOrder`]), else its parent's seed value.
    ///
    /// Everything is decided by bits, 64 texels at a time (which neighbours
    /// are reached is unpredictable: bits, not branches): a ring's offset
    /// is a shift of the face's rows of reached bits (padded by [`LOCAL`]),
    /// and of the holes that have some reached texel in the ring, those
    /// that take the texel at offset `a` are the ones where no other
    /// reached texel of the ring is nearer ([`LocalOrder::beats`]). Then
    /// each hole copies its one texel. (At the SV budget on a 128 px map
    /// 61 094 of 68 003 holes have a reached texel within reach, most of
    /// them in the first ring.)
    fn local_search(&mut self, texels: &mut [Vec3], res: usize, l1: &Level) {
        let cr = l1.res;
        if self.local_order.res != res || self.local_order.built < LOCAL_RINGS.len() {
            self.local_order = LocalOrder::new(res, LOCAL_RINGS.len());
        }
        let order = &self.local_order;
        let fw = words(res);
        // Padded rows: bit `i + LOCAL` of row `j + LOCAL` is texel (i, j).
        let words = (res + 2 * LOCAL).div_ceil(64) + 1;
        self.rowbits.clear();
        self.rowbits.resize((res + 2 * LOCAL) * words, 0);
        for f in 0..6 {
            let base = f * res * res;
            self.rowbits.fill(0);
            for j in 0..res {
                let src = &self.reached_bits[(f * res + j) * fw..][..fw];
                let row = &mut self.rowbits[(j + LOCAL) * words..][..words];
                let mut carry = 0;
                for (q, (&b, r)) in src.iter().zip(row.iter_mut()).enumerate() {
                    let b = b & valid_bits(res, q);
                    *r = (b << LOCAL) | carry;
                    carry = b >> (64 - LOCAL);
                }
                row[fw] |= carry;
            }
            for j in 0..res {
                let prow = &l1.value[(f * cr + (j / 2).min(cr - 1)) * cr..][..cr];
                let brow = &self.reached_bits[(f * res + j) * fw..][..fw];
                let row0 = base + j * res;
                for (q, &b) in brow.iter().enumerate() {
                    let i0 = q * 64;
                    // 128 bits of each window row from column i0 - LOCAL on:
                    // offset (di, dj) of texel i0 + t is bit t of
                    // `rows[dj + LOCAL] >> (di + LOCAL)`.
                    let rows: [u128; 2 * LOCAL + 1] = std::array::from_fn(|dj| {
                        let row = &self.rowbits[(j + dj) * words..][..words];
                        u128::from(row[q]) | (u128::from(row[q + 1]) << 64)
                    });
                    let at = |(di, dj): (isize, isize)| (rows[(dj + LOCAL as isize) as usize] >> (di + LOCAL as isize)) as u64;
                    let mut holes = !b & valid_bits(res, q);
                    // Per hole, which ring and which offset of it: bit
                    // planes of a 6-bit code (ring << 3 | offset).
                    let mut planes = [0u64; 6];
                    let near_start = holes;
                    let beats = &order.beats[(j * fw + q) * LOCAL_PAIRS..][..LOCAL_PAIRS];
                    let mut pair = 0;
                    for (r, ring) in order.rings.iter().enumerate() {
                        if holes == 0 {
                            break;
                        }
                        let n = LOCAL_RING_SIZES[r];
                        let (sel, any) = if n == 4 {
                            ring_pick::<4>(std::array::from_fn(|a| holes & at(ring[a])), &beats[pair..])
                        } else {
                            ring_pick::<8>(std::array::from_fn(|a| holes & at(ring[a])), &beats[pair..])
                        };
                        for (a, &m) in sel.iter().enumerate() {
                            for (bit, plane) in planes[..3].iter_mut().enumerate() {
                                if a >> bit & 1 == 1 {
                                    *plane |= m;
                                }
                            }
                        }
                        for (bit, plane) in planes[3..].iter_mut().enumerate() {
                            if r >> bit & 1 == 1 {
                                *plane |= any;
                            }
                        }
                        holes &= !any;
                        pair += n * (n - 1) / 2;
                    }
                    // Each hole with a reached texel within reach copies it
                    // (one loop: a loop per offset mispredicted its exits).
                    let mut near = near_start & !holes;
                    while near != 0 {
                        let t = near.trailing_zeros() as usize;
                        near &= near - 1;
                        let code = planes.iter().enumerate().fold(0usize, |c, (bit, &p)| c | (((p >> t) & 1) as usize) << bit);
                        let k = row0 + i0 + t;
                        texels[k] = texels[k.wrapping_add_signed(order.offsets[code & 63])];
                    }
                    // Nothing within reach: the parent's seed.
                    copy_parents(&mut texels[row0..row0 + res], q, holes, prow);
                }
            }
        }
    }
}

/// The texels of word `q` of one face row `row` (its parents' row of level 1
/// `prow`) whose bits are set in `holes` take their parent's seed value.
#[inline(always)]
fn copy_parents(row: &mut [Vec3], q: usize, mut holes: u64, prow: &[Vec4]) {
    let (res, cr) = (row.len(), prow.len());
    // A whole word of texels with their 32 parents (an even face):
    // fixed-size chunks, so no index needs a bounds check.
    if 2 * cr == res {
        if let (Some(t), Some(parents)) = (chunk_mut::<_, 64>(row, q * 64), chunk::<_, 32>(prow, q * 32)) {
            while holes != 0 {
                let i = holes.trailing_zeros() as usize & 63;
                holes &= holes - 1;
                t[i] = parents[i >> 1].truncate();
            }
            return;
        }
    }
    while holes != 0 {
        let i = q * 64 + holes.trailing_zeros() as usize;
        holes &= holes - 1;
        row[i] = prow[(i / 2).min(cr - 1)].truncate();
    }
}

/// The mask of the valid bits of word `q` of a row of `res` bits.
#[inline(always)]
fn valid_bits(res: usize, q: usize) -> u64 {
    let n = res - (q * 64).min(res);
    if n >= 64 {
        u64::MAX
    } else {
        (1u64 << n) - 1
    }
}

/// The order of the texels of [`FillMode::Local`]'s window by angle, for
/// every texel position of a face (the same on every face: a face's
/// directions are `(s, t, 1)` normalized, up to a rotation).
#[derive(Debug, Default, Clone)]
struct LocalOrder {
    /// Face resolution (0: not built).
    res: usize,
    /// The rings whose [`Self::beats`] are built (the first this many).
    built: usize,
    /// The rings of [`LOCAL_RINGS`], each its offsets `(di, dj)` in bit
    /// order ([`LOCAL_RING_SIZES`] of them).
    rings: Vec<Vec<(isize, isize)>>,
    /// Per code `ring << 3 | offset`, the offset in texels `dj res + di`.
    offsets: Vec<isize>,
    /// For each face row `j` and word `q` of it, [`LOCAL_PAIRS`] words: for
    /// each ring and pair `a < c` of its offsets (pairs numbered ring by
    /// ring, [`pair_index`] within one), bit `i` of the word is set when
    /// offset `a` of texel `(i, j)` is nearer to it by angle than offset
    /// `c`, or exactly as near (computed in f64; then the first in bit
    /// order wins, as it would scanning the ring's bits).
    beats: Vec<u64>,
}

impl LocalOrder {
    /// The order for faces of `res`, its first `built` rings only.
    fn new(res: usize, built: usize) -> LocalOrder {
        let rings: Vec<Vec<(isize, isize)>> = LOCAL_RINGS
            .iter()
            .map(|&ring| (0..25u32).filter(|b| ring >> b & 1 == 1).map(|b| ((b % 5) as isize - 2, (b / 5) as isize - 2)).collect())
            .collect();
        let fw = words(res);
        let mut beats = vec![0u64; LOCAL_PAIRS * res * fw];
        let mut offsets = vec![0isize; 64];
        for (r, ring) in rings.iter().enumerate() {
            for (a, &(di, dj)) in ring.iter().enumerate() {
                offsets[r << 3 | a] = dj * res as isize + di;
            }
        }
        let dir = |i: isize, j: isize| {
            let r = res as f64;
            DVec3::new((i as f64 + 0.5) / r * 2.0 - 1.0, (j as f64 + 0.5) / r * 2.0 - 1.0, 1.0).normalize()
        };
        // Directions of the face's texels and of a border of LOCAL.
        let side = res + 2 * LOCAL;
        let grid: Vec<DVec3> =
            (0..side * side).map(|k| dir((k % side) as isize - LOCAL as isize, (k / side) as isize - LOCAL as isize)).collect();
        let mut pair = 0;
        for ring in rings.iter().take(built) {
            let n = ring.len();
            for j in 0..res {
                for i in 0..res {
                    let at = |(di, dj): (isize, isize)| ((j + LOCAL).wrapping_add_signed(dj)) * side + (i + LOCAL).wrapping_add_signed(di);
                    let d = grid[at((0, 0))];
                    let mut cos = [0.0f64; 8];
                    for (c, &o) in cos.iter_mut().zip(ring) {
                        *c = d.dot(grid[at(o)]);
                    }
                    for a in 0..n {
                        for c in a + 1..n {
                            // Nearer, or as near (the first wins): a total
                            // order, so each hole has one nearest.
                            if cos[a] >= cos[c] {
                                beats[(j * fw + i / 64) * LOCAL_PAIRS + pair + pair_index(n, a, c)] |= 1 << (i % 64);
                            }
                        }
                    }
                }
            }
            pair += n * (n - 1) / 2;
        }
        LocalOrder { res, built, rings, offsets, beats }
    }
}

/// The sizes of the rings of [`LOCAL_RINGS`] (4, 4, 4, 8, 4).
const LOCAL_RING_SIZES: [usize; 5] = {
    let mut n = [0; 5];
    let mut r = 0;
    while r < 5 {
        n[r] = LOCAL_RINGS[r].count_ones() as usize;
        r += 1;
    }
    n
};

/// Pairs of offsets within a ring, over all rings (52).
const LOCAL_PAIRS: usize = {
    let (mut p, mut r) = (0, 0);
    while r < 5 {
        p += LOCAL_RING_SIZES[r] * (LOCAL_RING_SIZES[r] - 1) / 2;
        r += 1;
    }
    p
};

/// The index of pair `a < c` among the pairs of a ring of `n` offsets:
/// `(0, 1), (0, 2), .., (1, 2), ..` in turn.
#[inline(always)]
const fn pair_index(n: usize, a: usize, c: usize) -> usize {
    a * (2 * n - a - 1) / 2 + (c - a - 1)
}

/// Of the holes `cand[a]` that have a reached texel at offset `a` of a ring
/// of `N`, those whose nearest is at `a` (`beats`: the ring's pairs'
/// words, [`LocalOrder::beats`]), and the holes with any.
#[inline(always)]
fn ring_pick<const N: usize>(cand: [u64; N], beats: &[u64]) -> ([u64; 8], u64) {
    let mut sel = [0u64; 8];
    sel[..N].copy_from_slice(&cand);
    let mut p = 0;
    for a in 0..N {
        for c in a + 1..N {
            let w = beats[p];
            p += 1;
            sel[a] &= !cand[c] | w;
            sel[c] &= !cand[a] | !w;
        }
    }
    (sel, cand.iter().fold(0, |m, &c| m | c))
}

/// Texels without a seed take the value and seed of the seeded texel whose
/// seed is nearest to them (over all faces: seam-aware).
fn nearest_fill(level: &mut Level) {
    let have: Vec<usize> = (0..level.seed.len()).filter(|&k| level.seed[k].w == 0.0).collect();
    if have.is_empty() {
        return;
    }
    for k in 0..level.seed.len() {
        if level.seed[k].w == 0.0 {
            continue;
        }
        let d = level.dirs[k];
        let (mut best, mut seed, mut value) = (NO_SEED_SCORE, NO_SEED, Vec4::ZERO);
        for &h in &have {
            consider(d, &mut best, &mut seed, &mut value, level.seed[h], level.value[h]);
        }
        level.value[k] = value;
        level.seed[k] = seed;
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
    /// [`Blend::Log`]: the log pass, kept up to date by the same deltas with
    /// each sample mapped by [`super::blend::log_sample`] (`None` until the
    /// log blend is asked for).
    log: Option<Box<IncrementalComposer>>,
    /// Scratch of [`Blend::Log`]: the log pass's composition and the restore.
    log_blend: LogBlendScratch,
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
        if params.blend == Blend::Log {
            // Both passes incrementally, by the same batches, with the base
            // fill; the geometric pass, if asked for, on the blend.
            let linear = ComposeParams { blend: Blend::Linear, fill: params.fill.base(), ..*params };
            let to_log = |s: &[Sample]| -> Vec<Sample> { s.iter().map(super::blend::log_sample).collect() };
            let mut log = self.log.take().unwrap_or_else(|| {
                // From the batches held so far (none unless the blend changed).
                let held = self.held.iter().map(|(k, s)| (*k, to_log(s))).collect();
                Box::new(IncrementalComposer { inner: FastComposer::with_threads(self.inner.threads), held, ..Default::default() })
            });
            let log_delta = Delta { removed: delta.removed.clone(), added: delta.added.iter().map(|(k, s)| (*k, to_log(s))).collect() };
            let linear_result = self.apply(delta, &linear, clock, out);
            let log_result = log.apply(log_delta, &linear, clock, self.log_blend.log_out());
            self.log = Some(log);
            linear_result?;
            log_result?;
            self.log_blend.finish(clock, out);
            self.inner.geometric_pass(params.fill, clock, out);
            return Ok(());
        }
        // A log pass left from an earlier log blend would miss this delta.
        self.log = None;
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
        // The bound rule across the held batches ([`super::bound`]): a batch
        // may leave out another's clipped samples, which the sums cannot
        // express, so where it leaves any out the kept samples are composed
        // from scratch (views of one exposure never come here).
        let skip = super::bound::left_out(self.held.values().flatten(), res, params.radius);
        if !skip.is_empty() {
            let kept = super::bound::without(self.held.values().flatten(), &skip);
            self.inner.compose_as_given(&kept, params, clock, out)?;
            out.times.splat_ms += splat_ms;
            out.clipped_left_out = skip.len();
            return Ok(());
        }
        out.clipped_left_out = 0;

        // Resolve every texel: exact hits win, else the IDW mean.
        let inner = &mut self.inner;
        let Some(geo) = inner.geometry.as_ref() else { return Err(ComposeError::FaceRes(res)) };
        let n = 6 * res * res;
        out.cubemap.res = res;
        out.cubemap.texels.resize(n, Vec3::ZERO);
        out.reached.resize(n, false);
        inner.row_cover.resize(6 * res, 0.0);
        inner.reached_bits.resize(6 * res * words(res), 0);
        let l1 = inner.levels.first_mut().map(all_rows);
        let mut em = Emitter::new(
            &mut out.cubemap.texels,
            (&mut out.reached, &mut inner.reached_bits),
            &mut inner.row_cover,
            0,
            (l1, &mut inner.l1_best),
            &inner.parent_score,
            res,
            geo,
        );
        for f in 0..6 {
            for j in 0..res {
                for i in 0..res {
                    let k = (f * res + j) * res + i;
                    // Sums whose contributions are all gone are reset exactly.
                    if self.exact_count[k] <= 0 {
                        self.exact_acc[k] = DVec4::ZERO;
                    }
                    if self.count[k] <= 0 {
                        self.acc[k] = DVec4::ZERO;
                    }
                    let e = if self.exact_count[k] > 0 { self.exact_acc[k] } else { self.acc[k] };
                    if self.exact_count[k] > 0 || self.count[k] > 0 {
                        em.emit(f, j, i, k, if e.w > 0.0 { (e.truncate() / e.w).as_vec3().max(Vec3::ZERO) } else { Vec3::ZERO });
                    }
                }
                em.end_row(f * res + j);
            }
        }
        let covered: f64 = inner.row_cover.iter().sum();
        let resolve_ms = lap.lap_ms();
        self.inner.nearest.srcs.clear();
        if params.fill.base() == FillMode::Exact {
            // The held samples in batch order: the order the same samples
            // would be composed in from scratch.
            for s in self.held.values().flatten().filter(|s| sample_is_valid(s)) {
                self.inner.nearest.srcs.push(super::nearest::Src::new(s, s.reliability * sharpness_weight(s, res, params)));
            }
        }
        self.inner.finish(out, res, params.fill, covered, [splat_ms, resolve_ms], false, &mut lap);
        Ok(())
    }

    /// Adds (`sign` +1) or subtracts (-1) one batch, in texel order.
    fn splat_batch(&mut self, samples: &[Sample], params: &ComposeParams, sign: f64) {
        let res = params.face_res;
        let half = res as f32 * 0.5;
        self.inner.place_sorted(samples, params);
        self.exact.clear();
        let mut sink =
            AccSink { acc: &mut self.acc, count: &mut self.count, step: if sign < 0.0 { -1 } else { 1 }, exact: &mut self.exact };
        for s in &self.inner.sorted {
            splat_sample(&mut sink, s, res, params, half, sign, Parts::All);
        }
        for &(k, r, v) in &self.exact {
            let k = k as usize;
            self.exact_acc[k] += v.as_dvec3().extend(1.0) * f64::from(r);
            self.exact_count[k] += if r < 0.0 { -1 } else { 1 };
        }
    }
}

/// For each texel of a cube, a nearby seed among a set of directions: the
/// fast composer's fill on its own, for quadrature weights
/// ([`crate::scene::ShFitter`]). Keeps its pyramid between calls.
#[derive(Debug, Default)]
pub(crate) struct NearestGrid {
    /// The finest level (index 0: its directions and seams; its seeds only
    /// when it is the top, else the payloads stand for them) and the coarser
    /// ones up to the top.
    levels: Vec<Level>,
    /// Per finest texel, its seed's payload ([`NO_TEXEL`] before the fill).
    payload: Vec<u32>,
}

impl NearestGrid {
    /// Makes the levels for faces of `res` (kept while `res` stays the
    /// same).
    fn prepare(&mut self, res: usize) {
        if self.levels.first().map(|l| l.res) != Some(res) {
            self.levels = pyramid(res);
        }
    }

    /// Seeds texels of faces of `res` with `seeds` (texel, unit direction,
    /// payload below [`NO_TEXEL`]; at most one per texel: a later one
    /// replaces it), fills every other texel from the nearest seed the
    /// pyramid finds (within about a texel of the nearest, as
    /// [`FastComposer`]'s fill), and returns each texel's payload and the
    /// texels' directions (`w = 1`). `None` if there is no seed.
    pub(crate) fn fill(&mut self, res: usize, seeds: impl Iterator<Item = (usize, Vec3, u32)>) -> Option<(&[u32], &[Vec4])> {
        self.prepare(res);
        self.payload.clear();
        self.payload.resize(6 * res * res, NO_TEXEL);
        // Level 1 is seeded here, or level 0 when it is the top.
        let seeded = usize::from(self.levels.len() > 1);
        let sres = self.levels[seeded].res;
        let level = &mut self.levels[seeded];
        level.seed.fill(NO_SEED);
        let mut any = false;
        for (k, d, payload) in seeds {
            self.payload[k] = payload;
            any = true;
            let (s, v) = (d.extend(0.0), Vec4::splat(f32::from_bits(payload)));
            // Each parent keeps the seed of its children nearest to its centre.
            let (f, j, i) = (k / (res * res), (k / res) % res, k % res);
            let c = (f * sres + (j >> seeded)) * sres + (i >> seeded);
            let centre = level.dirs[c];
            let mut best = dot4(centre, level.seed[c]);
            consider(centre, &mut best, &mut level.seed[c], &mut level.value[c], s, v);
        }
        if !any {
            return None;
        }
        if seeded == 0 {
            // The finest level is the top: nearest seed over all texels.
            let l0 = &mut self.levels[0];
            nearest_fill(l0);
            for (p, v) in self.payload.iter_mut().zip(&l0.value) {
                *p = v.x.to_bits();
            }
            return Some((&self.payload, &self.levels[0].dirs));
        }
        let levels = &mut self.levels;
        for l in 2..levels.len() {
            let (lo, hi) = levels.split_at_mut(l);
            pull(&lo[l - 1], &mut hi[0]);
        }
        if let Some(top) = levels.last_mut() {
            nearest_fill(top);
        }
        for l in (1..levels.len() - 1).rev() {
            let (lo, hi) = levels.split_at_mut(l + 1);
            push_rows(&mut all_rows(&mut lo[l]), &hi[0]);
        }
        let (l0, l1) = (&levels[0], &levels[1]);
        for (row, payload) in self.payload.chunks_exact_mut(res).enumerate() {
            let (f, j) = (row / res, row % res);
            let rows = CoarseRows::new(l1, f, j);
            for (i, p) in payload.iter_mut().enumerate() {
                if *p == NO_TEXEL {
                    *p = seed_from_coarse(l0.dirs[row * res + i], (f, i, j), res, &l0.seams, l1, rows).1.x.to_bits();
                }
            }
        }
        Some((&self.payload, &levels[0].dirs))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every contribution a splat makes, in order.
    #[derive(Default)]
    struct Record {
        /// (own, texel, weight) of each IDW contribution.
        adds: Vec<(bool, usize, f64)>,
        /// (column, row) of each.
        at: Vec<(usize, usize)>,
        /// Texels given an exact hit.
        exact: Vec<u32>,
    }

    impl Sink for Record {
        fn add(&mut self, own: bool, j: usize, i: usize, k: usize, c: DVec4) {
            self.adds.push((own, k, c.w));
            self.at.push((i, j));
        }
        fn touch(&mut self, _own: bool, _j: usize, _i0: usize, _i1: usize) {}
        fn exact(&mut self, k: u32, _r: f32, _v: Vec3) {
            self.exact.push(k);
        }
    }

    #[test]
    fn radix_sort_orders_as_sort_unstable() {
        let mut rng = crate::rng::Rng::new(5);
        for &(res, n) in &[(1usize, 10usize), (16, 1000), (128, 4000), (2048, 3000)] {
            let texels = 6 * res * res;
            let mut order: Vec<u64> = (0..n as u64).map(|i| ((rng.next_u64() % texels as u64) << 32) | i).collect();
            // Many equal texels too (the order within them is the index's).
            order.extend((n as u64..2 * n as u64).map(|i| ((i % texels.min(7) as u64) << 32) | i));
            let mut want = order.clone();
            want.sort_unstable();
            let mut tmp = Vec::new();
            radix_sort_by_texel(&mut order, &mut tmp, texels);
            assert_eq!(order, want, "faces of {res}");
        }
    }

    #[test]
    fn small_splat_reaches_the_texels_of_the_general_one() {
        let mut rng = crate::rng::Rng::new(7);
        let res = 16;
        let s = Splat { p: place(Vec3::X, res).expect("on the cube"), r: 0.75, radiance: Vec3::ONE };
        let (mut texels, mut differ) = (0, 0);
        for n in 0..20_000 {
            let radius = [1.0, 1.5, 2.0][n % 3];
            // On the face and off it (an unfolded neighbour), and on texel
            // centres and edges exactly.
            let (px, py) = if n % 5 == 0 {
                ((rng.uniform() * 20.0).round() as f32 * 0.5 - 2.0, (rng.uniform() * 20.0).round() as f32 * 0.5 - 2.0)
            } else {
                ((rng.uniform() * 22.0 - 3.0) as f32, (rng.uniform() * 22.0 - 3.0) as f32)
            };
            let mut want = Record::default();
            let at = SplatAt::new(&s, Face::PosX, px, py, res, 1.0);
            splat_face_rows(&mut want, &s, &at, res, radius, 1.0, true);
            let mut got = Record::default();
            splat_face_small(&mut got, &s, &at, res, radius, 1.0, true);
            assert_eq!(got.exact, want.exact, "exact hits at ({px}, {py}), radius {radius}");
            let texel = |r: &Record| r.adds.iter().map(|a| a.1).collect::<Vec<_>>();
            assert_eq!(texel(&got), texel(&want), "texels at ({px}, {py}), radius {radius}");
            // Within the radius, by a distance computed apart (f64).
            for &(i, j) in &got.at {
                let d = (i as f64 + 0.5 - f64::from(px)).abs() + (j as f64 + 0.5 - f64::from(py)).abs();
                assert!(d <= f64::from(radius) + 1e-5, "texel ({i}, {j}) at {d} from ({px}, {py}), radius {radius}");
            }
            for (g, w) in got.adds.iter().zip(&want.adds) {
                texels += 1;
                if g.2 != w.2 {
                    differ += 1;
                    assert!((g.2 - w.2).abs() <= 2.0 * f64::from(f32::EPSILON) * w.2, "weight {} against {} at ({px}, {py})", g.2, w.2);
                }
            }
        }
        assert!(texels > 50_000, "{texels} texels");
        eprintln!("{differ} of {texels} weights differ in the last bits");
    }
}
