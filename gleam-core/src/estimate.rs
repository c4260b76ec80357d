//! The whole estimate: compose, then SH and the dominant light, with the
//! quality factors of the paper's section 4.

use crate::clock::{Clock, Lap, StageTimes};
use crate::compose::fast::{Delta, IncrementalComposer};
use crate::compose::{ComposeError, Composer, ComposerKind, Composition};
use crate::cubemap::CubeGeometry;
use crate::light::{dominant_light_cube, DominantLight};
use crate::policy::Policy;
use crate::sampling::{Sample, SourceId};
use crate::sh::Sh9;
use crate::sphere::CubeView;
use crate::store::SampleStore;
use serde::Serialize;
use std::collections::BTreeMap;

/// The quality factors of one estimate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Quality {
    /// Solid-angle fraction of the sphere reached by samples.
    pub coverage: f32,
    /// Age of the oldest sample used at `now`, milliseconds (0 for samples
    /// from the future).
    pub freshness_ms: i64,
    /// Samples composed.
    pub samples_used: usize,
    /// Samples composed per source.
    pub per_source: BTreeMap<SourceId, usize>,
    /// Of them, clipped samples left out because an unclipped sample within
    /// reach read at or above them ([`crate::compose::bound`]; 0 unless
    /// views of different exposure meet).
    pub clipped_left_out: usize,
    /// Time of each stage.
    pub times: StageTimes,
    /// Conditioning of the SH over what the samples reached: the ratio of
    /// the largest to the smallest eigenvalue of the observed Gram matrix
    /// ([`crate::sh::observed_gram`]); 1 for full coverage, `None` when some
    /// SH mode is not observed at all (smallest eigenvalue below 1e-6). The
    /// SH are projected from the filled map, so they stay bounded either way;
    /// this says how much of them the filling supplied.
    pub sh_condition: Option<f32>,
    /// The smallest eigenvalue of the observed Gram matrix: the fraction of
    /// its full-sphere energy that the least-observed SH mode has.
    pub sh_min_eigenvalue: f32,
}

/// One estimate of the lighting.
#[derive(Debug, Clone)]
pub struct Estimate {
    /// The composed cubemap.
    pub composition: Composition,
    /// Its SH irradiance: the cubemap's projection, or with a
    /// [`Policy::detail_radius`] the dense map's (one source) or the
    /// sources' blend's (more)
    /// ([`crate::compose::detail::Detailed::irradiance`]).
    pub sh: Sh9,
    /// Its dominant light (`None` when black).
    pub light: Option<DominantLight>,
    /// Quality factors.
    pub quality: Quality,
}

/// A composer with its policy; reuses its buffers between estimates.
pub struct Estimator {
    /// Face resolution, radius and the rest.
    policy: Policy,
    /// The composer.
    composer: Box<dyn Composer + Send>,
    /// Texel tables of the policy's resolution, for SH and the light.
    geometry: CubeGeometry,
    /// The batch-by-batch composer of [`Estimator::estimate_delta`] (the fast
    /// composer's algorithm; unused by [`Estimator::estimate`]).
    incremental: IncrementalComposer,
    /// Which composer: [`Policy::detail_radius`] applies to the fast one
    /// only (the reference is the paper's algorithm).
    kind: ComposerKind,
}

impl std::fmt::Debug for Estimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Estimator").field("policy", &self.policy).finish_non_exhaustive()
    }
}

/// Adds to `counts` the number of samples of each source in `samples`,
/// one map update per run of samples from the same source (batches keep a
/// source's samples together).
pub(crate) fn count_per_source(samples: &[Sample], counts: &mut BTreeMap<SourceId, usize>) {
    let mut rest = samples;
    while let Some(first) = rest.first() {
        let run = rest.iter().position(|s| s.source != first.source).unwrap_or(rest.len());
        *counts.entry(first.source).or_insert(0) += run;
        rest = &rest[run..];
    }
}

impl Estimator {
    /// An estimator; `policy` must be valid ([`Policy::validate`]).
    #[must_use]
    pub fn new(policy: Policy, kind: ComposerKind) -> Estimator {
        Estimator {
            policy,
            composer: kind.build(),
            geometry: CubeGeometry::new(policy.face_res),
            incremental: IncrementalComposer::new(),
            kind,
        }
    }

