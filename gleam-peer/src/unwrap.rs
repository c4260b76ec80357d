//! `gleam-peer unwrap`: views in, one composed map out.

use crate::files::{self, FileError, LoadedView};
use crate::InstantClock;
use gleam_core::baseline::plain_unwrap;
use gleam_core::compose::{Blend, ComposeError, ComposerKind, FillMode};
use gleam_core::estimate::{Estimate, Estimator, Quality};
use gleam_core::light::DominantLight;
use gleam_core::metrics::{ErrorMetrics, GroundTruth, GroundTruthError, COMPARISON_WIDTH};
use gleam_core::policy::{Policy, PolicyError};
use gleam_core::sampling::{sample_view, Sample, SampleOrder, SamplingError, SamplingStats};
use gleam_core::sh::Sh9;
use gleam_core::sphere::EquirectMap;
use gleam_core::store::{Batch, SampleStore, StoreStats};
use gleam_core::view::SanitizeReport;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The sample order `unwrap` (and `demo`) use unless `--order` says
/// otherwise: flat regions merged. `unwrap` composes one estimate from
/// still views, each seen once, where merging lowered the log error at the
/// SV budget in 46 of 48 configurations against the stratified subset
/// (docs/results.md, "Flat regions merged"). A peer streams frames of a
/// moving camera, whose successive poses the stratified subset (the
/// policies' default, [`SampleOrder::default`]) turns into new directions:
/// there merging lost (the classroom's log error 0.0714 against 0.0576).
pub const STILL_VIEWS_ORDER: SampleOrder = SampleOrder::Merged;

/// The fill `unwrap` (and `demo`) take unless `--fill` is given: the
/// reference's nearest sample in every hole (found exactly,
/// [`FillMode::Exact`]), then each hole the geometric mean of the reached
/// texels round it where that is darker, its light kept in the brighter of
/// them ([`gleam_core::compose::geometric`]). Still views are composed
/// once, so the pass's cost (more than the pyramid's whole composition for
/// the SV preset) buys lower log error with the reference's SH error: on
/// the estimator issue's six maps with every ball pixel, fast's mean log
/// error with one HDR view 0.1784 against the reference's 0.1845 and the
/// SH error the reference's (0.0133), where the pyramid fill gave 0.1849 /
/// 0.0177 (docs/results.md, "The geometric fill on the exact fill"). A
/// peer's 30 Hz loop keeps the preset's fill.
pub const STILL_VIEWS_FILL: FillMode = FillMode::Geometric;

/// The detail radius ([`gleam_core::policy::Policy::detail_radius`]) `unwrap`
/// (and `demo`) take unless `--detail-radius` is given: where one view alone
/// reaches a texel its nearest pixel (radius 1), where views overlap the
/// average over the policy's radius, with that average's irradiance (with
/// two views or more, the irradiance of the blend of each view's own
/// composition, since stop 35), which is also the estimate's SH. On the
/// estimator issue's six maps with every ball pixel it took every configuration below the plain unwrap on both
/// log and SH error (one above on log error without it: hall with one HDR
/// view) and lowered fast's mean log error at every view count, the SH
/// error unchanged (docs/results.md, "Detail where one view saw, the average
/// where views overlap", "The estimate's irradiance from the dense map");
/// at the SV budget it lowered the log error in 36 of 48 configurations and
/// the count above the plain unwrap from 4 to 3 (docs/results.md, "The
/// detail radius at every budget").
pub const STILL_VIEWS_DETAIL_RADIUS: f32 = 1.0;

/// The fast composer's blend ([`gleam_core::policy::Policy::overlap_blend`])
/// `unwrap` (and `demo`) take where two views or more are composed together,
/// unless `--blend` is given: the log blend ([`Blend::Log`]). Where views
/// overlap, a bright reading of one and dark readings of another reach the
/// same texels, and the linear mean spreads the bright one's light into
/// them. On all ten shared maps, each turned eight ways about the vertical,
/// with every ball pixel (480 configurations of two views or more), it took
/// the configurations above the plain unwrap from 57 of 640 to 48 and those
/// where fast's SH error is above the reference's from 157 to 152 (log error:
/// 59 to 50), fast's mean log error with eight HDR views from 0.1522 to
/// 0.1394. One view keeps the linear mean, which the log blend did not
/// better there (mean log error with one HDR view 0.1902 against the linear
/// mean's 0.1903; one configuration's SH error 2.5 times as high)
/// (docs/results.md, "The log blend where views overlap"). Still views are
/// composed once: in `demo` (four views) it added about 25 ms to splatting
/// and resolving, less than the run-to-run noise of the geometric fill's
/// 335 to 497 ms.
pub const STILL_VIEWS_OVERLAP_BLEND: Blend = Blend::Log;

