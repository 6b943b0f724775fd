//! `bb8 table1`: the paper's Table 1 on held-out synthetic frames with the
//! ground-truth 2D box (so detection does not count, as in the paper):
//! the share of poses within 5 px on the 2D-projection metric for 'Direct'
//! (the window net regressing the pose) against 'BB' (box corners + EPnP),
//! per object; and the symmetry ablation: BB of a weights set trained with
//! the restricted range, classifier and mirroring (paper §3.3) against one
//! trained without (`bb8 train --no-symmetry-handling`), for the symmetric
//! objects.
//!
//! With refiners in the set, 'Mask Ref.' and 'RGB Ref.' are BB followed by
//! two refinement iterations (paper §4.2) with a mask or a colour rendering.
//!
//! The frames come from the training generator with a different seed (the
//! command refuses the weights' own training seed). For a symmetric object
//! the 2D-projection error is the smallest over its BOP symmetry transforms
//! (as ADD-S is for ADD): an image cannot tell symmetric poses apart.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use bb8_candle::nets::WindowNet;
use bb8_candle::preprocess::window_to_tensor;
use bb8_candle::weights::{NetConfig, WeightsFile};
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8, RefineKind};
use bb8_core::metrics::proj;
use bb8_core::nalgebra::Point3;
use bb8_core::resample::resample_rgb8;
use bb8_core::symmetry::PoseRange;
use bb8_core::window::Window;
use bb8_core::{Box2, Intrinsics, ObjToCam, Symmetry};
use bb8_data::bop::read_models_info;
use bb8_data::synth::{
    default_occluders, load_bop_objects, object_name, BackgroundBank, SceneConfig, SceneGenerator,
    WindowRule,
};
use bb8_eval::symmetry::BOP19_MAX_SYM_DISC_STEP;
use bb8_train::direct;
use candle_core::{Module, D};
use clap::Args;

use crate::assets::{assets_dir, models_dir};
use crate::error::CliError;
use crate::score;

/// The 2D-projection threshold of Table 1 \[px\] (paper §4.1).
pub const PROJ_THRESHOLD_PX: f64 = 5.0;

/// A looser 2D-projection threshold \[px\], our addition to Table 1 (as
/// `bb8 eval`'s @15px, `bb8_core::metrics::PROJ_THRESHOLDS_PX`): it still
/// tells methods apart where nets are too weakly trained for 5 px.
pub const PROJ_LOOSE_THRESHOLD_PX: f64 = 15.0;

/// Frames whose object is less visible than this are not used: BOP's
/// `visib_gt_min` default (bop_toolkit `eval_calc_errors.py`, 0.1).
pub const MIN_VISIB_FRACT: f64 = 0.1;

/// Refinement iterations of the 'Mask Ref.' and 'RGB Ref.' columns (paper
/// §4.2: "before and after two iterations of refinement").
pub const REFINE_ITERATIONS: usize = 2;

/// Default seed of the held-out frames (any seed but the training one).
pub const DEFAULT_SEED: u64 = 0x7ab1_e001;

/// Options of `bb8 table1`.
#[derive(Debug, Args)]
#[command(after_help = "\
Example:
  bb8 table1 --weights lmo.safetensors --weights-nosym lmo-nosym.safetensors --samples 300 \\
             --out docs/table1.md

