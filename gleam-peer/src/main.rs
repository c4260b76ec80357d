//! `gleam-peer`: thin command-line front of the gleam-peer library.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use gleam_core::compose::{Blend, ComposerKind, FillMode};
use gleam_core::declip::ClipMode;
use gleam_core::policy::Policy;
use gleam_core::reliability::Reliability;
use gleam_core::sampling::SampleOrder;
use gleam_peer::net::discovery::{Discovery, MdnsDiscovery, StaticDiscovery};
use gleam_peer::net::trust::Trust;
use gleam_peer::net::PeerConfig;
use gleam_peer::recording::{self, LampState, LightingEvent, SyntheticSpec};
use gleam_peer::render::{capture_options, render_to_files, Viewpoint};
use gleam_peer::replay::{self, RunOptions};
use gleam_peer::unwrap::{format_report, parse_view_arg, UnwrapOptions};
use gleam_peer::{demo, files, unwrap};
use gleam_proto::auth::FingerprintPin;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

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
    Pooled,
    Merged,
}

/// Policy choice shared by the commands that compose.
#[derive(clap::Args, Debug)]
struct PolicyArgs {
    /// Preset of the paper's Table 1: SV (the default), MV1, MV2, MV3, MV4, MV5. `unwrap` and `demo` take SV's
    /// settings with every ball pixel unless this or --samples is given (still views are composed once).
    #[arg(long)]
    policy: Option<String>,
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
    /// The fast composer's radius where at most one view reaches a texel, in texels, with the irradiance of the
    /// --radius composition (with two views or more, of the blend of each view's own), which is also the SH; 0: none (the presets', and a peer's stream). `unwrap` and `demo`
    /// take 1 (any policy or budget): the nearest pixel where one view saw, the average where views overlap
    /// (docs/results.md).
    #[arg(long, allow_negative_numbers = true)]
    detail_radius: Option<f32>,
    /// Sharpness exponent: weight samples by (texel / footprint)^S (0: the paper's weights).
    #[arg(long, allow_negative_numbers = true)]
    sharpness: Option<f32>,
    /// Reliability model.
    #[arg(long, value_enum)]
    reliability: Option<ReliabilityArg>,
    /// Sample order under the budget (default: merged for unwrap and demo, whose views are still; stratified
    /// for run, a stream of frames; docs/results.md).
    #[arg(long, value_enum)]
    order: Option<OrderArg>,
    /// Composer.
    #[arg(long, value_enum, default_value = "fast")]
    composer: ComposerArg,
    /// How the fast composer fills the texels no sample reached: pyramid (the fastest and the presets': the nearest
    /// reached neighbour, else a pyramid of nearest seeds), local (a search of the nearest reached texels within
    /// two first: slower, no more accurate on average), exact (the reference's nearest-sample value exactly,
    /// slower still) or geometric (the exact fill, then each hole the geometric mean of the reached texels round
    /// it where darker, its light kept in the brighter of them: lower log error, the same energy; the default of
    /// unwrap and demo, whose views are still; docs/results.md).
    #[arg(long)]
    fill: Option<FillMode>,
    /// How the samples reaching a texel are averaged, everywhere: linear (the paper's) or log (log radiance, each
    /// block's energy kept: lower log error where views overlap, about three times the composition time;
    /// docs/results.md). Without it `unwrap` and `demo` take log where two views or more are composed together
    /// and linear with one (the fast composer; the reference is the paper's algorithm, linear), a peer's stream
    /// linear.
    #[arg(long)]
    blend: Option<Blend>,
    /// What a clipped pixel of an 8-bit view stands for: halo (the default: its light recovered from the pixels
    /// round its clipped region) or bound (the clip level, a lower bound; docs/results.md).
    #[arg(long)]
    clip: Option<ClipMode>,
    /// Pixel boxes of blur undone in each view before sampling, 0 to 4: 2 (the default) undoes the pixel's own
    /// box and the composer's reconstruction, 0 nothing (docs/results.md).
    #[arg(long, allow_negative_numbers = true)]
    deblur: Option<f32>,
}

