//! The pipeline end to end on the tiny fixture weights (random nets): it
//! runs, is deterministic, respects the options, and rejects bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use bb8_candle::bb8_core::{Box2, Intrinsics};
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};

fn bb8() -> Bb8 {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../weights_format/fixtures/valid.safetensors");
    Bb8::from_file(&p).unwrap()
}

fn image() -> Vec<u8> {
    (0..640 * 480 * 3u64)
        .map(|i| ((i * 7919) % 251) as u8)
        .collect()
}

fn k() -> Intrinsics {
    Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap()
}

#[test]
fn known_box_gives_a_deterministic_estimate_or_none() {
    let net = bb8();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let mut boxes = BTreeMap::new();
    boxes.insert(
        7,
        Box2 {
            u_min: 300.0,
            v_min: 200.0,
            u_max: 360.0,
            v_max: 270.0,
        },
    );
    let opts = EstimateOptions {
        objects: None,
        known_boxes: Some(boxes),
    };
    let a = net.estimate(&img, &k(), &opts).unwrap();
    let b = net.estimate(&img, &k(), &opts).unwrap();
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.pose, y.pose);
        assert!(x.pose.is_finite());
        assert_eq!(x.obj_id, 7);
        // A symmetric object with a classifier gets a range.
        assert!(x.range.is_some());
    }
}

#[test]
fn segmentation_path_runs() {
    let net = bb8();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let est = net
        .estimate(&img, &k(), &EstimateOptions::default())
        .unwrap();
    for e in &est {
        assert!(e.pose.is_finite() && (0.0..=1.0).contains(&e.score));
        assert!(e.timings.total_s() > 0.0);
    }
}

#[test]
fn bad_input_is_an_error() {
    let net = bb8();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let bad_k = Intrinsics {
        fx: -1.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
    };
    assert!(net
        .estimate(&img, &bad_k, &EstimateOptions::default())
        .is_err());
    let opts = EstimateOptions {
        objects: Some(vec![99]),
        known_boxes: None,
    };
    let err = net.estimate(&img, &k(), &opts).unwrap_err();
    assert!(err.to_string().contains("99"), "{err}");
    assert!(ImageRgb8::new(&rgb[..100], 640, 480).is_err());
}
