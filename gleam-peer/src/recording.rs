//! Recordings: a directory with `manifest.json` and one image per frame,
//! in the view format of `docs/conventions.md`.
//!
//! ```json
//! {
//!   "format": "gleam-recording/1",
//!   "width": 320, "height": 240, "fx": 277.1, "fy": 277.1, "cx": 160, "cy": 120,
//!   "probe": {"center": [0, 0, 0], "radius": 0.03},
//!   "exposure": 1.0,
//!   "target": "ball",
//!   "frames": [
//!     {"timestamp_ms": 0, "world_from_camera": {"rotation": [9 numbers], "translation": [x, y, z]}, "image": "frame-00000.exr"}
//!   ],
//!   "lighting": [{"t_ms": 1000, "lamp": "off"}]
//! }
//! ```
//!
//! `exposure`, `noise` (the camera's noise profile, `{"shot", "read"}`, as
//! in a view), `target` and `lighting` are optional (`lighting` records the
//! synthetic lamp's switches, so a harness can measure adaptation). Image
//! paths are relative to the directory, with no `..` component. Timestamps
//! do not decrease.

use crate::files::{self, FileError};
use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{NoiseProfile, PoseJson, ProbeJson, RgbImage, ViewMeta, ViewMetaJson};
use serde::{Deserialize, Serialize};
use std::path::{Component, Path, PathBuf};

/// The format tag of version 1.
pub const FORMAT: &str = "gleam-recording/1";
/// Most frames in one recording.
pub const MAX_FRAMES: usize = 100_000;

/// One frame as in the manifest.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameJson {
    /// Capture time, ms from any origin.
    pub timestamp_ms: i64,
    /// Camera pose.
    pub world_from_camera: PoseJson,
    /// Image file, relative to the recording.
    pub image: String,
}

/// A lighting change in a synthetic recording.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightingEvent {
    /// When, ms, in the frames' time.
    pub t_ms: i64,
    /// The lamp's new state.
    pub lamp: LampState,
}

/// Whether the lamp shines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LampState {
    /// Shining.
    On,
    /// Dark.
    Off,
}

/// The manifest as in the file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestJson {
    /// Must be [`FORMAT`].
    pub format: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// The probe.
    pub probe: ProbeJson,
    /// Exposure of 8-bit frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exposure: Option<f64>,
    /// The camera's noise, as a view gives it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseProfile>,
    /// The probe's id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
    /// The frames, in time order.
    pub frames: Vec<FrameJson>,
    /// Lamp switches of a synthetic recording.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lighting: Vec<LightingEvent>,
}

/// Why a recording could not be read or made.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The manifest is missing or unreadable.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The manifest is not valid JSON of the format.
    #[error("{path}: {detail}")]
    Json {
        /// The manifest.
        path: PathBuf,
        /// serde's message (with line and column).
        detail: String,
    },
    /// A field is wrong.
    #[error("{path}: {field}: {detail}")]
    Field {
        /// The manifest.
        path: PathBuf,
        /// The field, e.g. `frames[3].image`.
        field: String,
        /// What is wrong.
        detail: String,
    },
    /// A frame's image could not be read.
    #[error("{path}: frames[{index}]: {source}")]
    Image {
        /// The manifest.
        path: PathBuf,
        /// The frame.
        index: usize,
        /// The file error (names the image).
        source: FileError,
    },
    /// Writing failed.
    #[error(transparent)]
    Write(#[from] FileError),
    /// An argument is out of range.
    #[error("{0}")]
    Argument(String),
}

/// A frame ready to replay.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The linear image.
    pub image: RgbImage,
    /// Its view metadata.
    pub meta: ViewMeta,
}

/// A loaded recording.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The frames, in time order.
    pub frames: Vec<Frame>,
    /// The probe's id, if the manifest names it.
    pub target: Option<String>,
    /// Lamp switches.
    pub lighting: Vec<LightingEvent>,
}

impl Recording {
    /// Duration from the first to the last frame, ms.
    #[must_use]
    pub fn span_ms(&self) -> i64 {
        match (self.frames.first(), self.frames.last()) {
            (Some(a), Some(b)) => b.meta.timestamp_ms - a.meta.timestamp_ms,
            _ => 0,
        }
    }
}

fn field(path: &Path, field: impl Into<String>, detail: impl Into<String>) -> RecordingError {
    RecordingError::Field { path: path.to_path_buf(), field: field.into(), detail: detail.into() }
}

