//! Ground-truth evaluation of the estimator on synthetic views of real maps.

use gleam_core::baseline::{plain_cells, plain_unwrap, plain_unwrap_footprint, plain_unwrap_offset};
use gleam_core::capture::{capture, CaptureOptions, PoseError};
use gleam_core::compose::ComposerKind;
use gleam_core::geom::luminance;
use gleam_core::metrics::{ErrorMetrics, GroundTruth};
use gleam_core::policy::Policy;
use gleam_core::sphere::EquirectMap;
use gleam_peer::demo::ring_viewpoints;
use gleam_peer::files::LoadedView;
use serde::Serialize;

/// How the views are captured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum CaptureKind {
    /// Float radiance.
    Hdr,
    /// 8-bit sRGB, auto-exposed so the mean luminance maps to 0.18; bright
    /// sources clip.
    Ldr,
    /// Views of different exposure: every other view (the first, the
    /// third, ...) HDR, the others 8-bit as [`CaptureKind::Ldr`], as when
    /// phones of both kinds share a room.
    Mixed,
}

impl CaptureKind {
    /// Every kind.
    pub const ALL: [CaptureKind; 3] = [CaptureKind::Hdr, CaptureKind::Ldr, CaptureKind::Mixed];

    /// The kind of that name ([`CaptureKind::name`], any case).
    #[must_use]
    pub fn from_name(name: &str) -> Option<CaptureKind> {
        CaptureKind::ALL.into_iter().find(|k| k.name().eq_ignore_ascii_case(name))
    }

    /// Its name in tables.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            CaptureKind::Hdr => "HDR",
            CaptureKind::Ldr => "8-bit",
            CaptureKind::Mixed => "mixed",
        }
    }
}

/// One evaluated configuration.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The map's name.
    pub map: String,
    /// Number of views.
    pub views: usize,
    /// Capture kind.
    pub capture: CaptureKind,
    /// "plain", "reference" or "fast".
    pub method: String,
    /// The errors.
    pub error: ErrorMetrics,
    /// Coverage (plain: fraction of comparison cells hit, by solid angle).
    pub coverage: f32,
    /// Samples composed (plain: ball pixels).
    pub samples: usize,
}

/// The exposure that maps the map's mean luminance to 0.18.
#[must_use]
pub fn auto_exposure(env: &EquirectMap) -> f64 {
    let m = f64::from(luminance(env.mean()));
    if m > 0.0 {
        0.18 / m
    } else {
        1.0
    }
}

/// `map` turned about +Y by whole columns: each pixel moves `columns`
/// columns to the right (`u` grows by `columns / width`, wrapping: a turn
/// by `-2 pi columns / width` about +Y, right-handed), so the
/// light keeps its values and solid angles exactly, no resampling; `columns`
/// is taken modulo the map's width. It moves the map's content against the
/// cube's faces and the ring of views, so that the composers' figures can be
/// compared over placements (`estimator-error --yaw-shifts`).
#[must_use]
pub fn yaw_shifted(map: &EquirectMap, columns: usize) -> EquirectMap {
    let w = map.width;
    if w == 0 {
        return map.clone();
    }
    // Pixel i of a new row is pixel (i - k) mod w of the old one.
    let k = columns % w;
    let mut pixels = Vec::with_capacity(map.pixels.len());
    for row in map.pixels.chunks(w) {
        pixels.extend_from_slice(&row[w - k..]);
        pixels.extend_from_slice(&row[..w - k]);
    }
    EquirectMap { width: map.width, height: map.height, pixels }
}

/// Rays a pixel side on the ball in [`render_views`] (each pixel averages
/// `SUPERSAMPLE²` rays over its footprint). 16 since stop 26: with 4 the
/// mean over a rim pixel's footprint was not converged where the light
/// changes within it, by as much as some of the gaps the estimator's floors
/// judge (bridge with eight views: the plain unwrap's SH error 0.0059 with
/// 4, 0.0072 with 12 and 16); from 12 to 16 no figure measured moved by more
/// than 0.0004 (docs/results.md, "The synthetic sensor, converged").
pub const SUPERSAMPLE: u32 = 16;

