//! `bb8 predict`: the poses of the objects of a weights set in one image, a
//! list of images or a folder of images (as a photo set or the frames of a
//! video), with the weights loaded once.
//!
//! Output: a summary on stdout; with `--json` the poses, one
//! [`ImageRecord`] per image (schema in [`bb8_candle::json`]); with `--out`
//! (one image) or `--out-dir` an overlay picture with each estimate's box,
//! or cylinder for an object of revolution, in blue ([`bb8_data::viz`]).
//!
//! Every input is checked before the first image is processed, and outputs
//! are written only when all images are done: overlays are staged in a
//! temporary folder beside `--out-dir` and moved in at the end, files are
//! written to a temporary name and renamed, so a failure leaves no partial
//! output behind.

use std::collections::BTreeSet;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use bb8_candle::align::{MAX_ALIGN_ROUNDS, MAX_FINE_ALIGN_PASSES};
use bb8_candle::grades::{check_colour_grades, ColourGrade};
use bb8_candle::json::{EstimateRecord, ImageRecord};
use bb8_candle::pipeline::{MAX_ALIGNED_HYPOTHESES, MAX_CANDIDATES, MAX_RECENTRE_PASSES};
use bb8_candle::refine::MAX_REFINE_ITERATIONS;
use bb8_candle::weights::MAX_SPLIT_LEVELS;
use bb8_candle::{Bb8, Estimate, EstimateOptions, ImageRgb8};
use bb8_core::{Bbox3, Intrinsics};
use bb8_data::viz::{draw_pose, ESTIMATE_BLUE};
use clap::{ArgGroup, Args};
use image::RgbImage;

use crate::align_gradient::AlignGradientArg;
use crate::box_depth::BoxDepthArg;
use crate::error::CliError;
use crate::overlay::OverlayFormat;
use crate::range_choice::RangeChoiceArg;
use crate::refine_kind::RefineKindArg;
use crate::score::{parent_dir, write_file_atomically};

/// The file name standing for the standard output in `--json -`.
const STDOUT_ARG: &str = "-";

/// File extensions `--images DIR` picks up (compared in lower case).
const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// Milliseconds per second.
const MS_PER_S: f64 = 1e3;

/// Options of `bb8 predict`.
#[derive(Debug, Args)]
#[command(
    group(ArgGroup::new("input").required(true).args(["image", "images"])),
    after_help = "\
Examples (the LM-O camera; the bundled LM-O development images):
  bb8 predict --weights assets/weights/bb8-lmo.safetensors --image assets/lmo-dev/rgb/000102.png \\
      --camera 572.4114,573.57043,325.2611,242.04899 --out overlay.png --json poses.json
  bb8 predict --weights W --images assets/lmo-dev/rgb --camera 572.4114,573.57043,325.2611,242.04899 \\
      --objects 1,5 --out-dir overlays --json -

JSON: {\"weights\", \"camera\": {fx, fy, cx, cy}, \"images\": [one record per image: image, width,
height, estimate_ms, overlay, estimates: [obj_id, name, R (row-major 3x3, object to camera), t_mm,
score, corners_px, reprojection_rmse_px, center_px, box_px, range, candidate, verification,
time_ms per stage]]}.
Objects that are not found in an image are absent from its estimates."
)]
pub struct PredictArgs {
    /// Weights file (bb8 weights format, weights_format/SPEC.md)
    #[arg(long, value_name = "FILE")]
    weights: PathBuf,
    /// Input image(s), PNG or JPEG (several may follow one --image)
    #[arg(long, value_name = "IMG", num_args = 1..)]
    image: Vec<PathBuf>,
    /// Folder of input images: every .png, .jpg and .jpeg in it, in name order
    #[arg(long, value_name = "DIR")]
    images: Option<PathBuf>,
    /// Pinhole intrinsics of the images, fx,fy,cx,cy in pixels
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = parse_camera, allow_hyphen_values = true)]
    camera: Intrinsics,
    /// Only these objects (BOP ids, comma-separated); default: every object of the weights
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    objects: Option<Vec<u32>>,
    /// Overlay picture of the one input image, estimates in blue: JPEG when the name ends in .jpg
    /// or .jpeg, else PNG
    #[arg(long, value_name = "FILE", conflicts_with = "out_dir")]
    out: Option<PathBuf>,
    /// Folder for the overlay pictures, one per image named after it (created when missing)
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// The format of the --out-dir pictures (jpg: JPEG at quality 90, far smaller for a photo)
    #[arg(long, value_enum, default_value_t = OverlayFormat::Png, requires = "out_dir")]
    overlay_format: OverlayFormat,
    /// Write the poses as JSON; '-' for the standard output (then no summary is printed)
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    #[command(flatten)]
    estimate: EstimateArgs,
}