/// Reads and checks a recording directory, loading every image.
pub fn load(dir: &Path) -> Result<Recording, RecordingError> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(|source| RecordingError::Io { path: path.clone(), source })?;
    let m: ManifestJson = serde_json::from_str(&text).map_err(|e| RecordingError::Json { path: path.clone(), detail: e.to_string() })?;
    if m.format != FORMAT {
        return Err(field(&path, "format", format!("`{}` is not `{FORMAT}`", m.format)));
    }
    if m.frames.is_empty() {
        return Err(field(&path, "frames", "a recording needs at least one frame"));
    }
    if m.frames.len() > MAX_FRAMES {
        return Err(field(&path, "frames", format!("{} frames, over the limit of {MAX_FRAMES}", m.frames.len())));
    }
    if let Some(t) = &m.target {
        if t.is_empty() || t.len() > gleam_proto::msg::MAX_NAME_BYTES {
            return Err(field(&path, "target", "must be 1 to 64 bytes"));
        }
    }
    let mut frames = Vec::with_capacity(m.frames.len());
    let mut last_t = i64::MIN;
    for (i, f) in m.frames.iter().enumerate() {
        if f.timestamp_ms < last_t {
            return Err(field(
                &path,
                format!("frames[{i}].timestamp_ms"),
                format!("{} is before the previous frame's {last_t}", f.timestamp_ms),
            ));
        }
        last_t = f.timestamp_ms;
        let rel = Path::new(&f.image);
        if f.image.is_empty() || rel.is_absolute() || rel.components().any(|c| !matches!(c, Component::Normal(_))) {
            return Err(field(&path, format!("frames[{i}].image"), format!("`{}` must be a relative path inside the recording", f.image)));
        }
        let raw = ViewMetaJson {
            width: m.width,
            height: m.height,
            fx: m.fx,
            fy: m.fy,
            cx: m.cx,
            cy: m.cy,
            world_from_camera: f.world_from_camera,
            probe: m.probe,
            timestamp_ms: Some(f.timestamp_ms),
            exposure: m.exposure,
            noise: m.noise,
        };
        let meta = ViewMeta::try_from_json(&raw).map_err(|e| field(&path, format!("frames[{i}]"), e.to_string()))?;
        let img_path = dir.join(rel);
        let image = read_frame_image(&img_path, &meta).map_err(|source| RecordingError::Image { path: path.clone(), index: i, source })?;
        frames.push(Frame { image, meta });
    }
    Ok(Recording { frames, target: m.target, lighting: m.lighting })
}

fn read_frame_image(p: &Path, meta: &ViewMeta) -> Result<RgbImage, FileError> {
    // The view reader checks the size against the metadata; give it the
    // metadata through a temporary-free path by reading the image alone.
    let img = match p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("exr") | Some("hdr") => {
            let l = files::read_float_image(p)?;
            files::warn_sanitized(p, &l.sanitized);
            l.image
        }
        Some("png") => files::read_png_linear(p, meta.exposure)?,
        _ => return Err(FileError::Unsupported { path: p.to_path_buf(), expected: ".exr, .hdr or .png" }),
    };
    let k = meta.intrinsics;
    if img.width != k.width || img.height != k.height {
        return Err(FileError::Decode {
            path: p.to_path_buf(),
            reason: format!("image is {}x{} but the manifest says {}x{}", img.width, img.height, k.width, k.height),
        });
    }
    Ok(img)
}

/// What `record --synthetic` makes.
#[derive(Debug, Clone)]
pub struct SyntheticSpec {
    /// Where the camera starts.
    pub viewpoint: crate::render::Viewpoint,
    /// Frames to make.
    pub frames: usize,
    /// Frames a second.
    pub fps: f64,
    /// Camera motion: degrees of azimuth a second around the probe.
    pub orbit_deg_per_s: f64,
    /// A lamp added to the map: (direction, angular radius in degrees, radiance).
    pub lamp: Option<(Vec3, f32, f32)>,
    /// Switches of the lamp (it starts on).
    pub lighting: Vec<LightingEvent>,
    /// Rays a pixel side on the probe.
    pub supersample: u32,
    /// The probe id written in the manifest.
    pub target: Option<String>,
    /// `Some(exposure)`: 8-bit sRGB PNG frames of `radiance x exposure`,
    /// clipped at 1, as a phone records (the manifest's `exposure`); `None`:
    /// float EXR frames.
    pub ldr_exposure: Option<f64>,
}

