//! `bb8 eval` end to end on a small synthetic BOP set (written by `bb8
//! synth`) with weights trained for a few steps by `bb8 train`: the CSV is
//! exactly BOP19, `bb8 score` on it prints the same table and numbers as
//! `bb8 eval`, the JSON report agrees with the scorer's JSON, and the Fig. 6
//! plot and the overlays are written as PNGs of the right size.
//!
//! A few training steps cannot segment anything at the default thresholds,
//! so the test sets the weights' segmentation thresholds to 0 in the file's
//! metadata: every image then yields one (poor) estimate per object, which
//! is what the plumbing needs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn bb8(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_bb8"))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "bb8 {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Rewrites the `bb8.thresholds` metadata of a safetensors file.
fn set_thresholds(path: &Path, thresholds: &str) {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    header["__metadata__"]["bb8.thresholds"] = Value::String(thresholds.into());
    let mut h = serde_json::to_vec(&header).unwrap();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(&bytes[8 + n..]);
    std::fs::write(path, out).unwrap();
}

/// A BOP test split of 3 synthetic images of the ape (object 1), with the
/// LM-O models_eval entry of the ape and BOP19 targets for every image.
fn synthetic_dataset(dir: &Path) -> PathBuf {
    let ds = dir.join("ds");
    bb8(&[
        "synth",
        "--objects",
        "1",
        "--count",
        "3",
        "--per-image",
        "1",
        "--split",
        "test",
        "--seed",
        "7",
        "--out",
        s(&ds),
    ]);
    let eval_models = ds.join("models_eval");
    std::fs::create_dir_all(&eval_models).unwrap();
    for f in ["models_info.json", "obj_000001.ply"] {
        std::fs::copy(
            repo().join("testdata/lmo/models_eval").join(f),
            eval_models.join(f),
        )
        .unwrap();
    }
    let gt: Value = serde_json::from_str(
        &std::fs::read_to_string(ds.join("test/000000/scene_gt.json")).unwrap(),
    )
    .unwrap();
    let targets: Vec<Value> = gt
        .as_object()
        .unwrap()
        .keys()
        .map(|im| serde_json::json!({"scene_id": 0, "im_id": im.parse::<u32>().unwrap(), "obj_id": 1, "inst_count": 1}))
        .collect();
    assert_eq!(targets.len(), 3);
    std::fs::write(
        ds.join("test_targets_bop19.json"),
        serde_json::to_string(&targets).unwrap(),
    )
    .unwrap();
    ds
}

/// The lines of a printed report from the table header to the mean time.
fn score_block(stdout: &[u8]) -> Vec<String> {
    let text = String::from_utf8_lossy(stdout);
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    let start = lines
        .iter()
        .position(|l| l.starts_with("dataset "))
        .unwrap();
    let end = lines
        .iter()
        .position(|l| l.starts_with("mean time per image"))
        .unwrap();
    lines[start..=end].to_vec()
}

