//! The geometric fill ([`super::FillMode::Geometric`]): after the exact
//! nearest-sample fill ([`super::FillMode::Exact`]), each hole takes the
//! geometric mean of the reached texels round it, no brighter than the
//! nearest fill gave it, and the light it gives up goes to the brighter of
//! those texels. (The pass itself works on any fill's output; stop 29 ran
//! it on the pyramid's, whose energy gave a higher SH error: see
//! docs/results.md, "The geometric fill on the exact fill".)
//!
//! A nearest fill copies into a hole the value of whichever sample is
//! nearest, so where a bright sample is nearest to holes that lie among
//! dark samples its light covers their area too; log error punishes light
//! in a dark place most. A geometric mean of the texels round a hole is
//! dominated by the dark ones, and a hole that takes it keeps that light
//! out. So the light stays where it was seen, the energy the hole gives up
//! goes to the texels round it that are brighter than its new value, in
//! proportion to how much brighter. Per hole `h` (not reached), with
//! `W(h)` the reached texels of its face within [`REACH`] texels of it in
//! both rows and columns (a square window, cut at the face's edges),
//! `u` the values after the nearest fill and `Omega` the texels' solid
//! angles, per channel `c`:
//!
//! `g_c = eps (exp(mean_{w in W} ln(1 + u_wc / eps)) - 1)`
//!
//! `v_hc = min(g_c, u_hc)`, the hole's new value;
//!
//! `e_c = Omega_h (u_hc - v_hc) >= 0`, the energy it gives up;
//!
//! each `w` in `W` gains `e_c a_wc / sum_W a_c` of energy, that is
//! `e_c a_wc / (Omega_w sum_W a_c)` of radiance, with
//! `a_wc = Omega_w max(u_wc - v_hc, 0)`,
//!
//! `eps` = [`super::blend::LOG_EPS`] (the log blend's map, so a texel of 0
//! is no singularity). Where `W` is empty or `sum_W a_c = 0` (nothing round
//! the hole is brighter) the hole keeps `u_hc`.
//!
//! No texel is raised above `m_wc`, the largest value among the reached
//! texels within [`REACH`] of it before the pass: the pass makes no new
//! peak. (Without that bound a bright texel among holes took the light of
//! all of them, up to three times the true light, and the dominant light
//! moved to such a texel: 20 to 30° on lab, docs/results.md.) Where the
//! gains a texel is offered exceed its room `Omega_w (m_wc - u_wc)`, every
//! hole's share to it is scaled by `room / offered`, and each hole keeps
//! what it could not give: its value is `u_hc - given_c / Omega_h`, between
//! `v_hc` and `u_hc`.
//!
//! Every `g`, `v`, share and bound is computed from the values before the
//! pass, so the result does not depend on the order the holes are visited
//! in; gains are summed in f64 in hole order and added at the end, and every
//! difference is taken in f64 (a hole that gives nearly all of a bright
//! value keeps a small remainder, which f32 differences would swamp).
//!
//! What holds, by construction and tested (`gleam-core/tests/geometric.rs`):
//! the map's energy `sum Omega u` per channel is unchanged (up to
//! rounding); no hole gets brighter and no reached texel darker, nor above
//! its bound `m`; every value stays finite and non-negative; a map whose
//! reached texels are all equal is unchanged. The window stops at face
//! edges: a hole near one has fewer texels round it.
//!
//! Measured (docs/results.md, "The geometric fill"): with every ball pixel
//! of the six shared maps, on the pyramid's fill, it lowered fast's log
//! error in 41 of 48 configurations (mean 0.1929 to 0.1895) and moved the
//! SH error by at most 0.0003; on the exact fill the mean is 0.1893 and the
//! SH error the reference's. It costs about `(2 REACH + 1)²` reads and a
//! few products a hole, four times over: with the exact fill before it,
//! tens of times the pyramid fill's whole composition for the SV preset,
//! so it is `unwrap`'s default for still views (composed once), not the
//! presets'.

use super::blend::{from_log, to_log};
use super::Composition;
use crate::cubemap::face_solid_angles;
use glam::{DVec3, Vec3};

/// Half the side of the window round a hole (and round a texel, for its
/// bound), texels: the window is `(2 REACH + 1)²` texels. Chosen by
/// measured error (docs/results.md): 3 and 4 gave about the same mean log
/// error, 2 more.
pub const REACH: usize = 3;

/// One hole's part in the pass.
#[derive(Debug, Clone, Copy)]
struct Hole {
    /// Its texel index.
    h: usize,
    /// `v`: its value if it gives all it offers.
    v: Vec3,
    /// Per channel, the energy it offers over `sum_W a`
    /// (`Omega_h (u_h - v) / sum_W a`; 0 where nothing round it is
    /// brighter): texel `w` is offered `rate a_w`.
    rate: DVec3,
}

