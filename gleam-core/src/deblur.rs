//! The blur of pixel and reconstruction undone, before sampling.
//!
//! A pixel records the mean of the radiance over its square, not the
//! radiance at its centre: a box blur one pixel wide. The composers then
//! spread each sample over about its own footprint again (inverse-distance
//! weights and a nearest fill over samples a pixel apart): a second box.
//! Each has variance `1/12` px² along each image axis. To second order a
//! blur of small variance `s²` per axis is `v = u + (s²/2) ∇²u`, so
//! `u ≈ v - (s²/2) ∇²v`. With the four-neighbour Laplacian
//! `∇²v_k = Σ_q (v_q - v_k)` and `s² = n / 12` for `n` boxes:
//!
//! ```text
//! u_k = v_k + (n / 24) Σ_q (v_k - v_q)
//! ```
//!
//! With `n = 1` this is exact for a quadratic: a box-averaged
//! `x² + y²` is `x² + y² + 1/6`, and the sum is `-4`, so `u = x² + y²`.
//!
//! **Light kept.** The sum runs as exchanges between neighbour pairs, in
//! light (radiance times the pixel's reflected solid angle `Ω`, which
//! grows fast towards the ball's rim): pair `(k, q)` moves
//! `F = (n / 24) (v_k - v_q) min(Ω_k, Ω_q)` from `q` to `k`, and
//! `u_k = v_k + Σ_q F_kq / Ω_k`. Every exchange adds to one pixel what it
//! takes from the other, so `Σ u Ω = Σ v Ω`: the light the view saw, and
//! so the irradiance, is unchanged. With equal footprints it is the formula
//! above.
//!
//! **Never below a quarter.** Near a lamp `v_k - v_q` is far larger than
//! the dark pixel's own value; the formula would take it below zero. Each
//! exchange takes at most `(1 - KEEP) / 4` of the giver's value (its light
//! `v Ω`), so a pixel keeps at least [`KEEP`] of its value over its four
//! exchanges: never negative, and a lamp's dark neighbours are not emptied
//! (the log error there would be larger than the blur's). Limited
//! exchanges are counted. Channels are done each on its own.
//!
//! **Below the clip level.** In an 8-bit view (one with clipped pixels, at
//! the clip level `L`: the largest channel of its clipped pixels) a pixel
//! that read below `L` is not lifted to it: each exchange gives a receiver
//! at most a quarter of its room below [`CEILING`] `L`, per channel, so over
//! its four exchanges it stays below. A reading at the clip level would be
//! one the camera could not have made, and the composers' bound rule
//! ([`crate::compose::bound`]) relies on every unclipped sample of a view
//! reading below that view's clipped ones. Capped exchanges are counted.
//!
//! **Noise left alone.** When the view gives its camera's noise
//! ([`crate::view::NoiseProfile`]: a pixel of radiance `v` has variance
//! `σ² = a v + b`), the difference of two pixels holding the same light has
//! standard deviation `sqrt(σ_k² + σ_q²)`, and an exchange moves only the
//! part of `v_k - v_q` beyond [`NOISE_ALLOWANCE`] of it (a soft threshold,
//! per channel): differences the noise alone could make are not sharpened.
//! Without a profile every difference is taken as light.
//!
//! **What takes no part.** Pixels off the ball (`Ω = 0`: not this scene)
//! and clipped pixels (their value is a bound, or light recovered from the
//! halo, [`crate::declip`]) exchange nothing; nor do their neighbours with
//! them. Each exchange reads the values as recorded (not as already
//! changed), so the result does not depend on the order of the pairs.
//!
//! **Measured** (docs/results.md, "The blur of pixel and reconstruction
//! undone"): `n = 2`, [`DEFAULT_BOXES`], the two boxes above. With every
//! ball pixel of 1 to 8 views of the ten shared maps (four of them never
//! used to choose anything), HDR and 8-bit, it lowers the log error of
//! both composers in all 80 configurations and leaves the SH error about
//! where it was; 1, 3 and 4 boxes: figures there. Sensor noise of a view
//! without a profile is amplified too, by about `1 + n / 6` in standard
//! deviation: with noisy views of a low-contrast map it can raise the log
//! error (measured there; with the profile, the allowance takes that back);
//! `deblur = 0` turns it off. It assumes frames as a sensor records them:
//! frames a camera's image processor has already sharpened hold less of
//! the blur (not measured here: the synthetic views are not sharpened).

use crate::declip::{BoxValues, Region};
use crate::view::RgbImage;
use glam::Vec3;

/// Pixel boxes undone by default: the pixel's own and the composer's
/// reconstruction (the module's derivation, checked by measured error).
pub const DEFAULT_BOXES: f32 = 2.0;

/// The most boxes a policy may undo: twice the derivation's two, past
/// which the second-order model is far from what it was made for (and
/// noise grows as `1 + n / 6`).
pub const MAX_BOXES: f32 = 4.0;

