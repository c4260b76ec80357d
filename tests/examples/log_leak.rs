//! Where the fast composer's log error exceeds the plain unwrap's, for HDR
//! views of one map: docs/results.md, "Esplanade's log error: small bright
//! spots spread over their pixel's footprint" (stop 36).
//!
//! ```text
//! cargo run --release -p gleam-sim --example log_leak -- MAP TURN VIEWS [MAPS_DIR]
//! ```
//!
//! Prints both log RMSEs (`unwrap`'s settings, every ball pixel, the 64x32
//! comparison grid of `gleam_core::metrics`), their squared parts by the
//! angle of each comparison cell from the brightest true cell, and the
//! cells where fast's part exceeds the plain unwrap's the most, with the
//! samples nearest the worst three, how many samples are less reliable than
//! each (the reliability falls towards the ball's rim) and the brightest
//! value of the true map near each.

use anyhow::Context;
use gleam_core::baseline::plain_cells;
use gleam_core::compose::ComposerKind;
use gleam_core::geom::{equirect_to_dir, luminance};
use gleam_core::glam::Vec3;
use gleam_core::sphere::EquirectMap;
use gleam_sim::eval::{render_views, yaw_shifted, CaptureKind};

/// The comparison grid, as `estimator-error`'s.
const W: usize = 64;
const H: usize = 32;
/// Upper ends of the bands of angle from the brightest cell, degrees.
const BANDS: [f32; 7] = [3.0, 6.0, 10.0, 20.0, 45.0, 90.0, 180.0];

