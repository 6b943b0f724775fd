//! The bb8 demo: the shipped LM-O weights on the three real LM-O development
//! images bundled in `assets/lmo-dev`.
//!
//! ```text
//! cargo run --release --example demo [-- --weights FILE] [--out-dir DIR] [--json FILE]
//! ```
//!
//! Writes `demo-out/overlay_<im_id>.png` (ground truth green, estimates blue,
//! as the paper's Fig. 1) and `demo-out/poses.json` (the schema of
//! `bb8 predict --json`, plus the errors against the ground truth), and
//! prints the per-stage times and, per object, the rotation and translation
//! error against the bundled ground truth (up to the object's symmetries).
//! With a set that has a candidate verifier (the shipped one does) each object
//! is looked for at its [`bb8_candle::pipeline::RECOMMENDED_CANDIDATES`] largest
//! segmented components (`cand`: the one kept, 0 = the largest).
//! Exit code 0 on success, 1 with one `error: …` line otherwise.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use bb8_candle::json::{EstimateRecord, ImageRecord};
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};
use bb8_core::Bbox3;
use bb8_data::viz::{draw_pose, ESTIMATE_BLUE, GT_GREEN};
use bb8_examples::{
    pose_error, repo_dir, write_atomically, DevSet, LMO_DEV_DIR, LMO_MODELS_INFO, SHIPPED_WEIGHTS,
};

/// Command-line options.
struct Options {
    weights: PathBuf,
    out_dir: PathBuf,
    json: Option<PathBuf>,
}

fn parse_args() -> Result<Options, String> {
    let mut o = Options {
        weights: repo_dir().join(SHIPPED_WEIGHTS),
        out_dir: PathBuf::from("demo-out"),
        json: None,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--weights" => o.weights = PathBuf::from(value()?),
            "--out-dir" => o.out_dir = PathBuf::from(value()?),
            "--json" => o.json = Some(PathBuf::from(value()?)),
            "-h" | "--help" => {
                println!(
                    "usage: demo [--weights FILE] [--out-dir DIR] [--json FILE]\n\
                     defaults: --weights {SHIPPED_WEIGHTS}, --out-dir demo-out, --json <out-dir>/poses.json"
                );
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument `{other}`; try --help")),
        }
    }
    Ok(o)
}