/// The pipeline options `bb8 predict` and `bb8 eval` share: candidate
/// locations, refinement, the depth step, the range choice and the window
/// scales.
#[derive(Debug, Clone, clap::Args)]
pub struct EstimateArgs {
    /// Candidate locations per object, 1 to 8: 1 is the paper's rule (the largest segmented
    /// component); with more, each of the largest components is posed and the candidate verifier of
    /// the weights (bb8 fit-verifier) keeps the most probable. Default: 4 for a set with a
    /// verifier, else 1
    #[arg(long = "candidates", value_name = "N",
          value_parser = clap::value_parser!(u16).range(1..=MAX_CANDIDATES as i64))]
    n: Option<u16>,
    /// With several candidates, let two objects' estimates sit at the same place (by default the
    /// more probable one keeps it and the other takes its next candidate)
    #[arg(long)]
    shared_places: bool,
    /// Refinement iterations after the pose net (paper Section 3.4; the paper uses 2), 0 to 8;
    /// needs the set's refiners (bb8 train --refiner-steps)
    #[arg(long, value_name = "N", default_value_t = 0,
          value_parser = clap::value_parser!(u16).range(0..=MAX_REFINE_ITERATIONS as i64))]
    refine: u16,
    /// Which refiner the iterations run
    #[arg(long, value_enum, default_value_t = RefineKindArg::Mask)]
    refine_kind: RefineKindArg,
    /// Depth step after the pose net and refinement (not in the paper): move each estimate along
    /// its line of sight until the box of its silhouette covers (`cover`: only nearer) or matches
    /// (`match`) the located box; `off` keeps EPnP's depth (the paper's method). Default: cover
    /// for a set that holds its objects' meshes, else off
    #[arg(long, value_enum)]
    box_depth: Option<BoxDepthArg>,
    /// How a symmetric object's pose range is picked (paper Section 3.3): `classifier`, the set's
    /// range classifier (the paper's rule); `verifier`, the window and its mirror image both posed
    /// and the candidate verifier keeping the more probable pose (not in the paper; needs the
    /// verifier and the object's mesh). Default: verifier for a set that has them, else classifier
    #[arg(long, value_enum)]
    range_choice: Option<RangeChoiceArg>,
    /// Window sizes tried per candidate, as factors of the paper's window (1.4x the segmented box),
    /// comma-separated, 1 to 5 of them in 0.5-2: each window is posed and the candidate verifier
    /// keeps the most probable pose (not in the paper; 0.9,1,1.1 costs three corner-net windows per
    /// candidate). Default: 0.9,1,1.1 for a set with a verifier, else 1
    #[arg(long, value_name = "F,F,...", value_delimiter = ',')]
    window_scales: Option<Vec<f64>>,
    /// Re-centring passes, 0 to 4 (not in the paper): each poses the chosen candidate again in a
    /// window centred on and sized from its pose's silhouette box; with the set's candidate
    /// verifier the more probable pose is kept. Needs the objects' meshes
    #[arg(long, value_name = "N", default_value_t = 0,
          value_parser = clap::value_parser!(u16).range(0..=MAX_RECENTRE_PASSES as i64))]
    recentre: u16,
    /// Threshold of the coarse segmentation's map for candidate components, in 0-1. Default: the
    /// weights set's own (its tau_coarse: 0.3 for the shipped LM-O set, 0.5 in the paper's rule)
    #[arg(long, value_name = "T", value_parser = parse_threshold)]
    coarse_threshold: Option<f32>,
    /// Split levels of the coarse map, 0 to 4 (not in the paper): candidates are also taken from the
    /// components above N higher thresholds, evenly spaced between the coarse threshold and 1, so
    /// that an object merged with a false detection next to it gets a candidate of its own; not used
    /// with --candidates 1. Default: the weights set's own (its split_levels: 1 for the shipped
    /// LM-O set)
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u32).range(0..=i64::from(MAX_SPLIT_LEVELS)))]
    split_levels: Option<u32>,
    /// Contour-alignment rounds, 0 to 32 (not in the paper): a last, net-free step that moves each
    /// estimate by small shifts, depth and rotation changes while the image's edges follow its
    /// rendered outline better; 0 keeps the pose as the other steps left it. Needs the objects'
    /// meshes. Default: 24 for a set that holds them, else 0
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u16).range(0..=MAX_ALIGN_ROUNDS as i64))]
    align_rounds: Option<u16>,
    /// The image gradient the contour alignment follows (not in the paper): `colour`, each colour
    /// channel's, at each outline pixel the one that changes most across it; `grey`, the grey
    /// levels' (sessions 25 to 28's step, blind to an edge between two colours of one grey level)
    #[arg(long, value_enum, default_value_t = AlignGradientArg::Colour)]
    align_gradient: AlignGradientArg,
    /// Finer contour-alignment passes after the first, 0 to 4 (not in the paper): each of 8 rounds
    /// from the pose of the pass before, in a window 1.1, 1.05, ... x the outline's box (finer
    /// pixels) with first steps 1/2, 1/4, ... of the first pass's; the last pass's outline support
    /// then picks among the aligned hypotheses. Needs alignment rounds. Default: 2 when aligning
    /// with a set that holds the meshes, else 0
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u16).range(0..=MAX_FINE_ALIGN_PASSES as i64))]
    fine_align_passes: Option<u16>,
    /// Hypotheses of each chosen location to align, 1 to 10 (not in the paper): its window scales
    /// and mirrorings, the verifier's most probable first, each refined, depth-stepped and aligned;
    /// the one whose outline the image's edges follow best is kept. Needs alignment rounds.
    /// Default: 3 for a set with a verifier when aligning, else 1
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u16).range(1..=MAX_ALIGNED_HYPOTHESES as i64))]
    aligned_hypotheses: Option<u16>,
    /// Colour grades of the frame for the segmentation, at most 4, or `none` (not in the paper):
    /// each the gains R,G,B of the frame's channels, in 0.5-2, grades separated by ';' (e.g.
    /// "1,0.9,1;1,1.1,1"). The coarse net also runs on each graded copy, and its components add
    /// candidates where the frame's own have none; the candidate verifier chooses among them all.
    /// Needs the set's verifier. Default: none; 1,0.9,1;1,1.1,1 is the green-magenta axis of a
    /// white balance
    #[arg(long, value_name = "R,G,B;...", value_parser = parse_colour_grades)]
    colour_grades: Option<ColourGrades>,
}