/// Renders `n` ring views of `env` ([`SUPERSAMPLE`] rays a pixel side).
#[must_use]
pub fn render_views(env: &EquirectMap, n: usize, kind: CaptureKind, pose_error: Option<PoseError>, seed: u64) -> Vec<LoadedView> {
    render_views_with(env, n, kind, pose_error, seed, SUPERSAMPLE)
}

/// [`render_views`] with `rays` rays a pixel side (at least 1).
#[must_use]
pub fn render_views_with(
    env: &EquirectMap,
    n: usize,
    kind: CaptureKind,
    pose_error: Option<PoseError>,
    seed: u64,
    rays: u32,
) -> Vec<LoadedView> {
    ring_viewpoints(n)
        .iter()
        .enumerate()
        .map(|(k, vp)| {
            let opts = CaptureOptions {
                supersample: rays.max(1),
                ldr_exposure: match kind {
                    CaptureKind::Hdr => None,
                    CaptureKind::Ldr => Some(auto_exposure(env)),
                    CaptureKind::Mixed => (k % 2 == 1).then(|| auto_exposure(env)),
                },
                noise: None,
                pose_error,
                seed: seed.wrapping_mul(1000).wrapping_add(k as u64 + 1),
            };
            let c = capture(env, &vp.meta(), &opts);
            LoadedView { image: c.image, meta: c.meta, sanitized: Default::default() }
        })
        .collect()
}

/// Which variants of the plain unwrap [`evaluate`] adds after the
/// composers' rows (the plain unwrap itself always comes first).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlainVariants {
    /// Binned on a grid offset by this many cells (`plain-offset`): what
    /// binning on the comparison grid is worth.
    pub offset: Option<f32>,
    /// Each pixel spread over its footprint (`plain-footprint`): what binning
    /// each pixel whole by its centre is worth.
    pub footprint: bool,
    /// The capture's rays a pixel side, which the footprint variant follows.
    pub rays: u32,
}

impl Default for PlainVariants {
    /// No variant; the footprint of [`SUPERSAMPLE`] rays.
    fn default() -> PlainVariants {
        PlainVariants { offset: None, footprint: false, rays: SUPERSAMPLE }
    }
}

/// Evaluates plain, each composer, given `plain_offset` the plain unwrap
/// binned on a grid offset by that many cells and resampled onto the
/// comparison grid ([`plain_unwrap_offset`], method `plain-offset`) and,
/// given `plain_footprint`, the plain unwrap with each pixel spread over its
/// footprint ([`plain_unwrap_footprint`] with the capture's
/// [`SUPERSAMPLE`] rays, method `plain-footprint`), on the same views, in
/// that order.
pub fn evaluate(
    map: &str,
    truth: &GroundTruth,
    views: &[LoadedView],
    capture: CaptureKind,
    policy: &Policy,
    composers: &[ComposerKind],
    variants: PlainVariants,
) -> anyhow::Result<Vec<Row>> {
    let PlainVariants { offset: plain_offset, footprint: plain_footprint, rays } = variants;
    let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
    let plain = plain_unwrap(&pairs, truth.reduced.width);
    let footprint: usize = views
        .iter()
        .map(|v| {
            // Only the ball pixels are counted: every one, nothing recovered.
            let opts = gleam_core::sampling::SamplingOptions {
                budget: usize::MAX,
                clip: gleam_core::declip::ClipMode::Bound,
                ..policy.sampling(0)
            };
            gleam_core::sampling::sample_view(&v.image, &v.meta, &opts).map(|(_, s)| s.footprint).unwrap_or(0)
        })
        .sum();
    let mut rows = vec![Row {
        map: map.to_string(),
        views: views.len(),
        capture,
        method: "plain".into(),
        error: truth.evaluate_reduced(&plain),
        coverage: f32::NAN,
        samples: footprint,
    }];
    for &c in composers {
        let (est, _, _, _) = gleam_peer::unwrap::estimate_views(views, policy, c)?;
        rows.push(Row {
            map: map.to_string(),
            views: views.len(),
            capture,
            method: c.name().into(),
            error: truth.evaluate_estimate(&est),
            coverage: est.quality.coverage,
            samples: est.quality.samples_used,
        });
    }
    if let Some(offset) = plain_offset {
        let est = plain_unwrap_offset(&pairs, truth.reduced.width, offset)?;
        rows.push(Row {
            map: map.to_string(),
            views: views.len(),
            capture,
            method: "plain-offset".into(),
            error: truth.evaluate_reduced(&est),
            coverage: f32::NAN,
            samples: footprint,
        });
    }
    if plain_footprint {
        let est = plain_unwrap_footprint(&pairs, truth.reduced.width, rays)?;
        rows.push(Row {
            map: map.to_string(),
            views: views.len(),
            capture,
            method: "plain-footprint".into(),
            error: truth.evaluate_reduced(&est),
            coverage: f32::NAN,
            samples: footprint,
        });
    }
    Ok(rows)
}

