//! Fitting the candidate verifier ([`bb8_candle::verify::Verifier`]): a
//! logistic regression from candidate features to "this candidate is the
//! object", on candidates of frames with ground truth (synthetic frames;
//! never the real validation images).
//!
//! Full-batch gradient descent on the mean cross-entropy with a small L2
//! penalty, on features standardised over the samples; the coefficients are
//! then mapped back to raw features, so run time needs no statistics. Same
//! samples, same result: no randomness anywhere.

use bb8_candle::verify::{CandidateFeatures, FEATURE_COUNT};

use bb8_candle::{Error, Result};

/// Settings of [`fit_logistic`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitConfig {
    /// Gradient-descent steps.
    pub steps: usize,
    /// Step size (on standardised features).
    pub learning_rate: f64,
    /// L2 penalty on the standardised weights (not the intercept).
    pub l2: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            steps: 3000,
            learning_rate: 0.5,
            l2: 1e-3,
        }
    }
}

/// One labelled candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// What the verifier sees.
    pub features: CandidateFeatures,
    /// Whether the candidate is the object.
    pub positive: bool,
}

/// Coefficients on raw features and the fit's final mean cross-entropy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// One weight per feature ([`bb8_candle::verify::FEATURE_NAMES`] order).
    pub weights: [f64; FEATURE_COUNT],
    /// The intercept.
    pub bias: f64,
    /// Mean cross-entropy over the samples at the end \[nats\].
    pub loss: f64,
}

/// Fits `P(positive) = σ(bias + w·f)` to `samples`. Errors when there are no
/// samples, no positive or no negative one, or a feature is not finite.
pub fn fit_logistic(samples: &[Sample], cfg: &FitConfig) -> Result<Fit> {
    let n = samples.len();
    let positives = samples.iter().filter(|s| s.positive).count();
    if positives == 0 || positives == n {
        return Err(Error::input(format!(
            "{n} candidates, {positives} of them right: the verifier needs both kinds"
        )));
    }
    let x: Vec<[f64; FEATURE_COUNT]> = samples.iter().map(|s| s.features.to_array()).collect();
    if x.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::input("a candidate feature is not finite"));
    }
    let nf = n as f64;
    let mut mean = [0.0; FEATURE_COUNT];
    let mut sd = [0.0; FEATURE_COUNT];
    for j in 0..FEATURE_COUNT {
        mean[j] = x.iter().map(|r| r[j]).sum::<f64>() / nf;
        let var = x.iter().map(|r| (r[j] - mean[j]).powi(2)).sum::<f64>() / nf;
        // A constant feature gets no weight (its standardised value is 0).
        sd[j] = if var > 1e-24 {
            var.sqrt()
        } else {
            f64::INFINITY
        };
    }
    let z: Vec<[f64; FEATURE_COUNT]> = x
        .iter()
        .map(|r| core::array::from_fn(|j| (r[j] - mean[j]) / sd[j]))
        .collect();
    let y: Vec<f64> = samples
        .iter()
        .map(|s| if s.positive { 1.0 } else { 0.0 })
        .collect();
    let (mut w, mut b) = ([0.0; FEATURE_COUNT], 0.0);
    let mut loss = 0.0;
    for _ in 0..cfg.steps {
        let mut gw = [0.0; FEATURE_COUNT];
        let mut gb = 0.0;
        loss = 0.0;
        for (zi, &yi) in z.iter().zip(&y) {
            let logit = b + (0..FEATURE_COUNT).map(|j| w[j] * zi[j]).sum::<f64>();
            let p = 1.0 / (1.0 + (-logit).exp());
            // log(1 + e^t) − y t, computed without overflow.
            loss += logit.max(0.0) + (-logit.abs()).exp().ln_1p() - yi * logit;
            let g = p - yi;
            for j in 0..FEATURE_COUNT {
                gw[j] += g * zi[j];
            }
            gb += g;
        }
        loss /= nf;
        for j in 0..FEATURE_COUNT {
            w[j] -= cfg.learning_rate * (gw[j] / nf + cfg.l2 * w[j]);
        }
        b -= cfg.learning_rate * gb / nf;
    }
    let weights: [f64; FEATURE_COUNT] = core::array::from_fn(|j| w[j] / sd[j]);
    let bias = b
        - (0..FEATURE_COUNT)
            .map(|j| weights[j] * mean[j])
            .sum::<f64>();
    if !(bias.is_finite() && weights.iter().all(|v| v.is_finite())) {
        return Err(Error::input("the verifier fit diverged"));
    }
    Ok(Fit {
        weights,
        bias,
        loss,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn sample(seg_score: f64, coverage: f64, positive: bool) -> Sample {
        Sample {
            features: CandidateFeatures {
                seg_score,
                coverage,
                ..CandidateFeatures::default()
            },
            positive,
        }
    }

    #[test]
    fn separates_by_the_informative_feature_and_ignores_constants() {
        // Positives have high seg scores; coverage is noise in both classes.
        let mut s = Vec::new();
        for i in 0..40 {
            let noise = f64::from(i % 7) / 7.0;
            s.push(sample(0.7 + 0.005 * f64::from(i), noise, true));
            s.push(sample(0.3 + 0.005 * f64::from(i), noise, false));
        }
        let fit = fit_logistic(&s, &FitConfig::default()).unwrap();
        assert!(fit.weights[0] > 5.0, "{fit:?}");
        assert!(fit.weights[2].abs() < 0.5 * fit.weights[0].abs(), "{fit:?}");
        // rank etc. are constant: exactly zero weight.
        assert_eq!(fit.weights[1], 0.0);
        assert!(fit.loss < 0.2, "{fit:?}");
        let v = bb8_candle::verify::Verifier::new(fit.weights, fit.bias, serde_json::Value::Null);
        assert!(v.probability(&s[0].features) > 0.5);
        assert!(v.probability(&s[1].features) < 0.5);
        // Deterministic.
        assert_eq!(fit_logistic(&s, &FitConfig::default()).unwrap(), fit);
    }

    #[test]
    fn one_class_or_bad_features_are_errors() {
        let all_pos = vec![sample(0.5, 0.5, true); 4];
        assert!(fit_logistic(&all_pos, &FitConfig::default()).is_err());
        assert!(fit_logistic(&[], &FitConfig::default()).is_err());
        let nan = vec![sample(f64::NAN, 0.5, true), sample(0.1, 0.5, false)];
        assert!(fit_logistic(&nan, &FitConfig::default()).is_err());
    }
}
