//! A host on its own runtime thread, for harnesses and tests that run a
//! whole classroom in one process (static discovery; no mDNS).

use crate::server::{endpoint, Server, ServerError, StatsHandle};
use crate::state::{self, StateError};
use crate::HostClock;
use gleam_proto::auth::fingerprint_hex;
use gleam_proto::relay::RelayConfig;
use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

/// Why an embedded host could not start.
#[derive(Debug, thiserror::Error)]
pub enum EmbeddedError {
    /// The state directory.
    #[error(transparent)]
    State(#[from] StateError),
    /// The endpoint.
    #[error(transparent)]
    Server(#[from] ServerError),
    /// The runtime or its thread.
    #[error("runtime: {0}")]
    Runtime(#[from] std::io::Error),
}

/// A running host. Dropping it shuts it down (peers are told).
pub struct EmbeddedHost {
    /// Where it listens.
    pub addr: SocketAddr,
    /// Its certificate fingerprint, 64 hex digits.
    pub fingerprint: String,
    /// The join secret.
    pub secret: String,
    /// The room.
    pub room: String,
    /// Counters while it runs.
    pub stats: StatsHandle,
    /// Ends `Server::run`.
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    /// The runtime's thread.
    thread: Option<std::thread::JoinHandle<()>>,
}

impl EmbeddedHost {
    /// Starts a host for `room` on `addr` (port 0 for any) with its state in
    /// `dir`; `secret` replaces the stored one when given; `tweak` adjusts
    /// the relay's limits.
    pub fn start(
        dir: &Path,
        addr: SocketAddr,
        room: &str,
        secret: Option<&str>,
        tweak: impl FnOnce(&mut RelayConfig),
    ) -> Result<EmbeddedHost, EmbeddedError> {
        let st = state::load_or_create(dir, secret)?;
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
        let ep = rt.block_on(async { endpoint(addr, st.cert.clone(), st.key.clone_key()) })?;
        let addr = ep.local_addr()?;
        let mut cfg = RelayConfig::new(room, &st.secret);
        tweak(&mut cfg);
        let server = Server::new(ep, cfg, HostClock::new(), Duration::from_secs(3600));
        let stats = server.stats_handle();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new().name("gleam-host".into()).spawn(move || {
            rt.block_on(server.run(async {
                let _ = rx.await;
            }))
        })?;
        Ok(EmbeddedHost {
            addr,
            fingerprint: fingerprint_hex(&st.fingerprint),
            secret: st.secret,
            room: room.to_string(),
            stats,
            stop: Some(tx),
            thread: Some(thread),
        })
    }

    /// Shuts down and waits (the server allows itself 5 s of grace).
    pub fn stop(mut self) {
        self.stop_now();
    }

    fn stop_now(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for EmbeddedHost {
    fn drop(&mut self) {
        self.stop_now();
    }
}
