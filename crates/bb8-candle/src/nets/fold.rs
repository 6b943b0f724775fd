//! Folding the training-time batch norms of a trunk into its convolutions,
//! so that shipped weights are the plain conv → ReLU nets.
//!
//! A norm after a conv computes `γ (W x + b − μ) / √(σ² + ε) + β` with the
//! running mean μ and variance σ²; with `s = γ / √(σ² + ε)` that is the conv
//! with weight `s W` (per output channel) and bias `s (b − μ) + β`.

use candle_core::{Result, Tensor, Var};
use candle_nn::VarMap;

use super::trunk::BATCH_NORM_EPS;

/// Suffix of a batch norm's scale γ; the conv it follows has the same prefix.
const BN_WEIGHT_SUFFIX: &str = ".bn.weight";

/// The variables of `vars` with every batch norm (`P.bn.weight|bias|
/// running_mean|running_var`) folded into the conv `P.weight|bias` it
/// follows, and the norm's variables dropped. Variables of nets without norms
/// are copied unchanged.
pub fn fold_batch_norms(vars: &VarMap) -> Result<VarMap> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| candle_core::Error::msg("var map lock poisoned"))?;
    let get = |name: &str| -> Result<Tensor> {
        data.get(name)
            .map(|v| v.as_tensor().clone())
            .ok_or_else(|| candle_core::Error::msg(format!("batch-norm folding: no `{name}`")))
    };
    let mut out: Vec<(String, Tensor)> = data
        .iter()
        .filter(|(k, _)| !k.contains(".bn."))
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect();
    for name in data.keys().filter(|k| k.ends_with(BN_WEIGHT_SUFFIX)) {
        let prefix = &name[..name.len() - BN_WEIGHT_SUFFIX.len()];
        let gamma = get(name)?;
        let beta = get(&format!("{prefix}.bn.bias"))?;
        let mean = get(&format!("{prefix}.bn.running_mean"))?;
        let var = get(&format!("{prefix}.bn.running_var"))?;
        let w = get(&format!("{prefix}.weight"))?;
        let scale = (gamma / (var + BATCH_NORM_EPS)?.sqrt()?)?;
        let c_out = scale.dims1()?;
        let w_folded = w.broadcast_mul(&scale.reshape((c_out, 1, 1, 1))?)?;
        let b = match data.get(&format!("{prefix}.bias")) {
            Some(b) => b.as_tensor().clone(),
            None => mean.zeros_like()?,
        };
        let b_folded = ((b - mean)? * &scale)?.add(&beta)?;
        for (key, t) in [
            (format!("{prefix}.weight"), w_folded),
            (format!("{prefix}.bias"), b_folded),
        ] {
            match out.iter_mut().find(|(k, _)| *k == key) {
                Some(slot) => slot.1 = t,
                None => out.push((key, t)),
            }
        }
    }
    drop(data);
    let folded = VarMap::new();
    {
        let mut d = folded
            .data()
            .lock()
            .map_err(|_| candle_core::Error::msg("var map lock poisoned"))?;
        for (k, t) in out {
            d.insert(k, Var::from_tensor(&t)?);
        }
    }
    Ok(folded)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::nets::{SegNet, SegNetConfig, WindowNet, WindowNetConfig};
    use candle_core::{DType, Device, Module};
    use candle_nn::VarBuilder;

    /// Gives every variable a deterministic non-trivial value (variances > 0).
    fn scramble(vm: &VarMap) {
        for (i, (name, var)) in vm.data().lock().unwrap().iter().enumerate() {
            let n = var.elem_count();
            let vals: Vec<f32> = (0..n)
                .map(|j| {
                    let x = ((j * 7919 + i * 104_729) % 1000) as f32 / 1000.0;
                    if name.ends_with("running_var") {
                        0.5 + x
                    } else {
                        (x - 0.5) * 0.4
                    }
                })
                .collect();
            var.set(&Tensor::from_vec(vals, var.dims(), &Device::Cpu).unwrap())
                .unwrap();
        }
    }

    fn input(c: usize, h: usize, w: usize) -> Tensor {
        let n = 2 * c * h * w;
        let v: Vec<f32> = (0..n)
            .map(|i| ((i * 31) % 97) as f32 / 48.0 - 1.0)
            .collect();
        Tensor::from_vec(v, (2, c, h, w), &Device::Cpu).unwrap()
    }

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    #[test]
    fn folded_window_net_equals_normed_net_in_eval_mode() {
        let vm = VarMap::new();
        let cfg = WindowNetConfig::corners_tiny(2);
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let train = WindowNet::load_for_training(vb, &cfg).unwrap();
        scramble(&vm);
        let folded = fold_batch_norms(&vm).unwrap();
        assert!(folded
            .data()
            .lock()
            .unwrap()
            .keys()
            .all(|k| !k.contains(".bn.")));
        let vb = VarBuilder::from_varmap(&folded, DType::F32, &Device::Cpu);
        let plain = WindowNet::load(vb, &cfg).unwrap();
        let x = input(3, 64, 64);
        let a = train.forward_t(&x, false).unwrap();
        let b = plain.forward(&x).unwrap();
        let scale = a
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(scale > 1e-3, "outputs too small to compare: {scale}");
        assert!(max_abs_diff(&a, &b) <= 1e-4 * scale.max(1.0));
        // In training mode the batch statistics are used: the outputs differ.
        let c = train.forward_t(&x, true).unwrap();
        assert!(max_abs_diff(&a, &c) > 1e-4);
    }

    #[test]
    fn folded_seg_net_equals_normed_net_in_eval_mode() {
        let vm = VarMap::new();
        let cfg = SegNetConfig::fine_tiny(3);
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let train = SegNet::load_for_training(vb, &cfg).unwrap();
        scramble(&vm);
        let folded = fold_batch_norms(&vm).unwrap();
        let vb = VarBuilder::from_varmap(&folded, DType::F32, &Device::Cpu);
        let plain = SegNet::load(vb, &cfg).unwrap();
        let x = input(3, 32, 48);
        let a = train.forward_t(&x, false).unwrap();
        let b = plain.forward(&x).unwrap();
        let scale = a
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(max_abs_diff(&a, &b) <= 1e-4 * scale.max(1.0));
    }

    #[test]
    fn nets_without_norms_are_copied_unchanged() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let _ = WindowNet::load(vb, &WindowNetConfig::classifier_tiny(2)).unwrap();
        scramble(&vm);
        let folded = fold_batch_norms(&vm).unwrap();
        let a = vm.data().lock().unwrap();
        let b = folded.data().lock().unwrap();
        assert_eq!(a.len(), b.len());
        for (k, v) in a.iter() {
            assert_eq!(max_abs_diff(v.as_tensor(), b[k].as_tensor()), 0.0, "{k}");
        }
    }

    #[test]
    fn a_norm_without_its_statistics_is_an_error() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let _ = WindowNet::load_for_training(vb, &WindowNetConfig::classifier_tiny(2)).unwrap();
        vm.data().lock().unwrap().remove("trunk.0.bn.running_var");
        let e = fold_batch_norms(&vm).err().map(|e| e.to_string());
        let e = e.expect("folding a norm without its variance must fail");
        assert!(e.contains("trunk.0.bn.running_var"), "{e}");
    }
}
