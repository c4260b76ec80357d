//! The plain unwrap, on the comparison grid, on an offset grid and binned by
//! footprint.

mod common;

use gleam_core::baseline::{plain_unwrap, plain_unwrap_footprint, plain_unwrap_offset, FootprintError, OffsetError, MAX_FOOTPRINT_RAYS};
use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::geom::dir_to_equirect;
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{RgbImage, ViewMeta};

/// Four views around the ball (azimuths 0, 90, 180 and 270 degrees), close
/// enough that the ball is large in the image.
fn views_of(env: &EquirectMap) -> Vec<(RgbImage, ViewMeta)> {
    [0.0, 90.0, 180.0, 270.0]
        .into_iter()
        .map(|az| {
            let meta = ViewMeta::looking_at_probe(320, 240, 50.0, DVec3::ZERO, 0.03, az, 20.0, 0.25);
            let image = capture(env, &meta, &CaptureOptions::default()).image;
            (image, meta)
        })
        .collect()
}

fn pairs(v: &[(RgbImage, ViewMeta)]) -> Vec<(&RgbImage, &ViewMeta)> {
    v.iter().map(|(i, m)| (i, m)).collect()
}

#[test]
fn plain_unwraps_of_a_constant_environment_are_constant() {
    let c = Vec3::new(0.5, 1.0, 2.0);
    let v = views_of(&EquirectMap::filled(64, 32, c));
    let offset = [0.0, 0.25, 0.5, 0.9].map(|f| (format!("offset {f}"), plain_unwrap_offset(&pairs(&v), 16, f).expect("offset in range")));
    let footprint = [1, 2, 4].map(|n| (format!("{n} rays"), plain_unwrap_footprint(&pairs(&v), 16, n).expect("rays in range")));
    for (what, map) in offset.iter().chain(&footprint) {
        assert_eq!((map.width, map.height), (16, 8), "{what}");
        for p in &map.pixels {
            assert_vec_close!(*p, c, 1e-5);
        }
    }
}

#[test]
fn offset_zero_and_one_ray_a_pixel_are_the_plain_unwrap() {
    let env = EquirectMap::from_fn(128, 64, |d| Vec3::new(d.x.max(0.0), d.y * d.y, 1.0 + d.z));
    let v = views_of(&env);
    let a = plain_unwrap(&pairs(&v), 32);
    assert_eq!(a.pixels, plain_unwrap_offset(&pairs(&v), 32, 0.0).expect("offset in range").pixels);
    assert_eq!(a.pixels, plain_unwrap_footprint(&pairs(&v), 32, 1).expect("rays in range").pixels);
}

