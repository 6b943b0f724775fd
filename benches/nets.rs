//! Every net preset alone, batch 1: FLOPs (`flops()` of its config, a
//! multiply-add counted as 2), median time and achieved GFLOP/s (criterion's
//! elem/s). The weights are `target/bench-weights/nets_*.safetensors`
//! (`bench_weights.rs`, Kaiming init), which `benches/net_peer.py` loads to
//! time the same nets with the same weights in ONNX Runtime.
//!
//! ```bash
//! RAYON_NUM_THREADS=1 cargo bench -p bb8-benches --bench nets
//! python3 benches/net_peer.py --threads 1   # right after: prints ORT medians and bb8/ORT
//! ```
//! Inputs: the coarse net on the 512×384 frame, the fine net on a 128×128
//! crop (an object of 6×6 coarse cells plus one cell of context on each side),
//! window nets on their 64×64 window (4 or 6 channels for the refiners).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod bench_weights;

use std::hint::black_box;

use bb8_candle::nets::{SegNet, WindowNet, WindowNetConfig};
use bb8_candle::weights::{NetConfig, WeightsFile};
use bench_weights::{write_set, LMO_IDS};
use candle_core::{Device, Module, Tensor};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

/// Fine-net crop side \[px at 512×384\].
pub const FINE_CROP_PX: usize = 128;

/// Input `[1, c, h, w]` of net `key` (deterministic values in [−2, 2]).
pub fn input_dims(cfg: &NetConfig, key: &str) -> [usize; 4] {
    match cfg {
        NetConfig::Seg(_) if key == "coarse" => [1, 3, 384, 512],
        NetConfig::Seg(_) => [1, 3, FINE_CROP_PX, FINE_CROP_PX],
        NetConfig::Window(c) => [1, c.kind.in_channels(), c.input_px, c.input_px],
    }
}

fn input(dims: [usize; 4]) -> Tensor {
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 401) as f32 / 100.0 - 2.0)
        .collect();
    Tensor::from_vec(v, &dims, &Device::Cpu).unwrap()
}

fn bench_set(c: &mut Criterion, file: &std::path::Path, label: &str) {
    let t = format!("t{}", candle_core::utils::get_num_threads());
    let w = WeightsFile::read(file).unwrap();
    let mut g = c.benchmark_group("nets");
    for (key, cfg) in &w.meta.nets {
        let dims = input_dims(cfg, key);
        let x = input(dims);
        let (flops, net): (u64, Box<dyn Module>) = match cfg {
            NetConfig::Seg(sc) => (
                sc.flops(dims[2], dims[3]),
                Box::new(SegNet::load(w.var_builder(key), sc).unwrap()),
            ),
            NetConfig::Window(wc) => (
                wc.flops(),
                Box::new(WindowNet::load(w.var_builder(key), wc).unwrap()),
            ),
        };
        let id = format!("{label}_{}", key.replace('.', "_"));
        eprintln!("{id}: {:.1} MFLOP at {:?}", flops as f64 / 1e6, dims);
        g.throughput(Throughput::Elements(flops));
        g.bench_function(BenchmarkId::new(id, &t), |b| {
            b.iter(|| black_box(net.forward(&x).unwrap()))
        });
    }
    g.finish();
}

fn bench_nets(c: &mut Criterion) {
    // One object (the glue: symmetric, so the set has a classifier), every
    // net kind including the Direct head and the candidate verifier's net;
    // and the 8-object heads of LM-O.
    let direct = [
        ("direct", NetConfig::Window(WindowNetConfig::direct_tiny(1))),
        (
            "verifier_net",
            NetConfig::Window(WindowNetConfig::verifier_tiny()),
        ),
    ];
    let (one, _) = write_set("nets_1obj.safetensors", &[11], true, false, &direct);
    bench_set(c, &one, "1obj");
    let (eight, _) = write_set("nets_8obj.safetensors", &LMO_IDS, false, false, &[]);
    bench_set(c, &eight, "8obj");
}

criterion_group! {
    name = nets;
    config = Criterion::default().sample_size(30).noise_threshold(0.03);
    targets = bench_nets
}
criterion_main!(nets);
