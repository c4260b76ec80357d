//! `gleam-peer record` and `gleam-peer run` as a user runs them: recordings
//! made and replayed by two peer processes through a real host, and bad
//! recordings refused with errors naming the file and field.

mod support;

use std::path::Path;
use std::process::{Command, Output};
use support::*;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_gleam-peer"));
    c.env("RUST_LOG", "warn");
    c
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn record(dir: &Path, azimuth: &str, extra: &[&str]) {
    let size: &[&str] = if extra.contains(&"--width") { &[] } else { &["--width", "160", "--height", "120"] };
    let o = bin()
        .args(["record", "--synthetic", "--azimuth", azimuth, "--frames", "8", "--fps", "30"])
        .args(size)
        .args(["--distance", "0.3", "--target", "ball", "--out"])
        .arg(dir)
        .args(extra)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", text(&o));
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).expect("manifest")).expect("json")
}

fn write_manifest(dir: &Path, v: &serde_json::Value) {
    std::fs::write(dir.join("manifest.json"), serde_json::to_string_pretty(v).expect("json")).expect("write");
}

#[test]
fn record_makes_a_valid_recording_with_lighting_changes() {
    let t = tempfile::tempdir().expect("tempdir");
    let dir = t.path().join("rec");
    record(&dir, "30", &["--lamp", "90:30", "--lamp-off-at", "0.1", "--orbit", "20"]);
    let rec = gleam_peer::recording::load(&dir).expect("loads");
    assert_eq!(rec.frames.len(), 8);
    assert_eq!(rec.target.as_deref(), Some("ball"));
    assert_eq!(rec.lighting.len(), 1);
    // The camera orbits: the last frame's azimuth is 20 deg/s later.
    let (a, b) = (rec.frames[0].meta.translation, rec.frames[7].meta.translation);
    let angle = a.angle_between(b).to_degrees();
    assert!((angle - 20.0 * 7.0 / 30.0).abs() < 0.5, "orbit angle {angle}");
    // The lamp (90:30, radiance 50) lights the first frame's ball and not the last.
    let peak = |i: usize| rec.frames[i].image.pixels.iter().map(|p| p.max_element()).fold(0f32, f32::max);
    assert!(peak(0) > 40.0 && peak(7) < 40.0, "lamp on then off: peaks {} {}", peak(0), peak(7));
    assert!(rec.frames.iter().all(|f| f.meta.noise.is_none()));
    // A manifest's noise profile reaches every frame.
    let mut m = manifest(&dir);
    m["noise"] = serde_json::json!({"shot": 0.01, "read": 0.002});
    write_manifest(&dir, &m);
    let rec = gleam_peer::recording::load(&dir).expect("loads with noise");
    assert!(rec.frames.iter().all(|f| f.meta.noise.map(|n| (n.shot, n.read)) == Some((0.01, 0.002))));
}

#[test]
fn bad_recordings_are_refused_naming_file_and_field() {
    let t = tempfile::tempdir().expect("tempdir");
    let good = t.path().join("good");
    record(&good, "0", &[]);
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        ("format", Box::new(|m| m["format"] = "gleam-recording/9".into()), "format"),
        ("order", Box::new(|m| m["frames"][3]["timestamp_ms"] = (-5).into()), "frames[3].timestamp_ms"),
        ("escape", Box::new(|m| m["frames"][2]["image"] = "../../etc/passwd".into()), "frames[2].image"),
        ("missing", Box::new(|m| m["frames"][1]["image"] = "nope.exr".into()), "frames[1]"),
        ("rotation", Box::new(|m| m["frames"][0]["world_from_camera"]["rotation"][0] = 2.0.into()), "frames[0]"),
        ("intrinsics", Box::new(|m| m["fx"] = (-3.0).into()), "fx"),
        ("unknown", Box::new(|m| m["colour"] = 1.into()), "unknown field"),
        ("empty", Box::new(|m| m["frames"] = serde_json::json!([])), "frames"),
        ("noise", Box::new(|m| m["noise"] = serde_json::json!({"shot": -1.0, "read": 0.0})), "`noise.shot` must be between 0 and 1e6"),
    ];
    for (name, edit, want) in cases {
        let dir = t.path().join(name);
        std::fs::create_dir_all(&dir).expect("dir");
        for e in std::fs::read_dir(&good).expect("list") {
            let e = e.expect("entry");
            std::fs::copy(e.path(), dir.join(e.file_name())).expect("copy");
        }
        let mut m = manifest(&dir);
        edit(&mut m);
        write_manifest(&dir, &m);
        let o = bin()
            .args(["run", "--secret", "x", "--host", "127.0.0.1:9", "--fingerprint", "00112233445566778899", "--duration", "1", "--replay"])
            .arg(&dir)
            .arg("--out")
            .arg(t.path().join("out"))
            .output()
            .expect("runs");
        let s = text(&o);
        assert!(!o.status.success(), "{name}: accepted: {s}");
        assert!(s.contains("manifest.json") && s.contains(want), "{name}: expected `{want}` and the manifest's path in: {s}");
        assert!(!s.contains("panicked"), "{name}: {s}");
    }
    // A frame image of the wrong size names the image.
    let dir = t.path().join("size");
    record(&dir, "0", &[]);
    let small = t.path().join("small");
    record(&small, "0", &["--width", "80", "--height", "60"]);
    std::fs::copy(small.join("frame-00004.exr"), dir.join("frame-00004.exr")).expect("copy");
    let o = bin()
        .args(["run", "--secret", "x", "--host", "127.0.0.1:9", "--duration", "1", "--replay"])
        .arg(&dir)
        .arg("--out")
        .arg(t.path().join("o2"))
        .output()
        .expect("runs");
    let s = text(&o);
    assert!(!o.status.success() && s.contains("frame-00004.exr") && s.contains("80x60"), "{s}");
}

