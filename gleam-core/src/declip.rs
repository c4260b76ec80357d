//! Clipped light recovered from its halo.
//!
//! An 8-bit camera records a light source brighter than its clip level `L`
//! as `L`: the clipped pixel's value is only a lower bound, and with one
//! view the clipped pixels hold a quarter to three quarters of the light in
//! the shared maps (docs/results.md, "How much light clipping takes"). The
//! pixels around a clipped region still measure it, though: a pixel that a
//! source's edge crosses records the mean over its area,
//!
//! ```text
//! v = B + f (S - B)
//! ```
//!
//! with `B` the background, `S` the source's radiance and `f` the part of
//! the pixel the source covers. It is clipped when `f >= c`, with
//! `c = (L - B) / (S - B)`, so the brighter the source, the fewer of its
//! edge pixels stay below the clip level. Along an edge the cut pixels'
//! coverage is spread evenly over `[0, 1]` (one cut pixel per step along
//! the edge, at a random offset), so per step the unclipped edge pixel adds
//! on average `(S - B) c² / 2 = (L - B) c / 2` above the background. Over a
//! clipped region with `E` edges between a clipped pixel and an unclipped
//! one (four-neighbour steps, one a step of the boundary) and halo excess
//! `X = Σ max(v - B, 0)` over its unclipped neighbours:
//!
//! ```text
//! c = 2 X / ((L - B) E),    S = B + (L - B) / c
//! ```
//!
//! Then, per pixel of the region (per channel):
//!
//! - all eight neighbours clipped: the source covers it, `S`;
//! - on the region's border: its coverage is in `[c, 1]`, evenly, so
//!   `B + (S - B) (1 + c) / 2`;
//! - a region with no pixel of the first kind (a source about a pixel
//!   across or narrower) does not fit the model: such a pixel may hold a
//!   source much smaller than itself, whose mean is anywhere between `L` and
//!   the border value `U` above. It takes `sqrt(L U)`, the value whose worst
//!   log error over `[L, U]` is least.
//!
//! Every value is at least `L` (`(1 + c) / (2 c) >= 1` for `c <= 1`): a
//! recovered pixel never falls below its bound. `S` is at most
//! [`MAX_RATIO`] times `L`. A region with no unclipped neighbour, no halo
//! excess at all (edges exactly on pixel borders: nothing to measure) or
//! `c >= 1` stays at `L`.
//!
//! What it assumes, and what happens when that fails: a source with a sharp
//! edge, imaged by pixels that integrate over their area. A blurred edge
//! (lens, demosaicing) widens the halo, so `c` comes out larger and `S`
//! smaller: the estimate falls back towards the bound, never above the
//! truth by this cause. Measured with a Gaussian blur of 0.7 and 1.5 pixels
//! (docs/results.md): still lower SH error than the bound at 0.7, about the
//! bound at 1.5. A source with a soft glow (a lamp's falloff, the sky round
//! the sun) does the same. Each channel is recovered on its own, from the
//! pixels clipped in it.

use crate::view::RgbImage;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// The most a recovered source may exceed its clip level, as a factor.
///
/// `S = 64 L` means `c = 1/64`: the halo's excess is `(L - B) / 128` per
/// edge step, about one 8-bit code near the clip level (there sRGB codes are
/// `2.27 / 255 ~ 1/112` of `L` apart). A brighter estimate would rest on
/// less than the data resolve. Measured (`gleam-sim estimator-error`, with
/// and without `--samples 1000000`): caps of 10, 30 and 100 leave the same
/// 8-bit configurations worse than the plain unwrap as this one, 9 of 24 at
/// the SV budget and 1 with every pixel; the figures in docs/results.md use
/// this cap.
pub const MAX_RATIO: f32 = 64.0;

/// What a clipped pixel's value stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ClipMode {
    /// The clip level itself: a lower bound, as the pixel recorded it.
    Bound,
    /// Recovered from the halo round each clipped region (this module). The
    /// default, chosen by measured error: with 8-bit views of the shared
    /// maps it lowers the SH irradiance error in every configuration
    /// measured and the log error in most (docs/results.md).
    #[default]
    Halo,
}

impl ClipMode {
    /// Every mode.
    pub const ALL: [ClipMode; 2] = [ClipMode::Bound, ClipMode::Halo];

    /// Its name, as in JSON and on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            ClipMode::Bound => "bound",
            ClipMode::Halo => "halo",
        }
    }
}

