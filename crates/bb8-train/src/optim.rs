//! AdamW (Loshchilov & Hutter, "Decoupled Weight Decay Regularization",
//! ICLR 2019) with a state that can be saved and restored, so that a long
//! training run survives a restart. candle-nn's `AdamW` keeps its moments
//! private, hence this one.

use std::collections::HashMap;

use bb8_candle::ops::{adamw_update, AdamWUpdate};
use candle_core::{backprop::GradStore, Result, Tensor, Var};

/// AdamW hyper-parameters (the defaults of the paper and of PyTorch).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamWParams {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator guard.
    pub eps: f64,
    /// Decoupled weight decay (multiplied by the learning rate).
    pub weight_decay: f64,
}

impl Default for AdamWParams {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.01,
        }
    }
}

/// One optimised variable and its moments.
#[derive(Debug)]
struct Slot {
    name: String,
    var: Var,
    m: Tensor,
    v: Tensor,
}

/// AdamW over named variables.
#[derive(Debug)]
pub struct AdamW {
    slots: Vec<Slot>,
    /// Steps taken so far.
    pub step: u64,
    /// Hyper-parameters; `lr` may be changed between steps by a schedule.
    pub params: AdamWParams,
}

impl AdamW {
    /// An optimiser over `vars` (name → var), moments at zero.
    pub fn new(vars: &[(String, Var)], params: AdamWParams) -> Result<Self> {
        let slots = vars
            .iter()
            .map(|(name, var)| {
                Ok(Slot {
                    name: name.clone(),
                    var: var.clone(),
                    m: var.zeros_like()?,
                    v: var.zeros_like()?,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            slots,
            step: 0,
            params,
        })
    }

    /// One update from the gradients of a backward pass. Variables without a
    /// gradient are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let p = self.params;
        // In place and allocation-free, bit for bit the tensor-op formula (bb8-candle's
        // tests/adamw.rs); the moments are this optimiser's own storages.
        let u = AdamWUpdate {
            lr: p.lr,
            beta1: p.beta1,
            beta2: p.beta2,
            eps: p.eps,
            weight_decay: p.weight_decay,
            step: self.step,
        };
        for s in &mut self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else {
                continue;
            };
            adamw_update(&s.var, &mut s.m, &mut s.v, g, &u)?;
        }
        Ok(())
    }

    /// The moments as named tensors (`<name>.m`, `<name>.v`), for a checkpoint. They share
    /// storage with the optimiser, which updates them in place: write them out before the next
    /// [`AdamW::step`].
    pub fn state_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.slots.len());
        for s in &self.slots {
            out.push((format!("{}.m", s.name), s.m.clone()));
            out.push((format!("{}.v", s.name), s.v.clone()));
        }
        out
    }

    /// Restores moments saved by [`AdamW::state_tensors`]; every slot must be
    /// present with its variable's shape.
    pub fn load_state(&mut self, tensors: &HashMap<String, Tensor>, step: u64) -> Result<()> {
        for s in &mut self.slots {
            for (suffix, dst) in [("m", &mut s.m), ("v", &mut s.v)] {
                let key = format!("{}.{suffix}", s.name);
                let t = tensors.get(&key).ok_or_else(|| {
                    candle_core::Error::msg(format!("checkpoint lacks optimiser state `{key}`"))
                })?;
                if t.dims() != s.var.dims() {
                    candle_core::bail!(
                        "optimiser state `{key}` has shape {:?}, var has {:?}",
                        t.dims(),
                        s.var.dims()
                    )
                }
                // A copy: the moments are updated in place and must not alias the caller's map.
                *dst = t.copy()?;
            }
        }
        self.step = step;
        Ok(())
    }
}

/// Cosine learning-rate decay with a linear warm-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CosineSchedule {
    /// Peak learning rate.
    pub peak_lr: f64,
    /// Final learning rate (fraction of the peak is `final_lr / peak_lr`).
    pub final_lr: f64,
    /// Warm-up steps (linear from 0 to the peak).
    pub warmup_steps: u64,
    /// Total steps.
    pub total_steps: u64,
}

