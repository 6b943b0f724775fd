//! Pose-error functions of the BOP benchmark, with `bop_toolkit`'s names,
//! argument order and definitions (`bop_toolkit_lib/pose_error.py`), plus the
//! recall helpers of `score.py`.
//!
//! Every function works on a caller-provided vertex slice `pts` (object frame,
//! \[mm\]) and never allocates. A pose is given as the rotation `r_*` and the
//! translation `t_*` \[mm\] of the model-to-camera transform
//! `x_cam = R · x_obj + t`; the rotation matrix is used exactly as stored
//! (nalgebra's `Rotation3` keeps the matrix it was built from, so a file's
//! slightly non-orthonormal `R` built with `Rotation3::from_matrix_unchecked`
//! is used as the toolkit uses it).
//!
//! | function | error | unit | paper |
//! |---|---|---|---|
//! | [`add`] | mean distance of corresponding vertices | mm | Hinterstoisser et al., ACCV 2012 |
//! | [`adi`] | mean distance to the nearest vertex (ADD-S) | mm | Hinterstoisser et al., ACCV 2012 |
//! | [`proj`] | mean distance of projected vertices | px | Brachmann et al., CVPR 2016 |
//! | [`re`] | rotation angle of `R_est R_gt⁻¹` | deg | Hodaň et al., ECCVW 2016 |
//! | [`te`] | `‖t_gt − t_est‖` | mm | Hodaň et al., ECCVW 2016 |
//! | [`cm_deg`] | `re < deg` and `te < mm` (5cm5°) | — | Shotton et al., CVPR 2013 |
//! | [`mssd`] | max vertex distance, min over symmetries | mm | Hodaň et al., BOP, ECCV 2018 / BOP19 |
//! | [`mspd`] | max projected distance, min over symmetries | px | Hodaň et al., BOP, ECCV 2018 / BOP19 |
//!
//! # The bounding-sphere shortcut
//! `bop_toolkit`'s `eval_calc_errors.py` sets the error to infinity, without
//! computing it, when the centres of the two poses are a diameter or more
//! apart (`‖t_est − t_gt‖ ≥ diameter`), for the error types `ad`, `add`,
//! `adi` and `mssd` only — not for `mspd`, `proj`, `re`, `te` or `rete`.
//! [`sphere_gated`] applies it; the error functions themselves never do.
//!
//! # Known limitations
//! - [`adi`] is an O(n²) brute-force nearest-neighbour search (the toolkit
//!   uses a k-d tree): about 60 M distance evaluations for an 8 k-vertex
//!   model. [`adi_with_scratch`] halves the work by transforming the estimate
//!   once into a caller buffer.
//! - [`proj`] and [`mspd`] reject a vertex on or behind the camera plane
//!   (`z ≤ 0`) with [`GeomError::BehindCamera`]; the toolkit divides by `z`
//!   regardless and gets a meaningless finite number. A scorer should count
//!   such an estimate as wrong.
//! - [`re`] uses the toolkit's `acos` form, which loses precision below about
//!   1e-6° (see [`crate::rotation_error_deg`] for the robust form).

use core::f64::consts::PI;

use nalgebra::{Point2, Point3, Rotation3, Vector3};

use crate::{math, GeomError, Intrinsics, ObjToCam};

/// ADD(-S) correctness threshold as a fraction of the object diameter.
/// Hinterstoisser et al. (ACCV 2012); `eval_calc_scores.py` `correct_th["ad"]`.
pub const ADD_THRESHOLD_DIAMETER_FRACTION: f64 = 0.1;

/// BOP19 MSSD thresholds as fractions of the object diameter: the values of
/// `np.arange(0.05, 0.51, 0.05)` in `scripts/eval_bop19_pose.py`, bit for bit.
pub const MSSD_THRESHOLDS_DIAMETER_FRACTION: [f64; 10] = [
    0.05,
    0.1,
    0.150_000_000_000_000_02,
    0.2,
    0.25,
    0.3,
    0.350_000_000_000_000_03,
    0.4,
    0.45,
    0.5,
];

/// BOP19 MSPD thresholds [px at an image width of
/// [`MSPD_REFERENCE_WIDTH_PX`]]: `np.arange(5, 51, 5)` in
/// `scripts/eval_bop19_pose.py`.
pub const MSPD_THRESHOLDS_PX: [f64; 10] =
    [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0];

/// Image width \[px\] that MSPD errors are normalised to: the toolkit multiplies
/// the error by `640 / width` (`eval_calc_scores.py`, `normalized_by_im_width`).
pub const MSPD_REFERENCE_WIDTH_PX: f64 = 640.0;

/// 2D-projection thresholds \[px\]: 5 px is Brachmann et al.'s (CVPR 2016) and
/// the toolkit's default `correct_th["proj"]`; 15 px is also commonly quoted.
pub const PROJ_THRESHOLDS_PX: [f64; 2] = [5.0, 15.0];

/// 5cm5° rotation threshold \[deg\] (Shotton et al., CVPR 2013).
pub const CM_DEG_MAX_DEG: f64 = 5.0;

/// 5cm5° translation threshold \[mm\] (Shotton et al., CVPR 2013).
pub const CM_DEG_MAX_MM: f64 = 50.0;

