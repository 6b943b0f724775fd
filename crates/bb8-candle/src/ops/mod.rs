//! Fast, gradient-correct CPU tensor ops for small CNNs at batch 1, on top of candle.
//!
//! - [`conv2d`] / [`Conv2dLayer`]: im2col + GEMM convolution with a GEMM backward
//!   (candle 0.11.1's input gradient is a direct loop); f32 layers with a short reduction
//!   and at most 64 output channels (the nets' first layers and most of their trunks) run a
//!   direct SIMD forward instead (`direct.rs`).
//! - [`conv2d_bias_act`]: the same with the bias add and ReLU fused into the op, forward and
//!   backward (what [`Conv2dLayer::forward_act`] runs).
//! - [`batch_norm_relu_train`] / [`BatchNormRelu`]: training-time batch norm and ReLU as one
//!   op, forward and backward (candle_nn's batch norm is about ten full passes each way).
//! - [`adamw_update`]: one AdamW step of a variable in place, bit for bit the tensor-op formula.
//! - [`max_pool2x2`], [`upsample_nearest2x`]: replacements for candle ops whose gradients are
//!   wrong (shared/notes/candle-cpu.md §1.2).

mod adamw;
mod batch_norm;
mod batch_norm_layer;
mod conv;
mod conv_layer;
mod direct;
mod epilogue;
mod fused;
mod geom;
mod im2col;
mod params;
mod pool;
mod scratch;
mod strided;

pub use adamw::{adamw_update, AdamWUpdate};
pub use batch_norm::{batch_norm_relu_train, channel_stats, ChannelStats};
pub use batch_norm_layer::{BatchNormRelu, BATCH_NORM_MOMENTUM};
pub use conv::conv2d;
pub use conv_layer::Conv2dLayer;
pub use epilogue::Activation;
pub use fused::conv2d_bias_act;
pub use params::ConvParams;
pub use pool::{max_pool2x2, upsample_nearest2x};
