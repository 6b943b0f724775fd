//! The errors of one estimate against one ground-truth instance, computed as
//! `bop_toolkit`'s `eval_calc_errors.py` does for the error types `mssd`,
//! `mspd`, `ad`, `proj` and `rete`.

use bb8_core::metrics::{
    add, adi_with_scratch, mspd, mssd, proj, re, sphere_gated, te, MSPD_REFERENCE_WIDTH_PX,
};
use bb8_core::nalgebra::Point3;
use bb8_core::{GeomError, Intrinsics, ObjToCam};

/// An evaluation model: `models_eval` vertices and what the metrics need.
#[derive(Debug, Clone)]
pub struct EvalModel {
    /// Object id.
    pub obj_id: u32,
    /// Diameter \[mm\] from `models_info.json`.
    pub diameter_mm: f64,
    /// Vertices of `models_eval/obj_XXXXXX.ply` \[mm\].
    pub pts_mm: Vec<Point3<f64>>,
    /// Symmetry transforms, identity first (see [`crate::symmetry_transforms`]).
    pub symmetries: Vec<ObjToCam>,
    /// Whether ADD(-S) uses ADI (ADD-S) for this object.
    pub ad_uses_adi: bool,
}

/// Raw errors of one (estimate, ground truth) pair, before normalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairErrors {
    /// MSSD \[mm\]; infinity when the bounding spheres do not overlap.
    pub mssd_mm: f64,
    /// MSPD \[px\] at the image's own width; infinity when a vertex is behind
    /// the camera.
    pub mspd_px: f64,
    /// ADD or ADI \[mm\]; infinity when the bounding spheres do not overlap.
    pub ad_mm: f64,
    /// Mean 2D projection distance \[px\]; infinity when a vertex is behind
    /// the camera.
    pub proj_px: f64,
    /// Rotation error \[deg\] (toolkit `re`).
    pub re_deg: f64,
    /// Translation error \[mm\] (toolkit `te`).
    pub te_mm: f64,
}

impl PairErrors {
    /// MSSD as a fraction of the diameter, as `eval_calc_scores.py` divides it.
    pub fn mssd_normalized(&self, diameter_mm: f64) -> f64 {
        self.mssd_mm / diameter_mm
    }

    /// MSPD scaled to an image width of 640 px, as `eval_calc_scores.py`
    /// multiplies it.
    pub fn mspd_normalized(&self, width_px: f64) -> f64 {
        (MSPD_REFERENCE_WIDTH_PX / width_px) * self.mspd_px
    }

    /// ADD(-S) as a fraction of the diameter.
    pub fn ad_normalized(&self, diameter_mm: f64) -> f64 {
        self.ad_mm / diameter_mm
    }
}

/// A vertex behind the camera makes a projection error meaningless: count
/// the estimate as wrong (the toolkit gets an arbitrary finite number).
fn behind_is_infinite(e: Result<f64, GeomError>) -> Result<f64, GeomError> {
    match e {
        Err(GeomError::BehindCamera) => Ok(f64::INFINITY),
        other => other,
    }
}

/// All errors of `est` against `gt` for `model` in an image with
/// intrinsics `k`. `scratch` must hold at least `model.pts_mm.len()` points.
pub fn pair_errors(
    est: &ObjToCam,
    gt: &ObjToCam,
    model: &EvalModel,
    k: &Intrinsics,
    scratch: &mut [Point3<f64>],
) -> Result<PairErrors, GeomError> {
    let (r_e, t_e) = (&est.cam_r_obj, &est.cam_t_obj);
    let (r_g, t_g) = (&gt.cam_r_obj, &gt.cam_t_obj);
    let pts = &model.pts_mm;
    let d = model.diameter_mm;
    // The toolkit's bounding-sphere shortcut: ad/add/adi and mssd only.
    let mssd_mm = sphere_gated(t_e, t_g, d, || {
        mssd(r_e, t_e, r_g, t_g, pts, &model.symmetries)
    })?;
    let ad_mm = sphere_gated(t_e, t_g, d, || {
        if model.ad_uses_adi {
            adi_with_scratch(r_e, t_e, r_g, t_g, pts, scratch)
        } else {
            add(r_e, t_e, r_g, t_g, pts)
        }
    })?;
    let mspd_px = behind_is_infinite(mspd(r_e, t_e, r_g, t_g, k, pts, &model.symmetries))?;
    let proj_px = behind_is_infinite(proj(r_e, t_e, r_g, t_g, k, pts))?;
    Ok(PairErrors {
        mssd_mm,
        mspd_px,
        ad_mm,
        proj_px,
        re_deg: re(r_e, r_g)?,
        te_mm: te(t_e, t_g)?,
    })
}
