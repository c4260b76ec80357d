//! The host's state directory: its certificate and join secret, made on
//! first start and kept, so the fingerprint and the secret stay the same
//! across restarts.
//!
//! Files: `cert.der` (self-signed X.509, DER), `key.der` (PKCS#8, mode
//! 0600), `secret` (the join secret, one line, mode 0600).

use gleam_proto::auth;
use rustls::pki_types::{CertificateDer, PrivateKeyDer, PrivatePkcs8KeyDer};
use std::path::{Path, PathBuf};

/// Why the state directory could not be used.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// A file could not be read, written or created.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The certificate could not be made.
    #[error("cannot make a self-signed certificate: {0}")]
    Certificate(String),
    /// A stored file is not what it should be.
    #[error("{path}: {what}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// The operating system gave no randomness.
    #[error("no randomness from the operating system: {0}")]
    Random(String),
}

/// The host's identity.
#[derive(Debug)]
pub struct HostState {
    /// The certificate, DER.
    pub cert: CertificateDer<'static>,
    /// Its key.
    pub key: PrivateKeyDer<'static>,
    /// SHA-256 of the certificate.
    pub fingerprint: [u8; 32],
    /// The join secret.
    pub secret: String,
    /// Whether the certificate was made on this start.
    pub created: bool,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StateError + '_ {
    move |source| StateError::Io { path: path.to_path_buf(), source }
}

/// Writes a file readable by its owner only, atomically (temp file + rename).
fn write_private(path: &Path, bytes: &[u8]) -> Result<(), StateError> {
    let tmp = path.with_extension("tmp");
    {
        use std::io::Write;
        let mut opts = std::fs::OpenOptions::new();
        opts.write(true).create(true).truncate(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            opts.mode(0o600);
        }
        let mut f = opts.open(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// A new join secret: 12 symbols from 31 letters and digits without
/// look-alikes (no 0/o, 1/l/i), in three groups of four (59 bits), easy to
/// read out in a classroom. Uniform by rejection sampling.
pub fn new_secret() -> Result<String, StateError> {
    const ALPHABET: &[u8; 31] = b"abcdefghjkmnpqrstuvwxyz23456789";
    let mut s = String::new();
    let mut taken = 0;
    // Each byte is kept with probability 248/256; 8 rounds of 32 bytes fail
    // to yield 12 symbols with probability far below 1e-100.
    for _ in 0..8 {
        let mut raw = [0u8; 32];
        getrandom::fill(&mut raw).map_err(|e| StateError::Random(e.to_string()))?;
        for b in raw {
            if b >= 248 || taken == 12 {
                continue;
            }
            if taken > 0 && taken % 4 == 0 {
                s.push('-');
            }
            s.push(ALPHABET[(b % 31) as usize] as char);
            taken += 1;
        }
        if taken == 12 {
            return Ok(s);
        }
    }
    Err(StateError::Random("the random source kept giving rejected bytes".into()))
}

/// Loads the state in `dir`, making what is missing. A `secret` given here
/// replaces the stored one (and is stored).
pub fn load_or_create(dir: &Path, secret: Option<&str>) -> Result<HostState, StateError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let cert_path = dir.join("cert.der");
    let key_path = dir.join("key.der");
    let secret_path = dir.join("secret");
    let created = !cert_path.exists() || !key_path.exists();
    if created {
        let ck = rcgen::generate_simple_self_signed(vec!["gleam-host".to_string()]).map_err(|e| StateError::Certificate(e.to_string()))?;
        write_private(&key_path, &ck.signing_key.serialize_der())?;
        write_private(&cert_path, ck.cert.der())?;
    }
    let cert = std::fs::read(&cert_path).map_err(io(&cert_path))?;
    let key = std::fs::read(&key_path).map_err(io(&key_path))?;
    if cert.is_empty() {
        return Err(StateError::Corrupt { path: cert_path, what: "empty certificate; delete it to make a new one".into() });
    }
    if key.is_empty() {
        return Err(StateError::Corrupt { path: key_path, what: "empty key; delete it and cert.der to make new ones".into() });
    }
    let secret = match secret {
        Some(s) => {
            write_private(&secret_path, s.as_bytes())?;
            s.to_string()
        }
        None if secret_path.exists() => {
            let s = std::fs::read_to_string(&secret_path).map_err(io(&secret_path))?.trim().to_string();
            if s.is_empty() {
                return Err(StateError::Corrupt { path: secret_path, what: "empty secret; delete the file to make a new one".into() });
            }
            s
        }
        None => {
            let s = new_secret()?;
            write_private(&secret_path, s.as_bytes())?;
            s
        }
    };
    let fingerprint = auth::fingerprint(&cert);
    Ok(HostState {
        cert: CertificateDer::from(cert),
        key: PrivateKeyDer::Pkcs8(PrivatePkcs8KeyDer::from(key)),
        fingerprint,
        secret,
        created,
    })
}
