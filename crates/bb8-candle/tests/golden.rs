//! Golden test: the candle forward pass of every net kind (coarse and fine
//! segmentation, corner net, Direct head, range classifier, mask and colour
//! refiners) equals an independent NumPy float64 implementation to 1e-4.
//!
//! Fixtures in `tests/golden/`: `weights.safetensors` (narrow configs with the
//! presets' layer types, made by `cargo run -p bb8-candle --example
//! make_fixtures`) and `golden_io.safetensors` (inputs and expected outputs,
//! made from it by `python3 crates/bb8-candle/tests/golden/make_golden.py`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeSet;
use std::path::PathBuf;

use bb8_candle::nets::{SegNet, WindowNet, WindowNetKind};
use bb8_candle::weights::{NetConfig, WeightsFile};
use candle_core::{Device, Module, Tensor};
use safetensors::SafeTensors;

/// Largest |candle − reference| over max(1, |reference|max) (issue 4: 1e-4).
const TOL: f32 = 1e-4;

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name)
}

fn tensor(st: &SafeTensors<'_>, name: &str) -> Tensor {
    let v = st.tensor(name);
    assert!(
        v.is_ok(),
        "golden_io.safetensors lacks {name}: rerun make_golden.py"
    );
    let v = v.unwrap();
    assert_eq!(v.dtype(), safetensors::Dtype::F32);
    let data: Vec<f32> = v
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Tensor::from_vec(data, v.shape(), &Device::Cpu).unwrap()
}

#[test]
fn every_net_matches_the_numpy_reference() {
    let w = WeightsFile::read(&golden("weights.safetensors")).unwrap();
    let bytes = std::fs::read(golden("golden_io.safetensors")).unwrap();
    let io = SafeTensors::deserialize(&bytes).unwrap();
    let mut kinds = BTreeSet::new();
    for (key, cfg) in &w.meta.nets {
        let x = tensor(&io, &format!("{key}.input"));
        let want = tensor(&io, &format!("{key}.output"));
        let got = match cfg {
            NetConfig::Seg(c) => {
                kinds.insert(key.clone());
                SegNet::load(w.var_builder(key), c).unwrap().forward(&x)
            }
            NetConfig::Window(c) => {
                kinds.insert(format!("{:?}", c.kind));
                WindowNet::load(w.var_builder(key), c).unwrap().forward(&x)
            }
        }
        .unwrap();
        assert_eq!(got.dims(), want.dims(), "{key}");
        let g = got.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let e = want.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let scale = e.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        let err = g
            .iter()
            .zip(&e)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()))
            / scale;
        assert!(err <= TOL, "{key}: relative error {err:e} > {TOL:e}");
        // The outputs are not trivially small (the test would pass on zeros).
        assert!(e.iter().any(|v| v.abs() > 0.1), "{key}: degenerate outputs");
    }
    let all = [
        WindowNetKind::Corners,
        WindowNetKind::Direct,
        WindowNetKind::RangeClassifier,
        WindowNetKind::RefinerMask,
        WindowNetKind::RefinerColor,
    ];
    for k in all {
        assert!(
            kinds.contains(&format!("{k:?}")),
            "no {k:?} net in the golden set"
        );
    }
    assert!(kinds.contains("coarse") && kinds.contains("fine"));
}
