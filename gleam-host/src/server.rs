//! The QUIC driver of the relay: accepts connections, feeds frames to the
//! [`Relay`] state machine and writes what it gives back.
//!
//! One task a connection reads frames; one task a connection writes them,
//! woken through a [`Notify`] when the relay has output for it. A slow
//! reader blocks only its own writer; meanwhile the relay drops and counts
//! what no longer fits in its queue.

use crate::HostClock;
use gleam_proto::auth::{EXPORTER_LABEL, EXPORTER_LEN};
use gleam_proto::msg::{frame_len, Code};
use gleam_proto::relay::{ConnId, Relay, RelayConfig, RelayEvent, RelayStats, Transmit};
use gleam_proto::ALPN;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::sync::{mpsc, watch, Notify};
use tracing::{debug, info, warn};

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// TLS configuration failed (bad key, no TLS 1.3).
    #[error("TLS configuration: {0}")]
    Tls(String),
    /// The UDP socket could not be bound.
    #[error("cannot bind UDP {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The error.
        source: std::io::Error,
    },
}

/// The one crypto provider gleam uses, chosen explicitly: aws-lc-rs.
#[must_use]
pub fn crypto_provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::aws_lc_rs::default_provider())
}

/// A QUIC server endpoint on `addr`: TLS 1.3 only, ALPN `gleam/1`, the given
/// certificate, keep-alives so a vanished peer is noticed within 10 s.
pub fn endpoint(addr: SocketAddr, cert: CertificateDer<'static>, key: PrivateKeyDer<'static>) -> Result<quinn::Endpoint, ServerError> {
    let tls = rustls::ServerConfig::builder_with_provider(crypto_provider())
        .with_protocol_versions(&[&rustls::version::TLS13])
        .map_err(|e| ServerError::Tls(e.to_string()))?
        .with_no_client_auth()
        .with_single_cert(vec![cert], key)
        .map_err(|e| ServerError::Tls(e.to_string()))?;
    let mut tls = tls;
    tls.alpn_protocols = vec![ALPN.to_vec()];
    let crypto = quinn::crypto::rustls::QuicServerConfig::try_from(tls).map_err(|e| ServerError::Tls(e.to_string()))?;
    let mut server = quinn::ServerConfig::with_crypto(Arc::new(crypto));
    let mut transport = quinn::TransportConfig::default();
    transport.max_idle_timeout(Some(Duration::from_secs(10).try_into().map_err(|_| ServerError::Tls("idle timeout".into()))?));
    transport.keep_alive_interval(Some(Duration::from_secs(2)));
    transport.max_concurrent_uni_streams(0u32.into());
    transport.max_concurrent_bidi_streams(1u32.into());
    server.transport_config(Arc::new(transport));
    quinn::Endpoint::server(server, addr).map_err(|source| ServerError::Bind { addr, source })
}

/// State shared by the tasks of one server.
struct Shared {
    /// The state machine.
    relay: Mutex<Relay>,
    /// Wakes the writer of each connection.
    writers: Mutex<HashMap<ConnId, Arc<Notify>>>,
    /// The host clock.
    clock: HostClock,
}

impl Shared {
    fn relay(&self) -> MutexGuard<'_, Relay> {
        // A panic while holding the lock would be a bug in the relay; keep
        // serving with the state as it is rather than cascading panics.
        self.relay.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Wakes every writer the relay has output for, and logs its events.
    fn flush(&self, relay: &mut Relay) {
        let writers = self.writers.lock().unwrap_or_else(|p| p.into_inner());
        while let Some(c) = relay.poll_wake() {
            if let Some(n) = writers.get(&c) {
                n.notify_one();
            }
        }
        while let Some(e) = relay.poll_event() {
            match e {
                RelayEvent::Joined { peer_id, peer_name, targets, .. } => info!(peer_id, %peer_name, ?targets, "peer joined"),
                RelayEvent::Left { peer_id, peer_name, reason } => info!(peer_id, %peer_name, %reason, "peer left"),
                RelayEvent::Refused { conn, code, reason } => warn!(conn, ?code, %reason, "connection refused"),
                RelayEvent::BatchRejected { peer_id, sequence, code, reason } => {
                    warn!(peer_id, sequence, ?code, %reason, "batch rejected")
                }
            }
        }
    }
}

