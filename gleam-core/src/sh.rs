//! 9-coefficient (order 2) spherical harmonics of radiance, and irradiance
//! from them (Ramamoorthi & Hanrahan, "An Efficient Representation for
//! Irradiance Environment Maps", SIGGRAPH 2001).
//!
//! Index convention `k = l (l + 1) + m`: `[Y00, Y1-1, Y10, Y11, Y2-2, Y2-1,
//! Y20, Y21, Y22]`, real basis on the world axes `(x, y, z)` of a unit
//! direction:
//!
//! | k | Y |
//! |---|---|
//! | 0 | `0.282095` |
//! | 1 | `0.488603 y` |
//! | 2 | `0.488603 z` |
//! | 3 | `0.488603 x` |
//! | 4 | `1.092548 x y` |
//! | 5 | `1.092548 y z` |
//! | 6 | `0.315392 (3 z² - 1)` |
//! | 7 | `1.092548 x z` |
//! | 8 | `0.546274 (x² - y²)` |
//!
//! Projection: `L_k = sum_texels L(w) Y_k(w) Omega(w)` (every texel weighted
//! by its solid angle). Irradiance at normal `n = (x, y, z)`:
//!
//! `E(n) = c1 L22 (x² - y²) + c3 L20 z² + c4 L00 - c5 L20
//!        + 2 c1 (L2-2 x y + L21 x z + L2-1 y z)
//!        + 2 c2 (L11 x + L1-1 y + L10 z)`
//!
//! with `c1 = 0.429043, c2 = 0.511664, c3 = 0.743125, c4 = 0.886227,
//! c5 = 0.247708`.

use crate::sphere::{CubeView, SphereMap};
use glam::{DVec3, Vec3, Vec4};
use serde::{Deserialize, Serialize};

/// The real SH basis of order 2 at unit `d`, in the module's index order.
#[must_use]
pub fn basis(d: Vec3) -> [f32; 9] {
    let (x, y, z) = (d.x, d.y, d.z);
    [
        0.282_095,
        0.488_603 * y,
        0.488_603 * z,
        0.488_603 * x,
        1.092_548 * x * y,
        1.092_548 * y * z,
        0.315_392 * (3.0 * z * z - 1.0),
        1.092_548 * x * z,
        0.546_274 * (x * x - y * y),
    ]
}

/// Nine RGB coefficients of radiance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sh9 {
    /// Coefficient `k` (RGB).
    pub coeffs: [Vec3; 9],
}

const C1: f32 = 0.429_043;
const C2: f32 = 0.511_664;
const C3: f32 = 0.743_125;
const C4: f32 = 0.886_227;
const C5: f32 = 0.247_708;

impl Sh9 {
    /// Projects a map (solid-angle weighted, f64 sums): the plain form, one
    /// call a texel; [`Sh9::project_cube`] is the fast one for cubemaps.
    #[must_use]
    pub fn project(map: &dyn SphereMap) -> Sh9 {
        let mut acc = [DVec3::ZERO; 9];
        map.for_each_texel(&mut |d, o, c| {
            let y = basis(d);
            let c = c.as_dvec3() * f64::from(o);
            for k in 0..9 {
                acc[k] += c * f64::from(y[k]);
            }
        });
        Sh9 { coeffs: acc.map(|v| v.as_vec3()) }
    }

    /// Projects a cubemap: the sum of [`Sh9::project`] over the same texels,
    /// computed four texels at a time. Each row's sums are kept in `f32`
    /// lanes (at most `res / 4` terms a lane: a relative rounding error of
    /// about `res / 4 × 6e-8`) and added in `f64`. The basis is evaluated in
    /// [`basis`]'s order of operations. 3.2x to 4.1x faster than
    /// [`Sh9::project`] on a 128 px map (the `sh-stage` group of the compose
    /// bench, docs/results.md); test `cube_projection_matches_the_plain_projection`.
    /// `view.geometry.res` must equal `view.map.res`.
    #[must_use]
    pub fn project_cube(view: &CubeView<'_>) -> Sh9 {
        let res = view.map.res;
        let per_face = res * res;
        let (texels, dirs, omega) = (&view.map.texels, &view.geometry.dirs, &view.geometry.solid_angle);
        let mut acc = [DVec3::ZERO; 9];
        let lanes = |v: Vec4| v.as_dvec4().element_sum();
        for (k0, (row_t, row_d)) in texels.chunks_exact(res).zip(dirs.chunks_exact(res)).enumerate() {
            let row_o = &omega[(k0 * res) % per_face..][..res];
            let mut a = [[Vec4::ZERO; 3]; 9];
            let mut rest = [DVec3::ZERO; 9];
            let quads = res / 4;
            for q in 0..quads {
                let (t, d) = (&row_t[4 * q..4 * q + 4], &row_d[4 * q..4 * q + 4]);
                let o = Vec4::from_slice(&row_o[4 * q..4 * q + 4]);
                let x = Vec4::new(d[0].x, d[1].x, d[2].x, d[3].x);
                let y = Vec4::new(d[0].y, d[1].y, d[2].y, d[3].y);
                let z = Vec4::new(d[0].z, d[1].z, d[2].z, d[3].z);
                let c = [
                    Vec4::new(t[0].x, t[1].x, t[2].x, t[3].x) * o,
                    Vec4::new(t[0].y, t[1].y, t[2].y, t[3].y) * o,
                    Vec4::new(t[0].z, t[1].z, t[2].z, t[3].z) * o,
                ];
                let ys = [
                    Vec4::splat(0.282_095),
                    Vec4::splat(0.488_603) * y,
                    Vec4::splat(0.488_603) * z,
                    Vec4::splat(0.488_603) * x,
                    Vec4::splat(1.092_548) * x * y,
                    Vec4::splat(1.092_548) * y * z,
                    Vec4::splat(0.315_392) * (Vec4::splat(3.0) * z * z - Vec4::ONE),
                    Vec4::splat(1.092_548) * x * z,
                    Vec4::splat(0.546_274) * (x * x - y * y),
                ];
                for (ak, yk) in a.iter_mut().zip(ys) {
                    for (akc, cc) in ak.iter_mut().zip(c) {
                        *akc += cc * yk;
                    }
                }
            }
            for i in 4 * quads..res {
                let y = basis(row_d[i]);
                let c = row_t[i].as_dvec3() * f64::from(row_o[i]);
                for (r, yk) in rest.iter_mut().zip(y) {
                    *r += c * f64::from(yk);
                }
            }
            for ((acc_k, ak), r) in acc.iter_mut().zip(a).zip(rest) {
                *acc_k += DVec3::new(lanes(ak[0]), lanes(ak[1]), lanes(ak[2])) + r;
            }
        }
        Sh9 { coeffs: acc.map(|v| v.as_vec3()) }
    }

