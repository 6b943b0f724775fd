//! What the scorer measures: the BOP19 settings by default.

use bb8_core::metrics::{
    ADD_THRESHOLD_DIAMETER_FRACTION, CM_DEG_MAX_DEG, CM_DEG_MAX_MM, MSPD_THRESHOLDS_PX,
    MSSD_THRESHOLDS_DIAMETER_FRACTION, PROJ_THRESHOLDS_PX, TOOLKIT_DEFAULT_RETE_MAX_MM,
};

use crate::symmetry::BOP19_MAX_SYM_DISC_STEP;

/// Scorer settings. [`EvalConfig::default`] is BOP19 (`eval_bop19_pose.py`:
/// `n_top = −1`, `visib_gt_min = −1`) plus the classic LM-O metrics.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// The split folder to read ground truth from (BOP19 scores `test`).
    pub split: String,
    /// MSSD thresholds, fractions of the object diameter (AR_MSSD).
    pub mssd_thresholds_diameter_fraction: Vec<f64>,
    /// MSPD thresholds [px at width 640] (AR_MSPD).
    pub mspd_thresholds_px: Vec<f64>,
    /// ADD(-S) threshold, fraction of the diameter.
    pub add_threshold_diameter_fraction: f64,
    /// 2D-projection thresholds \[px\], one recall each.
    pub proj_thresholds_px: Vec<f64>,
    /// 5cm5°: rotation threshold \[deg\].
    pub cm_deg_max_deg: f64,
    /// 5cm5°: translation threshold \[mm\].
    pub cm_deg_max_mm: f64,
    /// Also report `rete` at the toolkit's default `[5.0, 5.0]`, which is
    /// 5° / 5 mm because `te` is in mm.
    pub report_toolkit_default_rete: bool,
    /// Discretisation step of continuous symmetries (fraction of the diameter).
    pub max_sym_disc_step: f64,
    /// Objects scored with ADI (ADD-S) instead of ADD in ADD(-S): the
    /// toolkit's per-dataset `symmetric_obj_ids`. `None` takes the objects
    /// that have a symmetry in `models_info.json` (for LM-O: 10 and 11, the
    /// toolkit's list).
    pub ad_symmetric_obj_ids: Option<Vec<u32>>,
    /// Thresholds \[px\] of an extra 2D-projection recall curve (the
    /// accuracy-vs-threshold plot of the BB8 paper's Fig. 6), reported in
    /// [`crate::Report::curves`]; empty (the default): no curve.
    pub curve_proj_thresholds_px: Vec<f64>,
    /// Thresholds (fractions of the diameter) of an extra ADD(-S) recall
    /// curve, reported in [`crate::Report::curves`]; empty (the default): no
    /// curve.
    pub curve_add_thresholds_diameter_fraction: Vec<f64>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            split: "test".to_string(),
            mssd_thresholds_diameter_fraction: MSSD_THRESHOLDS_DIAMETER_FRACTION.to_vec(),
            mspd_thresholds_px: MSPD_THRESHOLDS_PX.to_vec(),
            add_threshold_diameter_fraction: ADD_THRESHOLD_DIAMETER_FRACTION,
            proj_thresholds_px: PROJ_THRESHOLDS_PX.to_vec(),
            cm_deg_max_deg: CM_DEG_MAX_DEG,
            cm_deg_max_mm: CM_DEG_MAX_MM,
            report_toolkit_default_rete: true,
            max_sym_disc_step: BOP19_MAX_SYM_DISC_STEP,
            ad_symmetric_obj_ids: None,
            curve_proj_thresholds_px: Vec::new(),
            curve_add_thresholds_diameter_fraction: Vec::new(),
        }
    }
}

impl EvalConfig {
    /// The 5° / 5 mm `rete` threshold of the toolkit's defaults.
    pub(crate) fn toolkit_default_rete(&self) -> [f64; 2] {
        [CM_DEG_MAX_DEG, TOOLKIT_DEFAULT_RETE_MAX_MM]
    }
}
