//! Whom the peer trusts: a pinned fingerprint, or one remembered on first
//! use in a known-hosts file (like ssh's `accept-new`), checked in a
//! rustls certificate verifier. A fingerprint from an mDNS TXT record is
//! never trusted by itself.
//!
//! Known-hosts file: one line per room, `<room> <64 hex digits>`; `#`
//! starts a comment. A first-use fingerprint is written only after the host
//! has proven that it knows the room secret.

use gleam_proto::auth::{fingerprint, fingerprint_hex, FingerprintPin};
use rustls::client::danger::{HandshakeSignatureValid, ServerCertVerified, ServerCertVerifier};
use rustls::crypto::CryptoProvider;
use rustls::pki_types::{CertificateDer, ServerName, UnixTime};
use rustls::{CertificateError, DigitallySignedStruct, SignatureScheme};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Where trust comes from.
#[derive(Debug, Clone)]
pub enum Trust {
    /// A fingerprint (or prefix of 16+ hex digits) the user gave.
    Pinned(FingerprintPin),
    /// Remembered per room in this file; the first host seen is remembered.
    KnownHosts(PathBuf),
}

/// Why trust could not be settled.
#[derive(Debug, thiserror::Error)]
pub enum TrustError {
    /// The known-hosts file could not be read or written.
    #[error("known-hosts file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A line of the known-hosts file is malformed.
    #[error("known-hosts file {path}, line {line}: {what}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        what: String,
    },
}

/// What the verifier expects for one connection attempt.
#[derive(Debug, Clone)]
pub enum Expect {
    /// A pin.
    Pin(FingerprintPin, String),
    /// Exactly this (from the known-hosts file, with its line for messages).
    Known([u8; 32], String),
    /// First use: anything, to be remembered after the host proves the secret.
    FirstUse,
}

/// Reads the known-hosts entry for `room`.
pub fn known_host(path: &Path, room: &str) -> Result<Option<([u8; 32], usize)>, TrustError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(TrustError::Io { path: path.to_path_buf(), source }),
    };
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut parts = line.split_whitespace();
        let (Some(r), Some(fp), None) = (parts.next(), parts.next(), parts.next()) else {
            return Err(TrustError::Malformed { path: path.to_path_buf(), line: i + 1, what: "expected `<room> <fingerprint>`".into() });
        };
        if r != room {
            continue;
        }
        let bytes = parse_hex32(fp).ok_or_else(|| TrustError::Malformed {
            path: path.to_path_buf(),
            line: i + 1,
            what: format!("`{fp}` is not 64 hex digits"),
        })?;
        return Ok(Some((bytes, i + 1)));
    }
    Ok(None)
}

fn parse_hex32(s: &str) -> Option<[u8; 32]> {
    if s.len() != 64 || !s.chars().all(|c| c.is_ascii_hexdigit()) {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

/// Appends `room fp` to the known-hosts file.
pub fn remember(path: &Path, room: &str, fp: &[u8; 32]) -> Result<(), TrustError> {
    use std::io::Write;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| TrustError::Io { path: dir.to_path_buf(), source })?;
    }
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|source| TrustError::Io { path: path.to_path_buf(), source })?;
    writeln!(f, "{room} {}", fingerprint_hex(fp)).map_err(|source| TrustError::Io { path: path.to_path_buf(), source })
}

/// The expectation for a room under `trust`.
pub fn expectation(trust: &Trust, room: &str) -> Result<Expect, TrustError> {
    Ok(match trust {
        Trust::Pinned(p) => Expect::Pin(p.clone(), "--fingerprint".into()),
        Trust::KnownHosts(path) => match known_host(path, room)? {
            Some((fp, line)) => Expect::Known(fp, format!("{} line {line}", path.display())),
            None => Expect::FirstUse,
        },
    })
}

/// A rustls verifier that checks the certificate's SHA-256 against an
/// [`Expect`], and the TLS 1.3 handshake signature with the provider.
#[derive(Debug)]
pub struct FingerprintVerifier {
    /// What to accept.
    expect: Expect,
    /// The fingerprint the server presented, for error messages and first use.
    seen: Mutex<Option<[u8; 32]>>,
    /// Signature algorithms of the one crypto provider.
    provider: Arc<CryptoProvider>,
}

impl FingerprintVerifier {
    /// A verifier.
    #[must_use]
    pub fn new(expect: Expect, provider: Arc<CryptoProvider>) -> FingerprintVerifier {
        FingerprintVerifier { expect, seen: Mutex::new(None), provider }
    }

    /// The fingerprint the server presented, once it has.
    #[must_use]
    pub fn seen(&self) -> Option<[u8; 32]> {
        *self.seen.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Whether the seen fingerprint failed the expectation, and the message.
    #[must_use]
    pub fn mismatch(&self) -> Option<String> {
        let fp = self.seen()?;
        match &self.expect {
            Expect::Pin(p, from) if !p.matches(&fp) => Some(format!(
                "the host's certificate fingerprint is {}, which does not match {} from {from}",
                fingerprint_hex(&fp),
                p.as_str()
            )),
            Expect::Known(k, from) if *k != fp => Some(format!(
                "the host's certificate fingerprint is {}, but {from} remembers {} for this room; if the host was \
                 reinstalled on purpose, delete that line",
                fingerprint_hex(&fp),
                fingerprint_hex(k)
            )),
            _ => None,
        }
    }

    /// What it expects.
    #[must_use]
    pub fn expect(&self) -> &Expect {
        &self.expect
    }
}

impl ServerCertVerifier for FingerprintVerifier {
    fn verify_server_cert(
        &self,
        end_entity: &CertificateDer<'_>,
        _intermediates: &[CertificateDer<'_>],
        _server_name: &ServerName<'_>,
        _ocsp_response: &[u8],
        _now: UnixTime,
    ) -> Result<ServerCertVerified, rustls::Error> {
        let fp = fingerprint(end_entity);
        *self.seen.lock().unwrap_or_else(|p| p.into_inner()) = Some(fp);
        if self.mismatch().is_some() {
            return Err(rustls::Error::InvalidCertificate(CertificateError::ApplicationVerificationFailure));
        }
        Ok(ServerCertVerified::assertion())
    }

    fn verify_tls12_signature(
        &self,
        _message: &[u8],
        _cert: &CertificateDer<'_>,
        _dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        // TLS 1.2 is not offered; reaching here is a protocol error.
        Err(rustls::Error::PeerIncompatible(rustls::PeerIncompatible::Tls13RequiredForQuic))
    }

    fn verify_tls13_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        rustls::crypto::verify_tls13_signature(message, cert, dss, &self.provider.signature_verification_algorithms)
    }

    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        self.provider.signature_verification_algorithms.supported_schemes()
    }
}