/// `bop_toolkit`'s default `rete` threshold `[5.0, 5.0]`: commented
/// "[deg, cm]" in `eval_calc_scores.py`, but `te` is in mm, so it really means
/// 5° and 5 mm \[mm\].
pub const TOOLKIT_DEFAULT_RETE_MAX_MM: f64 = 5.0;

fn check_pose(r: &Rotation3<f64>, t: &Vector3<f64>) -> Result<(), GeomError> {
    if r.matrix().iter().chain(t.iter()).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(GeomError::NonFinite)
    }
}

fn check_pts(pts: &[Point3<f64>]) -> Result<(), GeomError> {
    if pts.is_empty() {
        return Err(GeomError::TooFewPoints { needed: 1, got: 0 });
    }
    if pts.iter().all(|p| p.coords.iter().all(|v| v.is_finite())) {
        Ok(())
    } else {
        Err(GeomError::NonFinite)
    }
}

/// Checks both poses and the vertices: all finite, at least one vertex.
fn check_inputs(
    r_est: &Rotation3<f64>,
    t_est: &Vector3<f64>,
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    pts: &[Point3<f64>],
) -> Result<(), GeomError> {
    check_pose(r_est, t_est)?;
    check_pose(r_gt, t_gt)?;
    check_pts(pts)
}

#[inline]
fn transform(r: &Rotation3<f64>, t: &Vector3<f64>, p: &Point3<f64>) -> Point3<f64> {
    r * p + t
}

/// Projects a camera-frame point, rejecting `z ≤ 0`.
#[inline]
fn project_checked(k: &Intrinsics, p_cam: &Point3<f64>) -> Result<Point2<f64>, GeomError> {
    if p_cam.z <= 0.0 {
        return Err(GeomError::BehindCamera);
    }
    Ok(k.project_unchecked(p_cam))
}

/// A result that must be finite (a sum can overflow to infinity).
fn finite(e: f64) -> Result<f64, GeomError> {
    if e.is_finite() {
        Ok(e)
    } else {
        Err(GeomError::NonFinite)
    }
}

/// Average Distance of Model Points (ADD) for objects with no
/// indistinguishable views — Hinterstoisser et al. (ACCV 2012).
///
/// `mean_i ‖(R_est p_i + t_est) − (R_gt p_i + t_gt)‖` \[mm\].
///
/// - `r_est`, `t_est`: estimated rotation and translation \[mm\].
/// - `r_gt`, `t_gt`: ground-truth rotation and translation \[mm\].
/// - `pts`: n ≥ 1 model vertices, object frame \[mm\].
///
/// Errors: [`GeomError::TooFewPoints`] for no vertex,
/// [`GeomError::NonFinite`] for a non-finite input.
///
/// # Example
/// ```
/// # use bb8_core::metrics::add;
/// # use nalgebra::{Point3, Rotation3, Vector3};
/// let pts = [Point3::new(10.0, 0.0, 0.0), Point3::new(0.0, 20.0, 0.0)];
/// let r = Rotation3::identity();
/// let e = add(&r, &Vector3::new(3.0, 4.0, 500.0), &r, &Vector3::new(0.0, 0.0, 500.0), &pts)
///     .unwrap();
/// approx::assert_relative_eq!(e, 5.0);
/// ```
pub fn add(
    r_est: &Rotation3<f64>,
    t_est: &Vector3<f64>,
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    pts: &[Point3<f64>],
) -> Result<f64, GeomError> {
    check_inputs(r_est, t_est, r_gt, t_gt, pts)?;
    let sum: f64 = pts
        .iter()
        .map(|p| (transform(r_est, t_est, p) - transform(r_gt, t_gt, p)).norm())
        .sum();
    finite(sum / pts.len() as f64)
}

/// Mean over the ground-truth-posed vertices of the distance to the nearest
/// estimate-posed vertex; `est(j)` gives the j-th estimate-posed vertex.
fn mean_nearest_distance(
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    pts: &[Point3<f64>],
    est: impl Fn(usize) -> Point3<f64>,
) -> Result<f64, GeomError> {
    let mut sum = 0.0;
    for p in pts {
        let g = transform(r_gt, t_gt, p);
        let mut best_sq = f64::INFINITY;
        for j in 0..pts.len() {
            let d_sq = (est(j) - g).norm_squared();
            if d_sq < best_sq {
                best_sq = d_sq;
            }
        }
        sum += math::sqrt(best_sq);
    }
    finite(sum / pts.len() as f64)
}

/// Average Distance of Model Points for objects with indistinguishable views
/// (ADI, also ADD-S) — Hinterstoisser et al. (ACCV 2012).
///
/// `mean_i min_j ‖(R_gt p_i + t_gt) − (R_est p_j + t_est)‖` \[mm\]: from each
/// ground-truth-posed vertex to the nearest estimate-posed vertex, as the
/// toolkit's k-d-tree query, here by O(n²) brute force.
///
/// Arguments and errors as [`add`].
///
/// # Example
/// ```
/// # use bb8_core::metrics::{add, adi};
/// # use nalgebra::{Point3, Rotation3, Vector3};
/// // A pose that swaps the two vertices of a symmetric pair: ADD-S is 0.
/// let pts = [Point3::new(10.0, 0.0, 0.0), Point3::new(-10.0, 0.0, 0.0)];
/// let flip = Rotation3::from_axis_angle(&Vector3::z_axis(), core::f64::consts::PI);
/// let t = Vector3::new(0.0, 0.0, 500.0);
/// let id = Rotation3::identity();
/// assert!(adi(&flip, &t, &id, &t, &pts).unwrap() < 1e-12);
/// approx::assert_relative_eq!(add(&flip, &t, &id, &t, &pts).unwrap(), 20.0, epsilon = 1e-12);
/// ```
pub fn adi(
    r_est: &Rotation3<f64>,
    t_est: &Vector3<f64>,
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    pts: &[Point3<f64>],
) -> Result<f64, GeomError> {
    check_inputs(r_est, t_est, r_gt, t_gt, pts)?;
    mean_nearest_distance(r_gt, t_gt, pts, |j| transform(r_est, t_est, &pts[j]))
}

