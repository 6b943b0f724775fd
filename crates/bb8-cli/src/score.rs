//! `bb8 score`: scores a BOP19 results CSV against a BOP dataset split with
//! [`bb8_eval`] (the scorer `bb8 eval` uses too) and prints, per object,
//! pooled and as the mean over objects: AR_MSSD, AR_MSPD, ADD(-S)@0.1d,
//! 2D projection at 5 and 15 px, 5cm5°, and the mean time per image.
//!
//! Input rules (the scorer follows `bop_toolkit`'s `eval_bop19_pose.py`):
//! - estimates for images or objects that are not BOP19 targets are
//!   ignored, as the toolkit ignores them; when no estimate at all is for a
//!   target, a warning says so and every target counts as a miss;
//! - estimates for an object that the dataset's `models_eval/models_info.json`
//!   does not list are an **error**: such a file is for another dataset (or
//!   has corrupt ids), and scoring it would silently drop rows;
//! - a dataset whose targets file lists no target, or whose targets select
//!   no ground-truth instance, is an error (every recall would be 0 / 0).
//!
//! With `--json FILE` the full report (`Report::to_json`, the layout of the
//! toolkit's `eval_bop.py --json`) is written to a temporary file beside
//! `FILE` and renamed over it, so a failure never leaves a partial report.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use bb8_data::bop::ModelSet;
use bb8_data::{BopDataset, BopEstimate};
use bb8_eval::{EvalConfig, Report};
use clap::Args;

use crate::error::CliError;
use crate::table::{Align, Table};

/// Decimals of the printed recalls.
const RECALL_DECIMALS: usize = 4;

/// Decimals of the printed mean time per image \[s\].
const TIME_DECIMALS: usize = 3;

/// Name used for the standard output in error messages.
const STDOUT_NAME: &str = "<stdout>";

/// Arguments of `bb8 score`.
#[derive(Debug, Args)]
#[command(after_help = "\
Example (the MegaPose LM-O DEV results committed in the repository):
  bb8 score --dataset testdata/lmo --results testdata/bop-golden/megapose_lmo-dev.csv --json report.json

