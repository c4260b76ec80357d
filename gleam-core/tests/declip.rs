//! Clipped light recovered from its halo (`gleam_core::declip`), checked on
//! images whose true values are known by construction: sources of known
//! radiance, each pixel the exact mean over its area (16x16 points), then
//! 8-bit sRGB with the clip level at 1.

use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::declip::{recover, ClipMode, Region, MAX_RATIO};
use gleam_core::geom::linear_to_srgb;
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::reliability::Reliability;
use gleam_core::sampling::{sample_view, SampleOrder, SamplingOptions};
use gleam_core::sphere::EquirectMap;
use gleam_core::view::{linear_from_srgb8, RgbImage, ViewMeta};

const W: usize = 48;

/// The true image (`radiance(x, y)` averaged over each pixel) and what an
/// 8-bit camera exposed at 1 records of it.
fn scene(radiance: impl Fn(f64, f64) -> Vec3) -> (Vec<Vec3>, RgbImage) {
    let n = 16;
    let truth: Vec<Vec3> = (0..W * W)
        .map(|k| {
            let (i, j) = ((k % W) as f64, (k / W) as f64);
            let mut acc = Vec3::ZERO;
            for sy in 0..n {
                for sx in 0..n {
                    acc += radiance(i + (f64::from(sx) + 0.5) / f64::from(n), j + (f64::from(sy) + 0.5) / f64::from(n));
                }
            }
            acc / (n * n) as f32
        })
        .collect();
    let q = |c: f32| (linear_to_srgb(c.clamp(0.0, 1.0)) * 255.0).round() as u8;
    let srgb: Vec<[u8; 3]> = truth.iter().map(|p| [q(p.x), q(p.y), q(p.z)]).collect();
    (truth, linear_from_srgb8(W, W, &srgb, 1.0))
}

/// A disc of radiance `s` (per channel) and radius `r` pixels on a
/// background `b`, off the pixel grid.
fn disc(s: Vec3, b: Vec3, r: f64) -> impl Fn(f64, f64) -> Vec3 {
    move |x, y| if (x - 23.3).hypot(y - 24.6) < r { s } else { b }
}

fn recovered(img: &RgbImage) -> gleam_core::declip::Recovered {
    recover(img, Region::whole(img), &vec![true; W * W])
}

/// `Σ` of channel `ch` over the clipped pixels.
fn clipped_sum(img: &RgbImage, values: &[Vec3], ch: usize) -> f64 {
    (0..W * W).filter(|&k| img.is_clipped(k)).map(|k| f64::from(values[k][ch])).sum()
}

#[test]
fn bright_discs_get_much_of_their_light_back() {
    // Discs of 2 to 60 times the clip level, 40 random placements and radii
    // (3 to 12 pixels) each. At the bound the clipped pixels hold about `1 /
    // s` of their light. The estimate varies with where the edge falls on
    // the grid (a nearly straight run of the edge cuts its pixels alike),
    // but in every placement it is nearer the truth than the bound, in
    // ratio (or at the bound, when no lit pixel of the halo is seen: at most
    // one placement in ten); for sources up to 8 times the level it is right on average
    // (geometric mean within 25 %); brighter ones are underestimated (the
    // halo's few lit pixels are 8-bit values near the background), still
    // far above the bound.
    let mut rng = gleam_core::rng::Rng::new(7);
    for s in [2.0f32, 3.0, 8.0, 20.0, 60.0] {
        let (mut log_sum, mut bound_log_sum) = (0.0, 0.0);
        let (n, mut at_bound) = (40, 0);
        for _ in 0..n {
            let (cx, cy, r) = (20.0 + rng.uniform() * 8.0, 20.0 + rng.uniform() * 8.0, 3.0 + rng.uniform() * 9.0);
            let (truth, img) = scene(move |x, y| if (x - cx).hypot(y - cy) < r { Vec3::splat(s) } else { Vec3::splat(0.05) });
            let rec = recovered(&img);
            assert_eq!(rec.stats.regions, 3, "one region per channel");
            at_bound += rec.stats.at_bound;
            let (t, bound, got) = (clipped_sum(&img, &truth, 0), clipped_sum(&img, &img.pixels, 0), clipped_sum(&img, &rec.pixels, 0));
            let (e, eb) = ((got / t).ln(), (bound / t).ln());
            assert!(e.abs() <= eb.abs(), "disc {s} x at ({cx:.2}, {cy:.2}), radius {r:.2}: recovered {got:.1} of {t:.1}, bound {bound:.1}");
            log_sum += e;
            bound_log_sum += eb;
        }
        assert!(at_bound <= 3 * 4, "discs {s} x: {at_bound} regions left at the bound");
        let (mean, bound) = ((log_sum / f64::from(n)).exp(), (bound_log_sum / f64::from(n)).exp());
        if s <= 8.0 {
            assert!((0.8..=1.25).contains(&mean), "discs {s} x: geometric mean recovered / true {mean:.3}");
        } else {
            assert!(mean > 5.0 * bound, "discs {s} x: geometric mean recovered / true {mean:.3}, bound {bound:.3}");
        }
    }
}

