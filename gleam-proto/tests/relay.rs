//! The relay state machine, driven by hand: joins, routing, validation,
//! bounded queues, staleness, rate limits, departures and shutdown.

use gleam_core::glam::Vec3;
use gleam_core::sampling::Sample;
use gleam_proto::auth::{peer_proof, verify_host_proof};
use gleam_proto::msg::*;
use gleam_proto::relay::*;

const SECRET: &str = "tulip-orbit-42";
const ROOM: &str = "r101";

fn exporter(conn: ConnId) -> [u8; 32] {
    [conn as u8; 32]
}

fn hello(conn: ConnId, name: &str, targets: &[&str], secret: &str) -> Vec<u8> {
    let m = Message::Hello(Hello {
        version: 1,
        room: ROOM.into(),
        peer_name: name.into(),
        targets: targets.iter().map(|s| s.to_string()).collect(),
        max_age_ms: 1000,
        proof: peer_proof(secret, &exporter(conn), ROOM, name),
    });
    encode_frame(1, &m).expect("encodes")[4..].to_vec()
}

fn samples(n: usize) -> Vec<u8> {
    let s = Sample { dir: Vec3::Y, radiance: Vec3::ONE, reliability: 1.0, footprint_sr: 1e-3, timestamp_ms: 0, source: 0, clipped: false };
    let mut out = Vec::new();
    gleam_proto::codec::encode_samples(&vec![s; n], &mut out).expect("valid");
    out
}

fn batch_body(source: u32, target: &str, sequence: u32, capture_ms: i64, n: usize) -> Vec<u8> {
    let b = SampleBatch { source, target: target.into(), sequence, capture_ms, camera_from_probe: [0.0, 0.0, 0.5], samples: samples(n) };
    encode_frame(1, &Message::SampleBatch(b)).expect("encodes")[4..].to_vec()
}

/// Every message queued for `conn`, decoded; `Close` ends the list.
fn drain(relay: &mut Relay, conn: ConnId, now: i64) -> (Vec<Message>, Option<Code>) {
    let mut out = Vec::new();
    for _ in 0..10_000 {
        match relay.poll_transmit(conn, now) {
            Some(Transmit::Frame(f)) => out.push(decode_frame(&f, 1, Sender::Host).expect("host frames decode")),
            Some(Transmit::Close { code, .. }) => return (out, Some(code)),
            None => return (out, None),
        }
    }
    panic!("poll_transmit did not run dry");
}

/// Joins `conn` and returns its peer id.
fn join(relay: &mut Relay, conn: ConnId, name: &str, targets: &[&str], now: i64) -> u32 {
    relay.handle_connect(conn, exporter(conn), now);
    relay.handle_frame(conn, &hello(conn, name, targets, SECRET), now);
    let (msgs, close) = drain(relay, conn, now);
    assert_eq!(close, None, "{name} should join: {msgs:?}");
    match &msgs[0] {
        Message::Welcome(w) => {
            assert!(verify_host_proof(SECRET, &exporter(conn), ROOM, &w.proof), "host proof verifies");
            w.peer_id
        }
        m => panic!("expected welcome, got {m:?}"),
    }
}

fn batches(msgs: &[Message]) -> Vec<&SampleBatch> {
    msgs.iter().filter_map(|m| if let Message::SampleBatch(b) = m { Some(b) } else { None }).collect()
}

#[test]
fn batches_go_to_peers_of_the_same_target_only() {
    let mut r = Relay::new(RelayConfig::new(ROOM, SECRET));
    let a = join(&mut r, 1, "a", &["ball"], 0);
    let _b = join(&mut r, 2, "b", &["ball"], 0);
    let _c = join(&mut r, 3, "c", &["other"], 0);
    for conn in 1..=3 {
        drain(&mut r, conn, 0);
    }
    r.handle_frame(1, &batch_body(a, "ball", 1, 10, 5), 10);
    let (to_b, _) = drain(&mut r, 2, 11);
    let (to_c, _) = drain(&mut r, 3, 11);
    let (to_a, _) = drain(&mut r, 1, 11);
    assert_eq!(batches(&to_b).len(), 1);
    assert_eq!(batches(&to_b)[0].source, a);
    assert_eq!(batches(&to_b)[0].sample_count(), 5);
    assert!(batches(&to_c).is_empty(), "never across targets");
    assert!(batches(&to_a).is_empty(), "never back to the sender");
    let s = r.stats();
    assert_eq!((s.peers, s.totals.batches_in, s.totals.batches_out), (3, 1, 1));
}

