//! `ops::batch_norm_relu_train` and `ops::BatchNormRelu` (training-time batch norm and ReLU as
//! one op) against candle_nn's `BatchNorm` followed by `relu`: values and running statistics to
//! rounding, gradients to rounding, gradients by finite differences in f64, and the errors.

// Tests may unwrap (house rules); clippy's test exemption does not reach helper functions.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use bb8_candle::ops::{batch_norm_relu_train, channel_stats, BatchNormRelu};
use candle_core::{DType, Device, ModuleT, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use common::{flat, max_rel_err, Pcg32};

const EPS: f64 = 1e-5;

/// Input shapes `[n, c, h, w]`: odd planes (lane tails), one image, many channels, a 1×1 plane.
const SHAPES: &[[usize; 4]] = &[[2, 3, 7, 5], [1, 4, 16, 16], [4, 16, 3, 9], [8, 5, 1, 1]];

/// x (with a per-channel offset and scale, as conv outputs have), γ, β and an output weighting r.
fn inputs(d: [usize; 4], seed: u64, dtype: DType) -> [Tensor; 4] {
    let mut rng = Pcg32::new(seed);
    let [n, c, h, w] = d;
    let offset: Vec<f64> = (0..c).map(|_| 2.0 * rng.uniform()).collect();
    let scale: Vec<f64> = (0..c).map(|_| 1.5 + rng.uniform()).collect();
    let x: Vec<f64> = (0..n * c * h * w)
        .map(|i| offset[(i / (h * w)) % c] + scale[(i / (h * w)) % c] * rng.uniform())
        .collect();
    let x = Tensor::from_vec(x, d.to_vec(), &Device::Cpu).unwrap();
    let gamma = rng
        .tensor(&[c], DType::F64)
        .unwrap()
        .affine(0.5, 1.0)
        .unwrap();
    let beta = (rng.tensor(&[c], DType::F64).unwrap() * 0.3).unwrap();
    let r = rng.tensor(&d, DType::F64).unwrap();
    [x, gamma, beta, r].map(|t| t.to_dtype(dtype).unwrap())
}

/// candle_nn's batch norm with these γ and β, in a fresh VarMap.
fn reference(gamma: &Tensor, beta: &Tensor) -> (candle_nn::BatchNorm, VarMap) {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, gamma.dtype(), &Device::Cpu);
    let cfg = candle_nn::BatchNormConfig {
        eps: EPS,
        ..Default::default()
    };
    let bn = candle_nn::batch_norm(gamma.dim(0).unwrap(), cfg, vb).unwrap();
    vm.data().lock().unwrap()["weight"].set(gamma).unwrap();
    vm.data().lock().unwrap()["bias"].set(beta).unwrap();
    (bn, vm)
}

/// Ours, with these γ and β, in a fresh VarMap.
fn ours(gamma: &Tensor, beta: &Tensor) -> (BatchNormRelu, VarMap) {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, gamma.dtype(), &Device::Cpu);
    let bn = BatchNormRelu::load(vb, gamma.dim(0).unwrap(), EPS).unwrap();
    vm.data().lock().unwrap()["weight"].set(gamma).unwrap();
    vm.data().lock().unwrap()["bias"].set(beta).unwrap();
    (bn, vm)
}

fn var(vm: &VarMap, name: &str) -> Vec<f64> {
    flat(vm.data().lock().unwrap()[name].as_tensor())
}

#[test]
fn training_forward_and_running_statistics_match_candle_nn() {
    for (i, &d) in SHAPES.iter().enumerate() {
        let [x, g, b, _] = inputs(d, i as u64, DType::F32);
        let (theirs, their_vm) = reference(&g, &b);
        let (mine, my_vm) = ours(&g, &b);
        for step in 0..3 {
            let x = (&x + step as f64 * 0.25).unwrap();
            let want = theirs.forward_t(&x, true).unwrap().relu().unwrap();
            let got = mine.forward_t(&x, true).unwrap();
            assert_eq!(got.dims(), want.dims());
            let e = max_rel_err(&flat(&got), &flat(&want));
            assert!(e < 2e-6, "{d:?} step {step}: {e:e}");
            for name in ["running_mean", "running_var"] {
                let e = max_rel_err(&var(&my_vm, name), &var(&their_vm, name));
                assert!(e < 1e-6, "{d:?} step {step} {name}: {e:e}");
            }
        }
        // And then the running statistics normalise alike.
        let want = theirs.forward_t(&x, false).unwrap().relu().unwrap();
        let got = mine.forward_t(&x, false).unwrap();
        assert!(max_rel_err(&flat(&got), &flat(&want)) < 1e-6, "{d:?} eval");
    }
}

