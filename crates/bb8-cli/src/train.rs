//! `bb8 train`: trains every net of a weights set for some objects of a BOP
//! models folder on synthetic renders (paper §3.5), with checkpoints so a
//! stopped run resumes, and writes the weights file with its provenance.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use bb8_candle::nets::{SegNetConfig, WindowNetConfig};
use bb8_candle::weights::{NetConfig, WindowColour};
use bb8_candle::RefineKind;
use bb8_core::Symmetry;
use bb8_data::bop::read_models_info;
use bb8_data::synth::{
    default_distractors, default_occluders, load_bop_objects, BackgroundBank, SceneConfig,
    SceneGenerator, WindowRule,
};
use bb8_train::recipe::{meta_for, train_all, NetSteps, TrainPlan};
use clap::{Args, ValueEnum};

use crate::assets::{assets_dir, models_dir};
use crate::error::CliError;
use crate::light::LightArgs;
use crate::occlusion::OcclusionArgs;
use crate::refine_kind::RefineKindArg;

/// Architecture preset of the coarse segmentation net.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CoarseNet {
    /// [`SegNetConfig::coarse_tiny`].
    Tiny,
    /// [`SegNetConfig::coarse_wide`].
    Wide,
}

impl CoarseNet {
    /// The preset's configuration for `n_objects` output channels.
    fn config(self, n_objects: usize) -> SegNetConfig {
        match self {
            Self::Tiny => SegNetConfig::coarse_tiny(n_objects),
            Self::Wide => SegNetConfig::coarse_wide(n_objects),
        }
    }
}

/// Architecture preset of the corner net.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CornerNet {
    /// [`WindowNetConfig::corners_tiny`].
    Tiny,
    /// [`WindowNetConfig::corners_wide`].
    Wide,
}

impl CornerNet {
    /// The preset's configuration for `n_objects` objects on `window_px` windows.
    fn config(self, n_objects: usize, window_px: usize) -> WindowNetConfig {
        let preset = match self {
            Self::Tiny => WindowNetConfig::corners_tiny(n_objects),
            Self::Wide => WindowNetConfig::corners_wide(n_objects),
        };
        WindowNetConfig {
            input_px: window_px,
            ..preset
        }
    }
}

/// `--window-colour`: [`WindowColour`] on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum WindowColourArg {
    /// The window's bytes as the camera gave them (the paper; every set before format 1.5)
    AsIs,
    /// Grey world: each channel scaled so that the window's mean is grey, so that a white
    /// under a warm light and under a white-balancing camera reach the nets alike
    GreyWorld,
}

impl From<WindowColourArg> for WindowColour {
    fn from(a: WindowColourArg) -> Self {
        match a {
            WindowColourArg::AsIs => Self::AsIs,
            WindowColourArg::GreyWorld => Self::GreyWorld,
        }
    }
}

