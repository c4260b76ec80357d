//! The network thread: discover, connect, join, then send and receive
//! until the host goes away; reconnect with backoff unless the failure is
//! one retrying cannot fix (wrong secret, wrong room, certificate mismatch).

use super::discovery::HostCandidate;
use super::trust::{self, Expect, FingerprintVerifier, Trust};
use super::{lock, Outgoing, PeerConfig, Shared, LATENCY_WINDOW};
use gleam_core::store::Batch;
use gleam_proto::auth::{self, fingerprint_hex, EXPORTER_LABEL, EXPORTER_LEN};
use gleam_proto::clock::ClockSync;
use gleam_proto::msg::{decode_body, encode_frame, frame_len, Bye, ClockPing, Code, Hello, Message, SampleBatch, Sender};
use gleam_proto::{ALPN, PROTOCOL_VERSION};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tracing::{info, warn};

/// How a session ended.
enum End {
    /// Asked to stop.
    Stopped,
    /// The host went away or closed; try again.
    Retry(String),
    /// Retrying cannot help.
    Fatal(String),
}

/// The one crypto provider, chosen explicitly (aws-lc-rs).
fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::aws_lc_rs::default_provider())
}

pub(super) async fn net_main(
    shared: Arc<Shared>,
    config: PeerConfig,
    mut outbox: mpsc::Receiver<Outgoing>,
    mut stop: watch::Receiver<bool>,
) {
    let mut backoff = Duration::from_millis(200);
    loop {
        if *stop.borrow() {
            return;
        }
        let discovery = config.discovery.clone();
        let room = config.room.clone();
        let timeout = config.discovery_timeout;
        let found = tokio::task::spawn_blocking(move || discovery.discover(&room, timeout)).await;
        let candidates = match found {
            Ok(Ok(c)) => c,
            Ok(Err(e)) => {
                note_error(&shared, format!("discovery: {e}"));
                Vec::new()
            }
            Err(e) => {
                note_error(&shared, format!("discovery task: {e}"));
                Vec::new()
            }
        };
        if candidates.is_empty() {
            note_error(&shared, format!("no host found for room `{}`", config.room));
        }
        for c in candidates {
            match session(&shared, &config, &c, &mut outbox, &mut stop).await {
                End::Stopped => return,
                End::Fatal(why) => {
                    warn!("not connecting again: {why}");
                    let mut st = lock(&shared.status);
                    st.fatal = Some(why.clone());
                    st.last_error = Some(why);
                    st.connected = false;
                    return;
                }
                End::Retry(why) => {
                    info!("host {}: {why}", c.addr);
                    note_error(&shared, why);
                    if lock(&shared.status).sessions > 0 {
                        backoff = Duration::from_millis(200);
                    }
                }
            }
        }
        // Batches made while offline are not worth sending later.
        let mut stale = 0;
        while outbox.try_recv().is_ok() {
            stale += 1;
        }
        if stale > 0 {
            lock(&shared.status).batches_not_sent += stale;
        }
        tokio::select! {
            _ = tokio::time::sleep(backoff) => {}
            _ = stop.changed() => return,
        }
        backoff = (backoff * 2).min(config.max_backoff);
    }
}

fn note_error(shared: &Shared, e: String) {
    let mut st = lock(&shared.status);
    st.last_error = Some(e);
    st.connected = false;
}

fn client_config(verifier: Arc<FingerprintVerifier>) -> Result<quinn::ClientConfig, String> {
    let mut tls = rustls::ClientConfig::builder_with_provider(provider())
        .with_protocol_versions(&[&rustls::version::TLS13])
        .map_err(|e| e.to_string())?
        .dangerous()
        .with_custom_certificate_verifier(verifier)
        .with_no_client_auth();
    tls.alpn_protocols = vec![ALPN.to_vec()];
    let crypto = quinn::crypto::rustls::QuicClientConfig::try_from(tls).map_err(|e| e.to_string())?;
    let mut cc = quinn::ClientConfig::new(Arc::new(crypto));
    let mut transport = quinn::TransportConfig::default();
    transport.max_idle_timeout(Some(quinn::VarInt::from_u32(10_000).into()));
    transport.keep_alive_interval(Some(Duration::from_secs(2)));
    cc.transport_config(Arc::new(transport));
    Ok(cc)
}

