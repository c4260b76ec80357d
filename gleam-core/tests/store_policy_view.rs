//! The sample store, policies and view metadata.

mod common;

use common::sample;
use gleam_core::glam::Vec3;
use gleam_core::policy::{Policy, PolicyError, PRESETS};
use gleam_core::sampling::Sample;
use gleam_core::store::{Batch, InsertError, SampleStore, StoreConfig};
use gleam_core::view::{ViewError, ViewMeta};

fn batch(source: u32, t: i64, n: usize) -> Batch {
    let samples = (0..n).map(|k| Sample { timestamp_ms: t, source, ..sample(Vec3::new(k as f32 + 1.0, 1.0, 0.0), Vec3::ONE) }).collect();
    Batch { source, timestamp_ms: t, samples }
}

#[test]
fn age_filtering_against_now() {
    let mut s = SampleStore::new(StoreConfig { max_age_ms: 150, capacity: 1000 });
    // At now = 200 the batch of t = 0 is 200 ms old, beyond 150: rejected.
    assert!(s.handle_batch(batch(1, 0, 10), 200).is_err());
    for t in [100, 200] {
        s.handle_batch(batch(1, t, 10), 200).expect("fresh");
    }
    assert_eq!(s.stats().rejected_stale, 10);
    assert_eq!(s.len(), 20);
    assert_eq!(s.poll_timeout(), Some(100 + 150 + 1));
    let mut live = Vec::new();
    s.live_samples(260, &mut live);
    assert_eq!(live.len(), 10, "only the batch of 200 is live at 260");
    s.handle_timeout(260);
    assert_eq!(s.len(), 10);
    assert_eq!(s.stats().expired, 10);
    assert_eq!(s.oldest_live(260), Some(200));
    assert_eq!(s.per_source(260).get(&1), Some(&10));
}

#[test]
fn stale_batches_are_rejected_with_a_reason() {
    let mut s = SampleStore::new(StoreConfig { max_age_ms: 100, capacity: 1000 });
    let e = s.handle_batch(batch(7, 0, 5), 500).expect_err("stale");
    assert_eq!(e, InsertError::Stale { source_id: 7, age_ms: 500, max_age_ms: 100 });
    assert!(e.to_string().contains("source 7"));
}

#[test]
fn capacity_evicts_the_oldest_first() {
    let mut s = SampleStore::new(StoreConfig { max_age_ms: 10_000, capacity: 25 });
    s.handle_batch(batch(1, 10, 10), 100).expect("ok");
    s.handle_batch(batch(2, 0, 10), 100).expect("ok");
    let r = s.handle_batch(batch(3, 20, 10), 100).expect("ok");
    assert_eq!(r.evicted, 5);
    assert_eq!(s.len(), 25);
    let per = s.per_source(100);
    assert_eq!(per.get(&2), Some(&5), "the oldest batch (t = 0) lost 5");
    assert_eq!(per.get(&1), Some(&10));
    assert_eq!(per.get(&3), Some(&10));
    // A batch larger than the capacity keeps its first samples.
    let r = s.handle_batch(batch(4, 30, 40), 100).expect("ok");
    assert_eq!(s.len(), 25);
    assert_eq!(s.per_source(100).get(&4), Some(&25));
    assert_eq!(r.accepted, 25);
    assert_eq!(s.stats().evicted, 5 + 15 + 25);
}

#[test]
fn invalid_samples_are_counted_not_kept() {
    let mut s = SampleStore::new(StoreConfig { max_age_ms: 100, capacity: 100 });
    let mut b = batch(1, 0, 3);
    b.samples[0].radiance = Vec3::new(-1.0, 0.0, 0.0);
    b.samples[1].dir = Vec3::new(f32::NAN, 0.0, 0.0);
    let r = s.handle_batch(b, 0).expect("ok");
    assert_eq!((r.accepted, r.rejected_invalid), (1, 2));
    assert_eq!(s.stats().rejected_invalid, 2);
}

#[test]
fn future_batches_count_as_fresh() {
    let mut s = SampleStore::new(StoreConfig { max_age_ms: 100, capacity: 100 });
    s.handle_batch(batch(1, 5_000, 3), 0).expect("ok");
    assert_eq!(s.stats().future_batches, 1);
    let mut live = Vec::new();
    s.live_samples(0, &mut live);
    assert_eq!(live.len(), 3);
    // It expires 100 ms after its own time.
    s.handle_timeout(5_101);
    assert!(s.is_empty());
}

#[test]
fn presets_are_table_one() {
    let want = [(4000, 200, 128), (2000, 1500, 128), (500, 1500, 128), (2000, 300, 128), (500, 300, 128), (2000, 200, 64)];
    for (name, (n, age, res)) in PRESETS.iter().zip(want) {
        let p = Policy::preset(name).expect("preset");
        assert_eq!((p.samples_per_list, p.max_age_ms, p.face_res), (n, age, res), "{name}");
        p.validate().expect("valid");
    }
    assert_eq!(Policy::preset("mv5").expect("case-insensitive").face_res, 64);
    assert!(matches!(Policy::preset("MV9"), Err(PolicyError::UnknownPreset(_))));
    let mut p = Policy::preset("SV").expect("sv");
    p.face_res = 0;
    let e = p.validate().expect_err("bad res");
    assert!(e.to_string().contains("face_res"), "{e}");
    p.face_res = 64;
    p.radius = f32::NAN;
    assert!(p.validate().is_err());
}

