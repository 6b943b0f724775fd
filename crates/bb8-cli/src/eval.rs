//! `bb8 eval`: runs the pipeline of a weights set on every target image of a
//! BOP split, writes a BOP19 results CSV, and scores it with the same code
//! as `bb8 score` (so `bb8 score` on the written CSV prints the same table).
//!
//! Beyond that table it prints the pipeline's time per object and stage and
//! why AR_VSD is missing, and on request writes the whole report as JSON
//! (`--report`) and the accuracy-vs-threshold plot of the paper's Fig. 6
//! (`--plot`). Every output is checked before the (slow) run and written to
//! a temporary file that is renamed when complete.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};
use bb8_core::{Box2, Intrinsics};
use bb8_data::bop::{ModelSet, Scene};
use bb8_data::{BopDataset, BopEstimate};
use bb8_eval::EvalConfig;
use clap::Args;

use crate::error::CliError;
use crate::eval_report::{self, ObjectTimes, RunInfo, VSD_NOTE};
use crate::fig6;
use crate::overlay::{self, OverlayFormat};
use crate::score::{self, ScoreArgs};

/// Options of `bb8 eval`.
#[derive(Debug, Args)]
#[command(after_help = "\
Example:
  bb8 eval --dataset testdata/lmo --weights ape.safetensors --out results_lmo-test.csv \\
           --report report.json --plot fig6.png --overlays 3,61,102 --overlay-dir overlays

The printed table is bb8 score's for the written CSV. AR_VSD (the third BOP19 metric) needs
the split's depth images and is not computed.")]
pub struct EvalArgs {
    /// BOP dataset folder (camera.json, models_eval/, test_targets_bop19.json or else every annotated instance at least 10 % visible, the split with rgb/)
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
    /// Also write the scorer's report as JSON (bop_toolkit eval_bop.py --json layout, as bb8 score --json)
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Also write bb8 eval's report as JSON: every metric pooled and per object, times, Fig. 6 curves
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// Also plot accuracy against the 2D-projection and ADD(-S) thresholds (the paper's Fig. 6) as a PNG
    #[arg(long, value_name = "PNG")]
    plot: Option<PathBuf>,
    /// Image ids to draw overlays of (ground truth green, estimates blue), comma-separated
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "IDS",
        requires = "overlay_dir"
    )]
    overlays: Vec<u32>,
    /// Folder for the overlays (created if missing): `overlay_<scene>_<image>.png` (or `.jpg`)
    #[arg(long, value_name = "DIR", requires = "overlays")]
    overlay_dir: Option<PathBuf>,
    /// The overlays' file format (jpg: JPEG at quality 90, far smaller for a photo)
    #[arg(long, value_enum, default_value_t = OverlayFormat::Png)]
    overlay_format: OverlayFormat,
    /// Localise each target by its ground-truth visible box (scene_gt_info.json bbox_visib)
    /// instead of the segmentation nets, as the paper's Table 1 does: a diagnostic that
    /// separates pose-net errors from localisation errors, not a BOP result
    #[arg(long)]
    known_boxes: bool,
    #[command(flatten)]
    estimate: crate::predict::EstimateArgs,
}

