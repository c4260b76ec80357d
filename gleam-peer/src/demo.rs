//! `gleam-peer demo`: renders synthetic views of a map around the probe,
//! writes them as view files, unwraps them as a user would, and compares the
//! result with the true map and with the plain unwrap.

use crate::files;
use crate::render::{capture_options, render_to_files, RenderError, Viewpoint};
use crate::unwrap::{self, UnwrapError, UnwrapOptions, UnwrapReport};
use gleam_core::compose::ComposerKind;
use gleam_core::policy::Policy;
use gleam_core::sphere::EquirectMap;
use std::path::{Path, PathBuf};

/// Why the demo failed.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// Rendering a view failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Unwrapping failed.
    #[error(transparent)]
    Unwrap(#[from] UnwrapError),
    /// Writing a file or making the directory failed.
    #[error(transparent)]
    File(#[from] files::FileError),
    /// An argument is out of range.
    #[error("{0}")]
    Argument(String),
    /// The map cannot be the ground truth the demo compares with.
    #[error("--env {name}: {source}")]
    Truth {
        /// The map's name, as given.
        name: String,
        /// Why.
        source: gleam_core::metrics::GroundTruthError,
    },
}

/// `n` viewpoints spread around the probe as people in a room would stand:
/// azimuths evenly spaced, elevations alternating 10 and 35 degrees,
/// distances 0.3 to 0.6 m.
#[must_use]
pub fn ring_viewpoints(n: usize) -> Vec<Viewpoint> {
    (0..n)
        .map(|k| Viewpoint {
            azimuth_deg: 360.0 * k as f64 / n as f64,
            elevation_deg: if k % 2 == 0 { 10.0 } else { 35.0 },
            distance_m: 0.3 + 0.3 * ((k * 7) % 4) as f64 / 3.0,
            timestamp_ms: 0,
            ..Viewpoint::default()
        })
        .collect()
}

/// Runs the demo into `out_dir`.
pub fn run(
    env: &EquirectMap,
    env_name: &str,
    views: usize,
    policy: Policy,
    composer: ComposerKind,
    out_dir: &Path,
) -> Result<UnwrapReport, DemoError> {
    if !(1..=64).contains(&views) {
        return Err(DemoError::Argument(format!("--views {views} is out of range (1 to 64)")));
    }
    // The demo compares with the map itself: say so before rendering
    // anything if it cannot (too small, or black), naming the map.
    gleam_core::metrics::GroundTruth::check(env, gleam_core::metrics::COMPARISON_WIDTH)
        .map_err(|source| DemoError::Truth { name: env_name.to_string(), source })?;
    std::fs::create_dir_all(out_dir).map_err(|source| files::FileError::Io { path: out_dir.to_path_buf(), source })?;
    let truth = out_dir.join("truth.exr");
    files::write_exr(&truth, env.width, env.height, &env.pixels)?;
    tracing::info!("true map {env_name} copied to {}", truth.display());
    let mut pairs = Vec::new();
    for (k, vp) in ring_viewpoints(views).iter().enumerate() {
        let prefix = out_dir.join(format!("view{k}"));
        let opts = capture_options(None, None, None, k as u64 + 1);
        let (img, meta, _) = render_to_files(env, vp, &opts, &prefix)?;
        pairs.push((img, meta));
    }
    let opts = UnwrapOptions {
        views: pairs,
        policy,
        composer,
        out: out_dir.join("estimate.exr"),
        width: 512,
        sh: Some(out_dir.join("sh.json")),
        preview: Some(out_dir.join("estimate.png")),
        truth: Some(truth),
    };
    let report = unwrap::run(&opts)?;
    let preview_truth = out_dir.join("truth.png");
    files::write_png_srgb8(&preview_truth, env.width, env.height, &files::preview_srgb8(&env.pixels))?;
    Ok(report)
}

/// The default output directory of the demo.
#[must_use]
pub fn default_out_dir() -> PathBuf {
    PathBuf::from("gleam-demo")
}
