//! The weights loader against the fixtures of `weights_format/fixtures`
//! (made by `cargo run -p bb8-candle --example make_fixtures`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use bb8_candle::mesh::ObjectMesh;
use bb8_candle::weights::{write_weights, StoreDtype, WeightsFile};
use bb8_candle::Error;
use candle_nn::VarMap;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../weights_format/fixtures")
        .join(name)
}

fn load(name: &str) -> Result<WeightsFile, Error> {
    WeightsFile::read(&fixture(name))
}

#[test]
fn valid_files_load_in_f32_and_f16() {
    let a = load("valid.safetensors").unwrap();
    let b = load("valid_f16.safetensors").unwrap();
    assert_eq!(a.meta, b.meta);
    assert_eq!(a.meta.objects[0].obj_id, 7);
    // A 1.2 file (the fixtures predate 1.3's optional keys) loads in this 1.3 build.
    assert_eq!(a.meta.version, "1.2");
    // Meshes are stored at full precision whatever the nets' dtype.
    assert_eq!(a.meshes(), b.meshes());
    let m = &a.meshes()[&7];
    assert_eq!((m.vertices_mm().len(), m.faces().len()), (8, 12));
    assert_eq!(m.colors_rgb().map(<[_]>::len), Some(8));
    for (name, t) in a.tensors() {
        let u = &b.tensors()[name];
        let d = (t - u)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        // F16 keeps 11 significant bits.
        assert!(d < 2e-3, "{name}: {d}");
    }
}

/// A fixture, the check its error must pass, and what it is about.
type Case = (&'static str, fn(&Error) -> bool, &'static str);

#[test]
fn every_bad_file_gives_its_own_error() {
    let cases: &[Case] = &[
        (
            "truncated.safetensors",
            |e| matches!(e, Error::BadFile { .. }),
            "truncated",
        ),
        (
            "garbage.safetensors",
            |e| matches!(e, Error::BadFile { .. }),
            "garbage",
        ),
        (
            "unknown_version.safetensors",
            |e| matches!(e, Error::BadMetadata { key, .. } if key == "bb8.format_version"),
            "version",
        ),
        (
            "missing_metadata.safetensors",
            |e| matches!(e, Error::BadMetadata { key, .. } if key == "bb8.objects"),
            "missing key",
        ),
        (
            "inconsistent_metadata.safetensors",
            |e| matches!(e, Error::BadMetadata { key, .. } if key == "bb8.nets"),
            "inconsistent",
        ),
        (
            "wrong_corner_order.safetensors",
            |e| matches!(e, Error::BadMetadata { key, .. } if key == "bb8.objects"),
            "corner order",
        ),
        (
            "bad_verifier.safetensors",
            |e| matches!(e, Error::BadMetadata { key, what } if key == "bb8.verifier" && what.contains("area_px")),
            "verifier",
        ),
        (
            "verifier_without_mesh.safetensors",
            |e| matches!(e, Error::BadMetadata { key, what } if key == "bb8.verifier" && what.contains("object 7 has none")),
            "verifier without mesh",
        ),
        (
            "missing_tensor.safetensors",
            |e| matches!(e, Error::MissingTensor { name } if name == "corners.fc.1.bias"),
            "missing tensor",
        ),
        (
            "extra_tensor.safetensors",
            |e| matches!(e, Error::ExtraTensor { name } if name == "corners.fc.9.weight"),
            "extra tensor",
        ),
        (
            "wrong_shape.safetensors",
            |e| matches!(e, Error::BadShape { name, .. } if name == "corners.fc.0.weight"),
            "shape",
        ),
        (
            "wrong_dtype.safetensors",
            |e| matches!(e, Error::BadDtype { name, .. } if name == "coarse.head.bias"),
            "dtype",
        ),
        (
            "nan_weight.safetensors",
            |e| matches!(e, Error::NonFiniteWeights { name } if name == "fine.head.bias"),
            "nan",
        ),
        (
            "mesh_index_out_of_range.safetensors",
            |e| matches!(e, Error::BadMesh { obj_id: 7, what } if what.contains("face 3 uses vertex 8")),
            "mesh index",
        ),
        (
            "mesh_nan_vertex.safetensors",
            |e| matches!(e, Error::BadMesh { obj_id: 7, what } if what.contains("vertex 1 is not finite")),
            "mesh nan",
        ),
        (
            "mesh_empty.safetensors",
            |e| matches!(e, Error::BadMesh { obj_id: 7, what } if what.contains("0 faces")),
            "mesh empty",
        ),
        (
            "mesh_wrong_dtype.safetensors",
            |e| matches!(e, Error::BadMesh { obj_id: 7, what } if what.contains("`mesh.7.faces` has dtype F32")),
            "mesh dtype",
        ),
        (
            "mesh_bad_shape.safetensors",
            |e| matches!(e, Error::BadShape { name, expected, got } if name == "mesh.7.colors" && expected == &[8, 3] && got == &[7, 3]),
            "mesh shape",
        ),
        (
            "mesh_missing_faces.safetensors",
            |e| matches!(e, Error::MissingTensor { name } if name == "mesh.7.faces"),
            "mesh missing part",
        ),
        (
            "mesh_unknown_object.safetensors",
            |e| matches!(e, Error::BadMesh { obj_id: 99, what } if what.contains("not in `bb8.objects`")),
            "mesh of an unknown object",
        ),
        (
            "mesh_unknown_part.safetensors",
            |e| matches!(e, Error::ExtraTensor { name } if name == "mesh.7.normals"),
            "mesh unknown part",
        ),
        (
            "mesh_wrong_units.safetensors",
            |e| matches!(e, Error::BadMesh { obj_id: 7, what } if what.contains("outside the object's box")),
            "mesh units",
        ),
    ];
    for (file, check, what) in cases {
        let err = load(file).expect_err(file);
        assert!(check(&err), "{what}: {file} gave `{err}`");
        assert!(!err.to_string().is_empty());
    }
    let err = WeightsFile::read(&fixture("does-not-exist.safetensors")).unwrap_err();
    assert!(err.to_string().contains("does-not-exist"), "{err}");
}

