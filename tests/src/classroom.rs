//! `gleam-sim classroom`: one host and N peers in one process on 127.0.0.1,
//! over real QUIC sockets with static discovery (no multicast). Each peer
//! replays its own recorded viewpoint of the same probe at 30 frames a
//! second and composes its own map; the harness scores every estimate
//! against the true map as it runs.
//!
//! Viewpoints stand around the probe as students in a room would: azimuths
//! spread evenly (offset 17°), elevations cycling 10°, 35°, 20°, 45°,
//! distances cycling 0.3, 0.4, 0.5, 0.6 m. Each recording holds four poses
//! swaying ±1.5° (a hand-held phone), per lamp state.
//!
//! `dynamic`: a lamp (60° azimuth, 35° elevation, 6° disc, radiance 50)
//! shines from the start, switches off at 40 % of the run and on again at
//! 70 %. For each switch the report gives how long each peer's error takes to
//! return to within 10 % of its steady-state error for the new lighting (the
//! median error over the last 30 % of the interval before the next switch).

use anyhow::{Context, Result};
use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::compose::ComposerKind;
use gleam_core::glam::Vec3;
use gleam_core::metrics::{ErrorMetrics, GroundTruth, COMPARISON_WIDTH};
use gleam_core::policy::Policy;
use gleam_core::sampling::SourceId;
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{RgbImage, ViewMeta};
use gleam_host::embedded::EmbeddedHost;
use gleam_peer::net::discovery::StaticDiscovery;
use gleam_peer::net::trust::Trust;
use gleam_peer::net::{Peer, PeerConfig, SELF_SOURCE};
use gleam_peer::recording::{with_lamp, LampState, LightingEvent};
use gleam_peer::render::Viewpoint;
use gleam_proto::auth::FingerprintPin;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The room the harness uses.
pub const ROOM: &str = "classroom";
/// The dynamic lamp: direction azimuth and elevation in degrees, angular radius, radiance.
pub const LAMP: (f64, f64, f32, f32) = (60.0, 35.0, 6.0, 50.0);

/// One classroom run.
#[derive(Debug, Clone)]
pub struct ClassroomConfig {
    /// The room's environment (the truth).
    pub env: EquirectMap,
    /// Its name, for the report.
    pub env_name: String,
    /// Number of peers (viewpoints).
    pub viewpoints: usize,
    /// Every peer's policy.
    pub policy: Policy,
    /// Every peer's composer.
    pub composer: ComposerKind,
    /// How long the peers replay.
    pub duration: Duration,
    /// The lamp switches off and on.
    pub dynamic: bool,
    /// Frames a second of each peer.
    pub fps: f64,
    /// Frame size, pixels.
    pub frame_size: (usize, usize),
    /// `Some(exposure)`: every camera records 8-bit sRGB frames of
    /// `radiance x exposure`, clipped at 1, as phones do (the policy's
    /// [`Policy::clip`] says what the clipped pixels stand for); `None`:
    /// float frames.
    pub ldr_exposure: Option<f64>,
    /// Device clock offsets, ms, given to the peers in turn (empty: all 0).
    pub clock_offsets_ms: Vec<i64>,
    /// Peer `index` joins only after this long (the late joiner).
    pub late_join: Option<(usize, Duration)>,
    /// Every peer composes on arrival, at most once per this gap
    /// ([`gleam_peer::net::PeerConfig::compose_on_arrival`]); `None`: at each
    /// update interval.
    pub compose_on_arrival: Option<Duration>,
    /// Print a progress line each second.
    pub progress: bool,
    /// Write maps, previews and the report here.
    pub out: Option<PathBuf>,
}

impl ClassroomConfig {
    /// Defaults: 4 viewpoints, MV5, fast composer, 6 s, static, 30 fps, 320x240.
    #[must_use]
    pub fn new(env: EquirectMap, env_name: &str) -> ClassroomConfig {
        ClassroomConfig {
            env,
            env_name: env_name.into(),
            viewpoints: 4,
            policy: Policy::custom(2000, 200, 64),
            composer: ComposerKind::Fast,
            duration: Duration::from_secs(6),
            dynamic: false,
            fps: 30.0,
            frame_size: (320, 240),
            ldr_exposure: None,
            clock_offsets_ms: Vec::new(),
            late_join: None,
            compose_on_arrival: None,
            progress: false,
            out: None,
        }
    }
}

