//! The training recipe: every net of a weights set for some objects, from
//! their meshes, on synthetic data, then the weights file with provenance.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bb8_candle::nets::{fold_batch_norms, SegNetConfig, WindowNet, WindowNetConfig};
use bb8_candle::pipeline::denormalise;
use bb8_candle::preprocess::window_to_planes;
use bb8_candle::weights::{
    write_weights, AnyNet, InputSpec, MirrorPlaneSpec, NetConfig, ObjectInfo, StoreDtype,
    SymmetryHandling, Thresholds, WeightsMeta, WindowColour, WindowRuleSpec, FORMAT_VERSION,
};
use bb8_candle::RefineKind;
use bb8_core::mirror::MirrorPlane;
use bb8_core::Symmetry;
use bb8_data::synth::{
    object_name, LightConfig, Perturbation, SceneConfig, SceneGenerator, ShadowConfig,
};
use candle_core::{Device, Module, Result, Tensor};
use candle_nn::VarMap;
use serde_json::json;

use crate::batches;
use crate::checkpoint::Checkpoint;
use crate::losses::{corner_loss, range_cross_entropy, seg_loss};
use crate::optim::{AdamWParams, CosineSchedule};
use crate::trainer::{train_loop, Batch, LoopConfig, LoopReport};
use crate::warm::{StartedNet, WarmStart};

/// Side of the fine net's training crops [px at 512×384].
pub const FINE_CROP_PX: usize = 64;
/// Corner error below which a validation window counts as correct [px of
/// the full image] (paper Table 1: 2D projection at 5 px).
pub const VAL_THRESHOLD_PX: f64 = 5.0;

/// How much to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainPlan {
    /// Steps per net (segmentation, corners, classifier, refiner).
    pub steps: NetSteps,
    /// Batch size.
    pub batch: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Random seed (data and initialisation).
    pub seed: u64,
    /// Validation windows (held-out synthetic, different seed).
    pub val_samples: usize,
    /// Folder for checkpoints (resume); `None`: no checkpoints.
    pub checkpoint_dir: Option<PathBuf>,
    /// Train only these nets (keys of the weights set, e.g. `coarse`,
    /// `corners`, `refiner_mask.1`) and write no weights file: several
    /// processes can then train the nets of one set side by side into the
    /// same checkpoint folder, and a last run without `only` writes the set
    /// from the finished checkpoints. `None`: every net, then the file.
    pub only: Option<Vec<String>>,
    /// Where to warm-start from (see [`WarmStart::open`]): a checkpoint
    /// folder of an earlier run, where each net with a `{key}.ckpt` starts
    /// from that run's variables (not its optimiser state), or a weights
    /// file for the same objects, where each net the file has starts from
    /// its variables and trains without batch norms. Either way the nets
    /// train this plan's steps on a fresh schedule, and the others start
    /// from the seeded initialisation. Give this run another seed, or it
    /// replays the earlier run's batches. `None`: every net starts from the
    /// seeded initialisation.
    pub warm_start: Option<PathBuf>,
}

/// Steps for each net.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetSteps {
    /// Coarse segmentation.
    pub coarse: u64,
    /// Fine segmentation.
    pub fine: u64,
    /// Corner net.
    pub corners: u64,
    /// Range classifier (per symmetric object).
    pub classifier: u64,
    /// Refiner (per object and rendering kind).
    pub refiner: u64,
    /// The 'Direct' head (Table 1 baseline), when the set has a `direct` net.
    pub direct: u64,
}

/// What training produced.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    /// Per net key: the loop report.
    pub reports: BTreeMap<String, LoopReport>,
    /// Share of held-out synthetic windows (ground-truth centre, as Table 1)
    /// whose mean corner error is below 5 image px, per object id.
    pub val_proj5: BTreeMap<u32, f64>,
    /// Whether the weights file was written (not with [`TrainPlan::only`]).
    pub wrote: bool,
    /// Nets that started from [`TrainPlan::warm_start`], with the steps the
    /// earlier run had trained them.
    pub warm_started: BTreeMap<String, u64>,
}

