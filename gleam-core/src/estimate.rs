//! The whole estimate: compose, then SH and the dominant light, with the
//! quality factors of the paper's section 4.

use crate::clock::{Clock, Lap, StageTimes};
use crate::compose::{ComposeError, Composer, ComposerKind, Composition};
use crate::cubemap::CubeGeometry;
use crate::light::{dominant_light, DominantLight};
use crate::policy::Policy;
use crate::sampling::{Sample, SourceId};
use crate::sh::Sh9;
use crate::sphere::CubeView;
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
    /// Time of each stage.
    pub times: StageTimes,
}

/// One estimate of the lighting.
#[derive(Debug, Clone)]
pub struct Estimate {
    /// The composed cubemap.
    pub composition: Composition,
    /// Its SH.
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
}

impl std::fmt::Debug for Estimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Estimator").field("policy", &self.policy).finish_non_exhaustive()
    }
}

impl Estimator {
    /// An estimator; `policy` must be valid ([`Policy::validate`]).
    #[must_use]
    pub fn new(policy: Policy, kind: ComposerKind) -> Estimator {
        Estimator { policy, composer: kind.build(), geometry: CubeGeometry::new(policy.face_res) }
    }

    /// The policy.
    #[must_use]
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// Estimates from `samples` at `now_ms`.
    pub fn estimate(&mut self, samples: &[Sample], now_ms: i64, clock: &mut dyn Clock) -> Result<Estimate, ComposeError> {
        let composition = self.composer.compose(samples, &self.policy.compose_params(), clock)?;
        let mut lap = Lap::start(clock);
        let view = CubeView { map: &composition.cubemap, geometry: &self.geometry };
        let sh = Sh9::project(&view);
        let sh_ms = lap.lap_ms();
        let light = dominant_light(&view);
        let light_ms = lap.lap_ms();
        let mut per_source = BTreeMap::new();
        let mut oldest = i64::MAX;
        for s in samples {
            *per_source.entry(s.source).or_insert(0) += 1;
            oldest = oldest.min(s.timestamp_ms);
        }
        let mut times = composition.times;
        times.sh_ms = sh_ms;
        times.light_ms = light_ms;
        let quality = Quality {
            coverage: composition.coverage,
            freshness_ms: now_ms.saturating_sub(oldest).max(0),
            samples_used: samples.len(),
            per_source,
            times,
        };
        Ok(Estimate { composition, sh, light, quality })
    }
}
