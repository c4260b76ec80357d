//! `gleam-sim`: gleam's evaluation harness (thin: parse arguments, run).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use gleam_core::capture::PoseError;
use gleam_core::compose::{Blend, ComposerKind};
use gleam_core::declip::ClipMode;
use gleam_core::metrics::{GroundTruth, COMPARISON_WIDTH};
use gleam_core::policy::Policy;
use gleam_core::reliability::Reliability;
use gleam_core::sampling::SampleOrder;
use gleam_core::view::{MAX_EXPOSURE, MIN_EXPOSURE};
use gleam_sim::eval::{evaluate, render_views_with, yaw_shifted, CaptureKind, PlainVariants, Row, SUPERSAMPLE};
use std::path::{Path, PathBuf};

#[derive(Parser, Debug)]
#[command(name = "gleam-sim", about = "gleam's evaluation harness", args_conflicts_with_subcommands = true)]
struct Cli {
    /// Without a subcommand: `classroom` (by default on the embedded map), with the flags given here.
    #[command(subcommand)]
    command: Option<Command>,
    /// `classroom`'s flags, for the run without a subcommand (`gleam-sim --viewpoints 8`).
    #[command(flatten)]
    classroom: ClassroomArgs,
}

/// Arguments of `classroom`.
#[derive(clap::Args, Debug)]
struct ClassroomArgs {
    /// Environment map (.exr or .hdr); the embedded default (CC0) when absent.
    #[arg(long)]
    env: Option<PathBuf>,
    /// Number of peers, each with its own viewpoint.
    #[arg(long, default_value_t = 4)]
    viewpoints: usize,
    /// Policy of every peer: SV, MV1..MV5.
    #[arg(long, default_value = "MV5")]
    policy: String,
    /// Composer of every peer.
    #[arg(long, default_value = "fast")]
    composer: String,
    /// Override the policy's samples per list.
    #[arg(long)]
    samples: Option<usize>,
    /// Override the policy's sample age, ms.
    #[arg(long)]
    age_ms: Option<i64>,
    /// Override the policy's face resolution.
    #[arg(long)]
    face_res: Option<usize>,
    /// How every peer averages the samples reaching a texel: linear (the default) or log.
    #[arg(long)]
    blend: Option<Blend>,
    /// Compose as soon as samples arrive, at most once per this many ms (default: at each update interval).
    #[arg(long)]
    on_arrival_ms: Option<u64>,
    /// Frame size of every peer's camera, WIDTHxHEIGHT (1280x720: a phone's AR camera stream).
    #[arg(long, default_value = "1280x720", value_parser = parse_size)]
    frame_size: (usize, usize),
    /// Every camera records 8-bit sRGB frames of radiance x E (clipped at 1), as phones do; `auto`: the exposure
    /// that maps the map's mean luminance to 0.18 (default: float frames).
    #[arg(long, value_parser = parse_exposure, allow_negative_numbers = true)]
    ldr_exposure: Option<Exposure>,
    /// What a clipped pixel of an 8-bit frame stands for: halo (the default: recovered from its halo) or bound.
    #[arg(long)]
    clip: Option<ClipMode>,
    /// Pixel boxes of blur undone in every frame before sampling (0 to 4; default 2; 0: none).
    #[arg(long, allow_negative_numbers = true)]
    deblur: Option<f32>,
    /// Seconds to run.
    #[arg(long, default_value_t = 6.0)]
    duration: f64,
    /// A lamp switches off at 40 % of the run and on at 70 %; report adaptation.
    #[arg(long)]
    dynamic: bool,
    /// Output directory: per-peer EXR and PNG, truth.png, report.md, report.json.
    #[arg(long, default_value = "gleam-classroom")]
    out: PathBuf,
    /// Print the report as one JSON object on the last line.
    #[arg(long)]
    json: bool,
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
    /// Numbers of views (each 1 to 64).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8", value_parser = parse_views)]
    views: Vec<usize>,
    /// Rays a pixel side of the synthetic sensor (1 to 64; 16 since stop 26, 4 before: `--rays 4` gives the
    /// outputs of earlier stops).
    #[arg(long, default_value_t = SUPERSAMPLE, value_parser = clap::value_parser!(u32).range(1..=64))]
    rays: u32,
}