fn handling(s: &Symmetry) -> SymmetryHandling {
    match s {
        Symmetry::None => SymmetryHandling::None,
        Symmetry::Revolution { .. } => SymmetryHandling::Revolution,
        Symmetry::NearlySymmetric { .. } => SymmetryHandling::FourRanges,
        _ => SymmetryHandling::TwoRanges,
    }
}

fn plane_spec(p: MirrorPlane) -> MirrorPlaneSpec {
    match p {
        MirrorPlane::X => MirrorPlaneSpec::X,
        MirrorPlane::Y => MirrorPlaneSpec::Y,
        MirrorPlane::Z => MirrorPlaneSpec::Z,
    }
}

/// The metadata of a set for the generator's objects (BOP symmetries are
/// passed in, as the generator keeps only the parsed symmetry), with a
/// refiner of each kind in `refiners` per object (none when empty).
pub fn meta_for(
    gen: &SceneGenerator,
    bop_discrete: &BTreeMap<u32, Vec<[f64; 16]>>,
    seg: (SegNetConfig, SegNetConfig),
    corners: WindowNetConfig,
    refiners: &[RefineKind],
) -> WeightsMeta {
    let n = gen.objects().len();
    let mut nets = BTreeMap::new();
    nets.insert("coarse".into(), NetConfig::Seg(seg.0));
    nets.insert("fine".into(), NetConfig::Seg(seg.1));
    let size = corners.input_px;
    nets.insert("corners".into(), NetConfig::Window(corners));
    let mut objects = Vec::with_capacity(n);
    for o in gen.objects() {
        let h = handling(&o.symmetry);
        if h != SymmetryHandling::None {
            let ranges = if h == SymmetryHandling::FourRanges {
                4
            } else {
                2
            };
            let c = WindowNetConfig {
                input_px: size,
                ..WindowNetConfig::classifier_tiny(ranges)
            };
            nets.insert(format!("classifier.{}", o.obj_id), NetConfig::Window(c));
        }
        for &kind in refiners {
            let c = WindowNetConfig {
                input_px: size,
                ..WindowNetConfig::refiner_tiny(kind == RefineKind::Color)
            };
            nets.insert(kind.net_key(o.obj_id), NetConfig::Window(c));
        }
        let b = o.bbox;
        objects.push(ObjectInfo {
            obj_id: o.obj_id,
            name: object_name(o.obj_id),
            bbox_min_mm: [b.min_mm.x, b.min_mm.y, b.min_mm.z],
            bbox_size_mm: {
                let s = b.size_mm();
                [s.x, s.y, s.z]
            },
            corners_mm: b.corners().map(|c| [c.x, c.y, c.z]),
            diameter_mm: o.diameter_mm,
            symmetries_discrete: bop_discrete.get(&o.obj_id).cloned().unwrap_or_default(),
            symmetries_continuous: vec![],
            symmetry_handling: h,
            mirror_plane: o.symmetry.axis().map(|a| plane_spec(a.mirror)),
        });
    }
    let rule = gen.config().window;
    WeightsMeta {
        version: FORMAT_VERSION.into(),
        nets,
        objects,
        input: InputSpec::default(),
        window_rule: WindowRuleSpec {
            margin: rule.margin,
            size_px: rule.size_px,
        },
        thresholds: Thresholds::default(),
        provenance: json!({}),
        verifier: None,
    }
}

/// How a [`WindowColour`] is named in messages (as `--window-colour` spells it).
fn window_colour_name(c: WindowColour) -> &'static str {
    match c {
        WindowColour::AsIs => "as-is",
        WindowColour::GreyWorld => "grey-world",
    }
}

