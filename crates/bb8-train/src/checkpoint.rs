//! Training checkpoints: the variables of a net, its optimiser state and the
//! step, in one safetensors file written atomically, so that a run that is
//! stopped (a developer session lasts 3 hours) resumes where it was.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;

use crate::optim::AdamW;

/// Metadata key for the step.
const STEP_KEY: &str = "bb8.train.step";
/// Metadata key for the training config, to refuse resuming a different run.
const CONFIG_KEY: &str = "bb8.train.config";
/// Metadata key for the wall time spent training so far \[s\], over all resumes.
const SECONDS_KEY: &str = "bb8.train.seconds";
/// Metadata key for the smoothed training loss at the checkpoint.
const LOSS_KEY: &str = "bb8.train.loss";
/// Prefix of optimiser-state tensors.
const OPT_PREFIX: &str = "__opt__.";
/// Largest safetensors header read for [`Checkpoint::variable_names`]
/// (the safetensors crate's own limit).
const MAX_HEADER_BYTES: u64 = 100_000_000;

/// Where a run stood when its checkpoint was written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Optimiser steps taken.
    pub step: u64,
    /// Wall time spent training, summed over every resumed part \[s\].
    pub seconds: f64,
    /// Smoothed training loss (NaN before the first step).
    pub loss: f64,
}

/// A checkpoint file for one net.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    path: PathBuf,
}

