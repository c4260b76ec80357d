//! `gleam-sim`: gleam's evaluation harness (thin: parse arguments, run).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use gleam_core::capture::PoseError;
use gleam_core::compose::ComposerKind;
use gleam_core::metrics::{GroundTruth, COMPARISON_WIDTH};
use gleam_core::policy::Policy;
use gleam_core::reliability::Reliability;
use gleam_core::sampling::SampleOrder;
use gleam_sim::eval::{evaluate, render_views, CaptureKind, Row};
use std::path::{Path, PathBuf};

#[derive(Parser, Debug)]
#[command(name = "gleam-sim", about = "gleam's evaluation harness")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Which maps and how many views a sweep covers.
#[derive(clap::Args, Debug)]
struct Sweep {
    /// Directory of equirectangular EXR maps.
    #[arg(long, default_value = "../shared/data/envmaps")]
    maps_dir: PathBuf,
    /// Map names (file stems) to use.
    #[arg(long, value_delimiter = ',', default_value = "apartment,bridge,hall,lab,park,warehouse")]
    maps: Vec<String>,
    /// Numbers of views.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    views: Vec<usize>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Relay latency (p50, p99) and host CPU and memory with N clients on loopback.
    RelayBench {
        /// Numbers of peers, one run each.
        #[arg(long, value_delimiter = ',', default_value = "2,8")]
        peers: Vec<usize>,
        /// Batches a second from each peer.
        #[arg(long, default_value_t = 30.0)]
        rate: f64,
        /// Samples a batch.
        #[arg(long, default_value_t = 2000)]
        samples: usize,
        /// Measured seconds a run (after 1.5 s of warm-up).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Also write every figure as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// The host as its own process, for relay-bench (not for classrooms: use gleam-host).
    #[command(hide = true)]
    Host {
        #[arg(long)]
        state_dir: PathBuf,
        #[arg(long, default_value_t = 64)]
        queue: usize,
    },
    /// Ground-truth error of unwrap with N synthetic views, HDR and 8-bit, both composers, beside the plain unwrap.
    EstimatorError {
        #[command(flatten)]
        sweep: Sweep,
        /// Policy preset.
        #[arg(long, default_value = "SV")]
        policy: String,
        /// Samples per view (overrides the preset).
        #[arg(long)]
        samples: Option<usize>,
        /// Sharpness exponent (overrides the default).
        #[arg(long)]
        sharpness: Option<f32>,
        /// Radius (overrides the default).
        #[arg(long)]
        radius: Option<f32>,
        /// Also write every row as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Compare reliability models and sample orders by measured error (with and without pose error).
    CompareModels {
        #[command(flatten)]
        sweep: Sweep,
    },
}

fn load(maps_dir: &Path, name: &str) -> Result<(GroundTruth, gleam_core::sphere::EquirectMap)> {
    let path = maps_dir.join(format!("{name}.exr"));
    let (map, _) = gleam_peer::files::read_env_map(&path).with_context(|| format!("loading map `{name}`"))?;
    Ok((GroundTruth::new(map.clone(), COMPARISON_WIDTH)?, map))
}

fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| map | views | capture | method | samples | coverage | log RMSE | SH irr. max rel | RMSE / mean | light angle (deg) |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.4} | {:.4} | {:.4} | {:.2} |\n",
            r.map,
            r.views,
            r.capture.name(),
            r.method,
            r.samples,
            if r.coverage.is_nan() { "-".to_string() } else { format!("{:.1}%", r.coverage * 100.0) },
            r.error.log_rmse,
            r.error.sh_max_rel,
            r.error.rmse_rel,
            r.error.light_angle_deg
        ));
    }
    s
}

