//! Radiance sampling, reliability and synthetic capture.

mod common;

use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::geom::angle_between;
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::reliability::Reliability;
use gleam_core::sampling::{deviation_floor, sample_view, SampleOrder, SamplingError, SamplingOptions};
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{RgbImage, ViewMeta};
use proptest::prelude::*;
use std::f32::consts::PI;

fn view(az: f64, el: f64, dist: f64) -> ViewMeta {
    ViewMeta::looking_at_probe(320, 240, 50.0, DVec3::ZERO, 0.03, az, el, dist)
}

fn opts(budget: usize, order: SampleOrder) -> SamplingOptions {
    SamplingOptions { budget, order, reliability: Reliability::PoseSensitivity, source: 3, clip: Default::default(), deblur: 0.0 }
}

#[test]
fn centre_pixel_reflects_back_at_the_camera() {
    let meta = view(30.0, 20.0, 0.4);
    let img = RgbImage::filled(320, 240, Vec3::ONE);
    let (s, _) = sample_view(&img, &meta, &opts(1, SampleOrder::CentreFirst)).expect("sample");
    assert_eq!(s.len(), 1);
    let to_camera = (meta.translation - meta.probe_center).normalize().as_vec3();
    // The first centre-first sample is within a pixel of the centre: dev < 2 / R_px.
    assert!(angle_between(s[0].dir, to_camera) < 2.0 * deviation_floor(&meta) * 2.0, "{:?} vs {to_camera:?}", s[0].dir);
    assert_close!(s[0].reliability, 1.0, 1e-3);
    assert_eq!(s[0].source, 3);
}

#[test]
fn budget_larger_than_footprint_takes_every_ball_pixel() {
    let meta = view(0.0, 0.0, 0.3);
    let img = RgbImage::filled(320, 240, Vec3::ONE);
    let (all, st) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
    assert_eq!(all.len(), st.footprint);
    assert!(st.footprint > 1000, "footprint {}", st.footprint);
    // The ball's image area is about pi R_px²: R_px = f tan(asin(r / d)).
    let f = meta.intrinsics.fx;
    let rpx = f * (0.03f64 / 0.3).asin().tan();
    let area = std::f64::consts::PI * rpx * rpx;
    assert!((st.footprint as f64 - area).abs() < 0.05 * area, "{} vs {area}", st.footprint);
}

#[test]
fn footprints_tile_the_sphere_in_the_orthographic_limit() {
    // A mirror ball maps a beam of cross-section dA to 4 dA / R²: far away, the
    // footprints of all ball pixels add up to the whole sphere (4 pi) minus the
    // thin cap hidden behind the ball.
    let meta = ViewMeta::looking_at_probe(400, 400, 1.0, DVec3::ZERO, 0.03, 10.0, 10.0, 10.0);
    let img = RgbImage::filled(400, 400, Vec3::ONE);
    let (s, _) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::CentreFirst)).expect("sample");
    let total: f64 = s.iter().map(|x| f64::from(x.footprint_sr)).sum();
    let four_pi = 4.0 * std::f64::consts::PI;
    assert!((total - four_pi).abs() < 0.02 * four_pi, "sum of footprints {total} vs 4 pi");
}

#[test]
fn centre_first_takes_the_most_central_pixels() {
    let meta = view(0.0, 0.0, 0.3);
    let img = RgbImage::filled(320, 240, Vec3::ONE);
    let (s, _) = sample_view(&img, &meta, &opts(200, SampleOrder::CentreFirst)).expect("sample");
    let to_camera = (meta.translation - meta.probe_center).normalize().as_vec3();
    let worst = s.iter().map(|x| angle_between(x.dir, to_camera)).fold(0.0f32, f32::max);
    // 200 of ~3000 pixels: a disc of radius sqrt(200 / pi) px around the centre.
    assert!(worst < 0.6, "the outermost centre-first sample is {worst} rad from the centre");
}

