//! Views: one frame of the probe, as an image plus its metadata.
//!
//! The metadata is the JSON of `docs/conventions.md`:
//! `{"width", "height", "fx", "fy", "cx", "cy",
//!   "world_from_camera": {"rotation": [9, row-major], "translation": [3]},
//!   "probe": {"center": [3], "radius": r}, "timestamp_ms"?, "exposure"?,
//!   "noise"?: {"shot", "read"}}`.
//! Camera: pinhole with OpenCV axes (x right, y down, z forward); the centre
//! of pixel `(i, j)` is at `(i + 0.5, j + 0.5)`.

use glam::{DMat3, DVec3, Vec3};
use serde::{Deserialize, Serialize};

/// A linear RGB float image, row-major, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Linear radiance of pixel `j * width + i`.
    pub pixels: Vec<Vec3>,
    /// Per pixel: the value is only a lower bound (an 8-bit channel at 255).
    /// Empty when no pixel is clipped (HDR input).
    pub clipped: Vec<bool>,
}

/// The largest radiance a read image keeps ([`RgbImage::sanitize`] clamps
/// larger values to it, counted). Far above any light a camera or a map
/// records (the sun's disc is about 2e9 cd/m²; the shared maps peak at
/// 2e4), and low enough that every f32 product and sum of the pipeline
/// stays finite (squares in the metrics, 16 rays a pixel in the capture,
/// solid-angle sums): a map of 1.7e38 everywhere, valid f32, rendered
/// views of infinite radiance before it.
pub const MAX_RADIANCE: f32 = 1e12;

/// The exposures a view may give, `[MIN_EXPOSURE, MAX_EXPOSURE]`: an 8-bit
/// pixel's radiance is `srgb_to_linear(v / 255) / exposure`, so it stays
/// within [`MAX_RADIANCE`]. (An exposure of 1e-300 made every pixel
/// infinite, or NaN at 0.)
pub const MIN_EXPOSURE: f64 = 1e-12;

/// See [`MIN_EXPOSURE`].
pub const MAX_EXPOSURE: f64 = 1e12;

/// What [`RgbImage::sanitize`] changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SanitizeReport {
    /// Channels that were NaN or infinite, set to 0.
    pub non_finite: u64,
    /// Channels below zero (lossy-compression ringing), clamped to 0.
    pub negative: u64,
    /// Channels above [`MAX_RADIANCE`], clamped to it.
    pub too_large: u64,
}

impl SanitizeReport {
    /// Total channels changed.
    #[must_use]
    pub fn total(&self) -> u64 {
        self.non_finite + self.negative + self.too_large
    }
}

impl RgbImage {
    /// A `width x height` image filled with `value`, nothing clipped.
    #[must_use]
    pub fn filled(width: usize, height: usize, value: Vec3) -> RgbImage {
        RgbImage { width, height, pixels: vec![value; width * height], clipped: Vec::new() }
    }

    /// Pixel `(i, j)`.
    #[must_use]
    pub fn get(&self, i: usize, j: usize) -> Vec3 {
        self.pixels[j * self.width + i]
    }

    /// Whether pixel index `k` is clipped.
    #[must_use]
    pub fn is_clipped(&self, k: usize) -> bool {
        self.clipped.get(k).copied().unwrap_or(false)
    }

    /// Replaces NaN and infinite channels by 0 and negative channels by 0,
    /// clamps channels above [`MAX_RADIANCE`] to it, and counts each: nothing
    /// non-finite, negative or too large passes on.
    pub fn sanitize(&mut self) -> SanitizeReport {
        let mut rep = SanitizeReport::default();
        for p in &mut self.pixels {
            for c in [&mut p.x, &mut p.y, &mut p.z] {
                if !c.is_finite() {
                    *c = 0.0;
                    rep.non_finite += 1;
                } else if *c < 0.0 {
                    *c = 0.0;
                    rep.negative += 1;
                } else if *c > MAX_RADIANCE {
                    *c = MAX_RADIANCE;
                    rep.too_large += 1;
                }
            }
        }
        rep
    }
}

