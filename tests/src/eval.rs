//! Ground-truth evaluation of the estimator on synthetic views of real maps.

use gleam_core::baseline::plain_unwrap;
use gleam_core::capture::{capture, CaptureOptions, PoseError};
use gleam_core::compose::ComposerKind;
use gleam_core::geom::luminance;
use gleam_core::metrics::{ErrorMetrics, GroundTruth};
use gleam_core::policy::Policy;
use gleam_core::sphere::EquirectMap;
use gleam_peer::demo::ring_viewpoints;
use gleam_peer::files::LoadedView;
use serde::Serialize;

/// How the views are captured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum CaptureKind {
    /// Float radiance.
    Hdr,
    /// 8-bit sRGB, auto-exposed so the mean luminance maps to 0.18; bright
    /// sources clip.
    Ldr,
}

impl CaptureKind {
    /// Its name in tables.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            CaptureKind::Hdr => "HDR",
            CaptureKind::Ldr => "8-bit",
        }
    }
}

/// One evaluated configuration.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The map's name.
    pub map: String,
    /// Number of views.
    pub views: usize,
    /// Capture kind.
    pub capture: CaptureKind,
    /// "plain", "reference" or "fast".
    pub method: String,
    /// The errors.
    pub error: ErrorMetrics,
    /// Coverage (plain: fraction of comparison cells hit, by solid angle).
    pub coverage: f32,
    /// Samples composed (plain: ball pixels).
    pub samples: usize,
}

/// The exposure that maps the map's mean luminance to 0.18.
#[must_use]
pub fn auto_exposure(env: &EquirectMap) -> f64 {
    let m = f64::from(luminance(env.mean()));
    if m > 0.0 {
        0.18 / m
    } else {
        1.0
    }
}

/// Renders `n` ring views of `env`.
#[must_use]
pub fn render_views(env: &EquirectMap, n: usize, kind: CaptureKind, pose_error: Option<PoseError>, seed: u64) -> Vec<LoadedView> {
    ring_viewpoints(n)
        .iter()
        .enumerate()
        .map(|(k, vp)| {
            let opts = CaptureOptions {
                supersample: 4,
                ldr_exposure: match kind {
                    CaptureKind::Hdr => None,
                    CaptureKind::Ldr => Some(auto_exposure(env)),
                },
                noise: None,
                pose_error,
                seed: seed.wrapping_mul(1000).wrapping_add(k as u64 + 1),
            };
            let c = capture(env, &vp.meta(), &opts);
            LoadedView { image: c.image, meta: c.meta, sanitized: Default::default() }
        })
        .collect()
}

/// Evaluates plain, and each composer, on the same views.
pub fn evaluate(
    map: &str,
    truth: &GroundTruth,
    views: &[LoadedView],
    capture: CaptureKind,
    policy: &Policy,
    composers: &[ComposerKind],
) -> anyhow::Result<Vec<Row>> {
    let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
    let plain = plain_unwrap(&pairs, truth.reduced.width);
    let footprint: usize = views
        .iter()
        .map(|v| {
            gleam_core::sampling::sample_view(
                &v.image,
                &v.meta,
                &gleam_core::sampling::SamplingOptions {
                    budget: usize::MAX,
                    order: policy.order,
                    reliability: policy.reliability,
                    source: 0,
                },
            )
            .map(|(_, s)| s.footprint)
            .unwrap_or(0)
        })
        .sum();
    let mut rows = vec![Row {
        map: map.to_string(),
        views: views.len(),
        capture,
        method: "plain".into(),
        error: truth.evaluate_reduced(&plain),
        coverage: f32::NAN,
        samples: footprint,
    }];
    for &c in composers {
        let (est, _, _, _) = gleam_peer::unwrap::estimate_views(views, policy, c)?;
        rows.push(Row {
            map: map.to_string(),
            views: views.len(),
            capture,
            method: c.name().into(),
            error: truth.evaluate_cubemap(&est.composition.cubemap),
            coverage: est.quality.coverage,
            samples: est.quality.samples_used,
        });
    }
    Ok(rows)
}
