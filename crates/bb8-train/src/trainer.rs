//! The generic training loop: batches made on a second thread (so synthesis
//! overlaps the forward/backward pass), AdamW with a cosine schedule,
//! periodic checkpoints and resume, a progress bar with loss, rate and ETA.
//!
//! Batches are a pure function of the step index, so a run is deterministic
//! for a seed and a resumed run sees exactly the batches it would have seen.

use std::io::IsTerminal;
use std::sync::mpsc::sync_channel;
use std::time::Instant;

use candle_core::{Result, Tensor};
use candle_nn::VarMap;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::checkpoint::{Checkpoint, Progress};
use crate::optim::{AdamW, AdamWParams, CosineSchedule};

/// Batches waiting in the queue between the synthesis thread and the trainer.
const PREFETCH_BATCHES: usize = 3;
/// Smoothing of the displayed loss (exponential moving average weight).
const LOSS_EMA: f64 = 0.05;
/// When stderr is not a terminal (a run under `nohup`, CI), one progress line
/// is printed every this many steps instead of the bar.
pub const LOG_EVERY_STEPS: u64 = 100;

/// One training batch: the net input and what the loss compares it with.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Net input `[n, c, h, w]`.
    pub input: Tensor,
    /// Loss target (dense values, or u32 labels for the classifier).
    pub target: Tensor,
    /// Per-element weights of the target (1 where it counts), or `None`.
    pub weight: Option<Tensor>,
}

/// How long and how to train.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// A name for the progress bar and messages (e.g. "corners").
    pub name: String,
    /// Total optimiser steps.
    pub steps: u64,
    /// Learning-rate schedule.
    pub schedule: CosineSchedule,
    /// AdamW parameters (its `lr` is overwritten by the schedule).
    pub adamw: AdamWParams,
    /// Save a checkpoint every this many steps (0: never).
    pub checkpoint_every: u64,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopReport {
    /// Steps taken in this call (excluding those restored from a checkpoint).
    pub steps_run: u64,
    /// The step the run resumed from (0 for a fresh run).
    pub resumed_from: u64,
    /// Smoothed training loss at the end (restored from the checkpoint
    /// when this call had no step left to take).
    pub final_loss: f64,
    /// Wall time of this call \[s\].
    pub seconds: f64,
    /// Wall time of the whole run, this call and every resumed part before it \[s\].
    pub total_seconds: f64,
}

impl LoopReport {
    /// The report of a net taken over from a warm start without training: no step, no
    /// time, no loss (NaN).
    pub fn untouched() -> Self {
        Self {
            steps_run: 0,
            resumed_from: 0,
            final_loss: f64::NAN,
            seconds: 0.0,
            total_seconds: 0.0,
        }
    }
}