#[test]
fn two_peer_processes_share_samples_through_a_host() {
    let t = tempfile::tempdir().expect("tempdir");
    let host = start_host(&t.path().join("host"), localhost(), |_| {});
    let (ra, rb) = (t.path().join("ra"), t.path().join("rb"));
    record(&ra, "0", &[]);
    record(&rb, "180", &[]);
    let addr = host.addr.to_string();
    let spawn = |rec: &Path, out: &Path, name: &str, trust: &[&str]| {
        bin()
            .args(["run", "--room", ROOM, "--secret", &host.secret, "--host", &addr, "--name", name, "--loop", "--duration", "3"])
            .args(["--write-interval-ms", "200", "--policy", "MV5", "--json", "--replay"])
            .arg(rec)
            .arg("--out")
            .arg(out)
            .args(trust)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawns")
    };
    let kh = t.path().join("known_hosts");
    let kh_s = kh.to_string_lossy().to_string();
    let a = spawn(&ra, &t.path().join("oa"), "ana", &["--fingerprint", &host.fingerprint[..16]]);
    let b = spawn(&rb, &t.path().join("ob"), "bo", &["--known-hosts", &kh_s]);
    for (p, out) in [(a, "oa"), (b, "ob")] {
        let o = p.wait_with_output().expect("exits");
        let s = text(&o);
        assert!(o.status.success(), "{s}");
        let last = String::from_utf8_lossy(&o.stdout).lines().last().expect("summary").to_string();
        let j: serde_json::Value = serde_json::from_str(&last).expect("json summary");
        assert!(j["status"]["batches_received"].as_u64().expect("count") > 10, "{out}: received from the other peer: {s}");
        assert_eq!(j["status"]["batches_rejected"].as_u64(), Some(0), "{s}");
        let dir = t.path().join(out);
        let (map, _) = gleam_peer::files::read_env_map(&dir.join("estimate.exr")).expect("estimate.exr reads back");
        assert_eq!((map.width, map.height), (512, 256));
        assert!(map.pixels.iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
        let sh: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("sh.json")).expect("sh")).expect("json");
        assert_eq!(sh["coefficients"].as_array().map(Vec::len), Some(9));
        // The last estimate is written after the replay ends, when this peer's
        // own samples may have aged out while the other still sends: it holds
        // one or both sources (the summary above shows the exchange).
        assert!(sh["quality"]["per_source"].as_object().is_some_and(|m| !m.is_empty() && m.len() <= 2), "sources in the estimate: {sh}");
        assert!(dir.join("preview.png").exists() && dir.join("status.json").exists());
        // No temporary file is left behind by the atomic writes.
        let leftovers: Vec<_> = std::fs::read_dir(&dir).expect("list").filter_map(|e| e.ok()).map(|e| e.file_name()).collect();
        assert_eq!(leftovers.len(), 4, "{leftovers:?}");
    }
    let remembered = std::fs::read_to_string(&kh).expect("first use remembered");
    assert!(remembered.contains(&host.fingerprint));
}

