//! Detail where one view saw, the average where views overlap
//! (`compose::detail`, `Policy::detail_radius`): the formula written again
//! from the module's docs, closed forms, and the estimator's use of it.

mod common;

use common::sample;
use gleam_core::clock::NoClock;
use gleam_core::compose::detail::{compose_detailed, irradiance_ratio, BLEND_BLOCK, RATIO_BOUND};
use gleam_core::compose::fast::FastComposer;
use gleam_core::compose::{Blend, ComposeParams, Composer, ComposerKind, FillMode};
use gleam_core::cubemap::CubeGeometry;
use gleam_core::estimate::Estimator;
use gleam_core::geom::fibonacci_sphere;
use gleam_core::glam::Vec3;
use gleam_core::policy::{Policy, PolicyError};
use gleam_core::sampling::Sample;
use gleam_core::sh::Sh9;
use gleam_core::sphere::CubeView;

const RES: usize = 24;

fn params() -> ComposeParams {
    ComposeParams { face_res: RES, radius: 2.0, sharpness: 2.0, fill: FillMode::Geometric, blend: Blend::Linear }
}

/// A sky brighter towards +Y with one bright spot, sampled along `dirs`, all
/// from `source`.
fn samples(dirs: &[Vec3], source: u32) -> Vec<Sample> {
    dirs.iter()
        .map(|&d| {
            let spot = if d.dot(Vec3::new(0.6, 0.64, 0.48)) > 0.97 { 40.0 } else { 0.0 };
            let l = 0.2 + 0.8 * (0.5 + 0.5 * d.y) + spot;
            Sample { source, ..sample(d, Vec3::new(l, 0.9 * l, 0.7 * l)) }
        })
        .collect()
}

#[test]
fn the_ratio_is_bounded_and_one_where_it_has_no_meaning() {
    let r = irradiance_ratio(Vec3::new(2.0, 1.0, 100.0), Vec3::new(1.0, 2.0, 1.0));
    assert_eq!(r, Vec3::new(2.0, 0.5, RATIO_BOUND));
    assert_eq!(irradiance_ratio(Vec3::new(1.0, 1.0, 1.0), Vec3::new(1000.0, 1.0, 1.0)).x, 1.0 / RATIO_BOUND);
    for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        assert_eq!(irradiance_ratio(Vec3::splat(bad), Vec3::ONE), Vec3::ONE, "dense {bad}");
        assert_eq!(irradiance_ratio(Vec3::ONE, Vec3::splat(bad)), Vec3::ONE, "mixed {bad}");
    }
}

/// The module's rule, written again from its docs with the composer's
/// public parts: dense and detail maps, the per-source reach counts, the
/// mix, the ratio of SH irradiance.
fn by_the_rule(s: &[Sample], p: &ComposeParams, detail: f32) -> Vec<Vec3> {
    let mut c = FastComposer::default();
    let dense = c.compose(s, p, &mut NoClock).expect("dense");
    let fine = c.compose(s, &ComposeParams { radius: detail, ..*p }, &mut NoClock).expect("detail");
    let mut count = vec![0; dense.reached.len()];
    let mut sources: Vec<u32> = s.iter().map(|x| x.source).collect();
    sources.sort_unstable();
    sources.dedup();
    for src in sources {
        let own: Vec<Sample> = s.iter().filter(|x| x.source == src).copied().collect();
        let one = c.compose(&own, p, &mut NoClock).expect("one source");
        for (n, r) in count.iter_mut().zip(&one.reached) {
            *n += usize::from(*r);
        }
    }
    let mixed = gleam_core::cubemap::Cubemap {
        res: p.face_res,
        texels: (0..count.len()).map(|k| if count[k] >= 2 { dense.cubemap.texels[k] } else { fine.cubemap.texels[k] }).collect(),
    };
    let g = CubeGeometry::new(p.face_res);
    let ed = Sh9::project_cube(&CubeView { map: &dense.cubemap, geometry: &g });
    let em = Sh9::project_cube(&CubeView { map: &mixed, geometry: &g });
    mixed.texels.iter().zip(&g.dirs).map(|(&t, &d)| t * irradiance_ratio(ed.irradiance(d), em.irradiance(d))).collect()
}

