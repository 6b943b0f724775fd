//! `ops::conv2d` against a naive f64 reference and candle's own `conv2d`, forward and backward.

// Tests may unwrap (house rules); clippy's test exemption does not reach helper functions.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use bb8_candle::ops::{conv2d, Conv2dLayer, ConvParams};
use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use common::{case, flat, max_rel_err, Case, Pcg32};

/// f32 forward tolerance, relative to the largest reference output (the brief asks 1e-4).
const TOL_F32: f64 = 1e-4;
/// f64 tolerance against the f64 reference: rounding only.
const TOL_F64: f64 = 1e-10;

#[rustfmt::skip]
const CASES: &[Case] = &[
    //    n   c    h    w   o  k pad s dil g
    case(1,  3,  17,  13,  5, 3, 1, 1, 1, 1), // odd sizes
    case(2,  4,  16,  16,  8, 3, 1, 2, 1, 1), // stride 2, batch 2
    case(1,  3,   9,   9,  4, 5, 2, 1, 1, 1), // 5×5, pad 2
    case(1,  6,  11,   7,  6, 3, 0, 1, 2, 1), // dilation 2, no padding
    case(1,  2,   5,   5,  3, 5, 2, 2, 2, 1), // dilated kernel spans the padded input: 1×1 out
    case(1,  5,   7,   6,  3, 3, 2, 3, 1, 1), // stride 3, pad 2
    case(1, 40,  40,  40,  8, 3, 1, 1, 1, 1), // C = H = W (candle #3404)
    case(3,  8,  10,  12, 16, 1, 0, 1, 1, 1), // 1×1 pointwise, batch 3
    case(1,  8,  10,  12, 16, 1, 1, 2, 1, 1), // 1×1 with padding and stride
    case(2,  8,   9,   9,  6, 3, 1, 1, 1, 2), // 2 groups
    case(2,  4,   8,   8,  8, 3, 1, 1, 1, 4), // depthwise ×2
    case(2,  8,   6,   6,  4, 1, 0, 1, 1, 2), // 1×1 grouped
    case(1, 16, 150, 100,  8, 3, 1, 1, 1, 1), // row bands: several chunks per image
    case(2, 16,  70,  99,  4, 3, 2, 2, 1, 2), // row bands with stride, padding and groups
    case(200, 8,  8,   8,  4, 3, 1, 1, 1, 1), // many images: several multi-image chunks
    case(70,  8,  8,   8,  6, 1, 0, 1, 1, 1), // many images, pointwise
    // Direct path (f32, c_in · kh · kw <= 64): several row bands, 13 output channels (one
    // full and one partial block of 8) and rows that end in a partial vector.
    case(1,  3, 300, 203, 13, 3, 1, 2, 1, 1), // the coarse net's first layer, odd sizes
    case(2,  3, 130,  75, 16, 3, 1, 1, 1, 1), // the fine net's, batch 2
    case(1,  7,  40,  33,  9, 3, 2, 1, 2, 1), // dilation 2 at the limit (63)
    // The corner net's 64 → 128 layer (K = 576, 128 output channels: the GEMM path) on
    // 16-pixel rows and on 8x8 maps in a batch.
    case(1, 64,  16,  17, 128, 3, 1, 1, 1, 1),
    case(2, 64,   8,   8, 128, 3, 1, 1, 1, 1),
];

fn inputs(c: &Case, seed: u64, dtype: DType) -> (Tensor, Tensor) {
    let mut rng = Pcg32::new(seed);
    let x = rng.tensor(&c.x_dims(), dtype).unwrap();
    let w = rng.tensor(&c.w_dims(), dtype).unwrap();
    (x, w)
}

fn candle_conv(x: &Tensor, w: &Tensor, c: &Case) -> Tensor {
    x.conv2d(w, c.pad, c.stride, c.dil, c.groups).unwrap()
}

#[test]
fn forward_f32_matches_reference_and_candle() {
    for (i, c) in CASES.iter().enumerate() {
        let (x, w) = inputs(c, i as u64, DType::F32);
        let y = conv2d(&x, &w, c.params()).unwrap();
        let (ho, wo) = c.out_hw();
        assert_eq!(y.dims(), [c.n, c.o, ho, wo], "{c:?}");
        let want = c.reference(&flat(&x), &flat(&w));
        let err_ref = max_rel_err(&flat(&y), &want);
        let err_candle = max_rel_err(&flat(&y), &flat(&candle_conv(&x, &w, c)));
        assert!(err_ref < TOL_F32, "{c:?}: vs reference {err_ref:e}");
        assert!(err_candle < TOL_F32, "{c:?}: vs candle {err_candle:e}");
    }
}