/// [`adi`] with the estimate-posed vertices precomputed into the first
/// `pts.len()` entries of `pts_est_scratch` (overwritten), which halves the
/// arithmetic of the O(n²) search. Same result as [`adi`].
///
/// Errors: as [`adi`], and [`GeomError::BufferTooSmall`] when the scratch is
/// shorter than `pts`.
pub fn adi_with_scratch(
    r_est: &Rotation3<f64>,
    t_est: &Vector3<f64>,
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    pts: &[Point3<f64>],
    pts_est_scratch: &mut [Point3<f64>],
) -> Result<f64, GeomError> {
    check_inputs(r_est, t_est, r_gt, t_gt, pts)?;
    if pts_est_scratch.len() < pts.len() {
        return Err(GeomError::BufferTooSmall {
            needed: pts.len(),
            got: pts_est_scratch.len(),
        });
    }
    let est = &mut pts_est_scratch[..pts.len()];
    for (e, p) in est.iter_mut().zip(pts) {
        *e = transform(r_est, t_est, p);
    }
    let est: &[Point3<f64>] = est;
    mean_nearest_distance(r_gt, t_gt, pts, |j| est[j])
}

/// Average distance of the projections of the model vertices \[px\] — the
/// "2D projection" error of Brachmann et al. (CVPR 2016).
///
/// `mean_i ‖π(K, R_est p_i + t_est) − π(K, R_gt p_i + t_gt)‖` \[px\], no
/// symmetry handling.
///
/// - `k`: pinhole intrinsics of the image \[px\].
/// - other arguments as [`add`].
///
/// Errors: as [`add`], and [`GeomError::BehindCamera`] when a posed vertex
/// has `z ≤ 0`.
///
/// # Example
/// ```
/// # use bb8_core::{metrics::proj, Intrinsics};
/// # use nalgebra::{Point3, Rotation3, Vector3};
/// let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0).unwrap();
/// let pts = [Point3::new(0.0, 0.0, 0.0), Point3::new(10.0, 10.0, 0.0)];
/// let r = Rotation3::identity();
/// // A 2 mm shift along x at 1 m is 500 · 2 / 1000 = 1 px.
/// let e = proj(&r, &Vector3::new(2.0, 0.0, 1000.0), &r, &Vector3::new(0.0, 0.0, 1000.0), &k, &pts)
///     .unwrap();
/// approx::assert_relative_eq!(e, 1.0, epsilon = 1e-12);
/// ```
pub fn proj(
    r_est: &Rotation3<f64>,
    t_est: &Vector3<f64>,
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    k: &Intrinsics,
    pts: &[Point3<f64>],
) -> Result<f64, GeomError> {
    check_inputs(r_est, t_est, r_gt, t_gt, pts)?;
    k.validate()?;
    let mut sum = 0.0;
    for p in pts {
        let e = project_checked(k, &transform(r_est, t_est, p))?;
        let g = project_checked(k, &transform(r_gt, t_gt, p))?;
        sum += (e - g).norm();
    }
    finite(sum / pts.len() as f64)
}

/// Rotational error \[deg\] in the toolkit's form:
/// `acos(clamp((trace(R_est · R_gt⁻¹) − 1) / 2, −1, 1)) · 180 / π`, with the
/// general matrix inverse of `R_gt` (as `np.linalg.inv`), not its transpose.
///
/// Hodaň et al., "On Evaluation of 6D Object Pose Estimation" (ECCVW 2016).
///
/// Errors: [`GeomError::NonFinite`] for a non-finite matrix,
/// [`GeomError::Degenerate`] when `R_gt` is singular.
///
/// # Example
/// ```
/// # use bb8_core::metrics::re;
/// # use nalgebra::{Rotation3, Vector3};
/// let a = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.1);
/// let b = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.4);
/// approx::assert_relative_eq!(re(&a, &b).unwrap(), 0.3f64.to_degrees(), epsilon = 1e-9);
/// ```
pub fn re(r_est: &Rotation3<f64>, r_gt: &Rotation3<f64>) -> Result<f64, GeomError> {
    if !r_est
        .matrix()
        .iter()
        .chain(r_gt.matrix().iter())
        .all(|v| v.is_finite())
    {
        return Err(GeomError::NonFinite);
    }
    let r_gt_inv = r_gt.matrix().try_inverse().ok_or(GeomError::Degenerate)?;
    let error_cos = 0.5 * ((r_est.matrix() * r_gt_inv).trace() - 1.0);
    // `math::acos_clamped` clamps to [-1, 1] first, as the toolkit does.
    let error_rad = math::acos_clamped(error_cos);
    Ok(180.0 * error_rad / PI)
}

