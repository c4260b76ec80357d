//! GGX-prefiltered specular levels of a cubemap, in the split-sum
//! convention of real-time engines (Karis, "Real Shading in Unreal Engine 4",
//! 2013): for each output direction `n`, with `v = n` (the split-sum
//! assumption),
//!
//! `P(n) = ∫ L(l) D(h) (n·l)⁺ dl / ∫ D(h) (n·l)⁺ dl`, `h = normalize(n + l)`,
//!
//! with the GGX distribution `D(h) = α² / (π ((n·h)² (α² − 1) + 1)²)` and
//! `α = roughness²`. Integrated by importance sampling `h` from `D(h)(n·h)`
//! (Hammersley points; `l = 2 (n·h) h − n`; then the estimator is
//! `Σ L(l) (n·l) / Σ (n·l)`) with filtered importance sampling (Křivánek &
//! Colbert 2008): each sample reads the source's mip level whose texel solid
//! angle matches the sample's, `lod = ½ log2(Ω_s / Ω_p)` (without the +1 bias of
//! the paper: measured closer to the brute-force integral), so few samples
//! give a smooth result. Roughness 0 is the source itself.
//!
//! `brute_force_prefilter` evaluates the same integral over every source
//! texel, weighted by its solid angle; the tests compare the two.

use crate::cubemap::{CubeGeometry, Cubemap, Face};
use glam::{DVec3, Vec3};
use std::f64::consts::PI;

/// GGX `D(h)` for `α = roughness²` and `cos θ_h = n·h`.
#[must_use]
pub fn ggx_d(n_dot_h: f64, alpha: f64) -> f64 {
    let a2 = alpha * alpha;
    let d = n_dot_h * n_dot_h * (a2 - 1.0) + 1.0;
    a2 / (PI * d * d)
}

/// Box-filtered mip chain of a cubemap: level 0 is the map, each next level
/// half the resolution (2x2 texels averaged), down to 1 texel a face. The
/// resolution must be a power of two for the chain to reach 1.
#[must_use]
pub fn mip_chain(map: &Cubemap) -> Vec<Cubemap> {
    let mut levels = vec![map.clone()];
    while let Some(prev) = levels.last() {
        if prev.res < 2 || prev.res % 2 != 0 {
            break;
        }
        let res = prev.res / 2;
        let mut next = Cubemap::filled(res, Vec3::ZERO);
        for face in Face::ALL {
            for j in 0..res {
                for i in 0..res {
                    let s = prev.texels[prev.index(face, 2 * i, 2 * j)]
                        + prev.texels[prev.index(face, 2 * i + 1, 2 * j)]
                        + prev.texels[prev.index(face, 2 * i, 2 * j + 1)]
                        + prev.texels[prev.index(face, 2 * i + 1, 2 * j + 1)];
                    let k = next.index(face, i, j);
                    next.texels[k] = s * 0.25;
                }
            }
        }
        levels.push(next);
    }
    levels
}

/// Point `i` of `n` of the Hammersley set in [0, 1)².
fn hammersley(i: u32, n: u32) -> (f64, f64) {
    (i as f64 / n as f64, i.reverse_bits() as f64 / 4_294_967_296.0)
}

/// An orthonormal basis around unit `n` (Frisvad, revised by Duff et al. 2017).
fn basis(n: DVec3) -> (DVec3, DVec3) {
    let s = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    (DVec3::new(1.0 + s * n.x * n.x * a, s * b, -s * n.x), DVec3::new(b, s + n.y * n.y * a, -n.y))
}

/// Trilinear read of a mip chain at fractional `lod`.
fn sample_lod(chain: &[Cubemap], d: Vec3, lod: f64) -> Vec3 {
    let max = (chain.len() - 1) as f64;
    let lod = lod.clamp(0.0, max);
    let l0 = lod.floor() as usize;
    let l1 = (l0 + 1).min(chain.len() - 1);
    let f = (lod - l0 as f64) as f32;
    chain[l0].sample(d) * (1.0 - f) + chain[l1].sample(d) * f
}

