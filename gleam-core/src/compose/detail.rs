//! Detail where one view saw a direction, the average where views overlap,
//! and the irradiance of the views' blend ([`crate::policy::Policy::detail_radius`]:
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
//! The estimate's SH irradiance is not the projection of `L`: irradiance
//! is an integral over a hemisphere, which the average over overlapping
//! views estimates better than the detail (measured: with `E_L` the SH
//! error was higher than the reference's in 27 of 48 configurations, up to
//! 2.2 times; docs/results.md, "The estimate's irradiance from the dense
//! map"). With one source it is `E_D`. With two or more it is `E_B`, the
//! irradiance of the blend of the sources' own maps:
//!
//! - `V_s` = the composition of source `s`'s samples alone at `rho`, with
//!   the policy's fill; `R_s` = the composition of the same samples with
//!   each one's radiance replaced by its reliability (the pyramid fill);
//! - `[s saw t]` = 1 where `s`'s samples reached a texel of the block of
//!   [`BLEND_BLOCK`]² texels holding `t`, else 0;
//! - `B(t) = sum_s [s saw t] R_s(t) V_s(t) / sum_s [s saw t] R_s(t)`, and
//!   `D(t)` where no source saw the block.
//!
//! Where the bound rule ([`super::bound`]) leaves samples out (views of
//! different exposure: never for views of one), it is `E_D`: an 8-bit
//! view's own map holds its clipped light at the bound, and the blend
//! mixes that into the HDR view's; the joint composition, which the rule
//! gives the HDR view's readings there, keeps it (measured: docs/results.md,
//! "The irradiance of the blend of the views").
//!
//! Why not `E_D`: composing the views' samples together gave more light
//! than composing any one view alone, and it went into the SH. Measured
//! (docs/results.md, "The irradiance of the blend of the views"): workshop
//! turned by 73 columns, four HDR views at every pixel, energy (solid angle
//! times luminance summed over the map) 10.61 for `D` against 10.40 to
//! 10.58 for each view alone and 10.49 for the truth, most of the excess
//! beside two small lamps; SH error 0.053 with `E_D` (the plain unwrap
//! 0.024), 0.0031 with `E_B`. The excess stayed with uniform reliability,
//! no sharpness weight, no deblurring and the exact fill, so which step of
//! the joint composition makes it is not known. Each view alone keeps its
//! light to about 1 %, and a blend whose weights vary smoothly over the
//! sphere (the reliability, not where each sample fell) keeps it too. Over
//! 24 configurations of four views the joint map's energy is off by 0.60 %
//! rms, about one view's 0.54 %, the mean of the four views' by 0.23 %: an
//! error that more views do not shrink in the joint map, and the blend does. The
//! block mask keeps a source's fill out of where it saw nothing (two
//! sources that each saw one hemisphere: test
//! `a_source_counts_only_where_it_saw`); it measured about the same as no
//! mask on the views of a ring. `L` stays as it was (the ratio step aims
//! at `E_D`): aiming it at `E_B` raised the 8-bit views' log error (by
//! 1.5 % on the mean over the configurations measured).
//!
//! The bound rule ([`super::bound`]) runs once, at `rho`, and all three
//! kinds of composition take the samples it keeps.
//!
//! It costs `2 + sources` compositions with one source or samples left out
//! (the per-source ones with the pyramid fill: only their reached texels
//! are read), `2 + 2 sources` with the blend, and two or three SH
//! projections: for still views, composed once. The reference composer
//! does not use it: it is the paper's algorithm.

use super::{ComposeError, ComposeParams, Composer, Composition, FillMode};
use crate::clock::{Clock, Lap};
use crate::cubemap::{CubeGeometry, Cubemap};
use crate::sampling::{Sample, SourceId};
use crate::sh::Sh9;
use crate::sphere::CubeView;
use glam::{DVec3, Vec3};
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
    /// The estimate's SH: `E_D`, the dense map's irradiance, with one
    /// source or samples left out by the bound rule; `E_B`, the irradiance
    /// of the blend of the sources' own maps, otherwise (module docs).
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
    let mut add_times = |t: &crate::clock::StageTimes| {
        times[0].splat_ms += t.splat_ms;
        times[0].resolve_ms += t.resolve_ms;
        times[0].fill_ms += t.fill_ms;
    };
    // With two sources or more, each source's own map (with the policy's
    // fill: every texel) and reliability map go into the blend `B`; with
    // one, `B` would be the dense map itself. Not where the bound rule left
    // samples out (views of different exposure: module docs).
    let mut blend = (by_source.len() >= 2 && left_out == 0).then(|| SourceBlend::new(params.face_res));
    for own in by_source.values() {
        let one = compose(composer, own, if blend.is_some() { params } else { &reach_params }, clock)?;
        for (c, &r) in count.iter_mut().zip(&one.reached) {
            *c = c.saturating_add(u16::from(r));
        }
        add_times(&one.times);
        if let Some(b) = blend.as_mut() {
            let marks: Vec<Sample> = own.iter().map(|s| Sample { radiance: Vec3::splat(s.reliability), ..*s }).collect();
            let reliability = compose(composer, &marks, &reach_params, clock)?;
            add_times(&reliability.times);
            b.add(&one, &reliability.cubemap);
        }
    }
    let mut lap = Lap::start(clock);
    for (k, _) in count.iter().enumerate().filter(|(_, c)| **c >= 2) {
        out.cubemap.texels[k] = dense.cubemap.texels[k];
    }
    let e_dense = Sh9::project_cube(&CubeView { map: &dense.cubemap, geometry });
    let e_blend = blend.map_or(e_dense, |b| Sh9::project_cube(&CubeView { map: &b.map(&dense.cubemap), geometry }));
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
    Ok(Detailed { composition: out, irradiance: e_blend })
}

