//! The networked peer: a library first. [`Peer::start`] connects (or keeps
//! trying), [`Peer::submit_frame`] samples a camera frame into the local
//! store and sends it to the room, and [`Peer::latest`] returns the newest
//! estimate without blocking the caller's render loop: composition runs on
//! its own thread at the policy's update interval, as the paper's auxiliary
//! thread does, and the network runs on another.
//!
//! Time: every sample in the store is stamped in the host's clock, which
//! this peer learns by [`gleam_proto::clock::ClockSync`]; ages therefore
//! mean the same on every device even when device clocks disagree. Without
//! a host, the last known offset (0 before the first host) is kept.
//!
//! Nothing is lost silently: batches that could not be queued for sending,
//! batches the host rejected, and samples the store dropped are counted in
//! [`PeerStatus`].

pub mod discovery;
mod session;
pub mod trust;

use crate::InstantClock;
use discovery::Discovery;
use gleam_core::compose::ComposerKind;
use gleam_core::estimate::{Estimate, Estimator};
use gleam_core::policy::Policy;
use gleam_core::sampling::{sample_view, SamplingError, SamplingStats, SourceId};
use gleam_core::scene::{Plan, PlanEstimate, Planner};
use gleam_core::store::{Batch, SampleStore, StoreStats};
use gleam_core::view::{RgbImage, ViewMeta};
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use trust::Trust;

/// The source id of this device's own samples in its store (the host gives
/// remote peers ids from 1).
pub const SELF_SOURCE: SourceId = 0;
/// Relay latencies remembered for statistics.
const LATENCY_WINDOW: usize = 65_536;

/// How a peer runs.
#[derive(Debug, Clone)]
pub struct PeerConfig {
    /// A name for people to read.
    pub name: String,
    /// The room to join.
    pub room: String,
    /// The room's join secret.
    pub secret: String,
    /// The probe id this peer observes.
    pub target: String,
    /// Sampling, age, capacity, face resolution and update interval.
    pub policy: Policy,
    /// The composer.
    pub composer: ComposerKind,
    /// A scene's plan ([`Plan::for_scene`]): when set, the peer computes only
    /// the plan's outputs and the plan's policy replaces `policy`.
    pub plan: Option<Plan>,
    /// Compose as soon as new samples arrive (remote or own), at most once
    /// per this gap; the update interval then bounds the time between
    /// compositions (so ages still advance). `None`: compose at every update
    /// interval only, as the paper's auxiliary thread does. Arrival-driven
    /// composition removes the wait for the next tick from the end-to-end
    /// latency, at the cost of more compositions per second.
    pub compose_on_arrival: Option<Duration>,
    /// How to find the host.
    pub discovery: Arc<dyn Discovery>,
    /// Whom to trust.
    pub trust: Trust,
    /// Added to this device's clock: lets tests and the harness simulate
    /// devices whose clocks disagree by seconds.
    pub device_clock_offset_ms: i64,
    /// How long one discovery round may take.
    pub discovery_timeout: Duration,
    /// Largest wait between reconnection attempts.
    pub max_backoff: Duration,
}

impl PeerConfig {
    /// A configuration with defaults: SV policy, fast composer, first-use
    /// trust in `known_hosts`, 2 s discovery, backoff up to 5 s.
    #[must_use]
    pub fn new(name: &str, room: &str, secret: &str, target: &str, discovery: Arc<dyn Discovery>, trust: Trust) -> PeerConfig {
        PeerConfig {
            name: name.into(),
            room: room.into(),
            secret: secret.into(),
            target: target.into(),
            policy: Policy::custom(4000, 200, 128),
            composer: ComposerKind::Fast,
            plan: None,
            compose_on_arrival: None,
            discovery,
            trust,
            device_clock_offset_ms: 0,
            discovery_timeout: Duration::from_secs(2),
            max_backoff: Duration::from_secs(5),
        }
    }
}

/// What one composition produced.
#[derive(Debug)]
pub enum PeerOutput {
    /// The full pipeline (no scene): cubemap, SH, dominant light, quality factors.
    Full(Estimate),
    /// A scene's plan: only the outputs the scene needs.
    Planned(PlanEstimate),
}

/// One published estimate.
#[derive(Debug)]
pub struct PeerEstimate {
    /// What was composed.
    pub output: PeerOutput,
    /// Host-clock time it was composed for, ms.
    pub at_host_ms: i64,
    /// 1 for the first estimate, +1 each.
    pub number: u64,
    /// Composition wall time, ms.
    pub compose_ms: f64,
}

