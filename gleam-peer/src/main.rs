//! `gleam-peer`: thin command-line front of the gleam-peer library.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use gleam_core::compose::ComposerKind;
use gleam_core::policy::Policy;
use gleam_core::reliability::Reliability;
use gleam_core::sampling::SampleOrder;
use gleam_peer::render::{capture_options, render_to_files, Viewpoint};
use gleam_peer::unwrap::{format_report, parse_view_arg, UnwrapOptions};
use gleam_peer::{demo, files, unwrap};
use std::path::{Path, PathBuf};

#[derive(Parser, Debug)]
#[command(name = "gleam-peer", version, about = "gleam: illumination estimation from a chrome-ball light probe")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ComposerArg {
    Reference,
    Fast,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ReliabilityArg {
    Paper,
    PoseSensitivity,
    Uniform,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum OrderArg {
    CentreFirst,
    Stratified,
}

/// Policy choice shared by the commands that compose.
#[derive(clap::Args, Debug)]
struct PolicyArgs {
    /// Preset of the paper's Table 1: SV, MV1, MV2, MV3, MV4, MV5.
    #[arg(long, default_value = "SV")]
    policy: String,
    /// Samples taken per view (overrides the preset).
    #[arg(long, allow_negative_numbers = true)]
    samples: Option<usize>,
    /// Cubemap face resolution in texels (overrides the preset).
    #[arg(long, allow_negative_numbers = true)]
    face_res: Option<usize>,
    /// Sample age limit in milliseconds (overrides the preset).
    #[arg(long, allow_negative_numbers = true)]
    age_ms: Option<i64>,
    /// IDW neighbourhood radius in texels.
    #[arg(long, allow_negative_numbers = true)]
    radius: Option<f32>,
    /// Sharpness exponent: weight samples by (texel / footprint)^S (0: the paper's weights).
    #[arg(long, allow_negative_numbers = true)]
    sharpness: Option<f32>,
    /// Reliability model.
    #[arg(long, value_enum)]
    reliability: Option<ReliabilityArg>,
    /// Sample order under the budget.
    #[arg(long, value_enum)]
    order: Option<OrderArg>,
    /// Composer.
    #[arg(long, value_enum, default_value = "fast")]
    composer: ComposerArg,
}

impl PolicyArgs {
    fn build(&self) -> Result<(Policy, ComposerKind)> {
        let mut p = Policy::preset(&self.policy)?;
        if let Some(v) = self.samples {
            p.samples_per_list = v;
        }
        if let Some(v) = self.face_res {
            p.face_res = v;
        }
        if let Some(v) = self.age_ms {
            p.max_age_ms = v;
        }
        if let Some(v) = self.radius {
            p.radius = v;
        }
        if let Some(v) = self.sharpness {
            p.sharpness = v;
        }
        if let Some(v) = self.reliability {
            p.reliability = match v {
                ReliabilityArg::Paper => Reliability::Paper,
                ReliabilityArg::PoseSensitivity => Reliability::PoseSensitivity,
                ReliabilityArg::Uniform => Reliability::Uniform,
            };
        }
        if let Some(v) = self.order {
            p.order = match v {
                OrderArg::CentreFirst => SampleOrder::CentreFirst,
                OrderArg::Stratified => SampleOrder::Stratified,
            };
        }
        p.validate()?;
        let c = match self.composer {
            ComposerArg::Reference => ComposerKind::Reference,
            ComposerArg::Fast => ComposerKind::Fast,
        };
        Ok((p, c))
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Sample every view, compose one map, write it as an equirectangular EXR.
    Unwrap {
        /// A view: IMAGE:META (image .exr/.hdr/.png and its JSON metadata). Repeat for multi-view.
        #[arg(long = "view", required = true, value_parser = parse_view_arg)]
        views: Vec<(PathBuf, PathBuf)>,
        #[command(flatten)]
        policy: PolicyArgs,
        /// Output equirectangular float EXR.
        #[arg(long)]
        out: PathBuf,
        /// Output width in pixels (height is half).
        #[arg(long, default_value_t = 512, allow_negative_numbers = true)]
        width: usize,
        /// Also write the 9 SH coefficients as JSON.
        #[arg(long)]
        sh: Option<PathBuf>,
        /// Also write a tone-mapped PNG preview.
        #[arg(long)]
        preview: Option<PathBuf>,
        /// The true environment map: report ground-truth error (and the plain unwrap's).
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Print the report as one JSON object on the last line (times in ms).
        #[arg(long)]
        json: bool,
    },
    /// Render a synthetic view of a mirror ball in an environment map (PREFIX.exr or .png, and PREFIX.json).
    Render {
        /// Environment map (.exr or .hdr, equirectangular); the embedded default when absent.
        #[arg(long)]
        env: Option<PathBuf>,
        /// Azimuth around the probe, degrees (0: camera on +Z; 90: on +X).
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        azimuth: f64,
        /// Elevation above the horizon, degrees.
        #[arg(long, default_value_t = 20.0, allow_hyphen_values = true)]
        elevation: f64,
        /// Distance from the probe centre, metres.
        #[arg(long, default_value_t = 0.4)]
        distance: f64,
        /// Image width.
        #[arg(long, default_value_t = 640)]
        width: usize,
        /// Image height.
        #[arg(long, default_value_t = 480)]
        height: usize,
        /// Horizontal field of view, degrees.
        #[arg(long, default_value_t = 60.0)]
        fov: f64,
        /// Probe radius, metres.
        #[arg(long, default_value_t = 0.03)]
        probe_radius: f64,
        /// Write an 8-bit sRGB PNG of radiance x EXPOSURE (clipped at 1) instead of an HDR EXR.
        #[arg(long)]
        ldr_exposure: Option<f64>,
        /// Sensor noise: shot gain and read sigma, e.g. 0.001,0.002.
        #[arg(long, value_delimiter = ',', num_args = 2)]
        noise: Option<Vec<f32>>,
        /// Pose error: rotation degrees and translation metres, e.g. 0.5,0.002.
        #[arg(long, value_delimiter = ',', num_args = 2)]
        pose_error: Option<Vec<f64>>,
        /// Seed of noise and pose error.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Capture time written into the metadata, ms.
        #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
        timestamp_ms: i64,
        /// Output prefix.
        #[arg(long)]
        out: PathBuf,
    },
    /// The first run: render views of a map around the probe, unwrap them, compare with the truth.
    Demo {
        /// Environment map (.exr or .hdr); the embedded default when absent.
        #[arg(long)]
        env: Option<PathBuf>,
        /// Number of viewpoints.
        #[arg(long, default_value_t = 4)]
        views: usize,
        #[command(flatten)]
        policy: PolicyArgs,
        /// Output directory.
        #[arg(long, default_value = "gleam-demo")]
        out: PathBuf,
        /// Print the report as one JSON object on the last line.
        #[arg(long)]
        json: bool,
    },
}

fn load_env(env: Option<&Path>) -> Result<(gleam_core::sphere::EquirectMap, String)> {
    match env {
        Some(p) => Ok((files::read_env_map(p)?.0, p.display().to_string())),
        None => {
            let (m, _) = files::decode_env_exr(gleam_peer::DEFAULT_ENV_EXR, Path::new(gleam_peer::DEFAULT_ENV_NAME))?;
            Ok((m, gleam_peer::DEFAULT_ENV_NAME.to_string()))
        }
    }
}

fn print_report(r: &unwrap::UnwrapReport, json: bool) -> Result<()> {
    print!("{}", format_report(r));
    if json {
        println!("{}", serde_json::to_string(r).context("serialising the report")?);
    }
    Ok(())
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Unwrap { views, policy, out, width, sh, preview, truth, json } => {
            let (policy, composer) = policy.build()?;
            let r = unwrap::run(&UnwrapOptions { views, policy, composer, out, width, sh, preview, truth })?;
            print_report(&r, json)?;
        }
        Command::Render {
            env,
            azimuth,
            elevation,
            distance,
            width,
            height,
            fov,
            probe_radius,
            ldr_exposure,
            noise,
            pose_error,
            seed,
            timestamp_ms,
            out,
        } => {
            let (map, _) = load_env(env.as_deref())?;
            let vp = Viewpoint {
                azimuth_deg: azimuth,
                elevation_deg: elevation,
                distance_m: distance,
                width,
                height,
                fov_deg: fov,
                probe_radius_m: probe_radius,
                timestamp_ms,
            };
            let noise = noise.map(|v| (v[0], v[1]));
            let pose = pose_error.map(|v| (v[0], v[1]));
            let opts = capture_options(ldr_exposure, noise, pose, seed);
            let (img, meta, _) = render_to_files(&map, &vp, &opts, &out)?;
            println!("wrote {} and {}", img.display(), meta.display());
        }
        Command::Demo { env, views, policy, out, json } => {
            let (policy, composer) = policy.build()?;
            let (map, name) = load_env(env.as_deref())?;
            let r = demo::run(&map, &name, views, policy, composer, &out)?;
            print_report(&r, json)?;
        }
    }
    Ok(())
}
