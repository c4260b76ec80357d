//! The log blend ([`Blend::Log`]): the estimator's weighted mean taken of
//! log radiance, with each block's energy restored from the linear mean.
//!
//! Where a bright sample and dark ones reach the same texels, the linear
//! mean spreads the bright one's light into the dark texels, and log error
//! punishes light in a dark texel most. The weighted mean of log radiance
//! (a weighted geometric mean) leaks less, but loses energy (a geometric
//! mean is below the arithmetic one), so each block of texels is scaled to
//! the linear estimate's energy there. Per channel `c`, texel `x` in block
//! `B` (of [`ENERGY_BLOCK`] x [`ENERGY_BLOCK`] texels of one face):
//!
//! `g_c(x) = eps (exp(sum_i w_i(x) ln(1 + u_ic / eps) / sum_i w_i(x)) - 1)`
//!
//! `L_c(x) = g_c(x) (sum_{y in B} Omega_y u_c(y)) / (sum_{y in B} Omega_y g_c(y))`
//!
//! with `w_i` the composer's weights, `u_c` its linear estimate ([`Blend::Linear`])
//! and `eps` = [`LOG_EPS`]; a block whose `g_c` is 0 everywhere keeps `g_c`.
//! Both passes are the same composer on the same samples (the second with
//! each radiance mapped to `ln(1 + u / eps)`, which is finite and
//! non-negative for every valid sample), so they reach the same texels and
//! fill the same holes from the same samples: the fill copies, and copying
//! commutes with the map. So where one sample decides a texel `g_c = u_c`
//! before the scaling, and each block keeps the linear estimate's energy
//! exactly (up to rounding).
//!
//! Measured (docs/results.md): lower mean log error than the linear mean,
//! by 1 % with one view to 8 % with eight, about the same SH error; it costs
//! two compositions, an exponential per texel and channel, and the restore
//! (about three times the linear composition).

use super::{Blend, ComposeError, ComposeParams, Composer, Composition};
use crate::clock::Clock;
use crate::cubemap::face_solid_angles;
use crate::sampling::Sample;
use glam::{DVec3, Vec3};

/// `eps` of the log map `ln(1 + u / eps)`: far below any radiance a
/// camera records in the relative units used (an 8-bit view's darkest
/// non-zero value is about 3e-4 of its exposure's white), so that for
/// recorded values the map is `ln u - ln eps`, a plain logarithm.
pub const LOG_EPS: f32 = 1e-6;

/// Side of a block whose energy is restored, texels (the last block of a
/// face's row or column is smaller when the face resolution is not a
/// multiple). Chosen by measured error (docs/results.md): 16 keeps the SH
/// error of the linear mean; whole faces raise it.
pub const ENERGY_BLOCK: usize = 16;

/// Scratch of the log blend, kept by a composer between compositions.
#[derive(Debug, Default)]
pub struct LogBlendScratch {
    /// The samples with their radiance mapped to `ln(1 + u / eps)`.
    log_samples: Vec<Sample>,
    /// The composition of those samples.
    log_out: Composition,
    /// Solid angle of each texel of one face, for the resolution
    /// `solid_res` (the restore weighs texels by it).
    solid_angle: Vec<f64>,
    /// The resolution of `solid_angle` (0 before the first use).
    solid_res: usize,
    /// Per block of the row of blocks being restored: (linear energy, log
    /// blend's energy), kept so that a composition allocates nothing.
    energy: Vec<(DVec3, DVec3)>,
    /// Per block of that row: the per-channel scale.
    scale: Vec<Vec3>,
}

/// `ln(1 + u / eps)`, per channel. `u` must be finite and non-negative (a
/// valid sample's radiance); the quotient is capped at `f32::MAX`, so the
/// result is finite (at most about 88.7).
#[must_use]
pub fn to_log(u: Vec3) -> Vec3 {
    let f = |c: f32| (c / LOG_EPS).min(f32::MAX).ln_1p();
    Vec3::new(f(u.x), f(u.y), f(u.z))
}

/// `s` with its radiance mapped by [`to_log`]: what the log pass composes.
#[must_use]
pub fn log_sample(s: &Sample) -> Sample {
    Sample { radiance: to_log(s.radiance), ..*s }
}

/// `ln eps`.
const LN_EPS: f32 = -13.815_511;

/// `eps (exp(v) - 1)`, per channel: the inverse of [`to_log`], computed as
/// `exp(v + ln eps) - eps` so that it stays finite for every value
/// [`to_log`] gives (up to about 88.7, where `exp(v)` alone would overflow),
/// and at least 0. `v` must be finite.
#[must_use]
pub fn from_log(v: Vec3) -> Vec3 {
    let f = |c: f32| ((c + LN_EPS).exp() - LOG_EPS).max(0.0);
    Vec3::new(f(v.x), f(v.y), f(v.z))
}