impl CosineSchedule {
    /// The learning rate at `step` (0-based).
    pub fn lr(&self, step: u64) -> f64 {
        if step < self.warmup_steps {
            return self.peak_lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = self.total_steps.saturating_sub(self.warmup_steps).max(1);
        let t = ((step - self.warmup_steps) as f64 / span as f64).min(1.0);
        self.final_lr
            + 0.5 * (self.peak_lr - self.final_lr) * (1.0 + (core::f64::consts::PI * t).cos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    #[test]
    fn adamw_minimises_a_quadratic() {
        let x = Var::new(&[3.0f32, -2.0], &Device::Cpu).unwrap();
        let mut opt = AdamW::new(
            &[("x".into(), x.clone())],
            AdamWParams {
                lr: 0.1,
                weight_decay: 0.0,
                ..Default::default()
            },
        )
        .unwrap();
        for _ in 0..300 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        }
        let v = x.as_tensor().to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|a| a.abs() < 1e-2), "{v:?}");
    }

    #[test]
    fn first_step_matches_the_closed_form() {
        // After one step from zero moments, the update is lr · g / (|g| + eps) = lr · sign(g).
        let x = Var::new(&[1.0f64], &Device::Cpu).unwrap();
        let mut opt = AdamW::new(
            &[("x".into(), x.clone())],
            AdamWParams {
                lr: 0.01,
                weight_decay: 0.1,
                ..Default::default()
            },
        )
        .unwrap();
        let loss = (x.as_tensor() * 5.0).unwrap().sum_all().unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
        let v = x.as_tensor().to_vec1::<f64>().unwrap()[0];
        let expected = 1.0 * (1.0 - 0.01 * 0.1) - 0.01 * 5.0 / (5.0 + 1e-8);
        assert!((v - expected).abs() < 1e-12, "{v} vs {expected}");
    }

    #[test]
    fn state_round_trip_resumes_identically() {
        let run = |split: Option<u64>| -> Vec<f32> {
            let x = Var::new(&[0.5f32, 1.5, -1.0], &Device::Cpu).unwrap();
            let named = [("x".to_string(), x.clone())];
            let mut opt = AdamW::new(&named, AdamWParams::default()).unwrap();
            for i in 0..20u64 {
                if Some(i) == split {
                    let saved: HashMap<_, _> = opt.state_tensors().into_iter().collect();
                    let step = opt.step;
                    opt = AdamW::new(&named, AdamWParams::default()).unwrap();
                    opt.load_state(&saved, step).unwrap();
                }
                let loss = (x.as_tensor().sqr().unwrap() * 3.0)
                    .unwrap()
                    .sum_all()
                    .unwrap();
                opt.step(&loss.backward().unwrap()).unwrap();
            }
            x.as_tensor().to_vec1::<f32>().unwrap()
        };
        assert_eq!(run(None), run(Some(7)));
        let x = Var::zeros(3, DType::F32, &Device::Cpu).unwrap();
        let mut opt = AdamW::new(&[("x".into(), x)], AdamWParams::default()).unwrap();
        assert!(opt.load_state(&HashMap::new(), 3).is_err());
    }

    #[test]
    fn cosine_schedule_shape() {
        let s = CosineSchedule {
            peak_lr: 1e-3,
            final_lr: 1e-5,
            warmup_steps: 10,
            total_steps: 110,
        };
        assert!((s.lr(0) - 1e-4).abs() < 1e-12);
        assert!((s.lr(9) - 1e-3).abs() < 1e-12);
        assert!((s.lr(10) - 1e-3).abs() < 1e-12);
        assert!((s.lr(60) - (1e-5 + 0.5 * (1e-3 - 1e-5))).abs() < 1e-12);
        assert!((s.lr(110) - 1e-5).abs() < 1e-12);
        assert!((s.lr(500) - 1e-5).abs() < 1e-12);
    }
}
