//! What `bb8 eval` reports beyond `bb8 score`'s table: the run time of the
//! pipeline per object and per stage, the note on AR_VSD, the recall curves
//! of the paper's Fig. 6, and all of it as one JSON document (`--report`).

use std::collections::BTreeMap;

use bb8_candle::StageTimings;
use bb8_eval::{Curve, Report, ADD_CURVE_KEY, PROJ_CURVE_KEY};
use serde_json::{json, Map, Value};

use crate::table::{Align, Table};

/// Why there is no AR_VSD (the third BOP19 metric) and hence no BOP19 AR.
pub const VSD_NOTE: &str = "AR_VSD: not computed. VSD compares depth maps rendered from the \
    estimated and ground-truth poses with the test image's depth, and bb8 evaluates colour-only \
    estimates without the split's depth images; so no BOP19 AR (the mean of AR_VSD, AR_MSSD and \
    AR_MSPD) is given either.";

/// Largest 2D-projection threshold of the Fig. 6 curve \[px\] (the paper's
/// Fig. 6 discusses 15 px and 20 px; 50 px shows where the curves saturate).
pub const PROJ_CURVE_MAX_PX: f64 = 50.0;
/// Step of the 2D-projection curve \[px\].
pub const PROJ_CURVE_STEP_PX: f64 = 1.0;
/// Largest ADD(-S) threshold of the curve, a fraction of the diameter
/// (5× the standard 0.1 d).
pub const ADD_CURVE_MAX_DIAMETER_FRACTION: f64 = 0.5;
/// Step of the ADD(-S) curve, a fraction of the diameter.
pub const ADD_CURVE_STEP_DIAMETER_FRACTION: f64 = 0.01;

/// Milliseconds per second.
const MS_PER_S: f64 = 1000.0;

/// `0, step, 2·step, …, max` (exact multiples, no accumulated rounding).
pub fn thresholds(max: f64, step: f64) -> Vec<f64> {
    let n = (max / step).round() as usize;
    (0..=n).map(|i| i as f64 * step).collect()
}

/// The 2D-projection curve's thresholds \[px\].
pub fn proj_curve_thresholds_px() -> Vec<f64> {
    thresholds(PROJ_CURVE_MAX_PX, PROJ_CURVE_STEP_PX)
}

/// The ADD(-S) curve's thresholds (fractions of the diameter).
pub fn add_curve_thresholds() -> Vec<f64> {
    thresholds(
        ADD_CURVE_MAX_DIAMETER_FRACTION,
        ADD_CURVE_STEP_DIAMETER_FRACTION,
    )
}

/// Stage times \[s\] of one estimate, or their sum or mean.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stages {
    /// Resize and normalise (shared by the objects of an image).
    pub resize_s: f64,
    /// Coarse segmentation (shared).
    pub coarse_s: f64,
    /// Fine segmentation and components.
    pub fine_s: f64,
    /// Range classifier.
    pub classifier_s: f64,
    /// Window resampling and the corner net.
    pub corners_s: f64,
    /// EPnP.
    pub pnp_s: f64,
    /// Scoring candidate locations (several candidates only).
    pub verify_s: f64,
    /// Everything else the pipeline reports (refinement).
    pub other_s: f64,
}

impl Stages {
    /// The stages of a pipeline estimate.
    pub fn of(t: &StageTimings) -> Self {
        let named = t.resize_s
            + t.coarse_s
            + t.fine_s
            + t.classifier_s
            + t.corners_s
            + t.pnp_s
            + t.verify_s;
        Self {
            resize_s: t.resize_s,
            coarse_s: t.coarse_s,
            fine_s: t.fine_s,
            classifier_s: t.classifier_s,
            corners_s: t.corners_s,
            pnp_s: t.pnp_s,
            verify_s: t.verify_s,
            other_s: (t.total_s() - named).max(0.0),
        }
    }

