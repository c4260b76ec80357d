//! Clipped samples as lower bounds, where views of different exposure meet.
//!
//! A clipped sample ([`Sample::clipped`]) recorded only a lower bound of its
//! light (or an estimate above the clip level recovered from its region's
//! halo, [`crate::declip`]). Where an HDR view saw a window's true light and
//! an 8-bit view saw the same window clipped, averaging the two pulls the
//! estimate down to the clip level: the bound is treated as a reading.
//!
//! **The rule.** Before composing, a clipped sample `c` is left out when an
//! unclipped sample `u` reaches texels that `c` reaches, within twice the
//! neighbourhood radius `rho` of it ([`REACH`]), and reads at or above it:
//!
//! ```text
//! d(c, u) = (R / 2) |c(x_c) - c(x_u)|_1 <= REACH rho   and   max_k u_k >= max_k c_k
//! ```
//!
//! with `d` the composers' cube-surface distance in texel units (seam-aware,
//! [`super`]) and `max_k` the largest of the three channels. The unclipped
//! sample then measured what the clipped one could only bound from below, at
//! the texels both would reach. A clipped sample with no such neighbour is
//! kept: the unclipped samples round it read less, so they come from
//! somewhere dimmer (a lamp's halo), and the bound is the better estimate.
//! Leaving samples out never makes another clipped sample fall to the rule,
//! so a second application leaves nothing more out (the log blend's second
//! pass, which composes the same kept samples, relies on it).
//!
//! **Neutral for views of one exposure.** In an 8-bit view every clipped
//! pixel has a channel at the clip level `L` (and a recovered one is raised
//! above it), so `max_k c_k >= L`, while every unclipped pixel has each
//! channel below `L`, and the deblur keeps it so ([`crate::deblur`],
//! "Below the clip level"): no unclipped sample of the same exposure reads
//! at or above a clipped one, and the rule leaves nothing out. (So it is for
//! every sample order but `pooled`, whose pooled mean of a clipped pixel and
//! its neighbours may fall below `L`.) The estimator-error tables, which mix
//! no exposures unless asked, print the same with and without the rule
//! (docs/results.md).
//!
//! **Cost.** A look at each sample's flag when none is clipped. Otherwise the
//! unclipped samples that read at or above the dimmest clipped one (none,
//! for one exposure) go into a hash grid of cells `4 REACH rho / R` wide on the
//! cube surface, and each clipped sample looks at the (at most 8) cells
//! within half a cell of it: linear in the samples.

use crate::cubemap::cube_point;
use crate::sampling::Sample;
use crate::store::sample_is_valid;
use glam::Vec3;
use std::borrow::Cow;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// The largest channel of `v`.
#[inline]
fn max_channel(v: Vec3) -> f32 {
    v.x.max(v.y).max(v.z)
}

/// A hasher for the grid's packed cell keys: one multiply, its high half
/// folded into the low one, which picks the bucket (the keys are ours, not
/// an adversary's, so no SipHash).
#[derive(Default)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0 ^ (self.0 >> 32)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0 ^ v ^ (v >> 29)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

/// How far, in neighbourhood radii, an unclipped reading bounds a clipped
/// sample: 2, the distance within which the two reach common texels.
/// Measured (docs/results.md, "Views of different exposure"): with views of
/// different exposure, 2 lowered the mean SH error against 1 by 23 to 57 %
/// (flat regions merged, at the SV budget and with every pixel) and 33 to
/// 63 % (the stratified subset), lower in every row of the mixed sweep; 4
/// was about the same as 2. Views of one exposure lose nothing at any reach.
pub const REACH: f32 = 2.0;

/// The end of a cell's list of candidates.
const NONE: u32 = u32::MAX;

/// A cell `(x, y, z)` packed in 21 bits a coordinate (cube coordinates
/// are within 1, so a coordinate is within `R / (4 REACH rho) <= 256`
/// cells).
#[inline]
fn key(x: i32, y: i32, z: i32) -> u64 {
    let c = |v: i32| u64::from((v + (1 << 20)) as u32 & 0x1F_FFFF);
    (c(x) << 42) | (c(y) << 21) | c(z)
}

