//! `bb8 fit-verifier`: fits a weights set's candidate verifier on frames
//! with ground truth and writes the set with it.
//!
//! For every target of the split, the pipeline poses each of the largest
//! `--candidates` segmented components ([`Bb8::candidate_poses`]); a
//! candidate is right when its centre lies within a quarter of the object's
//! ground-truth visible box from that box's centre (on both axes). A
//! logistic regression over the candidates' features
//! ([`bb8_candle::verify::CandidateFeatures`]) is fitted to those labels and
//! stored as the file's `bb8.verifier`; `bb8 eval --candidates N` and
//! `bb8 predict --candidates N` then keep the most probable candidate.
//! The frames must be synthetic (`bb8 synth` with a seed no training run
//! used): the real images one evaluates on must never be fitted on.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::PathBuf;

use bb8_candle::pipeline::{CandidatePose, MAX_CANDIDATES};
use bb8_candle::verify::{Verifier, FEATURE_NAMES};
use bb8_candle::weights::{write_with_metadata, FORMAT_VERSION, MAX_SPLIT_LEVELS};
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};
use bb8_core::Box2;
use bb8_data::BopDataset;
use bb8_train::verifier::{fit_logistic, FitConfig, Sample};
use clap::Args;

use crate::error::CliError;
use crate::eval::{load_frame, targets_per_image, visible_boxes};
use crate::score;

/// Options of `bb8 fit-verifier`.
#[derive(Debug, Args)]
#[command(after_help = "\
Example:
  bb8 synth --objects 1,5,6,8,9,10,11,12 --count 100 --per-image 8 --split test --seed 992 --out synth992
  bb8 fit-verifier --dataset synth992 --weights bb8-lmo.safetensors --out bb8-lmo-v.safetensors

Fit on synthetic frames only, never on the images you evaluate on.")]
pub struct FitVerifierArgs {
    /// BOP dataset folder with ground truth (scene_gt.json, scene_gt_info.json): synthetic frames
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Split folder name
    #[arg(long, value_name = "NAME", default_value = "test")]
    split: String,
    /// The weights set to fit a verifier for (it needs the objects' meshes)
    #[arg(long, value_name = "FILE")]
    weights: PathBuf,
    /// The weights file to write: the same nets with the verifier in its metadata
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Candidate locations posed per target, 2 to 8
    #[arg(long, value_name = "N", default_value_t = MAX_CANDIDATES as u16,
          value_parser = clap::value_parser!(u16).range(2..=MAX_CANDIDATES as i64))]
    candidates: u16,
    /// The coarse segmentation's threshold (0-1) the candidates are found at; the written set
    /// keeps it as its own (`tau_coarse`), so that run time finds the candidates the verifier was
    /// fitted on. Default: the set's own
    #[arg(long, value_name = "T", value_parser = crate::predict::parse_threshold)]
    coarse_threshold: Option<f32>,
    /// Split levels of the coarse map (0 to 4) the candidates are found with (`bb8 eval
    /// --split-levels`); the written set keeps the number as its own (`split_levels`). Default: the
    /// set's own
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u32).range(0..=i64::from(MAX_SPLIT_LEVELS)))]
    split_levels: Option<u32>,
}

/// Whether a candidate centred at `center` localises the object of visible box `b`.
fn is_right(center: (f64, f64), b: &Box2) -> bool {
    let (cu, cv) = (0.5 * (b.u_min + b.u_max), 0.5 * (b.v_min + b.v_max));
    (center.0 - cu).abs() <= 0.25 * b.width() && (center.1 - cv).abs() <= 0.25 * b.height()
}

/// How often a rule picks a right candidate, over the targets that have one.
#[derive(Debug, Default, Clone, Copy)]
struct PickCounts {
    targets: usize,
    with_a_right_candidate: usize,
    largest_right: usize,
    verifier_right: usize,
}

