//! The host's relay: a deterministic state machine in the style of
//! `quinn-proto`. It never touches a socket or a clock.
//!
//! Inputs: [`Relay::handle_connect`] (a TLS connection is up, with its
//! exporter), [`Relay::handle_frame`] (one frame body read from it),
//! [`Relay::handle_disconnect`], [`Relay::handle_timeout`] and
//! [`Relay::begin_shutdown`]. Outputs: [`Relay::poll_transmit`] (the next
//! frame to write to a connection, or the instruction to close it),
//! [`Relay::poll_wake`] (connections that have something to write),
//! [`Relay::poll_event`] (what to log) and [`Relay::stats`].
//!
//! Rules:
//! * A connection must send [`Hello`] first, within
//!   [`RelayConfig::hello_timeout_ms`]; the host answers [`Welcome`] or
//!   [`Reject`] and closes after a reject.
//! * A batch is validated ([`Relay::validate_batch`]); a bad one is answered
//!   with [`BatchRejected`], counted, and goes nowhere else.
//! * A good batch is queued, as the same bytes, to every other joined peer
//!   observing its target. Each connection has a bounded data queue of
//!   [`RelayConfig::queue_frames`]: when full, its oldest batch is dropped
//!   and counted (`dropped_full`) — a slow peer never holds up the others
//!   and never grows memory. A batch older than the receiver's age limit
//!   when it would be sent is dropped and counted (`dropped_stale`).
//! * Control frames (welcome, pongs, roster, rejections) go first, from a
//!   queue bounded by [`RelayConfig::control_frames`]; a peer that lets it
//!   fill is not reading and is closed with [`Code::TooSlow`].

use crate::auth;
use crate::codec;
use crate::msg::{
    decode_body, encode_frame, BatchRejected, Bye, ClockPong, Code, DecodeError, Hello, Message, Reject, Roster, RosterEntry, SampleBatch,
    Sender, Welcome, MAX_BATCH_SAMPLES, MAX_ROSTER,
};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;

/// A connection, as the driver numbers them.
pub type ConnId = u64;

/// The relay's limits and identity.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RelayConfig {
    /// The room served.
    pub room: String,
    /// The join secret.
    pub secret: String,
    /// Most joined peers.
    pub max_peers: usize,
    /// Largest batch accepted, samples (at most [`MAX_BATCH_SAMPLES`]).
    pub max_batch_samples: usize,
    /// Most batches a second from one peer (token bucket of this depth).
    pub max_batches_per_s: u32,
    /// Data queue per connection, frames.
    pub queue_frames: usize,
    /// Control queue per connection, frames.
    pub control_frames: usize,
    /// Batches captured longer ago than this (host clock) are rejected, ms.
    pub max_past_ms: i64,
    /// Batches captured further in the future than this are rejected, ms.
    pub max_future_ms: i64,
    /// A connection that has not said hello by then is closed, ms.
    pub hello_timeout_ms: i64,
}

impl RelayConfig {
    /// Defaults for a classroom: 64 peers, 60 batches a second each.
    #[must_use]
    pub fn new(room: &str, secret: &str) -> RelayConfig {
        RelayConfig {
            room: room.to_string(),
            secret: secret.to_string(),
            max_peers: 64,
            max_batch_samples: 8192,
            max_batches_per_s: 60,
            queue_frames: 64,
            control_frames: 64,
            max_past_ms: 10_000,
            max_future_ms: 2_000,
            hello_timeout_ms: 10_000,
        }
    }
}

/// Per-connection counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct PeerStats {
    /// Batches accepted from it.
    pub batches_in: u64,
    /// Samples accepted from it.
    pub samples_in: u64,
    /// Frame bytes received from it.
    pub bytes_in: u64,
    /// Batches handed to the driver for it.
    pub batches_out: u64,
    /// Frame bytes handed to the driver for it.
    pub bytes_out: u64,
    /// Batches for it dropped because its queue was full.
    pub dropped_full: u64,
    /// Batches for it dropped as older than its age limit.
    pub dropped_stale: u64,
    /// Its batches rejected (invalid or rate-limited).
    pub rejected: u64,
    /// Replies to it dropped because its control queue was full.
    pub dropped_control: u64,
}

