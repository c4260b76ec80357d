//! The log blend (`Blend::Log`): its map, its energy per block, and what it
//! changes, for both composers.

mod common;

use common::sample;
use gleam_core::clock::NoClock;
use gleam_core::compose::blend::{from_log, to_log, ENERGY_BLOCK, LOG_EPS};
use gleam_core::compose::{Blend, ComposeParams, Composer, ComposerKind, Composition, FillMode};
use gleam_core::cubemap::{texel_solid_angle, Face};
use gleam_core::geom::fibonacci_sphere;
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::sampling::Sample;

const KINDS: [ComposerKind; 2] = [ComposerKind::Reference, ComposerKind::Fast];

fn params(res: usize, blend: Blend) -> ComposeParams {
    ComposeParams { face_res: res, radius: 2.0, sharpness: 2.0, fill: FillMode::Exact, blend }
}

fn compose(kind: ComposerKind, samples: &[Sample], p: &ComposeParams) -> Composition {
    kind.build().compose(samples, p, &mut NoClock).expect("composes")
}

/// Light that varies over the sphere by three orders of magnitude.
fn contrasty(d: Vec3) -> Vec3 {
    Vec3::new(1.0 + d.x, 2.0 + d.y, 1.5 - d.z) * 10f32.powf(1.5 * d.y)
}

#[test]
fn the_log_map_round_trips_and_stays_finite() {
    for u in [0.0, LOG_EPS, 1e-4, 0.18, 1.0, 2e4, 1e30, f32::MAX] {
        let v = to_log(Vec3::splat(u));
        assert!(v.is_finite() && v.min_element() >= 0.0, "{u}: {v}");
        let back = from_log(v).x;
        assert!(back.is_finite() && back >= 0.0, "{u} back as {back}");
        if u < 1e30 {
            assert!((back - u).abs() <= 1e-5 * u.max(LOG_EPS), "{u} back as {back}");
        }
    }
    assert_eq!(to_log(Vec3::ZERO), Vec3::ZERO);
    assert!(from_log(Vec3::ZERO).max_element() < 1e-12);
}

#[test]
fn a_constant_environment_stays_constant() {
    let c = Vec3::new(0.25, 1.0, 4.0);
    let samples: Vec<Sample> = fibonacci_sphere(600).into_iter().map(|d| sample(d, c)).collect();
    for kind in KINDS {
        let out = compose(kind, &samples, &params(16, Blend::Log));
        for t in &out.cubemap.texels {
            assert!((*t - c).abs().max_element() <= 1e-4 * c.max_element(), "{kind:?}: {t} against {c}");
        }
    }
}

/// Every block of every face holds the linear estimate's energy per channel:
/// `sum Omega L_log = sum Omega L_linear`.
#[test]
fn each_block_keeps_the_linear_energy() {
    let samples: Vec<Sample> = fibonacci_sphere(900).into_iter().map(|d| sample(d, contrasty(d))).collect();
    // 40 is not a multiple of the block: the last blocks are smaller.
    for res in [32, 40] {
        for kind in KINDS {
            let lin = compose(kind, &samples, &params(res, Blend::Linear));
            let log = compose(kind, &samples, &params(res, Blend::Log));
            assert_eq!(lin.reached, log.reached, "{kind:?}: the same texels are reached");
            let mut blocks = 0;
            for face in 0..6 {
                for bj in (0..res).step_by(ENERGY_BLOCK) {
                    for bi in (0..res).step_by(ENERGY_BLOCK) {
                        let (mut a, mut b) = (DVec3::ZERO, DVec3::ZERO);
                        for j in bj..(bj + ENERGY_BLOCK).min(res) {
                            for i in bi..(bi + ENERGY_BLOCK).min(res) {
                                let k = (face * res + j) * res + i;
                                let o = texel_solid_angle(i, j, res);
                                a += lin.cubemap.texels[k].as_dvec3() * o;
                                b += log.cubemap.texels[k].as_dvec3() * o;
                            }
                        }
                        let rel = ((a - b).abs() / a).max_element();
                        assert!(rel < 1e-5, "{kind:?} res {res} face {face} block ({bi}, {bj}): energy {b} against {a}");
                        blocks += 1;
                    }
                }
            }
            assert_eq!(blocks, 6 * res.div_ceil(ENERGY_BLOCK).pow(2));
        }
    }
}

