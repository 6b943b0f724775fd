//! End-to-end tests of `bb8 score`: the built binary on the committed LM-O
//! DEV data (`testdata/lmo`, `testdata/bop-golden`), and on broken copies of
//! it made in a temporary folder.
//!
//! The printed recalls are checked against `testdata/bop-golden/expected.json`
//! (bop_toolkit's own numbers) rounded to the 4 printed decimals, and the
//! `--json` file against `bb8_eval`'s JSON for the same inputs. Every error
//! path must exit non-zero with exactly one stderr line `error: …` and leave
//! no file behind.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde_json::Value;

/// The metric columns, in printed order (the report keys of `bb8_eval`).
const METRICS: [&str; 6] = [
    "AR_MSSD",
    "AR_MSPD",
    "ADD(-S)@0.1d",
    "2D-proj@5px",
    "2D-proj@15px",
    "5cm5deg",
];

/// The LM-O DEV objects.
const LMO_OBJECTS: [u32; 8] = [1, 5, 6, 8, 9, 10, 11, 12];

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn lmo() -> PathBuf {
    repo().join("testdata/lmo")
}

fn golden(name: &str) -> PathBuf {
    repo().join("testdata/bop-golden").join(name)
}

fn bb8<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    Command::new(env!("CARGO_BIN_EXE_bb8"))
        .args(args)
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).unwrap()
}

/// A fresh folder under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let p = std::env::temp_dir().join(format!(
            "bb8-cli-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = fs::remove_dir_all(&p);
        fs::create_dir_all(&p).unwrap();
        Self(p)
    }

    fn path(&self) -> &Path {
        &self.0
    }

    fn join(&self, p: &str) -> PathBuf {
        self.0.join(p)
    }

    /// Every file and folder below the temp dir, sorted.
    fn listing(&self) -> Vec<String> {
        fn walk(dir: &Path, base: &Path, out: &mut Vec<String>) {
            for e in fs::read_dir(dir).unwrap() {
                let p = e.unwrap().path();
                out.push(p.strip_prefix(base).unwrap().display().to_string());
                if p.is_dir() {
                    walk(&p, base, out);
                }
            }
        }
        let mut out = Vec::new();
        walk(&self.0, &self.0, &mut out);
        out.sort();
        out
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

fn copy_dir(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for e in fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            fs::copy(e.path(), target).unwrap();
        }
    }
}

/// A copy of `testdata/lmo` at `dir/lmo`.
fn lmo_copy(dir: &TempDir) -> PathBuf {
    let p = dir.join("lmo");
    copy_dir(&lmo(), &p);
    p
}

/// The first estimate row of the MegaPose file (scene 2, image 972, object 9).
fn megapose_row() -> String {
    fs::read_to_string(golden("megapose_lmo-dev.csv"))
        .unwrap()
        .lines()
        .nth(1)
        .unwrap()
        .to_string()
}

fn expected() -> Value {
    serde_json::from_str(&fs::read_to_string(golden("expected.json")).unwrap()).unwrap()
}

/// The printed table: header columns, and for each row its label and its
/// cells (label cells removed; a label may hold spaces).
struct Printed {
    header: Vec<String>,
    rows: Vec<(String, Vec<String>)>,
}

impl Printed {
    fn parse(text: &str) -> Self {
        let lines: Vec<&str> = text.lines().collect();
        let h = lines
            .iter()
            .position(|l| l.starts_with("object "))
            .expect("a header line");
        let header: Vec<String> = lines[h].split_whitespace().map(String::from).collect();
        let mut rows = Vec::new();
        for l in &lines[h + 1..] {
            if l.is_empty() {
                break;
            }
            if l.starts_with("---") {
                continue;
            }
            let label = if l.starts_with("mean over objects") {
                "mean over objects".to_string()
            } else {
                l.split_whitespace().next().unwrap().to_string()
            };
            let cells = l[label.len()..]
                .split_whitespace()
                .map(String::from)
                .collect();
            rows.push((label, cells));
        }
        Self { header, rows }
    }

    fn row(&self, label: &str) -> &[String] {
        self.rows
            .iter()
            .find(|(l, _)| l == label)
            .map(|(_, cells)| &cells[..])
            .expect(label)
    }