/// The grades of `--colour-grades` (empty for `none`).
#[derive(Debug, Clone, PartialEq)]
pub struct ColourGrades(pub Vec<ColourGrade>);

/// Parses `--colour-grades`: `none`, or grades `R,G,B` separated by `;`,
/// checked as the pipeline checks them.
pub fn parse_colour_grades(text: &str) -> Result<ColourGrades, String> {
    if text.trim() == "none" {
        return Ok(ColourGrades(Vec::new()));
    }
    let grades = text
        .split(';')
        .map(|one| {
            let gains = one
                .split(',')
                .map(|x| x.trim().parse::<f32>())
                .collect::<Result<Vec<f32>, _>>()
                .map_err(|_| format!("`{one}` is not three numbers R,G,B"))?;
            <[f32; 3]>::try_from(gains)
                .map_err(|g| format!("`{one}` has {} gain(s); a grade is R,G,B", g.len()))
        })
        .collect::<Result<Vec<_>, String>>()?;
    check_colour_grades(&grades).map_err(|e| e.to_string())?;
    Ok(ColourGrades(grades))
}

impl EstimateArgs {
    /// `base` with the candidate count, depth step and range choice asked
    /// (or the set's recommendations), the place rule, the refinement and
    /// the window scales asked.
    pub fn apply(&self, net: &Bb8, base: EstimateOptions) -> EstimateOptions {
        let align_rounds = self
            .align_rounds
            .map_or_else(|| net.recommended_align_rounds(), usize::from);
        EstimateOptions {
            candidates: self
                .n
                .map_or_else(|| net.recommended_candidates(), usize::from),
            exclusive_places: !self.shared_places,
            refine_iterations: usize::from(self.refine),
            refine_kind: self.refine_kind.into(),
            box_depth: self
                .box_depth
                .map_or_else(|| net.recommended_box_depth(), Into::into),
            range_choice: self
                .range_choice
                .map_or_else(|| net.recommended_range_choice(), Into::into),
            window_scales: self
                .window_scales
                .clone()
                .unwrap_or_else(|| net.recommended_window_scales()),
            recentre_passes: usize::from(self.recentre),
            coarse_threshold: self.coarse_threshold,
            split_levels: self.split_levels,
            align_rounds,
            align_gradient: self.align_gradient.into(),
            fine_align_passes: match self.fine_align_passes {
                Some(n) => usize::from(n),
                None if align_rounds > 0 => net.recommended_fine_align_passes(),
                None => 0,
            },
            aligned_hypotheses: match self.aligned_hypotheses {
                Some(n) => usize::from(n),
                None if align_rounds > 0 => net.recommended_aligned_hypotheses(),
                None => 1,
            },
            colour_grades: self.colour_grades.clone().map_or_else(Vec::new, |g| g.0),
            ..base
        }
    }
}