#[test]
fn wrong_secret_room_and_replayed_proof_are_refused() {
    let mut r = Relay::new(RelayConfig::new(ROOM, SECRET));
    r.handle_connect(1, exporter(1), 0);
    r.handle_frame(1, &hello(1, "eve", &["ball"], "guess"), 0);
    let (msgs, close) = drain(&mut r, 1, 0);
    assert!(matches!(&msgs[0], Message::Reject(x) if x.code == Code::BadSecret && x.reason.contains("secret")), "{msgs:?}");
    assert_eq!(close, Some(Code::BadSecret));

    // A hello recorded on connection 2 replayed on connection 3: the proof is
    // bound to connection 2's exporter and fails.
    let recorded = hello(2, "ana", &["ball"], SECRET);
    r.handle_connect(3, exporter(3), 0);
    r.handle_frame(3, &recorded, 0);
    let (msgs, _) = drain(&mut r, 3, 0);
    assert!(matches!(&msgs[0], Message::Reject(x) if x.code == Code::BadSecret), "{msgs:?}");

    // Wrong room.
    let m = Message::Hello(Hello {
        version: 1,
        room: "r102".into(),
        peer_name: "bo".into(),
        targets: vec!["ball".into()],
        max_age_ms: 100,
        proof: peer_proof(SECRET, &exporter(4), "r102", "bo"),
    });
    r.handle_connect(4, exporter(4), 0);
    r.handle_frame(4, &encode_frame(1, &m).expect("encodes")[4..], 0);
    let (msgs, _) = drain(&mut r, 4, 0);
    assert!(matches!(&msgs[0], Message::Reject(x) if x.code == Code::WrongRoom && x.reason.contains("r101")), "{msgs:?}");
    assert_eq!(r.stats().joins_refused, 3);
    assert_eq!(r.stats().peers, 0);
}

#[test]
fn samples_before_joining_are_a_protocol_violation() {
    let mut r = Relay::new(RelayConfig::new(ROOM, SECRET));
    r.handle_connect(1, exporter(1), 0);
    r.handle_frame(1, &batch_body(1, "ball", 1, 0, 1), 0);
    let (msgs, close) = drain(&mut r, 1, 0);
    assert_eq!(close, Some(Code::ProtocolViolation));
    assert!(matches!(&msgs[0], Message::Bye(b) if b.reason.contains("before hello")), "{msgs:?}");
}