/// Runs `bb8 eval`.
pub fn run(args: &EvalArgs, out: &mut dyn Write) -> Result<(), CliError> {
    score::check_output_file(&args.out, "the results CSV")?;
    if let Some(p) = &args.report {
        score::check_output_file(p, "the report")?;
    }
    if let Some(p) = &args.plot {
        score::check_output_file(p, "the plot")?;
    }
    let net = Bb8::from_file(&args.weights)
        .map_err(|e| CliError::input(format!("{}: {e}", args.weights.display())))?;
    let ds = BopDataset::open(&args.dataset, &args.split)?;
    let targets = ds.targets()?;
    let known: BTreeSet<u32> = net.object_ids().into_iter().collect();
    let per_image = targets_per_image(&targets, &known);
    if per_image.is_empty() {
        let wanted: BTreeSet<u32> = targets.iter().map(|t| t.obj_id).collect();
        return Err(CliError::input(format!(
            "{}: the weights know objects {known:?}, the dataset's targets are objects {wanted:?}: nothing to evaluate",
            args.weights.display()
        )));
    }
    check_eval_models(&ds, &per_image)?;
    let wanted_overlays = overlay_images(args, &per_image)?;
    let run = estimate_all(
        &net,
        &ds,
        &per_image,
        &wanted_overlays,
        args.known_boxes,
        &args.estimate,
        args.overlay_format,
    )?;
    let (estimates, times) = (run.estimates, run.times);
    bb8_data::write_results(&args.out, &estimates)?;

    let score_args = ScoreArgs {
        dataset: args.dataset.clone(),
        results: args.out.clone(),
        split: args.split.clone(),
        json: args.json.clone(),
    };
    let config = EvalConfig {
        curve_proj_thresholds_px: eval_report::proj_curve_thresholds_px(),
        curve_add_thresholds_diameter_fraction: eval_report::add_curve_thresholds(),
        ..EvalConfig::default()
    };
    let (report, read_back) = score::evaluate(&score_args, config).inspect_err(|_| {
        // A CSV without its scores is a half-finished run: leave nothing.
        let _ = std::fs::remove_file(&args.out);
    })?;

    let mut text = format!(
        "{} estimates for {} images written to {}\n\n",
        estimates.len(),
        per_image.len(),
        args.out.display()
    );
    if args.known_boxes {
        text.push_str(KNOWN_BOXES_NOTE);
    }
    text.push_str(&score::render(&report, &score_args, &read_back));
    text.push_str(&format!("{VSD_NOTE}\n\n"));
    text.push_str("pipeline time per estimate (shared stages counted in full):\n");
    text.push_str(&eval_report::timing_table(&times));
    if let Some(p) = &args.json {
        text.push_str(&format!("scorer report written to {}\n", p.display()));
    }
    if let Some(p) = &args.report {
        let run = RunInfo {
            command: std::env::args().collect::<Vec<_>>().join(" "),
            weights: args.weights.display().to_string(),
            dataset: args.dataset.display().to_string(),
            split: args.split.clone(),
            results_csv: args.out.display().to_string(),
            images: per_image.len(),
        };
        let json = eval_report::report_json(&report, &times, &run);
        score::write_file_atomically(p, format!("{json:#}\n").as_bytes(), "writing the report")?;
        text.push_str(&format!("report written to {}\n", p.display()));
    }
    if let Some(p) = &args.plot {
        let png = fig6::render_png(&report, &net.object_ids())?;
        score::write_file_atomically(p, &png, "writing the plot")?;
        text.push_str(&format!("Fig. 6 plot written to {}\n", p.display()));
    }
    if let Some(dir) = &args.overlay_dir {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::io(dir, "creating the overlay folder", e))?;
        for ((scene_id, im_id), png) in &run.overlays {
            let path = dir.join(overlay::file_name(*scene_id, *im_id, args.overlay_format));
            score::write_file_atomically(&path, png, "writing an overlay")?;
            text.push_str(&format!("overlay written to {}\n", path.display()));
        }
    }
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| CliError::io("<stdout>", "writing the report", e))
}

/// The (scene, image) keys of `--overlays`: every target image with one of
/// the ids; an id that is no target image of the weights' objects is an
/// error (before the run).
fn overlay_images(
    args: &EvalArgs,
    per_image: &BTreeMap<(u32, u32), Vec<u32>>,
) -> Result<BTreeSet<(u32, u32)>, CliError> {
    let mut keys = BTreeSet::new();
    for id in &args.overlays {
        let found: Vec<(u32, u32)> = per_image
            .keys()
            .filter(|(_, im)| im == id)
            .copied()
            .collect();
        if found.is_empty() {
            return Err(CliError::input(format!(
                "--overlays: image {id} is not a target image (of the weights' objects) of {} split {}",
                args.dataset.display(),
                args.split
            )));
        }
        keys.extend(found);
    }
    if let Some(dir) = &args.overlay_dir {
        if dir.exists() && !dir.is_dir() {
            return Err(CliError::input(format!(
                "{}: --overlay-dir is a file, not a folder",
                dir.display()
            )));
        }
    }
    Ok(keys)
}

/// What the pipeline produced on the target images.
struct RunOutput {
    /// One per pose found; one time per image (the wall time of the image).
    estimates: Vec<BopEstimate>,
    /// Stage times per object.
    times: BTreeMap<u32, ObjectTimes>,
    /// The requested overlays, PNG-encoded, by (scene, image).
    overlays: BTreeMap<(u32, u32), Vec<u8>>,
}

/// What the report says first when the segmentation was bypassed.
const KNOWN_BOXES_NOTE: &str = "localisation: the ground-truth visible boxes (--known-boxes), not the segmentation nets: a diagnostic of the pose nets, not a BOP result\n\n";

/// The ground-truth visible box of each object of `objs` in one image: of
/// its most visible instance, for objects whose visible box is not empty.
pub(crate) fn visible_boxes(scene: &Scene, im_id: u32, objs: &[u32]) -> BTreeMap<u32, Box2> {
    let mut best: BTreeMap<u32, (f64, Box2)> = BTreeMap::new();
    let (Some(gts), Some(infos)) = (scene.gt.get(&im_id), scene.gt_info.get(&im_id)) else {
        return BTreeMap::new();
    };
    for (g, info) in gts.iter().zip(infos) {
        let [x, y, w, h] = info.bbox_visib;
        if !objs.contains(&g.obj_id) || x < 0 || y < 0 || w <= 0 || h <= 0 {
            continue;
        }
        let b = Box2 {
            u_min: x as f64,
            v_min: y as f64,
            u_max: (x + w) as f64,
            v_max: (y + h) as f64,
        };
        if best
            .get(&g.obj_id)
            .is_none_or(|(v, _)| info.visib_fract > *v)
        {
            best.insert(g.obj_id, (info.visib_fract, b));
        }
    }
    best.into_iter().map(|(id, (_, b))| (id, b)).collect()
}

