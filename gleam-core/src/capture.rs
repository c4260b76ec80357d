//! Synthetic capture: what a camera records of a mirror ball in a given
//! environment map. It stands in for a real camera in tests and the harness.
//!
//! Each pixel that can see the probe averages `n x n` stratified rays over
//! its footprint (as a sensor integrates over its area); a ray that meets the
//! ball returns the environment in the reflected direction (a perfect mirror,
//! reflectance 1), one that misses returns the environment behind. Other
//! pixels take one ray through their centre. Optional sensor noise
//! (`sigma² = shot x + read²` on the exposed linear value `x`), optional pose
//! error (the image is rendered from a perturbed pose while the metadata
//! keeps the nominal one, as a tracker's error would do), and 8-bit sRGB
//! output with exposure and clipping.

use crate::geom::{intersect_sphere, linear_to_srgb, reflect64};
use crate::rng::Rng;
use crate::sampling::probe_bounds;
use crate::sphere::EquirectMap;
use crate::view::{linear_from_srgb8, RgbImage, ViewMeta};
use glam::{DMat3, DVec3, Vec3};

/// Sensor noise on the exposed linear value `x`: `sigma² = shot x + read²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// Shot-noise gain.
    pub shot: f32,
    /// Read-noise standard deviation.
    pub read: f32,
}

/// How the rendering pose differs from the metadata's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// Rotation about a random axis, degrees.
    pub rotation_deg: f64,
    /// Translation in a random direction, metres.
    pub translation_m: f64,
}

/// Capture options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaptureOptions {
    /// Rays per pixel side on the probe (`n x n` rays); at least 1.
    pub supersample: u32,
    /// `Some(exposure)`: 8-bit sRGB output of `radiance x exposure`, clipped at 1.
    pub ldr_exposure: Option<f64>,
    /// Sensor noise.
    pub noise: Option<Noise>,
    /// Pose error.
    pub pose_error: Option<PoseError>,
    /// Seed of the noise and the pose error.
    pub seed: u64,
}

impl Default for CaptureOptions {
    fn default() -> Self {
        CaptureOptions { supersample: 4, ldr_exposure: None, noise: None, pose_error: None, seed: 1 }
    }
}

/// A rendered view.
#[derive(Debug, Clone)]
pub struct Captured {
    /// The linear image as a reader of the file would decode it (for 8-bit
    /// output: `srgb_to_linear(v) / exposure`, clipped pixels marked).
    pub image: RgbImage,
    /// The 8-bit sRGB pixels, for 8-bit output.
    pub srgb8: Option<Vec<[u8; 3]>>,
    /// The metadata (the nominal pose; `exposure` set for 8-bit output).
    pub meta: ViewMeta,
}

fn perturb(meta: &ViewMeta, err: &PoseError, rng: &mut Rng) -> ViewMeta {
    let random_unit = |rng: &mut Rng| loop {
        let v = DVec3::new(rng.normal(), rng.normal(), rng.normal());
        if let Some(u) = v.try_normalize() {
            break u;
        }
    };
    let axis = random_unit(rng);
    let dir = random_unit(rng);
    let mut m = *meta;
    m.rotation = DMat3::from_axis_angle(axis, err.rotation_deg.to_radians()) * meta.rotation;
    m.translation = meta.translation + dir * err.translation_m;
    m
}

/// Renders the probe in `env` as seen by `meta`.
#[must_use]
pub fn capture(env: &EquirectMap, meta: &ViewMeta, opts: &CaptureOptions) -> Captured {
    let mut rng = Rng::new(opts.seed);
    let render = match &opts.pose_error {
        Some(e) => perturb(meta, e, &mut rng),
        None => *meta,
    };
    let k = render.intrinsics;
    let (w, h) = (k.width, k.height);
    let (x0, x1, y0, y1) = probe_bounds(&render);
    let n = opts.supersample.max(1) as usize;
    let trace = |x: f64, y: f64| -> Vec3 {
        let d = render.ray_world(x, y);
        match intersect_sphere(render.translation, d, render.probe_center, render.probe_radius) {
            Some(hit) => env.sample(reflect64(d, hit.normal).normalize().as_vec3()),
            None => env.sample(d.as_vec3()),
        }
    };
    let mut pixels = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            let on_probe = i >= x0 && i < x1 && j >= y0 && j < y1;
            let v = if on_probe {
                let mut acc = Vec3::ZERO;
                for sy in 0..n {
                    for sx in 0..n {
                        let x = i as f64 + (sx as f64 + 0.5) / n as f64;
                        let y = j as f64 + (sy as f64 + 0.5) / n as f64;
                        acc += trace(x, y);
                    }
                }
                acc / (n * n) as f32
            } else {
                trace(i as f64 + 0.5, j as f64 + 0.5)
            };
            pixels.push(v);
        }
    }
    let exposure = opts.ldr_exposure.unwrap_or(1.0);
    if let Some(noise) = &opts.noise {
        for p in &mut pixels {
            for c in [&mut p.x, &mut p.y, &mut p.z] {
                let x = f64::from(*c) * exposure;
                let sigma = (f64::from(noise.shot) * x.max(0.0) + f64::from(noise.read).powi(2)).sqrt();
                *c = ((x + sigma * rng.normal()).max(0.0) / exposure) as f32;
            }
        }
    }
    let mut out_meta = *meta;
    // The view says what noise it holds, as a camera's raw metadata does.
    out_meta.noise = opts.noise.map(|n| crate::view::NoiseProfile { shot: f64::from(n.shot), read: f64::from(n.read) });
    match opts.ldr_exposure {
        Some(e) => {
            out_meta.exposure = e;
            let srgb: Vec<[u8; 3]> = pixels
                .iter()
                .map(|p| {
                    let q = |c: f32| (linear_to_srgb((f64::from(c) * e).clamp(0.0, 1.0) as f32) * 255.0).round() as u8;
                    [q(p.x), q(p.y), q(p.z)]
                })
                .collect();
            let image = linear_from_srgb8(w, h, &srgb, e);
            Captured { image, srgb8: Some(srgb), meta: out_meta }
        }
        None => Captured { image: RgbImage { width: w, height: h, pixels, clipped: Vec::new() }, srgb8: None, meta: out_meta },
    }
}
