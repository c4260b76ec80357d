//! Composition time for each Table 1 policy and both composers, in one run.
//!
//! Samples: one list per device from synthetic views of a procedural room
//! (sky, sun, floor) at the policy's budget, one view for SV and two for the
//! MV policies, as in the paper's evaluation. `cargo bench -p gleam-core
//! --bench compose` prints each time; docs/results.md quotes the ratios.
//! Pass a filter to run a subset, e.g. `-- compose/fast/SV`. `fast` is one
//! thread (the default); `fast-planned` the thread count that
//! `plan::plan_threads` measured fastest for that workload here (printed
//! with its medians before the group runs). The group
//! `sampling` times sampling an 8-bit view with and without the halo
//! recovery of its clipped pixels, and an HDR view in the stratified and
//! the merged order. The group `bound` times the bound rule on views of
//! different exposure and of one.

use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion};
use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::clock::{Clock, NoClock};
use gleam_core::compose::fast::FastComposer;
use gleam_core::compose::plan::plan_threads;
use gleam_core::compose::reference::{NearestFill, ReferenceComposer};
use gleam_core::compose::{Blend, ComposeParams, Composer, ComposerKind, Composition, FillMode};
use gleam_core::glam::{DVec3, Vec3};
use gleam_core::policy::{Policy, PRESETS};
use gleam_core::sampling::{sample_view, Sample};
use gleam_core::sphere::EquirectMap;
use gleam_core::view::ViewMeta;
use std::hint::black_box;
use std::time::Instant;

/// Wall-clock time for the thread plan.
struct WallClock(Instant);

