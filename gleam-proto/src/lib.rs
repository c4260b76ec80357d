//! gleam-proto: the sans-IO wire protocol between gleam peers and the host.
//!
//! # Layout
//!
//! Skeleton. The versioned envelope, messages and compact sample encoding
//! arrive with the classroom-system issue; until then this crate only fixes
//! the protocol identifiers.

/// The ALPN of protocol version 1.
pub const ALPN: &[u8] = b"gleam/1";

/// The protocol version this crate speaks.
pub const PROTOCOL_VERSION: u16 = 1;