/// What the clipped pixels of 8-bit views hold, against the same views in HDR.
#[derive(Debug, Clone, Serialize)]
pub struct ClippedEnergy {
    /// Ball pixels (every view).
    pub pixels: usize,
    /// Of those, the ones clipped in the 8-bit views.
    pub clipped: usize,
    /// The clipped pixels' share of the HDR views' energy: `sum over clipped
    /// of L_hdr Omega / sum over all of L_hdr Omega`, `L` the sum of the
    /// channels and `Omega` each pixel's footprint.
    pub clipped_share: f64,
    /// `sum L_hdr Omega / sum L_8bit Omega` over the clipped pixels: how far
    /// above its lower bound their light really is.
    pub clipped_ratio: f64,
    /// The same ratio over the pixels not clipped (1 up to quantisation).
    pub unclipped_ratio: f64,
    /// `sum L_halo Omega / sum L_8bit Omega` over the clipped pixels, with
    /// `L_halo` their light recovered from the halo
    /// ([`gleam_core::declip`]): how much of `clipped_ratio` it restores.
    pub recovered_ratio: f64,
}

/// [`ClippedEnergy`] of `n` ring views of `env`: rendered twice from the same
/// poses, HDR and 8-bit auto-exposed ([`render_views`]), every ball pixel
/// sampled from both, pixel for pixel (the 8-bit views twice: clipped
/// pixels at their bound, and recovered from their halo).
pub fn clipped_energy(env: &EquirectMap, n: usize, rays: u32) -> anyhow::Result<ClippedEnergy> {
    let hdr = render_views_with(env, n, CaptureKind::Hdr, None, 1, rays);
    let ldr = render_views_with(env, n, CaptureKind::Ldr, None, 1, rays);
    let opts = gleam_core::sampling::SamplingOptions {
        budget: usize::MAX,
        order: gleam_core::sampling::SampleOrder::Stratified,
        reliability: Default::default(),
        source: 0,
        clip: gleam_core::declip::ClipMode::Bound,
        deblur: 0.0,
    };
    let halo = gleam_core::sampling::SamplingOptions { clip: gleam_core::declip::ClipMode::Halo, ..opts };
    let mut e = ClippedEnergy { pixels: 0, clipped: 0, clipped_share: 0.0, clipped_ratio: 0.0, unclipped_ratio: 0.0, recovered_ratio: 0.0 };
    let (mut all_h, mut clip_h, mut clip_l, mut rest_l, mut clip_r) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (h, l) in hdr.iter().zip(&ldr) {
        let (hs, _) = gleam_core::sampling::sample_view(&h.image, &h.meta, &opts)?;
        let (ls, _) = gleam_core::sampling::sample_view(&l.image, &l.meta, &opts)?;
        let (rs, _) = gleam_core::sampling::sample_view(&l.image, &l.meta, &halo)?;
        anyhow::ensure!(
            hs.len() == ls.len() && ls.len() == rs.len(),
            "the HDR and 8-bit views gave {}, {} and {} samples",
            hs.len(),
            ls.len(),
            rs.len()
        );
        for ((a, b), r) in hs.iter().zip(&ls).zip(&rs) {
            // The same pixel of both: the same reflected direction.
            anyhow::ensure!(a.dir == b.dir, "the HDR and 8-bit samples disagree: {} against {}", a.dir, b.dir);
            let w = f64::from(a.footprint_sr);
            let (lh, ll) = (w * f64::from(a.radiance.element_sum()), w * f64::from(b.radiance.element_sum()));
            all_h += lh;
            e.pixels += 1;
            if b.clipped {
                e.clipped += 1;
                clip_h += lh;
                clip_l += ll;
                clip_r += w * f64::from(r.radiance.element_sum());
            } else {
                rest_l += ll;
            }
        }
    }
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    e.clipped_share = ratio(clip_h, all_h);
    e.clipped_ratio = ratio(clip_h, clip_l);
    e.unclipped_ratio = ratio(all_h - clip_h, rest_l);
    e.recovered_ratio = ratio(clip_r, clip_l);
    Ok(e)
}

