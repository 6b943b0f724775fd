//! Training the candidate verifier's net (`verifier_net`,
//! [`bb8_candle::verify::VERIFIER_NET_CHANNELS`] input planes, one logit):
//! binary cross-entropy on candidates of frames with ground truth, labelled
//! right or wrong as `bb8 fit-verifier` labels them (synthetic frames; never
//! the real validation images).
//!
//! The samples are fixed (the pipeline's candidates on a set of frames), so
//! each batch draws its samples from them with a generator seeded by the
//! step, and mirrors each left to right with probability ½ (the window, the
//! rendering and the silhouette together, which keeps them one pose). A run
//! is deterministic for a seed and resumable from its checkpoint.

use bb8_candle::nets::{fold_batch_norms, WindowNet, WindowNetConfig};
use bb8_candle::verify::VERIFIER_NET_CHANNELS;
use bb8_data::synth::Pcg32;
use candle_core::{DType, Device, Result, Tensor};
use candle_nn::{VarBuilder, VarMap};

use crate::checkpoint::Checkpoint;
use crate::init::kaiming_init;
use crate::losses::bce_with_logits;
use crate::optim::{AdamWParams, CosineSchedule};
use crate::trainer::{train_loop, Batch, LoopConfig, LoopReport};

/// Labelled inputs of the verifier's net: `labels.len()` inputs of
/// [`VERIFIER_NET_CHANNELS`] `size_px × size_px` byte planes each, one after
/// the other in `inputs`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NetSamples {
    /// Side of the window \[px\].
    pub size_px: usize,
    /// The inputs, channel-major bytes, concatenated.
    pub inputs: Vec<u8>,
    /// Whether each candidate is the object.
    pub labels: Vec<bool>,
}

impl NetSamples {
    /// Empty samples for windows of `size_px`.
    pub fn new(size_px: usize) -> Self {
        Self {
            size_px,
            ..Self::default()
        }
    }

    /// Bytes of one input.
    pub fn input_len(&self) -> usize {
        VERIFIER_NET_CHANNELS * self.size_px * self.size_px
    }

    /// Adds one candidate's input; errors when its length is not
    /// [`Self::input_len`].
    pub fn push(&mut self, input: &[u8], positive: bool) -> Result<()> {
        if input.len() != self.input_len() || self.size_px == 0 {
            candle_core::bail!(
                "a verifier net input of {} bytes; {} px windows need {}",
                input.len(),
                self.size_px,
                self.input_len()
            )
        }
        self.inputs.extend_from_slice(input);
        self.labels.push(positive);
        Ok(())
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether there is none.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// The batch of step `step`: `batch` samples drawn with replacement by a
    /// generator seeded with `seed` and the step, each mirrored left to right
    /// with probability ½; input `[batch, 7, s, s]` scaled to 0–1, target
    /// `[batch]` (1 right, 0 wrong).
    pub fn batch(&self, seed: u64, step: u64, batch: usize) -> Result<Batch> {
        if self.is_empty() {
            candle_core::bail!("no verifier net samples")
        }
        let s = self.size_px;
        let len = self.input_len();
        let mut rng = Pcg32::new(seed ^ step.wrapping_mul(0x9e37_79b9_7f4a_7c15), 29);
        let mut x = Vec::with_capacity(batch * len);
        let mut t = Vec::with_capacity(batch);
        for _ in 0..batch {
            let i = rng.below(self.len());
            let input = &self.inputs[i * len..(i + 1) * len];
            let mirror = rng.chance(0.5);
            for row in input.chunks_exact(s) {
                if mirror {
                    x.extend(row.iter().rev().map(|&b| f32::from(b) / 255.0));
                } else {
                    x.extend(row.iter().map(|&b| f32::from(b) / 255.0));
                }
            }
            t.push(if self.labels[i] { 1.0f32 } else { 0.0 });
        }
        Ok(Batch {
            input: Tensor::from_vec(x, (batch, VERIFIER_NET_CHANNELS, s, s), &Device::Cpu)?,
            target: Tensor::from_vec(t, batch, &Device::Cpu)?,
            weight: None,
        })
    }
}

/// How to train the verifier's net.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetPlan {
    /// Optimiser steps.
    pub steps: u64,
    /// Samples per step.
    pub batch: usize,
    /// Peak learning rate (cosine schedule, 5 % warm-up).
    pub lr: f64,
    /// Seed of the batches and of the initial weights.
    pub seed: u64,
}

impl Default for NetPlan {
    fn default() -> Self {
        Self {
            steps: 2000,
            batch: 64,
            lr: 2e-3,
            seed: 0,
        }
    }
}