impl LogBlendScratch {
    /// Composes `samples` with `inner` twice, linearly and in log radiance,
    /// each as given ([`Composer::compose_as_given`]: the bound rule was
    /// applied before), and writes the log blend into `out` (module docs). `params.blend` is
    /// ignored (both passes are linear composer runs). Stage times are the
    /// sums of both passes; the restore is counted in `resolve_ms`. On
    /// error `out` is unchanged.
    pub fn compose(
        &mut self,
        inner: &mut dyn Composer,
        samples: &[Sample],
        params: &ComposeParams,
        clock: &mut dyn Clock,
        out: &mut Composition,
    ) -> Result<(), ComposeError> {
        let linear = ComposeParams { blend: Blend::Linear, ..*params };
        inner.compose_as_given(samples, &linear, clock, out)?;
        // The log pass cannot fail where the linear one succeeded: the log
        // samples are valid exactly where the samples are, and the
        // parameters are the same.
        self.log_samples.clear();
        self.log_samples.extend(samples.iter().map(log_sample));
        inner.compose_as_given(&self.log_samples, &linear, clock, &mut self.log_out)?;
        self.finish(clock, out);
        Ok(())
    }

    /// Where a composer that keeps its own log pass (the incremental one)
    /// writes it: the composition of the samples mapped by [`log_sample`],
    /// then [`LogBlendScratch::finish`].
    pub(crate) fn log_out(&mut self) -> &mut Composition {
        &mut self.log_out
    }

    /// Replaces `out`'s texels (the linear composition) by the log blend of
    /// the log pass held, scaled to their energy block by block, and adds
    /// the log pass's stage times to `out`'s (the restore in `resolve_ms`).
    pub(crate) fn finish(&mut self, clock: &mut dyn Clock, out: &mut Composition) {
        let t0 = clock.now_s();
        self.restore(&mut out.cubemap.texels, out.cubemap.res);
        let restore_ms = (clock.now_s() - t0) * 1e3;
        out.times.splat_ms += self.log_out.times.splat_ms;
        out.times.resolve_ms += self.log_out.times.resolve_ms + restore_ms;
        out.times.fill_ms += self.log_out.times.fill_ms;
    }

    /// Replaces `texels` (the linear estimate, faces of `res`) by the log
    /// blend of `self.log_out` scaled to their energy, block by block.
    fn restore(&mut self, texels: &mut [Vec3], res: usize) {
        if self.solid_res != res {
            self.solid_angle = face_solid_angles(res);
            self.solid_res = res;
        }
        // g = eps (exp(v) - 1), once per texel, in place.
        let g = &mut self.log_out.cubemap.texels;
        for t in g.iter_mut() {
            *t = from_log(*t);
        }
        // Row by row (memory order), each row's segments summed into its
        // block's accumulators: per block, (linear energy, log energy).
        let blocks = res.div_ceil(ENERGY_BLOCK);
        let (energy, scale) = (&mut self.energy, &mut self.scale);
        energy.resize(blocks, (DVec3::ZERO, DVec3::ZERO));
        scale.resize(blocks, Vec3::ONE);
        for face in 0..6 {
            for bj in (0..res).step_by(ENERGY_BLOCK) {
                let rows = bj..(bj + ENERGY_BLOCK).min(res);
                energy.fill((DVec3::ZERO, DVec3::ZERO));
                for j in rows.clone() {
                    let at = (face * res + j) * res;
                    let (lin, log, omega) = (&texels[at..at + res], &g[at..at + res], &self.solid_angle[j * res..(j + 1) * res]);
                    for (b, e) in energy.iter_mut().enumerate() {
                        let seg = b * ENERGY_BLOCK..((b + 1) * ENERGY_BLOCK).min(res);
                        for ((l, q), &o) in lin[seg.clone()].iter().zip(&log[seg.clone()]).zip(&omega[seg]) {
                            e.0 += l.as_dvec3() * o;
                            e.1 += q.as_dvec3() * o;
                        }
                    }
                }
                let ratio = |l: f64, g: f64| if g > 0.0 { l / g } else { 1.0 };
                for (s, (l, q)) in scale.iter_mut().zip(energy.iter()) {
                    *s = DVec3::new(ratio(l.x, q.x), ratio(l.y, q.y), ratio(l.z, q.z)).as_vec3();
                }
                for j in rows {
                    let at = (face * res + j) * res;
                    for (i, (t, q)) in texels[at..at + res].iter_mut().zip(&g[at..at + res]).enumerate() {
                        *t = (*q * scale[i / ENERGY_BLOCK]).min(Vec3::splat(f32::MAX));
                    }
                }
            }
        }
    }
}