/// Translational error `‖t_gt − t_est‖` \[mm\] — Hodaň et al. (ECCVW 2016).
///
/// Errors: [`GeomError::NonFinite`] for a non-finite input.
pub fn te(t_est: &Vector3<f64>, t_gt: &Vector3<f64>) -> Result<f64, GeomError> {
    if !t_est.iter().chain(t_gt.iter()).all(|v| v.is_finite()) {
        return Err(GeomError::NonFinite);
    }
    finite((t_gt - t_est).norm())
}

/// The "n cm, m°" criterion (Shotton et al., CVPR 2013; 5cm5° with
/// [`CM_DEG_MAX_DEG`] and [`CM_DEG_MAX_MM`]): whether `re < max_deg` **and**
/// `te < max_mm`, both strictly, as the toolkit's `rete` matching.
///
/// Errors: as [`re`] and [`te`].
pub fn cm_deg(
    r_est: &Rotation3<f64>,
    t_est: &Vector3<f64>,
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    max_deg: f64,
    max_mm: f64,
) -> Result<bool, GeomError> {
    Ok(re(r_est, r_gt)? < max_deg && te(t_est, t_gt)? < max_mm)
}

/// The ground-truth pose composed with a symmetry `S` of the object (object
/// frame to object frame): `R_gt R_S`, `R_gt t_S + t_gt`.
#[inline]
fn gt_sym(r_gt: &Rotation3<f64>, t_gt: &Vector3<f64>, sym: &ObjToCam) -> ObjToCam {
    ObjToCam::new(r_gt * sym.cam_r_obj, r_gt * sym.cam_t_obj + t_gt)
}

fn check_syms(syms: &[ObjToCam]) -> Result<(), GeomError> {
    if syms.is_empty() {
        return Err(GeomError::BadSymmetry);
    }
    if syms.iter().all(ObjToCam::is_finite) {
        Ok(())
    } else {
        Err(GeomError::NonFinite)
    }
}

/// Maximum Symmetry-Aware Surface Distance (MSSD) \[mm\] — BOP Challenge 2019
/// (Hodaň et al., "BOP: Benchmark for 6D Object Pose Estimation", ECCV 2018,
/// and bop.felk.cvut.cz/challenges/bop-challenge-2019).
///
/// `min_S max_i ‖(R_est p_i + t_est) − (R_gt R_S p_i + R_gt t_S + t_gt)‖`.
///
/// - `syms`: the object's symmetry transforms, each an [`ObjToCam`] that maps
///   the object frame onto itself (`R_S`, `t_S` \[mm\]); the set must contain
///   the identity, as the toolkit's `get_symmetry_transformations` does.
/// - other arguments as [`add`].
///
/// Errors: as [`add`], and [`GeomError::BadSymmetry`] for an empty `syms`.
///
/// # Example
/// ```
/// # use bb8_core::{metrics::mssd, ObjToCam};
/// # use nalgebra::{Point3, Rotation3, Vector3};
/// let pts = [Point3::new(30.0, 0.0, 0.0), Point3::new(-30.0, 0.0, 0.0)];
/// let t = Vector3::new(0.0, 0.0, 800.0);
/// let half_turn = Rotation3::from_axis_angle(&Vector3::z_axis(), core::f64::consts::PI);
/// let id = Rotation3::identity();
/// let no_sym = [ObjToCam::identity()];
/// approx::assert_relative_eq!(mssd(&half_turn, &t, &id, &t, &pts, &no_sym).unwrap(), 60.0, epsilon = 1e-9);
/// let with_sym = [ObjToCam::identity(), ObjToCam::new(half_turn, Vector3::zeros())];
/// assert!(mssd(&half_turn, &t, &id, &t, &pts, &with_sym).unwrap() < 1e-9);
/// ```
pub fn mssd(
    r_est: &Rotation3<f64>,
    t_est: &Vector3<f64>,
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    pts: &[Point3<f64>],
    syms: &[ObjToCam],
) -> Result<f64, GeomError> {
    check_inputs(r_est, t_est, r_gt, t_gt, pts)?;
    check_syms(syms)?;
    let mut best_sq = f64::INFINITY;
    for sym in syms {
        let g = gt_sym(r_gt, t_gt, sym);
        let mut max_sq: f64 = 0.0;
        for p in pts {
            let d_sq = (transform(r_est, t_est, p) - g.transform_point(p)).norm_squared();
            max_sq = max_sq.max(d_sq);
            // This symmetry can no longer beat the best one: the min over
            // symmetries is unchanged by stopping here.
            if max_sq >= best_sq {
                break;
            }
        }
        best_sq = best_sq.min(max_sq);
    }
    finite(math::sqrt(best_sq))
}