/// Runs `bb8 fit-verifier`.
pub fn run(args: &FitVerifierArgs, out: &mut dyn Write) -> Result<(), CliError> {
    score::check_output_file(&args.out, "the weights")?;
    let src = std::fs::read(&args.weights)
        .map_err(|e| CliError::input(format!("{}: {e}", args.weights.display())))?;
    let net = Bb8::from_bytes(&src)
        .map_err(|e| CliError::input(format!("{}: {e}", args.weights.display())))?;
    let ds = BopDataset::open(&args.dataset, &args.split)?;
    let known: BTreeSet<u32> = net.object_ids().into_iter().collect();
    let per_image = targets_per_image(&ds.targets()?, &known);
    if per_image.is_empty() {
        return Err(CliError::input(format!(
            "{}: no target of the objects {known:?} in the split: nothing to fit on",
            args.dataset.display()
        )));
    }
    let candidates = usize::from(args.candidates);
    let mut samples = Vec::new();
    let mut groups: Vec<(usize, usize)> = Vec::new(); // sample index range per target
    let mut scenes = BTreeMap::new();
    for (&(scene_id, im_id), objs) in &per_image {
        if let std::collections::btree_map::Entry::Vacant(e) = scenes.entry(scene_id) {
            e.insert(ds.scene(scene_id)?);
        }
        let scene = &scenes[&scene_id];
        let (img, k, path) = load_frame(&ds, scene, im_id)?;
        let image = ImageRgb8::new(img.as_raw(), img.width() as usize, img.height() as usize)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        let opts = EstimateOptions {
            objects: Some(objs.clone()),
            candidates,
            coarse_threshold: args.coarse_threshold,
            split_levels: args.split_levels,
            ..EstimateOptions::default()
        };
        let found: Vec<CandidatePose> = net
            .candidate_poses(&image, &k, &opts)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        let boxes = visible_boxes(scene, im_id, objs);
        for obj in objs {
            let Some(b) = boxes.get(obj) else { continue };
            let start = samples.len();
            for c in found.iter().filter(|c| c.obj_id == *obj) {
                samples.push(Sample {
                    features: c.features,
                    positive: is_right((c.center_px.x, c.center_px.y), b),
                });
            }
            if samples.len() > start {
                groups.push((start, samples.len()));
            }
        }
    }
    let cfg = FitConfig::default();
    let fit = fit_logistic(&samples, &cfg).map_err(|e| {
        CliError::input(format!(
            "{}: {e} (more or more varied frames are needed)",
            args.dataset.display()
        ))
    })?;
    let mut v = Verifier::new(fit.weights, fit.bias, serde_json::Value::Null);
    let mut counts = PickCounts::default();
    for &(a, b) in &groups {
        let g = &samples[a..b];
        counts.targets += 1;
        if g.iter().any(|s| s.positive) {
            counts.with_a_right_candidate += 1;
        }
        // Candidates come largest first, and rank 0 is the largest.
        if g.iter()
            .min_by(|x, y| x.features.rank.total_cmp(&y.features.rank))
            .is_some_and(|s| s.positive)
        {
            counts.largest_right += 1;
        }
        let best = g.iter().max_by(|x, y| {
            v.logit(&x.features)
                .total_cmp(&v.logit(&y.features))
                .then(y.features.rank.total_cmp(&x.features.rank))
        });
        if best.is_some_and(|s| s.positive) {
            counts.verifier_right += 1;
        }
    }
    let positives = samples.iter().filter(|s| s.positive).count();
    let threshold_arg = args
        .coarse_threshold
        .map_or_else(String::new, |t| format!(" --coarse-threshold {t}"));
    let levels_arg = args
        .split_levels
        .map_or_else(String::new, |n| format!(" --split-levels {n}"));
    v.provenance = serde_json::json!({
        "command": format!(
            "bb8 fit-verifier --dataset {} --split {} --weights {} --out {} --candidates {candidates}{threshold_arg}{levels_arg}",
            args.dataset.display(), args.split, args.weights.display(), args.out.display()
        ),
        "images": per_image.len(),
        "targets": counts.targets,
        "candidates": samples.len(),
        "right_candidates": positives,
        "label": "right: the candidate centre within a quarter of the ground-truth visible box's width and height from its centre",
        "fit": {"steps": cfg.steps, "learning_rate": cfg.learning_rate, "l2": cfg.l2, "loss": fit.loss},
        "picks": {
            "targets_with_a_right_candidate": counts.with_a_right_candidate,
            "largest_right": counts.largest_right,
            "verifier_right": counts.verifier_right,
        },
    });
    let mut meta = net.meta().clone();
    meta.verifier = Some(v);
    if let Some(t) = args.coarse_threshold {
        meta.thresholds.tau_coarse = t;
    }
    if let Some(n) = args.split_levels {
        meta.thresholds.split_levels = n;
    }
    meta.version = FORMAT_VERSION.into();
    write_with_metadata(&src, &meta, &args.out)
        .map_err(|e| CliError::input(format!("{}: {e}", args.out.display())))?;
    let mut report = format!(
        "{} images, {} targets, {} candidates ({positives} right), mean cross-entropy {:.4}\n\
         targets localised (of {} with a right candidate among {candidates}): largest component {}, verifier {}\n",
        per_image.len(),
        counts.targets,
        samples.len(),
        fit.loss,
        counts.with_a_right_candidate,
        counts.largest_right,
        counts.verifier_right
    );
    for (name, w) in FEATURE_NAMES.iter().zip(fit.weights) {
        report.push_str(&format!("  {name:26} {w:+.4}\n"));
    }
    report.push_str(&format!(
        "  {:26} {:+.4}\nwrote {}\n",
        "bias",
        fit.bias,
        args.out.display()
    ));
    out.write_all(report.as_bytes())
        .map_err(|e| CliError::io("<stdout>", "writing the summary", e))?;
    Ok(())
}
