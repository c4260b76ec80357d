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

/// The first pass over a map: its brightest texel (`at`: where it is, a
/// direction or an index) and the sums of the mean luminance.
struct Peak<T> {
    /// Luminance of the brightest texel so far (the first of equals) and where it is.
    best: (f32, T),
    /// `Σ Ω Y`.
    sum_y: f64,
    /// `Σ Ω`.
    sum_o: f64,
}

impl<T: Copy> Peak<T> {
    fn new(start: T) -> Peak<T> {
        Peak { best: (f32::NEG_INFINITY, start), sum_y: 0.0, sum_o: 0.0 }
    }

    #[inline]
    fn add(&mut self, at: T, o: f32, y: f32) {
        self.sum_y += f64::from(y) * f64::from(o);
        self.sum_o += f64::from(o);
        if y > self.best.0 {
            self.best = (y, at);
        }
    }

    /// The peak's luminance and place; `None` for a black map.
    fn found(&self) -> Option<(f32, T)> {
        let (ymax, at) = self.best;
        (!ymax.is_nan() && ymax > 0.0 && self.sum_o > 0.0).then_some((ymax, at))
    }
}

/// The second pass: the sums over the light's texels `S`.
struct Cone {
    /// Direction of the brightest texel.
    centre: Vec3,
    /// Its luminance.
    ymax: f32,
    /// Cosine of [`LIGHT_CONE_DEG`].
    cos_cone: f32,
    /// `Σ_S Ω Y d`.
    dir: DVec3,
    /// `Σ_S Ω L`.
    rgb: DVec3,
    /// `Σ_S Ω Y`.
    inten: f64,
}

impl Cone {
    fn new(centre: Vec3, ymax: f32) -> Cone {
        Cone { centre, ymax, cos_cone: LIGHT_CONE_DEG.to_radians().cos(), dir: DVec3::ZERO, rgb: DVec3::ZERO, inten: 0.0 }
    }

    /// Whether a texel of luminance `y` could belong to the light (tested
    /// before its direction is read).
    #[inline]
    fn bright(&self, y: f32) -> bool {
        y >= 0.5 * self.ymax
    }

    /// Adds a texel of luminance `y` that is [`Cone::bright`].
    #[inline]
    fn add(&mut self, d: Vec3, o: f32, c: Vec3, y: f32) {
        if d.dot(self.centre) >= self.cos_cone {
            let w = f64::from(o) * f64::from(y);
            self.dir += d.as_dvec3() * w;
            self.rgb += c.as_dvec3() * f64::from(o);
            self.inten += w;
        }
    }

    fn finish<T>(self, peak: &Peak<T>) -> DominantLight {
        let mean_y = peak.sum_y / peak.sum_o;
        DominantLight {
            direction: self.dir.try_normalize().map_or(self.centre, |v| v.as_vec3()),
            colour: (self.rgb / self.inten).as_vec3(),
            intensity: self.inten as f32,
            contrast: if mean_y > 0.0 { (f64::from(self.ymax) / mean_y) as f32 } else { f32::INFINITY },
        }
    }
}

/// [`dominant_light`] of a cubemap, without a call per texel: the same
/// texels in the same order and the same sums, so the same light bit for
/// bit (test `cube_light_matches_the_plain_light`); 4.9x to 5.4x faster on a
/// 128 px map (the `sh-stage` group of the compose bench). The second pass
/// reads a texel's direction only when it is bright enough to belong to the
/// light. `view.geometry.res` must equal `view.map.res`.
#[must_use]
pub fn dominant_light_cube(view: &CubeView<'_>) -> Option<DominantLight> {
    let per_face = view.map.res * view.map.res;
    let (texels, dirs, omega) = (&view.map.texels, &view.geometry.dirs, &view.geometry.solid_angle);
    let mut peak = Peak::new(0usize);
    for (f, face) in texels.chunks_exact(per_face).enumerate() {
        for (i, (&c, &o)) in face.iter().zip(omega).enumerate() {
            peak.add(f * per_face + i, o, luminance(c));
        }
    }
    let (ymax, kmax) = peak.found()?;
    let mut cone = Cone::new(dirs[kmax], ymax);
    for (k, &c) in texels.iter().enumerate() {
        let y = luminance(c);
        if cone.bright(y) {
            cone.add(dirs[k], omega[k % per_face], c, y);
        }
    }
    Some(cone.finish(&peak))
}

/// The dominant light of `map` (see the module docs); `None` for a black map.
#[must_use]
pub fn dominant_light(map: &dyn SphereMap) -> Option<DominantLight> {
    let mut peak = Peak::new(Vec3::Y);
    map.for_each_texel(&mut |d, o, c| peak.add(d, o, luminance(c)));
    let (ymax, centre) = peak.found()?;
    let mut cone = Cone::new(centre, ymax);
    map.for_each_texel(&mut |d, o, c| {
        let y = luminance(c);
        if cone.bright(y) {
            cone.add(d, o, c, y);
        }
    });
    Some(cone.finish(&peak))
}
