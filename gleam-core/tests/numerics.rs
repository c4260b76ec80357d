//! Numerical stability on stiff and extreme cases: one named test per case
//! of `docs/numerics.md`. Each checks that the estimator gives finite,
//! bounded results, or a clear error where the input is invalid.

mod common;

use common::sample;
use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::clock::NoClock;
use gleam_core::compose::fast::FastComposer;
use gleam_core::compose::reference::ReferenceComposer;
use gleam_core::compose::{Blend, ComposeError, ComposeParams, Composer, ComposerKind, FillMode};
use gleam_core::cubemap::{CubeGeometry, Cubemap, Face};
use gleam_core::estimate::Estimator;
use gleam_core::geom::{fibonacci_sphere, intersect_sphere};
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::policy::Policy;
use gleam_core::reliability::Reliability;
use gleam_core::sampling::{deviation_floor, sample_view, Sample, SampleOrder, SamplingOptions};
use gleam_core::sphere::EquirectMap;
use gleam_core::store::{Batch, SampleStore, StoreConfig};
use gleam_core::view::{linear_from_srgb8, RgbImage, ViewMeta, ViewMetaJson};
use std::f32::consts::PI;

const P: ComposeParams = ComposeParams { face_res: 16, radius: 2.0, sharpness: 2.0, fill: FillMode::Pyramid, blend: Blend::Linear };

