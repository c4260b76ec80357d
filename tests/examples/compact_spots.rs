//! Small bright spots kept in one texel, tried at stop 36 on one HDR view
//! and not kept: docs/results.md, "Esplanade's log error: small bright
//! spots spread over their pixel's footprint".
//!
//! ```text
//! cargo run --release -p gleam-sim --example compact_spots -- MAPS TURNS [MAPS_DIR]
//! ```
//!
//! For each map (comma-separated) and turn, one HDR view, every ball pixel,
//! `unwrap`'s settings: a sample brighter than `k` times the median of the
//! samples within 2.2 footprint radii of it keeps only that median's share
//! of its light; the rest (`(L - L median / Y) Omega`, `Y` its luminance)
//! goes into the cube texel its direction falls in, added to the estimate
//! composed from the samples so changed, and to its SH. Prints the plain
//! unwrap's log RMSE and SH irradiance error, `unwrap`'s, and the variant's
//! for each `k`, with the number of samples it changed.

use anyhow::Context;
use gleam_core::baseline::plain_unwrap;
use gleam_core::clock::NoClock;
use gleam_core::compose::ComposerKind;
use gleam_core::cubemap::{face_texel, try_dir_to_face, CubeGeometry, Cubemap};
use gleam_core::estimate::Estimator;
use gleam_core::geom::luminance;
use gleam_core::glam::Vec3;
use gleam_core::metrics::GroundTruth;
use gleam_core::sh::Sh9;
use gleam_core::sphere::CubeView;
use gleam_sim::eval::{render_views, yaw_shifted, CaptureKind};

/// The factors `k` over the neighbours' median.
const K: [f32; 4] = [4.0, 8.0, 16.0, 64.0];

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "MAPS TURNS [MAPS_DIR]";
    let maps: Vec<&str> = args.get(1).with_context(|| format!("maps missing: {usage}"))?.split(',').collect();
    let turns = args.get(2).with_context(|| format!("turns missing: {usage}"))?;
    let turns: Vec<usize> =
        turns.split(',').map(|t| t.parse().map_err(|_| anyhow::anyhow!("turn {t:?} is not a number"))).collect::<anyhow::Result<_>>()?;
    let dir = args
        .get(3)
        .map_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/envmaps"), std::path::PathBuf::from);
    println!("| map | plain: log RMSE, SH | unwrap | {} |", K.map(|k| format!("k = {k} (samples changed)")).join(" | "));
    println!("|---|---|---|{}", "---|".repeat(K.len()));
    for m in maps {
        let path = dir.join(format!("{m}.exr"));
        let (stored, _) = gleam_peer::files::read_env_map(&path).with_context(|| format!("map {}", path.display()))?;
        for &turn in &turns {
            anyhow::ensure!(turn < stored.width, "turn {turn}: below the map's width {}", stored.width);
            let env = yaw_shifted(&stored, turn);
            let truth = GroundTruth::new(env.clone(), 64)?;
            let views = render_views(&env, 1, CaptureKind::Hdr, None, 1);
            let policy = gleam_peer::unwrap::still_views_default()?;
            let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
            let plain = truth.evaluate_reduced(&plain_unwrap(&pairs, 64));
            let (live, _, _, now, _) = gleam_peer::unwrap::sample_views(&views, &policy)?;
            let mut est = Estimator::new(policy, ComposerKind::Fast);
            let base = truth.evaluate_estimate(&est.estimate(&live, now, &mut NoClock)?);
            let median: Vec<Option<f32>> = live
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let reach = (2.2 * (s.footprint_sr / std::f32::consts::PI).sqrt()).cos();
                    let mut y: Vec<f32> = live
                        .iter()
                        .enumerate()
                        .filter(|(j, o)| *j != i && o.dir.dot(s.dir) > reach)
                        .map(|(_, o)| luminance(o.radiance))
                        .collect();
                    y.sort_by(f32::total_cmp);
                    y.get(y.len() / 2).copied()
                })
                .collect();
            let res = policy.face_res;
            let geometry = CubeGeometry::new(res);
            let mut line =
                format!("| {m}+{turn} | {:.4}, {:.4} | {:.4}, {:.4} |", plain.log_rmse, plain.sh_max_rel, base.log_rmse, base.sh_max_rel);
            for k in K {
                let mut changed = live.clone();
                let mut spots = vec![Vec3::ZERO; 6 * res * res];
                let mut count = 0;
                for (s, md) in changed.iter_mut().zip(&median) {
                    let y = luminance(s.radiance);
                    let Some(md) = *md else { continue };
                    if y > 0.0 && y > k * md {
                        count += 1;
                        let keep = s.radiance * (md / y);
                        let (face, sc, tc) = try_dir_to_face(s.dir).context("a sample's direction is not on the cube")?;
                        let (i, j) = face_texel(sc, tc, res);
                        let t = (face as usize * res + j) * res + i;
                        spots[t] += (s.radiance - keep) * s.footprint_sr / geometry.solid_angle_of(t);
                        s.radiance = keep;
                    }
                }
                let mut e = est.estimate(&changed, now, &mut NoClock)?;
                let add = Sh9::project_cube(&CubeView { map: &Cubemap { res, texels: spots.clone() }, geometry: &geometry });
                for (c, a) in e.sh.coeffs.iter_mut().zip(add.coeffs) {
                    *c += a;
                }
                for (t, a) in e.composition.cubemap.texels.iter_mut().zip(&spots) {
                    *t += *a;
                }
                let r = truth.evaluate_estimate(&e);
                line += &format!(" {:.4}, {:.4} ({count}) |", r.log_rmse, r.sh_max_rel);
            }
            println!("{line}");
        }
    }
    Ok(())
}
