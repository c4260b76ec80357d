//! The geometric fill (`FillMode::Geometric`, `compose::geometric`): the
//! formula read independently, closed forms, and what it must keep.

mod common;

use common::sample;
use gleam_core::clock::NoClock;
use gleam_core::compose::blend::LOG_EPS;
use gleam_core::compose::fast::FastComposer;
use gleam_core::compose::geometric::{GeometricFill, REACH};
use gleam_core::compose::{Blend, ComposeParams, Composer, Composition, FillMode};
use gleam_core::cubemap::{texel_solid_angle, Cubemap};
use gleam_core::geom::fibonacci_sphere;
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::rng::Rng;
use gleam_core::sampling::Sample;

/// Random texels over six decades, about `frac` of them reached; each hole
/// holds the value of a reached texel near it, as a nearest fill leaves it.
fn random_map(res: usize, frac: f64, seed: u64) -> Composition {
    let mut rng = Rng::new(seed);
    let n = 6 * res * res;
    let reached: Vec<bool> = (0..n).map(|_| rng.uniform() < frac).collect();
    let mut texels: Vec<Vec3> = (0..n)
        .map(|_| {
            let l = 10f32.powf(6.0 * rng.uniform() as f32 - 3.0);
            Vec3::new(l * (0.5 + rng.uniform() as f32), l, l * (0.5 + rng.uniform() as f32))
        })
        .collect();
    for k in 0..n {
        if !reached[k] {
            // The first reached texel along the row, else keep the random value.
            let row = k / res * res;
            if let Some(r) = (row..row + res).find(|&r| reached[r]) {
                texels[k] = texels[r];
            }
        }
    }
    let mut c = Composition::empty();
    c.cubemap = Cubemap { res, texels };
    c.reached = reached;
    c
}

fn omega(res: usize, k: usize) -> f64 {
    let per = res * res;
    texel_solid_angle(k % per % res, k % per / res, res)
}

fn energy(c: &Composition) -> DVec3 {
    c.cubemap.texels.iter().enumerate().map(|(k, t)| t.as_dvec3() * omega(c.cubemap.res, k)).sum()
}

/// The module's formula, read from its documentation and written here
/// again without its tables: plain loops over face coordinates, f64
/// throughout.
fn by_the_formula(c: &Composition) -> Vec<Vec3> {
    let res = c.cubemap.res;
    let u = &c.cubemap.texels;
    let at = |f: usize, j: usize, i: usize| (f * res + j) * res + i;
    let r = REACH as i64;
    let win = |f: usize, j: usize, i: usize| -> Vec<usize> {
        let mut w = Vec::new();
        for jj in (j as i64 - r)..=(j as i64 + r) {
            for ii in (i as i64 - r)..=(i as i64 + r) {
                if jj >= 0 && ii >= 0 && jj < res as i64 && ii < res as i64 && c.reached[at(f, jj as usize, ii as usize)] {
                    w.push(at(f, jj as usize, ii as usize));
                }
            }
        }
        w
    };
    let eps = f64::from(LOG_EPS);
    let n = 6 * res * res;
    // m: the bound of each reached texel.
    let mut m = vec![[0.0f64; 3]; n];
    // (hole, window, v, offer) of each hole.
    let mut holes = Vec::new();
    for f in 0..6 {
        for j in 0..res {
            for i in 0..res {
                let k = at(f, j, i);
                let w = win(f, j, i);
                if c.reached[k] {
                    for ch in 0..3 {
                        m[k][ch] = w.iter().map(|&x| f64::from(u[x][ch])).fold(0.0, f64::max);
                    }
                    continue;
                }
                if w.is_empty() {
                    continue;
                }
                let mut v = [0.0; 3];
                let mut offer = [0.0; 3];
                for ch in 0..3 {
                    let mean = w.iter().map(|&x| (1.0 + f64::from(u[x][ch]) / eps).ln()).sum::<f64>() / w.len() as f64;
                    let g = eps * (mean.exp() - 1.0);
                    v[ch] = g.min(f64::from(u[k][ch]));
                    let total: f64 = w.iter().map(|&x| omega(res, x) * (f64::from(u[x][ch]) - v[ch]).max(0.0)).sum();
                    offer[ch] = if total > 0.0 { omega(res, k) * (f64::from(u[k][ch]) - v[ch]) } else { 0.0 };
                }
                holes.push((k, w, v, offer));
            }
        }
    }
    let share = |x: usize, v: f64, ch: usize, w: &[usize]| {
        let a = |y: usize| omega(res, y) * (f64::from(u[y][ch]) - v).max(0.0);
        a(x) / w.iter().map(|&y| a(y)).sum::<f64>()
    };
    let mut offered = vec![[0.0f64; 3]; n];
    for (_, w, v, offer) in &holes {
        for &x in w {
            for ch in 0..3 {
                if offer[ch] > 0.0 {
                    offered[x][ch] += offer[ch] * share(x, v[ch], ch, w);
                }
            }
        }
    }
    let taken = |x: usize, ch: usize| {
        let room = omega(res, x) * (m[x][ch] - f64::from(u[x][ch]));
        if offered[x][ch] > room {
            room / offered[x][ch]
        } else {
            1.0
        }
    };
    let mut out: Vec<[f64; 3]> = u.iter().map(|t| [f64::from(t.x), f64::from(t.y), f64::from(t.z)]).collect();
    for (k, w, v, offer) in &holes {
        for ch in 0..3 {
            if offer[ch] > 0.0 {
                let mut given = 0.0;
                for &x in w {
                    let g = offer[ch] * share(x, v[ch], ch, w) * taken(x, ch);
                    out[x][ch] += g / omega(res, x);
                    given += g;
                }
                out[*k][ch] -= given / omega(res, *k);
            }
        }
    }
    out.iter().map(|t| Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32)).collect()
}

