//! A quick experiment bench for the corner net: trains it on a pool of
//! synthetic windows of one object and reports the held-out corner error.
//!
//! It exists to compare training settings (learning rate, pose prior, net
//! width) in minutes rather than a full `bb8 train` run. Settings come from
//! environment variables:
//!
//! `OBJ` (BOP id, 1), `STEPS` (600), `BATCH` (16), `LR` (1e-3), `POOL`
//! (windows rendered once and reused; 0 = fresh windows every step, 2000),
//! `HEMI` (1 = upper hemisphere), `ROLL_DEG` (max in-plane roll, 180),
//! `WIN` (window px, 64), `VAL` (held-out windows, 200), `SEED` (0).
//!
//! `RANGE=1` trains the range classifier (§3.3) of a symmetric object
//! instead (unmirrored windows, the range label, cross-entropy; held-out
//! accuracy reported), and `CLEAN=1` leaves out the occluders, so that a
//! label the net cannot learn on clean windows is told apart from one that
//! the clutter hides.
//!
//! ```text
//! OBJ=1 STEPS=600 cargo run --release -p bb8-train --example corner_lab
//! OBJ=10 RANGE=1 CLEAN=1 STEPS=2000 POOL=4000 cargo run --release -p bb8-train --example corner_lab
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::time::Instant;

use bb8_candle::nets::{WindowNet, WindowNetConfig};
use bb8_candle::pipeline::denormalise;
use bb8_candle::preprocess::window_to_planes;
use bb8_candle::weights::InputSpec;
use bb8_data::synth::{
    default_occluders, load_bop_objects, BackgroundBank, PoseSamplerConfig, SceneConfig,
    SceneGenerator, ViewSphere, WindowRule,
};
use bb8_train::batches::corner_targets;
use bb8_train::init::kaiming_init;
use bb8_train::losses::{corner_loss, range_cross_entropy};
use bb8_train::optim::{AdamW, AdamWParams, CosineSchedule};
use candle_core::{Device, Module, Tensor};
use candle_nn::{VarBuilder, VarMap};

fn env<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

struct Sample {
    planes: Vec<f32>,
    target: [f32; 16],
    scale: f64,
    /// The range label (`RANGE=1`).
    range: u32,
}

fn sample(gen: &SceneGenerator, seed: u64, i: u64, spec: &InputSpec, range: bool) -> Sample {
    let mut j = i;
    loop {
        let s = if range {
            gen.classifier_window(seed, j, 0)
        } else {
            gen.window(seed, j, 0)
        };
        if let Ok(s) = s {
            let px = s.window.size_px;
            return Sample {
                planes: window_to_planes(&s.rgb, px, spec).unwrap(),
                target: corner_targets(&s),
                scale: s.window.scale,
                range: u32::from(s.range.index()),
            };
        }
        j += 1 << 40;
    }
}

