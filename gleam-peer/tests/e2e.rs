//! End to end: synthetic views of a real map, unwrapped, against the truth.
//!
//! The bounds are not figures the code under test produced: each estimate is
//! checked against the plain unwrap of the same views (every ball pixel
//! reflected and averaged per comparison cell, `gleam_core::baseline`), an
//! independent estimator, and against closed-form limits (coverage, the
//! dominant light's direction).

use gleam_core::baseline::plain_unwrap;
use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::compose::ComposerKind;
use gleam_core::metrics::{GroundTruth, COMPARISON_WIDTH};
use gleam_core::policy::Policy;
use gleam_core::sphere::EquirectMap;
use gleam_peer::demo::ring_viewpoints;
use gleam_peer::files::{self, LoadedView};
use std::path::Path;

fn views(env: &EquirectMap, n: usize) -> Vec<LoadedView> {
    ring_viewpoints(n)
        .iter()
        .enumerate()
        .map(|(k, vp)| {
            let c = capture(env, &vp.meta(), &CaptureOptions { seed: k as u64 + 1, ..CaptureOptions::default() });
            LoadedView { image: c.image, meta: c.meta, sanitized: Default::default() }
        })
        .collect()
}

#[test]
fn four_views_of_the_embedded_map_beat_the_plain_unwrap() {
    let (env, rep) = files::decode_env_exr(gleam_peer::DEFAULT_ENV_EXR, Path::new("default-env.exr")).expect("embedded map");
    assert!(rep.negative > 0, "the real file carries negative ringing, counted");
    let truth = GroundTruth::new(env.clone(), COMPARISON_WIDTH).expect("truth");
    let v = views(&env, 4);
    let policy = Policy::preset("SV").expect("SV");
    let (est, _, store, _) = gleam_peer::unwrap::estimate_views(&v, &policy, ComposerKind::Fast).expect("estimate");
    assert_eq!(store.rejected_stale + store.rejected_invalid + store.evicted, 0);
    let e = truth.evaluate_cubemap(&est.composition.cubemap);
    let pairs: Vec<_> = v.iter().map(|x| (&x.image, &x.meta)).collect();
    let p = truth.evaluate_reduced(&plain_unwrap(&pairs, COMPARISON_WIDTH));
    eprintln!("gleam {e:?}\nplain {p:?}");
    // Four views around the ball see nearly every direction: the rims of one
    // view are the centres of another.
    assert!(est.quality.coverage > 0.7, "coverage {}", est.quality.coverage);
    // The floor of the estimator issue: not worse than the plain unwrap of the
    // same views on log radiance or on SH irradiance.
    assert!(e.log_rmse <= p.log_rmse, "log RMSE {} > plain {}", e.log_rmse, p.log_rmse);
    assert!(e.sh_max_rel <= p.sh_max_rel, "SH {} > plain {}", e.sh_max_rel, p.sh_max_rel);
    // The window light of the apartment map is found within the size of the
    // light region (20 degrees, see gleam_core::light).
    assert!(e.light_angle_deg < 10.0, "light angle {}", e.light_angle_deg);
}

#[test]
fn more_views_lower_the_error_on_a_shared_map() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/envmaps");
    let Ok((env, _)) = files::read_env_map(&dir.join("bridge.exr")) else {
        eprintln!("skipping: ../shared/data/envmaps/bridge.exr is not present");
        return;
    };
    let truth = GroundTruth::new(env.clone(), COMPARISON_WIDTH).expect("truth");
    let policy = Policy::preset("SV").expect("SV");
    let mut last = f32::INFINITY;
    for n in [1, 2, 4, 8] {
        let (est, _, _, _) = gleam_peer::unwrap::estimate_views(&views(&env, n), &policy, ComposerKind::Fast).expect("estimate");
        let e = truth.evaluate_cubemap(&est.composition.cubemap);
        eprintln!("{n} views: {e:?}, coverage {}", est.quality.coverage);
        assert!(e.log_rmse < last, "{n} views: log RMSE {} did not fall below {last}", e.log_rmse);
        assert!(e.log_rmse.is_finite() && e.sh_max_rel.is_finite());
        last = e.log_rmse;
    }
}
