//! The estimator-error breakdowns agree with the metrics they break down.

use gleam_core::baseline::plain_unwrap;
use gleam_core::compose::ComposerKind;
use gleam_core::geom::equirect_to_dir;
use gleam_core::glam::{Quat, Vec3};
use gleam_core::metrics::GroundTruth;
use gleam_core::policy::Policy;
use gleam_sim::eval::{log_error_by_cell, render_views, yaw_shifted, CaptureKind};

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

/// A bright cap over a dim sky: the clipped pixels are the cap's, whose light
/// is at most the cap's radiance `L` against the clip level `1 / exposure`,
/// so `1 < ratio <= L exposure`, and near it, since most of the cap's pixels
/// lie wholly inside it. Pixels not clipped keep their energy up to the
/// 8-bit steps. The exposure is computed here from the map's mean, apart
/// from the code under test.
#[test]
fn clipped_energy_of_a_bright_cap_is_bounded_by_its_radiance() {
    use gleam_core::glam::Vec3;
    use gleam_core::sphere::EquirectMap;
    let (l, b) = (50.0f32, 0.1f32);
    let env = EquirectMap::from_fn(256, 128, |d| Vec3::splat(if d.y > 0.95 { l } else { b }));
    let m = env.mean();
    let exposure = 0.18 / f64::from(0.2126 * m.x + 0.7152 * m.y + 0.0722 * m.z);
    let e = gleam_sim::eval::clipped_energy(&env, 2, gleam_sim::eval::SUPERSAMPLE).expect("clipped energy");
    let top = f64::from(l) * exposure;
    assert!(top > 2.0, "the cap must clip: L exposure = {top}");
    assert!(e.clipped > 0 && e.clipped < e.pixels / 4, "{} of {} clipped", e.clipped, e.pixels);
    assert!(e.clipped_ratio > 1.0 && e.clipped_ratio <= top * 1.001, "ratio {} outside (1, {top}]", e.clipped_ratio);
    assert!(e.clipped_ratio >= 0.8 * top, "ratio {} below 0.8 x {top}", e.clipped_ratio);
    assert!((e.unclipped_ratio - 1.0).abs() < 0.02, "unclipped ratio {}", e.unclipped_ratio);
    assert!(e.clipped_share > 0.0 && e.clipped_share < 1.0, "share {}", e.clipped_share);
    // The halo recovery brings the clipped pixels' light nearer the truth
    // (in ratio) than their bound does, and never below it.
    assert!(
        e.recovered_ratio >= 1.0 && (e.recovered_ratio / e.clipped_ratio).ln().abs() < e.clipped_ratio.ln(),
        "recovered {} of the bound's light, truth {}",
        e.recovered_ratio,
        e.clipped_ratio
    );
    // A dim map clips nothing.
    let dim = gleam_sim::eval::clipped_energy(&EquirectMap::filled(64, 32, Vec3::splat(0.2)), 1, gleam_sim::eval::SUPERSAMPLE)
        .expect("clipped energy");
    assert_eq!((dim.clipped, dim.clipped_share), (0, 0.0));
    assert!(dim.clipped_ratio.is_nan() && dim.recovered_ratio.is_nan() && (dim.unclipped_ratio - 1.0).abs() < 0.02, "{dim:?}");
}

/// Views of different exposure (`CaptureKind::Mixed`: an HDR view and an
/// 8-bit one of the embedded map): the bound rule leaves some of the 8-bit
/// view's clipped samples out, and that takes the SH irradiance error below
/// both the plain unwrap's (the baseline computed apart, from the pixels)
/// and that of the same samples with their clipped flags cleared (every
/// reading counted, as the composers did before the rule).
#[test]
fn views_of_different_exposure_keep_the_hdr_views_light() {
    use gleam_core::clock::NoClock;
    use gleam_core::compose::fast::FastComposer;
    use gleam_core::compose::Composer;
    use gleam_core::sampling::{sample_view, Sample};
    let (env, _) = gleam_peer::files::decode_env_exr(gleam_peer::DEFAULT_ENV_EXR, std::path::Path::new("default-env.exr")).expect("map");
    let truth = GroundTruth::new(env.clone(), 64).expect("truth");
    let views = render_views(&env, 2, CaptureKind::Mixed, None, 1);
    assert!(views[0].image.clipped.is_empty() && views[1].image.clipped.iter().any(|&c| c), "one HDR view, one 8-bit view that clips");
    let policy = Policy::preset("SV").expect("preset");
    let mut samples: Vec<Sample> = Vec::new();
    for (k, v) in views.iter().enumerate() {
        samples.extend(sample_view(&v.image, &v.meta, &policy.sampling(k as u32)).expect("sample").0);
    }
    let params = policy.compose_params();
    let mut fast = FastComposer::default();
    let with_rule = fast.compose(&samples, &params, &mut NoClock).expect("compose");
    let unflagged: Vec<Sample> = samples.iter().map(|s| Sample { clipped: false, ..*s }).collect();
    let without = fast.compose(&unflagged, &params, &mut NoClock).expect("compose");
    assert!(with_rule.clipped_left_out > 0 && without.clipped_left_out == 0);
    let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
    let plain = truth.evaluate_reduced(&plain_unwrap(&pairs, 64)).sh_max_rel;
    let (w, o) = (truth.evaluate_cubemap(&with_rule.cubemap).sh_max_rel, truth.evaluate_cubemap(&without.cubemap).sh_max_rel);
    println!("SH irradiance max rel: with the rule {w:.4}, without {o:.4}, plain unwrap {plain:.4}");
    assert!(w < plain && w < o, "SH irradiance max rel: with the rule {w}, without {o}, plain unwrap {plain}");
}

