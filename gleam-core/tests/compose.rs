//! Composition: closed forms, the two composers against each other, and
//! properties.

mod common;

use common::sample;
use gleam_core::clock::NoClock;
use gleam_core::compose::fast::FastComposer;
use gleam_core::compose::reference::ReferenceComposer;
use gleam_core::compose::{Blend, ComposeError, ComposeParams, Composer, FillMode};
use gleam_core::cubemap::{texel_centre_coords, CubeGeometry, Face};
use gleam_core::geom::{angle_between, fibonacci_sphere};
use gleam_core::glam::Vec3;
use gleam_core::light::dominant_light;
use gleam_core::sampling::Sample;
use gleam_core::sphere::CubeView;
use proptest::prelude::*;

const P: ComposeParams = ComposeParams { face_res: 16, radius: 2.0, sharpness: 0.0, fill: FillMode::Pyramid, blend: Blend::Linear };

fn both() -> [Box<dyn Composer>; 2] {
    [Box::new(ReferenceComposer::default()), Box::new(FastComposer::default())]
}

fn smooth(d: Vec3) -> Vec3 {
    Vec3::new(1.0 + 0.5 * d.x, 1.0 + 0.3 * d.y, 1.0 - 0.4 * d.z)
}

#[test]
fn constant_environment_composes_to_the_constant() {
    let c = Vec3::new(0.25, 1.5, 3.0);
    let samples: Vec<Sample> = fibonacci_sphere(300).into_iter().map(|d| sample(d, c)).collect();
    for mut comp in both() {
        let out = comp.compose(&samples, &P, &mut NoClock).expect("compose");
        for t in &out.cubemap.texels {
            assert_vec_close!(*t, c, 1e-5);
        }
    }
}

#[test]
fn one_sample_fills_the_whole_map() {
    let s = [sample(Vec3::new(0.3, 0.9, -0.2), Vec3::splat(7.0))];
    for mut comp in both() {
        let out = comp.compose(&s, &P, &mut NoClock).expect("compose");
        for t in &out.cubemap.texels {
            assert_vec_close!(*t, Vec3::splat(7.0), 1e-5);
        }
        assert!(out.coverage > 0.0 && out.coverage < 0.01);
    }
}

#[test]
fn one_bright_direction_is_the_dominant_light() {
    let a = Vec3::new(-0.4, 0.7, 0.5).normalize();
    let mut samples: Vec<Sample> = fibonacci_sphere(2000).into_iter().map(|d| sample(d, Vec3::splat(0.1))).collect();
    for k in 0..5 {
        let jitter = Vec3::new(0.01 * k as f32, 0.0, -0.01 * k as f32);
        samples.push(sample(a + jitter, Vec3::splat(100.0)));
    }
    let geo = CubeGeometry::new(P.face_res);
    for mut comp in both() {
        let out = comp.compose(&samples, &P, &mut NoClock).expect("compose");
        let l = dominant_light(&CubeView { map: &out.cubemap, geometry: &geo }).expect("light");
        assert!(angle_between(l.direction, a).to_degrees() < 5.0, "light at {:?}, want {a:?}", l.direction);
    }
}

#[test]
fn exact_hit_wins() {
    // A sample exactly on a texel centre sets that texel, whatever is nearby.
    let res = 16;
    let (sc, tc) = texel_centre_coords(5, 7, res);
    let d = Face::PosZ.point(sc, tc).normalize();
    let mut s = vec![sample(d, Vec3::splat(2.0))];
    s.push(sample(Face::PosZ.point(sc + 0.05, tc), Vec3::splat(50.0)));
    let p = ComposeParams { face_res: res, ..P };
    for mut comp in both() {
        let out = comp.compose(&s, &p, &mut NoClock).expect("compose");
        let k = out.cubemap.index(Face::PosZ, 5, 7);
        assert_vec_close!(out.cubemap.texels[k], Vec3::splat(2.0), 1e-4);
    }
}

#[test]
fn more_reliable_source_counts_more() {
    // Two sources see the same directions with different values: the
    // composed value is their reliability-weighted mean (the paper's override).
    let dirs = fibonacci_sphere(3000);
    let mut s = Vec::new();
    for &d in &dirs {
        s.push(Sample { reliability: 0.9, source: 1, ..sample(d, Vec3::splat(1.0)) });
        s.push(Sample { reliability: 0.1, source: 2, ..sample(d, Vec3::splat(11.0)) });
    }
    for mut comp in both() {
        let out = comp.compose(&s, &P, &mut NoClock).expect("compose");
        for t in &out.cubemap.texels {
            assert_vec_close!(*t, Vec3::splat(0.9 * 1.0 + 0.1 * 11.0), 1e-3);
        }
    }
}