/// The viewpoint of student `k` of `n`.
#[must_use]
pub fn viewpoint(k: usize, n: usize, size: (usize, usize)) -> Viewpoint {
    Viewpoint {
        azimuth_deg: 17.0 + 360.0 * k as f64 / n.max(1) as f64,
        elevation_deg: [10.0, 35.0, 20.0, 45.0][k % 4],
        distance_m: [0.3, 0.4, 0.5, 0.6][k % 4],
        width: size.0,
        height: size.1,
        ..Viewpoint::default()
    }
}

/// The lamp's switches for a run of `duration` (empty when static).
#[must_use]
pub fn lighting(dynamic: bool, duration: Duration) -> Vec<LightingEvent> {
    if !dynamic {
        return Vec::new();
    }
    let ms = duration.as_millis() as i64;
    vec![LightingEvent { t_ms: ms * 4 / 10, lamp: LampState::Off }, LightingEvent { t_ms: ms * 7 / 10, lamp: LampState::On }]
}

fn lamp_dir() -> Vec3 {
    let (a, e) = (LAMP.0.to_radians(), LAMP.1.to_radians());
    Vec3::new((a.sin() * e.cos()) as f32, e.sin() as f32, (-a.cos() * e.cos()) as f32)
}

/// Per-peer results.
#[derive(Debug, Clone, Serialize)]
pub struct PeerReport {
    /// Its name.
    pub name: String,
    /// Its id at the host.
    pub peer_id: Option<u32>,
    /// Ground-truth error of its last estimate against the lighting at that time.
    pub error: Option<ErrorMetrics>,
    /// Coverage of its last estimate.
    pub coverage: f32,
    /// Freshness of its last estimate, ms.
    pub freshness_ms: i64,
    /// Mean time between its estimates, ms.
    pub update_interval_ms: f64,
    /// Mean composition time, ms.
    pub compose_ms: f64,
    /// Samples its last estimate used, by source (0: its own).
    pub samples_by_source: BTreeMap<SourceId, usize>,
    /// End-to-end latency, capture at another peer to this peer's composed map: p50, p99, ms.
    pub e2e_latency_ms: Option<(f32, f32)>,
    /// Camera frames it submitted a second over the run (the harness asks for
    /// `fps`; fewer when this machine cannot sample every peer's frames in time).
    pub frames_per_s: f64,
    /// The relay's part of it: capture at another peer to the batch's arrival
    /// here (host clock), p50 and p99, ms.
    pub relay_latency_ms: Option<(f32, f32)>,
    /// Bytes sent and received.
    pub bytes_out: u64,
    /// Bytes received.
    pub bytes_in: u64,
    /// For each lamp switch: ms until its error was within 10 % of the new steady state (None: never).
    pub recovery_ms: Vec<Option<f64>>,
    /// Estimates scored over the run.
    pub scored: usize,
    /// Mean log RMSE of every scored estimate (NaN when none).
    pub mean_log_rmse: f64,
}

/// The whole run.
#[derive(Debug, Clone, Serialize)]
pub struct ClassroomReport {
    /// Environment name.
    pub env: String,
    /// Peers.
    pub viewpoints: usize,
    /// The policy.
    pub policy: Policy,
    /// The composer.
    pub composer: &'static str,
    /// Seconds replayed.
    pub duration_s: f64,
    /// Whether the lamp switched.
    pub dynamic: bool,
    /// The switches.
    pub lighting: Vec<LightingEvent>,
    /// Per peer.
    pub peers: Vec<PeerReport>,
    /// The host's counters at the end.
    pub host: gleam_proto::relay::RelayStats,
}

impl ClassroomReport {
    /// Mean log-radiance RMSE over the peers that have an estimate.
    #[must_use]
    pub fn mean_log_rmse(&self) -> f64 {
        let v: Vec<f64> = self.peers.iter().filter_map(|p| p.error.map(|e| e.log_rmse as f64)).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }

