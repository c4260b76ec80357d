//! `gleam-sim report`: estimation error against the time it costs, over
//! policies, viewpoints, composers and static or dynamic lighting, on real
//! maps; every point a classroom run over real QUIC on loopback.
//!
//! Per point: the ground-truth error (mean over the peers of the final
//! estimate's log-radiance RMSE, and the mean over every estimate scored
//! during the run), and the time it costs: mean composition time, measured
//! update interval, end-to-end latency (capture at one peer to the first
//! composed map of another that uses it), and for dynamic lighting the time to
//! recover after the lamp switches. Writes `error-vs-runtime.md`, `.json` and
//! `.svg` (error against composition time, log scale, Pareto front marked).

use crate::classroom::{render_scene, run_in, ClassroomConfig};
use anyhow::{Context, Result};
use gleam_core::compose::ComposerKind;
use gleam_core::policy::Policy;
use gleam_core::sphere::EquirectMap;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The sweep.
#[derive(Debug, Clone)]
pub struct ReportConfig {
    /// Directory of the maps.
    pub maps_dir: PathBuf,
    /// Map names (file stems).
    pub maps: Vec<String>,
    /// Named policies.
    pub policies: Vec<(String, Policy)>,
    /// Numbers of viewpoints.
    pub viewpoints: Vec<usize>,
    /// Composers.
    pub composers: Vec<ComposerKind>,
    /// Static (false) and/or dynamic (true).
    pub lighting: Vec<bool>,
    /// Seconds a static run.
    pub static_s: f64,
    /// Seconds a dynamic run.
    pub dynamic_s: f64,
    /// Output directory.
    pub out: PathBuf,
}

/// The default policies: Table 1 plus custom points between and beyond them.
#[must_use]
pub fn default_policies() -> Vec<(String, Policy)> {
    let mut v: Vec<(String, Policy)> =
        gleam_core::policy::PRESETS.iter().filter_map(|n| Policy::preset(n).ok().map(|p| (n.to_string(), p))).collect();
    v.push(("C-1000/300/96".into(), Policy::custom(1000, 300, 96)));
    v.push(("C-250/200/32".into(), Policy::custom(250, 200, 32)));
    v.push(("C-4000/800/128".into(), Policy::custom(4000, 800, 128)));
    v
}

/// The figures of a point (of one map, or averaged over maps).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Figures {
    /// Mean over peers of the final estimate's log RMSE.
    pub final_log_rmse: f64,
    /// Mean over peers of the mean log RMSE of every scored estimate.
    pub run_log_rmse: f64,
    /// Mean SH irradiance max relative error of the final estimates.
    pub sh_max_rel: f64,
    /// Mean coverage.
    pub coverage: f64,
    /// Mean composition time, ms.
    pub compose_ms: f64,
    /// Mean update interval, ms.
    pub update_interval_ms: f64,
    /// Mean over peers of the end-to-end latency p50, ms (NaN with one peer).
    pub e2e_p50_ms: f64,
    /// Mean over peers of the end-to-end latency p99, ms.
    pub e2e_p99_ms: f64,
    /// Mean recovery time after the lamp switches, ms (dynamic; NaN when static or never).
    pub recovery_ms: f64,
}

/// What a point was measured with (all but the map).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Setting {
    /// Policy name.
    pub policy: String,
    /// Viewpoints.
    pub viewpoints: usize,
    /// Composer.
    pub composer: &'static str,
    /// Dynamic lighting.
    pub dynamic: bool,
}