fn main() {
    let obj: u32 = env("OBJ", 1);
    let steps: u64 = env("STEPS", 600);
    let batch: usize = env("BATCH", 16);
    let lr: f64 = env("LR", 1e-3);
    let pool: usize = env("POOL", 2000);
    let hemi: u32 = env("HEMI", 1);
    let roll_deg: f64 = env("ROLL_DEG", 180.0);
    let win: usize = env("WIN", 64);
    let val: u64 = env("VAL", 200);
    let seed: u64 = env("SEED", 0);
    let range = env("RANGE", 0u32) == 1;

    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    let models = root.join("lmo/models");
    let objects = load_bop_objects(&models, Some(&[obj])).unwrap();
    let bg = BackgroundBank::load_dir(&root.join("backgrounds")).unwrap();
    let occ = if env("CLEAN", 0u32) == 1 {
        Vec::new()
    } else {
        default_occluders(&root, &models, &[obj]).unwrap()
    };
    let sphere = if hemi == 1 {
        ViewSphere::UpperHemisphere
    } else {
        ViewSphere::Full
    };
    let poses = PoseSamplerConfig::default()
        .sphere(sphere)
        .max_inplane_rad(roll_deg.to_radians());
    let cfg = SceneConfig::lmo()
        .poses(poses)
        .window(WindowRule::default().size_px(win));
    let gen = SceneGenerator::new(objects, occ, bg, cfg).unwrap();
    let spec = InputSpec::default();
    if env("DUMP", 0u32) == 1 {
        dump(&gen, seed, win);
        return;
    }

    let t0 = Instant::now();
    let pool_samples: Vec<Sample> = (0..pool as u64)
        .map(|i| sample(&gen, seed, i, &spec, range))
        .collect();
    let val_samples: Vec<Sample> = (0..val)
        .map(|i| sample(&gen, seed.wrapping_add(0x5eed_0001), i, &spec, range))
        .collect();
    eprintln!(
        "rendered {} + {} windows in {:.1} s",
        pool,
        val,
        t0.elapsed().as_secs_f64()
    );
    let trivial: f64 = {
        let mut m = [0.0f64; 16];
        for s in &val_samples {
            for (a, b) in m.iter_mut().zip(s.target) {
                *a += f64::from(b) / val as f64;
            }
        }
        val_samples
            .iter()
            .map(|s| {
                s.target
                    .iter()
                    .zip(m)
                    .map(|(t, mu)| (f64::from(*t) - mu).powi(2))
                    .sum::<f64>()
                    / 8.0
            })
            .sum::<f64>()
            / val as f64
    };
    eprintln!("trivial (mean) predictor loss on val: {trivial:.4}");

    let vm = VarMap::new();
    let dev = Device::Cpu;
    let ncfg = WindowNetConfig {
        input_px: win,
        ..if range {
            WindowNetConfig::classifier_tiny(2)
        } else {
            WindowNetConfig::corners_tiny(1)
        }
    };
    let vb = VarBuilder::from_varmap(&vm, candle_core::DType::F32, &dev);
    let net = if env("NORM", 0u32) == 1 {
        LabNet::Bn(BnNet::load(vb, &ncfg))
    } else {
        LabNet::Plain(WindowNet::load(vb, &ncfg).unwrap())
    };
    kaiming_init(&vm, seed).unwrap();
    for (name, var) in vm.data().lock().unwrap().iter() {
        if name.starts_with("bn.") && (name.ends_with(".weight") || name.ends_with("running_var")) {
            var.set(&var.ones_like().unwrap()).unwrap();
        }
    }
    let named: Vec<(String, candle_core::Var)> = {
        let d = vm.data().lock().unwrap();
        let mut v: Vec<_> = d.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let mut opt = AdamW::new(
        &named,
        AdamWParams {
            weight_decay: 1e-4,
            ..AdamWParams::default()
        },
    )
    .unwrap();
    let sched = CosineSchedule {
        peak_lr: lr,
        final_lr: lr * 0.01,
        warmup_steps: (steps / 20).max(1),
        total_steps: steps,
    };
    let mut rng = bb8_data::synth::Pcg32::new(seed ^ 0xabc, 7);
    let make = |idx: &[usize]| -> (Tensor, Tensor) {
        let mut x = Vec::with_capacity(idx.len() * 3 * win * win);
        let mut t = Vec::with_capacity(idx.len() * 16);
        for &i in idx {
            x.extend_from_slice(&pool_samples[i].planes);
            t.extend_from_slice(&pool_samples[i].target);
        }
        let labels: Vec<u32> = idx.iter().map(|&i| pool_samples[i].range).collect();
        (
            Tensor::from_vec(x, (idx.len(), 3, win, win), &dev).unwrap(),
            if range {
                Tensor::from_vec(labels, idx.len(), &dev).unwrap()
            } else {
                Tensor::from_vec(t, (idx.len(), 16), &dev).unwrap()
            },
        )
    };
    // Range mode: (cross-entropy, share of r2 labels, accuracy).
    // The net's outputs on the held-out windows, in their order (50 at a time).
    let val_outputs = |net: &LabNet| -> Vec<Vec<f32>> {
        let mut out = Vec::with_capacity(val_samples.len());
        for chunk in val_samples.chunks(50) {
            let mut x = Vec::new();
            for s in chunk {
                x.extend_from_slice(&s.planes);
            }
            let x = Tensor::from_vec(x, (chunk.len(), 3, win, win), &dev).unwrap();
            out.extend(net.fwd(&x, false));
        }
        out
    };
    let evaluate_range = |net: &LabNet| -> (f64, f64, f64) {
        let (mut ce, mut r2, mut ok) = (0.0, 0.0, 0usize);
        for (s, o) in val_samples.iter().zip(val_outputs(net)) {
            let (a, b) = (f64::from(o[0]), f64::from(o[1]));
            let m = a.max(b);
            let lse = m + ((a - m).exp() + (b - m).exp()).ln();
            ce += lse - if s.range == 0 { a } else { b };
            r2 += f64::from(s.range);
            ok += usize::from((b > a) == (s.range == 1));
        }
        let n = val_samples.len() as f64;
        (ce / n, r2 / n, ok as f64 / n)
    };
    let evaluate = |net: &LabNet| -> (f64, f64, f64) {
        let mut loss = 0.0;
        let mut err_px = 0.0;
        let mut ok = 0usize;
        for (s, o) in val_samples.iter().zip(val_outputs(net)) {
            let mut e_img = 0.0;
            for c in 0..8 {
                let du = denormalise(o[2 * c], win) - denormalise(s.target[2 * c], win);
                let dv = denormalise(o[2 * c + 1], win) - denormalise(s.target[2 * c + 1], win);
                loss += f64::from(
                    (o[2 * c] - s.target[2 * c]).powi(2)
                        + (o[2 * c + 1] - s.target[2 * c + 1]).powi(2),
                ) / 8.0;
                e_img += (du * du + dv * dv).sqrt() / s.scale / 8.0;
            }
            err_px += e_img;
            ok += usize::from(e_img < 5.0);
        }
        let n = val_samples.len() as f64;
        (loss / n, err_px / n, ok as f64 / n)
    };
    let t1 = Instant::now();
    let mut ema = f64::NAN;
    for step in 0..steps {
        let idx: Vec<usize> = (0..batch)
            .map(|_| (rng.next_u32() as usize) % pool)
            .collect();
        let (x, t) = make(&idx);
        opt.params.lr = sched.lr(step);
        let l = if range {
            range_cross_entropy(&net.fwd_t(&x), &t).unwrap()
        } else {
            corner_loss(&net.fwd_t(&x), &t).unwrap()
        };
        let v = l.to_scalar::<f32>().unwrap() as f64;
        ema = if ema.is_nan() {
            v
        } else {
            0.95 * ema + 0.05 * v
        };
        opt.step(&l.backward().unwrap()).unwrap();
        if range && ((step + 1) % 100 == 0 || step + 1 == steps) {
            let (ce, r2, acc) = evaluate_range(&net);
            eprintln!(
                "step {:>5}  train {:.4}  val ce {:.4}  val accuracy {:.1}% (r2 share {:.1}%)  {:.2} s/step",
                step + 1,
                ema,
                ce,
                100.0 * acc,
                100.0 * r2,
                t1.elapsed().as_secs_f64() / (step + 1) as f64
            );
        } else if (step + 1) % 100 == 0 || step + 1 == steps {
            let (vl, ve, v5) = evaluate(&net);
            eprintln!(
                "step {:>5}  train {:.4}  val {:.4}  mean err {:.1} img px  proj5 {:.1}%  {:.2} s/step",
                step + 1,
                ema,
                vl,
                ve,
                100.0 * v5,
                t1.elapsed().as_secs_f64() / (step + 1) as f64
            );
        }
    }
}

/// Writes `/tmp/corner_lab.ppm`: 16 windows with their target corners marked
/// (corner 0 red, the others yellow), to check images and targets agree.
fn dump(gen: &SceneGenerator, seed: u64, win: usize) {
    let (cols, rows) = (8usize, 2usize);
    let (w, h) = (cols * win, rows * win);
    let mut img = vec![0u8; w * h * 3];
    for k in 0..cols * rows {
        let s = gen.window(seed, k as u64, 0).unwrap();
        let (ox, oy) = ((k % cols) * win, (k / cols) * win);
        for y in 0..win {
            for x in 0..win {
                let src = (y * win + x) * 3;
                let dst = ((oy + y) * w + ox + x) * 3;
                img[dst..dst + 3].copy_from_slice(&s.rgb[src..src + 3]);
            }
        }
        for (c, p) in s.corners_win.iter().enumerate() {
            let colour = if c == 0 { [255, 0, 0] } else { [255, 255, 0] };
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (x, y) = (p.x.round() as i64 + dx, p.y.round() as i64 + dy);
                    if x >= 0 && y >= 0 && (x as usize) < win && (y as usize) < win {
                        let dst = ((oy + y as usize) * w + ox + x as usize) * 3;
                        img[dst..dst + 3].copy_from_slice(&colour);
                    }
                }
            }
        }
        eprintln!(
            "window {k}: mirrored {} scale {:.3}",
            s.mirrored, s.window.scale
        );
    }
    let mut out = format!("P6 {w} {h} 255\n").into_bytes();
    out.extend_from_slice(&img);
    std::fs::write("/tmp/corner_lab.ppm", out).unwrap();
}