#[test]
fn nothing_falls_below_its_bound_and_unclipped_pixels_stay() {
    let (_, img) = scene(disc(Vec3::new(6.0, 2.0, 0.7), Vec3::new(0.1, 0.05, 0.02), 5.7));
    let rec = recovered(&img);
    let level = 1.0f32;
    let mut raised = 0;
    for k in 0..W * W {
        let (before, after) = (img.pixels[k], rec.pixels[k]);
        if !img.is_clipped(k) {
            assert_eq!(before, after, "pixel {k} was not clipped");
            continue;
        }
        for ch in 0..3 {
            if before[ch] >= level {
                assert!(after[ch] >= level, "pixel {k} channel {ch}: {} below the bound", after[ch]);
                raised += usize::from(after[ch] > level);
            } else {
                assert_eq!(before[ch], after[ch], "pixel {k} channel {ch} was not clipped");
            }
        }
    }
    assert_eq!(raised, rec.stats.raised);
    // Red and green clip (6 and 2 times the level), blue (0.7) does not.
    assert_eq!(rec.stats.regions, 2);
    assert!(raised > 0);
}

#[test]
fn an_image_with_nothing_clipped_comes_back_as_it_is() {
    let (_, img) = scene(disc(Vec3::splat(0.8), Vec3::splat(0.1), 6.0));
    assert!(img.clipped.is_empty());
    let rec = recovered(&img);
    assert_eq!(rec.pixels, img.pixels);
    assert_eq!(rec.stats, Default::default());
}

#[test]
fn edges_on_pixel_borders_leave_nothing_to_measure() {
    // A square exactly on the grid: no pixel is partly covered, the halo
    // holds no excess, and the region stays at its bound.
    let (_, img) = scene(|x, y| if (10.0..20.0).contains(&x) && (12.0..22.0).contains(&y) { Vec3::splat(5.0) } else { Vec3::splat(0.05) });
    let rec = recovered(&img);
    assert_eq!(rec.stats.regions, 3);
    assert_eq!(rec.stats.at_bound, 3);
    assert_eq!(rec.pixels, img.pixels);
}