/// Within a block the restore scales every texel alike, so ratios inside a
/// block are the blends' own. Between a bright sample and a dark one the
/// weighted geometric mean is below the arithmetic one: the texel halfway
/// holds less of the bright light, relative to the bright texel, than the
/// linear mean gives it. (Were the blend the linear one, the ratios would be
/// equal.)
#[test]
fn light_leaks_less_into_dark_texels() {
    let res = 16;
    let face = Face::PosZ;
    // Texel centres (i + 0.5, 8.5) on +Z: a bright sample at i = 4, dark
    // ones at i = 8 and 0, all in the block of texels 0..16.
    let at = |i: f32| face.point(2.0 * (i + 0.5) / res as f32 - 1.0, 2.0 * 8.5 / res as f32 - 1.0);
    let samples = vec![sample(at(4.0), Vec3::splat(100.0)), sample(at(8.0), Vec3::splat(0.01)), sample(at(0.0), Vec3::splat(0.01))];
    let texel = |c: &Composition, i: usize| c.cubemap.texels[(face as usize * res + 8) * res + i].x;
    for kind in KINDS {
        let lin = compose(kind, &samples, &params(res, Blend::Linear));
        let log = compose(kind, &samples, &params(res, Blend::Log));
        // Texel 6 is reached by the bright sample and the dark one at 8, at
        // equal distance.
        let (rl, rg) = (texel(&lin, 6) / texel(&lin, 4), texel(&log, 6) / texel(&log, 4));
        assert!(rl > 0.4 && rl < 0.6, "{kind:?}: linear halfway ratio {rl}");
        assert!(rg < 0.05 * rl, "{kind:?}: log blend halfway ratio {rg} against linear {rl}");
    }
}

#[test]
fn log_blend_does_not_depend_on_the_composer_beyond_its_fill() {
    // With the exact fill the composers agree away from seams; the blend is
    // applied to both alike, so they agree as closely with it.
    let samples: Vec<Sample> = fibonacci_sphere(400).into_iter().filter(|d| d.z > 0.9).map(|d| sample(d, contrasty(d))).collect();
    let p = params(32, Blend::Log);
    let (r, f) = (compose(ComposerKind::Reference, &samples, &p), compose(ComposerKind::Fast, &samples, &p));
    let res = 32;
    let mut checked = 0;
    // +Z's interior, away from every edge by more than the radius.
    for j in 4..res - 4 {
        for i in 4..res - 4 {
            let k = (Face::PosZ as usize * res + j) * res + i;
            let (a, b) = (r.cubemap.texels[k], f.cubemap.texels[k]);
            assert!((a - b).abs().max_element() <= 1e-4 * a.max_element(), "texel ({i}, {j}): {a} against {b}");
            checked += 1;
        }
    }
    assert_eq!(checked, 24 * 24);
}

#[test]
fn the_incremental_composer_can_switch_to_the_log_blend() {
    // Linear first, then the log blend from the batches already held, then
    // linear and the log blend again: the result must be the log blend of
    // the live samples from scratch.
    use gleam_core::compose::fast::{FastComposer, IncrementalComposer};
    use gleam_core::store::{Batch, SampleStore, StoreConfig};
    let dirs = fibonacci_sphere(600);
    let mut store = SampleStore::new(StoreConfig { max_age_ms: 1000, capacity: 10_000 });
    let mut inc = IncrementalComposer::new();
    let mut out = Composition::empty();
    let p = ComposeParams { fill: FillMode::Pyramid, ..params(16, Blend::Linear) };
    for (step, chunk) in dirs.chunks(120).enumerate() {
        let now = step as i64 * 33;
        let samples = chunk.iter().map(|&d| Sample { timestamp_ms: now, source: step as u32, ..sample(d, contrasty(d)) }).collect();
        store.handle_batch(Batch { source: step as u32, timestamp_ms: now, samples }, now).expect("fresh batch");
        let blend = [Blend::Linear, Blend::Linear, Blend::Log, Blend::Linear, Blend::Log][step];
        inc.apply(inc.delta(&store, now), &ComposeParams { blend, ..p }, &mut NoClock, &mut out).expect("composes");
    }
    let mut live = Vec::new();
    store.live_samples(4 * 33, &mut live);
    assert_eq!(live.len(), 600);
    let want = FastComposer::default().compose(&live, &ComposeParams { blend: Blend::Log, ..p }, &mut NoClock).expect("composes");
    for (a, b) in out.cubemap.texels.iter().zip(&want.cubemap.texels) {
        assert!((*a - *b).abs().max_element() <= 1e-4 * b.max_element().max(1e-3), "{a} against {b}");
    }
}

#[test]
fn blends_parse_by_name_and_a_bad_name_lists_them_all() {
    for b in Blend::ALL {
        assert_eq!(b.name().parse::<Blend>(), Ok(b));
    }
    let msg = "median".parse::<Blend>().expect_err("no such blend").to_string();
    assert!(msg.starts_with("no blend `median`"), "{msg}");
    for b in Blend::ALL {
        assert!(msg.contains(b.name()), "{msg} does not list {}", b.name());
    }
}
