//! One training step of the nets that dominate training time, at the training batch size:
//! the corner net g (`WindowNetConfig::corners_tiny`, 64×64 windows) and the coarse
//! segmentation net f¹ (`SegNetConfig::coarse_tiny`, 512×384 frames), batch 16, each timed as
//! forward only, forward + backward, and the full step (forward + backward + AdamW), with the
//! losses of `bb8-train` (Eq. 4 and Eq. 1). The `_fused_relu` cases are the same nets with the
//! ReLU fused into each conv op, as the trunk runs once it calls `Conv2dLayer::forward_act`.
//! The `_batch_norm` cases are the nets as `bb8 train` trains them from scratch (a batch norm
//! after every conv, batch statistics, `bb8_candle::ops::BatchNormRelu`); the
//! `_candle_nn_batch_norm` cases run candle_nn's `BatchNorm` and a ReLU there instead, as
//! training did before that op.
//!
//! Threads come from `RAYON_NUM_THREADS` (candle's own switch) and are part of the bench id:
//! ```text
//! RAYON_NUM_THREADS=1 cargo bench -p bb8-benches --bench train_step
//! RAYON_NUM_THREADS=2 cargo bench -p bb8-benches --bench train_step
//! ```
//! `benches/train_step_peer.py` times the same nets, shapes and threads in PyTorch on CPU.
//! Throughput is in FLOP/s (criterion's "elem/s"): the forward's multiply-adds × 2, and 3× that
//! for a step (the input and weight gradients each cost about one forward).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use bb8_candle::nets::seg::SEG_INPUT_WH;
use bb8_candle::nets::{ConvSpec, SegNet, SegNetConfig, WindowNet, WindowNetConfig};
use bb8_candle::ops::{max_pool2x2, Activation, Conv2dLayer, ConvParams};
use bb8_data::synth::Pcg32;
use bb8_train::init::kaiming_init;
use bb8_train::losses::{corner_loss, seg_loss};
use bb8_train::optim::{AdamW, AdamWParams};
use candle_core::{DType, Device, Module, Result, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

/// The training recipe's batch size.
const BATCH: usize = 16;
/// Seed of the weights and inputs.
const SEED: u64 = 7;

/// A `[dims]` f32 tensor of uniform values in [lo, hi), deterministic for `stream`.
fn uniform(dims: &[usize], lo: f64, hi: f64, stream: u64) -> Tensor {
    let mut rng = Pcg32::new(SEED, stream);
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.uniform(lo, hi) as f32).collect();
    Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
}

/// A net's forward pass.
type Forward = Box<dyn Fn(&Tensor) -> Result<Tensor>>;

/// A net with its variables, one batch and its loss.
struct Case {
    name: &'static str,
    vars: VarMap,
    forward: Forward,
    loss: fn(&Tensor, &Tensor) -> Result<Tensor>,
    input: Tensor,
    target: Tensor,
    flops_fwd: u64,
}

/// The corner net as shipped (`norm` false) or as `bb8 train` trains it from scratch, with a
/// batch norm after every conv (`WindowNet::load_for_training`, batch statistics).
fn corner_case(name: &'static str, norm: bool) -> Case {
    let vars = VarMap::new();
    let cfg = WindowNetConfig::corners_tiny(1);
    let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
    let net = if norm {
        WindowNet::load_for_training(vb, &cfg)
    } else {
        WindowNet::load(vb, &cfg)
    }
    .expect("corner net");
    kaiming_init(&vars, SEED).unwrap();
    let s = cfg.input_px;
    Case {
        name,
        vars,
        forward: Box::new(move |x| net.forward_t(x, norm)),
        loss: corner_loss,
        input: uniform(&[BATCH, 3, s, s], -2.0, 2.0, 1),
        target: uniform(&[BATCH, cfg.out_dim], -1.0, 1.0, 2),
        flops_fwd: BATCH as u64 * cfg.flops(),
    }
}