/// The positions, in iteration order, of the clipped samples of `samples`
/// that the rule leaves out at face resolution `res` and the composers'
/// radius `radius` (texel units, at least 1; the rule reaches [`REACH`]
/// times as far): ascending. Invalid samples
/// ([`sample_is_valid`]) take no part.
#[must_use]
pub fn left_out<'a>(samples: impl Iterator<Item = &'a Sample> + Clone, res: usize, radius: f32) -> Vec<usize> {
    // Views without clipped pixels (HDR ones): a look at each flag.
    if !samples.clone().any(|s| s.clipped) {
        return Vec::new();
    }
    // The valid clipped samples with their positions and largest channels.
    let clipped: Vec<(usize, &Sample, f32)> = samples
        .clone()
        .enumerate()
        .filter(|(_, s)| s.clipped && sample_is_valid(s))
        .map(|(k, s)| (k, s, max_channel(s.radiance)))
        .collect();
    // Only readings at or above the dimmest clipped sample can bound one.
    let dimmest = clipped.iter().map(|c| c.2).fold(f32::INFINITY, f32::min);
    if dimmest == f32::INFINITY {
        return Vec::new();
    }
    // Cells of side `4 r / R` in cube coordinates (`r` the reach), twice
    // the most two points within reach differ by in any coordinate: a point's
    // neighbours lie in the cells that hold its coordinates +- half a cell,
    // at most two a coordinate.
    let radius = REACH * radius;
    let scale = res as f32 / (4.0 * radius);
    let cell = |x: f32| super::floor_exact(x);
    // Per cell, its first candidate and its brightest reading; per
    // candidate, the next in its cell.
    let readings = samples.filter(|s| !s.clipped && sample_is_valid(s)).map(|s| (s, max_channel(s.radiance))).filter(|r| r.1 >= dimmest);
    let mut cand: Vec<(Vec3, f32, u32)> = Vec::new();
    let mut grid: HashMap<u64, (u32, f32), BuildHasherDefault<CellHasher>> = HashMap::default();
    for (s, m) in readings {
        let q = cube_point(s.dir);
        let at = q * scale;
        let (head, brightest) = grid.entry(key(cell(at.x), cell(at.y), cell(at.z))).or_insert((NONE, m));
        cand.push((q, m, *head));
        *head = (cand.len() - 1) as u32;
        *brightest = brightest.max(m);
    }
    if cand.is_empty() {
        return Vec::new();
    }
    let half = res as f32 * 0.5;
    let mut out = Vec::new();
    // The cells of the face-normal coordinate: a point of the face itself
    // is at `R / (4 rho)` exactly (`c(v)` is 1 there); one of a
    // neighbouring face within reach, just inside it. Away from the face's
    // edges only the face's own can be within reach.
    let edge = scale - 0.5;
    for &(k, s, m) in &clipped {
        let c = cube_point(s.dir);
        let at = c * scale;
        let near_edge = at.abs().cmplt(Vec3::splat(edge)).bitmask().count_ones() < 2;
        let span = |v: f32| {
            if v.abs() == scale && !near_edge {
                cell(v)..=cell(v)
            } else {
                cell(v - 0.5)..=cell(v + 0.5)
            }
        };
        let mut found = false;
        'cells: for x in span(at.x) {
            for y in span(at.y) {
                for z in span(at.z) {
                    let mut next = match grid.get(&key(x, y, z)) {
                        Some(&(head, brightest)) if brightest >= m => head,
                        _ => continue,
                    };
                    while let Some(&(q, qm, after)) = cand.get(next as usize) {
                        let d = (q - c).abs();
                        if qm >= m && half * (d.x + d.y + d.z) <= radius {
                            found = true;
                            break 'cells;
                        }
                        next = after;
                    }
                }
            }
        }
        if found {
            out.push(k);
        }
    }
    out
}

/// `samples` without the clipped samples the rule leaves out ([`left_out`]),
/// in their order, and how many it left out. Borrowed when it leaves none.
#[must_use]
pub fn apply(samples: &[Sample], res: usize, radius: f32) -> (Cow<'_, [Sample]>, usize) {
    let out = left_out(samples.iter(), res, radius);
    if out.is_empty() {
        return (Cow::Borrowed(samples), 0);
    }
    (Cow::Owned(without(samples.iter(), &out)), out.len())
}

/// The samples of `samples` except those at the ascending positions `skip`.
pub(crate) fn without<'a>(samples: impl Iterator<Item = &'a Sample>, skip: &[usize]) -> Vec<Sample> {
    let mut next = skip.iter().copied().peekable();
    let mut kept = Vec::new();
    for (k, s) in samples.enumerate() {
        if next.peek() == Some(&k) {
            next.next();
        } else {
            kept.push(*s);
        }
    }
    kept
}