/// Trains the variables in `vars` by minimising `loss(batch)` over batches
/// `make_batch(step)`. With `checkpoint`, resumes from it when it exists and
/// saves it periodically and at the end. `config_json` identifies the run:
/// a checkpoint of another config is refused.
pub fn train_loop<B, L>(
    vars: &VarMap,
    make_batch: B,
    loss: L,
    cfg: &LoopConfig,
    checkpoint: Option<&Checkpoint>,
    config_json: &str,
) -> Result<LoopReport>
where
    B: Fn(u64) -> Result<Batch> + Sync,
    L: Fn(&Batch) -> Result<Tensor>,
{
    let named: Vec<(String, candle_core::Var)> = {
        let data = vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::msg("var map lock poisoned"))?;
        let mut v: Vec<_> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let mut opt = AdamW::new(&named, cfg.adamw)?;
    let restored = match checkpoint {
        Some(c) if c.exists() => c.load(vars, &mut opt, config_json)?,
        _ => Progress {
            step: 0,
            seconds: 0.0,
            loss: f64::NAN,
        },
    };
    let start = restored.step;
    let t0 = Instant::now();
    let seconds_so_far = || restored.seconds + t0.elapsed().as_secs_f64();
    let bar = progress_bar(&cfg.name, cfg.steps, start);
    let log_lines = bar.is_hidden() && !cfg!(test);
    let mut ema = restored.loss;
    let result = std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = sync_channel::<Result<Batch>>(PREFETCH_BATCHES);
        let make = &make_batch;
        let total = cfg.steps;
        scope.spawn(move || {
            for step in start..total {
                if tx.send(make(step)).is_err() {
                    break; // the trainer stopped early
                }
            }
        });
        for step in start..cfg.steps {
            let batch = rx
                .recv()
                .map_err(|_| candle_core::Error::msg("batch thread ended early"))??;
            opt.params.lr = cfg.schedule.lr(step);
            let l = loss(&batch)?;
            let value = l.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()?;
            if !value.is_finite() {
                candle_core::bail!("{}: loss became {value} at step {step}", cfg.name)
            }
            opt.step(&l.backward()?)?;
            ema = if ema.is_nan() {
                value
            } else {
                (1.0 - LOSS_EMA) * ema + LOSS_EMA * value
            };
            bar.set_position(step + 1);
            bar.set_message(format!("loss {ema:.5} lr {:.2e}", opt.params.lr));
            if log_lines && (step + 1) % LOG_EVERY_STEPS == 0 {
                let per_step = t0.elapsed().as_secs_f64() / (step + 1 - start) as f64;
                eprintln!(
                    "{} {}/{} loss {ema:.5} lr {:.2e} {per_step:.3} s/step eta {:.0} min",
                    cfg.name,
                    step + 1,
                    cfg.steps,
                    opt.params.lr,
                    per_step * (cfg.steps - step - 1) as f64 / 60.0
                );
            }
            if let Some(c) = checkpoint {
                if cfg.checkpoint_every > 0 && (step + 1) % cfg.checkpoint_every == 0 {
                    c.save(vars, &opt, config_json, seconds_so_far(), ema)?;
                }
            }
        }
        Ok(())
    });
    bar.finish_and_clear();
    result?;
    // A run with no step left (resumed from a finished checkpoint) adds no time.
    let total_seconds = if start < cfg.steps {
        seconds_so_far()
    } else {
        restored.seconds
    };
    if let Some(c) = checkpoint {
        if start < cfg.steps {
            c.save(vars, &opt, config_json, total_seconds, ema)?;
        }
    }
    Ok(LoopReport {
        steps_run: cfg.steps.saturating_sub(start),
        resumed_from: start,
        final_loss: ema,
        seconds: total_seconds - restored.seconds,
        total_seconds,
    })
}