#[test]
fn round_trip_through_the_writer() {
    let a = load("valid.safetensors").unwrap();
    let mut nets = std::collections::BTreeMap::new();
    for key in a.meta.nets.keys() {
        let vm = VarMap::new();
        let prefix = format!("{key}.");
        {
            let mut data = vm.data().lock().unwrap();
            for (n, t) in a.tensors() {
                if let Some(s) = n.strip_prefix(&prefix) {
                    data.insert(s.to_string(), candle_core::Var::from_tensor(t).unwrap());
                }
            }
        }
        nets.insert(key.clone(), vm);
    }
    let out =
        std::env::temp_dir().join(format!("bb8-weights-rt-{}.safetensors", std::process::id()));
    write_weights(&out, &a.meta, &nets, a.meshes(), StoreDtype::F32).unwrap();
    let b = WeightsFile::read(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    assert_eq!(a.meta, b.meta);
    assert_eq!(a.meshes(), b.meshes());
    for (name, t) in a.tensors() {
        let u = &b.tensors()[name];
        assert_eq!(
            t.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            u.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        );
    }
}

#[test]
fn the_writer_refuses_a_set_that_does_not_match_its_metadata() {
    let a = load("valid.safetensors").unwrap();
    let nets = std::collections::BTreeMap::new();
    let out = std::env::temp_dir().join(format!(
        "bb8-weights-bad-{}.safetensors",
        std::process::id()
    ));
    let err = write_weights(&out, &a.meta, &nets, a.meshes(), StoreDtype::F32).unwrap_err();
    assert!(matches!(err, Error::MissingTensor { .. }), "{err}");
    assert!(!out.exists());
}

#[test]
fn the_writer_refuses_a_mesh_of_an_unknown_object_or_outside_its_box() {
    let a = load("valid.safetensors").unwrap();
    let out = std::env::temp_dir().join(format!(
        "bb8-weights-mesh-{}.safetensors",
        std::process::id()
    ));
    let m = a.meshes()[&7].clone();
    let unknown = [(8u32, m.clone())].into();
    // The mesh check runs after the tensor check, so give it a complete set.
    let full = nets_of(&a);
    let err = write_weights(&out, &a.meta, &full, &unknown, StoreDtype::F32).unwrap_err();
    assert!(matches!(err, Error::BadMesh { obj_id: 8, .. }), "{err}");
    let big: Vec<[f32; 3]> = m.vertices_mm().iter().map(|v| v.map(|c| c * 3.0)).collect();
    let big = ObjectMesh::new(7, big, m.faces().to_vec(), None).unwrap();
    let err = write_weights(&out, &a.meta, &full, &[(7, big)].into(), StoreDtype::F32).unwrap_err();
    assert!(
        err.to_string().contains("outside the object's box"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn a_format_1_0_file_without_meshes_loads() {
    let a = load("valid_v1_0_no_mesh.safetensors").unwrap();
    assert_eq!(a.meta.version, "1.0");
    assert!(a.meshes().is_empty());
}

fn nets_of(a: &WeightsFile) -> std::collections::BTreeMap<String, VarMap> {
    let mut nets = std::collections::BTreeMap::new();
    for key in a.meta.nets.keys() {
        let vm = VarMap::new();
        let prefix = format!("{key}.");
        {
            let mut data = vm.data().lock().unwrap();
            for (n, t) in a.tensors() {
                if let Some(s) = n.strip_prefix(&prefix) {
                    data.insert(s.to_string(), candle_core::Var::from_tensor(t).unwrap());
                }
            }
        }
        nets.insert(key.clone(), vm);
    }
    nets
}

/// `split_levels`: absent from files written before it (read as 0), more
/// than [`MAX_SPLIT_LEVELS`] refused by the metadata check, and the
/// thresholds it stands for evenly spaced between `tau_coarse` and 1.
#[test]
fn split_levels_default_to_none_and_are_checked() {
    use bb8_candle::weights::{split_thresholds, MAX_SPLIT_LEVELS};
    let a = load("valid.safetensors").unwrap();
    assert_eq!(a.meta.thresholds.split_levels, 0);
    let mut meta = a.meta.clone();
    meta.thresholds.split_levels = MAX_SPLIT_LEVELS;
    meta.validate().unwrap();
    meta.thresholds.split_levels = MAX_SPLIT_LEVELS + 1;
    let err = meta.validate().unwrap_err().to_string();
    assert!(
        err.contains("bb8.thresholds") && err.contains("split_levels 5"),
        "{err}"
    );
    let t: Vec<f32> = split_thresholds(0.3, 2).collect();
    assert_eq!(t.len(), 3);
    for (got, want) in t.iter().zip([0.3, 0.3 + 0.7 / 3.0, 0.3 + 1.4 / 3.0]) {
        assert!((got - want).abs() < 1e-6, "{t:?}");
    }
    assert_eq!(split_thresholds(0.5, 0).collect::<Vec<_>>(), [0.5]);
}

/// `window_colour` (format 1.5): absent from older files (read as as-is) and
/// left out of the files that keep the windows as they are; grey world is
/// written, read back, and an unknown value is refused.
#[test]
fn window_colour_defaults_to_as_is_and_round_trips() {
    use bb8_candle::weights::{InputSpec, WindowColour};
    let a = load("valid.safetensors").unwrap();
    assert_eq!(a.meta.input.window_colour, WindowColour::AsIs);
    let json = serde_json::to_string(&a.meta.input).unwrap();
    assert!(!json.contains("window_colour"), "{json}");
    let mut meta = a.meta.clone();
    meta.input.window_colour = WindowColour::GreyWorld;
    let json = serde_json::to_string(&meta.input).unwrap();
    assert!(json.contains(r#""window_colour":"grey_world""#), "{json}");
    let out = std::env::temp_dir().join(format!(
        "bb8-weights-grey-{}.safetensors",
        std::process::id()
    ));
    write_weights(&out, &meta, &nets_of(&a), a.meshes(), StoreDtype::F32).unwrap();
    let b = WeightsFile::read(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    assert_eq!(b.meta.input.window_colour, WindowColour::GreyWorld);
    let bad = json.replace("grey_world", "purple");
    let err = serde_json::from_str::<InputSpec>(&bad)
        .unwrap_err()
        .to_string();
    assert!(err.contains("purple"), "{err}");
}