#[test]
fn a_source_smaller_than_a_pixel_is_not_taken_for_a_large_one() {
    // A lamp much smaller than a pixel (6 times the clip level over a
    // disc of radius 0.35 pixel) in a faint glow: its pixel clips (true
    // mean 2.34), and the halo holds only the glow. Read as the edge of a
    // wide source, that little halo light puts a border pixel of it at 7.7
    // (measured by taking that value instead). The region has no covered
    // pixel, so it takes the log midpoint of the bound and that value: 2.8.
    let (truth, img) = scene(|x, y| {
        let r = (x - 20.55).hypot(y - 20.45);
        Vec3::splat(if r < 0.35 {
            6.0
        } else if r < 1.5 {
            0.07
        } else {
            0.05
        })
    });
    let k = 20 * W + 20;
    assert!(img.is_clipped(k), "the lamp's pixel clips (true value {})", truth[k].x);
    assert_eq!((0..W * W).filter(|&q| img.is_clipped(q)).count(), 1);
    let rec = recovered(&img);
    let (v, t) = (rec.pixels[k].x, truth[k].x);
    assert!((v / t).ln().abs() < 0.4, "the lamp's pixel took {v}, its true mean is {t}");
    assert!(v < MAX_RATIO.sqrt());
}

#[test]
fn a_blurred_edge_is_not_overestimated() {
    // A lens's blur widens the halo: the estimate falls towards the bound,
    // not above the truth.
    let sharp = disc(Vec3::splat(10.0), Vec3::splat(0.05), 7.0);
    let blur = 1.2;
    let (truth, img) = scene(move |x, y| {
        // A 5x5 Gaussian-weighted average of the sharp scene.
        let mut acc = Vec3::ZERO;
        let mut wsum = 0.0;
        for dy in -2..=2 {
            for dx in -2..=2 {
                let w = (-(f64::from(dx * dx + dy * dy)) * 0.25 / (2.0 * blur * blur)).exp();
                acc += sharp(x + f64::from(dx) * 0.5, y + f64::from(dy) * 0.5) * w as f32;
                wsum += w;
            }
        }
        acc / wsum as f32
    });
    let rec = recovered(&img);
    let (t, got) = (clipped_sum(&img, &truth, 1), clipped_sum(&img, &rec.pixels, 1));
    assert!(got <= t * 1.02, "blurred: recovered {got:.1} above the truth {t:.1}");
    assert!(got >= clipped_sum(&img, &img.pixels, 1));
}

#[test]
fn only_the_region_inside_is_read() {
    // The disc's left half lies outside the mask: its pixels are not
    // touched, and the halo is read only inside.
    let (_, img) = scene(disc(Vec3::splat(8.0), Vec3::splat(0.05), 6.4));
    let inside: Vec<bool> = (0..W * W).map(|k| k % W >= 23).collect();
    let rec = recover(&img, Region::whole(&img), &inside);
    for k in (0..W * W).filter(|k| k % W < 23) {
        assert_eq!(rec.pixels[k], img.pixels[k], "pixel {k} lies outside");
    }
    assert!(rec.stats.raised > 0);
    // A sub-box: the values it returns are the image's, raised inside.
    let region = Region { x0: 10, x1: 40, y0: 12, y1: 38 };
    let sub = recover(&img, region, &vec![true; 30 * 26]);
    let whole = recovered(&img);
    assert_eq!(sub.get(23, 24), whole.pixels[24 * W + 23]);
    assert_eq!(sub.get(10, 12), img.pixels[12 * W + 10]);
}