/// Trains [`WindowNetConfig::verifier_tiny`] for windows of
/// `samples.size_px` on `samples`, resuming from `checkpoint` when it exists,
/// and returns the net's variables with the training-time batch norms folded
/// away (what the weights file stores as `verifier_net`) and the loop's
/// report. Errors on empty samples, one class only, or a loss that stops
/// being finite.
pub fn train_verifier_net(
    samples: &NetSamples,
    plan: &NetPlan,
    checkpoint: Option<&Checkpoint>,
) -> Result<(VarMap, LoopReport)> {
    let positives = samples.labels.iter().filter(|&&p| p).count();
    if positives == 0 || positives == samples.len() {
        candle_core::bail!(
            "{} verifier net samples, {positives} of them right: the net needs both kinds",
            samples.len()
        )
    }
    let cfg = WindowNetConfig {
        input_px: samples.size_px,
        ..WindowNetConfig::verifier_tiny()
    };
    cfg.validate().map_err(candle_core::Error::msg)?;
    let vm = VarMap::new();
    let net =
        WindowNet::load_for_training(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), &cfg)?;
    kaiming_init(&vm, plan.seed)?;
    let loop_cfg = LoopConfig {
        name: "verifier_net".into(),
        steps: plan.steps,
        schedule: CosineSchedule {
            peak_lr: plan.lr,
            final_lr: plan.lr * 0.01,
            warmup_steps: plan.steps / 20,
            total_steps: plan.steps,
        },
        adamw: AdamWParams::default(),
        checkpoint_every: 500,
    };
    let run_id = serde_json::json!({
        "net": "verifier_net",
        "samples": samples.len(),
        "positives": positives,
        "size_px": samples.size_px,
        "steps": plan.steps,
        "batch": plan.batch,
        "lr": plan.lr,
        "seed": plan.seed,
    })
    .to_string();
    let report = train_loop(
        &vm,
        |step| samples.batch(plan.seed, step, plan.batch),
        |b| bce_with_logits(&net.forward_t(&b.input, true)?.flatten_all()?, &b.target),
        &loop_cfg,
        checkpoint,
        &run_id,
    )?;
    Ok((fold_batch_norms(&vm)?, report))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use candle_core::Module;

    /// Right candidates: a bright window under the silhouette; wrong: dark.
    fn toy(n: usize, size: usize) -> NetSamples {
        let mut s = NetSamples::new(size);
        let plane = size * size;
        for i in 0..n {
            let right = i % 2 == 0;
            let mut input = vec![0u8; VERIFIER_NET_CHANNELS * plane];
            for p in 0..plane {
                let inside = (p % size) >= size / 4 && (p % size) < 3 * size / 4;
                if inside {
                    input[6 * plane + p] = 255;
                    for c in 0..3 {
                        input[(3 + c) * plane + p] = 180;
                        input[c * plane + p] = if right { 190 } else { 20 + (i % 7) as u8 };
                    }
                } else {
                    for c in 0..3 {
                        input[c * plane + p] = 90 + (i % 5) as u8;
                    }
                }
            }
            s.push(&input, right).unwrap();
        }
        s
    }

    #[test]
    fn batches_are_deterministic_scaled_and_mirror_all_planes_together() {
        let s = toy(6, 8);
        let a = s.batch(3, 7, 5).unwrap();
        let b = s.batch(3, 7, 5).unwrap();
        let (xa, xb) = (
            a.input.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            b.input.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        );
        assert_eq!(xa, xb);
        assert_eq!(a.input.dims(), &[5, VERIFIER_NET_CHANNELS, 8, 8]);
        assert!(xa.iter().all(|v| (0.0..=1.0).contains(v)));
        // The toy's silhouette is symmetric about the middle, so a mirrored
        // sample's silhouette plane equals the original's.
        let sil = &xa[6 * 64..7 * 64];
        assert_eq!(sil.iter().filter(|&&v| v == 1.0).count(), 32);
        assert_ne!(
            s.batch(3, 8, 5).unwrap().target.to_vec1::<f32>().unwrap(),
            Vec::<f32>::new()
        );
        assert!(NetSamples::new(8).batch(0, 0, 2).is_err());
        assert!(NetSamples::new(8).push(&[0u8; 3], true).is_err());
    }

    #[test]
    fn learns_a_separable_toy_and_refuses_one_class() {
        let s = toy(40, 16);
        let plan = NetPlan {
            steps: 60,
            batch: 16,
            lr: 3e-3,
            seed: 5,
        };
        let (vm, report) = train_verifier_net(&s, &plan, None).unwrap();
        assert!(report.final_loss < 0.3, "{report:?}");
        let cfg = WindowNetConfig {
            input_px: 16,
            ..WindowNetConfig::verifier_tiny()
        };
        let net =
            WindowNet::load(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), &cfg).unwrap();
        let all = Tensor::from_vec(
            s.inputs
                .iter()
                .map(|&b| f32::from(b) / 255.0)
                .collect::<Vec<_>>(),
            (s.len(), VERIFIER_NET_CHANNELS, 16, 16),
            &Device::Cpu,
        )
        .unwrap();
        let logits = net
            .forward(&all)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let right = logits
            .iter()
            .zip(&s.labels)
            .filter(|(l, &y)| (**l > 0.0) == y)
            .count();
        assert!(right >= 36, "{right} of 40: {logits:?}");
        // Deterministic for the seed.
        let (vm2, _) = train_verifier_net(&s, &plan, None).unwrap();
        let w = |vm: &VarMap| {
            let d = vm.data().lock().unwrap();
            d["fc.1.weight"]
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        assert_eq!(w(&vm), w(&vm2));
        let mut one = NetSamples::new(16);
        one.push(&s.inputs[..s.input_len()], true).unwrap();
        assert!(train_verifier_net(&one, &plan, None).is_err());
    }
}