/// Parses a segmentation threshold: a number in 0-1.
pub fn parse_threshold(text: &str) -> Result<f32, String> {
    match text.trim().parse::<f32>() {
        Ok(t) if (0.0..=1.0).contains(&t) => Ok(t),
        Ok(_) => Err(format!("`{text}` is outside 0 to 1")),
        Err(_) => Err(format!("`{text}` is not a number in 0 to 1")),
    }
}

/// Parses `--camera fx,fy,cx,cy`: four finite numbers, focal lengths > 0.
fn parse_camera(text: &str) -> Result<Intrinsics, String> {
    let bad = |why: &str| {
        format!("{why}; expected fx,fy,cx,cy in pixels, e.g. 572.4114,573.57043,325.2611,242.04899")
    };
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        return Err(bad(&format!("{} value(s) given", parts.len())));
    }
    let mut v = [0.0f64; 4];
    for (o, p) in v.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .map_err(|_| bad(&format!("`{p}` is not a number")))?;
        if !o.is_finite() {
            return Err(bad(&format!("`{p}` is not finite")));
        }
    }
    if v[0] <= 0.0 || v[1] <= 0.0 {
        return Err(bad("the focal lengths fx and fy must be > 0"));
    }
    Intrinsics::new(v[0], v[1], v[2], v[3]).map_err(|e| bad(&e.to_string()))
}

/// Runs `bb8 predict`.
pub fn run(args: &PredictArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let inputs = input_images(args)?;
    if args.out.is_some() && inputs.len() > 1 {
        return Err(CliError::input(format!(
            "--out takes one image and {} were given; use --out-dir for several",
            inputs.len()
        )));
    }
    let overlays = overlay_paths(args, &inputs)?;
    let json_path = args.json.as_deref().filter(|p| p.as_os_str() != STDOUT_ARG);
    if let Some(p) = json_path {
        check_output_file(p)?;
    }
    let net = Bb8::from_file(&args.weights).map_err(|e| {
        // The loader's message names the file when it could not read it.
        let (what, path) = (e.to_string(), args.weights.display().to_string());
        CliError::input(if what.contains(&path) {
            what
        } else {
            format!("{path}: {what}")
        })
    })?;
    check_objects(&net, args)?;

    let mut staging = Staging::new(args.out_dir.as_deref())?;
    let mut records = Vec::with_capacity(inputs.len());
    for (input, overlay) in inputs.iter().zip(&overlays) {
        let (record, picture) = predict_one(&net, args, input, overlay.as_deref())?;
        if let (Some(picture), Some(path)) = (picture, overlay) {
            staging.put(path, picture)?;
        }
        records.push(record);
    }
    staging.commit()?;

    // The weights as given, the intrinsics of every image [px], one record
    // per input image in input order.
    let k = &args.camera;
    let report = serde_json::json!({
        "weights": args.weights.display().to_string(),
        "camera": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
        "images": records,
    });
    let json = serde_json::to_string_pretty(&report)
        .map_err(|e| CliError::input(format!("encoding the JSON report: {e}")))?;
    if let Some(p) = json_path {
        write_file_atomically(p, format!("{json}\n").as_bytes(), "writing the poses")?;
    }
    let text = if args.json.as_deref() == Some(Path::new(STDOUT_ARG)) {
        format!("{json}\n")
    } else {
        summary(&records, json_path)
    };
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| CliError::io("<stdout>", "writing the summary", e))
}

