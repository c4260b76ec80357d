//! mDNS advertisement of the host: `_gleam._udp.local.` with TXT records
//! `v` (protocol version), `room`, `fp` (certificate fingerprint, hex) and
//! `port`. A fingerprint seen here only helps a peer find the host; peers
//! never trust it by itself (see `docs/protocol.md`).
//!
//! mdns-sd joins every multicast interface it finds: tests run this only
//! inside a private network namespace.

use mdns_sd::{ServiceDaemon, ServiceInfo};

/// Why the advertisement failed.
#[derive(Debug, thiserror::Error)]
#[error("mDNS: {0}")]
pub struct MdnsError(String);

/// A running advertisement; dropped, it unregisters.
pub struct Advertisement {
    /// The daemon thread of mdns-sd.
    daemon: ServiceDaemon,
    /// The service's full name, to unregister.
    fullname: String,
}

/// The instance name for a room: its name with anything outside
/// `[A-Za-z0-9-]` replaced, so every room has a valid DNS label.
#[must_use]
pub fn instance_name(room: &str) -> String {
    room.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '-' }).collect()
}

/// Advertises the host on `port`.
pub fn advertise(room: &str, fingerprint_hex: &str, port: u16) -> Result<Advertisement, MdnsError> {
    let daemon = ServiceDaemon::new().map_err(|e| MdnsError(e.to_string()))?;
    let instance = instance_name(room);
    let host = format!("gleam-{instance}.local.");
    let version = gleam_proto::PROTOCOL_VERSION.to_string();
    let port_s = port.to_string();
    let props = [("v", version.as_str()), ("room", room), ("fp", fingerprint_hex), ("port", port_s.as_str())];
    let info = ServiceInfo::new(gleam_proto::MDNS_SERVICE, &instance, &host, "", port, &props[..])
        .map_err(|e| MdnsError(e.to_string()))?
        .enable_addr_auto();
    let fullname = info.get_fullname().to_string();
    daemon.register(info).map_err(|e| MdnsError(e.to_string()))?;
    Ok(Advertisement { daemon, fullname })
}

impl Drop for Advertisement {
    fn drop(&mut self) {
        let _ = self.daemon.unregister(&self.fullname);
        let _ = self.daemon.shutdown();
    }
}