fn composers() -> [(&'static str, Box<dyn Composer>); 2] {
    [("reference", Box::new(ReferenceComposer::default())), ("fast", Box::new(FastComposer::default()))]
}

/// Every texel finite, non-negative and within the inputs' per-channel
/// range (composition is a convex combination of sample radiances).
fn assert_convex(map: &Cubemap, samples: &[Sample], what: &str) {
    let lo = samples.iter().fold(Vec3::splat(f32::INFINITY), |m, s| m.min(s.radiance));
    let hi = samples.iter().fold(Vec3::ZERO, |m, s| m.max(s.radiance));
    for (k, t) in map.texels.iter().enumerate() {
        assert!(t.is_finite() && t.min_element() >= 0.0, "{what}: texel {k} = {t}");
        let slack = hi * 1e-5 + Vec3::splat(1e-30);
        assert!(t.cmpge(lo - slack).all() && t.cmple(hi + slack).all(), "{what}: texel {k} = {t} outside [{lo}, {hi}]");
    }
}

fn view(az: f64, el: f64, dist: f64, w: usize, h: usize, fov: f64, radius: f64) -> ViewMeta {
    ViewMeta::looking_at_probe(w, h, fov, DVec3::ZERO, radius, az, el, dist)
}

fn opts() -> SamplingOptions {
    SamplingOptions {
        budget: usize::MAX,
        order: SampleOrder::Stratified,
        reliability: Reliability::Paper,
        source: 1,
        clip: Default::default(),
        // The default: the extreme inputs go through the deblur too.
        deblur: gleam_core::deblur::DEFAULT_BOXES,
    }
}

// ---- Reliability -------------------------------------------------------

#[test]
fn paper_score_at_the_centre_is_clamped_at_the_deviation_floor() {
    let floor = 0.01;
    for dev in [0.0, -0.0, 1e-30, f32::MIN_POSITIVE, floor * 0.5] {
        let r = Reliability::Paper.score(dev, floor);
        assert!(r.is_finite(), "dev {dev}: {r}");
        assert!((r - 2.0 * PI / floor).abs() <= 1e-3 * r, "dev {dev}: {r}");
    }
    // A floor of zero or NaN cannot reintroduce the singularity.
    for floor in [0.0, f32::NAN, -1.0] {
        assert!(Reliability::Paper.score(0.0, floor).is_finite());
    }
}

#[test]
fn paper_score_at_grazing_incidence_is_small_and_positive() {
    for dev in [PI, PI - 1e-6, 3.0, f32::NAN, f32::INFINITY, 10.0] {
        let r = Reliability::Paper.score(dev, 0.01);
        assert!(r.is_finite() && (2.0 - 1e-4..=2.0 * PI / 3.0 + 1e-3).contains(&r), "dev {dev}: {r}");
    }
    for m in Reliability::ALL {
        for dev in [0.0, PI, f32::NAN] {
            let r = m.score(dev, 0.01);
            assert!(r.is_finite() && r > 0.0, "{m:?} at {dev}: {r}");
        }
    }
}

#[test]
fn centre_and_rim_samples_composed_alone_and_mixed() {
    let floor = 0.004; // a ball 250 px in radius
    let centre = Sample { reliability: Reliability::Paper.score(0.0, floor), ..sample(Vec3::Z, Vec3::new(5.0, 4.0, 3.0)) };
    let rim = Sample { reliability: Reliability::Paper.score(PI, floor), ..sample(-Vec3::Z, Vec3::new(0.1, 0.2, 0.3)) };
    let mut mixed = vec![centre, rim];
    mixed.extend(fibonacci_sphere(200).into_iter().map(|d| sample(d, Vec3::splat(1.0 + d.y))));
    for (name, mut c) in composers() {
        for (what, s) in [("centre alone", vec![centre]), ("rim alone", vec![rim]), ("mixed", mixed.clone())] {
            let out = c.compose(&s, &P, &mut NoClock).expect("composes");
            assert_convex(&out.cubemap, &s, &format!("{name}, {what}"));
        }
    }
}

// ---- Inverse-distance weighting ----------------------------------------

#[test]
fn a_sample_exactly_on_a_texel_centre_is_taken_exactly() {
    let k = Cubemap::filled(16, Vec3::ZERO).index(Face::PosX, 5, 9);
    let d = CubeGeometry::new(16).dirs[k];
    let s = vec![sample(d, Vec3::new(7.0, 0.0, 1e-3)), sample(-d, Vec3::ONE)];
    for (name, mut c) in composers() {
        let out = c.compose(&s, &P, &mut NoClock).expect("composes");
        assert_eq!(out.cubemap.texels[k], Vec3::new(7.0, 0.0, 1e-3), "{name}: d = 0 is an exact hit, no division by zero");
    }
}

#[test]
fn many_coincident_samples_average_by_weight() {
    let d = Vec3::new(0.3, 0.5, 0.8).normalize();
    let s: Vec<Sample> = (0..1000).map(|k| Sample { reliability: 1.0 + (k % 3) as f32, ..sample(d, Vec3::splat(k as f32)) }).collect();
    let (num, den) =
        s.iter().fold((0.0f64, 0.0f64), |(n, w), x| (n + f64::from(x.reliability) * f64::from(x.radiance.x), w + f64::from(x.reliability)));
    let want = (num / den) as f32;
    for (name, mut c) in composers() {
        let out = c.compose(&s, &P, &mut NoClock).expect("composes");
        assert_convex(&out.cubemap, &s, name);
        // Every texel sees the same set at the same distance: the weighted mean.
        let t = out.cubemap.texels[0];
        assert!((t.x - want).abs() <= 1e-4 * want, "{name}: {} vs {want}", t.x);
    }
}

#[test]
fn the_old_first_nearest_fill_depended_on_order_and_the_fix_does_not() {
    use gleam_core::compose::reference::{NearestFill, ReferenceComposer};
    use gleam_core::compose::Composer;
    // Two coincident samples, different radiance: the fill of every texel
    // far from them sees a tie.
    let d = Vec3::new(0.3, 0.5, 0.8).normalize();
    let ab = vec![sample(d, Vec3::splat(1.0)), sample(d, Vec3::splat(3.0))];
    let ba: Vec<Sample> = ab.iter().rev().cloned().collect();
    let far = |c: &mut ReferenceComposer, s: &[Sample]| {
        let out = c.compose(s, &P, &mut NoClock).expect("composes");
        let k = out.reached.iter().position(|r| !r).expect("some texel is filled");
        out.cubemap.texels[k].x
    };
    let mut old = ReferenceComposer::with_fill(NearestFill::FirstNearest);
    let (x, y) = (far(&mut old, &ab), far(&mut old, &ba));
    assert!((x - y).abs() > 1.0, "the old rule took whichever came first: {x} vs {y}");
    let mut now = ReferenceComposer::default();
    let (x, y) = (far(&mut now, &ab), far(&mut now, &ba));
    assert!((x - 2.0).abs() < 1e-5 && (y - 2.0).abs() < 1e-5, "the fix averages the tie: {x}, {y}");
}

#[test]
fn samples_on_cube_edges_seams_and_corners_compose_finitely() {
    let mut dirs = Vec::new();
    for x in [-1.0f32, 0.0, 1.0] {
        for y in [-1.0f32, 0.0, 1.0] {
            for z in [-1.0f32, 0.0, 1.0] {
                if x != 0.0 || y != 0.0 || z != 0.0 {
                    dirs.push(Vec3::new(x, y, z).normalize());
                }
            }
        }
    }
    // Just either side of a seam, too.
    dirs.push(Vec3::new(1.0, 1.0 - 1e-7, 0.2).normalize());
    dirs.push(Vec3::new(1.0 - 1e-7, 1.0, 0.2).normalize());
    let s: Vec<Sample> = dirs.iter().enumerate().map(|(k, d)| sample(*d, Vec3::splat(1.0 + k as f32))).collect();
    for (name, mut c) in composers() {
        for res in [1, 2, 3, 16] {
            let out = c.compose(&s, &ComposeParams { face_res: res, ..P }, &mut NoClock).expect("composes");
            assert_convex(&out.cubemap, &s, &format!("{name} at {res}"));
        }
    }
}

// ---- High dynamic range ------------------------------------------------

#[test]
fn a_sun_in_a_dim_room_keeps_both_ends_of_the_range() {
    // 1e-6 everywhere, 1e5 in a 3 degree sun.
    let sun = Vec3::new(0.4, 0.7, -0.3).normalize();
    let env = EquirectMap::from_fn(256, 128, |d| if d.dot(sun) > 3f32.to_radians().cos() { Vec3::splat(1e5) } else { Vec3::splat(1e-6) });
    let meta = view(0.0, 20.0, 0.4, 320, 240, 60.0, 0.03);
    let cap = capture(&env, &meta, &CaptureOptions { supersample: 2, ..CaptureOptions::default() });
    let (s, _) = sample_view(&cap.image, &meta, &opts()).expect("samples");
    let mut est = Estimator::new(Policy::custom(100_000, 1000, 64), ComposerKind::Fast);
    let e = est.estimate(&s, 0, &mut NoClock).expect("estimates");
    let t = &e.composition.cubemap.texels;
    assert!(t.iter().all(|v| v.is_finite() && v.min_element() >= 0.0));
    let max = t.iter().map(|v| v.max_element()).fold(0.0, f32::max);
    let min = t.iter().map(|v| v.min_element()).fold(f32::INFINITY, f32::min);
    assert!(max > 1e3, "the sun survives: max {max}");
    assert!(min > 0.0 && min < 1e-5, "the dim room survives: min {min}");
    assert!(e.sh.coeffs.iter().all(|c| c.is_finite()));
    let light = e.light.expect("a dominant light");
    assert!(light.direction.angle_between(sun).to_degrees() < 5.0, "light {:?}", light.direction);
}

#[test]
fn nan_infinite_and_negative_pixels_are_counted_and_never_passed_on() {
    let meta = view(0.0, 0.0, 0.4, 64, 48, 60.0, 0.03);
    let mut img = RgbImage::filled(64, 48, Vec3::ONE);
    img.pixels[0] = Vec3::new(f32::NAN, 1.0, 1.0);
    img.pixels[1] = Vec3::new(f32::INFINITY, 1.0, 1.0);
    img.pixels[2] = Vec3::new(-1.0, 1.0, 1.0);
    let centre = 24 * 64 + 32;
    img.pixels[centre] = Vec3::new(f32::NAN, f32::NEG_INFINITY, -0.0);
    // Unsanitised, sampling skips and counts the bad ball pixel.
    let (s, st) = sample_view(&img, &meta, &opts()).expect("samples");
    assert_eq!(st.rejected_bad_value, 1);
    assert!(s.iter().all(|x| x.radiance.is_finite() && x.radiance.min_element() >= 0.0));
    // Sanitised, every bad value is replaced and counted.
    let rep = img.sanitize();
    assert_eq!(rep.total(), 5, "{rep:?}");
    assert!(img.pixels.iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
}

#[test]
fn radiance_beyond_the_bound_is_clamped_and_counted_so_no_sum_overflows() {
    use gleam_core::capture::{capture, CaptureOptions};
    use gleam_core::sphere::EquirectMap;
    use gleam_core::view::MAX_RADIANCE;
    // A valid f32 map of 1.7e38 everywhere: 16 rays a pixel overflowed to
    // infinity in the capture before the bound.
    let mut img = RgbImage::filled(16, 8, Vec3::splat(1.7e38));
    img.pixels[0] = Vec3::new(MAX_RADIANCE, 2.0, MAX_RADIANCE * 1.0001);
    let rep = img.sanitize();
    assert_eq!((rep.too_large, rep.non_finite, rep.negative), (16 * 8 * 3 - 3 + 1, 0, 0), "{rep:?}");
    assert_eq!(img.pixels[0], Vec3::new(MAX_RADIANCE, 2.0, MAX_RADIANCE));
    let env = EquirectMap { width: 16, height: 8, pixels: img.pixels };
    let meta = view(0.0, 0.0, 0.4, 64, 48, 60.0, 0.03);
    let cap = capture(&env, &meta, &CaptureOptions { supersample: 4, ..CaptureOptions::default() });
    assert!(cap.image.pixels.iter().all(|p| p.is_finite()), "the capture stays finite");
    let (s, st) = sample_view(&cap.image, &meta, &opts()).expect("samples");
    assert_eq!(st.rejected_bad_value, 0);
    let out = FastComposer::default().compose(&s, &P, &mut NoClock).expect("composes");
    assert!(out.cubemap.texels.iter().all(|t| t.is_finite()));
}

#[test]
fn an_entirely_clipped_8bit_frame_is_flagged_not_trusted_blindly() {
    let meta = view(0.0, 0.0, 0.4, 64, 48, 60.0, 0.03);
    let img = linear_from_srgb8(64, 48, &vec![[255u8; 3]; 64 * 48], 2.0);
    let (s, st) = sample_view(&img, &meta, &opts()).expect("samples");
    assert!(!s.is_empty());
    assert_eq!(st.clipped, s.len(), "every sample is flagged clipped");
    assert!(
        s.iter().all(|x| x.clipped && (x.radiance - Vec3::splat(0.5)).abs().max_element() < 1e-6),
        "radiance is the lower bound 1/exposure"
    );
    let out = FastComposer::default().compose(&s, &P, &mut NoClock).expect("composes");
    assert_convex(&out.cubemap, &s, "clipped");
}

// ---- Spherical harmonics from partial coverage --------------------------

fn sh_bound(samples: &[Sample]) -> f32 {
    // |c_k| = |∫ L Y_k| <= max L · ∫ |Y_k| <= max L · sqrt(4 pi) (Cauchy-Schwarz, Y_k orthonormal).
    samples.iter().map(|s| s.radiance.max_element()).fold(0.0, f32::max) * (4.0 * PI).sqrt()
}

#[test]
fn sh_from_partial_coverage_is_bounded_and_its_conditioning_reported() {
    let all = fibonacci_sphere(4000);
    type Region = Box<dyn Fn(Vec3) -> bool>;
    let cases: [(&str, Region); 4] = [
        ("whole sphere", Box::new(|_| true)),
        ("one hemisphere", Box::new(|d: Vec3| d.y > 0.0)),
        ("a single viewpoint's cap", Box::new(|d: Vec3| d.z > 0.7)),
        ("a thin band", Box::new(|d: Vec3| d.y.abs() < 0.05)),
    ];
    let mut conds = Vec::new();
    for (name, keep) in cases {
        let s: Vec<Sample> = all.iter().filter(|d| keep(**d)).map(|d| sample(*d, Vec3::new(2.0 + d.x, 1.0, 3.0 * d.y.abs()))).collect();
        let mut est = Estimator::new(Policy::custom(100_000, 1000, 32), ComposerKind::Fast);
        let e = est.estimate(&s, 0, &mut NoClock).expect("estimates");
        let b = sh_bound(&s);
        for c in e.sh.coeffs {
            assert!(c.is_finite() && c.abs().max_element() <= b, "{name}: coefficient {c} over the bound {b}");
        }
        let q = &e.quality;
        println!(
            "{name}: coverage {:.3}, SH conditioning {:?}, least-observed SH energy {:.2e}",
            q.coverage, q.sh_condition, q.sh_min_eigenvalue
        );
        assert!(q.sh_min_eigenvalue.is_finite() && q.sh_min_eigenvalue >= -1e-6);
        conds.push((name, q.sh_condition, q.sh_min_eigenvalue));
    }
    // Full coverage is perfectly conditioned; less coverage, worse.
    assert!(conds[0].1.is_some_and(|c| c < 1.1), "{conds:?}");
    assert!(conds[1].2 < conds[0].2 && conds[3].2 < conds[1].2, "{conds:?}");
}

// ---- Geometry ----------------------------------------------------------

#[test]
fn a_probe_a_few_pixels_wide_still_samples() {
    // Below a pixel (0.3 px in radius, 5 m away): no pixel centre hits it,
    // no samples, and composition says so.
    let tiny = view(0.0, 0.0, 5.0, 64, 48, 60.0, 0.03);
    let img = RgbImage::filled(64, 48, Vec3::ONE);
    let (s, st) = sample_view(&img, &tiny, &opts()).expect("samples");
    assert!(s.is_empty() && st.footprint == 0);
    assert!(deviation_floor(&tiny) == 1.0, "the floor saturates at 1 rad");
    // About 2 px in radius (0.8 m away).
    let meta = view(0.0, 0.0, 0.8, 64, 48, 60.0, 0.03);
    let floor = deviation_floor(&meta);
    assert!(floor.is_finite() && floor > 0.0 && floor <= 1.0, "{floor}");
    let img = RgbImage::filled(64, 48, Vec3::ONE);
    let (s, st) = sample_view(&img, &meta, &opts()).expect("samples");
    assert!(st.footprint >= 1 && st.footprint <= 30, "{st:?}");
    assert!(s.iter().all(|x| x.reliability.is_finite() && x.footprint_sr.is_finite() && x.footprint_sr > 0.0));
}

#[test]
fn a_probe_filling_the_frame_samples_everywhere() {
    // Camera 1.2 radii from the centre: the ball fills the 60 degree view.
    let meta = view(0.0, 0.0, 0.036, 64, 48, 60.0, 0.03);
    let img = RgbImage::filled(64, 48, Vec3::ONE);
    let (s, st) = sample_view(&img, &meta, &opts()).expect("samples");
    assert_eq!(st.footprint, 64 * 48, "every pixel sees the ball");
    assert!(s.iter().all(|x| x.dir.is_finite() && (x.dir.length() - 1.0).abs() < 1e-5 && x.footprint_sr.is_finite()));
}

#[test]
fn a_camera_touching_or_inside_the_probe_is_a_clear_error() {
    let good = view(0.0, 0.0, 0.4, 64, 48, 60.0, 0.03).to_json();
    for d in [0.03, 0.0299, 0.0, 0.01] {
        let mut j: ViewMetaJson = good;
        j.world_from_camera.translation = [0.0, 0.0, d];
        let e = ViewMeta::try_from_json(&j).expect_err("camera on or inside the ball");
        assert!(e.to_string().contains("inside"), "{e}");
    }
    // The intersection itself never divides by zero there.
    assert!(intersect_sphere(DVec3::new(0.0, 0.0, 1.0), DVec3::NEG_Z, DVec3::ZERO, 1.0).is_none());
    assert!(intersect_sphere(DVec3::ZERO, DVec3::Z, DVec3::ZERO, 1.0).is_none());
}

#[test]
fn a_probe_behind_the_camera_gives_no_samples() {
    let mut meta = view(0.0, 0.0, 0.4, 64, 48, 60.0, 0.03);
    // Turn the camera around: rotate 180 degrees about the world Y axis.
    meta.rotation = gleam_core::glam::DMat3::from_rotation_y(std::f64::consts::PI) * meta.rotation;
    let img = RgbImage::filled(64, 48, Vec3::ONE);
    let (s, st) = sample_view(&img, &meta, &opts()).expect("samples");
    assert!(s.is_empty() && st.footprint == 0, "{st:?}");
    assert_eq!(FastComposer::default().compose(&s, &P, &mut NoClock).err(), Some(ComposeError::NoSamples));
}

#[test]
fn grazing_rays_have_no_catastrophic_cancellation() {
    // A ray passing at distance r (1 - eps) from the centre of a unit sphere,
    // from 1e4 away: the true half-chord is sqrt(2 eps - eps^2).
    for eps in [1e-4f64, 1e-8, 1e-12] {
        let o = DVec3::new(0.0, 1.0 - eps, 1e4);
        let h = intersect_sphere(o, DVec3::NEG_Z, DVec3::ZERO, 1.0).expect("hits");
        let want_t = 1e4 - (2.0 * eps - eps * eps).sqrt();
        assert!(((h.t - want_t) / want_t).abs() < 1e-12, "eps {eps}: t {} vs {want_t}", h.t);
        assert!((h.normal.length() - 1.0).abs() < 1e-12);
    }
    // Just outside: a miss, not a NaN.
    assert!(intersect_sphere(DVec3::new(0.0, 1.0 + 1e-12, 1e4), DVec3::NEG_Z, DVec3::ZERO, 1.0).is_none());
}

#[test]
fn a_camera_very_far_away_approaches_the_orthographic_limit() {
    // 1e4 radii away with a narrow lens so the ball is 60 px across: the
    // reflected footprints still tile the sphere (sum to 4 pi within 3 %).
    let r = 0.03f64;
    let dist = 1e4 * r;
    let fov = (2.0 * (r / dist).asin() * 64.0 / 60.0).to_degrees();
    let meta = view(0.0, 0.0, dist, 64, 64, fov, r);
    let img = RgbImage::filled(64, 64, Vec3::ONE);
    let (s, _) = sample_view(&img, &meta, &opts()).expect("samples");
    let total: f64 = s.iter().map(|x| f64::from(x.footprint_sr)).sum();
    assert!((total / (4.0 * std::f64::consts::PI) - 1.0).abs() < 0.03, "footprints sum to {total}");
}

#[test]
fn absurd_intrinsics_and_non_rotations_are_refused_by_name() {
    let good = view(0.0, 0.0, 0.4, 64, 48, 60.0, 0.03).to_json();
    type Edit = Box<dyn Fn(&mut ViewMetaJson)>;
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|j| j.fx = 0.0), "fx"),
        (Box::new(|j| j.fy = -5.0), "fy"),
        (Box::new(|j| j.fx = f64::NAN), "fx"),
        (Box::new(|j| j.cx = f64::INFINITY), "cx"),
        (Box::new(|j| j.width = 0), "width"),
        (Box::new(|j| j.probe.radius = 0.0), "probe.radius"),
        (Box::new(|j| j.world_from_camera.rotation[0] *= 1.1), "rotation"),
        (Box::new(|j| j.world_from_camera.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]), "rotation"),
        (Box::new(|j| j.world_from_camera.rotation = [0.0; 9]), "rotation"),
    ];
    for (edit, field) in cases {
        let mut j = good;
        edit(&mut j);
        let e = ViewMeta::try_from_json(&j).expect_err("refused");
        assert!(e.to_string().contains(field), "expected `{field}` in `{e}`");
    }
}

