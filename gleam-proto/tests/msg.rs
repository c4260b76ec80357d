//! Frames: round trips of every message, version and direction checks,
//! limits, and arbitrary or corrupted bytes (never a panic).

use gleam_proto::msg::*;
use proptest::prelude::*;

fn batch(n: usize) -> SampleBatch {
    SampleBatch {
        source: 4,
        target: "ball".into(),
        sequence: 9,
        capture_ms: -5,
        camera_from_probe: [0.1, 0.2, -0.4],
        samples: vec![1u8; n * 12],
    }
}

fn all_messages() -> Vec<Message> {
    let entry = RosterEntry { peer_id: 2, peer_name: "ana".into(), targets: vec!["ball".into()] };
    vec![
        Message::Hello(Hello {
            version: 1,
            room: "r101".into(),
            peer_name: "ana".into(),
            targets: vec!["ball".into()],
            max_age_ms: 200,
            proof: [7; 32],
        }),
        Message::Welcome(Welcome {
            peer_id: 3,
            room: "r101".into(),
            host_time_ms: 1_700_000_000_000,
            max_batch_samples: 8192,
            max_batches_per_s: 60,
            roster: vec![entry.clone()],
            proof: [9; 32],
        }),
        Message::Reject(Reject { code: Code::BadSecret, reason: "wrong secret".into() }),
        Message::ClockPing(ClockPing { peer_send_ms: i64::MIN }),
        Message::ClockPong(ClockPong { peer_send_ms: i64::MAX, host_ms: 0 }),
        Message::SampleBatch(batch(3)),
        Message::BatchRejected(BatchRejected { sequence: u32::MAX, code: Code::InvalidBatch, reason: "bad".into() }),
        Message::Roster(Roster { joined: vec![entry], left: vec![5, 6] }),
        Message::Bye(Bye { code: Code::Shutdown, reason: "host stopping".into() }),
    ]
}

fn sender_of(m: &Message) -> Sender {
    match m {
        Message::Hello(_) | Message::ClockPing(_) => Sender::Peer,
        _ => Sender::Host,
    }
}

#[test]
fn every_message_round_trips_and_says_its_kind() {
    for m in all_messages() {
        let f = encode_frame(1, &m).expect("encodes");
        assert_eq!(u32::from_le_bytes([f[0], f[1], f[2], f[3]]) as usize, f.len() - 4);
        assert_eq!((f[4], f[5]), (1, m.kind()));
        assert_eq!(decode_frame(&f, 1, sender_of(&m)).expect("decodes"), m);
    }
}

#[test]
fn the_layout_of_a_hello_is_the_documented_one() {
    // docs/protocol.md: version u16 varint, room, peer_name (varint length +
    // UTF-8), targets (varint count, then strings), max_age_ms u32 varint,
    // proof 32 raw bytes. Written by hand here, independently of serde.
    let m = Message::Hello(Hello {
        version: 1,
        room: "r".into(),
        peer_name: "ab".into(),
        targets: vec!["t".into()],
        max_age_ms: 300,
        proof: [0xAA; 32],
    });
    let mut want = vec![0u8, 0, 0, 0, 1, 1, 1, 1, b'r', 2, b'a', b'b', 1, 1, b't', 0xAC, 0x02];
    want.extend_from_slice(&[0xAA; 32]);
    let len = (want.len() - 4) as u32;
    want[..4].copy_from_slice(&len.to_le_bytes());
    assert_eq!(encode_frame(1, &m).expect("encodes"), want);
}

#[test]
fn the_layout_of_a_sample_batch_is_the_documented_one() {
    // source u32 varint, target string, sequence u32 varint, capture_ms i64
    // zigzag varint, camera_from_probe 3 x f32 little-endian, samples varint
    // length + raw bytes.
    let m = Message::SampleBatch(SampleBatch {
        source: 300,
        target: "b".into(),
        sequence: 1,
        capture_ms: -2,
        camera_from_probe: [1.0, 0.0, -0.5],
        samples: vec![9; 12],
    });
    let mut want = vec![0u8, 0, 0, 0, 1, 6, 0xAC, 0x02, 1, b'b', 1, 3];
    for v in [1.0f32, 0.0, -0.5] {
        want.extend_from_slice(&v.to_le_bytes());
    }
    want.push(12);
    want.extend_from_slice(&[9; 12]);
    let len = (want.len() - 4) as u32;
    want[..4].copy_from_slice(&len.to_le_bytes());
    assert_eq!(encode_frame(1, &m).expect("encodes"), want);
}