fn main() -> ExitCode {
    match parse_args().and_then(|o| run(&o)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(o: &Options) -> Result<(), String> {
    if !o.weights.is_file() {
        return Err(format!(
            "{}: no such weights file (the shipped LM-O weights are {SHIPPED_WEIGHTS}; \
             any weights file can be given with --weights, e.g. weights_format/fixtures/valid.safetensors)",
            o.weights.display()
        ));
    }
    let t0 = Instant::now();
    let net = Bb8::from_file(&o.weights).map_err(|e| e.to_string())?;
    let load_ms = t0.elapsed().as_secs_f64() * 1e3;
    let repo = repo_dir();
    let set = DevSet::open(&repo.join(LMO_DEV_DIR), &repo.join(LMO_MODELS_INFO))
        .map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&o.out_dir).map_err(|e| format!("{}: {e}", o.out_dir.display()))?;
    let json_path = o
        .json
        .clone()
        .unwrap_or_else(|| o.out_dir.join("poses.json"));
    let known = net.object_ids();
    println!(
        "weights {} ({} object(s): {:?}) loaded in {load_ms:.1} ms",
        o.weights.display(),
        known.len(),
        known
    );

    let mut records = Vec::new();
    let mut errors = Vec::new();
    for im in &set.images {
        let rgb = image::open(&im.rgb_path)
            .map_err(|e| format!("{}: {e}", im.rgb_path.display()))?
            .to_rgb8();
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let frame = ImageRgb8::new(rgb.as_raw(), w, h).map_err(|e| e.to_string())?;
        let k = im.camera.intrinsics;
        let t = Instant::now();
        let estimates = net
            .estimate(
                &frame,
                &k,
                &EstimateOptions {
                    candidates: net.recommended_candidates(),
                    box_depth: net.recommended_box_depth(),
                    range_choice: net.recommended_range_choice(),
                    window_scales: net.recommended_window_scales(),
                    align_rounds: net.recommended_align_rounds(),
                    aligned_hypotheses: net.recommended_aligned_hypotheses(),
                    fine_align_passes: net.recommended_fine_align_passes(),
                    ..EstimateOptions::default()
                },
            )
            .map_err(|e| format!("{}: {e}", im.rgb_path.display()))?;
        let estimate_ms = t.elapsed().as_secs_f64() * 1e3;

        // The overlay: ground truth of the objects the weights know in
        // green, then the estimates in blue on top.
        let mut overlay = rgb.clone();
        for info in &net.meta().objects {
            let bbox = Bbox3::from_extents(info.bbox_min_mm, info.bbox_size_mm)
                .map_err(|e| e.to_string())?;
            let sym = info.symmetry().map_err(|e| e.to_string())?;
            for g in im.gt.iter().filter(|g| g.obj_id == info.obj_id) {
                draw_pose(&mut overlay, &k, &g.pose(), &bbox, &sym, GT_GREEN)
                    .map_err(|e| e.to_string())?;
            }
            for e in estimates.iter().filter(|e| e.obj_id == info.obj_id) {
                draw_pose(&mut overlay, &k, &e.pose, &bbox, &sym, ESTIMATE_BLUE)
                    .map_err(|e| e.to_string())?;
            }
        }
        let overlay_path = o.out_dir.join(format!("overlay_{:06}.png", im.im_id));
        let mut png = Vec::new();
        overlay
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| e.to_string())?;
        write_atomically(&overlay_path, &png)
            .map_err(|e| format!("{}: {e}", overlay_path.display()))?;

        println!(
            "\n{} ({w}x{h}): {} estimate(s) in {estimate_ms:.1} ms -> {}",
            display(&im.rgb_path, &repo),
            estimates.len(),
            overlay_path.display()
        );
        if let Some(first) = estimates.first() {
            let t = first.timings;
            println!(
                "  shared: resize {:.1} ms, coarse segmentation {:.1} ms",
                t.resize_s * 1e3,
                t.coarse_s * 1e3
            );
        }
        println!("  obj  name          fine ms  class ms  corners ms  pnp ms  verify ms  cand   score  rmse px   R err deg  t err mm");
        let mut recs = Vec::new();
        for e in &estimates {
            let name = net
                .meta()
                .objects
                .iter()
                .find(|i| i.obj_id == e.obj_id)
                .map_or("", |i| i.name.as_str());
            let gt = im.gt.iter().find(|g| g.obj_id == e.obj_id);
            let err = gt.map(|g| pose_error(&e.pose, &g.pose(), set.models.get(&e.obj_id)));
            let t = e.timings;
            println!(
                "  {:>3}  {:<12} {:>8.2} {:>9.2} {:>11.2} {:>7.2} {:>10.2} {:>5} {:>7.3} {:>8.2}   {}",
                e.obj_id,
                name,
                t.fine_s * 1e3,
                t.classifier_s * 1e3,
                t.corners_s * 1e3,
                t.pnp_s * 1e3,
                t.verify_s * 1e3,
                e.candidate,
                e.score,
                e.reprojection_rmse_px,
                match err {
                    Some((re, te)) => format!("{re:>9.2} {te:>9.1}"),
                    None => "   (no ground truth for this object)".to_string(),
                }
            );
            if let Some((re, te)) = err {
                errors.push(serde_json::json!({
                    "im_id": im.im_id, "obj_id": e.obj_id,
                    "rotation_error_deg": re, "translation_error_mm": te,
                }));
            }
            recs.push(EstimateRecord::new(e, name));
        }
        let missed: Vec<u32> = im
            .gt
            .iter()
            .map(|g| g.obj_id)
            .filter(|id| known.contains(id) && !estimates.iter().any(|e| e.obj_id == *id))
            .collect();
        if !missed.is_empty() {
            println!("  not found (in the ground truth): {missed:?}");
        }
        records.push(ImageRecord {
            image: display(&im.rgb_path, &repo),
            width: w,
            height: h,
            estimate_ms,
            overlay: Some(overlay_path.display().to_string()),
            estimates: recs,
        });
    }

    let k = set.images.first().map(|i| i.camera.intrinsics);
    let report = serde_json::json!({
        "weights": o.weights.display().to_string(),
        "camera": k.map(|k| serde_json::json!({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy})),
        "images": records,
        "gt_errors": errors,
    });
    let text = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    write_atomically(&json_path, format!("{text}\n").as_bytes())
        .map_err(|e| format!("{}: {e}", json_path.display()))?;
    println!("\nposes written to {}", json_path.display());
    Ok(())
}

/// `path` relative to the repository root when it lies in it (stable
/// across machines and build folders, so two runs' JSON files compare).
fn display(path: &Path, repo: &Path) -> String {
    let (p, r) = (path.canonicalize(), repo.canonicalize());
    match (&p, &r) {
        (Ok(p), Ok(r)) => p.strip_prefix(r).unwrap_or(p).display().to_string(),
        _ => path.display().to_string(),
    }
}