Rows: one per object of models_eval/models_info.json (its targets and the estimates for them),
'pooled' = true positives / targets over all objects (BOP's recall), and the mean of the
per-object recalls. AR_MSSD and AR_MSPD average the recall over 10 thresholds each.

Estimates for non-target images or objects are ignored, as bop_toolkit does. Estimates for an
object that models_info.json does not list are an error (the file is for another dataset).")]
pub struct ScoreArgs {
    /// BOP dataset folder: camera.json, models_eval/, test_targets_bop19.json (without it: every annotated instance at least 10 % visible) and the split folder
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// BOP19 results CSV (scene_id,im_id,obj_id,score,R,t,time; R row-major, t in mm, time in s)
    #[arg(long, value_name = "CSV")]
    pub results: PathBuf,
    /// Split folder of the dataset that holds the ground truth
    #[arg(long, value_name = "NAME", default_value = "test")]
    pub split: String,
    /// Also write the full report as JSON (bop_toolkit eval_bop.py --json layout) to this file
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// Runs `bb8 score`, printing the table to `out`.
pub fn run(args: &ScoreArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let (report, estimates) = evaluate(args, EvalConfig::default())?;
    let mut text = render(&report, args, &estimates);
    if let Some(json_path) = &args.json {
        text.push_str(&format!("report written to {}\n", json_path.display()));
    }
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| CliError::io(STDOUT_NAME, "writing the report", e))
}

/// Scores `args.results` with `config` (its split replaced by `args.split`)
/// after the input checks, writes `--json` when asked, and returns the
/// report with the estimates read. `bb8 eval` scores its CSV through this
/// function, so both commands print the same numbers.
pub fn evaluate(
    args: &ScoreArgs,
    config: EvalConfig,
) -> Result<(Report, Vec<BopEstimate>), CliError> {
    if let Some(json_path) = &args.json {
        check_output_path(json_path)?;
    }
    let config = EvalConfig {
        split: args.split.clone(),
        ..config
    };
    check_dataset_folders(&args.dataset, &args.split)?;
    let dataset = BopDataset::open(&args.dataset, &args.split)?;
    let estimates = bb8_data::read_results(&args.results)?;
    check_inputs(&dataset, &args.results, &estimates)?;

    let mut report = bb8_eval::evaluate(&dataset, &estimates, &config)?;
    // As `bb8_eval::evaluate_files` names it.
    report.results_name = args
        .results
        .file_name()
        .and_then(|n| n.to_str())
        .map(str::to_string);
    if report.n_targets == 0 {
        return Err(CliError::input(format!(
            "{}: the targets select no ground-truth instance in split {}: nothing to score",
            dataset.targets_source().display(),
            args.split
        )));
    }
    if report.n_estimates == 0 && !estimates.is_empty() {
        warn(&format!(
            "{}: none of its {} estimates is for a BOP19 target of {}; every target counts as a miss",
            args.results.display(),
            estimates.len(),
            args.dataset.display()
        ));
    }

    if let Some(json_path) = &args.json {
        write_atomically(json_path, format!("{:#}\n", report.to_json()).as_bytes())?;
    }
    Ok((report, estimates))
}

/// Prints `warning: <what>` on stderr.
fn warn(what: &str) {
    // A warning that cannot be printed is not worth failing for.
    let _ = writeln!(std::io::stderr().lock(), "warning: {what}");
}

/// Fails early, before the (slow) scoring, when `path` cannot be written:
/// its folder is missing or it is a folder itself.
fn check_output_path(path: &Path) -> Result<(), CliError> {
    check_output_file(path, "the JSON report")
}

/// Fails early when `path` cannot take the output `what` (e.g. "the plot"):
/// its folder is missing or it is a folder itself.
pub fn check_output_file(path: &Path, what: &str) -> Result<(), CliError> {
    if path.is_dir() {
        return Err(CliError::input(format!(
            "{}: is a folder, not a file to write {what} to",
            path.display()
        )));
    }
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(CliError::input(format!(
            "{}: the folder {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    Ok(())
}

/// Names a missing dataset or split folder as such (the readers would only
/// say "no such file" for the first file they miss).
fn check_dataset_folders(root: &Path, split: &str) -> Result<(), CliError> {
    if !root.is_dir() {
        return Err(CliError::input(format!(
            "{}: the dataset folder does not exist",
            root.display()
        )));
    }
    let split_dir = root.join(split);
    if !split_dir.is_dir() {
        return Err(CliError::input(format!(
            "{}: the dataset has no split folder {split}",
            split_dir.display()
        )));
    }
    Ok(())
}

/// The folder a file path lies in (`.` for a bare file name).
pub fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// The checks [`bb8_eval::evaluate`] leaves to its caller: the dataset has
/// targets, and every estimate's object is one of the dataset's objects.
fn check_inputs(
    dataset: &BopDataset,
    results_path: &Path,
    estimates: &[BopEstimate],
) -> Result<(), CliError> {
    let targets = dataset.targets()?;
    if targets.is_empty() {
        return Err(CliError::input(format!(
            "{}: no target: nothing to score",
            dataset.targets_source().display()
        )));
    }
    let models_info = dataset.models_info(ModelSet::ModelsEval)?;
    // Unknown object -> (number of estimates, first estimate).
    let mut unknown: BTreeMap<u32, (usize, &BopEstimate)> = BTreeMap::new();
    for e in estimates {
        if !models_info.contains_key(&e.obj_id) {
            unknown.entry(e.obj_id).or_insert((0, e)).0 += 1;
        }
    }
    let Some((_, (_, first))) = unknown.iter().next() else {
        return Ok(());
    };
    let n: usize = unknown.values().map(|(n, _)| n).sum();
    Err(CliError::input(format!(
        "{}: {n} estimate(s) for object(s) {} that {} does not list (the dataset has objects {}); \
         first: scene {} image {} object {}; is the file for another dataset?",
        results_path.display(),
        join_ids(unknown.keys()),
        dataset.models_info_path(ModelSet::ModelsEval).display(),
        join_ids(models_info.keys()),
        first.scene_id,
        first.im_id,
        first.obj_id
    )))
}

fn join_ids<'a>(ids: impl Iterator<Item = &'a u32>) -> String {
    ids.map(u32::to_string).collect::<Vec<_>>().join(", ")
}

fn recall_cell(v: f64) -> String {
    format!("{v:.RECALL_DECIMALS$}")
}

/// Said under the summary when the dataset has no targets file.
const NO_TARGETS_FILE_NOTE: &str = "targets  no test_targets_bop19.json: every annotated object instance at least 10 % visible is a target\n\n";

/// The printed report: a summary, the table and the mean time per image.
pub fn render(report: &Report, args: &ScoreArgs, estimates: &[BopEstimate]) -> String {
    let images: BTreeSet<(u32, u32)> = estimates.iter().map(|e| (e.scene_id, e.im_id)).collect();
    let mut text = String::new();
    text.push_str(&format!(
        "results  {} ({} estimates, {} for targets)\n",
        args.results.display(),
        estimates.len(),
        report.n_estimates
    ));
    text.push_str(&format!(
        "dataset  {} (split {}): {} scene(s), {} image(s), {} targets of {} objects\n\n",
        args.dataset.display(),
        args.split,
        report.scene_ids.len(),
        report.im_ids.len(),
        report.n_targets,
        report.obj_ids.len()
    ));
    if !bb8_data::bop::targets_bop19_path_in(&args.dataset).is_file() {
        text.push_str(NO_TARGETS_FILE_NOTE);
    }

    let mut columns = vec![
        ("object", Align::Left),
        ("targets", Align::Right),
        ("estimates", Align::Right),
    ];
    columns.extend(
        report
            .metrics
            .iter()
            .map(|m| (m.key.as_str(), Align::Right)),
    );
    let mut table = Table::new(&columns);
    for obj in &report.obj_ids {
        let mut row = vec![
            obj.to_string(),
            count(&report.obj_n_targets, *obj),
            count(&report.obj_n_estimates, *obj),
        ];
        row.extend(
            report
                .metrics
                .iter()
                .map(|m| recall_cell(m.object_value(*obj).unwrap_or(0.0))),
        );
        table.row(row);
    }
    table.rule();
    let mut pooled = vec![
        "pooled".to_string(),
        report.n_targets.to_string(),
        report.n_estimates.to_string(),
    ];
    pooled.extend(report.metrics.iter().map(|m| recall_cell(m.value())));
    table.row(pooled);
    let mut mean = vec![
        "mean over objects".to_string(),
        String::new(),
        String::new(),
    ];
    mean.extend(
        report
            .metrics
            .iter()
            .map(|m| recall_cell(m.mean_over_objects())),
    );
    table.row(mean);
    text.push_str(&table.render());

    text.push('\n');
    match report.mean_time_per_image_s {
        Some(t) => text.push_str(&format!(
            "mean time per image: {t:.TIME_DECIMALS$} s (over the {} image(s) of the results file)\n",
            images.len()
        )),
        None if estimates.is_empty() => {
            text.push_str("mean time per image: none (the results file has no estimate)\n");
        }
        None => text.push_str("mean time per image: not measured (a row has a negative time)\n"),
    }
    text
}

fn count(map: &BTreeMap<u32, usize>, obj: u32) -> String {
    map.get(&obj).copied().unwrap_or(0).to_string()
}

/// Writes the JSON report atomically (see [`write_file_atomically`]).
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    write_file_atomically(path, bytes, "writing the JSON report")
}

/// Writes `bytes` to a temporary file beside `path`, then renames it over
/// `path`; on failure the temporary file is removed and `path` untouched.
/// `doing` names the output in the error (`"writing the plot"`).
pub fn write_file_atomically(
    path: &Path,
    bytes: &[u8],
    doing: &'static str,
) -> Result<(), CliError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent_dir(path).join(format!(".{name}.{}.tmp", std::process::id()));
    let written = fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
        .map_err(|e| CliError::io(&tmp, doing, e))
        .and_then(|()| fs::rename(&tmp, path).map_err(|e| CliError::io(path, doing, e)));
    if written.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    written
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parent_of_a_bare_name_is_the_current_folder() {
        assert_eq!(parent_dir(Path::new("out.json")), Path::new("."));
        assert_eq!(parent_dir(Path::new("a/out.json")), Path::new("a"));
    }

    #[test]
    fn recalls_print_with_four_decimals() {
        assert_eq!(recall_cell(0.465_277_777_777_777_85), "0.4653");
        assert_eq!(recall_cell(1.0), "1.0000");
    }

    #[test]
    fn atomic_write_replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("bb8-cli-atomic-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("r.json");
        fs::write(&path, "old").unwrap();
        write_atomically(&path, b"new").unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "new");
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 1);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn atomic_write_into_a_missing_folder_fails_cleanly() {
        let dir = std::env::temp_dir().join(format!("bb8-cli-missing-{}", std::process::id()));
        let err = write_atomically(&dir.join("r.json"), b"x").unwrap_err();
        assert!(err.to_string().contains("writing the JSON report"), "{err}");
        assert!(!dir.exists());
    }
}
