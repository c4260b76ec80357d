//! Radiance sampling: camera pixels on the probe become radiance samples.
//!
//! For the centre of pixel `(i, j)`, the world ray `d` meets the probe sphere
//! at `p` with normal `n` ([`crate::geom::intersect_sphere`]); the light
//! arriving along that ray came from `r = d - 2 (d . n) n`. The deviation
//! `dev = angle(d, -r) = 2 theta`, with `theta` the incidence angle
//! (`cos theta = -d . n`), is 0 at the ball's centre and approaches pi at
//! the rim.

use crate::deblur::{DeblurStats, Deblurred};
use crate::declip::{ClipMode, Recovered, RecoveryStats, Region};
use crate::geom::{angle_between, intersect_sphere, reflect64};
use crate::reliability::Reliability;
use crate::view::{RgbImage, ViewMeta};
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

/// Identifies where a sample came from (a device, or a view in a batch run).
pub type SourceId = u32;

/// One radiance sample: the light arriving at the probe from `dir`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Unit world direction the light came from.
    pub dir: Vec3,
    /// Linear RGB radiance (non-negative, finite).
    pub radiance: Vec3,
    /// Reliability score (weight), finite and positive.
    pub reliability: f32,
    /// Solid angle of the environment this sample stands for, steradians
    /// (its pixel's reflected footprint, scaled up when a budget thins the
    /// pixels out). Composition weighs a sample by it where views overlap
    /// (the sharpness weight, [`crate::compose::sharpness_weight`]); the
    /// neighbourhood a sample reaches is the policy's radius. Finite and
    /// positive.
    pub footprint_sr: f32,
    /// Capture time, milliseconds.
    pub timestamp_ms: i64,
    /// Which source captured it.
    pub source: SourceId,
    /// The pixel was clipped: it recorded only a lower bound. `radiance` is
    /// that bound, or an estimate above it recovered from the clipped
    /// region's halo ([`crate::declip`], [`SamplingOptions::clip`]).
    pub clipped: bool,
}

/// The order in which ball pixels are taken under a sample budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SampleOrder {
    /// The paper's: spiral out from the centre of the ball's image (nearest
    /// to the projected centre first), so the most reliable pixels go first.
    CentreFirst,
    /// Stratified over the ball's image: pixels sorted by bit-reversed Morton
    /// code, so every prefix of the order is spread evenly over the disc. The
    /// mirror-ball map is equal-area (solid angle per image area is `4 / R²`
    /// under orthographic view), so an even spread over the disc is an even
    /// spread over the directions the view sees: the budget buys coverage.
    /// The default: with one view under the SV budget, centre-first leaves
    /// most of the sphere unsampled (docs/results.md, `gleam-sim
    /// compare-models`).
    #[default]
    Stratified,
    /// The stratified subset, with every ball pixel it does not take pooled
    /// into a taken pixel: all pools grow at once over the ball's image
    /// (four neighbours a step), each always by the pixel whose direction is
    /// nearest its taken pixel's, so a pixel joins the pool whose taken
    /// pixel is nearest it in direction among those that reach it (pools
    /// compact on the sphere, not in the image). Each sample is then its pixels' footprint-weighted mean
    /// radiance, and its footprint their summed footprint. Its direction and
    /// reliability are its pixels' means weighted by footprint and
    /// luminance: where the pool's light comes from, and how reliable it is
    /// there (so a small bright source keeps its own direction and score,
    /// and the pool's first moment of luminance, what irradiance's band 1 is
    /// made of, is exact; a black pool takes the footprint-weighted mean
    /// direction and its taken pixel's score). As a sensor with fewer,
    /// larger pixels records, every pixel's light reaches some sample, where
    /// a subset keeps or drops a small bright source by chance: better for
    /// irradiance (what a matte scene needs, [`crate::scene`]), worse for a
    /// detailed map (a sample averages about `footprint / budget` pixels).
    /// Measured (docs/results.md, scene-driven estimation, ten maps, four
    /// devices): mean SH irradiance error 0.0555; 0.0558 with pools grown by
    /// steps over the image, 0.0671 with, besides, the footprint-weighted
    /// direction and the taken pixel's score. With one device 0.0617 and
    /// 0.0737 for the first two.
    Pooled,
    /// Flat regions merged: where the ball's image is flat, neighbouring
    /// pixels become one sample; where it is not (a lamp's edge, a window's
    /// frame), every pixel is a sample of its own. The ball's box is a
    /// quadtree of aligned blocks of `2^L x 2^L` pixels; a block's *range*
    /// is `max - min` of `ln(Y + eps)` over its ball pixels (`Y` the
    /// luminance, `eps = 1e-4` of the ball's mean luminance; infinite when
    /// it holds a clipped pixel, which stays a sample of its own). With about
    /// the least threshold `tau` for which the largest blocks of range at
    /// most `tau`, once balanced (below), are at most `budget`, each such
    /// block is a sample: its pixels'
    /// footprint-weighted mean radiance, direction and score, their summed
    /// footprint. The budget goes where the light changes: a subset spends
    /// it evenly, and the holes between a bright source's samples take its
    /// value or its dark neighbours' by nearness alone. A block's range
    /// spans the pixels round it too, so a source's dark neighbours stay
    /// samples of their own, and blocks are then split until each one's
    /// neighbours are at most one level finer (2:1 balance): otherwise a
    /// bright source's dense samples take, by nearness, the area of the
    /// sparse flat ones beside them (lab's SH error at the SV budget: 0.1186
    /// unbalanced, 0.0982 balanced, 0.0287 with the ring; every pixel
    /// 0.0251). What the budget leaves over splits the largest blocks,
    /// coarsest first. (When even the coarsest merge of everything
    /// unclipped leaves more than `budget`, the stratified subset.)
    ///
    /// Not the policies' default, but `unwrap`'s (`gleam_peer::unwrap::
    /// STILL_VIEWS_ORDER`): measured (docs/results.md) it lowers the log error
    /// of one composition of still views at the SV budget in 46 of 48
    /// configurations, but in the classroom, whose peers keep six frames of
    /// four swaying poses, the stratified subset's pixels land on new
    /// directions in each pose while merged's stay on the same edges: its
    /// log error rose from 0.0576 to 0.0714.
    Merged,
}