/// A number of views for [`Sweep::views`]: 1 to 64.
fn parse_views(s: &str) -> std::result::Result<usize, String> {
    let n: usize = s.parse().map_err(|e| format!("`{s}` is not a number of views: {e}"))?;
    if (1..=64).contains(&n) {
        Ok(n)
    } else {
        Err(format!("{n} views is out of range (1 to 64)"))
    }
}

/// A comparison width for `--cmp-width`: 4 to 1024, even.
fn parse_cmp_width(s: &str) -> std::result::Result<usize, String> {
    let w: usize = s.parse().map_err(|e| format!("`{s}` is not a comparison width: {e}"))?;
    if (4..=1024).contains(&w) && w % 2 == 0 {
        Ok(w)
    } else {
        Err(format!("comparison width {w} is out of range (an even number, 4 to 1024)"))
    }
}

/// A grid offset for `--plain-offset`: a number of cells in `[0, 1)`.
fn parse_offset(s: &str) -> std::result::Result<f32, String> {
    let f: f32 = s.parse().map_err(|e| format!("`{s}` is not a number of cells: {e}"))?;
    if (0.0..1.0).contains(&f) {
        Ok(f)
    } else {
        Err(format!("grid offset {f} is out of range (0 to 1 cell, 1 excluded)"))
    }
}

/// A sample order by its name (`--order`).
/// A capture kind for `--captures`: HDR, 8-bit or mixed.
fn parse_capture(s: &str) -> std::result::Result<CaptureKind, String> {
    CaptureKind::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = CaptureKind::ALL.iter().map(|k| k.name()).collect();
        format!("no capture kind `{s}`; the kinds are {}", names.join(", "))
    })
}

fn parse_order(s: &str) -> std::result::Result<SampleOrder, String> {
    SampleOrder::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = SampleOrder::ALL.iter().map(|o| o.name()).collect();
        format!("no sample order `{s}`; the orders are {}", names.join(", "))
    })
}