/// The least part of its value a pixel keeps, however bright its
/// neighbours.
pub const KEEP: f32 = 0.25;

/// The most an unclipped pixel of an 8-bit view may reach, as a part of
/// the view's clip level: below the value of code 255 and above that of
/// 254 (0.991 of it in sRGB).
pub const CEILING: f32 = 0.999;

/// Standard deviations of a pair's difference that the deblur leaves to
/// noise when the view gives its noise profile (measured, docs/results.md:
/// of 1, 2 and 3, 2 was the lowest log error or within 0.001 of it in every
/// case tried).
pub const NOISE_ALLOWANCE: f32 = 2.0;

/// What [`deblur`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DeblurStats {
    /// Neighbour pairs that exchanged light.
    pub exchanges: usize,
    /// Of those, the ones limited so that the giver keeps [`KEEP`] of its
    /// value (in some channel).
    pub limited: usize,
    /// Of those, the ones limited so that the receiver stays below
    /// [`CEILING`] of an 8-bit view's clip level (in some channel).
    pub capped: usize,
}

/// A box of an image with its pixels deblurred.
pub type Deblurred = BoxValues<DeblurStats>;

/// Undoes `boxes` pixel boxes of blur (the module's formula) in `region` of
/// `image`. `solid_angle[(y - y0) * width + (x - x0)]` is each pixel's
/// reflected solid angle: positive for the pixels that take part (the
/// ball's, with finite non-negative values), zero for the rest, which are
/// copied as they are. `noise`: `(a, b)` when the variance of a pixel of
/// radiance `v` is known to be `a v + b` (each finite, non-negative), else
/// `None`. `boxes` must be finite and non-negative (0: a copy); `image`'s
/// pixels in the region finite and non-negative where `solid_angle` is
/// positive.
#[must_use]
pub fn deblur(image: &RgbImage, region: Region, solid_angle: &[f32], boxes: f32, noise: Option<(f32, f32)>) -> Deblurred {
    let (w, h) = (region.width(), region.y1.saturating_sub(region.y0));
    let at = |x: usize, y: usize| (region.y0 + y) * image.width + region.x0 + x;
    let mut pixels: Vec<Vec3> = (0..w * h).map(|k| image.pixels[at(k % w, k / w)]).collect();
    let mut stats = DeblurStats::default();
    if boxes <= 0.0 || solid_angle.len() != w * h {
        return Deblurred { region, pixels, stats };
    }
    let c = boxes / 24.0;
    let most = (1.0 - KEEP) / 4.0;
    let part: Vec<bool> = (0..w * h).map(|k| solid_angle[k] > 0.0 && !image.is_clipped(at(k % w, k / w))).collect();
    // The clip level of an 8-bit view (0: none clipped in the box), and the
    // most a pixel may gain in one exchange: a quarter of its room below
    // the ceiling, in light.
    let level = if image.clipped.is_empty() {
        0.0
    } else {
        (0..w * h).filter(|&k| image.is_clipped(at(k % w, k / w))).map(|k| pixels[k].max_element()).fold(0.0f32, f32::max)
    };
    let room = |v: Vec3, o: f32| (Vec3::splat(level * CEILING) - v).max(Vec3::ZERO) * (0.25 * o);
    let mut change = vec![Vec3::ZERO; w * h];
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            if !part[k] {
                continue;
            }
            let right = (x + 1 < w).then_some(k + 1);
            let down = (y + 1 < h).then_some(k + w);
            for q in [right, down].into_iter().flatten() {
                if !part[q] {
                    continue;
                }
                let (vk, vq) = (pixels[k], pixels[q]);
                let (ok, oq) = (solid_angle[k], solid_angle[q]);
                // Light from q to k (negative: from k to q), each giver
                // keeping its share.
                let dv = match noise {
                    Some((a, b)) => {
                        let allow = (vk * a + vq * a + Vec3::splat(2.0 * b)).max(Vec3::ZERO).sqrt() * NOISE_ALLOWANCE;
                        (vk - vq).signum() * ((vk - vq).abs() - allow).max(Vec3::ZERO)
                    }
                    None => vk - vq,
                };
                let f = dv * (c * ok.min(oq));
                let limit_k = vk * (most * ok);
                let limit_q = vq * (most * oq);
                let kept = f.min(limit_q).max(-limit_k);
                let limited = if level > 0.0 {
                    let l = kept.min(room(vk, ok)).max(-room(vq, oq));
                    stats.capped += usize::from(l != kept);
                    l
                } else {
                    kept
                };
                stats.exchanges += 1;
                stats.limited += usize::from(kept != f);
                change[k] += limited / ok;
                change[q] -= limited / oq;
            }
        }
    }
    for (p, d) in pixels.iter_mut().zip(&change) {
        *p = (*p + *d).max(Vec3::ZERO);
    }
    Deblurred { region, pixels, stats }
}
