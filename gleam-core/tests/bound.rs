//! The bound rule (`gleam_core::compose::bound`): a clipped sample is left
//! out where an unclipped one within reach reads at or above it.

mod common;

use common::sample;
use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::clock::NoClock;
use gleam_core::compose::bound::{apply, left_out, REACH};
use gleam_core::compose::fast::{FastComposer, IncrementalComposer};
use gleam_core::compose::reference::ReferenceComposer;
use gleam_core::compose::{Blend, ComposeParams, Composer, Composition, FillMode};
use gleam_core::cubemap::{CubeGeometry, Face};
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::reliability::Reliability;
use gleam_core::sampling::{sample_view, Sample, SampleOrder, SamplingOptions};
use gleam_core::sphere::EquirectMap;
use gleam_core::store::{Batch, SampleStore, StoreConfig};
use gleam_core::view::ViewMeta;
use proptest::prelude::*;

const RES: usize = 16;
const P: ComposeParams = ComposeParams { face_res: RES, radius: 2.0, sharpness: 0.0, fill: FillMode::Pyramid, blend: Blend::Linear };

fn clipped(dir: Vec3, v: f32) -> Sample {
    Sample { clipped: true, source: 1, ..sample(dir, Vec3::splat(v)) }
}

/// The direction of the point `(px, py)` (texel units) of `face` at `RES`.
fn at(face: Face, px: f32, py: f32) -> Vec3 {
    let r = RES as f32;
    face.point(px / r * 2.0 - 1.0, py / r * 2.0 - 1.0).normalize()
}

/// What the rule leaves out of `s` at `RES` and `P`'s radius.
fn out_of(s: &[Sample]) -> Vec<usize> {
    left_out(s.iter(), RES, P.radius)
}

#[test]
fn a_clipped_sample_is_left_out_only_beside_a_reading_at_or_above_it() {
    let c = clipped(at(Face::PosZ, 8.0, 8.0), 1.0);
    // A dim clipped sample far away (another exposure's), so that every
    // reading below takes part.
    let far = clipped(at(Face::NegZ, 8.0, 8.0), 0.05);
    // The radius is 2 texels, so the rule reaches 4 (REACH radii).
    assert_eq!(REACH * P.radius, 4.0);
    let cases = [
        // (unclipped sample: where, value; left out?)
        ((8.5, 8.0), 3.0, true),     // within reach, brighter
        ((10.0, 10.0), 1.0, true),   // at the reach (Manhattan 4), equal
        ((8.5, 8.0), 0.99, false),   // within reach, dimmer: a halo
        ((12.5, 8.0), 50.0, false),  // beyond it
        ((10.5, 10.5), 50.0, false), // Manhattan 5, though within 3.6 by Euclid
    ];
    for ((px, py), v, out) in cases {
        let u = sample(at(Face::PosZ, px, py), Vec3::splat(v));
        let got = out_of(&[u, c, far]);
        assert_eq!(got, if out { vec![1] } else { vec![] }, "unclipped {v} at ({px}, {py})");
        // The rule weighs the largest channel: a reading bright in one.
        let coloured = Sample { radiance: Vec3::new(0.1, v, 0.1), ..u };
        assert_eq!(out_of(&[coloured, c, far]).len(), usize::from(out));
    }
}

#[test]
fn the_rule_sees_across_a_face_edge() {
    // A clipped sample half a texel inside +Z's right edge (+X side) and an
    // unclipped one half a texel inside +X's left edge: one texel apart on
    // the unfolded cube.
    let c = clipped(at(Face::PosZ, RES as f32 - 0.5, 8.0), 2.0);
    let gap = |a: Vec3, b: Vec3| {
        let (pa, pb) = (a / a.abs().max_element(), b / b.abs().max_element());
        RES as f32 * 0.5 * (pa - pb).abs().element_sum()
    };
    let across = [Face::PosX, Face::NegX].into_iter().map(|f| at(f, 0.5, 8.0)).find(|&d| gap(d, c.dir) < 1.5).expect("a neighbouring face");
    let u = sample(across, Vec3::splat(9.0));
    assert_eq!(out_of(&[c, u]), vec![0]);
}

#[test]
fn unclipped_samples_and_invalid_ones_are_never_left_out() {
    let d = at(Face::PosY, 4.0, 4.0);
    let bad = Sample { reliability: f32::NAN, ..clipped(d, 0.5) };
    let s = [sample(d, Vec3::splat(5.0)), sample(d, Vec3::splat(0.1)), bad];
    assert!(left_out(s.iter(), RES, P.radius).is_empty());
    let (kept, n) = apply(&s, RES, P.radius);
    assert!(matches!(kept, std::borrow::Cow::Borrowed(_)) && n == 0);
}

