//! Scene-driven plans, the SH fit from samples, and GGX prefiltering
//! against a brute-force integral.

mod common;

use common::sample;
use gleam_core::clock::NoClock;
use gleam_core::compose::ComposerKind;
use gleam_core::cubemap::{CubeGeometry, Cubemap};
use gleam_core::geom::fibonacci_sphere;
use gleam_core::glam::Vec3;
use gleam_core::prefilter::{brute_force_prefilter, face_res_for_roughness, mip_chain, prefilter_level};
use gleam_core::sampling::Sample;
use gleam_core::scene::{fit_sh_from_samples, Plan, Planner, Scene};
use gleam_core::sh::Sh9;
use gleam_core::sphere::CubeView;

fn scene(json: &str) -> Scene {
    Scene::from_json(json).expect("valid scene")
}

#[test]
fn an_all_matte_scene_plans_sh_only() {
    let s = scene(
        r#"{"materials": [{"name": "plaster", "roughness": 0.9}, {"name": "wood", "roughness": [0.6, 0.8]}], "lighting": "dynamic", "devices": 3}"#,
    );
    let p = Plan::for_scene(&s);
    assert!(p.outputs.sh);
    assert_eq!(p.outputs.cubemap_res, None);
    assert!(p.outputs.prefiltered.is_empty());
    assert!(!p.outputs.dominant_light);
    assert_eq!((p.policy.max_age_ms, p.policy.update_interval_ms, p.policy.samples_per_list), (200, 33, 500));
    assert!(p.omitted.iter().any(|o| o.starts_with("cubemap")), "{:?}", p.omitted);
    assert!(p.omitted.iter().any(|o| o.starts_with("dominant light")));
    assert_eq!(p.policy.order, gleam_core::sampling::SampleOrder::Pooled, "irradiance wants every pixel's light");
    assert!(p.omitted.iter().any(|o| o.starts_with("point samples")));
}

#[test]
fn a_mixed_scene_plans_the_resolution_and_levels_it_needs() {
    let s = scene(
        r#"{"materials": [{"name": "plaster", "roughness": 0.9}, {"name": "brushed steel", "roughness": [0.3, 0.5], "metalness": 1}], "lighting": "static", "dominant_light": true}"#,
    );
    let p = Plan::for_scene(&s);
    // Roughness 0.3: alpha 0.09, the lobe needs pi / (1.3 alpha) = 26.9 ->
    // 32 px faces; the source of the levels gets twice that.
    assert_eq!(face_res_for_roughness(0.3, 128), 32);
    assert_eq!(p.outputs.cubemap_res, Some(64));
    assert!(p.outputs.cubemap_res.is_some_and(|r| r < 128), "no resolution beyond what roughness 0.3 shows");
    let levels: Vec<f32> = p.outputs.prefiltered.iter().map(|l| l.0).collect();
    assert_eq!(levels, vec![0.3, 0.4, 0.5], "levels only inside the scene's glossy range");
    assert!(p.outputs.sh && p.outputs.dominant_light);
    assert_eq!((p.policy.max_age_ms, p.policy.update_interval_ms), (1500, 100));
}