impl PolicyArgs {
    /// The policy flags given on the command line (`--composer` aside): a
    /// scene's plan sets all of them, so none may come with `--scene`.
    fn given(&self) -> Vec<&'static str> {
        let flags = [
            ("--policy", self.policy.is_some()),
            ("--samples", self.samples.is_some()),
            ("--face-res", self.face_res.is_some()),
            ("--age-ms", self.age_ms.is_some()),
            ("--radius", self.radius.is_some()),
            ("--detail-radius", self.detail_radius.is_some()),
            ("--sharpness", self.sharpness.is_some()),
            ("--reliability", self.reliability.is_some()),
            ("--order", self.order.is_some()),
            ("--fill", self.fill.is_some()),
            ("--blend", self.blend.is_some()),
            ("--clip", self.clip.is_some()),
            ("--deblur", self.deblur.is_some()),
        ];
        flags.into_iter().filter(|(_, given)| *given).map(|(name, _)| name).collect()
    }

    /// Fails when a policy flag comes with `--scene` (it would be ignored).
    fn check_scene(&self) -> Result<()> {
        let given = self.given();
        anyhow::ensure!(
            given.is_empty(),
            "{} cannot be combined with --scene: the scene's plan sets the policy (docs/scene.md)",
            given.join(", ")
        );
        Ok(())
    }

    /// The policy asked for; `still` (unwrap, demo: one estimate from still
    /// views) takes `unwrap::STILL_VIEWS_ORDER` unless `--order` is given,
    /// `unwrap::STILL_VIEWS_FILL` unless `--fill` is given and
    /// the detail radius (`unwrap::STILL_VIEWS_DETAIL_RADIUS`) unless
    /// `--detail-radius` is given, a peer's stream the preset's (stratified,
    /// no detail radius), and, without `--policy` and `--samples`, every
    /// ball pixel (`unwrap::STILL_VIEWS_BUDGET`).
    fn build(&self, still: bool) -> Result<(Policy, ComposerKind)> {
        let mut p = Policy::preset(self.policy.as_deref().unwrap_or("SV"))?;
        if still {
            p = unwrap::for_still_views(p);
            if self.policy.is_none() && self.samples.is_none() {
                p.samples_per_list = unwrap::STILL_VIEWS_BUDGET;
            }
        }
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
        if let Some(v) = self.detail_radius {
            p.detail_radius = (v != 0.0).then_some(v);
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
                OrderArg::Pooled => SampleOrder::Pooled,
                OrderArg::Merged => SampleOrder::Merged,
            };
        }
        if let Some(v) = self.fill {
            p.fill = v;
        }
        if let Some(v) = self.blend {
            p = p.with_blend(v);
        }
        if let Some(v) = self.clip {
            p.clip = v;
        }
        if let Some(v) = self.deblur {
            p.deblur = v;
        }
        p.validate()?;
        let c = match self.composer {
            ComposerArg::Reference => ComposerKind::Reference,
            ComposerArg::Fast => ComposerKind::Fast,
        };
        // Nothing asked for is silently ignored: a peer's stream composes
        // batch by batch, and the reference is the paper's algorithm.
        if let Some(r) = self.detail_radius.filter(|&r| r != 0.0) {
            anyhow::ensure!(
                still,
                "--detail-radius {r} applies to still views (unwrap, demo); a peer's stream composes batch by batch without it"
            );
            anyhow::ensure!(
                c == ComposerKind::Fast,
                "--detail-radius {r} applies to the fast composer; the reference composer is the paper's algorithm"
            );
        }
        if c == ComposerKind::Reference {
            p.detail_radius = None;
            p.overlap_blend = None;
        }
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
        /// A scene file (JSON, docs/scene.md): compute only what it needs; its plan replaces --policy.
        #[arg(long)]
        scene: Option<PathBuf>,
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
        /// Sensor noise: shot gain and read sigma, e.g. 0.001,0.002 (written into the view's JSON as its `noise` profile).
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
    /// Make a recording: frames of the probe from a moving or still camera.
    Record {
        /// Render the recording from an environment map (the only source for now).
        #[arg(long, required = true)]
        synthetic: bool,
        /// Environment map (.exr or .hdr); the embedded default when absent.
        #[arg(long)]
        env: Option<PathBuf>,
        /// Azimuth around the probe at the start, degrees.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        azimuth: f64,
        /// Elevation above the horizon, degrees.
        #[arg(long, default_value_t = 20.0, allow_hyphen_values = true)]
        elevation: f64,
        /// Distance from the probe centre, metres.
        #[arg(long, default_value_t = 0.4)]
        distance: f64,
        /// Frames to make.
        #[arg(long, default_value_t = 30)]
        frames: usize,
        /// Frames a second.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Camera motion: degrees of azimuth a second around the probe.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        orbit: f64,
        /// Image width.
        #[arg(long, default_value_t = 320)]
        width: usize,
        /// Image height.
        #[arg(long, default_value_t = 240)]
        height: usize,
        /// Horizontal field of view, degrees.
        #[arg(long, default_value_t = 60.0)]
        fov: f64,
        /// Probe radius, metres.
        #[arg(long, default_value_t = 0.03)]
        probe_radius: f64,
        /// Add a lamp at AZIMUTH:ELEVATION degrees (6 degree disc, radiance 50).
        #[arg(long, allow_hyphen_values = true)]
        lamp: Option<String>,
        /// Switch the lamp off at these times, seconds (repeatable).
        #[arg(long = "lamp-off-at")]
        lamp_off_at: Vec<f64>,
        /// Switch the lamp on at these times, seconds (repeatable).
        #[arg(long = "lamp-on-at")]
        lamp_on_at: Vec<f64>,
        /// Probe id written into the manifest.
        #[arg(long)]
        target: Option<String>,
        /// Write 8-bit sRGB PNG frames of radiance x EXPOSURE (clipped at 1), as a phone records, instead of float
        /// EXR frames.
        #[arg(long, allow_hyphen_values = true)]
        ldr_exposure: Option<f64>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Join a room and replay a recording as the camera; write the estimate to --out.
    Run {
        /// Room to join.
        #[arg(long, env = "GLEAM_ROOM", default_value = "classroom")]
        room: String,
        /// The room's join secret (as the host prints it).
        #[arg(long, env = "GLEAM_SECRET", hide_env_values = true)]
        secret: String,
        /// Host address (repeatable); without it the host is found over mDNS.
        #[arg(long = "host")]
        hosts: Vec<std::net::SocketAddr>,
        /// The host's certificate fingerprint (16 to 64 hex digits, as printed by gleam-host).
        #[arg(long)]
        fingerprint: Option<String>,
        /// Known-hosts file: the host's fingerprint is remembered there on first use.
        #[arg(long)]
        known_hosts: Option<PathBuf>,
        /// This peer's name.
        #[arg(long, default_value = "peer")]
        name: String,
        /// Probe id (default: the recording's, else "ball").
        #[arg(long)]
        target: Option<String>,
        /// Recording to replay as the camera.
        #[arg(long)]
        replay: PathBuf,
        /// Replay the recording again and again.
        #[arg(long = "loop")]
        looping: bool,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Output directory (estimate.exr, sh.json, preview.png, status.json).
        #[arg(long)]
        out: PathBuf,
        /// Milliseconds between rewrites of the outputs.
        #[arg(long, default_value_t = 1000)]
        write_interval_ms: u64,
        /// Width of estimate.exr.
        #[arg(long, default_value_t = 512, allow_negative_numbers = true)]
        width: usize,
        /// Add this to the device clock (simulates a device whose clock is off).
        #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
        clock_offset_ms: i64,
        #[command(flatten)]
        policy: PolicyArgs,
        /// A scene file (JSON, docs/scene.md): compute only what it needs; its plan replaces --policy.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Compose as soon as samples arrive, at most once per this many ms (default: at each update interval).
        #[arg(long)]
        on_arrival_ms: Option<u64>,
        /// Print the summary as one JSON object on the last line.
        #[arg(long)]
        json: bool,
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

/// `$XDG_CONFIG_HOME/gleam/known_hosts`, else `$HOME/.config/gleam/known_hosts`, else `./gleam-known-hosts`.
fn default_known_hosts() -> PathBuf {
    if let Some(x) = std::env::var_os("XDG_CONFIG_HOME").filter(|v| !v.is_empty()) {
        return PathBuf::from(x).join("gleam/known_hosts");
    }
    match std::env::var_os("HOME").filter(|v| !v.is_empty()) {
        Some(h) => PathBuf::from(h).join(".config/gleam/known_hosts"),
        None => PathBuf::from("gleam-known-hosts"),
    }
}

/// Sets `stop` on Ctrl-C or SIGTERM (a small runtime on its own thread).
fn watch_signals(stop: Arc<AtomicBool>) {
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
        rt.block_on(async {
            #[cfg(unix)]
            {
                let Ok(mut term) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) else { return };
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            #[cfg(not(unix))]
            let _ = tokio::signal::ctrl_c().await;
        });
        stop.store(true, Ordering::Relaxed);
    });
}

