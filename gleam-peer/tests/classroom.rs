//! A host and peers in one process on 127.0.0.1 with static discovery.

mod support;

use gleam_peer::net::{Peer, SELF_SOURCE};
use std::time::Duration;
use support::*;

#[test]
fn batches_relay_within_a_target_and_never_across() {
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |_| {});
    let env = env();
    let (fa, fb, fc) = (frame(&env, 0.0), frame(&env, 120.0), frame(&env, 240.0));
    let a = Peer::start(peer_config(&host, "ana", "ball")).expect("start a");
    let b = Peer::start(peer_config(&host, "bo", "ball")).expect("start b");
    let c = Peer::start(peer_config(&host, "cy", "other-ball")).expect("start c");
    assert!(wait(Duration::from_secs(10), || [&a, &b, &c].iter().all(|p| p.status().connected)), "all join: {:?}", a.status());
    let id_a = a.status().peer_id.expect("a has an id");
    let id_b = b.status().peer_id.expect("b has an id");
    let ok = wait_feeding(&[(&a, &fa), (&b, &fb), (&c, &fc)], Duration::from_secs(10), || {
        a.samples_per_source().contains_key(&id_b) && b.samples_per_source().contains_key(&id_a)
    });
    assert!(ok, "a and b see each other's samples: a {:?} b {:?}", a.samples_per_source(), b.samples_per_source());
    // c observes another target: it receives nothing from a or b, and they nothing from c.
    let cs = c.samples_per_source();
    assert_eq!(cs.keys().copied().collect::<Vec<_>>(), vec![SELF_SOURCE], "c holds only its own samples: {cs:?}");
    let id_c = c.status().peer_id.expect("c has an id");
    assert!(!a.samples_per_source().contains_key(&id_c));
    // The composed estimate of a uses b's samples.
    assert!(wait(Duration::from_secs(5), || a.latest().is_some_and(|e| e.per_source().contains_key(&id_b))));
    // Roster: a knows b and c by name.
    let roster = a.status().roster;
    assert_eq!(roster.get(&id_b).map(String::as_str), Some("bo"), "{roster:?}");
    let hs = host.stats.stats();
    assert_eq!(hs.peers, 3);
    assert!(hs.totals.batches_in > 0 && hs.totals.batches_out > 0);
    assert_eq!(hs.totals.rejected, 0, "no valid batch was rejected");

    // b leaves abruptly (dropped); a and c carry on, and a late joiner d gets a's samples.
    drop(b);
    let d = Peer::start(peer_config(&host, "di", "ball")).expect("start d");
    let ok = wait_feeding(&[(&a, &fa), (&c, &fc)], Duration::from_secs(10), || d.samples_per_source().contains_key(&id_a));
    assert!(ok, "late joiner d receives a's current samples: {:?}", d.status());
    assert!(wait(Duration::from_secs(5), || !a.status().roster.contains_key(&id_b)), "a learns that b left");
    assert!(a.status().connected && c.status().connected);
}

#[test]
fn peers_reconnect_after_a_host_restart() {
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |_| {});
    let addr = host.addr;
    let env = env();
    let (fa, fb) = (frame(&env, 0.0), frame(&env, 180.0));
    let a = Peer::start(peer_config(&host, "ana", "ball")).expect("a");
    let b = Peer::start(peer_config(&host, "bo", "ball")).expect("b");
    assert!(wait(Duration::from_secs(10), || a.status().connected && b.status().connected));
    host.stop();
    assert!(wait(Duration::from_secs(10), || !a.status().connected), "a notices the host is gone");
    // Without a host, a keeps composing from its own samples.
    assert!(wait_feeding(&[(&a, &fa)], Duration::from_secs(5), || a.latest().is_some_and(|e| e.samples_used() > 0)));
    // Same port, same state directory: same fingerprint, so the pins hold.
    let host = start_host(dir.path(), addr, |_| {});
    assert!(
        wait_feeding(&[(&a, &fa), (&b, &fb)], Duration::from_secs(15), || a.status().sessions >= 2 && b.status().sessions >= 2),
        "both reconnect by themselves: {:?}",
        a.status()
    );
    let id_b = b.status().peer_id.expect("b joined again");
    assert!(wait_feeding(&[(&a, &fa), (&b, &fb)], Duration::from_secs(10), || a.samples_per_source().contains_key(&id_b)));
    drop(host);
}

