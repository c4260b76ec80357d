//! The blur of pixel and reconstruction undone (`gleam_core::deblur`),
//! against its closed forms, and through `sample_view`.

mod common;

use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::deblur::{deblur, CEILING, KEEP};
use gleam_core::declip::Region;
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::reliability::Reliability;
use gleam_core::sampling::{sample_view, SampleOrder, SamplingOptions};
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{RgbImage, ViewMeta};
use proptest::prelude::*;

/// An image of `w x h` with pixel `(x, y)` at `f(x, y)` (grey).
fn image(w: usize, h: usize, f: impl Fn(f64, f64) -> f64) -> RgbImage {
    let mut img = RgbImage::filled(w, h, Vec3::ZERO);
    for y in 0..h {
        for x in 0..w {
            img.pixels[y * w + x] = Vec3::splat(f(x as f64, y as f64) as f32);
        }
    }
    img
}

fn whole(img: &RgbImage) -> Region {
    Region::whole(img)
}

#[test]
fn one_box_undoes_a_pixels_box_of_a_quadratic_exactly() {
    // A pixel records the mean of u = a + s²(x² + y²) over its square:
    // u + s²/6 at its centre. One box undone gives u back.
    let (a, s2) = (10.0, 0.01);
    let u = |x: f64, y: f64| a + s2 * ((x - 8.0).powi(2) + (y - 6.0).powi(2));
    let v = image(17, 13, |x, y| u(x, y) + s2 / 6.0);
    let omega = vec![1.0f32; 17 * 13];
    let d = deblur(&v, whole(&v), &omega, 1.0, None);
    for y in 1..12 {
        for x in 1..16 {
            assert_close!(d.get(x, y).x, u(x as f64, y as f64), 2e-5);
        }
    }
    assert_eq!(d.stats.limited, 0);
}

#[test]
fn flat_and_linear_images_are_unchanged() {
    let flat = image(9, 9, |_, _| 3.5);
    let omega: Vec<f32> = (0..81).map(|k| 0.5 + (k % 7) as f32 * 0.1).collect();
    let d = deblur(&flat, whole(&flat), &omega, 2.0, None);
    assert!(d.pixels.iter().all(|p| *p == Vec3::splat(3.5)), "a flat image changed");
    // A ramp: the Laplacian is zero inside (equal footprints).
    let ramp = image(9, 9, |x, y| 5.0 + 0.2 * x - 0.1 * y);
    let d = deblur(&ramp, whole(&ramp), &[1.0; 81], 2.0, None);
    for y in 1..8 {
        for x in 1..8 {
            assert_vec_close!(d.get(x, y), ramp.pixels[y * 9 + x], 2e-6);
        }
    }
}

#[test]
fn an_edge_is_steepened_within_the_keep_bound_and_far_pixels_stay() {
    // Dark 1 | bright 100, along x at 4|5.
    let v = image(10, 5, |x, _| if x < 4.5 { 1.0 } else { 100.0 });
    let d = deblur(&v, whole(&v), &[1.0; 50], 2.0, None);
    let (dark, bright) = (d.get(4, 2).x, d.get(5, 2).x);
    assert!((KEEP - 1e-6..1.0).contains(&dark), "dark edge pixel {dark}");
    assert!(bright > 100.0, "bright edge pixel {bright}");
    // The dark side gives what the bright side takes (equal footprints).
    assert_close!(f64::from(dark) + f64::from(bright), 101.0, 1e-4);
    for x in [0, 1, 2, 3, 6, 7, 8, 9] {
        assert_eq!(d.get(x, 2), v.pixels[2 * 10 + x], "pixel {x} is not next to the edge");
    }
    assert!(d.stats.limited > 0, "the dark side should have hit its bound");
}

#[test]
fn an_8_bit_views_unclipped_pixels_stay_below_its_clip_level() {
    // Clip level 1: a clipped lamp at x >= 6, a bright halo pixel column
    // at x = 5 (0.97) beside a dimmer room (0.5). The halo pixel has a big
    // positive Laplacian from its dim side: deblurred freely it would pass
    // the clip level (checked on the same image without the clipped flags).
    let mut v = image(10, 5, |x, _| {
        if x > 5.5 {
            1.0
        } else if x > 4.5 {
            0.97
        } else {
            0.5
        }
    });
    let free = deblur(&v, whole(&v), &[1.0; 50], 2.0, None);
    v.clipped = (0..50).map(|k| k % 10 >= 6).collect();
    let d = deblur(&v, whole(&v), &[1.0; 50], 2.0, None);
    let light = |img: &[Vec3]| img.iter().map(|p| f64::from(p.x)).sum::<f64>();
    for y in 0..5 {
        assert!(free.get(5, y).x > 1.0, "without clipped pixels the halo passes 1: {}", free.get(5, y).x);
        let h = d.get(5, y).x;
        assert!(h < CEILING && h > 0.97, "row {y}: the halo pixel is {h}, the ceiling {CEILING}");
        for x in 6..10 {
            assert_eq!(d.get(x, y), Vec3::ONE, "a clipped pixel changed");
        }
    }
    assert!(d.stats.capped > 0 && free.stats.capped == 0, "{:?} {:?}", d.stats, free.stats);
    // Light kept all the same.
    assert_close!(light(&d.pixels), light(&v.pixels), 1e-4);
}

