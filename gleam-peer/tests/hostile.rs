//! Misbehaving peers against the real host: hostile batches and a peer that
//! stops reading must not affect anyone else.

mod support;

use gleam_core::glam::Vec3;
use gleam_core::sampling::Sample;
use gleam_peer::net::Peer;
use gleam_proto::msg::*;
use std::time::Duration;
use support::*;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().expect("runtime")
}

#[test]
fn hostile_batches_are_rejected_without_affecting_anyone() {
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |_| {});
    let env = env();
    let fa = frame(&env, 0.0);
    let a = Peer::start(peer_config(&host, "ana", "ball")).expect("a");
    assert!(wait(Duration::from_secs(10), || a.status().connected));
    let rt = rt();
    rt.block_on(async {
        let mut eve = RawClient::join(&host, "eve", "ball").await;
        let s =
            Sample { dir: Vec3::Y, radiance: Vec3::ONE, reliability: 1.0, footprint_sr: 1e-3, timestamp_ms: 0, source: 0, clipped: false };
        let mut good = Vec::new();
        gleam_proto::codec::encode_samples(&[s; 4], &mut good).expect("encode");
        let now = a.host_now_ms();
        let batch = |source: u32, target: &str, seq: u32, capture_ms: i64, samples: Vec<u8>| {
            encode_frame(
                1,
                &Message::SampleBatch(SampleBatch {
                    source,
                    target: target.into(),
                    sequence: seq,
                    capture_ms,
                    camera_from_probe: [0.0, 0.0, 0.4],
                    samples,
                }),
            )
            .expect("encode")
        };
        let mut reserved = good.clone();
        reserved[9] = 0;
        reserved[8] = 0;
        let hostile = [
            (batch(eve.peer_id + 100, "ball", 1, now, good.clone()), "not your peer id"), // spoofed source
            (batch(eve.peer_id, "ball", 2, now - 3_600_000, good.clone()), "ago"),        // an hour old
            (batch(eve.peer_id, "ball", 3, now, good[..13].to_vec()), "multiple of 12"),  // truncated sample
            (batch(eve.peer_id, "ball", 4, now, reserved), "reserved"),
            (batch(eve.peer_id, "ball", 5, now, Vec::new()), "0 samples"),
        ];
        for (f, why) in &hostile {
            eve.send_raw(f).await;
            match read_message(&mut eve.recv).await {
                Message::BatchRejected(r) => assert!(r.reason.contains(why), "expected `{why}` in `{}`", r.reason),
                m => panic!("expected a rejection for `{why}`, got {m:?}"),
            }
        }
        // A frame with garbage fields is answered too, and the connection survives.
        let mut garbage = vec![3u8, 0, 0, 0, 1, 6, 0xFF];
        garbage[0] = 3;
        eve.send_raw(&garbage).await;
        assert!(matches!(read_message(&mut eve.recv).await, Message::BatchRejected(_)));
        // None of it reached a; a still joined and receives eve's later good batch.
        let ok = batch(eve.peer_id, "ball", 10, a.host_now_ms(), good.clone());
        eve.send_raw(&ok).await;
        let eve_id = eve.peer_id;
        let mut seen = false;
        for _ in 0..250 {
            if a.samples_per_source().get(&eve_id) == Some(&4) {
                seen = true;
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(seen, "a holds eve's good batch: {:?} {:?}", a.samples_per_source(), a.status());
        // A frame announcing more than the limit ends eve's connection, only hers.
        eve.send_raw(&u32::MAX.to_le_bytes()).await;
        let _ = tokio::time::timeout(Duration::from_secs(5), eve.conn.closed()).await.expect("eve is disconnected");
    });
    assert_eq!(host.stats.stats().totals.rejected, 6);
    assert!(a.status().connected);
    assert_eq!(a.status().batches_received, 1, "only the good batch reached a");
    assert!(wait_feeding(&[(&a, &fa)], Duration::from_secs(2), || a.status().batches_sent > 3));
}

#[test]
fn a_peer_that_stops_reading_does_not_stall_the_others() {
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |c| c.queue_frames = 8);
    let env = env();
    let (fa, fb) = (frame(&env, 0.0), frame(&env, 180.0));
    let a = Peer::start(peer_config(&host, "ana", "ball")).expect("a");
    let b = Peer::start(peer_config(&host, "bo", "ball")).expect("b");
    let rt = rt();
    // The stuck client joins, then never reads again.
    let stuck = rt.block_on(RawClient::join(&host, "stuck", "ball"));
    assert!(wait(Duration::from_secs(10), || a.status().connected && b.status().connected));
    let before = b.status().batches_received;
    // 30 Hz frames from a and b until the stuck peer's flow-control window
    // (about 1.25 MB in quinn) and then its relay queue are full.
    let stuck_id = stuck.peer_id;
    let dropped = || host.stats.peers().iter().any(|(id, _, st, _)| *id == stuck_id && st.dropped_full > 0);
    let ok = wait_feeding(&[(&a, &fa), (&b, &fb)], Duration::from_secs(30), dropped);
    assert!(ok, "the stuck peer's queue overflowed: {:?}", host.stats.peers());
    let got = b.status().batches_received - before;
    let sent = a.status().batches_sent;
    assert!(got as f64 >= 0.9 * sent as f64 - 5.0, "b received {got} of a's {sent} batches while another peer was stuck");
    let stuck_stats = host.stats.peers().into_iter().find(|(id, ..)| *id == stuck.peer_id).expect("stuck still listed");
    let (_, _, st, depth) = stuck_stats;
    assert!(depth <= 8, "the stuck peer's queue stays bounded: {depth}");
    assert!(st.dropped_full > 0, "what did not fit was dropped and counted: {st:?}");
    drop(stuck);
}