#[test]
fn eval_forward_is_candle_nn_bit_for_bit() {
    let [x, g, b, _] = inputs([2, 6, 5, 4], 7, DType::F32);
    let (theirs, their_vm) = reference(&g, &b);
    let (mine, my_vm) = ours(&g, &b);
    let mut rng = Pcg32::new(8);
    let rm = rng.tensor(&[6], DType::F32).unwrap();
    let rv = (rng.tensor(&[6], DType::F32).unwrap() + 1.5).unwrap();
    for vm in [&their_vm, &my_vm] {
        vm.data().lock().unwrap()["running_mean"].set(&rm).unwrap();
        vm.data().lock().unwrap()["running_var"].set(&rv).unwrap();
    }
    let want = theirs.forward_t(&x, false).unwrap().relu().unwrap();
    assert_eq!(flat(&mine.forward_t(&x, false).unwrap()), flat(&want));
}

/// Gradients of `sum(f(x, γ, β) · r)` with respect to x, γ and β.
fn grads(f: impl Fn(&Tensor, &Tensor, &Tensor) -> Tensor, t: &[Tensor; 4]) -> [Vec<f64>; 3] {
    let vars = [&t[0], &t[1], &t[2]].map(|t| Var::from_tensor(t).unwrap());
    let y = f(
        vars[0].as_tensor(),
        vars[1].as_tensor(),
        vars[2].as_tensor(),
    );
    let g = (y * &t[3]).unwrap().sum_all().unwrap().backward().unwrap();
    vars.map(|v| flat(g.get(v.as_tensor()).unwrap()))
}

/// candle_nn's training-time formula (batch statistics), then relu, from tensor ops.
fn composite(x: &Tensor, g: &Tensor, b: &Tensor) -> Tensor {
    let c = g.dim(0).unwrap();
    let s = (1, c, 1, 1);
    let mean = x.mean_keepdim(0).unwrap().mean_keepdim(2).unwrap();
    let mean = mean.mean_keepdim(3).unwrap();
    let xc = x.broadcast_sub(&mean).unwrap();
    let var = xc.sqr().unwrap().mean_keepdim(0).unwrap();
    let var = var.mean_keepdim(2).unwrap().mean_keepdim(3).unwrap();
    xc.broadcast_div(&(var + EPS).unwrap().sqrt().unwrap())
        .unwrap()
        .broadcast_mul(&g.reshape(s).unwrap())
        .unwrap()
        .broadcast_add(&b.reshape(s).unwrap())
        .unwrap()
        .relu()
        .unwrap()
}

#[test]
fn gradients_match_candle_ops() {
    for (i, &d) in SHAPES.iter().enumerate() {
        let t = inputs(d, 20 + i as u64, DType::F32);
        let got = grads(|x, g, b| batch_norm_relu_train(x, g, b, EPS).unwrap().0, &t);
        let want = grads(composite, &t);
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            let e = max_rel_err(g, w);
            assert!(e < 1e-4, "{d:?} operand {k}: {e:e}");
        }
    }
}

