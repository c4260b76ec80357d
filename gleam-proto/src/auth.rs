//! Join proofs and certificate fingerprints.
//!
//! The room secret never crosses the network. Both sides derive 32 bytes of
//! TLS keying material from the connection (RFC 5705 / RFC 8446 §7.5
//! exporter, label [`EXPORTER_LABEL`], no context) and prove knowledge of the
//! secret with an HMAC over it:
//!
//! * peer proof = HMAC-SHA256(secret, "gleam/1 peer" ‖ exporter ‖ room ‖ 0x00 ‖ peer name)
//! * host proof = HMAC-SHA256(secret, "gleam/1 host" ‖ exporter ‖ room)
//!
//! The exporter is unique to one TLS session, so a proof recorded from one
//! connection is worthless on any other: a recorded handshake cannot be
//! replayed. A host without the secret cannot forge the host proof, so a
//! peer also learns that it reached the real room.

use hmac::{Hmac, Mac};
use sha2::{Digest, Sha256};

/// Exporter label both sides use.
pub const EXPORTER_LABEL: &[u8] = b"EXPORTER-gleam-join";
/// Exporter output length, bytes.
pub const EXPORTER_LEN: usize = 32;

type HmacSha256 = Hmac<Sha256>;

fn mac(secret: &str, parts: &[&[u8]]) -> HmacSha256 {
    let mut m = <HmacSha256 as Mac>::new_from_slice(secret.as_bytes()).expect("HMAC-SHA256 takes keys of any length (RFC 2104)");
    for p in parts {
        m.update(p);
    }
    m
}

/// The peer's proof of the secret for this connection.
#[must_use]
pub fn peer_proof(secret: &str, exporter: &[u8; EXPORTER_LEN], room: &str, peer_name: &str) -> [u8; 32] {
    mac(secret, &[b"gleam/1 peer", exporter, room.as_bytes(), &[0], peer_name.as_bytes()]).finalize().into_bytes().into()
}

/// The host's proof of the secret for this connection.
#[must_use]
pub fn host_proof(secret: &str, exporter: &[u8; EXPORTER_LEN], room: &str) -> [u8; 32] {
    mac(secret, &[b"gleam/1 host", exporter, room.as_bytes()]).finalize().into_bytes().into()
}

/// Checks a peer proof in constant time.
#[must_use]
pub fn verify_peer_proof(secret: &str, exporter: &[u8; EXPORTER_LEN], room: &str, peer_name: &str, proof: &[u8; 32]) -> bool {
    mac(secret, &[b"gleam/1 peer", exporter, room.as_bytes(), &[0], peer_name.as_bytes()]).verify_slice(proof).is_ok()
}

/// Checks a host proof in constant time.
#[must_use]
pub fn verify_host_proof(secret: &str, exporter: &[u8; EXPORTER_LEN], room: &str, proof: &[u8; 32]) -> bool {
    mac(secret, &[b"gleam/1 host", exporter, room.as_bytes()]).verify_slice(proof).is_ok()
}

/// SHA-256 of a certificate's DER bytes: the fingerprint that peers pin.
#[must_use]
pub fn fingerprint(cert_der: &[u8]) -> [u8; 32] {
    Sha256::digest(cert_der).into()
}

/// A fingerprint as 64 lowercase hex digits.
#[must_use]
pub fn fingerprint_hex(fp: &[u8; 32]) -> String {
    fp.iter().map(|b| format!("{b:02x}")).collect()
}

/// Why a fingerprint given by a person did not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FingerprintError {
    /// Not hex (colons and spaces are allowed between digits).
    #[error("fingerprint `{0}` contains a character that is not a hex digit")]
    NotHex(String),
    /// Fewer than 16 or more than 64 hex digits.
    #[error("fingerprint `{given}` has {digits} hex digits; give 16 to 64 (a prefix of the SHA-256 the host prints)")]
    Length {
        /// What was given.
        given: String,
        /// Its digits.
        digits: usize,
    },
}

/// A pinned fingerprint: a prefix of 16 to 64 hex digits of the SHA-256
/// (16 digits are 64 bits, beyond the reach of a second-preimage search).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FingerprintPin {
    /// The lowercase hex digits.
    digits: String,
}

impl FingerprintPin {
    /// Parses hex digits, ignoring `:` and spaces and case.
    pub fn parse(s: &str) -> Result<FingerprintPin, FingerprintError> {
        let digits: String = s.chars().filter(|c| *c != ':' && *c != ' ').collect::<String>().to_ascii_lowercase();
        if !digits.chars().all(|c| c.is_ascii_hexdigit()) {
            return Err(FingerprintError::NotHex(s.to_string()));
        }
        if !(16..=64).contains(&digits.len()) {
            return Err(FingerprintError::Length { given: s.to_string(), digits: digits.len() });
        }
        Ok(FingerprintPin { digits })
    }

    /// Whether `fp` starts with this pin.
    #[must_use]
    pub fn matches(&self, fp: &[u8; 32]) -> bool {
        fingerprint_hex(fp).starts_with(&self.digits)
    }

    /// The digits.
    #[must_use]
    pub fn as_str(&self) -> &str {
        &self.digits
    }
}
