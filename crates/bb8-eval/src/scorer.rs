//! The BOP19 pose evaluation: `eval_calc_errors.py` followed by
//! `eval_calc_scores.py`, with the arguments `eval_bop19_pose.py` passes
//! (`n_top = −1`, `visib_gt_min = −1`, `skip_missing = 1`).
//!
//! 1. Each target (scene, image, object, `inst_count`) keeps its
//!    `inst_count` highest-scoring estimates (a stable sort, so ties stay in
//!    file order); other estimates, and estimates of non-target objects, are
//!    ignored. A target without an estimate is a miss.
//! 2. Each kept estimate gets its errors against every ground-truth instance
//!    of its object in the image ([`crate::pose_errors::pair_errors`]).
//! 3. The valid instances are, per target object, its `inst_count` most
//!    visible ones; their number is the number of targets.
//! 4. Per metric and threshold, estimates are matched greedily
//!    (the `matching` module); recall = matched valid instances / targets,
//!    pooled over all objects and per object.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use bb8_core::nalgebra::Point3;
use bb8_data::bop::{ModelSet, Target};
use bb8_data::results::mean_time_per_image_s;
use bb8_data::{BopDataset, BopEstimate, DataError};

use crate::matching::{match_greedy, valid_instances, Candidates, ErrorVec};
use crate::pose_errors::{pair_errors, EvalModel, PairErrors};
use crate::report::{Curve, MetricScores, Report, ADD_CURVE_KEY, PROJ_CURVE_KEY};
use crate::{symmetry_transforms, EvalConfig, EvalError, Result};

/// Which error a metric thresholds.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Mssd,
    Mspd,
    Ad,
    Proj,
    Rete,
}

/// One metric: its key, error and thresholds (one recall each).
struct MetricDef {
    key: String,
    kind: Kind,
    n_elems: usize,
    thresholds: Vec<ErrorVec>,
}

/// One-element thresholds (the second element is unused).
fn single(v: &[f64]) -> Vec<ErrorVec> {
    v.iter().map(|&t| [t, f64::INFINITY]).collect()
}

fn metric_defs(c: &EvalConfig) -> Vec<MetricDef> {
    let mut defs = vec![
        MetricDef {
            key: "AR_MSSD".into(),
            kind: Kind::Mssd,
            n_elems: 1,
            thresholds: single(&c.mssd_thresholds_diameter_fraction),
        },
        MetricDef {
            key: "AR_MSPD".into(),
            kind: Kind::Mspd,
            n_elems: 1,
            thresholds: single(&c.mspd_thresholds_px),
        },
        MetricDef {
            key: format!("ADD(-S)@{}d", c.add_threshold_diameter_fraction),
            kind: Kind::Ad,
            n_elems: 1,
            thresholds: single(&[c.add_threshold_diameter_fraction]),
        },
    ];
    for &th in &c.proj_thresholds_px {
        defs.push(MetricDef {
            key: format!("2D-proj@{th}px"),
            kind: Kind::Proj,
            n_elems: 1,
            thresholds: single(&[th]),
        });
    }
    defs.push(MetricDef {
        key: format!("{}cm{}deg", c.cm_deg_max_mm / 10.0, c.cm_deg_max_deg),
        kind: Kind::Rete,
        n_elems: 2,
        thresholds: vec![[c.cm_deg_max_deg, c.cm_deg_max_mm]],
    });
    defs
}

/// The error elements a metric compares with its threshold, normalised as
/// `eval_calc_scores.py` normalises them.
fn error_vec(kind: Kind, e: &PairErrors, diameter_mm: f64, width_px: f64) -> ErrorVec {
    match kind {
        Kind::Mssd => [e.mssd_normalized(diameter_mm), 0.0],
        Kind::Mspd => [e.mspd_normalized(width_px), 0.0],
        Kind::Ad => [e.ad_normalized(diameter_mm), 0.0],
        Kind::Proj => [e.proj_px, 0.0],
        Kind::Rete => [e.re_deg, e.te_mm],
    }
}

