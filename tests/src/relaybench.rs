//! `gleam-sim relay-bench`: relay latency and host cost on loopback.
//!
//! The host runs as its own process (this binary's hidden `host`
//! subcommand), so its CPU time and memory are its own, read from
//! `/proc/<pid>/stat` and `/proc/<pid>/status`. N clients in this process
//! speak the protocol directly: each sends a batch of `samples` valid
//! samples at `rate` a second, and every client records, for every batch it
//! receives, the time since the sender wrote it (one monotonic clock: no
//! clock-sync error in the figure).

use anyhow::{bail, Context, Result};
use gleam_core::glam::Vec3;
use gleam_core::sampling::Sample;
use gleam_peer::net::trust::{Expect, FingerprintVerifier};
use gleam_proto::auth::FingerprintPin;
use gleam_proto::msg::{decode_body, encode_frame, frame_len, Hello, Message, SampleBatch, Sender};
use serde::Serialize;
use std::collections::HashMap;
use std::io::BufRead;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// One run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct RelayFigures {
    /// Clients.
    pub peers: usize,
    /// Batches a second each.
    pub rate_hz: f64,
    /// Samples a batch.
    pub samples: usize,
    /// Bytes of one batch frame on the wire.
    pub frame_bytes: usize,
    /// Batches sent in the measured window.
    pub sent: u64,
    /// Batches received in it (each sent batch should reach peers − 1).
    pub received: u64,
    /// Relay latency, ms: p50, p99, max.
    pub latency_ms: (f64, f64, f64),
    /// Host CPU over the window, percent of one core.
    pub host_cpu_percent: f64,
    /// Host resident memory at the end, MiB.
    pub host_rss_mib: f64,
    /// Host peak resident memory, MiB.
    pub host_peak_rss_mib: f64,
}

/// The host child process.
struct HostChild {
    child: std::process::Child,
    addr: SocketAddr,
    secret: String,
    fingerprint: String,
}

impl Drop for HostChild {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn spawn_host(state: &std::path::Path, queue: usize) -> Result<HostChild> {
    let exe = std::env::current_exe().context("own path")?;
    let mut child = std::process::Command::new(exe)
        .args(["host", "--queue", &queue.to_string(), "--state-dir"])
        .arg(state)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .context("starting the host process")?;
    let out = child.stdout.take().context("host stdout")?;
    let mut lines = std::io::BufReader::new(out).lines();
    let (mut addr, mut secret, mut fp) = (None, None, None);
    for _ in 0..20 {
        let Some(Ok(l)) = lines.next() else { break };
        let mut it = l.split_whitespace();
        match (it.next(), it.next()) {
            (Some("address:"), Some(v)) => addr = v.parse().ok(),
            (Some("secret:"), Some(v)) => secret = Some(v.to_string()),
            (Some("fingerprint:"), Some(v)) => fp = Some(v.to_string()),
            _ => {}
        }
        if addr.is_some() && secret.is_some() && fp.is_some() {
            break;
        }
    }
    match (addr, secret, fp) {
        (Some(addr), Some(secret), Some(fingerprint)) => Ok(HostChild { child, addr, secret, fingerprint }),
        _ => bail!("the host process did not print its address, secret and fingerprint"),
    }
}

/// (utime + stime) ticks of a process.
fn cpu_ticks(pid: u32) -> Result<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).context("/proc stat")?;
    let after = s.rsplit_once(')').map(|(_, r)| r).context("stat format")?;
    let f: Vec<&str> = after.split_whitespace().collect();
    // Fields after the name: state is [0]; utime is field 14 overall → [11], stime [12].
    Ok(f.get(11).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0) + f.get(12).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0))
}

fn mem_kib(pid: u32, key: &str) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with(key)).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse().ok()))
        .unwrap_or(0.0)
}

fn clk_tck() -> f64 {
    std::process::Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
        .unwrap_or(100.0)
}

fn unix_ms() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0)
}

/// Sent-time of every (source, sequence), shared by all clients.
type SentAt = Arc<Mutex<HashMap<(u32, u32), Instant>>>;

/// What every client of one run shares.
struct Bench {
    /// Host address, secret, fingerprint.
    host: (SocketAddr, String, String),
    /// Batches a second.
    rate: f64,
    /// The encoded samples of every batch.
    samples: Vec<u8>,
    /// When each batch was written.
    sent_at: SentAt,
    /// Latencies measured, ms.
    lat: Mutex<Vec<f64>>,
    /// The measured window.
    window: (Instant, Instant),
    /// Batches sent and received in the window.
    counts: Mutex<(u64, u64)>,
}