/// The samples a view `unwrap` (and `demo`) take when neither `--policy` nor
/// `--samples` is given: the largest budget a policy accepts, above any
/// view's ball pixels, so every ball pixel is a sample (SV's other
/// settings). Still views are composed once, so the presets' budgets,
/// which bound a peer's composition at 30 Hz, buy nothing there: on the
/// estimator issue's six maps every ball pixel gave a lower log error than
/// the SV budget in all 48 configurations and a lower SH error in 28
/// (docs/results.md, "Ground-truth error of `unwrap`"). The reference
/// composer's search over all samples grows with their number.
pub const STILL_VIEWS_BUDGET: usize = 10_000_000;

/// `policy` with `unwrap`'s (and `demo`'s) settings for still views:
/// [`STILL_VIEWS_ORDER`], [`STILL_VIEWS_FILL`],
/// [`STILL_VIEWS_DETAIL_RADIUS`] and [`STILL_VIEWS_OVERLAP_BLEND`]. The budget stays the caller's
/// ([`STILL_VIEWS_BUDGET`] when neither a policy nor a budget is asked).
#[must_use]
pub fn for_still_views(policy: Policy) -> Policy {
    Policy {
        order: STILL_VIEWS_ORDER,
        fill: STILL_VIEWS_FILL,
        detail_radius: Some(STILL_VIEWS_DETAIL_RADIUS),
        overlap_blend: Some(STILL_VIEWS_OVERLAP_BLEND),
        ..policy
    }
}

/// `unwrap`'s (and `demo`'s) policy when no option changes it: SV's
/// settings for still views ([`for_still_views`]) with every ball pixel
/// ([`STILL_VIEWS_BUDGET`]). For programs that measure what `unwrap` does.
pub fn still_views_default() -> Result<Policy, PolicyError> {
    Ok(Policy { samples_per_list: STILL_VIEWS_BUDGET, ..for_still_views(Policy::preset("SV")?) })
}

/// What `unwrap` was asked to do.
#[derive(Debug, Clone)]
pub struct UnwrapOptions {
    /// `(image, metadata)` of each view.
    pub views: Vec<(PathBuf, PathBuf)>,
    /// The policy (validated before use).
    pub policy: Policy,
    /// Which composer.
    pub composer: ComposerKind,
    /// Output equirectangular EXR.
    pub out: PathBuf,
    /// Its width (height is half).
    pub width: usize,
    /// Optional SH JSON output.
    pub sh: Option<PathBuf>,
    /// Optional tone-mapped PNG preview.
    pub preview: Option<PathBuf>,
    /// Optional true environment map, to report ground-truth error.
    pub truth: Option<PathBuf>,
}