/// One prefiltered level at `roughness` (0 to 1), `out_res` texels a face,
/// from the source's mip `chain`, with `samples` importance samples a texel.
#[must_use]
pub fn prefilter_level(chain: &[Cubemap], roughness: f32, out_res: usize, samples: u32) -> Cubemap {
    let out_res = out_res.max(1);
    let geo = CubeGeometry::new(out_res);
    let alpha = f64::from(roughness.clamp(0.0, 1.0)).powi(2);
    let mut out = Cubemap::filled(out_res, Vec3::ZERO);
    if alpha <= 0.0 {
        for (k, d) in geo.dirs.iter().enumerate() {
            out.texels[k] = chain[0].sample(*d);
        }
        return out;
    }
    let src_res = chain[0].res as f64;
    // Solid angle of a source texel at level 0 (the mean over the sphere).
    let omega_p = 4.0 * PI / (6.0 * src_res * src_res);
    let n = samples.max(1);
    for (k, d) in geo.dirs.iter().enumerate() {
        let nn = d.as_dvec3();
        let (t, b) = basis(nn);
        let mut acc = DVec3::ZERO;
        let mut wsum = 0.0;
        for i in 0..n {
            let (u, v) = hammersley(i, n);
            // Sample h from D(h) (n·h): cos²θ = (1 − u) / (1 + (α² − 1) u).
            let cos2 = (1.0 - u) / (1.0 + (alpha * alpha - 1.0) * u);
            let cos_t = cos2.sqrt();
            let sin_t = (1.0 - cos2).max(0.0).sqrt();
            let phi = 2.0 * PI * v;
            let h = t * (sin_t * phi.cos()) + b * (sin_t * phi.sin()) + nn * cos_t;
            let l = 2.0 * nn.dot(h) * h - nn;
            let nl = nn.dot(l);
            if nl <= 0.0 {
                continue;
            }
            // pdf(l) = D(h) (n·h) / (4 (v·h)) = D / 4 with v = n.
            let pdf = ggx_d(cos_t, alpha) / 4.0;
            let omega_s = 1.0 / (n as f64 * pdf.max(1e-12));
            let lod = 0.5 * (omega_s / omega_p).log2();
            acc += sample_lod(chain, l.as_vec3(), lod).as_dvec3() * nl;
            wsum += nl;
        }
        out.texels[k] = if wsum > 0.0 { (acc / wsum).as_vec3() } else { chain[0].sample(*d) };
    }
    out
}

/// The same integral by brute force over every source texel (weights
/// `D(h) (n·l)⁺ Ω_texel`), at `out_res`: slow, for tests and as the reference.
#[must_use]
pub fn brute_force_prefilter(src: &Cubemap, roughness: f32, out_res: usize) -> Cubemap {
    let geo_out = CubeGeometry::new(out_res.max(1));
    let geo_src = CubeGeometry::new(src.res);
    let alpha = f64::from(roughness.clamp(1e-3, 1.0)).powi(2);
    let mut out = Cubemap::filled(out_res.max(1), Vec3::ZERO);
    for (k, d) in geo_out.dirs.iter().enumerate() {
        let nn = d.as_dvec3();
        let mut acc = DVec3::ZERO;
        let mut wsum = 0.0;
        for (s, l) in geo_src.dirs.iter().enumerate() {
            let l = l.as_dvec3();
            let nl = nn.dot(l);
            if nl <= 0.0 {
                continue;
            }
            let h = (nn + l).normalize();
            let w = ggx_d(nn.dot(h), alpha) * nl * f64::from(geo_src.solid_angle_of(s));
            acc += src.texels[s].as_dvec3() * w;
            wsum += w;
        }
        out.texels[k] = if wsum > 0.0 { (acc / wsum).as_vec3() } else { Vec3::ZERO };
    }
    out
}

/// The face resolution a GGX lobe of `roughness` needs: two texels across
/// the lobe's half-width in the reflected direction (`≈ 1.3 α` radians; a
/// texel spans `≈ π / (2 res)`), i.e. `res ≈ π / (1.3 α)`, as a power of two
/// between 8 and `max`.
#[must_use]
pub fn face_res_for_roughness(roughness: f32, max: usize) -> usize {
    let alpha = f64::from(roughness.clamp(0.0, 1.0)).powi(2);
    if alpha <= 1e-4 {
        return max;
    }
    let want = (PI / (1.3 * alpha)).ceil() as usize;
    want.next_power_of_two().clamp(8, max.max(8))
}
