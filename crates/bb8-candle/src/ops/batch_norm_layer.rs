//! A training-time batch norm followed by a ReLU, stored as candle_nn's `BatchNorm` stores its
//! variables, running on [`batch_norm_relu_train`].

use candle_core::{Result, Tensor, Var};
use candle_nn::{Init, VarBuilder};

use super::batch_norm::batch_norm_relu_train;

/// Weight of the newest batch in the running statistics (candle_nn's and PyTorch's default).
pub const BATCH_NORM_MOMENTUM: f64 = 0.1;

/// Batch norm over the channels of NCHW activations, then ReLU: variables `weight` (γ),
/// `bias` (β), `running_mean` and `running_var`, each `[c]`, with candle_nn's
/// `batch_norm` initial values (1, 0, 0, 1), so checkpoints and weight files are the same.
#[derive(Debug, Clone)]
pub struct BatchNormRelu {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
    eps: f64,
}

impl BatchNormRelu {
    /// Loads (or, from a `VarMap`, creates) the four variables of `channels` channels under
    /// `vb`; `eps` is added to the variance under the square root.
    pub fn load(vb: VarBuilder<'_>, channels: usize, eps: f64) -> Result<Self> {
        if !(eps >= 0.0 && eps.is_finite()) {
            candle_core::bail!("batch norm: eps {eps} is not a finite value >= 0")
        }
        let running_mean = vb.get_with_hints(channels, "running_mean", Init::Const(0.))?;
        let running_var = vb.get_with_hints(channels, "running_var", Init::Const(1.))?;
        let weight = vb.get_with_hints(channels, "weight", Init::Const(1.))?;
        let bias = vb.get_with_hints(channels, "bias", Init::Const(0.))?;
        Ok(Self {
            weight,
            bias,
            running_mean: Var::from_tensor(&running_mean)?,
            running_var: Var::from_tensor(&running_var)?,
            eps,
        })
    }

    /// The running mean `[c]`.
    pub fn running_mean(&self) -> &Tensor {
        self.running_mean.as_tensor()
    }

    /// The running variance `[c]` (unbiased batch variances averaged in).
    pub fn running_var(&self) -> &Tensor {
        self.running_var.as_tensor()
    }

    /// With `train`, normalises with the batch's own statistics (differentiable through them)
    /// and moves the running ones towards them by [`BATCH_NORM_MOMENTUM`], the variance
    /// unbiased, as candle_nn's `BatchNorm::forward_train` does; without, normalises with the
    /// running statistics, as its `forward_eval`. Then ReLU.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        if !train {
            return self.forward_eval(x);
        }
        let (y, stats) = batch_norm_relu_train(x, &self.weight, &self.bias, self.eps)?;
        let dtype = self.running_mean.dtype();
        let c = stats.mean.len();
        let m = stats.count as f64;
        let mean = Tensor::from_slice(&stats.mean, c, x.device())?.to_dtype(dtype)?;
        let var = Tensor::from_slice(&stats.var, c, x.device())?.to_dtype(dtype)?;
        let keep = 1.0 - BATCH_NORM_MOMENTUM;
        let rm = ((self.running_mean.as_tensor() * keep)? + (mean * BATCH_NORM_MOMENTUM)?)?;
        let rv = ((self.running_var.as_tensor() * keep)?
            + (var * (BATCH_NORM_MOMENTUM * m / (m - 1.0)))?)?;
        self.running_mean.set(&rm)?;
        self.running_var.set(&rv)?;
        Ok(y)
    }

    /// `relu((x − running mean) / √(running var + eps) · γ + β)`, candle_nn's `forward_eval`
    /// operations in its order.
    fn forward_eval(&self, x: &Tensor) -> Result<Tensor> {
        let c = self.weight.elem_count();
        let shape = (1, c, 1, 1);
        let rm = self.running_mean.as_detached_tensor().reshape(shape)?;
        let rv = self.running_var.as_detached_tensor().reshape(shape)?;
        x.broadcast_sub(&rm)?
            .broadcast_div(&(rv + self.eps)?.sqrt()?)?
            .broadcast_mul(&self.weight.reshape(shape)?)?
            .broadcast_add(&self.bias.reshape(shape)?)?
            .relu()
    }
}