#[test]
fn stratified_budget_spreads_over_the_ball() {
    let meta = view(0.0, 0.0, 0.3);
    let img = RgbImage::filled(320, 240, Vec3::ONE);
    let (s, st) = sample_view(&img, &meta, &opts(200, SampleOrder::Stratified)).expect("sample");
    let to_camera = (meta.translation - meta.probe_center).normalize().as_vec3();
    let worst = s.iter().map(|x| angle_between(x.dir, to_camera)).fold(0.0f32, f32::max);
    assert!(worst > 2.5, "a stratified subset reaches the rim, got {worst}");
    // Thinned samples stand for more solid angle: footprint x (footprint / budget).
    let (all, _) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
    let sum_all: f32 = all.iter().map(|x| x.footprint_sr).sum();
    let sum_sub: f32 = s.iter().map(|x| x.footprint_sr).sum();
    assert!((sum_sub - sum_all).abs() < 0.1 * sum_all, "{sum_sub} vs {sum_all} ({} of {})", s.len(), st.footprint);
}

/// A view's image with a different value in every pixel (and a few bright
/// spikes, which a subset keeps or drops by chance).
fn textured(w: usize, h: usize) -> RgbImage {
    let mut img = RgbImage::filled(w, h, Vec3::ZERO);
    for (k, p) in img.pixels.iter_mut().enumerate() {
        let x = (k as f32 * 0.618_034).fract();
        *p = Vec3::new(0.1 + x, 0.5 + 0.3 * (k % 7) as f32, 1.0 + (k % 13) as f32);
        if k % 997 == 0 {
            *p *= 2e3;
        }
    }
    img
}

#[test]
fn pooled_samples_keep_every_ball_pixels_light() {
    let meta = view(20.0, 15.0, 0.3);
    let img = textured(320, 240);
    let (all, st_all) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
    let (sub, _) = sample_view(&img, &meta, &opts(300, SampleOrder::Stratified)).expect("sample");
    let (pooled, st) = sample_view(&img, &meta, &opts(300, SampleOrder::Pooled)).expect("sample");
    assert_eq!(pooled.len(), 300);
    assert_eq!((st.emitted, st.footprint, st.unpooled), (300, st_all.footprint, 0));
    // Every ball pixel's footprint and light is in exactly one sample: the
    // sums over the pooled samples are those over every pixel.
    let footprint = |s: &[gleam_core::sampling::Sample]| s.iter().map(|x| f64::from(x.footprint_sr)).sum::<f64>();
    let energy = |s: &[gleam_core::sampling::Sample]| {
        s.iter().map(|x| x.radiance.as_dvec3() * f64::from(x.footprint_sr)).fold(DVec3::ZERO, |a, b| a + b)
    };
    let (fa, fp) = (footprint(&all), footprint(&pooled));
    assert!((fp - fa).abs() < 1e-5 * fa, "footprints {fp} vs {fa}");
    let (ea, ep) = (energy(&all), energy(&pooled));
    assert!((ep - ea).abs().max_element() < 1e-4 * ea.max_element(), "energy {ep} vs every pixel's {ea}");
    // Each is a mean of pixels: within the range of the image's values.
    let (lo, hi) = img.pixels.iter().fold((Vec3::splat(f32::MAX), Vec3::ZERO), |(l, h), p| (l.min(*p), h.max(*p)));
    for p in &pooled {
        assert!(p.radiance.cmpge(lo * 0.9999).all() && p.radiance.cmple(hi * 1.0001).all(), "{p:?}");
        assert_close!(p.dir.length(), 1.0, 1e-5);
    }
    // Pools are the pixels nearest each taken one in direction: each pooled
    // direction is near its stratified sample's, and so is its reliability
    // (a mean of its pixels' scores). Measured 0.261 rad and 0.050; pools
    // grown by steps over the image, which near the rim stretch radially
    // on the sphere, gave 0.376 rad and 0.118.
    let worst = sub.iter().zip(&pooled).map(|(a, b)| angle_between(a.dir, b.dir)).fold(0.0f32, f32::max);
    println!("pooled direction at most {worst:.3} rad from the taken pixel's");
    assert!(worst < 0.3, "a pooled direction is {worst} rad from its taken pixel's");
    let (rlo, rhi) = all.iter().fold((f32::MAX, 0.0f32), |(l, h), s| (l.min(s.reliability), h.max(s.reliability)));
    let worst_r = sub.iter().zip(&pooled).map(|(a, b)| (a.reliability - b.reliability).abs()).fold(0.0f32, f32::max);
    println!("pooled reliability at most {worst_r:.3} from the taken pixel's");
    assert!(worst_r < 0.08, "{worst_r}");
    assert!(pooled.iter().all(|p| p.reliability >= rlo * 0.9999 && p.reliability <= rhi * 1.0001));
}