/// Maximum Symmetry-Aware Projection Distance (MSPD) \[px\] — BOP Challenge
/// 2019 (Hodaň et al., ECCV 2018 and bop.felk.cvut.cz/challenges/bop-challenge-2019).
///
/// `min_S max_i ‖π(K, R_est p_i + t_est) − π(K, R_gt R_S p_i + R_gt t_S + t_gt)‖`.
/// The BOP scorer then multiplies it by
/// [`MSPD_REFERENCE_WIDTH_PX`]` / image width`; this function does not.
///
/// Arguments as [`mssd`], with `k` the image's intrinsics \[px\].
///
/// Errors: as [`mssd`], and [`GeomError::BehindCamera`] when a posed vertex
/// has `z ≤ 0`.
pub fn mspd(
    r_est: &Rotation3<f64>,
    t_est: &Vector3<f64>,
    r_gt: &Rotation3<f64>,
    t_gt: &Vector3<f64>,
    k: &Intrinsics,
    pts: &[Point3<f64>],
    syms: &[ObjToCam],
) -> Result<f64, GeomError> {
    check_inputs(r_est, t_est, r_gt, t_gt, pts)?;
    check_syms(syms)?;
    k.validate()?;
    let mut best_sq = f64::INFINITY;
    for sym in syms {
        let g = gt_sym(r_gt, t_gt, sym);
        let mut max_sq: f64 = 0.0;
        for p in pts {
            let e = project_checked(k, &transform(r_est, t_est, p))?;
            let q = project_checked(k, &g.transform_point(p))?;
            max_sq = max_sq.max((e - q).norm_squared());
            if max_sq >= best_sq {
                break;
            }
        }
        best_sq = best_sq.min(max_sq);
    }
    finite(math::sqrt(best_sq))
}

/// Whether the bounding spheres of the object (diameter `diameter_mm`) in the
/// two poses overlap: `‖t_est − t_gt‖ < diameter` (`eval_calc_errors.py`,
/// `spheres_overlap`).
///
/// Errors: [`GeomError::NonFinite`] for a non-finite input,
/// [`GeomError::OutOfRange`] for a diameter ≤ 0.
pub fn spheres_overlap(
    t_est: &Vector3<f64>,
    t_gt: &Vector3<f64>,
    diameter_mm: f64,
) -> Result<bool, GeomError> {
    if !diameter_mm.is_finite() {
        return Err(GeomError::NonFinite);
    }
    if diameter_mm <= 0.0 {
        return Err(GeomError::OutOfRange);
    }
    Ok((t_est - t_gt).norm() < diameter_mm)
}

/// The toolkit's bounding-sphere shortcut: `f64::INFINITY` when the spheres do
/// not overlap ([`spheres_overlap`] is false), otherwise `error()`.
///
/// `eval_calc_errors.py` applies it to the error types `ad`, `add`, `adi` and
/// `mssd` only; use it around [`add`], [`adi`] and [`mssd`] to reproduce BOP.
///
/// # Example
/// ```
/// # use bb8_core::metrics::{add, sphere_gated};
/// # use nalgebra::{Point3, Rotation3, Vector3};
/// let pts = [Point3::new(0.0, 0.0, 0.0)];
/// let r = Rotation3::identity();
/// let (t_est, t_gt) = (Vector3::new(150.0, 0.0, 900.0), Vector3::new(0.0, 0.0, 900.0));
/// let e = sphere_gated(&t_est, &t_gt, 100.0, || add(&r, &t_est, &r, &t_gt, &pts)).unwrap();
/// assert_eq!(e, f64::INFINITY);
/// ```
pub fn sphere_gated(
    t_est: &Vector3<f64>,
    t_gt: &Vector3<f64>,
    diameter_mm: f64,
    error: impl FnOnce() -> Result<f64, GeomError>,
) -> Result<f64, GeomError> {
    if spheres_overlap(t_est, t_gt, diameter_mm)? {
        error()
    } else {
        Ok(f64::INFINITY)
    }
}

/// Recall `tp_count / targets_count`, and 0 when there is no target
/// (`score.py`, `calc_recall`).
pub fn recall(tp_count: usize, targets_count: usize) -> f64 {
    if targets_count == 0 {
        0.0
    } else {
        tp_count as f64 / targets_count as f64
    }
}

/// Recalls at several thresholds: `out[k]` is the fraction of the
/// `targets_count` targets whose error in `errors` is strictly below
/// `thresholds[k]`. `errors` holds one error per target that has a matched
/// estimate (a target without one is simply absent, or `f64::INFINITY`), so
/// `errors.len() ≤ targets_count`.
///
/// This is BOP's recall when each target has at most one candidate estimate;
/// the greedy many-to-many matching lives in the scorer.
///
/// Errors: [`GeomError::LengthMismatch`] when `out` and `thresholds` differ in
/// length, [`GeomError::OutOfRange`] when `errors` has more entries than
/// targets, [`GeomError::NonFinite`] for a NaN error or a non-finite threshold.
pub fn recalls_at_thresholds(
    errors: &[f64],
    targets_count: usize,
    thresholds: &[f64],
    out: &mut [f64],
) -> Result<(), GeomError> {
    if out.len() != thresholds.len() {
        return Err(GeomError::LengthMismatch {
            obj: thresholds.len(),
            img: out.len(),
        });
    }
    if errors.len() > targets_count {
        return Err(GeomError::OutOfRange);
    }
    if errors.iter().any(|e| e.is_nan()) || thresholds.iter().any(|t| !t.is_finite()) {
        return Err(GeomError::NonFinite);
    }
    for (o, th) in out.iter_mut().zip(thresholds) {
        let tp = errors.iter().filter(|&&e| e < *th).count();
        *o = recall(tp, targets_count);
    }
    Ok(())
}