/// Why `unwrap` failed.
#[derive(Debug, thiserror::Error)]
pub enum UnwrapError {
    /// No view was given.
    #[error("no views given (use --view IMAGE:META, once per view)")]
    NoViews,
    /// The output width is out of range.
    #[error("--width {0} is out of range (2 to 16384, even)")]
    Width(usize),
    /// The policy is invalid.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// A file could not be read or written.
    #[error(transparent)]
    File(#[from] FileError),
    /// A view's image does not match its metadata.
    #[error("view {index}: {source}")]
    Sampling {
        /// The view's position on the command line (0-based).
        index: usize,
        /// What is wrong.
        source: SamplingError,
    },
    /// No view gave a sample to compose; says what each view gave.
    #[error("no samples to compose: {0}")]
    NoSamples(String),
    /// Composition failed.
    #[error("composition failed: {0}")]
    Compose(#[from] ComposeError),
    /// The true map is unusable for comparison.
    #[error("{path}: {source}")]
    Truth {
        /// The true map.
        path: PathBuf,
        /// What is wrong.
        source: GroundTruthError,
    },
}

/// Per view.
#[derive(Debug, Clone, Serialize)]
pub struct ViewReport {
    /// Image file.
    pub image: PathBuf,
    /// Sampling counts.
    pub sampling: SamplingStats,
    /// Bad values replaced while reading.
    pub sanitized: SanitizeReport,
}

/// Stage times outside composition, milliseconds.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct IoTimes {
    /// Reading the views.
    pub read_ms: f64,
    /// Radiance sampling.
    pub sample_ms: f64,
    /// Resampling to equirectangular and writing the outputs.
    pub write_ms: f64,
}

/// Everything `unwrap` reports (printed as text, or JSON with `--json`).
#[derive(Debug, Clone, Serialize)]
pub struct UnwrapReport {
    /// The policy used.
    pub policy: Policy,
    /// The composer used.
    pub composer: &'static str,
    /// Per view.
    pub views: Vec<ViewReport>,
    /// What the sample store accepted and dropped.
    pub store: StoreStats,
    /// Quality factors and composition stage times.
    pub quality: Quality,
    /// Other stage times.
    pub io_times: IoTimes,
    /// Dominant light.
    pub light: Option<DominantLight>,
    /// SH coefficients.
    pub sh: Sh9,
    /// Ground-truth error, with `--truth`.
    pub error: Option<ErrorMetrics>,
    /// Ground-truth error of the plain unwrap of the same views, with `--truth`.
    pub plain_unwrap_error: Option<ErrorMetrics>,
    /// Files written.
    pub outputs: Vec<PathBuf>,
}

/// Samples, stores and composes loaded views: the in-memory heart of
/// `unwrap`. Each view is its own source (its index); `now` is the latest
/// view's timestamp.
pub fn estimate_views(
    views: &[LoadedView],
    policy: &Policy,
    composer: ComposerKind,
) -> Result<(Estimate, Vec<SamplingStats>, StoreStats, f64), UnwrapError> {
    policy.validate()?;
    let (live, stats, store, now, sample_ms) = sample_views(views, policy)?;
    if live.is_empty() {
        return Err(UnwrapError::NoSamples(no_samples_reason(&stats, &store)));
    }
    let mut est = Estimator::new(*policy, composer);
    let estimate = est.estimate(&live, now, &mut InstantClock::new())?;
    Ok((estimate, stats, store, sample_ms))
}

/// Why views gave no live sample, view by view (the store's refusals too).
fn no_samples_reason(stats: &[SamplingStats], store: &StoreStats) -> String {
    let mut parts: Vec<String> = stats
        .iter()
        .enumerate()
        .map(|(i, st)| match (st.footprint, st.rejected_bad_value) {
            (0, _) => format!("view {i}: the probe is not in the image (check the pose and the probe's centre and radius)"),
            (n, bad) if bad == n => format!("view {i}: all {n} ball pixels have bad values (NaN, infinite or negative)"),
            (n, bad) => format!("view {i}: {n} ball pixels, {} samples, {bad} pixels with bad values", st.emitted),
        })
        .collect();
    if store.rejected_stale + store.rejected_invalid > 0 {
        parts.push(format!("the store refused {} stale and {} invalid samples", store.rejected_stale, store.rejected_invalid));
    }
    parts.join("; ")
}

/// Live samples at the latest view's time, the per-view counts, the store's
/// counters, that time and the sampling time in ms.
pub type SampledViews = (Vec<Sample>, Vec<SamplingStats>, StoreStats, i64, f64);

/// Samples loaded views into a store (each view its own source).
pub fn sample_views(views: &[LoadedView], policy: &Policy) -> Result<SampledViews, UnwrapError> {
    let t0 = Instant::now();
    let now = views.iter().map(|v| v.meta.timestamp_ms).max().unwrap_or(0);
    let mut store = SampleStore::new(policy.store_config());
    let mut stats = Vec::new();
    for (index, v) in views.iter().enumerate() {
        let opts = policy.sampling(index as u32);
        let (samples, st) = sample_view(&v.image, &v.meta, &opts).map_err(|source| UnwrapError::Sampling { index, source })?;
        stats.push(st);
        let batch = Batch { source: index as u32, timestamp_ms: v.meta.timestamp_ms, samples };
        if let Err(e) = store.handle_batch(batch, now) {
            tracing::warn!("view {index}: {e}; its samples are not used");
        }
    }
    let sample_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut live = Vec::new();
    store.live_samples(now, &mut live);
    Ok((live, stats, store.stats(), now, sample_ms))
}

/// Runs `unwrap`.
pub fn run(opts: &UnwrapOptions) -> Result<UnwrapReport, UnwrapError> {
    if opts.views.is_empty() {
        return Err(UnwrapError::NoViews);
    }
    if !(2..=16_384).contains(&opts.width) || opts.width % 2 != 0 {
        return Err(UnwrapError::Width(opts.width));
    }
    opts.policy.validate()?;
    let t0 = Instant::now();
    let mut loaded = Vec::new();
    for (img, meta) in &opts.views {
        loaded.push(files::read_view(img, meta)?);
    }
    let truth = match &opts.truth {
        Some(p) => {
            let (map, _) = files::read_env_map(p)?;
            Some(GroundTruth::new(map, COMPARISON_WIDTH).map_err(|source| UnwrapError::Truth { path: p.clone(), source })?)
        }
        None => None,
    };
    let read_ms = t0.elapsed().as_secs_f64() * 1e3;
    let (estimate, sampling, store, sample_ms) = estimate_views(&loaded, &opts.policy, opts.composer)?;
    let t1 = Instant::now();
    let map = EquirectMap::from_cubemap(&estimate.composition.cubemap, opts.width);
    let mut outputs = vec![opts.out.clone()];
    files::write_exr(&opts.out, map.width, map.height, &map.pixels)?;
    if let Some(p) = &opts.sh {
        files::write_json(p, &ShFile::new(&estimate.sh))?;
        outputs.push(p.clone());
    }
    if let Some(p) = &opts.preview {
        files::write_png_srgb8(p, map.width, map.height, &files::preview_srgb8(&map.pixels))?;
        outputs.push(p.clone());
    }
    let write_ms = t1.elapsed().as_secs_f64() * 1e3;
    let (error, plain_unwrap_error) = match &truth {
        Some(t) => {
            let views: Vec<_> = loaded.iter().map(|v| (&v.image, &v.meta)).collect();
            let plain = plain_unwrap(&views, t.reduced.width);
            (Some(t.evaluate_estimate(&estimate)), Some(t.evaluate_reduced(&plain)))
        }
        None => (None, None),
    };
    Ok(UnwrapReport {
        policy: opts.policy,
        composer: opts.composer.name(),
        views: opts
            .views
            .iter()
            .zip(&sampling)
            .zip(&loaded)
            .map(|(((img, _), s), l)| ViewReport { image: img.clone(), sampling: *s, sanitized: l.sanitized })
            .collect(),
        store,
        quality: estimate.quality.clone(),
        io_times: IoTimes { read_ms, sample_ms, write_ms },
        light: estimate.light,
        sh: estimate.sh,
        error,
        plain_unwrap_error,
        outputs,
    })
}

/// The SH JSON file: conventions stated in the file itself.
#[derive(Debug, Clone, Serialize)]
pub struct ShFile {
    /// How to read `coefficients`.
    pub convention: &'static str,
    /// Nine RGB coefficients, index `l (l + 1) + m`.
    pub coefficients: Vec<[f32; 3]>,
}

impl ShFile {
    /// From coefficients.
    #[must_use]
    pub fn new(sh: &Sh9) -> ShFile {
        ShFile {
            convention: "real SH of radiance, order 2, index l(l+1)+m, basis on world axes (+Y up): \
                         Y00=0.282095, Y1-1=0.488603y, Y10=0.488603z, Y11=0.488603x, Y2-2=1.092548xy, \
                         Y2-1=1.092548yz, Y20=0.315392(3z^2-1), Y21=1.092548xz, Y22=0.546274(x^2-y^2); \
                         irradiance by Ramamoorthi-Hanrahan 2001",
            coefficients: sh.coeffs.iter().map(|c| c.to_array()).collect(),
        }
    }
}

/// Human-readable report.
#[must_use]
pub fn format_report(r: &UnwrapReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let p = &r.policy;
    let _ = writeln!(
        s,
        "policy: {}, age {} ms, face {} px, radius {} texels, reliability {}, order {}, clipped pixels: {}, deblur {} boxes; composer {}, blend {}{}",
        if p.samples_per_list == STILL_VIEWS_BUDGET {
            "every ball pixel a sample".to_string()
        } else {
            format!("{} samples/list", p.samples_per_list)
        },
        p.max_age_ms,
        p.face_res,
        p.radius,
        p.reliability.name(),
        p.order.name(),
        p.clip.name(),
        p.deblur,
        r.composer,
        match (r.composer == "fast", p.overlap_blend) {
            (true, Some(b)) if b != p.blend => format!("{} ({} where views overlap)", p.blend.name(), b.name()),
            _ => p.blend.name().to_string(),
        },
        match (r.composer == "fast", p.detail_radius) {
            (true, Some(d)) => format!(", fill {}, detail radius {d} texels where one view reaches", p.fill.name()),
            (true, None) => format!(", fill {}", p.fill.name()),
            _ => String::new(),
        }
    );
    for (k, v) in r.views.iter().enumerate() {
        let _ = writeln!(
            s,
            "view {k} ({}): {} ball pixels, {} samples ({} clipped), {} bad values replaced",
            v.image.display(),
            v.sampling.footprint,
            v.sampling.emitted,
            v.sampling.clipped,
            v.sanitized.total()
        );
        let cr = &v.sampling.clip_recovery;
        if cr.regions > 0 {
            let _ = writeln!(
                s,
                "view {k}: {} clipped regions (per channel), {} recovered from their halo ({} pixel channels raised), {} left at the clip level",
                cr.regions,
                cr.regions - cr.at_bound,
                cr.raised,
                cr.at_bound
            );
        }
        let db = &v.sampling.deblur;
        if db.exchanges > 0 {
            let _ = writeln!(
                s,
                "view {k}: deblurred by {} exchanges between neighbouring ball pixels ({} held at the bound: a pixel keeps at least {} of its value; {} held below the clip level)",
                db.exchanges,
                db.limited,
                gleam_core::deblur::KEEP,
                db.capped
            );
        }
        if v.sampling.unpooled > 0 {
            let _ = writeln!(s, "view {k}: {} ball pixels joined no pooled sample (not connected to a taken pixel)", v.sampling.unpooled);
        }
    }
    let st = &r.store;
    let _ = writeln!(
        s,
        "store: {} accepted, {} stale, {} invalid, {} evicted",
        st.accepted, st.rejected_stale, st.rejected_invalid, st.evicted
    );
    let q = &r.quality;
    let per: Vec<String> = q.per_source.iter().map(|(k, v)| format!("{k}:{v}")).collect();
    let _ = writeln!(
        s,
        "quality: coverage {:.1}%, freshness {} ms, {} samples used (per source {})",
        q.coverage * 100.0,
        q.freshness_ms,
        q.samples_used,
        per.join(" ")
    );
    if q.clipped_left_out > 0 {
        let _ = writeln!(
            s,
            "bound rule: {} clipped samples left out, an unclipped sample within twice the radius reading at or above them",
            q.clipped_left_out
        );
    }
    let t = &q.times;
    let io = &r.io_times;
    let _ = writeln!(
        s,
        "time (ms): read {:.2}, sample {:.2}, splat {:.3}, resolve {:.3}, fill {:.3}, sh {:.3}, light {:.3}, write {:.2}",
        io.read_ms, io.sample_ms, t.splat_ms, t.resolve_ms, t.fill_ms, t.sh_ms, t.light_ms, io.write_ms
    );
    if let Some(l) = &r.light {
        let _ = writeln!(
            s,
            "dominant light: direction ({:.3}, {:.3}, {:.3}), colour ({:.3}, {:.3}, {:.3}), intensity {:.4}, contrast {:.1}",
            l.direction.x, l.direction.y, l.direction.z, l.colour.x, l.colour.y, l.colour.z, l.intensity, l.contrast
        );
    }
    for (name, e) in [("gleam", &r.error), ("plain unwrap", &r.plain_unwrap_error)] {
        if let Some(e) = e {
            let _ = writeln!(
                s,
                "error vs truth ({name}): rmse/mean {:.4}, log rmse {:.4}, sh irradiance max rel {:.4}, light angle {:.2} deg",
                e.rmse_rel, e.log_rmse, e.sh_max_rel, e.light_angle_deg
            );
        }
    }
    let outs: Vec<String> = r.outputs.iter().map(|p| p.display().to_string()).collect();
    let _ = writeln!(s, "wrote: {}", outs.join(", "));
    s
}

/// Splits `IMAGE:META` at its last colon.
pub fn parse_view_arg(arg: &str) -> Result<(PathBuf, PathBuf), String> {
    match arg.rsplit_once(':') {
        Some((img, meta)) if !img.is_empty() && !meta.is_empty() => Ok((PathBuf::from(img), PathBuf::from(meta))),
        _ => Err(format!("`{arg}` is not IMAGE:META (an image path and a metadata path joined by ':')")),
    }
}

/// The default metadata path of an image: same stem, `.json`.
#[must_use]
pub fn meta_path_for(image: &Path) -> PathBuf {
    image.with_extension("json")
}