/// A view of a ball in a constant environment: its metadata, the colour
/// and the image.
fn constant_view() -> (ViewMeta, Vec3, RgbImage) {
    let c = Vec3::new(0.25, 1.5, 3.0);
    (view(-40.0, 30.0, 0.35), c, RgbImage::filled(320, 240, c))
}

#[test]
fn pooled_samples_of_a_constant_image_are_that_constant() {
    let (meta, c, img) = constant_view();
    let (s, _) = sample_view(&img, &meta, &opts(100, SampleOrder::Pooled)).expect("sample");
    assert_eq!(s.len(), 100);
    for x in &s {
        assert_vec_close!(x.radiance, c, 1e-5);
        assert!(!x.clipped);
    }
    // Above the footprint every pixel is its own sample, as in the other
    // orders.
    let (a, _) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Pooled)).expect("sample");
    let (b, _) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
    assert_eq!(a, b);
}

#[test]
fn a_pooled_sample_with_a_clipped_pixel_is_clipped() {
    let meta = view(0.0, 0.0, 0.3);
    let mut img = RgbImage::filled(320, 240, Vec3::splat(0.5));
    img.clipped = vec![false; 320 * 240];
    // One clipped pixel in the middle of the ball's image.
    let (i, j) = (160, 120);
    img.clipped[j * 320 + i] = true;
    img.pixels[j * 320 + i] = Vec3::ONE;
    let (s, st) = sample_view(&img, &meta, &opts(50, SampleOrder::Pooled)).expect("sample");
    assert_eq!(s.iter().filter(|x| x.clipped).count(), 1, "the one pool holding the clipped pixel");
    assert_eq!(st.clipped, 1);
}

#[test]
fn a_pooled_small_bright_source_keeps_its_direction_and_score() {
    // One bright pixel in a dim ball, out towards the rim where the score
    // falls fast: its pool's direction is where the pool's light comes
    // from, the bright pixel's (the footprint-weighted mean would be the
    // pool's middle, about half a pool away), and its score the pixel's
    // (the pool's taken pixel is elsewhere in the pool).
    let meta = view(25.0, 10.0, 0.3);
    let j = 125;
    let brightest = |s: &[gleam_core::sampling::Sample]| *s.iter().max_by(|a, b| a.radiance.x.total_cmp(&b.radiance.x)).expect("samples");
    let with_bright = |i: usize| {
        let mut img = RgbImage::filled(320, 240, Vec3::splat(0.01));
        img.pixels[j * 320 + i] = Vec3::splat(1.0e4);
        img
    };
    // The first pixel out along the row whose score is below 0.35.
    let (img, truth) = (160..320)
        .step_by(2)
        .map(|i| {
            let img = with_bright(i);
            let (all, _) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
            let t = brightest(&all);
            (img, t)
        })
        .find(|(_, t)| t.radiance.x > 1.0 && t.reliability < 0.35)
        .expect("a pixel near the rim");
    let (pooled, _) = sample_view(&img, &meta, &opts(40, SampleOrder::Pooled)).expect("sample");
    let hit = brightest(&pooled);
    let pixels_in_pool = hit.footprint_sr / truth.footprint_sr;
    let angle = angle_between(hit.dir, truth.dir);
    println!("bright pixel's pool: about {pixels_in_pool:.0} pixels, its direction {angle:.2e} rad from the pixel's");
    assert!(pixels_in_pool > 20.0, "a pool of {pixels_in_pool} pixels");
    // The dim pixels pull by their share of the luminance, 1e-2 x pool / 1e4.
    assert!(angle < 2e-3, "{angle}");
    let (sub, _) = sample_view(&img, &meta, &opts(40, SampleOrder::Stratified)).expect("sample");
    let taken =
        sub.iter().zip(&pooled).find(|(_, p)| p.radiance == hit.radiance).map(|(s, _)| s.reliability).expect("the pool's taken pixel");
    let rel = (hit.reliability - truth.reliability).abs() / truth.reliability;
    println!("its score {} against the pixel's {} ({rel:.1e} relative); the taken pixel's {taken}", hit.reliability, truth.reliability);
    assert!((taken - truth.reliability).abs() > 0.02, "the test needs a taken pixel of another score: {taken}");
    assert!(rel < 1e-3, "{rel}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn pooling_conserves_the_footprint_for_any_budget(budget in 1usize..4000, az in -180.0f64..180.0, el in -60.0f64..60.0, dist in 0.15f64..1.0) {
        let meta = view(az, el, dist);
        let img = RgbImage::filled(320, 240, Vec3::ONE);
        let (all, _) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
        let (pooled, _) = sample_view(&img, &meta, &opts(budget, SampleOrder::Pooled)).expect("sample");
        prop_assert_eq!(pooled.len(), budget.min(all.len()));
        let fa: f64 = all.iter().map(|x| f64::from(x.footprint_sr)).sum();
        let fp: f64 = pooled.iter().map(|x| f64::from(x.footprint_sr)).sum();
        prop_assert!((fp - fa).abs() <= 1e-5 * fa, "footprints {} vs {}", fp, fa);
    }
}