impl Clock for WallClock {
    fn now_s(&mut self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

fn room() -> EquirectMap {
    let sun = Vec3::new(0.4, 0.7, -0.6).normalize();
    EquirectMap::from_fn(512, 256, |d| {
        let sky = if d.y > 0.0 { Vec3::new(0.4, 0.6, 1.0) * (0.5 + d.y) } else { Vec3::new(0.3, 0.25, 0.2) };
        sky + Vec3::new(1.0, 0.9, 0.8) * 200.0 * (400.0 * (d.dot(sun) - 1.0)).exp()
    })
}

fn samples_for(policy: &Policy, env: &EquirectMap) -> Vec<Sample> {
    let views = if policy.samples_per_list == 4000 && policy.max_age_ms == 200 { 1 } else { 2 };
    let mut out = Vec::new();
    for v in 0..views {
        let meta = ViewMeta::looking_at_probe(1280, 720, 60.0, DVec3::ZERO, 0.03, 120.0 * v as f64, 20.0, 0.35);
        let cap = capture(env, &meta, &CaptureOptions { supersample: 2, ..CaptureOptions::default() });
        let opts = policy.sampling(v);
        let (s, _) = sample_view(&cap.image, &meta, &opts).expect("sizes match");
        out.extend(s);
    }
    out
}

/// Times `composer` on `samples` as benchmark `id` of `group`, reusing the
/// output buffers between calls (a render loop's steady state).
fn time_compose(
    group: &mut BenchmarkGroup<'_, WallTime>,
    id: String,
    composer: &mut dyn Composer,
    samples: &[Sample],
    params: &ComposeParams,
) {
    let mut out = Composition::empty();
    group.bench_function(id, |b| {
        b.iter(|| {
            composer.compose_into(black_box(samples), params, &mut NoClock, &mut out).expect("compose");
            black_box(&out);
        })
    });
}

fn bench(c: &mut Criterion) {
    let env = room();
    let mut group = c.benchmark_group("compose");
    group.sample_size(10);
    for name in PRESETS {
        let policy = Policy::preset(name).expect("preset");
        let samples = samples_for(&policy, &env);
        let params = policy.compose_params();
        for kind in [ComposerKind::Fast, ComposerKind::Reference] {
            let id = format!("{}/{name}/{}smp/{}px", kind.name(), samples.len(), policy.face_res);
            time_compose(&mut group, id, &mut *kind.build(), &samples, &params);
            if kind == ComposerKind::Fast {
                // The fast composer on the thread count planned for this
                // workload on this machine (`plan::plan_threads`, timed
                // with a wall clock: a bench is a driver).
                let max = std::thread::available_parallelism().map_or(1, |n| n.get()).min(4);
                let plan = plan_threads(&samples, &params, max, 15, &mut WallClock(Instant::now())).expect("plan");
                let medians: Vec<String> = plan.median_ms.iter().map(|m| format!("{m:.3}")).collect();
                eprintln!("plan for {name}: {} thread(s); median ms with 1..{max} threads: {}", plan.threads, medians.join(", "));
                let id = format!("fast-planned/{name}/{}smp/{}px", samples.len(), policy.face_res);
                time_compose(&mut group, id, &mut FastComposer::with_threads(plan.threads), &samples, &params);
            }
        }
    }
    group.finish();

    // The fast composer's fills, same samples, same run: the pyramid (the
    // default), the local search of the nearest reached texels, the exact
    // nearest-sample fill and that fill with the geometric pass
    // (`unwrap`'s default for still views).
    let mut local = c.benchmark_group("fast-fill");
    local.sample_size(20);
    for name in ["SV", "MV5"] {
        let policy = Policy::preset(name).expect("preset");
        let samples = samples_for(&policy, &env);
        for fill in [FillMode::Pyramid, FillMode::Local, FillMode::Exact, FillMode::Geometric] {
            let params = ComposeParams { fill, ..policy.compose_params() };
            time_compose(&mut local, format!("{name}/{fill:?}"), &mut *ComposerKind::Fast.build(), &samples, &params);
        }
    }
    local.finish();

    // The blends, same samples, same run: the linear mean (the default) and
    // the log blend (two compositions and the restore of each block's
    // energy).
    let mut blend = c.benchmark_group("blend");
    blend.sample_size(20);
    for name in ["SV", "MV5"] {
        let policy = Policy::preset(name).expect("preset");
        let samples = samples_for(&policy, &env);
        for b in [Blend::Linear, Blend::Log] {
            let params = ComposeParams { blend: b, ..policy.compose_params() };
            time_compose(&mut blend, format!("{name}/{b:?}"), &mut *ComposerKind::Fast.build(), &samples, &params);
        }
    }
    blend.finish();

    // The fast composer on one thread against several (the default is
    // `fast::DEFAULT_THREADS`), same samples, same run; the output is the
    // same bit for bit.
    let mut threads = c.benchmark_group("fast-threads");
    threads.sample_size(20);
    for name in ["SV", "MV5"] {
        let policy = Policy::preset(name).expect("preset");
        let samples = samples_for(&policy, &env);
        let params = policy.compose_params();
        for n in [1, 2] {
            let id = format!("{name}/{n} thread{}", if n == 1 { "" } else { "s" });
            time_compose(&mut threads, id, &mut FastComposer::with_threads(n), &samples, &params);
        }
    }
    threads.finish();

    // What a part on a thread of its own costs before it does anything: a
    // scoped thread spawned and joined, with nothing to do.
    let mut spawn = c.benchmark_group("thread-spawn");
    spawn.sample_size(20);
    spawn.bench_function("scoped spawn and join", |b| {
        b.iter(|| {
            std::thread::scope(|s| {
                s.spawn(|| black_box(1));
            })
        })
    });
    spawn.finish();

    // What the numerics suite's fix of the reference fill costs: the fill
    // that averages equally near samples against the old first-nearest rule,
    // same samples, same run.
    let mut fill = c.benchmark_group("reference-fill");
    fill.sample_size(10);
    for name in ["SV", "MV5"] {
        let policy = Policy::preset(name).expect("preset");
        let samples = samples_for(&policy, &env);
        let params = policy.compose_params();
        for (label, rule) in [("first-nearest (before)", NearestFill::FirstNearest), ("average-ties (now)", NearestFill::AverageTies)] {
            time_compose(&mut fill, format!("{label}/{name}"), &mut ReferenceComposer::with_fill(rule), &samples, &params);
        }
    }
    fill.finish();

    // Incremental composition in a room's steady state: 8 sources, 6 frames
    // each live (MV5: 2000 samples, 200 ms at 30 Hz, 64 px). Each update one
    // new frame per source arrives and the oldest expires; from scratch, every
    // live sample is composed again. Same samples, same run.
    {
        use gleam_core::compose::fast::IncrementalComposer;
        use gleam_core::store::{Batch, SampleStore};
        let policy = Policy::preset("MV5").expect("preset");
        let params = policy.compose_params();
        let mut views = Vec::new();
        for v in 0..8u32 {
            let meta = ViewMeta::looking_at_probe(1280, 720, 60.0, DVec3::ZERO, 0.03, 45.0 * f64::from(v), 20.0, 0.35);
            let cap = capture(&env, &meta, &CaptureOptions { supersample: 1, ..CaptureOptions::default() });
            views.push(sample_view(&cap.image, &meta, &policy.sampling(v)).expect("sizes match").0);
        }
        let mut store = SampleStore::new(policy.store_config());
        let mut t = 0i64;
        let push_round = |store: &mut SampleStore, t: i64| {
            for (v, s) in views.iter().enumerate() {
                let samples: Vec<Sample> = s.iter().map(|x| Sample { timestamp_ms: t, ..*x }).collect();
                let _ = store.handle_batch(Batch { source: v as u32, timestamp_ms: t, samples }, t);
            }
        };
        for _ in 0..6 {
            push_round(&mut store, t);
            t += 33;
        }
        let mut inc = IncrementalComposer::new();
        let mut out = Composition::empty();
        let d = inc.delta(&store, t - 33);
        inc.apply(d, &params, &mut NoClock, &mut out).expect("compose");
        let mut g = c.benchmark_group("incremental");
        g.sample_size(20);
        let mut live = Vec::new();
        store.live_samples(t - 33, &mut live);
        let mut fresh = ComposerKind::Fast.build();
        g.bench_function(format!("from scratch (baseline)/{}smp", live.len()), |b| {
            b.iter(|| {
                fresh.compose_into(black_box(&live), &params, &mut NoClock, &mut out).expect("compose");
            })
        });
        g.bench_function("one frame per source in and out", |b| {
            b.iter(|| {
                push_round(&mut store, t);
                store.handle_timeout(t);
                let d = inc.delta(&store, t);
                inc.apply(d, &params, &mut NoClock, &mut out).expect("compose");
                t += 33;
                black_box(&out);
            })
        });
        g.finish();
    }

    // The all-matte scene's plan against the full pipeline, same views,
    // same run: four views 90 degrees apart (320x240, 4x4 rays a pixel),
    // 500 samples a frame, two frames each (the newest 4000, as gleam-sim
    // scene-bench's plan holds them). The full pipeline samples them in the
    // default order, composes 128 px and projects; the plan samples them
    // pooled and fits SH directly (`FootprintFitter`; `ShFitter`, the
    // Voronoi fit it replaced, on the same samples).
    {
        let mut policy = Policy::custom(500, 1500, 128);
        policy.capacity = 4000;
        let mut pooled = policy;
        pooled.order = gleam_core::sampling::SampleOrder::Pooled;
        let (mut samples, mut pooled_samples) = (Vec::new(), Vec::new());
        for frame in 0..2 {
            for v in 0..4 {
                let meta = ViewMeta::looking_at_probe(320, 240, 60.0, DVec3::ZERO, 0.03, 90.0 * v as f64, 20.0, 0.35);
                let cap = capture(&env, &meta, &CaptureOptions { supersample: 4, ..CaptureOptions::default() });
                let (s, _) = sample_view(&cap.image, &meta, &policy.sampling(v)).expect("sizes match");
                samples.extend(s.into_iter().map(|x| Sample { timestamp_ms: 33 * frame, ..x }));
                let (s, _) = sample_view(&cap.image, &meta, &pooled.sampling(v)).expect("sizes match");
                pooled_samples.extend(s.into_iter().map(|x| Sample { timestamp_ms: 33 * frame, ..x }));
            }
        }
        let mut g = c.benchmark_group("matte-plan");
        g.sample_size(20);
        let mut full = gleam_core::estimate::Estimator::new(policy, ComposerKind::Fast);
        g.bench_function(format!("full pipeline (baseline)/{}smp", samples.len()), |b| {
            b.iter(|| black_box(full.estimate(black_box(&samples), 0, &mut NoClock).expect("estimate")))
        });
        let mut fitter = gleam_core::scene::FootprintFitter::new();
        g.bench_function("FootprintFitter::fit (the plan)", |b| b.iter(|| black_box(fitter.fit(black_box(&pooled_samples)))));
        let mut voronoi = gleam_core::scene::ShFitter::new();
        g.bench_function("ShFitter::fit (Voronoi, before)", |b| b.iter(|| black_box(voronoi.fit(black_box(&pooled_samples)))));
        g.finish();
    }

    // Sampling an 8-bit view whose sun and sky clip, under the SV budget:
    // clipped pixels at their bound (the baseline) and recovered from their
    // halo (the default), same view, same run.
    {
        let meta = ViewMeta::looking_at_probe(640, 480, 60.0, DVec3::ZERO, 0.03, 30.0, 20.0, 0.4);
        let cap = capture(&env, &meta, &CaptureOptions { ldr_exposure: Some(1.5), ..CaptureOptions::default() });
        let policy = Policy::preset("SV").expect("preset");
        let mut g = c.benchmark_group("sampling");
        g.sample_size(20);
        for clip in [gleam_core::declip::ClipMode::Bound, gleam_core::declip::ClipMode::Halo] {
            let opts = gleam_core::sampling::SamplingOptions { clip, ..policy.sampling(0) };
            let (_, st) = sample_view(&cap.image, &meta, &opts).expect("sizes match");
            let id = format!("8-bit 640x480/{}/{} ball px, {} clipped", clip.name(), st.footprint, st.clipped);
            g.bench_function(id, |b| b.iter(|| black_box(sample_view(black_box(&cap.image), &meta, &opts).expect("sizes match"))));
        }
        // The orders under the same budget, an HDR view: the stratified
        // subset (the default, the baseline) and flat regions merged, each
        // without the deblur (the baseline) and with the default one.
        let hdr = capture(&env, &meta, &CaptureOptions::default());
        for order in [gleam_core::sampling::SampleOrder::Stratified, gleam_core::sampling::SampleOrder::Merged] {
            for deblur in [0.0, gleam_core::deblur::DEFAULT_BOXES] {
                let opts = gleam_core::sampling::SamplingOptions { order, deblur, ..policy.sampling(0) };
                let (s, st) = sample_view(&hdr.image, &meta, &opts).expect("sizes match");
                let id = format!("HDR 640x480/{}/deblur {deblur}/{} ball px, {} samples", order.name(), st.footprint, s.len());
                g.bench_function(id, |b| b.iter(|| black_box(sample_view(black_box(&hdr.image), &meta, &opts).expect("sizes match"))));
            }
        }
        g.finish();
    }

    // The bound rule (`compose::bound`) at the SV budget and resolution: an
    // HDR view beside an 8-bit one whose sun and sky clip (the rule leaves
    // some clipped samples out), and two 8-bit views of one exposure (it
    // leaves none out), each composed by the fast composer as they are and
    // with the clipped flags cleared (the baseline: the rule then costs one
    // pass), and the rule alone.
    {
        let policy = Policy::preset("SV").expect("preset");
        let params = policy.compose_params();
        let view = |v: u32, ldr: Option<f64>| {
            let meta = ViewMeta::looking_at_probe(1280, 720, 60.0, DVec3::ZERO, 0.03, 30.0 + 180.0 * f64::from(v), 20.0, 0.35);
            let cap = capture(&env, &meta, &CaptureOptions { supersample: 2, ldr_exposure: ldr, ..CaptureOptions::default() });
            sample_view(&cap.image, &cap.meta, &policy.sampling(v)).expect("sizes match").0
        };
        let mut g = c.benchmark_group("bound");
        g.sample_size(20);
        for (name, set) in
            [("HDR + 8-bit", [view(0, None), view(1, Some(1.5))]), ("8-bit + 8-bit", [view(0, Some(1.5)), view(1, Some(1.5))])]
        {
            let samples: Vec<Sample> = set.concat();
            let cleared: Vec<Sample> = samples.iter().map(|s| Sample { clipped: false, ..*s }).collect();
            let (_, left) = gleam_core::compose::bound::apply(&samples, params.face_res, params.radius);
            let clipped = samples.iter().filter(|s| s.clipped).count();
            let mut fast = FastComposer::default();
            let tag = format!("{name}/{} samples, {clipped} clipped, {left} left out", samples.len());
            time_compose(&mut g, format!("fast, flags cleared (baseline)/{tag}"), &mut fast, &cleared, &params);
            time_compose(&mut g, format!("fast, with the rule/{tag}"), &mut fast, &samples, &params);
            g.bench_function(format!("the rule alone/{tag}"), |b| {
                b.iter(|| black_box(gleam_core::compose::bound::left_out(black_box(&samples).iter(), params.face_res, params.radius)))
            });
        }
        g.finish();
    }

    // The SH stage of an estimate at the SV resolution (128 px faces): the
    // plain projection and light (one call per texel through `SphereMap`,
    // the baselines) beside the cubemap versions that estimates use, and the
    // conditioning report added by the numerics suite (observed Gram matrix
    // on 16x16 texels a face + Jacobi).
    let policy = Policy::preset("SV").expect("preset");
    let samples = samples_for(&policy, &env);
    let mut composer = ComposerKind::Fast.build();
    let comp = composer.compose(&samples, &policy.compose_params(), &mut NoClock).expect("compose");
    let geo = gleam_core::cubemap::CubeGeometry::new(policy.face_res);
    let mut sh = c.benchmark_group("sh-stage");
    sh.sample_size(20);
    let view = gleam_core::sphere::CubeView { map: &comp.cubemap, geometry: &geo };
    sh.bench_function("sh-projection (baseline)", |b| b.iter(|| black_box(gleam_core::sh::Sh9::project(black_box(&view)))));
    sh.bench_function("sh-projection-cube", |b| b.iter(|| black_box(gleam_core::sh::Sh9::project_cube(black_box(&view)))));
    sh.bench_function("light (baseline)", |b| b.iter(|| black_box(gleam_core::light::dominant_light(black_box(&view)))));
    sh.bench_function("light-cube", |b| b.iter(|| black_box(gleam_core::light::dominant_light_cube(black_box(&view)))));
    sh.bench_function("sh-conditioning", |b| b.iter(|| black_box(gleam_core::estimate::sh_conditioning(&geo, &comp.reached))));
    sh.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