/// The environment with the lamp on or off.
#[must_use]
pub fn with_lamp(env: &EquirectMap, lamp: Option<(Vec3, f32, f32)>) -> EquirectMap {
    let Some((dir, radius_deg, radiance)) = lamp else { return env.clone() };
    let cos_r = radius_deg.to_radians().cos();
    EquirectMap::from_fn(env.width, env.height, |d| {
        let base = env.sample(d);
        if d.dot(dir) >= cos_r {
            base + Vec3::splat(radiance)
        } else {
            base
        }
    })
}

/// Whether the lamp is on at `t_ms` (it starts on).
#[must_use]
pub fn lamp_on_at(events: &[LightingEvent], t_ms: i64) -> bool {
    events.iter().rev().find(|e| e.t_ms <= t_ms).is_none_or(|e| e.lamp == LampState::On)
}

/// Renders a synthetic recording into `out` (made if missing).
pub fn record_synthetic(env: &EquirectMap, spec: &SyntheticSpec, out: &Path) -> Result<ManifestJson, RecordingError> {
    spec.viewpoint.validate().map_err(|e| RecordingError::Argument(e.to_string()))?;
    if !(1..=MAX_FRAMES).contains(&spec.frames) {
        return Err(RecordingError::Argument(format!("--frames {} must be 1 to {MAX_FRAMES}", spec.frames)));
    }
    if !(spec.fps > 0.0 && spec.fps <= 1000.0) {
        return Err(RecordingError::Argument(format!("--fps {} must be in (0, 1000]", spec.fps)));
    }
    if !spec.orbit_deg_per_s.is_finite() {
        return Err(RecordingError::Argument("--orbit must be finite".into()));
    }
    crate::render::check_ldr_exposure(spec.ldr_exposure).map_err(RecordingError::Argument)?;
    std::fs::create_dir_all(out).map_err(|source| RecordingError::Io { path: out.to_path_buf(), source })?;
    let lit = with_lamp(env, spec.lamp);
    let opts = CaptureOptions { supersample: spec.supersample.max(1), ldr_exposure: spec.ldr_exposure, ..CaptureOptions::default() };
    let mut frames = Vec::with_capacity(spec.frames);
    let mut first_meta = None;
    for i in 0..spec.frames {
        let t_ms = (i as f64 * 1000.0 / spec.fps).round() as i64;
        let mut vp = spec.viewpoint;
        vp.azimuth_deg += spec.orbit_deg_per_s * t_ms as f64 / 1000.0;
        vp.timestamp_ms = t_ms;
        let map = if spec.lamp.is_some() && !lamp_on_at(&spec.lighting, t_ms) { env } else { &lit };
        let cap = capture(map, &vp.meta(), &opts);
        let written = crate::render::write_captured_image(&cap, &out.join(format!("frame-{i:05}")))?;
        let name = written.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let j = cap.meta.to_json();
        frames.push(FrameJson { timestamp_ms: t_ms, world_from_camera: j.world_from_camera, image: name });
        first_meta.get_or_insert(j);
    }
    let j = first_meta.ok_or_else(|| RecordingError::Argument("no frames".into()))?;
    let manifest = ManifestJson {
        format: FORMAT.into(),
        width: j.width,
        height: j.height,
        fx: j.fx,
        fy: j.fy,
        cx: j.cx,
        cy: j.cy,
        probe: j.probe,
        exposure: spec.ldr_exposure,
        noise: None,
        target: spec.target.clone(),
        frames,
        lighting: spec.lighting.clone(),
    };
    files::write_json(&out.join("manifest.json"), &manifest)?;
    Ok(manifest)
}

/// Parses `AZ:EL` degrees into a unit direction (azimuth 0 looks along −Z,
/// 90 along +X, as the render viewpoints).
pub fn parse_direction(s: &str) -> Result<Vec3, RecordingError> {
    let bad = || RecordingError::Argument(format!("`{s}` is not AZIMUTH:ELEVATION in degrees"));
    let (a, e) = s.split_once(':').ok_or_else(bad)?;
    let (a, e): (f64, f64) = (a.trim().parse().map_err(|_| bad())?, e.trim().parse().map_err(|_| bad())?);
    if !(a.is_finite() && (-90.0..=90.0).contains(&e)) {
        return Err(bad());
    }
    let (a, e) = (a.to_radians(), e.to_radians());
    Ok(DVec3::new(a.sin() * e.cos(), e.sin(), -a.cos() * e.cos()).as_vec3())
}