/// The coarse net as shipped (`norm` false) or as `bb8 train` trains it from scratch
/// (`SegNet::load_for_training`, batch statistics).
fn coarse_case(name: &'static str, norm: bool) -> Case {
    let vars = VarMap::new();
    let cfg = SegNetConfig::coarse_tiny(1);
    let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
    let net = if norm {
        SegNet::load_for_training(vb, &cfg)
    } else {
        SegNet::load(vb, &cfg)
    }
    .expect("coarse net");
    kaiming_init(&vars, SEED).unwrap();
    let (w, h) = SEG_INPUT_WH;
    let (oh, ow) = cfg.out_hw(h, w);
    Case {
        name,
        vars,
        forward: Box::new(move |x| net.forward_t(x, norm)),
        loss: seg_loss,
        input: uniform(&[BATCH, 3, h, w], -2.0, 2.0, 3),
        target: uniform(&[BATCH, cfg.n_objects, oh, ow], 0.0, 1.0, 4),
        flops_fwd: BATCH as u64 * cfg.flops(h, w),
    }
}

/// How a bench-local trunk runs each layer.
#[derive(Clone, Copy)]
enum TrunkKind {
    /// conv → ReLU with the ReLU fused into the conv op (`Conv2dLayer::forward_act`): what the
    /// nets' plain trunk runs. Same variables, same forward values.
    FusedRelu,
    /// conv → candle_nn's `BatchNorm` (batch statistics) → ReLU: the training trunk as it ran
    /// before `bb8_candle::ops::BatchNormRelu`, for the ratio in the same run.
    CandleNnBatchNorm,
}

/// The nets' trunk (`bb8_candle::nets::Trunk`: conv → [norm →] ReLU → optional pool, tensors
/// `{i}.weight|bias`, `{i}.bn.*`), run as [`TrunkKind`] says.
struct BenchTrunk(Vec<(Conv2dLayer, Option<candle_nn::BatchNorm>, bool)>);

impl BenchTrunk {
    fn load(vb: VarBuilder<'_>, c_in: usize, specs: &[ConvSpec], kind: TrunkKind) -> Self {
        let mut c = c_in;
        let layers = specs
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let p = ConvParams::new()
                    .with_padding_px(s.padding())
                    .with_stride_px(s.stride)
                    .with_dilation_px(s.dilation);
                let vb_i = vb.pp(i.to_string());
                let norm = match kind {
                    TrunkKind::FusedRelu => None,
                    TrunkKind::CandleNnBatchNorm => {
                        let cfg = candle_nn::BatchNormConfig {
                            eps: 1e-5,
                            ..Default::default()
                        };
                        Some(candle_nn::batch_norm(s.c_out, cfg, vb_i.pp("bn")).unwrap())
                    }
                };
                let l = Conv2dLayer::load(vb_i, c, s.c_out, s.k, p).unwrap();
                c = s.c_out;
                (l, norm, s.pool)
            })
            .collect();
        Self(layers)
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for (conv, norm, pool) in &self.0 {
            x = match norm {
                None => conv.forward_act(&x, Activation::Relu)?,
                Some(bn) => bn.forward_train(&conv.forward(&x)?)?.relu()?,
            };
            if *pool {
                x = max_pool2x2(&x)?;
            }
        }
        Ok(x)
    }
}

/// The corner net with a [`BenchTrunk`]: the trunk, then `fc.{j}` linears with ReLU between.
fn corner_bench_trunk_case(name: &'static str, kind: TrunkKind) -> Case {
    let vars = VarMap::new();
    let cfg = WindowNetConfig::corners_tiny(1);
    let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
    let trunk = BenchTrunk::load(vb.pp("trunk"), cfg.kind.in_channels(), &cfg.layers, kind);
    let mut prev = cfg.flat_len();
    let fc: Vec<_> = cfg
        .hidden
        .iter()
        .chain(std::iter::once(&cfg.out_dim))
        .enumerate()
        .map(|(j, &h)| {
            let l = candle_nn::linear(prev, h, vb.pp(format!("fc.{j}"))).unwrap();
            prev = h;
            l
        })
        .collect();
    kaiming_init(&vars, SEED).unwrap();
    let s = cfg.input_px;
    Case {
        name,
        vars,
        forward: Box::new(move |x| {
            let mut x = trunk.forward(x)?.flatten_from(1)?;
            for (j, l) in fc.iter().enumerate() {
                x = l.forward(&x)?;
                if j + 1 < fc.len() {
                    x = x.relu()?;
                }
            }
            Ok(x)
        }),
        loss: corner_loss,
        input: uniform(&[BATCH, 3, s, s], -2.0, 2.0, 1),
        target: uniform(&[BATCH, cfg.out_dim], -1.0, 1.0, 2),
        flops_fwd: BATCH as u64 * cfg.flops(),
    }
}