/// Central differences in f64 on a sample of x entries and every γ and β entry. The inputs keep
/// the pre-activations away from the ReLU's kink at these steps.
#[test]
fn gradients_match_finite_differences() {
    const STEP: f64 = 1e-6;
    for (i, d) in [[2, 3, 4, 5], [3, 2, 1, 3]].into_iter().enumerate() {
        let t = inputs(d, 40 + i as u64, DType::F64);
        let loss = |x: &Tensor, g: &Tensor, b: &Tensor| -> f64 {
            let y = batch_norm_relu_train(x, g, b, EPS).unwrap().0;
            (y * &t[3]).unwrap().sum_all().unwrap().to_scalar().unwrap()
        };
        let got = grads(|x, g, b| batch_norm_relu_train(x, g, b, EPS).unwrap().0, &t);
        let bump = |k: usize, j: usize, h: f64| {
            let mut ops = [t[0].clone(), t[1].clone(), t[2].clone()];
            let mut v = flat(&ops[k]);
            v[j] += h;
            ops[k] = Tensor::from_vec(v, ops[k].dims(), &Device::Cpu).unwrap();
            loss(&ops[0], &ops[1], &ops[2])
        };
        for (k, g) in got.iter().enumerate() {
            let every = if k == 0 { 3 } else { 1 };
            for j in (0..g.len()).step_by(every) {
                let fd = (bump(k, j, STEP) - bump(k, j, -STEP)) / (2.0 * STEP);
                assert!(
                    (fd - g[j]).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{d:?} operand {k}[{j}]: fd {fd} vs {}",
                    g[j]
                );
            }
        }
    }
}

/// With a shift of −1e3 every output is 0, and so is every gradient.
#[test]
fn no_gradient_passes_where_the_output_is_zero() {
    let [x, g, _, r] = inputs([2, 3, 4, 4], 3, DType::F64);
    let b = Tensor::full(-1e3f64, 3, &Device::Cpu).unwrap();
    let (y, _) = batch_norm_relu_train(&x, &g, &b, EPS).unwrap();
    assert!(flat(&y).iter().all(|&v| v == 0.0));
    let got = grads(
        |x, g, b| batch_norm_relu_train(x, g, b, EPS).unwrap().0,
        &[x, g, b, r],
    );
    assert!(got.iter().flatten().all(|&v| v == 0.0));
}

#[test]
fn statistics_are_each_channels_mean_and_biased_variance() {
    // Channel 0 holds 1..=8 over two images, channel 1 is constant.
    let v: Vec<f32> = vec![
        1., 2., 3., 4., 7., 7., 7., 7., 5., 6., 7., 8., 7., 7., 7., 7.,
    ];
    let x = Tensor::from_vec(v, (2, 2, 2, 2), &Device::Cpu).unwrap();
    let s = channel_stats(&x).unwrap();
    assert_eq!(s.count, 8);
    assert_eq!(s.mean, vec![4.5, 7.0]);
    assert_eq!(s.var, vec![5.25, 0.0]);
    // A constant channel normalises to its shift, not to NaN.
    let (y, _) = batch_norm_relu_train(
        &x,
        &Tensor::ones(2, DType::F32, &Device::Cpu).unwrap(),
        &Tensor::new(&[0.0f32, 0.5], &Device::Cpu).unwrap(),
        EPS,
    )
    .unwrap();
    assert!(flat(&y.narrow(1, 1, 1).unwrap()).iter().all(|&v| v == 0.5));
}

#[test]
fn bad_operands_are_errors() {
    let cpu = &Device::Cpu;
    let x = Tensor::zeros((2, 3, 4, 4), DType::F32, cpu).unwrap();
    let ones = |n: usize| Tensor::ones(n, DType::F32, cpu).unwrap();
    let err = |x: &Tensor, g: &Tensor, b: &Tensor, eps: f64| {
        batch_norm_relu_train(x, g, b, eps)
            .err()
            .unwrap()
            .to_string()
    };
    assert!(err(&x, &ones(4), &ones(3), EPS).contains("for 3 channels"));
    assert!(err(&x, &ones(3), &ones(3), f64::NAN).contains("eps"));
    let one_value = Tensor::zeros((1, 3, 1, 1), DType::F32, cpu).unwrap();
    assert!(err(&one_value, &ones(3), &ones(3), EPS).contains("2 or more"));
    let flat3 = Tensor::zeros((2, 3, 4), DType::F32, cpu).unwrap();
    assert!(batch_norm_relu_train(&flat3, &ones(3), &ones(3), EPS).is_err());
    let ints = Tensor::zeros((2, 3, 4, 4), DType::U32, cpu).unwrap();
    assert!(err(&ints, &ones(3), &ones(3), EPS).contains("f32 or f64"));
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, cpu);
    assert!(BatchNormRelu::load(vb, 3, -1.0).is_err());
}
