//! N simulated viewpoints through the real host and peers (QUIC on
//! 127.0.0.1): multi-view merging, ages, late joining, clock skew.

use gleam_core::compose::ComposerKind;
use gleam_core::policy::Policy;
use gleam_sim::classroom::{run, ClassroomConfig, ClassroomReport};
use std::time::Duration;

fn env() -> gleam_core::sphere::EquirectMap {
    let (m, _) =
        gleam_peer::files::decode_env_exr(gleam_peer::DEFAULT_ENV_EXR, std::path::Path::new("default-env.exr")).expect("embedded map");
    m
}

fn config(n: usize, seconds: f64) -> ClassroomConfig {
    let mut c = ClassroomConfig::new(env(), "default");
    c.viewpoints = n;
    // MV5's figures with a slower update, so 8 peers composing in a debug
    // test build on 2 cores still keep up.
    c.policy = Policy::custom(2000, 400, 64);
    c.policy.update_interval_ms = 100;
    c.composer = ComposerKind::Fast;
    c.duration = Duration::from_secs_f64(seconds);
    c.frame_size = (240, 180);
    c
}

fn every_peer_has_every_source(r: &ClassroomReport) {
    for p in &r.peers {
        assert_eq!(p.samples_by_source.len(), r.viewpoints, "{} uses samples of every peer: {:?}", p.name, p.samples_by_source);
    }
}

#[test]
fn more_viewpoints_cover_more_and_err_less() {
    let mut results = Vec::new();
    for n in [1, 2, 4, 8] {
        let r = run(&config(n, 2.5)).expect("classroom runs");
        assert_eq!(r.peers.len(), n);
        every_peer_has_every_source(&r);
        for p in &r.peers {
            assert!(p.error.is_some(), "{} has an estimate", p.name);
            assert!(p.freshness_ms <= 400 + 150, "{}: only samples within the age bound are used: {} ms", p.name, p.freshness_ms);
        }
        assert_eq!(r.host.totals.rejected, 0);
        println!("N = {n}: mean log RMSE {:.4}, mean coverage {:.3}", r.mean_log_rmse(), r.mean_coverage());
        results.push((n, r.mean_log_rmse(), r.mean_coverage()));
    }
    for w in results.windows(2) {
        assert!(w[1].2 > w[0].2, "coverage grows with viewpoints: {results:?}");
    }
    assert!(results[3].1 < results[0].1 && results[2].1 < results[0].1, "whole-sphere error falls with viewpoints: {results:?}");
}

#[test]
fn after_the_lamp_switches_old_samples_stop_contributing() {
    let mut c = config(3, 5.0);
    c.dynamic = true;
    let r = run(&c).expect("classroom runs");
    assert_eq!(r.lighting.len(), 2);
    for p in &r.peers {
        assert_eq!(p.recovery_ms.len(), 2);
        for (i, rec) in p.recovery_ms.iter().enumerate() {
            let ms = rec.unwrap_or_else(|| panic!("{}: error never recovered after switch {i}", p.name));
            // Samples older than the age (400 ms) are gone by then; allow an
            // update interval, the relay and the scoring period on top.
            assert!(ms <= 400.0 + 2.0 * 100.0 + 150.0, "{}: recovery after switch {i} took {ms} ms", p.name);
        }
    }
}

#[test]
fn a_late_joiner_converges() {
    let mut c = config(4, 4.0);
    c.late_join = Some((3, Duration::from_millis(2000)));
    let r = run(&c).expect("classroom runs");
    every_peer_has_every_source(&r);
    let late = r.peers.iter().find(|p| p.name == "student-3").expect("late joiner");
    let early: Vec<f32> = r.peers.iter().filter(|p| p.name != "student-3").filter_map(|p| p.error.map(|e| e.log_rmse)).collect();
    let mean = early.iter().sum::<f32>() / early.len() as f32;
    let e = late.error.expect("late joiner has an estimate").log_rmse;
    assert!(e <= mean * 1.25, "late joiner's error {e} vs the others' {mean}");
}

#[test]
fn clocks_seconds_apart_merge_the_same() {
    let mut c = config(4, 3.0);
    c.clock_offsets_ms = vec![0, 5_000, -3_000, 9_000];
    let skewed = run(&c).expect("classroom runs");
    every_peer_has_every_source(&skewed);
    let straight = run(&config(4, 3.0)).expect("classroom runs");
    let (a, b) = (skewed.mean_log_rmse(), straight.mean_log_rmse());
    assert!((a - b).abs() <= 0.1 * b, "skewed clocks {a} vs synchronised {b}");
    for p in &skewed.peers {
        assert!(p.freshness_ms <= 400 + 150, "{}: ages are consistent: freshness {}", p.name, p.freshness_ms);
    }
}

#[test]
fn eight_bit_frames_have_their_clipped_light_recovered() {
    // Phones record 8-bit frames: with lab's lamps clipped, the peers'
    // estimates are nearer the truth with the halo recovery (the default)
    // than with the clipped pixels at their bound (measured at 1280x720:
    // SH error 0.62 against 0.80, log 0.23 against 0.32).
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/envmaps/lab.exr");
    if !path.exists() {
        eprintln!("skipping: {} is not present", path.display());
        return;
    }
    let (lab, _) = gleam_peer::files::read_env_map(&path).expect("lab.exr");
    let mut errors = Vec::new();
    for clip in [gleam_core::declip::ClipMode::Halo, gleam_core::declip::ClipMode::Bound] {
        let mut c = config(2, 2.5);
        c.env = lab.clone();
        c.frame_size = (480, 360);
        c.ldr_exposure = Some(gleam_sim::eval::auto_exposure(&lab));
        c.policy.clip = clip;
        let r = run(&c).expect("classroom runs");
        every_peer_has_every_source(&r);
        let sh: f64 =
            r.peers.iter().map(|p| f64::from(p.error.as_ref().expect("an estimate").sh_max_rel)).sum::<f64>() / r.peers.len() as f64;
        println!("{}: mean log RMSE {:.4}, mean SH max rel {sh:.4}", clip.name(), r.mean_log_rmse());
        errors.push((r.mean_log_rmse(), sh));
    }
    let (halo, bound) = (errors[0], errors[1]);
    assert!(halo.1 < bound.1 && halo.0 < bound.0, "halo {halo:?} against bound {bound:?}");
}
