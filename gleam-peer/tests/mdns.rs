//! mDNS discovery end to end, only ever inside a private network namespace.
//!
//! mdns-sd joins every multicast interface it finds, so this test must never
//! run in the machine's own namespace. With `GLEAM_NETNS_TESTS=1` (set by
//! `.ci/run`) it re-runs itself under `unshare --net` with only the
//! loopback up; otherwise it is skipped with a printed reason. Inside, it
//! refuses to run unless `lo` is the only interface.

mod support;

use gleam_peer::net::discovery::{Discovery, MdnsDiscovery};
use gleam_peer::net::trust::Trust;
use gleam_peer::net::Peer;
use std::sync::Arc;
use std::time::Duration;
use support::*;

const INNER: &str = "GLEAM_IN_PRIVATE_NETNS";

#[test]
fn mdns_discovery_end_to_end() {
    if std::env::var_os(INNER).is_some() {
        inner();
        return;
    }
    if std::env::var("GLEAM_NETNS_TESTS").as_deref() != Ok("1") {
        println!("skipped: mDNS runs only inside a private network namespace; set GLEAM_NETNS_TESTS=1 (as .ci/run does) to run it under `unshare --net`");
        return;
    }
    let exe = std::env::current_exe().expect("test binary path");
    let out = std::process::Command::new("unshare")
        .args([
            "--net",
            "--",
            "sh",
            "-c",
            "ip link set lo up && ip link set lo multicast on && exec \"$0\" mdns_discovery_end_to_end --exact --nocapture",
        ])
        .arg(&exe)
        .env(INNER, "1")
        .output()
        .expect("unshare runs (util-linux; needs CAP_SYS_ADMIN or user namespaces)");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    println!("{text}");
    assert!(out.status.success(), "the test inside the namespace failed: {text}");
    assert!(text.contains("1 passed"), "the inner test ran: {text}");
}

fn interfaces() -> Vec<String> {
    // /proc/net/dev is per network namespace (unlike /sys/class/net without a remount).
    let dev = std::fs::read_to_string("/proc/net/dev").expect("/proc/net/dev");
    dev.lines().skip(2).filter_map(|l| l.split(':').next()).map(|s| s.trim().to_string()).collect()
}

fn inner() {
    let ifs = interfaces();
    assert_eq!(ifs, vec!["lo".to_string()], "refusing to run mDNS: this namespace has interfaces other than lo");
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |_| {});
    let _ad = gleam_host::mdns::advertise(ROOM, &host.fingerprint, host.addr.port()).expect("advertise");
    let t0 = std::time::Instant::now();
    let found = MdnsDiscovery.discover(ROOM, Duration::from_secs(10)).expect("browse");
    println!("mDNS resolved {:?} in {:.2} s", found, t0.elapsed().as_secs_f64());
    let c = found.iter().find(|c| c.addr.port() == host.addr.port()).expect("the host is found by room name");
    assert_eq!(c.advertised_fingerprint.as_deref(), Some(host.fingerprint.as_str()));
    assert!(MdnsDiscovery.discover("another-room", Duration::from_millis(1500)).expect("browse").is_empty(), "rooms are told apart");
    // A peer that knows only the room and secret: finds the host, trusts it
    // on first use (after the host proves the secret), remembers it.
    let kh = dir.path().join("known_hosts");
    let mut cfg = peer_config(&host, "ana", "ball");
    cfg.discovery = Arc::new(MdnsDiscovery);
    cfg.discovery_timeout = Duration::from_secs(5);
    cfg.trust = Trust::KnownHosts(kh.clone());
    let p = Peer::start(cfg).expect("peer");
    assert!(wait(Duration::from_secs(20), || p.status().connected), "joined via mDNS: {:?}", p.status());
    let remembered = std::fs::read_to_string(&kh).expect("known_hosts written");
    assert_eq!(remembered.trim(), format!("{ROOM} {}", host.fingerprint));
}
