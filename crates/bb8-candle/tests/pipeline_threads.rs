//! The pipeline with `RAYON_NUM_THREADS` = 1 and 2 (objects on rayon's pool)
//! gives the same estimates, in the same order. One test per binary, so
//! setting the variable cannot race another test.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use bb8_candle::bb8_core::{Box2, Intrinsics};
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};

#[test]
fn one_and_two_threads_give_the_same_estimates() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/weights.safetensors");
    let net = Bb8::from_file(&p).unwrap();
    let rgb: Vec<u8> = (0..640 * 480 * 3u64)
        .map(|i| ((i * 7919) % 251) as u8)
        .collect();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap();
    let b = |u: f64, v: f64| Box2 {
        u_min: u,
        v_min: v,
        u_max: u + 70.0,
        v_max: v + 50.0,
    };
    let boxes: BTreeMap<u32, Box2> = [(1, b(200.0, 150.0)), (10, b(380.0, 260.0))].into();
    let runs: Vec<_> = [1, 2]
        .iter()
        .map(|threads| {
            std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
            assert_eq!(candle_core::utils::get_num_threads(), *threads);
            let seg = net.estimate(&img, &k, &EstimateOptions::default()).unwrap();
            let known = EstimateOptions {
                known_boxes: Some(boxes.clone()),
                ..Default::default()
            };
            (seg, net.estimate(&img, &k, &known).unwrap())
        })
        .collect();
    for (a, b) in [(&runs[0].0, &runs[1].0), (&runs[0].1, &runs[1].1)] {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert_eq!((x.obj_id, x.range, x.box_px), (y.obj_id, y.range, y.box_px));
            for (p, q) in x.corners_px.iter().zip(&y.corners_px) {
                assert!((p - q).norm() < 1e-3, "{p} vs {q}");
            }
        }
    }
    assert!(
        !runs[0].1.is_empty(),
        "no estimate: the test would check nothing"
    );
}