    /// Mean coverage over the peers.
    #[must_use]
    pub fn mean_coverage(&self) -> f64 {
        self.peers.iter().map(|p| p.coverage as f64).sum::<f64>() / self.peers.len().max(1) as f64
    }

    /// The per-peer table in Markdown.
    #[must_use]
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "| peer | log RMSE | rel RMSE | SH max rel | light ° | coverage | fresh ms | frames/s | update ms | compose ms | samples by source | e2e p50/p99 ms | out KB | in KB | recovery ms |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for p in &self.peers {
            let e = p.error.map_or("-".to_string(), |e| {
                format!("{:.4} | {:.4} | {:.4} | {:.2}", e.log_rmse, e.rmse_rel, e.sh_max_rel, e.light_angle_deg)
            });
            let e = if p.error.is_none() { "- | - | - | -".to_string() } else { e };
            let src: Vec<String> =
                p.samples_by_source.iter().map(|(k, v)| if *k == SELF_SOURCE { format!("self:{v}") } else { format!("{k}:{v}") }).collect();
            let lat = p.e2e_latency_ms.map_or("-".into(), |(a, b)| format!("{a:.0}/{b:.0}"));
            let rec: Vec<String> = p.recovery_ms.iter().map(|r| r.map_or("never".into(), |v| format!("{v:.0}"))).collect();
            let _ = writeln!(
                s,
                "| {} | {e} | {:.3} | {} | {:.1} | {:.1} | {:.2} | {} | {lat} | {:.0} | {:.0} | {} |",
                p.name,
                p.coverage,
                p.freshness_ms,
                p.frames_per_s,
                p.update_interval_ms,
                p.compose_ms,
                src.join(" "),
                p.bytes_out as f64 / 1e3,
                p.bytes_in as f64 / 1e3,
                if rec.is_empty() { "-".into() } else { rec.join(", ") }
            );
        }
        s
    }
}

/// Frames of one peer: poses × lamp states.
#[derive(Debug)]
struct PeerFrames {
    /// `[lamp on, lamp off]` (one set when static), each four sway poses.
    sets: Vec<Vec<(RgbImage, ViewMeta)>>,
}

fn render_frames(cfg: &ClassroomConfig, k: usize, lit: &EquirectMap) -> PeerFrames {
    let base = viewpoint(k, cfg.viewpoints, cfg.frame_size);
    let opts = CaptureOptions { supersample: 2, ldr_exposure: cfg.ldr_exposure, ..CaptureOptions::default() };
    let maps: Vec<&EquirectMap> = if cfg.dynamic { vec![lit, &cfg.env] } else { vec![&cfg.env] };
    let sets = maps
        .into_iter()
        .map(|m| {
            [-1.5, -0.5, 0.5, 1.5]
                .iter()
                .map(|sway| {
                    let mut vp = base;
                    vp.azimuth_deg += sway;
                    let c = capture(m, &vp.meta(), &opts);
                    (c.image, c.meta)
                })
                .collect()
        })
        .collect();
    PeerFrames { sets }
}

/// The recorded viewpoints of a run and their truths, reusable across runs
/// that differ only in policy or composer.
#[derive(Debug)]
pub struct Scene {
    /// Per peer.
    frames: Vec<PeerFrames>,
    /// The map with the lamp (the map itself when static).
    lit: EquirectMap,
    /// Truth with the lamp on (or static).
    truth_on: GroundTruth,
    /// Truth with the lamp off (dynamic only).
    truth_off: Option<GroundTruth>,
    /// What it was made for: (viewpoints, dynamic, frame size, the 8-bit
    /// exposure's bits).
    key: (usize, bool, (usize, usize), Option<u64>),
}

/// What a [`Scene`] rendered for `cfg` depends on.
fn scene_key(cfg: &ClassroomConfig) -> (usize, bool, (usize, usize), Option<u64>) {
    (cfg.viewpoints, cfg.dynamic, cfg.frame_size, cfg.ldr_exposure.map(f64::to_bits))
}