#[derive(Subcommand, Debug)]
enum Command {
    /// One host and N peers in this process over real QUIC on 127.0.0.1; each replays its own viewpoint.
    Classroom(ClassroomArgs),
    /// Error against run time: policies x viewpoints x composers x lighting on real maps (classroom runs).
    Report {
        /// Directory of equirectangular EXR maps.
        #[arg(long, default_value = "../shared/data/envmaps")]
        maps_dir: PathBuf,
        /// Map names (file stems).
        #[arg(long, value_delimiter = ',', default_value = "apartment,bridge,lab,warehouse")]
        maps: Vec<String>,
        /// Policy names to keep (default: SV, MV1..MV5 and three custom points).
        #[arg(long, value_delimiter = ',')]
        policies: Option<Vec<String>>,
        /// Numbers of viewpoints.
        #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
        viewpoints: Vec<usize>,
        /// Composers.
        #[arg(long, value_delimiter = ',', default_value = "fast,reference")]
        composers: Vec<String>,
        /// Lighting: static, dynamic or both.
        #[arg(long, value_delimiter = ',', default_value = "static,dynamic")]
        lighting: Vec<String>,
        /// Seconds a static run.
        #[arg(long, default_value_t = 2.0)]
        static_s: f64,
        /// Seconds a dynamic run (the lamp switches at 40 % and 70 %).
        #[arg(long, default_value_t = 6.0)]
        dynamic_s: f64,
        /// Output directory.
        #[arg(long, default_value = "docs/results")]
        out: PathBuf,
    },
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
    /// Scene-driven plans against the full pipeline: time per update and the error that matters.
    SceneBench {
        /// Environment map; the embedded default when absent.
        #[arg(long)]
        env: Option<PathBuf>,
        /// Timed repetitions of each (median reported).
        #[arg(long, default_value_t = 15)]
        reps: usize,
        /// Only the scenes whose name contains this (all matte, mixed, mirror-like).
        #[arg(long)]
        only: Option<String>,
        /// Turns of the room (about +Y, evenly over 90°) on which each error
        /// is measured; the table gives their mean. One error from one
        /// arrangement of the devices is mostly noise.
        #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u16).range(1..=64))]
        rotations: u16,
        /// Also write every figure as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Samples per list for every plan instead of the plan's own (both
        /// pipelines sample at it): error against run time.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
        samples: Option<u32>,
        /// Devices in the room (the classroom viewpoints), also the scenes' `devices`.
        #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=16))]
        devices: u16,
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
        /// Cube face resolution, texels (overrides the preset's).
        #[arg(long)]
        face_res: Option<usize>,
        /// The fast composer's radius where at most one view reaches a texel, with the irradiance of the policy's
        /// radius (`gleam_core::compose::detail`); absent: unwrap's (1, since stop 31 at every budget; before
        /// stop 31 the tables had none: add `--detail-radius 0` to their commands); 0: none.
        #[arg(long)]
        detail_radius: Option<f32>,
        /// The fast composer's fill: geometric (unwrap's, the default: the exact fill, then each hole the geometric
        /// mean round it where darker, its light kept in the brighter texels), pyramid (the presets': a pyramid of
        /// nearest seeds, a hole beside reached texels taking the nearest of them), local (a search of the nearest
        /// reached texels first) or exact (the reference's nearest-sample fill, exactly).
        #[arg(long)]
        fill: Option<gleam_core::compose::FillMode>,
        /// How the samples reaching a texel are averaged, both composers, everywhere: linear or log. Absent: unwrap's
        /// (the fast composer log where two views or more are composed together, else linear; the reference linear;
        /// since stop 37: `--blend linear` gives the tables of earlier stops).
        #[arg(long)]
        blend: Option<Blend>,
        /// What a clipped pixel of an 8-bit view stands for: halo (the default: recovered from its halo) or bound.
        #[arg(long)]
        clip: Option<ClipMode>,
        /// Pixel boxes of blur undone in each view before sampling (0 to 4; default 2; 0: none).
        #[arg(long, allow_negative_numbers = true)]
        deblur: Option<f32>,
        /// Sample order under the budget: centre-first, stratified, pooled or merged (default: unwrap's, merged).
        #[arg(long, value_parser = parse_order)]
        order: Option<SampleOrder>,
        /// Also evaluate the plain unwrap binned on a grid offset by this many
        /// comparison cells in u (0 to 1, exclusive of 1), resampled onto the
        /// comparison grid: what binning on the comparison grid itself is worth.
        #[arg(long, value_parser = parse_offset)]
        plain_offset: Option<f32>,
        /// Also evaluate the plain unwrap with each pixel's value spread over the cells its footprint covers (by the
        /// capture's rays) instead of binned whole by its centre.
        #[arg(long)]
        plain_footprint: bool,
        /// Comparison width (cells across; height is half; it must divide the maps' width): the resolution truth,
        /// estimate and plain unwrap are compared at.
        #[arg(long, default_value_t = COMPARISON_WIDTH, value_parser = parse_cmp_width)]
        cmp_width: usize,
        /// Capture kinds: HDR, 8-bit, and mixed (every other view HDR, the others 8-bit: views of different
        /// exposure).
        #[arg(long, value_delimiter = ',', default_value = "HDR,8-bit", value_parser = parse_capture)]
        captures: Vec<CaptureKind>,
        /// Turn each map about the vertical by these numbers of columns (each below the map's width; 0: as
        /// stored) and evaluate every turn: the light's placement against the cube's faces and the ring of views
        /// changes, its values do not. A turned map's rows are named `MAP+COLUMNS`; with more than one turn the
        /// output ends with the fast composer against the reference over all of them.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        yaw_shifts: Vec<usize>,
        /// Also write every row as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Where the log error of unwrap and of the plain unwrap comes from: comparison cells binned by how many ball
    /// pixels fall in them, HDR views.
    LogErrorByCell {
        #[command(flatten)]
        sweep: Sweep,
        /// Samples per view (default: every ball pixel, the plain unwrap's data).
        #[arg(long, default_value_t = 1_000_000)]
        samples: usize,
    },
    /// How much of the light 8-bit views lose to clipping: the clipped pixels' share of the HDR energy, and how far
    /// above the clip level their light really is.
    ClippedEnergy {
        #[command(flatten)]
        sweep: Sweep,
    },
    /// Compare reliability models and sample orders by measured error (with and without pose error).
    CompareModels {
        #[command(flatten)]
        sweep: Sweep,
    },
}

fn load(maps_dir: &Path, name: &str) -> Result<(GroundTruth, gleam_core::sphere::EquirectMap)> {
    load_at(maps_dir, name, COMPARISON_WIDTH)
}

/// Every map of `maps`, each with its name, before anything is printed: a
/// missing one fails the command without a partial table.
fn load_all<'a>(maps_dir: &Path, maps: &'a [String]) -> Result<Vec<(&'a String, (GroundTruth, gleam_core::sphere::EquirectMap))>> {
    maps.iter().map(|name| load(maps_dir, name).map(|m| (name, m))).collect()
}

