//! The clock-offset estimator against a simulated pair of clocks.

use gleam_proto::clock::ClockSync;
use gleam_proto::msg::ClockPong;

#[test]
fn offset_is_recovered_within_half_the_best_round_trip() {
    // Host clock = peer clock + 7_300 ms; legs of uneven delay.
    let true_offset = 7_300i64;
    let mut s = ClockSync::new();
    let delays = [(40, 5), (3, 2), (25, 30), (2, 2), (90, 1)];
    let mut t = 1_000_000i64;
    for (up, down) in delays {
        s.handle_ping_sent(t);
        let host_ms = t + up + true_offset;
        let p = s.handle_pong(&ClockPong { peer_send_ms: t, host_ms }, t + up + down).expect("accepted");
        assert!((p.offset_ms - true_offset).abs() <= p.rtt_ms / 2 + 1);
        t += 1000;
    }
    let best = s.best().expect("has probes");
    assert_eq!(best.rtt_ms, 4, "the fastest probe is chosen");
    assert!((s.offset_ms().expect("known") - true_offset).abs() <= 2);
}

#[test]
fn negative_round_trips_and_overflow_are_rejected() {
    let mut s = ClockSync::new();
    assert!(s.handle_pong(&ClockPong { peer_send_ms: 100, host_ms: 0 }, 50).is_none());
    assert!(s.handle_pong(&ClockPong { peer_send_ms: i64::MIN, host_ms: 0 }, i64::MAX).is_none());
    assert!(s.handle_pong(&ClockPong { peer_send_ms: 0, host_ms: i64::MIN }, 10).is_none());
    assert_eq!(s.rejected(), 3);
    assert_eq!(s.offset_ms(), None);
}