impl PeerEstimate {
    /// The full estimate, when the peer runs without a scene plan.
    #[must_use]
    pub fn full(&self) -> Option<&Estimate> {
        match &self.output {
            PeerOutput::Full(e) => Some(e),
            PeerOutput::Planned(_) => None,
        }
    }

    /// Samples composed per source.
    #[must_use]
    pub fn per_source(&self) -> &BTreeMap<SourceId, usize> {
        match &self.output {
            PeerOutput::Full(e) => &e.quality.per_source,
            PeerOutput::Planned(p) => &p.per_source,
        }
    }

    /// Samples composed.
    #[must_use]
    pub fn samples_used(&self) -> usize {
        match &self.output {
            PeerOutput::Full(e) => e.quality.samples_used,
            PeerOutput::Planned(p) => p.samples_used,
        }
    }
}

/// What a peer has done and seen.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PeerStatus {
    /// Joined a host now.
    pub connected: bool,
    /// Id the host gave this peer.
    pub peer_id: Option<u32>,
    /// The host's address.
    pub host: Option<SocketAddr>,
    /// Sessions established so far.
    pub sessions: u64,
    /// Host minus device clock, ms (best probe).
    pub clock_offset_ms: i64,
    /// Round trip of the best clock probe, ms.
    pub clock_rtt_ms: Option<i64>,
    /// Set when the peer stopped trying to connect, and why (wrong secret,
    /// wrong room, fingerprint mismatch).
    pub fatal: Option<String>,
    /// The last connection problem.
    pub last_error: Option<String>,
    /// Frames submitted.
    pub frames: u64,
    /// Samples taken from them.
    pub samples_taken: u64,
    /// Batches handed to the network.
    pub batches_queued: u64,
    /// Batches written to the host.
    pub batches_sent: u64,
    /// Batches not sent: the send queue was full, or no host (counted).
    pub batches_not_sent: u64,
    /// Batches the host rejected (with the last reasons).
    pub batches_rejected: u64,
    /// The last rejection reasons (at most 8).
    pub rejections: VecDeque<String>,
    /// Samples clamped by the wire encoding (radiance over 65408, etc.).
    pub samples_clamped: u64,
    /// Batches received from other peers.
    pub batches_received: u64,
    /// Samples received from other peers.
    pub samples_received: u64,
    /// Received batches the store refused as already too old.
    pub batches_stale_on_arrival: u64,
    /// The room's other peers: id → name.
    pub roster: BTreeMap<u32, String>,
    /// Estimates published.
    pub estimates: u64,
    /// The store's counters.
    pub store: StoreStats,
    /// Frame bytes written to the host.
    pub bytes_sent: u64,
    /// Frame bytes read from the host.
    pub bytes_received: u64,
}

/// Why a frame could not be submitted.
#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    /// Sampling failed (the image does not match its metadata).
    #[error(transparent)]
    Sampling(#[from] SamplingError),
}

/// What one submitted frame gave.
#[derive(Debug, Clone, Copy)]
pub struct SubmitReport {
    /// The sampling pass.
    pub sampling: SamplingStats,
    /// Its capture time in the host clock, ms.
    pub capture_ms: i64,
    /// Whether it was queued for the room.
    pub queued: bool,
}

/// A batch waiting for the network thread.
#[derive(Debug)]
struct Outgoing {
    /// Host-clock capture time.
    capture_ms: i64,
    /// Camera position relative to the probe centre, metres.
    camera_from_probe: [f32; 3],
    /// Encoded samples.
    samples: Vec<u8>,
}

/// The device clock: Unix ms plus the configured offset, advanced monotonically.
#[derive(Debug, Clone, Copy)]
struct DeviceClock {
    /// Unix ms (+ offset) at `origin`.
    start_ms: i64,
    /// Monotonic origin.
    origin: Instant,
}

impl DeviceClock {
    fn new(offset_ms: i64) -> DeviceClock {
        let unix = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0);
        DeviceClock { start_ms: unix + offset_ms, origin: Instant::now() }
    }

    fn now_ms(&self) -> i64 {
        self.start_ms + self.origin.elapsed().as_millis() as i64
    }
}

