//! `ops::adamw_update` in place against the same AdamW formula as candle tensor ops: bit for
//! bit over several steps, in f32 and f64, and on non-contiguous operands (the fallback).

// Tests may unwrap (house rules); clippy's test exemption does not reach helper functions.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use bb8_candle::ops::{adamw_update, AdamWUpdate};
use candle_core::{DType, Tensor, Var};
use common::{flat, Pcg32};

fn params(step: u64) -> AdamWUpdate {
    AdamWUpdate {
        lr: 3e-3,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.01,
        step,
    }
}

/// The update written as candle tensor ops, as `bb8-train`'s AdamW did.
fn reference(p: &Tensor, m: &Tensor, v: &Tensor, g: &Tensor, u: &AdamWUpdate) -> [Tensor; 3] {
    let t = u.step as i32;
    let (bc1, bc2) = (1.0 - u.beta1.powi(t), 1.0 - u.beta2.powi(t));
    let m = ((m * u.beta1).unwrap() + (g * (1.0 - u.beta1)).unwrap()).unwrap();
    let v = ((v * u.beta2).unwrap() + (g.sqr().unwrap() * (1.0 - u.beta2)).unwrap()).unwrap();
    let m_hat = (&m / bc1).unwrap();
    let v_hat = (&v / bc2).unwrap();
    let update = (m_hat / (v_hat.sqrt().unwrap() + u.eps).unwrap()).unwrap();
    let decayed = (p * (1.0 - u.lr * u.weight_decay)).unwrap();
    let p = (decayed - (update * u.lr).unwrap()).unwrap();
    [p, m, v]
}

#[test]
fn in_place_update_is_bitwise_the_tensor_formula() {
    for dtype in [DType::F32, DType::F64] {
        let mut rng = Pcg32::new(3);
        let dims = [37, 5];
        let p0 = rng.tensor(&dims, dtype).unwrap();
        let var = Var::from_tensor(&p0).unwrap();
        let (mut m, mut v) = (p0.zeros_like().unwrap(), p0.zeros_like().unwrap());
        let mut want = [p0.clone(), m.clone(), v.clone()];
        for step in 1..=5 {
            let g = rng.tensor(&dims, dtype).unwrap();
            let u = params(step);
            want = reference(&want[0], &want[1], &want[2], &g, &u);
            adamw_update(&var, &mut m, &mut v, &g, &u).unwrap();
            for (got, w) in [var.as_tensor(), &m, &v].iter().zip(&want) {
                assert_eq!(flat(got), flat(w), "{dtype:?} step {step}");
            }
        }
        assert_ne!(flat(var.as_tensor()), flat(&p0));
    }
}

#[test]
fn non_contiguous_gradient_takes_the_tensor_path() {
    let mut rng = Pcg32::new(4);
    let p0 = rng.tensor(&[6, 4], DType::F32).unwrap();
    let var = Var::from_tensor(&p0).unwrap();
    let (mut m, mut v) = (p0.zeros_like().unwrap(), p0.zeros_like().unwrap());
    let g = rng.tensor(&[4, 6], DType::F32).unwrap().t().unwrap();
    assert!(!g.is_contiguous());
    let u = params(1);
    let want = reference(&p0, &m, &v, &g, &u);
    adamw_update(&var, &mut m, &mut v, &g, &u).unwrap();
    assert_eq!(flat(var.as_tensor()), flat(&want[0]));
    assert_eq!(flat(&v), flat(&want[2]));
}

#[test]
fn mismatched_shapes_are_an_error() {
    let mut rng = Pcg32::new(5);
    let var = Var::from_tensor(&rng.tensor(&[3, 3], DType::F32).unwrap()).unwrap();
    let (mut m, mut v) = (var.zeros_like().unwrap(), var.zeros_like().unwrap());
    let g = rng.tensor(&[9], DType::F32).unwrap();
    assert!(adamw_update(&var, &mut m, &mut v, &g, &params(1)).is_err());
}