/// Average recall: the mean of the recalls at the thresholds (BOP19's AR_MSSD
/// and AR_MSPD, `eval_bop19_pose.py`).
///
/// Errors: [`GeomError::OutOfRange`] for no recall or one outside [0, 1],
/// [`GeomError::NonFinite`] for a NaN.
pub fn average_recall(recalls: &[f64]) -> Result<f64, GeomError> {
    if recalls.is_empty() {
        return Err(GeomError::OutOfRange);
    }
    if recalls.iter().any(|r| r.is_nan()) {
        return Err(GeomError::NonFinite);
    }
    if recalls.iter().any(|r| !(0.0..=1.0).contains(r)) {
        return Err(GeomError::OutOfRange);
    }
    Ok(recalls.iter().sum::<f64>() / recalls.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const TOL: f64 = 1e-9;

    /// A small asymmetric cloud (object frame, mm).
    const PTS: [[f64; 3]; 6] = [
        [10.0, 0.0, 0.0],
        [0.0, 25.0, 0.0],
        [0.0, 0.0, 40.0],
        [-15.0, 5.0, 3.0],
        [7.0, -12.0, -20.0],
        [-3.0, -8.0, 11.0],
    ];

    fn pts() -> [Point3<f64>; 6] {
        PTS.map(Point3::from)
    }

    fn pose() -> (Rotation3<f64>, Vector3<f64>) {
        (
            Rotation3::from_euler_angles(0.4, -0.7, 1.9),
            Vector3::new(30.0, -20.0, 750.0),
        )
    }

    fn k() -> Intrinsics {
        Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap()
    }

    #[test]
    fn identical_poses_give_zero() {
        let (r, t) = pose();
        let p = pts();
        let id = [ObjToCam::identity()];
        assert_eq!(add(&r, &t, &r, &t, &p).unwrap(), 0.0);
        assert_eq!(adi(&r, &t, &r, &t, &p).unwrap(), 0.0);
        assert_eq!(proj(&r, &t, &r, &t, &k(), &p).unwrap(), 0.0);
        assert_eq!(mssd(&r, &t, &r, &t, &p, &id).unwrap(), 0.0);
        assert_eq!(mspd(&r, &t, &r, &t, &k(), &p, &id).unwrap(), 0.0);
        assert_eq!(te(&t, &t).unwrap(), 0.0);
        // acos form: trace(R R⁻¹) rounds to 3 up to a few ulps → tiny angle.
        assert!(re(&r, &r).unwrap() < 1e-5);
        assert!(cm_deg(&r, &t, &r, &t, CM_DEG_MAX_DEG, CM_DEG_MAX_MM).unwrap());
    }

    #[test]
    fn pure_translation_gives_its_length() {
        let (r, t) = pose();
        let d = Vector3::new(3.0, -4.0, 12.0); // |d| = 13
        let p = pts();
        let id = [ObjToCam::identity()];
        assert_relative_eq!(add(&r, &(t + d), &r, &t, &p).unwrap(), 13.0, epsilon = TOL);
        assert_relative_eq!(
            mssd(&r, &(t + d), &r, &t, &p, &id).unwrap(),
            13.0,
            epsilon = TOL
        );
        assert_relative_eq!(te(&(t + d), &t).unwrap(), 13.0, epsilon = TOL);
        // ADD-S ≤ ADD always.
        assert!(adi(&r, &(t + d), &r, &t, &p).unwrap() <= 13.0 + TOL);
    }

    #[test]
    fn rotation_about_origin_hand_computed() {
        // 90° about z moves (x, y, z) to (−y, x, z): vertex distance √2·‖(x, y)‖.
        let p = pts();
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), core::f64::consts::FRAC_PI_2);
        let id = Rotation3::identity();
        let t = Vector3::new(0.0, 0.0, 600.0);
        let expected_add: f64 = PTS
            .iter()
            .map(|q| core::f64::consts::SQRT_2 * (q[0] * q[0] + q[1] * q[1]).sqrt())
            .sum::<f64>()
            / 6.0;
        let expected_max = PTS
            .iter()
            .map(|q| core::f64::consts::SQRT_2 * (q[0] * q[0] + q[1] * q[1]).sqrt())
            .fold(0.0, f64::max);
        assert_relative_eq!(
            add(&rz, &t, &id, &t, &p).unwrap(),
            expected_add,
            epsilon = TOL
        );
        assert_relative_eq!(
            mssd(&rz, &t, &id, &t, &p, &[ObjToCam::identity()]).unwrap(),
            expected_max,
            epsilon = TOL
        );
        assert_relative_eq!(re(&rz, &id).unwrap(), 90.0, epsilon = TOL);
    }

    #[test]
    fn adi_brute_force_hand_computed() {
        // Two vertices on x; the estimate shifts both by +4 mm along x.
        // GT (−10, 10) → est (−6, 14): nearest distances 4 and 4.
        let p = [Point3::new(-10.0, 0.0, 0.0), Point3::new(10.0, 0.0, 0.0)];
        let r = Rotation3::identity();
        let t = Vector3::new(0.0, 0.0, 500.0);
        let e = adi(&r, &(t + Vector3::new(4.0, 0.0, 0.0)), &r, &t, &p).unwrap();
        assert_relative_eq!(e, 4.0, epsilon = TOL);
        // Shift by 16: est at (6, 26); GT −10 → 6 is 16, GT 10 → 6 is 4: mean 10.
        let e = adi(&r, &(t + Vector3::new(16.0, 0.0, 0.0)), &r, &t, &p).unwrap();
        assert_relative_eq!(e, 10.0, epsilon = TOL);
    }

    #[test]
    fn adi_scratch_matches_adi_and_checks_buffer() {
        let (r, t) = pose();
        let r2 = Rotation3::from_euler_angles(0.5, -0.6, 1.7);
        let t2 = t + Vector3::new(5.0, 2.0, -9.0);
        let p = pts();
        let mut scratch = [Point3::origin(); 8];
        let a = adi(&r2, &t2, &r, &t, &p).unwrap();
        let b = adi_with_scratch(&r2, &t2, &r, &t, &p, &mut scratch).unwrap();
        assert_eq!(a, b);
        let mut small = [Point3::origin(); 3];
        assert_eq!(
            adi_with_scratch(&r2, &t2, &r, &t, &p, &mut small),
            Err(GeomError::BufferTooSmall { needed: 6, got: 3 })
        );
    }

    #[test]
    fn symmetric_object_flipped_pose_has_zero_mssd_with_its_symmetry() {
        // A box-like cloud symmetric under a half turn about y.
        let base = [
            [20.0, 5.0, 8.0],
            [-20.0, 5.0, -8.0],
            [7.0, -9.0, 30.0],
            [-7.0, -9.0, -30.0],
        ];
        let p = base.map(Point3::from);
        let half_y = Rotation3::from_axis_angle(&Vector3::y_axis(), core::f64::consts::PI);
        let sym = [
            ObjToCam::identity(),
            ObjToCam::new(half_y, Vector3::zeros()),
        ];
        let (r, t) = pose();
        let r_flipped = r * half_y;
        let k = k();
        assert!(mssd(&r_flipped, &t, &r, &t, &p, &sym).unwrap() < 1e-9);
        assert!(mspd(&r_flipped, &t, &r, &t, &k, &p, &sym).unwrap() < 1e-9);
        assert!(adi(&r_flipped, &t, &r, &t, &p).unwrap() < 1e-9);
        // Without the symmetry the flip is a large error.
        let only_id = [ObjToCam::identity()];
        assert!(mssd(&r_flipped, &t, &r, &t, &p, &only_id).unwrap() > 10.0);
        assert!(mspd(&r_flipped, &t, &r, &t, &k, &p, &only_id).unwrap() > 5.0);
        assert!(add(&r_flipped, &t, &r, &t, &p).unwrap() > 10.0);
        assert_relative_eq!(re(&r_flipped, &r).unwrap(), 180.0, epsilon = 1e-6);
    }

    #[test]
    fn symmetry_with_offset_translation() {
        // Symmetry about an axis through (0, 0, 10): R = half turn about x,
        // t_S = −R·o + o = (0, 0, 20). The cloud is symmetric under it.
        let half_x = Rotation3::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI);
        let o = Vector3::new(0.0, 0.0, 10.0);
        let t_s = -(half_x * o) + o;
        let sym = ObjToCam::new(half_x, t_s);
        let a = Point3::new(4.0, 6.0, 13.0);
        let p = [a, sym.transform_point(&a)];
        let (r, t) = pose();
        // The estimate is the GT composed with the symmetry.
        let est = ObjToCam::new(r, t).compose(&sym);
        let syms = [ObjToCam::identity(), sym];
        let e = mssd(&est.cam_r_obj, &est.cam_t_obj, &r, &t, &p, &syms).unwrap();
        assert!(e < 1e-9, "{e}");
    }

    #[test]
    fn proj_and_mspd_hand_computed() {
        // Pure shift along x by 2 mm at depth 1000 mm: every vertex moves
        // fx·2/z_i px, z_i = 1000 + p_z.
        let k = k();
        let p = pts();
        let r = Rotation3::identity();
        let t = Vector3::new(0.0, 0.0, 1000.0);
        let te_ = t + Vector3::new(2.0, 0.0, 0.0);
        let shifts: [f64; 6] = PTS.map(|q| k.fx * 2.0 / (1000.0 + q[2]));
        let mean = shifts.iter().sum::<f64>() / 6.0;
        let max = shifts.iter().copied().fold(0.0, f64::max);
        assert_relative_eq!(
            proj(&r, &te_, &r, &t, &k, &p).unwrap(),
            mean,
            epsilon = 1e-9
        );
        assert_relative_eq!(
            mspd(&r, &te_, &r, &t, &k, &p, &[ObjToCam::identity()]).unwrap(),
            max,
            epsilon = 1e-9
        );
    }

    #[test]
    fn behind_camera_is_an_error() {
        let k = k();
        let p = pts();
        let r = Rotation3::identity();
        let t = Vector3::new(0.0, 0.0, 1000.0);
        let behind = Vector3::new(0.0, 0.0, -500.0);
        assert_eq!(
            proj(&r, &behind, &r, &t, &k, &p),
            Err(GeomError::BehindCamera)
        );
        assert_eq!(
            mspd(&r, &t, &r, &behind, &k, &p, &[ObjToCam::identity()]),
            Err(GeomError::BehindCamera)
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let (r, t) = pose();
        let p = pts();
        let nan_t = Vector3::new(f64::NAN, 0.0, 1.0);
        assert_eq!(add(&r, &nan_t, &r, &t, &p), Err(GeomError::NonFinite));
        assert_eq!(
            adi(&r, &t, &r, &t, &[]),
            Err(GeomError::TooFewPoints { needed: 1, got: 0 })
        );
        let bad_pts = [Point3::new(0.0, f64::INFINITY, 0.0)];
        assert_eq!(add(&r, &t, &r, &t, &bad_pts), Err(GeomError::NonFinite));
        assert_eq!(mssd(&r, &t, &r, &t, &p, &[]), Err(GeomError::BadSymmetry));
        let singular = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::zeros());
        assert_eq!(re(&r, &singular), Err(GeomError::Degenerate));
        assert_eq!(te(&nan_t, &t), Err(GeomError::NonFinite));
        assert_eq!(spheres_overlap(&t, &t, 0.0), Err(GeomError::OutOfRange));
        assert_eq!(spheres_overlap(&t, &t, f64::NAN), Err(GeomError::NonFinite));
    }

    #[test]
    fn re_uses_clamp_then_acos_and_handles_pi() {
        let id = Rotation3::identity();
        let half = Rotation3::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI);
        assert_relative_eq!(re(&half, &id).unwrap(), 180.0, epsilon = 1e-6);
        // Agrees with the robust quaternion form away from 0 and π.
        for angle in [0.01, 0.5, 1.5, 2.9] {
            let a = Rotation3::from_axis_angle(&Vector3::y_axis(), angle);
            let (r, _) = pose();
            let b = a * r;
            assert_relative_eq!(
                re(&b, &r).unwrap(),
                crate::rotation_error_deg(&b, &r),
                epsilon = 1e-7
            );
        }
    }

    #[test]
    fn cm_deg_needs_both_thresholds_strictly() {
        let (r, t) = pose();
        let r4 = Rotation3::from_axis_angle(&Vector3::z_axis(), 4.0f64.to_radians()) * r;
        let r6 = Rotation3::from_axis_angle(&Vector3::z_axis(), 6.0f64.to_radians()) * r;
        let t49 = t + Vector3::new(49.0, 0.0, 0.0);
        let t51 = t + Vector3::new(0.0, 51.0, 0.0);
        let t50 = t + Vector3::new(0.0, 0.0, 50.0);
        let cmd = |re_: &Rotation3<f64>, te_: &Vector3<f64>| {
            cm_deg(re_, te_, &r, &t, CM_DEG_MAX_DEG, CM_DEG_MAX_MM).unwrap()
        };
        assert!(cmd(&r4, &t49));
        assert!(!cmd(&r6, &t49));
        assert!(!cmd(&r4, &t51));
        assert!(!cmd(&r4, &t50), "50 mm is not strictly below 50 mm");
    }

    #[test]
    fn sphere_gate_is_strict_at_the_diameter() {
        let r = Rotation3::identity();
        let p = pts();
        let t = Vector3::new(0.0, 0.0, 900.0);
        let at = t + Vector3::new(100.0, 0.0, 0.0);
        let inside = t + Vector3::new(99.0, 0.0, 0.0);
        let gated = |te_: &Vector3<f64>| sphere_gated(te_, &t, 100.0, || add(&r, te_, &r, &t, &p));
        assert_eq!(gated(&at).unwrap(), f64::INFINITY);
        assert_relative_eq!(gated(&inside).unwrap(), 99.0, epsilon = TOL);
    }

    #[test]
    fn recall_helpers() {
        assert_eq!(recall(3, 4), 0.75);
        assert_eq!(recall(0, 0), 0.0);
        let errors = [0.04, 0.1, 0.3, f64::INFINITY];
        let mut out = [0.0; 3];
        recalls_at_thresholds(&errors, 5, &[0.05, 0.1, 0.5], &mut out).unwrap();
        // 0.1 is not strictly below 0.1.
        assert_eq!(out, [0.2, 0.2, 0.6]);
        assert_relative_eq!(average_recall(&out).unwrap(), 1.0 / 3.0, epsilon = 1e-15);
        assert_eq!(
            recalls_at_thresholds(&errors, 3, &[0.1], &mut [0.0]),
            Err(GeomError::OutOfRange)
        );
        assert_eq!(
            recalls_at_thresholds(&errors, 5, &[0.1], &mut [0.0; 2]),
            Err(GeomError::LengthMismatch { obj: 1, img: 2 })
        );
        assert_eq!(average_recall(&[]), Err(GeomError::OutOfRange));
        assert_eq!(average_recall(&[1.5]), Err(GeomError::OutOfRange));
    }

    #[test]
    fn threshold_tables_match_numpy_arange() {
        // np.arange(0.05, 0.51, 0.05)[i] == 0.05 + i * 0.05 in binary64.
        for (i, th) in MSSD_THRESHOLDS_DIAMETER_FRACTION.iter().enumerate() {
            assert_eq!(*th, 0.05 + i as f64 * 0.05, "index {i}");
        }
        for (i, th) in MSPD_THRESHOLDS_PX.iter().enumerate() {
            assert_eq!(*th, 5.0 * (i + 1) as f64);
        }
    }
}
