//! `max_pool2x2` and `upsample_nearest2x`: forward against candle, gradients by finite
//! differences in f64, with the input also feeding another op (the case candle gets wrong).

// Tests may unwrap (house rules); clippy's test exemption does not reach helper functions.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use bb8_candle::ops::{max_pool2x2, upsample_nearest2x};
use candle_core::{DType, Device, Tensor, Var};
use common::{flat, max_rel_err, Pcg32};

const EPS: f64 = 1e-6;
const TOL_FD: f64 = 1e-7;

/// Checks d/dx [sum(op(x) · r) + sum(x · s)] against central differences at every entry.
fn check_fd(op: fn(&Tensor) -> candle_core::Result<Tensor>, dims: &[usize], seed: u64) {
    let mut rng = Pcg32::new(seed);
    let x = rng.tensor(dims, DType::F64).unwrap();
    let y_dims = op(&x).unwrap().dims().to_vec();
    let r = rng.tensor(&y_dims, DType::F64).unwrap();
    let s = rng.tensor(dims, DType::F64).unwrap();
    let loss = |x: &Tensor| {
        let a = (op(x).unwrap() * &r).unwrap().sum_all().unwrap();
        let b = (x * &s).unwrap().sum_all().unwrap();
        (a + b).unwrap()
    };
    let xv = Var::from_tensor(&x).unwrap();
    let dx = flat(
        loss(xv.as_tensor())
            .backward()
            .unwrap()
            .get(xv.as_tensor())
            .unwrap(),
    );
    let xs = flat(&x);
    for i in 0..xs.len() {
        let at = |d: f64| {
            let mut v = xs.clone();
            v[i] += d;
            let t = Tensor::from_vec(v, dims, &Device::Cpu).unwrap();
            loss(&t).to_scalar::<f64>().unwrap()
        };
        let fd = (at(EPS) - at(-EPS)) / (2.0 * EPS);
        assert!(
            (fd - dx[i]).abs() < TOL_FD,
            "{dims:?} dx[{i}]: fd {fd} vs {}",
            dx[i]
        );
    }
}

#[test]
fn max_pool_matches_candle_forward() {
    for (i, dims) in [[1, 3, 8, 8], [2, 4, 7, 9], [1, 1, 2, 2], [3, 2, 5, 3]]
        .iter()
        .enumerate()
    {
        let x = Pcg32::new(i as u64).tensor(dims, DType::F32).unwrap();
        let ours = max_pool2x2(&x).unwrap();
        let theirs = x.max_pool2d(2).unwrap();
        assert_eq!(ours.dims(), theirs.dims());
        assert_eq!(flat(&ours), flat(&theirs), "{dims:?}");
    }
    // A non-contiguous input.
    let x = Pcg32::new(9)
        .tensor(&[2, 3, 6, 10], DType::F32)
        .unwrap()
        .transpose(2, 3)
        .unwrap();
    assert_eq!(
        flat(&max_pool2x2(&x).unwrap()),
        flat(&x.contiguous().unwrap().max_pool2d(2).unwrap())
    );
}

#[test]
fn max_pool_gradient_matches_finite_differences() {
    check_fd(max_pool2x2, &[2, 2, 6, 4], 20);
    check_fd(max_pool2x2, &[1, 3, 5, 7], 21);
}

#[test]
fn max_pool_gradient_goes_to_one_tied_element() {
    // x = [[1, 2], [3, 4]] gives dx = [0, 0, 0, 1] (candle's max_pool2d gives 0.25).
    let x =
        Var::from_tensor(&Tensor::new(&[[[[1f32, 2.], [3., 4.]]]], &Device::Cpu).unwrap()).unwrap();
    let g = max_pool2x2(x.as_tensor())
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    assert_eq!(flat(g.get(x.as_tensor()).unwrap()), [0.0, 0.0, 0.0, 1.0]);
    // An all-zero window (a dead ReLU) passes the gradient once, to its first element.
    let z =
        Var::from_tensor(&Tensor::zeros((1, 1, 2, 4), DType::F32, &Device::Cpu).unwrap()).unwrap();
    let g = max_pool2x2(z.as_tensor())
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    assert_eq!(
        flat(g.get(z.as_tensor()).unwrap()),
        [1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    );
}

#[test]
fn max_pool_propagates_nan() {
    let x = Tensor::new(&[[[[1f32, f32::NAN], [3., 4.]]]], &Device::Cpu).unwrap();
    assert!(flat(&max_pool2x2(&x).unwrap())[0].is_nan());
}

#[test]
fn max_pool_rejects_bad_shapes() {
    let x = Tensor::zeros((2, 4, 4), DType::F32, &Device::Cpu).unwrap();
    assert!(max_pool2x2(&x).is_err());
    let x = Tensor::zeros((1, 2, 5, 1), DType::F32, &Device::Cpu).unwrap();
    assert!(max_pool2x2(&x).is_err());
}

#[test]
fn upsample_matches_candle_forward() {
    let x = Pcg32::new(30).tensor(&[2, 3, 5, 4], DType::F32).unwrap();
    let ours = upsample_nearest2x(&x).unwrap();
    assert_eq!(flat(&ours), flat(&x.upsample_nearest2d(10, 8).unwrap()));
    let xt = x.transpose(2, 3).unwrap();
    let want = xt.contiguous().unwrap().upsample_nearest2d(8, 10).unwrap();
    assert!(max_rel_err(&flat(&upsample_nearest2x(&xt).unwrap()), &flat(&want)) == 0.0);
}

#[test]
fn upsample_gradient_accumulates() {
    // up(x).sum() + x.sum() has gradient 5 everywhere (candle's upsample_nearest2d can give 4).
    let x = Var::from_tensor(&Pcg32::new(31).tensor(&[1, 2, 3, 3], DType::F32).unwrap()).unwrap();
    let loss = (upsample_nearest2x(x.as_tensor())
        .unwrap()
        .sum_all()
        .unwrap()
        + x.as_tensor().sum_all().unwrap())
    .unwrap();
    let g = flat(loss.backward().unwrap().get(x.as_tensor()).unwrap());
    assert!(g.iter().all(|&v| v == 5.0), "{g:?}");
    check_fd(upsample_nearest2x, &[2, 2, 3, 4], 32);
}
