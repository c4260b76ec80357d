//! Files in and out: environment maps and frames (`.exr`, `.hdr`, 8-bit
//! `.png`), view metadata (`.json`), estimates (`.exr`, SH `.json`, `.png`
//! previews). Every write is atomic: a temporary file in the same directory,
//! then a rename, so a reader never sees a half-written file.

use gleam_core::glam::Vec3;
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{linear_from_srgb8, RgbImage, SanitizeReport, ViewError, ViewMeta};
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

/// Why a file could not be read or written. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The extension is not one gleam reads or writes.
    #[error("{path}: unsupported file type (expected {expected})")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is accepted.
        expected: &'static str,
    },
    /// The image could not be decoded.
    #[error("{path}: cannot decode image: {reason}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        reason: String,
    },
    /// The image could not be encoded.
    #[error("{path}: cannot write image: {reason}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        reason: String,
    },
    /// The view metadata is invalid.
    #[error("{path}: {source}")]
    View {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: ViewError,
    },
    /// The image does not have the size its metadata gives.
    #[error("{path}: image is {width}x{height} but its metadata ({meta}) says {meta_w}x{meta_h}")]
    SizeMismatch {
        /// The image file.
        path: PathBuf,
        /// The metadata file.
        meta: PathBuf,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
        /// Metadata width.
        meta_w: usize,
        /// Metadata height.
        meta_h: usize,
    },
    /// An OpenEXR file has no channels gleam can read as colour.
    #[error("{path}: no R, G and B channels (nor a Y channel) in any part of the file; it has {found}")]
    ExrChannels {
        /// The file.
        path: PathBuf,
        /// The channels it has, per part.
        found: String,
    },
    /// An environment map is not 2:1.
    #[error("{path}: an equirectangular map must be twice as wide as high, got {width}x{height}")]
    NotEquirect {
        /// The file.
        path: PathBuf,
        /// Width.
        width: usize,
        /// Height.
        height: usize,
    },
}

/// A linear float image read from a file, with what sanitising changed.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The image (finite, non-negative).
    pub image: RgbImage,
    /// Bad values that were replaced (counted; also logged as a warning).
    pub sanitized: SanitizeReport,
}

fn ext(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase()
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> FileError + '_ {
    move |source| FileError::Io { path: path.to_path_buf(), source }
}

