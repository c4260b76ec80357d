//! `gleam-peer run`: a networked peer whose camera is a recording. It
//! replays the frames at their own pace (looping if asked), shares samples
//! with the room, and writes its estimate to `--out` atomically: a reader
//! never sees a half-written file.
//!
//! Files in `--out`, rewritten every `--write-interval-ms`:
//! `estimate.exr` (equirectangular, conventions of `docs/conventions.md`),
//! `sh.json` (SH, dominant light, quality factors), `preview.png`,
//! `status.json` (connection and counters). With a scene plan
//! (`PeerConfig::plan`), only what the plan computes: `estimate.exr` and
//! `preview.png` only when it composes a cubemap, `estimate-ggx-R.exr` for
//! each prefiltered roughness R, and `sh.json` with the SH and light it has,
//! its quality factors and the plan itself.

use crate::files::{self, FileError};
use crate::net::{Peer, PeerConfig, PeerOutput, PeerStatus, StartError};
use crate::recording::{self, RecordingError};
use crate::unwrap::ShFile;
use gleam_core::estimate::Quality;
use gleam_core::light::DominantLight;
use gleam_core::scene::Plan;
use gleam_core::sphere::EquirectMap;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How `run` runs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The peer.
    pub config: PeerConfig,
    /// The recording to replay.
    pub replay: PathBuf,
    /// Start again at the end.
    pub looping: bool,
    /// Output directory.
    pub out: PathBuf,
    /// Stop after this long (default: the recording's length, or forever when looping).
    pub duration: Option<Duration>,
    /// How often the outputs are rewritten.
    pub write_interval: Duration,
    /// Width of the equirectangular output.
    pub width: usize,
    /// Print a progress line every second.
    pub progress: bool,
}

/// Why `run` failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The recording is invalid.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// The peer could not start.
    #[error(transparent)]
    Start(#[from] StartError),
    /// An output could not be written.
    #[error(transparent)]
    File(#[from] FileError),
    /// A frame could not be sampled.
    #[error("frame {index}: {source}")]
    Frame {
        /// Its index.
        index: usize,
        /// Why.
        source: crate::net::SubmitError,
    },
    /// An argument is out of range.
    #[error("{0}")]
    Argument(String),
}

/// The SH file of `run`: coefficients plus the rest of the estimate.
#[derive(Debug, Serialize)]
struct EstimateFile<'a> {
    /// Coefficients and their convention.
    #[serde(flatten)]
    sh: ShFile,
    /// The dominant light.
    light: Option<LightJson>,
    /// Quality factors.
    quality: &'a Quality,
    /// Host-clock time of the estimate, ms.
    at_host_ms: i64,
    /// Its number.
    number: u64,
}

/// A dominant light in JSON.
#[derive(Debug, Serialize)]
struct LightJson {
    direction: [f32; 3],
    colour: [f32; 3],
    intensity: f32,
    contrast: f32,
}

impl From<&DominantLight> for LightJson {
    fn from(l: &DominantLight) -> Self {
        LightJson { direction: l.direction.to_array(), colour: l.colour.to_array(), intensity: l.intensity, contrast: l.contrast }
    }
}

/// What `run` did.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Frames submitted.
    pub frames: u64,
    /// Times the outputs were written.
    pub writes: u64,
    /// Relay latency of received batches, p50 and p99, ms.
    pub relay_latency_ms: Option<(f32, f32)>,
    /// The peer's final status.
    pub status: PeerStatus,
}

/// Percentile `q` in [0, 1] of `v` (nearest rank).
#[must_use]
pub fn percentile(v: &mut [f32], q: f64) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    Some(v[i])
}