/// Renders the viewpoints of `cfg`.
pub fn render_scene(cfg: &ClassroomConfig) -> Result<Scene> {
    anyhow::ensure!((1..=32).contains(&cfg.viewpoints), "--viewpoints must be 1 to 32, got {}", cfg.viewpoints);
    let lamp = Some((lamp_dir(), LAMP.2, LAMP.3));
    let lit = if cfg.dynamic { with_lamp(&cfg.env, lamp) } else { cfg.env.clone() };
    let truth_on = GroundTruth::new(lit.clone(), COMPARISON_WIDTH).context("ground truth")?;
    let truth_off = if cfg.dynamic { Some(GroundTruth::new(cfg.env.clone(), COMPARISON_WIDTH).context("ground truth")?) } else { None };
    let frames = (0..cfg.viewpoints).map(|k| render_frames(cfg, k, &lit)).collect();
    Ok(Scene { frames, lit, truth_on, truth_off, key: scene_key(cfg) })
}

/// Runs one classroom.
pub fn run(cfg: &ClassroomConfig) -> Result<ClassroomReport> {
    if cfg.progress {
        eprintln!("rendering {} viewpoints of {} ...", cfg.viewpoints, cfg.env_name);
    }
    let scene = render_scene(cfg)?;
    run_in(cfg, &scene)
}

