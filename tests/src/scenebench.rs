//! `gleam-sim scene-bench`: time per update with the scene-driven plan
//! against the full pipeline, in one run, and the error that matters for each
//! scene: SH irradiance error for the matte scene, prefiltered-map error at
//! the scene's roughness for the glossy one, full-map error for the mirror.
//!
//! Samples: 4 devices (or `--devices N`) around the probe (the classroom viewpoints, 320x240
//! frames, 4 x 4 rays a pixel), each contributing its frames within the
//! policy's age at 30 frames a second (at most 10 a device), sampled at the
//! plan's budget; the plan keeps at most its store capacity (the newest), the
//! full pipeline all of them. The full pipeline is what gleam does without a
//! scene: sample in the default order, compose a 128 px cubemap, project SH,
//! find the dominant light, and
//! (for the glossy scene's comparison) prefilter GGX levels every 0.1 from
//! 0.1 to 1.0.
//!
//! Times come from the room as given. Errors are measured on several turns
//! of the room about +Y under the devices ([`turn_shifts`]), and their mean
//! is reported: which of two estimates from one arrangement of samples is
//! lower is mostly chance (a small bright light falls on a sample or between
//! two), so one arrangement would decide nothing.

use crate::classroom::viewpoint;
use anyhow::Result;
use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::clock::NoClock;
use gleam_core::compose::ComposerKind;
use gleam_core::cubemap::{CubeGeometry, Cubemap};
use gleam_core::estimate::Estimator;
use gleam_core::metrics::{GroundTruth, COMPARISON_WIDTH};
use gleam_core::policy::Policy;
use gleam_core::prefilter::{mip_chain, prefilter_level};
use gleam_core::sampling::{sample_view, Sample, SampleOrder};
use gleam_core::scene::{Plan, Planner, Scene, PREFILTER_SAMPLES};
use gleam_core::sphere::EquirectMap;
use serde::Serialize;
use std::time::Instant;

/// The three scenes of the figures, for a room of `devices` devices.
#[must_use]
pub fn scenes(dynamic: bool, devices: usize) -> Vec<(&'static str, Scene)> {
    let l = if dynamic { "dynamic" } else { "static" };
    let n = devices;
    let parse = |t: String| Scene::from_json(&t).expect("built-in scenes are valid");
    vec![
        (
            "all matte",
            parse(format!(
                r#"{{"materials": [{{"name": "plaster", "roughness": 0.9}}, {{"name": "cloth", "roughness": [0.7, 1.0]}}], "lighting": "{l}", "devices": {n}}}"#
            )),
        ),
        (
            "mixed",
            parse(format!(
                r#"{{"materials": [{{"name": "plaster", "roughness": 0.9}}, {{"name": "brushed steel", "roughness": [0.3, 0.5], "metalness": 1}}], "lighting": "{l}", "devices": {n}, "dominant_light": true}}"#
            )),
        ),
        (
            "mirror-like",
            parse(format!(
                r#"{{"materials": [{{"name": "chrome", "roughness": 0.0, "metalness": 1}}], "lighting": "{l}", "devices": {n}}}"#
            )),
        ),
    ]
}

/// One row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Scene.
    pub scene: String,
    /// Dynamic lighting.
    pub dynamic: bool,
    /// Samples an update (scene plan).
    pub samples: usize,
    /// Plan: median ms per update.
    pub plan_ms: f64,
    /// Full pipeline (compose 128 + SH + light): median ms.
    pub full_ms: f64,
    /// Full pipeline plus GGX levels 0.1 to 1.0: median ms.
    pub full_prefilter_ms: f64,
    /// Which error: "SH irradiance max rel", "GGX level log RMSE", "map log RMSE".
    pub error_kind: String,
    /// Error of the plan: the mean over the turns of the room.
    pub plan_error: f64,
    /// Error of the full pipeline: the mean over the turns of the room.
    pub full_error: f64,
    /// How far the room was turned about +Y for each error, degrees.
    pub turn_degrees: Vec<f64>,
    /// Error of the plan on each turn.
    pub plan_errors: Vec<f64>,
    /// Error of the full pipeline on each turn.
    pub full_errors: Vec<f64>,
    /// The plan's sample order (the full pipeline samples in the default
    /// order, as gleam does without a scene).
    pub sample_order: String,
    /// Error of the full pipeline given the plan's samples instead (mean
    /// over the turns), when the plan samples in another order: tells what
    /// the plan's sampling gains from what its estimator gains.
    pub full_plan_sampling_error: Option<f64>,
    /// The same on each turn (empty when the orders agree).
    pub full_plan_sampling_errors: Vec<f64>,
    /// What the plan left out.
    pub omitted: Vec<String>,
}