/// Totals over the relay's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RelayStats {
    /// Peers joined now.
    pub peers: usize,
    /// Connections open now (joined or not).
    pub connections: usize,
    /// Joins accepted.
    pub joins: u64,
    /// Joins refused (any reason).
    pub joins_refused: u64,
    /// Counters summed over every connection, past and present.
    pub totals: PeerStats,
    /// Data frames queued now, over all connections.
    pub queued_frames: usize,
    /// The deepest data queue now.
    pub max_queue_depth: usize,
}

/// What the driver should do next for a connection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Transmit {
    /// Write this frame (length prefix included).
    Frame(Arc<[u8]>),
    /// Everything is written: close the connection with this code.
    Close {
        /// Why.
        code: Code,
        /// For a person.
        reason: String,
    },
}

/// Something worth a log line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RelayEvent {
    /// A peer joined.
    Joined {
        /// Its connection.
        conn: ConnId,
        /// Its id.
        peer_id: u32,
        /// Its name.
        peer_name: String,
        /// What it observes.
        targets: Vec<String>,
    },
    /// A joined peer left.
    Left {
        /// Its id.
        peer_id: u32,
        /// Its name.
        peer_name: String,
        /// Why.
        reason: String,
    },
    /// A connection was refused or closed before joining.
    Refused {
        /// The connection.
        conn: ConnId,
        /// Why.
        code: Code,
        /// For a person.
        reason: String,
    },
    /// A batch was rejected.
    BatchRejected {
        /// The sender.
        peer_id: u32,
        /// Its sequence number.
        sequence: u32,
        /// Why.
        code: Code,
        /// For a person.
        reason: String,
    },
}

/// A joined peer.
#[derive(Debug, Clone)]
struct Joined {
    /// Its id, the `source` of its batches.
    peer_id: u32,
    /// Its name.
    name: String,
    /// Targets it observes.
    targets: Vec<String>,
    /// Its age limit: stale batches for it are dropped.
    max_age_ms: i64,
    /// The last sequence number accepted, so replays are refused.
    last_sequence: Option<u32>,
    /// Token bucket of batches, refilled at `max_batches_per_s`.
    tokens: f64,
    /// When the bucket was last refilled.
    tokens_at_ms: i64,
}

/// A batch waiting to be sent.
#[derive(Debug, Clone)]
struct Queued {
    /// The encoded frame, shared by every receiver.
    frame: Arc<[u8]>,
    /// Its capture time, for the staleness check.
    capture_ms: i64,
}

/// One connection.
#[derive(Debug)]
struct Conn {
    /// TLS exporter of this connection, which join proofs are bound to.
    exporter: [u8; auth::EXPORTER_LEN],
    /// When it connected, for the hello timeout.
    opened_ms: i64,
    /// `Some` once joined.
    joined: Option<Joined>,
    /// Control frames to send first.
    control: VecDeque<Arc<[u8]>>,
    /// Batches to send.
    data: VecDeque<Queued>,
    /// Set when it must close once `control` is written.
    closing: Option<(Code, String)>,
    /// Its counters.
    stats: PeerStats,
}

/// The relay.
#[derive(Debug)]
pub struct Relay {
    /// Limits and identity.
    config: RelayConfig,
    /// Open connections.
    conns: BTreeMap<ConnId, Conn>,
    /// Next peer id to give (ids are never reused within a relay's life).
    next_peer_id: u32,
    /// Connections with new output since the last [`Relay::poll_wake`].
    wake: BTreeSet<ConnId>,
    /// Log-worthy happenings, oldest first.
    events: VecDeque<RelayEvent>,
    /// Totals of connections that are gone.
    closed_totals: PeerStats,
    /// Joins accepted and refused.
    joins: (u64, u64),
    /// Set by [`Relay::begin_shutdown`]: no new joins.
    shutting_down: bool,
}

