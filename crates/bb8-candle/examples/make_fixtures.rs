//! Writes the weights-format fixtures: tiny valid files (format 1.1 with an
//! object mesh, and a 1.0 file without one) and one file for each way a
//! weights file can be wrong; and the weights of the golden test
//! (`crates/bb8-candle/tests/golden/weights.safetensors`, every net kind in
//! narrow configs, read by `tests/golden/make_golden.py`).
//!
//! ```bash
//! cargo run -p bb8-candle --example make_fixtures [-- OUT_DIR [GOLDEN_DIR]]
//! ```
//! The default output folders are `weights_format/fixtures` and
//! `crates/bb8-candle/tests/golden`. Weights are drawn from a seeded
//! generator, so a rerun writes the same tensors (the safetensors writer may
//! order the metadata keys differently).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use bb8_candle::mesh::ObjectMesh;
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
    nets.insert(
        "refiner_color.7".into(),
        NetConfig::Window(window(WindowNetKind::RefinerColor, 16)),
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
        verifier: None,
    }
}

/// SplitMix64 (Steele et al. 2014): a seeded stream for the fixture weights.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1).
    fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// Builds the nets and gives every variable seeded values: weights uniform
/// with He's variance 2 / fan_in (activations keep their scale through the
/// ReLU layers), biases uniform in ±0.1 (non-zero, so the golden test sees them).
fn tiny_nets(meta: &WeightsMeta, seed: u64) -> BTreeMap<String, VarMap> {
    meta.nets
        .iter()
        .map(|(k, cfg)| {
            let vm = VarMap::new();
            build_net(&vm, cfg).expect("fixture nets build");
            {
                let data = vm.data().lock().expect("lock");
                let mut names: Vec<&String> = data.keys().collect();
                names.sort();
                for name in names {
                    let var = &data[name];
                    let dims = var.dims().to_vec();
                    let n: usize = dims.iter().product();
                    let h = format!("{k}.{name}").bytes().fold(seed, |h, b| {
                        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
                    });
                    let mut rng = SplitMix(h);
                    let bound = if dims.len() >= 2 {
                        let fan_in: usize = dims[1..].iter().product();
                        (6.0 / fan_in as f64).sqrt()
                    } else {
                        0.1
                    };
                    let v: Vec<f32> = (0..n).map(|_| (rng.uniform() * bound) as f32).collect();
                    var.set(&Tensor::from_vec(v, dims.as_slice(), &Device::Cpu).expect("t"))
                        .expect("set");
                }
            }
            (k.clone(), vm)
        })
        .collect()
}