#[test]
fn kinds_are_checked_against_version_and_sender() {
    let hello = encode_frame(1, &all_messages()[0]).expect("encodes");
    // From the wrong side.
    let e = decode_frame(&hello, 1, Sender::Host).expect_err("a host does not send hello");
    assert!(matches!(e, DecodeError::Kind { kind: 1, .. }), "{e}");
    assert!(e.to_string().contains("hello"), "{e}");
    // Another version.
    let e = decode_frame(&hello, 2, Sender::Peer).expect_err("version 2 is not spoken");
    assert!(matches!(e, DecodeError::Version { got: 1, expected: 2 }), "{e}");
    // Unknown kind.
    let mut unknown = hello.clone();
    unknown[5] = 200;
    assert!(matches!(decode_frame(&unknown, 1, Sender::Peer), Err(DecodeError::Kind { kind: 200, .. })));
    // Trailing bytes.
    let mut long = hello.clone();
    long.push(0);
    let n = (long.len() - 4) as u32;
    long[..4].copy_from_slice(&n.to_le_bytes());
    assert!(matches!(decode_frame(&long, 1, Sender::Peer), Err(DecodeError::Trailing { extra: 1, .. })));
}

#[test]
fn limits_are_enforced_both_ways() {
    let mut h = match &all_messages()[0] {
        Message::Hello(h) => h.clone(),
        _ => unreachable!(),
    };
    h.peer_name = "x".repeat(MAX_NAME_BYTES + 1);
    let e = encode_frame(1, &Message::Hello(h.clone())).expect_err("too long a name");
    assert!(e.to_string().contains("peer_name"), "{e}");
    h.peer_name = "ok".into();
    h.targets = vec!["t".into(); MAX_TARGETS + 1];
    assert!(encode_frame(1, &Message::Hello(h)).is_err());
    assert!(encode_frame(1, &Message::SampleBatch(batch(MAX_BATCH_SAMPLES + 1))).is_err());
    // A length prefix beyond the limit is refused before anything is read.
    assert!(matches!(frame_len(((MAX_FRAME_BYTES + 1) as u32).to_le_bytes()), Err(DecodeError::TooLarge { .. })));
    assert!(matches!(frame_len(u32::MAX.to_le_bytes()), Err(DecodeError::TooLarge { .. })));
    // A decoded name over the limit (built by hand) is refused on decode.
    let long = "y".repeat(MAX_NAME_BYTES + 1);
    let mut body = vec![1u8, 1, 1, 1, b'r', long.len() as u8];
    body.extend_from_slice(long.as_bytes());
    body.extend_from_slice(&[1, 1, b't', 1]);
    body.extend_from_slice(&[0; 32]);
    let e = decode_body(&body, 1, Sender::Peer).expect_err("name over the limit");
    assert!(matches!(e, DecodeError::Limit { .. }), "{e}");
}

#[test]
fn a_huge_claimed_count_does_not_allocate_it() {
    // A roster claiming 2^32 entries in a tiny frame fails fast.
    let body = vec![1u8, 8, 0xFF, 0xFF, 0xFF, 0xFF, 0x0F];
    assert!(decode_body(&body, 1, Sender::Host).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn batches_round_trip(source in any::<u32>(), seq in any::<u32>(), t in any::<i64>(), n in 0usize..50,
                          target in "[a-z0-9-]{0,64}", pos in proptest::array::uniform3(-10f32..10.0)) {
        let b = SampleBatch { source, target, sequence: seq, capture_ms: t, camera_from_probe: pos, samples: vec![3; n * 12] };
        let f = encode_frame(1, &Message::SampleBatch(b.clone())).expect("encodes");
        prop_assert_eq!(decode_frame(&f, 1, Sender::Peer).expect("decodes"), Message::SampleBatch(b));
    }

    #[test]
    fn arbitrary_bodies_never_panic(body in proptest::collection::vec(any::<u8>(), 0..300)) {
        for sender in [Sender::Peer, Sender::Host] {
            let _ = decode_body(&body, 1, sender);
        }
    }

    #[test]
    fn corrupted_frames_never_panic(which in 0usize..9, flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6), cut in any::<usize>()) {
        let m = &all_messages()[which];
        let mut f = encode_frame(1, m).expect("encodes");
        for (at, v) in flips {
            let i = at % f.len();
            f[i] ^= v;
        }
        let cut = cut % (f.len() + 1);
        for sender in [Sender::Peer, Sender::Host] {
            let _ = decode_frame(&f, 1, sender);
            let _ = decode_frame(&f[..cut], 1, sender);
            if f.len() > 4 {
                let _ = decode_body(&f[4..], 1, sender);
            }
        }
    }
}
