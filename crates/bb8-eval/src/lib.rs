//! # bb8-eval
//!
//! The BOP19 evaluation of 6D pose estimates (Hodaň et al., "BOP: Benchmark
//! for 6D Object Pose Estimation", ECCV 2018; BOP Challenge 2019 rules),
//! reproducing `thodan/bop_toolkit`'s numbers on a BOP dataset folder and a
//! BOP19 results CSV:
//!
//! - AR_MSSD and AR_MSPD (average recall over 10 thresholds each);
//! - ADD(-S) at 0.1 × diameter (ADI for symmetric objects), 2D projection at
//!   5 px and 15 px, 5cm5°;
//! - pooled recalls (TP / targets) and means over objects, per-object and
//!   per-threshold recalls, TP counts, and the mean time per image.
//!
//! ```no_run
//! # fn main() -> Result<(), bb8_eval::EvalError> {
//! let report = bb8_eval::evaluate_files(
//!     "testdata/lmo",
//!     "testdata/bop-golden/megapose_lmo-dev.csv",
//!     &bb8_eval::EvalConfig::default(),
//! )?;
//! println!("AR_MSSD {}", report.metric("AR_MSSD").map_or(0.0, |m| m.value()));
//! println!("{}", report.to_json());
//! # Ok(())
//! # }
//! ```
//!
//! The pose errors come from [`bb8_core::metrics`]; the files are read by
//! [`bb8_data`]. `tests/golden_lmo.rs` checks every number of
//! `testdata/bop-golden/expected.json` (computed by the toolkit itself).
//!
//! # Known limitations
//! - VSD (the third BOP19 metric) needs depth images and a renderer; it is
//!   not implemented.
//! - ADI is an O(n²) search over the `models_eval` vertices (≈ 60 M distance
//!   evaluations per estimate for 8 k vertices): build with optimisation.
//! - A vertex behind the camera makes the MSPD and 2D-projection errors
//!   infinite (the toolkit computes an arbitrary number).
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod config;
pub mod error;
mod matching;
pub mod pose_errors;
pub mod report;
pub mod scorer;
pub mod symmetry;

pub use config::EvalConfig;
pub use error::{EvalError, Result};
pub use report::{Curve, MetricScores, Report, ADD_CURVE_KEY, PROJ_CURVE_KEY};
pub use scorer::{evaluate, evaluate_files};
pub use symmetry::symmetry_transforms;
