//! Accuracy table of bb8-core's EPnP against OpenCV on `testdata/pnp/problems.csv`:
//! median rotation error [deg] per set and noise level, for our EPnP with and
//! without refinement and for OpenCV's EPNP, SQPNP and ITERATIVE, plus failure
//! counts.
//!
//! ```bash
//! cargo run --release -p bb8-core --example pnp_table
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/support/pnp_problems.rs"]
mod pnp_problems;

use std::path::Path;

use bb8_core::epnp::{epnp, EpnpConfig};
use pnp_problems::{k_linemod, load, median, Problem, OPENCV_METHODS, PROBLEMS_CSV, SIGMAS_PX};

/// Median of the finite errors and the count of failures (`None`).
fn summary(errs: &[Option<f64>]) -> (Option<f64>, usize) {
    let mut ok: Vec<f64> = errs.iter().flatten().copied().collect();
    let fails = errs.len() - ok.len();
    ((!ok.is_empty()).then(|| median(&mut ok)), fails)
}

fn cell(s: (Option<f64>, usize)) -> String {
    let m = match s.0 {
        None => "-".to_string(),
        Some(v) if v < 1e-3 => format!("{v:.1e}"),
        Some(v) => format!("{v:.3}"),
    };
    if s.1 > 0 {
        format!("{m} ({} fail)", s.1)
    } else {
        m
    }
}

fn table(title: &str, problems: &[Problem], groups: &[String], key: impl Fn(&Problem) -> &str) {
    let k = k_linemod();
    let refined = EpnpConfig::default();
    let closed = EpnpConfig::default().refine(false);
    println!("\n### {title}\n");
    println!("median rotation error [deg] (failures in brackets)\n");
    println!("| set | sigma px | n | ours (EPnP+LM) | ours closed form | OpenCV EPNP | OpenCV SQPNP | OpenCV ITERATIVE | ours / SQPNP |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for g in groups {
        for &sigma in &SIGMAS_PX {
            let rows: Vec<&Problem> = problems
                .iter()
                .filter(|p| key(p) == g && p.sigma_px == sigma)
                .collect();
            if rows.is_empty() {
                continue;
            }
            let ours = |cfg: &EpnpConfig| -> Vec<Option<f64>> {
                rows.iter()
                    .map(|p| {
                        epnp(&p.p_obj, &p.uv, &k, cfg)
                            .ok()
                            .map(|s| p.rot_err_deg(&s.pose))
                    })
                    .collect()
            };
            let cv = |m: usize| -> Vec<Option<f64>> {
                rows.iter()
                    .map(|p| p.opencv[m].map(|q| p.rot_err_deg(&q)))
                    .collect()
            };
            let (o, c) = (summary(&ours(&refined)), summary(&ours(&closed)));
            let cvs: Vec<_> = (0..OPENCV_METHODS.len()).map(|m| summary(&cv(m))).collect();
            let ratio = match (o.0, cvs[1].0) {
                (Some(a), Some(b)) if sigma > 0.0 => format!("{:.3}", a / b),
                _ => "-".to_string(),
            };
            println!(
                "| {g} | {sigma} | {} | {} | {} | {} | {} | {} | {ratio} |",
                rows.len(),
                cell(o),
                cell(c),
                cell(cvs[0]),
                cell(cvs[1]),
                cell(cvs[2])
            );
        }
    }
}

fn main() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(PROBLEMS_CSV);
    let problems = load(&path);
    println!("{} problems from {PROBLEMS_CSV}", problems.len());
    let mut groups: Vec<String> = Vec::new();
    for p in &problems {
        if !groups.iter().any(|g| g == p.group()) {
            groups.push(p.group().to_string());
        }
    }
    table(
        "By set (the 8 bboxN pooled as bbox)",
        &problems,
        &groups,
        |p| p.group(),
    );
    let mut bbox_sets: Vec<String> = Vec::new();
    for p in problems.iter().filter(|p| p.group() == "bbox") {
        if !bbox_sets.contains(&p.set) {
            bbox_sets.push(p.set.clone());
        }
    }
    table("Per bbox object", &problems, &bbox_sets, |p| &p.set);
    // Worst zero-noise error of ours, every set.
    let k = k_linemod();
    let worst = problems
        .iter()
        .filter(|p| p.sigma_px == 0.0)
        .map(|p| {
            epnp(&p.p_obj, &p.uv, &k, &EpnpConfig::default())
                .map(|s| p.rot_err_deg(&s.pose))
                .unwrap_or(f64::INFINITY)
        })
        .fold(0.0f64, f64::max);
    println!("\nworst rotation error of ours at sigma 0, all sets: {worst:.2e} deg");
}