    /// The policy.
    #[must_use]
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// Estimates from `samples` at `now_ms` (with the fast composer and a
    /// [`Policy::detail_radius`], through [`crate::compose::detail`]).
    /// With the fast composer, samples from two sources or more take the
    /// policy's [`Policy::overlap_blend`] where it has one.
    pub fn estimate(&mut self, samples: &[Sample], now_ms: i64, clock: &mut dyn Clock) -> Result<Estimate, ComposeError> {
        let mut per_source = BTreeMap::new();
        count_per_source(samples, &mut per_source);
        let mut params = self.policy.compose_params();
        if let (Some(b), ComposerKind::Fast, true) = (self.policy.overlap_blend, self.kind, per_source.len() >= 2) {
            params.blend = b;
        }
        let (composition, irradiance) = match (self.policy.detail_radius, self.kind) {
            (Some(r), ComposerKind::Fast) => {
                let d = crate::compose::detail::compose_detailed(self.composer.as_mut(), samples, &params, r, &self.geometry, clock)?;
                (d.composition, Some(d.irradiance))
            }
            _ => (self.composer.compose(samples, &params, clock)?, None),
        };
        let oldest = samples.iter().map(|s| s.timestamp_ms).min().unwrap_or(i64::MAX);
        Ok(self.finish(composition, irradiance, samples.len(), per_source, oldest, now_ms, clock))
    }

    /// What changed in `store` since the last [`Estimator::estimate_delta`]
    /// (call it under the store's lock, then estimate outside it).
    #[must_use]
    pub fn delta(&self, store: &SampleStore, now_ms: i64) -> Delta {
        self.incremental.delta(store, now_ms)
    }

    /// Estimates at `now_ms` from the batches held so far changed by `delta`,
    /// composing incrementally ([`IncrementalComposer`]: the fast composer's
    /// result, splatting only the batches that changed). Use either this or
    /// [`Estimator::estimate`] for a stream of estimates.
    pub fn estimate_delta(&mut self, delta: Delta, now_ms: i64, clock: &mut dyn Clock) -> Result<Estimate, ComposeError> {
        // The estimate owns its map, so each composition writes a new one.
        let mut out = Composition::empty();
        self.incremental.apply(delta, &self.policy.compose_params(), clock, &mut out)?;
        let mut per_source = BTreeMap::new();
        let mut oldest = i64::MAX;
        let mut used = 0;
        for ((t, _), samples) in self.incremental.held() {
            oldest = oldest.min(t);
            used += samples.len();
            count_per_source(samples, &mut per_source);
        }
        Ok(self.finish(out, None, used, per_source, oldest, now_ms, clock))
    }

    /// SH (`irradiance` where the composition came with its own, else
    /// projected from its cubemap), light and quality factors of a
    /// composition.
    #[allow(clippy::too_many_arguments)]
    fn finish(
        &mut self,
        composition: Composition,
        irradiance: Option<Sh9>,
        samples_used: usize,
        per_source: BTreeMap<SourceId, usize>,
        oldest: i64,
        now_ms: i64,
        clock: &mut dyn Clock,
    ) -> Estimate {
        let mut lap = Lap::start(clock);
        let view = CubeView { map: &composition.cubemap, geometry: &self.geometry };
        let sh = irradiance.unwrap_or_else(|| Sh9::project_cube(&view));
        let sh_ms = lap.lap_ms();
        let light = dominant_light_cube(&view);
        let light_ms = lap.lap_ms();
        let (sh_condition, sh_min_eigenvalue) = sh_conditioning(&self.geometry, &composition.reached);
        let mut times = composition.times;
        times.sh_ms = sh_ms;
        times.light_ms = light_ms;
        let quality = Quality {
            coverage: composition.coverage,
            freshness_ms: now_ms.saturating_sub(oldest).max(0),
            samples_used,
            per_source,
            clipped_left_out: composition.clipped_left_out,
            times,
            sh_condition,
            sh_min_eigenvalue,
        };
        Estimate { composition, sh, light, quality }
    }
}

/// Eigenvalues of the observed SH Gram matrix on a grid of at most 16x16
/// texels a face (every `res / 16`-th texel, weighted by its solid angle),
/// `reached` marking the texels samples reached: (condition number, or
/// `None` when a mode is unobserved; smallest eigenvalue).
#[must_use]
pub fn sh_conditioning(g: &CubeGeometry, reached: &[bool]) -> (Option<f32>, f32) {
    let res = g.res;
    let stride = res.div_ceil(16).max(1);
    let mut total = 0.0f64;
    let mut observed = Vec::new();
    for face in 0..6 {
        for j in (0..res).step_by(stride) {
            for i in (0..res).step_by(stride) {
                let k = face * res * res + j * res + i;
                let w = f64::from(g.solid_angle_of(k));
                total += w;
                if reached.get(k).copied().unwrap_or(false) {
                    observed.push((g.dirs[k], w));
                }
            }
        }
    }
    let e = crate::sh::symmetric_eigenvalues(crate::sh::observed_gram(observed.into_iter(), total));
    let (lo, hi) = (e[0].max(0.0), e[8]);
    let cond = if lo > 1e-6 { Some((hi / lo) as f32) } else { None };
    (cond, lo as f32)
}