async fn read_frame(recv: &mut quinn::RecvStream) -> Result<Vec<u8>, String> {
    let mut prefix = [0u8; 4];
    recv.read_exact(&mut prefix).await.map_err(|e| format!("read: {e}"))?;
    let len = frame_len(prefix).map_err(|e| e.to_string())?;
    let mut body = vec![0u8; len];
    recv.read_exact(&mut body).await.map_err(|e| format!("read: {e}"))?;
    Ok(body)
}

async fn write(send: &mut quinn::SendStream, m: &Message) -> Result<usize, String> {
    let f = encode_frame(PROTOCOL_VERSION, m).map_err(|e| e.to_string())?;
    send.write_all(&f).await.map_err(|e| format!("write: {e}"))?;
    Ok(f.len())
}

async fn session(
    shared: &Arc<Shared>,
    config: &PeerConfig,
    cand: &HostCandidate,
    outbox: &mut mpsc::Receiver<Outgoing>,
    stop: &mut watch::Receiver<bool>,
) -> End {
    let expect = match trust::expectation(&config.trust, &config.room) {
        Ok(e) => e,
        Err(e) => return End::Fatal(e.to_string()),
    };
    if let (Some(adv), Expect::Pin(..) | Expect::Known(..)) = (&cand.advertised_fingerprint, &expect) {
        let ok = match &expect {
            Expect::Pin(p, _) => adv.to_ascii_lowercase().starts_with(p.as_str()),
            Expect::Known(k, _) => *adv == fingerprint_hex(k),
            Expect::FirstUse => true,
        };
        if !ok {
            return End::Retry(format!("advertises fingerprint {adv}, not the trusted one; skipped"));
        }
    }
    let verifier = Arc::new(FingerprintVerifier::new(expect.clone(), provider()));
    let cc = match client_config(verifier.clone()) {
        Ok(c) => c,
        Err(e) => return End::Fatal(format!("TLS configuration: {e}")),
    };
    let bind: SocketAddr = match cand.addr.ip() {
        IpAddr::V4(_) => (Ipv4Addr::UNSPECIFIED, 0).into(),
        IpAddr::V6(_) => (Ipv6Addr::UNSPECIFIED, 0).into(),
    };
    let endpoint = match quinn::Endpoint::client(bind) {
        Ok(e) => e,
        Err(e) => return End::Retry(format!("cannot open a UDP socket: {e}")),
    };
    let connecting = match endpoint.connect_with(cc, cand.addr, "gleam-host") {
        Ok(c) => c,
        Err(e) => return End::Retry(format!("cannot connect: {e}")),
    };
    let conn = match tokio::time::timeout(Duration::from_secs(5), connecting).await {
        Ok(Ok(c)) => c,
        Ok(Err(e)) => {
            if let Some(m) = verifier.mismatch() {
                return End::Fatal(format!("host at {}: {m}", cand.addr));
            }
            return End::Retry(format!("handshake failed: {e}"));
        }
        Err(_) => return End::Retry("handshake timed out after 5 s".into()),
    };
    let end = joined_session(shared, config, cand, &conn, &verifier, outbox, stop).await;
    let (code, reason) = match &end {
        End::Stopped => (Code::Normal, "peer stopping"),
        _ => (Code::Normal, "peer leaving"),
    };
    conn.close(quinn::VarInt::from_u32(code as u32), reason.as_bytes());
    let _ = tokio::time::timeout(Duration::from_secs(1), endpoint.wait_idle()).await;
    {
        let mut st = lock(&shared.status);
        st.connected = false;
        st.peer_id = None;
        st.roster.clear();
    }
    shared.peer_id.store(-1, Ordering::Relaxed);
    end
}