#[test]
fn forward_f64_matches_reference() {
    for (i, c) in CASES.iter().enumerate() {
        let (x, w) = inputs(c, 100 + i as u64, DType::F64);
        let y = conv2d(&x, &w, c.params()).unwrap();
        let err = max_rel_err(&flat(&y), &c.reference(&flat(&x), &flat(&w)));
        assert!(err < TOL_F64, "{c:?}: {err:e}");
    }
}

#[test]
fn non_contiguous_operands_match_contiguous() {
    let c = case(2, 6, 11, 9, 5, 3, 1, 1, 1, 1);
    let mut rng = Pcg32::new(7);
    // x as the transpose of a [n, c, w, h] tensor, w narrowed out of a larger one.
    let xt = rng.tensor(&[2, 6, 9, 11], DType::F32).unwrap();
    let x = xt.transpose(2, 3).unwrap();
    let wbig = rng.tensor(&[5, 6, 3, 5], DType::F32).unwrap();
    let w = wbig.narrow(3, 1, 3).unwrap();
    assert!(!x.is_contiguous() && !w.is_contiguous());
    let y = conv2d(&x, &w, c.params()).unwrap();
    let want = c.reference(&flat(&x), &flat(&w));
    assert!(max_rel_err(&flat(&y), &want) < TOL_F32);

    // An input whose planes are contiguous but sit at an offset, through the 1×1 path.
    let p = case(2, 4, 6, 7, 3, 1, 0, 1, 1, 1);
    let big = rng.tensor(&[2, 9, 6, 7], DType::F32).unwrap();
    let x = big.narrow(1, 3, 4).unwrap();
    let w = rng.tensor(&p.w_dims(), DType::F32).unwrap();
    let y = conv2d(&x, &w, p.params()).unwrap();
    assert!(max_rel_err(&flat(&y), &p.reference(&flat(&x), &flat(&w))) < TOL_F32);
    // The same 1×1 conv on a transposed (non-plane-contiguous) input goes through im2col.
    let xt = rng
        .tensor(&[2, 4, 7, 6], DType::F32)
        .unwrap()
        .transpose(2, 3)
        .unwrap();
    let y = conv2d(&xt, &w, p.params()).unwrap();
    assert!(max_rel_err(&flat(&y), &p.reference(&flat(&xt), &flat(&w))) < TOL_F32);
}

/// Gradients of `sum(conv(x, w) * r)` from our op, checked against the naive reference.
fn check_grads(c: &Case, seed: u64, dtype: DType, tol: f64) -> (Vec<f64>, Vec<f64>) {
    let (x, w) = inputs(c, seed, dtype);
    let (ho, wo) = c.out_hw();
    let mut rng = Pcg32::new(seed + 1000);
    let r = rng.tensor(&[c.n, c.o, ho, wo], dtype).unwrap();
    let xv = Var::from_tensor(&x).unwrap();
    let wv = Var::from_tensor(&w).unwrap();
    let y = conv2d(xv.as_tensor(), wv.as_tensor(), c.params()).unwrap();
    let grads = (y * &r).unwrap().sum_all().unwrap().backward().unwrap();
    let dx = flat(grads.get(xv.as_tensor()).unwrap());
    let dw = flat(grads.get(wv.as_tensor()).unwrap());
    let (want_dx, want_dw) = c.reference_grads(&flat(&x), &flat(&w), &flat(&r));
    let (ex, ew) = (max_rel_err(&dx, &want_dx), max_rel_err(&dw, &want_dw));
    assert!(
        ex < tol && ew < tol,
        "{c:?} {dtype:?}: dx {ex:e}, dw {ew:e}"
    );
    (dx, dw)
}