#[test]
fn the_pass_is_the_formula() {
    for (res, frac, seed) in [(4, 0.5, 1), (9, 0.3, 2), (16, 0.7, 3), (23, 0.45, 4)] {
        let mut c = random_map(res, frac, seed);
        let want = by_the_formula(&c);
        GeometricFill::default().apply(&mut c);
        let mut changed = 0;
        for (k, (a, b)) in c.cubemap.texels.iter().zip(&want).enumerate() {
            let tol = 2e-5 * b.max_element().max(1e-30);
            assert!(
                (*a - *b).abs().max_element() <= tol,
                "res {res}, texel {k} (reached {}): {a} against {b} by the formula, before {}",
                c.reached[k],
                random_map(res, frac, seed).cubemap.texels[k]
            );
            changed += usize::from(random_map(res, frac, seed).cubemap.texels[k] != *a);
        }
        // The check must have had something to check.
        assert!(changed > 0, "res {res}: the pass changed nothing");
    }
}

#[test]
fn the_energy_stays_and_no_peak_is_made() {
    for seed in 0..8u64 {
        let res = 8 + 5 * seed as usize;
        let before = random_map(res, 0.3 + 0.06 * seed as f64, 100 + seed);
        let mut after = random_map(res, 0.3 + 0.06 * seed as f64, 100 + seed);
        GeometricFill::default().apply(&mut after);
        let (e0, e1) = (energy(&before), energy(&after));
        let rel = ((e1 - e0) / e0).abs().max_element();
        assert!(rel < 1e-5, "seed {seed}: energy {e0} became {e1} ({rel:e})");
        let per = res * res;
        for k in 0..6 * per {
            let (b, a) = (before.cubemap.texels[k], after.cubemap.texels[k]);
            assert!(a.is_finite() && a.min_element() >= 0.0, "seed {seed}, texel {k}: {a}");
            if before.reached[k] {
                assert!(a.cmpge(b).all(), "seed {seed}: reached texel {k} darker, {b} to {a}");
                // Its bound: the largest reached value within REACH on its face.
                let (f, j, i) = (k / per, k % per / res, k % res);
                let mut m = Vec3::ZERO;
                for jj in j.saturating_sub(REACH)..(j + REACH + 1).min(res) {
                    for ii in i.saturating_sub(REACH)..(i + REACH + 1).min(res) {
                        let w = f * per + jj * res + ii;
                        if before.reached[w] {
                            m = m.max(before.cubemap.texels[w]);
                        }
                    }
                }
                assert!(a.cmple(m * (1.0 + 1e-6)).all(), "seed {seed}: texel {k} rose to {a}, above its bound {m}");
            } else {
                assert!(a.cmple(b).all(), "seed {seed}: hole {k} brighter, {b} to {a}");
            }
        }
    }
}

#[test]
fn equal_reached_texels_leave_the_map_as_it_is() {
    let res = 12;
    let c0 = Vec3::new(0.25, 1.0, 40.0);
    let mut rng = Rng::new(5);
    let reached: Vec<bool> = (0..6 * res * res).map(|_| rng.uniform() < 0.4).collect();
    let mut c = Composition::empty();
    c.cubemap = Cubemap { res, texels: vec![c0; 6 * res * res] };
    c.reached = reached;
    GeometricFill::default().apply(&mut c);
    for t in &c.cubemap.texels {
        assert!((*t - c0).abs().max_element() <= 1e-5 * c0.max_element(), "{t} against {c0}");
    }
}

/// One hole in a dark face, beside a bright texel `b`; a brighter texel at
/// `far` columns from the hole (outside its window) when given.
fn one_hole(res: usize, brighter_at: Option<usize>) -> (Composition, usize, usize) {
    let dark = Vec3::splat(0.1);
    let mut texels = vec![dark; 6 * res * res];
    let reached = vec![true; 6 * res * res];
    let (j, i) = (res / 2, res / 2);
    let hole = j * res + i;
    let bright = hole + 1;
    texels[bright] = Vec3::splat(10.0);
    texels[hole] = Vec3::splat(10.0); // the nearest fill gave it the bright value
    if let Some(far) = brighter_at {
        texels[hole + far] = Vec3::splat(40.0);
    }
    let mut reached = reached;
    reached[hole] = false;
    let mut c = Composition::empty();
    c.cubemap = Cubemap { res, texels };
    c.reached = reached;
    (c, hole, bright)
}