#[test]
fn eval_csv_scores_the_same_with_bb8_score_and_writes_report_plot_overlays() {
    let dir = std::env::temp_dir().join(format!("bb8-eval-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ds = synthetic_dataset(&dir);
    let w = dir.join("ape.safetensors");
    // The shipped LM-O set (a copy: the test edits its thresholds), whose
    // corners are box-like, so EPnP gives every image a pose in front of the
    // camera, which the per-row checks below need. (A net trained here for
    // a couple of steps gives near-random corners that EPnP may put behind the
    // camera, and which images lose their row then changed with every change
    // of the training samples.)
    std::fs::copy(repo().join("assets/weights/bb8-lmo.safetensors"), &w).unwrap();
    set_thresholds(
        &w,
        r#"{"tau_coarse":0.0,"tau_fine":0.0,"min_coarse_cells":1}"#,
    );

    let (csv, report, plot, ov) = (
        dir.join("r.csv"),
        dir.join("report.json"),
        dir.join("fig6.png"),
        dir.join("overlays"),
    );
    let eval_json = dir.join("eval_scorer.json");
    let e = bb8(&[
        "eval",
        "--dataset",
        s(&ds),
        "--weights",
        s(&w),
        "--out",
        s(&csv),
        "--json",
        s(&eval_json),
        "--report",
        s(&report),
        "--plot",
        s(&plot),
        "--overlays",
        "0,2",
        "--overlay-dir",
        s(&ov),
        "--overlay-format",
        "jpg",
    ]);
    let eval_out = String::from_utf8_lossy(&e.stdout).to_string();
    assert!(eval_out.contains("AR_VSD: not computed"), "{eval_out}");
    assert!(eval_out.contains("total ms"), "{eval_out}");

    // The CSV is BOP19: the header, then 7 fields with 9 + 3 space-separated
    // numbers, and one time per image.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("scene_id,im_id,obj_id,score,R,t,time"));
    let mut times: BTreeMap<String, String> = BTreeMap::new();
    let mut rows = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 7, "{line}");
        assert_eq!(f[4].split(' ').count(), 9, "{line}");
        assert_eq!(f[5].split(' ').count(), 3, "{line}");
        for v in f[3..].iter().flat_map(|x| x.split(' ')) {
            assert!(v.parse::<f64>().unwrap().is_finite(), "{line}");
        }
        let key = format!("{},{}", f[0], f[1]);
        assert_eq!(times.entry(key).or_insert(f[6].to_string()), f[6]);
        rows += 1;
    }
    assert_eq!(rows, 3, "{text}");
    assert_eq!(times.len(), 3);

    // bb8 score on that CSV prints the same table and numbers.
    let score_json = dir.join("score.json");
    let sc = bb8(&[
        "score",
        "--dataset",
        s(&ds),
        "--results",
        s(&csv),
        "--json",
        s(&score_json),
    ]);
    let (a, b) = (score_block(&e.stdout), score_block(&sc.stdout));
    assert_eq!(a, b);
    assert!(a.iter().any(|l| l.starts_with("pooled ")), "{a:?}");
    let read =
        |p: &Path| -> Value { serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap() };
    let (scorer, from_eval, rep) = (read(&score_json), read(&eval_json), read(&report));
    assert_eq!(scorer, from_eval);
    for (key, v) in scorer["overall"].as_object().unwrap() {
        if key == "mean_time_per_image_s" {
            assert_eq!(&rep["mean_time_per_image_s"], v);
        } else {
            assert_eq!(&rep["pooled"][key], v, "{key}");
        }
    }
    for (key, v) in scorer["per_object"]["1"].as_object().unwrap() {
        assert_eq!(&rep["per_object"]["1"][key], v, "{key}");
    }
    assert_eq!(rep["pooled"]["AR_VSD"], Value::Null);
    assert_eq!(rep["per_object"]["1"]["poses_found"], 3);
    // The curves hit the fixed metrics at their thresholds.
    let proj = &rep["curves"]["2D-proj_px"];
    assert_eq!(proj["thresholds"][5], 5.0);
    assert_eq!(proj["pooled"][5], scorer["overall"]["2D-proj@5px"]);
    assert_eq!(proj["pooled"][15], scorer["overall"]["2D-proj@15px"]);
    let add = &rep["curves"]["ADD(-S)_fraction_of_diameter"];
    assert_eq!(add["pooled"][10], scorer["overall"]["ADD(-S)@0.1d"]);

    // The plot and the overlays decode at their sizes.
    let png = image::open(&plot).unwrap();
    assert_eq!((png.width(), png.height()), (1200, 520));
    for im in [0, 2] {
        let bytes = std::fs::read(ov.join(format!("overlay_000000_{im:06}.jpg"))).unwrap();
        assert_eq!(
            &bytes[..3],
            &[0xFF, 0xD8, 0xFF],
            "--overlay-format jpg: a JPEG"
        );
        let o = image::load_from_memory(&bytes).unwrap();
        assert_eq!((o.width(), o.height()), (640, 480));
    }
    assert_eq!(std::fs::read_dir(&ov).unwrap().count(), 2);

    // An overlay id that is no target image: an error before anything is written.
    let csv2 = dir.join("r2.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_bb8"))
        .args([
            "eval",
            "--dataset",
            s(&ds),
            "--weights",
            s(&w),
            "--out",
            s(&csv2),
            "--overlays",
            "9",
            "--overlay-dir",
            s(&ov),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("image 9 is not a target image"), "{err}");
    assert_eq!(err.lines().count(), 1);
    assert!(!csv2.exists());

    // Thresholds no segmentation passes: nothing found, unless the ground-truth
    // visible boxes stand in for the segmentation (--known-boxes).
    set_thresholds(
        &w,
        r#"{"tau_coarse":1.0,"tau_fine":1.0,"min_coarse_cells":100000}"#,
    );
    let rows = |csv: &Path| std::fs::read_to_string(csv).unwrap().lines().count() - 1;
    let csv3 = dir.join("r3.csv");
    let base = [
        "eval",
        "--dataset",
        s(&ds),
        "--weights",
        s(&w),
        "--out",
        s(&csv3),
    ];
    bb8(&base);
    assert_eq!(rows(&csv3), 0);
    let kb = bb8(&[&base[..], &["--known-boxes"]].concat());
    assert_eq!(rows(&csv3), 3);
    let kb_out = String::from_utf8_lossy(&kb.stdout);
    assert!(kb_out.contains("not a BOP result"), "{kb_out}");

    // A dataset the scorer cannot use (no models_eval/, or an object missing
    // from its models_info.json): a one-line error before the estimation, and
    // no results CSV.
    let csv4 = dir.join("r4.csv");
    let eval4 = |what: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_bb8"))
            .args(["eval", "--dataset", s(&ds), "--weights", s(&w), "--out"])
            .arg(&csv4)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{what}");
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(err.lines().count(), 1, "{what}: {err}");
        assert!(!csv4.exists(), "{what}");
        err
    };
    let models = ds.join("models_eval");
    let away = ds.join("models_eval_away");
    std::fs::rename(&models, &away).unwrap();
    let err = eval4("no models_eval");
    assert!(err.contains("models_info.json"), "{err}");
    std::fs::rename(&away, &models).unwrap();
    let info = models.join("models_info.json");
    let kept = std::fs::read_to_string(&info).unwrap();
    std::fs::write(&info, "{}").unwrap();
    let err = eval4("no entry for the ape");
    assert!(err.contains("object 1 is not in it"), "{err}");
    std::fs::write(&info, kept).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}