/// Decodes an OpenEXR file from bytes (any compression the `exr` crate
/// reads, DWAB included).
///
/// Which channels: files name them `R`, `G`, `B` as a rule, but renderers
/// also write layers (`diffuse.R`, or Blender's `ViewLayer.Combined.R`),
/// several parts, or luminance alone (`Y`). The image is the first of, in
/// order of parts and, within a part, with the unprefixed channels first,
/// then the prefixes in the file's (alphabetical) order:
///
/// 1. a set of `R`, `G` and `B` channels sharing a prefix;
/// 2. failing any, a `Y` channel, read as grey (`R = G = B = Y`).
///
/// Channel names compare without regard to case. Other channels (alpha,
/// depth, other layers) are not read; the chroma of a luminance-chroma
/// image (`Y`, `RY`, `BY`) is not either, with a warning. A choice other
/// than the first part's unprefixed `R`, `G`, `B` is logged. Half, float
/// and unsigned-integer samples are all widened to f32.
pub fn decode_exr(bytes: &[u8], path: &Path) -> Result<RgbImage, FileError> {
    use exr::prelude::{ReadChannels, ReadLayers};
    let img = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_buffered(Cursor::new(bytes))
        .map_err(|e| FileError::Decode { path: path.to_path_buf(), reason: e.to_string() })?;
    let layers = &img.layer_data;
    let Some(pick) = pick_exr_channels(layers) else {
        let found = layers
            .iter()
            .enumerate()
            .map(|(k, l)| {
                let names: Vec<String> = l.channel_data.list.iter().map(|c| c.name.to_string()).collect();
                format!("part {k}: {}", if names.is_empty() { "none".to_string() } else { names.join(", ") })
            })
            .collect::<Vec<_>>()
            .join("; ");
        return Err(FileError::ExrChannels { path: path.to_path_buf(), found });
    };
    let layer = &layers[pick.part];
    let (w, h) = (layer.size.width(), layer.size.height());
    let chans: Vec<&exr::prelude::AnyChannel<exr::prelude::FlatSamples>> =
        pick.channels.iter().map(|&c| &layer.channel_data.list[c]).collect();
    for c in &chans {
        if c.sampling != exr::math::Vec2(1, 1) || c.sample_data.len() != w * h {
            return Err(FileError::Decode {
                path: path.to_path_buf(),
                reason: format!(
                    "channel `{}` is subsampled ({}x{}); gleam reads full-resolution channels",
                    c.name,
                    c.sampling.x(),
                    c.sampling.y()
                ),
            });
        }
    }
    if pick.chroma {
        tracing::warn!(file = %path.display(), "luminance-chroma image: reading Y alone as grey; its colour (RY, BY) is not read");
    } else if pick.part != 0 || !pick.prefix.is_empty() || chans.len() == 1 {
        let names: Vec<String> = chans.iter().map(|c| c.name.to_string()).collect();
        tracing::info!(file = %path.display(), part = pick.part, "reading channels {}", names.join(", "));
    }
    // Each channel widened to f32 once; Y alone stands for all three.
    let planes: Vec<std::borrow::Cow<'_, [f32]>> = chans
        .iter()
        .map(|c| match &c.sample_data {
            exr::prelude::FlatSamples::F32(v) => std::borrow::Cow::Borrowed(v.as_slice()),
            exr::prelude::FlatSamples::F16(v) => v.iter().map(|x| x.to_f32()).collect(),
            exr::prelude::FlatSamples::U32(v) => v.iter().map(|&x| x as f32).collect(),
        })
        .collect();
    let plane = |c: usize| planes[c.min(planes.len() - 1)].iter();
    let pixels = plane(0).zip(plane(1)).zip(plane(2)).map(|((&r, &g), &b)| Vec3::new(r, g, b)).collect();
    Ok(RgbImage { width: w, height: h, pixels, clipped: Vec::new() })
}

/// The channels [`decode_exr`] reads: a part, the channels' prefix, and
/// their indices in that part (`R`, `G`, `B`, or `Y` alone).
struct ExrPick {
    /// Index of the part (layer) in the file.
    part: usize,
    /// The prefix before the channels' last `.` (empty for `R`, `G`, `B`).
    prefix: String,
    /// Indices into the part's channel list.
    channels: Vec<usize>,
    /// `Y` comes with chroma channels (`RY`, `BY`) that are not read: the
    /// colour is lost, which is said in a warning.
    chroma: bool,
}

/// The first `R`, `G`, `B` set, else the first `Y` channel, in the order
/// [`decode_exr`] documents; `None` when the file has neither.
fn pick_exr_channels(layers: &[exr::prelude::Layer<exr::prelude::AnyChannels<exr::prelude::FlatSamples>>]) -> Option<ExrPick> {
    // Channel sets by (part, prefix), in that order (the empty prefix sorts
    // first); in each, the base names upper-cased, to the channel's index
    // (the first of a name written twice in other cases).
    let mut groups: BTreeMap<(usize, String), BTreeMap<String, usize>> = BTreeMap::new();
    for (part, l) in layers.iter().enumerate() {
        for (k, c) in l.channel_data.list.iter().enumerate() {
            let name = c.name.to_string();
            let (prefix, base) = name.rsplit_once('.').unwrap_or(("", &name));
            groups.entry((part, prefix.to_string())).or_default().entry(base.to_ascii_uppercase()).or_insert(k);
        }
    }
    let pick = |(part, prefix): &(usize, String), channels, chroma| ExrPick { part: *part, prefix: prefix.clone(), channels, chroma };
    groups
        .iter()
        .find_map(|(at, ch)| Some(pick(at, vec![*ch.get("R")?, *ch.get("G")?, *ch.get("B")?], false)))
        .or_else(|| groups.iter().find_map(|(at, ch)| Some(pick(at, vec![*ch.get("Y")?], ch.contains_key("RY") || ch.contains_key("BY")))))
}

