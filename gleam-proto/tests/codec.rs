//! The 12-byte sample encoding: precision at the stated bounds, round trips,
//! and corrupted input.

use gleam_core::glam::Vec3;
use gleam_core::sampling::Sample;
use gleam_proto::codec::*;
use proptest::prelude::*;

fn sample(dir: Vec3, radiance: Vec3, reliability: f32, footprint_sr: f32, clipped: bool) -> Sample {
    Sample { dir, radiance, reliability, footprint_sr, timestamp_ms: 7, source: 3, clipped }
}

fn angle_deg(a: Vec3, b: Vec3) -> f32 {
    // atan2 of cross and dot: accurate for tiny angles, unlike acos.
    a.cross(b).length().atan2(a.dot(b)).to_degrees()
}

#[test]
fn direction_error_is_bounded() {
    // A dense Fibonacci set plus the axes and the octahedron's fold lines.
    let mut dirs = gleam_core::geom::fibonacci_sphere(200_000);
    for v in [Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z, Vec3::new(1.0, 1.0, 0.0), Vec3::new(-1.0, 0.0, -1.0)] {
        dirs.push(v.normalize());
    }
    let mut worst = 0f32;
    for d in dirs {
        let (x, y) = oct_encode(d);
        let back = oct_decode(x, y);
        assert!((back.length() - 1.0).abs() < 1e-6, "decoded direction not unit: {back}");
        worst = worst.max(angle_deg(d, back));
    }
    println!("worst octahedral direction error: {worst:.5} deg (stated bound {MAX_DIR_ERROR_DEG})");
    assert!(worst <= MAX_DIR_ERROR_DEG, "worst {worst} deg over the bound {MAX_DIR_ERROR_DEG}");
}

#[test]
fn rgb9e5_matches_the_spec_at_the_extremes() {
    // Exact values the format represents decode exactly.
    for v in [0.0f32, 1.0, 0.5, 65408.0, 2f32.powi(-24), 511.0 * 2f32.powi(-24), 1234.0] {
        let (code, clamped) = rgb9e5_encode(Vec3::splat(v));
        assert!(!clamped);
        let back = rgb9e5_decode(code);
        assert!((back.x - v).abs() <= v * 2f32.powi(-9), "{v} -> {back}");
    }
    // Beyond the range: clamped to the maximum and reported.
    let (code, clamped) = rgb9e5_encode(Vec3::new(1e9, 0.0, 1.0));
    assert!(clamped);
    assert_eq!(rgb9e5_decode(code).x, RGB9E5_MAX);
    // Negative channels cannot be encoded: they become 0 (the encoder of
    // whole samples refuses them before this, see below).
    let (code, _) = rgb9e5_encode(Vec3::new(-1.0, 2.0, 3.0));
    assert_eq!(rgb9e5_decode(code).x, 0.0);
    // Below the smallest step: 0.
    assert_eq!(rgb9e5_decode(rgb9e5_encode(Vec3::splat(1e-9)).0), Vec3::ZERO);
}

#[test]
fn invalid_samples_are_refused_by_index() {
    let good = sample(Vec3::Y, Vec3::ONE, 1.0, 1e-3, false);
    for (i, bad) in [
        sample(Vec3::new(f32::NAN, 0.0, 1.0), Vec3::ONE, 1.0, 1e-3, false),
        sample(Vec3::new(0.0, 2.0, 0.0), Vec3::ONE, 1.0, 1e-3, false),
        sample(Vec3::Y, Vec3::new(-1.0, 0.0, 0.0), 1.0, 1e-3, false),
        sample(Vec3::Y, Vec3::new(f32::INFINITY, 0.0, 0.0), 1.0, 1e-3, false),
        sample(Vec3::Y, Vec3::ONE, 0.0, 1e-3, false),
        sample(Vec3::Y, Vec3::ONE, 1.0, -1.0, false),
    ]
    .into_iter()
    .enumerate()
    {
        let mut out = Vec::new();
        let e = encode_samples(&[good, bad], &mut out).expect_err("invalid sample must be refused");
        assert_eq!(e, SampleCodecError::InvalidSample { index: 1 }, "case {i}");
        assert!(e.to_string().contains("sample 1"), "{e}");
    }
}

#[test]
fn reserved_and_truncated_codes_are_refused() {
    let mut out = Vec::new();
    encode_samples(&[sample(Vec3::Y, Vec3::ONE, 1.0, 1e-3, true)], &mut out).expect("valid");
    assert_eq!(out.len(), SAMPLE_BYTES);
    assert!(matches!(decode_samples(&out[..11], 0, 0), Err(SampleCodecError::Truncated { len: 11 })));
    let mut r = out.clone();
    r[8] = 0;
    r[9] = 0;
    assert!(matches!(decode_samples(&r, 0, 0), Err(SampleCodecError::Reserved { field: "reliability", .. })));
    let mut f = out.clone();
    f[10] = 0;
    f[11] = 0x80; // clipped flag alone, code 0
    assert!(matches!(decode_samples(&f, 0, 0), Err(SampleCodecError::Reserved { field: "footprint", .. })));
}