async fn client(bench: Arc<Bench>, index: usize) -> Result<()> {
    let (addr, secret, fp) = (&bench.host.0, &bench.host.1, &bench.host.2);
    let rate = bench.rate;
    let provider = Arc::new(rustls::crypto::aws_lc_rs::default_provider());
    let pin = FingerprintPin::parse(fp)?;
    let verifier = Arc::new(FingerprintVerifier::new(Expect::Pin(pin, "bench".into()), provider.clone()));
    let mut tls = rustls::ClientConfig::builder_with_provider(provider)
        .with_protocol_versions(&[&rustls::version::TLS13])?
        .dangerous()
        .with_custom_certificate_verifier(verifier)
        .with_no_client_auth();
    tls.alpn_protocols = vec![gleam_proto::ALPN.to_vec()];
    let cc = quinn::ClientConfig::new(Arc::new(quinn::crypto::rustls::QuicClientConfig::try_from(tls)?));
    let ep = quinn::Endpoint::client("127.0.0.1:0".parse()?)?;
    let conn = ep.connect_with(cc, *addr, "gleam-host")?.await?;
    let mut exporter = [0u8; 32];
    conn.export_keying_material(&mut exporter, gleam_proto::auth::EXPORTER_LABEL, b"").map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let (mut send, mut recv) = conn.open_bi().await?;
    let name = format!("bench-{index}");
    let hello = Message::Hello(Hello {
        version: 1,
        room: "classroom".into(),
        peer_name: name.clone(),
        targets: vec!["ball".into()],
        max_age_ms: 5000,
        proof: gleam_proto::auth::peer_proof(secret, &exporter, "classroom", &name),
    });
    send.write_all(&encode_frame(1, &hello)?).await?;
    let mut prefix = [0u8; 4];
    recv.read_exact(&mut prefix).await?;
    let mut body = vec![0u8; frame_len(prefix)?];
    recv.read_exact(&mut body).await?;
    let peer_id = match decode_body(&body, 1, Sender::Host)? {
        Message::Welcome(w) => w.peer_id,
        m => bail!("expected welcome, got {m:?}"),
    };
    let (start, end) = bench.window;
    let reader = {
        let bench = bench.clone();
        tokio::spawn(async move {
            let mut prefix = [0u8; 4];
            loop {
                if recv.read_exact(&mut prefix).await.is_err() {
                    return;
                }
                let Ok(n) = frame_len(prefix) else { return };
                let mut body = vec![0u8; n];
                if recv.read_exact(&mut body).await.is_err() {
                    return;
                }
                let now = Instant::now();
                if let Ok(Message::SampleBatch(b)) = decode_body(&body, 1, Sender::Host) {
                    let t = bench.sent_at.lock().unwrap_or_else(|p| p.into_inner()).get(&(b.source, b.sequence)).copied();
                    if let Some(t) = t {
                        if t >= start && t < end {
                            bench.lat.lock().unwrap_or_else(|p| p.into_inner()).push((now - t).as_secs_f64() * 1e3);
                            bench.counts.lock().unwrap_or_else(|p| p.into_inner()).1 += 1;
                        }
                    }
                }
            }
        })
    };
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut seq = 0u32;
    // Stagger the clients over one period so they do not all send at once.
    tokio::time::sleep(Duration::from_secs_f64(index as f64 / 8.0 / rate)).await;
    while Instant::now() < end + Duration::from_millis(500) {
        tick.tick().await;
        seq += 1;
        let b = SampleBatch {
            source: peer_id,
            target: "ball".into(),
            sequence: seq,
            capture_ms: unix_ms(),
            camera_from_probe: [0.0, 0.0, 0.4],
            samples: bench.samples.clone(),
        };
        let f = encode_frame(1, &Message::SampleBatch(b))?;
        let t = Instant::now();
        bench.sent_at.lock().unwrap_or_else(|p| p.into_inner()).insert((peer_id, seq), t);
        send.write_all(&f).await?;
        if t >= start && t < end {
            bench.counts.lock().unwrap_or_else(|p| p.into_inner()).0 += 1;
        }
    }
    reader.abort();
    conn.close(0u32.into(), b"done");
    ep.wait_idle().await;
    Ok(())
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// Runs the host library in this process on 127.0.0.1 (no mDNS), printing
/// the address, secret and fingerprint lines as `gleam-host` does.
pub fn host_main(state_dir: &std::path::Path, queue: usize) -> Result<()> {
    let st = gleam_host::state::load_or_create(state_dir, None)?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    rt.block_on(async {
        let ep = gleam_host::server::endpoint("127.0.0.1:0".parse()?, st.cert.clone(), st.key.clone_key())?;
        println!("  address:     {}", ep.local_addr()?);
        println!("  secret:      {}", st.secret);
        println!("  fingerprint: {}", gleam_proto::auth::fingerprint_hex(&st.fingerprint));
        let mut cfg = gleam_proto::relay::RelayConfig::new("classroom", &st.secret);
        cfg.queue_frames = queue;
        let server = gleam_host::server::Server::new(ep, cfg, gleam_host::HostClock::new(), Duration::from_secs(3600));
        server
            .run(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await;
        Ok::<_, anyhow::Error>(())
    })
}

/// Runs one configuration.
pub fn run(peers: usize, rate: f64, samples: usize, seconds: f64) -> Result<RelayFigures> {
    anyhow::ensure!((2..=64).contains(&peers), "--peers must be 2 to 64");
    anyhow::ensure!(rate > 0.0 && rate <= 60.0, "--rate must be in (0, 60]");
    anyhow::ensure!((1..=8192).contains(&samples), "--samples must be 1 to 8192");
    anyhow::ensure!((1.0..=600.0).contains(&seconds), "--seconds must be 1 to 600");
    let dir = tempfile_dir()?;
    let host = spawn_host(&dir, 64)?;
    let pid = host.child.id();
    let s = Sample { dir: Vec3::Y, radiance: Vec3::ONE, reliability: 1.0, footprint_sr: 1e-3, timestamp_ms: 0, source: 0, clipped: false };
    let mut enc = Vec::new();
    let dirs = gleam_core::geom::fibonacci_sphere(samples);
    let batch: Vec<Sample> = dirs.iter().map(|d| Sample { dir: *d, ..s }).collect();
    gleam_proto::codec::encode_samples(&batch, &mut enc)?;
    let frame_bytes = encode_frame(
        1,
        &Message::SampleBatch(SampleBatch {
            source: 1,
            target: "ball".into(),
            sequence: 1,
            capture_ms: 0,
            camera_from_probe: [0.0; 3],
            samples: enc.clone(),
        }),
    )?
    .len();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let warmup = Duration::from_secs(1);
    let t_start = Instant::now() + warmup + Duration::from_millis(500);
    let t_end = t_start + Duration::from_secs_f64(seconds);
    let bench = Arc::new(Bench {
        host: (host.addr, host.secret.clone(), host.fingerprint.clone()),
        rate,
        samples: enc,
        sent_at: Arc::new(Mutex::new(HashMap::new())),
        lat: Mutex::new(Vec::new()),
        window: (t_start, t_end),
        counts: Mutex::new((0, 0)),
    });
    let tck = clk_tck();
    let figures = rt.block_on(async {
        let mut tasks = Vec::new();
        for i in 0..peers {
            tasks.push(tokio::spawn(client(bench.clone(), i)));
        }
        tokio::time::sleep_until(t_start.into()).await;
        let c0 = cpu_ticks(pid)?;
        let w0 = Instant::now();
        tokio::time::sleep_until(t_end.into()).await;
        let c1 = cpu_ticks(pid)?;
        let wall = w0.elapsed().as_secs_f64();
        let rss = mem_kib(pid, "VmRSS:") / 1024.0;
        let peak = mem_kib(pid, "VmHWM:") / 1024.0;
        for t in tasks {
            t.await??;
        }
        let mut l = bench.lat.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let (sent, received) = *bench.counts.lock().unwrap_or_else(|p| p.into_inner());
        Ok::<_, anyhow::Error>(RelayFigures {
            peers,
            rate_hz: rate,
            samples,
            frame_bytes,
            sent,
            received,
            latency_ms: (pct(&mut l, 0.5), pct(&mut l, 0.99), pct(&mut l, 1.0)),
            host_cpu_percent: (c1 - c0) as f64 / tck / wall * 100.0,
            host_rss_mib: rss,
            host_peak_rss_mib: peak,
        })
    })?;
    drop(host);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(figures)
}

fn tempfile_dir() -> Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!("gleam-relay-bench-{}", std::process::id()));
    std::fs::create_dir_all(&d).with_context(|| format!("{}", d.display()))?;
    Ok(d)
}
