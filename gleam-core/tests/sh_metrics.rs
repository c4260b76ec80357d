//! Spherical harmonics, the dominant light and the ground-truth metrics
//! against closed forms.

mod common;

use gleam_core::cubemap::{CubeGeometry, Cubemap};
use gleam_core::geom::{angle_between, fibonacci_sphere};
use gleam_core::glam::{Mat3, Vec3};
use gleam_core::light::dominant_light;
use gleam_core::metrics::GroundTruth;
use gleam_core::sh::{basis, Sh9};
use gleam_core::sphere::{CubeView, EquirectMap, SphereMap};
use std::f32::consts::PI;

#[test]
fn constant_radiance_gives_pi_irradiance() {
    let map = EquirectMap::filled(128, 64, Vec3::ONE);
    let sh = Sh9::project(&map);
    for n in fibonacci_sphere(200) {
        assert_vec_close!(sh.irradiance(n), Vec3::splat(PI), 1e-3);
    }
}

#[test]
fn basis_is_orthonormal() {
    let map = EquirectMap::filled(256, 128, Vec3::ZERO);
    for a in 0..9 {
        for b in 0..9 {
            let mut acc = 0.0f64;
            map.for_each_texel(&mut |d, o, _| {
                let y = basis(d);
                acc += f64::from(y[a]) * f64::from(y[b]) * f64::from(o);
            });
            let want = if a == b { 1.0 } else { 0.0 };
            assert_close!(acc, want, 2e-3);
        }
    }
}

/// Brute-force irradiance: sum over texels of L(w) max(0, n . w) Omega.
fn brute_irradiance(map: &dyn SphereMap, n: Vec3) -> Vec3 {
    let mut e = Vec3::ZERO;
    map.for_each_texel(&mut |d, o, c| e += c * (n.dot(d).max(0.0) * o));
    e
}

#[test]
fn rh_irradiance_matches_brute_force_for_low_frequency_light() {
    // L = 1 + 0.8 y + 0.3 x z lies in bands 0..2, where the order-2 SH
    // irradiance is exact (the clamped cosine's band-2 factor is pi / 4).
    let map = EquirectMap::from_fn(256, 128, |d| Vec3::splat(1.0 + 0.8 * d.y + 0.3 * d.x * d.z));
    let sh = Sh9::project(&map);
    for n in fibonacci_sphere(50) {
        let b = brute_irradiance(&map, n);
        let e = sh.irradiance(n);
        assert!((e - b).abs().max_element() < 2e-3 * b.max_element(), "n {n:?}: SH {e:?} vs brute {b:?}");
    }
}

#[test]
fn rh_constants_agree_with_the_band_form() {
    // E(n) = sum_l A_l sum_m L_lm Y_lm(n), A = (pi, 2pi/3, pi/4), written independently.
    let map = EquirectMap::from_fn(128, 64, |d| Vec3::new(0.2 + d.x.max(0.0), 0.5 + 0.5 * d.y, (3.0 * d.z).exp()));
    let sh = Sh9::project(&map);
    let a = [PI, 2.0 * PI / 3.0, 2.0 * PI / 3.0, 2.0 * PI / 3.0, PI / 4.0, PI / 4.0, PI / 4.0, PI / 4.0, PI / 4.0];
    for n in fibonacci_sphere(40) {
        let y = basis(n);
        let band: Vec3 = (0..9).map(|k| sh.coeffs[k] * (a[k] * y[k])).sum();
        let e = sh.irradiance(n);
        assert!((e - band).abs().max_element() < 1e-4 * (1.0 + band.max_element()), "{e:?} vs {band:?}");
    }
}

#[test]
fn rotating_the_environment_rotates_the_irradiance() {
    let rot = Mat3::from_axis_angle(Vec3::new(0.3, 1.0, -0.2).normalize(), 1.1);
    let f = |d: Vec3| Vec3::splat(1.0 + (4.0 * (d.dot(Vec3::new(0.0, 0.6, 0.8)) - 1.0)).exp() * 5.0);
    let map = EquirectMap::from_fn(256, 128, f);
    let rotated = EquirectMap::from_fn(256, 128, |d| f(rot.transpose() * d));
    let (a, b) = (Sh9::project(&map), Sh9::project(&rotated));
    for n in fibonacci_sphere(60) {
        let ea = a.irradiance(n);
        let eb = b.irradiance(rot * n);
        assert!((ea - eb).abs().max_element() < 5e-3 * ea.max_element(), "{ea:?} vs {eb:?}");
    }
}

#[test]
fn cubemap_and_equirect_projections_agree() {
    let f = |d: Vec3| Vec3::new(1.0 + d.x, 2.0 - d.y * d.z, 0.5 + d.z * d.z);
    let geo = CubeGeometry::new(64);
    let cube = Cubemap { res: 64, texels: geo.dirs.iter().map(|&d| f(d)).collect() };
    let a = Sh9::project(&CubeView { map: &cube, geometry: &geo });
    let b = Sh9::project(&EquirectMap::from_fn(512, 256, f));
    for k in 0..9 {
        assert_vec_close!(a.coeffs[k], b.coeffs[k], 2e-3);
    }
}

