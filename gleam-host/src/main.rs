//! `gleam-host`: thin command-line front of the gleam-host library.

use anyhow::{Context, Result};
use clap::Parser;
use gleam_host::server::{endpoint, Server};
use gleam_host::{mdns, state, HostClock};
use gleam_proto::auth::fingerprint_hex;
use gleam_proto::relay::RelayConfig;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "gleam-host", version, about = "gleam classroom host: relays light-probe samples between peers")]
struct Args {
    /// UDP address to listen on.
    #[arg(long, env = "GLEAM_BIND", default_value = "0.0.0.0:7447")]
    bind: SocketAddr,
    /// Room name students join.
    #[arg(long, env = "GLEAM_ROOM", default_value = "classroom")]
    room: String,
    /// Directory for the certificate, key and join secret (made on first start).
    #[arg(long, env = "GLEAM_STATE_DIR", default_value = "gleam-host-state")]
    state_dir: PathBuf,
    /// Join secret to use (and store); by default the stored one, or a new one.
    #[arg(long, env = "GLEAM_SECRET", hide_env_values = true)]
    secret: Option<String>,
    /// Most peers in the room.
    #[arg(long, env = "GLEAM_MAX_PEERS", default_value_t = 64)]
    max_peers: usize,
    /// Largest batch accepted, samples.
    #[arg(long, env = "GLEAM_MAX_BATCH_SAMPLES", default_value_t = 8192)]
    max_batch_samples: usize,
    /// Most batches a second from one peer.
    #[arg(long, env = "GLEAM_MAX_BATCHES_PER_S", default_value_t = 60)]
    max_batches_per_s: u32,
    /// Queue per peer, batches (the oldest is dropped when full).
    #[arg(long, env = "GLEAM_QUEUE", default_value_t = 64)]
    queue: usize,
    /// Seconds between stats lines in the log.
    #[arg(long, env = "GLEAM_STATS_INTERVAL_S", default_value_t = 10)]
    stats_interval_s: u64,
    /// Do not advertise over mDNS (peers then need --host).
    #[arg(long, env = "GLEAM_NO_MDNS")]
    no_mdns: bool,
}

fn check(args: &Args) -> Result<()> {
    let n = args.room.len();
    anyhow::ensure!((1..=gleam_proto::msg::MAX_NAME_BYTES).contains(&n), "--room must be 1 to 64 bytes, got {n}");
    anyhow::ensure!((1..=256).contains(&args.max_peers), "--max-peers must be 1 to 256, got {}", args.max_peers);
    anyhow::ensure!(
        (1..=gleam_proto::msg::MAX_BATCH_SAMPLES).contains(&args.max_batch_samples),
        "--max-batch-samples must be 1 to {}, got {}",
        gleam_proto::msg::MAX_BATCH_SAMPLES,
        args.max_batch_samples
    );
    anyhow::ensure!((1..=10_000).contains(&args.max_batches_per_s), "--max-batches-per-s must be 1 to 10000");
    anyhow::ensure!((1..=100_000).contains(&args.queue), "--queue must be 1 to 100000");
    anyhow::ensure!(args.stats_interval_s >= 1, "--stats-interval-s must be at least 1");
    if let Some(s) = &args.secret {
        anyhow::ensure!(s.len() >= 8, "--secret must be at least 8 characters");
    }
    Ok(())
}

/// Resolves on Ctrl-C or SIGTERM. The handlers are installed when this is
/// called, not when it is first polled, so a signal that arrives while the
/// host is still starting is not lost (nor does it kill the process).
fn shutdown_signal() -> Result<impl std::future::Future<Output = ()>> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let mut int = signal(SignalKind::interrupt()).context("installing the SIGINT handler")?;
        let mut term = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
        Ok(async move {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
            }
        })
    }
    #[cfg(not(unix))]
    Ok(async {
        let _ = tokio::signal::ctrl_c().await;
    })
}

/// Runs the host; an error is printed once, each cause only if not already
/// said (`gleam_proto::report`), with exit status 1.
#[tokio::main]
async fn main() -> std::result::Result<(), gleam_proto::report::Reported> {
    try_main().await.map_err(|e| gleam_proto::report::Reported::of(e.as_ref()))
}

async fn try_main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let args = Args::parse();
    check(&args)?;
    let shutdown = shutdown_signal()?;
    let st = state::load_or_create(&args.state_dir, args.secret.as_deref())
        .with_context(|| format!("state directory {}", args.state_dir.display()))?;
    let ep = endpoint(args.bind, st.cert.clone(), st.key.clone_key())?;
    let local = ep.local_addr().context("local address")?;
    let fp = fingerprint_hex(&st.fingerprint);
    println!("gleam-host {} (protocol {})", env!("CARGO_PKG_VERSION"), gleam_proto::PROTOCOL_VERSION);
    println!("  address:     {local}");
    println!("  room:        {}", args.room);
    println!("  secret:      {}", st.secret);
    println!("  fingerprint: {fp}");
    println!("  (students: gleam-peer run --room {} --secret {} --fingerprint {})", args.room, st.secret, &fp[..16]);
    if st.created {
        println!("  new certificate made in {}", args.state_dir.display());
    }
    let _ad = if args.no_mdns {
        println!("  mDNS: off (peers need --host {local})");
        None
    } else {
        let ad =
            mdns::advertise(&args.room, &fp, local.port()).context("mDNS advertisement (use --no-mdns on networks without multicast)")?;
        println!("  mDNS: advertising {} as `{}`", gleam_proto::MDNS_SERVICE, mdns::instance_name(&args.room));
        Some(ad)
    };
    let mut config = RelayConfig::new(&args.room, &st.secret);
    config.max_peers = args.max_peers;
    config.max_batch_samples = args.max_batch_samples;
    config.max_batches_per_s = args.max_batches_per_s;
    config.queue_frames = args.queue;
    let server = Server::new(ep, config, HostClock::new(), Duration::from_secs(args.stats_interval_s));
    server.run(shutdown).await;
    Ok(())
}
