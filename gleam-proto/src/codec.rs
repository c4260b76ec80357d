//! The compact wire encoding of one radiance sample: 12 bytes.
//!
//! | bytes | field | encoding | precision |
//! |---|---|---|---|
//! | 0..4 | direction | octahedral, two `u16` (x then y, little-endian), nearest of the four neighbouring codes | angle error ≤ [`MAX_DIR_ERROR_DEG`] |
//! | 4..8 | radiance | RGB9E5 `u32` little-endian (R bits 0..9, G 9..18, B 18..27, exponent 27..32, bias 15) | each channel within 2⁻⁹ × the largest channel, / (1 − 2⁻¹⁰) where the largest rounds up to the next exponent (and at least 2⁻²⁵ absolute); range 0 to [`RGB9E5_MAX`] |
//! | 8..10 | reliability | `u16` log2 code: r = 2^(q / 1024 − 32), q in 1..=65535 (0 is invalid) | relative ≤ 0.034 % (half a step of 2^(1/1024)) |
//! | 10..12 | footprint and clip flag | bit 15: clipped; bits 0..15: ω = 2^(q / 512 − 48) sr, q in 1..=32767 (0 is invalid) | relative ≤ 0.068 % |
//!
//! The encoding cannot carry a NaN, an infinity, a negative radiance or a
//! non-unit direction: every code decodes to a valid sample, except the
//! reserved zero codes of reliability and footprint, which the decoder
//! rejects. Values beyond a field's range are clamped by the encoder and
//! counted in [`EncodeReport`], never silently.

use gleam_core::glam::Vec3;
use gleam_core::sampling::{Sample, SourceId};
use gleam_core::store::sample_is_valid;

/// Bytes per encoded sample.
pub const SAMPLE_BYTES: usize = 12;
/// The largest radiance RGB9E5 carries: (511 / 512) · 2^16.
pub const RGB9E5_MAX: f32 = 65408.0;
/// Worst angle between a unit direction and its decoded code, degrees
/// (measured worst 0.0073° over 200 000 directions, test `direction_error_is_bounded`).
pub const MAX_DIR_ERROR_DEG: f32 = 0.008;
/// Smallest and largest reliability the code carries: 2^(1/1024 − 32) and
/// 2^(65535/1024 − 32) (about 2.3e-10 and 4.3e9).
#[must_use]
pub fn reliability_range() -> (f32, f32) {
    (log_decode(1, 32.0, 1024.0), log_decode(u16::MAX, 32.0, 1024.0))
}

/// Smallest and largest footprint the code carries, steradians: 2^(1/512 − 48)
/// and 2^(32767/512 − 48) (about 3.6e-15 and 65500).
#[must_use]
pub fn footprint_range() -> (f32, f32) {
    (log_decode(1, 48.0, 512.0), log_decode(0x7fff, 48.0, 512.0))
}

/// Why a sample could not be encoded or decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SampleCodecError {
    /// A sample to encode is not valid (non-finite, non-unit direction,
    /// negative radiance, non-positive reliability or footprint).
    #[error("sample {index} is invalid (non-finite, non-unit direction, negative radiance, or non-positive reliability or footprint)")]
    InvalidSample {
        /// Its index in the batch.
        index: usize,
    },
    /// The sample bytes are not a whole number of samples.
    #[error("sample data is {len} bytes, not a multiple of {SAMPLE_BYTES}")]
    Truncated {
        /// Length given.
        len: usize,
    },
    /// A reserved code (reliability or footprint 0).
    #[error("sample {index} uses the reserved code 0 for its {field}")]
    Reserved {
        /// Index of the sample.
        index: usize,
        /// Which field.
        field: &'static str,
    },
}

/// What encoding clamped (never silent).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EncodeReport {
    /// Samples whose radiance exceeded [`RGB9E5_MAX`] in some channel.
    pub clamped_radiance: usize,
    /// Samples whose reliability was outside [`reliability_range`].
    pub clamped_reliability: usize,
    /// Samples whose footprint was outside [`footprint_range`].
    pub clamped_footprint: usize,
}