#[test]
fn backward_matches_reference_and_candle_gradients() {
    for (i, c) in CASES.iter().enumerate() {
        let (dx, dw) = check_grads(c, 200 + i as u64, DType::F32, TOL_F32);
        // candle's conv2d gradients are correct (shared/notes/candle-cpu.md §1.2).
        let (x, w) = inputs(c, 200 + i as u64, DType::F32);
        let (ho, wo) = c.out_hw();
        let r = Pcg32::new(1200 + i as u64)
            .tensor(&[c.n, c.o, ho, wo], DType::F32)
            .unwrap();
        let (xv, wv) = (Var::from_tensor(&x).unwrap(), Var::from_tensor(&w).unwrap());
        let y = candle_conv(xv.as_tensor(), wv.as_tensor(), c);
        let grads = (y * &r).unwrap().sum_all().unwrap().backward();
        // candle 0.11.1 derives conv_transpose2d's output padding from the height alone, so its
        // backward fails when the two axes leave different remainders (found by this test).
        let span = c.dil * (c.k - 1) + 1;
        let (rem_h, rem_w) = (
            (c.h + 2 * c.pad - span) % c.stride,
            (c.w + 2 * c.pad - span) % c.stride,
        );
        if rem_h != rem_w {
            assert!(
                grads.is_err(),
                "{c:?}: candle's backward now works: compare it"
            );
            check_grads(c, 300 + i as u64, DType::F64, TOL_F64);
            continue;
        }
        let grads = grads.unwrap();
        let ex = max_rel_err(&dx, &flat(grads.get(xv.as_tensor()).unwrap()));
        let ew = max_rel_err(&dw, &flat(grads.get(wv.as_tensor()).unwrap()));
        assert!(
            ex < TOL_F32 && ew < TOL_F32,
            "{c:?} vs candle: dx {ex:e}, dw {ew:e}"
        );
        check_grads(c, 300 + i as u64, DType::F64, TOL_F64);
    }
}