/// Brute force: is `c` within the radius of an unclipped sample reading at
/// or above it (the rule's own definition, over all pairs).
fn dominated(c: &Sample, all: &[Sample], res: usize, radius: f32) -> bool {
    let cube = |d: Vec3| d / d.abs().max_element();
    let m = |v: Vec3| v.max_element();
    all.iter().any(|u| {
        !u.clipped && m(u.radiance) >= m(c.radiance) && res as f32 * 0.5 * (cube(u.dir) - cube(c.dir)).abs().element_sum() <= REACH * radius
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn the_grid_finds_exactly_what_a_search_over_all_pairs_finds(
        raw in prop::collection::vec(((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), 0.0f32..4.0, any::<bool>(), 0u32..3), 1..120),
        res in 4usize..40,
        radius in 1.0f32..4.0,
    ) {
        let s: Vec<Sample> = raw
            .iter()
            .filter(|((x, y, z), ..)| x * x + y * y + z * z > 1e-3)
            .map(|&((x, y, z), v, c, source)| Sample { clipped: c, source, ..sample(Vec3::new(x, y, z), Vec3::new(v, 0.5 * v, 0.25)) })
            .collect();
        let got = left_out(s.iter(), res, radius);
        let want: Vec<usize> = (0..s.len()).filter(|&k| s[k].clipped && dominated(&s[k], &s, res, radius)).collect();
        // Points exactly at the radius may round either way: compare away from it.
        let near_edge = |k: usize| {
            let cube = |d: Vec3| d / d.abs().max_element();
            s.iter().any(|u| {
                let d = res as f32 * 0.5 * (cube(u.dir) - cube(s[k].dir)).abs().element_sum();
                (d - REACH * radius).abs() < 1e-4
            })
        };
        let differ: Vec<usize> = (0..s.len()).filter(|k| got.contains(k) != want.contains(k) && !near_edge(*k)).collect();
        prop_assert!(differ.is_empty(), "grid {got:?} against search {want:?}");
        // Applying it again leaves nothing more out.
        let (kept, n) = apply(&s, res, radius);
        prop_assert_eq!(n, got.len());
        prop_assert_eq!(kept.len(), s.len() - n);
        prop_assert!(left_out(kept.iter(), res, radius).is_empty());
    }
}

/// A room with a lamp: a bright cap round +Y over dim walls.
fn lamp_map() -> EquirectMap {
    EquirectMap::from_fn(256, 128, |d| if d.y > 0.93 { Vec3::splat(40.0) } else { Vec3::new(0.2, 0.25, 0.3) })
}

fn opts(source: u32, deblur: f32) -> SamplingOptions {
    SamplingOptions {
        budget: usize::MAX,
        order: SampleOrder::Stratified,
        reliability: Reliability::PoseSensitivity,
        source,
        clip: Default::default(),
        deblur,
    }
}

/// Samples of one view of `lamp_map` from `azimuth`, 8-bit at `exposure`
/// or HDR.
fn view(azimuth: f64, ldr_exposure: Option<f64>, source: u32, deblur: f32) -> Vec<Sample> {
    let meta = ViewMeta::looking_at_probe(320, 240, 50.0, DVec3::ZERO, 0.03, azimuth, 30.0, 0.3);
    let cap = capture(&lamp_map(), &meta, &CaptureOptions { ldr_exposure, ..CaptureOptions::default() });
    sample_view(&cap.image, &cap.meta, &opts(source, deblur)).expect("sample").0
}

#[test]
fn views_of_one_exposure_lose_nothing() {
    // Every unclipped channel of an 8-bit view is below its clip level, the
    // deblur keeps it so, and every clipped sample reaches it: the rule
    // leaves nothing out of views of one exposure. Two 8-bit views of the
    // same exposure, with and without the deblur; then two HDR views.
    for deblur in [0.0, 2.0, 4.0] {
        let mut s = view(20.0, Some(0.5), 0, deblur);
        assert!(s.iter().any(|x| x.clipped), "the lamp should clip");
        let level = s.iter().filter(|x| x.clipped).map(|x| x.radiance.max_element()).fold(f32::INFINITY, f32::min);
        s.extend(view(200.0, Some(0.5), 1, deblur));
        let brightest = s.iter().filter(|x| !x.clipped).map(|x| x.radiance.max_element()).fold(0.0, f32::max);
        assert!(brightest < level, "deblur {deblur}: an unclipped sample reads {brightest}, the clip level is {level}");
        assert!(left_out(s.iter(), RES, P.radius).is_empty());
    }
    let mut h = view(20.0, None, 0, 2.0);
    h.extend(view(200.0, None, 1, 2.0));
    assert!(h.iter().all(|x| !x.clipped));
    assert!(left_out(h.iter(), RES, P.radius).is_empty());
}

/// The lamp's light in a composition: radiance times solid angle over the
/// texels whose direction lies in the cap.
fn lamp_light(c: &Composition, g: &CubeGeometry) -> f64 {
    (0..c.cubemap.texels.len())
        .filter(|&k| g.dirs[k].y > 0.93)
        .map(|k| f64::from(c.cubemap.texels[k].x) * f64::from(g.solid_angle_of(k)))
        .sum()
}

#[test]
fn an_hdr_view_beside_an_8_bit_one_keeps_the_lamps_light() {
    let params = ComposeParams { face_res: 32, ..P };
    let g = CubeGeometry::new(params.face_res);
    let hdr = view(20.0, None, 0, 2.0);
    let ldr = view(200.0, Some(0.5), 1, 2.0);
    let both: Vec<Sample> = hdr.iter().chain(&ldr).copied().collect();
    // The same samples with the clipped flags dropped: every reading
    // counts, as before the rule.
    let unflagged: Vec<Sample> = both.iter().map(|s| Sample { clipped: false, ..*s }).collect();
    let truth: f64 = (0..g.dirs.len()).filter(|&k| g.dirs[k].y > 0.93).map(|k| 40.0 * f64::from(g.solid_angle_of(k))).sum();
    let composers: [Box<dyn Composer>; 2] = [Box::new(ReferenceComposer::default()), Box::new(FastComposer::default())];
    for mut comp in composers {
        let hdr_only = comp.compose(&hdr, &params, &mut NoClock).expect("compose");
        let with_rule = comp.compose(&both, &params, &mut NoClock).expect("compose");
        let without = comp.compose(&unflagged, &params, &mut NoClock).expect("compose");
        assert_eq!(hdr_only.clipped_left_out, 0);
        assert_eq!(without.clipped_left_out, 0);
        assert!(with_rule.clipped_left_out > 0);
        let (h, w, o) = (lamp_light(&hdr_only, &g), lamp_light(&with_rule, &g), lamp_light(&without, &g));
        // Averaging the clip level in loses light; the rule keeps the HDR
        // view's reading (within 10 % of the HDR view alone, and nearer the
        // truth than without the rule).
        assert!((w - h).abs() < 0.1 * h, "lamp light: HDR view alone {h}, both views {w} (without the rule {o}, truth {truth})");
        assert!((w - truth).abs() < (o - truth).abs(), "lamp light: with the rule {w}, without {o}, truth {truth}");
    }
}

#[test]
fn the_incremental_composer_applies_the_rule_across_batches() {
    let params = ComposeParams { face_res: 32, ..P };
    let hdr = view(20.0, None, 0, 2.0);
    let ldr = view(200.0, Some(0.5), 1, 2.0);
    let mut store = SampleStore::new(StoreConfig { max_age_ms: 1000, capacity: 1 << 20 });
    let mut inc = IncrementalComposer::new();
    let mut fast = FastComposer::default();
    // The 8-bit view alone (summed), the HDR view joins (the rule leaves
    // some out: composed from scratch), both age out and a new 8-bit view
    // arrives (summed again, from sums kept up to date meanwhile).
    let steps = [(&ldr, 1, 0, 10, false), (&hdr, 0, 1, 10, true), (&ldr, 2, 1200, 1200, false)];
    let mut out = Composition::empty();
    for (k, (samples, source, t, now, drops)) in steps.into_iter().enumerate() {
        store.handle_batch(Batch { source, timestamp_ms: t, samples: samples.clone() }, now).expect("batch");
        store.handle_timeout(now);
        inc.apply(inc.delta(&store, now), &params, &mut NoClock, &mut out).expect("apply");
        let mut held = Vec::new();
        store.live_samples(now, &mut held);
        let scratch = fast.compose(&held, &params, &mut NoClock).expect("compose");
        assert_eq!(out.clipped_left_out, scratch.clipped_left_out, "step {k}");
        assert_eq!(out.clipped_left_out > 0, drops, "step {k}");
        assert_eq!(out.reached, scratch.reached, "step {k}");
        for (a, b) in out.cubemap.texels.iter().zip(&scratch.cubemap.texels) {
            assert_vec_close!(*a, *b, 1e-4 * b.max_element().max(1.0));
        }
    }
}
