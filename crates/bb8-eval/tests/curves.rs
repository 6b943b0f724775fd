//! Recall curves (`EvalConfig::curve_*`): at the thresholds of the fixed
//! metrics they give exactly those metrics' recalls, pooled and per object,
//! and they never decrease with the threshold.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use bb8_eval::{evaluate_files, EvalConfig, ADD_CURVE_KEY, PROJ_CURVE_KEY};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn curves_agree_with_the_metrics_and_are_monotonic() {
    let config = EvalConfig {
        curve_proj_thresholds_px: vec![0.0, 2.5, 5.0, 10.0, 15.0, 50.0],
        curve_add_thresholds_diameter_fraction: vec![0.05, 0.1, 0.3],
        ..EvalConfig::default()
    };
    let report = evaluate_files(
        repo().join("testdata/lmo"),
        repo().join("testdata/bop-golden/megapose_lmo-dev.csv"),
        &config,
    )
    .unwrap();
    let proj = report.curve(PROJ_CURVE_KEY).unwrap();
    let add = report.curve(ADD_CURVE_KEY).unwrap();
    assert_eq!(proj.thresholds, config.curve_proj_thresholds_px);
    let checks = [
        (proj, 2, "2D-proj@5px"),
        (proj, 4, "2D-proj@15px"),
        (add, 1, "ADD(-S)@0.1d"),
    ];
    for (curve, i, key) in checks {
        let m = report.metric(key).unwrap();
        assert_eq!(curve.scores.recalls[i], m.recalls[0], "{key}");
        assert_eq!(curve.scores.tp_counts[i], m.tp_counts[0], "{key}");
        for (obj, r) in &curve.scores.obj_recalls {
            assert_eq!(r[i], m.obj_recalls[obj][0], "{key} object {obj}");
        }
    }
    for curve in [proj, add] {
        assert!(curve.scores.recalls.windows(2).all(|w| w[0] <= w[1]));
        for r in curve.scores.obj_recalls.values() {
            assert!(r.windows(2).all(|w| w[0] <= w[1]));
        }
    }
    // A threshold of 0 px accepts nothing (errors must be below it); 50 px
    // accepts more than 15 px on this submission.
    assert_eq!(proj.scores.tp_counts[0], 0);
    assert!(proj.scores.tp_counts[5] > proj.scores.tp_counts[4]);
    // Without curve thresholds there is no curve, and the JSON is unchanged.
    let plain = evaluate_files(
        repo().join("testdata/lmo"),
        repo().join("testdata/bop-golden/megapose_lmo-dev.csv"),
        &EvalConfig::default(),
    )
    .unwrap();
    assert!(plain.curves.is_empty());
    assert_eq!(plain.to_json(), report.to_json());
}
