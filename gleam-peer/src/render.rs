//! `gleam-peer render`: a synthetic view of a mirror ball in an environment
//! map, written as a view (image + metadata), so `unwrap` can be tried
//! without a camera.

use crate::files::{self, FileError};
use gleam_core::capture::{capture, CaptureOptions, Captured, Noise, PoseError};
use gleam_core::glam::DVec3;
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{ViewMeta, MAX_EXPOSURE, MIN_EXPOSURE};
use std::path::{Path, PathBuf};

/// Where the camera stands and what it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewpoint {
    /// Azimuth around the probe, degrees (0: on +Z looking towards -Z; 90: on +X).
    pub azimuth_deg: f64,
    /// Elevation above the horizon, degrees.
    pub elevation_deg: f64,
    /// Distance from the probe centre, metres.
    pub distance_m: f64,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Probe radius, metres.
    pub probe_radius_m: f64,
    /// Capture time, milliseconds.
    pub timestamp_ms: i64,
}

impl Default for Viewpoint {
    fn default() -> Self {
        Viewpoint {
            azimuth_deg: 0.0,
            elevation_deg: 20.0,
            distance_m: 0.4,
            width: 640,
            height: 480,
            fov_deg: 60.0,
            probe_radius_m: 0.03,
            timestamp_ms: 0,
        }
    }
}

/// Why `render` failed.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// An argument is out of range.
    #[error("{0}")]
    Argument(String),
    /// A file could not be read or written.
    #[error(transparent)]
    File(#[from] FileError),
}

impl Viewpoint {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad = |m: String| Err(RenderError::Argument(m));
        if !(self.width >= 8 && self.width <= 8192 && self.height >= 8 && self.height <= 8192) {
            return bad(format!("image size {}x{} is out of range (8 to 8192 a side)", self.width, self.height));
        }
        if !(self.fov_deg > 1.0 && self.fov_deg < 170.0) {
            return bad(format!("--fov {} is out of range (1 to 170 degrees)", self.fov_deg));
        }
        if !(self.probe_radius_m > 0.0 && self.probe_radius_m.is_finite()) {
            return bad(format!("--probe-radius {} must be positive", self.probe_radius_m));
        }
        if !(self.distance_m > self.probe_radius_m && self.distance_m.is_finite()) {
            return bad(format!(
                "--distance {} must exceed the probe radius {} (the camera cannot be inside the ball)",
                self.distance_m, self.probe_radius_m
            ));
        }
        if !(self.elevation_deg.abs() <= 90.0 && self.azimuth_deg.is_finite()) {
            return bad(format!("--elevation {} must be within -90 to 90 degrees", self.elevation_deg));
        }
        Ok(())
    }

    /// The view metadata of this viewpoint, probe at the origin.
    #[must_use]
    pub fn meta(&self) -> ViewMeta {
        let mut m = ViewMeta::looking_at_probe(
            self.width,
            self.height,
            self.fov_deg,
            DVec3::ZERO,
            self.probe_radius_m,
            self.azimuth_deg,
            self.elevation_deg,
            self.distance_m,
        );
        m.timestamp_ms = self.timestamp_ms;
        m
    }
}

/// Capture options from command-line figures.
#[must_use]
pub fn capture_options(ldr_exposure: Option<f64>, noise: Option<(f32, f32)>, pose_error: Option<(f64, f64)>, seed: u64) -> CaptureOptions {
    CaptureOptions {
        supersample: 4,
        ldr_exposure,
        noise: noise.map(|(shot, read)| Noise { shot, read }),
        pose_error: pose_error.map(|(r, t)| PoseError { rotation_deg: r, translation_m: t }),
        seed,
    }
}

/// Renders and writes one view: `PREFIX.exr` (HDR) or `PREFIX.png` (8-bit),
/// and `PREFIX.json`. Returns the image and metadata paths.
pub fn render_to_files(
    env: &EquirectMap,
    vp: &Viewpoint,
    opts: &CaptureOptions,
    prefix: &Path,
) -> Result<(PathBuf, PathBuf, Captured), RenderError> {
    vp.validate()?;
    check_ldr_exposure(opts.ldr_exposure).map_err(RenderError::Argument)?;
    let cap = capture(env, &vp.meta(), opts);
    let meta_path = prefix.with_extension("json");
    let img_path = write_captured_image(&cap, prefix)?;
    files::write_json(&meta_path, &cap.meta.to_json())?;
    Ok((img_path, meta_path, cap))
}

/// Checks an `--ldr-exposure`: absent, or a factor a view may give
/// (`[MIN_EXPOSURE, MAX_EXPOSURE]`).
pub fn check_ldr_exposure(exposure: Option<f64>) -> Result<(), String> {
    match exposure {
        Some(e) if !(MIN_EXPOSURE..=MAX_EXPOSURE).contains(&e) => {
            Err(format!("--ldr-exposure {e:?} must be between {MIN_EXPOSURE:e} and {MAX_EXPOSURE:e} (a view's exposure)"))
        }
        _ => Ok(()),
    }
}

/// Writes a captured view's image as `PREFIX.png` (8-bit output) or
/// `PREFIX.exr` (float), and returns its path.
pub fn write_captured_image(cap: &Captured, prefix: &Path) -> Result<PathBuf, FileError> {
    let k = cap.meta.intrinsics;
    match &cap.srgb8 {
        Some(px) => {
            let p = prefix.with_extension("png");
            files::write_png_srgb8(&p, k.width, k.height, px)?;
            Ok(p)
        }
        None => {
            let p = prefix.with_extension("exr");
            files::write_exr(&p, k.width, k.height, &cap.image.pixels)?;
            Ok(p)
        }
    }
}