#[test]
fn size_mismatch_is_an_error() {
    let meta = view(0.0, 0.0, 0.3);
    let img = RgbImage::filled(100, 100, Vec3::ONE);
    let e = sample_view(&img, &meta, &opts(10, SampleOrder::Stratified)).expect_err("mismatch");
    assert_eq!(e, SamplingError::SizeMismatch { image_w: 100, image_h: 100, meta_w: 320, meta_h: 240 });
}

#[test]
fn reliability_models() {
    let floor = 0.01;
    // Paper: 2 pi / dev, clamped at the floor; finite at 0.
    assert_close!(Reliability::Paper.score(0.0, floor), 2.0 * PI / floor, 1e-3);
    assert_close!(Reliability::Paper.score(PI, floor), 2.0, 1e-6);
    assert_close!(Reliability::Paper.score(1.0, floor), 2.0 * PI, 1e-6);
    // Pose sensitivity: cos²(dev / 2).
    assert_close!(Reliability::PoseSensitivity.score(0.0, floor), 1.0, 0.0);
    assert_close!(Reliability::PoseSensitivity.score(PI / 2.0, floor), 0.5, 1e-6);
    assert!(Reliability::PoseSensitivity.score(PI, floor) > 0.0);
    for m in Reliability::ALL {
        for dev in [f32::NAN, f32::INFINITY, -1.0, 0.0, 1.0, 4.0] {
            let r = m.score(dev, floor);
            assert!(r.is_finite() && r > 0.0, "{m:?} at {dev}: {r}");
        }
    }
}

#[test]
fn capture_of_a_constant_environment_is_constant() {
    let env = EquirectMap::filled(64, 32, Vec3::new(0.5, 1.0, 2.0));
    let meta = view(45.0, 30.0, 0.35);
    let c = capture(&env, &meta, &CaptureOptions::default());
    for p in &c.image.pixels {
        assert_vec_close!(*p, Vec3::new(0.5, 1.0, 2.0), 1e-5);
    }
    // 8-bit with exposure 0.4: values round-trip within the 8-bit step; 2.0 * 0.4 < 1, no clipping.
    let c8 = capture(&env, &meta, &CaptureOptions { ldr_exposure: Some(0.4), ..CaptureOptions::default() });
    assert!(c8.image.clipped.is_empty());
    let p = c8.image.pixels[0];
    assert_close!(p.z, 2.0, 2.0 * 0.01);
    // Exposure 1: 2.0 clips at 255 and is marked.
    let c8 = capture(&env, &meta, &CaptureOptions { ldr_exposure: Some(1.0), ..CaptureOptions::default() });
    assert!(c8.image.clipped.iter().all(|&c| c));
}

