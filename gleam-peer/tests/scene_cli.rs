//! `gleam-peer unwrap --scene`: only what the scene needs is computed and
//! written, what was left out is said, and bad scene files are refused.

use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gleam-peer")).args(args).env("RUST_LOG", "warn").output().expect("runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn views(dir: &Path) -> Vec<String> {
    let mut v = Vec::new();
    for (i, az) in ["0", "180"].iter().enumerate() {
        let prefix = dir.join(format!("v{i}"));
        let o = run(&["render", "--azimuth", az, "--width", "320", "--height", "240", "--out", prefix.to_str().expect("utf8")]);
        assert!(o.status.success(), "{}", text(&o));
        v.push("--view".into());
        v.push(format!("{}:{}", prefix.with_extension("exr").display(), prefix.with_extension("json").display()));
    }
    v
}

#[test]
fn a_matte_scene_writes_sh_only_and_says_what_it_left_out() {
    let t = tempfile::tempdir().expect("tempdir");
    let scene = t.path().join("matte.json");
    std::fs::write(&scene, r#"{"materials": [{"name": "plaster", "roughness": 0.9}], "lighting": "static"}"#).expect("write");
    let out = t.path().join("map.exr");
    let sh = t.path().join("sh.json");
    let mut args: Vec<String> = vec!["unwrap".into()];
    args.extend(views(t.path()));
    // The truth is the map `render` used by default: the one shipped in the repository.
    let truth = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/default-env.exr");
    args.extend(
        ["--scene", scene.to_str().expect("utf8"), "--out", out.to_str().expect("utf8"), "--sh", sh.to_str().expect("utf8")]
            .map(String::from),
    );
    args.extend(["--truth".to_string(), truth.to_string_lossy().to_string()]);
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = run(&a);
    let s = text(&o);
    assert!(o.status.success(), "{s}");
    assert!(s.contains("left out: cubemap") && s.contains("matte"), "{s}");
    assert!(s.contains("not written (the scene does not need it)"), "{s}");
    assert!(!out.exists(), "no map composed, none written");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&sh).expect("sh written")).expect("json");
    assert_eq!(j["coefficients"].as_array().map(Vec::len), Some(9));
    assert!(s.contains("SH irradiance max relative error"), "{s}");
    // A policy flag with a scene would be ignored: it is refused, by name.
    for extra in [&["--samples", "2000"][..], &["--policy", "MV1", "--order", "pooled"][..]] {
        let mut with: Vec<&str> = a.clone();
        with.extend_from_slice(extra);
        let o = run(&with);
        let s = text(&o);
        assert!(!o.status.success(), "{s}");
        for flag in extra.iter().filter(|f| f.starts_with("--")) {
            assert!(s.contains(flag) && s.contains("cannot be combined with --scene"), "{flag}: {s}");
        }
    }
}

#[test]
fn a_glossy_scene_writes_its_levels_and_bad_scenes_are_refused() {
    let t = tempfile::tempdir().expect("tempdir");
    let scene = t.path().join("glossy.json");
    std::fs::write(&scene, r#"{"materials": [{"name": "steel", "roughness": [0.3, 0.4], "metalness": 1}], "lighting": "dynamic"}"#)
        .expect("write");
    let out = t.path().join("map.exr");
    let mut args: Vec<String> = vec!["unwrap".into()];
    args.extend(views(t.path()));
    args.extend(["--scene", scene.to_str().expect("utf8"), "--out", out.to_str().expect("utf8")].map(String::from));
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = run(&a);
    let s = text(&o);
    assert!(o.status.success(), "{s}");
    assert!(out.exists() && t.path().join("map-ggx-0.30.exr").exists() && t.path().join("map-ggx-0.40.exr").exists(), "{s}");
    assert!(!t.path().join("map-ggx-0.50.exr").exists(), "no level outside the scene's range");
    let (m, _) = gleam_peer::files::read_env_map(&t.path().join("map-ggx-0.30.exr")).expect("reads back");
    assert!(m.pixels.iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
    // Bad scene: named file and field.
    std::fs::write(&scene, r#"{"materials": [{"name": "x", "roughness": 3}], "lighting": "static"}"#).expect("write");
    let o = run(&a);
    let s = text(&o);
    assert!(!o.status.success() && s.contains("glossy.json") && s.contains("materials[0].roughness") && !s.contains("panicked"), "{s}");
}
