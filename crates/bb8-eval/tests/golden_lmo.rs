//! Golden test: the scorer reproduces `bop_toolkit`'s numbers on the LM-O DEV
//! split (20 images of scene 2, 144 targets).
//!
//! `testdata/bop-golden/expected.json` was computed by the toolkit's own
//! scripts (thodan/bop_toolkit @cea62d6: `eval_calc_errors.py` +
//! `eval_calc_scores.py` with `n_top=-1`, `visib_gt_min=-1`,
//! `max_sym_disc_step=0.01`, `models_eval`; see
//! `testdata/bop-golden/README.md`). The file is parsed generically and
//! every leaf is compared with the report's JSON at the same place — numbers
//! within 1e-9, strings and arrays exactly — except the keys in [`SKIPPED`],
//! each with its reason.
//!
//! The test runs the O(n²) ADI search over ~8 k vertices for the symmetric
//! objects; the workspace's test profile builds with opt-level 2.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use bb8_eval::{evaluate_files, EvalConfig};
use serde_json::Value;

/// Absolute tolerance on every number.
const TOL: f64 = 1e-9;

/// Top-level keys of `expected.json` that are not compared, and why.
const SKIPPED: &[(&str, &str)] = &[
    ("about", "provenance text"),
    ("toolkit", "provenance text"),
    ("dataset", "provenance text (a path outside the repository)"),
    ("targets", "provenance text"),
    (
        "full_200_image_check",
        "needs all 200 LM-O test images; the repository has the 20 DEV images only",
    ),
    ("gt_as_estimates", "compared by gt_as_estimates_score_one"),
];

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn expected() -> Value {
    let p = repo().join("testdata/bop-golden/expected.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn report_json(csv: &str) -> Value {
    let report = evaluate_files(
        repo().join("testdata/lmo"),
        repo().join("testdata/bop-golden").join(csv),
        &EvalConfig::default(),
    )
    .unwrap();
    report.to_json()
}

/// Compares `expected` with `actual` recursively; returns the number of
/// leaves compared and appends every mismatch to `failures`.
fn compare(
    expected: &Value,
    actual: Option<&Value>,
    path: &str,
    skip: &[(&str, &str)],
    failures: &mut Vec<String>,
) -> usize {
    let Some(actual) = actual else {
        failures.push(format!("{path}: missing from the report"));
        return 0;
    };
    match (expected, actual) {
        (Value::Object(e), Value::Object(a)) => {
            let mut n = 0;
            for (k, v) in e {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                if skip.iter().any(|(s, _)| *s == p) {
                    continue;
                }
                n += compare(v, a.get(k), &p, skip, failures);
            }
            n
        }
        (Value::Array(e), Value::Array(a)) => {
            if e.len() != a.len() {
                failures.push(format!(
                    "{path}: {} elements, expected {}",
                    a.len(),
                    e.len()
                ));
                return 0;
            }
            e.iter()
                .zip(a)
                .enumerate()
                .map(|(i, (ev, av))| compare(ev, Some(av), &format!("{path}[{i}]"), skip, failures))
                .sum()
        }
        (Value::Number(e), Value::Number(a)) => {
            let (e, a) = (e.as_f64().unwrap(), a.as_f64().unwrap());
            if (e - a).abs() > TOL {
                failures.push(format!("{path}: {a}, expected {e} (diff {:e})", a - e));
            }
            1
        }
        (e, a) => {
            if e != a {
                failures.push(format!("{path}: {a}, expected {e}"));
            }
            1
        }
    }
}

fn check(expected: &Value, actual: &Value, skip: &[(&str, &str)]) -> usize {
    let mut failures = Vec::new();
    let n = compare(expected, Some(actual), "", skip, &mut failures);
    assert!(
        failures.is_empty(),
        "{} of {n} values differ from bop_toolkit:\n{}",
        failures.len(),
        failures.join("\n")
    );
    n
}

#[test]
fn megapose_matches_bop_toolkit() {
    let expected = expected();
    let actual = report_json("megapose_lmo-dev.csv");
    let n = check(&expected, &actual, SKIPPED);
    println!("megapose: all {n} values of expected.json within {TOL:e}");
    // Every leaf outside SKIPPED (180 in the file) was compared.
    assert_eq!(n, 180);
    // The headline numbers, spelled out (README of bop-golden).
    let o = &actual["overall"];
    assert!((o["AR_MSSD"].as_f64().unwrap() - 0.46527777777777785).abs() < TOL);
    assert!((o["AR_MSPD"].as_f64().unwrap() - 0.5666666666666667).abs() < TOL);
}

#[test]
fn gt_as_estimates_score_one() {
    let expected = expected();
    let section = &expected["gt_as_estimates"];
    assert!(section.is_object());
    let actual = report_json("gt-as-estimates_lmo-dev.csv");
    let n = check(section, &actual, &[]);
    println!("gt-as-estimates: all {n} values within {TOL:e}");
    assert_eq!(n, 125);
}

#[test]
fn skipped_keys_exist() {
    // A renamed key must not silently escape the comparison.
    let expected = expected();
    for (k, why) in SKIPPED {
        assert!(
            expected.get(k).is_some(),
            "{k} ({why}) is not in expected.json"
        );
    }
}