/// Map `name` and its ground truth at comparison width `width`.
fn load_at(maps_dir: &Path, name: &str, width: usize) -> Result<(GroundTruth, gleam_core::sphere::EquirectMap)> {
    let map = read_map(maps_dir, name)?;
    Ok((GroundTruth::new(map.clone(), width)?, map))
}

/// Map `name` (`maps_dir/name.exr`) as stored.
fn read_map(maps_dir: &Path, name: &str) -> Result<gleam_core::sphere::EquirectMap> {
    let path = maps_dir.join(format!("{name}.exr"));
    let (map, _) = gleam_peer::files::read_env_map(&path).with_context(|| format!("loading map `{name}`"))?;
    Ok(map)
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
        for kind in CaptureKind::ALL {
            for method in ["plain", "plain-offset", "plain-footprint", "reference", "fast"] {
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

/// The fast composer's errors against the reference's, configuration by
/// configuration (`rows` in chunks of `per`: plain, reference, fast, ...),
/// per capture kind and over all: how many are higher, the largest excess,
/// and the mean of `fast / reference - 1` with two standard errors of that
/// mean (the configurations treated as independent samples: they are not
/// quite, the same map recurs in several).
fn fast_against_reference(rows: &[Row], per: usize) -> String {
    let mut s = String::from(
        "fast against reference (each configuration: fast / reference - 1)\n\n| capture | figure | configurations | fast higher | fast lower | largest excess | mean | ± 2 standard errors |\n|---|---|---|---|---|---|---|---|\n",
    );
    type Figure = fn(&Row) -> f32;
    let figures: [(&str, Figure); 2] = [("log RMSE", |r| r.error.log_rmse), ("SH irr. max rel", |r| r.error.sh_max_rel)];
    for (label, kind) in CaptureKind::ALL.iter().map(|k| (k.name(), Some(*k))).chain([("all", None)]) {
        let sel: Vec<&[Row]> = rows.chunks(per).filter(|c| kind.is_none_or(|k| c[0].capture == k)).collect();
        if sel.is_empty() {
            continue;
        }
        for (name, f) in figures {
            let d: Vec<f64> = sel.iter().map(|c| f64::from(f(&c[2])) / f64::from(f(&c[1])) - 1.0).filter(|v| v.is_finite()).collect();
            let n = d.len() as f64;
            let mean = d.iter().sum::<f64>() / n;
            let var = d.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
            let higher = d.iter().filter(|&&v| v > 0.0).count();
            let lower = d.iter().filter(|&&v| v < 0.0).count();
            let worst = d.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            // A ratio that is not finite (the reference's figure 0) is left out, and said.
            let left_out = sel.len() - d.len();
            let count = if left_out == 0 { d.len().to_string() } else { format!("{} ({left_out} left out: reference 0)", d.len()) };
            s.push_str(&format!(
                "| {label} | {name} | {count} | {higher} | {lower} | {:+.2} % | {:+.3} % | {:.3} % |\n",
                worst * 100.0,
                mean * 100.0,
                2.0 * (var / n).sqrt() * 100.0
            ));
        }
    }
    s
}

/// `WIDTHxHEIGHT`, each 16 to 4096.
fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("`{s}`: expected WIDTHxHEIGHT, e.g. 640x480"))?;
    let parse = |v: &str, what: &str| -> Result<usize, String> {
        let n: usize = v.trim().parse().map_err(|_| format!("`{s}`: the {what} `{v}` is not a whole number"))?;
        if (16..=4096).contains(&n) {
            Ok(n)
        } else {
            Err(format!("`{s}`: the {what} {n} is outside 16 to 4096"))
        }
    };
    Ok((parse(w, "width")?, parse(h, "height")?))
}

/// `--ldr-exposure`: a factor, or `auto`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Exposure {
    /// Mean luminance to 0.18 ([`gleam_sim::eval::auto_exposure`]).
    Auto,
    /// This factor.
    Factor(f64),
}

