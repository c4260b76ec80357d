//! The paper's composition, written plainly (section 3.3): the speed and
//! error baseline.
//!
//! 1. For each sample, add `w = r_i s_i / d` and `w u_i` to every texel of
//!    the sample's own face within Manhattan distance `rho` (f32 sums, as a
//!    texture-based implementation would); an exact hit (`d = 0`) goes to a
//!    separate sum and wins.
//! 2. Each reached texel is `sum w u / sum w`.
//! 3. Each texel no sample reached takes the radiance of the nearest sample
//!    (largest `dot(texel direction, sample direction)`), found by a search
//!    over all samples: `O(texels x samples)`. Samples equally near (the same
//!    direction seen many times) are averaged with the splat's weights
//!    `r_i s_i`, so a fill never depends on which of them came first.

use super::blend::LogBlendScratch;
use super::{check, coverage, for_window, place, sharpness_weight, Blend, ComposeError, ComposeParams, Composer, Composition, EXACT_HIT};
use crate::clock::{Clock, Lap, StageTimes};
use crate::cubemap::{CubeGeometry, Cubemap};
use crate::sampling::Sample;
use crate::store::sample_is_valid;
use glam::{Vec3, Vec4};

/// How the reference composer fills a texel no sample reached.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum NearestFill {
    /// The nearest samples, averaged with the splat's weights `r_i s_i` when
    /// several are equally near: independent of sample order (the default).
    #[default]
    AverageTies,
    /// The first of the nearest samples in input order: the rule before the
    /// numerics suite found that it makes the map depend on arrival order.
    /// Kept only so that the compose benchmark can measure what the fix
    /// costs in the same run (`docs/numerics.md`); do not use it otherwise.
    FirstNearest,
}

/// The plain composer. Holds only the per-resolution tables.
#[derive(Debug, Default)]
pub struct ReferenceComposer {
    /// Texel directions and solid angles for the last resolution used.
    geometry: Option<CubeGeometry>,
    /// The fill rule ([`NearestFill::AverageTies`] unless a benchmark asks).
    fill: NearestFill,
    /// Scratch of [`Blend::Log`] (empty until it is asked for).
    log_blend: LogBlendScratch,
}

impl ReferenceComposer {
    /// A reference composer with the given fill rule.
    #[must_use]
    pub fn with_fill(fill: NearestFill) -> ReferenceComposer {
        ReferenceComposer { geometry: None, fill, log_blend: LogBlendScratch::default() }
    }
}

impl Composer for ReferenceComposer {
    fn compose_as_given(
        &mut self,
        samples: &[Sample],
        params: &ComposeParams,
        clock: &mut dyn Clock,
        out: &mut Composition,
    ) -> Result<(), ComposeError> {
        if params.blend == Blend::Log {
            let mut blend = std::mem::take(&mut self.log_blend);
            let r = blend.compose(self, samples, params, clock, out);
            self.log_blend = blend;
            return r;
        }
        check(samples, params)?;
        let res = params.face_res;
        if self.geometry.as_ref().is_none_or(|g| g.res != res) {
            self.geometry = Some(CubeGeometry::new(res));
        }
        let Some(geo) = self.geometry.as_ref() else { return Err(ComposeError::FaceRes(res)) };
        let mut lap = Lap::start(clock);
        let n = 6 * res * res;
        let mut acc = vec![Vec4::ZERO; n];
        let mut exact = vec![Vec4::ZERO; n];
        let valid: Vec<&Sample> = samples.iter().filter(|s| sample_is_valid(s)).collect();
        for s in &valid {
            let Some(p) = place(s.dir, res) else { continue };
            let base = p.face as usize * res * res;
            let r = s.reliability * sharpness_weight(s, res, params);
            for_window(p.px, p.py, params.radius, res, |i, j, d| {
                let k = base + j * res + i;
                if d < EXACT_HIT {
                    exact[k] += s.radiance.extend(1.0) * r;
                } else {
                    let w = r / d;
                    acc[k] += s.radiance.extend(1.0) * w;
                }
            });
        }
        let splat_ms = lap.lap_ms();
        let mut texels = vec![Vec3::ZERO; n];
        let mut reached = vec![false; n];
        for k in 0..n {
            let e = exact[k];
            let a = acc[k];
            if e.w > 0.0 {
                texels[k] = e.truncate() / e.w;
                reached[k] = true;
            } else if a.w > 0.0 {
                texels[k] = a.truncate() / a.w;
                reached[k] = true;
            }
        }
        let resolve_ms = lap.lap_ms();
        for k in 0..n {
            if reached[k] {
                continue;
            }
            let d = geo.dirs[k];
            let mut best = f32::NEG_INFINITY;
            if self.fill == NearestFill::FirstNearest {
                let mut pick = None;
                for s in &valid {
                    let c = d.dot(s.dir);
                    if c > best {
                        best = c;
                        pick = Some(s);
                    }
                }
                texels[k] = pick.map_or(Vec3::ZERO, |s| s.radiance);
                continue;
            }
            let mut sum = glam::DVec4::ZERO;
            for s in &valid {
                let c = d.dot(s.dir);
                if c >= best {
                    if c > best {
                        best = c;
                        sum = glam::DVec4::ZERO;
                    }
                    let w = f64::from(s.reliability * sharpness_weight(s, res, params));
                    sum += s.radiance.as_dvec3().extend(1.0) * w;
                }
            }
            texels[k] = if sum.w > 0.0 { (sum.truncate() / sum.w).as_vec3() } else { Vec3::ZERO };
        }
        let fill_ms = lap.lap_ms();
        let coverage = coverage(&reached, res, &geo.solid_angle);
        *out = Composition {
            cubemap: Cubemap { res, texels },
            reached,
            coverage,
            times: StageTimes { splat_ms, resolve_ms, fill_ms, ..StageTimes::default() },
            clipped_left_out: 0,
        };
        Ok(())
    }
}