/// Why [`Relay::validate_batch`] refused a batch.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{reason}")]
pub struct BatchError {
    /// The code to send.
    pub code: Code,
    /// For a person.
    pub reason: String,
}

fn frame(m: &Message) -> Arc<[u8]> {
    // Every message the relay builds is within the limits (names and reasons
    // are bounded where they are made), so encoding cannot fail; if it ever
    // did, an empty frame would be a protocol error at the peer, not a panic.
    encode_frame(crate::PROTOCOL_VERSION, m).map(Arc::from).unwrap_or_else(|_| Arc::from(Vec::new()))
}

/// Cuts a reason to the wire limit at a character boundary.
fn bounded(mut s: String) -> String {
    let max = crate::msg::MAX_REASON_BYTES;
    if s.len() > max {
        let mut cut = max;
        while !s.is_char_boundary(cut) {
            cut -= 1;
        }
        s.truncate(cut);
    }
    s
}

impl Relay {
    /// An empty relay.
    #[must_use]
    pub fn new(config: RelayConfig) -> Relay {
        Relay {
            config,
            conns: BTreeMap::new(),
            next_peer_id: 1,
            wake: BTreeSet::new(),
            events: VecDeque::new(),
            closed_totals: PeerStats::default(),
            joins: (0, 0),
            shutting_down: false,
        }
    }

    /// Its configuration.
    #[must_use]
    pub fn config(&self) -> &RelayConfig {
        &self.config
    }

    /// A TLS connection is up; `exporter` is its keying material
    /// ([`auth::EXPORTER_LABEL`]).
    pub fn handle_connect(&mut self, conn: ConnId, exporter: [u8; auth::EXPORTER_LEN], now_ms: i64) {
        self.conns.insert(
            conn,
            Conn {
                exporter,
                opened_ms: now_ms,
                joined: None,
                control: VecDeque::new(),
                data: VecDeque::new(),
                closing: None,
                stats: PeerStats::default(),
            },
        );
        if self.shutting_down {
            self.close(conn, Code::Shutdown, "the host is shutting down".into());
        }
    }

    /// One frame body (after its length prefix) arrived on `conn`.
    pub fn handle_frame(&mut self, conn: ConnId, body: &[u8], now_ms: i64) {
        let Some(c) = self.conns.get_mut(&conn) else { return };
        if c.closing.is_some() {
            return;
        }
        c.stats.bytes_in += 4 + body.len() as u64;
        let joined = c.joined.is_some();
        match decode_body(body, crate::PROTOCOL_VERSION, Sender::Peer) {
            Ok(Message::Hello(h)) if !joined => self.on_hello(conn, h, now_ms),
            Ok(Message::ClockPing(p)) if joined => {
                self.push_control(conn, &Message::ClockPong(ClockPong { peer_send_ms: p.peer_send_ms, host_ms: now_ms }));
            }
            Ok(Message::SampleBatch(b)) if joined => self.on_batch(conn, b, body, now_ms),
            Ok(Message::Bye(b)) => {
                let reason = bounded(format!("said bye: {:?} {}", b.code, b.reason));
                self.finish(conn, Code::Normal, reason);
            }
            Ok(m) => {
                let why = if joined { "after joining" } else { "before hello" };
                self.close(conn, Code::ProtocolViolation, format!("{} is not allowed {why}", m.name()));
            }
            Err(e @ DecodeError::Malformed { message: "sample-batch", .. }) if joined => {
                self.reject_batch(conn, 0, Code::InvalidBatch, bounded(e.to_string()));
            }
            Err(e) => self.close(conn, Code::ProtocolViolation, bounded(e.to_string())),
        }
    }