impl SampleOrder {
    /// Every order.
    pub const ALL: [SampleOrder; 4] = [SampleOrder::CentreFirst, SampleOrder::Stratified, SampleOrder::Pooled, SampleOrder::Merged];

    /// The order named `name` ([`SampleOrder::name`]), if any.
    #[must_use]
    pub fn from_name(name: &str) -> Option<SampleOrder> {
        SampleOrder::ALL.into_iter().find(|o| o.name() == name)
    }

    /// The order's name, as in JSON and on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            SampleOrder::CentreFirst => "centre-first",
            SampleOrder::Stratified => "stratified",
            SampleOrder::Pooled => "pooled",
            SampleOrder::Merged => "merged",
        }
    }
}

/// Sampling options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplingOptions {
    /// At most this many samples from the view (all ball pixels when larger).
    pub budget: usize,
    /// Order under the budget.
    pub order: SampleOrder,
    /// Reliability model.
    pub reliability: Reliability,
    /// Source id written into every sample.
    pub source: SourceId,
    /// What a clipped pixel's value stands for: its bound, or light
    /// recovered from the halo round its clipped region.
    pub clip: ClipMode,
    /// Pixel boxes of blur undone before sampling ([`crate::deblur`]; 0:
    /// none). Finite, 0 to [`crate::deblur::MAX_BOXES`].
    pub deblur: f32,
}

/// What a sampling pass saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SamplingStats {
    /// Pixels whose centre ray hits the probe (the footprint).
    pub footprint: usize,
    /// Samples emitted.
    pub emitted: usize,
    /// Emitted samples marked clipped.
    pub clipped: usize,
    /// Ball pixels skipped because their value was not finite or negative
    /// (never emitted; a sanitised image has none).
    pub rejected_bad_value: usize,
    /// Under [`SampleOrder::Pooled`]: ball pixels not taken that no pool
    /// reached (not connected to a taken pixel over the ball's image), so in
    /// no sample. Zero for the other orders, whose untaken pixels are
    /// `footprint - emitted - rejected_bad_value`.
    pub unpooled: usize,
    /// What recovering the clipped pixels did ([`ClipMode::Halo`]; all zero
    /// for [`ClipMode::Bound`] and for images with nothing clipped).
    pub clip_recovery: RecoveryStats,
    /// What undoing the blur did (all zero with [`SamplingOptions::deblur`]
    /// 0).
    pub deblur: DeblurStats,
}

/// Errors of [`sample_view`].
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SamplingError {
    /// The image size differs from the one in the metadata.
    #[error("image is {image_w}x{image_h} but the view metadata says {meta_w}x{meta_h}")]
    SizeMismatch {
        /// Image width.
        image_w: usize,
        /// Image height.
        image_h: usize,
        /// Metadata width.
        meta_w: usize,
        /// Metadata height.
        meta_h: usize,
    },
}

/// A ball pixel before ordering.
#[derive(Clone, Copy)]
struct Candidate {
    key: u64,
    index: usize,
    dir: Vec3,
    dev: f32,
    footprint: f32,
}

