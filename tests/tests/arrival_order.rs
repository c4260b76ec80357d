//! Merged results do not depend on the order in which batches arrive.

use gleam_core::capture::{capture, CaptureOptions};
use gleam_core::clock::NoClock;
use gleam_core::compose::ComposerKind;
use gleam_core::estimate::Estimator;
use gleam_core::policy::Policy;
use gleam_core::sampling::sample_view;
use gleam_core::store::{Batch, SampleStore};
use gleam_sim::classroom::viewpoint;

#[test]
fn batch_arrival_order_does_not_change_the_map() {
    let (env, _) = gleam_peer::files::decode_env_exr(gleam_peer::DEFAULT_ENV_EXR, std::path::Path::new("default-env.exr")).expect("map");
    let policy = Policy::custom(2000, 1000, 64);
    let mut batches = Vec::new();
    for k in 0..4 {
        let vp = viewpoint(k, 4, (240, 180));
        let c = capture(&env, &vp.meta(), &CaptureOptions { supersample: 1, ..CaptureOptions::default() });
        for t in 0..3 {
            let opts = policy.sampling(k as u32 + 1);
            let (mut s, _) = sample_view(&c.image, &c.meta, &opts).expect("samples");
            let ts = 100 * t as i64 + k as i64;
            for x in &mut s {
                x.timestamp_ms = ts;
            }
            batches.push(Batch { source: k as u32 + 1, timestamp_ms: ts, samples: s });
        }
    }
    let compose = |order: &[usize], kind: ComposerKind| {
        let mut store = SampleStore::new(policy.store_config());
        for &i in order {
            store.handle_batch(batches[i].clone(), 500).expect("live");
        }
        let mut buf = Vec::new();
        store.live_samples(500, &mut buf);
        Estimator::new(policy, kind).estimate(&buf, 500, &mut NoClock).expect("composes").composition.cubemap
    };
    let forward: Vec<usize> = (0..batches.len()).collect();
    let mut shuffled = forward.clone();
    // A fixed permutation: reversed, then interleaved.
    shuffled.reverse();
    let (a, b) = shuffled.split_at(shuffled.len() / 2);
    let interleaved: Vec<usize> = a.iter().zip(b).flat_map(|(x, y)| [*y, *x]).collect();
    for kind in [ComposerKind::Fast, ComposerKind::Reference] {
        let m1 = compose(&forward, kind);
        for other in [&shuffled, &interleaved] {
            let m2 = compose(other, kind);
            let worst = m1
                .texels
                .iter()
                .zip(&m2.texels)
                .map(|(p, q)| ((*p - *q).abs().max_element() / p.max_element().max(1e-6)) as f64)
                .fold(0.0, f64::max);
            assert!(worst <= 1e-5, "{kind:?}: the arrival order changed a texel by {worst:e} (relative)");
        }
    }
}