/// `E_B`, written again from the module's docs: each source's own map
/// (the policy's fill) and reliability map (the pyramid fill), blended by
/// reliability in the blocks of `BLEND_BLOCK` texels its samples reached,
/// the dense map elsewhere, projected.
fn blend_by_the_rule(s: &[Sample], p: &ComposeParams) -> Sh9 {
    let mut c = FastComposer::default();
    let dense = c.compose(s, p, &mut NoClock).expect("dense");
    let n = dense.cubemap.texels.len();
    let (mut num, mut den) = (vec![gleam_core::glam::DVec3::ZERO; n], vec![0.0f64; n]);
    let mut sources: Vec<u32> = s.iter().map(|x| x.source).collect();
    sources.sort_unstable();
    sources.dedup();
    let res = p.face_res;
    let block = |f: usize, j: usize, i: usize| (f, j / BLEND_BLOCK, i / BLEND_BLOCK);
    for src in sources {
        let own: Vec<Sample> = s.iter().filter(|x| x.source == src).copied().collect();
        let v = c.compose(&own, p, &mut NoClock).expect("own map");
        let marks: Vec<Sample> = own.iter().map(|x| Sample { radiance: Vec3::splat(x.reliability), ..*x }).collect();
        let r = c.compose(&marks, &ComposeParams { fill: FillMode::Pyramid, ..*p }, &mut NoClock).expect("reliability map");
        let mut seen = std::collections::HashSet::new();
        for f in 0..6 {
            for j in 0..res {
                for i in 0..res {
                    if v.reached[(f * res + j) * res + i] {
                        seen.insert(block(f, j, i));
                    }
                }
            }
        }
        for f in 0..6 {
            for j in 0..res {
                for i in 0..res {
                    let k = (f * res + j) * res + i;
                    if seen.contains(&block(f, j, i)) {
                        num[k] += f64::from(r.cubemap.texels[k].x) * v.cubemap.texels[k].as_dvec3();
                        den[k] += f64::from(r.cubemap.texels[k].x);
                    }
                }
            }
        }
    }
    let texels = (0..n).map(|k| if den[k] > 0.0 { (num[k] / den[k]).as_vec3() } else { dense.cubemap.texels[k] }).collect();
    let g = CubeGeometry::new(res);
    Sh9::project_cube(&CubeView { map: &gleam_core::cubemap::Cubemap { res, texels }, geometry: &g })
}

#[test]
fn the_composition_is_the_rule() {
    let dirs = fibonacci_sphere(900);
    let p = params();
    let g = CubeGeometry::new(RES);
    // One source (the detail map everywhere), and two overlapping on half
    // the sphere (the dense map there).
    let one = samples(&dirs, 0);
    let mut two = samples(&dirs, 0);
    two.extend(samples(&dirs.iter().filter(|d| d.x > 0.0).map(|&d| (d + Vec3::new(0.0, 0.01, 0.0)).normalize()).collect::<Vec<_>>(), 1));
    for (name, s) in [("one source", one), ("two sources", two)] {
        let detailed = compose_detailed(&mut FastComposer::default(), &s, &p, 1.0, &g, &mut NoClock).expect("compose");
        let got = &detailed.composition;
        let want = by_the_rule(&s, &p, 1.0);
        assert_eq!(got.cubemap.texels, want, "{name}");
        // What the samples reach is the dense composition's. The irradiance
        // is the dense map's projection with one source, the blend's with
        // two, not the result's.
        let dense = FastComposer::default().compose(&s, &p, &mut NoClock).expect("dense");
        let e_dense = Sh9::project_cube(&CubeView { map: &dense.cubemap, geometry: &g });
        if name == "one source" {
            assert_eq!(detailed.irradiance, e_dense, "{name}");
        } else {
            assert_eq!(detailed.irradiance, blend_by_the_rule(&s, &p), "{name}");
            assert_ne!(detailed.irradiance, e_dense, "the case must tell the two apart");
        }
        assert_eq!(got.reached, dense.reached, "{name}");
        assert_eq!(got.coverage, dense.coverage, "{name}");
        assert!(got.cubemap.texels.iter().all(|t| t.is_finite() && t.min_element() >= 0.0), "{name}");
    }
}

