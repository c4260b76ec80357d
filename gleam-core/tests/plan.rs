//! Thread planning: the plan follows the clock it is given.

mod common;

use common::sample;
use gleam_core::clock::{Clock, NoClock};
use gleam_core::compose::fast::FastComposer;
use gleam_core::compose::plan::{plan_threads, PlanError, PLAN_BURST, PLAN_MARGIN};
use gleam_core::compose::{Blend, ComposeError, ComposeParams, Composer, Composition, FillMode};
use gleam_core::glam::Vec3;
use gleam_core::rng::Rng;
use gleam_core::sampling::Sample;

/// A clock that plays back a script of composition times: the planner
/// reads it exactly twice a burst of [`PLAN_BURST`] compositions, in rounds
/// of thread counts 1, 2, ..., so read `2 k` starts burst `k` and read
/// `2 k + 1` ends it, [`PLAN_BURST`] times the scripted time later.
struct Script {
    /// Milliseconds of each composition, per round, per thread count.
    ms: Vec<Vec<f64>>,
    /// Reads so far.
    reads: usize,
    /// Seconds at the last read.
    now: f64,
}

impl Clock for Script {
    fn now_s(&mut self) -> f64 {
        let k = self.reads / 2;
        if self.reads % 2 == 1 {
            let per_round = self.ms[0].len();
            self.now += self.ms[k / per_round][k % per_round] * 1e-3 * PLAN_BURST as f64;
        }
        self.reads += 1;
        self.now
    }
}

fn workload() -> Vec<Sample> {
    let mut rng = Rng::new(5);
    (0..3000)
        .filter_map(|_| {
            let d = Vec3::new(rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5).try_normalize()?;
            Some(sample(d, Vec3::splat(0.5 + d.y)))
        })
        .collect()
}

fn params() -> ComposeParams {
    ComposeParams { face_res: 64, radius: 2.0, sharpness: 0.0, fill: FillMode::Pyramid, blend: Blend::Linear }
}

#[test]
fn the_plan_takes_the_count_the_clock_says_is_fastest() {
    let s = workload();
    // Two threads at about half the time of one; one slow spell (50 ms)
    // that the median leaves out.
    let mut clock =
        Script { ms: vec![vec![1.0, 50.0], vec![1.0, 0.5], vec![1.2, 0.6], vec![0.9, 0.4], vec![1.1, 0.5]], reads: 0, now: 0.0 };
    let plan = plan_threads(&s, &params(), 2, 5, &mut clock).expect("plan");
    assert_eq!(clock.reads, 20, "two reads a burst");
    assert_eq!(plan.threads, 2);
    assert_eq!(plan.rounds, 5);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(close(plan.median_ms[0], 1.0) && close(plan.median_ms[1], 0.5), "{:?}", plan.median_ms);

    // Slower with two: one.
    let mut clock = Script { ms: vec![vec![1.0, 1.0], vec![1.0, 1.3], vec![1.0, 1.4]], reads: 0, now: 0.0 };
    assert_eq!(plan_threads(&s, &params(), 2, 3, &mut clock).expect("plan").threads, 1);

    // Faster, but within the margin: one.
    let t2 = 0.5 * (1.0 + PLAN_MARGIN);
    let mut clock = Script { ms: vec![vec![1.0, 1.0], vec![1.0, t2], vec![1.0, t2]], reads: 0, now: 0.0 };
    assert_eq!(plan_threads(&s, &params(), 2, 3, &mut clock).expect("plan").threads, 1);

    // Three counts: the third judged against the best of the first two.
    let mut clock = Script { ms: vec![vec![1.0, 1.0, 1.0], vec![1.0, 0.7, 0.68]], reads: 0, now: 0.0 };
    assert_eq!(plan_threads(&s, &params(), 3, 2, &mut clock).expect("plan").threads, 2);
}

#[test]
fn a_plan_without_times_or_work_is_an_error() {
    let s = workload();
    assert_eq!(plan_threads(&s, &params(), 2, 3, &mut NoClock), Err(PlanError::Clock));
    // A clock too coarse to time one count is no plan either (not a win
    // for that count).
    let mut coarse = Script { ms: vec![vec![1.0, 0.0], vec![1.0, 0.0], vec![1.0, 0.0]], reads: 0, now: 0.0 };
    assert_eq!(plan_threads(&s, &params(), 2, 3, &mut coarse), Err(PlanError::Clock));
    assert_eq!(plan_threads(&s, &params(), 2, 0, &mut NoClock), Err(PlanError::Empty { rounds: 0, max_threads: 2 }));
    assert_eq!(plan_threads(&s, &params(), 0, 3, &mut NoClock), Err(PlanError::Empty { rounds: 3, max_threads: 0 }));
    assert_eq!(plan_threads(&[], &params(), 2, 3, &mut NoClock), Err(PlanError::Compose(ComposeError::NoSamples)));
    let bad = ComposeParams { face_res: 0, ..params() };
    assert_eq!(plan_threads(&s, &bad, 2, 3, &mut NoClock), Err(PlanError::Compose(ComposeError::FaceRes(0))));
}

#[test]
fn the_planned_composer_composes_what_one_thread_does() {
    // Whatever the plan chose, the output is the one-thread output: the
    // plan changes time only (here, with a real workload and a clock that
    // makes more threads win).
    let s = workload();
    let p = ComposeParams { face_res: 128, ..params() };
    let mut clock = Script { ms: vec![vec![1.0, 1.0, 1.0], vec![1.0, 0.6, 0.3]], reads: 0, now: 0.0 };
    let plan = plan_threads(&s, &p, 3, 2, &mut clock).expect("plan");
    assert_eq!(plan.threads, 3);
    let (mut a, mut b) = (Composition::empty(), Composition::empty());
    FastComposer::with_threads(1).compose_into(&s, &p, &mut NoClock, &mut a).expect("one thread");
    FastComposer::with_threads(plan.threads).compose_into(&s, &p, &mut NoClock, &mut b).expect("planned");
    assert!(a.cubemap.texels.iter().zip(&b.cubemap.texels).all(|(x, y)| x.to_array().map(f32::to_bits) == y.to_array().map(f32::to_bits)));
    assert_eq!(a.reached, b.reached);
}