#[test]
fn extremes_round_trip_within_the_stated_precision() {
    let (rmin, rmax) = reliability_range();
    let (fmin, fmax) = footprint_range();
    let cases = [
        sample(Vec3::X, Vec3::new(RGB9E5_MAX, 1e-3, 0.0), rmin, fmin, false),
        sample(-Vec3::Z, Vec3::new(6e-8, 6e-8, 6e-8), rmax, fmax, true),
        sample(Vec3::new(0.0, -1.0, 0.0), Vec3::new(2e4, 2e4, 1.0), 1.0, 4.0 * std::f32::consts::PI, false),
    ];
    let mut out = Vec::new();
    let rep = encode_samples(&cases, &mut out).expect("valid");
    assert_eq!(rep, EncodeReport::default(), "no value of these is out of range");
    let back = decode_samples(&out, 7, 3).expect("decodes");
    for (a, b) in cases.iter().zip(&back) {
        assert!(angle_deg(a.dir, b.dir) <= MAX_DIR_ERROR_DEG);
        let m = a.radiance.max_element();
        assert!((a.radiance - b.radiance).abs().max_element() <= m * 2f32.powi(-9) + 2f32.powi(-25), "{} vs {}", a.radiance, b.radiance);
        assert!((b.reliability / a.reliability - 1.0).abs() <= 3.4e-4, "{} vs {}", a.reliability, b.reliability);
        assert!((b.footprint_sr / a.footprint_sr - 1.0).abs() <= 6.8e-4, "{} vs {}", a.footprint_sr, b.footprint_sr);
        assert_eq!(a.clipped, b.clipped);
        assert_eq!((b.timestamp_ms, b.source), (7, 3));
    }
    // Out of range: clamped and counted, not lost.
    let mut out = Vec::new();
    let rep = encode_samples(&[sample(Vec3::Y, Vec3::splat(1e6), 1e20, 1e-30, false)], &mut out).expect("valid");
    assert_eq!(rep, EncodeReport { clamped_radiance: 1, clamped_reliability: 1, clamped_footprint: 1 });
}

fn arb_sample() -> impl Strategy<Value = Sample> {
    (
        (-1f32..1.0, -1f32..1.0, -1f32..1.0).prop_filter("non-zero", |(x, y, z)| x * x + y * y + z * z > 1e-4),
        (0f32..2e4, 0f32..2e4, 0f32..2e4),
        -20f32..20.0,
        -30f32..2.0,
        any::<bool>(),
    )
        .prop_map(|((x, y, z), (r, g, b), lr, lf, clipped)| {
            sample(Vec3::new(x, y, z).normalize(), Vec3::new(r, g, b), lr.exp2(), lf.exp2(), clipped)
        })
}

proptest! {
    #[test]
    fn samples_round_trip(samples in proptest::collection::vec(arb_sample(), 0..64)) {
        let mut out = Vec::new();
        let rep = encode_samples(&samples, &mut out).expect("valid samples encode");
        prop_assert_eq!(rep, EncodeReport::default());
        prop_assert_eq!(out.len(), samples.len() * SAMPLE_BYTES);
        let back = decode_samples(&out, 7, 3).expect("decodes");
        prop_assert_eq!(back.len(), samples.len());
        for (a, b) in samples.iter().zip(&back) {
            prop_assert!(angle_deg(a.dir, b.dir) <= MAX_DIR_ERROR_DEG);
            let m = a.radiance.max_element();
            // Half a step of the shared exponent: 2^-9 m, and 2^-9 m / (1 - 2^-10)
            // when the largest channel rounds up to 512 and bumps the exponent
            // (found by this test: 16380.376 beside 8351.999).
            prop_assert!((a.radiance - b.radiance).abs().max_element() <= m * 2f32.powi(-9) / (1.0 - 2f32.powi(-10)) + 2f32.powi(-25));
            prop_assert!((b.reliability / a.reliability - 1.0).abs() <= 3.4e-4);
            prop_assert!((b.footprint_sr / a.footprint_sr - 1.0).abs() <= 6.8e-4);
            prop_assert_eq!(a.clipped, b.clipped);
            prop_assert!(gleam_core::store::sample_is_valid(b));
        }
    }

    #[test]
    fn any_bytes_decode_to_valid_samples_or_an_error(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        match decode_samples(&bytes, 0, 0) {
            Ok(v) => {
                prop_assert_eq!(v.len() * SAMPLE_BYTES, bytes.len());
                for s in &v {
                    prop_assert!(gleam_core::store::sample_is_valid(s), "decoded an invalid sample {:?}", s);
                }
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}

#[test]
fn a_channel_beside_one_that_bumps_the_exponent_stays_within_half_a_step() {
    // The case the round-trip property found: the largest channel rounds up
    // to the next exponent, so the other's step doubles.
    let a = sample(Vec3::new(0.0, 0.0, -1.0), Vec3::new(8351.999, 16380.376, 0.0), 1.0, 1.0, false);
    let mut out = Vec::new();
    encode_samples(&[a], &mut out).expect("encodes");
    let b = decode_samples(&out, 7, 3).expect("decodes")[0];
    let m = a.radiance.max_element();
    let err = (a.radiance - b.radiance).abs().max_element();
    assert!(err > m * 2f32.powi(-9), "the bump case: {err}");
    assert!(err <= m * 2f32.powi(-9) / (1.0 - 2f32.powi(-10)), "{err}");
}