#[test]
fn sampling_recovers_the_clipped_pixels_of_a_rendered_view() {
    // A view of a map with one bright window, rendered 8-bit: under `halo`
    // the clipped samples carry more light, nothing else changes.
    let env = EquirectMap::from_fn(256, 128, |d| {
        if d.dot(Vec3::new(0.3, 0.5, -0.81).normalize()) > 0.97 {
            Vec3::splat(40.0)
        } else {
            Vec3::splat(0.4)
        }
    });
    let meta = ViewMeta::looking_at_probe(320, 240, 50.0, DVec3::ZERO, 0.03, 20.0, 25.0, 0.25);
    let c = capture(&env, &meta, &CaptureOptions { ldr_exposure: Some(1.0), ..CaptureOptions::default() });
    let opts = |clip| SamplingOptions {
        budget: usize::MAX,
        order: SampleOrder::Stratified,
        reliability: Reliability::default(),
        source: 0,
        clip,
        deblur: 0.0,
    };
    let (bound, sb) = sample_view(&c.image, &c.meta, &opts(ClipMode::Bound)).expect("sample");
    let (halo, sh) = sample_view(&c.image, &c.meta, &opts(ClipMode::Halo)).expect("sample");
    assert_eq!(bound.len(), halo.len());
    assert_eq!(sb.clip_recovery, Default::default());
    assert!(sh.clip_recovery.raised > 0, "{:?}", sh.clip_recovery);
    let mut more = 0.0;
    for (a, b) in bound.iter().zip(&halo) {
        assert_eq!((a.dir, a.clipped, a.reliability), (b.dir, b.clipped, b.reliability));
        if a.clipped {
            assert!(b.radiance.cmpge(a.radiance).all());
            more += b.radiance.x - a.radiance.x;
        } else {
            assert_eq!(a.radiance, b.radiance);
        }
    }
    assert!(more > 0.0);
    // The window's light, HDR: the recovered samples come nearer it.
    let hdr = capture(&env, &meta, &CaptureOptions::default());
    let (truth, _) = sample_view(&hdr.image, &hdr.meta, &opts(ClipMode::Bound)).expect("sample");
    let energy = |s: &[gleam_core::sampling::Sample]| -> f64 {
        s.iter().zip(&bound).filter(|(_, b)| b.clipped).map(|(x, _)| f64::from(x.radiance.x * x.footprint_sr)).sum()
    };
    let (t, lo, got) = (energy(&truth), energy(&bound), energy(&halo));
    assert!(got > lo && (got - t).abs() < (lo - t).abs(), "clipped light: truth {t:.4}, bound {lo:.4}, recovered {got:.4}");
}

#[test]
fn clip_modes_parse_by_name() {
    for m in ClipMode::ALL {
        assert_eq!(m.name().parse::<ClipMode>(), Ok(m));
    }
    let e = "median".parse::<ClipMode>().expect_err("no such mode");
    assert_eq!(e.to_string(), "no clip mode `median`; the modes are bound, halo");
    assert_eq!(ClipMode::default(), ClipMode::Halo);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

    /// Any image, any mask, any box: no panic, every value finite, no
    /// clipped channel below its level, nothing else changed.
    #[test]
    fn any_image_is_recovered_within_its_bounds(
        w in 1usize..24,
        h in 1usize..24,
        codes in proptest::collection::vec(proptest::prelude::any::<[u8; 3]>(), 24 * 24),
        mask in proptest::collection::vec(proptest::prelude::any::<bool>(), 24 * 24),
        exposure in 0.01f64..100.0,
        bright in 0u8..=255,
    ) {
        // Pushes codes up towards 255 so that clipped regions of every size occur.
        let srgb: Vec<[u8; 3]> = codes[..w * h].iter().map(|c| c.map(|v| v.saturating_add(bright))).collect();
        let img = linear_from_srgb8(w, h, &srgb, exposure);
        let (x0, y0) = (w / 4, h / 3);
        let region = Region { x0, x1: w, y0, y1: h };
        let inside = &mask[..region.width() * region.height()];
        let rec = recover(&img, region, inside);
        let level = img.pixels.iter().zip(0..).filter(|(_, k)| img.is_clipped(*k)).map(|(p, _)| p.max_element()).fold(0.0f32, f32::max);
        for y in y0..h {
            for x in x0..w {
                let (k, p) = (y * w + x, (y - y0) * region.width() + (x - x0));
                let (before, after) = (img.pixels[k], rec.get(x, y));
                proptest::prop_assert!(after.is_finite());
                for ch in 0..3 {
                    if inside[p] && img.is_clipped(k) && before[ch] >= level {
                        proptest::prop_assert!(after[ch] >= before[ch] && after[ch] <= level * MAX_RATIO * 1.0001);
                    } else {
                        proptest::prop_assert_eq!(after[ch], before[ch]);
                    }
                }
            }
        }
    }
}
