//! # bb8-candle
//!
//! Tensors, nets and weights for bb8 on [candle](https://github.com/huggingface/candle).
#![warn(missing_docs)]

pub mod error;
pub mod json;
pub mod mesh;
pub mod nets;
pub mod ops;
pub mod pipeline;
pub mod preprocess;
pub mod refine;
pub mod weights;

pub use error::{Error, Result};
pub use pipeline::{Bb8, Estimate, EstimateOptions, StageTimings};
pub use preprocess::ImageRgb8;
pub use refine::{RefineKind, Refined};

/// Re-export of the geometry crate.
pub use bb8_core;