/// One bin of [`log_error_by_cell`]: the comparison cells that hold a given
/// range of ball pixels' reflected centres.
#[derive(Debug, Clone, Serialize)]
pub struct CellBin {
    /// The bin: pixel centres per cell, `lo..=hi`.
    pub pixels: (u32, u32),
    /// Solid-angle fraction of the sphere its cells cover.
    pub area: f64,
    /// Its cells' part of the plain unwrap's squared log RMSE (the parts of
    /// all bins sum to the square of [`ErrorMetrics::log_rmse`]).
    pub plain: f64,
    /// The same for the fast composer's estimate.
    pub fast: f64,
}

/// Where the log error of the plain unwrap and of the fast composer's
/// estimate comes from: the comparison cells binned by how many ball pixels'
/// reflected centres fall in them (the plain unwrap's data per cell), each
/// bin with its part of the squared log RMSE, by the formula of
/// [`gleam_core::metrics`] (`eps = 1e-3` of the true mean luminance). The
/// estimate is reduced by nearest texel and area average, as
/// [`GroundTruth::evaluate_cubemap`] does.
pub fn log_error_by_cell(truth: &GroundTruth, views: &[LoadedView], policy: &Policy) -> anyhow::Result<Vec<CellBin>> {
    let (w, h) = (truth.reduced.width, truth.reduced.height);
    let pairs: Vec<_> = views.iter().map(|v| (&v.image, &v.meta)).collect();
    let cells = plain_cells(&pairs, w);
    if cells.height != h {
        anyhow::bail!("the comparison grid is {w}x{h}, not {w}x{}", cells.height);
    }
    let count = cells.count.clone();
    let plain = cells.into_map();
    let (est, _, _, _) = gleam_peer::unwrap::estimate_views(views, policy, ComposerKind::Fast)?;
    let cube = &est.composition.cubemap;
    let fast = EquirectMap::from_fn(truth.map.width, truth.map.height, |d| cube.sample_nearest(d))
        .area_average(w, h)
        .ok_or_else(|| anyhow::anyhow!("the true map cannot be reduced to {w}x{h}"))?;
    let four_pi = 4.0 * std::f64::consts::PI;
    let omega = |c: usize| gleam_core::geom::equirect_row_solid_angle(c / w, w, h);
    let mean_y = (0..w * h).map(|c| omega(c) * f64::from(luminance(truth.reduced.pixels[c]))).sum::<f64>() / four_pi;
    let log = |v: gleam_core::glam::Vec3| (f64::from(luminance(v)).max(0.0) + 1e-3 * mean_y).ln();
    let ranges = [(0, 0), (1, 1), (2, 3), (4, 9), (10, u32::MAX)];
    let mut bins: Vec<CellBin> = ranges.iter().map(|&pixels| CellBin { pixels, area: 0.0, plain: 0.0, fast: 0.0 }).collect();
    for (c, n) in count.iter().enumerate() {
        let Some(b) = bins.iter_mut().find(|b| (b.pixels.0..=b.pixels.1).contains(n)) else { continue };
        let (o, t) = (omega(c) / four_pi, log(truth.reduced.pixels[c]));
        b.area += o;
        b.plain += o * (log(plain.pixels[c]) - t).powi(2);
        b.fast += o * (log(fast.pixels[c]) - t).powi(2);
    }
    Ok(bins)
}
