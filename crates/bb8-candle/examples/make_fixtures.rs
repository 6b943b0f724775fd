//! Writes the weights-format fixtures: one tiny valid file and one file for
//! each way a weights file can be wrong.
//!
//! ```bash
//! cargo run -p bb8-candle --example make_fixtures [-- OUT_DIR]
//! ```
//! The default output folder is `weights_format/fixtures`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use bb8_candle::nets::{ConvSpec, SegNetConfig, WindowNetConfig, WindowNetKind};
use bb8_candle::weights::{
    build_net, write_weights, InputSpec, MirrorPlaneSpec, NetConfig, ObjectInfo, StoreDtype,
    SymmetryHandling, Thresholds, WeightsMeta, WindowRuleSpec, FORMAT_VERSION,
};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;

fn tiny_meta() -> WeightsMeta {
    let (min, size) = ([-10.0, -20.0, -5.0], [20.0, 40.0, 10.0]);
    let b = bb8_core::Bbox3::from_extents(min, size).expect("valid box");
    let corners_mm = b.corners().map(|c| [c.x, c.y, c.z]);
    let mut nets = BTreeMap::new();
    nets.insert(
        "coarse".to_string(),
        NetConfig::Seg(SegNetConfig {
            n_objects: 1,
            layers: vec![
                ConvSpec::c3(4, 2),
                ConvSpec::c3(4, 2),
                ConvSpec::c3(4, 2),
                ConvSpec::c3(4, 2),
            ],
            stride_px: 16,
        }),
    );
    nets.insert(
        "fine".to_string(),
        NetConfig::Seg(SegNetConfig {
            n_objects: 1,
            layers: vec![
                ConvSpec::c3_pool(4),
                ConvSpec::c3_pool(4),
                ConvSpec::c3(4, 2),
            ],
            stride_px: 8,
        }),
    );
    let window = |kind, out_dim| WindowNetConfig {
        kind,
        input_px: 16,
        layers: vec![ConvSpec::c3(4, 2), ConvSpec::c3(4, 2)],
        hidden: vec![8],
        out_dim,
    };
    nets.insert(
        "corners".into(),
        NetConfig::Window(window(WindowNetKind::Corners, 16)),
    );
    nets.insert(
        "classifier.7".into(),
        NetConfig::Window(window(WindowNetKind::RangeClassifier, 2)),
    );
    nets.insert(
        "refiner_mask.7".into(),
        NetConfig::Window(window(WindowNetKind::RefinerMask, 16)),
    );
    WeightsMeta {
        version: FORMAT_VERSION.into(),
        nets,
        objects: vec![ObjectInfo {
            obj_id: 7,
            name: "fixture-box".into(),
            bbox_min_mm: min,
            bbox_size_mm: size,
            corners_mm,
            diameter_mm: b.diagonal_mm(),
            symmetries_discrete: vec![[
                -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ]],
            symmetries_continuous: vec![],
            symmetry_handling: SymmetryHandling::TwoRanges,
            mirror_plane: Some(MirrorPlaneSpec::X),
        }],
        input: InputSpec::default(),
        window_rule: WindowRuleSpec {
            margin: 1.4,
            size_px: 16,
        },
        thresholds: Thresholds::default(),
        provenance: serde_json::json!({"command": "cargo run -p bb8-candle --example make_fixtures", "data": "random init, seed-free"}),
    }
}

fn tiny_nets(meta: &WeightsMeta) -> BTreeMap<String, VarMap> {
    meta.nets
        .iter()
        .map(|(k, cfg)| {
            let vm = VarMap::new();
            build_net(&vm, cfg).expect("fixture nets build");
            (k.clone(), vm)
        })
        .collect()
}

/// Serialises raw tensors and metadata without any checks (for broken fixtures).
fn write_raw(path: &Path, tensors: &[(String, Tensor)], meta: &HashMap<String, String>) {
    let bytes = safetensors::serialize(
        tensors.iter().map(|(n, t)| (n.as_str(), t)),
        Some(meta.clone()),
    )
    .expect("serialize");
    std::fs::write(path, bytes).expect("write fixture");
}