#[test]
fn bad_batches_are_rejected_counted_reported_and_not_forwarded() {
    let mut r = Relay::new(RelayConfig::new(ROOM, SECRET));
    let a = join(&mut r, 1, "a", &["ball"], 0);
    join(&mut r, 2, "b", &["ball"], 0);
    drain(&mut r, 1, 0);
    drain(&mut r, 2, 0);
    let mut corrupt = samples(2);
    corrupt[8] = 0;
    corrupt[9] = 0; // reserved reliability code
    let bad_samples = {
        let b = SampleBatch { source: a, target: "ball".into(), sequence: 7, capture_ms: 0, camera_from_probe: [0.0; 3], samples: corrupt };
        encode_frame(1, &Message::SampleBatch(b)).expect("encodes")[4..].to_vec()
    };
    let nan_pos = {
        let b = SampleBatch {
            source: a,
            target: "ball".into(),
            sequence: 8,
            capture_ms: 0,
            camera_from_probe: [f32::NAN, 0.0, 0.0],
            samples: samples(1),
        };
        encode_frame(1, &Message::SampleBatch(b)).expect("encodes")[4..].to_vec()
    };
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (batch_body(a + 1, "ball", 1, 0, 1), "not your peer id"),
        (batch_body(a, "other", 2, 0, 1), "not one you declared"),
        (batch_body(a, "ball", 3, 0, 0), "0 samples"),
        (batch_body(a, "ball", 4, 0, 9000), "9000 samples"),
        (batch_body(a, "ball", 5, -20_000, 1), "ago"),
        (batch_body(a, "ball", 6, 60_000, 1), "future"),
        (bad_samples, "reserved"),
        (nan_pos, "camera position"),
        (vec![1, 6, 0xFF], "malformed"),
    ];
    for (body, why) in &cases {
        r.handle_frame(1, body, 0);
        let (msgs, close) = drain(&mut r, 1, 0);
        assert_eq!(close, None, "a bad batch does not end the connection");
        match msgs.as_slice() {
            [Message::BatchRejected(x)] => assert!(x.reason.contains(why), "expected `{why}` in `{}`", x.reason),
            m => panic!("expected one rejection for `{why}`, got {m:?}"),
        }
    }
    let (to_b, _) = drain(&mut r, 2, 0);
    assert!(batches(&to_b).is_empty(), "no bad batch reaches another peer");
    assert_eq!(r.stats().totals.rejected, cases.len() as u64);
    // A good one after all that still goes through; then its replay is refused.
    r.handle_frame(1, &batch_body(a, "ball", 100, 0, 3), 0);
    assert_eq!(batches(&drain(&mut r, 2, 0).0).len(), 1);
    r.handle_frame(1, &batch_body(a, "ball", 100, 0, 3), 0);
    let (msgs, _) = drain(&mut r, 1, 0);
    assert!(matches!(&msgs[0], Message::BatchRejected(x) if x.reason.contains("replayed")), "{msgs:?}");
}

#[test]
fn a_slow_peer_drops_its_oldest_and_never_stalls_the_others() {
    let mut cfg = RelayConfig::new(ROOM, SECRET);
    cfg.queue_frames = 8;
    cfg.max_batches_per_s = 1000;
    let mut r = Relay::new(cfg);
    let a = join(&mut r, 1, "a", &["ball"], 0);
    join(&mut r, 2, "slow", &["ball"], 0);
    join(&mut r, 3, "fast", &["ball"], 0);
    for c in 1..=3 {
        drain(&mut r, c, 0);
    }
    let mut fast_got = 0;
    for seq in 1..=100u32 {
        let now = seq as i64;
        r.handle_frame(1, &batch_body(a, "ball", seq, now, 2), now);
        fast_got += batches(&drain(&mut r, 3, now).0).len(); // "fast" reads everything
    }
    assert_eq!(fast_got, 100, "the fast peer got every batch");
    let (_, st, depth) = r.peer_stats(2).expect("slow is connected");
    assert_eq!(depth, 8, "the slow peer's queue is bounded");
    assert_eq!(st.dropped_full, 92);
    let (msgs, _) = drain(&mut r, 2, 100);
    let seqs: Vec<u32> = batches(&msgs).iter().map(|b| b.sequence).collect();
    assert_eq!(seqs, (93..=100).collect::<Vec<_>>(), "the newest are kept");
}

#[test]
fn stale_batches_are_dropped_at_send_time_and_counted() {
    let mut r = Relay::new(RelayConfig::new(ROOM, SECRET));
    let a = join(&mut r, 1, "a", &["ball"], 0);
    join(&mut r, 2, "b", &["ball"], 0); // max_age 1000 ms
    drain(&mut r, 2, 0);
    r.handle_frame(1, &batch_body(a, "ball", 1, 0, 1), 0);
    let (msgs, _) = drain(&mut r, 2, 1500);
    assert!(batches(&msgs).is_empty());
    assert_eq!(r.peer_stats(2).expect("connected").1.dropped_stale, 1);
}

