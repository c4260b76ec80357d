//! Detail where one view saw a direction, the average where views overlap,
//! and the irradiance of the average ([`crate::policy::Policy::detail_radius`]:
//! `unwrap`'s and `demo`'s still views, at any budget).
//!
//! A composer's radius trades two errors. One view's ball pixels are sparse
//! on the cube (about ten texels a pixel on 128 px faces), so a radius of
//! two texels carries a bright pixel's light over its dark neighbours; the
//! log error wants the nearest pixel there (radius 1). Where several views
//! overlap, the average over two texels evens out their disagreements and
//! the SH irradiance error wants it. So, with `rho` the policy's radius and
//! `rho_d` the detail radius:
//!
//! - `D` = the composition at `rho` (the dense map), `F` = the composition
//!   at `rho_d` (the detail map), both with the policy's fill;
//! - `n(t)` = the number of sources whose samples alone, composed at `rho`,
//!   reach texel `t`;
//! - `M(t) = D(t)` where `n(t) >= 2`, else `F(t)` (the mixed map);
//! - per channel `c` and texel direction `d_t`:
//!   `L(t)_c = M(t)_c * clamp(E_D(d_t)_c / E_M(d_t)_c, 1 / RATIO_BOUND, RATIO_BOUND)`,
//!   with `E_X` the 9-coefficient SH irradiance of map `X`
//!   ([`crate::sh::Sh9::project_cube`], [`crate::sh::Sh9::irradiance`]); the
//!   ratio is 1 where either irradiance is not positive.
//!
//! The last step gives the result about the dense map's irradiance (the
//! ratio is smooth, so it changes the low band by about itself), while the
//! detail keeps its place. Once, not iterated: three rounds brought the SH
//! error nearer the dense map's but moved warehouse's dominant light by 91°
//! (docs/results.md, "Detail where one view saw, the average where views
//! overlap").
//!
//! The estimate's SH irradiance is `E_D` itself ([`Detailed::irradiance`]),
//! not the projection of `L`: irradiance is an integral over a hemisphere,
//! which the average over overlapping views estimates better than the
//! detail (measured: with `E_L` the SH error was higher than the
//! reference's in 27 of 48 configurations, up to 2.2 times; docs/results.md,
//! "The estimate's irradiance from the dense map"). So the cubemap and the
//! SH are two estimates from the same samples, each by the rule that
//! measured better for it; the ratio step brings `E_L` near `E_D`.
//!
//! The bound rule ([`super::bound`]) runs once, at `rho`, and all three
//! kinds of composition take the samples it keeps.
//!
//! It costs `2 + sources` compositions (the per-source ones with the pyramid
//! fill: only their reached texels are read) and two SH projections: for
//! still views, composed once. The reference composer does not use it: it
//! is the paper's algorithm.

use super::{ComposeError, ComposeParams, Composer, Composition, FillMode};
use crate::clock::{Clock, Lap};
use crate::cubemap::CubeGeometry;
use crate::sampling::{Sample, SourceId};
use crate::sh::Sh9;
use crate::sphere::CubeView;
use glam::Vec3;
use std::collections::BTreeMap;

/// The bound on the irradiance ratio of a texel, both ways. The two maps
/// hold the same samples, so their irradiance differs by a few percent
/// (docs/results.md); the bound only keeps a texel within a factor of 4 of
/// the mixed map wherever the irradiance of either is near 0.
pub const RATIO_BOUND: f32 = 4.0;

/// What [`compose_detailed`] gives.
#[derive(Debug, Clone)]
pub struct Detailed {
    /// The result `L`: the mixed map with the ratio applied; its `reached`
    /// and coverage are the dense composition's.
    pub composition: Composition,
    /// `E_D`, the dense map's SH irradiance: the estimate's SH.
    pub irradiance: Sh9,
}

