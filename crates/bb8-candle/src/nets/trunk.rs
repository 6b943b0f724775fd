//! A plain convolutional trunk: a list of conv → ReLU layers, with optional
//! 2×2 max pooling after a layer. Every BB8 net here is built from one.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::ops::{max_pool2x2, Activation, BatchNormRelu, Conv2dLayer, ConvParams};

/// One conv layer of a trunk (square kernel, zero padding that keeps the size
/// at stride 1: `padding = dilation · (k − 1) / 2`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConvSpec {
    /// Output channels.
    pub c_out: usize,
    /// Kernel side \[px\] (odd).
    pub k: usize,
    /// Stride \[px\].
    pub stride: usize,
    /// Dilation \[px\].
    pub dilation: usize,
    /// Whether a 2×2 max pool follows the ReLU.
    pub pool: bool,
}

impl ConvSpec {
    /// A 3×3 conv with the given stride.
    pub const fn c3(c_out: usize, stride: usize) -> Self {
        Self {
            c_out,
            k: 3,
            stride,
            dilation: 1,
            pool: false,
        }
    }

    /// A 3×3 conv with dilation.
    pub const fn c3_dilated(c_out: usize, dilation: usize) -> Self {
        Self {
            c_out,
            k: 3,
            stride: 1,
            dilation,
            pool: false,
        }
    }

    /// A 3×3 conv followed by a 2×2 max pool.
    pub const fn c3_pool(c_out: usize) -> Self {
        Self {
            c_out,
            k: 3,
            stride: 1,
            dilation: 1,
            pool: true,
        }
    }

    /// The layer's zero padding \[px\].
    pub const fn padding(&self) -> usize {
        self.dilation * (self.k - 1) / 2
    }

    /// Output size along one axis for an input of `s` px.
    pub const fn out_size(&self, s: usize) -> usize {
        let after_conv =
            (s + 2 * self.padding() - self.dilation * (self.k - 1) - 1) / self.stride + 1;
        if self.pool {
            after_conv / 2
        } else {
            after_conv
        }
    }

    /// Multiply-adds × 2 for an output of `out_h × out_w` (before pooling) and `c_in` inputs.
    pub const fn flops(&self, c_in: usize, out_h: usize, out_w: usize) -> u64 {
        2 * (out_h * out_w * self.c_out * c_in * self.k * self.k) as u64
    }
}

/// Checks a layer table: non-empty, positive sizes, odd kernels.
pub fn validate_specs(layers: &[ConvSpec]) -> std::result::Result<(), String> {
    if layers.is_empty() {
        return Err("a trunk needs at least one layer".into());
    }
    for (i, l) in layers.iter().enumerate() {
        if l.c_out == 0 || l.k == 0 || l.k % 2 == 0 || l.stride == 0 || l.dilation == 0 {
            return Err(format!(
                "layer {i}: channels, stride and dilation must be > 0 and the kernel odd"
            ));
        }
    }
    Ok(())
}

/// Output size (h, w) and channels of a trunk for an input of `h × w`.
pub fn trunk_out(layers: &[ConvSpec], c_in: usize, h: usize, w: usize) -> (usize, usize, usize) {
    layers.iter().fold((c_in, h, w), |(_, h, w), l| {
        (l.c_out, l.out_size(h), l.out_size(w))
    })
}

/// FLOPs (2 × multiply-adds) of a trunk for an input of `h × w`.
pub fn trunk_flops(layers: &[ConvSpec], c_in: usize, h: usize, w: usize) -> u64 {
    let mut total = 0;
    let (mut c, mut h, mut w) = (c_in, h, w);
    for l in layers {
        let oh = (h + 2 * l.padding() - l.dilation * (l.k - 1) - 1) / l.stride + 1;
        let ow = (w + 2 * l.padding() - l.dilation * (l.k - 1) - 1) / l.stride + 1;
        total += l.flops(c, oh, ow);
        (c, h, w) = (l.c_out, l.out_size(h), l.out_size(w));
    }
    total
}

/// Epsilon of the training-time batch norms (PyTorch's default).
pub const BATCH_NORM_EPS: f64 = 1e-5;

/// Conv → ReLU (→ pool) layers; tensors named `{i}.weight`, `{i}.bias`.
///
/// Built with [`Trunk::load_for_training`], every conv is followed by a batch
/// norm (`{i}.bn.weight|bias|running_mean|running_var`) before the ReLU:
/// plain ReLU trunks trained from scratch converge slowly. Shipped weights
/// never contain them: [`crate::nets::fold_batch_norms`] folds each norm into
/// its conv, so run time is the plain trunk.
#[derive(Debug, Clone)]
pub struct Trunk {
    layers: Vec<Layer>,
}

#[derive(Debug, Clone)]
struct Layer {
    conv: Conv2dLayer,
    norm: Option<BatchNormRelu>,
    pool: bool,
}

impl Trunk {
    /// Loads (or creates, from a `VarMap`) the layers under `vb`.
    pub fn load(vb: VarBuilder<'_>, c_in: usize, specs: &[ConvSpec]) -> Result<Self> {
        Self::build(vb, c_in, specs, false)
    }

    /// Creates the layers with a batch norm after every conv (training only).
    pub fn load_for_training(vb: VarBuilder<'_>, c_in: usize, specs: &[ConvSpec]) -> Result<Self> {
        Self::build(vb, c_in, specs, true)
    }

    /// [`Trunk::load`] (`norm` false) or [`Trunk::load_for_training`].
    pub(crate) fn build(
        vb: VarBuilder<'_>,
        c_in: usize,
        specs: &[ConvSpec],
        norm: bool,
    ) -> Result<Self> {
        validate_specs(specs).map_err(candle_core::Error::msg)?;
        let mut layers = Vec::with_capacity(specs.len());
        let mut c = c_in;
        for (i, s) in specs.iter().enumerate() {
            let params = ConvParams::new()
                .with_padding_px(s.padding())
                .with_stride_px(s.stride)
                .with_dilation_px(s.dilation);
            let vb_i = vb.pp(i.to_string());
            let norm = if norm {
                Some(BatchNormRelu::load(vb_i.pp("bn"), s.c_out, BATCH_NORM_EPS)?)
            } else {
                None
            };
            layers.push(Layer {
                conv: Conv2dLayer::load(vb_i, c, s.c_out, s.k, params)?,
                norm,
                pool: s.pool,
            });
            c = s.c_out;
        }
        Ok(Self { layers })
    }

    /// The forward pass; `train` selects batch statistics (and updates the
    /// running ones) in the training-time norms. Without norms it is
    /// [`Module::forward`].
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut x = x.clone();
        for l in &self.layers {
            x = match &l.norm {
                None => l.conv.forward_act(&x, Activation::Relu)?,
                Some(bn) => bn.forward_t(&l.conv.forward(&x)?, train)?,
            };
            if l.pool {
                x = max_pool2x2(&x)?;
            }
        }
        Ok(x)
    }
}

impl Module for Trunk {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }
}