fn progress_bar(name: &str, total: u64, start: u64) -> ProgressBar {
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    if let Ok(style) = ProgressStyle::with_template(
        "{prefix:>10} [{bar:30}] {pos}/{len} {per_sec} eta {eta} {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(name.to_string());
    bar.set_position(start);
    bar
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Module};
    use candle_nn::VarBuilder;

    /// A linear regression y = 2x − 1 learnt from batches that depend only on the step.
    fn regression_batch(step: u64) -> Result<Batch> {
        let xs: Vec<f32> = (0..16)
            .map(|i| ((step * 16 + i) % 37) as f32 / 37.0 - 0.5)
            .collect();
        let ys: Vec<f32> = xs.iter().map(|x| 2.0 * x - 1.0).collect();
        Ok(Batch {
            input: Tensor::from_vec(xs, (16, 1), &Device::Cpu)?,
            target: Tensor::from_vec(ys, (16, 1), &Device::Cpu)?,
            weight: None,
        })
    }

    fn cfg(steps: u64) -> LoopConfig {
        LoopConfig {
            name: "test".into(),
            steps,
            schedule: CosineSchedule {
                peak_lr: 0.05,
                final_lr: 0.001,
                warmup_steps: 5,
                total_steps: steps,
            },
            adamw: AdamWParams {
                weight_decay: 0.0,
                ..Default::default()
            },
            checkpoint_every: 10,
        }
    }

    fn run(steps: u64, ckpt: Option<&Checkpoint>) -> (VarMap, LoopReport) {
        let vm = VarMap::new();
        let lin = candle_nn::linear(1, 1, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))
            .unwrap();
        crate::init::kaiming_init(&vm, 5).unwrap();
        let report = train_loop(
            &vm,
            regression_batch,
            |b| candle_nn::loss::mse(&lin.forward(&b.input)?, &b.target),
            &cfg(steps),
            ckpt,
            "{\"test\":1}",
        )
        .unwrap();
        (vm, report)
    }

    /// Every variable's values, in name order.
    fn var_values(vm: &VarMap) -> Vec<f32> {
        let d = vm.data().lock().unwrap();
        let mut keys: Vec<_> = d.keys().cloned().collect();
        keys.sort();
        keys.iter()
            .flat_map(|k| {
                d[k].as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            })
            .collect()
    }

    #[test]
    fn learns_a_line() {
        let (_, r) = run(300, None);
        assert!(r.final_loss < 1e-3, "{r:?}");
    }

    #[test]
    fn resumed_run_equals_an_uninterrupted_one() {
        let dir = std::env::temp_dir().join(format!("bb8-train-resume-{}", std::process::id()));
        let ckpt = Checkpoint::new(dir.join("lin.ckpt"));
        // Interrupted: 40 steps, then the same config continued to 100.
        let vm_a = VarMap::new();
        let lin_a = candle_nn::linear(
            1,
            1,
            VarBuilder::from_varmap(&vm_a, DType::F32, &Device::Cpu),
        )
        .unwrap();
        crate::init::kaiming_init(&vm_a, 5).unwrap();
        let loss_a = |b: &Batch| candle_nn::loss::mse(&lin_a.forward(&b.input)?, &b.target);
        let mut c = cfg(100);
        c.steps = 40;
        c.schedule.total_steps = 100;
        train_loop(
            &vm_a,
            regression_batch,
            loss_a,
            &c,
            Some(&ckpt),
            "{\"test\":2}",
        )
        .unwrap();
        let vm_b = VarMap::new();
        let lin_b = candle_nn::linear(
            1,
            1,
            VarBuilder::from_varmap(&vm_b, DType::F32, &Device::Cpu),
        )
        .unwrap();
        crate::init::kaiming_init(&vm_b, 5).unwrap();
        let loss_b = |b: &Batch| candle_nn::loss::mse(&lin_b.forward(&b.input)?, &b.target);
        let r = train_loop(
            &vm_b,
            regression_batch,
            loss_b,
            &cfg(100),
            Some(&ckpt),
            "{\"test\":2}",
        )
        .unwrap();
        assert_eq!(r.resumed_from, 40);
        let (vm_full, _) = run(100, None);
        assert_eq!(var_values(&vm_b), var_values(&vm_full));
        // Another config refuses the checkpoint.
        let vm_c = VarMap::new();
        let lin_c = candle_nn::linear(
            1,
            1,
            VarBuilder::from_varmap(&vm_c, DType::F32, &Device::Cpu),
        )
        .unwrap();
        crate::init::kaiming_init(&vm_c, 5).unwrap();
        let loss_c = |b: &Batch| candle_nn::loss::mse(&lin_c.forward(&b.input)?, &b.target);
        assert!(train_loop(
            &vm_c,
            regression_batch,
            loss_c,
            &cfg(100),
            Some(&ckpt),
            "{\"other\":1}"
        )
        .is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_warm_start_takes_the_variables_and_not_the_run() {
        let dir = std::env::temp_dir().join(format!("bb8-train-warm-{}", std::process::id()));
        let ckpt = Checkpoint::new(dir.join("lin.ckpt"));
        let (vm_a, _) = run(30, Some(&ckpt));
        // Another run's config: resuming refuses it, a warm start takes its variables.
        let vm_b = VarMap::new();
        let _lin = candle_nn::linear(
            1,
            1,
            VarBuilder::from_varmap(&vm_b, DType::F32, &Device::Cpu),
        )
        .unwrap();
        crate::init::kaiming_init(&vm_b, 9).unwrap();
        assert_ne!(var_values(&vm_b), var_values(&vm_a));
        assert_eq!(ckpt.load_variables(&vm_b).unwrap(), 30);
        assert_eq!(var_values(&vm_b), var_values(&vm_a));
        // A net of another shape is refused, naming the variable.
        let vm_c = VarMap::new();
        let _wide = candle_nn::linear(
            2,
            1,
            VarBuilder::from_varmap(&vm_c, DType::F32, &Device::Cpu),
        )
        .unwrap();
        let e = ckpt.load_variables(&vm_c).unwrap_err().to_string();
        assert!(e.contains("weight") && e.contains("shape"), "{e}");
        // A missing file is an error, not a fresh start.
        assert!(Checkpoint::new(dir.join("none.ckpt"))
            .load_variables(&vm_b)
            .is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