/// State the caller's thread, the compose thread and the network share.
#[derive(Debug)]
struct Shared {
    /// Samples of every source, host-clock stamped.
    store: Mutex<SampleStore>,
    /// The newest estimate.
    latest: Mutex<Option<Arc<PeerEstimate>>>,
    /// Counters and connection state.
    status: Mutex<PeerStatus>,
    /// Relay latencies (host clock now − capture time) of received batches, ms.
    latencies: Mutex<VecDeque<f32>>,
    /// End-to-end latencies: capture at another peer to the end of the first
    /// composition here that uses it, ms.
    e2e: Mutex<VecDeque<f32>>,
    /// The device clock.
    clock: DeviceClock,
    /// Host minus device clock, ms.
    offset_ms: AtomicI64,
    /// The id the host gave, or -1.
    peer_id: AtomicI64,
    /// Set to stop every thread.
    stop: AtomicBool,
    /// Batches stored so far (own and remote), with a condition variable the
    /// compose thread waits on when it composes on arrival.
    arrivals: (Mutex<u64>, std::sync::Condvar),
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Shared {
    fn host_now_ms(&self) -> i64 {
        self.clock.now_ms() + self.offset_ms.load(Ordering::Relaxed)
    }

    /// Counts a stored batch and wakes the compose thread.
    fn notify_arrival(&self) {
        *lock(&self.arrivals.0) += 1;
        self.arrivals.1.notify_one();
    }
}

/// A running peer. Dropping it stops it (telling the host).
pub struct Peer {
    /// Shared with the threads.
    shared: Arc<Shared>,
    /// Sends batches to the network thread (bounded; full is counted).
    outbox: tokio::sync::mpsc::Sender<Outgoing>,
    /// Wakes the network thread to stop.
    stop_tx: tokio::sync::watch::Sender<bool>,
    /// The network thread.
    net: Option<JoinHandle<()>>,
    /// The compose thread.
    compose: Option<JoinHandle<()>>,
    /// Sampling and the rest.
    policy: Policy,
}

impl std::fmt::Debug for Peer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Peer").field("status", &self.status()).finish_non_exhaustive()
    }
}

