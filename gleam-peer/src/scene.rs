//! `gleam-peer unwrap --scene FILE`: compute only what the scene needs
//! (gleam-core's [`Plan`]), and say what was left out and why.

use crate::files::{self, FileError};
use crate::unwrap::{sample_views, ShFile, UnwrapError, UnwrapOptions};
use crate::InstantClock;
use gleam_core::compose::ComposerKind;
use gleam_core::metrics::{GroundTruth, COMPARISON_WIDTH};
use gleam_core::scene::{Plan, Planner, Scene, SceneError};
use gleam_core::sphere::EquirectMap;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Reads and checks a scene file; errors name the file.
pub fn read_scene(path: &Path) -> Result<Scene, FileError> {
    let text = std::fs::read_to_string(path).map_err(|source| FileError::Io { path: path.to_path_buf(), source })?;
    Scene::from_json(&text).map_err(|e: SceneError| FileError::Decode { path: path.to_path_buf(), reason: e.to_string() })
}

/// What a scene-driven unwrap did.
#[derive(Debug, Clone, Serialize)]
pub struct SceneReport {
    /// The plan.
    pub plan: Plan,
    /// Samples used.
    pub samples: usize,
    /// Samples left out by the plan's design (an SH-only plan fits only the
    /// newest lists of each source).
    pub samples_left_out: usize,
    /// Milliseconds: sampling, then the plan's stages (compose, SH, prefilter, light).
    pub sample_ms: f64,
    /// The plan's stage times.
    pub stage_ms: [f64; 4],
    /// Coverage of the composed map, if any.
    pub coverage: Option<f32>,
    /// SH irradiance error against the truth (`--truth`), when SH were computed.
    pub sh_max_rel: Option<f32>,
    /// Files written.
    pub outputs: Vec<PathBuf>,
    /// Outputs asked for but not needed by the scene (not written).
    pub not_written: Vec<PathBuf>,
}

/// Runs `unwrap` under a scene's plan: the plan's policy replaces `opts.policy`.
pub fn unwrap_scene(opts: &UnwrapOptions, scene: &Scene, composer: ComposerKind) -> Result<SceneReport, UnwrapError> {
    let plan = Plan::for_scene(scene);
    let mut loaded = Vec::new();
    for (img, meta) in &opts.views {
        loaded.push(files::read_view(img, meta)?);
    }
    let (live, _, _, _, sample_ms) = sample_views(&loaded, &plan.policy)?;
    let mut planner = Planner::new(plan.clone(), composer);
    let e = planner.estimate(&live, &mut InstantClock::new())?;
    let mut outputs = Vec::new();
    let mut not_written = Vec::new();
    if e.cubemap.is_none() {
        not_written.push(opts.out.clone());
        not_written.extend(opts.preview.clone());
    }
    if e.sh.is_none() {
        not_written.extend(opts.sh.clone());
    }
    if let Some(m) = &e.cubemap {
        let map = EquirectMap::from_cubemap(m, opts.width);
        files::write_exr(&opts.out, map.width, map.height, &map.pixels)?;
        outputs.push(opts.out.clone());
        if let Some(p) = &opts.preview {
            files::write_png_srgb8(p, map.width, map.height, &files::preview_srgb8(&map.pixels))?;
            outputs.push(p.clone());
        }
    }
    let stem = opts.out.file_stem().and_then(|s| s.to_str()).unwrap_or("map");
    for (r, level) in &e.prefiltered {
        let p = opts.out.with_file_name(prefiltered_name(stem, *r));
        write_prefiltered(&p, level, opts.width)?;
        outputs.push(p);
    }
    if let (Some(p), Some(sh)) = (&opts.sh, &e.sh) {
        files::write_json(p, &ShFile::new(sh))?;
        outputs.push(p.clone());
    }
    let sh_max_rel = match (&opts.truth, &e.sh) {
        (Some(t), Some(sh)) => {
            let (map, _) = files::read_env_map(t)?;
            let gt = GroundTruth::new(map, COMPARISON_WIDTH).map_err(|source| UnwrapError::Truth { path: t.clone(), source })?;
            Some(gt.sh_irradiance_error(sh))
        }
        _ => None,
    };
    Ok(SceneReport {
        plan,
        samples: e.samples_used,
        samples_left_out: e.samples_left_out,
        sample_ms,
        stage_ms: e.times_ms,
        coverage: e.coverage,
        sh_max_rel,
        outputs,
        not_written,
    })
}

/// File name of the GGX level of roughness `r` beside a map named `stem`.
#[must_use]
pub fn prefiltered_name(stem: &str, r: f32) -> String {
    format!("{stem}-ggx-{r:.2}.exr")
}

/// Writes a GGX level as an equirectangular EXR at half the map's `width`
/// (a level is smooth at the scale of its lobe).
pub fn write_prefiltered(path: &Path, level: &gleam_core::cubemap::Cubemap, width: usize) -> Result<(), FileError> {
    let map = EquirectMap::from_cubemap(level, (width / 2).max(16) & !1);
    files::write_exr(path, map.width, map.height, &map.pixels)
}

/// A plan as text: its policy, what it computes, and what it leaves out and why.
#[must_use]
pub fn format_plan(plan: &Plan) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let o = &plan.outputs;
    let _ = writeln!(
        s,
        "scene plan: {} samples a list, age {} ms, update every {} ms",
        plan.policy.samples_per_list, plan.policy.max_age_ms, plan.policy.update_interval_ms
    );
    let mut computed = Vec::new();
    if o.sh {
        computed.push("SH irradiance".to_string());
    }
    if let Some(r) = o.cubemap_res {
        computed.push(format!("cubemap at {r} px a face"));
    }
    if !o.prefiltered.is_empty() {
        computed.push(format!("GGX levels {:?}", o.prefiltered.iter().map(|l| l.0).collect::<Vec<_>>()));
    }
    if o.dominant_light {
        computed.push("dominant light".to_string());
    }
    let _ = writeln!(s, "computed: {}", computed.join("; "));
    for why in &plan.omitted {
        let _ = writeln!(s, "left out: {why}");
    }
    s
}

/// The report as text: what was computed, what was left out and why, times.
#[must_use]
pub fn format_scene_report(r: &SceneReport) -> String {
    use std::fmt::Write;
    let mut s = format_plan(&r.plan);
    let _ = writeln!(
        s,
        "{} samples; sampling {:.2} ms, compose {:.2} ms, SH {:.2} ms, prefilter {:.2} ms, light {:.2} ms",
        r.samples, r.sample_ms, r.stage_ms[0], r.stage_ms[1], r.stage_ms[2], r.stage_ms[3]
    );
    if r.samples_left_out > 0 {
        let _ = writeln!(s, "{} samples left out: lists before each source's newest (the plan fits only those)", r.samples_left_out);
    }
    if let Some(e) = r.sh_max_rel {
        let _ = writeln!(s, "SH irradiance max relative error against the truth: {e:.4}");
    }
    for p in &r.outputs {
        let _ = writeln!(s, "wrote {}", p.display());
    }
    for p in &r.not_written {
        let _ = writeln!(s, "not written (the scene does not need it): {}", p.display());
    }
    s
}