/// One measured point.
#[derive(Debug, Clone, Serialize)]
pub struct Point {
    /// Map.
    pub map: String,
    /// Policy, viewpoints, composer, lighting.
    #[serde(flatten)]
    pub setting: Setting,
    /// The figures.
    #[serde(flatten)]
    pub figures: Figures,
    /// Switches after which some peer never recovered.
    pub never_recovered: usize,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| if x.is_finite() { (s + x, n + 1) } else { (s, n) });
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Runs the sweep, with a progress bar.
pub fn run(cfg: &ReportConfig) -> Result<Vec<Point>> {
    let total = cfg.maps.len() * cfg.policies.len() * cfg.viewpoints.len() * cfg.composers.len() * cfg.lighting.len();
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} (eta {eta}) {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut points = Vec::new();
    for map in &cfg.maps {
        let path = cfg.maps_dir.join(format!("{map}.exr"));
        let (env, _) = gleam_peer::files::read_env_map(&path)?;
        let env = downsample(&env, 256);
        for &dynamic in &cfg.lighting {
            for &n in &cfg.viewpoints {
                let mut base = ClassroomConfig::new(env.clone(), map);
                base.viewpoints = n;
                base.dynamic = dynamic;
                base.frame_size = (240, 180);
                base.duration = Duration::from_secs_f64(if dynamic { cfg.dynamic_s } else { cfg.static_s });
                let scene = render_scene(&base)?;
                for (pname, policy) in &cfg.policies {
                    for &composer in &cfg.composers {
                        bar.set_message(format!("{map} {pname} N={n} {} {}", composer.name(), if dynamic { "dynamic" } else { "static" }));
                        let mut c = base.clone();
                        c.policy = *policy;
                        c.composer = composer;
                        let r = run_in(&c, &scene).with_context(|| format!("{map} {pname} N={n}"))?;
                        let rec: Vec<f64> = r.peers.iter().flat_map(|p| p.recovery_ms.iter().filter_map(|x| *x)).collect();
                        let never = r.peers.iter().map(|p| p.recovery_ms.iter().filter(|x| x.is_none()).count()).sum();
                        points.push(Point {
                            map: map.clone(),
                            setting: Setting { policy: pname.clone(), viewpoints: n, composer: composer.name(), dynamic },
                            figures: Figures {
                                final_log_rmse: mean(r.peers.iter().filter_map(|p| p.error.map(|e| e.log_rmse as f64))),
                                run_log_rmse: mean(r.peers.iter().map(|p| p.mean_log_rmse)),
                                sh_max_rel: mean(r.peers.iter().filter_map(|p| p.error.map(|e| e.sh_max_rel as f64))),
                                coverage: r.mean_coverage(),
                                compose_ms: mean(r.peers.iter().map(|p| p.compose_ms)),
                                update_interval_ms: mean(r.peers.iter().map(|p| p.update_interval_ms)),
                                e2e_p50_ms: mean(r.peers.iter().filter_map(|p| p.e2e_latency_ms.map(|l| l.0 as f64))),
                                e2e_p99_ms: mean(r.peers.iter().filter_map(|p| p.e2e_latency_ms.map(|l| l.1 as f64))),
                                recovery_ms: if dynamic { mean(rec.into_iter()) } else { f64::NAN },
                            },
                            never_recovered: never,
                        });
                        bar.inc(1);
                    }
                }
            }
        }
    }
    bar.finish_with_message("done");
    Ok(points)
}

/// Box-filters a map to `width` (maps are 512 wide; the truth needs a width
/// divisible by the comparison width, and smaller maps render faster).
fn downsample(env: &EquirectMap, width: usize) -> EquirectMap {
    if env.width <= width || env.width % width != 0 {
        return env.clone();
    }
    let f = env.width / width;
    let (w, h) = (width, env.height / f);
    let mut px = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            let mut acc = gleam_core::glam::Vec3::ZERO;
            for y in 0..f {
                for x in 0..f {
                    acc += env.pixels[(j * f + y) * env.width + i * f + x];
                }
            }
            px.push(acc / (f * f) as f32);
        }
    }
    EquirectMap { width: w, height: h, pixels: px }
}

/// A point averaged over maps.
#[derive(Debug, Clone, Serialize)]
pub struct Aggregate {
    /// Policy, viewpoints, composer, lighting.
    #[serde(flatten)]
    pub setting: Setting,
    /// Means over the maps.
    #[serde(flatten)]
    pub figures: Figures,
    /// On the Pareto front of error against composition time (within its lighting).
    pub pareto: bool,
}

/// Averages over maps and marks the Pareto front (lower error and lower
/// composition time dominate), separately for static and dynamic lighting.
#[must_use]
pub fn aggregate(points: &[Point]) -> Vec<Aggregate> {
    let mut keys: Vec<&Setting> = Vec::new();
    for p in points {
        if !keys.contains(&&p.setting) {
            keys.push(&p.setting);
        }
    }
    let mut out: Vec<Aggregate> = keys
        .into_iter()
        .map(|setting| {
            let sel: Vec<&Point> = points.iter().filter(|p| &p.setting == setting).collect();
            let m = |f: &dyn Fn(&Figures) -> f64| mean(sel.iter().map(|p| f(&p.figures)));
            Aggregate {
                figures: Figures {
                    final_log_rmse: m(&|p| p.final_log_rmse),
                    run_log_rmse: m(&|p| p.run_log_rmse),
                    sh_max_rel: m(&|p| p.sh_max_rel),
                    coverage: m(&|p| p.coverage),
                    compose_ms: m(&|p| p.compose_ms),
                    update_interval_ms: m(&|p| p.update_interval_ms),
                    e2e_p50_ms: m(&|p| p.e2e_p50_ms),
                    e2e_p99_ms: m(&|p| p.e2e_p99_ms),
                    recovery_ms: m(&|p| p.recovery_ms),
                },
                setting: setting.clone(),
                pareto: false,
            }
        })
        .collect();
    let snapshot = out.clone();
    for a in &mut out {
        a.pareto = !snapshot.iter().any(|b| {
            let (fa, fb) = (&a.figures, &b.figures);
            b.setting.dynamic == a.setting.dynamic
                && fb.run_log_rmse <= fa.run_log_rmse
                && fb.compose_ms <= fa.compose_ms
                && (fb.run_log_rmse < fa.run_log_rmse || fb.compose_ms < fa.compose_ms)
        });
    }
    out
}

