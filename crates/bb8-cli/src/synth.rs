//! `bb8 synth`: writes a synthetic training set in BOP layout (paper §3.5,
//! §4.4) so that any BOP tool can read it, plus a contact sheet to look at.
//!
//! Layout under `--out`: `camera.json`, `<split>/000000/{rgb/XXXXXX.png,
//! mask_visib/XXXXXX_YYYYYY.png, scene_gt.json, scene_camera.json,
//! scene_gt_info.json}`, `contact_sheet.png`. The set is written to a
//! temporary folder beside `--out` and renamed when complete, so an
//! interrupted run leaves nothing half-written.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use bb8_data::synth::{
    default_distractors, default_occluders, load_bop_objects, BackgroundBank, SceneConfig,
    SceneGenerator,
};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::{json, Map, Value};

use crate::assets::{assets_dir, models_dir};
use crate::error::CliError;
use crate::light::LightArgs;
use crate::occlusion::OcclusionArgs;

/// Thumbnail side on the contact sheet \[px\].
const THUMB_W: u32 = 320;
/// Thumbnail height \[px\].
const THUMB_H: u32 = 240;
/// Thumbnails per row of the contact sheet.
const SHEET_COLS: u32 = 4;

/// Options of `bb8 synth`.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  bb8 synth --objects 1,5 --count 16 --out /tmp/synth-lmo")]
pub struct SynthArgs {
    /// BOP models folder (models_info.json, obj_XXXXXX.ply) [default: the bundled LM-O models]
    #[arg(long)]
    models: Option<PathBuf>,
    /// Object ids to render, comma-separated [default: all objects of the models folder]
    #[arg(long, value_delimiter = ',')]
    objects: Option<Vec<u32>>,
    /// Output folder (must not exist yet)
    #[arg(long)]
    out: PathBuf,
    /// Number of images
    #[arg(long, default_value_t = 16)]
    count: u32,
    /// Objects per image (at most the number of objects)
    #[arg(long, default_value_t = 3)]
    per_image: usize,
    /// Random seed: the same seed writes the same set
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder of background photos [default: the bundled photos]
    #[arg(long)]
    backgrounds: Option<PathBuf>,
    /// Do not paste occluders
    #[arg(long)]
    no_occluders: bool,
    /// Do not paste unlabelled clutter (other meshes and procedural boxes,
    /// cylinders and ellipsoids anywhere in the frame)
    #[arg(long)]
    no_distractors: bool,
    /// Split folder name
    #[arg(long, default_value = "train_synth")]
    split: String,
    #[command(flatten)]
    light: LightArgs,
    #[command(flatten)]
    occlusion: OcclusionArgs,
}

/// Runs `bb8 synth`.
pub fn run(args: &SynthArgs, out: &mut dyn Write) -> Result<(), CliError> {
    if args.out.exists() {
        return Err(CliError::input(format!(
            "{}: output folder already exists; choose a new one",
            args.out.display()
        )));
    }
    if args.count == 0 {
        return Err(CliError::input("--count must be at least 1"));
    }
    let assets = assets_dir();
    let models = models_dir(args.models.as_deref())?;
    let objects = load_bop_objects(&models, args.objects.as_deref())?;
    let ids: Vec<u32> = objects.iter().map(|o| o.obj_id).collect();
    let per_image = args.per_image.clamp(1, objects.len());
    let bg_dir = args
        .backgrounds
        .clone()
        .unwrap_or_else(|| assets.join("backgrounds"));
    let backgrounds = BackgroundBank::load_dir(&bg_dir)?;
    let others = default_occluders(&assets, &assets.join("lmo/models"), &ids)?;
    let distractors = if args.no_distractors {
        Vec::new()
    } else {
        default_distractors(&others)?
    };
    let occluders = if args.no_occluders {
        Vec::new()
    } else {
        others
    };
    let cfg = args
        .occlusion
        .apply(SceneConfig::lmo().light(args.light.config()?))?;
    let k = cfg.k;
    let (w, h) = (cfg.width, cfg.height);
    let gen = SceneGenerator::new(objects, occluders, backgrounds, cfg)
        .map_err(CliError::input)?
        .with_distractors(distractors);

    let parent = args
        .out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(CliError::input(format!(
            "{}: parent folder does not exist",
            parent.display()
        )));
    }
    let name = args
        .out
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("synth");
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let result = write_set(args, &gen, &ids, per_image, &tmp, k, w, h);
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, &args.out).map_err(|e| {
        let _ = std::fs::remove_dir_all(&tmp);
        CliError::io(&args.out, "moving the finished set into place", e)
    })?;
    writeln!(
        out,
        "wrote {} images of objects {:?} to {} (contact sheet: {})",
        args.count,
        ids,
        args.out.display(),
        args.out.join("contact_sheet.png").display()
    )
    .map_err(|e| CliError::io("<stdout>", "writing the summary", e))
}