/// The input image files, each checked to exist.
fn input_images(args: &PredictArgs) -> Result<Vec<PathBuf>, CliError> {
    let Some(dir) = &args.images else {
        for p in &args.image {
            if !p.is_file() {
                let why = if p.exists() {
                    "not a file"
                } else {
                    "no such file"
                };
                return Err(CliError::input(format!("{}: {why}", p.display())));
            }
        }
        return Ok(args.image.clone());
    };
    let entries = fs::read_dir(dir).map_err(|e| CliError::io(dir, "listing the images", e))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry
            .map_err(|e| CliError::io(dir, "listing the images", e))?
            .path();
        let hidden = path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with('.'));
        let is_image = path.extension().is_some_and(|e| {
            IMAGE_EXTENSIONS.contains(&e.to_string_lossy().to_lowercase().as_str())
        });
        if path.is_file() && is_image && !hidden {
            files.push(path);
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(CliError::input(format!(
            "{}: no .png, .jpg or .jpeg file in the folder",
            dir.display()
        )));
    }
    Ok(files)
}

/// The overlay file of each input (`None` without `--out`/`--out-dir`),
/// checked to be writable, unique and none of the inputs.
fn overlay_paths(args: &PredictArgs, inputs: &[PathBuf]) -> Result<Vec<Option<PathBuf>>, CliError> {
    let paths: Vec<Option<PathBuf>> = match (&args.out, &args.out_dir) {
        (Some(p), _) => {
            check_output_file(p)?;
            vec![Some(p.clone())]
        }
        (None, Some(dir)) => {
            if dir.exists() && !dir.is_dir() {
                return Err(CliError::input(format!(
                    "{}: --out-dir exists and is not a folder",
                    dir.display()
                )));
            }
            check_parent(dir)?;
            let mut names = BTreeSet::new();
            let mut v = Vec::with_capacity(inputs.len());
            for input in inputs {
                let stem = input.file_stem().unwrap_or(input.as_os_str());
                let name = format!(
                    "{}.{}",
                    stem.to_string_lossy(),
                    args.overlay_format.extension()
                );
                if !names.insert(name.clone()) {
                    return Err(CliError::input(format!(
                        "{}: two input images would write the overlay {name}; rename one",
                        dir.display()
                    )));
                }
                let path = dir.join(&name);
                if path.is_dir() {
                    return Err(CliError::input(format!("{}: is a folder", path.display())));
                }
                v.push(Some(path));
            }
            v
        }
        (None, None) => vec![None; inputs.len()],
    };
    for (input, overlay) in inputs.iter().zip(&paths) {
        if let (Some(o), Ok(i)) = (overlay, input.canonicalize()) {
            let o_abs = o.canonicalize().ok();
            if o_abs.as_deref() == Some(i.as_path()) {
                return Err(CliError::input(format!(
                    "{}: the overlay would overwrite its input image",
                    o.display()
                )));
            }
        }
    }
    Ok(paths)
}