/// A handle to read the relay's counters while it runs.
#[derive(Clone)]
pub struct StatsHandle {
    /// The shared state.
    shared: Arc<Shared>,
}

impl StatsHandle {
    /// The relay's counters now.
    #[must_use]
    pub fn stats(&self) -> RelayStats {
        self.shared.relay().stats()
    }

    /// Per peer: id, name, counters, queue depth.
    #[must_use]
    pub fn peers(&self) -> Vec<(u32, String, gleam_proto::relay::PeerStats, usize)> {
        self.shared.relay().peers()
    }
}

/// A relay ready to run on an endpoint.
pub struct Server {
    /// The endpoint accepting connections.
    endpoint: quinn::Endpoint,
    /// Shared with every task.
    shared: Arc<Shared>,
    /// How often to log the counters.
    stats_interval: Duration,
}

impl Server {
    /// A server for `endpoint` with the relay's limits.
    #[must_use]
    pub fn new(endpoint: quinn::Endpoint, config: RelayConfig, clock: HostClock, stats_interval: Duration) -> Server {
        let shared = Arc::new(Shared { relay: Mutex::new(Relay::new(config)), writers: Mutex::new(HashMap::new()), clock });
        Server { endpoint, shared, stats_interval }
    }

    /// Counters, readable while [`Server::run`] runs.
    #[must_use]
    pub fn stats_handle(&self) -> StatsHandle {
        StatsHandle { shared: self.shared.clone() }
    }

    /// Serves until `shutdown` completes, then tells every peer (bye with
    /// [`Code::Shutdown`]), waits up to 3 s for them to be told, and closes.
    pub async fn run(self, shutdown: impl Future<Output = ()>) {
        let (stop_tx, stop_rx) = watch::channel(false);
        // Every connection task holds a clone; when all are dropped, all are done.
        let (done_tx, mut done_rx) = mpsc::channel::<()>(1);
        let mut next_conn: ConnId = 1;
        let mut ticker = tokio::time::interval(Duration::from_millis(500));
        let mut stats_tick = tokio::time::interval(self.stats_interval);
        stats_tick.tick().await;
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                _ = &mut shutdown => break,
                incoming = self.endpoint.accept() => {
                    let Some(incoming) = incoming else { break };
                    let id = next_conn;
                    next_conn += 1;
                    let shared = self.shared.clone();
                    let stop = stop_rx.clone();
                    let done = done_tx.clone();
                    tokio::spawn(async move {
                        if let Err(e) = connection(id, incoming, shared.clone(), stop).await {
                            debug!(conn = id, error = %e, "connection ended");
                        }
                        let mut relay = shared.relay();
                        relay.handle_disconnect(id, "connection closed");
                        shared.writers.lock().unwrap_or_else(|p| p.into_inner()).remove(&id);
                        shared.flush(&mut relay);
                        drop(done);
                    });
                }
                _ = ticker.tick() => {
                    let mut relay = self.shared.relay();
                    relay.handle_timeout(self.shared.clock.now_ms());
                    self.shared.flush(&mut relay);
                }
                _ = stats_tick.tick() => log_stats(&self.shared),
            }
        }
        info!("shutting down: telling every peer");
        {
            let mut relay = self.shared.relay();
            relay.begin_shutdown();
            self.shared.flush(&mut relay);
        }
        let _ = stop_tx.send(true);
        drop(done_tx);
        if tokio::time::timeout(Duration::from_secs(3), done_rx.recv()).await.is_err() {
            warn!("some connections did not finish within 3 s; closing them");
        }
        self.endpoint.close(quinn::VarInt::from_u32(Code::Shutdown as u32), b"host shutting down");
        let _ = tokio::time::timeout(Duration::from_secs(2), self.endpoint.wait_idle()).await;
        log_stats(&self.shared);
        info!("stopped");
    }
}