#[test]
fn sharper_samples_count_more_with_sharpness() {
    let dirs = fibonacci_sphere(3000);
    let mut s = Vec::new();
    for &d in &dirs {
        s.push(Sample { footprint_sr: 1e-3, ..sample(d, Vec3::splat(1.0)) });
        s.push(Sample { footprint_sr: 4e-3, ..sample(d, Vec3::splat(11.0)) });
    }
    // gamma = 2: weights 16 : 1.
    let p = ComposeParams { sharpness: 2.0, ..P };
    let want = (16.0 * 1.0 + 11.0) / 17.0;
    for mut comp in both() {
        let out = comp.compose(&s, &p, &mut NoClock).expect("compose");
        for t in &out.cubemap.texels {
            assert_vec_close!(*t, Vec3::splat(want), 1e-3);
        }
    }
}

#[test]
fn fast_matches_reference_away_from_seams() {
    // Faces of 32 (a row is part of a bit word), 128 (whole words: the
    // resolve's fixed-size chunks), 130 (whole words and a part) and 129
    // (odd: parents clamped), dense and sparse.
    for (res, n, at_least) in [(32, 4000, 3000), (128, 4000, 20_000), (130, 20_000, 60_000), (129, 4000, 20_000)] {
        let samples: Vec<Sample> = fibonacci_sphere(n).into_iter().map(|d| sample(d, smooth(d))).collect();
        let p = ComposeParams { face_res: res, ..P };
        let r = ReferenceComposer::default().compose(&samples, &p, &mut NoClock).expect("reference");
        let f = FastComposer::default().compose(&samples, &p, &mut NoClock).expect("fast");
        let mut compared = 0;
        for face in Face::ALL {
            for j in 3..res - 3 {
                for i in 3..res - 3 {
                    let k = r.cubemap.index(face, i, j);
                    assert_eq!(f.reached[k], r.reached[k], "res {res}, texel {k}: reached");
                    if r.reached[k] {
                        let (a, b) = (r.cubemap.texels[k], f.cubemap.texels[k]);
                        assert!((a - b).abs().max_element() <= 1e-4 * a.max_element(), "res {res}, texel {k}: {a:?} vs {b:?}");
                        compared += 1;
                    }
                }
            }
        }
        assert!(compared > at_least, "res {res}: compared {compared}");
    }
}

#[test]
fn fast_is_seam_aware() {
    // Dense samples of a smooth field: the fast map across each face edge is
    // as accurate as in the interior; the reference (own face only) is not
    // worse than the field's step across one texel plus its own error.
    let samples: Vec<Sample> = fibonacci_sphere(6000).into_iter().map(|d| sample(d, smooth(d))).collect();
    let p = ComposeParams { face_res: 32, ..P };
    let geo = CubeGeometry::new(32);
    for (name, mut comp) in
        [("reference", Box::new(ReferenceComposer::default()) as Box<dyn Composer>), ("fast", Box::new(FastComposer::default()))]
    {
        let out = comp.compose(&samples, &p, &mut NoClock).expect("compose");
        let mut worst_edge = 0.0f32;
        for face in Face::ALL {
            for t in 0..32 {
                for (i, j) in [(0, t), (31, t), (t, 0), (t, 31)] {
                    let k = out.cubemap.index(face, i, j);
                    let err = (out.cubemap.texels[k] - smooth(geo.dirs[k])).abs().max_element();
                    worst_edge = worst_edge.max(err);
                }
            }
        }
        // The field changes by at most 0.5 * (texel angle ~ 0.05 rad) per texel.
        if name == "fast" {
            assert!(worst_edge < 0.03, "{name}: worst edge error {worst_edge}");
        }
        assert!(worst_edge < 0.2, "{name}: worst edge error {worst_edge}");
    }
}

#[test]
fn many_samples_on_one_texel_accumulate_accurately() {
    // 100 000 samples near one texel centre with values 1..=100000: the fast
    // composer's f64 sums give the weighted mean to ~1e-7 relative.
    let res = 8;
    let (sc, tc) = texel_centre_coords(3, 3, res);
    let mut s = Vec::new();
    let mut num = 0.0f64;
    let mut den = 0.0f64;
    for k in 0..100_000u32 {
        let off = 0.001 + 0.3 * ((k % 97) as f32 / 97.0);
        let p = Face::NegY.point(sc + off * 2.0 / res as f32, tc);
        let v = 1.0 + k as f32;
        let x = sample(p, Vec3::splat(v));
        // Weight 1 / d with d the texel-unit distance, as the composer computes it.
        let px = (sc + off * 2.0 / res as f32 + 1.0) * 0.5 * res as f32;
        let d = f64::from((3.5 - px).abs());
        num += f64::from(v) / d;
        den += 1.0 / d;
        s.push(x);
    }
    let want = (num / den) as f32;
    let out = FastComposer::default()
        .compose(
            &s,
            &ComposeParams { face_res: res, radius: 1.0, sharpness: 0.0, fill: FillMode::Pyramid, blend: Blend::Linear },
            &mut NoClock,
        )
        .expect("compose");
    let k = out.cubemap.index(Face::NegY, 3, 3);
    let got = out.cubemap.texels[k].x;
    assert!(((got - want) / want).abs() < 1e-5, "got {got}, f64 reference {want}");
}