fn arg<T: std::str::FromStr>(args: &[String], i: usize, what: &str) -> anyhow::Result<T> {
    let a = args.get(i).with_context(|| format!("argument {i} ({what}) is missing: MAP TURN VIEWS [MAPS_DIR]"))?;
    a.parse().map_err(|_| anyhow::anyhow!("{what}: {a:?} is not valid"))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let name: String = arg(&args, 1, "map")?;
    let turn: usize = arg(&args, 2, "turn")?;
    let n: usize = arg(&args, 3, "views")?;
    let dir = args
        .get(4)
        .map_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/envmaps"), std::path::PathBuf::from);
    let path = dir.join(format!("{name}.exr"));
    let (stored, _) = gleam_peer::files::read_env_map(&path).with_context(|| format!("map {}", path.display()))?;
    anyhow::ensure!(turn < stored.width, "turn {turn}: below the map's width {}", stored.width);
    anyhow::ensure!((1..=64).contains(&n), "views {n}: 1 to 64");
    let env = yaw_shifted(&stored, turn);
    let views = render_views(&env, n, CaptureKind::Hdr, None, 1);
    let policy = gleam_peer::unwrap::still_views_default()?;
    let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
    let cells = plain_cells(&pairs, W);
    let count = cells.count.clone();
    let plain = cells.into_map();
    let (est, _, _, _) = gleam_peer::unwrap::estimate_views(&views, &policy, ComposerKind::Fast)?;
    let cube = &est.composition.cubemap;
    let reduce = |m: EquirectMap| m.area_average(W, H).context("the map cannot be reduced to 64x32");
    let fast = reduce(EquirectMap::from_fn(env.width, env.height, |d| cube.sample_nearest(d)))?;
    let truth = reduce(env.clone())?;
    let four_pi = 4.0 * std::f64::consts::PI;
    let omega = |c: usize| gleam_core::geom::equirect_row_solid_angle(c / W, W, H) / four_pi;
    let mean_y = (0..W * H).map(|c| omega(c) * f64::from(luminance(truth.pixels[c]))).sum::<f64>();
    // The metric's log: `ln(max(Y, 0) + 1e-3 mean)`.
    let log = |v: Vec3| (f64::from(luminance(v)).max(0.0) + 1e-3 * mean_y).ln();
    let centre = |c: usize| equirect_to_dir(((c % W) as f32 + 0.5) / W as f32, ((c / W) as f32 + 0.5) / H as f32);
    let angle = |a: Vec3, b: Vec3| a.dot(b).clamp(-1.0, 1.0).acos().to_degrees();
    let brightest = (0..W * H).max_by(|&x, &y| luminance(truth.pixels[x]).total_cmp(&luminance(truth.pixels[y]))).context("empty map")?;
    let sun = centre(brightest);
    let mut bands = [(0.0f64, 0.0f64, 0.0f64); BANDS.len()];
    let mut rows = Vec::with_capacity(W * H);
    for c in 0..W * H {
        let t = log(truth.pixels[c]);
        let (p, f) = (omega(c) * (log(plain.pixels[c]) - t).powi(2), omega(c) * (log(fast.pixels[c]) - t).powi(2));
        let a = angle(sun, centre(c));
        let b = BANDS.iter().position(|&hi| a < hi).unwrap_or(BANDS.len() - 1);
        bands[b].0 += omega(c);
        bands[b].1 += p;
        bands[b].2 += f;
        rows.push((f - p, c, a));
    }
    let (sp, sf): (f64, f64) = bands.iter().fold((0.0, 0.0), |s, b| (s.0 + b.1, s.1 + b.2));
    println!(
        "{name}+{turn}, {n} HDR views: log RMSE plain {:.4}, fast {:.4}; brightest cell ({}, {}) luminance {:.1} (mean {:.3})",
        sp.sqrt(),
        sf.sqrt(),
        brightest % W,
        brightest / W,
        luminance(truth.pixels[brightest]),
        mean_y
    );
    println!("| degrees from the brightest cell | area (of the sphere) | plain: part of log RMSE² | fast |\n|---|---|---|---|");
    let mut lo = 0.0;
    for (hi, b) in BANDS.iter().zip(&bands) {
        println!("| {lo} to {hi} | {:.4} | {:.5} | {:.5} |", b.0, b.1, b.2);
        lo = *hi;
    }
    rows.sort_by(|x, y| y.0.total_cmp(&x.0));
    println!("\ncells where fast's part exceeds the plain unwrap's most:");
    for &(d, c, a) in rows.iter().take(8) {
        println!(
            "  cell ({}, {}): {} ball pixels, truth {:.3}, plain {:.3}, fast {:.3}; excess {:.5}; {a:.1} deg from the brightest",
            c % W,
            c / W,
            count[c],
            luminance(truth.pixels[c]),
            luminance(plain.pixels[c]),
            luminance(fast.pixels[c]),
            d
        );
    }
    let (live, _, _, _, _) = gleam_peer::unwrap::sample_views(&views, &policy)?;
    let env_dirs = EquirectMap::from_fn(env.width, env.height, |d| d).pixels;
    // Where a sample lies on the ball: the share of the samples less reliable
    // than it (the reliability falls towards the ball's rim).
    let mut reliabilities: Vec<f32> = live.iter().map(|s| s.reliability).collect();
    reliabilities.sort_by(f32::total_cmp);
    let below = |r: f32| 100.0 * reliabilities.partition_point(|&x| x < r) as f64 / reliabilities.len() as f64;
    for &(_, c, _) in rows.iter().take(3) {
        let cd = centre(c);
        let mut near: Vec<_> = live.iter().filter(|s| angle(s.dir, cd) < 6.0).collect();
        near.sort_by(|a, b| luminance(b.radiance).total_cmp(&luminance(a.radiance)));
        println!("  the brightest samples within 6 deg of cell ({}, {})'s centre:", c % W, c / W);
        for s in near.iter().take(3) {
            let peak = env_dirs
                .iter()
                .zip(&env.pixels)
                .filter(|(d, _)| angle(**d, s.dir) < 1.5)
                .map(|(_, p)| luminance(*p))
                .fold(0.0f32, f32::max);
            println!(
                "    {:.2} deg from it: luminance {:.1} over {:.2e} sr, {:.1} % of the samples less reliable; the true map's brightest pixel within 1.5 deg of the sample: {peak:.1}",
                angle(s.dir, cd),
                luminance(s.radiance),
                s.footprint_sr,
                below(s.reliability)
            );
        }
    }
    Ok(())
}