const GOOD: &str = r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240,
  "world_from_camera": {"rotation": [1,0,0, 0,1,0, 0,0,1], "translation": [0, 0, -1]},
  "probe": {"center": [0, 0, 0], "radius": 0.03}, "timestamp_ms": 12, "exposure": 2}"#;

#[test]
fn view_metadata_parses_and_round_trips() {
    let v = ViewMeta::from_json(GOOD).expect("good");
    assert_eq!(v.timestamp_ms, 12);
    assert_eq!(v.exposure, 2.0);
    let again = ViewMeta::try_from_json(&v.to_json()).expect("round trip");
    assert_eq!(again, v);
    // The optional fields default.
    let minimal = GOOD.replace(r#", "timestamp_ms": 12, "exposure": 2"#, "");
    let v = ViewMeta::from_json(&minimal).expect("minimal");
    assert_eq!((v.timestamp_ms, v.exposure), (0, 1.0));
}

#[test]
fn bad_view_metadata_names_the_field() {
    let cases = [
        (GOOD.replace(r#""fx": 500"#, r#""fx": -5"#), "fx"),
        (GOOD.replace(r#""radius": 0.03"#, r#""radius": 0"#), "probe.radius"),
        (GOOD.replace(r#""width": 640"#, r#""width": 0"#), "width"),
        (GOOD.replace(r#""exposure": 2"#, r#""exposure": 0"#), "exposure"),
        (GOOD.replace(r#""exposure": 2"#, r#""exposure": 1e-300"#), "`exposure` must be between 1e-12 and 1e12, got 1e-300"),
        (GOOD.replace(r#""exposure": 2"#, r#""exposure": 2e12"#), "`exposure` must be between 1e-12 and 1e12, got 2000000000000.0"),
        (GOOD.replace("[1,0,0, 0,1,0, 0,0,1]", "[1,0,0, 0,1,0, 0,0,2]"), "rotation"),
        (GOOD.replace("[1,0,0, 0,1,0, 0,0,1]", "[1,0,0, 0,1,0, 0,0,-1]"), "rotation"),
        (GOOD.replace(r#""translation": [0, 0, -1]"#, r#""translation": [0, 0, 0.01]"#), "inside the probe"),
        (GOOD.replace(r#""cx": 320,"#, r#""cx": 320, "bogus": 1,"#), "bogus"),
        (GOOD.replace(r#""cy": 240,"#, ""), "cy"),
        ("not json".to_string(), "JSON"),
        (
            GOOD.replace(r#""exposure": 2"#, r#""exposure": 2, "noise": {"shot": -0.1, "read": 0}"#),
            "`noise.shot` must be between 0 and 1e6, got -0.1",
        ),
        (GOOD.replace(r#""exposure": 2"#, r#""exposure": 2, "noise": {"shot": 0, "read": 2e6}"#), "`noise.read` must be between 0 and 1e6"),
        (GOOD.replace(r#""exposure": 2"#, r#""exposure": 2, "noise": {"shot": 0.1}"#), "read"),
        (GOOD.replace(r#""exposure": 2"#, r#""exposure": 2, "noise": {"shot": 0.1, "read": 0, "iso": 100}"#), "iso"),
    ];
    for (text, field) in cases {
        let e = ViewMeta::from_json(&text).expect_err(field);
        assert!(e.to_string().contains(field), "error `{e}` should name `{field}`");
    }
    // The bounds themselves are accepted.
    for e in ["1e-12", "1e12"] {
        let v = ViewMeta::from_json(&GOOD.replace(r#""exposure": 2"#, &format!(r#""exposure": {e}"#))).expect(e);
        assert_eq!(v.exposure, e.parse::<f64>().expect("number"));
    }
    assert!(matches!(
        ViewMeta::from_json(&GOOD.replace("[1,0,0, 0,1,0, 0,0,1]", "[1,0,0, 0,1,0, 0,0,-1]")),
        Err(ViewError::NotARotation { .. })
    ));
    // A noise profile is read, and written back.
    let v =
        ViewMeta::from_json(&GOOD.replace(r#""exposure": 2"#, r#""exposure": 2, "noise": {"shot": 0.01, "read": 0.002}"#)).expect("noise");
    let n = v.noise.expect("profile");
    assert_eq!((n.shot, n.read), (0.01, 0.002));
    let back = ViewMeta::from_json(&serde_json::to_string(&v.to_json()).expect("json")).expect("round trip");
    assert_eq!(back.noise, v.noise);
    assert_eq!(ViewMeta::from_json(GOOD).expect("good").noise, None);
}
