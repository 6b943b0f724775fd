//! The weights loader against the fixtures of `weights_format/fixtures`
//! (made by `cargo run -p bb8-candle --example make_fixtures`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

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
    write_weights(&out, &a.meta, &nets, StoreDtype::F32).unwrap();
    let b = WeightsFile::read(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    assert_eq!(a.meta, b.meta);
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
    let err = write_weights(&out, &a.meta, &nets, StoreDtype::F32).unwrap_err();
    assert!(matches!(err, Error::MissingTensor { .. }), "{err}");
    assert!(!out.exists());
}