/// Composes `samples` as the module docs say. `params.radius` is `rho`;
/// `detail_radius` must be at least 1 and finite. `geometry` must be of
/// `params.face_res`. The result's stage times are the sums over its
/// compositions, the mixing and the ratio counted in `fill_ms`; its
/// `reached` and coverage are the dense composition's (what the samples
/// reach at the policy's radius), `clipped_left_out` the bound rule's at
/// that radius. The dense map's SH irradiance comes with it.
pub fn compose_detailed(
    composer: &mut dyn Composer,
    samples: &[Sample],
    params: &ComposeParams,
    detail_radius: f32,
    geometry: &CubeGeometry,
    clock: &mut dyn Clock,
) -> Result<Detailed, ComposeError> {
    // The bound rule once, at the policy's radius, for every composition
    // below: which clipped samples stand for no light of their own does not
    // depend on the detail radius (at a radius of 1 the rule would reach
    // half as far and keep clipped samples the dense map leaves out).
    let (kept, left_out) = super::bound::apply(samples, params.face_res, params.radius);
    let samples: &[Sample] = &kept;
    let compose = |composer: &mut dyn Composer, s: &[Sample], p: &ComposeParams, clock: &mut dyn Clock| {
        let mut c = Composition::empty();
        composer.compose_as_given(s, p, clock, &mut c).map(|()| c)
    };
    let dense = compose(composer, samples, params, clock)?;
    let mut out = compose(composer, samples, &ComposeParams { radius: detail_radius, ..*params }, clock)?;
    let n = out.cubemap.texels.len();
    // How many sources reach each texel alone (each source's samples
    // gathered in one pass, in input order).
    let mut by_source: BTreeMap<SourceId, Vec<Sample>> = BTreeMap::new();
    for s in samples {
        by_source.entry(s.source).or_default().push(*s);
    }
    let mut count = vec![0u16; n];
    let reach_params = ComposeParams { fill: FillMode::Pyramid, ..*params };
    let mut times = [dense.times, out.times];
    for own in by_source.values() {
        let one = compose(composer, own, &reach_params, clock)?;
        for (c, &r) in count.iter_mut().zip(&one.reached) {
            *c = c.saturating_add(u16::from(r));
        }
        times[0].splat_ms += one.times.splat_ms;
        times[0].resolve_ms += one.times.resolve_ms;
        times[0].fill_ms += one.times.fill_ms;
    }
    let mut lap = Lap::start(clock);
    for (k, _) in count.iter().enumerate().filter(|(_, c)| **c >= 2) {
        out.cubemap.texels[k] = dense.cubemap.texels[k];
    }
    let e_dense = Sh9::project_cube(&CubeView { map: &dense.cubemap, geometry });
    let e_mixed = Sh9::project_cube(&CubeView { map: &out.cubemap, geometry });
    for (t, &d) in out.cubemap.texels.iter_mut().zip(&geometry.dirs) {
        *t *= irradiance_ratio(e_dense.irradiance(d), e_mixed.irradiance(d));
    }
    // What the samples reach is the dense composition's (the detail radius
    // only narrows where a lone view's value is taken from).
    out.reached.clone_from(&dense.reached);
    out.coverage = dense.coverage;
    out.clipped_left_out = left_out;
    out.times.splat_ms = times[0].splat_ms + times[1].splat_ms;
    out.times.resolve_ms = times[0].resolve_ms + times[1].resolve_ms;
    out.times.fill_ms = times[0].fill_ms + times[1].fill_ms + lap.lap_ms();
    Ok(Detailed { composition: out, irradiance: e_dense })
}

/// `clamp(dense / mixed, 1 / RATIO_BOUND, RATIO_BOUND)` per channel, 1
/// where either is not positive (or not finite).
#[must_use]
pub fn irradiance_ratio(dense: Vec3, mixed: Vec3) -> Vec3 {
    let ok = dense.cmpgt(Vec3::ZERO) & mixed.cmpgt(Vec3::ZERO) & dense.is_finite_mask() & mixed.is_finite_mask();
    Vec3::select(ok, (dense / mixed).clamp(Vec3::splat(1.0 / RATIO_BOUND), Vec3::splat(RATIO_BOUND)), Vec3::ONE)
}
