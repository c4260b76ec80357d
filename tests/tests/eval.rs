//! The estimator-error breakdowns agree with the metrics they break down.

use gleam_core::baseline::plain_unwrap;
use gleam_core::compose::ComposerKind;
use gleam_core::metrics::GroundTruth;
use gleam_core::policy::Policy;
use gleam_sim::eval::{log_error_by_cell, render_views, CaptureKind};

/// The bins' parts of the squared log RMSE sum to the square of the log RMSE
/// that `gleam_core::metrics` gives, for the plain unwrap and for the
/// estimate, and their areas to the whole sphere: a check of the breakdown
/// against the metric computed apart.
#[test]
fn log_error_by_cell_sums_to_the_log_rmse() {
    let (env, _) = gleam_peer::files::decode_env_exr(gleam_peer::DEFAULT_ENV_EXR, std::path::Path::new("default-env.exr")).expect("map");
    let truth = GroundTruth::new(env.clone(), 64).expect("truth");
    let views = render_views(&env, 2, CaptureKind::Hdr, None, 1);
    let mut policy = Policy::preset("SV").expect("preset");
    policy.samples_per_list = 1_000_000;
    let bins = log_error_by_cell(&truth, &views, &policy).expect("breakdown");
    let area: f64 = bins.iter().map(|b| b.area).sum();
    assert!((area - 1.0).abs() < 1e-9, "areas sum to {area}");
    let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
    let plain = f64::from(truth.evaluate_reduced(&plain_unwrap(&pairs, 64)).log_rmse);
    let (est, _, _, _) = gleam_peer::unwrap::estimate_views(&views, &policy, ComposerKind::Fast).expect("estimate");
    let fast = f64::from(truth.evaluate_cubemap(&est.composition.cubemap).log_rmse);
    let (sp, sf): (f64, f64) = bins.iter().fold((0.0, 0.0), |a, b| (a.0 + b.plain, a.1 + b.fast));
    assert!((sp.sqrt() - plain).abs() < 1e-4 * plain, "plain: {} against {plain}", sp.sqrt());
    assert!((sf.sqrt() - fast).abs() < 1e-4 * fast, "fast: {} against {fast}", sf.sqrt());
    // Both views' pixels land somewhere: most of the sphere is in cells
    // with some.
    assert!(bins[0].area < 0.1, "{:.3} of the sphere in cells without a pixel", bins[0].area);
}
