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
//!
//! With `--net-dataset`, a small net (`verifier_net`) is first trained on
//! the candidates of those frames, labelled the same way, to tell from the
//! window beside the pose's rendering whether they are one object; its logit
//! becomes the logistic model's ninth feature (`net_logit`), which is then
//! fitted on `--dataset`'s candidates, frames the net never saw.
//! The frames must be synthetic (`bb8 synth` with a seed no training run
//! used): the real images one evaluates on must never be fitted on.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::PathBuf;

use bb8_candle::nets::WindowNetConfig;
use bb8_candle::pipeline::{CandidatePose, MAX_CANDIDATES};
use bb8_candle::verify::{Verifier, NET_LOGIT_INDEX};
use bb8_candle::weights::{
    with_net, write_with_metadata, NetConfig, StoreDtype, FORMAT_VERSION, MAX_SPLIT_LEVELS,
};
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};
use bb8_core::Box2;
use bb8_data::BopDataset;
use bb8_train::checkpoint::Checkpoint;
use bb8_train::verifier::{fit_logistic, FitConfig, Sample};
use bb8_train::verifier_net::{train_verifier_net, NetPlan, NetSamples};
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

With the verifier's net, trained on other synthetic frames first:
  bb8 synth --objects 1,5,6,8,9,10,11,12 --count 100 --per-image 8 --split test --seed 3001 --out net3001
  bb8 fit-verifier --dataset synth992 --net-dataset net3001 --weights bb8-lmo.safetensors --out bb8-lmo-n.safetensors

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
    /// BOP dataset folders with ground truth (synthetic frames other than `--dataset`'s; several
    /// comma-separated or repeated) to train the verifier's net on; the written set then holds
    /// that net (`verifier_net`) and its verifier scores the net's logit too. Without it, a set's
    /// own net (if any) is kept
    #[arg(long, value_name = "DIR", value_delimiter = ',')]
    net_dataset: Vec<PathBuf>,
    /// Optimiser steps of the verifier's net (with `--net-dataset`)
    #[arg(long, value_name = "N", default_value_t = NetPlan::default().steps, requires = "net_dataset",
          value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    net_steps: u64,
    /// Checkpoint file of the net's training (with `--net-dataset`): a stopped run resumes from
    /// it. Default: none
    #[arg(long, value_name = "FILE", requires = "net_dataset")]
    net_checkpoint: Option<PathBuf>,
}

/// The candidates of every target of a split, labelled, with the sample
/// index range of each target that has candidates, and the number of
/// images.
struct Labelled {
    samples: Vec<Sample>,
    groups: Vec<(usize, usize)>,
    net_inputs: Vec<Vec<u8>>,
    images: usize,
}

/// Poses the candidates of every target of `dataset` with `net` and labels
/// them ([`is_right`]).
fn labelled_candidates(
    net: &Bb8,
    dataset: &std::path::Path,
    args: &FitVerifierArgs,
) -> Result<Labelled, CliError> {
    let ds = BopDataset::open(dataset, &args.split)?;
    let known: BTreeSet<u32> = net.object_ids().into_iter().collect();
    let per_image = targets_per_image(&ds.targets()?, &known);
    if per_image.is_empty() {
        return Err(CliError::input(format!(
            "{}: no target of the objects {known:?} in the split: nothing to fit on",
            dataset.display()
        )));
    }
    let mut out = Labelled {
        samples: Vec::new(),
        groups: Vec::new(),
        net_inputs: Vec::new(),
        images: per_image.len(),
    };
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
            candidates: usize::from(args.candidates),
            coarse_threshold: args.coarse_threshold,
            split_levels: args.split_levels,
            ..EstimateOptions::default()
        };
        let mut found: Vec<CandidatePose> = net
            .candidate_poses(&image, &k, &opts)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        let boxes = visible_boxes(scene, im_id, objs);
        for obj in objs {
            let Some(b) = boxes.get(obj) else { continue };
            let start = out.samples.len();
            for c in found.iter_mut().filter(|c| c.obj_id == *obj) {
                out.samples.push(Sample {
                    features: c.features,
                    positive: is_right((c.center_px.x, c.center_px.y), b),
                });
                out.net_inputs
                    .push(std::mem::take(&mut c.verifier_net_input));
            }
            if out.samples.len() > start {
                out.groups.push((start, out.samples.len()));
            }
        }
    }
    Ok(out)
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

/// Folders as `--net-dataset` takes them: comma-separated.
fn dataset_list(dirs: &[PathBuf]) -> String {
    dirs.iter()
        .map(|d| d.display().to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// What training the verifier's net did.
struct NetReport {
    datasets: Vec<PathBuf>,
    images: usize,
    samples: usize,
    positives: usize,
    steps: u64,
    final_loss: f64,
    seconds: f64,
}

impl NetReport {
    fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "datasets": self.datasets.iter().map(|d| d.display().to_string()).collect::<Vec<_>>(),
            "images": self.images,
            "candidates": self.samples,
            "right_candidates": self.positives,
            "steps": self.steps,
            "final_loss": self.final_loss,
            "train_seconds": self.seconds,
        })
    }

    fn summary(&self) -> String {
        format!(
            "verifier net: {} images of {}, {} candidates ({} right), {} steps in {:.0} s, final loss {:.4}\n",
            self.images,
            dataset_list(&self.datasets),
            self.samples,
            self.positives,
            self.steps,
            self.seconds,
            self.final_loss
        )
    }
}