/// Central finite differences in f64 on a few entries of x and w.
#[test]
fn backward_matches_finite_differences() {
    const EPS: f64 = 1e-5;
    const TOL_FD: f64 = 1e-7;
    for c in [
        case(2, 4, 7, 6, 3, 3, 1, 2, 1, 1),
        case(1, 4, 8, 9, 4, 3, 2, 1, 2, 2),
    ] {
        let (x, w) = inputs(&c, 9, DType::F64);
        let (ho, wo) = c.out_hw();
        let r = Pcg32::new(10)
            .tensor(&[c.n, c.o, ho, wo], DType::F64)
            .unwrap();
        let loss = |x: &Tensor, w: &Tensor| -> f64 {
            let y = conv2d(x, w, c.params()).unwrap();
            (y * &r)
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f64>()
                .unwrap()
        };
        let (xv, wv) = (Var::from_tensor(&x).unwrap(), Var::from_tensor(&w).unwrap());
        let y = conv2d(xv.as_tensor(), wv.as_tensor(), c.params()).unwrap();
        let grads = (y * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let dx = flat(grads.get(xv.as_tensor()).unwrap());
        let dw = flat(grads.get(wv.as_tensor()).unwrap());
        let bump = |t: &Tensor, i: usize, d: f64| {
            let mut v = flat(t);
            v[i] += d;
            Tensor::from_vec(v, t.dims(), &Device::Cpu).unwrap()
        };
        for i in (0..dx.len()).step_by(7) {
            let fd = (loss(&bump(&x, i, EPS), &w) - loss(&bump(&x, i, -EPS), &w)) / (2.0 * EPS);
            assert!(
                (fd - dx[i]).abs() < TOL_FD,
                "{c:?} dx[{i}]: fd {fd} vs {}",
                dx[i]
            );
        }
        for i in (0..dw.len()).step_by(5) {
            let fd = (loss(&x, &bump(&w, i, EPS)) - loss(&x, &bump(&w, i, -EPS))) / (2.0 * EPS);
            assert!(
                (fd - dw[i]).abs() < TOL_FD,
                "{c:?} dw[{i}]: fd {fd} vs {}",
                dw[i]
            );
        }
    }
}

#[test]
fn untracked_input_gets_no_gradient_but_weight_does() {
    let c = case(1, 3, 12, 12, 4, 3, 1, 1, 1, 1);
    let (x, w) = inputs(&c, 11, DType::F32);
    let wv = Var::from_tensor(&w).unwrap();
    let y = conv2d(&x, wv.as_tensor(), c.params()).unwrap();
    let grads = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
    assert!(grads.get(&x).is_none());
    let dw = flat(grads.get(wv.as_tensor()).unwrap());
    let r = flat(&(candle_conv(&x, &w, &c) * 2.0).unwrap());
    let (_, want) = c.reference_grads(&flat(&x), &flat(&w), &r);
    assert!(max_rel_err(&dw, &want) < TOL_F32);
}

#[test]
fn gradient_accumulates_with_other_consumers() {
    // d/dx [sum(conv(x)·r) + sum(x)] = dconv + 1: the conv gradient must add, not overwrite.
    let c = case(1, 2, 6, 6, 3, 3, 1, 1, 1, 1);
    let (x, w) = inputs(&c, 12, DType::F64);
    let r = Pcg32::new(13).tensor(&[1, 3, 6, 6], DType::F64).unwrap();
    let xv = Var::from_tensor(&x).unwrap();
    let y = conv2d(xv.as_tensor(), &w, c.params()).unwrap();
    let loss = ((y * &r).unwrap().sum_all().unwrap() + xv.as_tensor().sum_all().unwrap()).unwrap();
    let dx = flat(loss.backward().unwrap().get(xv.as_tensor()).unwrap());
    let (want, _) = c.reference_grads(&flat(&x), &flat(&w), &flat(&r));
    let want: Vec<f64> = want.iter().map(|v| v + 1.0).collect();
    assert!(max_rel_err(&dx, &want) < TOL_F64);
}

#[test]
fn bad_shapes_are_errors() {
    let mut rng = Pcg32::new(14);
    let x = rng.tensor(&[1, 4, 8, 8], DType::F32).unwrap();
    let p = ConvParams::new();
    assert!(conv2d(&x, &rng.tensor(&[6, 3, 3, 3], DType::F32).unwrap(), p).is_err());
    assert!(conv2d(&x, &rng.tensor(&[6, 4, 9, 9], DType::F32).unwrap(), p).is_err());
    assert!(conv2d(&x, &rng.tensor(&[6, 4, 3], DType::F32).unwrap(), p).is_err());
    let w = rng.tensor(&[6, 4, 3, 3], DType::F32).unwrap();
    assert!(conv2d(&x, &w, p.with_stride_px(0)).is_err());
    assert!(conv2d(&x, &w, p.with_groups(3)).is_err());
    assert!(conv2d(&x, &w.to_dtype(DType::F64).unwrap(), p).is_err());
}

#[test]
fn f16_falls_back_to_candle() {
    let c = case(1, 3, 8, 8, 4, 3, 1, 1, 1, 1);
    let (x, w) = inputs(&c, 15, DType::F16);
    let y = conv2d(&x, &w, c.params()).unwrap();
    assert_eq!(y.dtype(), DType::F16);
    let want = c.reference(&flat(&x), &flat(&w));
    assert!(max_rel_err(&flat(&y), &want) < 1e-2);
}

#[test]
fn layer_loads_the_same_weights_as_candle_nn() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let cfg = candle_nn::Conv2dConfig {
        padding: 1,
        stride: 2,
        ..Default::default()
    };
    let ours = Conv2dLayer::load(vb.pp("c1"), 3, 8, 3, cfg.into()).unwrap();
    // Built second from the same VarMap: it finds and reuses c1.weight and c1.bias.
    let theirs = candle_nn::conv2d(3, 8, 3, cfg, vb.pp("c1")).unwrap();
    let names: Vec<String> = {
        let mut v: Vec<String> = vm.data().lock().unwrap().keys().cloned().collect();
        v.sort();
        v
    };
    assert_eq!(names, ["c1.bias", "c1.weight"]);
    let x = Pcg32::new(16).tensor(&[2, 3, 15, 16], DType::F32).unwrap();
    let err = max_rel_err(
        &flat(&ours.forward(&x).unwrap()),
        &flat(&theirs.forward(&x).unwrap()),
    );
    assert!(err < TOL_F32, "{err:e}");
    let from: Conv2dLayer = theirs.into();
    assert_eq!(from.params(), ours.params());
    assert!(Conv2dLayer::new(
        ours.weight().clone(),
        Some(Tensor::zeros(7, DType::F32, &Device::Cpu).unwrap()),
        ours.params()
    )
    .is_err());
    assert!(
        Conv2dLayer::load_no_bias(vb.pp("c2"), 3, 8, 3, ConvParams::new().with_groups(2)).is_err()
    );
}