fn parse_exposure(s: &str) -> std::result::Result<Exposure, String> {
    if s == "auto" {
        return Ok(Exposure::Auto);
    }
    match s.parse::<f64>() {
        Ok(e) if (MIN_EXPOSURE..=MAX_EXPOSURE).contains(&e) => Ok(Exposure::Factor(e)),
        _ => Err(format!("`{s}` is neither `auto` nor a number from {MIN_EXPOSURE:e} to {MAX_EXPOSURE:e} (a view's exposure)")),
    }
}

fn classroom(a: ClassroomArgs) -> Result<()> {
    use gleam_sim::classroom::{run, ClassroomConfig};
    let (env, name) = match &a.env {
        Some(p) => (gleam_peer::files::read_env_map(p)?.0, p.display().to_string()),
        None => {
            let (m, _) = gleam_peer::files::decode_env_exr(gleam_peer::DEFAULT_ENV_EXR, Path::new(gleam_peer::DEFAULT_ENV_NAME))?;
            (m, gleam_peer::DEFAULT_ENV_NAME.to_string())
        }
    };
    anyhow::ensure!(a.duration.is_finite(), "--duration must be a number of seconds");
    let mut cfg = ClassroomConfig::new(env, &name);
    cfg.viewpoints = a.viewpoints;
    cfg.policy = Policy::preset(&a.policy)?;
    if let Some(n) = a.samples {
        cfg.policy.samples_per_list = n;
    }
    if let Some(age) = a.age_ms {
        cfg.policy.max_age_ms = age;
    }
    if let Some(r) = a.face_res {
        cfg.policy.face_res = r;
    }
    if let Some(b) = a.blend {
        cfg.policy = cfg.policy.with_blend(b);
    }
    if let Some(c) = a.clip {
        cfg.policy.clip = c;
    }
    if let Some(d) = a.deblur {
        cfg.policy.deblur = d;
    }
    cfg.ldr_exposure = a.ldr_exposure.map(|e| match e {
        Exposure::Auto => gleam_sim::eval::auto_exposure(&cfg.env),
        Exposure::Factor(f) => f,
    });
    cfg.compose_on_arrival = a.on_arrival_ms.map(std::time::Duration::from_millis);
    cfg.frame_size = a.frame_size;
    cfg.composer = match a.composer.as_str() {
        "fast" => ComposerKind::Fast,
        "reference" => ComposerKind::Reference,
        other => anyhow::bail!("--composer `{other}`: expected fast or reference"),
    };
    cfg.duration = std::time::Duration::from_secs_f64(a.duration.clamp(0.0, 1e6));
    cfg.dynamic = a.dynamic;
    cfg.progress = true;
    cfg.out = Some(a.out.clone());
    let r = run(&cfg)?;
    let p = &cfg.policy;
    println!(
        "classroom: {} peers around the probe in {}, policy {} ({} samples a list, age {} ms, {} px faces, {}{}), {} composer, {:.1} s{}{}",
        r.viewpoints,
        r.env,
        a.policy,
        p.samples_per_list,
        p.max_age_ms,
        p.face_res,
        match cfg.compose_on_arrival {
            Some(g) => format!("composed on arrival, at most every {} ms", g.as_millis()),
            None => format!("composed every {} ms", p.update_interval_ms),
        },
        if p.blend == Blend::Log { ", log blend" } else { "" },
        r.composer,
        r.duration_s,
        if r.dynamic { ", lamp off at 40 % and on at 70 %" } else { "" },
        match cfg.ldr_exposure {
            Some(e) => format!(", 8-bit frames exposed x {e:.3}, clipped pixels: {}", p.clip.name()),
            None => String::new(),
        }
    );
    print!("{}", r.table());
    println!(
        "host: {} batches in, {} out, {} dropped (queue full), {} dropped (stale), {} rejected",
        r.host.totals.batches_in,
        r.host.totals.batches_out,
        r.host.totals.dropped_full,
        r.host.totals.dropped_stale,
        r.host.totals.rejected
    );
    println!(
        "mean log RMSE {:.4}, mean coverage {:.3}; maps, previews and report in {}",
        r.mean_log_rmse(),
        r.mean_coverage(),
        a.out.display()
    );
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    }
    Ok(())
}

