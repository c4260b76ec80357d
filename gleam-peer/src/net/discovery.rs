//! Finding the host: behind a trait, with a static list (tests, networks
//! without multicast) and mDNS.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// A host that discovery found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostCandidate {
    /// Where to connect.
    pub addr: SocketAddr,
    /// The fingerprint its advertisement claims, if any: only a hint, never
    /// trusted by itself.
    pub advertised_fingerprint: Option<String>,
}

/// Why discovery failed.
#[derive(Debug, thiserror::Error)]
pub enum DiscoveryError {
    /// mDNS could not start.
    #[error("mDNS: {0}")]
    Mdns(String),
}

/// Finds hosts serving a room. Blocking: the peer calls it off its async
/// threads, and it must return within about `timeout`.
pub trait Discovery: Send + Sync + std::fmt::Debug {
    /// Hosts for `room`, best first; empty when none answered in time.
    fn discover(&self, room: &str, timeout: Duration) -> Result<Vec<HostCandidate>, DiscoveryError>;
}

/// A fixed list of addresses.
#[derive(Debug, Clone)]
pub struct StaticDiscovery {
    /// The addresses, tried in order.
    pub addrs: Vec<SocketAddr>,
}

impl Discovery for StaticDiscovery {
    fn discover(&self, _room: &str, _timeout: Duration) -> Result<Vec<HostCandidate>, DiscoveryError> {
        Ok(self.addrs.iter().map(|a| HostCandidate { addr: *a, advertised_fingerprint: None }).collect())
    }
}

/// mDNS browsing of `_gleam._udp.local.` for a room (IPv4 addresses).
#[derive(Debug, Clone, Default)]
pub struct MdnsDiscovery;

impl Discovery for MdnsDiscovery {
    fn discover(&self, room: &str, timeout: Duration) -> Result<Vec<HostCandidate>, DiscoveryError> {
        use mdns_sd::{ServiceDaemon, ServiceEvent};
        let daemon = ServiceDaemon::new().map_err(|e| DiscoveryError::Mdns(e.to_string()))?;
        let rx = daemon.browse(gleam_proto::MDNS_SERVICE).map_err(|e| DiscoveryError::Mdns(e.to_string()))?;
        let deadline = Instant::now() + timeout;
        let mut found = Vec::new();
        while found.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            match rx.recv_timeout(left) {
                Ok(ServiceEvent::ServiceResolved(info)) => {
                    if info.get_property_val_str("room") != Some(room) {
                        continue;
                    }
                    if info.get_property_val_str("v") != Some(&gleam_proto::PROTOCOL_VERSION.to_string()) {
                        tracing::warn!(service = info.get_fullname(), "host speaks another protocol version; skipped");
                        continue;
                    }
                    let fp = info.get_property_val_str("fp").map(str::to_string);
                    let mut addrs: Vec<_> = info.get_addresses_v4().into_iter().collect();
                    addrs.sort();
                    for a in addrs {
                        found.push(HostCandidate { addr: SocketAddr::new(a.into(), info.get_port()), advertised_fingerprint: fp.clone() });
                    }
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
        let _ = daemon.stop_browse(gleam_proto::MDNS_SERVICE);
        let _ = daemon.shutdown();
        Ok(found)
    }
}
