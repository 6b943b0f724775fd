//! # bb8-candle
//!
//! Tensors, nets and weights for bb8 on [candle](https://github.com/huggingface/candle).
#![warn(missing_docs)]

pub mod ops;
