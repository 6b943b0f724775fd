//! `bb8 eval`: runs the pipeline of a weights set on every target image of a
//! BOP split, writes a BOP19 results CSV, and scores it with the same code
//! as `bb8 score` (so `bb8 score` on the written CSV prints the same table).

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};
use bb8_core::Intrinsics;
use bb8_data::{BopDataset, BopEstimate};
use clap::Args;

use crate::error::CliError;
use crate::score::{self, ScoreArgs};

/// Options of `bb8 eval`.
#[derive(Debug, Args)]
#[command(
    after_help = "Example:\n  bb8 eval --dataset testdata/lmo --weights ape.safetensors --out results_lmo-test.csv"
)]
pub struct EvalArgs {
    /// BOP dataset folder (camera.json, models_eval/, test_targets_bop19.json, the split with rgb/)
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Weights file (bb8 weights format)
    #[arg(long, value_name = "FILE")]
    weights: PathBuf,
    /// Output BOP19 results CSV
    #[arg(long, value_name = "CSV")]
    out: PathBuf,
    /// Split folder
    #[arg(long, value_name = "NAME", default_value = "test")]
    split: String,
    /// Also write the score report as JSON
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// Runs `bb8 eval`.
pub fn run(args: &EvalArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let net = Bb8::from_file(&args.weights)
        .map_err(|e| CliError::input(format!("{}: {e}", args.weights.display())))?;
    let ds = BopDataset::open(&args.dataset, &args.split)?;
    let targets = ds.targets_bop19()?;
    let known: BTreeSet<u32> = net.object_ids().into_iter().collect();
    // Target objects per image, restricted to the objects the weights know.
    let mut per_image: BTreeMap<(u32, u32), Vec<u32>> = BTreeMap::new();
    for t in &targets {
        if known.contains(&t.obj_id) {
            per_image
                .entry((t.scene_id, t.im_id))
                .or_default()
                .push(t.obj_id);
        }
    }
    if per_image.is_empty() {
        let wanted: BTreeSet<u32> = targets.iter().map(|t| t.obj_id).collect();
        return Err(CliError::input(format!(
            "{}: the weights know objects {known:?}, the dataset's targets are objects {wanted:?}: nothing to evaluate",
            args.weights.display()
        )));
    }
    let mut scenes = BTreeMap::new();
    let mut estimates = Vec::new();
    for (&(scene_id, im_id), objs) in &per_image {
        if let std::collections::btree_map::Entry::Vacant(e) = scenes.entry(scene_id) {
            e.insert(ds.scene(scene_id)?);
        }
        let scene = &scenes[&scene_id];
        let cam = scene.camera.get(&im_id).ok_or_else(|| {
            CliError::input(format!(
                "{}: no camera for image {im_id}",
                ds.scene_camera_path(scene_id).display()
            ))
        })?;
        let k = Intrinsics::from_k_row_major(&cam.cam_k).map_err(|e| {
            CliError::input(format!(
                "{}: image {im_id}: cam_K: {e}",
                ds.scene_camera_path(scene_id).display()
            ))
        })?;
        let path = ds.rgb_path(scene_id, im_id);
        let img = image::open(&path)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?
            .to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let t0 = Instant::now();
        let image = ImageRgb8::new(img.as_raw(), w, h)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        let opts = EstimateOptions {
            objects: Some(objs.clone()),
            known_boxes: None,
            ..EstimateOptions::default()
        };
        let est = net
            .estimate(&image, &k, &opts)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        let time_s = t0.elapsed().as_secs_f64();
        for e in est {
            let t = e.pose.cam_t_obj;
            estimates.push(BopEstimate {
                scene_id,
                im_id,
                obj_id: e.obj_id,
                score: f64::from(e.score),
                cam_r_m2c: e.pose.r_row_major(),
                cam_t_m2c_mm: [t.x, t.y, t.z],
                time_s,
            });
        }
    }
    bb8_data::write_results(&args.out, &estimates)?;
    writeln!(
        out,
        "{} estimates for {} images written to {}\n",
        estimates.len(),
        per_image.len(),
        args.out.display()
    )
    .map_err(|e| CliError::io("<stdout>", "writing the summary", e))?;
    score::run(
        &ScoreArgs {
            dataset: args.dataset.clone(),
            results: args.out.clone(),
            split: args.split.clone(),
            json: args.json.clone(),
        },
        out,
    )
}
