//! gleam-proto: the sans-IO wire protocol between gleam peers and the host.
//!
//! No sockets, files, clocks or async here: time comes in as `now_ms`, bytes
//! come in and go out as slices. The drivers (`gleam-host`, `gleam-peer`)
//! own the QUIC connections. The full specification is `docs/protocol.md`.
//!
//! # Layout
//!
//! * [`msg`]: every message, the versioned envelope, framing and limits.
//! * [`codec`]: the 12-byte encoding of one radiance sample.
//! * [`auth`]: join proofs bound to the TLS session, certificate fingerprints.
//! * [`clock`]: the peer's estimate of its offset to the host clock.
//! * [`relay`]: the host's relay as a deterministic state machine.
//! * [`report`]: how the binaries print the error that ends a command.

pub mod auth;
pub mod clock;
pub mod codec;
pub mod msg;
pub mod relay;
pub mod report;

/// The ALPN of protocol version 1.
pub const ALPN: &[u8] = b"gleam/1";

/// The protocol version this crate speaks.
pub const PROTOCOL_VERSION: u16 = 1;

/// The mDNS service type hosts advertise.
pub const MDNS_SERVICE: &str = "_gleam._udp.local.";
