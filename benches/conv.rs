//! conv2d: bb8-candle's im2col + GEMM op against candle 0.11's own `conv2d`.
//!
//! Run with one thread, as the product runs at batch 1:
//! `RAYON_NUM_THREADS=1 cargo bench -p bb8-benches --bench conv`.
//! Throughput is reported in FLOP/s (criterion's "elem/s"), counting a multiply-add as 2 FLOP;
//! fwd+bwd counts 3× the forward (input and weight gradients each cost one forward).
//! `benches/conv_peer.py` times the same layers in ONNX Runtime.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use bb8_candle::ops::{conv2d, max_pool2x2, ConvParams};
use candle_core::{DType, Device, Tensor, Var};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

/// One 3×3, pad 1, stride 1 layer: `c_in → c_out` at `hw × hw`.
#[derive(Clone, Copy)]
struct Layer {
    c_in: usize,
    c_out: usize,
    hw: usize,
}

/// Batch-1 layers of a 128×128 window net (the pose net's largest window).
const LAYERS_128: [Layer; 4] = [
    Layer {
        c_in: 3,
        c_out: 16,
        hw: 128,
    },
    Layer {
        c_in: 16,
        c_out: 32,
        hw: 64,
    },
    Layer {
        c_in: 32,
        c_out: 64,
        hw: 32,
    },
    Layer {
        c_in: 64,
        c_out: 64,
        hw: 16,
    },
];

/// Training layers: the same trunk on 64×64 crops (shared/notes/candle-cpu.md's net).
const LAYERS_64: [Layer; 4] = [
    Layer {
        c_in: 3,
        c_out: 16,
        hw: 64,
    },
    Layer {
        c_in: 16,
        c_out: 32,
        hw: 32,
    },
    Layer {
        c_in: 32,
        c_out: 64,
        hw: 16,
    },
    Layer {
        c_in: 64,
        c_out: 64,
        hw: 8,
    },
];

const TRAIN_BATCH: usize = 32;

impl Layer {
    fn id(&self) -> String {
        format!("{}to{}_{}x{}", self.c_in, self.c_out, self.hw, self.hw)
    }

    fn flops(&self, n: usize) -> u64 {
        (2 * n * self.c_out * self.c_in * 9 * self.hw * self.hw) as u64
    }
}

const PAD: ConvParams = ConvParams::new().with_padding_px(1);

/// Deterministic values in [-1, 1) (a 64-bit LCG; only the timing matters).
fn tensor(dims: &[usize], seed: u64) -> Tensor {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / ((1u64 << 23) as f32) - 1.0
        })
        .collect();
    Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
}

fn ours(x: &Tensor, w: &Tensor) -> Tensor {
    conv2d(x, w, PAD).unwrap()
}

fn theirs(x: &Tensor, w: &Tensor) -> Tensor {
    x.conv2d(w, 1, 1, 1, 1).unwrap()
}

type ConvFn = fn(&Tensor, &Tensor) -> Tensor;
const BACKENDS: [(&str, ConvFn); 2] = [("bb8", ours), ("candle", theirs)];

fn batch1_layers(c: &mut Criterion) {
    let mut g = c.benchmark_group("conv3x3_b1");
    for l in LAYERS_128 {
        let x = tensor(&[1, l.c_in, l.hw, l.hw], 1);
        let w = tensor(&[l.c_out, l.c_in, 3, 3], 2);
        g.throughput(Throughput::Elements(l.flops(1)));
        for (name, f) in BACKENDS {
            g.bench_with_input(BenchmarkId::new(name, l.id()), &(), |b, _| {
                b.iter(|| f(&x, &w))
            });
        }
    }
    g.finish();
}

/// conv → ReLU → 2×2 max pool, four times (the last without pool): 3→16→32→64→64 at 128×128.
fn trunk(c: &mut Criterion) {
    let ws: Vec<Tensor> = LAYERS_128
        .iter()
        .enumerate()
        .map(|(i, l)| tensor(&[l.c_out, l.c_in, 3, 3], 10 + i as u64))
        .collect();
    let x = tensor(&[1, 3, 128, 128], 3);
    let mut g = c.benchmark_group("trunk4_b1");
    g.throughput(Throughput::Elements(
        LAYERS_128.iter().map(|l| l.flops(1)).sum(),
    ));
    g.bench_function("bb8/3x128x128", |b| {
        b.iter(|| {
            let mut h = x.clone();
            for (i, w) in ws.iter().enumerate() {
                h = conv2d(&h, w, PAD).unwrap().relu().unwrap();
                if i < 3 {
                    h = max_pool2x2(&h).unwrap();
                }
            }
            h
        })
    });
    g.bench_function("candle/3x128x128", |b| {
        b.iter(|| {
            let mut h = x.clone();
            for (i, w) in ws.iter().enumerate() {
                h = h.conv2d(w, 1, 1, 1, 1).unwrap().relu().unwrap();
                if i < 3 {
                    h = h.max_pool2d(2).unwrap();
                }
            }
            h
        })
    });
    g.finish();
}

/// Forward + backward of one layer at batch 32: `d/d(x, w) sum(conv(x, w) · r)`.
fn train_layers(c: &mut Criterion) {
    let mut g = c.benchmark_group("conv3x3_b32_fwd_bwd");
    g.sample_size(10);
    for l in LAYERS_64 {
        let x = Var::from_tensor(&tensor(&[TRAIN_BATCH, l.c_in, l.hw, l.hw], 4)).unwrap();
        let w = Var::from_tensor(&tensor(&[l.c_out, l.c_in, 3, 3], 5)).unwrap();
        let r = tensor(&[TRAIN_BATCH, l.c_out, l.hw, l.hw], 6);
        g.throughput(Throughput::Elements(3 * l.flops(TRAIN_BATCH)));
        for (name, f) in BACKENDS {
            g.bench_with_input(BenchmarkId::new(name, l.id()), &(), |b, _| {
                b.iter(|| {
                    let y = f(x.as_tensor(), w.as_tensor());
                    let grads = (y * &r).unwrap().sum_all().unwrap().backward().unwrap();
                    grads.get(w.as_tensor()).map(|t| t.dtype()) == Some(DType::F32)
                })
            });
        }
    }
    g.finish();
}

criterion_group! {
    name = conv;
    config = Criterion::default().sample_size(30).noise_threshold(0.05);
    targets = batch1_layers, trunk, train_layers
}
criterion_main!(conv);
