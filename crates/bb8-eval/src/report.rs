//! The scores, and their JSON form in the layout of `eval_bop.py --json`
//! (the layout of `testdata/bop-golden/expected.json`).

use std::collections::BTreeMap;

use serde_json::{json, Map, Value};

use crate::EvalConfig;

/// Recalls of one metric at each of its thresholds.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricScores {
    /// Report key: `AR_MSSD`, `AR_MSPD`, `ADD(-S)@0.1d`, `2D-proj@5px`, …
    pub key: String,
    /// True positives over all targets, per threshold.
    pub tp_counts: Vec<usize>,
    /// Pooled recall (TP / targets of all objects), per threshold: the
    /// toolkit's `recall`.
    pub recalls: Vec<f64>,
    /// Per-object recall, per threshold: the toolkit's `obj_recalls`.
    pub obj_recalls: BTreeMap<u32, Vec<f64>>,
    /// Mean of the per-object recalls, per threshold: `mean_obj_recall`.
    pub mean_obj_recalls: Vec<f64>,
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

impl MetricScores {
    /// The pooled value: the recall, or for several thresholds the average
    /// recall (BOP19's AR_MSSD / AR_MSPD).
    pub fn value(&self) -> f64 {
        mean(&self.recalls)
    }

    /// The mean over objects, averaged over the thresholds.
    pub fn mean_over_objects(&self) -> f64 {
        mean(&self.mean_obj_recalls)
    }

    /// One object's recall, averaged over the thresholds.
    pub fn object_value(&self, obj_id: u32) -> Option<f64> {
        self.obj_recalls.get(&obj_id).map(|r| mean(r))
    }
}

/// Key of the 2D-projection curve in [`Report::curves`].
pub const PROJ_CURVE_KEY: &str = "2D-proj curve";
/// Key of the ADD(-S) curve in [`Report::curves`].
pub const ADD_CURVE_KEY: &str = "ADD(-S) curve";

/// Recalls of one error at many thresholds (an accuracy-vs-threshold curve),
/// matched at each threshold exactly as a metric is.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// The thresholds, in the error's unit (\[px\] for 2D projection, a
    /// fraction of the diameter for ADD(-S)).
    pub thresholds: Vec<f64>,
    /// Pooled and per-object recalls at each threshold; `scores.key` is
    /// [`PROJ_CURVE_KEY`] or [`ADD_CURVE_KEY`].
    pub scores: MetricScores,
}

/// The result of an evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// File name of the results CSV, when known.
    pub results_name: Option<String>,
    /// Scene ids of the targets.
    pub scene_ids: Vec<u32>,
    /// Image ids of the targets (all scenes together), ascending.
    pub im_ids: Vec<u32>,
    /// The dataset's objects (`models_info.json`), over which the means run.
    pub obj_ids: Vec<u32>,
    /// Objects scored with ADI in ADD(-S).
    pub ad_symmetric_obj_ids: Vec<u32>,
    /// Valid ground-truth instances (targets) over all objects.
    pub n_targets: usize,
    /// Estimates (CSV rows) for target (scene, image, object) triples.
    pub n_estimates: usize,
    /// Targets per object.
    pub obj_n_targets: BTreeMap<u32, usize>,
    /// Estimates per object.
    pub obj_n_estimates: BTreeMap<u32, usize>,
    /// MSSD, MSPD, ADD(-S), 2D projection at each threshold, 5cm5°.
    pub metrics: Vec<MetricScores>,
    /// `rete` at the toolkit's default 5° / 5 mm, when configured.
    pub toolkit_default_rete: Option<MetricScores>,
    /// Mean time per image \[s\] over the images of the results file; `None`
    /// when some time is missing (negative).
    pub mean_time_per_image_s: Option<f64>,
    /// The curves asked for by `config.curve_*` (none by default); not part
    /// of [`Report::to_json`], whose layout is the toolkit's.
    pub curves: Vec<Curve>,
    /// The settings used.
    pub config: EvalConfig,
}

impl Report {
    /// The metric with report key `key`.
    pub fn metric(&self, key: &str) -> Option<&MetricScores> {
        self.metrics.iter().find(|m| m.key == key)
    }

    /// The curve with key `key` ([`PROJ_CURVE_KEY`], [`ADD_CURVE_KEY`]).
    pub fn curve(&self, key: &str) -> Option<&Curve> {
        self.curves.iter().find(|c| c.scores.key == key)
    }

    /// The report as JSON, in `expected.json`'s layout. A missing mean time
    /// is written as −1, the toolkit's convention.
    pub fn to_json(&self) -> Value {
        let c = &self.config;
        let mut overall = Map::new();
        overall.insert("n_targets".into(), json!(self.n_targets));
        overall.insert("n_estimates".into(), json!(self.n_estimates));
        let mut mean_obj = Map::new();
        let mut recalls_per_threshold = Map::new();
        let mut tp_counts = Map::new();
        for m in &self.metrics {
            overall.insert(m.key.clone(), json!(m.value()));
            mean_obj.insert(m.key.clone(), json!(m.mean_over_objects()));
            if m.recalls.len() > 1 {
                recalls_per_threshold.insert(m.key.clone(), json!(m.recalls));
            }
            tp_counts.insert(m.key.clone(), json!(m.tp_counts));
        }
        overall.insert(
            "mean_time_per_image_s".into(),
            json!(self.mean_time_per_image_s.unwrap_or(-1.0)),
        );
        let mut per_object = Map::new();
        for obj in &self.obj_ids {
            let mut o = Map::new();
            o.insert(
                "n_targets".into(),
                json!(self.obj_n_targets.get(obj).copied().unwrap_or(0)),
            );
            o.insert(
                "n_estimates".into(),
                json!(self.obj_n_estimates.get(obj).copied().unwrap_or(0)),
            );
            for m in &self.metrics {
                o.insert(m.key.clone(), json!(m.object_value(*obj).unwrap_or(0.0)));
            }
            per_object.insert(obj.to_string(), Value::Object(o));
        }
        let mut out = Map::new();
        if let Some(name) = &self.results_name {
            out.insert("results".into(), json!(name));
        }
        out.insert("scene_ids".into(), json!(self.scene_ids));
        out.insert("im_ids".into(), json!(self.im_ids));
        out.insert("objects".into(), json!(self.obj_ids));
        out.insert("symmetric_objects".into(), json!(self.ad_symmetric_obj_ids));
        out.insert(
            "thresholds".into(),
            json!({
                "MSSD_fraction_of_diameter": c.mssd_thresholds_diameter_fraction,
                "MSPD_px_at_width_640": c.mspd_thresholds_px,
                "ADD(-S)_fraction_of_diameter": c.add_threshold_diameter_fraction,
                "2D-proj_px": c.proj_thresholds_px,
                "5cm5deg": {"deg": c.cm_deg_max_deg, "mm": c.cm_deg_max_mm},
            }),
        );
        out.insert("overall".into(), Value::Object(overall));
        out.insert("mean_over_objects".into(), Value::Object(mean_obj));
        out.insert("per_object".into(), Value::Object(per_object));
        out.insert(
            "recalls_per_threshold".into(),
            Value::Object(recalls_per_threshold),
        );
        out.insert("tp_counts".into(), Value::Object(tp_counts));
        if let Some(m) = &self.toolkit_default_rete {
            out.insert(
                "toolkit_default_rete_5deg_5mm_recall".into(),
                json!(m.value()),
            );
        }
        Value::Object(out)
    }
}