/// Options of `bb8 train`.
#[derive(Debug, Args)]
#[command(
    after_help = "Example (a quick run for one object):\n  bb8 train --objects 1 --out ape.safetensors --corner-steps 2000 --seg-steps 500"
)]
pub struct TrainArgs {
    /// BOP models folder (models_info.json, obj_XXXXXX.ply) [default: the bundled LM-O models]
    #[arg(long)]
    models: Option<PathBuf>,
    /// Object ids, comma-separated; one weights set covers them all
    #[arg(long, value_delimiter = ',', required = true)]
    objects: Vec<u32>,
    /// Output weights file (.safetensors)
    #[arg(long)]
    out: PathBuf,
    /// Checkpoint folder; a run with the same options resumes from it [default: OUT with the extension .ckpt]
    #[arg(long)]
    checkpoints: Option<PathBuf>,
    /// Steps of each segmentation net (0 with --warm-start: keep the warm-started nets as they are)
    #[arg(long, default_value_t = 1500)]
    seg_steps: u64,
    /// Steps of the corner net (0 with --warm-start: keep it as it is)
    #[arg(long, default_value_t = 6000)]
    corner_steps: u64,
    /// Steps of each range classifier (symmetric objects; 0 with --warm-start: keep them as they are)
    #[arg(long, default_value_t = 1500)]
    classifier_steps: u64,
    /// Steps of each refiner (0: no refiners)
    #[arg(long, default_value_t = 0)]
    refiner_steps: u64,
    /// Which refiners to train with --refiner-steps, comma-separated: mask, color (each kind
    /// adds one net of about 1.9 MB per object)
    #[arg(long, value_enum, value_delimiter = ',', default_value = "mask,color")]
    refiners: Vec<RefineKindArg>,
    /// Steps of the 'Direct' pose head, the baseline of the paper's Table 1 (0: no Direct head)
    #[arg(long, default_value_t = 0)]
    direct_steps: u64,
    /// Train symmetric objects as if they were not symmetric (full pose range, no range
    /// classifier, no mirroring): the ablation of the paper's Section 3.3
    #[arg(long)]
    no_symmetry_handling: bool,
    /// Batch size
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Peak learning rate (AdamW, cosine decay)
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Random seed (data and initialisation)
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Held-out synthetic windows for validation
    #[arg(long, default_value_t = 200)]
    val_samples: usize,
    /// Coarse segmentation net: `tiny` (8–48 channels, the single-object preset) or `wide`
    /// (16–64 channels, about 2x the FLOPs, for sets of several objects)
    #[arg(long, value_enum, default_value_t = CoarseNet::Tiny)]
    coarse_net: CoarseNet,
    /// Corner net: `tiny` (16–128 channels, 73 MFLOP for 8 objects) or `wide` (32–256 channels
    /// and a 512-wide hidden layer, 134 MFLOP, for sets of several objects)
    #[arg(long, value_enum, default_value_t = CornerNet::Tiny)]
    corner_net: CornerNet,
    /// Side of the pose-net window, in pixels
    #[arg(long, default_value_t = 64)]
    window_px: usize,
    /// Colours of the windows the window nets see (corners, classifiers, refiners, Direct),
    /// here and at run time (recorded in the set; not in the paper)
    #[arg(long, value_enum, default_value_t = WindowColourArg::AsIs)]
    window_colour: WindowColourArg,
    /// Threads for the nets' arithmetic (sets RAYON_NUM_THREADS unless it is set already).
    /// Batches are made on one more thread. With 1 (the default) a step never waits on
    /// candle's parallel element-wise ops, which spin on a barrier and were up to 50x slower
    /// when other programs shared the cores
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Train only these nets of the set, comma-separated (e.g. coarse,fine or corners), into
    /// the checkpoint folder, and write no weights file. Runs with the same options and
    /// different --only lists can share the cores side by side; a last run without --only
    /// writes the set from their finished checkpoints
    #[arg(long, value_delimiter = ',', value_name = "NETS")]
    only: Option<Vec<String>>,
    /// Checkpoint folder of an earlier run, or a weights file for the same objects (e.g. the
    /// shipped set): each net found there starts from those weights (not from scratch) and
    /// trains this run's steps on a fresh learning-rate schedule, to train a set longer than
    /// it was first planned. Nets from a weights file train without batch norms (the file's
    /// are folded), so a lower --lr suits them, and so do nets from the checkpoints of such a
    /// run. Use another --seed than that run's, or the
    /// new steps see its images again
    #[arg(long, value_name = "DIR|FILE")]
    warm_start: Option<PathBuf>,
    #[command(flatten)]
    light: LightArgs,
    #[command(flatten)]
    occlusion: OcclusionArgs,
}

/// Environment variable that sizes rayon's global pool (read once, at its first use).
const RAYON_THREADS_ENV: &str = "RAYON_NUM_THREADS";

/// The refiner kinds to train: those of --refiners (each once), none
/// without --refiner-steps.
fn refiner_kinds(args: &TrainArgs) -> Vec<RefineKind> {
    if args.refiner_steps == 0 {
        return Vec::new();
    }
    let mut kinds = args.refiners.clone();
    kinds.sort();
    kinds.dedup();
    kinds.into_iter().map(RefineKind::from).collect()
}