/// Reads a linear float image (`.exr` or `.hdr`) and sanitises it: NaN,
/// infinite and negative values become 0, values above
/// [`gleam_core::view::MAX_RADIANCE`] become it, each counted, with a
/// warning.
pub fn read_float_image(path: &Path) -> Result<Loaded, FileError> {
    let mut image = match ext(path).as_str() {
        "exr" => {
            let bytes = std::fs::read(path).map_err(io_err(path))?;
            decode_exr(&bytes, path)?
        }
        "hdr" => {
            let bytes = std::fs::read(path).map_err(io_err(path))?;
            let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Hdr)
                .map_err(|e| FileError::Decode { path: path.to_path_buf(), reason: e.to_string() })?
                .into_rgb32f();
            let (w, h) = (img.width() as usize, img.height() as usize);
            let pixels = img.pixels().map(|p| Vec3::new(p.0[0], p.0[1], p.0[2])).collect();
            RgbImage { width: w, height: h, pixels, clipped: Vec::new() }
        }
        _ => return Err(FileError::Unsupported { path: path.to_path_buf(), expected: ".exr or .hdr" }),
    };
    let sanitized = image.sanitize();
    warn_sanitized(path, &sanitized);
    Ok(Loaded { image, sanitized })
}

/// Logs a warning naming the file when sanitising changed anything.
pub fn warn_sanitized(path: &Path, rep: &SanitizeReport) {
    if rep.total() > 0 {
        tracing::warn!(
            file = %path.display(),
            non_finite = rep.non_finite,
            negative = rep.negative,
            too_large = rep.too_large,
            "replaced {} bad channel values ({} NaN/infinite and {} negative by 0, {} above {:e} by {:e})",
            rep.total(),
            rep.non_finite,
            rep.negative,
            rep.too_large,
            gleam_core::view::MAX_RADIANCE,
            gleam_core::view::MAX_RADIANCE
        );
    }
}

/// Reads an environment map (`.exr` or `.hdr`, equirectangular 2:1).
pub fn read_env_map(path: &Path) -> Result<(EquirectMap, SanitizeReport), FileError> {
    let l = read_float_image(path)?;
    env_from_image(l.image, path).map(|m| (m, l.sanitized))
}

/// Decodes an environment map from the bytes of an EXR file (e.g. one
/// embedded in the binary); `name` is used in messages.
pub fn decode_env_exr(bytes: &[u8], name: &Path) -> Result<(EquirectMap, SanitizeReport), FileError> {
    let mut image = decode_exr(bytes, name)?;
    let rep = image.sanitize();
    warn_sanitized(name, &rep);
    env_from_image(image, name).map(|m| (m, rep))
}

fn env_from_image(image: RgbImage, path: &Path) -> Result<EquirectMap, FileError> {
    if image.width != 2 * image.height || image.height == 0 {
        return Err(FileError::NotEquirect { path: path.to_path_buf(), width: image.width, height: image.height });
    }
    Ok(EquirectMap { width: image.width, height: image.height, pixels: image.pixels })
}

/// Reads view metadata JSON.
pub fn read_view_meta(path: &Path) -> Result<ViewMeta, FileError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    ViewMeta::from_json(&text).map_err(|source| FileError::View { path: path.to_path_buf(), source })
}

/// A view read from disk.
#[derive(Debug, Clone)]
pub struct LoadedView {
    /// The linear image (sanitised; clipped pixels of 8-bit input marked).
    pub image: RgbImage,
    /// Its metadata.
    pub meta: ViewMeta,
    /// What sanitising changed.
    pub sanitized: SanitizeReport,
}

/// Reads an 8-bit sRGB PNG as linear radiance `srgb_to_linear(v) / exposure`
/// (pixels at 255 marked clipped).
pub fn read_png_linear(image_path: &Path, exposure: f64) -> Result<RgbImage, FileError> {
    let bytes = std::fs::read(image_path).map_err(io_err(image_path))?;
    let dynimg = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .map_err(|e| FileError::Decode { path: image_path.to_path_buf(), reason: e.to_string() })?;
    let rgb = match dynimg {
        image::DynamicImage::ImageRgb8(i) => i,
        image::DynamicImage::ImageRgba8(i) => image::DynamicImage::ImageRgba8(i).into_rgb8(),
        image::DynamicImage::ImageLuma8(i) => image::DynamicImage::ImageLuma8(i).into_rgb8(),
        other => {
            return Err(FileError::Decode {
                path: image_path.to_path_buf(),
                reason: format!("expected an 8-bit sRGB PNG, got {:?}", other.color()),
            })
        }
    };
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let px: Vec<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
    Ok(linear_from_srgb8(w, h, &px, exposure))
}