    /// Irradiance at unit normal `n` by the Ramamoorthi-Hanrahan formula.
    #[must_use]
    pub fn irradiance(&self, n: Vec3) -> Vec3 {
        let l = &self.coeffs;
        let (x, y, z) = (n.x, n.y, n.z);
        l[8] * (C1 * (x * x - y * y)) + l[6] * (C3 * z * z) + l[0] * C4 - l[6] * C5
            + (l[4] * (x * y) + l[7] * (x * z) + l[5] * (y * z)) * (2.0 * C1)
            + (l[3] * x + l[1] * y + l[2] * z) * (2.0 * C2)
    }

    /// Radiance reconstructed at `d` (band-limited): `sum_k L_k Y_k(d)`.
    #[must_use]
    pub fn radiance(&self, d: Vec3) -> Vec3 {
        let y = basis(d);
        (0..9).fold(Vec3::ZERO, |a, k| a + self.coeffs[k] * y[k])
    }
}

/// The Gram matrix of the SH basis over the observed part of the sphere,
/// G_ij = ∫_R Y_i Y_j dω, from `(direction, solid angle)` pairs of the observed
/// region R, scaled by `4π / total` where `total` is the solid angle of the
/// whole sampling grid (so that full coverage gives the identity: the basis
/// is orthonormal). Its eigenvalues say how well each SH mode is observed:
/// an eigenvalue near 0 is a mode the samples do not constrain, which the
/// estimate then takes from the hole filling instead.
#[must_use]
#[allow(clippy::needless_range_loop)] // index loops mirror the matrix formula
pub fn observed_gram(observed: impl Iterator<Item = (Vec3, f64)>, total: f64) -> [[f64; 9]; 9] {
    let mut g = [[0.0f64; 9]; 9];
    for (d, w) in observed {
        let y = basis(d);
        for i in 0..9 {
            let wi = w * f64::from(y[i]);
            for j in i..9 {
                g[i][j] += wi * f64::from(y[j]);
            }
        }
    }
    let scale = if total > 0.0 { 4.0 * std::f64::consts::PI / total } else { 0.0 };
    for i in 0..9 {
        for j in i..9 {
            g[i][j] *= scale;
            g[j][i] = g[i][j];
        }
    }
    g
}

/// Eigenvalues of a symmetric 9x9 matrix, ascending, by cyclic Jacobi
/// rotations: each rotation zeroes `a_pq` with `θ = ½ atan2(2 a_pq, a_qq − a_pp)`;
/// stops when the off-diagonal sum of squares is below 1e-24 of the total or
/// after 64 sweeps. The matrix must be finite.
#[must_use]
#[allow(clippy::needless_range_loop)] // index loops mirror the rotation formulas
pub fn symmetric_eigenvalues(mut a: [[f64; 9]; 9]) -> [f64; 9] {
    let norm: f64 = a.iter().flatten().map(|v| v * v).sum();
    for _ in 0..64 {
        let off: f64 = (0..9).flat_map(|i| (0..9).filter(move |&j| j != i).map(move |j| (i, j))).map(|(i, j)| a[i][j] * a[i][j]).sum();
        if off <= 1e-24 * norm.max(1e-300) {
            break;
        }
        for p in 0..9 {
            for q in p + 1..9 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = 0.5 * (2.0 * a[p][q]).atan2(a[q][q] - a[p][p]);
                let (s, c) = theta.sin_cos();
                for k in 0..9 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..9 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
            }
        }
    }
    let mut e = [0.0; 9];
    for (i, v) in e.iter_mut().enumerate() {
        *v = a[i][i];
    }
    e.sort_by(f64::total_cmp);
    e
}
