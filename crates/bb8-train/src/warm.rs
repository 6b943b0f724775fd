//! Where a training run's nets start: from the seeded initialisation, from an
//! earlier run's checkpoints, or from a finished weights set (for example
//! the shipped LM-O set, whose checkpoints a user does not have).
//!
//! A weights set holds the plain trunks, with the training-time batch norms
//! folded into the convolutions (see [`bb8_candle::nets::fold_batch_norms`]),
//! so a net warm-started from one trains as that plain trunk: its variables
//! are exactly the file's and its first forward equals the shipped net's.
//! Nets that start from scratch keep their norms; a net from a checkpoint
//! is the one the checkpoint holds: with norms, or the plain trunk when that
//! run was itself warm-started from a weights set.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use bb8_candle::weights::{
    build_net, build_net_for_training, AnyNet, NetConfig, WeightsFile, WeightsMeta, WindowColour,
};
use candle_core::{Result, Tensor};
use candle_nn::VarMap;

use crate::checkpoint::Checkpoint;
use crate::init::kaiming_init;

/// Where the nets of a run start.
#[derive(Debug)]
pub enum WarmStart {
    /// Every net from the seeded initialisation.
    Scratch,
    /// Each net with a `{key}.ckpt` in the folder from that checkpoint's
    /// variables (with its batch norms, or without them when the checkpoint
    /// holds a plain trunk); the others from scratch.
    Checkpoints(PathBuf),
    /// Each net the weights set has from its (folded) variables, trained
    /// without batch norms; the others from scratch.
    Weights {
        /// The file, for messages.
        path: PathBuf,
        /// The checked set.
        file: Box<WeightsFile>,
    },
}

/// A built net, its variables, and where they came from.
pub struct StartedNet {
    /// The variables (what the optimiser trains and the writer stores).
    pub vars: VarMap,
    /// The net over `vars`.
    pub net: AnyNet,
    /// Steps the warm start's source had trained it; `None`: from scratch.
    pub warm_step: Option<u64>,
    /// Whether the net has training-time batch norms (false when it starts
    /// from a weights set).
    pub with_norms: bool,
}

impl WarmStart {
    /// The provenance of the weights set this run starts from (`None` for
    /// scratch and checkpoints), to carry into the new set's: a set trained in
    /// several warm-started runs keeps the whole chain.
    pub fn provenance(&self) -> Option<&serde_json::Value> {
        match self {
            Self::Weights { file, .. } => Some(&file.meta.provenance),
            Self::Scratch | Self::Checkpoints(_) => None,
        }
    }

    /// The window colours ([`WindowColour`]) the warm-start set's window
    /// nets were trained on (`None` from scratch or checkpoints, which do not
    /// record them).
    pub fn window_colour(&self) -> Option<WindowColour> {
        match self {
            Self::Weights { file, .. } => Some(file.meta.input.window_colour),
            Self::Scratch | Self::Checkpoints(_) => None,
        }
    }

    /// The start for `source`: `None` is [`WarmStart::Scratch`], a folder
    /// [`WarmStart::Checkpoints`], a file a weights set, which is read and
    /// checked here and must be for the objects of `meta`, in its order (the
    /// nets' output heads follow that order).
    pub fn open(source: Option<&Path>, meta: &WeightsMeta) -> Result<Self> {
        let Some(path) = source else {
            return Ok(Self::Scratch);
        };
        if path.is_dir() {
            return Ok(Self::Checkpoints(path.to_path_buf()));
        }
        if !path.is_file() {
            candle_core::bail!(
                "{}: --warm-start is neither a checkpoint folder nor a weights file",
                path.display()
            );
        }
        let file = WeightsFile::read(path)
            .map_err(|e| candle_core::Error::msg(format!("warm start: {e}")))?;
        let ids = |m: &WeightsMeta| m.objects.iter().map(|o| o.obj_id).collect::<Vec<_>>();
        if ids(&file.meta) != ids(meta) {
            candle_core::bail!(
                "{}: the weights set is for objects {:?}, this run trains {:?}",
                path.display(),
                ids(&file.meta),
                ids(meta)
            );
        }
        Ok(Self::Weights {
            path: path.to_path_buf(),
            file: Box::new(file),
        })
    }

