//! A convolution layer with the weight names of `candle_nn::Conv2d`, running [`conv2d`].

use candle_core::{bail, Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::epilogue::Activation;
use super::fused::conv2d_bias_act;
use super::params::ConvParams;

/// 2D convolution layer: weight `[c_out, c_in / groups, k, k]` named `weight`, optional bias
/// `[c_out]` named `bias`, exactly as `candle_nn::conv2d` stores them, so weight files load into
/// either. The forward pass is [`conv2d_bias_act`]: the convolution with the bias add fused
/// into it (and, through [`Conv2dLayer::forward_act`], the activation too).
#[derive(Debug, Clone)]
pub struct Conv2dLayer {
    weight: Tensor,
    bias: Option<Tensor>,
    params: ConvParams,
}

impl Conv2dLayer {
    /// Wraps existing tensors; fails unless `weight` is rank 4 and `bias` has `c_out` entries.
    pub fn new(weight: Tensor, bias: Option<Tensor>, params: ConvParams) -> Result<Self> {
        let (c_out, c_in_g, _, _) = weight.dims4()?;
        if params.groups == 0 || !c_out.is_multiple_of(params.groups) || c_in_g == 0 {
            bail!(
                "Conv2dLayer: weight {:?} does not fit {} groups",
                weight.dims(),
                params.groups
            )
        }
        if let Some(b) = &bias {
            if b.dims() != [c_out] {
                bail!(
                    "Conv2dLayer: bias {:?} for {c_out} output channels",
                    b.dims()
                )
            }
        }
        Ok(Self {
            weight,
            bias,
            params,
        })
    }

    /// Loads (or, from a `VarMap`, creates) `weight` and `bias` under `vb` with candle_nn's
    /// shapes and initialisers: Kaiming-normal weight, bias uniform in ±1/√c_in.
    pub fn load(
        vb: VarBuilder<'_>,
        in_channels: usize,
        out_channels: usize,
        kernel_size: usize,
        params: ConvParams,
    ) -> Result<Self> {
        let weight = Self::load_weight(&vb, in_channels, out_channels, kernel_size, &params)?;
        let bound = 1.0 / (in_channels as f64).sqrt();
        let init = candle_nn::Init::Uniform {
            lo: -bound,
            up: bound,
        };
        let bias = vb.get_with_hints(out_channels, "bias", init)?;
        Self::new(weight, Some(bias), params)
    }

    /// As [`Conv2dLayer::load`] without a bias (e.g. before a batch norm).
    pub fn load_no_bias(
        vb: VarBuilder<'_>,
        in_channels: usize,
        out_channels: usize,
        kernel_size: usize,
        params: ConvParams,
    ) -> Result<Self> {
        let weight = Self::load_weight(&vb, in_channels, out_channels, kernel_size, &params)?;
        Self::new(weight, None, params)
    }

    fn load_weight(
        vb: &VarBuilder<'_>,
        in_channels: usize,
        out_channels: usize,
        kernel_size: usize,
        params: &ConvParams,
    ) -> Result<Tensor> {
        if params.groups == 0 || !in_channels.is_multiple_of(params.groups) {
            bail!(
                "Conv2dLayer: {in_channels} input channels in {} groups",
                params.groups
            )
        }
        let dims = (
            out_channels,
            in_channels / params.groups,
            kernel_size,
            kernel_size,
        );
        vb.get_with_hints(dims, "weight", candle_nn::init::DEFAULT_KAIMING_NORMAL)
    }

    /// The weight `[c_out, c_in / groups, kh, kw]`.
    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// The bias `[c_out]`, if any.
    pub fn bias(&self) -> Option<&Tensor> {
        self.bias.as_ref()
    }

    /// Stride, padding, dilation and groups.
    pub fn params(&self) -> ConvParams {
        self.params
    }

    /// `act(conv(x) + bias)` as one op: the same values as `forward(x)` followed by `act`,
    /// without the separate passes, allocations and gradient nodes of the bias add and the
    /// activation (see [`conv2d_bias_act`] for the ReLU gradient at exactly 0).
    pub fn forward_act(&self, x: &Tensor, act: Activation) -> Result<Tensor> {
        conv2d_bias_act(x, &self.weight, self.bias.as_ref(), self.params, act)
    }
}

impl From<candle_nn::Conv2d> for Conv2dLayer {
    fn from(c: candle_nn::Conv2d) -> Self {
        Self {
            weight: c.weight().clone(),
            bias: c.bias().cloned(),
            params: (*c.config()).into(),
        }
    }
}

impl Module for Conv2dLayer {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_act(x, Activation::Identity)
    }
}