'Direct' needs a weights set trained with --direct-steps; the ablation needs a second set
trained with --no-symmetry-handling. The table is written with the command line in it.")]
pub struct Table1Args {
    /// Weights set (bb8 train): its corner net ('BB') and, when trained, its Direct head
    #[arg(long, value_name = "FILE")]
    weights: PathBuf,
    /// Weights set trained with --no-symmetry-handling, for the symmetry ablation
    #[arg(long, value_name = "FILE")]
    weights_nosym: Option<PathBuf>,
    /// Held-out synthetic frames per object
    #[arg(long, default_value_t = 200)]
    samples: usize,
    /// Seed of the held-out frames (must differ from the training seed)
    #[arg(long, default_value_t = DEFAULT_SEED)]
    seed: u64,
    /// BOP models folder of the objects [default: the bundled LM-O models]
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
    /// Output markdown file
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

/// A loaded weights set: the pipeline, and the nets `Direct` needs.
struct Loaded {
    path: PathBuf,
    bb: Bb8,
    direct: Option<DirectHead>,
    train_seed: Option<u64>,
}

/// The Direct head with what it needs of the set: range classifiers, the
/// window rule, the input normalisation, and the objects' order.
struct DirectHead {
    net: WindowNet,
    classifiers: BTreeMap<u32, WindowNet>,
    file: WeightsFile,
}

fn load(path: &Path) -> Result<Loaded, CliError> {
    let bad = |e: &dyn std::fmt::Display| CliError::input(format!("{}: {e}", path.display()));
    let file = WeightsFile::read(path).map_err(|e| bad(&e))?;
    let bb = Bb8::from_weights(&file).map_err(|e| bad(&e))?;
    let window_net = |key: &str| -> Result<Option<WindowNet>, CliError> {
        match file.meta.nets.get(key) {
            Some(NetConfig::Window(c)) => WindowNet::load(file.var_builder(key), c)
                .map(Some)
                .map_err(|e| bad(&format!("net {key}: {e}"))),
            Some(_) => Err(bad(&format!("net {key} is not a window net"))),
            None => Ok(None),
        }
    };
    let direct = match window_net("direct")? {
        Some(net) => {
            let mut classifiers = BTreeMap::new();
            for o in &file.meta.objects {
                if let Some(c) = window_net(&format!("classifier.{}", o.obj_id))? {
                    classifiers.insert(o.obj_id, c);
                }
            }
            Some(DirectHead {
                net,
                classifiers,
                file: file.clone(),
            })
        }
        None => None,
    };
    let train_seed = file.meta.provenance.get("seed").and_then(|s| s.as_u64());
    Ok(Loaded {
        path: path.to_path_buf(),
        bb,
        direct,
        train_seed,
    })
}

impl DirectHead {
    /// The Direct pose of object `obj_id` in `image`, with the window on
    /// `box_px` as the pipeline places it; `None` when the decoded pose is
    /// unusable (behind the camera, non-finite).
    fn pose(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        obj_id: u32,
        box_px: &Box2,
    ) -> Result<Option<ObjToCam>, CliError> {
        let meta = &self.file.meta;
        let err = |e: &dyn std::fmt::Display| CliError::input(format!("Direct head: {e}"));
        let oi = meta
            .objects
            .iter()
            .position(|o| o.obj_id == obj_id)
            .ok_or_else(|| err(&format!("the set has no object {obj_id}")))?;
        let info = &meta.objects[oi];
        let symmetry = info.symmetry().map_err(|e| err(&e))?;
        let rule = meta.window_rule;
        let side = rule.margin * box_px.width().max(box_px.height()).max(1.0);
        let window = Window::centered(&box_px.center(), side, rule.size_px).map_err(|e| err(&e))?;
        let s = rule.size_px;
        let mut win = vec![0u8; s * s * 3];
        let resample = |mirror: bool, win: &mut Vec<u8>| -> Result<(), CliError> {
            resample_rgb8(
                image.data,
                image.width,
                image.height,
                &window.resample_spec(mirror),
                win,
            )
            .map_err(|e| err(&e))
        };
        let range = match self.classifiers.get(&obj_id) {
            Some(c) if symmetry != Symmetry::None => {
                resample(false, &mut win)?;
                let x = window_to_tensor(&win, s, &meta.input).map_err(|e| err(&e))?;
                let r = c
                    .forward(&x)
                    .and_then(|l| l.argmax(D::Minus1)?.squeeze(0)?.to_scalar::<u32>())
                    .map_err(|e| err(&e))?;
                Some(PoseRange::from_index(r as u8).map_err(|e| err(&e))?)
            }
            _ => None,
        };
        let mirrored = range.is_some_and(PoseRange::mirrored);
        resample(mirrored, &mut win)?;
        let x = window_to_tensor(&win, s, &meta.input).map_err(|e| err(&e))?;
        let v = self
            .net
            .forward(&x)
            .and_then(|o| o.squeeze(0)?.to_vec1::<f32>())
            .map_err(|e| err(&e))?;
        let n = direct::DIRECT_OUTPUTS;
        let out = v
            .get(n * oi..n * (oi + 1))
            .ok_or_else(|| err(&"the head has too few outputs"))?;
        let kw = direct::window_intrinsics(&window, k, mirrored).map_err(|e| err(&e))?;
        let Ok(pose_w) = direct::decode(out, &kw, s, info.diameter_mm) else {
            return Ok(None);
        };
        let pose = match range {
            Some(r) => symmetry
                .restore_from_window(&pose_w, r)
                .map_err(|e| err(&e))?,
            None => pose_w,
        };
        Ok(Some(pose))
    }
}

/// The BB pose (corner net + EPnP on the known box), refined `refine`
/// (iterations, rendering) when given, if the pipeline gives one.
fn bb_pose(
    net: &Bb8,
    image: &ImageRgb8<'_>,
    k: &Intrinsics,
    obj_id: u32,
    box_px: Box2,
    refine: Option<RefineKind>,
) -> Result<Option<ObjToCam>, CliError> {
    let opts = EstimateOptions {
        objects: Some(vec![obj_id]),
        known_boxes: Some(BTreeMap::from([(obj_id, box_px)])),
        refine_iterations: if refine.is_some() {
            REFINE_ITERATIONS
        } else {
            0
        },
        refine_kind: refine.unwrap_or_default(),
        ..EstimateOptions::default()
    };
    let est = net
        .estimate(image, k, &opts)
        .map_err(|e| CliError::input(format!("pipeline: {e}")))?;
    Ok(est.into_iter().find(|e| e.obj_id == obj_id).map(|e| e.pose))
}

/// An object's evaluation data: vertices and symmetry transforms.
struct EvalObject {
    pts_mm: Vec<Point3<f64>>,
    symmetries: Vec<ObjToCam>,
}

impl EvalObject {
    /// Mean 2D projection error \[px\] of `est` against `gt`, the smallest
    /// over the object's symmetries; infinite when a vertex is behind the
    /// camera.
    fn proj_px(&self, est: &ObjToCam, gt: &ObjToCam, k: &Intrinsics) -> f64 {
        self.symmetries
            .iter()
            .map(|s| {
                let g = gt.compose(s);
                proj(
                    &est.cam_r_obj,
                    &est.cam_t_obj,
                    &g.cam_r_obj,
                    &g.cam_t_obj,
                    k,
                    &self.pts_mm,
                )
                .unwrap_or(f64::INFINITY)
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// A column of the tables: how a pose was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Method {
    /// The window net regressing the pose.
    Direct,
    /// Box corners + EPnP.
    Bb,
    /// BB refined with a mask rendering.
    Mask,
    /// BB refined with a colour rendering.
    Color,
    /// BB of the set trained without symmetry handling.
    NoSym,
}

impl Method {
    /// The columns of the main tables, in order.
    const TABLE1: [Method; 4] = [Method::Direct, Method::Bb, Method::Mask, Method::Color];

    /// The name in the progress line.
    fn label(self) -> &'static str {
        match self {
            Method::Direct => "Direct",
            Method::Bb => "BB",
            Method::Mask => "Mask Ref.",
            Method::Color => "RGB Ref.",
            Method::NoSym => "BB without symmetry handling",
        }
    }
}

/// Every frame's 2D-projection error \[px\] of one object, per method that
/// ran on it (infinite where the method gave no pose).
#[derive(Debug, Clone, Default)]
struct ObjectErrors {
    frames: usize,
    px: BTreeMap<Method, Vec<f64>>,
}

impl ObjectErrors {
    fn push(&mut self, method: Method, error_px: f64) {
        self.px.entry(method).or_default().push(error_px);
    }

    /// The errors \[px\] of `method`; empty when it did not run.
    fn of(&self, method: Method) -> &[f64] {
        self.px.get(&method).map_or(&[], Vec::as_slice)
    }
}

/// A statistic of a method's per-frame errors: one table each.
#[derive(Debug, Clone, Copy)]
enum Stat {
    /// The share \[%\] of frames with an error below the threshold \[px\].
    Within(f64),
    /// The median error \[px\].
    Median,
}

/// The share \[%\] of `errors_px` below `threshold_px`; `None` when empty.
fn rate_within_pct(errors_px: &[f64], threshold_px: f64) -> Option<f64> {
    if errors_px.is_empty() {
        return None;
    }
    let n = errors_px.iter().filter(|e| **e < threshold_px).count();
    Some(100.0 * n as f64 / errors_px.len() as f64)
}

/// The median of `errors_px` \[px\]; `None` when empty. For an even count,
/// the mean of the two middle errors. NaN counts as infinite (no pose), so
/// the median is infinite when at least half the errors are.
fn median_px(errors_px: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = errors_px
        .iter()
        .map(|e| if e.is_nan() { f64::INFINITY } else { *e })
        .collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let hi = *v.get(n / 2)?;
    if n % 2 == 1 {
        return Some(hi);
    }
    let lo = v[n / 2 - 1];
    Some(if hi.is_infinite() {
        hi
    } else {
        0.5 * (lo + hi)
    })
}

/// The table cell of `stat` over `errors_px`: one decimal, "inf" for an
/// infinite median, "-" when there are no errors.
fn stat_cell(errors_px: &[f64], stat: Stat) -> String {
    let v = match stat {
        Stat::Within(t) => rate_within_pct(errors_px, t),
        Stat::Median => median_px(errors_px),
    };
    match v {
        None => "-".into(),
        Some(x) if x.is_infinite() => "inf".into(),
        Some(x) => format!("{x:.1}"),
    }
}

/// The progress line's summary of one method: `BB 0.0 % @5px, 33.3 %
/// @15px, median 21.4 px`.
fn progress_summary(method: Method, errors_px: &[f64]) -> String {
    format!(
        "{} {} % @{PROJ_THRESHOLD_PX}px, {} % @{PROJ_LOOSE_THRESHOLD_PX}px, median {} px",
        method.label(),
        stat_cell(errors_px, Stat::Within(PROJ_THRESHOLD_PX)),
        stat_cell(errors_px, Stat::Within(PROJ_LOOSE_THRESHOLD_PX)),
        stat_cell(errors_px, Stat::Median),
    )
}

/// Runs `bb8 table1`.
pub fn run(args: &Table1Args, out: &mut dyn Write) -> Result<(), CliError> {
    score::check_output_file(&args.out, "the table")?;
    if args.samples == 0 {
        return Err(CliError::input("--samples must be at least 1"));
    }
    let a = load(&args.weights)?;
    let b = args.weights_nosym.as_deref().map(load).transpose()?;
    for w in std::iter::once(&a).chain(b.as_ref()) {
        if w.train_seed == Some(args.seed) {
            return Err(CliError::input(format!(
                "{}: was trained with seed {}; --seed must differ so that the frames are held out",
                w.path.display(),
                args.seed
            )));
        }
    }
    let ids = a.bb.object_ids();
    let assets = assets_dir();
    let models = models_dir(args.models.as_deref())?;
    let infos = read_models_info(models.join("models_info.json"))?;
    let objects = load_bop_objects(&models, Some(&ids))?;
    let mut eval_objects = BTreeMap::new();
    for o in &objects {
        let info = infos.get(&o.obj_id).ok_or_else(|| {
            CliError::input(format!(
                "{}: object {} is not in models_info.json",
                models.display(),
                o.obj_id
            ))
        })?;
        let symmetries = bb8_eval::symmetry_transforms(info, BOP19_MAX_SYM_DISC_STEP)?;
        eval_objects.insert(
            o.obj_id,
            EvalObject {
                pts_mm: o.mesh.positions_mm.clone(),
                symmetries,
            },
        );
    }
    let symmetric: Vec<u32> = ids
        .iter()
        .copied()
        .filter(|id| infos.get(id).is_some_and(|i| i.is_symmetric()))
        .collect();
    let nosym_ids: Vec<u32> = b.as_ref().map_or_else(Vec::new, |b| {
        let known = b.bb.object_ids();
        symmetric
            .iter()
            .copied()
            .filter(|id| known.contains(id))
            .collect()
    });
    let backgrounds = BackgroundBank::load_dir(&assets.join("backgrounds"))?;
    let occluders = default_occluders(&assets, &assets.join("lmo/models"), &ids)?;
    let rule = a.bb.meta().window_rule;
    let cfg = SceneConfig::lmo().window(
        WindowRule::default()
            .size_px(rule.size_px)
            .margin(rule.margin),
    );
    let k = cfg.k;
    let gen = SceneGenerator::new(objects, occluders, backgrounds, cfg).map_err(CliError::input)?;

    let mut errors: BTreeMap<u32, ObjectErrors> = BTreeMap::new();
    let mut skipped = 0usize;
    let w = |e| CliError::io("<stdout>", "writing progress", e);
    for (oi, &obj_id) in ids.iter().enumerate() {
        let eo = &eval_objects[&obj_id];
        let e = errors.entry(obj_id).or_default();
        for i in 0..args.samples as u64 {
            let frame = gen
                .frame(args.seed, oi as u64 * args.samples as u64 + i, &[oi])
                .map_err(|e| CliError::input(format!("synthetic frame: {e}")))?;
            let Some(inst) = frame.instances.first() else {
                skipped += 1;
                continue;
            };
            let [x, y, bw, bh] = inst.bbox_visib;
            if inst.visib_fract < MIN_VISIB_FRACT || x < 0 || bw <= 0 || bh <= 0 {
                skipped += 1;
                continue;
            }
            let box_px = Box2 {
                u_min: f64::from(x),
                v_min: f64::from(y),
                u_max: f64::from(x + bw),
                v_max: f64::from(y + bh),
            };
            let image = ImageRgb8::new(&frame.rgb, gen.config().width, gen.config().height)
                .map_err(|e| CliError::input(format!("synthetic frame: {e}")))?;
            // No pose is an infinite error: it is never within a threshold.
            let px =
                |p: Option<ObjToCam>| p.map_or(f64::INFINITY, |p| eo.proj_px(&p, &inst.pose, &k));
            e.frames += 1;
            e.push(
                Method::Bb,
                px(bb_pose(&a.bb, &image, &k, obj_id, box_px, None)?),
            );
            for (method, kind) in [
                (Method::Mask, RefineKind::Mask),
                (Method::Color, RefineKind::Color),
            ] {
                if a.bb.can_refine(obj_id, kind) {
                    let p = bb_pose(&a.bb, &image, &k, obj_id, box_px, Some(kind))?;
                    e.push(method, px(p));
                }
            }
            if let Some(d) = &a.direct {
                e.push(Method::Direct, px(d.pose(&image, &k, obj_id, &box_px)?));
            }
            if let (Some(b), true) = (&b, nosym_ids.contains(&obj_id)) {
                let p = bb_pose(&b.bb, &image, &k, obj_id, box_px, None)?;
                e.push(Method::NoSym, px(p));
            }
        }
        let summaries: Vec<String> = Method::TABLE1
            .iter()
            .chain(&[Method::NoSym])
            .filter(|m| e.px.contains_key(m))
            .map(|m| progress_summary(*m, e.of(*m)))
            .collect();
        writeln!(
            out,
            "object {obj_id} ({}): {} frames; {}",
            object_name(obj_id),
            e.frames,
            summaries.join("; ")
        )
        .map_err(w)?;
    }
    let md = markdown(args, &a, b.as_ref(), &errors, &nosym_ids, skipped);
    score::write_file_atomically(&args.out, md.as_bytes(), "writing the table")?;
    writeln!(out, "table written to {}", args.out.display()).map_err(w)
}

/// The tables of the markdown document, one per statistic: title, statistic,
/// and the unit of its cells.
const TABLES: [(&str, Stat, &str); 3] = [
    (
        "Poses within 5 px (the paper's Table 1)",
        Stat::Within(PROJ_THRESHOLD_PX),
        "%",
    ),
    (
        "Poses within 15 px",
        Stat::Within(PROJ_LOOSE_THRESHOLD_PX),
        "%",
    ),
    ("Median 2D projection error", Stat::Median, "px"),
];

/// The markdown document: how it was made, Table 1 at 5 px and 15 px and
/// the median errors, and the ablation likewise.
fn markdown(
    args: &Table1Args,
    a: &Loaded,
    b: Option<&Loaded>,
    errors: &BTreeMap<u32, ObjectErrors>,
    nosym_ids: &[u32],
    skipped: usize,
) -> String {
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let mut md = String::new();
    md.push_str("# Table 1 of the BB8 paper, on synthetic validation frames\n\n");
    md.push_str(&format!("Made by:\n\n```bash\n{command}\n```\n\n"));
    md.push_str(&format!(
        "Weights: `{}`{}. Frames: {} held-out synthetic 640×480 frames per object from the training \
         generator (LM-O camera, bundled background photos, occluders, noise) with seed {} \
         (training seed: {}); {} frames with the object less than {:.0} % visible were left out. \
         Every method gets the ground-truth 2D box of the visible object (the paper's 'ground truth \
         2D object center'). The error of a pose is its mean 2D projection error over the model's \
         vertices \\[px\\]; for symmetric objects the smallest error over the BOP symmetries \
         counts, and a method that gives no pose (or puts the model behind the camera) has an \
         infinite error.\n\n\
         The first table is the paper's metric: the share of poses with an error below \
         {PROJ_THRESHOLD_PX} px. The next two are our additions, to tell methods apart while the \
         nets are too weakly trained for 5 px: the share below {PROJ_LOOSE_THRESHOLD_PX} px (as \
         `bb8 eval`'s @15px), and the median error over the frames ('inf' when at least half of \
         them have no pose). The row 'all (pooled)' takes every object's frames together, so its \
         rates are the mean over objects weighted by their frames.\n\n",
        a.path.display(),
        b.map_or(String::new(), |b| format!(", without symmetry handling `{}`", b.path.display())),
        args.samples,
        args.seed,
        a.train_seed.map_or("unknown".into(), |s| s.to_string()),
        skipped,
        100.0 * MIN_VISIB_FRACT,
    ));
    // A column is shown for the objects that have its net; "all" only when
    // every object has it.
    let has = |id: u32, m: Method| match m {
        Method::Direct => a.direct.is_some(),
        Method::Bb => true,
        Method::Mask => a.bb.can_refine(id, RefineKind::Mask),
        Method::Color => a.bb.can_refine(id, RefineKind::Color),
        Method::NoSym => nosym_ids.contains(&id),
    };
    let frames = |ids: &[u32]| -> usize {
        ids.iter()
            .filter_map(|id| errors.get(id))
            .map(|e| e.frames)
            .sum()
    };
    let pooled = |ids: &[u32], m: Method| -> Vec<f64> {
        if !ids.iter().all(|id| has(*id, m)) {
            return Vec::new();
        }
        ids.iter()
            .filter_map(|id| errors.get(id))
            .flat_map(|e| e.of(m).iter().copied())
            .collect()
    };
    let ids: Vec<u32> = errors.keys().copied().collect();
    for (title, stat, unit) in TABLES {
        md.push_str(&format!("## {title} \\[{unit}\\]\n\n"));
        md.push_str(
            "| object | frames | Direct | BB | Mask Ref. | RGB Ref. |\n|---|---|---|---|---|---|\n",
        );
        for (id, e) in errors {
            let cells: Vec<String> = Method::TABLE1
                .iter()
                .map(|m| stat_cell(e.of(*m), stat))
                .collect();
            md.push_str(&format!(
                "| {} ({id}) | {} | {} |\n",
                object_name(*id),
                e.frames,
                cells.join(" | ")
            ));
        }
        let cells: Vec<String> = Method::TABLE1
            .iter()
            .map(|m| stat_cell(&pooled(&ids, *m), stat))
            .collect();
        md.push_str(&format!(
            "| all (pooled) | {} | {} |\n\n",
            frames(&ids),
            cells.join(" | ")
        ));
    }
    if a.direct.is_none() {
        md.push_str("'Direct': the weights have no Direct head (train with `--direct-steps`).\n");
    }
    md.push_str(&format!(
        "'Mask Ref.' and 'RGB Ref.': BB, then {REFINE_ITERATIONS} refinement iterations with a mask \
         or colour rendering of the current pose; '-' where the weights have no such refiner \
         (train with `--refiner-steps`).\n\n"
    ));
    md.push_str("## Symmetric objects: restricted range + classifier + mirroring (§3.3)\n\n");
    if nosym_ids.is_empty() {
        md.push_str(
            "Not measured: give `--weights-nosym` (a set trained with `--no-symmetry-handling`) \
             that knows the symmetric objects of `--weights`.\n",
        );
        return md;
    }
    md.push_str(&format!(
        "BB of `--weights` (with) and of `--weights-nosym` (without symmetry handling) on the same \
         frames: the share of poses within {PROJ_THRESHOLD_PX} px and {PROJ_LOOSE_THRESHOLD_PX} px \
         \\[%\\], and the median error \\[px\\].\n\n"
    ));
    md.push_str(
        "| object | frames | with, 5 px | without, 5 px | with, 15 px | without, 15 px \
         | with, median px | without, median px |\n|---|---|---|---|---|---|---|---|\n",
    );
    let ablation_cells = |with: &[f64], without: &[f64]| -> String {
        TABLES
            .iter()
            .flat_map(|(_, stat, _)| [stat_cell(with, *stat), stat_cell(without, *stat)])
            .collect::<Vec<_>>()
            .join(" | ")
    };
    for id in nosym_ids {
        if let Some(e) = errors.get(id) {
            md.push_str(&format!(
                "| {} ({id}) | {} | {} |\n",
                object_name(*id),
                e.frames,
                ablation_cells(e.of(Method::Bb), e.of(Method::NoSym))
            ));
        }
    }
    md.push_str(&format!(
        "| all (pooled) | {} | {} |\n",
        frames(nosym_ids),
        ablation_cells(
            &pooled(nosym_ids, Method::Bb),
            &pooled(nosym_ids, Method::NoSym)
        )
    ));
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use bb8_core::nalgebra::{Rotation3, Vector3};

    #[test]
    fn symmetric_error_takes_the_best_symmetry() {
        let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap();
        let pts = vec![Point3::new(50.0, 0.0, 0.0), Point3::new(-50.0, 10.0, 0.0)];
        let flip = ObjToCam::new(
            Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
            Vector3::zeros(),
        );
        let gt = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 800.0));
        let est = gt.compose(&flip);
        let plain = EvalObject {
            pts_mm: pts.clone(),
            symmetries: vec![ObjToCam::identity()],
        };
        assert!(plain.proj_px(&est, &gt, &k) > 30.0);
        let sym = EvalObject {
            pts_mm: pts,
            symmetries: vec![ObjToCam::identity(), flip],
        };
        assert!(sym.proj_px(&est, &gt, &k) < 1e-9);
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median_px(&[]), None);
        assert_eq!(median_px(&[7.0]), Some(7.0));
        assert_eq!(median_px(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median_px(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
    }

    #[test]
    fn median_counts_no_pose_as_infinite() {
        let inf = f64::INFINITY;
        // Fewer than half without a pose: a finite median.
        assert_eq!(median_px(&[inf, 1.0, 2.0]), Some(2.0));
        assert_eq!(median_px(&[1.0, inf, 3.0, 2.0]), Some(2.5));
        // Half or more: infinite.
        assert_eq!(median_px(&[1.0, inf]), Some(inf));
        assert_eq!(median_px(&[inf, 1.0, inf]), Some(inf));
        assert_eq!(median_px(&[inf, inf]), Some(inf));
        // NaN is no pose, not a number that sorts anywhere.
        assert_eq!(median_px(&[f64::NAN, 1.0, 2.0]), Some(2.0));
        assert_eq!(median_px(&[f64::NAN, f64::NAN, 2.0]), Some(inf));
    }

    #[test]
    fn cells_of_rates_and_medians() {
        let inf = f64::INFINITY;
        let e = [1.0, 4.9, 5.0, 12.0, inf, inf];
        assert_eq!(
            rate_within_pct(&e, PROJ_THRESHOLD_PX),
            Some(100.0 * 2.0 / 6.0)
        );
        assert_eq!(stat_cell(&e, Stat::Within(PROJ_THRESHOLD_PX)), "33.3");
        assert_eq!(stat_cell(&e, Stat::Within(PROJ_LOOSE_THRESHOLD_PX)), "66.7");
        assert_eq!(stat_cell(&e, Stat::Median), "8.5");
        assert_eq!(stat_cell(&[inf, inf, 3.0], Stat::Median), "inf");
        assert_eq!(stat_cell(&[], Stat::Median), "-");
        assert_eq!(stat_cell(&[], Stat::Within(PROJ_THRESHOLD_PX)), "-");
        assert_eq!(
            progress_summary(Method::Bb, &e),
            "BB 33.3 % @5px, 66.7 % @15px, median 8.5 px"
        );
    }
}