#[test]
fn dominant_light_of_a_spot() {
    let a = Vec3::new(0.5, 0.6, -0.62).normalize();
    let map = EquirectMap::from_fn(256, 128, |d| if angle_between(d, a) < 0.05 { Vec3::new(100.0, 80.0, 60.0) } else { Vec3::splat(0.2) });
    let l = dominant_light(&map).expect("light");
    assert!(angle_between(l.direction, a) < 0.02, "{:?}", l.direction);
    // Intensity: luminance x cone solid angle 2 pi (1 - cos 0.05).
    let y = 0.2126 * 100.0 + 0.7152 * 80.0 + 0.0722 * 60.0;
    let want = y * 2.0 * PI * (1.0 - 0.05f32.cos());
    assert!((l.intensity - want).abs() < 0.15 * want, "{} vs {want}", l.intensity);
    assert!(l.contrast > 100.0);
    assert!(dominant_light(&EquirectMap::filled(8, 4, Vec3::ZERO)).is_none());
}

fn spot_map(a: Vec3) -> EquirectMap {
    EquirectMap::from_fn(256, 128, |d| Vec3::splat(0.1) + Vec3::splat(50.0) * (20.0 * (d.dot(a) - 1.0)).exp())
}

#[test]
fn metrics_of_the_truth_are_zero() {
    let m = spot_map(Vec3::Y);
    let t = GroundTruth::new(m.clone(), 64).expect("truth");
    let e = t.evaluate_reduced(&t.reduced);
    assert_close!(e.rmse_rel, 0.0, 1e-6);
    assert_close!(e.log_rmse, 0.0, 1e-6);
    assert_close!(e.light_angle_deg, 0.0, 1e-3);
    // The SH of the full map and of the reduced map differ only by the reduction.
    assert!(e.sh_max_rel < 0.02, "{}", e.sh_max_rel);
}

#[test]
fn metrics_of_a_doubled_map() {
    let m = spot_map(Vec3::new(1.0, 1.0, 0.0).normalize());
    let t = GroundTruth::new(m.clone(), 64).expect("truth");
    let doubled = EquirectMap { pixels: t.reduced.pixels.iter().map(|&c| c * 2.0).collect(), ..t.reduced.clone() };
    let sh2 = Sh9 { coeffs: t.sh.coeffs.map(|c| c * 2.0) };
    let e = t.evaluate_parts(&doubled, &sh2, t.light);
    // RMSE of (2T - T) over mean(T) is rms(T) / mean(T) >= 1; log error is ln 2 up to eps.
    let rms = (t.reduced.pixels.iter().map(|c| c.length_squared() / 3.0).sum::<f32>() / t.reduced.pixels.len() as f32).sqrt();
    assert!(e.rmse_rel >= 1.0, "{}", e.rmse_rel);
    assert!(e.rmse_rel < 2.0 * rms / t.reduced.mean().x + 1.0);
    assert_close!(e.log_rmse, 2f32.ln(), 0.01);
    // |2 T_sh - T_sh| / T_irr = |T_sh| / T_irr, computed here by brute force
    // over the reduced map (1 where the order-2 SH is exact, more where it rings).
    let dirs = fibonacci_sphere(2000);
    let lum = |c: Vec3| 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
    let irr: Vec<f32> = dirs.iter().map(|&n| lum(brute_irradiance(&t.reduced, n))).collect();
    let floor = 1e-3 * irr.iter().sum::<f32>() / irr.len() as f32;
    let want = dirs.iter().zip(&irr).map(|(&n, &i)| lum(t.sh.irradiance(n)).abs() / i.max(floor)).fold(0.0f32, f32::max);
    assert_close!(e.sh_max_rel, want, 1e-3 * want);
    assert!(want >= 1.0);
}

#[test]
fn light_angle_between_two_spots() {
    let a = Vec3::new(0.0, 0.5, -1.0).normalize();
    let b = Vec3::new(0.6, 0.5, -1.0).normalize();
    let t = GroundTruth::new(spot_map(a), 64).expect("truth");
    let geo = CubeGeometry::new(64);
    let mb = spot_map(b);
    let est = Cubemap { res: 64, texels: geo.dirs.iter().map(|&d| mb.sample(d)).collect() };
    let e = t.evaluate_cubemap(&est);
    assert_close!(e.light_angle_deg, angle_between(a, b).to_degrees(), 1.5);
}

#[test]
fn ground_truth_rejects_bad_maps() {
    assert!(GroundTruth::new(EquirectMap::filled(100, 50, Vec3::ONE), 64).is_err());
    assert!(GroundTruth::new(EquirectMap::filled(128, 32, Vec3::ONE), 64).is_err());
    assert!(GroundTruth::new(EquirectMap::filled(128, 64, Vec3::ZERO), 64).is_err());
}