#[test]
fn overlap_takes_the_dense_map_and_its_irradiance() {
    // Two sources with the same samples reach the same texels: wherever
    // anything reached, the dense map is taken, so the ratio is 1 up to the
    // holes' share and the result is the dense composition there.
    let dirs = fibonacci_sphere(1500);
    let p = params();
    let g = CubeGeometry::new(RES);
    let mut s = samples(&dirs, 0);
    s.extend(samples(&dirs, 1));
    let got = compose_detailed(&mut FastComposer::default(), &s, &p, 1.0, &g, &mut NoClock).expect("compose").composition;
    let dense = FastComposer::default().compose(&s, &p, &mut NoClock).expect("dense");
    let mut taken = 0;
    for k in 0..got.reached.len() {
        if dense.reached[k] {
            taken += 1;
            let (a, b) = (got.cubemap.texels[k], dense.cubemap.texels[k]);
            assert!((a - b).abs().max_element() <= 2e-3 * b.max_element(), "texel {k}: {a} against {b}");
        }
    }
    assert!(taken > got.reached.len() / 2, "{taken} texels reached");
}

/// Two sources that each saw one hemisphere: sky 1 above, ground 3
/// below. Each source's own map fills the other hemisphere with its own
/// light, so a blend of whole maps would give about 2 everywhere (an
/// irradiance of 2 pi both ways); the blend counts a source only in the
/// blocks it saw. The SH irradiance of a sky split at the horizon is exact
/// at the poles (the bands above 2 of the step add nothing there): pi
/// above, 3 pi below; blocks across the horizon, which both saw, mix the
/// two within 8 texels of it.
#[test]
fn a_source_counts_only_where_it_saw() {
    let dirs = fibonacci_sphere(6000);
    let mut s: Vec<Sample> = dirs.iter().filter(|d| d.y > 0.02).map(|&d| sample(d, Vec3::ONE)).collect();
    s.extend(dirs.iter().filter(|d| d.y < -0.02).map(|&d| Sample { source: 1, ..sample(d, Vec3::splat(3.0)) }));
    let p = ComposeParams { face_res: 64, ..params() };
    let g = CubeGeometry::new(p.face_res);
    let got = compose_detailed(&mut FastComposer::default(), &s, &p, 1.0, &g, &mut NoClock).expect("compose");
    let pi = std::f32::consts::PI;
    let (up, down) = (got.irradiance.irradiance(Vec3::Y).y, got.irradiance.irradiance(Vec3::NEG_Y).y);
    println!("irradiance up {up:.4} (pi {pi:.4}), down {down:.4} (3 pi {:.4})", 3.0 * pi);
    assert!((up / pi - 1.0).abs() < 0.1, "up {up} against pi");
    assert!((down / (3.0 * pi) - 1.0).abs() < 0.1, "down {down} against 3 pi");
}