#[test]
fn a_hole_beside_one_bright_texel_gives_its_light_to_it() {
    // The window of the hole holds 48 reached texels: the bright one (10)
    // and 47 dark (0.1), so g = eps (exp(mean ln(1 + u / eps)) - 1), about
    // (10 * 0.1^47)^(1/48) = 0.110. The bright texel's bound is 40 (a texel
    // four columns from the hole, three from it), so it takes the whole
    // offer: its value rises by Omega_h (10 - g) / Omega_b, and the hole
    // falls to g. Nothing else changes.
    let res = 16;
    let (mut c, hole, bright) = one_hole(res, Some(REACH + 1));
    let before = c.cubemap.texels.clone();
    GeometricFill::default().apply(&mut c);
    let eps = f64::from(LOG_EPS);
    let mean = ((1.0 + 10.0 / eps).ln() + 47.0 * (1.0 + 0.1f32 as f64 / eps).ln()) / 48.0;
    let g = eps * (mean.exp() - 1.0);
    assert!((g - 0.110).abs() < 0.001, "g = {g}");
    let (oh, ob) = (omega(res, hole), omega(res, bright));
    let want_b = 10.0 + oh * (10.0 - g) / ob;
    assert_close!(c.cubemap.texels[hole].x, g, 1e-5 * g);
    assert_close!(c.cubemap.texels[bright].y, want_b, 1e-5 * want_b);
    let others = (0..before.len()).filter(|&k| k != hole && k != bright && c.cubemap.texels[k] != before[k]).count();
    assert_eq!(others, 0, "only the hole and the bright texel change");
}

#[test]
fn no_texel_is_raised_above_the_brightest_round_it() {
    // The same hole without the brighter texel: the bright one is its own
    // bound, so it has no room, the hole gives nothing and keeps 10.
    let (mut c, hole, bright) = one_hole(16, None);
    let before = c.cubemap.texels.clone();
    GeometricFill::default().apply(&mut c);
    assert_eq!(c.cubemap.texels, before, "nothing changes");
    assert_eq!(c.cubemap.texels[hole], Vec3::splat(10.0));
    assert_eq!(c.cubemap.texels[bright], Vec3::splat(10.0));
}

#[test]
fn the_fast_composer_runs_the_pass_on_its_exact_fill() {
    // FillMode::Geometric is the exact fill's output (the reference's
    // nearest sample in every hole, tested in compose.rs) with the pass
    // applied, for the linear and the log blend (the pass runs on the
    // blend, not on its log pass).
    let dirs = fibonacci_sphere(700);
    let s: Vec<Sample> = dirs.iter().enumerate().map(|(k, &d)| sample(d, Vec3::splat(0.05 + (k % 17) as f32 * (k % 5) as f32))).collect();
    for blend in [Blend::Linear, Blend::Log] {
        let p = ComposeParams { face_res: 32, radius: 1.0, sharpness: 2.0, fill: FillMode::Geometric, blend };
        let geo = FastComposer::default().compose(&s, &p, &mut NoClock).expect("compose");
        assert_eq!(FillMode::Geometric.base(), FillMode::Exact);
        let mut want = FastComposer::default().compose(&s, &ComposeParams { fill: FillMode::Exact, ..p }, &mut NoClock).expect("compose");
        let holes = want.reached.iter().filter(|r| !**r).count();
        assert!(holes > 1000, "{blend:?}: the samples leave holes ({holes})");
        GeometricFill::default().apply(&mut want);
        assert_eq!(geo.reached, want.reached);
        assert_eq!(geo.cubemap.texels, want.cubemap.texels, "{blend:?}");
        assert_ne!(
            want.cubemap.texels,
            FastComposer::default()
                .compose(&s, &ComposeParams { fill: FillMode::Exact, ..p }, &mut NoClock)
                .expect("compose")
                .cubemap
                .texels,
            "{blend:?}: the pass changed something"
        );
    }
}

#[test]
fn extreme_values_stay_finite_and_keep_their_energy() {
    // Zeros, denormal-scale values, the readers' cap (1e12) and values near
    // f32::MAX (a log blend's clamp) side by side.
    let res = 10;
    let values = [0.0, 1e-30, 1e-6, 0.18, 1e12, 3e38];
    let mut rng = Rng::new(9);
    let n = 6 * res * res;
    let reached: Vec<bool> = (0..n).map(|_| rng.uniform() < 0.5).collect();
    let texels: Vec<Vec3> = (0..n)
        .map(|_| Vec3::new(values[rng.next_u64() as usize % 6], values[rng.next_u64() as usize % 6], values[rng.next_u64() as usize % 6]))
        .collect();
    let mut c = Composition::empty();
    c.cubemap = Cubemap { res, texels };
    c.reached = reached;
    let e0 = energy(&c);
    GeometricFill::default().apply(&mut c);
    assert!(c.cubemap.texels.iter().all(|t| t.is_finite() && t.min_element() >= 0.0), "a value left the finite non-negative range");
    let e1 = energy(&c);
    assert!(((e1 - e0) / e0).abs().max_element() < 1e-5, "energy {e0} became {e1}");
}