#[test]
fn zero_boxes_is_a_copy() {
    let v = image(6, 4, |x, y| 1.0 + x * y);
    let d = deblur(&v, whole(&v), &[1.0; 24], 0.0, None);
    assert_eq!(d.pixels, v.pixels);
    assert_eq!(d.stats.exchanges, 0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// For any image (contrast up to 1e8), footprints (some pixels off the
    /// ball), clipped pixels and strength: the light `Σ v Ω` is kept, no
    /// pixel falls below `KEEP` of its value, and the pixels that take no
    /// part are copied bit for bit.
    #[test]
    fn light_is_kept_and_no_pixel_falls_below_its_bound(
        values in proptest::collection::vec((-4.0f32..4.0, -4.0f32..4.0, -4.0f32..4.0), 48),
        omega in proptest::collection::vec(prop_oneof![Just(0.0f32), 0.01f32..10.0], 48),
        clipped in proptest::collection::vec(proptest::bool::weighted(0.15), 48),
        boxes in 0.0f32..4.0,
        noise in proptest::option::of((0.0f32..10.0, 0.0f32..10.0)),
    ) {
        let (w, h) = (8, 6);
        let mut v = RgbImage::filled(w, h, Vec3::ZERO);
        for (p, &(r, g, b)) in v.pixels.iter_mut().zip(&values) {
            *p = Vec3::new(10f32.powf(r), 10f32.powf(g), 10f32.powf(b));
        }
        v.clipped = clipped.clone();
        let d = deblur(&v, whole(&v), &omega, boxes, noise);
        let light = |px: &[Vec3]| px.iter().zip(&omega).map(|(p, &o)| p.as_dvec3() * f64::from(o)).sum::<DVec3>();
        let (before, after) = (light(&v.pixels), light(&d.pixels));
        for c in 0..3 {
            prop_assert!((before[c] - after[c]).abs() <= 1e-5 * before[c], "channel {c}: light {} became {}", before[c], after[c]);
        }
        for k in 0..w * h {
            let (a, b) = (v.pixels[k], d.pixels[k]);
            if omega[k] == 0.0 || clipped[k] {
                prop_assert_eq!(a, b, "pixel {} takes no part but changed", k);
            } else {
                prop_assert!(b.cmpge(a * (KEEP * (1.0 - 1e-5))).all(), "pixel {k}: {a:?} became {b:?}, below {KEEP} of it");
                prop_assert!(b.is_finite());
            }
        }
    }
}

/// Variance of the pixels of `px` about their mean.
fn variance(px: &[Vec3]) -> f64 {
    let n = px.len() as f64;
    let mean = px.iter().map(|p| f64::from(p.x)).sum::<f64>() / n;
    px.iter().map(|p| (f64::from(p.x) - mean).powi(2)).sum::<f64>() / n
}

#[test]
fn a_known_noise_profile_keeps_noise_from_being_sharpened() {
    // A flat grey of 10 with noise of variance a v + b: without the
    // profile the deblur amplifies it (about (1 + n/6)² in variance);
    // with it, differences the noise can make are left alone.
    let (a, b) = (0.01f32, 0.0001f32);
    let mut rng = gleam_core::rng::Rng::new(7);
    let sigma = (a * 10.0 + b).sqrt();
    let mut v = image(64, 64, |_, _| 10.0);
    for p in &mut v.pixels {
        *p = Vec3::splat((10.0 + f64::from(sigma) * rng.normal()) as f32);
    }
    let omega = vec![1.0f32; 64 * 64];
    let inner = |px: &[Vec3]| -> Vec<Vec3> { (1..63).flat_map(|y| (1..63).map(move |x| (x, y))).map(|(x, y)| px[y * 64 + x]).collect() };
    let before = variance(&inner(&v.pixels));
    let blind = variance(&inner(&deblur(&v, whole(&v), &omega, 2.0, None).pixels));
    let aware = variance(&inner(&deblur(&v, whole(&v), &omega, 2.0, Some((a, b))).pixels));
    assert!(blind > 1.5 * before, "without the profile the noise should grow: {blind} vs {before}");
    assert!(aware < 1.1 * before, "with the profile the noise should stay: {aware} vs {before}");
    // An edge far above the noise is still steepened.
    let edge = image(10, 5, |x, _| if x < 4.5 { 1.0 } else { 100.0 });
    let d = deblur(&edge, whole(&edge), &[1.0; 50], 2.0, Some((a, b)));
    assert!(d.get(4, 2).x < 1.0 && d.get(5, 2).x > 100.0, "{:?} {:?}", d.get(4, 2), d.get(5, 2));
}

fn opts(deblur: f32, order: SampleOrder, budget: usize) -> SamplingOptions {
    SamplingOptions { budget, order, reliability: Reliability::PoseSensitivity, source: 0, clip: Default::default(), deblur }
}

/// A map with a lamp: a bright cap round +Y over a dim room.
fn lamp_map() -> EquirectMap {
    EquirectMap::from_fn(256, 128, |d| if d.y > 0.9 { Vec3::splat(50.0) } else { Vec3::new(0.2, 0.25, 0.3) })
}

#[test]
fn sampling_takes_the_deblurred_values_and_keeps_the_views_light() {
    let meta = ViewMeta::looking_at_probe(320, 240, 50.0, DVec3::ZERO, 0.03, 20.0, 30.0, 0.3);
    let cap = capture(&lamp_map(), &meta, &CaptureOptions::default());
    let (plain, st0) = sample_view(&cap.image, &meta, &opts(0.0, SampleOrder::Stratified, usize::MAX)).expect("sample");
    let (sharp, st2) = sample_view(&cap.image, &meta, &opts(2.0, SampleOrder::Stratified, usize::MAX)).expect("sample");
    assert_eq!(plain.len(), sharp.len());
    assert_eq!(st0.deblur.exchanges, 0);
    assert!(st2.deblur.exchanges > plain.len(), "{:?}", st2.deblur);
    let light = |s: &[gleam_core::sampling::Sample]| s.iter().map(|x| x.radiance.as_dvec3() * f64::from(x.footprint_sr)).sum::<DVec3>();
    let (l0, l2) = (light(&plain), light(&sharp));
    assert!((l0 - l2).abs().max_element() <= 1e-5 * l0.max_element(), "light {l0:?} became {l2:?}");
    // Same pixels, same order: only the lamp's edge changes.
    let changed = plain.iter().zip(&sharp).filter(|(a, b)| a.radiance != b.radiance).count();
    assert!(changed > 0 && changed < plain.len() / 4, "{changed} of {} samples changed", plain.len());
    assert!(plain.iter().zip(&sharp).all(|(a, b)| a.dir == b.dir && a.footprint_sr == b.footprint_sr));
}

#[test]
fn clipped_pixels_keep_their_recovered_values() {
    let meta = ViewMeta::looking_at_probe(320, 240, 50.0, DVec3::ZERO, 0.03, 20.0, 30.0, 0.3);
    let cap = capture(&lamp_map(), &meta, &CaptureOptions { ldr_exposure: Some(0.5), ..CaptureOptions::default() });
    assert!(cap.image.clipped.iter().any(|&c| c), "the lamp should clip");
    let (a, _) = sample_view(&cap.image, &meta, &opts(0.0, SampleOrder::Stratified, usize::MAX)).expect("sample");
    let (b, st) = sample_view(&cap.image, &meta, &opts(2.0, SampleOrder::Stratified, usize::MAX)).expect("sample");
    assert!(st.deblur.exchanges > 0);
    let clipped: Vec<_> = a.iter().zip(&b).filter(|(x, _)| x.clipped).collect();
    assert!(!clipped.is_empty());
    for (x, y) in clipped {
        assert!(y.clipped);
        assert_eq!(x.radiance, y.radiance, "a clipped sample's value changed");
    }
}

#[test]
fn a_noisy_capture_says_its_noise_and_sampling_heeds_it() {
    let meta = ViewMeta::looking_at_probe(320, 240, 50.0, DVec3::ZERO, 0.03, 20.0, 30.0, 0.3);
    let noise = gleam_core::capture::Noise { shot: 0.01, read: 0.005 };
    let cap = capture(&lamp_map(), &meta, &CaptureOptions { noise: Some(noise), ..CaptureOptions::default() });
    let n = cap.meta.noise.expect("the capture writes its noise profile");
    assert_eq!((n.shot, n.read), (f64::from(noise.shot), f64::from(noise.read)));
    let o = opts(2.0, SampleOrder::Stratified, usize::MAX);
    let (aware, _) = sample_view(&cap.image, &cap.meta, &o).expect("sample");
    let (blind, _) = sample_view(&cap.image, &ViewMeta { noise: None, ..cap.meta }, &o).expect("sample");
    let (raw, _) = sample_view(&cap.image, &cap.meta, &opts(0.0, SampleOrder::Stratified, usize::MAX)).expect("sample");
    // Sharpening noise moves the room's samples away from what was
    // recorded; the profile keeps most of them where they were. The median
    // relative move over the room (the lamp's edge moves in both).
    let median_move = |s: &[gleam_core::sampling::Sample]| {
        let mut m: Vec<f32> = s
            .iter()
            .zip(&raw)
            .filter(|(_, r)| r.radiance.x < 1.0)
            .map(|(a, r)| (a.radiance.x - r.radiance.x).abs() / r.radiance.x.max(1e-6))
            .collect();
        m.sort_by(f32::total_cmp);
        m[m.len() / 2]
    };
    let (a, b) = (median_move(&aware), median_move(&blind));
    assert!(b > 0.02 && a < 0.2 * b, "median relative move of the room: aware {a}, blind {b}");
}