    /// Builds net `key` of architecture `cfg`, initialised with `seed`, then
    /// overwritten from the warm start where it has the net. A weights set
    /// whose net `key` has another architecture is an error.
    pub fn build(&self, key: &str, cfg: &NetConfig, seed: u64) -> Result<StartedNet> {
        let msg = |e: bb8_candle::Error| candle_core::Error::msg(e.to_string());
        if let Self::Weights { path, file } = self {
            if let Some(their) = file.meta.nets.get(key) {
                if their != cfg {
                    candle_core::bail!(
                        "{}: its net `{key}` has another architecture than this run's",
                        path.display()
                    );
                }
                let vars = VarMap::new();
                let net = build_net(&vars, cfg).map_err(msg)?;
                set_net_variables(&vars, file.tensors(), key)
                    .map_err(|e| candle_core::Error::msg(format!("{}: {e}", path.display())))?;
                return Ok(StartedNet {
                    vars,
                    net,
                    warm_step: Some(chain_steps(&file.meta.provenance, key)),
                    with_norms: false,
                });
            }
        }
        let checkpoint = match self {
            Self::Checkpoints(dir) => {
                Some(Checkpoint::new(dir.join(format!("{key}.ckpt")))).filter(Checkpoint::exists)
            }
            _ => None,
        };
        if let Some(from) = &checkpoint {
            // A run warm-started from a weights set checkpoints the plain trunk.
            let vars = VarMap::new();
            let net = build_net(&vars, cfg).map_err(msg)?;
            if holds_exactly(&vars, &from.variable_names()?)? {
                let step = from.load_variables(&vars)?;
                return Ok(StartedNet {
                    vars,
                    net,
                    warm_step: Some(step),
                    with_norms: false,
                });
            }
        }
        let vars = VarMap::new();
        let net = build_net_for_training(&vars, cfg).map_err(msg)?;
        kaiming_init(&vars, seed)?;
        let warm_step = checkpoint
            .map(|from| from.load_variables(&vars))
            .transpose()?;
        Ok(StartedNet {
            vars,
            net,
            warm_step,
            with_norms: true,
        })
    }
}

/// Steps of net `key` in the run that wrote `provenance` (a weights set's)
/// and the runs before it, 0 when it does not say: that run's `steps` plus,
/// when it was warm-started from a weights file, the file's own (its
/// `warm_start_provenance`, walked down the chain, as sets written before
/// `total_steps` recorded only the last run's steps there); otherwise its
/// `total_steps` (a start from checkpoints, whose steps it counts), or in
/// sets written before that field its `steps` plus its `warm_start_steps`.
fn chain_steps(provenance: &serde_json::Value, key: &str) -> u64 {
    let field = |name: &str| {
        provenance
            .get(name)
            .and_then(|s| s.get(key))
            .and_then(serde_json::Value::as_u64)
    };
    let own = field("steps").unwrap_or(0);
    match provenance.get("warm_start_provenance") {
        Some(earlier) if earlier.is_object() => own + chain_steps(earlier, key),
        _ => field("total_steps").unwrap_or(own + field("warm_start_steps").unwrap_or(0)),
    }
}

/// Whether `names` are exactly the variables of `vars`.
fn holds_exactly(vars: &VarMap, names: &[String]) -> Result<bool> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| candle_core::Error::msg("var map lock poisoned"))?;
    Ok(data.len() == names.len() && names.iter().all(|n| data.contains_key(n)))
}

/// Sets every variable of `vars` from the tensor `{key}.{name}` of `all`;
/// each must be there with the variable's shape.
fn set_net_variables(vars: &VarMap, all: &HashMap<String, Tensor>, key: &str) -> Result<()> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| candle_core::Error::msg("var map lock poisoned"))?;
    for (name, var) in data.iter() {
        let full = format!("{key}.{name}");
        let t = all
            .get(&full)
            .ok_or_else(|| candle_core::Error::msg(format!("no tensor `{full}`")))?;
        if t.dims() != var.dims() {
            candle_core::bail!(
                "`{full}` has shape {:?}, the net has {:?}",
                t.dims(),
                var.dims()
            );
        }
        var.set(&t.to_dtype(var.dtype())?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::chain_steps;
    use serde_json::json;

    /// A chain of runs: the last two record `total_steps`, the one below
    /// them (written before that field) only its own steps, so its
    /// successors' totals missed the runs under it; the walk adds them all.
    #[test]
    fn steps_are_counted_down_the_whole_chain() {
        let oldest = json!({"steps": {"corners": 300}, "warm_start_steps": {"corners": 200}});
        let legacy = json!({"steps": {"corners": 1000}, "warm_start_steps": {"corners": 300},
                            "warm_start_provenance": oldest});
        let newer = json!({"steps": {"corners": 50}, "total_steps": {"corners": 1050},
                           "warm_start_provenance": legacy});
        let last = json!({"steps": {"corners": 7, "coarse": 2}, "total_steps": {"corners": 1057},
                          "warm_start_provenance": newer});
        // 7 + 50 + 1000 + (300 + 200 from a checkpoint start).
        assert_eq!(chain_steps(&last, "corners"), 1557);
        assert_eq!(chain_steps(&last, "coarse"), 2);
        assert_eq!(chain_steps(&last, "fine"), 0);
        // A run from checkpoints: its recorded total.
        let ckpt = json!({"steps": {"corners": 5}, "total_steps": {"corners": 25},
                          "warm_start_steps": {"corners": 20}});
        assert_eq!(chain_steps(&ckpt, "corners"), 25);
        assert_eq!(chain_steps(&json!({}), "corners"), 0);
    }
}