// ---- Time --------------------------------------------------------------

fn batch(t: i64) -> Batch {
    Batch { source: 1, timestamp_ms: t, samples: vec![Sample { timestamp_ms: t, ..sample(Vec3::Y, Vec3::ONE) }] }
}

#[test]
fn timestamps_at_the_ends_of_their_range_never_overflow() {
    for (t, now) in [(i64::MIN, i64::MAX), (i64::MAX, i64::MIN), (i64::MAX, i64::MAX), (i64::MIN, i64::MIN), (0, i64::MAX), (i64::MAX, 0)] {
        let mut st = SampleStore::new(StoreConfig { max_age_ms: 1000, capacity: 100 });
        let _ = st.handle_batch(batch(t), now);
        st.handle_timeout(now);
        let mut out = Vec::new();
        st.live_samples(now, &mut out);
        let _ = st.poll_timeout();
        let _ = st.oldest_live(now);
        // From the past beyond the age: not live; from the future: live (age 0).
        let age = i128::from(now) - i128::from(t);
        assert_eq!(out.is_empty(), age > 1000, "t {t} now {now} (age {age})");
    }
}

#[test]
fn negative_ages_from_clock_skew_count_as_fresh_and_are_counted() {
    let mut st = SampleStore::new(StoreConfig { max_age_ms: 200, capacity: 100 });
    st.handle_batch(batch(5_000), 1_000).expect("a batch from 4 s in the future is taken");
    assert_eq!(st.stats().future_batches, 1);
    let mut out = Vec::new();
    st.live_samples(1_000, &mut out);
    assert_eq!(out.len(), 1);
    // It ages from its own time: live until 5 200, gone after.
    st.handle_timeout(5_200);
    assert_eq!(st.len(), 1);
    st.handle_timeout(5_201);
    assert_eq!(st.len(), 0);
}

