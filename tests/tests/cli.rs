//! `gleam-sim` (the classroom without a subcommand, and `classroom`) as a
//! user runs it: a short run prints its table and JSON; bad arguments are
//! refused with errors that name them.

use std::process::Command;

fn sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gleam-sim")).args(args).env("RUST_LOG", "warn").output().expect("runs")
}

#[test]
fn a_short_classroom_run_reports_every_peer() {
    let t = tempfile::tempdir().expect("tempdir");
    let out = t.path().join("room");
    // Without the subcommand, as the README's first run takes its flags.
    let o = sim(&[
        "--viewpoints",
        "2",
        "--duration",
        "1.5",
        "--frame-size",
        "160x120",
        "--on-arrival-ms",
        "5",
        "--blend",
        "log",
        "--json",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{text}");
    assert!(text.contains("composed on arrival, at most every 5 ms, log blend") && text.contains("| student-1 |"), "{text}");
    let last = String::from_utf8_lossy(&o.stdout).lines().last().expect("json line").to_string();
    let j: serde_json::Value = serde_json::from_str(&last).expect("json");
    let peers = j["peers"].as_array().expect("peers");
    assert_eq!(peers.len(), 2);
    for p in peers {
        assert!(p["frames_per_s"].as_f64().is_some_and(|f| f > 0.0), "{p}");
        assert!(p["error"]["log_rmse"].as_f64().is_some_and(f64::is_finite), "{p}");
    }
    assert!(out.join("report.json").exists() && out.join("truth.png").exists() && out.join("student-0.exr").exists());
}

#[test]
fn bad_classroom_arguments_are_refused_by_name() {
    for (args, want) in [
        (vec!["classroom", "--frame-size", "10x5"], "the width 10 is outside 16 to 4096"),
        (vec!["classroom", "--frame-size", "640"], "expected WIDTHxHEIGHT"),
        (vec!["--frame-size", "640"], "expected WIDTHxHEIGHT"),
        (vec!["--blend", "geometric"], "invalid value 'geometric' for '--blend <BLEND>'"),
        (vec!["estimator-error", "--blend", "max"], "invalid value 'max' for '--blend <BLEND>'"),
        (vec!["classroom", "--policy", "MV9"], "MV9"),
        (vec!["classroom", "--composer", "slow"], "--composer `slow`"),
        (vec!["estimator-error", "--views", "0"], "0 views is out of range (1 to 64)"),
        (vec!["log-error-by-cell", "--views", "1,x"], "`x` is not a number of views"),
        (vec!["estimator-error", "--face-res", "0"], "policy field `face_res` = 0 is out of range (1 to 2048)"),
        (vec!["estimator-error", "--cmp-width", "33"], "comparison width 33 is out of range (an even number, 4 to 1024)"),
        (vec!["estimator-error", "--plain-offset", "1"], "grid offset 1 is out of range (0 to 1 cell, 1 excluded)"),
        (vec!["estimator-error", "--plain-offset", "half"], "`half` is not a number of cells"),
        (vec!["estimator-error", "--order", "spiral"], "no sample order `spiral`; the orders are centre-first, stratified, pooled, merged"),
        (vec!["--ldr-exposure", "-1"], "`-1` is neither `auto` nor a number from 1e-12 to 1e12"),
        (vec!["--ldr-exposure", "1e-300"], "`1e-300` is neither `auto` nor a number from 1e-12 to 1e12"),
        (vec!["classroom", "--clip", "top"], "no clip mode `top`; the modes are bound, halo"),
        (vec!["estimator-error", "--clip", "none"], "no clip mode `none`; the modes are bound, halo"),
    ] {
        let o = sim(&args);
        let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert!(!o.status.success(), "{args:?} accepted: {text}");
        assert!(text.contains(want) && !text.contains("panicked"), "{args:?}: expected `{want}` in: {text}");
    }
}

/// `estimator-error --yaw-shifts` evaluates each turn of the map under its
/// own name and ends with the fast composer against the reference over all
/// of them; a turn not below the map's width is refused, naming it.
#[test]
fn estimator_error_turns_the_map() {
    let t = tempfile::tempdir().expect("tempdir");
    std::fs::write(t.path().join("room.exr"), gleam_peer::DEFAULT_ENV_EXR).expect("write map");
    let dir = t.path().to_str().expect("utf8");
    let base = ["estimator-error", "--maps-dir", dir, "--maps", "room", "--views", "1", "--captures", "HDR", "--rays", "1"];
    let o = sim(&[&base[..], &["--yaw-shifts", "0,37"]].concat());
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{text}");
    assert!(text.contains("| room | 1 | HDR | fast |") && text.contains("| room+37 | 1 | HDR | fast |"), "{text}");
    assert!(text.contains("fast against reference") && text.contains("| all | SH irr. max rel | 2 |"), "{text}");
    let o = sim(&[&base[..], &["--yaw-shifts", "0,100000"]].concat());
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(!o.status.success() && text.contains("--yaw-shifts: 100000 columns is not below the width of map `room`"), "{text}");
}