    /// The connection is gone (closed by either side, or lost).
    pub fn handle_disconnect(&mut self, conn: ConnId, reason: &str) {
        let Some(c) = self.conns.remove(&conn) else { return };
        add(&mut self.closed_totals, &c.stats);
        self.wake.remove(&conn);
        if let Some(j) = c.joined {
            self.events.push_back(RelayEvent::Left { peer_id: j.peer_id, peer_name: j.name, reason: bounded(reason.to_string()) });
            let left = Message::Roster(Roster { joined: vec![], left: vec![j.peer_id] });
            let others: Vec<ConnId> = self.joined_conns().collect();
            for o in others {
                self.push_control(o, &left);
            }
        }
    }

    /// Time passed: closes connections that did not say hello in time.
    pub fn handle_timeout(&mut self, now_ms: i64) {
        let late: Vec<ConnId> = self
            .conns
            .iter()
            .filter(|(_, c)| c.joined.is_none() && c.closing.is_none() && now_ms - c.opened_ms > self.config.hello_timeout_ms)
            .map(|(k, _)| *k)
            .collect();
        for conn in late {
            self.close(conn, Code::ProtocolViolation, format!("no hello within {} ms", self.config.hello_timeout_ms));
        }
    }

    /// The next time [`Relay::handle_timeout`] has work, host time.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<i64> {
        self.conns
            .values()
            .filter(|c| c.joined.is_none() && c.closing.is_none())
            .map(|c| c.opened_ms + self.config.hello_timeout_ms + 1)
            .min()
    }

    /// Tells every connection the host is going away; each closes once told.
    pub fn begin_shutdown(&mut self) {
        self.shutting_down = true;
        let all: Vec<ConnId> = self.conns.keys().copied().collect();
        for conn in all {
            self.finish_with_bye(conn, Code::Shutdown, "the host is shutting down".into());
        }
    }

    /// The next frame to write on `conn` at `now_ms`, or the order to close
    /// it; `None` when there is nothing to do.
    pub fn poll_transmit(&mut self, conn: ConnId, now_ms: i64) -> Option<Transmit> {
        let c = self.conns.get_mut(&conn)?;
        if let Some(f) = c.control.pop_front() {
            c.stats.bytes_out += f.len() as u64;
            return Some(Transmit::Frame(f));
        }
        if let Some((code, reason)) = c.closing.clone() {
            return Some(Transmit::Close { code, reason });
        }
        let max_age = c.joined.as_ref().map_or(0, |j| j.max_age_ms);
        while let Some(q) = c.data.pop_front() {
            if now_ms.saturating_sub(q.capture_ms) > max_age {
                c.stats.dropped_stale += 1;
                continue;
            }
            c.stats.batches_out += 1;
            c.stats.bytes_out += q.frame.len() as u64;
            return Some(Transmit::Frame(q.frame));
        }
        None
    }

    /// A connection that has new output, once per change.
    pub fn poll_wake(&mut self) -> Option<ConnId> {
        self.wake.pop_first()
    }

    /// The next event to log.
    pub fn poll_event(&mut self) -> Option<RelayEvent> {
        self.events.pop_front()
    }

    /// Counters.
    #[must_use]
    pub fn stats(&self) -> RelayStats {
        let mut totals = self.closed_totals;
        let mut queued = 0;
        let mut max_depth = 0;
        for c in self.conns.values() {
            add(&mut totals, &c.stats);
            queued += c.data.len();
            max_depth = max_depth.max(c.data.len());
        }
        RelayStats {
            peers: self.joined_conns().count(),
            connections: self.conns.len(),
            joins: self.joins.0,
            joins_refused: self.joins.1,
            totals,
            queued_frames: queued,
            max_queue_depth: max_depth,
        }
    }

    /// Counters of one connection, with its peer id when joined.
    #[must_use]
    pub fn peer_stats(&self, conn: ConnId) -> Option<(Option<u32>, PeerStats, usize)> {
        self.conns.get(&conn).map(|c| (c.joined.as_ref().map(|j| j.peer_id), c.stats, c.data.len()))
    }

    /// Every joined peer: (peer id, name, counters, queue depth).
    #[must_use]
    pub fn peers(&self) -> Vec<(u32, String, PeerStats, usize)> {
        self.conns.values().filter_map(|c| c.joined.as_ref().map(|j| (j.peer_id, j.name.clone(), c.stats, c.data.len()))).collect()
    }

    /// Checks a batch from `peer` at host time `now_ms`: the source is the
    /// peer's id, the target one it declared, the sequence after the last,
    /// the sample count within 1 and the limit, the sample codes valid (no
    /// reserved codes; the encoding itself cannot carry a NaN, an infinity,
    /// a negative radiance or a non-unit direction), the capture time within
    /// [`RelayConfig::max_past_ms`] before and [`RelayConfig::max_future_ms`]
    /// after now, and the camera position finite and within 100 m.
    fn validate_batch(config: &RelayConfig, peer: &Joined, b: &SampleBatch, now_ms: i64) -> Result<(), BatchError> {
        let bad = |reason: String| Err(BatchError { code: Code::InvalidBatch, reason: bounded(reason) });
        if b.source != peer.peer_id {
            return bad(format!("source {} is not your peer id {}", b.source, peer.peer_id));
        }
        if !peer.targets.contains(&b.target) {
            return bad(format!("target `{}` is not one you declared ({:?})", b.target, peer.targets));
        }
        if let Some(last) = peer.last_sequence {
            if b.sequence <= last {
                return bad(format!("sequence {} does not follow the last accepted, {last} (replayed or reordered)", b.sequence));
            }
        }
        let n = b.sample_count();
        let limit = config.max_batch_samples.min(MAX_BATCH_SAMPLES);
        if n == 0 || n > limit {
            return bad(format!("{n} samples; a batch holds 1 to {limit}"));
        }
        if let Err(e) = codec::decode_samples(&b.samples, b.capture_ms, b.source) {
            return bad(e.to_string());
        }
        let age = now_ms.saturating_sub(b.capture_ms);
        if age > config.max_past_ms {
            return bad(format!("captured {age} ms ago, beyond the limit of {} ms", config.max_past_ms));
        }
        if -age > config.max_future_ms {
            return bad(format!(
                "captured {} ms in the future of the host clock, beyond the limit of {} ms (is the clock synchronised?)",
                -age, config.max_future_ms
            ));
        }
        let p = b.camera_from_probe;
        if !(p.iter().all(|v| v.is_finite()) && p.iter().map(|v| v * v).sum::<f32>() <= 100.0 * 100.0) {
            return bad(format!("camera position {p:?} is not finite or further than 100 m"));
        }
        Ok(())
    }

    fn on_hello(&mut self, conn: ConnId, h: Hello, now_ms: i64) {
        let Some(c) = self.conns.get(&conn) else { return };
        let exporter = c.exporter;
        let refuse = |code: Code, reason: String| Some((code, reason));
        let why = if self.shutting_down {
            refuse(Code::Shutdown, "the host is shutting down".into())
        } else if h.version != crate::PROTOCOL_VERSION {
            refuse(Code::UnsupportedVersion, format!("this host speaks protocol {}, not {}", crate::PROTOCOL_VERSION, h.version))
        } else if h.room != self.config.room {
            refuse(Code::WrongRoom, format!("this host serves room `{}`, not `{}`", self.config.room, h.room))
        } else if !auth::verify_peer_proof(&self.config.secret, &exporter, &h.room, &h.peer_name, &h.proof) {
            refuse(Code::BadSecret, "the join proof did not verify: wrong room secret".into())
        } else if h.targets.is_empty() {
            refuse(Code::LimitExceeded, "a peer must observe at least one target".into())
        } else if self.joined_conns().count() >= self.config.max_peers.min(MAX_ROSTER) {
            refuse(Code::RoomFull, format!("the room is full ({} peers)", self.config.max_peers))
        } else {
            None
        };
        if let Some((code, reason)) = why {
            self.joins.1 += 1;
            self.events.push_back(RelayEvent::Refused { conn, code, reason: reason.clone() });
            self.push_control(conn, &Message::Reject(Reject { code, reason: reason.clone() }));
            self.finish(conn, code, reason);
            return;
        }
        let peer_id = self.next_peer_id;
        self.next_peer_id += 1;
        let roster: Vec<RosterEntry> = self
            .conns
            .values()
            .filter_map(|c| c.joined.as_ref())
            .map(|j| RosterEntry { peer_id: j.peer_id, peer_name: j.name.clone(), targets: j.targets.clone() })
            .collect();
        let entry = RosterEntry { peer_id, peer_name: h.peer_name.clone(), targets: h.targets.clone() };
        let welcome = Message::Welcome(Welcome {
            peer_id,
            room: self.config.room.clone(),
            host_time_ms: now_ms,
            max_batch_samples: self.config.max_batch_samples.min(MAX_BATCH_SAMPLES) as u32,
            max_batches_per_s: self.config.max_batches_per_s,
            roster,
            proof: auth::host_proof(&self.config.secret, &exporter, &self.config.room),
        });
        let joined_msg = Message::Roster(Roster { joined: vec![entry], left: vec![] });
        let others: Vec<ConnId> = self.joined_conns().collect();
        for o in others {
            self.push_control(o, &joined_msg);
        }
        if let Some(c) = self.conns.get_mut(&conn) {
            c.joined = Some(Joined {
                peer_id,
                name: h.peer_name.clone(),
                targets: h.targets.clone(),
                max_age_ms: h.max_age_ms as i64,
                last_sequence: None,
                tokens: self.config.max_batches_per_s as f64,
                tokens_at_ms: now_ms,
            });
        }
        self.joins.0 += 1;
        self.events.push_back(RelayEvent::Joined { conn, peer_id, peer_name: h.peer_name, targets: h.targets });
        self.push_control(conn, &welcome);
    }

    fn on_batch(&mut self, conn: ConnId, b: SampleBatch, body: &[u8], now_ms: i64) {
        let rate = self.config.max_batches_per_s as f64;
        let Some(c) = self.conns.get_mut(&conn) else { return };
        let Some(j) = c.joined.as_mut() else { return };
        // Token bucket: refill, then spend one.
        j.tokens = (j.tokens + (now_ms - j.tokens_at_ms).max(0) as f64 * rate / 1000.0).min(rate.max(1.0));
        j.tokens_at_ms = now_ms;
        if j.tokens < 1.0 {
            let reason = format!("more than {} batches a second", self.config.max_batches_per_s);
            self.reject_batch(conn, b.sequence, Code::RateLimited, reason);
            return;
        }
        j.tokens -= 1.0;
        if let Err(e) = Self::validate_batch(&self.config, j, &b, now_ms) {
            self.reject_batch(conn, b.sequence, e.code, e.reason);
            return;
        }
        j.last_sequence = Some(b.sequence);
        c.stats.batches_in += 1;
        c.stats.samples_in += b.sample_count() as u64;
        let mut bytes = Vec::with_capacity(body.len() + 4);
        bytes.extend_from_slice(&(body.len() as u32).to_le_bytes());
        bytes.extend_from_slice(body);
        let shared: Arc<[u8]> = Arc::from(bytes);
        let qcap = self.config.queue_frames.max(1);
        let mut woken = Vec::new();
        for (&k, o) in self.conns.iter_mut() {
            if k == conn || o.closing.is_some() {
                continue;
            }
            let Some(oj) = o.joined.as_ref() else { continue };
            if !oj.targets.contains(&b.target) {
                continue;
            }
            if now_ms.saturating_sub(b.capture_ms) > oj.max_age_ms {
                o.stats.dropped_stale += 1;
                continue;
            }
            if o.data.len() >= qcap {
                o.data.pop_front();
                o.stats.dropped_full += 1;
            }
            o.data.push_back(Queued { frame: shared.clone(), capture_ms: b.capture_ms });
            woken.push(k);
        }
        self.wake.extend(woken);
    }

    fn reject_batch(&mut self, conn: ConnId, sequence: u32, code: Code, reason: String) {
        let Some(c) = self.conns.get_mut(&conn) else { return };
        c.stats.rejected += 1;
        let peer_id = c.joined.as_ref().map_or(0, |j| j.peer_id);
        let reason = bounded(reason);
        self.events.push_back(RelayEvent::BatchRejected { peer_id, sequence, code, reason: reason.clone() });
        self.push_control_droppable(conn, &Message::BatchRejected(BatchRejected { sequence, code, reason }));
    }

    /// Queues a control frame; a full control queue means the peer is not
    /// reading: it is closed.
    fn push_control(&mut self, conn: ConnId, m: &Message) {
        let limit = self.config.control_frames.max(2);
        let Some(c) = self.conns.get_mut(&conn) else { return };
        if c.closing.is_some() && !matches!(m, Message::Reject(_) | Message::Bye(_)) {
            return;
        }
        if c.control.len() >= limit {
            c.stats.dropped_control += 1;
            self.close(conn, Code::TooSlow, "the peer does not read its messages".into());
            return;
        }
        c.control.push_back(frame(m));
        self.wake.insert(conn);
    }

    /// Queues a reply that may be dropped (and counted) when the queue is full.
    fn push_control_droppable(&mut self, conn: ConnId, m: &Message) {
        let limit = self.config.control_frames.max(2);
        let Some(c) = self.conns.get_mut(&conn) else { return };
        if c.control.len() + 1 >= limit {
            c.stats.dropped_control += 1;
            return;
        }
        c.control.push_back(frame(m));
        self.wake.insert(conn);
    }

    /// Marks `conn` to close once its control frames are out; its data are dropped.
    fn finish(&mut self, conn: ConnId, code: Code, reason: String) {
        let Some(c) = self.conns.get_mut(&conn) else { return };
        if c.closing.is_none() {
            c.stats.dropped_full += c.data.len() as u64;
            c.data.clear();
            c.closing = Some((code, bounded(reason)));
            self.wake.insert(conn);
        }
    }

    /// Sends a [`Bye`] and closes.
    fn finish_with_bye(&mut self, conn: ConnId, code: Code, reason: String) {
        let reason = bounded(reason);
        if let Some(c) = self.conns.get_mut(&conn) {
            if c.closing.is_none() {
                c.control.push_back(frame(&Message::Bye(Bye { code, reason: reason.clone() })));
            }
        }
        self.finish(conn, code, reason);
    }

    /// Closes a connection for a protocol reason, telling it why.
    fn close(&mut self, conn: ConnId, code: Code, reason: String) {
        let joined = self.conns.get(&conn).is_some_and(|c| c.joined.is_some());
        if !joined {
            self.joins.1 += u64::from(self.conns.get(&conn).is_some_and(|c| c.closing.is_none()));
            self.events.push_back(RelayEvent::Refused { conn, code, reason: bounded(reason.clone()) });
        }
        self.finish_with_bye(conn, code, reason);
    }

    fn joined_conns(&self) -> impl Iterator<Item = ConnId> + '_ {
        self.conns.iter().filter(|(_, c)| c.joined.is_some() && c.closing.is_none()).map(|(k, _)| *k)
    }
}

fn add(a: &mut PeerStats, b: &PeerStats) {
    a.batches_in += b.batches_in;
    a.samples_in += b.samples_in;
    a.bytes_in += b.bytes_in;
    a.batches_out += b.batches_out;
    a.bytes_out += b.bytes_out;
    a.dropped_full += b.dropped_full;
    a.dropped_stale += b.dropped_stale;
    a.rejected += b.rejected;
    a.dropped_control += b.dropped_control;
}