#[test]
fn samples_on_one_face_cover_a_sixth() {
    let samples: Vec<Sample> =
        fibonacci_sphere(20_000).into_iter().filter(|d| d.z > d.x.abs() && d.z > d.y.abs()).map(|d| sample(d, Vec3::ONE)).collect();
    let r = ReferenceComposer::default().compose(&samples, &P, &mut NoClock).expect("compose");
    assert!((r.coverage - 1.0 / 6.0).abs() < 0.01, "reference coverage {}", r.coverage);
    // The fast composer also reaches the band of radius 2 texels across the
    // four edges: at most 4 x 2 x 16 texels more out of 16².
    let f = FastComposer::default().compose(&samples, &P, &mut NoClock).expect("compose");
    assert!(f.coverage > 1.0 / 6.0 && f.coverage < (1.0 + 4.0 * 2.0 * 16.0 / 256.0) / 6.0 + 0.01, "fast coverage {}", f.coverage);
    for t in r.cubemap.texels.iter().chain(&f.cubemap.texels) {
        assert_vec_close!(*t, Vec3::ONE, 1e-5);
    }
}

#[test]
fn errors_are_clear() {
    let s = [sample(Vec3::Y, Vec3::ONE)];
    for mut comp in both() {
        assert_eq!(comp.compose(&[], &P, &mut NoClock), Err(ComposeError::NoSamples));
        assert_eq!(comp.compose(&s, &ComposeParams { face_res: 0, ..P }, &mut NoClock), Err(ComposeError::FaceRes(0)));
        assert_eq!(comp.compose(&s, &ComposeParams { radius: 0.5, ..P }, &mut NoClock), Err(ComposeError::Radius(0.5)));
        assert!(matches!(comp.compose(&s, &ComposeParams { radius: f32::NAN, ..P }, &mut NoClock), Err(ComposeError::Radius(_))));
    }
}

#[test]
fn invalid_samples_are_skipped() {
    let mut s = vec![sample(Vec3::Y, Vec3::ONE)];
    s.push(Sample { radiance: Vec3::splat(f32::NAN), ..sample(Vec3::X, Vec3::ONE) });
    s.push(Sample { dir: Vec3::new(2.0, 0.0, 0.0), ..sample(Vec3::X, Vec3::ONE) });
    for mut comp in both() {
        let out = comp.compose(&s, &P, &mut NoClock).expect("compose");
        assert!(out.cubemap.texels.iter().all(|&t| t == Vec3::ONE));
    }
}