/// Octahedral wrap of the lower hemisphere.
fn oct_wrap(x: f32, y: f32) -> (f32, f32) {
    ((1.0 - y.abs()) * sign_nz(x), (1.0 - x.abs()) * sign_nz(y))
}

/// `+1` for `v >= 0`, `-1` otherwise (no zero, unlike `signum` of -0.0 care).
fn sign_nz(v: f32) -> f32 {
    if v >= 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// Decodes a 16-bit octahedral code to a unit direction.
///
/// f = q / 65535 · 2 − 1 per axis; n = (f.x, f.y, 1 − |f.x| − |f.y|);
/// where n.z < 0, (n.x, n.y) is folded back: t = −n.z, n.x −= sign(n.x)·t.
#[must_use]
pub fn oct_decode(qx: u16, qy: u16) -> Vec3 {
    let fx = qx as f32 / 65535.0 * 2.0 - 1.0;
    let fy = qy as f32 / 65535.0 * 2.0 - 1.0;
    let mut n = Vec3::new(fx, fy, 1.0 - fx.abs() - fy.abs());
    let t = (-n.z).max(0.0);
    n.x -= sign_nz(n.x) * t;
    n.y -= sign_nz(n.y) * t;
    n.normalize()
}

/// Encodes a unit direction: the best of the four codes around the exact
/// octahedral point (`dir` must be normalized).
#[must_use]
pub fn oct_encode(dir: Vec3) -> (u16, u16) {
    let l1 = dir.x.abs() + dir.y.abs() + dir.z.abs();
    let (mut px, mut py) = (dir.x / l1, dir.y / l1);
    if dir.z < 0.0 {
        (px, py) = oct_wrap(px, py);
    }
    let to = |p: f32| ((p.clamp(-1.0, 1.0) * 0.5 + 0.5) * 65535.0) as f64;
    let (ux, uy) = (to(px), to(py));
    let mut best = (0u16, 0u16);
    let mut best_dot = f32::NEG_INFINITY;
    for cx in [ux.floor(), ux.ceil()] {
        for cy in [uy.floor(), uy.ceil()] {
            let (qx, qy) = (cx.clamp(0.0, 65535.0) as u16, cy.clamp(0.0, 65535.0) as u16);
            let d = oct_decode(qx, qy).dot(dir);
            if d > best_dot {
                best_dot = d;
                best = (qx, qy);
            }
        }
    }
    best
}

/// Encodes linear RGB as RGB9E5 (the `EXT_texture_shared_exponent`
/// algorithm): e = max(−16, ⌊log2 max⌋) + 16, mantissas rounded to
/// ⌊c / 2^(e − 24) + ½⌋, the exponent bumped when the largest rounds to 512.
/// Channels are clamped to [0, [`RGB9E5_MAX`]]; returns the code and whether
/// a channel was clamped from above.
#[must_use]
pub fn rgb9e5_encode(c: Vec3) -> (u32, bool) {
    let clamped = c.max_element() > RGB9E5_MAX;
    let r = c.x.clamp(0.0, RGB9E5_MAX);
    let g = c.y.clamp(0.0, RGB9E5_MAX);
    let b = c.z.clamp(0.0, RGB9E5_MAX);
    let m = r.max(g).max(b);
    if m < 2f32.powi(-25) {
        return (0, clamped);
    }
    // ⌊log2 m⌋ exactly from the f32 exponent bits (m is normal here).
    let floor_log2 = ((m.to_bits() >> 23) & 0xff) as i32 - 127;
    let mut e = floor_log2.max(-16) + 16;
    let mut scale = exp2i(e - 24);
    if (m as f64 / scale + 0.5).floor() >= 512.0 {
        e += 1;
        scale *= 2.0;
    }
    let q = |v: f32| ((v as f64 / scale + 0.5).floor() as u32).min(511);
    let code = q(r) | (q(g) << 9) | (q(b) << 18) | ((e as u32) << 27);
    (code, clamped)
}

/// 2^k for small k, exactly.
fn exp2i(k: i32) -> f64 {
    f64::from_bits(((k + 1023) as u64) << 52)
}

/// Decodes RGB9E5: c = mantissa · 2^(e − 24).
#[must_use]
pub fn rgb9e5_decode(code: u32) -> Vec3 {
    let e = (code >> 27) as i32;
    let scale = 2f32.powi(e - 24);
    Vec3::new((code & 511) as f32 * scale, ((code >> 9) & 511) as f32 * scale, ((code >> 18) & 511) as f32 * scale)
}

/// Log2 code of a positive value: q = round((log2 v + offset) · steps), in 1..=max.
fn log_encode(v: f32, offset: f64, steps: f64, max: u16) -> (u16, bool) {
    let q = ((v as f64).log2() + offset) * steps;
    let r = q.round();
    if r < 1.0 {
        (1, true)
    } else if r > max as f64 {
        (max, true)
    } else {
        (r as u16, false)
    }
}

/// Inverse of [`log_encode`].
fn log_decode(q: u16, offset: f64, steps: f64) -> f32 {
    (q as f64 / steps - offset).exp2() as f32
}

/// Appends the samples' 12-byte codes to `out`. Every sample must pass
/// [`sample_is_valid`]; out-of-range values are clamped and counted.
pub fn encode_samples(samples: &[Sample], out: &mut Vec<u8>) -> Result<EncodeReport, SampleCodecError> {
    let mut report = EncodeReport::default();
    if let Some(index) = samples.iter().position(|s| !sample_is_valid(s)) {
        return Err(SampleCodecError::InvalidSample { index });
    }
    out.reserve(samples.len() * SAMPLE_BYTES);
    for s in samples {
        let (qx, qy) = oct_encode(s.dir.normalize());
        let (rgb, rc) = rgb9e5_encode(s.radiance);
        let (rel, lc) = log_encode(s.reliability, 32.0, 1024.0, u16::MAX);
        let (fp, fc) = log_encode(s.footprint_sr, 48.0, 512.0, 0x7fff);
        report.clamped_radiance += rc as usize;
        report.clamped_reliability += lc as usize;
        report.clamped_footprint += fc as usize;
        out.extend_from_slice(&qx.to_le_bytes());
        out.extend_from_slice(&qy.to_le_bytes());
        out.extend_from_slice(&rgb.to_le_bytes());
        out.extend_from_slice(&rel.to_le_bytes());
        out.extend_from_slice(&(fp | if s.clipped { 0x8000 } else { 0 }).to_le_bytes());
    }
    Ok(report)
}

/// Decodes sample codes, giving each the batch's `timestamp_ms` and `source`.
/// Allocates exactly `bytes.len() / 12` samples.
pub fn decode_samples(bytes: &[u8], timestamp_ms: i64, source: SourceId) -> Result<Vec<Sample>, SampleCodecError> {
    if bytes.len() % SAMPLE_BYTES != 0 {
        return Err(SampleCodecError::Truncated { len: bytes.len() });
    }
    let mut out = Vec::with_capacity(bytes.len() / SAMPLE_BYTES);
    for (index, c) in bytes.chunks_exact(SAMPLE_BYTES).enumerate() {
        let u16_at = |i: usize| u16::from_le_bytes([c[i], c[i + 1]]);
        let rgb = u32::from_le_bytes([c[4], c[5], c[6], c[7]]);
        let rel = u16_at(8);
        let fp = u16_at(10);
        if rel == 0 {
            return Err(SampleCodecError::Reserved { index, field: "reliability" });
        }
        if fp & 0x7fff == 0 {
            return Err(SampleCodecError::Reserved { index, field: "footprint" });
        }
        out.push(Sample {
            dir: oct_decode(u16_at(0), u16_at(2)),
            radiance: rgb9e5_decode(rgb),
            reliability: log_decode(rel, 32.0, 1024.0),
            footprint_sr: log_decode(fp & 0x7fff, 48.0, 512.0),
            timestamp_ms,
            source,
            clipped: fp & 0x8000 != 0,
        });
    }
    Ok(out)
}
