//! Conventions and geometry against closed forms, and property tests.

mod common;

use gleam_core::cubemap::{texel_centre_coords, try_dir_to_face, CubeGeometry, Face};
use gleam_core::geom::*;
use gleam_core::glam::{DVec3, Vec3};
use proptest::prelude::*;
use std::f64::consts::PI;

#[test]
fn equirect_convention_fixed_points() {
    // u = 0.5 + atan2(x, -z) / 2pi, v = acos(y) / pi.
    let (u, v) = dir_to_equirect(Vec3::NEG_Z);
    assert_close!(u, 0.5, 1e-7);
    assert_close!(v, 0.5, 1e-7);
    let (u, _) = dir_to_equirect(Vec3::X);
    assert_close!(u, 0.75, 1e-7);
    let (u, _) = dir_to_equirect(Vec3::NEG_X);
    assert_close!(u, 0.25, 1e-7);
    let (_, v) = dir_to_equirect(Vec3::Y);
    assert_close!(v, 0.0, 1e-7);
    let (_, v) = dir_to_equirect(Vec3::NEG_Y);
    assert_close!(v, 1.0, 1e-7);
}

#[test]
fn equirect_rows_sum_to_four_pi() {
    for (w, h) in [(8, 4), (64, 32), (512, 256)] {
        let total: f64 = (0..h).map(|j| equirect_row_solid_angle(j, w, h) * w as f64).sum();
        assert_close!(total, 4.0 * PI, 1e-9);
    }
}

#[test]
fn cube_solid_angles_sum_to_four_pi() {
    for res in [1, 2, 7, 64, 128] {
        let g = CubeGeometry::new(res);
        let total: f64 = (0..g.len()).map(|k| f64::from(g.solid_angle_of(k))).sum();
        assert_close!(total, 4.0 * PI, 1e-4);
    }
}

#[test]
fn cube_face_orientation_is_opengl() {
    // Face centres point along their axes.
    let expect = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
    for (f, e) in Face::ALL.iter().zip(expect) {
        assert_vec_close!(f.point(0.0, 0.0), e, 0.0);
    }
    // Top-left corner (sc = -1, tc = -1) of each face, per the OpenGL / KTX table.
    let corners = [
        Vec3::new(1.0, 1.0, 1.0),
        Vec3::new(-1.0, 1.0, -1.0),
        Vec3::new(-1.0, 1.0, -1.0),
        Vec3::new(-1.0, -1.0, 1.0),
        Vec3::new(-1.0, 1.0, 1.0),
        Vec3::new(1.0, 1.0, -1.0),
    ];
    for (f, c) in Face::ALL.iter().zip(corners) {
        assert_vec_close!(f.point(-1.0, -1.0), c, 0.0);
    }
}

#[test]
fn texel_centres_map_back_to_their_texel() {
    let res = 9;
    for f in Face::ALL {
        for j in 0..res {
            for i in 0..res {
                let (sc, tc) = texel_centre_coords(i, j, res);
                let d = f.point(sc, tc).normalize();
                let (f2, sc2, tc2) = try_dir_to_face(d).expect("a unit direction has a face");
                assert_eq!(f2, f);
                assert_close!(sc2, sc, 1e-5);
                assert_close!(tc2, tc, 1e-5);
            }
        }
    }
}

#[test]
fn ray_sphere_closed_forms() {
    // Along the axis: hits at distance 5 - 1.
    let h = intersect_sphere(DVec3::new(0.0, 0.0, -5.0), DVec3::Z, DVec3::ZERO, 1.0).expect("hit");
    assert_close!(h.t, 4.0, 1e-12);
    assert_close!(h.normal.z, -1.0, 1e-12);
    // Offset by 0.6: t = 5 - sqrt(1 - 0.36) = 4.2.
    let h = intersect_sphere(DVec3::new(0.6, 0.0, -5.0), DVec3::Z, DVec3::ZERO, 1.0).expect("hit");
    assert_close!(h.t, 4.2, 1e-12);
    // Miss, inside, behind.
    assert!(intersect_sphere(DVec3::new(1.01, 0.0, -5.0), DVec3::Z, DVec3::ZERO, 1.0).is_none());
    assert!(intersect_sphere(DVec3::new(0.0, 0.0, 0.5), DVec3::Z, DVec3::ZERO, 1.0).is_none());
    assert!(intersect_sphere(DVec3::new(0.0, 0.0, 5.0), DVec3::Z, DVec3::ZERO, 1.0).is_none());
}

#[test]
fn ray_sphere_grazing_far_away_is_accurate() {
    // A ray from 1e6 radii away whose offset is 1 - 1e-10: the naive b² - c
    // loses every digit; the stable form keeps the hit on the sphere.
    let offset = 1.0 - 1e-10;
    let o = DVec3::new(offset, 0.0, -1e6);
    let h = intersect_sphere(o, DVec3::Z, DVec3::ZERO, 1.0).expect("grazing hit");
    assert_close!(h.point.length(), 1.0, 1e-9);
    let expect = 1e6 - (1.0 - offset * offset).sqrt();
    assert_close!(h.t, expect, 1e-6);
}

#[test]
fn srgb_round_trip() {
    for k in 0..=255 {
        let v = k as f32 / 255.0;
        assert_close!(linear_to_srgb(srgb_to_linear(v)), v, 1e-5);
    }
}

#[test]
fn fibonacci_points_are_unit_and_balanced() {
    let p = fibonacci_sphere(1000);
    let mean: Vec3 = p.iter().copied().sum::<Vec3>() / 1000.0;
    assert!(mean.length() < 1e-2, "mean {mean:?}");
    for d in p {
        assert_close!(d.length(), 1.0, 1e-5);
    }
}

fn unit() -> impl Strategy<Value = Vec3> {
    (-1.0f32..1.0, 0.0f32..(2.0 * std::f32::consts::PI)).prop_map(|(z, phi)| {
        let r = (1.0 - z * z).max(0.0).sqrt();
        Vec3::new(r * phi.cos(), r * phi.sin(), z)
    })
}

proptest! {
    #[test]
    fn equirect_round_trip(d in unit()) {
        let (u, v) = dir_to_equirect(d);
        prop_assert!((0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v));
        let back = equirect_to_dir(u, v);
        prop_assert!((back - d).length() < 1e-4, "{d:?} -> ({u}, {v}) -> {back:?}");
    }

    #[test]
    fn reflection_law(d in unit(), n in unit()) {
        let r = reflect(d, n);
        // Unit length kept, equal angles with the normal, r - d along n.
        prop_assert!((r.length() - 1.0).abs() < 1e-5);
        prop_assert!((r.dot(n) + d.dot(n)).abs() < 1e-5);
        prop_assert!((r - d).cross(n).length() < 1e-4);
    }

    #[test]
    fn cube_mapping_round_trip(d in unit()) {
        let (f, sc, tc) = try_dir_to_face(d).expect("face");
        let back = f.point(sc, tc).normalize();
        prop_assert!((back - d).length() < 1e-5);
    }

    #[test]
    fn sphere_hits_lie_on_the_sphere(ox in -3.0f64..3.0, oy in -3.0f64..3.0, dir in unit(), r in 0.01f64..2.0) {
        let o = DVec3::new(ox, oy, -10.0);
        if let Some(h) = intersect_sphere(o, dir.as_dvec3().normalize(), DVec3::ZERO, r) {
            prop_assert!((h.point.length() - r).abs() < 1e-9 * (1.0 + r) * 10.0);
            prop_assert!((h.normal.length() - 1.0).abs() < 1e-12);
            prop_assert!(h.t > 0.0);
        }
    }
}