fn arb_samples() -> impl Strategy<Value = Vec<Sample>> {
    proptest::collection::vec(((-1.0f32..1.0), (-1.0f32..1.0), (-1.0f32..1.0), (0.0f32..10.0), (0.01f32..1.0)), 1..200).prop_map(|v| {
        v.into_iter()
            .filter_map(|(x, y, z, l, r)| {
                let d = Vec3::new(x, y, z).try_normalize()?;
                Some(Sample { reliability: r, ..sample(d, Vec3::new(l, 0.5 * l, 1.0)) })
            })
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn composition_does_not_depend_on_sample_order(mut s in arb_samples(), seed in 0u64..1000) {
        prop_assume!(!s.is_empty());
        let p = ComposeParams { face_res: 12, ..P };
        let a = FastComposer::default().compose(&s, &p, &mut NoClock).expect("compose");
        let ar = ReferenceComposer::default().compose(&s, &p, &mut NoClock).expect("compose");
        // A deterministic shuffle.
        let n = s.len();
        let mut x = seed;
        for i in (1..n).rev() {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            s.swap(i, (x >> 33) as usize % (i + 1));
        }
        let b = FastComposer::default().compose(&s, &p, &mut NoClock).expect("compose");
        let br = ReferenceComposer::default().compose(&s, &p, &mut NoClock).expect("compose");
        for (u, v) in a.cubemap.texels.iter().zip(&b.cubemap.texels) {
            prop_assert!((*u - *v).abs().max_element() <= 1e-5 * (1.0 + u.max_element()), "fast {u:?} vs {v:?}");
        }
        for (u, v) in ar.cubemap.texels.iter().zip(&br.cubemap.texels) {
            // The reference's nearest fill picks the first of equidistant samples; compare where reached.
            prop_assert!(u.is_finite() && v.is_finite());
        }
        for (k, (u, v)) in ar.cubemap.texels.iter().zip(&br.cubemap.texels).enumerate() {
            if ar.reached[k] {
                prop_assert!((*u - *v).abs().max_element() <= 1e-4 * (1.0 + u.max_element()), "reference {u:?} vs {v:?}");
            }
        }
        for t in &a.cubemap.texels {
            prop_assert!(t.is_finite() && t.min_element() >= 0.0);
        }
    }
}

#[test]
fn a_hole_beside_reached_texels_takes_the_nearest_of_them() {
    // The fast composer's fills at the finest level: a texel no sample
    // reached takes the value of the reached texel nearest to it among its
    // four neighbours on its face (`Pyramid`, the default), or among the
    // texels within two on its face, nearest on the face first and then by
    // angle (`Local`). Checked here in f64 from the texels' directions,
    // independently of the composer's tables. Samples of distinct values,
    // sparse enough to leave holes between splats, at faces of 9 (the
    // smallest with a pyramid), 32, 65 and 101 (partial bit words; odd faces
    // have no whole words of parents) and 128 (whole words), radius 1 and 2.
    for fill in [FillMode::Pyramid, FillMode::Local] {
        let reach: isize = if fill == FillMode::Pyramid { 1 } else { 2 };
        for (res, n, radius) in [(9, 30, 1.0), (32, 400, 1.0), (65, 1200, 1.0), (101, 2400, 1.0), (128, 4000, 2.0), (128, 2500, 1.0)] {
            let dirs = fibonacci_sphere(n);
            let s: Vec<Sample> = dirs.iter().enumerate().map(|(k, &d)| sample(d, Vec3::splat(1.0 + k as f32))).collect();
            let p = ComposeParams { face_res: res, radius, fill, ..P };
            let out = FastComposer::default().compose(&s, &p, &mut NoClock).expect("fast");
            let geo = CubeGeometry::new(res);
            let dir64 = |k: usize| geo.dirs[k].as_dvec3().normalize();
            let (mut checked, mut near_ties) = (0, 0);
            for k in 0..geo.len() {
                if out.reached[k] {
                    continue;
                }
                let (f, j, i) = (k / (res * res), k / res % res, k % res);
                // (distance² on the face, -cos, texel) of the reached texels
                // within reach: the 4 neighbours, or the 5x5 window's rings.
                let mut cands: Vec<(isize, f64, usize)> = Vec::new();
                for dj in -reach..=reach {
                    for di in -reach..=reach {
                        let d2 = di * di + dj * dj;
                        if d2 == 0 || d2 > reach * reach * 2 || (reach == 1 && d2 > 1) {
                            continue;
                        }
                        let (Some(ni), Some(nj)) = (i.checked_add_signed(di), j.checked_add_signed(dj)) else { continue };
                        let t = (f * res + nj) * res + ni;
                        if ni < res && nj < res && out.reached[t] {
                            cands.push((d2, -dir64(k).dot(dir64(t)), t));
                        }
                    }
                }
                if cands.is_empty() {
                    continue;
                }
                cands.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
                checked += 1;
                let got = out.cubemap.texels[k];
                if got == out.cubemap.texels[cands[0].2] {
                    continue;
                }
                // Only a tie within rounding may go the other way.
                assert!(
                    cands.len() > 1 && cands[1].0 == cands[0].0 && cands[1].1 - cands[0].1 < 1e-9 && got == out.cubemap.texels[cands[1].2],
                    "{fill:?}, res {res}, texel {k}: {got} is not its nearest reached texel's value {} ({cands:?})",
                    out.cubemap.texels[cands[0].2]
                );
                near_ties += 1;
            }
            eprintln!("{fill:?}, res {res}, radius {radius}: {checked} holes beside reached texels, {near_ties} near-ties");
            assert!(checked > res * res / 8, "res {res}: only {checked} holes beside reached texels: the case does not test the fill");
        }
    }
}

#[test]
fn fast_fill_finds_the_nearest_sample() {
    // Sparse samples with distinct values: every texel the splat does not
    // reach should take the value of the nearest sample, as the reference's
    // brute-force search does. The pyramid search may miss by a texel where
    // two samples are nearly equidistant: its seeds are the reached texels'
    // centres (not the samples' exact directions), and the finest level copies
    // its parent's seed, so the choice is exact to about a parent texel
    // diagonal (2 sqrt 2 texels). Where it disagrees, the sample it chose must
    // be within three texel angles as near; with faces of 128 the pyramid has
    // two levels more, whose choices compound, so a few holes may miss by up
    // to four (measured: 17 of 90 673 holes beyond three, the worst 3.54). The
    // local search (FillMode::Local) must agree at least as often. Faces of 32
    // and of 128 (whole bit words: the last step's fixed-size chunks), at the
    // same density of samples.
    for (res, n) in [(32, 60), (128, 960)] {
        let dirs = fibonacci_sphere(n);
        let s: Vec<Sample> = dirs.iter().enumerate().map(|(k, &d)| sample(d, Vec3::splat(1.0 + k as f32))).collect();
        let p = ComposeParams { face_res: res, ..P };
        let r = ReferenceComposer::default().compose(&s, &p, &mut NoClock).expect("reference");
        let geo = CubeGeometry::new(res);
        let texel_angle = 2.0f32 / res as f32;
        let mut agreed = Vec::new();
        for fill in [FillMode::Pyramid, FillMode::Local] {
            let f = FastComposer::default().compose(&s, &ComposeParams { fill, ..p }, &mut NoClock).expect("fast");
            let (mut holes, mut same, mut beyond_3) = (0, 0, 0);
            for k in 0..geo.len() {
                if r.reached[k] {
                    continue;
                }
                holes += 1;
                if r.cubemap.texels[k] == f.cubemap.texels[k] {
                    same += 1;
                    continue;
                }
                let chosen = (f.cubemap.texels[k].x - 1.0).round() as usize;
                let nearest = (r.cubemap.texels[k].x - 1.0).round() as usize;
                let (a, b) = (angle_between(geo.dirs[k], dirs[chosen]), angle_between(geo.dirs[k], dirs[nearest]));
                assert!(a - b < 4.0 * texel_angle, "res {res}, {fill:?}, texel {k}: chose a sample {a} rad away, the nearest is {b}");
                beyond_3 += usize::from(a - b >= 3.0 * texel_angle);
            }
            assert!(beyond_3 * 1000 <= holes, "res {res}, {fill:?}: {beyond_3} of {holes} holes miss by 3 texel angles or more");
            eprintln!("res {res}, {fill:?}: {same} of {holes} holes agree with the brute-force search");
            assert!(same as f32 >= 0.8 * holes as f32, "res {res}, {fill:?}: {same} of {holes} holes agree");
            agreed.push(same);
        }
        assert!(agreed[1] >= agreed[0], "res {res}: the local search agrees less often: {agreed:?}");
    }
}

#[test]
fn incremental_composition_matches_composing_from_scratch() {
    use gleam_core::compose::fast::{IncrementalComposer, REBUILD_EVERY};
    use gleam_core::compose::Composition;
    use gleam_core::rng::Rng;
    use gleam_core::store::{Batch, SampleStore, StoreConfig};
    // Batches from 5 sources at 30 Hz into a store with a 200 ms age and a
    // capacity that evicts (and shortens) batches; after each step the
    // incremental composition must equal a fresh one of the live samples.
    for (fill, blend) in [
        (FillMode::Pyramid, Blend::Linear),
        (FillMode::Exact, Blend::Linear),
        (FillMode::Pyramid, Blend::Log),
        (FillMode::Geometric, Blend::Linear),
        (FillMode::Geometric, Blend::Log),
    ] {
        let mut rng = Rng::new(7);
        let params = ComposeParams { face_res: 16, radius: 2.0, sharpness: 2.0, fill, blend };
        let mut store = SampleStore::new(StoreConfig { max_age_ms: 200, capacity: 2500 });
        let mut inc = IncrementalComposer::new();
        let mut out = Composition::empty();
        let mut fresh = FastComposer::default();
        let dirs = fibonacci_sphere(4000);
        let mut worst = 0.0f32;
        for step in 0..(REBUILD_EVERY as i64 + 40) {
            let now = step * 33;
            for src in 0..5u32 {
                let n = 100 + (rng.next_u64() % 300) as usize;
                let samples: Vec<Sample> = (0..n)
                    .map(|_| {
                        let d = dirs[(rng.next_u64() % dirs.len() as u64) as usize];
                        Sample {
                            reliability: 0.2 + rng.uniform() as f32,
                            footprint_sr: 1e-3 * (0.5 + rng.uniform() as f32),
                            timestamp_ms: now,
                            source: src,
                            ..sample(d, smooth(d) * (0.5 + rng.uniform() as f32))
                        }
                    })
                    .collect();
                store.handle_batch(Batch { source: src, timestamp_ms: now, samples }, now).expect("fresh batch");
            }
            store.handle_timeout(now);
            let delta = inc.delta(&store, now);
            inc.apply(delta, &params, &mut NoClock, &mut out).expect("composes");
            let mut live = Vec::new();
            store.live_samples(now, &mut live);
            let want = fresh.compose(&live, &params, &mut NoClock).expect("composes");
            assert_eq!(out.reached, want.reached, "step {step}: the same texels are reached");
            for (a, b) in out.cubemap.texels.iter().zip(&want.cubemap.texels) {
                let rel = (*a - *b).abs().max_element() / b.max_element().max(1e-3);
                worst = worst.max(rel);
            }
            assert!((out.coverage - want.coverage).abs() < 1e-5, "step {step}");
            let held: usize = inc.held().map(|(_, s)| s.len()).sum();
            assert_eq!(held, live.len(), "step {step}: it holds exactly the live samples");
        }
        println!("{fill:?} {blend:?}: worst relative texel difference over {} steps: {worst:e}", REBUILD_EVERY + 40);
        assert!(worst < 1e-4, "{fill:?} {blend:?}: incremental and fresh compositions differ by {worst}");
    }
}

#[test]
fn fast_output_does_not_depend_on_threads() {
    // A composition split into parts of rows, one thread each, must equal the
    // one-thread composition bit for bit: each texel gets the same
    // contributions in the same order. Samples clustered in a cap (so the
    // parts' bounds fall inside a face) and uniform; odd resolutions; exact
    // hits down a column of every face (so some sit on any bound).
    use gleam_core::rng::Rng;
    assert_eq!(FastComposer::with_threads(0).threads(), 1);
    let mut rng = Rng::new(11);
    let cases = [
        (32, 2.0, 3000, false),
        (33, 1.0, 600, false),
        (37, 3.5, 2000, true),
        (64, 2.0, 8000, true),
        (100, 2.0, 4000, false),
        (128, 2.0, 4000, true),
    ];
    for (res, radius, n, clustered) in cases {
        let axis = Vec3::new(0.3, 0.8, -0.5).normalize();
        let mut s: Vec<Sample> = (0..n)
            .filter_map(|_| {
                let v = Vec3::new(rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5);
                let d = if clustered { (axis + 0.6 * v).try_normalize()? } else { v.try_normalize()? };
                Some(Sample {
                    reliability: 0.1 + rng.uniform() as f32,
                    footprint_sr: 1e-4 * (1.0 + rng.uniform() as f32),
                    ..sample(d, smooth(d) * (0.2 + 5.0 * rng.uniform() as f32))
                })
            })
            .collect();
        let geo = CubeGeometry::new(res);
        for f in 0..6 {
            for j in 0..res {
                let d = geo.dirs[(f * res + j) * res + 5];
                s.push(Sample { reliability: 0.5, ..sample(d, Vec3::new(3.0, 2.0, 1.0)) });
            }
        }
        for fill in [FillMode::Pyramid, FillMode::Local, FillMode::Exact, FillMode::Geometric] {
            let p = ComposeParams { face_res: res, radius, sharpness: 2.0, fill, blend: Blend::Linear };
            let one = FastComposer::with_threads(1).compose(&s, &p, &mut NoClock).expect("compose");
            for threads in 2..=5 {
                let many = FastComposer::with_threads(threads).compose(&s, &p, &mut NoClock).expect("compose");
                let reached = one.reached.iter().zip(&many.reached).filter(|(a, b)| a != b).count();
                assert_eq!(reached, 0, "res {res}, {threads} threads, {fill:?}: {reached} reached flags differ");
                let differ = one
                    .cubemap
                    .texels
                    .iter()
                    .zip(&many.cubemap.texels)
                    .filter(|(a, b)| a.to_array().map(f32::to_bits) != b.to_array().map(f32::to_bits))
                    .count();
                assert_eq!(differ, 0, "res {res}, {threads} threads, {fill:?}: {differ} texels differ");
                assert_eq!(many.coverage.to_bits(), one.coverage.to_bits(), "res {res}, {threads} threads: coverage");
            }
        }
    }
}

#[test]
fn incremental_composition_in_parts_matches_one_thread() {
    // At 32 px the incremental composer's fill runs in parts on two threads;
    // its result must equal a one-thread composition from scratch of the
    // same samples (up to the order of the f64 additions).
    use gleam_core::compose::fast::IncrementalComposer;
    use gleam_core::compose::Composition;
    use gleam_core::store::{Batch, SampleStore, StoreConfig};
    let params = ComposeParams { face_res: 32, radius: 2.0, sharpness: 2.0, fill: FillMode::Pyramid, blend: Blend::Linear };
    let mut store = SampleStore::new(StoreConfig { max_age_ms: 1000, capacity: 10_000 });
    // Sparse (most texels are filled, not reached), from three sources.
    let dirs = fibonacci_sphere(300);
    for src in 0..3u32 {
        let samples: Vec<Sample> =
            dirs.iter().skip(src as usize).step_by(3).map(|&d| Sample { source: src, timestamp_ms: 0, ..sample(d, smooth(d)) }).collect();
        store.handle_batch(Batch { source: src, timestamp_ms: 0, samples }, 0).expect("fresh batch");
    }
    let mut inc = IncrementalComposer::new();
    let mut out = Composition::empty();
    let delta = inc.delta(&store, 0);
    inc.apply(delta, &params, &mut NoClock, &mut out).expect("composes");
    let mut live = Vec::new();
    store.live_samples(0, &mut live);
    let want = FastComposer::with_threads(1).compose(&live, &params, &mut NoClock).expect("composes");
    assert_eq!(out.reached.iter().filter(|&&r| r).count(), want.reached.iter().filter(|&&r| r).count());
    let reached = out.reached.iter().zip(&want.reached).filter(|(a, b)| a != b).count();
    assert_eq!(reached, 0, "{reached} reached flags differ");
    let holes = want.reached.iter().filter(|&&r| !r).count();
    assert!(holes > want.reached.len() / 2, "the fill must matter: {holes} holes");
    let worst = out
        .cubemap
        .texels
        .iter()
        .zip(&want.cubemap.texels)
        .map(|(a, b)| (*a - *b).abs().max_element() / b.max_element().max(1e-3))
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "incremental in parts and one thread differ by {worst}");
}

/// One sample reaches exactly the texels of its face within the radius
/// (Manhattan, texel units), by distances computed apart in f64, with both
/// composers, on and between texel centres. (Both once reached texels up
/// to 0.0005 texel beyond the radius: their floor rounded first.)
#[test]
fn one_sample_reaches_exactly_the_texels_within_the_radius() {
    let res = 16;
    let mut rng = gleam_core::rng::Rng::new(11);
    let mut checked = 0;
    for n in 0..400 {
        let radius = [1.0, 1.5, 2.0, 3.0][n % 4];
        // Texel coordinates away from the face's edges (nothing crosses a
        // seam); every fifth on a grid of quarter texels, every other one a
        // few 1e-4 texel inside or outside the radius from texel (8, 8).
        let (px, py) = if n % 2 == 1 {
            let a = rng.uniform() as f32 * radius;
            let delta = (2e-4 + rng.uniform() as f32 * 2.5e-4) * if n % 4 == 1 { 1.0 } else { -1.0 };
            (8.5 + a, 8.5 + (radius - a) + delta)
        } else if n % 5 == 0 {
            ((rng.uniform() * 32.0).round() as f32 * 0.25 + 4.0, (rng.uniform() * 32.0).round() as f32 * 0.25 + 4.0)
        } else {
            ((rng.uniform() * 8.0 + 4.0) as f32, (rng.uniform() * 8.0 + 4.0) as f32)
        };
        let (sc, tc) = (px / res as f32 * 2.0 - 1.0, py / res as f32 * 2.0 - 1.0);
        let d = Face::PosZ.point(sc, tc).normalize();
        let Some((face, s2, t2)) = gleam_core::cubemap::try_dir_to_face(d) else { continue };
        assert_eq!(face, Face::PosZ);
        // The position the composers see, from the direction.
        let (px, py) = (f64::from((s2 + 1.0) * 0.5 * res as f32), f64::from((t2 + 1.0) * 0.5 * res as f32));
        let dist = |i: usize, j: usize| (i as f64 + 0.5 - px).abs() + (j as f64 + 0.5 - py).abs();
        // Skip a texel within rounding of the boundary.
        let near_edge = (0..res * res).any(|k| (dist(k % res, k / res) - f64::from(radius)).abs() < 1e-4);
        if near_edge {
            continue;
        }
        let params = ComposeParams { face_res: res, radius, sharpness: 0.0, fill: FillMode::Pyramid, blend: Blend::Linear };
        for mut comp in both() {
            let out = comp.compose(&[sample(d, Vec3::ONE)], &params, &mut NoClock).expect("compose");
            for k in 0..res * res {
                let (i, j) = (k % res, k / res);
                let inside = dist(i, j) <= f64::from(radius);
                let reached = out.reached[Face::PosZ as usize * res * res + k];
                assert_eq!(reached, inside, "texel ({i}, {j}) at {} from ({px}, {py}), radius {radius}", dist(i, j));
            }
        }
        checked += 1;
    }
    assert!(checked > 250, "{checked} positions checked");
}

#[test]
fn exact_fill_is_the_reference_search() {
    // FillMode::Exact must give every texel the splat did not reach exactly
    // what a search over all samples gives it, the reference's rule written
    // here again: the largest `d · s` in f32, the samples with that score
    // averaged with the weights `r s` in f64, in input order. Uniform and
    // clustered samples, a handful of them, samples on face edges and cube
    // corners, repeated directions (ties), odd resolutions (partial leaves).
    use gleam_core::rng::Rng;
    let mut rng = Rng::new(5);
    let cases =
        [(5, 1, 0), (8, 3, 0), (16, 40, 1), (33, 200, 1), (37, 700, 2), (64, 2000, 0), (128, 4000, 0), (128, 300, 1), (128, 4000, 2)];
    let mut checked = 0;
    for (res, n, kind) in cases {
        let axis = Vec3::new(-0.2, 0.5, 0.8).normalize();
        let mut s: Vec<Sample> = Vec::new();
        while s.len() < n {
            let v = Vec3::new(rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5);
            let d = match kind {
                1 => axis + 0.3 * v,
                // On face edges and at corners: two or three coordinates equal in size.
                2 if s.len() % 3 == 0 => Vec3::new(v.x.signum(), v.y.signum(), if s.len() % 2 == 0 { v.z.signum() } else { v.z }),
                _ => v,
            };
            let Some(d) = d.try_normalize() else { continue };
            s.push(Sample {
                reliability: 0.1 + rng.uniform() as f32,
                footprint_sr: 1e-4 * (1.0 + 9.0 * rng.uniform() as f32),
                ..sample(d, Vec3::new(1.0 + s.len() as f32, rng.uniform() as f32, 2.0))
            });
            if kind == 2 && s.len() % 7 == 0 {
                // A weight that underflows to 0 in f32 (a subnormal score,
                // a huge footprint): alone it gives 0, as in the reference.
                let last = s.len() - 1;
                s[last].reliability = 1e-40;
                s[last].footprint_sr = 1e3;
            }
            if kind == 2 && s.len() % 5 == 0 {
                // The same direction again, another value: a tie.
                let last = s[s.len() - 1];
                s.push(Sample { radiance: last.radiance * 3.0, reliability: 0.7, ..last });
            }
        }
        let p = ComposeParams { face_res: res, radius: 1.0, sharpness: 2.0, fill: FillMode::Exact, blend: Blend::Linear };
        let f = FastComposer::default().compose(&s, &p, &mut NoClock).expect("fast");
        let geo = CubeGeometry::new(res);
        for k in (0..geo.len()).filter(|&k| !f.reached[k]) {
            let want = nearest_rule(geo.dirs[k], &s, res, &p);
            assert_eq!(f.cubemap.texels[k], want, "res {res}, {n} samples, kind {kind}, texel {k}: not the nearest samples' value");
            checked += 1;
        }
    }
    println!("{checked} holes take exactly the value of a search over all samples");
    assert!(checked > 100_000, "only {checked} holes were checked");
}

/// The reference's fill rule for texel direction `d`, written again here:
/// the largest `d · s` in f32, the samples with that score averaged with the
/// weights `r s` in f64, in input order; 0 when their weights sum to 0.
fn nearest_rule(d: Vec3, s: &[Sample], res: usize, p: &ComposeParams) -> Vec3 {
    let mut best = f32::NEG_INFINITY;
    let mut sum = gleam_core::glam::DVec4::ZERO;
    for x in s {
        let c = d.dot(x.dir);
        if c >= best {
            if c > best {
                best = c;
                sum = gleam_core::glam::DVec4::ZERO;
            }
            sum += x.radiance.as_dvec3().extend(1.0) * f64::from(x.reliability * gleam_core::compose::sharpness_weight(x, res, p));
        }
    }
    if sum.w > 0.0 {
        (sum.truncate() / sum.w).as_vec3()
    } else {
        Vec3::ZERO
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn exact_fill_is_the_reference_search_for_any_samples(s in arb_samples(), res in 1usize..40, radius in 1.0f32..3.0) {
        prop_assume!(!s.is_empty());
        let p = ComposeParams { face_res: res, radius, sharpness: 2.0, fill: FillMode::Exact, blend: Blend::Linear };
        let f = FastComposer::default().compose(&s, &p, &mut NoClock).expect("compose");
        let geo = CubeGeometry::new(res);
        for k in (0..geo.len()).filter(|&k| !f.reached[k]) {
            prop_assert_eq!(f.cubemap.texels[k], nearest_rule(geo.dirs[k], &s, res, &p), "texel {}", k);
        }
    }
}

#[test]
fn fast_is_as_accurate_at_face_edges_as_inside() {
    // A smooth field, about 8 samples a texel: the RMS error of the texels
    // on a face's edge against the texels three or more from every edge.
    // The seam-aware splat gives an edge texel the samples across the edge
    // at their unfolded distance, so it is about as accurate as an interior
    // one; the reference sees only its own face there, a one-sided
    // neighbourhood (measured: fast 4.1e-4 at the edge against 3.1e-4
    // inside, the reference 1.7e-3).
    let res = 64;
    let samples: Vec<Sample> = fibonacci_sphere(200_000).into_iter().map(|d| sample(d, smooth(d))).collect();
    let p = ComposeParams { face_res: res, ..P };
    let geo = CubeGeometry::new(res);
    let rms = |comp: &mut dyn Composer| {
        let out = comp.compose(&samples, &p, &mut NoClock).expect("compose");
        // (sum of squares, count) on the edge and inside.
        let mut acc = [(0.0f64, 0u32); 2];
        for face in Face::ALL {
            for j in 0..res {
                for i in 0..res {
                    let from_edge = i.min(j).min(res - 1 - i).min(res - 1 - j);
                    let part = match from_edge {
                        0 => 0,
                        3.. => 1,
                        _ => continue,
                    };
                    let k = out.cubemap.index(face, i, j);
                    acc[part].0 += f64::from((out.cubemap.texels[k] - smooth(geo.dirs[k])).length_squared());
                    acc[part].1 += 1;
                }
            }
        }
        acc.map(|(s, n)| (s / f64::from(n)).sqrt())
    };
    let [fast_edge, fast_inside] = rms(&mut FastComposer::default());
    let [reference_edge, _] = rms(&mut ReferenceComposer::default());
    assert!(fast_edge < 1.5 * fast_inside, "fast: {fast_edge:.3e} on the edges against {fast_inside:.3e} inside");
    assert!(reference_edge > 2.0 * fast_edge, "the case must tell the two apart: reference {reference_edge:.3e}, fast {fast_edge:.3e}");
}

#[test]
fn fills_parse_by_name_and_a_bad_name_lists_them_all() {
    for f in FillMode::ALL {
        assert_eq!(f.name().parse::<FillMode>(), Ok(f));
    }
    assert_eq!(FillMode::ALL[0], FillMode::default());
    let msg = "nearest".parse::<FillMode>().expect_err("no such fill").to_string();
    assert!(msg.starts_with("no fill `nearest`"), "{msg}");
    for f in FillMode::ALL {
        assert!(msg.contains(f.name()), "{msg} does not list {}", f.name());
    }
}