/// Views of different exposure: where the bound rule leaves a source's
/// clipped samples out, the estimate's irradiance is the dense map's (of
/// the samples the rule keeps), not the blend's.
#[test]
fn where_the_rule_leaves_samples_out_the_irradiance_is_the_dense_maps() {
    let dirs = fibonacci_sphere(700);
    let p = params();
    let mut s = samples(&dirs, 0);
    let offset = Vec3::new(0.09, 0.05, -0.07);
    s.extend(dirs.iter().map(|&d| Sample { source: 1, clipped: d.y > 0.5, ..samples(&[(d + offset).normalize()], 1)[0] }));
    let (kept, out) = gleam_core::compose::bound::apply(&s, RES, p.radius);
    assert!(out > 0, "the case must have samples left out");
    let g = CubeGeometry::new(RES);
    let got = compose_detailed(&mut FastComposer::default(), &s, &p, 1.0, &g, &mut NoClock).expect("compose");
    let dense = FastComposer::default().compose(&kept, &p, &mut NoClock).expect("dense");
    assert_eq!(got.irradiance, Sh9::project_cube(&CubeView { map: &dense.cubemap, geometry: &g }));
    // Without the clipped flags nothing is left out, and the blend is taken.
    let unflagged: Vec<Sample> = s.iter().map(|x| Sample { clipped: false, ..*x }).collect();
    let got = compose_detailed(&mut FastComposer::default(), &unflagged, &p, 1.0, &g, &mut NoClock).expect("compose");
    assert_eq!(got.irradiance, blend_by_the_rule(&unflagged, &p));
}

#[test]
fn a_constant_environment_stays_constant() {
    let dirs = fibonacci_sphere(1200);
    let c = Vec3::new(0.7, 0.5, 0.3);
    let mut s: Vec<Sample> = dirs.iter().map(|&d| sample(d, c)).collect();
    s.extend(dirs.iter().filter(|d| d.z > 0.3).map(|&d| Sample { source: 1, ..sample(d, c) }));
    let g = CubeGeometry::new(RES);
    let got = compose_detailed(&mut FastComposer::default(), &s, &params(), 1.0, &g, &mut NoClock).expect("compose").composition;
    for t in &got.cubemap.texels {
        assert!((*t - c).abs().max_element() <= 1e-4, "{t} against {c}");
    }
    assert!(got.coverage > 0.0 && got.coverage <= 1.0);
}

#[test]
fn the_policy_checks_the_detail_radius_and_the_reference_ignores_it() {
    let mut p = Policy::preset("SV").expect("SV");
    assert_eq!(p.detail_radius, None);
    for bad in [0.5, 65.0, f32::NAN] {
        p.detail_radius = Some(bad);
        assert!(matches!(p.validate(), Err(PolicyError::OutOfRange { field: "detail_radius", .. })), "{bad}");
    }
    p.detail_radius = Some(1.0);
    p.validate().expect("1 texel");
    p.face_res = RES;
    let dirs = fibonacci_sphere(800);
    let s = samples(&dirs, 0);
    let with = Estimator::new(p, ComposerKind::Reference).estimate(&s, 0, &mut NoClock).expect("reference");
    let without =
        Estimator::new(Policy { detail_radius: None, ..p }, ComposerKind::Reference).estimate(&s, 0, &mut NoClock).expect("reference");
    assert_eq!(with.composition.cubemap.texels, without.composition.cubemap.texels);
    // The fast composer takes it: the one-source result is the rule's.
    let fast = Estimator::new(p, ComposerKind::Fast).estimate(&s, 0, &mut NoClock).expect("fast");
    assert_eq!(fast.composition.cubemap.texels, by_the_rule(&s, &p.compose_params(), 1.0));
    // Its SH is the dense map's (the policy's radius alone), not the
    // projection of its cubemap, which differs.
    let g = CubeGeometry::new(RES);
    let dense = Estimator::new(Policy { detail_radius: None, ..p }, ComposerKind::Fast).estimate(&s, 0, &mut NoClock).expect("dense");
    assert_eq!(fast.sh, dense.sh);
    let own = Sh9::project_cube(&CubeView { map: &fast.composition.cubemap, geometry: &g });
    assert_ne!(fast.sh, own, "the case must tell the two apart");
}