/// A name that is no [`ClipMode`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("no clip mode `{0}`; the modes are bound, halo")]
pub struct UnknownClipMode(pub String);

impl std::str::FromStr for ClipMode {
    type Err = UnknownClipMode;

    fn from_str(s: &str) -> Result<ClipMode, UnknownClipMode> {
        ClipMode::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| UnknownClipMode(s.to_string()))
    }
}

impl std::fmt::Display for ClipMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An image-space box, pixel ranges `x0..x1` by `y0..y1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Region {
    /// First column.
    pub x0: usize,
    /// One past the last column.
    pub x1: usize,
    /// First row.
    pub y0: usize,
    /// One past the last row.
    pub y1: usize,
}

impl Region {
    /// The whole of `image`.
    #[must_use]
    pub fn whole(image: &RgbImage) -> Region {
        Region { x0: 0, x1: image.width, y0: 0, y1: image.height }
    }

    /// Its width.
    #[must_use]
    pub fn width(&self) -> usize {
        self.x1.saturating_sub(self.x0)
    }

    /// Its height.
    #[must_use]
    pub fn height(&self) -> usize {
        self.y1.saturating_sub(self.y0)
    }
}

/// What [`recover`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RecoveryStats {
    /// Clipped regions found (eight-connected, per channel).
    pub regions: usize,
    /// Of those, the ones left at the clip level: no unclipped neighbour,
    /// or no light in their halo above the background.
    pub at_bound: usize,
    /// Pixel channels raised above the clip level.
    pub raised: usize,
}

/// New values for a box of an image, and what making them did (`S`): what
/// [`recover`] and [`crate::deblur::deblur`] return.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxValues<S> {
    /// The box the values cover.
    pub region: Region,
    /// Its pixels, row-major (`(y - y0) * width + (x - x0)`).
    pub pixels: Vec<Vec3>,
    /// What was done.
    pub stats: S,
}

impl<S> BoxValues<S> {
    /// The value of image pixel `(x, y)`, which must lie in the region.
    #[must_use]
    pub fn get(&self, x: usize, y: usize) -> Vec3 {
        self.pixels[(y - self.region.y0) * self.region.width() + (x - self.region.x0)]
    }
}

/// [`recover`]'s result: the region's pixels, the clipped ones raised.
pub type Recovered = BoxValues<RecoveryStats>;

/// Recovers the clipped pixels of `image` inside `region` from their halo
/// (the module's formulas), looking only at the pixels for which `inside`
/// is true (`inside[(y - y0) * width + (x - x0)]`, the probe's pixels): a
/// region's halo and neighbours are taken among those, and clipped pixels
/// outside are left as they are.
///
/// The clip level `L` is the largest channel of the clipped pixels inside
/// (every clipped pixel has a channel at the 8-bit maximum, and all decode
/// to the same value); a channel is clipped where it is at `L`. An image
/// with no clipped pixel comes back as it is. `region` must lie within the
/// image and `inside` must hold one flag per region pixel.
#[must_use]
pub fn recover(image: &RgbImage, region: Region, inside: &[bool]) -> Recovered {
    let (bw, bh) = (region.width(), region.height());
    assert!(region.x1 <= image.width && region.y1 <= image.height, "the region must lie within the image");
    assert_eq!(inside.len(), bw * bh, "one flag per region pixel");
    let global = |p: usize| (region.y0 + p / bw) * image.width + region.x0 + p % bw;
    let mut pixels: Vec<Vec3> = (0..bw * bh).map(|p| image.pixels[global(p)]).collect();
    let mut stats = RecoveryStats::default();
    let clipped: Vec<bool> = (0..bw * bh).map(|p| inside[p] && image.is_clipped(global(p))).collect();
    let level = (0..bw * bh).filter(|&p| clipped[p]).map(|p| pixels[p].max_element()).fold(0.0f32, f32::max);
    if level <= 0.0 || !level.is_finite() {
        return Recovered { region, pixels, stats };
    }
    let original = pixels.clone();
    // Per pixel: the region it belongs to (per channel), and a stamp of the
    // last region whose neighbourhood marked it, with the distance.
    const NONE: u32 = u32::MAX;
    let mut label = vec![NONE; bw * bh];
    let mut near = vec![(NONE, 0u8); bw * bh];
    let mut stack = Vec::new();
    let mut members = Vec::new();
    let (mut halo, mut ring) = (Vec::new(), Vec::new());
    // The 5x5 neighbourhood's offsets, each with its Chebyshev distance
    // and whether it is one of the four nearest.
    const OFFSETS: [(i8, i8, u8, bool); 24] = {
        let mut t = [(0i8, 0i8, 0u8, false); 24];
        let mut n = 0;
        let mut dy = -2i8;
        while dy <= 2 {
            let mut dx = -2i8;
            while dx <= 2 {
                if dx != 0 || dy != 0 {
                    let d = if dx.abs() > dy.abs() { dx.abs() } else { dy.abs() };
                    t[n] = (dx, dy, d as u8, dx.abs() + dy.abs() == 1);
                    n += 1;
                }
                dx += 1;
            }
            dy += 1;
        }
        t
    };
    // The pixel `(dx, dy)` from `(x, y)` (pixel `p`), if within the box.
    let step = |p: usize, (x, y): (usize, usize), dx: i8, dy: i8| -> Option<usize> {
        let (a, b) = (x.wrapping_add_signed(isize::from(dx)), y.wrapping_add_signed(isize::from(dy)));
        (a < bw && b < bh).then(|| p.wrapping_add_signed(isize::from(dy) * bw as isize + isize::from(dx)))
    };
    let first_ring: Vec<(i8, i8)> = OFFSETS.iter().filter(|o| o.2 == 1).map(|o| (o.0, o.1)).collect();
    let mut touched = Vec::new();
    let mut covered = Vec::new();
    let mut next_id = 0u32;
    for ch in 0..3 {
        let at_level = |p: usize| clipped[p] && original[p][ch] >= level;
        label.fill(NONE);
        for seed in 0..bw * bh {
            if !at_level(seed) || label[seed] != NONE {
                continue;
            }
            let id = next_id;
            next_id += 1;
            stats.regions += 1;
            members.clear();
            label[seed] = id;
            stack.push(seed);
            while let Some(p) = stack.pop() {
                members.push(p);
                let xy = (p % bw, p / bw);
                for &(dx, dy) in &first_ring {
                    if let Some(q) = step(p, xy, dx, dy).filter(|&q| at_level(q) && label[q] == NONE) {
                        label[q] = id;
                        stack.push(q);
                    }
                }
            }
            // One pass over each member's 5x5 neighbourhood: whether its
            // eight neighbours are all in the region, the edges `E`, and
            // each unclipped pixel near it with its least distance (1: the
            // halo; 2: the ring beyond, for the background).
            let mut edges = 0usize;
            touched.clear();
            covered.clear();
            for &p in &members {
                let mut inner = 0;
                let xy = (p % bw, p / bw);
                for &(dx, dy, d, four) in &OFFSETS {
                    let Some(q) = step(p, xy, dx, dy) else { continue };
                    if d == 1 && label[q] == id {
                        inner += 1;
                    }
                    if !inside[q] || at_level(q) {
                        continue;
                    }
                    edges += usize::from(four);
                    if near[q].0 != id {
                        near[q] = (id, d);
                        touched.push(q);
                    } else if d < near[q].1 {
                        near[q].1 = d;
                    }
                }
                covered.push(inner == 8);
            }
            halo.clear();
            ring.clear();
            for &q in &touched {
                match near[q].1 {
                    1 => halo.push(q),
                    _ => ring.push(original[q][ch]),
                }
            }
            let background = if ring.is_empty() {
                0.0
            } else {
                let mid = ring.len() / 2;
                *ring.select_nth_unstable_by(mid, f32::total_cmp).1
            }
            .clamp(0.0, level * 0.99);
            let excess: f64 = halo.iter().map(|&q| f64::from((original[q][ch] - background).max(0.0))).sum();
            let span = f64::from(level - background);
            let c = if edges == 0 || excess <= 0.0 { 1.0 } else { 2.0 * excess / (span * edges as f64) };
            if c >= 1.0 || c.is_nan() {
                stats.at_bound += 1;
                continue;
            }
            let source = (f64::from(background) + span / c.max(1e-12)).min(f64::from(level * MAX_RATIO));
            let c = span / (source - f64::from(background)); // with the cap
            let border = f64::from(background) + (source - f64::from(background)) * (1.0 + c) / 2.0;
            let has_interior = covered.contains(&true);
            for (&p, &inner) in members.iter().zip(&covered) {
                let v = if !has_interior {
                    (f64::from(level) * border).sqrt()
                } else if inner {
                    source
                } else {
                    border
                };
                let v = (v as f32).max(level);
                if v > level {
                    stats.raised += 1;
                }
                pixels[p][ch] = v;
            }
        }
    }
    Recovered { region, pixels, stats }
}