/// The coarse net with a [`BenchTrunk`] and its 1×1 head.
fn coarse_bench_trunk_case(name: &'static str, kind: TrunkKind) -> Case {
    let vars = VarMap::new();
    let cfg = SegNetConfig::coarse_tiny(1);
    let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
    let trunk = BenchTrunk::load(vb.pp("trunk"), 3, &cfg.layers, kind);
    let c = cfg.layers.last().map_or(3, |l| l.c_out);
    let head = Conv2dLayer::load(vb.pp("head"), c, cfg.n_objects, 1, ConvParams::new()).unwrap();
    kaiming_init(&vars, SEED).unwrap();
    let (w, h) = SEG_INPUT_WH;
    let (oh, ow) = cfg.out_hw(h, w);
    Case {
        name,
        vars,
        forward: Box::new(move |x| head.forward(&trunk.forward(x)?)),
        loss: seg_loss,
        input: uniform(&[BATCH, 3, h, w], -2.0, 2.0, 3),
        target: uniform(&[BATCH, cfg.n_objects, oh, ow], 0.0, 1.0, 4),
        flops_fwd: BATCH as u64 * cfg.flops(h, w),
    }
}

fn bench(c: &mut Criterion) {
    let threads = candle_core::utils::get_num_threads();
    let mut group = c.benchmark_group("train_step");
    group.sample_size(10);
    use TrunkKind::{CandleNnBatchNorm, FusedRelu};
    let cases = [
        corner_case("corners_tiny_64x64", false),
        corner_bench_trunk_case("corners_tiny_64x64_fused_relu", FusedRelu),
        corner_case("corners_tiny_64x64_batch_norm", true),
        corner_bench_trunk_case("corners_tiny_64x64_candle_nn_batch_norm", CandleNnBatchNorm),
        coarse_case("coarse_tiny_512x384", false),
        coarse_bench_trunk_case("coarse_tiny_512x384_fused_relu", FusedRelu),
        coarse_case("coarse_tiny_512x384_batch_norm", true),
        coarse_bench_trunk_case(
            "coarse_tiny_512x384_candle_nn_batch_norm",
            CandleNnBatchNorm,
        ),
    ];
    for case in cases {
        let named: Vec<(String, Var)> = {
            let data = case.vars.data().lock().unwrap();
            let mut v: Vec<_> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v
        };
        let mut opt = AdamW::new(&named, AdamWParams::default()).unwrap();
        let id = |stage: &str| BenchmarkId::new(format!("{}/{stage}", case.name), threads);
        group.throughput(Throughput::Elements(case.flops_fwd));
        group.bench_function(id("forward"), |b| {
            b.iter(|| (case.forward)(&case.input).unwrap())
        });
        group.throughput(Throughput::Elements(3 * case.flops_fwd));
        group.bench_function(id("forward_backward"), |b| {
            b.iter(|| {
                let y = (case.forward)(&case.input).unwrap();
                (case.loss)(&y, &case.target).unwrap().backward().unwrap()
            })
        });
        group.bench_function(id("step"), |b| {
            b.iter(|| {
                let y = (case.forward)(&case.input).unwrap();
                let grads = (case.loss)(&y, &case.target).unwrap().backward().unwrap();
                opt.step(&grads).unwrap();
            })
        });
    }
    group.finish();
}

criterion_group!(train_step, bench);
criterion_main!(train_step);