/// The image-space box (inclusive-exclusive pixel ranges) that can contain
/// the probe's silhouette, or the whole image when it cannot be bounded
/// (the probe crosses the camera plane).
pub(crate) fn probe_bounds(meta: &ViewMeta) -> (usize, usize, usize, usize) {
    let k = meta.intrinsics;
    let full = (0, k.width, 0, k.height);
    let camera_from_world = meta.rotation.transpose();
    let c = camera_from_world * (meta.probe_center - meta.translation);
    let r = meta.probe_radius;
    if c.z - r * 1.0001 <= 0.0 {
        if c.z + r <= 0.0 {
            return (0, 0, 0, 0); // entirely behind the camera
        }
        return full;
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for dx in [-r, r] {
        for dy in [-r, r] {
            for dz in [-r, r] {
                let (x, y) = k.project(c + DVec3::new(dx, dy, dz));
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    let clamp = |v: f64, hi: usize| -> usize { v.clamp(0.0, hi as f64) as usize };
    (clamp(x0.floor() - 1.0, k.width), clamp(x1.ceil() + 1.0, k.width), clamp(y0.floor() - 1.0, k.height), clamp(y1.ceil() + 1.0, k.height))
}

fn bit_reversed_morton(x: u32, y: u32) -> u64 {
    fn spread(v: u32) -> u64 {
        let mut v = u64::from(v);
        v = (v | (v << 16)) & 0x0000_ffff_0000_ffff;
        v = (v | (v << 8)) & 0x00ff_00ff_00ff_00ff;
        v = (v | (v << 4)) & 0x0f0f_0f0f_0f0f_0f0f;
        v = (v | (v << 2)) & 0x3333_3333_3333_3333;
        v = (v | (v << 1)) & 0x5555_5555_5555_5555;
        v
    }
    (spread(x) | (spread(y) << 1)).reverse_bits()
}

/// Emits radiance samples of one view.
///
/// Every pixel whose centre ray hits the probe is a candidate; under a budget
/// smaller than the footprint the first `budget` in `options.order` are taken.
/// The output is in that order. `image` should be sanitised first; pixels
/// that are still not finite or negative are skipped and counted.
pub fn sample_view(image: &RgbImage, meta: &ViewMeta, options: &SamplingOptions) -> Result<(Vec<Sample>, SamplingStats), SamplingError> {
    let k = meta.intrinsics;
    if image.width != k.width || image.height != k.height {
        return Err(SamplingError::SizeMismatch { image_w: image.width, image_h: image.height, meta_w: k.width, meta_h: k.height });
    }
    let (x0, x1, y0, y1) = probe_bounds(meta);
    let camera_from_world = meta.rotation.transpose();
    let centre_cam = camera_from_world * (meta.probe_center - meta.translation);
    let (pcx, pcy) = if centre_cam.z > 0.0 { k.project(centre_cam) } else { (k.cx, k.cy) };
    let mut stats = SamplingStats::default();
    let mut cands = Vec::new();
    let bw = x1 - x0;
    // The ball's pixels in the box, for the clipped regions' halos.
    let mut on_ball = vec![false; if options.clip == ClipMode::Halo && !image.clipped.is_empty() { bw * (y1 - y0) } else { 0 }];
    // The ball's pixels' reflected solid angles in the box, for the deblur
    // (0 elsewhere and where the value is bad).
    let deblur = options.deblur.is_finite() && options.deblur > 0.0;
    let mut solid_angle = vec![0.0f32; if deblur { bw * (y1 - y0) } else { 0 }];
    for j in y0..y1 {
        for i in x0..x1 {
            let (x, y) = (i as f64 + 0.5, j as f64 + 0.5);
            let d = meta.ray_world(x, y);
            let Some(hit) = intersect_sphere(meta.translation, d, meta.probe_center, meta.probe_radius) else {
                continue;
            };
            if let Some(b) = on_ball.get_mut((j - y0) * bw + (i - x0)) {
                *b = true;
            }
            stats.footprint += 1;
            let idx = j * k.width + i;
            let p = image.pixels[idx];
            if !p.is_finite() || p.min_element() < 0.0 {
                stats.rejected_bad_value += 1;
                continue;
            }
            let r = reflect64(d, hit.normal).normalize();
            let dev = 2.0 * angle_between((-d).as_vec3(), hit.normal.as_vec3());
            // Reflected footprint of the pixel: a mirror sphere maps a thin
            // beam of cross-section dA to the solid angle 4 dA / R², and the
            // pixel's beam has cross-section t² omega_pixel at the hit, with
            // omega_pixel = cos³(alpha) / (fx fy) for a ray alpha off axis.
            let cos_alpha = (camera_from_world * d).z;
            let omega_px = cos_alpha.powi(3) / (k.fx * k.fy);
            let footprint = (4.0 * hit.t * hit.t * omega_px / (meta.probe_radius * meta.probe_radius)) as f32;
            let key = match options.order {
                SampleOrder::CentreFirst => {
                    let (dx, dy) = (x - pcx, y - pcy);
                    (dx * dx + dy * dy).to_bits()
                }
                SampleOrder::Stratified | SampleOrder::Pooled | SampleOrder::Merged => bit_reversed_morton(i as u32, j as u32),
            };
            if let Some(o) = solid_angle.get_mut((j - y0) * bw + (i - x0)) {
                *o = footprint;
            }
            cands.push(Candidate { key, index: idx, dir: r.as_vec3(), dev, footprint });
        }
    }
    // A stratified subset spreads evenly over the ball, so each sample stands
    // for `footprint / taken` pixels; a centre-first subset is dense where it
    // is, and keeps its pixels' footprints.
    let thinning = match options.order {
        SampleOrder::Stratified if cands.len() > options.budget && options.budget > 0 => cands.len() as f32 / options.budget as f32,
        _ => 1.0,
    };
    let dev_floor = deviation_floor(meta);
    let recovered = (!on_ball.is_empty() && cands.iter().any(|c| image.is_clipped(c.index))).then(|| {
        let r = crate::declip::recover(image, Region { x0, x1, y0, y1 }, &on_ball);
        stats.clip_recovery = r.stats;
        r
    });
    let deblurred = (deblur && !cands.is_empty()).then(|| {
        // The camera's noise in radiance: x = v e has variance shot x + read²,
        // so v has (shot / e) v + (read / e)².
        let noise = meta.noise.map(|n| ((n.shot / meta.exposure) as f32, ((n.read / meta.exposure).powi(2)) as f32));
        let d = crate::deblur::deblur(image, Region { x0, x1, y0, y1 }, &solid_angle, options.deblur, noise);
        stats.deblur = d.stats;
        d
    });
    let pixels = Pixels { image, recovered: recovered.as_ref(), deblurred: deblurred.as_ref() };
    if options.order == SampleOrder::Pooled && cands.len() > options.budget && options.budget > 0 {
        let samples = pooled(&pixels, meta, options, &mut cands, (x0, x1, y0, y1), dev_floor, &mut stats);
        stats.emitted = samples.len();
        return Ok((samples, stats));
    }
    if options.order == SampleOrder::Merged && cands.len() > options.budget && options.budget > 0 {
        if let Some(samples) = merged(&pixels, meta, options, &cands, (x0, x1, y0, y1), dev_floor, &mut stats) {
            stats.emitted = samples.len();
            return Ok((samples, stats));
        }
    }
    if cands.len() > options.budget {
        cands.select_nth_unstable_by_key(options.budget, |c| (c.key, c.index));
        cands.truncate(options.budget);
    }
    cands.sort_unstable_by_key(|c| (c.key, c.index));
    let samples: Vec<Sample> = cands
        .iter()
        .map(|c| {
            let clipped = image.is_clipped(c.index);
            stats.clipped += usize::from(clipped);
            emit(meta, options, c.dir, pixels.get(c.index), options.reliability.score(c.dev, dev_floor), c.footprint * thinning, clipped)
        })
        .collect();
    stats.emitted = samples.len();
    Ok((samples, stats))
}

/// The sample a view emits: `footprint` (sr) is kept within `[1e-12, 4 pi]`
/// (no sample stands for more than the sphere), time and source are the
/// view's and the options'.
fn emit(meta: &ViewMeta, options: &SamplingOptions, dir: Vec3, radiance: Vec3, reliability: f32, footprint: f32, clipped: bool) -> Sample {
    Sample {
        dir,
        radiance,
        reliability,
        footprint_sr: footprint.clamp(1e-12, 4.0 * std::f32::consts::PI),
        timestamp_ms: meta.timestamp_ms,
        source: options.source,
        clipped,
    }
}

/// The values of an image's pixels, its clipped ones recovered when
/// [`ClipMode::Halo`] found something to recover, the others deblurred when
/// asked.
struct Pixels<'a> {
    /// The image as given.
    image: &'a RgbImage,
    /// The probe's box with the clipped pixels raised, if any were.
    recovered: Option<&'a Recovered>,
    /// The probe's box deblurred ([`SamplingOptions::deblur`] above 0).
    deblurred: Option<&'a Deblurred>,
}

impl Pixels<'_> {
    /// The value of pixel `index` (a ball pixel: inside the probe's box).
    fn get(&self, index: usize) -> Vec3 {
        let at = || (index % self.image.width, index / self.image.width);
        match (self.recovered, self.deblurred) {
            (Some(r), _) if self.image.is_clipped(index) => {
                let (x, y) = at();
                r.get(x, y)
            }
            (_, Some(d)) => {
                let (x, y) = at();
                d.get(x, y)
            }
            _ => self.image.pixels[index],
        }
    }
}

/// [`SampleOrder::Pooled`]: the first `options.budget` of `cands` in
/// stratified order, each with the ball pixels nearest it pooled in
/// (`cands` holds more than the budget; `bounds` is the box they lie in).
fn pooled(
    pixels: &Pixels<'_>,
    meta: &ViewMeta,
    options: &SamplingOptions,
    cands: &mut [Candidate],
    bounds: (usize, usize, usize, usize),
    dev_floor: f32,
    stats: &mut SamplingStats,
) -> Vec<Sample> {
    let (x0, x1, y0, y1) = bounds;
    let width = meta.intrinsics.width;
    let bw = x1 - x0;
    // Per box pixel: the candidate there (`NONE` outside the ball), then
    // the pool it joined.
    const NONE: u32 = u32::MAX;
    cands.sort_unstable_by_key(|c| (c.key, c.index));
    let mut cand_at = vec![NONE; bw * (y1 - y0)];
    let local = |index: usize| (index / width - y0) * bw + (index % width - x0);
    for (n, c) in cands.iter().enumerate() {
        cand_at[local(c.index)] = n as u32;
    }
    let taken = options.budget;
    let mut pool = vec![NONE; cands.len()];
    // Every pool grows from its taken pixel at once, over the ball's image
    // (four neighbours a step), always by the pixel whose direction is
    // nearest its pool's seed: each pixel joins the pool whose seed is
    // nearest it in direction among those that reach it, so pools are
    // compact on the sphere, not in the image (near the ball's rim a pixel
    // spans far more of the sphere radially than across). The distance is
    // `1 − cos` quantised to 16 bits over [0, 2] (steps of 3e-5: 0.45° for
    // the first step from the seed, 0.01° at 10° from it), the key's high
    // bits over the candidate's index:
    // ties go to the lower candidate. A candidate keeps the nearest seed
    // offered so far (the first of equals: deterministic) and is queued
    // only when a nearer one is offered.
    let quantise = |d: f32| (d.clamp(0.0, 2.0) * 32767.5) as u16;
    let mut offer = vec![(u16::MAX, NONE); cands.len()];
    let mut heap = std::collections::BinaryHeap::with_capacity(cands.len());
    for (n, o) in offer.iter_mut().enumerate().take(taken) {
        *o = (0, n as u32);
        heap.push(std::cmp::Reverse(n as u64));
    }
    while let Some(std::cmp::Reverse(k)) = heap.pop() {
        let n = (k & 0xFFFF_FFFF_FFFF) as usize;
        if pool[n] != NONE {
            continue;
        }
        let seed = offer[n].1;
        pool[n] = seed;
        let p = local(cands[n].index);
        let (px, py) = (p % bw, p / bw);
        let toward = cands[seed as usize].dir;
        let steps = [(px > 0).then(|| p - 1), (px + 1 < bw).then(|| p + 1), (py > 0).then(|| p - bw), (py + 1 < y1 - y0).then(|| p + bw)];
        for q in steps.into_iter().flatten() {
            let m = cand_at[q];
            if m == NONE || pool[m as usize] != NONE {
                continue;
            }
            let d = quantise(1.0 - toward.dot(cands[m as usize].dir));
            if d < offer[m as usize].0 {
                offer[m as usize] = (d, seed);
                heap.push(std::cmp::Reverse((u64::from(d) << 48) | u64::from(m)));
            }
        }
    }
    // Per pool, in f64: what its pixels sum to, each weighted by its
    // footprint `w` (and, for where its light comes from, by luminance too).
    #[derive(Clone, Copy, Default)]
    struct Pool {
        /// `Σ w L`.
        radiance: DVec3,
        /// `Σ w lum d`.
        lum_dir: DVec3,
        /// `Σ w d`, for a black pool.
        dir: DVec3,
        /// `Σ w lum r`.
        lum_reliability: f64,
        /// `Σ w lum`.
        lum: f64,
        /// `Σ w`.
        footprint: f64,
        /// Some pixel was clipped.
        clipped: bool,
    }
    let mut sums = vec![Pool::default(); taken];
    for (c, &p) in cands.iter().zip(&pool) {
        if p == NONE {
            stats.unpooled += 1; // not connected to any taken pixel
            continue;
        }
        let w = f64::from(c.footprint);
        let px = pixels.get(c.index);
        let lw = w * f64::from(crate::geom::luminance(px).max(0.0));
        let e = &mut sums[p as usize];
        e.radiance += px.as_dvec3() * w;
        e.lum_dir += c.dir.as_dvec3() * lw;
        e.dir += c.dir.as_dvec3() * w;
        e.lum_reliability += f64::from(options.reliability.score(c.dev, dev_floor)) * lw;
        e.lum += lw;
        e.footprint += w;
        e.clipped |= pixels.image.is_clipped(c.index);
    }
    cands[..taken]
        .iter()
        .zip(&sums)
        .map(|(c, e)| {
            stats.clipped += usize::from(e.clipped);
            let own = options.reliability.score(c.dev, dev_floor);
            let (radiance, dir, reliability) = if e.footprint > 0.0 {
                let dir = e.lum_dir.try_normalize().or_else(|| e.dir.try_normalize()).map_or(c.dir, |d| d.as_vec3());
                let reliability = if e.lum > 0.0 { (e.lum_reliability / e.lum) as f32 } else { own };
                ((e.radiance / e.footprint).as_vec3(), dir, reliability.max(crate::reliability::MIN_RELIABILITY))
            } else {
                (pixels.get(c.index), c.dir, own)
            };
            emit(meta, options, dir, radiance, reliability, e.footprint as f32, e.clipped)
        })
        .collect()
}

/// [`SampleOrder::Merged`]: `cands` (more than `options.budget`, in the box
/// `bounds`) as at most `budget` samples, flat blocks merged; `None` when
/// no threshold gets there (too many clipped pixels).
fn merged(
    pixels: &Pixels<'_>,
    meta: &ViewMeta,
    options: &SamplingOptions,
    cands: &[Candidate],
    bounds: (usize, usize, usize, usize),
    dev_floor: f32,
    stats: &mut SamplingStats,
) -> Option<Vec<Sample>> {
    const NONE: u32 = u32::MAX;
    let (x0, x1, y0, y1) = bounds;
    let width = meta.intrinsics.width;
    let (bw, bh) = (x1 - x0, y1 - y0);
    let side = bw.max(bh).next_power_of_two();
    let levels = side.trailing_zeros() as usize;
    let mean_y = cands.iter().map(|c| f64::from(crate::geom::luminance(pixels.get(c.index)))).sum::<f64>() / cands.len() as f64;
    let eps = (1e-4 * mean_y).max(f64::from(f32::MIN_POSITIVE)) as f32;
    // Level 0: per pixel of the `side x side` grid, its candidate and its
    // (min, max) of log luminance; empty cells have (+inf, -inf).
    let mut cand_at = vec![NONE; side * side];
    let mut lo = vec![f32::INFINITY; side * side];
    let mut hi = vec![f32::NEG_INFINITY; side * side];
    for (n, c) in cands.iter().enumerate() {
        let (i, j) = (c.index % width - x0, c.index / width - y0);
        let k = j * side + i;
        cand_at[k] = n as u32;
        if pixels.image.is_clipped(c.index) {
            (lo[k], hi[k]) = (f32::NEG_INFINITY, f32::INFINITY);
        } else {
            let l = (crate::geom::luminance(pixels.get(c.index)).max(0.0) + eps).ln();
            (lo[k], hi[k]) = (l, l);
        }
    }
    // A block's range also spans the pixels round it (each pixel's values
    // widened to its 3x3 neighbours'): the pixels beside an edge, a bright
    // source's dark neighbours too, stay samples of their own, so the
    // source's samples take no more of the map than every pixel would give
    // them.
    {
        let (l0, h0) = (lo.clone(), hi.clone());
        for y in 0..side {
            for x in 0..side {
                if cand_at[y * side + x] == NONE {
                    continue;
                }
                let (mut a, mut b) = (lo[y * side + x], hi[y * side + x]);
                for yy in y.saturating_sub(1)..(y + 2).min(side) {
                    for xx in x.saturating_sub(1)..(x + 2).min(side) {
                        if cand_at[yy * side + xx] != NONE {
                            a = a.min(l0[yy * side + xx]);
                            b = b.max(h0[yy * side + xx]);
                        }
                    }
                }
                lo[y * side + x] = a;
                hi[y * side + x] = b;
            }
        }
    }
    // Levels 1..=levels: each block's range (`-inf` when empty, `+inf`
    // with a clipped pixel).
    let mut range: Vec<Vec<f32>> = vec![Vec::new(); levels + 1];
    let (mut plo, mut phi) = (lo, hi);
    for (l, r) in range.iter_mut().enumerate().skip(1) {
        let n = side >> l;
        let (mut clo, mut chi) = (vec![f32::INFINITY; n * n], vec![f32::NEG_INFINITY; n * n]);
        for j in 0..n {
            for i in 0..n {
                let m = 2 * n;
                let kids = [(2 * j) * m + 2 * i, (2 * j) * m + 2 * i + 1, (2 * j + 1) * m + 2 * i, (2 * j + 1) * m + 2 * i + 1];
                for k in kids {
                    clo[j * n + i] = clo[j * n + i].min(plo[k]);
                    chi[j * n + i] = chi[j * n + i].max(phi[k]);
                }
            }
        }
        *r = clo.iter().zip(&chi).map(|(&a, &b)| if a > b { f32::NEG_INFINITY } else { b - a }).collect();
        (plo, phi) = (clo, chi);
    }
    let occupied = |l: usize, i: usize, j: usize| -> bool {
        if l == 0 {
            cand_at[j * side + i] != NONE
        } else {
            range[l][j * (side >> l) + i] > f32::NEG_INFINITY
        }
    };
    // The largest blocks of range at most `tau` (top-down), then split
    // until every block's edge-neighbours are at most one level finer (a
    // 2:1 balanced quadtree): the samples' density changes gradually, so
    // a bright edge's dense samples do not take, by nearness, the area of
    // the sparse flat samples beside them.
    let blocks = |tau: f32| -> Vec<(usize, usize, usize)> {
        let mut out = Vec::new();
        let mut stack = vec![(levels, 0usize, 0usize)];
        while let Some((l, i, j)) = stack.pop() {
            if !occupied(l, i, j) {
                continue;
            }
            if l == 0 || range[l][j * (side >> l) + i] <= tau {
                out.push((l, i, j));
                continue;
            }
            for (di, dj) in [(1, 1), (0, 1), (1, 0), (0, 0)] {
                stack.push((l - 1, 2 * i + di, 2 * j + dj));
            }
        }
        out
    };
    let leaves = |tau: f32| -> Vec<(usize, usize, usize)> {
        let mut out = blocks(tau);
        // Per grid cell, the level of the block holding it (ball pixels only).
        let mut lev = vec![u8::MAX; side * side];
        let mark = |lev: &mut [u8], (l, i, j): (usize, usize, usize)| {
            let n = 1usize << l;
            for y in j * n..(j + 1) * n {
                for x in i * n..(i + 1) * n {
                    if cand_at[y * side + x] != NONE {
                        lev[y * side + x] = l as u8;
                    }
                }
            }
        };
        for &b in &out {
            mark(&mut lev, b);
        }
        loop {
            let mut next = Vec::with_capacity(out.len());
            let mut split = false;
            for &(l, i, j) in &out {
                if l < 2 {
                    next.push((l, i, j));
                    continue;
                }
                let n = 1usize << l;
                let (bx, by) = (i * n, j * n);
                let mut finest = u8::MAX;
                for t in 0..n {
                    let ring = [
                        (by > 0).then(|| (by - 1) * side + bx + t),
                        (by + n < side).then(|| (by + n) * side + bx + t),
                        (bx > 0).then(|| (by + t) * side + bx - 1),
                        (bx + n < side).then(|| (by + t) * side + bx + n),
                    ];
                    for k in ring.into_iter().flatten() {
                        finest = finest.min(lev[k]);
                    }
                }
                if usize::from(finest) + 1 < l {
                    split = true;
                    for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let c = (l - 1, 2 * i + di, 2 * j + dj);
                        if occupied(c.0, c.1, c.2) {
                            mark(&mut lev, c);
                            next.push(c);
                        }
                    }
                } else {
                    next.push((l, i, j));
                }
            }
            out = next;
            if !split {
                break;
            }
        }
        out
    };
    let mut taus: Vec<f32> = range.iter().skip(1).flatten().copied().filter(|r| r.is_finite()).collect();
    taus.sort_unstable_by(f32::total_cmp);
    taus.dedup();
    if taus.is_empty() {
        return None;
    }
    // Before balancing, a block is one of the largest of range at most
    // `tau` exactly when `r <= tau < R` (`r` its range, `R` its parent's;
    // a pixel's `r` is -inf, the top block's `R` +inf), so the count is
    // `#(r <= tau) - #(R <= tau)`: two sorted lists, no walk.
    let (mut rs, mut parents) = (Vec::new(), Vec::new());
    for l in 0..=levels {
        let n = side >> l;
        for j in 0..n {
            for i in 0..n {
                if !occupied(l, i, j) {
                    continue;
                }
                let r = if l == 0 { f32::NEG_INFINITY } else { range[l][j * n + i] };
                let big = if l == levels { f32::INFINITY } else { range[l + 1][(j / 2) * (n / 2) + i / 2] };
                if r.is_finite() || r == f32::NEG_INFINITY {
                    rs.push(r);
                    parents.push(big);
                }
            }
        }
    }
    rs.sort_unstable_by(f32::total_cmp);
    parents.sort_unstable_by(f32::total_cmp);
    let unbalanced = |tau: f32| rs.partition_point(|&r| r <= tau) - parents.partition_point(|&r| r <= tau);
    let least_unbalanced = |budget: usize| taus.partition_point(|&t| unbalanced(t) > budget).min(taus.len() - 1);
    // Balancing only adds blocks: aim the count before it at a budget cut
    // by the excess after it, a few times, then take the next thresholds
    // in turn (the largest fits). So tau is about, not exactly, the least
    // that fits.
    let mut target = options.budget;
    let mut a = least_unbalanced(target);
    let mut found = leaves(taus[a]);
    for _ in 0..6 {
        if found.len() <= options.budget {
            break;
        }
        target = (target as f64 * options.budget as f64 / found.len() as f64) as usize;
        a = least_unbalanced(target.max(1)).max(a + 1).min(taus.len() - 1);
        found = leaves(taus[a]);
    }
    while found.len() > options.budget {
        if a + 1 == taus.len() {
            return None; // even the coarsest merge leaves too many
        }
        a += 1;
        found = leaves(taus[a]);
    }
    // What the budget leaves over goes to the largest blocks, split level
    // by level from the coarsest, each level's in stratified order (so a
    // flat region is not left sparser than the budget allows).
    let mut spare = options.budget - found.len();
    let mut level = found.iter().map(|b| b.0).max().unwrap_or(0);
    while level > 0 && spare > 0 {
        let mut at: Vec<usize> = (0..found.len()).filter(|&k| found[k].0 == level).collect();
        at.sort_unstable_by_key(|&k| bit_reversed_morton(found[k].1 as u32, found[k].2 as u32));
        let mut split = vec![false; found.len()];
        for k in at {
            let (l, i, j) = found[k];
            let kids = [(0, 0), (1, 0), (0, 1), (1, 1)].iter().filter(|(di, dj)| occupied(l - 1, 2 * i + di, 2 * j + dj)).count();
            if kids - 1 > spare {
                continue;
            }
            spare -= kids - 1;
            split[k] = true;
        }
        let mut next = Vec::with_capacity(found.len());
        for (k, &(l, i, j)) in found.iter().enumerate() {
            if !split[k] {
                next.push((l, i, j));
                continue;
            }
            for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                if occupied(l - 1, 2 * i + di, 2 * j + dj) {
                    next.push((l - 1, 2 * i + di, 2 * j + dj));
                }
            }
        }
        found = next;
        level -= 1;
    }
    let mut samples = Vec::with_capacity(options.budget);
    for (l, i, j) in found {
        let n = 1usize << l;
        let (mut radiance, mut dir, mut score, mut footprint) = (DVec3::ZERO, DVec3::ZERO, 0.0f64, 0.0f64);
        let mut clipped = false;
        let mut first: Option<&Candidate> = None;
        for y in j * n..((j + 1) * n).min(side) {
            for x in i * n..((i + 1) * n).min(side) {
                let m = cand_at[y * side + x];
                if m == NONE {
                    continue;
                }
                let c = &cands[m as usize];
                first = Some(first.map_or(c, |f| if (c.key, c.index) < (f.key, f.index) { c } else { f }));
                let w = f64::from(c.footprint);
                radiance += pixels.get(c.index).as_dvec3() * w;
                dir += c.dir.as_dvec3() * w;
                score += f64::from(options.reliability.score(c.dev, dev_floor)) * w;
                footprint += w;
                clipped |= pixels.image.is_clipped(c.index);
            }
        }
        let Some(c) = first else { continue };
        stats.clipped += usize::from(clipped);
        let (radiance, dir, reliability) = if footprint > 0.0 {
            let d = dir.try_normalize().map_or(c.dir, |d| d.as_vec3());
            ((radiance / footprint).as_vec3(), d, ((score / footprint) as f32).max(crate::reliability::MIN_RELIABILITY))
        } else {
            (pixels.get(c.index), c.dir, options.reliability.score(c.dev, dev_floor))
        };
        samples.push(((c.key, c.index), emit(meta, options, dir, radiance, reliability, footprint as f32, clipped)));
    }
    samples.sort_unstable_by_key(|(k, _)| *k);
    Some(samples.into_iter().map(|(_, s)| s).collect())
}

/// The deviation of a point half a pixel from the centre of the ball's
/// image, `dev_min = 2 asin(0.5 / R_px) ~ 1 / R_px` with `R_px` the ball's
/// image radius in pixels: no pixel centre is resolved closer to `dev = 0`,
/// so reliability models clamp there. At most 1 rad (for a ball about a
/// pixel wide).
#[must_use]
pub fn deviation_floor(meta: &ViewMeta) -> f32 {
    let k = meta.intrinsics;
    let dist = meta.translation.distance(meta.probe_center);
    let half_angle = (meta.probe_radius / dist).clamp(0.0, 1.0).asin();
    let radius_px = k.fx.min(k.fy) * half_angle.tan().max(1e-12);
    ((1.0 / radius_px).min(1.0)) as f32
}
