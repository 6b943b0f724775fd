//! What a convolution does to its output rows while they are still in cache: add the bias of
//! the row's channel, then apply the activation.

use candle_core::WithDType;

/// The activation applied after the bias add of [`conv2d_bias_act`](super::conv2d_bias_act).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
pub enum Activation {
    /// No activation: `conv(x) + b`.
    #[default]
    Identity,
    /// `max(conv(x) + b, 0)`, exactly as candle's `relu` (a NaN becomes 0).
    Relu,
}

/// Bias (one value per output channel) and activation of a convolution's output.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Epilogue<'a, T> {
    pub bias: Option<&'a [T]>,
    pub act: Activation,
}

impl<T: WithDType> Epilogue<'_, T> {
    /// Leaves the output as the GEMM wrote it.
    pub const NONE: Self = Self {
        bias: None,
        act: Activation::Identity,
    };

    /// Applies the epilogue to `out`, a `[nb, rows, pixels]` block whose row `r` belongs to
    /// output channel `ch0 + r`.
    #[inline(always)]
    pub fn apply(&self, out: &mut [T], rows: usize, pixels: usize, ch0: usize) {
        if self.is_none() {
            return;
        }
        for img in out.chunks_exact_mut(rows * pixels) {
            for (r, row) in img.chunks_exact_mut(pixels).enumerate() {
                let f = self.of_channel(ch0 + r);
                row.iter_mut().for_each(|v| *v = f(*v));
            }
        }
    }

    /// Appends `src`, values of output channel `ch`, to `dst` with the epilogue applied: the
    /// same values as [`apply`](Self::apply), in the pass that copies them.
    #[inline(always)]
    pub fn extend_applied(&self, dst: &mut Vec<T>, src: &[T], ch: usize) {
        if self.is_none() {
            dst.extend_from_slice(src);
        } else {
            self.extend_applied_iter(dst, src.iter().copied(), ch);
        }
    }

    /// [`extend_applied`](Self::extend_applied) from an iterator (e.g. a strided one).
    #[inline(always)]
    pub fn extend_applied_iter(&self, dst: &mut Vec<T>, src: impl Iterator<Item = T>, ch: usize) {
        let f = self.of_channel(ch);
        dst.extend(src.map(f));
    }

    fn is_none(&self) -> bool {
        self.bias.is_none() && self.act == Activation::Identity
    }

    /// The function of one value of channel `ch`.
    #[inline(always)]
    fn of_channel(&self, ch: usize) -> impl Fn(T) -> T {
        let zero = T::from_f64(0.0);
        let b = self.bias.and_then(|b| b.get(ch).copied());
        let relu = self.act == Activation::Relu;
        move |v| {
            let s = match b {
                Some(b) => v + b,
                None => v,
            };
            // `s > 0 ? s : 0` is `max(s, 0)` with NaN giving 0, as `f32::max` does.
            if !relu || s > zero {
                s
            } else {
                zero
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bias_per_row_then_relu() {
        // 2 images × 2 rows × 3 pixels, rows are channels 1 and 2 of the bias.
        let mut out = vec![
            1.0f32, -2.0, 0.5, 0.0, -1.0, 3.0, 1.0, -2.0, 0.5, 0.0, -1.0, 3.0,
        ];
        let bias = [100.0f32, 1.0, -1.0];
        let ep = Epilogue {
            bias: Some(&bias[..]),
            act: Activation::Relu,
        };
        ep.apply(&mut out, 2, 3, 1);
        let want = [2.0f32, 0.0, 1.5, 0.0, 0.0, 2.0];
        assert_eq!(out[..6], want);
        assert_eq!(out[6..], want);
        let mut nan = vec![f32::NAN, -0.5];
        let relu = Epilogue::<f32> {
            bias: None,
            act: Activation::Relu,
        };
        relu.apply(&mut nan, 1, 2, 0);
        assert_eq!(nan, [f32::NAN.max(0.0), 0.0]);
    }
}
