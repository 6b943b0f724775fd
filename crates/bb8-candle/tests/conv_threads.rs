//! The serial and rayon paths of `ops::conv2d` (`RAYON_NUM_THREADS` = 1 and 2) against the naive
//! reference. One test per binary, so setting the variable cannot race another test.

// Tests may unwrap (house rules); clippy's test exemption does not reach helper functions.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use bb8_candle::ops::conv2d;
use candle_core::{DType, Var};
use common::{case, flat, max_rel_err, Pcg32};

#[test]
fn serial_and_threaded_paths_match_reference() {
    let mut direct = None;
    for threads in [1, 2] {
        // candle reads the variable at each call; rayon sizes its pool on first use (from 1).
        std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
        assert_eq!(candle_core::utils::get_num_threads(), threads);
        check_cases();
        check_direct(threads, &mut direct);
    }
}

/// The f32 direct path (few input channels) in row bands: the reference to f32 rounding,
/// and the same bits with any thread count (each output sums the same taps in one order).
fn check_direct(threads: usize, first: &mut Option<Vec<f64>>) {
    let c = case(2, 3, 140, 77, 11, 3, 1, 2, 1, 1);
    let mut rng = Pcg32::new(77);
    let x = rng.tensor(&c.x_dims(), DType::F32).unwrap();
    let w = rng.tensor(&c.w_dims(), DType::F32).unwrap();
    let y = flat(&conv2d(&x, &w, c.params()).unwrap());
    let err = max_rel_err(&y, &c.reference(&flat(&x), &flat(&w)));
    assert!(err < 1e-4, "{threads} threads: {err:e}");
    match first {
        Some(y1) => assert_eq!(&y, y1, "{threads} threads"),
        None => *first = Some(y),
    }
}

fn check_cases() {
    let cases = [
        case(1, 16, 150, 100, 8, 3, 1, 1, 1, 1), // row bands of one image
        case(3, 16, 70, 99, 4, 3, 2, 2, 1, 2),   // row bands of several images, groups
        case(200, 8, 8, 8, 4, 3, 1, 1, 1, 1),    // multi-image chunks
        case(33, 4, 20, 20, 6, 5, 2, 1, 2, 1),   // one image per chunk, dilation
    ];
    for (i, c) in cases.iter().enumerate() {
        let mut rng = Pcg32::new(500 + i as u64);
        let x = rng.tensor(&c.x_dims(), DType::F64).unwrap();
        let w = rng.tensor(&c.w_dims(), DType::F64).unwrap();
        let (ho, wo) = c.out_hw();
        let r = rng.tensor(&[c.n, c.o, ho, wo], DType::F64).unwrap();
        let (xv, wv) = (Var::from_tensor(&x).unwrap(), Var::from_tensor(&w).unwrap());
        let y = conv2d(xv.as_tensor(), wv.as_tensor(), c.params()).unwrap();
        let (xs, ws) = (flat(&x), flat(&w));
        assert!(
            max_rel_err(&flat(&y), &c.reference(&xs, &ws)) < 1e-10,
            "{c:?} forward"
        );
        let grads = (y * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let (want_dx, want_dw) = c.reference_grads(&xs, &ws, &flat(&r));
        let ex = max_rel_err(&flat(grads.get(xv.as_tensor()).unwrap()), &want_dx);
        let ew = max_rel_err(&flat(grads.get(wv.as_tensor()).unwrap()), &want_dw);
        assert!(ex < 1e-10 && ew < 1e-10, "{c:?}: dx {ex:e}, dw {ew:e}");
    }
}