#[test]
fn rate_limit_rejects_and_counts() {
    let mut cfg = RelayConfig::new(ROOM, SECRET);
    cfg.max_batches_per_s = 10;
    let mut r = Relay::new(cfg);
    let a = join(&mut r, 1, "a", &["ball"], 0);
    drain(&mut r, 1, 0);
    for seq in 1..=30 {
        r.handle_frame(1, &batch_body(a, "ball", seq, 0, 1), 0);
    }
    let (msgs, _) = drain(&mut r, 1, 0);
    let limited = msgs.iter().filter(|m| matches!(m, Message::BatchRejected(x) if x.code == Code::RateLimited)).count();
    assert_eq!(limited, 20);
    assert_eq!(r.stats().totals.batches_in, 10);
    // A second later the bucket is full again.
    r.handle_frame(1, &batch_body(a, "ball", 31, 1000, 1), 1000);
    assert_eq!(r.stats().totals.batches_in, 11);
}

#[test]
fn roster_follows_joins_and_departures_and_shutdown_says_bye() {
    let mut r = Relay::new(RelayConfig::new(ROOM, SECRET));
    let a = join(&mut r, 1, "a", &["ball"], 0);
    let b = join(&mut r, 2, "b", &["ball"], 0);
    let (msgs, _) = drain(&mut r, 1, 0);
    assert!(matches!(&msgs[0], Message::Roster(x) if x.joined[0].peer_id == b), "{msgs:?}");
    r.handle_disconnect(2, "lost");
    let (msgs, _) = drain(&mut r, 1, 0);
    assert!(matches!(&msgs[0], Message::Roster(x) if x.left == vec![b]), "{msgs:?}");
    let mut events = Vec::new();
    while let Some(e) = r.poll_event() {
        events.push(e);
    }
    assert!(events.iter().any(|e| matches!(e, RelayEvent::Left { peer_id, .. } if *peer_id == b)));
    r.begin_shutdown();
    let (msgs, close) = drain(&mut r, 1, 0);
    assert!(matches!(&msgs[0], Message::Bye(x) if x.code == Code::Shutdown));
    assert_eq!(close, Some(Code::Shutdown));
    // Nobody joins a host that is going away.
    r.handle_connect(5, exporter(5), 0);
    let (_, close) = drain(&mut r, 5, 0);
    assert_eq!(close, Some(Code::Shutdown));
    let _ = a;
}

#[test]
fn silent_connections_time_out_and_the_room_has_a_size() {
    let mut cfg = RelayConfig::new(ROOM, SECRET);
    cfg.max_peers = 2;
    let mut r = Relay::new(cfg);
    r.handle_connect(9, exporter(9), 0);
    assert_eq!(r.poll_timeout(), Some(10_001));
    r.handle_timeout(10_001);
    let (_, close) = drain(&mut r, 9, 10_001);
    assert_eq!(close, Some(Code::ProtocolViolation));
    join(&mut r, 1, "a", &["ball"], 0);
    join(&mut r, 2, "b", &["ball"], 0);
    r.handle_connect(3, exporter(3), 0);
    r.handle_frame(3, &hello(3, "c", &["ball"], SECRET), 0);
    let (msgs, _) = drain(&mut r, 3, 0);
    assert!(matches!(&msgs[0], Message::Reject(x) if x.code == Code::RoomFull), "{msgs:?}");
}

#[test]
fn clock_pings_are_answered_with_host_time() {
    let mut r = Relay::new(RelayConfig::new(ROOM, SECRET));
    join(&mut r, 1, "a", &["ball"], 0);
    drain(&mut r, 1, 0);
    r.handle_frame(1, &encode_frame(1, &Message::ClockPing(ClockPing { peer_send_ms: 123 })).expect("encodes")[4..], 5000);
    let (msgs, _) = drain(&mut r, 1, 5000);
    assert_eq!(msgs, vec![Message::ClockPong(ClockPong { peer_send_ms: 123, host_ms: 5000 })]);
}