async fn joined_session(
    shared: &Arc<Shared>,
    config: &PeerConfig,
    cand: &HostCandidate,
    conn: &quinn::Connection,
    verifier: &FingerprintVerifier,
    outbox: &mut mpsc::Receiver<Outgoing>,
    stop: &mut watch::Receiver<bool>,
) -> End {
    let mut exporter = [0u8; EXPORTER_LEN];
    if let Err(e) = conn.export_keying_material(&mut exporter, EXPORTER_LABEL, b"") {
        return End::Fatal(format!("keying material: {e:?}"));
    }
    let (mut send, mut recv) = match conn.open_bi().await {
        Ok(s) => s,
        Err(e) => return End::Retry(format!("open stream: {e}")),
    };
    let hello = Message::Hello(Hello {
        version: PROTOCOL_VERSION,
        room: config.room.clone(),
        peer_name: config.name.clone(),
        targets: vec![config.target.clone()],
        max_age_ms: config.policy.max_age_ms.clamp(0, u32::MAX as i64) as u32,
        proof: auth::peer_proof(&config.secret, &exporter, &config.room, &config.name),
    });
    if let Err(e) = write(&mut send, &hello).await {
        return End::Retry(e);
    }
    let first = match tokio::time::timeout(Duration::from_secs(5), read_frame(&mut recv)).await {
        Ok(Ok(b)) => b,
        Ok(Err(e)) => return End::Retry(format!("no answer to hello: {e}")),
        Err(_) => return End::Retry("no answer to hello within 5 s".into()),
    };
    let welcome = match decode_body(&first, PROTOCOL_VERSION, Sender::Host) {
        Ok(Message::Welcome(w)) => w,
        Ok(Message::Reject(r)) => {
            let why = format!("host refused to join: {} ({:?})", r.reason, r.code);
            return match r.code {
                Code::BadSecret | Code::WrongRoom | Code::UnsupportedVersion | Code::LimitExceeded => End::Fatal(why),
                _ => End::Retry(why),
            };
        }
        Ok(m) => return End::Retry(format!("expected welcome, got {}", m.name())),
        Err(e) => return End::Retry(format!("bad answer to hello: {e}")),
    };
    if !auth::verify_host_proof(&config.secret, &exporter, &config.room, &welcome.proof) {
        return End::Fatal(format!("host at {} does not know the room secret (its proof failed): not the real host", cand.addr));
    }
    if let (Expect::FirstUse, Trust::KnownHosts(path), Some(fp)) = (verifier.expect(), &config.trust, verifier.seen()) {
        if let Err(e) = trust::remember(path, &config.room, &fp) {
            return End::Fatal(e.to_string());
        }
        warn!(
            "first connection to room `{}`: remembered host fingerprint {} in {}; compare it with the host's screen",
            config.room,
            fingerprint_hex(&fp),
            path.display()
        );
    }
    // Joined.
    let device_now = shared.clock.now_ms();
    shared.offset_ms.store(welcome.host_time_ms - device_now, Ordering::Relaxed);
    shared.peer_id.store(welcome.peer_id as i64, Ordering::Relaxed);
    {
        let mut st = lock(&shared.status);
        st.connected = true;
        st.peer_id = Some(welcome.peer_id);
        st.host = Some(cand.addr);
        st.sessions += 1;
        st.fatal = None;
        st.roster = welcome.roster.iter().map(|e| (e.peer_id, e.peer_name.clone())).collect();
    }
    info!(peer_id = welcome.peer_id, host = %cand.addr, room = %config.room, "joined");
    while outbox.try_recv().is_ok() {
        lock(&shared.status).batches_not_sent += 1;
    }
    let clock = Arc::new(Mutex::new(ClockSync::new()));
    let mut reader = tokio::spawn(read_loop(shared.clone(), recv, clock.clone()));
    let mut sequence: u32 = 0;
    loop {
        let next_ping = {
            let c = lock(&clock);
            let due = c.poll_timeout();
            let now = shared.clock.now_ms();
            Duration::from_millis(due.saturating_sub(now).clamp(0, 60_000) as u64)
        };
        tokio::select! {
            r = &mut reader => {
                return match r {
                    Ok(End::Stopped) | Err(_) => End::Retry("reader stopped".into()),
                    Ok(e) => e,
                };
            }
            m = outbox.recv() => {
                let Some(o) = m else { return End::Stopped };
                sequence = sequence.wrapping_add(1);
                let b = SampleBatch {
                    source: welcome.peer_id,
                    target: config.target.clone(),
                    sequence,
                    capture_ms: o.capture_ms,
                    camera_from_probe: o.camera_from_probe,
                    samples: o.samples,
                };
                match write(&mut send, &Message::SampleBatch(b)).await {
                    Ok(n) => {
                        let mut st = lock(&shared.status);
                        st.batches_sent += 1;
                        st.bytes_sent += n as u64;
                    }
                    Err(e) => {
                        reader.abort();
                        return End::Retry(e);
                    }
                }
            }
            _ = tokio::time::sleep(next_ping) => {
                let t0 = shared.clock.now_ms();
                lock(&clock).handle_ping_sent(t0);
                if let Err(e) = write(&mut send, &Message::ClockPing(ClockPing { peer_send_ms: t0 })).await {
                    reader.abort();
                    return End::Retry(e);
                }
            }
            _ = stop.changed() => {
                let _ = write(&mut send, &Message::Bye(Bye { code: Code::Normal, reason: "peer stopping".into() })).await;
                let _ = send.finish();
                let _ = tokio::time::timeout(Duration::from_millis(500), send.stopped()).await;
                reader.abort();
                return End::Stopped;
            }
        }
    }
}