/// Mean errors over the maps, per number of views, capture and method.
fn summary(rows: &[Row], views: &[usize]) -> String {
    let mut s = String::from(
        "| views | capture | method | mean log RMSE | mean SH irr. max rel | mean RMSE / mean | maps |\n|---|---|---|---|---|---|---|\n",
    );
    for &n in views {
        for kind in [CaptureKind::Hdr, CaptureKind::Ldr] {
            for method in ["plain", "reference", "fast"] {
                let sel: Vec<&Row> = rows.iter().filter(|r| r.views == n && r.capture == kind && r.method == method).collect();
                if sel.is_empty() {
                    continue;
                }
                let m = sel.len() as f32;
                let mean = |f: &dyn Fn(&Row) -> f32| sel.iter().map(|r| f(r)).sum::<f32>() / m;
                s.push_str(&format!(
                    "| {n} | {} | {method} | {:.4} | {:.4} | {:.4} | {} |\n",
                    kind.name(),
                    mean(&|r| r.error.log_rmse),
                    mean(&|r| r.error.sh_max_rel),
                    mean(&|r| r.error.rmse_rel),
                    sel.len()
                ));
            }
        }
    }
    s
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::RelayBench { peers, rate, samples, seconds, json } => {
            let mut all = Vec::new();
            println!("| peers | batches/s each | samples/batch | frame bytes | sent | received | p50 ms | p99 ms | max ms | host CPU % | host RSS MiB | host peak MiB |");
            println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
            for n in peers {
                let f = gleam_sim::relaybench::run(n, rate, samples, seconds)?;
                println!(
                    "| {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} | {:.1} |",
                    f.peers,
                    f.rate_hz,
                    f.samples,
                    f.frame_bytes,
                    f.sent,
                    f.received,
                    f.latency_ms.0,
                    f.latency_ms.1,
                    f.latency_ms.2,
                    f.host_cpu_percent,
                    f.host_rss_mib,
                    f.host_peak_rss_mib
                );
                all.push(f);
            }
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&all)?).with_context(|| format!("{}", p.display()))?;
            }
        }
        Command::Host { state_dir, queue } => gleam_sim::relaybench::host_main(&state_dir, queue)?,
        Command::EstimatorError { sweep: Sweep { maps_dir, maps, views }, policy, samples, sharpness, radius, json } => {
            let mut p = Policy::preset(&policy)?;
            if let Some(n) = samples {
                p.samples_per_list = n;
            }
            if let Some(v) = sharpness {
                p.sharpness = v;
            }
            if let Some(v) = radius {
                p.radius = v;
            }
            p.validate()?;
            let mut rows = Vec::new();
            for name in &maps {
                let (truth, map) = load(&maps_dir, name)?;
                for &n in &views {
                    for kind in [CaptureKind::Hdr, CaptureKind::Ldr] {
                        let v = render_views(&map, n, kind, None, 1);
                        let r = evaluate(name, &truth, &v, kind, &p, &[ComposerKind::Reference, ComposerKind::Fast])?;
                        eprint!(".");
                        rows.extend(r);
                    }
                }
            }
            eprintln!();
            print!("{}", table(&rows));
            let mut worse = 0;
            for chunk in rows.chunks(3) {
                let (plain, fast) = (&chunk[0], &chunk[2]);
                if fast.error.log_rmse > plain.error.log_rmse || fast.error.sh_max_rel > plain.error.sh_max_rel {
                    worse += 1;
                    println!(
                        "fast worse than plain: {} {} views {}: log {:.4} vs {:.4}, sh {:.4} vs {:.4}",
                        fast.map,
                        fast.views,
                        fast.capture.name(),
                        fast.error.log_rmse,
                        plain.error.log_rmse,
                        fast.error.sh_max_rel,
                        plain.error.sh_max_rel
                    );
                }
            }
            println!("configurations where fast is worse than the plain unwrap: {worse} of {}", rows.len() / 3);
            println!();
            print!("{}", summary(&rows, &views));
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_string_pretty(&rows)?).with_context(|| format!("writing {}", path.display()))?;
            }
        }
        Command::CompareModels { sweep: Sweep { maps_dir, maps, views } } => {
            let mut results: Vec<(String, f64, f64, usize)> = Vec::new();
            let configs: Vec<(String, Reliability, SampleOrder, Option<PoseError>)> = {
                let mut v = Vec::new();
                for pe in [None, Some(PoseError { rotation_deg: 0.2, translation_m: 0.001 })] {
                    for rel in Reliability::ALL {
                        for order in [SampleOrder::CentreFirst, SampleOrder::Stratified] {
                            let name = format!(
                                "{} / {} / {}",
                                rel.name(),
                                match order {
                                    SampleOrder::CentreFirst => "centre-first",
                                    SampleOrder::Stratified => "stratified",
                                },
                                if pe.is_some() { "pose error 0.2 deg + 1 mm" } else { "exact pose" }
                            );
                            v.push((name, rel, order, pe));
                        }
                    }
                }
                v
            };
            for (name, rel, order, pe) in &configs {
                let mut p = Policy::preset("SV")?;
                p.reliability = *rel;
                p.order = *order;
                let (mut sl, mut ss, mut n) = (0.0, 0.0, 0);
                for m in &maps {
                    let (truth, map) = load(&maps_dir, m)?;
                    for &nv in &views {
                        let v = render_views(&map, nv, CaptureKind::Hdr, *pe, 7);
                        let r = evaluate(m, &truth, &v, CaptureKind::Hdr, &p, &[ComposerKind::Fast])?;
                        sl += f64::from(r[1].error.log_rmse);
                        ss += f64::from(r[1].error.sh_max_rel);
                        n += 1;
                    }
                }
                eprint!(".");
                results.push((name.clone(), sl / n as f64, ss / n as f64, n));
            }
            eprintln!();
            println!("| reliability / order / pose | mean log RMSE | mean SH irr. max rel | configurations |\n|---|---|---|---|");
            for (name, l, s, n) in &results {
                println!("| {name} | {l:.4} | {s:.4} | {n} |");
            }
        }
    }
    Ok(())
}