/// Runs the command; an error is printed once, each cause only if not
/// already said (`gleam_proto::report`), with exit status 1.
fn main() -> std::result::Result<(), gleam_proto::report::Reported> {
    try_main().map_err(|e| gleam_proto::report::Reported::of(e.as_ref()))
}

fn try_main() -> Result<()> {
    let cli = Cli::parse();
    let command = cli.command.unwrap_or(Command::Classroom(cli.classroom));
    match command {
        Command::Classroom(a) => classroom(a)?,
        Command::Report { maps_dir, maps, policies, viewpoints, composers, lighting, static_s, dynamic_s, out } => {
            use gleam_sim::report::{aggregate, default_policies, run, write, ReportConfig};
            let mut pol = default_policies();
            if let Some(keep) = &policies {
                for k in keep {
                    anyhow::ensure!(
                        pol.iter().any(|(n, _)| n == k),
                        "--policies: unknown `{k}`; known: {:?}",
                        pol.iter().map(|p| &p.0).collect::<Vec<_>>()
                    );
                }
                pol.retain(|(n, _)| keep.contains(n));
            }
            let composers = composers
                .iter()
                .map(|c| match c.as_str() {
                    "fast" => Ok(ComposerKind::Fast),
                    "reference" => Ok(ComposerKind::Reference),
                    o => Err(anyhow::anyhow!("--composers: `{o}` is not fast or reference")),
                })
                .collect::<Result<Vec<_>>>()?;
            let lighting = lighting
                .iter()
                .map(|l| match l.as_str() {
                    "static" => Ok(false),
                    "dynamic" => Ok(true),
                    o => Err(anyhow::anyhow!("--lighting: `{o}` is not static or dynamic")),
                })
                .collect::<Result<Vec<_>>>()?;
            for m in &maps {
                let p = maps_dir.join(format!("{m}.exr"));
                anyhow::ensure!(p.exists(), "map {} does not exist (--maps-dir, --maps)", p.display());
            }
            let cfg =
                ReportConfig { maps_dir, maps, policies: pol, viewpoints, composers, lighting, static_s, dynamic_s, out: out.clone() };
            let points = run(&cfg)?;
            let agg = aggregate(&points);
            let command = format!("gleam-sim {}", std::env::args().skip(1).collect::<Vec<_>>().join(" "));
            write(&out, &points, &agg, &command)?;
            println!("{} points; wrote error-vs-runtime.md, .json and .svg to {}", points.len(), out.display());
        }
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
        Command::SceneBench { env, reps, only, rotations, json, samples, devices } => {
            let (env, name) = match &env {
                Some(p) => (gleam_peer::files::read_env_map(p)?.0, p.display().to_string()),
                None => (
                    gleam_peer::files::decode_env_exr(gleam_peer::DEFAULT_ENV_EXR, Path::new(gleam_peer::DEFAULT_ENV_NAME))?.0,
                    gleam_peer::DEFAULT_ENV_NAME.to_string(),
                ),
            };
            let opts = gleam_sim::scenebench::BenchOptions {
                reps,
                rotations: usize::from(rotations),
                only: only.as_deref(),
                samples: samples.map(|n| n as usize),
                devices: usize::from(devices),
            };
            let rows = gleam_sim::scenebench::run(&env, &opts)?;
            println!(
                "scene-driven plans on {name}: times are medians of {reps} updates; errors are means over {rotations} turns of the room"
            );
            println!("| scene | lighting | samples | plan ms | full ms | full + GGX ms | speed-up vs full | error | plan | full | plan lower or equal |");
            println!("|---|---|---|---|---|---|---|---|---|---|---|");
            for r in &rows {
                let lower = gleam_sim::scenebench::lower_or_equal(&r.plan_errors, &r.full_errors);
                println!(
                    "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.1}x | {} | {:.4} | {:.4} | {lower} of {} |",
                    r.scene,
                    r.lighting(),
                    r.samples,
                    r.plan_ms,
                    r.full_ms,
                    r.full_prefilter_ms,
                    r.full_ms / r.plan_ms,
                    r.error_kind,
                    r.plan_error,
                    r.full_error,
                    r.plan_errors.len()
                );
            }
            for (r, e) in rows.iter().filter_map(|r| r.full_plan_sampling_error.map(|e| (r, e))) {
                let lower = gleam_sim::scenebench::lower_or_equal(&r.plan_errors, &r.full_plan_sampling_errors);
                println!(
                    "{} ({}): the plan samples in order {}; the full pipeline given those samples instead: {} {e:.4} (plan lower or equal in {lower} of {})",
                    r.scene,
                    r.lighting(),
                    r.sample_order,
                    r.error_kind,
                    r.full_plan_sampling_errors.len()
                );
            }
            for r in rows.iter().filter(|r| !r.dynamic) {
                println!("{}: left out: {}", r.scene, r.omitted.join("; "));
            }
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&rows)?).with_context(|| format!("{}", p.display()))?;
            }
        }
        Command::Host { state_dir, queue } => gleam_sim::relaybench::host_main(&state_dir, queue)?,
        Command::EstimatorError {
            sweep: Sweep { maps_dir, maps, views, rays },
            policy,
            samples,
            sharpness,
            radius,
            face_res,
            detail_radius,
            fill,
            blend,
            clip,
            deblur,
            order,
            plain_offset,
            plain_footprint,
            cmp_width,
            captures,
            yaw_shifts,
            json,
        } => {
            // `unwrap`'s settings for still views unless asked: these are its errors.
            let mut p = gleam_peer::unwrap::for_still_views(Policy::preset(&policy)?);
            if let Some(v) = face_res {
                p.face_res = v;
            }
            if let Some(n) = samples {
                p.samples_per_list = n;
            }
            if let Some(v) = sharpness {
                p.sharpness = v;
            }
            if let Some(v) = radius {
                p.radius = v;
            }
            if let Some(r) = detail_radius {
                p.detail_radius = (r != 0.0).then_some(r);
            }
            if let Some(v) = fill {
                p.fill = v;
            }
            if let Some(v) = order {
                p.order = v;
            }
            if let Some(v) = blend {
                p = p.with_blend(v);
            }
            if let Some(v) = clip {
                p.clip = v;
            }
            if let Some(v) = deblur {
                p.deblur = v;
            }
            p.validate()?;
            let mut rows = Vec::new();
            for name in &maps {
                let stored = read_map(&maps_dir, name)?;
                for &shift in &yaw_shifts {
                    if shift >= stored.width {
                        anyhow::bail!("--yaw-shifts: {shift} columns is not below the width of map `{name}` ({})", stored.width);
                    }
                    let map = yaw_shifted(&stored, shift);
                    let truth =
                        GroundTruth::new(map.clone(), cmp_width).with_context(|| format!("map `{name}` turned by {shift} columns"))?;
                    let label = if shift == 0 { name.clone() } else { format!("{name}+{shift}") };
                    for &n in &views {
                        for &kind in &captures {
                            let v = render_views_with(&map, n, kind, None, 1, rays);
                            let variants = PlainVariants { offset: plain_offset, footprint: plain_footprint, rays };
                            let r = evaluate(&label, &truth, &v, kind, &p, &[ComposerKind::Reference, ComposerKind::Fast], variants)?;
                            eprint!(".");
                            rows.extend(r);
                        }
                    }
                }
            }
            eprintln!();
            print!("{}", table(&rows));
            let mut worse = 0;
            // Each configuration's rows: plain, reference, fast (then plain-offset and plain-footprint).
            let per = 3 + usize::from(plain_offset.is_some()) + usize::from(plain_footprint);
            for chunk in rows.chunks(per) {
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
            let configs = rows.len() / per;
            println!("configurations where fast is worse than the plain unwrap: {worse} of {configs}");
            let variants = [(plain_offset.is_some(), "on the offset grid"), (plain_footprint, "binned by footprint")];
            for (k, (_, what)) in variants.iter().filter(|v| v.0).enumerate() {
                let (mut log, mut sh, mut any) = (0, 0, 0);
                for chunk in rows.chunks(per) {
                    let (fast, variant) = (&chunk[2], &chunk[3 + k]);
                    let (l, s) = (fast.error.log_rmse > variant.error.log_rmse, fast.error.sh_max_rel > variant.error.sh_max_rel);
                    log += usize::from(l);
                    sh += usize::from(s);
                    any += usize::from(l || s);
                }
                println!("configurations where fast is worse than the plain unwrap {what}: {any} of {configs} (log RMSE {log}, SH {sh})");
            }
            println!();
            print!("{}", summary(&rows, &views));
            if yaw_shifts.len() > 1 {
                println!();
                print!("{}", fast_against_reference(&rows, per));
            }
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_string_pretty(&rows)?).with_context(|| format!("writing {}", path.display()))?;
            }
        }
        Command::LogErrorByCell { sweep: Sweep { maps_dir, maps, views, rays }, samples } => {
            let mut p = Policy::preset("SV")?;
            p.samples_per_list = samples;
            p.validate()?;
            let loaded = load_all(&maps_dir, &maps)?;
            println!("| map | views | ball pixels a cell | area | plain: part of log RMSE² | fast: part of log RMSE² |");
            println!("|---|---|---|---|---|---|");
            for (name, (truth, map)) in &loaded {
                for &n in &views {
                    let v = render_views_with(map, n, CaptureKind::Hdr, None, 1, rays);
                    let bins = gleam_sim::eval::log_error_by_cell(truth, &v, &p)?;
                    for b in &bins {
                        let range = match b.pixels {
                            (lo, hi) if lo == hi => format!("{lo}"),
                            (lo, u32::MAX) => format!("{lo}+"),
                            (lo, hi) => format!("{lo}-{hi}"),
                        };
                        println!("| {name} | {n} | {range} | {:.3} | {:.4} | {:.4} |", b.area, b.plain, b.fast);
                    }
                    let (sp, sf): (f64, f64) = bins.iter().fold((0.0, 0.0), |a, b| (a.0 + b.plain, a.1 + b.fast));
                    println!("| {name} | {n} | all (log RMSE) | 1.000 | {:.4} | {:.4} |", sp.sqrt(), sf.sqrt());
                }
            }
        }
        Command::ClippedEnergy { sweep: Sweep { maps_dir, maps, views, rays } } => {
            let loaded = load_all(&maps_dir, &maps)?;
            println!(
                "| map | views | ball pixels | clipped | clipped share of the HDR energy | HDR / 8-bit energy, clipped | recovered from the halo / 8-bit, clipped | HDR / 8-bit energy, not clipped |"
            );
            println!("|---|---|---|---|---|---|---|---|");
            for (name, (_, map)) in &loaded {
                for &n in &views {
                    let e = gleam_sim::eval::clipped_energy(map, n, rays)?;
                    println!(
                        "| {name} | {n} | {} | {} | {:.3} | {:.2} | {:.2} | {:.3} |",
                        e.pixels, e.clipped, e.clipped_share, e.clipped_ratio, e.recovered_ratio, e.unclipped_ratio
                    );
                }
            }
        }
        Command::CompareModels { sweep: Sweep { maps_dir, maps, views, rays } } => {
            let mut results: Vec<(String, f64, f64, usize)> = Vec::new();
            let configs: Vec<(String, Reliability, SampleOrder, Option<PoseError>)> = {
                let mut v = Vec::new();
                for pe in [None, Some(PoseError { rotation_deg: 0.2, translation_m: 0.001 })] {
                    for rel in Reliability::ALL {
                        for order in [SampleOrder::CentreFirst, SampleOrder::Stratified] {
                            let name = format!(
                                "{} / {} / {}",
                                rel.name(),
                                order.name(),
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
                        let v = render_views_with(&map, nv, CaptureKind::Hdr, *pe, 7, rays);
                        let r = evaluate(
                            m,
                            &truth,
                            &v,
                            CaptureKind::Hdr,
                            &p,
                            &[ComposerKind::Fast],
                            PlainVariants { rays, ..PlainVariants::default() },
                        )?;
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