/// Trains the verifier's net on the candidates of the frames in `dirs`
/// (in order) and returns the set `src` with it (`verifier_net`, replacing
/// one it had).
fn add_verifier_net(
    net: &Bb8,
    src: &[u8],
    dirs: &[PathBuf],
    args: &FitVerifierArgs,
) -> Result<(Vec<u8>, NetReport), CliError> {
    let size = net.meta().window_rule.size_px;
    let mut samples = NetSamples::new(size);
    let mut images = 0;
    for dir in dirs {
        let labelled = labelled_candidates(net, dir, args)?;
        images += labelled.images;
        for (s, input) in labelled.samples.iter().zip(&labelled.net_inputs) {
            samples
                .push(input, s.positive)
                .map_err(|e| CliError::input(format!("{}: {e}", dir.display())))?;
        }
    }
    let dir = dataset_list(dirs);
    let plan = NetPlan {
        steps: args.net_steps,
        ..NetPlan::default()
    };
    let ckpt = args.net_checkpoint.as_ref().map(Checkpoint::new);
    let (vars, loop_report) = train_verifier_net(&samples, &plan, ckpt.as_ref()).map_err(|e| {
        CliError::input(format!(
            "{dir}: the verifier's net: {e} (more or more varied frames are needed)"
        ))
    })?;
    let mut meta = net.meta().clone();
    meta.nets.insert(
        "verifier_net".into(),
        NetConfig::Window(WindowNetConfig {
            input_px: size,
            ..WindowNetConfig::verifier_tiny()
        }),
    );
    // The old verifier may not score the new net; it is refitted next.
    if meta.verifier.as_ref().is_some_and(Verifier::uses_net) {
        meta.verifier = None;
    }
    let bytes = with_net(src, &meta, "verifier_net", &vars, StoreDtype::F16)
        .map_err(|e| CliError::input(format!("{}: {e}", args.weights.display())))?;
    Ok((
        bytes,
        NetReport {
            datasets: dirs.to_vec(),
            images,
            samples: samples.len(),
            positives: samples.labels.iter().filter(|&&p| p).count(),
            steps: plan.steps,
            final_loss: loop_report.final_loss,
            seconds: loop_report.total_seconds,
        },
    ))
}

/// Runs `bb8 fit-verifier`.
pub fn run(args: &FitVerifierArgs, out: &mut dyn Write) -> Result<(), CliError> {
    score::check_output_file(&args.out, "the weights")?;
    let src = std::fs::read(&args.weights)
        .map_err(|e| CliError::input(format!("{}: {e}", args.weights.display())))?;
    let net = Bb8::from_bytes(&src)
        .map_err(|e| CliError::input(format!("{}: {e}", args.weights.display())))?;
    let (net, bytes, net_report) = match args.net_dataset.as_slice() {
        [] => (net, src.clone(), None),
        dirs => {
            let (with, report) = add_verifier_net(&net, &src, dirs, args)?;
            let net = Bb8::from_bytes(&with)
                .map_err(|e| CliError::input(format!("{}: {e}", args.weights.display())))?;
            (net, with, Some(report))
        }
    };
    let has_net = net.meta().nets.contains_key("verifier_net");
    let Labelled {
        samples,
        groups,
        images,
        ..
    } = labelled_candidates(&net, &args.dataset, args)?;
    let candidates = usize::from(args.candidates);
    let cfg = FitConfig::default();
    let fit = fit_logistic(&samples, &cfg).map_err(|e| {
        CliError::input(format!(
            "{}: {e} (more or more varied frames are needed)",
            args.dataset.display()
        ))
    })?;
    let mut v = Verifier::new(fit.weights, fit.bias, serde_json::Value::Null);
    if !has_net {
        // No net, no `net_logit`: the verifier of a set without one.
        v.features.truncate(NET_LOGIT_INDEX);
        v.weights.truncate(NET_LOGIT_INDEX);
    }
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
    let net_arg = if args.net_dataset.is_empty() {
        String::new()
    } else {
        format!(
            " --net-dataset {} --net-steps {}",
            dataset_list(&args.net_dataset),
            args.net_steps
        )
    };
    v.provenance = serde_json::json!({
        "command": format!(
            "bb8 fit-verifier --dataset {} --split {} --weights {} --out {} --candidates {candidates}{threshold_arg}{levels_arg}{net_arg}",
            args.dataset.display(), args.split, args.weights.display(), args.out.display()
        ),
        "images": images,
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
    if let Some(r) = &net_report {
        v.provenance["net"] = r.to_json();
    }
    let mut meta = net.meta().clone();
    meta.verifier = Some(v);
    if let Some(t) = args.coarse_threshold {
        meta.thresholds.tau_coarse = t;
    }
    if let Some(n) = args.split_levels {
        meta.thresholds.split_levels = n;
    }
    meta.version = FORMAT_VERSION.into();
    write_with_metadata(&bytes, &meta, &args.out)
        .map_err(|e| CliError::input(format!("{}: {e}", args.out.display())))?;
    let mut report = format!(
        "{} images, {} targets, {} candidates ({positives} right), mean cross-entropy {:.4}\n\
         targets localised (of {} with a right candidate among {candidates}): largest component {}, verifier {}\n",
        images,
        counts.targets,
        samples.len(),
        fit.loss,
        counts.with_a_right_candidate,
        counts.largest_right,
        counts.verifier_right
    );
    if let Some(r) = &net_report {
        report.push_str(&r.summary());
    }
    let v = meta
        .verifier
        .as_ref()
        .ok_or_else(|| CliError::input("internal: no verifier"))?;
    for (name, w) in v.features.iter().zip(&v.weights) {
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
