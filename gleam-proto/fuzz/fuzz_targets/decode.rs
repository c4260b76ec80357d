//! Fuzzes the decoders: any bytes, from either side, must decode or fail
//! with an error, never panic, and never allocate beyond the stated limits.
//! Run: `cargo +nightly fuzz run decode` in `gleam-proto/fuzz`.

#![no_main]

use gleam_proto::codec::decode_samples;
use gleam_proto::msg::{decode_body, decode_frame, Message, Sender};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    for sender in [Sender::Peer, Sender::Host] {
        let _ = decode_frame(data, 1, sender);
        if let Ok(Message::SampleBatch(b)) = decode_body(data, 1, sender) {
            let _ = decode_samples(&b.samples, b.capture_ms, b.source);
        }
    }
    let _ = decode_samples(data, 0, 0);
});