/// Runs until the recording ends (or `duration`, or `stop`).
pub fn run(opts: &RunOptions, stop: &AtomicBool) -> Result<RunSummary, RunError> {
    if !(16..=8192).contains(&opts.width) || opts.width % 2 != 0 {
        return Err(RunError::Argument(format!("--width {} must be even, 16 to 8192", opts.width)));
    }
    if opts.write_interval < Duration::from_millis(10) {
        return Err(RunError::Argument("--write-interval-ms must be at least 10".into()));
    }
    let rec = recording::load(&opts.replay)?;
    std::fs::create_dir_all(&opts.out).map_err(|e| FileError::Io { path: opts.out.clone(), source: e })?;
    let peer = Peer::start(opts.config.clone())?;
    let span = Duration::from_millis(rec.span_ms().max(0) as u64);
    let frame_gap = if rec.frames.len() > 1 { span / (rec.frames.len() as u32 - 1) } else { Duration::from_millis(33) };
    let period = span + frame_gap;
    let duration = opts.duration.or(if opts.looping { None } else { Some(period) });
    let t0 = Instant::now();
    let first_t = rec.frames[0].meta.timestamp_ms;
    let done = AtomicBool::new(false);
    let writes = std::sync::atomic::AtomicU64::new(0);
    // Outputs are written on their own thread, so slow disks or a loaded
    // machine never hold up the camera's frames.
    let frames = std::thread::scope(|scope| -> Result<u64, RunError> {
        let writer = scope.spawn(|| -> Result<(), RunError> {
            while !done.load(Ordering::Relaxed) {
                if write_outputs(&peer, opts)? {
                    writes.fetch_add(1, Ordering::Relaxed);
                }
                let until = Instant::now() + opts.write_interval;
                while Instant::now() < until && !done.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
            Ok(())
        });
        let result = replay_frames(&rec, &peer, opts, stop, duration, period, first_t, t0);
        done.store(true, Ordering::Relaxed);
        let w = writer.join().unwrap_or(Ok(()));
        let frames = result?;
        w?;
        Ok(frames)
    })?;
    if write_outputs(&peer, opts)? {
        writes.fetch_add(1, Ordering::Relaxed);
    }
    let writes = writes.load(Ordering::Relaxed);
    let mut lat = peer.latencies_ms();
    let relay_latency_ms = percentile(&mut lat, 0.5).zip(percentile(&mut lat, 0.99));
    let status = peer.status();
    peer.shutdown();
    Ok(RunSummary { frames, writes, relay_latency_ms, status })
}

/// Submits every frame when its time comes, until the end, `duration` or `stop`.
#[allow(clippy::too_many_arguments)]
fn replay_frames(
    rec: &recording::Recording,
    peer: &Peer,
    opts: &RunOptions,
    stop: &AtomicBool,
    duration: Option<Duration>,
    period: Duration,
    first_t: i64,
    t0: Instant,
) -> Result<u64, RunError> {
    let mut next_frame = 0usize;
    let mut lap = 0u32;
    let mut frames = 0;
    let mut last_progress = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) || duration.is_some_and(|d| t0.elapsed() >= d) {
            return Ok(frames);
        }
        let elapsed = t0.elapsed();
        while let Some(f) = rec.frames.get(next_frame) {
            let due = period * lap + Duration::from_millis((f.meta.timestamp_ms - first_t).max(0) as u64);
            if due > elapsed {
                break;
            }
            peer.submit_frame(&f.image, &f.meta).map_err(|source| RunError::Frame { index: next_frame, source })?;
            frames += 1;
            next_frame += 1;
            if next_frame == rec.frames.len() && opts.looping {
                next_frame = 0;
                lap += 1;
            }
        }
        if opts.progress && last_progress.elapsed() >= Duration::from_secs(1) {
            let st = peer.status();
            eprintln!(
                "[{:6.1} s] {} frames, {} estimates, {} | sent {} recv {} rejected {} | live samples by source {:?}",
                t0.elapsed().as_secs_f64(),
                st.frames,
                st.estimates,
                if st.connected { format!("joined as {}", st.peer_id.unwrap_or(0)) } else { "offline".into() },
                st.batches_sent,
                st.batches_received,
                st.batches_rejected,
                peer.samples_per_source()
            );
            last_progress = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The SH file of `run --scene`: only what the plan computed.
#[derive(Debug, Serialize)]
struct PlannedFile<'a> {
    /// Coefficients and their convention, when the plan has SH.
    #[serde(flatten)]
    sh: Option<ShFile>,
    /// The dominant light, when the plan has one.
    light: Option<LightJson>,
    /// Quality factors of a planned estimate.
    quality: PlannedQuality<'a>,
    /// Host-clock time of the estimate, ms.
    at_host_ms: i64,
    /// Its number.
    number: u64,
    /// The plan it followed.
    plan: &'a Plan,
}

/// Quality factors of a planned estimate.
#[derive(Debug, Serialize)]
struct PlannedQuality<'a> {
    /// Coverage of the composed map (`None`: the plan composes none).
    coverage: Option<f32>,
    /// Age of the oldest sample used, ms.
    freshness_ms: i64,
    /// Samples used.
    samples_used: usize,
    /// Samples held but left out by design (an SH-only plan fits only the
    /// newest lists of each source).
    samples_left_out: usize,
    /// Samples used per source.
    per_source: &'a std::collections::BTreeMap<gleam_core::sampling::SourceId, usize>,
    /// Milliseconds per stage: compose, SH, prefilter, light.
    times_ms: [f64; 4],
}