#[test]
fn a_peer_that_crashes_does_not_disturb_the_others() {
    let dir = tempfile::tempdir().expect("tempdir");
    let host = start_host(dir.path(), localhost(), |_| {});
    let env = env();
    let (fa, fb) = (frame(&env, 0.0), frame(&env, 180.0));
    let a = Peer::start(peer_config(&host, "ana", "ball")).expect("a");
    let b = Peer::start(peer_config(&host, "bo", "ball")).expect("b");
    // The crashing client runs on its own runtime; dropping the runtime kills
    // its tasks mid-connection: no bye, no close frame.
    let crash_rt = rt();
    let crashy = crash_rt.block_on(RawClient::join(&host, "crashy", "ball"));
    let crashed_id = crashy.peer_id;
    // Never dropped: dropping would close the connection politely. A crash
    // leaves it open until the host's idle timeout.
    std::mem::forget(crashy);
    assert!(wait(Duration::from_secs(10), || a.status().connected && b.status().connected));
    assert!(wait(Duration::from_secs(5), || a.status().roster.contains_key(&crashed_id)));
    drop(crash_rt);
    let before = a.status().batches_received;
    // The others keep relaying while the host waits out the crashed peer's idle timeout (10 s).
    let id_b = b.status().peer_id.expect("b");
    let ok = wait_feeding(&[(&a, &fa), (&b, &fb)], Duration::from_secs(20), || !a.status().roster.contains_key(&crashed_id));
    assert!(ok, "the host notices the crash and tells the room: {:?}", a.status().roster);
    let mid = a.status().batches_received;
    assert!(!wait_feeding(&[(&a, &fa), (&b, &fb)], Duration::from_secs(1), || false));
    let after = a.status().batches_received;
    assert!(after > before && after >= mid + 15, "a kept receiving from b: {before} -> {mid} -> {after}");
    assert!(a.samples_per_source().contains_key(&id_b));
    assert_eq!(host.stats.stats().peers, 2);
}