#[test]
fn a_mirror_scene_plans_full_resolution_and_no_sh_for_pure_metal() {
    let s = scene(r#"{"materials": [{"name": "chrome", "roughness": 0.0, "metalness": 1.0}], "lighting": "static"}"#);
    let p = Plan::for_scene(&s);
    assert_eq!(p.outputs.cubemap_res, Some(128));
    assert!(p.outputs.prefiltered.is_empty());
    assert!(!p.outputs.sh, "a smooth metal has no diffuse part");
    assert_eq!(p.policy.samples_per_list, 4000);
}

#[test]
fn bad_scene_files_name_the_field() {
    for (text, want) in [
        (r#"{"materials": [], "lighting": "static"}"#, "materials"),
        (r#"{"materials": [{"name": "x", "roughness": 1.5}], "lighting": "static"}"#, "materials[0].roughness"),
        (r#"{"materials": [{"name": "x", "roughness": 0.5, "metalness": [0, 2]}], "lighting": "static"}"#, "materials[0].metalness"),
        (r#"{"materials": [{"name": "x", "roughness": 0.5}], "lighting": "sometimes"}"#, "unknown variant"),
        (r#"{"materials": [{"name": "x", "roughness": 0.5}], "lighting": "static", "devices": 0}"#, "devices"),
        (r#"{"materials": [{"name": "x", "roughness": 0.5}], "lighting": "static", "colour": 1}"#, "unknown field"),
    ] {
        let e = Scene::from_json(text).expect_err("refused");
        assert!(e.to_string().contains(want), "expected `{want}` in `{e}`");
    }
}

#[test]
fn sh_fit_from_evenly_spread_samples_matches_the_projection() {
    // Radiance with only bands 0 to 2: the fit recovers it (up to the small ridge).
    let f = |d: Vec3| Vec3::new(1.0 + 0.5 * d.x + 0.2 * d.x * d.y, 0.8 + 0.3 * d.y, 0.6 - 0.2 * d.z + 0.1 * (3.0 * d.z * d.z - 1.0));
    let s: Vec<_> = fibonacci_sphere(4000)
        .into_iter()
        .map(|d| gleam_core::sampling::Sample { footprint_sr: 4.0 * std::f32::consts::PI / 4000.0, ..sample(d, f(d)) })
        .collect();
    let fit = fit_sh_from_samples(&s).expect("fits");
    let geo = CubeGeometry::new(64);
    let mut m = Cubemap::filled(64, Vec3::ZERO);
    for (k, d) in geo.dirs.iter().enumerate() {
        m.texels[k] = f(*d);
    }
    let proj = Sh9::project(&CubeView { map: &m, geometry: &geo });
    for n in fibonacci_sphere(200) {
        let (a, b) = (fit.irradiance(n), proj.irradiance(n));
        assert!((a - b).abs().max_element() <= 0.05 * b.max_element(), "at {n}: fit {a} vs projection {b}");
    }
    assert!(fit_sh_from_samples(&[]).is_none());
}

#[test]
fn ggx_prefiltering_matches_the_brute_force_integral() {
    // A map with a bright spot and a gradient, 32 px faces.
    let geo = CubeGeometry::new(32);
    let spot = Vec3::new(0.3, 0.8, -0.5).normalize();
    let mut m = Cubemap::filled(32, Vec3::ZERO);
    for (k, d) in geo.dirs.iter().enumerate() {
        m.texels[k] = Vec3::splat(0.2 + 0.1 * d.y) + Vec3::new(30.0, 25.0, 20.0) * (40.0 * (d.dot(spot) - 1.0)).exp();
    }
    let chain = mip_chain(&m);
    assert_eq!(chain.len(), 6, "32, 16, 8, 4, 2, 1");
    for (r, n) in [(0.3f32, 256), (0.6, 256), (1.0, 256), (0.5, gleam_core::scene::PREFILTER_SAMPLES)] {
        let fast = prefilter_level(&chain, r, 8, n);
        let truth = brute_force_prefilter(&m, r, 8);
        let mut worst = 0.0f32;
        for (a, b) in fast.texels.iter().zip(&truth.texels) {
            worst = worst.max((*a - *b).abs().max_element() / b.max_element().max(0.05));
        }
        println!("roughness {r}, {n} samples: worst relative difference {worst:.4}");
        assert!(worst < 0.2, "roughness {r}, {n} samples: importance-sampled vs brute force differ by {worst}");
        assert!(fast.texels.iter().all(|t| t.is_finite() && t.min_element() >= 0.0));
    }
    // Roughness 0 reads the map itself.
    let mirror = prefilter_level(&chain, 0.0, 32, 16);
    assert!(mirror.texels.iter().zip(&m.texels).all(|(a, b)| (*a - *b).abs().max_element() < 1e-4));
}

#[test]
fn planner_computes_only_what_the_plan_asks() {
    let s: Vec<_> = fibonacci_sphere(3000).into_iter().map(|d| sample(d, Vec3::splat(1.0 + d.y.max(0.0)))).collect();
    let matte = Plan::for_scene(&scene(r#"{"materials": [{"name": "m", "roughness": 0.9}], "lighting": "static"}"#));
    let e = Planner::new(matte, ComposerKind::Fast).estimate(&s, &mut NoClock).expect("estimates");
    assert!(e.cubemap.is_none() && e.prefiltered.is_empty() && e.light.is_none() && e.sh.is_some());
    let glossy = Plan::for_scene(&scene(
        r#"{"materials": [{"name": "g", "roughness": [0.2, 0.4]}], "lighting": "dynamic", "dominant_light": true}"#,
    ));
    let e = Planner::new(glossy.clone(), ComposerKind::Fast).estimate(&s, &mut NoClock).expect("estimates");
    assert_eq!(e.cubemap.as_ref().map(|c| c.res), glossy.outputs.cubemap_res);
    assert_eq!(e.prefiltered.len(), glossy.outputs.prefiltered.len());
    assert!(e.light.is_some() && e.sh.is_some());
}

#[test]
fn an_sh_only_plan_fits_each_sources_newest_two_lists_and_counts_the_rest() {
    use gleam_core::scene::newest_lists;
    // Two sources, three frames each (source 1's out of order).
    let mut samples = Vec::new();
    for (source, times) in [(0u32, [0i64, 33, 66]), (1, [66, 0, 33])] {
        for t in times {
            for d in fibonacci_sphere(50) {
                samples.push(Sample { source, timestamp_ms: t, ..sample(d, Vec3::ONE) });
            }
        }
    }
    let kept = newest_lists(&samples, 2);
    assert_eq!(kept.len(), 200);
    assert!(kept.iter().all(|s| s.timestamp_ms >= 33), "the oldest list of each source is left out");
    // Nothing to leave out: the samples themselves, not a copy.
    assert!(matches!(newest_lists(&kept, 2), std::borrow::Cow::Borrowed(_)));
    let plan = Plan::for_scene(&scene(r#"{"materials": [{"name": "plaster", "roughness": 0.9}], "lighting": "static"}"#));
    let e = Planner::new(plan, ComposerKind::Fast).estimate(&samples, &mut NoClock).expect("estimate");
    assert_eq!((e.samples_used, e.samples_left_out), (200, 100));
    assert_eq!(e.oldest_ms, Some(33));
    assert!(e.sh.is_some());
}

#[test]
fn the_example_scenes_in_docs_parse_and_plan_as_documented() {
    let matte = Plan::for_scene(&scene(include_str!("../../docs/scenes/matte.json")));
    assert!(matte.outputs.sh && matte.outputs.cubemap_res.is_none() && matte.outputs.prefiltered.is_empty());
    assert_eq!((matte.policy.max_age_ms, matte.policy.update_interval_ms), (200, 33), "dynamic room");
    let mixed = Plan::for_scene(&scene(include_str!("../../docs/scenes/mixed.json")));
    let levels: Vec<f32> = mixed.outputs.prefiltered.iter().map(|l| l.0).collect();
    assert_eq!(levels, vec![0.3, 0.4, 0.5], "levels inside brushed steel's [0.3, 0.5] only");
    assert!(mixed.outputs.sh && mixed.outputs.dominant_light && mixed.outputs.cubemap_res.is_some_and(|r| r < 128));
    let mirror = Plan::for_scene(&scene(include_str!("../../docs/scenes/mirror.json")));
    assert_eq!(mirror.outputs.cubemap_res, Some(128));
    assert!(!mirror.outputs.sh && mirror.outputs.prefiltered.is_empty(), "a smooth metal: no SH, no levels");
    assert_eq!(mirror.policy.samples_per_list, 4000, "a mirror seen by one device");
}

/// Radiance with only bands 0 to 2, for the SH fits.
fn band_limited(d: Vec3) -> Vec3 {
    Vec3::new(1.0 + 0.5 * d.x + 0.2 * d.x * d.y, 0.8 + 0.3 * d.y, 0.6 - 0.2 * d.z + 0.1 * (3.0 * d.z * d.z - 1.0))
}

fn projection_of(f: impl Fn(Vec3) -> Vec3) -> Sh9 {
    let geo = CubeGeometry::new(64);
    let mut m = Cubemap::filled(64, Vec3::ZERO);
    for (k, d) in geo.dirs.iter().enumerate() {
        m.texels[k] = f(*d);
    }
    Sh9::project(&CubeView { map: &m, geometry: &geo })
}

#[test]
fn voronoi_sh_fit_matches_the_projection() {
    use gleam_core::scene::ShFitter;
    // Evenly spread samples of a band-limited radiance, and of a constant:
    // the Voronoi quadrature recovers the projection's irradiance.
    let dirs = fibonacci_sphere(4000);
    let mut fitter = ShFitter::new();
    let s: Vec<_> = dirs.iter().map(|&d| sample(d, band_limited(d))).collect();
    let fit = fitter.fit(&s).expect("fits");
    let proj = projection_of(band_limited);
    let mut worst = 0.0f32;
    for n in fibonacci_sphere(200) {
        let (a, b) = (fit.irradiance(n), proj.irradiance(n));
        worst = worst.max(((a - b).abs() / b).max_element());
    }
    println!("band-limited radiance: worst relative irradiance difference {worst:.2e}");
    assert!(worst < 2e-3, "{worst}");
    // A constant: irradiance pi c in every direction (the cells' solid angles sum to 4 pi).
    let c = Vec3::new(0.5, 2.0, 4.0);
    let s: Vec<_> = dirs.iter().map(|&d| sample(d, c)).collect();
    let fit = fitter.fit(&s).expect("fits");
    for n in fibonacci_sphere(50) {
        let e = fit.irradiance(n);
        assert!(((e - c * std::f32::consts::PI).abs() / (c * std::f32::consts::PI)).max_element() < 2e-3, "at {n}: {e}");
    }
    // A grid of 8 px faces has no pyramid (its finest level is the top): the
    // same holds there.
    let fit = ShFitter::with_grid(8).fit(&s).expect("fits");
    for n in fibonacci_sphere(50) {
        let e = fit.irradiance(n);
        assert!(((e - c * std::f32::consts::PI).abs() / (c * std::f32::consts::PI)).max_element() < 2e-2, "8 px grid, at {n}: {e}");
    }
    // Nothing valid: no fit.
    assert!(fitter.fit(&[]).is_none());
    let bad = Sample { radiance: Vec3::splat(f32::NAN), ..sample(Vec3::Y, Vec3::ONE) };
    assert!(fitter.fit(&[bad]).is_none());
}

/// A bright direction over a dim room.
const BRIGHT: fn(Vec3) -> Vec3 = |d| {
    let light = Vec3::new(0.3, 0.8, -0.52).normalize();
    Vec3::splat(0.2) + Vec3::new(30.0, 28.0, 25.0) * (40.0 * (d.dot(light) - 1.0)).exp()
};

/// [`BRIGHT`] fitted by `fit` from 3000 even samples, and from the same
/// samples rotated: the worst relative difference of the two irradiances
/// (the rotated one read at the rotated normal, relative to the first), the
/// first fit, and how far its light is from the true light, degrees.
fn bright_light_fits(fit: &mut dyn FnMut(&[Sample]) -> Option<Sh9>) -> (f32, Sh9, f32) {
    let light = Vec3::new(0.3, 0.8, -0.52).normalize();
    let rot = gleam_core::glam::Quat::from_axis_angle(Vec3::new(1.0, 2.0, -0.5).normalize(), 1.1);
    let dirs = fibonacci_sphere(3000);
    let a = fit(&dirs.iter().map(|&d| sample(d, BRIGHT(d))).collect::<Vec<_>>()).expect("fits");
    let b = fit(&dirs.iter().map(|&d| sample(rot * d, BRIGHT(d))).collect::<Vec<_>>()).expect("fits");
    let mut worst = 0.0f32;
    for n in fibonacci_sphere(200) {
        let (ea, eb) = (a.irradiance(n), b.irradiance(rot * n));
        worst = worst.max(((ea - eb).abs() / ea).max_element());
    }
    println!("rotated samples: worst relative irradiance difference {worst:.2e}");
    let found = gleam_core::scene::light_from_sh(&a).expect("a light");
    let angle = found.direction.dot(light).clamp(-1.0, 1.0).acos().to_degrees();
    println!("light direction off by {angle:.2} degrees");
    (worst, a, angle)
}

/// `fit` of samples of the upper hemisphere only (radiance `1 + y`): its
/// irradiance must be finite and positive everywhere (checked here).
fn half_seen_fit(fit: &mut dyn FnMut(&[Sample]) -> Option<Sh9>) -> Sh9 {
    let s: Vec<_> = fibonacci_sphere(3000).into_iter().filter(|d| d.y > 0.05).map(|d| sample(d, Vec3::splat(1.0 + d.y))).collect();
    let sh = fit(&s).expect("fits");
    for n in fibonacci_sphere(100) {
        let e = sh.irradiance(n);
        assert!(e.is_finite() && e.min_element() > 0.0, "at {n}: {e}");
    }
    sh
}

#[test]
fn voronoi_sh_fit_follows_a_rotation_and_a_bright_light() {
    use gleam_core::scene::ShFitter;
    // The same samples rotated: the fitted irradiance rotates with them, and
    // the light's direction is found.
    let mut fitter = ShFitter::new();
    let (worst, _, angle) = bright_light_fits(&mut |s| fitter.fit(s));
    assert!(worst < 0.02, "{worst}");
    assert!(angle < 1.0, "{angle}");
}

#[test]
fn voronoi_sh_fit_fills_what_no_sample_saw() {
    use gleam_core::scene::ShFitter;
    // The lower hemisphere takes the radiance of the nearest samples (the
    // horizon), as a composed map's fill would.
    let fit = half_seen_fit(&mut |s| ShFitter::new().fit(s));
    // Looking down the irradiance is at least that of a uniform 1.0 horizon.
    assert!(fit.irradiance(-Vec3::Y).x > 0.9 * std::f32::consts::PI, "{}", fit.irradiance(-Vec3::Y));
}

/// Worst relative irradiance difference of `a` from `b` over 200 directions.
fn worst_rel(a: &Sh9, b: &Sh9, rot: gleam_core::glam::Quat) -> f32 {
    let mut worst = 0.0f32;
    for n in fibonacci_sphere(200) {
        let (ea, eb) = (a.irradiance(n), b.irradiance(rot * n));
        worst = worst.max(((ea - eb).abs() / eb).max_element());
    }
    worst
}

#[test]
fn footprint_sh_fit_matches_the_projection() {
    use gleam_core::scene::FootprintFitter;
    let dirs = fibonacci_sphere(4000);
    let mut fitter = FootprintFitter::new();
    // A constant: each sample stands for its footprint (4 pi / 4000 here)
    // and one view's score is uniform, so the weights sum to 4 pi (L00 is
    // exact) and the irradiance is pi c up to the even samples' quadrature:
    // measured 5.1e-6.
    let c = Vec3::new(0.5, 2.0, 4.0);
    let fit = fitter.fit(&dirs.iter().map(|&d| sample(d, c)).collect::<Vec<_>>()).expect("fits");
    let l00 = fit.coeffs[0] / (c * 0.282_095 * 4.0 * std::f32::consts::PI);
    assert!((l00 - Vec3::ONE).abs().max_element() < 1e-5, "L00 / its exact value: {l00}");
    let mut worst = 0.0f32;
    for n in fibonacci_sphere(50) {
        let e = fit.irradiance(n);
        worst = worst.max(((e - c * std::f32::consts::PI).abs() / (c * std::f32::consts::PI)).max_element());
    }
    println!("constant: worst relative irradiance difference {worst:.2e}");
    assert!(worst < 1e-4, "{worst}");
    // A band-limited radiance: as good as the samples' quadrature (measured
    // 9.3e-6).
    let fit = fitter.fit(&dirs.iter().map(|&d| sample(d, band_limited(d))).collect::<Vec<_>>()).expect("fits");
    let worst = worst_rel(&fit, &projection_of(band_limited), gleam_core::glam::Quat::IDENTITY);
    println!("band-limited radiance: worst relative irradiance difference {worst:.2e}");
    assert!(worst < 1e-4, "{worst}");
    // Nothing valid: no fit.
    assert!(fitter.fit(&[]).is_none());
    let bad = Sample { radiance: Vec3::splat(f32::NAN), ..sample(Vec3::Y, Vec3::ONE) };
    assert!(fitter.fit(&[bad]).is_none());
}

#[test]
fn footprint_sh_fit_counts_overlapping_views_once_and_the_reliable_one_more() {
    use gleam_core::scene::FootprintFitter;
    let dirs = fibonacci_sphere(3000);
    let mut fitter = FootprintFitter::new();
    let one: Vec<_> = dirs.iter().map(|&d| sample(d, band_limited(d))).collect();
    let a = fitter.fit(&one).expect("fits");
    // A second view of the same directions, with footprints twice as large:
    // where views overlap no direction counts twice.
    let mut two = one.clone();
    two.extend(one.iter().map(|s| Sample { footprint_sr: s.footprint_sr * 2.0, source: 1, ..*s }));
    let b = fitter.fit(&two).expect("fits");
    let worst = worst_rel(&b, &a, gleam_core::glam::Quat::IDENTITY);
    assert!(worst < 1e-5, "two views of the same light: {worst}");
    // Two views disagree (radiance 1 and 4), the second three times as
    // reliable: each cell's light is their reliability-weighted mean, 3.25.
    let mut mixed: Vec<_> = dirs.iter().map(|&d| sample(d, Vec3::ONE)).collect();
    mixed.extend(dirs.iter().map(|&d| Sample { reliability: 3.0, source: 1, ..sample(d, Vec3::splat(4.0)) }));
    let m = fitter.fit(&mixed).expect("fits");
    let e = m.irradiance(Vec3::X).x / std::f32::consts::PI;
    assert!((e - 3.25).abs() < 3e-3, "{e}");
}

#[test]
fn footprint_sh_fit_shares_overlapping_views_by_their_reliability_at_each_direction() {
    use gleam_core::scene::FootprintFitter;
    // Three views, each seeing all but a cap around its antipode, each with
    // the default score `cos²(dev / 2) = (1 + d·c) / 2` (c towards the
    // camera), which varies across the sphere: the quadrature must not lean
    // towards where the summed score is high, nor lose the caps' light.
    let cams = [Vec3::new(0.3, 0.8, 0.5).normalize(), Vec3::new(-0.9, 0.3, 0.1).normalize(), Vec3::new(0.2, 0.4, -0.9).normalize()];
    let dirs = fibonacci_sphere(3000);
    let views: Vec<Sample> = cams
        .iter()
        .enumerate()
        .flat_map(|(v, &c)| {
            dirs.iter().filter(move |d| d.dot(c) > -0.85).map(move |&d| Sample {
                reliability: 0.5 * (1.0 + d.dot(c)),
                source: v as u32,
                ..sample(d, band_limited(d))
            })
        })
        .collect();
    let fit = FootprintFitter::new().fit(&views).expect("fits");
    let worst = worst_rel(&fit, &projection_of(band_limited), gleam_core::glam::Quat::IDENTITY);
    println!("three views of varying score: worst relative irradiance difference {worst:.2e}");
    assert!(worst < 5e-3, "{worst}"); // measured 2.3e-3
}

#[test]
fn footprint_sh_fit_follows_a_rotation_and_a_bright_light() {
    use gleam_core::scene::FootprintFitter;
    // Each sample keeps its footprint and direction, so turning the samples
    // turns the fit up to rounding (measured 3.2e-6), and the bright light
    // is as good as the even samples' quadrature of it (measured 5.8e-5). A
    // wrong basis or face would move either by far more.
    let mut fitter = FootprintFitter::new();
    let (worst, a, angle) = bright_light_fits(&mut |s| fitter.fit(s));
    assert!(worst < 1e-4, "{worst}");
    assert!(angle < 1.0, "{angle}");
    let err = worst_rel(&a, &projection_of(BRIGHT), gleam_core::glam::Quat::IDENTITY);
    println!("bright light: worst relative irradiance difference from the projection {err:.2e}");
    assert!(err < 1e-3, "{err}");
}

#[test]
fn footprint_sh_fit_fills_what_no_sample_saw() {
    use gleam_core::scene::FootprintFitter;
    // The upper hemisphere only: the cells below take the nearest reached
    // cell's mean (the horizon's), as a composed map's fill would, making up
    // what the samples' weights leave of 4 pi.
    let fit = half_seen_fit(&mut |s| FootprintFitter::new().fit(s));
    let down = fit.irradiance(-Vec3::Y).x;
    assert!(down > 0.9 * std::f32::consts::PI && down < 1.5 * std::f32::consts::PI, "{down}");
    // A constant over the upper hemisphere only: the whole sphere is that
    // constant once filled (L00 exactly). The score density is fitted over
    // the reached cells, which the horizon cuts: the cut cells count as seen
    // where they are not, which tilts the weights by about a percent
    // (measured 8.6e-3; fitted as if the whole sphere were seen, 9.9e-2).
    let c: Vec<_> = fibonacci_sphere(3000).into_iter().filter(|d| d.y > 0.05).map(|d| sample(d, Vec3::splat(2.0))).collect();
    let fit = FootprintFitter::new().fit(&c).expect("fits");
    let l00 = fit.coeffs[0].x / (2.0 * 0.282_095 * 4.0 * std::f32::consts::PI);
    assert!((l00 - 1.0).abs() < 1e-5, "L00 / its exact value: {l00}");
    let mut worst = 0.0f32;
    for n in fibonacci_sphere(50) {
        worst = worst.max((fit.irradiance(n).x / std::f32::consts::PI - 2.0).abs() / 2.0);
    }
    println!("half-seen constant: worst relative irradiance difference {worst:.2e}");
    assert!(worst < 0.015, "{worst}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// Any valid samples, however few, uneven or extreme: the footprint fit
    /// is finite (its density solve falls back or floors, never divides by
    /// zero) and its L00 is not negative (every weight is positive).
    #[test]
    fn footprint_sh_fit_is_finite_for_any_samples(
        raw in proptest::collection::vec(
            ((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), 0.0f32..2.0e4, -6.0f32..1.0, -8.0f32..0.0, 0u32..3),
            1..200,
        ),
    ) {
        use gleam_core::scene::FootprintFitter;
        let samples: Vec<Sample> = raw
            .iter()
            .filter_map(|&((x, y, z), l, r, f, src)| {
                let d = Vec3::new(x, y, z).try_normalize()?;
                Some(Sample { reliability: 10f32.powf(r), footprint_sr: 10f32.powf(f), source: src, ..sample(d, Vec3::new(l, 0.5 * l, 0.1)) })
            })
            .collect();
        if let Some(fit) = FootprintFitter::new().fit(&samples) {
            proptest::prop_assert!(fit.coeffs.iter().all(|c| c.is_finite()), "{:?}", fit);
            proptest::prop_assert!(fit.coeffs[0].min_element() >= 0.0, "{:?}", fit.coeffs[0]);
        } else {
            proptest::prop_assert!(samples.is_empty());
        }
    }
}
