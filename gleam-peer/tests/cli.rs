//! The `gleam-peer` command as a user runs it: render views, unwrap them,
//! read the outputs back; and every kind of bad input gives a clear error
//! naming what was wrong, never a panic.

use gleam_core::glam::Vec3;
use gleam_peer::files;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gleam-peer"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).env("RUST_LOG", "warn").output().expect("the binary runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The `--json` report: the last line of stdout, parsed.
fn last_json(o: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&o.stdout);
    let last = stdout.lines().last().expect("a last line");
    serde_json::from_str(last).expect("the last line is JSON")
}

fn shared_maps() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/envmaps");
    if p.join("lab.exr").exists() {
        Some(p)
    } else {
        eprintln!("skipping: ../shared/data/envmaps is not present");
        None
    }
}

fn render(dir: &Path, name: &str, extra: &[&str]) -> (PathBuf, PathBuf) {
    let prefix = dir.join(name);
    let mut args = vec!["render", "--out", prefix.to_str().expect("utf-8"), "--width", "160", "--height", "120"];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "render failed: {}", text(&o));
    let img = if extra.contains(&"--ldr-exposure") { prefix.with_extension("png") } else { prefix.with_extension("exr") };
    (img, prefix.with_extension("json"))
}

#[test]
fn render_then_unwrap_multi_view_with_json_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let a = render(dir.path(), "a", &["--azimuth", "0", "--distance", "0.3"]);
    let b = render(dir.path(), "b", &["--azimuth", "180", "--elevation", "-10", "--distance", "0.3"]);
    let c = render(dir.path(), "c", &["--azimuth", "90", "--ldr-exposure", "2", "--distance", "0.3"]);
    let out = dir.path().join("map.exr");
    let sh = dir.path().join("sh.json");
    let view = |p: &(PathBuf, PathBuf)| format!("{}:{}", p.0.display(), p.1.display());
    let (va, vb, vc) = (view(&a), view(&b), view(&c));
    let views = ["unwrap", "--view", &va, "--view", &vb, "--view", &vc, "--policy", "MV5", "--out", out.to_str().expect("utf-8"), "--json"];
    let o = run(&[&views[..], &["--width", "128", "--sh", sh.to_str().expect("utf-8")]].concat());
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("coverage") && stdout.contains("splat"), "{stdout}");
    let report = last_json(&o);
    assert_eq!(report["views"].as_array().map(Vec::len), Some(3));
    assert_eq!(report["quality"]["per_source"].as_object().map(|m| m.len()), Some(3));
    // The 8-bit view clips two thirds of its ball; those of its clipped
    // samples that the HDR views read above are left out (the bound rule),
    // and what they alone reached with them: said in the report.
    assert!(report["quality"]["coverage"].as_f64().is_some_and(|c| c > 0.4 && c <= 1.0), "{}", report["quality"]);
    assert!(report["quality"]["clipped_left_out"].as_u64().is_some_and(|n| n > 0), "{}", report["quality"]);
    assert!(stdout.contains("clipped samples left out"), "{stdout}");
    assert!(report["quality"]["times"]["splat_ms"].as_f64().is_some());
    // The map reads back as a 128 x 64 float EXR, finite and non-negative.
    let l = files::read_float_image(&out).expect("output reads back");
    assert_eq!((l.image.width, l.image.height), (128, 64));
    assert!(l.image.pixels.iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
    assert_eq!(l.sanitized.total(), 0);
    let shj: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&sh).expect("sh file")).expect("sh json");
    assert_eq!(shj["coefficients"].as_array().map(Vec::len), Some(9));
    // The same views with the log blend: said in the report, a valid map.
    let o = run(&[&views[..], &["--blend", "log"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("composer fast, blend log"), "{}", text(&o));
    assert_eq!(last_json(&o)["policy"]["blend"], "log");
    let l = files::read_float_image(&out).expect("output reads back");
    assert!(l.image.pixels.iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
}

#[test]
fn unwrap_takes_every_ball_pixel_unless_a_policy_or_a_budget_is_given() {
    // Still views are composed once: without --policy and --samples every
    // ball pixel is a sample (SV's other settings); a preset or a budget
    // given keeps its budget.
    let env = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/default-env.exr");
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = dir.path().join("v");
    let o = run(&["render", "--env", env.to_str().expect("utf-8"), "--out", prefix.to_str().expect("utf-8")]);
    assert!(o.status.success(), "render failed: {}", text(&o));
    let view = format!("{}:{}", prefix.with_extension("exr").display(), prefix.with_extension("json").display());
    let out = dir.path().join("map.exr");
    let unwrap = |extra: &[&str]| {
        let o = run(&[&["unwrap", "--view", &view, "--out", out.to_str().expect("utf-8"), "--json"][..], extra].concat());
        assert!(o.status.success(), "{}", text(&o));
        (text(&o), last_json(&o))
    };
    let count = |r: &serde_json::Value, what: &str| r["views"][0]["sampling"][what].as_u64().expect("a count");
    let (all_text, all) = unwrap(&[]);
    assert!(count(&all, "footprint") > 4000, "the view has more ball pixels than SV's budget: {all_text}");
    assert_eq!(count(&all, "emitted"), count(&all, "footprint"), "{all_text}");
    assert!(all_text.contains("policy: every ball pixel a sample, age 200 ms, face 128 px"), "{all_text}");
    // What programs measuring `unwrap` take for its default policy is it.
    let default = serde_json::to_value(gleam_peer::unwrap::still_views_default().expect("policy")).expect("json");
    assert_eq!(all["policy"], default, "{all_text}");
    let (sv_text, sv) = unwrap(&["--policy", "SV"]);
    assert_eq!(count(&sv, "emitted"), 4000, "{sv_text}");
    assert!(sv_text.contains("policy: 4000 samples/list"), "{sv_text}");
    let (_, budget) = unwrap(&["--samples", "1000"]);
    assert_eq!(count(&budget, "emitted"), 1000);
    // At every budget the detail radius (1 texel where one view reaches)
    // unless --detail-radius says otherwise.
    let detail = "detail radius 1 texels where one view reaches";
    for (t, r) in [(&all_text, &all), (&sv_text, &sv)] {
        assert!(t.contains(detail), "{t}");
        assert_eq!(r["policy"]["detail_radius"].as_f64(), Some(1.0), "{t}");
    }
    let (off_text, off) = unwrap(&["--detail-radius", "0"]);
    assert!(!off_text.contains("detail radius"), "{off_text}");
    assert!(off["policy"]["detail_radius"].is_null(), "{off_text}");
    let (two_text, _) = unwrap(&["--policy", "SV", "--detail-radius", "1.5"]);
    assert!(two_text.contains("detail radius 1.5 texels"), "{two_text}");
    let o = run(&["unwrap", "--view", &view, "--out", out.to_str().expect("utf-8"), "--detail-radius", "0.5"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("detail_radius"), "{}", text(&o));
    // Not silently ignored where it does not apply.
    let o = run(&["unwrap", "--view", &view, "--out", out.to_str().expect("utf-8"), "--composer", "reference", "--detail-radius", "1"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("applies to the fast composer"), "{}", text(&o));
    let (ref_text, reference) = unwrap(&["--composer", "reference"]);
    assert!(reference["policy"]["detail_radius"].is_null(), "{ref_text}");
    // The log blend where views overlap: the fast composer's default for
    // still views; --blend asks for one blend everywhere; the reference
    // (the paper's algorithm) is linear.
    let overlap = "blend linear (log where views overlap)";
    assert_eq!(all["policy"]["overlap_blend"], "log", "{all_text}");
    assert!(all_text.contains(overlap), "{all_text}");
    assert!(reference["policy"]["overlap_blend"].is_null(), "{ref_text}");
    assert!(ref_text.contains("composer reference, blend linear"), "{ref_text}");
    for b in ["linear", "log"] {
        let (t, r) = unwrap(&["--blend", b]);
        assert!(r["policy"]["overlap_blend"].is_null(), "{t}");
        assert_eq!(r["policy"]["blend"], b, "{t}");
        assert!(t.contains(&format!("blend {b}, fill")), "{t}");
    }
    // A peer's stream refuses it before it joins anything (the address is
    // never dialled: the policy is checked first).
    let o = run(&[
        "run",
        "--secret",
        "x",
        "--replay",
        dir.path().join("none").to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--host",
        "127.0.0.1:9",
        "--detail-radius",
        "1",
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("applies to still views"), "{}", text(&o));
}

#[test]
fn clipped_pixels_of_an_8_bit_view_are_recovered_unless_asked_not_to() {
    // The embedded map, exposed so that its brightest sky clips (203 of
    // 5452 ball pixels, each a sample: `unwrap`'s default): by default the
    // clipped regions are recovered from their halo (reported per view),
    // with `--clip bound` they stay at the clip level; the recovered light
    // brings the SH irradiance and the log radiance nearer the truth
    // (measured: 0.1662 against 0.1993, 0.1475 against 0.1568).
    let env = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/default-env.exr");
    let env_s = env.to_str().expect("utf-8");
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = dir.path().join("v");
    let o = run(&["render", "--env", env_s, "--out", prefix.to_str().expect("utf-8"), "--azimuth", "30", "--ldr-exposure", "0.3"]);
    assert!(o.status.success(), "render failed: {}", text(&o));
    let view = format!("{}:{}", prefix.with_extension("png").display(), prefix.with_extension("json").display());
    let out = dir.path().join("map.exr");
    let unwrap = |extra: &[&str]| {
        let o = run(&[&["unwrap", "--view", &view, "--out", out.to_str().expect("utf-8"), "--truth", env_s, "--json"][..], extra].concat());
        assert!(o.status.success(), "{}", text(&o));
        (text(&o), last_json(&o))
    };
    let (halo_text, halo) = unwrap(&[]);
    let (bound_text, bound) = unwrap(&["--clip", "bound"]);
    assert_eq!(halo["policy"]["clip"], "halo");
    assert_eq!(bound["policy"]["clip"], "bound");
    let recovery = |r: &serde_json::Value| r["views"][0]["sampling"]["clip_recovery"]["raised"].as_u64().expect("raised");
    assert!(halo["views"][0]["sampling"]["clipped"].as_u64().is_some_and(|n| n > 0), "the view clips");
    assert!(recovery(&halo) > 0 && recovery(&bound) == 0, "{halo_text}");
    assert!(halo_text.contains("recovered from their halo") && !bound_text.contains("recovered from their halo"), "{halo_text}");
    let sh = |r: &serde_json::Value| r["error"]["sh_max_rel"].as_f64().expect("sh error");
    let log = |r: &serde_json::Value| r["error"]["log_rmse"].as_f64().expect("log error");
    assert!(sh(&halo) < sh(&bound), "SH error {} with the halo recovery, {} at the bound", sh(&halo), sh(&bound));
    assert!(log(&halo) < log(&bound), "log error {} with the halo recovery, {} at the bound", log(&halo), log(&bound));
    // The plain unwrap does not change with it.
    assert_eq!(halo["plain_unwrap_error"], bound["plain_unwrap_error"]);
    let o = run(&["unwrap", "--view", &view, "--out", out.to_str().expect("utf-8"), "--clip", "median"]);
    assert!(!o.status.success() && text(&o).contains("no clip mode `median`; the modes are bound, halo"), "{}", text(&o));
}

#[test]
fn unwrap_reports_ground_truth_error_on_a_real_dwab_map() {
    let Some(maps) = shared_maps() else { return };
    let dir = tempfile::tempdir().expect("tempdir");
    let env = maps.join("lab.exr");
    let env_s = env.to_str().expect("utf-8");
    let a = render(dir.path(), "a", &["--env", env_s, "--azimuth", "30"]);
    let b = render(dir.path(), "b", &["--env", env_s, "--azimuth", "210"]);
    let out = dir.path().join("map.exr");
    let o = run(&[
        "unwrap",
        "--view",
        &format!("{}:{}", a.0.display(), a.1.display()),
        "--view",
        &format!("{}:{}", b.0.display(), b.1.display()),
        "--out",
        out.to_str().expect("utf-8"),
        "--truth",
        env_s,
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let r = last_json(&o);
    let log = r["error"]["log_rmse"].as_f64().expect("log rmse");
    assert!(log.is_finite() && log > 0.0 && log < 1.0, "log rmse {log}");
}

#[test]
fn reading_a_real_map_counts_and_clamps_negative_values() {
    let Some(maps) = shared_maps() else { return };
    // esplanade.exr holds values from -2.77e3 to 2.09e4 (README of the maps).
    let (map, rep) = files::read_env_map(&maps.join("esplanade.exr")).expect("DWAB map reads");
    assert_eq!((map.width, map.height), (512, 256));
    assert!(rep.negative > 0, "the real file has negative values");
    assert!(map.pixels.iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
    let peak = map.pixels.iter().map(|p| (p.x + p.y + p.z) / 3.0).fold(0.0f32, f32::max);
    assert!(peak > 1e4, "peak {peak}");
}

#[test]
fn nan_and_infinite_pixels_are_replaced_and_counted() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (img, meta) = render(dir.path(), "v", &[]);
    let mut l = files::read_float_image(&img).expect("read");
    let n = l.image.pixels.len();
    for k in (0..n).step_by(7) {
        l.image.pixels[k] = Vec3::new(f32::NAN, f32::INFINITY, -1.0);
    }
    files::write_exr(&img, l.image.width, l.image.height, &l.image.pixels).expect("write");
    let out = dir.path().join("map.exr");
    let o = run(&["unwrap", "--view", &format!("{}:{}", img.display(), meta.display()), "--out", out.to_str().expect("utf-8"), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("replaced") && t.contains("v.exr"), "a warning names the file: {t}");
    let r = last_json(&o);
    let bad = r["views"][0]["sanitized"]["non_finite"].as_u64().expect("count");
    assert_eq!(bad as usize, 2 * n.div_ceil(7));
    assert_eq!(r["views"][0]["sanitized"]["negative"].as_u64(), Some(n.div_ceil(7) as u64));
    let l = files::read_float_image(&out).expect("output");
    assert!(l.image.pixels.iter().all(|p| p.is_finite()));
}

#[test]
fn bad_inputs_fail_clearly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (img, meta) = render(dir.path(), "v", &[]);
    let out = dir.path().join("o.exr");
    let out_s = out.to_str().expect("utf-8");
    let good_view = format!("{}:{}", img.display(), meta.display());
    let bad_meta = dir.path().join("bad.json");
    std::fs::write(&bad_meta, std::fs::read_to_string(&meta).expect("meta").replace("\"fx\":", "\"fx\": -1, \"was_fx\":")).expect("write");
    let wrong_size = dir.path().join("small.json");
    std::fs::write(&wrong_size, std::fs::read_to_string(&meta).expect("meta").replace("\"width\": 160", "\"width\": 100")).expect("write");
    let not_image = dir.path().join("junk.exr");
    std::fs::write(&not_image, b"definitely not an exr").expect("write");
    // A 2:1 map too small to compare with at 64 cells across.
    let small_map = dir.path().join("small-map.exr");
    files::write_exr(&small_map, 8, 4, &[Vec3::ONE; 32]).expect("write");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "unwrap".into(),
                "--view".into(),
                format!("{}:{}", dir.path().join("missing.exr").display(), meta.display()),
                "--out".into(),
                out_s.into(),
            ],
            "missing.exr",
        ),
        (
            vec!["unwrap".into(), "--view".into(), format!("{}:{}", img.display(), bad_meta.display()), "--out".into(), out_s.into()],
            "bad.json",
        ),
        (
            vec!["unwrap".into(), "--view".into(), format!("{}:{}", img.display(), wrong_size.display()), "--out".into(), out_s.into()],
            "says 100x120",
        ),
        (
            vec!["unwrap".into(), "--view".into(), format!("{}:{}", not_image.display(), meta.display()), "--out".into(), out_s.into()],
            "junk.exr",
        ),
        (vec!["unwrap".into(), "--view".into(), "no-colon-here".into(), "--out".into(), out_s.into()], "IMAGE:META"),
        (
            vec!["unwrap".into(), "--view".into(), good_view.clone(), "--deblur".into(), "-1".into(), "--out".into(), out_s.into()],
            "policy field `deblur` = -1 is out of range (0 to 4 pixel boxes)",
        ),
        (
            vec!["unwrap".into(), "--view".into(), good_view.clone(), "--deblur".into(), "NaN".into(), "--out".into(), out_s.into()],
            "`deblur` = NaN is out of range",
        ),
        (
            vec!["unwrap".into(), "--view".into(), good_view.clone(), "--policy".into(), "MV9".into(), "--out".into(), out_s.into()],
            "unknown policy",
        ),
        (
            vec!["unwrap".into(), "--view".into(), good_view.clone(), "--face-res".into(), "0".into(), "--out".into(), out_s.into()],
            "face_res",
        ),
        (
            vec!["unwrap".into(), "--view".into(), good_view.clone(), "--samples".into(), "-5".into(), "--out".into(), out_s.into()],
            "samples",
        ),
        (vec!["unwrap".into(), "--view".into(), good_view.clone(), "--width".into(), "7".into(), "--out".into(), out_s.into()], "--width"),
        (
            vec!["unwrap".into(), "--view".into(), good_view.clone(), "--blend".into(), "median".into(), "--out".into(), out_s.into()],
            "invalid value 'median' for '--blend <BLEND>'",
        ),
        (
            vec![
                "unwrap".into(),
                "--view".into(),
                good_view.clone(),
                "--out".into(),
                dir.path().join("no/such/dir/o.exr").display().to_string(),
            ],
            "o.exr",
        ),
        (
            vec!["render".into(), "--distance".into(), "0.01".into(), "--out".into(), dir.path().join("x").display().to_string()],
            "--distance",
        ),
        (
            vec!["render".into(), "--env".into(), img.display().to_string(), "--out".into(), dir.path().join("x").display().to_string()],
            "twice as wide",
        ),
        (
            vec![
                "demo".into(),
                "--env".into(),
                small_map.display().to_string(),
                "--out".into(),
                dir.path().join("d").display().to_string(),
            ],
            "small-map.exr: true map is 8x4; it must be W x W/2 with W a multiple of the comparison width 64",
        ),
    ];
    for (args, needle) in cases {
        let o = bin().args(&args).output().expect("runs");
        let t = text(&o);
        assert!(!o.status.success(), "{args:?} should fail: {t}");
        assert!(!t.contains("panicked"), "{args:?} panicked: {t}");
        assert!(t.contains(needle), "{args:?}: the error should mention `{needle}`: {t}");
        assert_causes_said_once(&String::from_utf8_lossy(&o.stderr));
    }
}

/// The error's "Caused by" lines (if any) say nothing its first line
/// already says: an error that quotes its cause is not printed twice.
fn assert_causes_said_once(stderr: &str) {
    let Some(first) = stderr.lines().find(|l| l.starts_with("Error: ")) else { return };
    for cause in stderr.lines().skip_while(|l| !l.starts_with("Caused by:")).skip(1) {
        let cause = cause.trim();
        assert!(cause.is_empty() || !first.contains(cause), "cause said twice:\n{stderr}");
    }
}

#[test]
fn a_view_that_misses_the_probe_says_so() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (img, meta) = render(dir.path(), "v", &[]);
    // Point the camera away from the probe: rotate 180 degrees about y.
    let text_meta = std::fs::read_to_string(&meta).expect("meta");
    let mut v: serde_json::Value = serde_json::from_str(&text_meta).expect("json");
    let r = v["world_from_camera"]["rotation"].as_array().expect("rotation").clone();
    let neg: Vec<serde_json::Value> = r
        .iter()
        .enumerate()
        .map(|(k, x)| {
            let f = x.as_f64().expect("number");
            // Negate columns 0 and 2 (a rotation by pi about the camera's y).
            serde_json::json!(if k % 3 == 1 { f } else { -f })
        })
        .collect();
    v["world_from_camera"]["rotation"] = serde_json::Value::Array(neg);
    std::fs::write(&meta, serde_json::to_string(&v).expect("json")).expect("write");
    let o = run(&[
        "unwrap",
        "--view",
        &format!("{}:{}", img.display(), meta.display()),
        "--out",
        dir.path().join("o.exr").to_str().expect("utf-8"),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("no samples to compose: view 0: the probe is not in the image"), "{}", text(&o));
}

#[test]
fn demo_runs_on_the_embedded_map() {
    let dir = tempfile::tempdir().expect("tempdir");
    let o = run(&["demo", "--views", "2", "--policy", "MV5", "--out", dir.path().to_str().expect("utf-8"), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    for f in ["truth.exr", "truth.png", "estimate.exr", "estimate.png", "sh.json", "view0.exr", "view0.json", "view1.exr"] {
        assert!(dir.path().join(f).exists(), "{f} written");
    }
    let r = last_json(&o);
    assert!(r["error"]["log_rmse"].as_f64().is_some() && r["plain_unwrap_error"]["log_rmse"].as_f64().is_some());
}

#[test]
fn radiance_hdr_maps_and_frames_are_read() {
    // A Radiance .hdr map written with the image crate (RGBE, 1% precision):
    // render from it, unwrap with it as the truth.
    let dir = tempfile::tempdir().expect("tempdir");
    let (w, h) = (128usize, 64usize);
    let map = gleam_core::sphere::EquirectMap::from_fn(w, h, |d| Vec3::new(0.5 + d.y.max(0.0) * 4.0, 0.5, 0.3 + 0.2 * d.x));
    let px: Vec<image::Rgb<f32>> = map.pixels.iter().map(|p| image::Rgb([p.x, p.y, p.z])).collect();
    let hdr = dir.path().join("room.hdr");
    let file = std::fs::File::create(&hdr).expect("create");
    image::codecs::hdr::HdrEncoder::new(std::io::BufWriter::new(file)).encode(&px, w, h).expect("encode");
    let (back, _) = files::read_env_map(&hdr).expect("reads .hdr");
    assert_eq!((back.width, back.height), (w, h));
    for (a, b) in back.pixels.iter().zip(&map.pixels) {
        assert!((*a - *b).abs().max_element() <= 0.02 * b.max_element(), "{a:?} vs {b:?}");
    }
    let hdr_s = hdr.to_str().expect("utf-8");
    let v = render(dir.path(), "v", &["--env", hdr_s]);
    let o = run(&[
        "unwrap",
        "--view",
        &format!("{}:{}", v.0.display(), v.1.display()),
        "--out",
        dir.path().join("o.exr").to_str().expect("utf-8"),
        "--truth",
        hdr_s,
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let r = last_json(&o);
    assert!(r["error"]["log_rmse"].as_f64().is_some_and(|x| x.is_finite() && x < 0.5), "{}", r["error"]);
}