#[test]
fn the_bound_rule_runs_once_at_the_policys_radius() {
    // Clipped samples (lower bounds, read low) beside unclipped ones: the
    // rule at the policy's radius reaches twice as far as at the detail
    // radius, and every composition takes the samples it keeps.
    let dirs = fibonacci_sphere(700);
    let p = params();
    let mut s = samples(&dirs, 0);
    let offset = Vec3::new(0.09, 0.05, -0.07);
    s.extend(dirs.iter().step_by(3).map(|&d| Sample { clipped: true, radiance: Vec3::splat(0.05), ..sample(d + offset, Vec3::ZERO) }));
    let (kept, at_rho) = gleam_core::compose::bound::apply(&s, RES, p.radius);
    let (_, at_detail) = gleam_core::compose::bound::apply(&s, RES, 1.0);
    assert!(at_rho > at_detail, "the case must tell the radii apart: {at_rho} against {at_detail}");
    let g = CubeGeometry::new(RES);
    let got = compose_detailed(&mut FastComposer::default(), &s, &p, 1.0, &g, &mut NoClock).expect("compose").composition;
    assert_eq!(got.clipped_left_out, at_rho);
    assert_eq!(got.cubemap.texels, by_the_rule(&kept, &p, 1.0));
}

#[test]
fn the_overlap_blend_applies_to_the_fast_composer_with_two_sources_or_more() {
    let mut p = Policy { detail_radius: Some(1.0), face_res: RES, ..Policy::preset("SV").expect("SV") };
    assert_eq!(p.overlap_blend, None, "the presets have none");
    let dirs = fibonacci_sphere(900);
    // Two sources that overlap, the second slightly darker and turned, so
    // that the linear and log means of their samples differ.
    let mut two = samples(&dirs, 0);
    let turned: Vec<Vec3> = dirs.iter().map(|&d| Vec3::new(d.x + 0.04, d.y, d.z - 0.03).normalize()).collect();
    two.extend(samples(&turned, 1).into_iter().map(|s| Sample { radiance: s.radiance * 0.6, ..s }));
    let one = samples(&dirs, 0);
    let with_blend = |b: Blend| Policy { blend: b, overlap_blend: None, ..p };
    let est = |pol: Policy, k: ComposerKind, s: &[Sample]| Estimator::new(pol, k).estimate(s, 0, &mut NoClock).expect("estimate");
    let lin = est(with_blend(Blend::Linear), ComposerKind::Fast, &two);
    let log = est(with_blend(Blend::Log), ComposerKind::Fast, &two);
    assert_ne!(lin.composition.cubemap.texels, log.composition.cubemap.texels, "the case must tell the blends apart");
    p.overlap_blend = Some(Blend::Log);
    p.validate().expect("valid");
    // Two sources: every composition of the estimate takes the log blend,
    // its SH (the blend of the sources' own maps) too.
    let got = est(p, ComposerKind::Fast, &two);
    assert_eq!(got.composition.cubemap.texels, log.composition.cubemap.texels);
    assert_eq!(got.sh, log.sh);
    // One source: the policy's blend.
    let got_one = est(p, ComposerKind::Fast, &one);
    let lin_one = est(with_blend(Blend::Linear), ComposerKind::Fast, &one);
    assert_eq!(got_one.composition.cubemap.texels, lin_one.composition.cubemap.texels);
    assert_eq!(got_one.sh, lin_one.sh);
    assert_ne!(
        lin_one.composition.cubemap.texels,
        est(with_blend(Blend::Log), ComposerKind::Fast, &one).composition.cubemap.texels,
        "the case must tell the blends apart with one source too"
    );
    // The reference composer (the paper's algorithm) ignores it.
    let reference = est(p, ComposerKind::Reference, &two);
    let reference_lin = est(with_blend(Blend::Linear), ComposerKind::Reference, &two);
    assert_eq!(reference.composition.cubemap.texels, reference_lin.composition.cubemap.texels);
}