    /// The stage names and values, in pipeline order.
    fn named(&self) -> [(&'static str, f64); 8] {
        [
            ("resize", self.resize_s),
            ("coarse", self.coarse_s),
            ("fine", self.fine_s),
            ("classifier", self.classifier_s),
            ("corners", self.corners_s),
            ("pnp", self.pnp_s),
            ("verify", self.verify_s),
            ("refine", self.other_s),
        ]
    }

    /// Sum of the stages \[s\].
    pub fn total_s(&self) -> f64 {
        self.named().iter().map(|(_, v)| v).sum()
    }

    fn map2(&self, o: &Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Self {
            resize_s: f(self.resize_s, o.resize_s),
            coarse_s: f(self.coarse_s, o.coarse_s),
            fine_s: f(self.fine_s, o.fine_s),
            classifier_s: f(self.classifier_s, o.classifier_s),
            corners_s: f(self.corners_s, o.corners_s),
            pnp_s: f(self.pnp_s, o.pnp_s),
            verify_s: f(self.verify_s, o.verify_s),
            other_s: f(self.other_s, o.other_s),
        }
    }
}

/// Summed stage times of the estimates of one object.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ObjectTimes {
    /// Estimates (poses found).
    pub estimates: usize,
    /// Images in which the object was asked for.
    pub images: usize,
    /// Sums over the estimates, per stage \[s\].
    pub sum: Stages,
}

impl ObjectTimes {
    /// Adds one estimate's stage times.
    pub fn add(&mut self, t: &StageTimings) {
        self.estimates += 1;
        self.sum = self.sum.map2(&Stages::of(t), |a, b| a + b);
    }

    /// Mean stage times per estimate \[s\]; `None` without an estimate.
    pub fn mean(&self) -> Option<Stages> {
        if self.estimates == 0 {
            return None;
        }
        let n = self.estimates as f64;
        Some(self.sum.map2(&Stages::default(), |a, _| a / n))
    }
}

/// The per-object timing table: mean time per estimate by stage \[ms\]
/// (shared stages counted in full, as [`bb8_candle::Estimate::timings`]).
pub fn timing_table(times: &BTreeMap<u32, ObjectTimes>) -> String {
    let mut columns = vec![
        ("object", Align::Left),
        ("asked", Align::Right),
        ("found", Align::Right),
    ];
    let names = Stages::default().named().map(|(n, _)| n);
    let titles: Vec<String> = names.iter().map(|n| format!("{n} ms")).collect();
    columns.extend(titles.iter().map(|t| (t.as_str(), Align::Right)));
    columns.push(("total ms", Align::Right));
    let mut table = Table::new(&columns);
    for (obj, t) in times {
        let mut row = vec![
            obj.to_string(),
            t.images.to_string(),
            t.estimates.to_string(),
        ];
        match t.mean() {
            Some(m) => {
                row.extend(m.named().iter().map(|(_, v)| ms(*v)));
                row.push(ms(m.total_s()));
            }
            None => row.extend(std::iter::repeat_n("-".to_string(), names.len() + 1)),
        }
        table.row(row);
    }
    table.render()
}

fn ms(s: f64) -> String {
    format!("{:.2}", s * MS_PER_S)
}

/// What the JSON report records about the run.
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// The command line.
    pub command: String,
    /// The weights file.
    pub weights: String,
    /// The dataset folder and split.
    pub dataset: String,
    /// The split.
    pub split: String,
    /// The results CSV written.
    pub results_csv: String,
    /// Images the pipeline ran on.
    pub images: usize,
}

/// A curve as JSON: thresholds, pooled recalls, mean over objects and per
/// object.
fn curve_json(c: &Curve) -> Value {
    let per_object: Map<String, Value> = c
        .scores
        .obj_recalls
        .iter()
        .map(|(o, r)| (o.to_string(), json!(r)))
        .collect();
    json!({
        "thresholds": c.thresholds,
        "pooled": c.scores.recalls,
        "mean_over_objects": c.scores.mean_obj_recalls,
        "per_object": per_object,
    })
}

