//! Variants of the irradiance of several views (`gleam_core::compose::detail`),
//! tried at stop 36 and not kept: docs/results.md, "Tried at stop 36, not
//! kept: other irradiances of several views". Kept so that its figures can
//! be measured again:
//!
//! ```text
//! cargo run --release -p gleam-sim --example blend_variants -- \
//!     MAPS TURNS VIEWS CAPTURES [MAPS_DIR] > out.txt
//! python3 docs/results/blend-variants.py out.txt
//! ```
//!
//! `MAPS` are map names, `TURNS` columns each map is turned by, `VIEWS` view
//! counts (2 or more), `CAPTURES` `HDR` and/or `8-bit`, each comma-separated;
//! `MAPS_DIR` defaults to `../shared/data/envmaps`. For each configuration
//! it prints one line: the plain unwrap's SH irradiance error, then each
//! variant's (the same views, every ball pixel, stop 36's `unwrap` settings:
//! since stop 37 `unwrap` takes the log blend where views overlap, which this
//! program leaves out, `Policy::overlap_blend` none), and last that `unwrap`'s
//! own figure, which must equal the `blend` column (a check that the
//! variants start from what it computes).
//!
//! The variants, with `D` the joint composition of all views' samples,
//! `V_s`, `R_s` and the block mask as in `compose::detail`, and `B` the
//! blend committed at stop 35:
//! - `joint`: `D`; `blend`: `B`;
//! - `switch-T`: in each block of `BLEND_BLOCK`² texels where the energies of
//!   the views that saw it differ by more than a factor `T`, `D`, else `B`;
//! - `best-T`: the same, with the view whose reliabilities sum highest in the
//!   block instead of `D`;
//! - `sharp-g`: `B` with each source's weight map composed from
//!   `r_i w_i^g` (`w_i` the sample's sharpness weight over the largest)
//!   instead of `r_i`;
//! - `mix-a`: `a D + (1 - a) B`.

use anyhow::{bail, Context};
use gleam_core::baseline::plain_unwrap;
use gleam_core::clock::NoClock;
use gleam_core::compose::detail::{block_of, BLEND_BLOCK};
use gleam_core::compose::{sharpness_weight, ComposeParams, ComposerKind, Composition, FillMode};
use gleam_core::cubemap::{CubeGeometry, Cubemap};
use gleam_core::geom::luminance;
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::metrics::GroundTruth;
use gleam_core::sampling::Sample;
use gleam_core::sh::Sh9;
use gleam_core::sphere::CubeView;
use gleam_sim::eval::{render_views, yaw_shifted, CaptureKind};
use std::collections::BTreeMap;

/// The factors of `switch-T` and `best-T`.
const SWITCH: [f64; 5] = [1.5, 2.0, 3.0, 4.0, 8.0];
/// The exponents of `sharp-g`.
const SHARP: [f32; 3] = [0.25, 0.5, 1.0];
/// The weights of `mix-a`.
const MIX: [f32; 3] = [0.25, 0.5, 0.75];

/// Comma-separated values of argument `index`, named `what` in errors.
fn list<T: std::str::FromStr>(args: &[String], index: usize, what: &str) -> anyhow::Result<Vec<T>> {
    let a = args.get(index).with_context(|| format!("argument {index} ({what}) is missing: MAPS TURNS VIEWS CAPTURES [MAPS_DIR]"))?;
    a.split(',').map(|s| s.parse().map_err(|_| anyhow::anyhow!("{what}: {s:?} is not valid"))).collect()
}