/// Scratch of the geometric fill, kept by a composer between compositions.
#[derive(Debug, Default)]
pub struct GeometricFill {
    /// Solid angle of each texel of one face, for the resolution
    /// `solid_res` (energy is counted with it).
    solid_angle: Vec<f64>,
    /// The resolution of `solid_angle` (0 before the first use).
    solid_res: usize,
    /// The values before the pass (every `g`, `v`, share and bound reads
    /// these).
    before: Vec<Vec3>,
    /// `ln(1 + u / eps)` of every reached texel (holes: unused), so that
    /// each is taken once, not once a window.
    logs: Vec<Vec3>,
    /// Per texel offered light, its bound `m` ([`REACH`] round it; 0 for
    /// the others).
    bound: Vec<Vec3>,
    /// The holes that offer light.
    holes: Vec<Hole>,
    /// Per texel, the energy offered to it, then the part of each offer it
    /// takes (`min(1, room / offered)`), per channel.
    offered: Vec<DVec3>,
    /// Energy gained by each texel, summed over the holes.
    gain: Vec<DVec3>,
}

/// The texels of face `base` (its first index) within `REACH` of `(i, j)`
/// that were reached, row by row.
fn window(reached: &[bool], base: usize, res: usize, i: usize, j: usize) -> impl Iterator<Item = usize> + '_ {
    let cols = i.saturating_sub(REACH)..(i + REACH + 1).min(res);
    (j.saturating_sub(REACH)..(j + REACH + 1).min(res))
        .flat_map(move |jj| cols.clone().map(move |ii| base + jj * res + ii))
        .filter(move |&w| reached[w])
}

impl GeometricFill {
    /// Applies the pass (module docs) to `out`, whose holes (texels not
    /// `reached`) hold the nearest fill's values. `out.cubemap.texels` and
    /// `out.reached` must have `6 res²` entries (else nothing changes),
    /// every value finite and non-negative (a composer's output).
    pub fn apply(&mut self, out: &mut Composition) {
        let res = out.cubemap.res;
        let per_face = res * res;
        let n = 6 * per_face;
        if res == 0 || out.cubemap.texels.len() != n || out.reached.len() != n {
            return;
        }
        if self.solid_res != res {
            self.solid_angle = face_solid_angles(res);
            self.solid_res = res;
        }
        let reached = &out.reached;
        self.before.clear();
        self.before.extend_from_slice(&out.cubemap.texels);
        self.logs.clear();
        self.logs.extend(self.before.iter().zip(reached).map(|(&u, &r)| if r { to_log(u) } else { Vec3::ZERO }));
        let (before, logs, omega) = (&self.before, &self.logs, &self.solid_angle);
        // a_w for a hole of value v, all three channels.
        let share = |w: usize, v: DVec3| (before[w].as_dvec3() - v).max(DVec3::ZERO) * omega[w % per_face];
        // The texels of the window round texel k (reached ones only).
        let window = |k: usize| window(reached, k / per_face * per_face, res, k % res, k % per_face / res);

        // The holes' offers.
        self.holes.clear();
        for k in 0..n {
            if reached[k] {
                continue;
            }
            let (mut sum, mut count) = (DVec3::ZERO, 0u32);
            for w in window(k) {
                sum += logs[w].as_dvec3();
                count += 1;
            }
            if count == 0 {
                continue;
            }
            let u = before[k];
            let v = from_log((sum / f64::from(count)).as_vec3()).min(u);
            let vd = v.as_dvec3();
            let total = window(k).fold(DVec3::ZERO, |t, w| t + share(w, vd));
            let offer = (u.as_dvec3() - vd) * omega[k % per_face];
            let rate = DVec3::select(total.cmpgt(DVec3::ZERO), offer / total, DVec3::ZERO);
            if rate.cmpgt(DVec3::ZERO).any() {
                self.holes.push(Hole { h: k, v, rate });
            }
        }
        // What each texel is offered, then the part of it that it takes.
        self.offered.clear();
        self.offered.resize(n, DVec3::ZERO);
        for hole in &self.holes {
            let vd = hole.v.as_dvec3();
            for w in window(hole.h) {
                self.offered[w] += hole.rate * share(w, vd);
            }
        }
        // The bound of each texel offered anything (only those: a dense map
        // has few holes and many reached texels).
        self.bound.clear();
        self.bound.resize(n, Vec3::ZERO);
        for (w, o) in self.offered.iter_mut().enumerate() {
            if *o == DVec3::ZERO {
                continue;
            }
            self.bound[w] = window(w).fold(Vec3::ZERO, |m, x| m.max(before[x]));
            let room = (self.bound[w].as_dvec3() - before[w].as_dvec3()) * omega[w % per_face];
            *o = DVec3::select(o.cmpgt(room), (room / *o).max(DVec3::ZERO), DVec3::ONE);
        }
        // The offers as taken: each hole keeps what it could not give.
        self.gain.clear();
        self.gain.resize(n, DVec3::ZERO);
        let texels = &mut out.cubemap.texels;
        for hole in &self.holes {
            let vd = hole.v.as_dvec3();
            let mut given = DVec3::ZERO;
            for w in window(hole.h) {
                let x = hole.rate * share(w, vd) * self.offered[w];
                self.gain[w] += x;
                given += x;
            }
            let u = before[hole.h].as_dvec3();
            texels[hole.h] = (u - given / omega[hole.h % per_face]).max(DVec3::ZERO).as_vec3();
        }
        for (k, (t, g)) in texels.iter_mut().zip(&self.gain).enumerate() {
            if *g != DVec3::ZERO {
                *t = (t.as_dvec3() + *g / omega[k % per_face]).as_vec3().min(self.bound[k]).max(*t);
            }
        }
    }
}