/// The kept estimates of one target, with their errors.
struct TargetErrors {
    /// Index into the images list (for the valid mask).
    image: usize,
    obj_id: u32,
    /// Per kept estimate (decreasing score), `(gt_id, errors)` ascending.
    ests: Vec<Vec<(usize, PairErrors)>>,
}

/// Reads the results CSV and the dataset at `dataset_root` (split
/// `config.split`) and evaluates.
pub fn evaluate_files(
    dataset_root: impl AsRef<Path>,
    results_csv: impl AsRef<Path>,
    config: &EvalConfig,
) -> Result<Report> {
    let dataset = BopDataset::open(dataset_root, &config.split)?;
    let results_csv = results_csv.as_ref();
    let estimates = bb8_data::read_results(results_csv)?;
    let mut report = evaluate(&dataset, &estimates, config)?;
    report.results_name = results_csv
        .file_name()
        .and_then(|n| n.to_str())
        .map(str::to_string);
    Ok(report)
}

/// Evaluates `estimates` on the BOP19 targets of `dataset`.
pub fn evaluate(
    dataset: &BopDataset,
    estimates: &[BopEstimate],
    config: &EvalConfig,
) -> Result<Report> {
    let camera = dataset.camera()?;
    let width_px = f64::from(camera.width_px);
    let models_info = dataset.models_info(ModelSet::ModelsEval)?;
    let obj_ids: Vec<u32> = models_info.keys().copied().collect();
    let ad_symmetric: BTreeSet<u32> = match &config.ad_symmetric_obj_ids {
        Some(ids) => ids.iter().copied().collect(),
        None => models_info
            .iter()
            .filter(|(_, m)| m.is_symmetric())
            .map(|(id, _)| *id)
            .collect(),
    };
    let targets = dataset.targets()?;
    let targets_path = dataset.targets_source();

    // Targets by image, in file order.
    let mut targets_by_image: BTreeMap<(u32, u32), Vec<Target>> = BTreeMap::new();
    for t in &targets {
        if !models_info.contains_key(&t.obj_id) {
            return Err(DataError::format(
                &targets_path,
                format!(
                    "object {} of scene {} image {} is not in models_info.json",
                    t.obj_id, t.scene_id, t.im_id
                ),
            )
            .into());
        }
        targets_by_image
            .entry((t.scene_id, t.im_id))
            .or_default()
            .push(*t);
    }

    // Estimates by (scene, image, object), in file order.
    let mut ests_by_key: BTreeMap<(u32, u32, u32), Vec<&BopEstimate>> = BTreeMap::new();
    for e in estimates {
        ests_by_key
            .entry((e.scene_id, e.im_id, e.obj_id))
            .or_default()
            .push(e);
    }

    let mut obj_n_estimates: BTreeMap<u32, usize> = obj_ids.iter().map(|&o| (o, 0)).collect();
    for t in &targets {
        let n = ests_by_key
            .get(&(t.scene_id, t.im_id, t.obj_id))
            .map_or(0, Vec::len);
        *obj_n_estimates.entry(t.obj_id).or_default() += n;
    }
    let n_estimates = obj_n_estimates.values().sum();

    let mut models: BTreeMap<u32, EvalModel> = BTreeMap::new();
    let mut scratch: Vec<Point3<f64>> = Vec::new();
    let mut images_valid: Vec<(Vec<u32>, Vec<bool>)> = Vec::new();
    let mut target_errors: Vec<TargetErrors> = Vec::new();

    let scene_ids: BTreeSet<u32> = targets.iter().map(|t| t.scene_id).collect();
    for &scene_id in &scene_ids {
        if !dataset.scene_ids().contains(&scene_id) {
            return Err(EvalError::inconsistent(format!(
                "{}: scene {scene_id} of the targets is not in split {}",
                targets_path.display(),
                dataset.split()
            )));
        }
        let scene = dataset.scene(scene_id)?;
        for ((_, im_id), im_targets) in targets_by_image.range((scene_id, 0)..=(scene_id, u32::MAX))
        {
            let gt_path = dataset.scene_gt_path(scene_id);
            let gts = scene.gt.get(im_id).ok_or_else(|| {
                EvalError::inconsistent(format!(
                    "{}: no ground truth for target image {im_id}",
                    gt_path.display()
                ))
            })?;
            let infos = scene.gt_info.get(im_id).ok_or_else(|| {
                EvalError::inconsistent(format!(
                    "{}: no entry for target image {im_id}",
                    dataset.scene_gt_info_path(scene_id).display()
                ))
            })?;
            let k = scene
                .camera
                .get(im_id)
                .ok_or_else(|| {
                    EvalError::inconsistent(format!(
                        "{}: no camera for target image {im_id}",
                        dataset.scene_camera_path(scene_id).display()
                    ))
                })?
                .intrinsics;
            let gt_obj_ids: Vec<u32> = gts.iter().map(|g| g.obj_id).collect();
            let visib: Vec<f64> = infos.iter().map(|i| i.visib_fract).collect();
            let valid = valid_instances(&gt_obj_ids, &visib, |obj| {
                im_targets
                    .iter()
                    .find(|t| t.obj_id == obj)
                    .map(|t| t.inst_count)
            });
            let image = images_valid.len();
            images_valid.push((gt_obj_ids, valid));

            for t in im_targets {
                let mut ests: Vec<&BopEstimate> = ests_by_key
                    .get(&(scene_id, *im_id, t.obj_id))
                    .cloned()
                    .unwrap_or_default();
                // Stable: equal scores keep their file order, as Python's sorted.
                ests.sort_by(|a, b| {
                    b.score
                        .partial_cmp(&a.score)
                        .unwrap_or(std::cmp::Ordering::Equal)
                });
                ests.truncate(t.inst_count as usize);
                if ests.is_empty() {
                    continue;
                }
                let model = match models.entry(t.obj_id) {
                    std::collections::btree_map::Entry::Occupied(o) => o.into_mut(),
                    std::collections::btree_map::Entry::Vacant(v) => {
                        let m = load_model(dataset, t.obj_id, &models_info, &ad_symmetric, config)?;
                        if scratch.len() < m.pts_mm.len() {
                            scratch.resize(m.pts_mm.len(), Point3::origin());
                        }
                        v.insert(m)
                    }
                };
                let mut per_est = Vec::with_capacity(ests.len());
                for est in ests {
                    let est_pose = est.pose();
                    let mut errs = Vec::new();
                    for (gt_id, gt) in gts.iter().enumerate() {
                        if gt.obj_id != t.obj_id {
                            continue;
                        }
                        let e = pair_errors(&est_pose, &gt.pose(), model, &k, &mut scratch)
                            .map_err(|source| EvalError::Geom {
                                context: format!(
                                    "scene {scene_id} image {im_id} object {}: estimate with score {} \
                                     against ground-truth instance {gt_id}",
                                    t.obj_id, est.score
                                ),
                                source,
                            })?;
                        errs.push((gt_id, e));
                    }
                    per_est.push(errs);
                }
                target_errors.push(TargetErrors {
                    image,
                    obj_id: t.obj_id,
                    ests: per_est,
                });
            }
        }
    }

    // Targets: valid instances, per object.
    let mut obj_n_targets: BTreeMap<u32, usize> = obj_ids.iter().map(|&o| (o, 0)).collect();
    for (gt_obj_ids, valid) in &images_valid {
        for (obj, v) in gt_obj_ids.iter().zip(valid) {
            if *v {
                *obj_n_targets.entry(*obj).or_default() += 1;
            }
        }
    }
    let n_targets: usize = obj_n_targets.values().sum();

    let diameter_of = |obj: u32| models_info.get(&obj).map_or(f64::NAN, |m| m.diameter_mm);
    let score = |def: &MetricDef| -> MetricScores {
        // The error vectors of every kept estimate, once per metric.
        let cands: Vec<Vec<Candidates>> = target_errors
            .iter()
            .map(|te| {
                let d = diameter_of(te.obj_id);
                te.ests
                    .iter()
                    .map(|errs| {
                        errs.iter()
                            .map(|(gt_id, e)| (*gt_id, error_vec(def.kind, e, d, width_px)))
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let mut scores = MetricScores {
            key: def.key.clone(),
            tp_counts: Vec::new(),
            recalls: Vec::new(),
            obj_recalls: obj_ids.iter().map(|&o| (o, Vec::new())).collect(),
            mean_obj_recalls: Vec::new(),
        };
        for th in &def.thresholds {
            let mut obj_tp: BTreeMap<u32, usize> = obj_ids.iter().map(|&o| (o, 0)).collect();
            for (te, c) in target_errors.iter().zip(&cands) {
                let valid = &images_valid[te.image].1;
                let n = match_greedy(c, def.n_elems, th, valid).len();
                *obj_tp.entry(te.obj_id).or_default() += n;
            }
            let tp: usize = obj_tp.values().sum();
            scores.tp_counts.push(tp);
            scores
                .recalls
                .push(bb8_core::metrics::recall(tp, n_targets));
            let mut sum = 0.0;
            for &o in &obj_ids {
                let r = bb8_core::metrics::recall(
                    obj_tp.get(&o).copied().unwrap_or(0),
                    obj_n_targets.get(&o).copied().unwrap_or(0),
                );
                sum += r;
                if let Some(v) = scores.obj_recalls.get_mut(&o) {
                    v.push(r);
                }
            }
            let m = if obj_ids.is_empty() {
                0.0
            } else {
                sum / obj_ids.len() as f64
            };
            scores.mean_obj_recalls.push(m);
        }
        scores
    };

    let metrics: Vec<MetricScores> = metric_defs(config).iter().map(score).collect();
    let toolkit_default_rete = config.report_toolkit_default_rete.then(|| {
        score(&MetricDef {
            key: "toolkit_default_rete_5deg_5mm".into(),
            kind: Kind::Rete,
            n_elems: 2,
            thresholds: vec![config.toolkit_default_rete()],
        })
    });

    let curves: Vec<Curve> = [
        (PROJ_CURVE_KEY, Kind::Proj, &config.curve_proj_thresholds_px),
        (
            ADD_CURVE_KEY,
            Kind::Ad,
            &config.curve_add_thresholds_diameter_fraction,
        ),
    ]
    .into_iter()
    .filter(|(_, _, th)| !th.is_empty())
    .map(|(key, kind, th)| Curve {
        thresholds: th.clone(),
        scores: score(&MetricDef {
            key: key.into(),
            kind,
            n_elems: 1,
            thresholds: single(th),
        }),
    })
    .collect();

    let im_ids: BTreeSet<u32> = targets.iter().map(|t| t.im_id).collect();
    Ok(Report {
        results_name: None,
        scene_ids: scene_ids.into_iter().collect(),
        im_ids: im_ids.into_iter().collect(),
        obj_ids,
        ad_symmetric_obj_ids: ad_symmetric.into_iter().collect(),
        n_targets,
        n_estimates,
        obj_n_targets,
        obj_n_estimates,
        metrics,
        toolkit_default_rete,
        mean_time_per_image_s: mean_time_per_image_s(estimates),
        curves,
        config: config.clone(),
    })
}

/// Reads `models_eval/obj_XXXXXX.ply` and builds the object's symmetries.
fn load_model(
    dataset: &BopDataset,
    obj_id: u32,
    models_info: &BTreeMap<u32, bb8_data::bop::ModelInfo>,
    ad_symmetric: &BTreeSet<u32>,
    config: &EvalConfig,
) -> Result<EvalModel> {
    let info = models_info.get(&obj_id).ok_or_else(|| {
        EvalError::inconsistent(format!("object {obj_id} is not in models_info.json"))
    })?;
    let path = dataset.model_path(ModelSet::ModelsEval, obj_id);
    let mesh = bb8_data::read_ply(&path)?;
    if mesh.positions_mm.is_empty() {
        return Err(DataError::format(&path, "the model has no vertex").into());
    }
    Ok(EvalModel {
        obj_id,
        diameter_mm: info.diameter_mm,
        pts_mm: mesh.positions_mm,
        symmetries: symmetry_transforms(info, config.max_sym_disc_step)?,
        ad_uses_adi: ad_symmetric.contains(&obj_id),
    })
}
