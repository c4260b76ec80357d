//! `gleam-sim scene-bench`: time per update with the scene-driven plan
//! against the full pipeline, in one run, and the error that matters for each
//! scene: SH irradiance error for the matte scene, prefiltered-map error at
//! the scene's roughness for the glossy one, full-map error for the mirror.
//!
//! Samples: 4 devices around the probe (the classroom viewpoints), each
//! contributing its frames within the policy's age at 30 frames a second
//! (at most 10 a device), sampled at the plan's budget; the plan keeps at
//! most its store capacity (the newest), the full pipeline all of them. The full pipeline
//! is what gleam does without a scene: compose a 128 px cubemap, project SH,
//! find the dominant light, and (for the glossy scene's comparison) prefilter
//! GGX levels every 0.1 from 0.1 to 1.0.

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
use gleam_core::sampling::{sample_view, Sample};
use gleam_core::scene::{Plan, Planner, Scene, PREFILTER_SAMPLES};
use gleam_core::sphere::EquirectMap;
use serde::Serialize;
use std::time::Instant;

/// The three scenes of the figures.
#[must_use]
pub fn scenes(dynamic: bool) -> Vec<(&'static str, Scene)> {
    let l = if dynamic { "dynamic" } else { "static" };
    let parse = |t: String| Scene::from_json(&t).expect("built-in scenes are valid");
    vec![
        (
            "all matte",
            parse(format!(
                r#"{{"materials": [{{"name": "plaster", "roughness": 0.9}}, {{"name": "cloth", "roughness": [0.7, 1.0]}}], "lighting": "{l}", "devices": 4}}"#
            )),
        ),
        (
            "mixed",
            parse(format!(
                r#"{{"materials": [{{"name": "plaster", "roughness": 0.9}}, {{"name": "brushed steel", "roughness": [0.3, 0.5], "metalness": 1}}], "lighting": "{l}", "devices": 4, "dominant_light": true}}"#
            )),
        ),
        (
            "mirror-like",
            parse(format!(r#"{{"materials": [{{"name": "chrome", "roughness": 0.0, "metalness": 1}}], "lighting": "{l}", "devices": 4}}"#)),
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
    /// Error of the plan.
    pub plan_error: f64,
    /// Error of the full pipeline.
    pub full_error: f64,
    /// What the plan left out.
    pub omitted: Vec<String>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn samples_for(env: &EquirectMap, policy: &Policy) -> Vec<Sample> {
    let frames = ((policy.max_age_ms as f64 / 33.3).ceil() as usize).clamp(1, 10);
    let mut views = Vec::new();
    for k in 0..4 {
        let vp = viewpoint(k, 4, (320, 240));
        let cap = capture(env, &vp.meta(), &CaptureOptions { supersample: 2, ..CaptureOptions::default() });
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

/// Runs the figures on `env`, `reps` timed repetitions each.
/// Runs the scenes whose name contains `only` (all when `None`).
pub fn run(env: &EquirectMap, reps: usize, only: Option<&str>) -> Result<Vec<Row>> {
    let truth = GroundTruth::new(env.clone(), COMPARISON_WIDTH)?;
    let truth_cube = cube_of(env, 128);
    let truth_chain = mip_chain(&truth_cube);
    let mut rows = Vec::new();
    for dynamic in [false, true] {
        for (name, scene) in scenes(dynamic) {
            if only.is_some_and(|o| !name.contains(o)) {
                continue;
            }
            let plan = Plan::for_scene(&scene);
            let mut samples = samples_for(env, &plan.policy);
            // The store holds at most `capacity` samples, the newest (the last added).
            if samples.len() > plan.policy.capacity {
                samples.drain(..samples.len() - plan.policy.capacity);
            }
            let mut planner = Planner::new(plan.clone(), ComposerKind::Fast);
            let mut full_policy = plan.policy;
            full_policy.face_res = 128;
            // The full pipeline sees every sample the devices sent.
            let full_samples = samples_for(env, &plan.policy);
            let mut full = Estimator::new(full_policy, ComposerKind::Fast);
            let (mut tp, mut tf, mut tfp) = (Vec::new(), Vec::new(), Vec::new());
            let mut last_plan = None;
            let mut last_full = None;
            for _ in 0..reps.max(1) {
                let t = Instant::now();
                let e = planner.estimate(&samples, &mut NoClock)?;
                tp.push(t.elapsed().as_secs_f64() * 1e3);
                last_plan = Some(e);
                let t = Instant::now();
                let f = full.estimate(&full_samples, 0, &mut NoClock)?;
                tf.push(t.elapsed().as_secs_f64() * 1e3);
                let chain = mip_chain(&f.composition.cubemap);
                for r in 1..=10 {
                    let r = r as f32 / 10.0;
                    std::hint::black_box(prefilter_level(&chain, r, 16, PREFILTER_SAMPLES));
                }
                tfp.push(t.elapsed().as_secs_f64() * 1e3);
                last_full = Some(f);
            }
            let (Some(p), Some(f)) = (last_plan, last_full) else { continue };
            let (kind, pe, fe) = match name {
                "all matte" => (
                    "SH irradiance max rel",
                    p.sh.as_ref().map_or(f64::NAN, |sh| f64::from(truth.sh_irradiance_error(sh))),
                    f64::from(truth.sh_irradiance_error(&f.sh)),
                ),
                "mixed" => {
                    let (r, res) = plan.outputs.prefiltered.first().copied().unwrap_or((0.3, 16));
                    let t_level = prefilter_level(&truth_chain, r, res, PREFILTER_SAMPLES);
                    let p_level = p.prefiltered.first().map(|l| l.1.clone());
                    let f_level = prefilter_level(&mip_chain(&f.composition.cubemap), r, res, PREFILTER_SAMPLES);
                    (
                        "GGX level log RMSE (roughness of the smoothest glossy level)",
                        p_level.map_or(f64::NAN, |l| level_log_rmse(&l, &t_level)),
                        level_log_rmse(&f_level, &t_level),
                    )
                }
                _ => (
                    "map log RMSE",
                    p.cubemap.as_ref().map_or(f64::NAN, |c| f64::from(truth.evaluate_cubemap(c).log_rmse)),
                    f64::from(truth.evaluate_cubemap(&f.composition.cubemap).log_rmse),
                ),
            };
            rows.push(Row {
                scene: name.into(),
                dynamic,
                samples: samples.len(),
                plan_ms: median(tp),
                full_ms: median(tf),
                full_prefilter_ms: median(tfp),
                error_kind: kind.into(),
                plan_error: pe,
                full_error: fe,
                omitted: plan.omitted.clone(),
            });
        }
    }
    Ok(rows)
}