async fn read_loop(shared: Arc<Shared>, mut recv: quinn::RecvStream, clock: Arc<Mutex<ClockSync>>) -> End {
    loop {
        let body = match read_frame(&mut recv).await {
            Ok(b) => b,
            Err(e) => return End::Retry(format!("connection lost: {e}")),
        };
        lock(&shared.status).bytes_received += 4 + body.len() as u64;
        let m = match decode_body(&body, PROTOCOL_VERSION, Sender::Host) {
            Ok(m) => m,
            Err(e) => return End::Retry(format!("host sent a bad frame: {e}")),
        };
        match m {
            Message::ClockPong(p) => {
                let now = shared.clock.now_ms();
                let mut c = lock(&clock);
                if c.handle_pong(&p, now).is_some() {
                    if let Some(best) = c.best() {
                        shared.offset_ms.store(best.offset_ms, Ordering::Relaxed);
                        lock(&shared.status).clock_rtt_ms = Some(best.rtt_ms);
                    }
                }
            }
            Message::SampleBatch(b) => {
                let samples = match gleam_proto::codec::decode_samples(&b.samples, b.capture_ms, b.source) {
                    Ok(s) => s,
                    Err(e) => {
                        warn!("host relayed a batch that does not decode: {e}");
                        continue;
                    }
                };
                let now = shared.host_now_ms();
                let n = samples.len() as u64;
                let stale = lock(&shared.store).handle_batch(Batch { source: b.source, timestamp_ms: b.capture_ms, samples }, now).is_err();
                {
                    let mut l = lock(&shared.latencies);
                    if l.len() == LATENCY_WINDOW {
                        l.pop_front();
                    }
                    l.push_back((now - b.capture_ms) as f32);
                }
                let mut st = lock(&shared.status);
                st.batches_received += 1;
                st.samples_received += n;
                st.batches_stale_on_arrival += u64::from(stale);
                drop(st);
                if !stale {
                    shared.notify_arrival();
                }
            }
            Message::Roster(r) => {
                let mut st = lock(&shared.status);
                for e in r.joined {
                    st.roster.insert(e.peer_id, e.peer_name);
                }
                for id in r.left {
                    st.roster.remove(&id);
                }
            }
            Message::BatchRejected(r) => {
                warn!(sequence = r.sequence, code = ?r.code, "host rejected a batch: {}", r.reason);
                let mut st = lock(&shared.status);
                st.batches_rejected += 1;
                if st.rejections.len() == 8 {
                    st.rejections.pop_front();
                }
                st.rejections.push_back(r.reason);
            }
            Message::Bye(b) => return End::Retry(format!("host said bye: {} ({:?})", b.reason, b.code)),
            other => return End::Retry(format!("unexpected {} from the host", other.name())),
        }
    }
}