/// Reads a view: an image (`.exr`, `.hdr`, or 8-bit sRGB `.png` decoded as
/// `srgb_to_linear(v) / exposure`) and its metadata.
pub fn read_view(image_path: &Path, meta_path: &Path) -> Result<LoadedView, FileError> {
    let meta = read_view_meta(meta_path)?;
    let (image, sanitized) = match ext(image_path).as_str() {
        "png" => (read_png_linear(image_path, meta.exposure)?, SanitizeReport::default()),
        "exr" | "hdr" => {
            let l = read_float_image(image_path)?;
            (l.image, l.sanitized)
        }
        _ => return Err(FileError::Unsupported { path: image_path.to_path_buf(), expected: ".exr, .hdr or .png" }),
    };
    let k = meta.intrinsics;
    if image.width != k.width || image.height != k.height {
        return Err(FileError::SizeMismatch {
            path: image_path.to_path_buf(),
            meta: meta_path.to_path_buf(),
            width: image.width,
            height: image.height,
            meta_w: k.width,
            meta_h: k.height,
        });
    }
    Ok(LoadedView { image, meta, sanitized })
}

/// Writes `bytes` to `path` atomically (temporary file, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let tmp = temp_sibling(path);
    std::fs::write(&tmp, bytes).map_err(io_err(path))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        FileError::Io { path: path.to_path_buf(), source: e }
    })
}

fn temp_sibling(path: &Path) -> PathBuf {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes a linear float RGB image as OpenEXR (f32, ZIP compression), atomically.
pub fn write_exr(path: &Path, width: usize, height: usize, pixels: &[Vec3]) -> Result<(), FileError> {
    use exr::prelude::*;
    let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
        let p = pixels[y * width + x];
        (p.x, p.y, p.z)
    });
    let img = Image::from_encoded_channels((width, height), Encoding::SMALL_LOSSLESS, channels);
    let mut buf = Cursor::new(Vec::new());
    img.write().to_buffered(&mut buf).map_err(|e| FileError::Encode { path: path.to_path_buf(), reason: e.to_string() })?;
    write_atomic(path, buf.get_ref())
}

/// Writes 8-bit sRGB pixels as PNG, atomically.
pub fn write_png_srgb8(path: &Path, width: usize, height: usize, rgb: &[[u8; 3]]) -> Result<(), FileError> {
    let flat: Vec<u8> = rgb.iter().flatten().copied().collect();
    let img = image::RgbImage::from_raw(width as u32, height as u32, flat)
        .ok_or_else(|| FileError::Encode { path: path.to_path_buf(), reason: "pixel count does not match size".into() })?;
    let mut buf = Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png).map_err(|e| FileError::Encode { path: path.to_path_buf(), reason: e.to_string() })?;
    write_atomic(path, buf.get_ref())
}

/// A tone-mapped 8-bit preview of linear pixels: `srgb(x / (1 + x))` after
/// scaling so the mean luminance maps to 0.18 (Reinhard), for looking at.
#[must_use]
pub fn preview_srgb8(pixels: &[Vec3]) -> Vec<[u8; 3]> {
    let mean = pixels.iter().map(|&c| f64::from(gleam_core::geom::luminance(c))).sum::<f64>() / pixels.len().max(1) as f64;
    let scale = if mean > 0.0 { (0.18 / mean) as f32 } else { 1.0 };
    pixels
        .iter()
        .map(|&c| {
            let q = |v: f32| {
                let x = (v * scale).max(0.0);
                (gleam_core::geom::linear_to_srgb(x / (1.0 + x)) * 255.0).round() as u8
            };
            [q(c.x), q(c.y), q(c.z)]
        })
        .collect()
}

/// Writes JSON (pretty) atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), FileError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| FileError::Encode { path: path.to_path_buf(), reason: e.to_string() })?;
    write_atomic(path, format!("{text}\n").as_bytes())
}