/// Writes the Markdown, JSON and SVG.
pub fn write(out: &Path, points: &[Point], agg: &[Aggregate], command: &str) -> Result<()> {
    use std::fmt::Write;
    std::fs::create_dir_all(out).with_context(|| format!("{}", out.display()))?;
    let json = serde_json::json!({ "command": command, "points": points, "aggregates": agg });
    std::fs::write(out.join("error-vs-runtime.json"), serde_json::to_string_pretty(&json)?).context("writing the JSON")?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Error against run time\n\nMade by `{command}`. Means over the maps; every figure per map is in `error-vs-runtime.json`. "
    );
    let _ = writeln!(s, "Error: log-radiance RMSE against the true map, mean over the peers, of every estimate scored during the run (\"run\") and of the final estimate (\"final\"). ");
    let _ = writeln!(s, "Times: composition per estimate, measured update interval, end-to-end latency from a capture at one peer to the first map of another that uses it; recovery: time after a lamp switch until the error is within 10 % of its new steady state. `*` marks the Pareto front of run error against composition time.\n");
    for dynamic in [false, true] {
        let sel: Vec<&Aggregate> = agg.iter().filter(|a| a.setting.dynamic == dynamic).collect();
        if sel.is_empty() {
            continue;
        }
        let _ = writeln!(s, "## {} lighting\n", if dynamic { "Dynamic (lamp off at 40 %, on at 70 %)" } else { "Static" });
        let _ = writeln!(s, "| policy | N | composer | run log RMSE | final log RMSE | SH max rel | coverage | compose ms | update ms | e2e p50 ms | e2e p99 ms | recovery ms | front |");
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for a in sel {
            let g = &a.figures;
            let f = |v: f64, d: usize| if v.is_finite() { format!("{v:.d$}") } else { "-".into() };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                a.setting.policy,
                a.setting.viewpoints,
                a.setting.composer,
                f(g.run_log_rmse, 4),
                f(g.final_log_rmse, 4),
                f(g.sh_max_rel, 4),
                f(g.coverage, 3),
                f(g.compose_ms, 2),
                f(g.update_interval_ms, 1),
                f(g.e2e_p50_ms, 1),
                f(g.e2e_p99_ms, 1),
                f(g.recovery_ms, 0),
                if a.pareto { "*" } else { "" }
            );
        }
        let _ = writeln!(s);
    }
    std::fs::write(out.join("error-vs-runtime.md"), s).context("writing the Markdown")?;
    plot(&out.join("error-vs-runtime.svg"), agg)?;
    Ok(())
}

fn plot(path: &Path, agg: &[Aggregate]) -> Result<()> {
    use plotters::prelude::*;
    let pts: Vec<&Aggregate> = agg
        .iter()
        .filter(|a| a.figures.compose_ms.is_finite() && a.figures.compose_ms > 0.0 && a.figures.run_log_rmse.is_finite())
        .collect();
    anyhow::ensure!(!pts.is_empty(), "nothing to plot");
    let xmin = pts.iter().map(|a| a.figures.compose_ms).fold(f64::INFINITY, f64::min) * 0.8;
    let xmax = pts.iter().map(|a| a.figures.compose_ms).fold(0.0, f64::max) * 1.25;
    let ymax = pts.iter().map(|a| a.figures.run_log_rmse).fold(0.0, f64::max) * 1.1;
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("gleam: error against composition time (means over maps)", ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d((xmin..xmax).log_scale(), 0.0..ymax)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("composition time per estimate, ms (log)")
        .y_desc("log-radiance RMSE (mean over the run)")
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let series = [
        ("fast, static", "fast", false, BLUE),
        ("fast, dynamic", "fast", true, CYAN),
        ("reference, static", "reference", false, RED),
        ("reference, dynamic", "reference", true, MAGENTA),
    ];
    for (label, comp, dynamic, colour) in series {
        let sel: Vec<(f64, f64)> = pts
            .iter()
            .filter(|a| a.setting.composer == comp && a.setting.dynamic == dynamic)
            .map(|a| (a.figures.compose_ms, a.figures.run_log_rmse))
            .collect();
        if sel.is_empty() {
            continue;
        }
        chart
            .draw_series(sel.iter().map(|&(x, y)| Circle::new((x, y), 4, colour.filled())))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(label)
            .legend(move |(x, y)| Circle::new((x, y), 4, colour.filled()));
    }
    for dynamic in [false, true] {
        let mut front: Vec<(f64, f64)> = pts
            .iter()
            .filter(|a| a.pareto && a.setting.dynamic == dynamic)
            .map(|a| (a.figures.compose_ms, a.figures.run_log_rmse))
            .collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        if front.len() > 1 {
            let style = if dynamic { BLACK.mix(0.4).stroke_width(2) } else { BLACK.stroke_width(2) };
            chart
                .draw_series(LineSeries::new(front, style))
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .label(if dynamic { "Pareto front, dynamic" } else { "Pareto front, static" })
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.8)).draw().map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