    /// `label`'s value of `metric` (counted from the right: the mean row has
    /// no target and estimate counts).
    fn metric(&self, label: &str, metric: &str) -> &str {
        let col = self.header.iter().position(|h| h == metric).unwrap();
        let from_right = self.header.len() - col;
        let cells = self.row(label);
        &cells[cells.len() - from_right]
    }
}

fn rounded(v: &Value) -> String {
    format!("{:.4}", v.as_f64().unwrap())
}

#[test]
fn megapose_prints_the_golden_recalls_and_writes_the_scorers_json() {
    let dir = TempDir::new("megapose");
    let json_path = dir.join("report.json");
    let o = bb8([
        "score".as_ref(),
        "--dataset".as_ref(),
        lmo().as_os_str(),
        "--results".as_ref(),
        golden("megapose_lmo-dev.csv").as_os_str(),
        "--json".as_ref(),
        json_path.as_os_str(),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    assert_eq!(stderr(&o), "");
    let text = stdout(&o);
    let t = Printed::parse(&text);
    assert_eq!(&t.header[..3], ["object", "targets", "estimates"]);
    assert_eq!(&t.header[3..], METRICS);

    // The golden values 0.46527777777777785 and 0.5666666666666667.
    assert_eq!(t.metric("pooled", "AR_MSSD"), "0.4653");
    assert_eq!(t.metric("pooled", "AR_MSPD"), "0.5667");

    let exp = expected();
    assert_eq!(&t.row("pooled")[..2], ["144", "164"]);
    for m in METRICS {
        assert_eq!(t.metric("pooled", m), rounded(&exp["overall"][m]), "{m}");
        assert_eq!(
            t.metric("mean over objects", m),
            rounded(&exp["mean_over_objects"][m]),
            "{m}"
        );
    }
    for obj in LMO_OBJECTS {
        let label = obj.to_string();
        let e = &exp["per_object"][&label];
        assert_eq!(t.row(&label)[0], e["n_targets"].to_string(), "{obj}");
        assert_eq!(t.row(&label)[1], e["n_estimates"].to_string(), "{obj}");
        for m in METRICS {
            assert_eq!(t.metric(&label, m), rounded(&e[m]), "object {obj} {m}");
        }
    }
    assert_eq!(t.rows.len(), LMO_OBJECTS.len() + 2);
    let time = format!(
        "mean time per image: {:.3} s",
        exp["overall"]["mean_time_per_image_s"].as_f64().unwrap()
    );
    assert!(text.contains(&time), "{text}");

    let written: Value = serde_json::from_str(&fs::read_to_string(&json_path).unwrap()).unwrap();
    let scorer = bb8_eval::evaluate_files(
        lmo(),
        golden("megapose_lmo-dev.csv"),
        &bb8_eval::EvalConfig::default(),
    )
    .unwrap()
    .to_json();
    assert_eq!(written, scorer);
    // Only the report: the temporary file was renamed.
    assert_eq!(dir.listing(), ["report.json"]);
}

#[test]
fn gt_as_estimates_scores_one_everywhere() {
    let o = bb8([
        "score".as_ref(),
        "--dataset".as_ref(),
        lmo().as_os_str(),
        "--results".as_ref(),
        golden("gt-as-estimates_lmo-dev.csv").as_os_str(),
        "--split".as_ref(),
        "test".as_ref(),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let t = Printed::parse(&stdout(&o));
    assert_eq!(t.rows.len(), LMO_OBJECTS.len() + 2);
    for (label, _) in &t.rows {
        for m in METRICS {
            assert_eq!(t.metric(label, m), "1.0000", "{label} {m}");
        }
    }
    assert_eq!(&t.row("pooled")[..2], ["144", "144"]);
}

#[test]
fn estimates_for_no_target_warn_and_score_zero() {
    let dir = TempDir::new("no-target");
    let csv = dir.join("r.csv");
    // Image 9999 of scene 2 is not a target.
    let row = megapose_row().replacen("2,972,", "2,9999,", 1);
    fs::write(
        &csv,
        format!("scene_id,im_id,obj_id,score,R,t,time\n{row}\n"),
    )
    .unwrap();
    let o = bb8([
        "score".as_ref(),
        "--dataset".as_ref(),
        lmo().as_os_str(),
        "--results".as_ref(),
        csv.as_os_str(),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("warning: "), "{err}");
    assert!(err.contains("r.csv"), "{err}");
    let t = Printed::parse(&stdout(&o));
    for m in METRICS {
        assert_eq!(t.metric("pooled", m), "0.0000", "{m}");
    }
}

/// Runs `bb8 score` with `--json dir/out.json` and checks the failure: exit
/// code 1, one stderr line `error: …` containing every `needles` entry, no
/// stdout, and nothing new in `dir` (no report, no temporary file).
fn assert_score_fails(dir: &TempDir, dataset: &Path, results: &Path, needles: &[&str]) {
    let before = dir.listing();
    let o = bb8([
        "score".as_ref(),
        "--dataset".as_ref(),
        dataset.as_os_str(),
        "--results".as_ref(),
        results.as_os_str(),
        "--json".as_ref(),
        dir.join("out.json").as_os_str(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "stderr: {err}");
    assert_eq!(err.lines().count(), 1, "one line expected: {err}");
    assert!(err.starts_with("error: "), "{err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} missing from: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(stdout(&o), "");
    assert_eq!(dir.listing(), before, "files left behind");
}

#[test]
fn missing_dataset_folder_is_an_error() {
    let dir = TempDir::new("no-dataset");
    let missing = dir.join("nowhere");
    assert_score_fails(
        &dir,
        &missing,
        &golden("megapose_lmo-dev.csv"),
        &["nowhere", "the dataset folder does not exist"],
    );
}

#[test]
fn missing_split_folder_is_an_error() {
    let dir = TempDir::new("no-split");
    let before = dir.listing();
    let o = bb8([
        "score".as_ref(),
        "--dataset".as_ref(),
        lmo().as_os_str(),
        "--results".as_ref(),
        golden("megapose_lmo-dev.csv").as_os_str(),
        "--split".as_ref(),
        "train".as_ref(),
        "--json".as_ref(),
        dir.join("out.json").as_os_str(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(
        err.contains("lmo/train: the dataset has no split folder train"),
        "{err}"
    );
    assert_eq!(dir.listing(), before);
}

#[test]
fn missing_results_file_is_an_error() {
    let dir = TempDir::new("no-results");
    assert_score_fails(&dir, &lmo(), &dir.join("absent.csv"), &["absent.csv"]);
}

#[test]
fn results_with_a_bad_row_are_an_error() {
    let dir = TempDir::new("bad-row");
    let csv = dir.join("bad.csv");
    let row = megapose_row();
    // R with 8 values on line 3.
    let broken = row.replacen(" -0.18736626207828522", "", 1);
    fs::write(
        &csv,
        format!("scene_id,im_id,obj_id,score,R,t,time\n{row}\n{broken}\n"),
    )
    .unwrap();
    assert_score_fails(&dir, &lmo(), &csv, &["bad.csv", "line 3", "R has 8 values"]);

    let csv2 = dir.join("score.csv");
    fs::write(&csv2, row.replacen("0.9999996423721313", "high", 1)).unwrap();
    assert_score_fails(&dir, &lmo(), &csv2, &["score.csv", "line 1", "\"high\""]);
}

#[test]
fn results_for_objects_the_dataset_lacks_are_an_error() {
    let dir = TempDir::new("unknown-obj");
    let csv = dir.join("other-dataset.csv");
    let row = megapose_row();
    let alien = row.replacen("2,972,9,", "2,972,99,", 1);
    fs::write(&csv, format!("{row}\n{alien}\n")).unwrap();
    assert_score_fails(
        &dir,
        &lmo(),
        &csv,
        &["other-dataset.csv", "object(s) 99", "models_info.json"],
    );
}

#[test]
fn dataset_without_targets_is_an_error() {
    let dir = TempDir::new("no-targets");
    let ds = lmo_copy(&dir);
    fs::write(ds.join("test_targets_bop19.json"), "[]").unwrap();
    assert_score_fails(
        &dir,
        &ds,
        &golden("megapose_lmo-dev.csv"),
        &["test_targets_bop19.json", "no target"],
    );
}

#[test]
fn dataset_without_a_targets_file_scores_the_annotated_instances() {
    let dir = TempDir::new("targets-from-gt");
    let ds = lmo_copy(&dir);
    fs::remove_file(ds.join("test_targets_bop19.json")).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_bb8"))
        .args(["score", "--dataset"])
        .arg(&ds)
        .arg("--results")
        .arg(golden("megapose_lmo-dev.csv"))
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The 149 instances of the 20 images at least 10 % visible (the file lists 144).
    assert!(out.contains("149 targets of 8 objects"), "{out}");
    assert!(out.contains("no test_targets_bop19.json"), "{out}");
}

#[test]
fn inconsistent_dataset_fails_during_scoring_without_output() {
    let dir = TempDir::new("inconsistent");
    let ds = lmo_copy(&dir);
    // A model the scorer needs is gone: found only when scoring object 9.
    fs::remove_file(ds.join("models_eval/obj_000009.ply")).unwrap();
    assert_score_fails(
        &dir,
        &ds,
        &golden("megapose_lmo-dev.csv"),
        &["obj_000009.ply"],
    );

    // A target in a scene the split does not have.
    let ds2 = dir.join("lmo2");
    copy_dir(&lmo(), &ds2);
    fs::write(
        ds2.join("test_targets_bop19.json"),
        r#"[{"im_id": 3, "inst_count": 1, "obj_id": 1, "scene_id": 7}]"#,
    )
    .unwrap();
    assert_score_fails(
        &dir,
        &ds2,
        &golden("megapose_lmo-dev.csv"),
        &["scene 7", "not in split test"],
    );
}

#[test]
fn unreadable_files_are_errors() {
    let dir = TempDir::new("unreadable");
    // A folder where the CSV should be.
    let folder = dir.join("results.csv");
    fs::create_dir(&folder).unwrap();
    assert_score_fails(&dir, &lmo(), &folder, &["results.csv"]);

    // Not UTF-8 text.
    let binary = dir.join("binary.csv");
    fs::write(&binary, [0xff, 0xfe, 0x00, 0x2c, 0x80]).unwrap();
    assert_score_fails(&dir, &lmo(), &binary, &["binary.csv"]);

    // Malformed models_info.json.
    let ds = lmo_copy(&dir);
    fs::write(ds.join("models_eval/models_info.json"), "{ not json").unwrap();
    assert_score_fails(
        &dir,
        &ds,
        &golden("megapose_lmo-dev.csv"),
        &["models_info.json"],
    );
}

#[test]
fn json_into_a_missing_folder_fails_before_scoring() {
    let dir = TempDir::new("json-dir");
    let out = dir.join("no/such/dir/report.json");
    let o = bb8([
        "score".as_ref(),
        "--dataset".as_ref(),
        lmo().as_os_str(),
        "--results".as_ref(),
        golden("megapose_lmo-dev.csv").as_os_str(),
        "--json".as_ref(),
        out.as_os_str(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: ") && err.contains("does not exist"),
        "{err}"
    );
    assert!(dir.listing().is_empty());

    // A folder as the report file.
    let o = bb8([
        "score".as_ref(),
        "--dataset".as_ref(),
        lmo().as_os_str(),
        "--results".as_ref(),
        golden("megapose_lmo-dev.csv").as_os_str(),
        "--json".as_ref(),
        dir.path().as_os_str(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.starts_with("error: ") && err.contains("is a folder"),
        "{err}"
    );
}

#[test]
fn usage_errors_exit_2_with_one_line() {
    for args in [
        vec!["score", "--dataset", "x"],
        vec!["score", "--dataset", "x", "--results", "y", "--frobnicate"],
        vec!["frobnicate"],
        vec![],
    ] {
        let o = bb8(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
        assert_eq!(stdout(&o), "", "{args:?}");
    }
}

#[test]
fn help_texts_document_the_command() {
    let o = bb8(["--help"]);
    assert!(o.status.success());
    let top = stdout(&o);
    assert!(top.contains("score") && top.contains("Example"), "{top}");

    let o = bb8(["score", "--help"]);
    assert!(o.status.success());
    let help = stdout(&o);
    for needle in [
        "--dataset <DIR>",
        "--results <CSV>",
        "--split <NAME>",
        "[default: test]",
        "--json <FILE>",
        "Example",
        "bb8 score --dataset testdata/lmo",
        "another dataset",
    ] {
        assert!(help.contains(needle), "{needle:?} missing from:\n{help}");
    }
}