#[test]
fn run_with_a_wrong_secret_says_so_and_keeps_composing_alone() {
    let t = tempfile::tempdir().expect("tempdir");
    let host = start_host(&t.path().join("host"), localhost(), |_| {});
    let rec = t.path().join("r");
    record(&rec, "0", &[]);
    let o = bin()
        .args(["run", "--room", ROOM, "--secret", "wrong-secret", "--host", &host.addr.to_string(), "--fingerprint", &host.fingerprint])
        .args(["--duration", "1.5", "--loop", "--write-interval-ms", "100", "--replay"])
        .arg(&rec)
        .arg("--out")
        .arg(t.path().join("o"))
        .output()
        .expect("runs");
    let s = text(&o);
    assert!(o.status.success(), "{s}");
    assert!(s.contains("not connected") && s.contains("wrong room secret"), "{s}");
    assert!(t.path().join("o/estimate.exr").exists(), "composed from its own samples: {s}");
}

#[test]
fn run_without_loop_stops_at_the_end_of_the_recording() {
    let t = tempfile::tempdir().expect("tempdir");
    let host = start_host(&t.path().join("host"), localhost(), |_| {});
    let rec = t.path().join("r");
    record(&rec, "0", &[]);
    let start = std::time::Instant::now();
    replay_once(&host, &rec, &t.path().join("o"));
    assert!(start.elapsed() < std::time::Duration::from_secs(20), "it ended by itself");
}

/// Runs a peer that replays the 8 frames of `rec` once through `host`, and
/// checks that it ends by itself having sent every frame.
fn replay_once(host: &TestHost, rec: &Path, out: &Path) {
    let o = bin()
        .args(["run", "--room", ROOM, "--secret", &host.secret, "--host", &host.addr.to_string(), "--fingerprint", &host.fingerprint])
        .args(["--json", "--replay"])
        .arg(rec)
        .arg("--out")
        .arg(out)
        .output()
        .expect("runs");
    let s = text(&o);
    assert!(o.status.success(), "{s}");
    let last = String::from_utf8_lossy(&o.stdout).lines().last().expect("summary").to_string();
    let j: serde_json::Value = serde_json::from_str(&last).expect("json");
    assert_eq!(j["frames"].as_u64(), Some(8), "every frame once: {s}");
}

#[test]
fn an_8_bit_recording_replays_with_its_clipped_light_recovered() {
    // `record --ldr-exposure` writes PNG frames as a phone records them,
    // the lamp clipped; they load with their clipped pixels marked, their
    // sampling recovers the lamp's light from its halo, and a peer replays
    // them through a host.
    let t = tempfile::tempdir().expect("tempdir");
    let rec = t.path().join("r8");
    record(&rec, "30", &["--lamp", "90:30", "--ldr-exposure", "2"]);
    assert_eq!(manifest(&rec)["exposure"].as_f64(), Some(2.0));
    assert!(rec.join("frame-00000.png").exists() && !rec.join("frame-00000.exr").exists());
    let r = gleam_peer::recording::load(&rec).expect("loads");
    let f = &r.frames[0];
    assert!(f.image.clipped.iter().any(|&c| c), "the lamp clips");
    let policy = gleam_core::policy::Policy::preset("SV").expect("preset");
    let sample = |clip| {
        let opts = gleam_core::sampling::SamplingOptions { clip, ..policy.sampling(0) };
        gleam_core::sampling::sample_view(&f.image, &f.meta, &opts).expect("samples")
    };
    let ((halo, st), (bound, _)) = (sample(gleam_core::declip::ClipMode::Halo), sample(gleam_core::declip::ClipMode::Bound));
    assert!(st.clip_recovery.raised > 0, "{:?}", st.clip_recovery);
    let light = |s: &[gleam_core::sampling::Sample]| s.iter().map(|x| f64::from(x.radiance.element_sum() * x.footprint_sr)).sum::<f64>();
    assert!(light(&halo) > light(&bound), "recovered {} against {} at the bound", light(&halo), light(&bound));
    let o = bin()
        .args(["record", "--synthetic", "--frames", "2", "--ldr-exposure", "0", "--out"])
        .arg(t.path().join("bad"))
        .output()
        .expect("runs");
    assert!(!o.status.success() && text(&o).contains("--ldr-exposure 0.0 must be between 1e-12 and 1e12"), "{}", text(&o));
    let host = start_host(&t.path().join("host"), localhost(), |_| {});
    replay_once(&host, &rec, &t.path().join("o"));
}

