//! Shared helpers of the networked tests: an in-process host on 127.0.0.1,
//! synthetic frames, and bounded waiting.

#![allow(dead_code)]

use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{RgbImage, ViewMeta};
use gleam_host::embedded::EmbeddedHost;
use gleam_peer::net::discovery::StaticDiscovery;
use gleam_peer::net::trust::Trust;
use gleam_peer::net::{Peer, PeerConfig};
use gleam_peer::render::Viewpoint;
use gleam_proto::auth::FingerprintPin;
use gleam_proto::relay::RelayConfig;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub const ROOM: &str = "r101";

/// The embedded host, under the name the tests use.
pub type TestHost = EmbeddedHost;

/// Starts a host for [`ROOM`] with a fixed secret.
pub fn start_host(dir: &Path, addr: SocketAddr, tweak: impl FnOnce(&mut RelayConfig)) -> TestHost {
    EmbeddedHost::start(dir, addr, ROOM, Some("tulip-orbit-42"), tweak).expect("host starts")
}

/// A peer of `host`'s room with a pinned fingerprint.
pub fn peer_config(host: &TestHost, name: &str, target: &str) -> PeerConfig {
    let pin = FingerprintPin::parse(&host.fingerprint).expect("pin");
    let mut c = PeerConfig::new(name, ROOM, &host.secret, target, Arc::new(StaticDiscovery { addrs: vec![host.addr] }), Trust::Pinned(pin));
    c.policy.samples_per_list = 1000;
    c.policy.face_res = 32;
    c.policy.max_age_ms = 1500;
    c.max_backoff = Duration::from_millis(400);
    c
}

/// A small environment: sky above, a warm light towards +X, dim ground.
pub fn env() -> EquirectMap {
    EquirectMap::from_fn(128, 64, |d| {
        let sky = if d.y > 0.0 { gleam_core::glam::Vec3::new(0.4, 0.5, 0.7) } else { gleam_core::glam::Vec3::splat(0.1) };
        let light = if d.dot(gleam_core::glam::Vec3::X) > 0.95 {
            gleam_core::glam::Vec3::new(20.0, 18.0, 15.0)
        } else {
            gleam_core::glam::Vec3::ZERO
        };
        sky + light
    })
}

/// A 160x120 frame of the probe from an azimuth.
pub fn frame(env: &EquirectMap, azimuth_deg: f64) -> (RgbImage, ViewMeta) {
    let vp = Viewpoint { azimuth_deg, elevation_deg: 15.0, distance_m: 0.3, width: 160, height: 120, ..Viewpoint::default() };
    let cap = capture(env, &vp.meta(), &CaptureOptions { supersample: 1, ..CaptureOptions::default() });
    (cap.image, cap.meta)
}

/// Waits until `cond` holds, submitting frames to `feeders` every 33 ms; false on timeout.
pub fn wait_feeding(feeders: &[(&Peer, &(RgbImage, ViewMeta))], timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        for (p, (img, meta)) in feeders {
            p.submit_frame(img, meta).expect("frame samples");
        }
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(33));
    }
    false
}

/// Waits until `cond` holds; false on timeout.
pub fn wait(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

pub fn localhost() -> SocketAddr {
    "127.0.0.1:0".parse().expect("addr")
}

/// A hand-driven client speaking the protocol directly, for hostile and
/// misbehaving peers.
pub struct RawClient {
    pub conn: quinn::Connection,
    pub send: quinn::SendStream,
    pub recv: quinn::RecvStream,
    pub peer_id: u32,
    _endpoint: quinn::Endpoint,
}

impl RawClient {
    /// Connects and joins `host`'s room as `name` observing `target`.
    pub async fn join(host: &TestHost, name: &str, target: &str) -> RawClient {
        use gleam_peer::net::trust::{Expect, FingerprintVerifier};
        use gleam_proto::msg::*;
        let provider = Arc::new(rustls::crypto::aws_lc_rs::default_provider());
        let verifier = Arc::new(FingerprintVerifier::new(Expect::FirstUse, provider.clone()));
        let mut tls = rustls::ClientConfig::builder_with_provider(provider)
            .with_protocol_versions(&[&rustls::version::TLS13])
            .expect("tls13")
            .dangerous()
            .with_custom_certificate_verifier(verifier)
            .with_no_client_auth();
        tls.alpn_protocols = vec![gleam_proto::ALPN.to_vec()];
        let cc = quinn::ClientConfig::new(Arc::new(quinn::crypto::rustls::QuicClientConfig::try_from(tls).expect("quic tls")));
        let ep = quinn::Endpoint::client(localhost()).expect("client endpoint");
        let conn = ep.connect_with(cc, host.addr, "gleam-host").expect("connect").await.expect("handshake");
        let mut exporter = [0u8; 32];
        conn.export_keying_material(&mut exporter, gleam_proto::auth::EXPORTER_LABEL, b"").expect("exporter");
        let (mut send, mut recv) = conn.open_bi().await.expect("stream");
        let hello = Message::Hello(Hello {
            version: 1,
            room: ROOM.into(),
            peer_name: name.into(),
            targets: vec![target.into()],
            max_age_ms: 5000,
            proof: gleam_proto::auth::peer_proof(&host.secret, &exporter, ROOM, name),
        });
        send.write_all(&encode_frame(1, &hello).expect("encode")).await.expect("write");
        let peer_id = match read_message(&mut recv).await {
            Message::Welcome(w) => w.peer_id,
            m => panic!("expected welcome, got {m:?}"),
        };
        RawClient { conn, send, recv, peer_id, _endpoint: ep }
    }

    pub async fn send_raw(&mut self, frame: &[u8]) {
        self.send.write_all(frame).await.expect("write");
    }
}

/// Reads one host message (5 s bound).
pub async fn read_message(recv: &mut quinn::RecvStream) -> gleam_proto::msg::Message {
    let f = async {
        let mut p = [0u8; 4];
        recv.read_exact(&mut p).await.expect("prefix");
        let mut body = vec![0u8; gleam_proto::msg::frame_len(p).expect("len")];
        recv.read_exact(&mut body).await.expect("body");
        gleam_proto::msg::decode_body(&body, 1, gleam_proto::msg::Sender::Host).expect("host frame decodes")
    };
    tokio::time::timeout(Duration::from_secs(5), f).await.expect("a message within 5 s")
}
