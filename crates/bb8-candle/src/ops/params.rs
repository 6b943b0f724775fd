//! Hyper-parameters of a 2D convolution.

/// Stride, zero padding, dilation and groups of a 2D convolution, the same on both image axes.
///
/// Input is NCHW, weight is OIHW (`[c_out, c_in / groups, kh, kw]`), as in candle and PyTorch.
/// The output size along an axis of input size `s_px` is
/// `(s_px + 2 * padding_px - dilation_px * (k - 1) - 1) / stride_px + 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub struct ConvParams {
    /// Zero padding added on each side of both axes (px).
    pub padding_px: usize,
    /// Step between output samples, in input pixels (px); at least 1.
    pub stride_px: usize,
    /// Spacing between kernel taps, in input pixels (px); 1 is a dense kernel.
    pub dilation_px: usize,
    /// Number of channel groups; `c_in` and `c_out` must both be multiples of it.
    pub groups: usize,
}

impl Default for ConvParams {
    fn default() -> Self {
        Self::new()
    }
}

impl ConvParams {
    /// Stride 1, no padding, no dilation, one group (candle's `Conv2dConfig::default()`).
    #[must_use]
    pub const fn new() -> Self {
        Self {
            padding_px: 0,
            stride_px: 1,
            dilation_px: 1,
            groups: 1,
        }
    }

    /// Sets the zero padding on each side (px).
    #[must_use]
    pub const fn with_padding_px(mut self, padding_px: usize) -> Self {
        self.padding_px = padding_px;
        self
    }

    /// Sets the stride (px).
    #[must_use]
    pub const fn with_stride_px(mut self, stride_px: usize) -> Self {
        self.stride_px = stride_px;
        self
    }

    /// Sets the dilation (px).
    #[must_use]
    pub const fn with_dilation_px(mut self, dilation_px: usize) -> Self {
        self.dilation_px = dilation_px;
        self
    }

    /// Sets the number of channel groups.
    #[must_use]
    pub const fn with_groups(mut self, groups: usize) -> Self {
        self.groups = groups;
        self
    }
}

impl From<candle_nn::Conv2dConfig> for ConvParams {
    fn from(c: candle_nn::Conv2dConfig) -> Self {
        Self {
            padding_px: c.padding,
            stride_px: c.stride,
            dilation_px: c.dilation,
            groups: c.groups,
        }
    }
}

impl From<ConvParams> for candle_nn::Conv2dConfig {
    fn from(p: ConvParams) -> Self {
        Self {
            padding: p.padding_px,
            stride: p.stride_px,
            dilation: p.dilation_px,
            groups: p.groups,
            ..Self::default()
        }
    }
}
