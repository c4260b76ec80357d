//! Geometry and the fixed conventions of `docs/conventions.md`.
//!
//! * World frame: right-handed, +Y up, metres.
//! * Equirectangular: for a unit direction `d = (x, y, z)`,
//!   `u = 0.5 + atan2(x, -z) / (2 pi)`, `v = acos(y) / pi`; pixel centres at
//!   `((i + 0.5) / W, (j + 0.5) / H)`; row 0 looks straight up; `H = W / 2`.
//! * Ray/sphere intersection is the numerically stable form of
//!   Haines et al., "Precision Improvements for Ray/Sphere Intersection"
//!   (Ray Tracing Gems, ch. 7).

use glam::{DVec3, Vec3};
use std::f64::consts::PI;

/// Equirectangular coordinates `(u, v)` in `[0, 1]²` of a direction.
///
/// `u = 0.5 + atan2(x, -z) / (2 pi)`, `v = acos(y) / pi`.
///
/// `d` must be normalized.
#[must_use]
pub fn dir_to_equirect(d: Vec3) -> (f32, f32) {
    let d = d.as_dvec3();
    let u = 0.5 + d.x.atan2(-d.z) / (2.0 * PI);
    let v = d.y.clamp(-1.0, 1.0).acos() / PI;
    (u as f32, v as f32)
}

/// Unit direction of equirectangular coordinates `(u, v)`; inverse of
/// [`dir_to_equirect`].
///
/// `phi = (u - 0.5) 2 pi`, `theta = v pi`,
/// `d = (sin theta sin phi, cos theta, -sin theta cos phi)`.
#[must_use]
pub fn equirect_to_dir(u: f32, v: f32) -> Vec3 {
    let phi = (f64::from(u) - 0.5) * 2.0 * PI;
    let theta = f64::from(v) * PI;
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    DVec3::new(st * sp, ct, -st * cp).as_vec3()
}

/// Solid angle of one pixel of row `j` of an equirectangular map of size
/// `width x height`:
/// `(2 pi / W) (cos(pi j / H) - cos(pi (j + 1) / H))`. The rows sum to `4 pi`.
#[must_use]
pub fn equirect_row_solid_angle(j: usize, width: usize, height: usize) -> f64 {
    let t0 = PI * j as f64 / height as f64;
    let t1 = PI * (j + 1) as f64 / height as f64;
    (2.0 * PI / width as f64) * (t0.cos() - t1.cos())
}

/// Mirror reflection of `d` about the normal `n`: `r = d - 2 (d . n) n`.
///
/// `n` must be normalized; `|r| = |d|`.
#[must_use]
pub fn reflect(d: Vec3, n: Vec3) -> Vec3 {
    d - 2.0 * d.dot(n) * n
}

/// [`reflect`] in f64.
#[must_use]
pub fn reflect64(d: DVec3, n: DVec3) -> DVec3 {
    d - 2.0 * d.dot(n) * n
}

/// Where a ray meets a sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereHit {
    /// Distance along the (unit) ray to the first intersection in front of the origin.
    pub t: f64,
    /// The intersection point.
    pub point: DVec3,
    /// Outward unit normal at `point`.
    pub normal: DVec3,
}

/// First intersection of the ray `origin + t dir` (`t > 0`) with the sphere
/// `|p - center| = radius`, seen from outside the sphere.
///
/// With `f = origin - center`, `b = -f . dir` and the squared distance of the
/// centre from the ray line `l² = |f + b dir|²`, the discriminant is
/// `D = radius² - l²` (no cancellation when the ray grazes, unlike `b² - c`).
/// Then `q = b + sign(b) sqrt(D)`, `t0 = c / q`, `t1 = q` with
/// `c = |f|² - radius²`.
///
/// Returns `None` when the ray misses, when the sphere is behind the origin,
/// and when the origin is inside or on the sphere (`c <= 0`): a mirror ball
/// cannot be seen from inside. `dir` must be normalized.
#[must_use]
pub fn intersect_sphere(origin: DVec3, dir: DVec3, center: DVec3, radius: f64) -> Option<SphereHit> {
    let f = origin - center;
    let c = f.length_squared() - radius * radius;
    if c <= 0.0 {
        return None;
    }
    let b = -f.dot(dir);
    if b <= 0.0 {
        // Centre is behind the origin and the origin is outside: no hit in front.
        return None;
    }
    let l = f + b * dir;
    let disc = radius * radius - l.length_squared();
    if disc < 0.0 {
        return None;
    }
    let q = b + disc.sqrt();
    let t = c / q; // the nearer root; q > 0 here
    if t.is_nan() || t <= 0.0 || !t.is_finite() {
        return None;
    }
    let point = origin + t * dir;
    let normal = ((point - center) / radius).normalize();
    Some(SphereHit { t, point, normal })
}

/// Rec. 709 / sRGB luminance of linear RGB.
#[must_use]
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// sRGB electro-optical transfer: 8-bit-normalised `v` in `[0, 1]` to linear.
#[must_use]
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// Inverse of [`srgb_to_linear`] on `[0, 1]`.
#[must_use]
pub fn linear_to_srgb(l: f32) -> f32 {
    if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// Angle between two unit vectors in radians, accurate near 0 and pi
/// (`atan2(|a x b|, a . b)`).
#[must_use]
pub fn angle_between(a: Vec3, b: Vec3) -> f32 {
    let a = a.as_dvec3();
    let b = b.as_dvec3();
    a.cross(b).length().atan2(a.dot(b)) as f32
}

/// `n` points spread evenly over the unit sphere (a Fibonacci lattice), used
/// wherever a metric takes the worst case "over all directions".
#[must_use]
pub fn fibonacci_sphere(n: usize) -> Vec<Vec3> {
    let golden = PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).max(0.0).sqrt();
            let phi = golden * i as f64;
            DVec3::new(r * phi.cos(), y, r * phi.sin()).as_vec3()
        })
        .collect()
}
