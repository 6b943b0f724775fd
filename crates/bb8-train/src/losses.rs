//! The losses of the BB8 paper.

use candle_core::{Result, Tensor};

/// Eq. 4 (and Eq. 5 for the refiner, with the target being the corner
/// offsets): the squared distance between predicted and true corner
/// projections, averaged over the batch and the 8 corners.
///
/// `pred` and `target` are `[n, 16·k]` in normalised window coordinates.
pub fn corner_loss(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    let (n, d) = pred.dims2()?;
    // Σ over the 2 coordinates of each corner, mean over corners and batch.
    let corners = (d / 2).max(1) * n;
    (pred - target)?.sqr()?.sum_all()? / corners as f64
}

/// Weight of a cell the object covers, relative to an empty one, in
/// [`seg_loss`]. An LM-O object covers about 1–3 % of a frame's cells; with
/// equal weights the nets learn to answer "empty" everywhere first and
/// detect nothing for a long time.
pub const SEG_POSITIVE_WEIGHT: f64 = 8.0;

/// Eq. 1 (and Eq. 3's training): the squared difference between the net's
/// mask output (sigmoid of the logits) and the true mask `s` ∈ [0, 1]
/// (the fraction of each cell that the object covers), averaged over cells,
/// with cells the object touches weighted by [`SEG_POSITIVE_WEIGHT`].
pub fn seg_loss(logits: &Tensor, s: &Tensor) -> Result<Tensor> {
    let p = candle_nn::ops::sigmoid(logits)?;
    let w = s
        .gt(0.0)?
        .to_dtype(s.dtype())?
        .affine(SEG_POSITIVE_WEIGHT - 1.0, 1.0)?;
    ((p - s)?.sqr()? * &w)?.sum_all()?
        / w.sum_all()?
            .to_dtype(candle_core::DType::F64)?
            .to_scalar::<f64>()?
}

/// Numerically stable binary cross-entropy on logits, averaged:
/// `max(x, 0) − x·t + log(1 + exp(−|x|))` (candle's own BCE computes
/// `log(sigmoid)` and overflows; see shared notes on candle).
pub fn bce_with_logits(logits: &Tensor, t: &Tensor) -> Result<Tensor> {
    let a = (logits.relu()? - (logits * t)?)?;
    let b = logits.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?;
    (a + b)?.mean_all()
}

/// The range classifier's cross-entropy: `logits` `[n, c]`, `labels` u32 `[n]`.
pub fn range_cross_entropy(logits: &Tensor, labels: &Tensor) -> Result<Tensor> {
    candle_nn::loss::cross_entropy(logits, labels)
}

/// The 'Direct' baseline's loss: squared error on the exponential map plus
/// `translation_weight` × squared error on the (normalised) translation —
/// the paper's weight balancing the rotation and translation terms (Table 1).
pub fn direct_loss(pred: &Tensor, target: &Tensor, translation_weight: f64) -> Result<Tensor> {
    let (n, d) = pred.dims2()?;
    let k = d / 6;
    let p = pred.reshape((n, k, 6))?;
    let t = target.reshape((n, k, 6))?;
    let rot = (p.narrow(2, 0, 3)? - t.narrow(2, 0, 3)?)?
        .sqr()?
        .sum_all()?;
    let tra = (p.narrow(2, 3, 3)? - t.narrow(2, 3, 3)?)?
        .sqr()?
        .sum_all()?;
    (rot + (tra * translation_weight)?)? / (n * k) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    fn scalar(t: &Tensor) -> f64 {
        t.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap()
    }

    #[test]
    fn corner_loss_is_mean_squared_corner_distance() {
        let dev = Device::Cpu;
        let p = Tensor::zeros((2, 16), DType::F64, &dev).unwrap();
        let mut t = vec![0.0f64; 32];
        t[0] = 3.0;
        t[1] = 4.0; // corner 0 of sample 0 is 5 away: squared 25
        let t = Tensor::from_vec(t, (2, 16), &dev).unwrap();
        assert!((scalar(&corner_loss(&p, &t).unwrap()) - 25.0 / 16.0).abs() < 1e-12);
    }

    #[test]
    fn stable_bce_does_not_overflow() {
        let dev = Device::Cpu;
        let x = Tensor::new(&[40.0f64, -40.0, 0.0], &dev).unwrap();
        let t = Tensor::new(&[0.0f64, 1.0, 1.0], &dev).unwrap();
        let v = scalar(&bce_with_logits(&x, &t).unwrap());
        let expected = (40.0 + 40.0 + 2f64.ln()) / 3.0;
        assert!((v - expected).abs() < 1e-9, "{v}");
    }

    #[test]
    fn seg_loss_is_zero_for_a_perfect_confident_net() {
        let dev = Device::Cpu;
        let x = Tensor::new(&[50.0f64, -50.0], &dev).unwrap();
        let s = Tensor::new(&[1.0f64, 0.0], &dev).unwrap();
        assert!(scalar(&seg_loss(&x, &s).unwrap()) < 1e-20);
    }

    #[test]
    fn seg_loss_weights_covered_cells() {
        let dev = Device::Cpu;
        // Logit 0 (p = 0.5) on a covered and an empty cell: each is 0.25 off
        // squared; the covered one counts SEG_POSITIVE_WEIGHT times.
        let x = Tensor::new(&[0.0f64, 0.0], &dev).unwrap();
        let s = Tensor::new(&[1.0f64, 0.0], &dev).unwrap();
        let w = SEG_POSITIVE_WEIGHT;
        let expected = (w * 0.25 + 0.25) / (w + 1.0);
        assert!((scalar(&seg_loss(&x, &s).unwrap()) - expected).abs() < 1e-12);
        // Being wrong on the covered cell costs more than on the empty one.
        let miss = scalar(&seg_loss(&Tensor::new(&[-5.0f64, -5.0], &dev).unwrap(), &s).unwrap());
        let false_alarm =
            scalar(&seg_loss(&Tensor::new(&[5.0f64, 5.0], &dev).unwrap(), &s).unwrap());
        assert!(miss > 5.0 * false_alarm, "{miss} vs {false_alarm}");
    }

    #[test]
    fn direct_loss_weights_translation() {
        let dev = Device::Cpu;
        let p = Tensor::zeros((1, 6), DType::F64, &dev).unwrap();
        let t = Tensor::new(&[[1.0f64, 0.0, 0.0, 0.0, 0.0, 2.0]], &dev).unwrap();
        assert!((scalar(&direct_loss(&p, &t, 0.5).unwrap()) - (1.0 + 0.5 * 4.0)).abs() < 1e-12);
    }
}