#[test]
fn evaluating_an_estimate_gives_the_figures_of_evaluating_its_cubemap() {
    use gleam_core::clock::NoClock;
    use gleam_core::compose::ComposerKind;
    use gleam_core::estimate::Estimator;
    use gleam_core::policy::Policy;
    use gleam_core::sampling::Sample;
    let a = Vec3::new(0.3, 0.8, -0.5).normalize();
    let m = spot_map(a);
    let t = GroundTruth::new(m.clone(), 64).expect("truth");
    // An estimate from samples of the map itself, in every direction.
    let samples: Vec<Sample> = fibonacci_sphere(3000)
        .into_iter()
        .map(|d| Sample {
            dir: d,
            radiance: m.sample(d),
            reliability: 1.0,
            footprint_sr: 4.0 * PI / 3000.0,
            timestamp_ms: 0,
            source: 0,
            clipped: false,
        })
        .collect();
    let est = Estimator::new(Policy::custom(3000, 200, 32), ComposerKind::Fast).estimate(&samples, 0, &mut NoClock).expect("estimate");
    let (x, y) = (t.evaluate_estimate(&est), t.evaluate_cubemap(&est.composition.cubemap));
    assert_eq!(x, y, "the estimate's own SH and light are the ones evaluate_cubemap projects");
    // And the cubemap resampling by the direction table matches resampling by from_fn.
    let by_fn =
        EquirectMap::from_fn(m.width, m.height, |d| est.composition.cubemap.sample_nearest(d)).area_average(64, 32).expect("divides");
    let e = t.evaluate_reduced(&by_fn);
    // Grouped by texel, the sums only change order: equal to f32 rounding.
    assert_close!(e.log_rmse, x.log_rmse, 1e-5 * x.log_rmse.max(1e-3));
    assert_close!(e.rmse_rel, x.rmse_rel, 1e-5 * x.rmse_rel.max(1e-3));
    // A second resolution gets its own table, and the first is reused.
    let est16 = Estimator::new(Policy::custom(3000, 200, 16), ComposerKind::Fast).estimate(&samples, 0, &mut NoClock).expect("estimate");
    let by_fn16 =
        EquirectMap::from_fn(m.width, m.height, |d| est16.composition.cubemap.sample_nearest(d)).area_average(64, 32).expect("divides");
    assert_close!(t.evaluate_estimate(&est16).log_rmse, t.evaluate_reduced(&by_fn16).log_rmse, 1e-5);
    assert_eq!(t.evaluate_estimate(&est), x, "the cached table gives the same figures again");
}

/// A cubemap of `res` with a smooth part, a tiny very bright spot and
/// texel-to-texel noise (a dynamic range of about 1e5, as real maps have).
fn rough_cube(res: usize, seed: u32) -> (CubeGeometry, Cubemap) {
    let geo = CubeGeometry::new(res);
    let spot = Vec3::new(0.3, 0.8, -0.5).normalize();
    let texels = geo
        .dirs
        .iter()
        .enumerate()
        .map(|(k, &d)| {
            let h = (k as u32).wrapping_mul(2_654_435_761).wrapping_add(seed.wrapping_mul(40_503)) >> 8;
            let noise = (h % 1000) as f32 / 1000.0;
            Vec3::new(0.2 + d.x.abs(), 0.5 * noise, 1.0 - d.y) + Vec3::splat(2e4) * (4000.0 * (d.dot(spot) - 1.0)).exp()
        })
        .collect();
    (geo, Cubemap { res, texels })
}

#[test]
fn cube_projection_matches_the_plain_projection() {
    // Resolutions with and without a remainder of four-texel columns.
    for (res, seed) in [(1, 1), (2, 2), (3, 3), (5, 4), (33, 5), (64, 6), (128, 7)] {
        let (geo, cube) = rough_cube(res, seed);
        let view = CubeView { map: &cube, geometry: &geo };
        let (plain, fast) = (Sh9::project(&view), Sh9::project_cube(&view));
        // Scale: the sum of |L| Omega over the map, which bounds every
        // coefficient's terms.
        let scale: f32 = cube.texels.iter().enumerate().map(|(k, t)| (t.x + t.y + t.z) * geo.solid_angle_of(k)).sum();
        for k in 0..9 {
            let d = (plain.coeffs[k] - fast.coeffs[k]).abs().max_element();
            assert!(
                d <= 1e-5 * scale,
                "res {res} coefficient {k}: {:?} vs {:?} (difference {d}, scale {scale})",
                plain.coeffs[k],
                fast.coeffs[k]
            );
        }
    }
}

#[test]
fn cube_light_matches_the_plain_light() {
    for (res, seed) in [(1, 1), (3, 3), (33, 5), (128, 7)] {
        let (geo, cube) = rough_cube(res, seed);
        let view = CubeView { map: &cube, geometry: &geo };
        assert_eq!(dominant_light(&view), gleam_core::light::dominant_light_cube(&view), "res {res}");
    }
    let geo = CubeGeometry::new(8);
    let black = Cubemap::filled(8, Vec3::ZERO);
    assert_eq!(gleam_core::light::dominant_light_cube(&CubeView { map: &black, geometry: &geo }), None);
}
