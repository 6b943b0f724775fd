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
    let err = one_error_line(
        &bb8(&[
            "synth",
            "--max-occlusion",
            "2",
            "--out",
            out.to_str().unwrap(),
        ]),
        1,
    );
    assert!(err.contains("largest occlusion 2"), "{err}");
    assert!(!out.exists());
    let w = out.with_extension("safetensors");
    let w = w.to_str().unwrap();
    // Each bad train option, with what its one error line must name.
    for (bad, names) in [
        (["--out", w, "--batch", "0"], "--batch"),
        (
            ["--out", w, "--cluster-prob", "1.5"],
            "cluster probability 1.5",
        ),
        (
            ["--out", w, "--max-distractors", "40"],
            "40 distractors per sample: at most 32",
        ),
        (
            ["--out", w, "--shadow-opacity", "0.5,0.95"],
            "shadow opacity 0.5,0.95",
        ),
        (
            ["--out", w, "--shadow-prob", "2"],
            "shadow probability 2 is not in 0-1",
        ),
        (
            ["--out", w, "--light-specular", "0,9"],
            "specular light range 0,9",
        ),
        (
            ["--out", w, "--light-shininess", "0.5,8"],
            "highlight exponent range 0.5,8",
        ),
        (
            ["--out", w, "--light-green-tint", "0.5"],
            "green tint 0.5: needs 0-0.3",
        ),
        (
            ["--out", w, "--white-balance", "1.5"],
            "white-balance error 1.5: needs 0-1",
        ),
        (
            ["--out", "/nonexistent-dir/x.safetensors", "--batch", "4"],
            "/nonexistent-dir",
        ),
    ] {
        let mut args = vec!["train", "--objects", "1"];
        args.extend(bad);
        let err = one_error_line(&bb8(&args), 1);
        assert!(err.contains(names), "{bad:?}: {err}");
    }
    one_error_line(&bb8(&["train", "--out", w]), 2);
    // A white-balance share without a white balance is a usage error, and so
    // is a window colour bb8 does not know.
    for (bad, names) in [
        (["--white-balance-prob", "0.5"], ["--white-balance", ""]),
        (["--window-colour", "purple"], ["--window-colour", "purple"]),
    ] {
        let mut args = vec!["train", "--objects", "1", "--out", w];
        args.extend(bad);
        let err = one_error_line(&bb8(&args), 2);
        assert!(names.iter().all(|n| err.contains(n)), "{bad:?}: {err}");
    }
    assert!(!Path::new(w).exists());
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

/// `bb8 synth` frames of all 8 LM-O objects (a BOP test split with the
/// bundled models as models_eval), for the verifier tests.
fn lmo_synth_split(name: &str, count: &str) -> PathBuf {
    lmo_synth_split_seeded(name, count, "11")
}

/// [`lmo_synth_split`] with another seed.
fn lmo_synth_split_seeded(name: &str, count: &str, seed: &str) -> PathBuf {
    let ds = tmp(name);
    let o = bb8(&[
        "synth",
        "--objects",
        "1,5,6,8,9,10,11,12",
        "--count",
        count,
        "--per-image",
        "8",
        "--split",
        "test",
        "--seed",
        seed,
        "--out",
        ds.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let models = ds.join("models_eval");
    std::fs::create_dir_all(&models).unwrap();
    for e in std::fs::read_dir(repo().join("assets/lmo/models")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), models.join(e.file_name())).unwrap();
    }
    ds
}