impl Checkpoint {
    /// The checkpoint at `path` (it need not exist yet).
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into() }
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether a checkpoint exists.
    pub fn exists(&self) -> bool {
        self.path.exists()
    }

    /// Saves `vars`, the optimiser state (with its step), `config_json`, the
    /// training time so far `seconds` \[s\] and the smoothed `loss`
    /// (temporary file, then rename).
    pub fn save(
        &self,
        vars: &VarMap,
        opt: &AdamW,
        config_json: &str,
        seconds: f64,
        loss: f64,
    ) -> candle_core::Result<()> {
        let mut tensors: Vec<(String, Tensor)> = Vec::new();
        {
            let data = vars
                .data()
                .lock()
                .map_err(|_| candle_core::Error::msg("var map lock poisoned"))?;
            for (n, v) in data.iter() {
                tensors.push((n.clone(), v.as_tensor().clone()));
            }
        }
        for (n, t) in opt.state_tensors() {
            tensors.push((format!("{OPT_PREFIX}{n}"), t));
        }
        tensors.sort_by(|a, b| a.0.cmp(&b.0));
        let mut meta = HashMap::new();
        meta.insert(STEP_KEY.to_string(), opt.step.to_string());
        meta.insert(CONFIG_KEY.to_string(), config_json.to_string());
        meta.insert(SECONDS_KEY.to_string(), seconds.to_string());
        meta.insert(LOSS_KEY.to_string(), loss.to_string());
        let bytes =
            safetensors::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), Some(meta))
                .map_err(|e| candle_core::Error::msg(format!("{}: {e}", self.path.display())))?;
        if let Some(dir) = self.path.parent() {
            std::fs::create_dir_all(dir)
                .map_err(|e| candle_core::Error::msg(format!("{}: {e}", dir.display())))?;
        }
        let tmp = self.path.with_extension("partial");
        std::fs::write(&tmp, bytes)
            .map_err(|e| candle_core::Error::msg(format!("{}: {e}", tmp.display())))?;
        std::fs::rename(&tmp, &self.path)
            .map_err(|e| candle_core::Error::msg(format!("{}: {e}", self.path.display())))
    }

    /// The names of the net variables the checkpoint holds (not its
    /// optimiser state), read from its header alone: which net it is for (a
    /// plain trunk, or one with training-time batch norms).
    pub fn variable_names(&self) -> candle_core::Result<Vec<String>> {
        use std::io::Read;
        let io = |e: std::io::Error| self.error(e.to_string());
        let mut file = std::fs::File::open(&self.path).map_err(io)?;
        let mut len = [0u8; 8];
        file.read_exact(&mut len).map_err(io)?;
        let len = u64::from_le_bytes(len);
        if len > MAX_HEADER_BYTES {
            return Err(self.error(format!("a {len}-byte header is no checkpoint's")));
        }
        let mut header = Vec::new();
        file.take(len).read_to_end(&mut header).map_err(io)?;
        let entries: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&header).map_err(|e| self.error(e.to_string()))?;
        Ok(entries
            .into_iter()
            .map(|(name, _)| name)
            .filter(|n| n != "__metadata__" && !n.starts_with(OPT_PREFIX))
            .collect())
    }

    /// Loads only the net's variables of a checkpoint into `vars` (which must
    /// already hold every variable, with the same shapes), whatever run wrote
    /// it, and returns the step it had reached: the warm start of a longer
    /// training from an earlier run's net. Its optimiser state is left out, so
    /// the new run starts its own schedule.
    pub fn load_variables(&self, vars: &VarMap) -> candle_core::Result<u64> {
        let bytes = std::fs::read(&self.path)
            .map_err(|e| candle_core::Error::msg(format!("{}: {e}", self.path.display())))?;
        let (step, _) = self.read_header(&bytes)?;
        let all = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
        self.set_variables(vars, &all)?;
        Ok(step)
    }

    /// The step and metadata of checkpoint bytes.
    fn read_header(&self, bytes: &[u8]) -> candle_core::Result<(u64, HashMap<String, String>)> {
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| self.error(e.to_string()))?;
        let meta = header.metadata().clone().unwrap_or_default();
        let step: u64 = meta
            .get(STEP_KEY)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| self.error("no step in checkpoint".into()))?;
        Ok((step, meta))
    }

    /// An error naming this checkpoint's file.
    fn error(&self, what: String) -> candle_core::Error {
        candle_core::Error::msg(format!("{}: {what}", self.path.display()))
    }

    /// Sets every variable of `vars` from the non-optimiser tensors of `all`,
    /// which must match them one to one in names and shapes.
    fn set_variables(
        &self,
        vars: &VarMap,
        all: &HashMap<String, Tensor>,
    ) -> candle_core::Result<()> {
        let mut data = vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::msg("var map lock poisoned"))?;
        for (n, t) in all {
            if n.starts_with(OPT_PREFIX) {
                continue;
            }
            let Some(v) = data.get_mut(n) else {
                return Err(self.error(format!("unknown variable `{n}`")));
            };
            if v.dims() != t.dims() {
                return Err(self.error(format!(
                    "`{n}` has shape {:?}, net has {:?}",
                    t.dims(),
                    v.dims()
                )));
            }
            v.set(&t.to_dtype(v.dtype())?)?;
        }
        if let Some(missing) = data.keys().find(|k| !all.contains_key(*k)) {
            return Err(self.error(format!("checkpoint lacks `{missing}`")));
        }
        Ok(())
    }

    /// Loads a checkpoint into `vars` (which must already hold every variable,
    /// as after building the net) and `opt`; returns where the run stood.
    /// Refuses a checkpoint written for another config. Checkpoints without
    /// time and loss (older files) resume with 0 s and a NaN loss.
    pub fn load(
        &self,
        vars: &VarMap,
        opt: &mut AdamW,
        config_json: &str,
    ) -> candle_core::Result<Progress> {
        let bytes = std::fs::read(&self.path)
            .map_err(|e| candle_core::Error::msg(format!("{}: {e}", self.path.display())))?;
        let (step, meta) = self.read_header(&bytes)?;
        if meta.get(CONFIG_KEY).map(String::as_str) != Some(config_json) {
            return Err(self.error("checkpoint was written by a run with another config; remove it or use the same options".into()));
        }
        let all = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
        self.set_variables(vars, &all)?;
        let mut opt_state = HashMap::new();
        for (n, t) in &all {
            if let Some(s) = n.strip_prefix(OPT_PREFIX) {
                opt_state.insert(s.to_string(), t.to_dtype(DType::F32)?);
            }
        }
        opt.load_state(&opt_state, step)?;
        let number = |key: &str, default: f64| -> f64 {
            meta.get(key)
                .and_then(|s| s.parse::<f64>().ok())
                .unwrap_or(default)
        };
        let seconds = number(SECONDS_KEY, 0.0);
        if !(seconds.is_finite() && seconds >= 0.0) {
            return Err(self.error(format!("training time {seconds} s is not a duration")));
        }
        Ok(Progress {
            step,
            seconds,
            loss: number(LOSS_KEY, f64::NAN),
        })
    }
}