#[test]
fn age_thresholds_of_zero_and_of_hours() {
    let mut zero = SampleStore::new(StoreConfig { max_age_ms: 0, capacity: 100 });
    zero.handle_batch(batch(100), 100).expect("age 0 is live at its own instant");
    assert!(zero.handle_batch(batch(99), 100).is_err(), "1 ms old is stale with a zero age");
    zero.handle_timeout(101);
    assert!(zero.is_empty());
    let hours = 5 * 3_600_000;
    let mut long = SampleStore::new(StoreConfig { max_age_ms: hours, capacity: 100 });
    long.handle_batch(batch(0), hours).expect("exactly at the limit");
    long.handle_timeout(hours);
    assert_eq!(long.len(), 1);
    assert_eq!(long.poll_timeout(), Some(hours + 1));
    assert!(Policy::custom(10, 86_400_000, 8).validate().is_ok());
    assert!(Policy::custom(10, 86_400_001, 8).validate().is_err());
}

// ---- Empty and tiny inputs ------------------------------------------------

#[test]
fn no_samples_is_a_clear_error_and_one_sample_fills_the_sphere() {
    for (name, mut c) in composers() {
        assert_eq!(c.compose(&[], &P, &mut NoClock).err(), Some(ComposeError::NoSamples), "{name}");
        let one = [sample(Vec3::new(0.2, -0.9, 0.1), Vec3::new(0.5, 1.5, 2.5))];
        let out = c.compose(&one, &P, &mut NoClock).expect("composes");
        let want = Vec3::new(0.5, 1.5, 2.5);
        assert!(out.cubemap.texels.iter().all(|t| (*t - want).abs().max_element() <= 1e-6 * 2.5), "{name}: one sample fills everything");
    }
    let mut est = Estimator::new(Policy::custom(10, 100, 1), ComposerKind::Fast);
    let e = est.estimate(&[sample(Vec3::X, Vec3::ONE)], 0, &mut NoClock).expect("one texel a face");
    assert!(e.sh.coeffs.iter().all(|c| c.is_finite()));
}

