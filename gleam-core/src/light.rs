//! The dominant light of a map.
//!
//! Let `k*` be the texel of largest luminance `Y*`. The light is the set `S`
//! of texels within 20° of `k*` whose luminance is at least `Y* / 2`:
//!
//! * direction: `normalize(sum_S Omega_k Y_k d_k)`;
//! * intensity: `sum_S Omega_k Y_k` (the luminance irradiance it delivers at
//!   normal incidence);
//! * colour: `sum_S Omega_k L_k / intensity` (RGB with luminance 1);
//! * contrast: `Y* / mean luminance`, how much the light stands out (near 1
//!   for a uniform map, where the direction is not meaningful).

use crate::geom::luminance;
use crate::sphere::{CubeView, SphereMap};
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

/// The region's half-angle.
pub const LIGHT_CONE_DEG: f32 = 20.0;

/// A dominant light.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DominantLight {
    /// Unit direction towards the light.
    pub direction: Vec3,
    /// Colour, linear RGB normalised to luminance 1.
    pub colour: Vec3,
    /// Luminance irradiance from the light at normal incidence.
    pub intensity: f32,
    /// Peak luminance over mean luminance.
    pub contrast: f32,
}

/// [`dominant_light`] of a cubemap, without a call per texel: the same
/// texels in the same order and the same sums, so the same light bit for
/// bit (test `cube_light_matches_the_plain_light`); 4.9x to 5.4x faster on a
/// 128 px map (the `sh-stage` group of the compose bench). The second pass
/// tests the cone only for texels bright enough to belong to the light.
/// `view.geometry.res` must equal `view.map.res`.
#[must_use]
pub fn dominant_light_cube(view: &CubeView<'_>) -> Option<DominantLight> {
    let res = view.map.res;
    let per_face = res * res;
    let (texels, dirs, omega) = (&view.map.texels, &view.geometry.dirs, &view.geometry.solid_angle);
    let mut best = (f32::NEG_INFINITY, 0usize);
    let mut sum_y = 0.0f64;
    let mut sum_o = 0.0f64;
    for (f, face) in texels.chunks_exact(per_face).enumerate() {
        for (i, (&c, &o)) in face.iter().zip(omega).enumerate() {
            let y = luminance(c);
            sum_y += f64::from(y) * f64::from(o);
            sum_o += f64::from(o);
            if y > best.0 {
                best = (y, f * per_face + i);
            }
        }
    }
    let (ymax, kmax) = best;
    if ymax.is_nan() || ymax <= 0.0 || sum_o <= 0.0 {
        return None;
    }
    let centre = dirs[kmax];
    let cos_cone = LIGHT_CONE_DEG.to_radians().cos();
    let mut dir = DVec3::ZERO;
    let mut rgb = DVec3::ZERO;
    let mut inten = 0.0f64;
    for (k, &c) in texels.iter().enumerate() {
        let y = luminance(c);
        if y >= 0.5 * ymax && dirs[k].dot(centre) >= cos_cone {
            let o = omega[k % per_face];
            let w = f64::from(o) * f64::from(y);
            dir += dirs[k].as_dvec3() * w;
            rgb += c.as_dvec3() * f64::from(o);
            inten += w;
        }
    }
    let direction = dir.try_normalize().map_or(centre, |v| v.as_vec3());
    let mean_y = sum_y / sum_o;
    Some(DominantLight {
        direction,
        colour: (rgb / inten).as_vec3(),
        intensity: inten as f32,
        contrast: if mean_y > 0.0 { (f64::from(ymax) / mean_y) as f32 } else { f32::INFINITY },
    })
}

/// The dominant light of `map` (see the module docs); `None` for a black map.
#[must_use]
pub fn dominant_light(map: &dyn SphereMap) -> Option<DominantLight> {
    let mut best = (f32::NEG_INFINITY, Vec3::Y);
    let mut sum_y = 0.0f64;
    let mut sum_o = 0.0f64;
    map.for_each_texel(&mut |d, o, c| {
        let y = luminance(c);
        sum_y += f64::from(y) * f64::from(o);
        sum_o += f64::from(o);
        if y > best.0 {
            best = (y, d);
        }
    });
    let (ymax, centre) = best;
    if ymax.is_nan() || ymax <= 0.0 || sum_o <= 0.0 {
        return None;
    }
    let cos_cone = LIGHT_CONE_DEG.to_radians().cos();
    let mut dir = DVec3::ZERO;
    let mut rgb = DVec3::ZERO;
    let mut inten = 0.0f64;
    map.for_each_texel(&mut |d, o, c| {
        let y = luminance(c);
        if y >= 0.5 * ymax && d.dot(centre) >= cos_cone {
            let w = f64::from(o) * f64::from(y);
            dir += d.as_dvec3() * w;
            rgb += c.as_dvec3() * f64::from(o);
            inten += w;
        }
    });
    let direction = dir.try_normalize().map_or(centre, |v| v.as_vec3());
    let mean_y = sum_y / sum_o;
    Some(DominantLight {
        direction,
        colour: (rgb / inten).as_vec3(),
        intensity: inten as f32,
        contrast: if mean_y > 0.0 { (f64::from(ymax) / mean_y) as f32 } else { f32::INFINITY },
    })
}