/// `world_from_camera`: the camera's pose in the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    /// 3x3 rotation, row-major.
    pub rotation: [f64; 9],
    /// Camera centre in the world, metres.
    pub translation: [f64; 3],
}

/// The probe sphere.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProbeJson {
    /// Centre in the world, metres.
    pub center: [f64; 3],
    /// Radius, metres.
    pub radius: f64,
}

/// A camera's noise: a recorded linear value `x` (radiance times exposure,
/// before any 8-bit encoding) has variance `shot x + read²`, the model of
/// DNG's `NoiseProfile` tag. Optional in a view: the deblur
/// ([`crate::deblur`]) leaves differences within this noise alone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseProfile {
    /// Shot-noise gain (variance per unit of `x`), 0 to [`MAX_NOISE`].
    pub shot: f64,
    /// Read-noise standard deviation (units of `x`), 0 to [`MAX_NOISE`].
    pub read: f64,
}

/// The largest noise figure a view may give (either of
/// [`NoiseProfile`]'s): far above any camera's, low enough that every
/// variance stays finite in f32.
pub const MAX_NOISE: f64 = 1e6;

/// View metadata exactly as in the JSON file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewMetaJson {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Camera pose.
    pub world_from_camera: PoseJson,
    /// The probe.
    pub probe: ProbeJson,
    /// Capture time, milliseconds (optional; 0 when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestamp_ms: Option<i64>,
    /// Exposure: 8-bit images hold `srgb(radiance * exposure)` (optional; 1 when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exposure: Option<f64>,
    /// The camera's noise (optional; unknown when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseProfile>,
}

/// Pinhole intrinsics (OpenCV axes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// Unit camera-frame direction through image point `(x, y)` (pixel units,
    /// pixel `(i, j)` centred at `(i + 0.5, j + 0.5)`).
    #[must_use]
    pub fn ray_camera(&self, x: f64, y: f64) -> DVec3 {
        DVec3::new((x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0).normalize()
    }

    /// Image point of a camera-frame point in front of the camera (`z > 0`).
    #[must_use]
    pub fn project(&self, p: DVec3) -> (f64, f64) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }
}

/// A validated view: intrinsics, an orthonormal pose and the probe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewMeta {
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// world_from_camera rotation (orthonormal, det +1).
    pub rotation: DMat3,
    /// Camera centre in the world, metres.
    pub translation: DVec3,
    /// Probe centre in the world, metres.
    pub probe_center: DVec3,
    /// Probe radius, metres.
    pub probe_radius: f64,
    /// Capture time, milliseconds.
    pub timestamp_ms: i64,
    /// Exposure multiplier of 8-bit images.
    pub exposure: f64,
    /// The camera's noise, if the view says.
    pub noise: Option<NoiseProfile>,
}

/// Why view metadata was rejected. Each variant names the field.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ViewError {
    /// The JSON did not parse or had the wrong shape.
    #[error("view metadata is not valid JSON of the view format: {0}")]
    Json(String),
    /// A number that must be finite was NaN or infinite.
    #[error("field `{field}` must be finite, got {value}")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The exposure is outside `[MIN_EXPOSURE, MAX_EXPOSURE]` (or NaN).
    #[error("field `exposure` must be between {MIN_EXPOSURE:e} and {MAX_EXPOSURE:e}, got {value:?}")]
    Exposure {
        /// Its value.
        value: f64,
    },
    /// A number that must be positive was not (or an image dimension was zero or absurd).
    #[error("field `{field}` must be positive and at most {max}, got {value}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The largest accepted value.
        max: f64,
    },
    /// The rotation is not orthonormal with determinant +1.
    #[error("field `world_from_camera.rotation` is not a rotation (|R Rᵀ - I| = {orthogonality_error:.2e}, det = {det:.6}); it must be orthonormal with det +1 (tolerance 1e-4)")]
    NotARotation {
        /// Largest entry of `|R Rᵀ - I|`.
        orthogonality_error: f64,
        /// The determinant.
        det: f64,
    },
    /// A noise figure is negative, too large or NaN.
    #[error("field `{field}` must be between 0 and {MAX_NOISE:e}, got {value:?}")]
    Noise {
        /// The field (`noise.shot` or `noise.read`).
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The camera centre is inside (or on) the probe sphere.
    #[error("the camera centre is inside the probe (distance {distance} m <= radius {radius} m)")]
    CameraInsideProbe {
        /// Distance from the camera centre to the probe centre.
        distance: f64,
        /// Probe radius.
        radius: f64,
    },
}