/// Runs `bb8 train`.
pub fn run(args: &TrainArgs, out: &mut dyn Write) -> Result<(), CliError> {
    if args.threads == 0 {
        return Err(CliError::input("--threads must be at least 1"));
    }
    if std::env::var_os(RAYON_THREADS_ENV).is_none() {
        // Nothing has used rayon yet: the pool is built with this size.
        std::env::set_var(RAYON_THREADS_ENV, args.threads.to_string());
    }
    if args.batch == 0 {
        return Err(CliError::input("--batch must be at least 1"));
    }
    if !(args.lr.is_finite() && args.lr > 0.0) {
        return Err(CliError::input("--lr must be a positive number"));
    }
    if args.window_px < 16 {
        return Err(CliError::input("--window-px must be at least 16"));
    }
    match args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(p) if !p.is_dir() => {
            return Err(CliError::input(format!(
                "{}: output folder does not exist",
                p.display()
            )))
        }
        _ => {}
    }
    let assets = assets_dir();
    let models = models_dir(args.models.as_deref())?;
    let mut objects = load_bop_objects(&models, Some(&args.objects))?;
    if args.no_symmetry_handling {
        // The generator then neither reduces nor mirrors poses, and the
        // metadata gets no classifier (symmetry handling "none").
        for o in &mut objects {
            o.symmetry = Symmetry::None;
        }
    }
    let infos = read_models_info(models.join("models_info.json"))?;
    let discrete: BTreeMap<u32, Vec<[f64; 16]>> = infos
        .iter()
        .map(|(k, v)| (*k, v.symmetries_discrete.clone()))
        .collect();
    let backgrounds = BackgroundBank::load_dir(&assets.join("backgrounds"))?;
    let occluders = default_occluders(&assets, &assets.join("lmo/models"), &args.objects)?;
    let cfg = args.occlusion.apply(
        SceneConfig::lmo()
            .window(WindowRule::default().size_px(args.window_px))
            .light(args.light.config()?),
    )?;
    let distractors = default_distractors(&occluders)?;
    let gen = SceneGenerator::new(objects, occluders, backgrounds, cfg)
        .map_err(CliError::input)?
        .with_distractors(distractors);
    let n = args.objects.len();
    let corners = args.corner_net.config(n, args.window_px);
    let mut meta = meta_for(
        &gen,
        &discrete,
        (args.coarse_net.config(n), SegNetConfig::fine_tiny(n)),
        corners,
        &refiner_kinds(args),
    );
    meta.input.window_colour = args.window_colour.into();
    if args.direct_steps > 0 {
        let direct = WindowNetConfig {
            input_px: args.window_px,
            ..WindowNetConfig::direct_tiny(n)
        };
        meta.nets.insert("direct".into(), NetConfig::Window(direct));
    }
    let plan = TrainPlan {
        steps: NetSteps {
            coarse: args.seg_steps,
            fine: args.seg_steps,
            corners: args.corner_steps,
            classifier: args.classifier_steps,
            refiner: args.refiner_steps,
            direct: args.direct_steps,
        },
        batch: args.batch,
        lr: args.lr,
        seed: args.seed,
        val_samples: args.val_samples,
        checkpoint_dir: Some(
            args.checkpoints
                .clone()
                .unwrap_or_else(|| args.out.with_extension("ckpt")),
        ),
        only: args.only.clone(),
        warm_start: args.warm_start.clone(),
    };
    if let Some(p) = args.warm_start.as_deref().filter(|p| !p.exists()) {
        return Err(CliError::input(format!(
            "{}: --warm-start checkpoint folder or weights file does not exist",
            p.display()
        )));
    }
    let outcome = train_all(&gen, &mut meta, &plan, &args.out)
        .map_err(|e| CliError::input(format!("training: {e}")))?;
    let w = |e| CliError::io("<stdout>", "writing the summary", e);
    writeln!(
        out,
        "net                 steps   seconds   final loss   (seconds over all resumed parts)"
    )
    .map_err(w)?;
    for (k, r) in &outcome.reports {
        // A net that took no step (kept as warm-started) has no loss to show.
        let loss = if r.final_loss.is_finite() {
            format!("{:.5}", r.final_loss)
        } else {
            "-".to_string()
        };
        writeln!(
            out,
            "{k:<18} {:>6} {:>9.1} {loss:>12}",
            r.steps_run + r.resumed_from,
            r.total_seconds,
        )
        .map_err(w)?;
    }
    for (k, step) in &outcome.warm_started {
        writeln!(out, "{k}: warm-started from the earlier run's {step} steps").map_err(w)?;
    }
    for (id, v) in &outcome.val_proj5 {
        writeln!(out, "object {id}: {:.1} % of held-out synthetic windows within 5 px (mean corner error, ground-truth centre)", 100.0 * v).map_err(w)?;
    }
    if outcome.wrote {
        writeln!(out, "wrote {}", args.out.display()).map_err(w)
    } else {
        writeln!(
            out,
            "trained {} into {}; run again without --only to write {}",
            outcome
                .reports
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", "),
            plan.checkpoint_dir
                .as_deref()
                .map_or_else(String::new, |d| d.display().to_string()),
            args.out.display()
        )
        .map_err(w)
    }
}