fn all_tensors(nets: &BTreeMap<String, VarMap>) -> Vec<(String, Tensor)> {
    let mut out = Vec::new();
    for (k, vm) in nets {
        for (n, v) in vm.data().lock().expect("lock").iter() {
            out.push((format!("{k}.{n}"), v.as_tensor().clone()));
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn main() {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../weights_format/fixtures")
        });
    std::fs::create_dir_all(&dir).expect("create fixture dir");
    let meta = tiny_meta();
    let nets = tiny_nets(&meta);
    write_weights(
        &dir.join("valid.safetensors"),
        &meta,
        &nets,
        StoreDtype::F32,
    )
    .expect("valid");
    write_weights(
        &dir.join("valid_f16.safetensors"),
        &meta,
        &nets,
        StoreDtype::F16,
    )
    .expect("valid f16");
    let good_map = meta.to_map().expect("meta map");
    let tensors = all_tensors(&nets);

    // Truncated: the valid file cut in the middle of its data.
    let valid = std::fs::read(dir.join("valid.safetensors")).expect("read valid");
    std::fs::write(
        dir.join("truncated.safetensors"),
        &valid[..valid.len() * 2 / 3],
    )
    .expect("write");
    // Not safetensors at all.
    std::fs::write(
        dir.join("garbage.safetensors"),
        b"PLY? no: this is not a weights file",
    )
    .expect("write");

    let with = |key: &str, value: &str| {
        let mut m = good_map.clone();
        m.insert(key.into(), value.into());
        m
    };
    write_raw(
        &dir.join("unknown_version.safetensors"),
        &tensors,
        &with("bb8.format_version", "2.0"),
    );
    let mut no_objects = good_map.clone();
    no_objects.remove("bb8.objects");
    write_raw(
        &dir.join("missing_metadata.safetensors"),
        &tensors,
        &no_objects,
    );
    // Inconsistent: the coarse net claims 2 objects for a 1-object set.
    let mut bad_nets = meta.nets.clone();
    if let Some(NetConfig::Seg(c)) = bad_nets.get_mut("coarse") {
        c.n_objects = 2;
    }
    write_raw(
        &dir.join("inconsistent_metadata.safetensors"),
        &tensors,
        &with("bb8.nets", &serde_json::to_string(&bad_nets).expect("json")),
    );
    // Corners stored in another order.
    let mut objs = meta.objects.clone();
    objs[0].corners_mm.swap(0, 7);
    write_raw(
        &dir.join("wrong_corner_order.safetensors"),
        &tensors,
        &with("bb8.objects", &serde_json::to_string(&objs).expect("json")),
    );

    let dev = Device::Cpu;
    let mut missing = tensors.clone();
    missing.retain(|(n, _)| n != "corners.fc.1.bias");
    write_raw(&dir.join("missing_tensor.safetensors"), &missing, &good_map);
    let mut extra = tensors.clone();
    extra.push((
        "corners.fc.9.weight".into(),
        Tensor::zeros((2, 2), DType::F32, &dev).expect("t"),
    ));
    write_raw(&dir.join("extra_tensor.safetensors"), &extra, &good_map);
    let mut shape = tensors.clone();
    for (n, t) in &mut shape {
        if n == "corners.fc.0.weight" {
            *t = Tensor::zeros((8, 5), DType::F32, &dev).expect("t");
        }
    }
    write_raw(&dir.join("wrong_shape.safetensors"), &shape, &good_map);
    let mut dtype = tensors.clone();
    for (n, t) in &mut dtype {
        if n == "coarse.head.bias" {
            *t = t.to_dtype(DType::F64).expect("t");
        }
    }
    write_raw(&dir.join("wrong_dtype.safetensors"), &dtype, &good_map);
    let mut nan = tensors.clone();
    for (n, t) in &mut nan {
        if n == "fine.head.bias" {
            *t = Tensor::new(&[f32::NAN], &dev).expect("t");
        }
    }
    write_raw(&dir.join("nan_weight.safetensors"), &nan, &good_map);
    println!("fixtures written to {}", dir.display());
}