#[test]
fn run_refuses_policy_flags_with_a_scene() {
    // Checked before any connection: no host needed.
    let t = tempfile::tempdir().expect("tempdir");
    let scene = t.path().join("matte.json");
    std::fs::write(&scene, r#"{"materials": [{"name": "plaster", "roughness": 0.9}], "lighting": "dynamic"}"#).expect("write scene");
    let o = bin()
        .args(["run", "--room", ROOM, "--secret", "s", "--host", "127.0.0.1:9", "--samples", "2000", "--scene"])
        .arg(&scene)
        .arg("--replay")
        .arg(t.path().join("none"))
        .arg("--out")
        .arg(t.path().join("out"))
        .output()
        .expect("runs");
    let s = text(&o);
    assert!(!o.status.success(), "{s}");
    assert!(s.contains("--samples cannot be combined with --scene"), "{s}");
}

#[test]
fn run_with_a_scene_computes_and_writes_only_what_it_needs() {
    let t = tempfile::tempdir().expect("tempdir");
    let host = start_host(&t.path().join("host"), localhost(), |_| {});
    let rec = t.path().join("r");
    record(&rec, "0", &[]);
    let run = |scene_json: &str, out: &str| {
        let scene = t.path().join(format!("{out}.json"));
        std::fs::write(&scene, scene_json).expect("write scene");
        let o = bin()
            .args(["run", "--room", ROOM, "--secret", &host.secret, "--host", &host.addr.to_string(), "--fingerprint", &host.fingerprint])
            .args(["--duration", "1.5", "--loop", "--write-interval-ms", "100", "--scene"])
            .arg(&scene)
            .arg("--replay")
            .arg(&rec)
            .arg("--out")
            .arg(t.path().join(out))
            .output()
            .expect("runs");
        (text(&o), o.status.success())
    };
    // All matte: SH only, fitted from the samples; no cubemap, no map file.
    let (s, ok) = run(r#"{"materials": [{"name": "plaster", "roughness": 0.9}], "lighting": "dynamic"}"#, "matte");
    assert!(ok, "{s}");
    assert!(s.contains("left out: cubemap") && s.contains("not written (the scene does not need it): estimate.exr"), "{s}");
    let dir = t.path().join("matte");
    assert!(!dir.join("estimate.exr").exists() && !dir.join("preview.png").exists(), "no cubemap composed, none written");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("sh.json")).expect("sh.json")).expect("json");
    let c = j["coefficients"].as_array().expect("coefficients");
    assert_eq!(c.len(), 9);
    // The ball is lit: the constant term is positive and every value finite.
    assert!(c[0].as_array().is_some_and(|rgb| rgb.iter().all(|v| v.as_f64().is_some_and(|x| x > 0.0 && x.is_finite()))), "{j}");
    assert!(j["quality"]["coverage"].is_null() && j["quality"]["samples_used"].as_u64().is_some_and(|n| n > 0), "{j}");
    assert_eq!(j["plan"]["outputs"]["cubemap_res"], serde_json::Value::Null);
    // Glossy steel: a cubemap and GGX levels at the scene's roughness only.
    let (s, ok) = run(r#"{"materials": [{"name": "steel", "roughness": [0.3, 0.4], "metalness": 1}], "lighting": "dynamic"}"#, "glossy");
    assert!(ok, "{s}");
    let dir = t.path().join("glossy");
    for f in ["estimate.exr", "estimate-ggx-0.30.exr", "estimate-ggx-0.40.exr", "sh.json"] {
        assert!(dir.join(f).exists(), "{f} missing: {s}");
    }
    assert!(!dir.join("estimate-ggx-0.50.exr").exists(), "no level outside the scene's range");
    let (m, _) = gleam_peer::files::read_env_map(&dir.join("estimate-ggx-0.30.exr")).expect("reads back");
    assert!(m.pixels.iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
    // A bad scene file is refused before anything starts, naming file and field.
    let (s, ok) = run(r#"{"materials": [{"name": "x", "roughness": -1}], "lighting": "static"}"#, "bad");
    assert!(!ok && s.contains("bad.json") && s.contains("materials[0].roughness") && !s.contains("panicked"), "{s}");
}