/// Runs the command; an error is printed once, each cause only if not
/// already said (`gleam_proto::report`), with exit status 1.
fn main() -> std::result::Result<(), gleam_proto::report::Reported> {
    try_main().map_err(|e| gleam_proto::report::Reported::of(e.as_ref()))
}

fn try_main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Unwrap { views, policy, out, width, sh, preview, truth, json, scene: Some(scene_path) } => {
            policy.check_scene()?;
            let (policy, composer) = policy.build(true)?;
            let scene = gleam_peer::scene::read_scene(&scene_path)?;
            let opts = UnwrapOptions { views, policy, composer, out, width, sh, preview, truth };
            let r = gleam_peer::scene::unwrap_scene(&opts, &scene, composer)?;
            print!("{}", gleam_peer::scene::format_scene_report(&r));
            if json {
                println!("{}", serde_json::to_string(&r).context("serialising the report")?);
            }
        }
        Command::Unwrap { views, policy, out, width, sh, preview, truth, json, scene: None } => {
            let (policy, composer) = policy.build(true)?;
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
        Command::Record {
            synthetic: _,
            env,
            azimuth,
            elevation,
            distance,
            frames,
            fps,
            orbit,
            width,
            height,
            fov,
            probe_radius,
            lamp,
            lamp_off_at,
            lamp_on_at,
            target,
            ldr_exposure,
            out,
        } => {
            let (map, name) = load_env(env.as_deref())?;
            let lamp = lamp.as_deref().map(recording::parse_direction).transpose()?.map(|d| (d, 6.0, 50.0));
            let mut lighting = Vec::new();
            for (times, state) in [(&lamp_off_at, LampState::Off), (&lamp_on_at, LampState::On)] {
                for t in times {
                    anyhow::ensure!(t.is_finite() && *t >= 0.0, "lamp switch time {t} must be a non-negative number of seconds");
                    anyhow::ensure!(lamp.is_some(), "--lamp-off-at and --lamp-on-at need --lamp AZ:EL");
                    lighting.push(LightingEvent { t_ms: (t * 1000.0).round() as i64, lamp: state });
                }
            }
            lighting.sort_by_key(|e| e.t_ms);
            let spec = SyntheticSpec {
                viewpoint: Viewpoint {
                    azimuth_deg: azimuth,
                    elevation_deg: elevation,
                    distance_m: distance,
                    width,
                    height,
                    fov_deg: fov,
                    probe_radius_m: probe_radius,
                    timestamp_ms: 0,
                },
                frames,
                fps,
                orbit_deg_per_s: orbit,
                lamp,
                lighting,
                supersample: 2,
                target,
                ldr_exposure,
            };
            let m = recording::record_synthetic(&map, &spec, &out)?;
            println!("wrote {} frames of {name} to {}", m.frames.len(), out.display());
        }
        Command::Run {
            room,
            secret,
            hosts,
            fingerprint,
            known_hosts,
            name,
            target,
            replay: replay_dir,
            looping,
            duration,
            out,
            write_interval_ms,
            width,
            clock_offset_ms,
            policy,
            scene,
            on_arrival_ms,
            json,
        } => {
            if scene.is_some() {
                policy.check_scene()?;
            }
            let (policy, composer) = policy.build(false)?;
            let plan = match &scene {
                Some(p) => {
                    let plan = gleam_core::scene::Plan::for_scene(&gleam_peer::scene::read_scene(p)?);
                    print!("{}", gleam_peer::scene::format_plan(&plan));
                    if plan.outputs.cubemap_res.is_none() {
                        println!("not written (the scene does not need it): estimate.exr, preview.png");
                    }
                    Some(plan)
                }
                None => None,
            };
            let discovery: Arc<dyn Discovery> =
                if hosts.is_empty() { Arc::new(MdnsDiscovery) } else { Arc::new(StaticDiscovery { addrs: hosts }) };
            let trust = match (fingerprint, known_hosts) {
                (Some(fp), _) => Trust::Pinned(FingerprintPin::parse(&fp)?),
                (None, Some(p)) => Trust::KnownHosts(p),
                (None, None) => Trust::KnownHosts(default_known_hosts()),
            };
            let target = match target {
                Some(t) => t,
                None => recording::load(&replay_dir)?.target.unwrap_or_else(|| "ball".into()),
            };
            if let Some(d) = duration {
                anyhow::ensure!(d.is_finite() && d > 0.0, "--duration {d} must be a positive number of seconds");
            }
            let mut config = PeerConfig::new(&name, &room, &secret, &target, discovery, trust);
            config.policy = policy;
            config.composer = composer;
            config.plan = plan;
            if let Some(ms) = on_arrival_ms {
                anyhow::ensure!((1..=60_000).contains(&ms), "--on-arrival-ms {ms} must be 1 to 60000");
                config.compose_on_arrival = Some(Duration::from_millis(ms));
            }
            config.device_clock_offset_ms = clock_offset_ms;
            let opts = RunOptions {
                config,
                replay: replay_dir,
                looping,
                out,
                duration: duration.map(Duration::from_secs_f64),
                write_interval: Duration::from_millis(write_interval_ms),
                width,
                progress: true,
            };
            let stop = Arc::new(AtomicBool::new(false));
            watch_signals(stop.clone());
            let s = replay::run(&opts, &stop)?;
            let lat = s.relay_latency_ms.map_or("none received".into(), |(a, b)| format!("p50 {a:.1} ms, p99 {b:.1} ms"));
            println!(
                "{} frames replayed, outputs written {} times to {}; batches sent {}, received {}, rejected {}; relay latency {lat}",
                s.frames,
                s.writes,
                opts.out.display(),
                s.status.batches_sent,
                s.status.batches_received,
                s.status.batches_rejected
            );
            if let Some(f) = &s.status.fatal {
                println!("not connected: {f}");
            }
            if json {
                println!("{}", serde_json::to_string(&s).context("serialising the summary")?);
            }
        }
        Command::Demo { env, views, policy, out, json } => {
            let (policy, composer) = policy.build(true)?;
            let (map, name) = load_env(env.as_deref())?;
            let r = demo::run(&map, &name, views, policy, composer, &out)?;
            print_report(&r, json)?;
        }
    }
    Ok(())
}