/// One source's parts: its map, where it saw (by block), its energy and
/// reliability sum per block.
struct Source {
    map: Composition,
    seen: Vec<bool>,
    energy: Vec<f64>,
    reliability: Vec<f64>,
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let maps: Vec<String> = list(&args, 1, "maps")?;
    let turns: Vec<usize> = list(&args, 2, "turns")?;
    let counts: Vec<usize> = list(&args, 3, "views")?;
    let names: Vec<String> = list(&args, 4, "captures")?;
    let caps = names
        .iter()
        .map(|n| CaptureKind::from_name(n).with_context(|| format!("capture {n:?}: HDR or 8-bit")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    if counts.iter().any(|&n| n < 2) {
        bail!("views: each count must be 2 or more (the blend is for several views)");
    }
    let dir = args
        .get(5)
        .map_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/envmaps"), std::path::PathBuf::from);
    let mut header =
        vec!["map".to_string(), "turn".into(), "views".into(), "capture".into(), "plain".into(), "joint".into(), "blend".into()];
    header.extend(SWITCH.iter().map(|t| format!("switch-{t}")));
    header.extend(SWITCH.iter().map(|t| format!("best-{t}")));
    header.extend(SHARP.iter().map(|g| format!("sharp-{g}")));
    header.extend(MIX.iter().map(|a| format!("mix-{a}")));
    header.push("unwrap".into());
    println!("{}", header.join(" "));
    for m in &maps {
        let path = dir.join(format!("{m}.exr"));
        let (stored, _) = gleam_peer::files::read_env_map(&path).with_context(|| format!("map {}", path.display()))?;
        for &turn in &turns {
            let env = yaw_shifted(&stored, turn);
            let truth = GroundTruth::new(env.clone(), 64)?;
            for &cap in &caps {
                for &n in &counts {
                    let row = configuration(&truth, &env, n, cap)?;
                    let figures: Vec<String> = row.iter().map(|x| format!("{x:.5}")).collect();
                    println!("{m} {turn} {n} {} {}", cap.name(), figures.join(" "));
                }
            }
        }
    }
    Ok(())
}

/// The figures of one configuration, in the header's order.
fn configuration(truth: &GroundTruth, env: &gleam_core::sphere::EquirectMap, n: usize, cap: CaptureKind) -> anyhow::Result<Vec<f32>> {
    let views = render_views(env, n, cap, None, 1);
    // Stop 36's `unwrap`: the linear blend where views overlap too (module docs).
    let policy = gleam_core::policy::Policy { overlap_blend: None, ..gleam_peer::unwrap::still_views_default()? };
    let (est, _, _, _) = gleam_peer::unwrap::estimate_views(&views, &policy, ComposerKind::Fast)?;
    let unwrap = truth.evaluate_estimate(&est).sh_max_rel;
    let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
    let plain = truth.evaluate_reduced(&plain_unwrap(&pairs, 64)).sh_max_rel;
    let (live, _, _, _, _) = gleam_peer::unwrap::sample_views(&views, &policy)?;
    let params = policy.compose_params();
    let res = params.face_res;
    let geometry = CubeGeometry::new(res);
    let mut composer = ComposerKind::Fast.build();
    let (kept, left_out) = gleam_core::compose::bound::apply(&live, res, params.radius);
    if left_out > 0 {
        bail!("the bound rule left {left_out} samples out: the blend is not used there");
    }
    let mut compose = |s: &[Sample], p: &ComposeParams| -> anyhow::Result<Composition> {
        let mut c = Composition::empty();
        composer.compose_as_given(s, p, &mut NoClock, &mut c)?;
        Ok(c)
    };
    let dense = compose(&kept, &params)?.cubemap.texels;
    let mut by: BTreeMap<u32, Vec<Sample>> = BTreeMap::new();
    for s in kept.iter() {
        by.entry(s.source).or_default().push(*s);
    }
    let pyramid = ComposeParams { fill: FillMode::Pyramid, ..params };
    let nt = 6 * res * res;
    let nb = 6 * res.div_ceil(BLEND_BLOCK).pow(2);
    let largest = kept.iter().map(|s| sharpness_weight(s, res, &params)).fold(0.0f32, f32::max);
    let mut sources = Vec::new();
    // Per weight (the reliability, then each `sharp-g`), the blend's sums.
    let mut sums = vec![(vec![DVec3::ZERO; nt], vec![0.0f64; nt]); 1 + SHARP.len()];
    for own in by.values() {
        let map = compose(own, &params)?;
        let mut seen = vec![false; nb];
        for (k, _) in map.reached.iter().enumerate().filter(|(_, r)| **r) {
            seen[block_of(k, res)] = true;
        }
        let (mut energy, mut reliability) = (vec![0.0f64; nb], vec![0.0f64; nb]);
        for (w, sum) in std::iter::once(0.0).chain(SHARP).zip(sums.iter_mut()) {
            let marks: Vec<Sample> = own
                .iter()
                .map(|s| {
                    let f = if w == 0.0 { 1.0 } else { (sharpness_weight(s, res, &params) / largest).powf(w).max(1e-20) };
                    Sample { radiance: Vec3::splat(s.reliability * f), ..*s }
                })
                .collect();
            let r = compose(&marks, &pyramid)?.cubemap.texels;
            for (k, (rk, v)) in r.iter().zip(&map.cubemap.texels).enumerate() {
                let b = block_of(k, res);
                if w == 0.0 {
                    energy[b] += f64::from(geometry.solid_angle_of(k)) * f64::from(luminance(*v));
                    reliability[b] += f64::from(rk.x);
                }
                if seen[b] {
                    sum.0[k] += f64::from(rk.x) * v.as_dvec3();
                    sum.1[k] += f64::from(rk.x);
                }
            }
        }
        sources.push(Source { map, seen, energy, reliability });
    }
    let maps: Vec<Vec<Vec3>> = sums
        .iter()
        .map(|(num, den)| (0..nt).map(|k| if den[k] > 0.0 { (num[k] / den[k]).as_vec3() } else { dense[k] }).collect())
        .collect();
    let blend = &maps[0];
    let err =
        |texels: Vec<Vec3>| truth.sh_irradiance_error(&Sh9::project_cube(&CubeView { map: &Cubemap { res, texels }, geometry: &geometry }));
    // Per block, the largest over the smallest energy of the views that saw
    // it, and the view whose reliabilities sum highest there.
    let spread: Vec<f64> = (0..nb)
        .map(|b| {
            let e: Vec<f64> = sources.iter().filter(|s| s.seen[b]).map(|s| s.energy[b]).collect();
            let (lo, hi) = e.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            match e.len() {
                0 | 1 => 1.0,
                _ if lo > 0.0 => hi / lo,
                _ => f64::INFINITY,
            }
        })
        .collect();
    let best: Vec<usize> = (0..nb)
        .map(|b| {
            let seen = sources.iter().enumerate().filter(|(_, s)| s.seen[b]);
            seen.max_by(|x, y| x.1.reliability[b].total_cmp(&y.1.reliability[b])).map_or(0, |(i, _)| i)
        })
        .collect();
    let mut row = vec![plain, err(dense.clone()), err(blend.clone())];
    for t in SWITCH {
        row.push(err((0..nt).map(|k| if spread[block_of(k, res)] > t { dense[k] } else { blend[k] }).collect()));
    }
    for t in SWITCH {
        row.push(err((0..nt)
            .map(|k| {
                let b = block_of(k, res);
                if spread[b] > t {
                    sources[best[b]].map.cubemap.texels[k]
                } else {
                    blend[k]
                }
            })
            .collect()));
    }
    for m in &maps[1..] {
        row.push(err(m.clone()));
    }
    for a in MIX {
        row.push(err((0..nt).map(|k| a * dense[k] + (1.0 - a) * blend[k]).collect()));
    }
    row.push(unwrap);
    Ok(row)
}