/// The direction of pixel `(i, j)`'s centre (`docs/conventions.md`; the
/// conversion is checked against them by `geometry::equirect_convention_fixed_points`).
fn pixel_dir(i: usize, j: usize, w: usize, h: usize) -> Vec3 {
    equirect_to_dir((i as f32 + 0.5) / w as f32, (j as f32 + 0.5) / h as f32)
}

/// A map turned by `k` columns holds each pixel `k` columns to the right
/// (wrapping), which is the stored map turned by `-2 pi k / W` about +Y: a
/// marked pixel's direction, rotated by that quaternion, is the direction
/// of the pixel that holds it after the turn. Its mean (every row keeps
/// its pixels) is unchanged, and a turn by 0 is the map itself.
#[test]
fn a_yaw_shift_turns_the_map_about_the_vertical() {
    let (w, h) = (64, 32);
    let mut map = gleam_core::sphere::EquirectMap::filled(w, h, Vec3::splat(0.5));
    let (mi, mj) = (60, 9);
    map.pixels[mj * w + mi] = Vec3::new(9.0, 2.0, 1.0);
    map.pixels[20 * w + 3] = Vec3::new(0.0, 4.0, 0.0);
    assert_eq!(yaw_shifted(&map, 0).pixels, map.pixels);
    for k in [1, 7, 31, 63] {
        let t = yaw_shifted(&map, k);
        assert_eq!((t.width, t.height), (w, h));
        let ni = (mi + k) % w;
        assert_eq!(t.pixels[mj * w + ni], Vec3::new(9.0, 2.0, 1.0), "turn {k}");
        assert_eq!(t.pixels[20 * w + (3 + k) % w], Vec3::new(0.0, 4.0, 0.0), "turn {k}");
        let turned = Quat::from_rotation_y(-std::f32::consts::TAU * k as f32 / w as f32) * pixel_dir(mi, mj, w, h);
        let held = pixel_dir(ni, mj, w, h);
        assert!(turned.angle_between(held) < 1e-4, "turn {k}: {turned} against {held}");
        assert!((t.mean() - map.mean()).length() < 1e-6, "turn {k}: mean {} against {}", t.mean(), map.mean());
    }
}

/// Four HDR views of workshop turned by 73 columns, every ball pixel, as
/// `unwrap` takes still views: composing the views' samples together put
/// more light beside two small lamps than any view alone (SH irradiance
/// error 0.053 against the plain unwrap's 0.024, docs/results.md), which
/// the estimate's SH now takes from the blend of the views' own maps
/// (`gleam_core::compose::detail`). Checked against the plain unwrap of the
/// same views, computed apart from the pixels, and against the true
/// irradiance's mean (the DC term within 1 %).
#[test]
fn the_views_blend_keeps_the_lamps_light_out_of_the_irradiance() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/envmaps/workshop.exr");
    let Ok((stored, _)) = gleam_peer::files::read_env_map(&path) else {
        eprintln!("skipping: {} is not present", path.display());
        return;
    };
    let env = yaw_shifted(&stored, 73);
    let truth = GroundTruth::new(env.clone(), 64).expect("truth");
    let views = render_views(&env, 4, CaptureKind::Hdr, None, 1);
    let p = gleam_peer::unwrap::still_views_default().expect("policy");
    let (est, _, _, _) = gleam_peer::unwrap::estimate_views(&views, &p, ComposerKind::Fast).expect("estimate");
    let e = truth.evaluate_estimate(&est);
    let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
    let plain = truth.evaluate_reduced(&plain_unwrap(&pairs, 64));
    let dc = |sh: &gleam_core::sh::Sh9| gleam_core::geom::luminance(sh.coeffs[0]);
    let rel_dc = dc(&est.sh) / dc(&gleam_core::sh::Sh9::project(&env)) - 1.0;
    println!("SH irradiance max rel {:.4} (plain unwrap {:.4}); DC {:+.3} %", e.sh_max_rel, plain.sh_max_rel, 100.0 * rel_dc);
    assert!(e.sh_max_rel <= plain.sh_max_rel, "SH irradiance max rel {} above the plain unwrap's {}", e.sh_max_rel, plain.sh_max_rel);
    assert!(rel_dc.abs() < 0.01, "the estimate's DC is {:+.3} % off the truth's", 100.0 * rel_dc);
}
