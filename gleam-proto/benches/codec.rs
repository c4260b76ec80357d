//! Encode and decode time of one sample batch (4000 samples, the SV list),
//! beside a baseline in the same run: copying the same samples as raw f32
//! fields (28 bytes a sample, no quantisation).

#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use gleam_core::glam::Vec3;
use gleam_core::sampling::Sample;
use gleam_proto::codec::{decode_samples, encode_samples, SAMPLE_BYTES};
use gleam_proto::msg::{decode_frame, encode_frame, Message, SampleBatch, Sender};
use std::hint::black_box;

fn batch(n: usize) -> Vec<Sample> {
    gleam_core::geom::fibonacci_sphere(n)
        .into_iter()
        .enumerate()
        .map(|(i, d)| Sample {
            dir: d,
            radiance: Vec3::new(0.1 + i as f32 * 1e-3, 2.0, 300.0 / (1.0 + i as f32)),
            reliability: 1.0 + (i % 17) as f32,
            footprint_sr: 1e-4 * (1.0 + (i % 5) as f32),
            timestamp_ms: 0,
            source: 1,
            clipped: i % 97 == 0,
        })
        .collect()
}

fn raw_f32(samples: &[Sample], out: &mut Vec<u8>) {
    for s in samples {
        for v in [s.dir.x, s.dir.y, s.dir.z, s.radiance.x, s.radiance.y, s.radiance.z, s.reliability] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

fn bench(c: &mut Criterion) {
    let n = 4000;
    let samples = batch(n);
    let mut g = c.benchmark_group("batch-4000");
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("baseline raw f32 copy (28 B/sample)", |b| {
        let mut out = Vec::with_capacity(n * 28);
        b.iter(|| {
            out.clear();
            raw_f32(black_box(&samples), &mut out);
            black_box(out.len())
        })
    });
    g.bench_function("encode samples (12 B/sample)", |b| {
        let mut out = Vec::with_capacity(n * SAMPLE_BYTES);
        b.iter(|| {
            out.clear();
            black_box(encode_samples(black_box(&samples), &mut out).ok());
        })
    });
    let mut enc = Vec::new();
    let _ = encode_samples(&samples, &mut enc);
    g.bench_function("decode samples", |b| b.iter(|| black_box(decode_samples(black_box(&enc), 0, 1).map(|v| v.len()).ok())));
    let m = Message::SampleBatch(SampleBatch {
        source: 1,
        target: "ball".into(),
        sequence: 7,
        capture_ms: 1,
        camera_from_probe: [0.0, 0.0, 0.4],
        samples: enc.clone(),
    });
    g.bench_function("encode batch frame", |b| b.iter(|| black_box(encode_frame(1, black_box(&m)).map(|f| f.len()).ok())));
    let frame = encode_frame(1, &m).unwrap_or_default();
    println!("batch of {n} samples: {} frame bytes, {:.3} bytes a sample", frame.len(), frame.len() as f64 / n as f64);
    g.bench_function("decode batch frame", |b| b.iter(|| black_box(decode_frame(black_box(&frame), 1, Sender::Peer).is_ok())));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