/// The fixture object's mesh: its own 3D box, 8 vertices and 12 outward
/// (counter-clockwise) triangles, one colour per corner.
fn box_mesh(meta: &WeightsMeta) -> ObjectMesh {
    let o = &meta.objects[0];
    let v: Vec<[f32; 3]> = o
        .corners_mm
        .iter()
        .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
        .collect();
    // Corner i has x max if bit 2, y max if bit 1, z max if bit 0.
    #[rustfmt::skip]
    let faces = vec![
        [0, 1, 3], [0, 3, 2], // x min
        [4, 6, 7], [4, 7, 5], // x max
        [0, 4, 5], [0, 5, 1], // y min
        [2, 3, 7], [2, 7, 6], // y max
        [0, 2, 6], [0, 6, 4], // z min
        [1, 5, 7], [1, 7, 3], // z max
    ];
    let colors = (0..8u8)
        .map(|i| [40 + 25 * i, 200 - 20 * i, if i % 2 == 0 { 60 } else { 180 }])
        .collect();
    ObjectMesh::new(o.obj_id, v, faces, Some(colors)).expect("box mesh")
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
    let nets = tiny_nets(&meta, 7);
    let mesh = box_mesh(&meta);
    let meshes: BTreeMap<u32, ObjectMesh> = [(7, mesh.clone())].into();
    write_weights(
        &dir.join("valid.safetensors"),
        &meta,
        &nets,
        &meshes,
        StoreDtype::F32,
    )
    .expect("valid");
    write_weights(
        &dir.join("valid_f16.safetensors"),
        &meta,
        &nets,
        &meshes,
        StoreDtype::F16,
    )
    .expect("valid f16");
    // A format 1.0 file: no meshes (it loads; refinement is unavailable).
    let v10 = WeightsMeta {
        version: "1.0".into(),
        ..meta.clone()
    };
    write_weights(
        &dir.join("valid_v1_0_no_mesh.safetensors"),
        &v10,
        &nets,
        &BTreeMap::new(),
        StoreDtype::F32,
    )
    .expect("valid 1.0");
    let good_map = meta.to_map().expect("meta map");
    let tensors = all_tensors(&nets);
    write_mesh_fixtures(&dir, &tensors, &good_map, &mesh);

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

    // A candidate verifier (made-up coefficients) over the seven features
    // of the files before `edge_support` (which still load), and one over
    // features this build does not compute.
    let mut verifier = bb8_candle::verify::Verifier::new(
        [4.0, -1.0, 6.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        -4.0,
        serde_json::json!({"data": "made up for the fixture"}),
    );
    verifier.features.truncate(7);
    verifier.weights.truncate(7);
    let verifier_json = |v: &bb8_candle::verify::Verifier| serde_json::to_string(v).expect("json");
    write_weights(
        &dir.join("valid_verifier.safetensors"),
        &WeightsMeta {
            verifier: Some(verifier.clone()),
            ..meta.clone()
        },
        &nets,
        &meshes,
        StoreDtype::F32,
    )
    .expect("valid with a verifier");
    let mut unknown_feature = verifier.clone();
    unknown_feature.features[2] = "area_px".into();
    write_raw(
        &dir.join("bad_verifier.safetensors"),
        &tensors,
        &with("bb8.verifier", &verifier_json(&unknown_feature)),
    );
    // A verifier in a file without meshes (its features render the poses).
    write_raw(
        &dir.join("verifier_without_mesh.safetensors"),
        &tensors,
        &with("bb8.verifier", &verifier_json(&verifier)),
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

    let golden = std::env::args()
        .nth(2)
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden"));
    std::fs::create_dir_all(&golden).expect("create golden dir");
    let gm = golden_meta();
    write_weights(
        &golden.join("weights.safetensors"),
        &gm,
        &tiny_nets(&gm, 11),
        &BTreeMap::new(),
        StoreDtype::F32,
    )
    .expect("golden weights");
    println!("golden weights written to {}", golden.display());
}

/// Named tensors, as written.
type Named = Vec<(String, Tensor)>;

/// One broken file per way a mesh can be wrong; every other tensor is valid.
fn write_mesh_fixtures(
    dir: &Path,
    tensors: &[(String, Tensor)],
    meta: &HashMap<String, String>,
    mesh: &ObjectMesh,
) {
    let dev = Device::Cpu;
    let parts = mesh.to_tensors(7).expect("mesh tensors");
    let with_parts = |edit: &dyn Fn(&mut Named)| {
        let mut p = parts.clone();
        edit(&mut p);
        let mut all = tensors.to_vec();
        all.extend(p);
        all
    };
    let set = |p: &mut Named, name: &str, t: Tensor| {
        for (n, v) in p.iter_mut() {
            if n == name {
                *v = t.clone();
            }
        }
    };
    let faces = mesh.faces().concat();
    let verts = mesh.vertices_mm().concat();
    let cases: Vec<(&str, Named)> = vec![
        (
            "mesh_index_out_of_range",
            with_parts(&|p| {
                let mut f = faces.clone();
                f[10] = 8;
                set(
                    p,
                    "mesh.7.faces",
                    Tensor::from_vec(f, (12, 3), &dev).expect("t"),
                );
            }),
        ),
        (
            "mesh_nan_vertex",
            with_parts(&|p| {
                let mut v = verts.clone();
                v[4] = f32::NAN;
                set(
                    p,
                    "mesh.7.vertices_mm",
                    Tensor::from_vec(v, (8, 3), &dev).expect("t"),
                );
            }),
        ),
        (
            "mesh_empty",
            with_parts(&|p| {
                let f: Vec<u32> = vec![];
                set(
                    p,
                    "mesh.7.faces",
                    Tensor::from_vec(f, (0, 3), &dev).expect("t"),
                );
            }),
        ),
        (
            "mesh_wrong_dtype",
            with_parts(&|p| {
                let f: Vec<f32> = faces.iter().map(|&i| i as f32).collect();
                set(
                    p,
                    "mesh.7.faces",
                    Tensor::from_vec(f, (12, 3), &dev).expect("t"),
                );
            }),
        ),
        (
            "mesh_bad_shape",
            with_parts(&|p| {
                let c = vec![0u8; 7 * 3];
                set(
                    p,
                    "mesh.7.colors",
                    Tensor::from_vec(c, (7, 3), &dev).expect("t"),
                );
            }),
        ),
        (
            "mesh_missing_faces",
            with_parts(&|p| p.retain(|(n, _)| n != "mesh.7.faces")),
        ),
        (
            "mesh_unknown_object",
            with_parts(&|p| {
                for (n, _) in p.iter_mut() {
                    *n = n.replace("mesh.7.", "mesh.99.");
                }
            }),
        ),
        (
            "mesh_unknown_part",
            with_parts(&|p| {
                p.push((
                    "mesh.7.normals".into(),
                    Tensor::zeros((8, 3), DType::F32, &dev).expect("t"),
                ));
            }),
        ),
        (
            "mesh_wrong_units",
            with_parts(&|p| {
                // The box in micrometres: a unit mix-up.
                let v: Vec<f32> = verts.iter().map(|x| x * 1000.0).collect();
                set(
                    p,
                    "mesh.7.vertices_mm",
                    Tensor::from_vec(v, (8, 3), &dev).expect("t"),
                );
            }),
        ),
    ];
    for (name, t) in cases {
        write_raw(&dir.join(format!("{name}.safetensors")), &t, meta);
    }
}

/// The golden test's set: two objects (one symmetric), every net kind, with
/// narrow trunks that still use every layer type of the presets (stride,
/// dilation, pooling, 1×1 head, hidden fc layers), on 24 px windows.
fn golden_meta() -> WeightsMeta {
    let mut meta = tiny_meta();
    let mut plain = meta.objects[0].clone();
    plain.obj_id = 1;
    plain.name = "golden-plain".into();
    plain.symmetries_discrete.clear();
    plain.symmetry_handling = SymmetryHandling::None;
    plain.mirror_plane = None;
    let mut sym = meta.objects[0].clone();
    sym.obj_id = 10;
    sym.name = "golden-symmetric".into();
    meta.objects = vec![plain, sym];
    meta.window_rule.size_px = 24;
    let window = |kind, hidden: Vec<usize>, out_dim| {
        NetConfig::Window(WindowNetConfig {
            kind,
            input_px: 24,
            layers: vec![
                ConvSpec::c3(4, 2),
                ConvSpec::c3(6, 1),
                ConvSpec::c3_pool(6),
                ConvSpec::c3_dilated(8, 2),
                ConvSpec::c3(8, 2),
            ],
            hidden,
            out_dim,
        })
    };
    let mut nets = BTreeMap::new();
    #[rustfmt::skip]
    let coarse = vec![
        ConvSpec::c3(4, 2), ConvSpec::c3(6, 2), ConvSpec::c3(6, 2),
        ConvSpec::c3(8, 2), ConvSpec::c3_dilated(8, 2), ConvSpec::c3_dilated(8, 4),
    ];
    nets.insert(
        "coarse".into(),
        NetConfig::Seg(SegNetConfig {
            n_objects: 2,
            layers: coarse,
            stride_px: 16,
        }),
    );
    nets.insert(
        "fine".into(),
        NetConfig::Seg(SegNetConfig {
            n_objects: 2,
            layers: vec![
                ConvSpec::c3_pool(4),
                ConvSpec::c3_pool(6),
                ConvSpec::c3(8, 2),
            ],
            stride_px: 8,
        }),
    );
    nets.insert(
        "corners".into(),
        window(WindowNetKind::Corners, vec![16, 12], 32),
    );
    nets.insert("direct".into(), window(WindowNetKind::Direct, vec![16], 12));
    nets.insert(
        "classifier.10".into(),
        window(WindowNetKind::RangeClassifier, vec![8], 2),
    );
    nets.insert(
        "refiner_mask.1".into(),
        window(WindowNetKind::RefinerMask, vec![16], 16),
    );
    nets.insert(
        "refiner_color.1".into(),
        window(WindowNetKind::RefinerColor, vec![16], 16),
    );
    meta.nets = nets;
    meta.provenance = serde_json::json!({
        "command": "cargo run -p bb8-candle --example make_fixtures",
        "data": "seeded uniform init (He variance), for the golden test",
    });
    meta
}