/// The corner net as shipped, or with a batch norm after every conv (for training).
enum LabNet {
    Plain(WindowNet),
    Bn(BnNet),
}

impl LabNet {
    fn fwd_t(&self, x: &Tensor) -> Tensor {
        match self {
            Self::Plain(n) => n.forward(x).unwrap(),
            Self::Bn(n) => n.forward(x, true),
        }
    }
    fn fwd(&self, x: &Tensor, train: bool) -> Vec<Vec<f32>> {
        let y = match self {
            Self::Plain(n) => n.forward(x).unwrap(),
            Self::Bn(n) => n.forward(x, train),
        };
        y.to_vec2::<f32>().unwrap()
    }
}

struct BnNet {
    convs: Vec<(bb8_candle::ops::Conv2dLayer, candle_nn::BatchNorm, bool)>,
    fc: Vec<candle_nn::Linear>,
}

impl BnNet {
    fn load(vb: VarBuilder<'_>, cfg: &WindowNetConfig) -> Self {
        use bb8_candle::ops::{Conv2dLayer, ConvParams};
        let mut c = 3;
        let mut convs = Vec::new();
        for (i, s) in cfg.layers.iter().enumerate() {
            let p = ConvParams::new()
                .with_padding_px(s.padding())
                .with_stride_px(s.stride)
                .with_dilation_px(s.dilation);
            let conv = Conv2dLayer::load(vb.pp(format!("trunk.{i}")), c, s.c_out, s.k, p).unwrap();
            let bn = candle_nn::batch_norm(s.c_out, 1e-5, vb.pp(format!("bn.{i}"))).unwrap();
            convs.push((conv, bn, s.pool));
            c = s.c_out;
        }
        let mut fc = Vec::new();
        let mut prev = cfg.flat_len();
        for (j, &h) in cfg
            .hidden
            .iter()
            .chain(std::iter::once(&cfg.out_dim))
            .enumerate()
        {
            fc.push(candle_nn::linear(prev, h, vb.pp(format!("fc.{j}"))).unwrap());
            prev = h;
        }
        Self { convs, fc }
    }
    fn forward(&self, x: &Tensor, train: bool) -> Tensor {
        use candle_core::ModuleT;
        let mut x = x.clone();
        for (conv, bn, pool) in &self.convs {
            x = bn
                .forward_t(&conv.forward(&x).unwrap(), train)
                .unwrap()
                .relu()
                .unwrap();
            if *pool {
                x = bb8_candle::ops::max_pool2x2(&x).unwrap();
            }
        }
        let mut x = x.flatten_from(1).unwrap();
        let last = self.fc.len() - 1;
        for (j, l) in self.fc.iter().enumerate() {
            x = l.forward(&x).unwrap();
            if j < last {
                x = x.relu().unwrap();
            }
        }
        x
    }
}