impl Row {
    /// "static" or "dynamic".
    #[must_use]
    pub fn lighting(&self) -> &'static str {
        if self.dynamic {
            "dynamic"
        } else {
            "static"
        }
    }
}

/// On how many turns `plan` is lower than or equal to `other`.
#[must_use]
pub fn lower_or_equal(plan: &[f64], other: &[f64]) -> usize {
    plan.iter().zip(other).filter(|(p, o)| p <= o).count()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Rays a pixel side of the synthetic frames (4 x 4 a pixel, as
/// `estimator-error`): a sensor integrates over its pixel, and 2 x 2 rays
/// alias small bright lights (measured on the ten shared maps, 8 turns
/// each: mean SH irradiance error 0.29 for the plan and 0.24 for the full
/// pipeline with 2 x 2 rays, 0.10 and 0.09 with 8 x 8).
const SUPERSAMPLE: u32 = 4;

fn samples_for(env: &EquirectMap, policy: &Policy, devices: usize) -> Vec<Sample> {
    let frames = ((policy.max_age_ms as f64 / 33.3).ceil() as usize).clamp(1, 10);
    let mut views = Vec::new();
    for k in 0..devices {
        let vp = viewpoint(k, devices, (320, 240));
        let cap = capture(env, &vp.meta(), &CaptureOptions { supersample: SUPERSAMPLE, ..CaptureOptions::default() });
        let opts = policy.sampling(k as u32);
        if let Ok((s, _)) = sample_view(&cap.image, &cap.meta, &opts) {
            views.push(s);
        }
    }
    // Frames arrive interleaved in time, as in a room: frame f of every
    // device before frame f + 1 of any (so a store that keeps the newest
    // keeps some of every device).
    // Each frame is stamped with its capture time, 33 ms apart.
    let mut out = Vec::new();
    for f in 0..frames {
        for s in &views {
            out.extend(s.iter().map(|x| Sample { timestamp_ms: 33 * f as i64, ..*x }));
        }
    }
    out
}

fn cube_of(env: &EquirectMap, res: usize) -> Cubemap {
    let g = CubeGeometry::new(res);
    let mut m = Cubemap::filled(res, gleam_core::glam::Vec3::ZERO);
    for (k, d) in g.dirs.iter().enumerate() {
        m.texels[k] = env.sample(*d);
    }
    m
}

fn level_log_rmse(a: &Cubemap, b: &Cubemap) -> f64 {
    let g = CubeGeometry::new(a.res);
    let (mut s, mut w) = (0.0, 0.0);
    let mean = b.texels.iter().map(|t| f64::from(gleam_core::geom::luminance(*t))).sum::<f64>() / b.texels.len() as f64;
    let eps = 1e-3 * mean;
    for k in 0..a.texels.len() {
        let o = f64::from(g.solid_angle_of(k));
        let la = (f64::from(gleam_core::geom::luminance(a.texels[k])).max(0.0) + eps).ln();
        let lb = (f64::from(gleam_core::geom::luminance(b.texels[k])).max(0.0) + eps).ln();
        s += o * (la - lb).powi(2);
        w += o;
    }
    (s / w).sqrt()
}

/// The map turned about +Y by `shift` whole columns (`360 * shift / width`
/// degrees): the room turned under the devices, exactly (no resampling).
#[must_use]
pub fn turned(env: &EquirectMap, shift: usize) -> EquirectMap {
    let w = env.width;
    let mut out = env.clone();
    if w == 0 {
        return out;
    }
    for (src, dst) in env.pixels.chunks_exact(w).zip(out.pixels.chunks_exact_mut(w)) {
        for (i, p) in src.iter().enumerate() {
            dst[(i + shift) % w] = *p;
        }
    }
    out
}

/// The column shifts of `rotations` turns of the room, evenly over the
/// `360° / devices` that the devices' symmetry leaves (0 first).
#[must_use]
pub fn turn_shifts(width: usize, rotations: usize, devices: usize) -> Vec<usize> {
    let k = rotations.max(1);
    (0..k).map(|r| (r * width) / (devices.max(1) * k)).collect()
}

/// Both estimates of one scene on one turn of the room.
struct Turn {
    /// Error of the plan.
    plan: f64,
    /// Error of the full pipeline.
    full: f64,
    /// Error of the full pipeline on the plan's sampling (when it differs).
    full_plan_sampling: Option<f64>,
}

/// One room's samples and both pipelines, set up for a plan.
struct Rig {
    /// What the plan's store holds: at most `capacity` samples, the newest
    /// (the last added).
    samples: Vec<Sample>,
    /// Every sample the devices sent without a scene, in the default order
    /// (the full pipeline sees them all).
    full_samples: Vec<Sample>,
    /// Every sample the devices sent under the plan's sampling, when it
    /// differs from the default (its order): the full pipeline is also run on
    /// them, so that the table tells the plan's sampling from its estimator.
    plan_sampling: Option<Vec<Sample>>,
    /// The scene-driven plan.
    planner: Planner,
    /// The full pipeline: the plan's policy at 128 px.
    full: Estimator,
}

impl Rig {
    /// Samples of `env` under `plan` from `devices` devices, and both
    /// pipelines.
    fn new(env: &EquirectMap, plan: &Plan, devices: usize) -> Rig {
        let plan_all = samples_for(env, &plan.policy, devices);
        let samples = plan_all[plan_all.len().saturating_sub(plan.policy.capacity)..].to_vec();
        let mut full_policy = plan.policy;
        full_policy.face_res = 128;
        // Without a scene, gleam samples in the default order.
        full_policy.order = SampleOrder::default();
        let (full_samples, plan_sampling) = if plan.policy.order == full_policy.order {
            (plan_all, None)
        } else {
            (samples_for(env, &full_policy, devices), Some(plan_all))
        };
        Rig {
            samples,
            full_samples,
            plan_sampling,
            planner: Planner::new(plan.clone(), ComposerKind::Fast),
            full: Estimator::new(full_policy, ComposerKind::Fast),
        }
    }
}

/// The error that matters for scene `name`, plan against full pipeline, on
/// `rig`'s samples of `env` (one update each, untimed).
fn errors(env: &EquirectMap, rig: &mut Rig, name: &str, plan: &Plan) -> Result<(&'static str, Turn)> {
    let truth = GroundTruth::new(env.clone(), COMPARISON_WIDTH)?;
    let p = rig.planner.estimate(&rig.samples, &mut NoClock)?;
    let f = rig.full.estimate(&rig.full_samples, 0, &mut NoClock)?;
    let fp = match &rig.plan_sampling {
        Some(s) => Some(rig.full.estimate(s, 0, &mut NoClock)?),
        None => None,
    };
    Ok(match name {
        "all matte" => (
            "SH irradiance max rel",
            Turn {
                plan: p.sh.as_ref().map_or(f64::NAN, |sh| f64::from(truth.sh_irradiance_error(sh))),
                full: f64::from(truth.sh_irradiance_error(&f.sh)),
                full_plan_sampling: fp.map(|e| f64::from(truth.sh_irradiance_error(&e.sh))),
            },
        ),
        "mixed" => {
            let truth_chain = mip_chain(&cube_of(env, 128));
            let (r, res) = plan.outputs.prefiltered.first().copied().unwrap_or((0.3, 16));
            let t_level = prefilter_level(&truth_chain, r, res, PREFILTER_SAMPLES);
            let p_level = p.prefiltered.first().map(|l| l.1.clone());
            let f_level = prefilter_level(&mip_chain(&f.composition.cubemap), r, res, PREFILTER_SAMPLES);
            (
                "GGX level log RMSE (roughness of the smoothest glossy level)",
                Turn {
                    plan: p_level.map_or(f64::NAN, |l| level_log_rmse(&l, &t_level)),
                    full: level_log_rmse(&f_level, &t_level),
                    full_plan_sampling: fp
                        .map(|e| level_log_rmse(&prefilter_level(&mip_chain(&e.composition.cubemap), r, res, PREFILTER_SAMPLES), &t_level)),
                },
            )
        }
        _ => (
            "map log RMSE",
            Turn {
                plan: p.cubemap.as_ref().map_or(f64::NAN, |c| f64::from(truth.evaluate_cubemap(c).log_rmse)),
                full: f64::from(truth.evaluate_cubemap(&f.composition.cubemap).log_rmse),
                full_plan_sampling: fp.map(|e| f64::from(truth.evaluate_cubemap(&e.composition.cubemap).log_rmse)),
            },
        ),
    })
}

/// Median update times of the plan, the full pipeline and the full pipeline
/// with GGX levels 0.1 to 1.0, over `reps` updates on `rig`'s samples.
fn times(rig: &mut Rig, reps: usize) -> Result<(f64, f64, f64)> {
    let Rig { samples, full_samples, planner, full, .. } = rig;
    let (mut tp, mut tf, mut tfp) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        std::hint::black_box(planner.estimate(samples, &mut NoClock)?);
        tp.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let f = full.estimate(full_samples, 0, &mut NoClock)?;
        tf.push(t.elapsed().as_secs_f64() * 1e3);
        let chain = mip_chain(&f.composition.cubemap);
        for r in 1..=10 {
            let r = r as f32 / 10.0;
            std::hint::black_box(prefilter_level(&chain, r, 16, PREFILTER_SAMPLES));
        }
        tfp.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok((median(tp), median(tf), median(tfp)))
}

/// What [`run`] measures.
#[derive(Debug, Clone)]
pub struct BenchOptions<'a> {
    /// Timed updates of each (the room as given; the median is reported).
    pub reps: usize,
    /// Turns of the room on which each error is measured (see
    /// [`turn_shifts`]; their mean is reported, and each is kept).
    pub rotations: usize,
    /// Only the scenes whose name contains this (all when `None`).
    pub only: Option<&'a str>,
    /// Samples per list for every plan instead of its own (both pipelines
    /// sample at it; the plan's store then holds at least one list of every
    /// device).
    pub samples: Option<usize>,
    /// Devices in the room (the classroom viewpoints), also the scenes'
    /// `devices`.
    pub devices: usize,
}

/// Runs the figures on `env` as `opts` says.
pub fn run(env: &EquirectMap, opts: &BenchOptions<'_>) -> Result<Vec<Row>> {
    let BenchOptions { reps, rotations, only, samples, devices } = *opts;
    let shifts = turn_shifts(env.width, rotations, devices);
    // Turn 0 is the room as given: it is timed, and its rig is reused.
    let turns: Vec<EquirectMap> = shifts.iter().skip(1).map(|&s| turned(env, s)).collect();
    let mut rows = Vec::new();
    for dynamic in [false, true] {
        for (name, scene) in scenes(dynamic, devices) {
            if only.is_some_and(|o| !name.contains(o)) {
                continue;
            }
            let mut plan = Plan::for_scene(&scene);
            if let Some(n) = samples {
                plan.policy.samples_per_list = n;
                plan.policy.capacity = plan.policy.capacity.max(n.saturating_mul(scene.devices));
            }
            let mut rig = Rig::new(env, &plan, devices);
            let (plan_ms, full_ms, full_prefilter_ms) = times(&mut rig, reps)?;
            let samples = rig.samples.len();
            let (kind, e) = errors(env, &mut rig, name, &plan)?;
            let (mut plan_errors, mut full_errors, mut full_plan_sampling_errors) = (vec![e.plan], vec![e.full], vec![]);
            full_plan_sampling_errors.extend(e.full_plan_sampling);
            for t in &turns {
                let (_, e) = errors(t, &mut Rig::new(t, &plan, devices), name, &plan)?;
                plan_errors.push(e.plan);
                full_errors.push(e.full);
                full_plan_sampling_errors.extend(e.full_plan_sampling);
            }
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            rows.push(Row {
                scene: name.into(),
                dynamic,
                samples,
                plan_ms,
                full_ms,
                full_prefilter_ms,
                error_kind: kind.into(),
                plan_error: mean(&plan_errors),
                full_error: mean(&full_errors),
                turn_degrees: shifts.iter().map(|&s| 360.0 * s as f64 / env.width.max(1) as f64).collect(),
                full_plan_sampling_error: (!full_plan_sampling_errors.is_empty()).then(|| mean(&full_plan_sampling_errors)),
                plan_errors,
                full_errors,
                full_plan_sampling_errors,
                sample_order: plan.policy.order.name().into(),
                omitted: plan.omitted.clone(),
            });
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::{turn_shifts, turned};
    use gleam_core::glam::Vec3;
    use gleam_core::sphere::EquirectMap;

    #[test]
    fn a_quarter_turn_moves_each_direction_by_90_degrees_about_y() {
        // A map that tells directions apart: its value is the direction.
        let env = EquirectMap::from_fn(64, 32, |d| d + Vec3::splat(2.0));
        let quarter = turned(&env, 16);
        for d in [Vec3::new(1.0, 0.2, 0.1), Vec3::new(-0.3, -0.5, 0.8), Vec3::new(0.1, 0.9, -0.4)] {
            let d = d.normalize();
            // Turning the room by +90° about +Y (u grows by 1/4) takes what
            // was at `d` to `R d`, R the rotation that takes -Z to +X.
            let r = Vec3::new(-d.z, d.y, d.x);
            let diff = (quarter.sample(r) - env.sample(d)).abs().max_element();
            assert!(diff < 1e-3, "{d} -> {r}: {diff}");
        }
        assert_eq!(turned(&env, 64).pixels, env.pixels);
        assert_eq!(turned(&quarter, 48).pixels, env.pixels);
    }

    #[test]
    fn turns_cover_a_quarter_circle_from_zero() {
        assert_eq!(turn_shifts(512, 8, 4), vec![0, 16, 32, 48, 64, 80, 96, 112]);
        assert_eq!(turn_shifts(512, 1, 4), vec![0]);
        assert_eq!(turn_shifts(512, 0, 4), vec![0]);
        // One device: the whole circle.
        assert_eq!(turn_shifts(512, 4, 1), vec![0, 128, 256, 384]);
    }
}