/// Runs one classroom on viewpoints already rendered for it.
pub fn run_in(cfg: &ClassroomConfig, scene: &Scene) -> Result<ClassroomReport> {
    anyhow::ensure!(scene.key == scene_key(cfg), "the scene was rendered for another configuration");
    anyhow::ensure!(
        cfg.duration >= Duration::from_millis(500) && cfg.duration <= Duration::from_secs(3600),
        "--duration must be 0.5 to 3600 s"
    );
    anyhow::ensure!(cfg.fps > 0.0 && cfg.fps <= 120.0, "fps must be in (0, 120]");
    cfg.policy.validate()?;
    let events = lighting(cfg.dynamic, cfg.duration);
    let (lit, truth_on, truth_off, frames) = (&scene.lit, &scene.truth_on, &scene.truth_off, &scene.frames);
    let state = tempdir()?;
    let host = EmbeddedHost::start(&state, "127.0.0.1:0".parse()?, ROOM, None, |c| c.max_peers = 64)?;
    let pin = FingerprintPin::parse(&host.fingerprint)?;
    let make = |k: usize| -> Result<Peer> {
        let mut pc = PeerConfig::new(
            &format!("student-{k}"),
            ROOM,
            &host.secret,
            "ball",
            Arc::new(StaticDiscovery { addrs: vec![host.addr] }),
            Trust::Pinned(pin.clone()),
        );
        pc.policy = cfg.policy;
        pc.composer = cfg.composer;
        pc.compose_on_arrival = cfg.compose_on_arrival;
        pc.device_clock_offset_ms = if cfg.clock_offsets_ms.is_empty() { 0 } else { cfg.clock_offsets_ms[k % cfg.clock_offsets_ms.len()] };
        pc.max_backoff = Duration::from_millis(500);
        Ok(Peer::start(pc)?)
    };
    let mut peers: Vec<Option<Peer>> = Vec::new();
    for k in 0..cfg.viewpoints {
        peers.push(if cfg.late_join.is_some_and(|(i, _)| i == k) { None } else { Some(make(k)?) });
    }
    let deadline = Instant::now() + Duration::from_secs(15);
    while peers.iter().flatten().any(|p| !p.status().connected) {
        anyhow::ensure!(
            Instant::now() < deadline,
            "peers did not join within 15 s: {:?}",
            peers.iter().flatten().map(|p| p.status().last_error).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let t0 = Instant::now();
    let frame_period = Duration::from_secs_f64(1.0 / cfg.fps);
    let mut next_frame = t0;
    let mut frame_no = 0usize;
    let mut last_scored: Vec<u64> = vec![0; cfg.viewpoints];
    // (elapsed ms, log RMSE) of every scored estimate, per peer.
    let mut series: Vec<Vec<(f64, f64)>> = vec![Vec::new(); cfg.viewpoints];
    let mut compose_ms: Vec<(f64, u64)> = vec![(0.0, 0); cfg.viewpoints];
    let mut last_progress = t0;
    let mut next_score = t0;
    while t0.elapsed() < cfg.duration {
        let now = Instant::now();
        let el_ms = t0.elapsed().as_millis() as i64;
        let lamp_on = gleam_peer::recording::lamp_on_at(&events, el_ms);
        if let Some((i, after)) = cfg.late_join {
            if peers[i].is_none() && t0.elapsed() >= after {
                peers[i] = Some(make(i)?);
            }
        }
        if now >= next_frame {
            for (k, p) in peers.iter().enumerate() {
                let Some(p) = p else { continue };
                let set = &frames[k].sets[if lamp_on || frames[k].sets.len() == 1 { 0 } else { 1 }];
                let (img, meta) = &set[frame_no % set.len()];
                p.submit_frame(img, meta)?;
            }
            frame_no += 1;
            next_frame += frame_period;
            if next_frame < now {
                next_frame = now + frame_period; // fell behind: skip, do not burst
            }
        }
        if now >= next_score {
            let truth = if lamp_on { truth_on } else { truth_off.as_ref().unwrap_or(truth_on) };
            for (k, p) in peers.iter().enumerate() {
                let Some(e) = p.as_ref().and_then(|p| p.latest()) else { continue };
                let Some(full) = e.full() else { continue };
                if e.number != last_scored[k] {
                    last_scored[k] = e.number;
                    compose_ms[k].0 += e.compose_ms;
                    compose_ms[k].1 += 1;
                    let m = truth.evaluate_estimate(full);
                    series[k].push((t0.elapsed().as_secs_f64() * 1e3, m.log_rmse as f64));
                }
            }
            next_score = now + Duration::from_millis(25);
        }
        if cfg.progress && last_progress.elapsed() >= Duration::from_secs(1) {
            let errs: Vec<String> = series.iter().map(|s| s.last().map_or("-".into(), |(_, e)| format!("{e:.3}"))).collect();
            let hs = host.stats.stats();
            eprintln!(
                "[{:5.1}/{:.1} s] lamp {} | peers {} | relayed {} batches | log RMSE per peer {}",
                t0.elapsed().as_secs_f64(),
                cfg.duration.as_secs_f64(),
                if cfg.dynamic {
                    if lamp_on {
                        "on "
                    } else {
                        "off"
                    }
                } else {
                    "-  "
                },
                hs.peers,
                hs.totals.batches_out,
                errs.join(" ")
            );
            last_progress = Instant::now();
        }
        let wake = next_frame.min(next_score);
        let n = Instant::now();
        if wake > n {
            std::thread::sleep((wake - n).min(Duration::from_millis(5)));
        }
    }
    let el_ms = t0.elapsed().as_millis() as i64;
    let lamp_on = gleam_peer::recording::lamp_on_at(&events, el_ms);
    let truth = if lamp_on { truth_on } else { truth_off.as_ref().unwrap_or(truth_on) };
    let duration_ms = t0.elapsed().as_secs_f64() * 1e3;
    // Snapshot every peer at once, before anything slow.
    let snaps: Vec<_> =
        peers.iter().map(|p| p.as_ref().map(|p| (p.status(), p.latest(), p.e2e_latencies_ms(), p.latencies_ms()))).collect();
    let mut reports = Vec::new();
    for (k, snap) in snaps.into_iter().enumerate() {
        let name = format!("student-{k}");
        let Some((st, latest, mut e2e, mut relay)) = snap else { continue };
        let relay = gleam_peer::replay::percentile(&mut relay, 0.5).zip(gleam_peer::replay::percentile(&mut relay, 0.99));
        // The harness runs peers without a scene plan: every estimate is full.
        let latest = latest.as_ref().and_then(|e| e.full());
        let e2e = gleam_peer::replay::percentile(&mut e2e, 0.5).zip(gleam_peer::replay::percentile(&mut e2e, 0.99));
        let recovery = recovery_times(&series[k], &events, duration_ms);
        let est_count = st.estimates.max(1);
        reports.push(PeerReport {
            name: name.clone(),
            peer_id: st.peer_id,
            error: latest.map(|e| truth.evaluate_estimate(e)),
            coverage: latest.map_or(0.0, |e| e.quality.coverage),
            freshness_ms: latest.map_or(0, |e| e.quality.freshness_ms),
            update_interval_ms: duration_ms / est_count as f64,
            compose_ms: if compose_ms[k].1 > 0 { compose_ms[k].0 / compose_ms[k].1 as f64 } else { f64::NAN },
            samples_by_source: latest.map(|e| e.quality.per_source.clone()).unwrap_or_default(),
            e2e_latency_ms: e2e,
            relay_latency_ms: relay,
            frames_per_s: st.frames as f64 / (duration_ms / 1e3).max(1e-3),
            bytes_out: st.bytes_sent,
            bytes_in: st.bytes_received,
            recovery_ms: recovery,
            scored: series[k].len(),
            mean_log_rmse: if series[k].is_empty() {
                f64::NAN
            } else {
                series[k].iter().map(|(_, e)| e).sum::<f64>() / series[k].len() as f64
            },
        });
        if let (Some(dir), Some(e)) = (&cfg.out, latest) {
            std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
            let map = EquirectMap::from_cubemap(&e.composition.cubemap, 512);
            gleam_peer::files::write_exr(&dir.join(format!("{name}.exr")), map.width, map.height, &map.pixels)?;
            gleam_peer::files::write_png_srgb8(
                &dir.join(format!("{name}.png")),
                map.width,
                map.height,
                &gleam_peer::files::preview_srgb8(&map.pixels),
            )?;
        }
    }
    let host_stats = host.stats.stats();
    // Stop every peer at once: each waits for its bye to be acknowledged.
    std::thread::scope(|scope| {
        for p in peers.into_iter().flatten() {
            scope.spawn(move || p.shutdown());
        }
    });
    host.stop();
    let _ = std::fs::remove_dir_all(&state);
    let report = ClassroomReport {
        env: cfg.env_name.clone(),
        viewpoints: cfg.viewpoints,
        policy: cfg.policy,
        composer: cfg.composer.name(),
        duration_s: duration_ms / 1e3,
        dynamic: cfg.dynamic,
        lighting: events,
        peers: reports,
        host: host_stats,
    };
    if let Some(dir) = &cfg.out {
        let truth_map = EquirectMap::from_fn(512, 256, |d| if lamp_on { lit.sample(d) } else { cfg.env.sample(d) });
        gleam_peer::files::write_png_srgb8(&dir.join("truth.png"), 512, 256, &gleam_peer::files::preview_srgb8(&truth_map.pixels))?;
        gleam_peer::files::write_json(&dir.join("report.json"), &report)?;
        std::fs::write(dir.join("report.md"), report.table()).with_context(|| format!("{}", dir.display()))?;
    }
    Ok(report)
}

/// For each switch, ms until the error is within 10 % of the steady state of
/// the new lighting (median over the last 30 % of its interval).
#[must_use]
pub fn recovery_times(series: &[(f64, f64)], events: &[LightingEvent], end_ms: f64) -> Vec<Option<f64>> {
    let mut out = Vec::new();
    for (i, ev) in events.iter().enumerate() {
        let start = ev.t_ms as f64;
        let stop = events.get(i + 1).map_or(end_ms, |n| n.t_ms as f64);
        let tail_from = start + 0.7 * (stop - start);
        let mut tail: Vec<f64> = series.iter().filter(|(t, _)| *t >= tail_from && *t < stop).map(|(_, e)| *e).collect();
        if tail.is_empty() {
            out.push(None);
            continue;
        }
        tail.sort_by(f64::total_cmp);
        let steady = tail[tail.len() / 2];
        let hit = series.iter().find(|(t, e)| *t >= start && *t < stop && *e <= 1.1 * steady);
        out.push(hit.map(|(t, _)| t - start));
    }
    out
}

fn tempdir() -> Result<PathBuf> {
    let d = std::env::temp_dir().join(format!("gleam-classroom-{}-{}", std::process::id(), rand_suffix()));
    std::fs::create_dir_all(&d).with_context(|| format!("{}", d.display()))?;
    Ok(d)
}

/// Unique within the process (runs may go in parallel, as tests do).
fn rand_suffix() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}