#[test]
fn captured_ball_sees_the_environment_in_the_reflected_direction() {
    // Bright only where y > 0.5 (the sky). Samples whose direction is well inside
    // the sky must be bright, well outside dark; mixed pixels at the border are
    // averages of both.
    let env = EquirectMap::from_fn(256, 128, |d| if d.y > 0.5 { Vec3::ONE } else { Vec3::ZERO });
    let meta = view(10.0, 15.0, 0.3);
    let c = capture(&env, &meta, &CaptureOptions::default());
    let (s, _) = sample_view(&c.image, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
    let mut checked = 0;
    for x in &s {
        if x.dir.y > 0.6 {
            assert!(x.radiance.x > 0.5, "{:?} -> {:?}", x.dir, x.radiance);
            checked += 1;
        } else if x.dir.y < 0.4 && x.reliability > 0.2 {
            assert!(x.radiance.x < 0.5, "{:?} -> {:?}", x.dir, x.radiance);
            checked += 1;
        }
    }
    assert!(checked > 1000);
}

fn arb_view() -> impl Strategy<Value = ViewMeta> {
    (0.0f64..360.0, -80.0f64..80.0, 0.1f64..3.0, 20.0f64..100.0)
        .prop_map(|(az, el, d, fov)| ViewMeta::looking_at_probe(96, 72, fov, DVec3::new(0.1, 0.2, -0.3), 0.03, az, el, d))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn samples_are_unit_finite_and_reliable(meta in arb_view()) {
        let img = RgbImage::filled(96, 72, Vec3::ONE);
        let (s, st) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::CentreFirst)).expect("sample");
        prop_assert_eq!(s.len(), st.footprint);
        for x in &s {
            prop_assert!((x.dir.length() - 1.0).abs() < 1e-5);
            prop_assert!(x.reliability > 0.0 && x.reliability <= 1.0);
            prop_assert!(x.footprint_sr.is_finite() && x.footprint_sr > 0.0);
        }
    }
}

/// A view of a dark ceiling with one small lamp, as the ball's image holds
/// it: radiance 0.05 everywhere, 500 within `lamp` pixels of `(cx, cy)`.
fn lamp_image(w: usize, h: usize, cx: f32, cy: f32, lamp: f32) -> RgbImage {
    let mut img = RgbImage::filled(w, h, Vec3::splat(0.05));
    for (k, p) in img.pixels.iter_mut().enumerate() {
        let (x, y) = ((k % w) as f32 + 0.5, (k / w) as f32 + 0.5);
        if (x - cx).hypot(y - cy) < lamp {
            *p = Vec3::splat(500.0);
        }
    }
    img
}

#[test]
fn merged_samples_keep_every_pixel_at_an_edge_and_merge_the_flat_rest() {
    let meta = view(0.0, 0.0, 0.3);
    let (cx, cy) = (160.0, 120.0);
    let img = lamp_image(320, 240, cx + 4.0, cy - 3.0, 3.0);
    let (all, st_all) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
    let budget = st_all.footprint / 4;
    let (merged, st) = sample_view(&img, &meta, &opts(budget, SampleOrder::Merged)).expect("sample");
    assert!(merged.len() <= budget && merged.len() > budget / 2, "{} samples for a budget of {budget}", merged.len());
    assert_eq!((st.emitted, st.footprint), (merged.len(), st_all.footprint));
    // Every pixel's footprint and light is in exactly one sample.
    let footprint = |s: &[gleam_core::sampling::Sample]| s.iter().map(|x| f64::from(x.footprint_sr)).sum::<f64>();
    let energy = |s: &[gleam_core::sampling::Sample]| s.iter().map(|x| x.radiance.as_dvec3() * f64::from(x.footprint_sr)).sum::<DVec3>();
    let (fa, fm) = (footprint(&all), footprint(&merged));
    assert!((fm - fa).abs() < 1e-5 * fa, "footprints {fm} vs {fa}");
    let (ea, em) = (energy(&all), energy(&merged));
    assert!((em - ea).abs().max_element() < 1e-4 * ea.max_element(), "energy {em} vs every pixel's {ea}");
    // No sample averages the lamp with the ceiling: the lamp's samples hold
    // exactly its pixels' footprint (its flat inside may merge, its edge
    // may not).
    let lamp_px: Vec<_> = all.iter().filter(|s| s.radiance.x > 1.0).collect();
    assert!(lamp_px.len() >= 20, "{} lamp pixels", lamp_px.len());
    let lamp_fp = |s: &mut dyn Iterator<Item = &gleam_core::sampling::Sample>| s.map(|x| f64::from(x.footprint_sr)).sum::<f64>();
    let (la, lm) = (lamp_fp(&mut lamp_px.iter().copied()), lamp_fp(&mut merged.iter().filter(|s| s.radiance.x > 1.0)));
    assert!((la - lm).abs() < 1e-5 * la, "the lamp's samples hold {lm} sr, its pixels {la}");
    let mixed = merged.iter().filter(|m| m.radiance.x > 0.0501 && m.radiance.x < 499.0).count();
    assert_eq!(mixed, 0, "no sample averages the lamp with the ceiling");
    // So the budget went to the flat ceiling: its samples stand for several
    // pixels each.
    let dark_merged = merged.iter().filter(|m| m.radiance.x < 1.0).count();
    let dark_all = all.len() - lamp_px.len();
    assert!(dark_merged * 3 < dark_all * 2, "{dark_merged} dark samples for {dark_all} dark pixels");
}