fn log_stats(shared: &Shared) {
    let relay = shared.relay();
    let s = relay.stats();
    info!(
        peers = s.peers,
        connections = s.connections,
        batches_in = s.totals.batches_in,
        batches_out = s.totals.batches_out,
        bytes_in = s.totals.bytes_in,
        bytes_out = s.totals.bytes_out,
        dropped_full = s.totals.dropped_full,
        dropped_stale = s.totals.dropped_stale,
        rejected = s.totals.rejected,
        queued = s.queued_frames,
        max_queue = s.max_queue_depth,
        "relay stats"
    );
    for (id, name, p, depth) in relay.peers() {
        debug!(peer_id = id, %name, batches_in = p.batches_in, batches_out = p.batches_out,
               dropped_full = p.dropped_full, dropped_stale = p.dropped_stale, rejected = p.rejected, queue = depth, "peer stats");
    }
}

/// Errors of one connection (logged, never fatal to the host).
#[derive(Debug, thiserror::Error)]
enum ConnError {
    #[error("handshake: {0}")]
    Handshake(#[from] quinn::ConnectionError),
    #[error("no stream opened within the hello timeout")]
    NoStream,
    #[error("keying material: {0:?}")]
    Exporter(quinn::crypto::ExportKeyingMaterialError),
    #[error("read: {0}")]
    Read(#[from] quinn::ReadExactError),
}

async fn connection(id: ConnId, incoming: quinn::Incoming, shared: Arc<Shared>, mut stop: watch::Receiver<bool>) -> Result<(), ConnError> {
    let conn = tokio::time::timeout(Duration::from_secs(10), incoming).await.map_err(|_| ConnError::NoStream)??;
    let mut exporter = [0u8; EXPORTER_LEN];
    conn.export_keying_material(&mut exporter, EXPORTER_LABEL, b"").map_err(ConnError::Exporter)?;
    debug!(conn = id, remote = %conn.remote_address(), "connected");
    let notify = Arc::new(Notify::new());
    {
        let mut relay = shared.relay();
        relay.handle_connect(id, exporter, shared.clock.now_ms());
        shared.writers.lock().unwrap_or_else(|p| p.into_inner()).insert(id, notify.clone());
        shared.flush(&mut relay);
    }
    let (send, mut recv) = tokio::select! {
        s = conn.accept_bi() => s?,
        _ = tokio::time::sleep(Duration::from_secs(10)) => return Err(ConnError::NoStream),
        _ = stop.changed() => { conn.close(quinn::VarInt::from_u32(Code::Shutdown as u32), b"host shutting down"); return Ok(()) }
    };
    let writer = tokio::spawn(write_loop(id, conn.clone(), send, shared.clone(), notify));
    let mut prefix = [0u8; 4];
    let result = loop {
        if let Err(e) = recv.read_exact(&mut prefix).await {
            break Err(e.into());
        }
        let len = match frame_len(prefix) {
            Ok(n) => n,
            Err(e) => {
                // Too large to read: refuse without reading it.
                let mut relay = shared.relay();
                relay.handle_frame(id, &[], shared.clock.now_ms()); // a short body is a protocol violation
                shared.flush(&mut relay);
                debug!(conn = id, error = %e, "frame too large");
                break Ok(());
            }
        };
        let mut body = vec![0u8; len];
        if let Err(e) = recv.read_exact(&mut body).await {
            break Err(e.into());
        }
        let mut relay = shared.relay();
        relay.handle_frame(id, &body, shared.clock.now_ms());
        shared.flush(&mut relay);
    };
    // Let the writer deliver a final reject or bye before the connection goes.
    let _ = tokio::time::timeout(Duration::from_secs(2), writer).await;
    result
}

async fn write_loop(id: ConnId, conn: quinn::Connection, mut send: quinn::SendStream, shared: Arc<Shared>, notify: Arc<Notify>) {
    loop {
        loop {
            let t = shared.relay().poll_transmit(id, shared.clock.now_ms());
            match t {
                Some(Transmit::Frame(f)) => {
                    if send.write_all(&f).await.is_err() {
                        return;
                    }
                }
                Some(Transmit::Close { code, reason }) => {
                    let _ = send.finish();
                    // Wait until the peer has the last frames (bounded), then close.
                    let _ = tokio::time::timeout(Duration::from_secs(2), send.stopped()).await;
                    conn.close(quinn::VarInt::from_u32(code as u32), reason.as_bytes());
                    return;
                }
                None => break,
            }
        }
        tokio::select! {
            _ = notify.notified() => {}
            _ = conn.closed() => return,
        }
    }
}
