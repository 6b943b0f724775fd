//! Synthetic training data speed (issue: windows of 128×128 at ≥ 500 per
//! second per core, full frames at ≥ 50 per second per core), with the
//! occluders and the unlabelled clutter that `bb8 train` samples.
//!
//! `cargo bench -p bb8-benches --bench synth`; with `BB8_BENCH_CLOCK=thread_cpu`
//! the benchmarking thread's CPU time instead of wall time (benches/clock.rs).

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;

use bb8_data::synth::{
    default_distractors, default_occluders, load_bop_objects, BackgroundBank, SceneConfig,
    SceneGenerator, WindowRule,
};
use criterion::measurement::Measurement;
use criterion::Criterion;

#[macro_use]
#[path = "clock.rs"]
mod clock;

fn generator(window_px: usize) -> SceneGenerator {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets");
    let models = assets.join("lmo/models");
    let objects =
        load_bop_objects(&models, Some(&[1, 5, 6, 8, 9, 10, 11, 12])).expect("LM-O models");
    let occluders = default_occluders(&assets, &models, &[1]).expect("occluders");
    let clutter = default_distractors(&occluders).expect("distractors");
    let backgrounds = BackgroundBank::load_dir(&assets.join("backgrounds")).expect("backgrounds");
    let rule = WindowRule::default().size_px(window_px);
    SceneGenerator::new(
        objects,
        occluders,
        backgrounds,
        SceneConfig::lmo().window(rule),
    )
    .expect("generator")
    .with_distractors(clutter)
}

fn bench<M: Measurement>(c: &mut Criterion<M>, name: &str) {
    let mut group = c.benchmark_group(name);
    for px in [64usize, 128] {
        let g = generator(px);
        let mut i = 0u64;
        group.bench_function(format!("window_{px}x{px}/ape"), |b| {
            b.iter(|| {
                i += 1;
                g.window(7, i, 0).expect("window")
            })
        });
    }
    let g = generator(64);
    let mut i = 0u64;
    group.bench_function("frame_640x480/8_objects", |b| {
        b.iter(|| {
            i += 1;
            g.frame(7, i, &[0, 1, 2, 3, 4, 5, 6, 7]).expect("frame")
        })
    });
    let mut i = 0u64;
    group.bench_function("frame_640x480/1_object", |b| {
        b.iter(|| {
            i += 1;
            g.frame(7, i, &[0]).expect("frame")
        })
    });
    group.finish();
}

fn config<M: Measurement>(c: Criterion<M>) -> Criterion<M> {
    c.sample_size(30).configure_from_args()
}

clocked_main!("synth", bench, config);