/// Every `--objects` id is an object of the weights.
fn check_objects(net: &Bb8, args: &PredictArgs) -> Result<(), CliError> {
    let known = net.object_ids();
    for id in args.objects.iter().flatten() {
        if !known.contains(id) {
            return Err(CliError::input(format!(
                "{}: the weights have no object {id} (they have {})",
                args.weights.display(),
                known
                    .iter()
                    .map(u32::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    Ok(())
}

/// Decodes one image, estimates the poses and draws the overlay when one is
/// wanted (returned as PNG bytes).
fn predict_one(
    net: &Bb8,
    args: &PredictArgs,
    input: &Path,
    overlay: Option<&Path>,
) -> Result<(ImageRecord, Option<Vec<u8>>), CliError> {
    let bad = |what: String| CliError::input(format!("{}: {what}", input.display()));
    let img = image::ImageReader::open(input)
        .map_err(|e| CliError::io(input, "reading the image", e))?
        .with_guessed_format()
        .map_err(|e| CliError::io(input, "reading the image", e))?
        .decode()
        .map_err(|e| bad(format!("not a readable PNG or JPEG image ({e})")))?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let view = ImageRgb8::new(img.as_raw(), w, h).map_err(|e| bad(e.to_string()))?;
    let opts = args.estimate.apply(
        net,
        EstimateOptions {
            objects: args.objects.clone(),
            ..EstimateOptions::default()
        },
    );
    let t0 = Instant::now();
    let estimates = net
        .estimate(&view, &args.camera, &opts)
        .map_err(|e| bad(e.to_string()))?;
    let estimate_ms = t0.elapsed().as_secs_f64() * MS_PER_S;
    let picture = match overlay {
        Some(p) => Some(
            overlay_picture(
                net,
                img,
                &args.camera,
                &estimates,
                OverlayFormat::of_path(p),
            )
            .map_err(bad)?,
        ),
        None => None,
    };
    let names = |id: u32| {
        net.meta()
            .objects
            .iter()
            .find(|o| o.obj_id == id)
            .map_or_else(String::new, |o| o.name.clone())
    };
    let record = ImageRecord {
        image: input.display().to_string(),
        width: w,
        height: h,
        estimate_ms,
        overlay: overlay.map(|p| p.display().to_string()),
        estimates: estimates
            .iter()
            .map(|e| EstimateRecord::new(e, &names(e.obj_id)))
            .collect(),
    };
    Ok((record, picture))
}

/// The overlay picture: each estimate's box (or cylinder) in blue, encoded
/// in `format`.
fn overlay_picture(
    net: &Bb8,
    mut img: RgbImage,
    k: &Intrinsics,
    estimates: &[Estimate],
    format: OverlayFormat,
) -> Result<Vec<u8>, String> {
    for e in estimates {
        let info = net
            .meta()
            .objects
            .iter()
            .find(|o| o.obj_id == e.obj_id)
            .ok_or_else(|| format!("object {} is not in the weights", e.obj_id))?;
        let bbox = Bbox3::from_extents(info.bbox_min_mm, info.bbox_size_mm)
            .map_err(|err| format!("object {}: box: {err}", e.obj_id))?;
        let symmetry = info
            .symmetry()
            .map_err(|err| format!("object {}: {err}", e.obj_id))?;
        draw_pose(&mut img, k, &e.pose, &bbox, &symmetry, ESTIMATE_BLUE)
            .map_err(|err| format!("drawing object {}: {err}", e.obj_id))?;
    }
    format
        .encode(&img)
        .map_err(|e| format!("encoding the overlay: {e}"))
}

/// The summary printed on stdout.
fn summary(records: &[ImageRecord], json_path: Option<&Path>) -> String {
    let mut s = String::new();
    for r in records {
        s.push_str(&format!(
            "{} ({}x{}): {} estimate(s) in {:.1} ms\n",
            r.image,
            r.width,
            r.height,
            r.estimates.len(),
            r.estimate_ms
        ));
        for e in &r.estimates {
            s.push_str(&format!(
                "  {:>3} {:<12} t = [{:8.1} {:8.1} {:8.1}] mm  score {:.3}  rmse {:.2} px\n",
                e.obj_id, e.name, e.t_mm[0], e.t_mm[1], e.t_mm[2], e.score, e.reprojection_rmse_px
            ));
        }
        if let Some(o) = &r.overlay {
            s.push_str(&format!("  overlay {o}\n"));
        }
    }
    if let Some(p) = json_path {
        s.push_str(&format!("poses written to {}\n", p.display()));
    }
    s
}

/// An output file's folder exists and the file is not a folder.
fn check_output_file(path: &Path) -> Result<(), CliError> {
    if path.is_dir() {
        return Err(CliError::input(format!("{}: is a folder", path.display())));
    }
    check_parent(path)
}

/// The folder `path` would be created in exists.
fn check_parent(path: &Path) -> Result<(), CliError> {
    let dir = parent_dir(path);
    if dir.is_dir() {
        Ok(())
    } else {
        Err(CliError::input(format!(
            "{}: the folder {} does not exist",
            path.display(),
            dir.display()
        )))
    }
}

/// Where overlays wait until every image is done: a hidden folder beside
/// `--out-dir`, removed on drop; without `--out-dir`, files are written
/// atomically when committed.
struct Staging {
    /// `(--out-dir, staging folder)`.
    dirs: Option<(PathBuf, PathBuf)>,
    /// `(final path, bytes)` of the overlays written without `--out-dir`.
    pending: Vec<(PathBuf, Vec<u8>)>,
}

impl Staging {
    fn new(out_dir: Option<&Path>) -> Result<Self, CliError> {
        let dirs = match out_dir {
            Some(dir) => {
                let name = dir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "overlays".into());
                let tmp = parent_dir(dir).join(format!(".{name}.partial-{}", std::process::id()));
                fs::create_dir_all(&tmp)
                    .map_err(|e| CliError::io(&tmp, "creating the overlay folder", e))?;
                Some((dir.to_path_buf(), tmp))
            }
            None => None,
        };
        Ok(Self {
            dirs,
            pending: Vec::new(),
        })
    }

    /// Keeps the overlay bound for `path`.
    fn put(&mut self, path: &Path, png: Vec<u8>) -> Result<(), CliError> {
        match &self.dirs {
            Some((_, tmp)) => {
                let name = path.file_name().unwrap_or(path.as_os_str());
                let staged = tmp.join(name);
                fs::write(&staged, &png)
                    .map_err(|e| CliError::io(&staged, "writing the overlay", e))
            }
            None => {
                self.pending.push((path.to_path_buf(), png));
                Ok(())
            }
        }
    }

    /// Moves every overlay to its place.
    fn commit(&self) -> Result<(), CliError> {
        for (path, bytes) in &self.pending {
            write_file_atomically(path, bytes, "writing the overlay")?;
        }
        let Some((dir, tmp)) = &self.dirs else {
            return Ok(());
        };
        fs::create_dir_all(dir).map_err(|e| CliError::io(dir, "creating the overlay folder", e))?;
        let entries =
            fs::read_dir(tmp).map_err(|e| CliError::io(tmp, "listing the overlays", e))?;
        for entry in entries {
            let from = entry
                .map_err(|e| CliError::io(tmp, "listing the overlays", e))?
                .path();
            let to = dir.join(from.file_name().unwrap_or(from.as_os_str()));
            fs::rename(&from, &to).map_err(|e| CliError::io(&to, "moving the overlay", e))?;
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if let Some((_, tmp)) = &self.dirs {
            let _ = fs::remove_dir_all(tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_parses_four_finite_numbers() {
        let k = parse_camera("572.4114, 573.57043,325.2611,242.04899").unwrap();
        assert_eq!(
            (k.fx, k.fy, k.cx, k.cy),
            (572.4114, 573.57043, 325.2611, 242.04899)
        );
        assert!(parse_camera("1,1,-5,0").is_ok());
    }

    #[test]
    fn bad_cameras_say_why() {
        for (text, why) in [
            ("1,2,3", "3 value(s) given"),
            ("1,2,3,4,5", "5 value(s) given"),
            ("1,2,x,4", "`x` is not a number"),
            ("1,nan,3,4", "`nan` is not finite"),
            ("inf,1,3,4", "`inf` is not finite"),
            ("0,1,3,4", "must be > 0"),
            ("1,-1,3,4", "must be > 0"),
            ("", "1 value(s) given"),
        ] {
            let e = parse_camera(text).unwrap_err();
            assert!(e.contains(why), "{text}: {e}");
            assert!(e.contains("fx,fy,cx,cy"), "{e}");
        }
    }
}