/// The scorer's inputs for the evaluated objects (`models_eval/models_info.json`
/// and each object's mesh there), checked before the estimation, so that a
/// dataset the scorer cannot use fails at once and no results CSV is left.
fn check_eval_models(
    ds: &BopDataset,
    per_image: &BTreeMap<(u32, u32), Vec<u32>>,
) -> Result<(), CliError> {
    let info = ds.models_info(ModelSet::ModelsEval)?;
    let objects: BTreeSet<u32> = per_image.values().flatten().copied().collect();
    for obj_id in objects {
        let path = ds.model_path(ModelSet::ModelsEval, obj_id);
        if !info.contains_key(&obj_id) {
            return Err(CliError::input(format!(
                "{}: object {obj_id} is not in it, and the scorer needs its diameter and symmetries",
                ds.models_info_path(ModelSet::ModelsEval).display()
            )));
        }
        if !path.is_file() {
            return Err(CliError::input(format!(
                "{}: no such file (the scorer's mesh of object {obj_id})",
                path.display()
            )));
        }
    }
    Ok(())
}

/// The target objects of each image `(scene_id, im_id)` of `targets`, only
/// those in `known` (the objects of a weights set).
pub(crate) fn targets_per_image(
    targets: &[bb8_data::bop::Target],
    known: &BTreeSet<u32>,
) -> BTreeMap<(u32, u32), Vec<u32>> {
    let mut per_image: BTreeMap<(u32, u32), Vec<u32>> = BTreeMap::new();
    for t in targets.iter().filter(|t| known.contains(&t.obj_id)) {
        per_image
            .entry((t.scene_id, t.im_id))
            .or_default()
            .push(t.obj_id);
    }
    per_image
}

/// Image `im_id` of `scene` (RGB8), its intrinsics and its path, or an error
/// naming the file at fault.
pub(crate) fn load_frame(
    ds: &BopDataset,
    scene: &Scene,
    im_id: u32,
) -> Result<(image::RgbImage, Intrinsics, PathBuf), CliError> {
    let scene_id = scene.scene_id;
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
    Ok((img, k, path))
}

/// Runs the pipeline on every image of `per_image` for its objects (on the
/// ground-truth visible boxes with `known_boxes`), and draws the overlays of
/// the images in `overlays`.
fn estimate_all(
    net: &Bb8,
    ds: &BopDataset,
    per_image: &BTreeMap<(u32, u32), Vec<u32>>,
    overlays: &BTreeSet<(u32, u32)>,
    known_boxes: bool,
    estimate: &crate::predict::EstimateArgs,
    overlay_format: OverlayFormat,
) -> Result<RunOutput, CliError> {
    let overlay_objects = overlay::objects_of(net)?;
    let mut drawn = BTreeMap::new();
    let mut scenes = BTreeMap::new();
    let mut estimates = Vec::new();
    let mut times: BTreeMap<u32, ObjectTimes> = BTreeMap::new();
    for (&(scene_id, im_id), objs) in per_image {
        if let std::collections::btree_map::Entry::Vacant(e) = scenes.entry(scene_id) {
            e.insert(ds.scene(scene_id)?);
        }
        let scene = &scenes[&scene_id];
        let (img, k, path) = load_frame(ds, scene, im_id)?;
        let (w, h) = (img.width() as usize, img.height() as usize);
        let t0 = Instant::now();
        let image = ImageRgb8::new(img.as_raw(), w, h)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        let opts = estimate.apply(
            net,
            EstimateOptions {
                objects: Some(objs.clone()),
                known_boxes: known_boxes.then(|| visible_boxes(scene, im_id, objs)),
                ..EstimateOptions::default()
            },
        );
        let est = net
            .estimate(&image, &k, &opts)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        let time_s = t0.elapsed().as_secs_f64();
        for obj in objs {
            times.entry(*obj).or_default().images += 1;
        }
        if overlays.contains(&(scene_id, im_id)) {
            let mut canvas = img.clone();
            let gts: Vec<_> = scene
                .gt
                .get(&im_id)
                .map(|g| {
                    g.iter()
                        .filter(|g| objs.contains(&g.obj_id))
                        .cloned()
                        .collect()
                })
                .unwrap_or_default();
            let poses: Vec<_> = est.iter().map(|e| (e.obj_id, e.pose)).collect();
            overlay::draw(&mut canvas, &k, &gts, &poses, &overlay_objects)?;
            drawn.insert(
                (scene_id, im_id),
                overlay::encode(&canvas, overlay_format, &path)?,
            );
        }
        for e in est {
            times.entry(e.obj_id).or_default().add(&e.timings);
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
    Ok(RunOutput {
        estimates,
        times,
        overlays: drawn,
    })
}