/// With radiance equal to `u`, a cell of the offset grid `c` holds the
/// directions with `u W` in `[c - f, c + 1 - f)`, so its mean lies there; the
/// resampling `(1 - f) b[c] + f b[c + 1]` then lies in `[c, c + 1]`, the
/// comparison cell's own range. Taking the wrong neighbour (`c - 1`) would
/// put it in `[c - 1, c]` at `f = 1/2`.
#[test]
fn offset_cells_are_resampled_onto_the_comparison_cells() {
    let env = EquirectMap::from_fn(512, 256, |d| Vec3::splat(dir_to_equirect(d).0));
    let v = views_of(&env);
    let w = 16;
    for offset in [0.5, 0.25] {
        let map = plain_unwrap_offset(&pairs(&v), w, offset).expect("offset in range");
        let mut checked = 0;
        for j in 1..map.height - 1 {
            // Away from the ramp's jump at u = 0 and 1, and from the last
            // cell, whose right neighbour wraps across it.
            for c in 2..w - 2 {
                let x = map.pixels[j * w + c].x * w as f32;
                assert!(
                    x >= c as f32 - 1e-3 && x <= (c + 1) as f32 + 1e-3,
                    "offset {offset}, row {j}, cell {c}: u W = {x}, outside [{c}, {}]",
                    c + 1
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 6 * (w - 4));
    }
}

#[test]
fn offsets_out_of_range_are_refused() {
    let v = views_of(&EquirectMap::filled(16, 8, Vec3::ONE));
    for bad in [-0.1, 1.0, 1.5, f32::NAN] {
        let e = plain_unwrap_offset(&pairs(&v), 16, bad).expect_err("refused");
        assert!(matches!(e, OffsetError::Offset(_)), "{bad}: {e}");
    }
    assert_eq!(plain_unwrap_offset(&pairs(&v), 1, 0.5).expect_err("refused"), OffsetError::Width(1));
}

/// The offset grid's cell 0 spans the seam (`u W` in `[-f, 1 - f)`, modulo
/// `W`): light just left of the seam (`u` in `[1 - 1/(2W), 1)`) lands in it,
/// then half of that cell goes to comparison cell 0. At `f = 1/2` cell 0 of
/// the offset grid is half bright, so comparison cell 0 gets about a quarter
/// of the light; were the seam's pixels kept in the last cell instead, it
/// would get none.
#[test]
fn the_offset_grid_wraps_at_the_seam() {
    let w = 16;
    let env = EquirectMap::from_fn(512, 256, |d| Vec3::splat(if dir_to_equirect(d).0 > 1.0 - 0.5 / w as f32 { 1.0 } else { 0.0 }));
    let v = views_of(&env);
    let map = plain_unwrap_offset(&pairs(&v), w, 0.5).expect("offset in range");
    for j in 2..map.height - 2 {
        let first = map.pixels[j * w].x;
        assert!((0.1..=0.4).contains(&first), "row {j}: comparison cell 0 holds {first}, not about 1/4");
        let second = map.pixels[j * w + 1].x;
        assert!(second < 0.05, "row {j}: comparison cell 1 holds {second}");
    }
}

#[test]
fn footprint_rays_out_of_range_are_refused() {
    let v = views_of(&EquirectMap::filled(16, 8, Vec3::ONE));
    for bad in [0, MAX_FOOTPRINT_RAYS + 1] {
        assert_eq!(plain_unwrap_footprint(&pairs(&v), 16, bad).expect_err("refused"), FootprintError::Rays(bad));
    }
}

/// Light only where `u < 1/2`: the edge is the border between comparison
/// cells 7 and 8 of a row (of 16). A pixel centred just left of it holds
/// light from its footprint's left part only; binned by its centre it goes
/// whole into cell 7, binned by footprint its rays right of the edge take
/// its light into cell 8. So cell 8 is brighter binned by footprint and cell
/// 7 darker; with the rays taken at the pixel's centre alone (were the
/// footprint's rays not traced) both would be equal.
#[test]
fn footprint_binning_spreads_a_pixel_over_the_cells_its_footprint_covers() {
    let w = 16;
    let env = EquirectMap::from_fn(512, 256, |d| Vec3::splat(if dir_to_equirect(d).0 < 0.5 { 1.0 } else { 0.0 }));
    let v = views_of(&env);
    let centre = plain_unwrap(&pairs(&v), w);
    let spread = plain_unwrap_footprint(&pairs(&v), w, 4).expect("rays in range");
    for j in 2..centre.height - 2 {
        let (c7, c8) = (centre.pixels[j * w + 7].x, centre.pixels[j * w + 8].x);
        let (s7, s8) = (spread.pixels[j * w + 7].x, spread.pixels[j * w + 8].x);
        assert!(s8 > c8 + 1e-3, "row {j}: cell 8 holds {s8} binned by footprint, {c8} by centre");
        assert!(s7 < c7 - 1e-3, "row {j}: cell 7 holds {s7} binned by footprint, {c7} by centre");
        // Most of each cell's light stays its own.
        assert!(s7 > 0.5 && s8 < 0.5, "row {j}: cells 7 and 8 hold {s7} and {s8}");
    }
}
