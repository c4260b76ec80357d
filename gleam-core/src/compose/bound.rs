//! Clipped samples as lower bounds, where views of different exposure meet.
//!
//! A clipped sample ([`Sample::clipped`]) recorded only a lower bound of its
//! light (or an estimate above the clip level recovered from its region's
//! halo, [`crate::declip`]). Where an HDR view saw a window's true light and
//! an 8-bit view saw the same window clipped, averaging the two pulls the
//! estimate down to the clip level: the bound is treated as a reading.
//!
//! **The rule.** Before composing, a clipped sample `c` is left out when an
//! unclipped sample `u` lies within the neighbourhood radius `rho` of it and
//! reads at or above it:
//!
//! ```text
//! d(c, u) = (R / 2) |c(x_c) - c(x_u)|_1 <= rho,   max_k u_k >= max_k c_k,   max_k u_k < L(u)
//! ```
//!
//! with `d` the composers' cube-surface distance in texel units (seam-aware,
//! [`super`]), `max_k` the largest of the three channels and `L(u)` the
//! dimmest clipped sample of `u`'s own source (infinite for a source with
//! none: an HDR view). The unclipped sample then measured what the clipped
//! one could only bound from below, at the texels both would reach. A
//! clipped sample with no such neighbour is kept: the unclipped samples round
//! it read less, so they come from somewhere dimmer (a lamp's halo), and the
//! bound is the better estimate. The last condition says that `u` is a
//! reading its camera could make: a value at or above its own view's clip
//! level was not measured (samples from a peer that does not keep its
//! unclipped values below its clip level, say) and bounds nothing.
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
//! **Cost.** One pass over the samples when none is clipped. Otherwise the
//! unclipped samples that read at or above the dimmest clipped one (none,
//! for one exposure) go into a hash grid of cells `2 rho / R` wide on the
//! cube surface, and each clipped sample looks at the 27 cells round its
//! own: linear in the samples.

use super::place;
use crate::sampling::{Sample, SourceId};
use crate::store::sample_is_valid;
use glam::Vec3;
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};

/// The largest channel of `v`.
#[inline]
fn max_channel(v: Vec3) -> f32 {
    v.x.max(v.y).max(v.z)
}

/// The positions, in iteration order, of the clipped samples of `samples`
/// that the rule leaves out at face resolution `res` and radius `radius`
/// (texel units, at least 1): ascending. Invalid samples
/// ([`sample_is_valid`]) take no part. `samples` is called once a pass (up to
/// three times) and must give the same samples each time.
#[must_use]
pub fn left_out<'a, I>(samples: impl Fn() -> I, res: usize, radius: f32) -> Vec<usize>
where
    I: Iterator<Item = &'a Sample>,
{
    // Per source, its dimmest clipped sample: a view's clip level or above.
    let mut clip_of: BTreeMap<SourceId, f32> = BTreeMap::new();
    for s in samples().filter(|s| s.clipped && sample_is_valid(s)) {
        let m = clip_of.entry(s.source).or_insert(f32::INFINITY);
        *m = m.min(max_channel(s.radiance));
    }
    let dimmest = clip_of.values().copied().fold(f32::INFINITY, f32::min);
    if dimmest == f32::INFINITY {
        return Vec::new();
    }
    // Cells of side `2 rho / R` in cube coordinates: two points within the
    // radius differ by at most one cell in each coordinate.
    let scale = res as f32 / (2.0 * radius);
    let cell = |p: Vec3| -> [i32; 3] { (p * scale).floor().as_ivec3().to_array() };
    let mut grid: HashMap<[i32; 3], Vec<(Vec3, f32)>> = HashMap::new();
    for s in samples().filter(|s| !s.clipped && sample_is_valid(s)) {
        let m = max_channel(s.radiance);
        // A reading at or above its own view's clip level was lifted there
        // by the deblur, not measured: it bounds nothing.
        if m < dimmest || clip_of.get(&s.source).is_some_and(|&c| m >= c) {
            continue;
        }
        if let Some(p) = place(s.dir, res) {
            grid.entry(cell(p.cube)).or_default().push((p.cube, m));
        }
    }
    if grid.is_empty() {
        return Vec::new();
    }
    let half = res as f32 * 0.5;
    let mut out = Vec::new();
    for (k, s) in samples().enumerate() {
        if !s.clipped || !sample_is_valid(s) {
            continue;
        }
        let Some(p) = place(s.dir, res) else { continue };
        let m = max_channel(s.radiance);
        let [cx, cy, cz] = cell(p.cube);
        let mut found = false;
        'cells: for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = grid.get(&[cx + dx, cy + dy, cz + dz]) else { continue };
                    for &(q, qm) in list {
                        let d = (q - p.cube).abs();
                        if qm >= m && half * (d.x + d.y + d.z) <= radius {
                            found = true;
                            break 'cells;
                        }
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
    let out = left_out(|| samples.iter(), res, radius);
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