/// The largest image side accepted (pixels).
pub const MAX_IMAGE_SIDE: u32 = 16_384;
const ROTATION_TOLERANCE: f64 = 1e-4;

fn finite(field: &'static str, value: f64) -> Result<f64, ViewError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ViewError::NonFinite { field, value })
    }
}

fn positive(field: &'static str, value: f64, max: f64) -> Result<f64, ViewError> {
    let v = finite(field, value)?;
    if v > 0.0 && v <= max {
        Ok(v)
    } else {
        Err(ViewError::OutOfRange { field, value, max })
    }
}

impl ViewMeta {
    /// Parses and validates view metadata JSON.
    pub fn from_json(text: &str) -> Result<ViewMeta, ViewError> {
        let raw: ViewMetaJson = serde_json::from_str(text).map_err(|e| ViewError::Json(e.to_string()))?;
        ViewMeta::try_from_json(&raw)
    }

    /// Validates parsed metadata.
    pub fn try_from_json(raw: &ViewMetaJson) -> Result<ViewMeta, ViewError> {
        let side = f64::from(MAX_IMAGE_SIDE);
        positive("width", f64::from(raw.width), side)?;
        positive("height", f64::from(raw.height), side)?;
        let fx = positive("fx", raw.fx, 1e7)?;
        let fy = positive("fy", raw.fy, 1e7)?;
        let cx = finite("cx", raw.cx)?;
        let cy = finite("cy", raw.cy)?;
        for (k, &v) in raw.world_from_camera.rotation.iter().enumerate() {
            const NAMES: [&str; 9] = [
                "world_from_camera.rotation[0]",
                "world_from_camera.rotation[1]",
                "world_from_camera.rotation[2]",
                "world_from_camera.rotation[3]",
                "world_from_camera.rotation[4]",
                "world_from_camera.rotation[5]",
                "world_from_camera.rotation[6]",
                "world_from_camera.rotation[7]",
                "world_from_camera.rotation[8]",
            ];
            finite(NAMES[k], v)?;
        }
        let t = raw.world_from_camera.translation;
        finite("world_from_camera.translation[0]", t[0])?;
        finite("world_from_camera.translation[1]", t[1])?;
        finite("world_from_camera.translation[2]", t[2])?;
        let c = raw.probe.center;
        finite("probe.center[0]", c[0])?;
        finite("probe.center[1]", c[1])?;
        finite("probe.center[2]", c[2])?;
        let radius = positive("probe.radius", raw.probe.radius, 1e3)?;
        let exposure = match raw.exposure {
            Some(e) if (MIN_EXPOSURE..=MAX_EXPOSURE).contains(&e) => e,
            Some(value) => return Err(ViewError::Exposure { value }),
            None => 1.0,
        };
        if let Some(n) = raw.noise {
            for (field, value) in [("noise.shot", n.shot), ("noise.read", n.read)] {
                if !(0.0..=MAX_NOISE).contains(&value) {
                    return Err(ViewError::Noise { field, value });
                }
            }
        }
        let r = raw.world_from_camera.rotation;
        // Row-major input; glam is column-major.
        let rotation = DMat3::from_cols_array(&r).transpose();
        let rrt = rotation * rotation.transpose();
        let diff = rrt - DMat3::IDENTITY;
        let orthogonality_error = diff.to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let det = rotation.determinant();
        if orthogonality_error > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
            return Err(ViewError::NotARotation { orthogonality_error, det });
        }
        let translation = DVec3::from_array(t);
        let probe_center = DVec3::from_array(c);
        let distance = translation.distance(probe_center);
        if distance <= radius {
            return Err(ViewError::CameraInsideProbe { distance, radius });
        }
        Ok(ViewMeta {
            intrinsics: Intrinsics { width: raw.width as usize, height: raw.height as usize, fx, fy, cx, cy },
            rotation,
            translation,
            probe_center,
            probe_radius: radius,
            timestamp_ms: raw.timestamp_ms.unwrap_or(0),
            exposure,
            noise: raw.noise,
        })
    }

    /// The JSON form of this view.
    #[must_use]
    pub fn to_json(&self) -> ViewMetaJson {
        let k = self.intrinsics;
        ViewMetaJson {
            width: k.width as u32,
            height: k.height as u32,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            world_from_camera: PoseJson { rotation: self.rotation.transpose().to_cols_array(), translation: self.translation.to_array() },
            probe: ProbeJson { center: self.probe_center.to_array(), radius: self.probe_radius },
            timestamp_ms: Some(self.timestamp_ms),
            exposure: Some(self.exposure),
            noise: self.noise,
        }
    }

    /// World-frame unit ray through image point `(x, y)`.
    #[must_use]
    pub fn ray_world(&self, x: f64, y: f64) -> DVec3 {
        (self.rotation * self.intrinsics.ray_camera(x, y)).normalize()
    }

    /// A camera at `distance` metres from the probe centre, looking at it
    /// from azimuth `azimuth_deg` (0 looks along -Z from +Z, increasing towards
    /// +X) and elevation `elevation_deg` above the horizon, with a level horizon.
    /// `fov_x_deg` is the horizontal field of view.
    #[must_use]
    #[allow(clippy::too_many_arguments)] // each is one figure of the set-up; a struct would only rename them
    pub fn looking_at_probe(
        width: usize,
        height: usize,
        fov_x_deg: f64,
        probe_center: DVec3,
        probe_radius: f64,
        azimuth_deg: f64,
        elevation_deg: f64,
        distance: f64,
    ) -> ViewMeta {
        let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
        let offset = DVec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos()) * distance;
        let eye = probe_center + offset;
        let forward = (probe_center - eye).normalize();
        let mut right = forward.cross(DVec3::Y);
        if right.length_squared() < 1e-12 {
            right = DVec3::X;
        }
        let right = right.normalize();
        let down = forward.cross(right).normalize();
        let rotation = DMat3::from_cols(right, down, forward);
        let fx = width as f64 / 2.0 / (fov_x_deg.to_radians() / 2.0).tan();
        ViewMeta {
            intrinsics: Intrinsics { width, height, fx, fy: fx, cx: width as f64 / 2.0, cy: height as f64 / 2.0 },
            rotation,
            translation: eye,
            probe_center,
            probe_radius,
            timestamp_ms: 0,
            exposure: 1.0,
            noise: None,
        }
    }
}

/// Converts an 8-bit sRGB image into linear radiance: `srgb_to_linear(v / 255) / exposure`;
/// a pixel with any channel at 255 is marked clipped.
#[must_use]
pub fn linear_from_srgb8(width: usize, height: usize, rgb: &[[u8; 3]], exposure: f64) -> RgbImage {
    let lut: Vec<f32> = (0..256).map(|v| crate::geom::srgb_to_linear(v as f32 / 255.0)).collect();
    let inv = (1.0 / exposure) as f32;
    let mut clipped = vec![false; rgb.len()];
    let mut any = false;
    let pixels = rgb
        .iter()
        .zip(clipped.iter_mut())
        .map(|(p, c)| {
            if p.contains(&255) {
                *c = true;
                any = true;
            }
            Vec3::new(lut[p[0] as usize], lut[p[1] as usize], lut[p[2] as usize]) * inv
        })
        .collect();
    RgbImage { width, height, pixels, clipped: if any { clipped } else { Vec::new() } }
}
