//! `ops::conv2d_bias_act` (conv + bias + ReLU as one op) against the same three candle ops
//! unfused: forward bit for bit, gradients to rounding, and gradients by finite differences in
//! f64; on the serial and the chunked paths.

// Tests may unwrap (house rules); clippy's test exemption does not reach helper functions.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use bb8_candle::ops::{conv2d, conv2d_bias_act, Activation, Conv2dLayer, ConvParams};
use candle_core::{DType, Device, Module, Tensor, Var};
use common::{case, flat, max_rel_err, Case, Pcg32};

/// f32 gradient tolerance against the unfused ops (different summation order only).
const TOL_F32: f64 = 1e-5;

#[rustfmt::skip]
const CASES: &[Case] = &[
    //    n   c    h    w   o  k pad s dil g
    case(2,  3,  17,  13,  5, 3, 1, 1, 1, 1), // odd sizes, one chunk
    case(3,  8,  16,  16,  8, 3, 1, 2, 1, 1), // stride 2
    case(1,  6,  11,   7,  6, 3, 2, 1, 2, 1), // dilation 2
    case(3,  8,  10,  12, 16, 1, 0, 1, 1, 1), // 1×1 pointwise path
    case(2,  8,   9,   9,  6, 3, 1, 1, 1, 2), // 2 groups
    case(2,  8,   6,   6,  4, 1, 0, 1, 1, 2), // 1×1 grouped
    case(1, 16, 150, 100,  8, 3, 1, 1, 1, 1), // row bands: several chunks per image
    case(200, 8,  8,   8,  4, 3, 1, 1, 1, 1), // several multi-image chunks
];

/// x, w, a bias and an output weighting r for `sum(op(x) · r)`.
fn inputs(c: &Case, seed: u64, dtype: DType) -> [Tensor; 4] {
    let mut rng = Pcg32::new(seed);
    let (ho, wo) = c.out_hw();
    [
        rng.tensor(&c.x_dims(), dtype).unwrap(),
        rng.tensor(&c.w_dims(), dtype).unwrap(),
        rng.tensor(&[c.o], dtype).unwrap(),
        rng.tensor(&[c.n, c.o, ho, wo], dtype).unwrap(),
    ]
}

fn unfused(x: &Tensor, w: &Tensor, b: &Tensor, p: ConvParams, act: Activation) -> Tensor {
    let y = conv2d(x, w, p)
        .unwrap()
        .broadcast_add(&b.reshape((1, b.dim(0).unwrap(), 1, 1)).unwrap())
        .unwrap();
    match act {
        Activation::Relu => y.relu().unwrap(),
        _ => y,
    }
}

/// Gradients of `sum(f(x, w, b) · r)` with respect to x, w and b.
fn grads(
    f: impl Fn(&Tensor, &Tensor, &Tensor) -> Tensor,
    [x, w, b, r]: &[Tensor; 4],
) -> [Vec<f64>; 3] {
    let vars = [x, w, b].map(|t| Var::from_tensor(t).unwrap());
    let y = f(
        vars[0].as_tensor(),
        vars[1].as_tensor(),
        vars[2].as_tensor(),
    );
    let g = (y * r).unwrap().sum_all().unwrap().backward().unwrap();
    vars.map(|v| flat(g.get(v.as_tensor()).unwrap()))
}

#[test]
fn forward_is_bitwise_the_unfused_ops() {
    for (i, c) in CASES.iter().enumerate() {
        for act in [Activation::Identity, Activation::Relu] {
            let [x, w, b, _] = inputs(c, i as u64, DType::F32);
            let fused = conv2d_bias_act(&x, &w, Some(&b), c.params(), act).unwrap();
            let want = unfused(&x, &w, &b, c.params(), act);
            assert_eq!(fused.dims(), want.dims());
            assert_eq!(flat(&fused), flat(&want), "{c:?} {act:?}");
        }
    }
}

