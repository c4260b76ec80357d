//! `gleam-host` as a teacher runs it: what it prints, that the fingerprint
//! and secret survive a restart, SIGTERM, and clear errors for bad arguments.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn start(state: &std::path::Path, extra: &[&str]) -> (std::process::Child, Vec<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_gleam-host"))
        .args(["--bind", "127.0.0.1:0", "--no-mdns", "--state-dir"])
        .arg(state)
        .args(extra)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let out = child.stdout.take().expect("stdout");
    let mut lines = Vec::new();
    for l in BufReader::new(out).lines().take(8) {
        let l = l.expect("line");
        let done = l.contains("mDNS:");
        lines.push(l);
        if done {
            break;
        }
    }
    (child, lines)
}

fn value(lines: &[String], key: &str) -> String {
    lines.iter().find_map(|l| l.trim().strip_prefix(key).map(|v| v.trim().to_string())).unwrap_or_else(|| panic!("no `{key}` in {lines:?}"))
}

fn sigterm(child: &mut std::process::Child) -> std::process::ExitStatus {
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(s) = child.try_wait().expect("wait") {
            return s;
        }
        assert!(Instant::now() < deadline, "the host did not stop within 10 s of SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn prints_what_a_teacher_needs_and_keeps_its_identity_across_restarts() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (mut a, la) = start(dir.path(), &["--room", "physics-lab"]);
    assert!(value(&la, "address:").starts_with("127.0.0.1:"), "{la:?}");
    assert_eq!(value(&la, "room:"), "physics-lab");
    let secret = value(&la, "secret:");
    let fp = value(&la, "fingerprint:");
    assert_eq!(fp.len(), 64, "{fp}");
    assert!(secret.len() >= 12, "{secret}");
    assert!(la.iter().any(|l| l.contains(&format!("--fingerprint {}", &fp[..16]))), "{la:?}");
    let status = sigterm(&mut a);
    assert!(status.success(), "a clean exit on SIGTERM: {status:?}");
    let mut err = String::new();
    std::io::Read::read_to_string(&mut a.stderr.take().expect("stderr"), &mut err).expect("read");
    assert!(err.contains("shutting down") && err.contains("stopped"), "{err}");
    let (mut b, lb) = start(dir.path(), &["--room", "physics-lab"]);
    assert_eq!(value(&lb, "fingerprint:"), fp, "same certificate after a restart");
    assert_eq!(value(&lb, "secret:"), secret, "same secret after a restart");
    assert!(sigterm(&mut b).success());
}

#[test]
fn environment_configures_it_as_the_systemd_unit_does() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut child = Command::new(env!("CARGO_BIN_EXE_gleam-host"))
        .env("GLEAM_BIND", "127.0.0.1:0")
        .env("GLEAM_ROOM", "room-from-env")
        .env("GLEAM_NO_MDNS", "true")
        .env("GLEAM_STATE_DIR", dir.path())
        .env("GLEAM_SECRET", "a-fixed-secret")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    let out = child.stdout.take().expect("stdout");
    let lines: Vec<String> = BufReader::new(out).lines().take(8).map(|l| l.expect("line")).collect();
    assert_eq!(value(&lines, "room:"), "room-from-env");
    assert_eq!(value(&lines, "secret:"), "a-fixed-secret");
    assert!(sigterm(&mut child).success());
}

#[test]
fn bad_arguments_give_clear_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").expect("write");
    let long = "r".repeat(65);
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--room", &long], "--room must be 1 to 64 bytes"),
        (vec!["--max-peers", "0"], "--max-peers"),
        (vec!["--max-batch-samples", "100000"], "--max-batch-samples"),
        (vec!["--secret", "short"], "--secret must be at least 8"),
        (vec!["--bind", "not-an-address"], "--bind"),
        (vec!["--state-dir", file.to_str().expect("utf8")], "a-file"),
    ];
    for (args, want) in cases {
        let state = dir.path().join("s");
        let default_state: Vec<&str> =
            if args.contains(&"--state-dir") { vec![] } else { vec!["--state-dir", state.to_str().expect("utf8")] };
        let o = Command::new(env!("CARGO_BIN_EXE_gleam-host"))
            .args(["--no-mdns"])
            .args(if args.contains(&"--bind") { vec![] } else { vec!["--bind", "127.0.0.1:0"] })
            .args(&default_state)
            .args(&args)
            .output()
            .expect("runs");
        let s = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert!(!o.status.success(), "{args:?} accepted: {s}");
        assert!(s.contains(want) && !s.contains("panicked"), "{args:?}: expected `{want}` in {s}");
    }
}