/// Writes the latest estimate (if any) and the status; true when an estimate was written.
fn write_outputs(peer: &Peer, opts: &RunOptions) -> Result<bool, RunError> {
    files::write_json(&opts.out.join("status.json"), &peer.status())?;
    let Some(e) = peer.latest() else { return Ok(false) };
    match &e.output {
        PeerOutput::Full(est) => {
            write_map(&est.composition.cubemap, opts)?;
            let f = EstimateFile {
                sh: ShFile::new(&est.sh),
                light: est.light.as_ref().map(LightJson::from),
                quality: &est.quality,
                at_host_ms: e.at_host_ms,
                number: e.number,
            };
            files::write_json(&opts.out.join("sh.json"), &f)?;
        }
        PeerOutput::Planned(p) => {
            if let Some(m) = &p.cubemap {
                write_map(m, opts)?;
            }
            for (r, level) in &p.prefiltered {
                crate::scene::write_prefiltered(&opts.out.join(crate::scene::prefiltered_name("estimate", *r)), level, opts.width)?;
            }
            let plan = opts.config.plan.as_ref().ok_or_else(|| RunError::Argument("a planned estimate without a plan".into()))?;
            let f = PlannedFile {
                sh: p.sh.as_ref().map(ShFile::new),
                light: p.light.as_ref().map(LightJson::from),
                quality: PlannedQuality {
                    coverage: p.coverage,
                    freshness_ms: p.oldest_ms.map_or(0, |o| e.at_host_ms.saturating_sub(o).max(0)),
                    samples_used: p.samples_used,
                    samples_left_out: p.samples_left_out,
                    per_source: &p.per_source,
                    times_ms: p.times_ms,
                },
                at_host_ms: e.at_host_ms,
                number: e.number,
                plan,
            };
            files::write_json(&opts.out.join("sh.json"), &f)?;
        }
    }
    Ok(true)
}

/// Writes `estimate.exr` and `preview.png` from a cubemap.
fn write_map(m: &gleam_core::cubemap::Cubemap, opts: &RunOptions) -> Result<(), RunError> {
    let map = EquirectMap::from_cubemap(m, opts.width);
    files::write_exr(&opts.out.join("estimate.exr"), map.width, map.height, &map.pixels)?;
    files::write_png_srgb8(&opts.out.join("preview.png"), map.width, map.height, &files::preview_srgb8(&map.pixels))?;
    Ok(())
}