/// Why a peer could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The policy is invalid.
    #[error(transparent)]
    Policy(#[from] gleam_core::policy::PolicyError),
    /// A thread or runtime could not start.
    #[error("cannot start the peer's threads: {0}")]
    Thread(#[from] std::io::Error),
    /// A name is empty or too long.
    #[error("{0}")]
    Config(String),
}

impl Peer {
    /// Starts the compose and network threads.
    pub fn start(mut config: PeerConfig) -> Result<Peer, StartError> {
        if let Some(plan) = &config.plan {
            config.policy = plan.policy;
        }
        config.policy.validate()?;
        for (what, v) in [("name", &config.name), ("room", &config.room), ("target", &config.target)] {
            if v.is_empty() || v.len() > gleam_proto::msg::MAX_NAME_BYTES {
                return Err(StartError::Config(format!("the peer's {what} must be 1 to 64 bytes, got {} bytes", v.len())));
            }
        }
        let shared = Arc::new(Shared {
            store: Mutex::new(SampleStore::new(config.policy.store_config())),
            latest: Mutex::new(None),
            status: Mutex::new(PeerStatus::default()),
            latencies: Mutex::new(VecDeque::new()),
            e2e: Mutex::new(VecDeque::new()),
            clock: DeviceClock::new(config.device_clock_offset_ms),
            offset_ms: AtomicI64::new(0),
            peer_id: AtomicI64::new(-1),
            stop: AtomicBool::new(false),
            arrivals: (Mutex::new(0), std::sync::Condvar::new()),
        });
        let (outbox, outbox_rx) = tokio::sync::mpsc::channel(16);
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let policy = config.policy;
        let compose = {
            let shared = shared.clone();
            let kind = config.composer;
            let composer = match config.plan.clone() {
                Some(plan) => ComposeJob::Planned(Planner::new(plan, kind)),
                None if kind == ComposerKind::Fast => ComposeJob::Incremental(Estimator::new(policy, kind)),
                None => ComposeJob::Full(Estimator::new(policy, kind)),
            };
            let on_arrival = config.compose_on_arrival;
            std::thread::Builder::new().name("gleam-compose".into()).spawn(move || compose_loop(shared, policy, composer, on_arrival))?
        };
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        let net = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("gleam-net".into())
                .spawn(move || rt.block_on(session::net_main(shared, config, outbox_rx, stop_rx)))?
        };
        Ok(Peer { shared, outbox, stop_tx, net: Some(net), compose: Some(compose), policy })
    }

    /// Samples one camera frame into the store and sends it to the room.
    /// Its capture time is now, in the host clock; the frame's own
    /// `timestamp_ms` is not used.
    pub fn submit_frame(&self, image: &RgbImage, meta: &ViewMeta) -> Result<SubmitReport, SubmitError> {
        let opts = self.policy.sampling(SELF_SOURCE);
        let (mut samples, sampling) = sample_view(image, meta, &opts)?;
        let now = self.shared.host_now_ms();
        for s in &mut samples {
            s.timestamp_ms = now;
        }
        let rel = meta.translation - meta.probe_center;
        let camera_from_probe = [rel.x as f32, rel.y as f32, rel.z as f32];
        let mut encoded = Vec::new();
        let mut clamped = 0;
        let joined = self.shared.peer_id.load(Ordering::Relaxed) >= 0;
        if joined && !samples.is_empty() {
            // Samples from sample_view are valid; an error would be a bug upstream, counted as not sent.
            match gleam_proto::codec::encode_samples(&samples, &mut encoded) {
                Ok(r) => clamped = (r.clamped_radiance + r.clamped_reliability + r.clamped_footprint) as u64,
                Err(e) => {
                    tracing::warn!("frame not sent: {e}");
                    encoded.clear();
                }
            }
        }
        let n = samples.len() as u64;
        let stored = lock(&self.shared.store).handle_batch(Batch { source: SELF_SOURCE, timestamp_ms: now, samples }, now);
        match stored {
            Ok(_) => self.shared.notify_arrival(),
            Err(e) => tracing::warn!("own frame not stored: {e}"),
        }
        let queued = !encoded.is_empty() && self.outbox.try_send(Outgoing { capture_ms: now, camera_from_probe, samples: encoded }).is_ok();
        let mut st = lock(&self.shared.status);
        st.frames += 1;
        st.samples_taken += n;
        st.samples_clamped += clamped;
        if queued {
            st.batches_queued += 1;
        } else if n > 0 {
            st.batches_not_sent += 1;
        }
        Ok(SubmitReport { sampling, capture_ms: now, queued })
    }

    /// The newest estimate, if any (an `Arc` clone: never waits on
    /// composition). When no sample is live any more, the last estimate stays;
    /// its `at_host_ms` says when it was made.
    #[must_use]
    pub fn latest(&self) -> Option<Arc<PeerEstimate>> {
        lock(&self.shared.latest).clone()
    }

    /// Counters and connection state.
    #[must_use]
    pub fn status(&self) -> PeerStatus {
        let mut st = lock(&self.shared.status).clone();
        st.store = lock(&self.shared.store).stats();
        st.clock_offset_ms = self.shared.offset_ms.load(Ordering::Relaxed);
        st
    }

    /// Relay latencies of received batches, ms (host-clock arrival minus
    /// capture time; the clock-sync error is at most half the best round trip).
    #[must_use]
    pub fn latencies_ms(&self) -> Vec<f32> {
        lock(&self.shared.latencies).iter().copied().collect()
    }

    /// End-to-end latencies, ms: from a frame's capture at another peer to
    /// the end of the first composition here that includes its samples (host
    /// clock). Measured per source on the newest batch each composition adds.
    #[must_use]
    pub fn e2e_latencies_ms(&self) -> Vec<f32> {
        lock(&self.shared.e2e).iter().copied().collect()
    }

    /// The host clock as this peer estimates it, ms.
    #[must_use]
    pub fn host_now_ms(&self) -> i64 {
        self.shared.host_now_ms()
    }

    /// Samples held now, per source (0 is this device).
    #[must_use]
    pub fn samples_per_source(&self) -> BTreeMap<SourceId, usize> {
        let now = self.shared.host_now_ms();
        lock(&self.shared.store).per_source(now)
    }

    /// Stops the threads, telling the host; waits at most about 3 s.
    pub fn shutdown(mut self) {
        self.stop_now();
    }

    fn stop_now(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        let _ = self.stop_tx.send(true);
        let deadline = Instant::now() + Duration::from_secs(3);
        for h in [self.net.take(), self.compose.take()].into_iter().flatten() {
            while !h.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
            if h.is_finished() {
                let _ = h.join();
            }
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.stop_now();
    }
}

/// What the compose thread runs.
enum ComposeJob {
    /// The whole pipeline with the fast composer, kept up to date batch by
    /// batch ([`Estimator::estimate_delta`]).
    Incremental(Estimator),
    /// The whole pipeline, recomposed from every live sample (the reference composer).
    Full(Estimator),
    /// Only a scene's outputs.
    Planned(Planner),
}

/// The auxiliary thread: every update interval (and, with `on_arrival`,
/// when new samples arrive, at most once per that gap), age the store and
/// compose.
fn compose_loop(shared: Arc<Shared>, policy: Policy, mut composer: ComposeJob, on_arrival: Option<Duration>) {
    let mut clock = InstantClock::new();
    let mut buf = Vec::new();
    let interval = Duration::from_millis(policy.update_interval_ms.max(1));
    let mut next = Instant::now();
    let mut number = 0;
    // Newest capture time seen per remote source, to find first inclusions.
    let mut newest: BTreeMap<SourceId, i64> = BTreeMap::new();
    let mut seen = 0u64;
    let mut last = Instant::now();
    while !shared.stop.load(Ordering::Relaxed) {
        let now_i = Instant::now();
        match on_arrival {
            None => {
                // Sleep in slices of at most 50 ms (so a stop is seen quickly)
                // until the next tick; if composition fell behind, start
                // again from now rather than trying to catch up.
                if now_i < next {
                    std::thread::sleep((next - now_i).min(Duration::from_millis(50)));
                    continue;
                }
                next = if now_i - next > interval { now_i + interval } else { next + interval };
            }
            Some(gap) => {
                // Compose when a batch arrived and the gap since the last
                // composition has passed, or at the latest one interval after
                // it; otherwise wait for an arrival (at most 50 ms at a time).
                let arrived = *lock(&shared.arrivals.0) != seen;
                let due = (arrived && now_i >= last + gap) || now_i >= next;
                if !due {
                    if arrived {
                        // Samples wait; sleep out the rest of the gap.
                        std::thread::sleep((last + gap).min(next).saturating_duration_since(now_i).min(Duration::from_millis(50)));
                    } else {
                        let wait = next.saturating_duration_since(now_i).min(Duration::from_millis(50));
                        let g = lock(&shared.arrivals.0);
                        let _ = shared.arrivals.1.wait_timeout_while(g, wait, |n| *n == seen);
                    }
                    continue;
                }
                seen = *lock(&shared.arrivals.0);
                last = now_i;
                next = now_i + interval;
            }
        }
        let now = shared.host_now_ms();
        buf.clear();
        // Newest capture time per remote source in this composition.
        let mut fresh: BTreeMap<SourceId, i64> = BTreeMap::new();
        let mut delta = None;
        {
            let mut store = lock(&shared.store);
            store.handle_timeout(now);
            match &composer {
                ComposeJob::Incremental(e) => {
                    let mut any = false;
                    for (_, b) in store.live_batches(now) {
                        any = true;
                        if b.source != SELF_SOURCE {
                            let t = fresh.entry(b.source).or_insert(i64::MIN);
                            *t = (*t).max(b.timestamp_ms);
                        }
                    }
                    if any {
                        delta = Some(e.delta(&store, now));
                    }
                }
                _ => {
                    store.live_samples(now, &mut buf);
                    for smp in buf.iter().filter(|s| s.source != SELF_SOURCE) {
                        let t = fresh.entry(smp.source).or_insert(i64::MIN);
                        *t = (*t).max(smp.timestamp_ms);
                    }
                }
            }
        }
        if buf.is_empty() && delta.is_none() {
            // Nothing live: keep the last estimate (its `at_host_ms` and
            // freshness say how old it is) rather than leave the renderer
            // with nothing.
            continue;
        }
        let t0 = Instant::now();
        let result = match (&mut composer, delta) {
            (ComposeJob::Incremental(e), Some(d)) => e.estimate_delta(d, now, &mut clock).map(PeerOutput::Full),
            (ComposeJob::Full(e), _) | (ComposeJob::Incremental(e), None) => e.estimate(&buf, now, &mut clock).map(PeerOutput::Full),
            (ComposeJob::Planned(p), _) => p.estimate(&buf, &mut clock).map(PeerOutput::Planned),
        };
        match result {
            Ok(output) => {
                let done = shared.host_now_ms();
                {
                    let mut l = lock(&shared.e2e);
                    for (src, t) in fresh {
                        if newest.get(&src).is_none_or(|&old| t > old) {
                            newest.insert(src, t);
                            if l.len() == LATENCY_WINDOW {
                                l.pop_front();
                            }
                            l.push_back((done - t) as f32);
                        }
                    }
                }
                number += 1;
                let e = PeerEstimate { output, at_host_ms: now, number, compose_ms: t0.elapsed().as_secs_f64() * 1e3 };
                *lock(&shared.latest) = Some(Arc::new(e));
                lock(&shared.status).estimates += 1;
            }
            Err(e) => tracing::warn!("composition failed: {e}"),
        }
    }
}