/// Side of the blocks of texels (of one face) by which the blend tells
/// where a source saw: a source's map counts in a block where its samples
/// reached a texel of it, and nowhere else. Coarser than the gaps between
/// one view's samples on 128 px faces (a few texels), finer than the part
/// of the sphere a view does not see (behind the ball, tens of degrees).
pub const BLEND_BLOCK: usize = 8;

/// The block of [`BLEND_BLOCK`]² texels that texel `k` (faces of `res`)
/// lies in: blocks are numbered face by face, row by row,
/// `res.div_ceil(BLEND_BLOCK)` a side. `k` must be below `6 res²`.
#[must_use]
pub fn block_of(k: usize, res: usize) -> usize {
    let bpf = res.div_ceil(BLEND_BLOCK);
    let (f, j, i) = (k / (res * res), k / res % res, k % res);
    (f * bpf + j / BLEND_BLOCK) * bpf + i / BLEND_BLOCK
}

/// The blend `B` of the sources' own maps (module docs), as per-texel sums.
#[derive(Debug)]
struct SourceBlend {
    /// Face resolution of the maps blended.
    res: usize,
    /// Per texel, `sum_s [s saw t] R_s(t) V_s(t)`, in f64 as the composers'
    /// sums are (the sources are added in the order of their ids).
    num: Vec<DVec3>,
    /// Per texel, `sum_s [s saw t] R_s(t)`.
    den: Vec<f64>,
}

impl SourceBlend {
    /// No source yet, for faces of `res`.
    fn new(res: usize) -> SourceBlend {
        let n = 6 * res * res;
        SourceBlend { res, num: vec![DVec3::ZERO; n], den: vec![0.0; n] }
    }

    /// Adds one source: `own` its composition (map `V_s`, and where its
    /// samples reached), `reliability` its reliability map `R_s` (the
    /// composer's estimate of the samples' reliability, in every channel).
    fn add(&mut self, own: &Composition, reliability: &Cubemap) {
        let bpf = self.res.div_ceil(BLEND_BLOCK);
        let mut seen = vec![false; 6 * bpf * bpf];
        for (k, _) in own.reached.iter().enumerate().filter(|(_, r)| **r) {
            seen[block_of(k, self.res)] = true;
        }
        let texels = own.cubemap.texels.iter().zip(&reliability.texels);
        for (k, ((num, den), (v, r))) in self.num.iter_mut().zip(self.den.iter_mut()).zip(texels).enumerate() {
            if seen[block_of(k, self.res)] {
                let w = f64::from(r.x);
                *num += w * v.as_dvec3();
                *den += w;
            }
        }
    }

    /// The blended map: `num / den`, and `fallback`'s texel where no source
    /// saw the block (or the reliabilities sum to 0).
    fn map(&self, fallback: &Cubemap) -> Cubemap {
        let texels = self.num.iter().zip(&self.den).zip(&fallback.texels);
        Cubemap { res: self.res, texels: texels.map(|((num, &den), &f)| if den > 0.0 { (*num / den).as_vec3() } else { f }).collect() }
    }
}

/// `clamp(dense / mixed, 1 / RATIO_BOUND, RATIO_BOUND)` per channel, 1
/// where either is not positive (or not finite).
#[must_use]
pub fn irradiance_ratio(dense: Vec3, mixed: Vec3) -> Vec3 {
    let ok = dense.cmpgt(Vec3::ZERO) & mixed.cmpgt(Vec3::ZERO) & dense.is_finite_mask() & mixed.is_finite_mask();
    Vec3::select(ok, (dense / mixed).clamp(Vec3::splat(1.0 / RATIO_BOUND), Vec3::splat(RATIO_BOUND)), Vec3::ONE)
}