#[test]
fn wrong_secret_and_wrong_fingerprint_are_refused_clearly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |_| {});
    let mut bad_secret = peer_config(&host, "eve", "ball");
    bad_secret.secret = "not-the-secret".into();
    let e = Peer::start(bad_secret).expect("starts");
    assert!(wait(Duration::from_secs(10), || e.status().fatal.is_some()), "{:?}", e.status());
    let why = e.status().fatal.expect("fatal");
    assert!(why.contains("wrong room secret"), "{why}");
    assert!(!e.status().connected);

    let mut bad_pin = peer_config(&host, "mallory", "ball");
    bad_pin.trust = gleam_peer::net::trust::Trust::Pinned(gleam_proto::auth::FingerprintPin::parse("00112233445566778899").expect("pin"));
    let m = Peer::start(bad_pin).expect("starts");
    assert!(wait(Duration::from_secs(10), || m.status().fatal.is_some()), "{:?}", m.status());
    let why = m.status().fatal.expect("fatal");
    assert!(why.contains("does not match") && why.contains(&host.fingerprint), "{why}");
    assert_eq!(host.stats.stats().peers, 0, "neither joined");
}

#[test]
fn peers_with_skewed_clocks_age_samples_consistently() {
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |_| {});
    let env = env();
    let (fa, fb) = (frame(&env, 30.0), frame(&env, 210.0));
    let mut ca = peer_config(&host, "ahead", "ball");
    ca.device_clock_offset_ms = 7_000;
    let mut cb = peer_config(&host, "behind", "ball");
    cb.device_clock_offset_ms = -4_000;
    let a = Peer::start(ca).expect("a");
    let b = Peer::start(cb).expect("b");
    assert!(wait(Duration::from_secs(10), || a.status().clock_rtt_ms.is_some() && b.status().clock_rtt_ms.is_some()));
    let (oa, ob) = (a.status().clock_offset_ms, b.status().clock_offset_ms);
    // The round trips of the first clock estimates: each offset is off by at
    // most half its probe's round trip, and later estimates only take a
    // shorter probe.
    let rtt = |p: &Peer| p.status().clock_rtt_ms.unwrap_or(0) as f32;
    let (ra, rb) = (rtt(&a), rtt(&b));
    assert!((oa + 7_000).abs() <= 50, "a learns it is 7 s ahead: offset {oa}");
    assert!((ob - 4_000).abs() <= 50, "b learns it is 4 s behind: offset {ob}");
    let (id_a, id_b) = (a.status().peer_id.expect("a"), b.status().peer_id.expect("b"));
    assert!(wait_feeding(&[(&a, &fa), (&b, &fb)], Duration::from_secs(10), || {
        a.samples_per_source().contains_key(&id_b) && b.samples_per_source().contains_key(&id_a)
    }));
    // With 11 s between the device clocks and a 1.5 s age limit, any
    // inconsistency would make every relayed batch stale or from the future.
    assert_eq!(a.status().batches_stale_on_arrival + b.status().batches_stale_on_arrival, 0);
    // Arrival minus capture time, both in host-clock estimates: a few ms,
    // never seconds; negative only within the sync error: half of each
    // side's round trip, and the 1 ms resolution of each side's timestamps.
    // (Under load a first round trip can take 20 ms: CI measured -10 ms
    // once, when a fixed bound of -5 ms was here.)
    let floor = -((ra + rb) / 2.0 + 2.0);
    for p in [&a, &b] {
        let lat = p.latencies_ms();
        assert!(
            !lat.is_empty() && lat.iter().all(|l| (floor..1000.0).contains(l)),
            "relay latencies in the host clock: {lat:?} (round trips {ra} and {rb} ms, floor {floor} ms)"
        );
    }
}

#[test]
fn composing_on_arrival_does_not_wait_for_the_update_interval() {
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |_| {});
    let env = env();
    let (fa, fb) = (frame(&env, 0.0), frame(&env, 180.0));
    // An update interval of a minute: only arrival can trigger a composition
    // within this test's waits (the first tick, at start, finds no samples).
    let mut ca = peer_config(&host, "ana", "ball");
    ca.policy.update_interval_ms = 60_000;
    let mut cb = peer_config(&host, "bo", "ball");
    cb.policy.update_interval_ms = 60_000;
    cb.compose_on_arrival = Some(Duration::from_millis(5));
    let a = Peer::start(ca).expect("a");
    let b = Peer::start(cb).expect("b");
    assert!(wait(Duration::from_secs(10), || a.status().connected && b.status().connected));
    let id_a = a.status().peer_id.expect("a has an id");
    // b composes as a's batches arrive: its estimates include a's samples and
    // keep coming, one per arrival or so.
    let ok = wait_feeding(&[(&a, &fa), (&b, &fb)], Duration::from_secs(10), || {
        b.latest().is_some_and(|e| e.per_source().contains_key(&id_a) && e.number >= 5)
    });
    assert!(ok, "b composed on arrival: {:?}", b.status());
    assert!(!b.e2e_latencies_ms().is_empty(), "b measured end-to-end latencies");
    // a waits for its tick: after the same frames it has published nothing.
    assert!(a.latest().is_none(), "a composes only at its 60 s interval: {} estimates", a.status().estimates);
}