#[test]
fn gradients_match_the_unfused_ops() {
    for (i, c) in CASES.iter().enumerate() {
        for act in [Activation::Identity, Activation::Relu] {
            let t = inputs(c, 50 + i as u64, DType::F32);
            let p = c.params();
            let got = grads(
                |x, w, b| conv2d_bias_act(x, w, Some(b), p, act).unwrap(),
                &t,
            );
            let want = grads(|x, w, b| unfused(x, w, b, p, act), &t);
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                let e = max_rel_err(g, w);
                assert!(e < TOL_F32, "{c:?} {act:?} operand {k}: {e:e}");
            }
        }
    }
}

/// Central differences in f64 on every bias entry and a sample of x and w entries. The random
/// inputs keep every pre-activation well away from the ReLU's kink.
#[test]
fn gradients_match_finite_differences() {
    const EPS: f64 = 1e-6;
    const TOL_FD: f64 = 1e-6;
    for c in [
        case(2, 4, 7, 6, 3, 3, 1, 2, 1, 1),
        case(1, 4, 8, 9, 4, 3, 2, 1, 2, 2),
    ] {
        let t = inputs(&c, 9, DType::F64);
        let p = c.params();
        let loss = |x: &Tensor, w: &Tensor, b: &Tensor| -> f64 {
            let y = conv2d_bias_act(x, w, Some(b), p, Activation::Relu).unwrap();
            (y * &t[3])
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f64>()
                .unwrap()
        };
        let got = grads(
            |x, w, b| conv2d_bias_act(x, w, Some(b), p, Activation::Relu).unwrap(),
            &t,
        );
        let bump = |k: usize, i: usize, d: f64| {
            let mut ops = [t[0].clone(), t[1].clone(), t[2].clone()];
            let mut v = flat(&ops[k]);
            v[i] += d;
            ops[k] = Tensor::from_vec(v, ops[k].dims(), &Device::Cpu).unwrap();
            loss(&ops[0], &ops[1], &ops[2])
        };
        for (k, g) in got.iter().enumerate() {
            let step = if k == 2 { 1 } else { 5 };
            for i in (0..g.len()).step_by(step) {
                let fd = (bump(k, i, EPS) - bump(k, i, -EPS)) / (2.0 * EPS);
                assert!(
                    (fd - g[i]).abs() < TOL_FD,
                    "{c:?} operand {k}[{i}]: fd {fd} vs {}",
                    g[i]
                );
            }
        }
    }
}

/// The ReLU gradient goes only where the output is positive: with a bias of -1e3 every output
/// is 0 and every gradient must be 0; with no bias, `Relu` alone still works.
#[test]
fn relu_gradient_is_zero_where_the_output_is_zero() {
    let c = case(2, 3, 9, 9, 4, 3, 1, 1, 1, 1);
    let [x, w, _, r] = inputs(&c, 3, DType::F64);
    let b = Tensor::full(-1e3f64, 4, &Device::Cpu).unwrap();
    let g = grads(
        |x, w, b| conv2d_bias_act(x, w, Some(b), c.params(), Activation::Relu).unwrap(),
        &[x.clone(), w.clone(), b, r.clone()],
    );
    assert!(g.iter().flatten().all(|&v| v == 0.0));
    let y = conv2d_bias_act(&x, &w, None, c.params(), Activation::Relu).unwrap();
    let want = conv2d(&x, &w, c.params()).unwrap().relu().unwrap();
    assert_eq!(flat(&y), flat(&want));
}

#[test]
fn conv_layer_forward_act_is_forward_then_relu() {
    let c = case(2, 3, 12, 10, 8, 3, 1, 2, 1, 1);
    let [x, w, b, _] = inputs(&c, 4, DType::F32);
    let layer = Conv2dLayer::new(w, Some(b), c.params()).unwrap();
    let plain = layer.forward(&x).unwrap();
    let fused = layer.forward_act(&x, Activation::Relu).unwrap();
    assert_eq!(flat(&fused), flat(&plain.relu().unwrap()));
}

#[test]
fn bad_bias_is_an_error() {
    let c = case(1, 3, 8, 8, 4, 3, 1, 1, 1, 1);
    let [x, w, _, _] = inputs(&c, 5, DType::F32);
    let b = Tensor::zeros(5, DType::F32, &Device::Cpu).unwrap();
    assert!(conv2d_bias_act(&x, &w, Some(&b), c.params(), Activation::Relu).is_err());
}