/// Trains every net of `meta` on `gen` and writes the weights to `out`.
pub fn train_all(
    gen: &SceneGenerator,
    meta: &mut WeightsMeta,
    plan: &TrainPlan,
    out: &Path,
) -> Result<TrainOutcome> {
    let spec = meta.input;
    let mut vms: BTreeMap<String, VarMap> = BTreeMap::new();
    let mut reports = BTreeMap::new();
    let mut val_proj5 = BTreeMap::new();
    let mut warm_started = BTreeMap::new();
    let perturb = Perturbation::default();
    let meshes = crate::meshes::render_meshes(gen)?;
    let keys: Vec<String> = meta.nets.keys().cloned().collect();
    let start = WarmStart::open(plan.warm_start.as_deref(), meta)?;
    if let Some(only) = &plan.only {
        if plan.checkpoint_dir.is_none() {
            candle_core::bail!("training only some nets needs a checkpoint folder to keep them");
        }
        if let Some(unknown) = only.iter().find(|k| !meta.nets.contains_key(*k)) {
            candle_core::bail!(
                "this set has no net `{unknown}`; its nets are {}",
                keys.join(", ")
            );
        }
    }
    // Other occlusion or light than the default's makes another run (older
    // runs' ids stay as they were): those records join each net's id.
    let default = SceneConfig::lmo();
    let sample_ids: Vec<(&str, serde_json::Value)> = [
        (
            "occlusion",
            occlusion_json(gen.config()),
            occlusion_json(&default),
        ),
        (
            "light",
            light_json(&gen.config().light),
            light_json(&default.light),
        ),
        (
            "shadow",
            shadow_json(&gen.config().shadow),
            shadow_json(&default.shadow),
        ),
    ]
    .into_iter()
    .filter(|(_, record, default)| record != default)
    .map(|(key, record, _)| (key, record))
    .collect();
    for key in keys {
        if plan.only.as_ref().is_some_and(|o| !o.contains(&key)) {
            continue;
        }
        let cfg = meta.nets[&key].clone();
        let StartedNet {
            vars: vm,
            net,
            warm_step: warm,
            with_norms,
        } = start.build(&key, &cfg, plan.seed ^ hash(&key))?;
        let steps = match key.as_str() {
            "coarse" => plan.steps.coarse,
            "fine" => plan.steps.fine,
            "corners" => plan.steps.corners,
            "direct" => plan.steps.direct,
            k if k.starts_with("classifier.") => plan.steps.classifier,
            _ => plan.steps.refiner,
        };
        let loop_cfg = LoopConfig {
            name: key.clone(),
            steps,
            schedule: CosineSchedule {
                peak_lr: plan.lr,
                final_lr: plan.lr * 0.01,
                warmup_steps: (steps / 20).max(1),
                total_steps: steps,
            },
            adamw: AdamWParams {
                weight_decay: 1e-4,
                ..AdamWParams::default()
            },
            checkpoint_every: 200,
        };
        let ckpt = plan
            .checkpoint_dir
            .as_ref()
            .map(|d| Checkpoint::new(d.join(format!("{key}.ckpt"))));
        // The warm start's step (not its folder's spelling) tells runs apart.
        let mut run_id = json!({"key": key, "cfg": serde_json::to_value(&cfg).ok(), "steps": steps,
                            "batch": plan.batch, "lr": plan.lr, "seed": plan.seed,
                            "warm_start_step": warm});
        if !with_norms {
            // A net started from a weights set trains without norms.
            run_id["norms"] = json!(false);
        }
        for (k, record) in &sample_ids {
            run_id[*k] = record.clone();
        }
        let window_net = matches!(cfg, NetConfig::Window(_));
        if window_net && !spec.window_colour.is_as_is() {
            // Other window colours make another run of the window nets.
            run_id["window_colour"] = json!(spec.window_colour);
        }
        let run_id = run_id.to_string();
        if let Some(step) = warm {
            warm_started.insert(key.clone(), step);
        }
        let obj_index = |id: &str| -> Result<usize> {
            let id: u32 = id
                .parse()
                .map_err(|_| candle_core::Error::msg(format!("bad net key {key}")))?;
            gen.objects()
                .iter()
                .position(|o| o.obj_id == id)
                .ok_or_else(|| candle_core::Error::msg(format!("no object {id}")))
        };
        let (seed, batch) = (plan.seed, plan.batch);
        // 0 steps keep a warm-started net as it is (to train some nets of a set longer).
        if steps == 0 && warm.is_none() {
            candle_core::bail!(
                "0 steps of `{key}` would leave it untrained: give it steps, or --warm-start from a set that has it"
            );
        }
        if let Some(theirs) = start.window_colour().filter(|&c| c != spec.window_colour) {
            if steps == 0 && window_net {
                candle_core::bail!(
                    "0 steps of `{key}` would keep it as the warm-start set trained it, on {} windows, \
                     in a set whose windows are {}: give it steps",
                    window_colour_name(theirs),
                    window_colour_name(spec.window_colour)
                );
            }
        }
        let report = match (&net, key.as_str()) {
            _ if steps == 0 => LoopReport::untouched(),
            (AnyNet::Seg(n), "coarse") => train_loop(
                &vm,
                |s| batches::segmentation(gen, seed, s, batch, 16, None, &spec),
                |b| seg_loss(&n.forward_t(&b.input, true)?, &b.target),
                &loop_cfg,
                ckpt.as_ref(),
                &run_id,
            )?,
            (AnyNet::Seg(n), "fine") => train_loop(
                &vm,
                |s| batches::segmentation(gen, seed, s, batch, 8, Some(FINE_CROP_PX), &spec),
                |b| seg_loss(&n.forward_t(&b.input, true)?, &b.target),
                &loop_cfg,
                ckpt.as_ref(),
                &run_id,
            )?,
            (AnyNet::Window(n), "corners") => train_loop(
                &vm,
                |s| batches::corners(gen, seed, s, batch, &spec),
                |b| weighted_corner_loss(&n.forward_t(&b.input, true)?, b),
                &loop_cfg,
                ckpt.as_ref(),
                &run_id,
            )?,
            (AnyNet::Window(n), "direct") => train_loop(
                &vm,
                |s| crate::direct::batch(gen, seed, s, batch, &spec),
                |b| crate::direct::direct_loss_weighted(&n.forward_t(&b.input, true)?, b),
                &loop_cfg,
                ckpt.as_ref(),
                &run_id,
            )?,
            (AnyNet::Window(n), k) if k.starts_with("classifier.") => {
                let oi = obj_index(&k["classifier.".len()..])?;
                train_loop(
                    &vm,
                    |s| batches::classifier(gen, seed, s, batch, oi, &spec),
                    |b| range_cross_entropy(&n.forward_t(&b.input, true)?, &b.target),
                    &loop_cfg,
                    ckpt.as_ref(),
                    &run_id,
                )?
            }
            (AnyNet::Window(n), k) => {
                let color = k.starts_with("refiner_color.");
                let oi = obj_index(k.rsplit('.').next().unwrap_or(""))?;
                train_loop(
                    &vm,
                    |s| batches::refiner(gen, seed, s, batch, oi, color, &perturb, &meshes, &spec),
                    |b| corner_loss(&n.forward_t(&b.input, true)?, &b.target),
                    &loop_cfg,
                    ckpt.as_ref(),
                    &run_id,
                )?
            }
            _ => candle_core::bail!("net `{key}` has the wrong type"),
        };
        if let (AnyNet::Window(n), "corners") = (&net, key.as_str()) {
            for (oi, o) in gen.objects().iter().enumerate() {
                val_proj5.insert(o.obj_id, validate_corners(gen, n, oi, plan, &spec)?);
            }
        }
        reports.insert(key.clone(), report);
        vms.insert(key, vm);
    }
    if plan.only.is_some() {
        return Ok(TrainOutcome {
            reports,
            val_proj5,
            wrote: false,
            warm_started,
        });
    }
    meta.provenance = json!({
        "data": "synthetic renders of the object meshes on bundled background photos (bb8-data synth)",
        "seed": plan.seed,
        "light": light_json(&gen.config().light),
        "occlusion": occlusion_json(gen.config()),
        "batch": plan.batch,
        "lr": plan.lr,
        "steps": reports.iter().map(|(k, r)| (k.clone(), json!(r.steps_run + r.resumed_from))).collect::<serde_json::Map<_, _>>(),
        "train_seconds": reports.iter().map(|(k, r)| (k.clone(), json!(r.total_seconds))).collect::<serde_json::Map<_, _>>(),
        "warm_start_steps": warm_started.iter().map(|(k, s)| (k.clone(), json!(s))).collect::<serde_json::Map<_, _>>(),
        "total_steps": reports.iter().map(|(k, r)| (k.clone(), json!(r.steps_run + r.resumed_from + warm_started.get(k).copied().unwrap_or(0)))).collect::<serde_json::Map<_, _>>(),
        "final_loss": reports.iter().map(|(k, r)| (k.clone(), json!(r.final_loss))).collect::<serde_json::Map<_, _>>(),
        "validation": {"synthetic_mean_corner_error_below_5px_gt_centre": val_proj5.iter().map(|(k, v)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>()},
    });
    if gen.config().shadow.enabled() {
        meta.provenance["shadow"] = shadow_json(&gen.config().shadow);
    }
    if let Some(earlier) = start.provenance() {
        meta.provenance["warm_start_provenance"] = earlier.clone();
    }
    // The shipped nets are the plain trunks: fold the training-time norms away.
    let folded = vms
        .iter()
        .map(|(k, vm)| Ok((k.clone(), fold_batch_norms(vm)?)))
        .collect::<Result<BTreeMap<_, _>>>()?;
    write_weights(out, meta, &folded, &meshes, StoreDtype::F16)
        .map_err(|e| candle_core::Error::msg(e.to_string()))?;
    Ok(TrainOutcome {
        reports,
        val_proj5,
        wrote: true,
        warm_started,
    })
}

/// The light ranges of a generator's samples, as the provenance records
/// them (the highlight ranges only when there are highlights, the object
/// and green tints only when there are, the white-balance error only with
/// a white balance and its share only below 1, so sets without them read as
/// before).
fn light_json(cfg: &LightConfig) -> serde_json::Value {
    let mut light = json!({
        "ambient": cfg.ambient,
        "diffuse": cfg.diffuse,
        "kelvin": cfg.kelvin,
    });
    if cfg.has_highlights() {
        light["specular"] = json!(cfg.specular);
        light["shininess"] = json!(cfg.shininess);
    }
    if cfg.object_tint > 0.0 {
        light["object_tint"] = json!(cfg.object_tint);
    }
    if cfg.green_tint > 0.0 {
        light["green_tint"] = json!(cfg.green_tint);
    }
    if let Some(e) = cfg.white_balance {
        light["white_balance"] = json!(e);
        if cfg.white_balance_prob < 1.0 {
            light["white_balance_prob"] = json!(cfg.white_balance_prob);
        }
    }
    light
}

/// The occlusion settings of a generator's samples, as the provenance records
/// them (the clutter settings only when they are not the default, so sets
/// with the default clutter read as before).
fn occlusion_json(cfg: &SceneConfig) -> serde_json::Value {
    let mut occlusion = json!({
        "max_occlusion": cfg.max_occlusion,
        "max_occluders": cfg.max_occluders,
        "occluder_prob": cfg.occluder_prob,
        "cluster_prob": cfg.cluster_prob,
    });
    let default = SceneConfig::lmo();
    if (cfg.max_distractors, cfg.distractor_prob)
        != (default.max_distractors, default.distractor_prob)
    {
        occlusion["max_distractors"] = json!(cfg.max_distractors);
        occlusion["distractor_prob"] = json!(cfg.distractor_prob);
    }
    occlusion
}

/// The shadow settings of a generator's samples, as the provenance records
/// them; `null` when shadows are off, whatever their opacity range, since
/// such samples have none (the provenance then leaves the record out).
fn shadow_json(cfg: &ShadowConfig) -> serde_json::Value {
    if cfg.enabled() {
        json!({"prob": cfg.prob, "opacity": cfg.opacity})
    } else {
        serde_json::Value::Null
    }
}

fn hash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

/// Eq. 4 on the sample's object slice only (multi-object heads).
fn weighted_corner_loss(pred: &Tensor, b: &Batch) -> Result<Tensor> {
    match &b.weight {
        None => corner_loss(pred, &b.target),
        Some(w) => {
            let d = ((pred - &b.target)? * w)?;
            let n = (b.target.dims()[0] * 8) as f64;
            d.sqr()?.sum_all()? / n
        }
    }
}

/// Share of held-out synthetic windows whose mean corner error, mapped back
/// to image pixels, is below [`VAL_THRESHOLD_PX`].
fn validate_corners(
    gen: &SceneGenerator,
    net: &WindowNet,
    oi: usize,
    plan: &TrainPlan,
    spec: &InputSpec,
) -> Result<f64> {
    let seed = plan.seed.wrapping_add(0x5eed_0001);
    let mut ok = 0usize;
    let mut total = 0usize;
    for i in 0..plan.val_samples as u64 {
        let Ok(s) = gen.window(seed, i, oi) else {
            continue;
        };
        let px = s.window.size_px;
        let x = Tensor::from_vec(
            window_to_planes(&s.rgb, px, spec)
                .map_err(|e| candle_core::Error::msg(e.to_string()))?,
            (1, 3, px, px),
            &Device::Cpu,
        )?;
        let v = net.forward(&x)?.squeeze(0)?.to_vec1::<f32>()?;
        let mut err = 0.0;
        for (c, t) in s.corners_win.iter().enumerate() {
            let u = denormalise(v[16 * oi + 2 * c], px);
            let w = denormalise(v[16 * oi + 2 * c + 1], px);
            err += ((u - t.x).powi(2) + (w - t.y).powi(2)).sqrt() / s.window.scale;
        }
        total += 1;
        ok += usize::from(err / 8.0 < VAL_THRESHOLD_PX);
    }
    Ok(if total == 0 {
        0.0
    } else {
        ok as f64 / total as f64
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn light_record_names_highlights_only_when_there_are_some() {
        let plain = SceneConfig::lmo().light;
        assert!(light_json(&plain).get("specular").is_none());
        let mut shiny = plain;
        shiny.specular = (0.0, 0.6);
        let rec = light_json(&shiny);
        assert_eq!(rec["specular"], json!([0.0, 0.6]));
        assert_eq!(rec["shininess"], json!(shiny.shininess));
        // So a run with highlights gets another checkpoint identity.
        assert_ne!(rec, light_json(&plain));
        assert!(rec.get("object_tint").is_none());
        let mut tinted = plain;
        tinted.object_tint = 0.2;
        assert_eq!(light_json(&tinted)["object_tint"], json!(0.2));
        assert!(light_json(&tinted).get("green_tint").is_none());
        let mut green = plain;
        green.green_tint = 0.08;
        assert_eq!(light_json(&green)["green_tint"], json!(0.08));
        assert!(light_json(&green).get("white_balance").is_none());
        let mut balanced = LightConfig::default();
        balanced.white_balance = Some(0.2);
        assert_eq!(light_json(&balanced)["white_balance"], json!(0.2));
        assert!(light_json(&balanced).get("white_balance_prob").is_none());
        balanced.white_balance_prob = 0.5;
        assert_eq!(light_json(&balanced)["white_balance_prob"], json!(0.5));
    }

    #[test]
    fn occlusion_record_names_clutter_only_when_it_is_not_the_default() {
        let plain = SceneConfig::lmo();
        assert!(occlusion_json(&plain).get("max_distractors").is_none());
        let mut crowded = SceneConfig::lmo();
        crowded.max_distractors = 16;
        let rec = occlusion_json(&crowded);
        assert_eq!(rec["max_distractors"], json!(16));
        assert_eq!(rec["distractor_prob"], json!(plain.distractor_prob));
        assert_ne!(rec, occlusion_json(&plain));
    }

    #[test]
    fn shadow_record_is_null_unless_shadows_are_on() {
        let mut cfg = ShadowConfig::default();
        assert_eq!(shadow_json(&cfg), serde_json::Value::Null);
        // An opacity range without shadows changes no sample, so no identity.
        cfg.opacity = (0.1, 0.2);
        assert_eq!(shadow_json(&cfg), serde_json::Value::Null);
        cfg.prob = 0.5;
        assert_eq!(
            shadow_json(&cfg),
            json!({"prob": 0.5, "opacity": [0.1, 0.2]})
        );
    }
}