/// `bb8 eval`'s report as JSON: the run, every metric pooled, as the mean
/// over objects and per object (AR_VSD as `null` with [`VSD_NOTE`]), the
/// times, and the curves. The numbers are the scorer's, the same that `bb8
/// score` prints for the CSV.
pub fn report_json(report: &Report, times: &BTreeMap<u32, ObjectTimes>, run: &RunInfo) -> Value {
    let metric_map = |value: &dyn Fn(&bb8_eval::MetricScores) -> f64| -> Map<String, Value> {
        let mut m: Map<String, Value> = report
            .metrics
            .iter()
            .map(|s| (s.key.clone(), json!(value(s))))
            .collect();
        m.insert("AR_VSD".into(), Value::Null);
        m
    };
    let mut pooled = metric_map(&|s| s.value());
    pooled.insert("n_targets".into(), json!(report.n_targets));
    pooled.insert("n_estimates".into(), json!(report.n_estimates));
    let mean_over_objects = metric_map(&|s| s.mean_over_objects());
    let mut per_object = Map::new();
    for obj in &report.obj_ids {
        let mut o = metric_map(&|s| s.object_value(*obj).unwrap_or(0.0));
        o.insert(
            "n_targets".into(),
            json!(report.obj_n_targets.get(obj).copied().unwrap_or(0)),
        );
        o.insert(
            "n_estimates".into(),
            json!(report.obj_n_estimates.get(obj).copied().unwrap_or(0)),
        );
        if let Some(t) = times.get(obj) {
            o.insert("images_asked".into(), json!(t.images));
            o.insert("poses_found".into(), json!(t.estimates));
            o.insert(
                "mean_time_per_estimate_s".into(),
                match t.mean() {
                    Some(m) => {
                        let mut st: Map<String, Value> = m
                            .named()
                            .iter()
                            .map(|(n, v)| ((*n).to_string(), json!(v)))
                            .collect();
                        st.insert("total".into(), json!(m.total_s()));
                        Value::Object(st)
                    }
                    None => Value::Null,
                },
            );
        }
        per_object.insert(obj.to_string(), Value::Object(o));
    }
    let mut curves = Map::new();
    for (key, name) in [
        (PROJ_CURVE_KEY, "2D-proj_px"),
        (ADD_CURVE_KEY, "ADD(-S)_fraction_of_diameter"),
    ] {
        if let Some(c) = report.curve(key) {
            curves.insert(name.into(), curve_json(c));
        }
    }
    json!({
        "command": run.command,
        "weights": run.weights,
        "dataset": run.dataset,
        "split": run.split,
        "results_csv": run.results_csv,
        "images": run.images,
        "notes": {"AR_VSD": VSD_NOTE},
        "pooled": pooled,
        "mean_over_objects": mean_over_objects,
        "per_object": per_object,
        "mean_time_per_image_s": report.mean_time_per_image_s,
        "curves": curves,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_are_exact_multiples() {
        let t = proj_curve_thresholds_px();
        assert_eq!(t.len(), 51);
        assert_eq!((t[0], t[5], t[50]), (0.0, 5.0, 50.0));
        let a = add_curve_thresholds();
        assert_eq!(a.len(), 51);
        assert_eq!(a[10], 10.0 * 0.01);
        assert_eq!(a[50], 0.5);
    }

    #[test]
    fn object_times_average_their_estimates() {
        let mut t = ObjectTimes::default();
        assert!(t.mean().is_none());
        let one = StageTimings {
            resize_s: 0.001,
            coarse_s: 0.002,
            fine_s: 0.003,
            corners_s: 0.004,
            pnp_s: 0.0005,
            ..StageTimings::default()
        };
        t.add(&one);
        t.add(&StageTimings {
            corners_s: 0.006,
            ..one
        });
        let m = t.mean().unwrap();
        assert!((m.corners_s - 0.005).abs() < 1e-15);
        assert!((m.total_s() - 0.0115).abs() < 1e-15);
        let mut times = BTreeMap::new();
        t.images = 3;
        times.insert(1, t);
        times.insert(5, ObjectTimes::default());
        let text = timing_table(&times);
        assert!(text.contains("total ms"), "{text}");
        let row1 = text.lines().nth(2).unwrap();
        assert!(row1.starts_with("1 "), "{text}");
        assert!(row1.ends_with("11.50"), "{text}");
        assert!(text.lines().nth(3).unwrap().ends_with('-'), "{text}");
    }
}
