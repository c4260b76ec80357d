//! Maps over the sphere of directions: equirectangular maps, and the
//! [`SphereMap`] view shared by cubemaps and equirectangular maps for
//! solid-angle-weighted integrals.

use crate::cubemap::{CubeGeometry, Cubemap};
use crate::geom::{dir_to_equirect, equirect_row_solid_angle, equirect_to_dir};
use glam::Vec3;

/// Anything whose texels cover the sphere once, each with a direction and a
/// solid angle.
pub trait SphereMap {
    /// Calls `f(direction, solid_angle, radiance)` for every texel; directions
    /// are unit, solid angles sum to `4 pi`.
    fn for_each_texel(&self, f: &mut dyn FnMut(Vec3, f32, Vec3));
}

/// A cubemap together with the tables of its resolution.
#[derive(Debug, Clone, Copy)]
pub struct CubeView<'a> {
    /// The map.
    pub map: &'a Cubemap,
    /// Its resolution's tables (`geometry.res == map.res`).
    pub geometry: &'a CubeGeometry,
}

impl SphereMap for CubeView<'_> {
    fn for_each_texel(&self, f: &mut dyn FnMut(Vec3, f32, Vec3)) {
        let n = self.map.res * self.map.res;
        for (k, &c) in self.map.texels.iter().enumerate() {
            f(self.geometry.dirs[k], self.geometry.solid_angle[k % n], c);
        }
    }
}

/// An equirectangular map of linear RGB radiance (conventions in [`crate::geom`]).
#[derive(Debug, Clone, PartialEq)]
pub struct EquirectMap {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels (`width / 2` for a full map).
    pub height: usize,
    /// Pixel `j * width + i`.
    pub pixels: Vec<Vec3>,
}

impl SphereMap for EquirectMap {
    fn for_each_texel(&self, f: &mut dyn FnMut(Vec3, f32, Vec3)) {
        for j in 0..self.height {
            let w = equirect_row_solid_angle(j, self.width, self.height) as f32;
            let v = (j as f32 + 0.5) / self.height as f32;
            for i in 0..self.width {
                let u = (i as f32 + 0.5) / self.width as f32;
                f(equirect_to_dir(u, v), w, self.pixels[j * self.width + i]);
            }
        }
    }
}

impl EquirectMap {
    /// A map filled with `value`.
    #[must_use]
    pub fn filled(width: usize, height: usize, value: Vec3) -> EquirectMap {
        EquirectMap { width, height, pixels: vec![value; width * height] }
    }

    /// A map whose pixel at each direction is `f(direction)`.
    #[must_use]
    pub fn from_fn(width: usize, height: usize, f: impl Fn(Vec3) -> Vec3) -> EquirectMap {
        let mut pixels = Vec::with_capacity(width * height);
        for j in 0..height {
            let v = (j as f32 + 0.5) / height as f32;
            for i in 0..width {
                let u = (i as f32 + 0.5) / width as f32;
                pixels.push(f(equirect_to_dir(u, v)));
            }
        }
        EquirectMap { width, height, pixels }
    }

    /// Bilinear lookup towards unit direction `d`; wraps in `u`, clamps in `v`.
    #[must_use]
    pub fn sample(&self, d: Vec3) -> Vec3 {
        let (u, v) = dir_to_equirect(d);
        let x = u * self.width as f32 - 0.5;
        let y = (v * self.height as f32 - 0.5).clamp(0.0, (self.height - 1) as f32);
        let x0f = x.floor();
        let fx = x - x0f;
        let w = self.width as i64;
        let x0 = (x0f as i64).rem_euclid(w) as usize;
        let x1 = (x0 + 1) % self.width;
        let y0 = y as usize;
        let y1 = (y0 + 1).min(self.height - 1);
        let fy = y - y0 as f32;
        let p = |i: usize, j: usize| self.pixels[j * self.width + i];
        let a = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
        let b = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
        a * (1.0 - fy) + b * fy
    }

    /// Resamples a cubemap (bilinear per face) at this map's pixel centres.
    #[must_use]
    pub fn from_cubemap(map: &Cubemap, width: usize) -> EquirectMap {
        let height = (width / 2).max(1);
        EquirectMap::from_fn(width, height, |d| map.sample(d))
    }

    /// Solid-angle-weighted area average down to `width x height`, which must
    /// divide this map's size. Each output cell is
    /// `sum_p Omega_p L_p / sum_p Omega_p` over the pixels `p` it contains.
    #[must_use]
    pub fn area_average(&self, width: usize, height: usize) -> Option<EquirectMap> {
        if width == 0 || height == 0 || self.width % width != 0 || self.height % height != 0 {
            return None;
        }
        let (bx, by) = (self.width / width, self.height / height);
        let mut out = vec![Vec3::ZERO; width * height];
        let mut wsum = vec![0.0f64; width * height];
        let mut acc = vec![glam::DVec3::ZERO; width * height];
        for j in 0..self.height {
            let w = equirect_row_solid_angle(j, self.width, self.height);
            for i in 0..self.width {
                let c = (j / by) * width + i / bx;
                acc[c] += self.pixels[j * self.width + i].as_dvec3() * w;
                wsum[c] += w;
            }
        }
        for c in 0..out.len() {
            out[c] = (acc[c] / wsum[c]).as_vec3();
        }
        Some(EquirectMap { width, height, pixels: out })
    }

    /// The solid-angle-weighted mean radiance.
    #[must_use]
    pub fn mean(&self) -> Vec3 {
        mean_radiance(self)
    }
}

/// `(1 / 4 pi) sum Omega_k L_k`.
#[must_use]
pub fn mean_radiance(map: &dyn SphereMap) -> Vec3 {
    let mut acc = glam::DVec3::ZERO;
    let mut w = 0.0f64;
    map.for_each_texel(&mut |_, o, c| {
        acc += c.as_dvec3() * f64::from(o);
        w += f64::from(o);
    });
    if w > 0.0 {
        (acc / w).as_vec3()
    } else {
        Vec3::ZERO
    }
}