// ---- Families of inputs (property tests) --------------------------------

mod families {
    use super::*;
    use proptest::prelude::*;

    fn extreme_sample() -> impl Strategy<Value = Sample> {
        (
            (-1f32..1.0, -1f32..1.0, -1f32..1.0).prop_filter("non-zero", |(x, y, z)| x * x + y * y + z * z > 1e-6),
            -6f32..5.0,
            0f32..PI,
            -12f32..0.0,
        )
            .prop_map(|((x, y, z), log_l, dev, log_fp)| Sample {
                reliability: Reliability::Paper.score(dev, 0.004),
                footprint_sr: 10f32.powf(log_fp),
                ..sample(Vec3::new(x, y, z), Vec3::new(1.0, 0.5, 0.25) * 10f32.powf(log_l))
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

        /// Radiance over 11 decades, the paper's reliability over every
        /// deviation, footprints over 12 decades: every texel of both
        /// composers stays finite, non-negative and within the inputs' range.
        #[test]
        fn extreme_mixtures_stay_convex(samples in proptest::collection::vec(extreme_sample(), 1..60), res in 1usize..12) {
            for (name, mut c) in composers() {
                let out = c.compose(&samples, &ComposeParams { face_res: res, radius: 2.0, sharpness: 2.0, fill: FillMode::Pyramid, blend: Blend::Linear }, &mut NoClock).expect("composes");
                assert_convex(&out.cubemap, &samples, name);
            }
        }

        /// Any rotation-and-position of a camera outside the ball gives
        /// finite samples with unit directions and positive footprints.
        #[test]
        fn any_outside_viewpoint_samples_finitely(az in -360f64..360.0, el in -89f64..89.0, dist in 0.031f64..30.0, fov in 5f64..150.0) {
            let meta = view(az, el, dist, 48, 36, fov, 0.03);
            let img = RgbImage::filled(48, 36, Vec3::ONE);
            let (s, _) = sample_view(&img, &meta, &opts()).expect("samples");
            for x in &s {
                prop_assert!((x.dir.length() - 1.0).abs() < 1e-4 && x.reliability.is_finite() && x.footprint_sr.is_finite() && x.footprint_sr > 0.0);
            }
        }
    }
}
