//! `bb8 synth`, `bb8 train` and `bb8 eval` end to end: a small synthetic set
//! is written in BOP layout, and bad input gives one `error:` line, exit
//! code 1 or 2 and no output file.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn bb8(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bb8"))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bb8-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn one_error_line(o: &Output, code: i32) -> String {
    assert_eq!(
        o.status.code(),
        Some(code),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error: "), "{err}");
    err
}

#[test]
fn synth_writes_a_bop_set_and_refuses_to_overwrite() {
    let out = tmp("synth");
    let o = bb8(&[
        "synth",
        "--objects",
        "1,10",
        "--count",
        "2",
        "--per-image",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let scene = out.join("train_synth/000000");
    for f in [
        "scene_gt.json",
        "scene_camera.json",
        "scene_gt_info.json",
        "rgb/000000.png",
        "rgb/000001.png",
        "mask_visib/000001_000001.png",
    ] {
        assert!(scene.join(f).is_file(), "{f} missing");
    }
    assert!(out.join("camera.json").is_file() && out.join("contact_sheet.png").is_file());
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene.join("scene_gt.json")).unwrap())
            .unwrap();
    assert_eq!(gt["0"].as_array().unwrap().len(), 2);
    // The set reads back with bb8-data's BOP reader.
    let scene_read = bb8_data::bop::read_scene_gt(scene.join("scene_gt.json")).unwrap();
    assert_eq!(scene_read.len(), 2);
    let err = one_error_line(
        &bb8(&["synth", "--count", "1", "--out", out.to_str().unwrap()]),
        1,
    );
    assert!(err.contains("already exists"), "{err}");
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn synth_without_occluders_or_clutter_leaves_single_objects_fully_visible() {
    let out = tmp("synth-bare");
    let o = bb8(&[
        "synth",
        "--objects",
        "5",
        "--count",
        "3",
        "--per-image",
        "1",
        "--no-occluders",
        "--no-distractors",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("train_synth/000000/scene_gt_info.json")).unwrap(),
    )
    .unwrap();
    let fracts: Vec<f64> = info
        .as_object()
        .unwrap()
        .values()
        .flat_map(|v| v.as_array().unwrap().clone())
        .map(|i| i["visib_fract"].as_f64().unwrap())
        .collect();
    assert_eq!(fracts.len(), 3);
    assert!(fracts.iter().all(|&f| f == 1.0), "{fracts:?}");
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn synth_and_train_reject_bad_input_without_leaving_files() {
    let out = tmp("bad");
    let o = bb8(&[
        "synth",
        "--objects",
        "77",
        "--count",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = one_error_line(&o, 1);
    assert!(err.contains("77"), "{err}");
    assert!(!out.exists());
    let err = one_error_line(
        &bb8(&["synth", "--count", "0", "--out", out.to_str().unwrap()]),
        1,
    );
    assert!(err.contains("--count"), "{err}");
    let w = out.with_extension("safetensors");
    let err = one_error_line(
        &bb8(&[
            "train",
            "--objects",
            "1",
            "--out",
            w.to_str().unwrap(),
            "--batch",
            "0",
        ]),
        1,
    );
    assert!(err.contains("--batch"), "{err}");
    let err = one_error_line(
        &bb8(&[
            "train",
            "--objects",
            "1",
            "--out",
            "/nonexistent-dir/x.safetensors",
        ]),
        1,
    );
    assert!(err.contains("/nonexistent-dir"), "{err}");
    one_error_line(&bb8(&["train", "--out", w.to_str().unwrap()]), 2);
    assert!(!w.exists());
}

#[test]
fn eval_rejects_weights_for_other_objects_and_bad_files() {
    let csv = tmp("eval").with_extension("csv");
    let fixture = repo().join("weights_format/fixtures/valid.safetensors");
    let o = bb8(&[
        "eval",
        "--dataset",
        "testdata/lmo",
        "--weights",
        fixture.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    let err = one_error_line(&o, 1);
    assert!(err.contains("nothing to evaluate"), "{err}");
    let bad = repo().join("weights_format/fixtures/truncated.safetensors");
    let o = bb8(&[
        "eval",
        "--dataset",
        "testdata/lmo",
        "--weights",
        bad.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    let err = one_error_line(&o, 1);
    assert!(err.contains("truncated.safetensors"), "{err}");
    let o = bb8(&[
        "eval",
        "--dataset",
        "/nonexistent-bop",
        "--weights",
        fixture.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    one_error_line(&o, 1);
    assert!(!csv.exists());
}