#[test]
fn merged_samples_are_deterministic_and_whole_above_the_footprint() {
    let meta = view(30.0, 20.0, 0.35);
    let img = textured(320, 240);
    let (a, _) = sample_view(&img, &meta, &opts(700, SampleOrder::Merged)).expect("sample");
    let (b, _) = sample_view(&img, &meta, &opts(700, SampleOrder::Merged)).expect("sample");
    assert_eq!(a, b);
    assert!(a.len() <= 700);
    assert!(a.iter().all(|s| s.radiance.is_finite() && (s.dir.length() - 1.0).abs() < 1e-5 && s.footprint_sr > 0.0));
    let (all_m, _) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Merged)).expect("sample");
    let (all_s, _) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
    assert_eq!(all_m, all_s, "above the footprint every pixel is its own sample, as in the other orders");
}

#[test]
fn merged_samples_of_a_constant_image_are_that_constant_and_few() {
    let (meta, c, img) = constant_view();
    let (s, st) = sample_view(&img, &meta, &opts(100, SampleOrder::Merged)).expect("sample");
    assert!(!s.is_empty() && s.len() <= 100, "{} samples", s.len());
    assert_eq!(st.emitted, s.len());
    for x in &s {
        assert_vec_close!(x.radiance, c, 1e-5);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Any view and budget: at most `budget` merged samples, unit and
    /// finite, holding every ball pixel's footprint once.
    #[test]
    fn merged_samples_fit_any_budget_and_hold_every_pixel(meta in arb_view(), frac in 0.001f64..1.2, lamp in 0.0f32..12.0) {
        let (w, h) = (meta.intrinsics.width, meta.intrinsics.height);
        let img = if lamp < 1.0 { textured(w, h) } else { lamp_image(w, h, w as f32 / 2.0 + lamp, h as f32 / 2.0, lamp) };
        let (all, st_all) = sample_view(&img, &meta, &opts(usize::MAX, SampleOrder::Stratified)).expect("sample");
        let budget = ((st_all.footprint as f64 * frac) as usize).max(1);
        let (m, st) = sample_view(&img, &meta, &opts(budget, SampleOrder::Merged)).expect("sample");
        prop_assert!(m.len() <= budget, "{} samples for {budget}", m.len());
        prop_assert_eq!(st.emitted, m.len());
        prop_assert!(m.iter().all(|s| s.radiance.is_finite() && (s.dir.length() - 1.0).abs() < 1e-4));
        let fa: f64 = all.iter().map(|x| f64::from(x.footprint_sr)).sum();
        let fm: f64 = m.iter().map(|x| f64::from(x.footprint_sr)).sum();
        // (A sample's footprint is capped at the whole sphere, 4 pi: a tiny
        // ball's pixel footprints may sum to more.)
        let capped = m.iter().any(|x| x.footprint_sr >= 4.0 * PI);
        prop_assert!(fm <= fa * (1.0 + 1e-5) && (capped || (fa - fm).abs() <= 1e-5 * fa.max(1e-12)), "footprints {} vs {}", fm, fa);
    }
}
