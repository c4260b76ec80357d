//! Test helpers shared by gleam-core's integration tests.
#![allow(dead_code)]

use gleam_core::glam::Vec3;
use gleam_core::sampling::Sample;

/// Asserts `|a - b| <= tol`, printing both values and their difference.
#[macro_export]
macro_rules! assert_close {
    ($a:expr, $b:expr, $tol:expr) => {{
        let (a, b, tol) = (f64::from($a), f64::from($b), f64::from($tol));
        let diff = (a - b).abs();
        assert!(diff <= tol, "assert_close failed: {} = {a}, {} = {b}, |diff| = {diff:e} > {tol:e}", stringify!($a), stringify!($b));
    }};
}

/// Asserts two vectors are within `tol` in every component, printing the difference.
#[macro_export]
macro_rules! assert_vec_close {
    ($a:expr, $b:expr, $tol:expr) => {{
        let (a, b): (gleam_core::glam::Vec3, gleam_core::glam::Vec3) = ($a, $b);
        let diff = (a - b).abs().max_element();
        assert!(
            diff <= $tol,
            "assert_vec_close failed: {} = {a:?}, {} = {b:?}, max |diff| = {diff:e} > {:e}",
            stringify!($a),
            stringify!($b),
            $tol
        );
    }};
}

/// A sample with the given direction (normalised here) and radiance.
pub fn sample(dir: Vec3, radiance: Vec3) -> Sample {
    Sample { dir: dir.normalize(), radiance, reliability: 1.0, footprint_sr: 1e-3, timestamp_ms: 0, source: 0, clipped: false }
}