#[allow(clippy::too_many_arguments)]
fn write_set(
    args: &SynthArgs,
    gen: &SceneGenerator,
    ids: &[u32],
    per_image: usize,
    root: &Path,
    k: bb8_core::Intrinsics,
    w: usize,
    h: usize,
) -> Result<(), CliError> {
    let scene = root.join(&args.split).join("000000");
    for d in ["rgb", "mask_visib"] {
        std::fs::create_dir_all(scene.join(d))
            .map_err(|e| CliError::io(scene.join(d), "creating a folder", e))?;
    }
    write_json(
        &root.join("camera.json"),
        &json!({"cx": k.cx, "cy": k.cy, "fx": k.fx, "fy": k.fy, "width": w, "height": h, "depth_scale": 1.0}),
    )?;
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::with_draw_target(Some(u64::from(args.count)), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    if let Ok(style) =
        ProgressStyle::with_template("synth [{bar:30}] {pos}/{len} {per_sec} eta {eta}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    let (mut gt, mut cam, mut info) = (Map::new(), Map::new(), Map::new());
    let cam_k = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0];
    let mut sheet = image::RgbImage::new(
        SHEET_COLS * THUMB_W,
        args.count.min(SHEET_COLS * 4).div_ceil(SHEET_COLS) * THUMB_H,
    );
    let n_obj = ids.len();
    for im in 0..args.count {
        // A rotating choice of objects so every object appears equally often.
        let which: Vec<usize> = (0..per_image)
            .map(|j| (im as usize * per_image + j) % n_obj)
            .collect();
        let f = gen
            .frame(args.seed, u64::from(im), &which)
            .map_err(|e| CliError::input(format!("rendering image {im}: {e}")))?;
        let img = image::RgbImage::from_raw(w as u32, h as u32, f.rgb.clone())
            .ok_or_else(|| CliError::input("internal: frame buffer size"))?;
        let path = scene.join("rgb").join(format!("{im:06}.png"));
        img.save(&path)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        let mut gts = Vec::new();
        let mut infos = Vec::new();
        for (n, inst) in f.instances.iter().enumerate() {
            let r = inst.pose.r_row_major();
            let t = inst.pose.cam_t_obj;
            gts.push(json!({"cam_R_m2c": r, "cam_t_m2c": [t.x, t.y, t.z], "obj_id": inst.obj_id}));
            infos.push(json!({
                "bbox_obj": inst.bbox_obj, "bbox_visib": inst.bbox_visib,
                "px_count_all": inst.px_count_all, "px_count_valid": inst.px_count_all,
                "px_count_visib": inst.px_count_visib, "visib_fract": inst.visib_fract,
            }));
            let id = (n + 1) as u16;
            let mask: Vec<u8> = f
                .visible
                .iter()
                .map(|&v| if v == id { 255 } else { 0 })
                .collect();
            let m = image::GrayImage::from_raw(w as u32, h as u32, mask)
                .ok_or_else(|| CliError::input("internal: mask buffer size"))?;
            let mp = scene.join("mask_visib").join(format!("{im:06}_{n:06}.png"));
            m.save(&mp)
                .map_err(|e| CliError::input(format!("{}: {e}", mp.display())))?;
        }
        gt.insert(im.to_string(), Value::Array(gts));
        info.insert(im.to_string(), Value::Array(infos));
        cam.insert(im.to_string(), json!({"cam_K": cam_k, "depth_scale": 1.0}));
        if im < SHEET_COLS * 4 {
            let thumb = image::imageops::thumbnail(&img, THUMB_W, THUMB_H);
            image::imageops::replace(
                &mut sheet,
                &thumb,
                i64::from((im % SHEET_COLS) * THUMB_W),
                i64::from((im / SHEET_COLS) * THUMB_H),
            );
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_json(&scene.join("scene_gt.json"), &Value::Object(gt))?;
    write_json(&scene.join("scene_camera.json"), &Value::Object(cam))?;
    write_json(&scene.join("scene_gt_info.json"), &Value::Object(info))?;
    let sp = root.join("contact_sheet.png");
    sheet
        .save(&sp)
        .map_err(|e| CliError::input(format!("{}: {e}", sp.display())))
}

fn write_json(path: &Path, v: &Value) -> Result<(), CliError> {
    let s = serde_json::to_string_pretty(v)
        .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
    std::fs::write(path, s).map_err(|e| CliError::io(path, "writing", e))
}
