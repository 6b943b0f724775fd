//! Deterministic weight initialisation: candle's CPU initialisers draw from
//! an unseeded generator, so a run would not be reproducible. Every variable
//! is re-drawn from a PCG32 stream derived from the seed and its name, so
//! adding a net never changes another's initial weights.

use bb8_data::synth::Pcg32;
use candle_core::{Result, Tensor};
use candle_nn::VarMap;

/// FNV-1a hash of a variable name, the stream of its generator.
fn name_stream(name: &str) -> u64 {
    const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;
    name.bytes().fold(FNV_OFFSET, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(FNV_PRIME)
    })
}

/// Re-initialises every variable of `vars`: tensors of rank ≥ 2 (conv and
/// linear weights) Kaiming-normal with `std = √(2 / fan_in)` (He et al. 2015,
/// for ReLU nets), rank-1 tensors (biases) to zero, except the scale and
/// running variance of batch norms (`*.bn.weight`, `*.bn.running_var`), to one.
pub fn kaiming_init(vars: &VarMap, seed: u64) -> Result<()> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| candle_core::Error::msg("var map lock poisoned"))?;
    for (name, var) in data.iter() {
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let values: Vec<f32> = if dims.len() >= 2 {
            let fan_in: usize = dims[1..].iter().product();
            let std = (2.0 / fan_in.max(1) as f64).sqrt();
            let mut rng = Pcg32::new(seed, name_stream(name));
            (0..n).map(|_| (std * rng.normal()) as f32).collect()
        } else if name.ends_with(".bn.weight") || name.ends_with(".bn.running_var") {
            vec![1.0; n]
        } else {
            vec![0.0; n]
        };
        let t = Tensor::from_vec(values, dims.as_slice(), var.device())?.to_dtype(var.dtype())?;
        var.set(&t)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarBuilder;

    #[test]
    fn same_seed_same_weights_and_he_scale() {
        let make = |seed| {
            let vm = VarMap::new();
            let _ = candle_nn::linear(
                400,
                300,
                VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
            )
            .unwrap();
            kaiming_init(&vm, seed).unwrap();
            let d = vm.data().lock().unwrap();
            d["weight"]
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        let a = make(1);
        assert_eq!(a, make(1));
        assert_ne!(a, make(2));
        let var = a.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / a.len() as f64;
        assert!((var - 2.0 / 400.0).abs() < 0.1 * 2.0 / 400.0, "{var}");
    }
}