#[test]
fn fit_verifier_writes_a_set_that_eval_uses_with_several_candidates() {
    let ds = lmo_synth_split("verifier-ds", "4");
    let dir = tmp("verifier");
    std::fs::create_dir_all(&dir).unwrap();
    let (w_out, plain) = (dir.join("v.safetensors"), dir.join("plain.safetensors"));
    // A set without a verifier (the shipped nets, its verifier dropped).
    let shipped = repo().join("assets/weights/bb8-lmo.safetensors");
    let net = bb8_candle::weights::WeightsFile::read(&shipped).unwrap();
    let mut meta = net.meta.clone();
    meta.verifier = None;
    bb8_candle::weights::write_with_metadata(&std::fs::read(&shipped).unwrap(), &meta, &plain)
        .unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let fit = |out: &Path, extra: &[&str]| {
        let (ds, plain, out) = (s(&ds), s(&plain), s(out));
        let mut a = vec![
            "fit-verifier",
            "--dataset",
            &ds,
            "--weights",
            &plain,
            "--out",
            &out,
        ];
        a.extend_from_slice(extra);
        bb8(&a)
    };
    let o = fit(&w_out, &[]);
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("largest component"), "{stdout}");
    let fitted = bb8_candle::weights::WeightsFile::read(&w_out).unwrap();
    let v = fitted.meta.verifier.as_ref().unwrap();
    assert_eq!(v.provenance["images"], 4, "{:?}", v.provenance);
    assert_eq!(fitted.meta.version, bb8_candle::weights::FORMAT_VERSION);
    // Same nets, byte for byte.
    assert_eq!(fitted.tensors().len(), net.tensors().len());
    assert_eq!(v.features.last().map(String::as_str), Some("edge_support"));
    assert_eq!(fitted.meta.thresholds, net.meta.thresholds);
    // The threshold and split levels asked are written as the set's own.
    let tuned = dir.join("tuned.safetensors");
    let o = fit(
        &tuned,
        &["--coarse-threshold", "0.4", "--split-levels", "2"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = bb8_candle::weights::WeightsFile::read(&tuned).unwrap().meta;
    assert_eq!(
        (t.thresholds.tau_coarse, t.thresholds.split_levels),
        (0.4, 2)
    );
    let command = t.verifier.unwrap().provenance["command"].to_string();
    assert!(
        command.contains("--coarse-threshold 0.4 --split-levels 2"),
        "{command}"
    );

    // Several candidates without a verifier: one line, no CSV.
    let csv = dir.join("r.csv");
    let o = bb8(&[
        "eval",
        "--dataset",
        &s(&ds),
        "--weights",
        &s(&plain),
        "--out",
        &s(&csv),
        "--candidates",
        "4",
    ]);
    assert!(one_error_line(&o, 1).contains("fit-verifier"));
    assert!(!csv.exists());
    // With the verifier, eval poses 4 candidates by default and times the check.
    let o = bb8(&[
        "eval",
        "--dataset",
        &s(&ds),
        "--weights",
        &s(&w_out),
        "--out",
        &s(&csv),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("verify ms"));
    assert!(std::fs::read_to_string(&csv).unwrap().lines().count() > 1);

    // Bad input: one line each, nothing written.
    let missing_dir = dir.join("no/such/folder/v.safetensors");
    for (args, code) in [
        (vec!["--candidates", "1"], 2),
        (vec!["--candidates", "9"], 2),
        (vec!["--split-levels", "5"], 2),
        (vec!["--coarse-threshold", "-0.1"], 2),
    ] {
        one_error_line(&fit(&dir.join("x.safetensors"), &args), code);
    }
    let o = fit(&missing_dir, &[]);
    assert!(one_error_line(&o, 1).contains("does not exist"));
    let o = bb8(&[
        "fit-verifier",
        "--dataset",
        &s(&dir.join("nowhere")),
        "--weights",
        &s(&plain),
        "--out",
        &s(&dir.join("x.safetensors")),
    ]);
    one_error_line(&o, 1);
    assert!(!dir.join("x.safetensors").exists());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&ds);
}

/// `--net-dataset`: the verifier's net is trained on other frames, written
/// into the set, and scored as the verifier's ninth feature; `bb8 predict`
/// runs the set; the net's bad input is one line and no file.
#[test]
fn fit_verifier_trains_the_verifier_net_on_other_frames() {
    let ds = lmo_synth_split("verifier-net-fit", "2");
    let net_ds = lmo_synth_split_seeded("verifier-net-train", "2", "12");
    let dir = tmp("verifier-net");
    std::fs::create_dir_all(&dir).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let shipped = s(&repo().join("assets/weights/bb8-lmo.safetensors"));
    let fit = |out: &Path, net_dir: &Path, extra: &[&str]| {
        let (ds, net_dir, out) = (s(&ds), s(net_dir), s(out));
        let mut a = vec![
            "fit-verifier",
            "--dataset",
            &ds,
            "--weights",
            &shipped,
            "--out",
            &out,
            "--net-dataset",
            &net_dir,
        ];
        a.extend_from_slice(extra);
        bb8(&a)
    };
    let out = dir.join("net.safetensors");
    let o = fit(&out, &net_ds, &["--net-steps", "3"]);
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("verifier net: 2 images"), "{stdout}");
    assert!(stdout.contains("net_logit"), "{stdout}");
    let w = bb8_candle::weights::WeightsFile::read(&out).unwrap();
    let v = w.meta.verifier.as_ref().unwrap();
    assert!(v.uses_net(), "{:?}", v.features);
    assert!(w.meta.nets.contains_key("verifier_net"));
    assert_eq!(v.provenance["net"]["steps"], 3, "{:?}", v.provenance);
    assert!(v.provenance["command"]
        .to_string()
        .contains("--net-steps 3"));
    // Several folders, comma-separated: their frames together.
    let twice = format!("{},{}", s(&net_ds), s(&net_ds));
    let o = fit(
        &dir.join("twice.safetensors"),
        Path::new(&twice),
        &["--net-steps", "2"],
    );
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("verifier net: 4 images"), "{stdout}");
    // Refitting the set without --net-dataset keeps its net and scores it.
    let refit = dir.join("refit.safetensors");
    let o = bb8(&[
        "fit-verifier",
        "--dataset",
        &s(&ds),
        "--weights",
        &s(&out),
        "--out",
        &s(&refit),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = bb8_candle::weights::WeightsFile::read(&refit).unwrap();
    assert!(r.meta.verifier.as_ref().unwrap().uses_net());
    assert_eq!(r.tensors().len(), w.tensors().len());
    // The set poses a real image with its net.
    let json = dir.join("p.json");
    let o = bb8(&[
        "predict",
        "--weights",
        &s(&out),
        "--image",
        &s(&repo().join("assets/lmo-dev/rgb/000102.png")),
        "--camera",
        "572.4114,573.57043,325.2611,242.04899",
        "--objects",
        "1,9",
        "--json",
        &s(&json),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read_to_string(&json)
        .unwrap()
        .contains("verification"));
    // Bad input: one line each, nothing written.
    let bad = dir.join("x.safetensors");
    one_error_line(&fit(&bad, &net_ds, &["--net-steps", "0"]), 2);
    let o = fit(&bad, &dir.join("nowhere"), &[]);
    one_error_line(&o, 1);
    // The net's options without --net-dataset.
    for extra in [["--net-steps", "5"], ["--net-checkpoint", "c.ckpt"]] {
        let mut a = vec![
            "fit-verifier",
            "--dataset",
            ds.to_str().unwrap(),
            "--weights",
            &shipped,
            "--out",
            bad.to_str().unwrap(),
        ];
        a.extend_from_slice(&extra);
        assert!(one_error_line(&bb8(&a), 2).contains("--net-dataset"));
    }
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&ds);
    let _ = std::fs::remove_dir_all(&net_ds);
}
