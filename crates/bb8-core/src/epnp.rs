//! EPnP: the pose of an object from n ≥ 4 correspondences between object
//! points \[mm\] and their pixels, in closed form, then refined on the
//! reprojection error. Allocation-free for any n.
//!
//! Paper: V. Lepetit, F. Moreno-Noguer, P. Fua, "EPnP: An Accurate O(n)
//! Solution to the PnP Problem", IJCV 81(2), 2009 (equation numbers below).
//! Reference implementation: the authors' code as shipped in OpenCV's
//! `calib3d/src/epnp.cpp`, whose split into small named steps this module
//! keeps (`choose_control_points`, `barycentric`, `accumulate_mtm`,
//! `l_matrix`, `rho`, `betas_*`, `gauss_newton`, `pose_from_betas`,
//! `reprojection_cost`).
//!
//! # Algorithm
//! 1. **Control points** (§3.1). `c₀` is the centroid of the object points;
//!    `c_j = c₀ + σ_j e_j` (j = 1, 2, 3) along the principal axes `e_j` of
//!    their covariance, `σ_j² = λ_j` its eigenvalues. When the points are
//!    coplanar (`λ₃ ≤` [`PLANAR_EIG_RATIO`]` · λ₁`) only `c₀, c₁, c₂` are used
//!    (§3.5, the planar case).
//! 2. **Barycentric coordinates** (eq. 1): `p_i = Σ_j α_ij c_j`, `Σ_j α_ij = 1`;
//!    in the PCA frame `α_ij = e_j·(p_i − c₀)/σ_j`, `α_i0 = 1 − Σ_{j≥1} α_ij`.
//! 3. **The linear system** (eq. 5–7). With normalised pixels
//!    `x_i = (u_i − c_x)/f_x`, `y_i = (v_i − c_y)/f_y` each point gives two rows
//!    `Σ_j α_ij (c_j^x − x_i c_j^z) = 0`, `Σ_j α_ij (c_j^y − y_i c_j^z) = 0` in the
//!    12 (planar: 9) camera-frame control point coordinates. `MᵀM` is summed
//!    directly from these two rows per point, so the 2n × 12 `M` is never built
//!    and the work is O(n) with no heap. Ordered by coordinate (all x, all y,
//!    all z), `MᵀM = [A 0 −Bx; 0 A −By; −Bx −By C]` with the 4 × 4 blocks
//!    `A = Σ α αᵀ`, `Bx = Σ x α αᵀ`, `By = Σ y α αᵀ`, `C = Σ (x² + y²) α αᵀ`,
//!    which is how it is stored.
//! 4. **Null space** (eq. 8): N = 4 (planar: 3) basis vectors `v_k` of the
//!    near-null space of `MᵀM`; the camera-frame control points are
//!    `c_j^c = Σ_k β_k v_k^[j]`. The paper takes the eigenvectors of the
//!    12 × 12 `MᵀM` for its smallest eigenvalues. Here the x and y unknowns are
//!    eliminated first (for depths z they are `A⁻¹ Bx z`, `A⁻¹ By z`), leaving
//!    the 4 × 4 Schur complement `S = C − Bx A⁻¹ Bx − By A⁻¹ By`, whose
//!    eigenvectors by increasing eigenvalue give `v_k = (A⁻¹ Bx z_k, A⁻¹ By z_k,
//!    z_k)`. At zero noise the true configuration lies in their span, as in the
//!    paper; the decomposition is 4 × 4 instead of 12 × 12, which was two
//!    thirds of the closed form's time (see `null_space`).
//! 5. **Distance constraints** (eq. 10–13): `‖c_a^c − c_b^c‖² = ‖c_a − c_b‖²` for
//!    every pair of control points is linear in the products `β_kl = β_k β_l`:
//!    `L β̄ = ρ` with `L` 6 × 10 (planar: 3 × 6) and `ρ` the squared distances.
//! 6. **β approximations** (§3.3): N = 1 in closed form
//!    (`β = Σ ‖v^[a]−v^[b]‖‖c_a−c_b‖ / Σ ‖v^[a]−v^[b]‖²`), N = 2 from the columns
//!    `β11 β12 β22`, N = 3 from `β11 β12 β22 β13 β23` (OpenCV's choice; planar:
//!    `β11 β12 β13`). Each is polished by at most [`EPNP_GAUSS_NEWTON_ITERS`]
//!    Gauss-Newton steps on all the betas (§3.4, eq. 15), as OpenCV does;
//!    hypotheses that converge to the same betas are scored once.
//! 7. **Pose from betas**: the sign of the betas is chosen so that the centroid
//!    lies in front of the camera, then `R, t` align the object control points
//!    with the camera ones (Procrustes). With PCA control points
//!    `Σ_i α_i α_iᵀ = n I` over j, k ≥ 1, so aligning the control points is
//!    exactly the point-set alignment, in O(1).
//! 8. **Selection**: the hypothesis with the least reprojection error (in
//!    pixels) whose points all lie in front of the camera is kept.
//! 9. **Refinement** (optional, on by default): Levenberg-Marquardt on the
//!    reprojection error `Σ_i ‖π(K, R p_i + t) − u_i‖²` from the best
//!    hypothesis (planar points: also from its mirror about the line of sight,
//!    the second pose of the planar ambiguity; n = 4: from every hypothesis),
//!    keeping the least-error result. 6 parameters,
//!    `R ← exp([ω]ₓ) R`, `t ← t + δt`, with `JᵀJ` (6 × 6) summed point by point,
//!    at most [`EPNP_LM_MAX_ITERS`] iterations, stopping when the step falls
//!    below [`EPNP_LM_STEP_TOL`] or the relative cost decrease below
//!    [`EPNP_LM_COST_TOL`].
//!
//! **n = 4, non-coplanar.** The 8 × 12 system has a kernel of dimension ≥ 4,
//! and the β linearisations above do not span the solution (OpenCV's EPnP,
//! which stops there, has a median rotation error of 5° at zero noise on the
//! project's `cloud4` problems). For this case the solver adds the up to 16
//! poses of Grunert's P3P (Haralick et al., IJCV 1994) on each of the four
//! point triples, and refines every hypothesis, keeping the one with the least
//! reprojection error over all four points. At zero noise the true pose is one
//! of them and reprojects exactly, so the result is exact.
//!
//! # Known limitations
//! Each is pinned by a regression test (`limitation_*` in this file, or the
//! named one).
//! - **Small objects at range** (weak perspective): a 40 mm box at 3 m seen
//!   with f ≈ 572 px spans about 8 px; with 1 px of noise the median rotation
//!   error is about 9°: the pixels carry little rotation information. The
//!   reprojection error stays at the noise level, so it does not flag it.
//! - **Fewer than four distinct points** are not detected: with a point given
//!   twice, four correspondences carry three points' information (P3P, up to
//!   four poses); the solver returns one pose that reprojects exactly, not
//!   necessarily the true one.
//! - **Planar two-fold ambiguity**: a small planar target far away has two
//!   poses, mirrored about the line of sight, with nearly equal reprojection
//!   errors. Both are refined and the better fit wins, which with noise is
//!   the mirrored one about half of the time (a 60 mm target at 2.5 m, 1 px).
//! - **Local minima at high noise**: for n > 4 only the best closed-form
//!   hypothesis is refined. At 5 px of noise on a box it can stop in a local
//!   minimum that reprojects worse than another pose: 2 of the 2900 reference
//!   problems of `testdata/pnp` (`LOCAL_MINIMA` in `tests/epnp_opencv.rs`).

// `!(x > y)` is written on purpose throughout: it also holds when x is NaN,
// so a NaN fails the check instead of passing it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod eigen;
mod p3p;

use core::array;

use nalgebra::{
    Cholesky, Matrix3, Matrix6, Point2, Point3, Rotation3, SMatrix, SVector, Vector3, Vector6,
};

use crate::{math, nearest_rotation, Corners2, Corners3, GeomError, Intrinsics, ObjToCam};
use eigen::symmetric_eigen;
use p3p::{p3p_grunert, P3P_MAX_SOLUTIONS};

/// The fewest correspondences EPnP accepts.
pub const EPNP_MIN_POINTS: usize = 4;

/// Gauss-Newton steps on the betas per hypothesis. OpenCV's epnp.cpp uses 5.
pub const EPNP_GAUSS_NEWTON_ITERS: u32 = 5;

/// The Gauss-Newton on the betas stops early once its step is at most this
/// fraction of the largest beta. With noise (linear convergence) the control
/// points are then known to about this fraction of their size, far below the
/// noise; at zero noise (quadratic convergence) to its square, which keeps
/// the closed form exact to 1e-10°.
const GN_STEP_REL_TOL: f64 = 1e-6;

/// The Newton polar iteration runs when `det H` exceeds this fraction of
/// `max|H|³` (H well away from singular); else the SVD does.
const POLAR_MIN_DET: f64 = 1e-9;

/// Newton polar iterations allowed; from a condition number of 1e9 the
/// scaled iteration needs about 9 (Higham 1986, table 3.1).
const POLAR_MAX_ITERS: u32 = 20;

/// The polar iteration stops when a step moves no entry by more than this:
/// convergence is quadratic, so the iterate is then a rotation to f64
/// resolution.
const POLAR_TOL: f64 = 1e-10;

/// Two hypotheses whose polished betas agree to this fraction (up to sign)
/// give the same pose, which is computed once.
const BETAS_SAME_REL: f64 = 1e-4;

/// Levenberg-Marquardt iteration cap of the pose refinement. From a closed-form
/// start on 8 box corners at 1 px noise it converges in 3–5; from the poor
/// starts of 5 px noise it has needed up to 33 on the reference problems
/// (`testdata/pnp`).
pub const EPNP_LM_MAX_ITERS: u32 = 50;

/// Refinement stops when an accepted step moves the rotation by at most this
/// \[rad\] and the translation by at most this fraction of `‖t‖`.
pub const EPNP_LM_STEP_TOL: f64 = 1e-10;

/// Refinement stops when a step lowers the cost, or the linear model
/// predicts it would, by at most this fraction of it.
pub const EPNP_LM_COST_TOL: f64 = 1e-10;

/// Points are treated as coplanar, and solved with 3 control points, when the
/// smallest eigenvalue of their covariance is at most this fraction of the
/// largest (a thickness of 1e-4 of the extent).
pub const PLANAR_EIG_RATIO: f64 = 1e-8;

/// Points are rejected as collinear when the middle eigenvalue of their
/// covariance is at most this fraction of the largest (a width of 1e-5 of the
/// extent).
pub const COLLINEAR_EIG_RATIO: f64 = 1e-10;

/// Points are rejected as coincident when their spread is at most this
/// fraction of their distance from the origin (f64 resolution, with margin).
const COINCIDENT_REL: f64 = 1e-12;

/// Initial Levenberg-Marquardt damping, relative to `diag(JᵀJ)`: small,
/// because the closed form starts close to the minimum.
const LM_LAMBDA_INIT: f64 = 1e-4;

/// Factor by which the damping shrinks after an accepted step and grows
/// after a rejected one (Marquardt 1963 uses 10).
const LM_LAMBDA_FACTOR: f64 = 10.0;

/// Refinement gives up when the damping exceeds this: no step lowers the cost.
const LM_LAMBDA_MAX: f64 = 1e12;

/// Control-point pairs of the distance constraints (§3.3): 4 points.
const PAIRS_4: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

/// Control-point pairs of the planar case: 3 points.
const PAIRS_3: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];

/// Up to 3 EPnP hypotheses, plus 4 triples × 4 P3P solutions when n = 4.
const MAX_CANDIDATES: usize = 3 + 4 * P3P_MAX_SOLUTIONS;

/// Settings of [`epnp`]. Build with [`EpnpConfig::default`] and the setters.
///
/// # Example
/// ```
/// # use bb8_core::epnp::EpnpConfig;
/// let cfg = EpnpConfig::default().refine(false).gauss_newton_iters(10);
/// assert!(!cfg.refine && cfg.gauss_newton_iters == 10);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct EpnpConfig {
    /// Refine the closed-form pose with Levenberg-Marquardt on the reprojection
    /// error (default: on).
    pub refine: bool,
    /// Gauss-Newton steps on the betas of each hypothesis
    /// (default [`EPNP_GAUSS_NEWTON_ITERS`]).
    pub gauss_newton_iters: u32,
    /// Iteration cap of the refinement (default [`EPNP_LM_MAX_ITERS`]).
    pub lm_max_iters: u32,
    /// Step tolerance of the refinement [rad, and fraction of ‖t‖]
    /// (default [`EPNP_LM_STEP_TOL`]).
    pub lm_step_tol: f64,
    /// Relative cost-decrease tolerance of the refinement
    /// (default [`EPNP_LM_COST_TOL`]).
    pub lm_cost_tol: f64,
}

impl Default for EpnpConfig {
    fn default() -> Self {
        Self {
            refine: true,
            gauss_newton_iters: EPNP_GAUSS_NEWTON_ITERS,
            lm_max_iters: EPNP_LM_MAX_ITERS,
            lm_step_tol: EPNP_LM_STEP_TOL,
            lm_cost_tol: EPNP_LM_COST_TOL,
        }
    }
}

impl EpnpConfig {
    /// Turns the Levenberg-Marquardt refinement on or off.
    #[must_use]
    pub fn refine(mut self, on: bool) -> Self {
        self.refine = on;
        self
    }

    /// Sets the Gauss-Newton steps on the betas.
    #[must_use]
    pub fn gauss_newton_iters(mut self, iters: u32) -> Self {
        self.gauss_newton_iters = iters;
        self
    }

    /// Sets the iteration cap of the refinement.
    #[must_use]
    pub fn lm_max_iters(mut self, iters: u32) -> Self {
        self.lm_max_iters = iters;
        self
    }

    /// Sets the step tolerance of the refinement (finite, ≥ 0).
    #[must_use]
    pub fn lm_step_tol(mut self, tol: f64) -> Self {
        self.lm_step_tol = tol;
        self
    }

    /// Sets the relative cost tolerance of the refinement (finite, ≥ 0).
    #[must_use]
    pub fn lm_cost_tol(mut self, tol: f64) -> Self {
        self.lm_cost_tol = tol;
        self
    }

    fn validate(&self) -> Result<(), GeomError> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if ok(self.lm_step_tol) && ok(self.lm_cost_tol) {
            Ok(())
        } else {
            Err(GeomError::OutOfRange)
        }
    }
}

/// What [`epnp`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct PnpSolution {
    /// The pose, object to camera.
    pub pose: ObjToCam,
    /// Root mean square of the per-point reprojection distance of `pose`
    /// \[px\]: `sqrt(Σ_i ‖π(pose · p_i) − u_i‖² / n)`.
    pub reprojection_rmse_px: f64,
    /// The same for the closed-form pose, before refinement \[px\].
    pub closed_form_rmse_px: f64,
    /// Whether the points were solved as coplanar (3 control points).
    pub planar: bool,
    /// Levenberg-Marquardt iterations spent on the returned pose (0 without
    /// refinement).
    pub lm_iterations: u32,
}

/// EPnP followed, by default, by Levenberg-Marquardt refinement: the pose
/// that maps `p_obj` \[mm\] onto the pixels `uv` \[px\] through `k`.
///
/// Allocation-free for any n ≥ 4; see the [module docs](self) for the steps.
///
/// Errors: [`GeomError::BadIntrinsics`]; [`GeomError::LengthMismatch`] when
/// the slices differ in length; [`GeomError::TooFewPoints`] below 4;
/// [`GeomError::NonFinite`] for a NaN or infinite input;
/// [`GeomError::OutOfRange`] for a negative or non-finite tolerance;
/// [`GeomError::Degenerate`] for coincident or collinear object points or a
/// failed decomposition; [`GeomError::BehindCamera`] when no hypothesis puts
/// every point in front of the camera. The returned pose is always finite.
///
/// # Example
/// ```
/// # use bb8_core::{epnp::{epnp, EpnpConfig}, project_into, rotation_error_deg, Intrinsics, ObjToCam};
/// # use nalgebra::{Point2, Point3, Rotation3, Vector3};
/// let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap();
/// let gt = ObjToCam::new(Rotation3::from_euler_angles(0.3, -1.1, 2.4), Vector3::new(12.0, -40.0, 900.0));
/// let p_obj = [
///     Point3::new(-40.0, -40.0, -40.0), Point3::new(40.0, -40.0, -40.0),
///     Point3::new(-40.0, 40.0, -40.0), Point3::new(-40.0, -40.0, 40.0),
///     Point3::new(30.0, 35.0, 40.0), Point3::new(10.0, -20.0, 5.0),
/// ];
/// let mut uv = [Point2::origin(); 6];
/// project_into(&p_obj, &gt, &k, &mut uv).unwrap();
/// let sol = epnp(&p_obj, &uv, &k, &EpnpConfig::default()).unwrap();
/// assert!(rotation_error_deg(&sol.pose.cam_r_obj, &gt.cam_r_obj) < 1e-8);
/// approx::assert_relative_eq!(sol.pose.cam_t_obj, gt.cam_t_obj, epsilon = 1e-6);
/// ```
pub fn epnp(
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
    cfg: &EpnpConfig,
) -> Result<PnpSolution, GeomError> {
    validate_input(p_obj, uv, k)?;
    cfg.validate()?;
    let frame = choose_control_points(p_obj)?;
    let mut cands = Candidates::new();
    if frame.planar {
        closed_form_planar(&frame, p_obj, uv, k, cfg, &mut cands)?;
    } else {
        closed_form_nonplanar(&frame, p_obj, uv, k, cfg, &mut cands)?;
        if p_obj.len() == EPNP_MIN_POINTS {
            p3p_candidates(p_obj, uv, k, &mut cands);
        }
    }
    let (best, closed_cost) = cands.best().ok_or(cands.failure())?;
    let n = p_obj.len() as f64;
    let mut sol = PnpSolution {
        pose: best,
        reprojection_rmse_px: math::sqrt(closed_cost / n),
        closed_form_rmse_px: math::sqrt(closed_cost / n),
        planar: frame.planar,
        lm_iterations: 0,
    };
    if cfg.refine {
        // What is refined: for n = 4 (non-planar) every hypothesis, since the
        // closed-form ranking is unreliable there; for planar points the best
        // one and its mirror about the line of sight (the two-fold planar
        // ambiguity); otherwise the best one.
        let pair;
        let starts: &[ObjToCam] = if !frame.planar && p_obj.len() == EPNP_MIN_POINTS {
            &cands.poses[..cands.n]
        } else if frame.planar {
            pair = [best, planar_flip(&best, &frame)];
            &pair
        } else {
            core::slice::from_ref(&best)
        };
        let mut best_cost = f64::INFINITY;
        for start in starts {
            let (pose, cost, iters) = refine_lm(p_obj, uv, k, start, cfg);
            if cost < best_cost {
                best_cost = cost;
                sol.pose = pose;
                sol.lm_iterations = iters;
            }
        }
        if best_cost.is_finite() {
            sol.reprojection_rmse_px = math::sqrt(best_cost / n);
        } else {
            // No start could be evaluated (cannot happen for `best`, kept safe).
            sol.pose = best;
        }
    }
    if !(sol.pose.is_finite() && sol.reprojection_rmse_px.is_finite()) {
        return Err(GeomError::Degenerate);
    }
    Ok(sol)
}

/// [`epnp`] on the 8 corners of a 3D box \[mm\] and their pixels \[px\], in the
/// corner order of [`crate::bbox`].
///
/// # Example
/// ```
/// # use bb8_core::{epnp::{epnp_corners, EpnpConfig}, project_corners, rotation_error_deg, Bbox3, Intrinsics, ObjToCam};
/// # use nalgebra::{Rotation3, Vector3};
/// let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap();
/// let bbox = Bbox3::from_extents([-37.9, -38.8, -45.9], [75.9, 77.6, 91.8]).unwrap();
/// let gt = ObjToCam::new(Rotation3::from_euler_angles(1.0, 0.2, -0.4), Vector3::new(-50.0, 20.0, 800.0));
/// let uv = project_corners(&bbox, &gt, &k).unwrap();
/// let sol = epnp_corners(&bbox.corners(), &uv, &k, &EpnpConfig::default()).unwrap();
/// assert!(rotation_error_deg(&sol.pose.cam_r_obj, &gt.cam_r_obj) < 1e-8);
/// assert!(sol.reprojection_rmse_px < 1e-9);
/// ```
pub fn epnp_corners(
    corners_obj: &Corners3,
    uv: &Corners2,
    k: &Intrinsics,
    cfg: &EpnpConfig,
) -> Result<PnpSolution, GeomError> {
    epnp(corners_obj, uv, k, cfg)
}

fn validate_input(
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
) -> Result<(), GeomError> {
    k.validate()?;
    if p_obj.len() != uv.len() {
        return Err(GeomError::LengthMismatch {
            obj: p_obj.len(),
            img: uv.len(),
        });
    }
    if p_obj.len() < EPNP_MIN_POINTS {
        return Err(GeomError::TooFewPoints {
            needed: EPNP_MIN_POINTS as u8,
            got: p_obj.len(),
        });
    }
    let finite3 = |p: &Point3<f64>| p.iter().all(|v| v.is_finite());
    let finite2 = |p: &Point2<f64>| p.iter().all(|v| v.is_finite());
    if !(p_obj.iter().all(finite3) && uv.iter().all(finite2)) {
        return Err(GeomError::NonFinite);
    }
    Ok(())
}

/// The control points in the object frame (step 1) and what the barycentric
/// coordinates need.
#[derive(Debug, Clone, Copy)]
struct ControlFrame {
    /// Coplanar points: 3 control points.
    planar: bool,
    /// Control points [mm]; `cw[0]` is the centroid. `cw[3]` is unused when
    /// planar.
    cw: [Point3<f64>; 4],
    /// Principal axes as columns, by decreasing variance.
    axes: Matrix3<f64>,
    /// `1 / σ_j` [1/mm] (0 for the unused axis of the planar case).
    inv_sigma: Vector3<f64>,
}

/// Step 1: centroid and principal axes; rejects coincident and collinear
/// points, flags coplanar ones.
fn choose_control_points(p_obj: &[Point3<f64>]) -> Result<ControlFrame, GeomError> {
    let n = p_obj.len() as f64;
    let centroid = p_obj.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in p_obj {
        let d = p.coords - centroid;
        cov += d * d.transpose();
    }
    cov /= n;
    let (values, vectors) = symmetric_eigen(&cov.into()).ok_or(GeomError::Degenerate)?;
    // Sort by decreasing eigenvalue.
    let mut order = [0usize, 1, 2];
    order.sort_unstable_by(|&a, &b| values[b].total_cmp(&values[a]));
    let lambda = order.map(|i| values[i].max(0.0));
    let coincident_mm = COINCIDENT_REL * centroid.amax();
    if !(lambda[0] > coincident_mm * coincident_mm) || lambda[0] == 0.0 {
        return Err(GeomError::Degenerate);
    }
    if lambda[1] <= COLLINEAR_EIG_RATIO * lambda[0] {
        return Err(GeomError::Degenerate);
    }
    let planar = lambda[2] <= PLANAR_EIG_RATIO * lambda[0];
    let axes = Matrix3::from_columns(&order.map(|i| Vector3::from(vectors[i])));
    let mut cw = [Point3::from(centroid); 4];
    let mut inv_sigma = Vector3::zeros();
    let used = if planar { 2 } else { 3 };
    for j in 0..used {
        let sigma = math::sqrt(lambda[j]);
        cw[j + 1] = Point3::from(centroid + axes.column(j) * sigma);
        inv_sigma[j] = 1.0 / sigma;
    }
    Ok(ControlFrame {
        planar,
        cw,
        axes,
        inv_sigma,
    })
}

impl ControlFrame {
    /// Step 2 (eq. 1): the barycentric coordinates of `p` over the first `NC`
    /// control points (`NC` = 4, or 3 when planar).
    #[inline]
    fn barycentric<const NC: usize>(&self, p: &Point3<f64>) -> [f64; NC] {
        let local = self.axes.tr_mul(&(p - self.cw[0]));
        let mut alpha = [0.0; NC];
        let mut sum = 0.0;
        for j in 1..NC {
            alpha[j] = local[j - 1] * self.inv_sigma[j - 1];
            sum += alpha[j];
        }
        alpha[0] = 1.0 - sum;
        alpha
    }
}

/// Step 3: `MᵀM` in blocks. With the 3·NC unknowns ordered by coordinate (the
/// x of every control point, then the y, then the z),
/// `MᵀM = [A 0 −Bx; 0 A −By; −Bx −By C]` where, summed over the points,
/// `A = Σ α αᵀ`, `Bx = Σ x α αᵀ`, `By = Σ y α αᵀ`, `C = Σ (x² + y²) α αᵀ`
/// (NC × NC each): the 12 × 12 (planar 9 × 9) matrix, accumulated directly
/// from the two rows per point, in the 4 distinct blocks it is made of.
#[derive(Debug, Clone, Copy)]
struct MtmBlocks<const NC: usize> {
    a: SMatrix<f64, NC, NC>,
    bx: SMatrix<f64, NC, NC>,
    by: SMatrix<f64, NC, NC>,
    c: SMatrix<f64, NC, NC>,
}

fn accumulate_mtm<const NC: usize>(
    frame: &ControlFrame,
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
) -> MtmBlocks<NC> {
    // sums[j][l] = Σ_i α_ij α_il · [1, x_i, y_i, x_i² + y_i²], for j ≤ l.
    let mut sums = [[[0.0f64; 4]; NC]; NC];
    for (p, m) in p_obj.iter().zip(uv) {
        let alpha = frame.barycentric::<NC>(p);
        let xy = k.normalize(m);
        let r2 = xy.x * xy.x + xy.y * xy.y;
        for j in 0..NC {
            for l in j..NC {
                let w = alpha[j] * alpha[l];
                let s = &mut sums[j][l];
                s[0] += w;
                s[1] += w * xy.x;
                s[2] += w * xy.y;
                s[3] += w * r2;
            }
        }
    }
    let block = |q: usize| SMatrix::<f64, NC, NC>::from_fn(|j, l| sums[j.min(l)][j.max(l)][q]);
    MtmBlocks {
        a: block(0),
        bx: block(1),
        by: block(2),
        c: block(3),
    }
}

impl<const NC: usize> MtmBlocks<NC> {
    /// The full `MᵀM` (D = 3·NC), unknowns ordered per control point
    /// `(x₀ y₀ z₀ x₁ …)` as in the paper (for the tests).
    #[cfg(test)]
    fn to_matrix<const D: usize>(self) -> SMatrix<f64, D, D> {
        SMatrix::from_fn(|r, c| {
            let (j, l) = (r / 3, c / 3);
            match (r % 3, c % 3) {
                (0, 0) | (1, 1) => self.a[(j, l)],
                (0, 2) | (2, 0) => -self.bx[(j, l)],
                (1, 2) | (2, 1) => -self.by[(j, l)],
                (2, 2) => self.c[(j, l)],
                _ => 0.0,
            }
        })
    }
}

/// The kernel: `kernel[k][j]` is control point j of the k-th kernel vector
/// (by increasing residual).
type Kernel<const NC: usize> = [[Vector3<f64>; NC]; NC];

/// Step 4 (eq. 8): NC camera-frame control-point configurations spanning the
/// near-null space of `MᵀM`.
///
/// For given depths `z` of the control points, the x and y that minimise
/// `vᵀ MᵀM v` are `x = A⁻¹ Bx z`, `y = A⁻¹ By z`, which leaves
/// `zᵀ S z` with the NC × NC Schur complement `S = C − Bx A⁻¹ Bx − By A⁻¹ By`.
/// The kernel vectors are `(A⁻¹ Bx z_k, A⁻¹ By z_k, z_k)` for the eigenvectors
/// `z_k` of S by increasing eigenvalue, normalised. At zero noise the true
/// configuration is exactly in their span, as in the paper, which takes the
/// eigenvectors of the 12 × 12 `MᵀM` itself; with noise the two bases differ
/// only in which norm ranks the near-null directions (‖z‖ here, ‖v‖ there),
/// and every hypothesis is polished on the same distance constraints
/// afterwards. The 4 × 4 eigen-problem replaces a 12 × 12 one, which was two
/// thirds of the closed form's time. `None` for a singular `A` or a failed
/// decomposition.
fn null_space<const NC: usize>(m: &MtmBlocks<NC>) -> Option<Kernel<NC>> {
    let a_inv = Cholesky::new(m.a)?.inverse();
    let (gx, gy) = (a_inv * m.bx, a_inv * m.by);
    let s = m.c - m.bx * gx - m.by * gy;
    let s = (s + s.transpose()) * 0.5;
    let (values, vectors) = symmetric_eigen::<NC>(&s.into())?;
    let mut order: [usize; NC] = array::from_fn(|i| i);
    order.sort_unstable_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut kernel = [[Vector3::zeros(); NC]; NC];
    for (kv, &i) in kernel.iter_mut().zip(order.iter()) {
        let z = SVector::<f64, NC>::from(vectors[i]);
        let (x, y) = (gx * z, gy * z);
        let norm = math::sqrt(x.norm_squared() + y.norm_squared() + z.norm_squared());
        if !(norm > 0.0 && norm.is_finite()) {
            return None;
        }
        for (j, c) in kv.iter_mut().enumerate() {
            *c = Vector3::new(x[j], y[j], z[j]) / norm;
        }
    }
    Some(kernel)
}

/// Index of `β_ab` (a ≤ b) in the product vector `β̄`, OpenCV's order:
/// `β11 β12 β22 β13 β23 β33 β14 β24 β34 β44`.
#[inline]
const fn q_index(a: usize, b: usize) -> usize {
    b * (b + 1) / 2 + a
}

/// The distance constraints of step 5 as quadratic forms in the betas:
/// for pair p = (i, j), `‖c_i^c − c_j^c‖² = βᵀ W_p β` with
/// `W_p[a][b] = (v_a^[i] − v_a^[j]) · (v_b^[i] − v_b^[j])`, stored as
/// `w[a][b][p]`: the pairs innermost, so that the Gauss-Newton polish
/// evaluates all of them at once (in SIMD lanes).
type DistanceForms<const NC: usize, const P: usize> = [[[f64; P]; NC]; NC];

/// Step 5: the forms `W_p` of [`DistanceForms`], computed once for the β
/// linearisations ([`l_matrix`]) and the Gauss-Newton polish.
fn distance_forms<const NC: usize, const P: usize>(
    kernel: &Kernel<NC>,
    pairs: &[(usize, usize); P],
) -> DistanceForms<NC, P> {
    let mut w = [[[0.0; P]; NC]; NC];
    for (p, &(i, j)) in pairs.iter().enumerate() {
        let dv: [Vector3<f64>; NC] = array::from_fn(|kk| kernel[kk][i] - kernel[kk][j]);
        for b in 0..NC {
            for a in 0..b + 1 {
                let d = dv[a].dot(&dv[b]);
                w[a][b][p] = d;
                w[b][a][p] = d;
            }
        }
    }
    w
}

/// Step 5 (eq. 13): `L` (P × Q) of the distance constraints `L β̄ = ρ`:
/// row p holds the coefficients of `βᵀ W_p β` on the products `β_ab`.
fn l_matrix<const NC: usize, const P: usize, const Q: usize>(
    w: &DistanceForms<NC, P>,
) -> SMatrix<f64, P, Q> {
    let mut l = SMatrix::<f64, P, Q>::zeros();
    for row in 0..P {
        for b in 0..NC {
            for a in 0..b + 1 {
                let d = w[a][b][row];
                l[(row, q_index(a, b))] = if a == b { d } else { 2.0 * d };
            }
        }
    }
    l
}

/// Step 5: `ρ`, the squared distances between object control points [mm²].
fn rho<const P: usize>(cw: &[Point3<f64>; 4], pairs: &[(usize, usize); P]) -> SVector<f64, P> {
    SVector::from_fn(|row, _| {
        let (i, j) = pairs[row];
        (cw[i] - cw[j]).norm_squared()
    })
}

/// Least squares `min ‖L[:, cols] b − ρ‖` (normal equations; `None` when the
/// columns are dependent).
fn lstsq_columns<const P: usize, const Q: usize, const M: usize>(
    l: &SMatrix<f64, P, Q>,
    rho: &SVector<f64, P>,
    cols: &[usize; M],
) -> Option<SVector<f64, M>> {
    let a = SMatrix::<f64, P, M>::from_fn(|r, c| l[(r, cols[c])]);
    solve_spd(&a.tr_mul(&a).into(), &a.tr_mul(rho).into()).map(SVector::from)
}

/// Step 6, N = 1 (§3.3): `β = Σ ‖v^[a] − v^[b]‖ ‖c_a − c_b‖ / Σ ‖v^[a] − v^[b]‖²`.
fn betas_approx_n1<const NC: usize, const P: usize>(
    kernel: &Kernel<NC>,
    cw: &[Point3<f64>; 4],
    pairs: &[(usize, usize); P],
) -> Option<[f64; NC]> {
    let (mut num, mut den) = (0.0, 0.0);
    for &(i, j) in pairs {
        let dv = (kernel[0][i] - kernel[0][j]).norm();
        num += dv * (cw[i] - cw[j]).norm();
        den += dv * dv;
    }
    let mut betas = [0.0; NC];
    betas[0] = num / den;
    betas[0].is_finite().then_some(betas)
}

/// Step 6, N = 3 of the planar case, as OpenCV's `find_betas_approx_1`:
/// columns `β11 β12 … β1N`, then `β1 = √|β11|`, `β_k = ±β1k / β1`.
fn betas_first_row<const NC: usize, const P: usize, const Q: usize>(
    l: &SMatrix<f64, P, Q>,
    rho: &SVector<f64, P>,
) -> Option<[f64; NC]> {
    let cols: [usize; NC] = array::from_fn(|kk| q_index(0, kk));
    let b = lstsq_columns(l, rho, &cols)?;
    let sign = if b[0] < 0.0 { -1.0 } else { 1.0 };
    let b1 = math::sqrt(math::abs(b[0]));
    if b1 == 0.0 {
        return None;
    }
    Some(array::from_fn(
        |kk| {
            if kk == 0 {
                b1
            } else {
                sign * b[kk] / b1
            }
        },
    ))
}

/// Step 6, N = 2 (OpenCV's `find_betas_approx_2`) and, with `WITH_3`, N = 3
/// (`find_betas_approx_3`): columns `β11 β12 β22 [β13 β23]`.
fn betas_approx_2_3<const NC: usize, const P: usize, const Q: usize, const M: usize>(
    l: &SMatrix<f64, P, Q>,
    rho: &SVector<f64, P>,
) -> Option<[f64; NC]> {
    let cols: [usize; M] = array::from_fn(|i| i);
    let b = lstsq_columns(l, rho, &cols)?;
    let mut betas = [0.0; NC];
    if b[0] < 0.0 {
        betas[0] = math::sqrt(-b[0]);
        betas[1] = if b[2] < 0.0 { math::sqrt(-b[2]) } else { 0.0 };
    } else {
        betas[0] = math::sqrt(b[0]);
        betas[1] = if b[2] > 0.0 { math::sqrt(b[2]) } else { 0.0 };
    }
    if b[1] < 0.0 {
        betas[0] = -betas[0];
    }
    if M == 5 && NC > 2 {
        if betas[0] == 0.0 {
            return None;
        }
        betas[2] = b[3] / betas[0];
    }
    Some(betas)
}

/// Solves `A x = b` for a symmetric positive-definite `A` (Cholesky on plain
/// arrays: the small systems of this module are solved in the hot path, where
/// nalgebra's generic `Cholesky` costs several times the arithmetic). Reads the
/// lower triangle. `None` when `A` is not positive definite.
#[allow(clippy::needless_range_loop)] // textbook index form
fn solve_spd<const N: usize>(a: &[[f64; N]; N], b: &[f64; N]) -> Option<[f64; N]> {
    let mut l = [[0.0f64; N]; N];
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            d -= l[j][k] * l[j][k];
        }
        if !(d > 0.0) {
            return None;
        }
        let ljj = math::sqrt(d);
        l[j][j] = ljj;
        let inv = 1.0 / ljj;
        for i in j + 1..N {
            let mut v = a[i][j];
            for k in 0..j {
                v -= l[i][k] * l[j][k];
            }
            l[i][j] = v * inv;
        }
    }
    // L y = b, then Lᵀ x = y.
    let mut x = *b;
    for i in 0..N {
        for k in 0..i {
            x[i] -= l[i][k] * x[k];
        }
        x[i] /= l[i][i];
    }
    for i in (0..N).rev() {
        for k in i + 1..N {
            x[i] -= l[k][i] * x[k];
        }
        x[i] /= l[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Step 6 (§3.4, eq. 15): Gauss-Newton on `Σ_pairs (L_row · β̄(β) − ρ)²` over
/// all NC betas. Each row of `L` is the quadratic form `βᵀ W_p β`
/// ([`DistanceForms`]), so the residual is `βᵀ W_p β − ρ_p` and its
/// gradient `2 W_p β`.
///
/// Returns true, and stops, when the iterate meets one of the polished
/// hypotheses `done` ([`meets_any`]): from there it converges to that one,
/// so the caller drops it, as it drops a hypothesis that converges to one
/// scored before. For n = 8 box corners the three hypotheses nearly always
/// converge to the same betas, and this halves the iterations.
fn gauss_newton<const NC: usize, const P: usize>(
    w: &DistanceForms<NC, P>,
    rho: &SVector<f64, P>,
    betas: &mut [f64; NC],
    iters: u32,
    done: &[[f64; NC]],
) -> bool {
    let mut beta = *betas;
    for _ in 0..iters {
        if meets_any(&beta, done) {
            return true;
        }
        // J row = 2 W_p β = 2 wb, so JᵀJ = 4 Σ wb wbᵀ and Jᵀr = 2 Σ wb r:
        // the step (JᵀJ)⁻¹ Jᵀr is half of (Σ wb wbᵀ)⁻¹ Σ wb r (lower
        // triangle; the factors are powers of two, so this is exact).
        // Per pair p: wb[.][p] = W_p β and the residual r[p].
        let mut wb = [[0.0f64; P]; NC];
        for (wba, wa) in wb.iter_mut().zip(w.iter()) {
            for (wab, bb) in wa.iter().zip(beta.iter()) {
                for (x, y) in wba.iter_mut().zip(wab.iter()) {
                    *x += y * bb;
                }
            }
        }
        let mut r: [f64; P] = array::from_fn(|p| -rho[p]);
        for (wba, bb) in wb.iter().zip(beta.iter()) {
            for (rp, x) in r.iter_mut().zip(wba.iter()) {
                *rp += bb * x;
            }
        }
        let mut wwt = [[0.0f64; NC]; NC];
        let mut wr = [0.0f64; NC];
        for p in 0..P {
            for a in 0..NC {
                wr[a] += wb[a][p] * r[p];
                for b in 0..a + 1 {
                    wwt[a][b] += wb[a][p] * wb[b][p];
                }
            }
        }
        let Some(step) = solve_spd(&wwt, &wr) else {
            break;
        };
        let (mut big, mut moved) = (0.0f64, 0.0f64);
        for (b, d) in beta.iter_mut().zip(step.iter()) {
            let d = 0.5 * d;
            *b -= d;
            big = big.max(math::abs(*b));
            moved = moved.max(math::abs(d));
        }
        if moved <= GN_STEP_REL_TOL * big {
            break;
        }
    }
    *betas = beta;
    meets_any(&beta, done)
}

/// `betas` with the sign that makes its entry of largest magnitude
/// positive: β and −β give the same pose (step 7).
fn sign_normalised<const NC: usize>(betas: &[f64; NC]) -> [f64; NC] {
    let big = betas.iter().fold(
        0.0f64,
        |m, b| if math::abs(*b) > math::abs(m) { *b } else { m },
    );
    if big < 0.0 {
        betas.map(|b| -b)
    } else {
        *betas
    }
}

/// Whether `betas` equal one of the sign-normalised `done`, up to sign, to
/// [`BETAS_SAME_REL`] of their largest magnitude.
fn meets_any<const NC: usize>(betas: &[f64; NC], done: &[[f64; NC]]) -> bool {
    let betas = sign_normalised(betas);
    let tol = BETAS_SAME_REL * betas.iter().fold(0.0f64, |m, b| m.max(math::abs(*b)));
    done.iter().any(|d| {
        d.iter()
            .zip(betas.iter())
            .all(|(x, y)| math::abs(x - y) <= tol)
    })
}

/// Step 7: camera control points from the betas, the sign that puts the
/// centroid in front, and the rigid alignment of the control points.
fn pose_from_betas<const NC: usize>(
    kernel: &Kernel<NC>,
    betas: &[f64; NC],
    frame: &ControlFrame,
) -> Option<ObjToCam> {
    let mut cc: [Vector3<f64>; NC] =
        array::from_fn(|j| (0..NC).fold(Vector3::zeros(), |s, kk| s + kernel[kk][j] * betas[kk]));
    // c₀ is the centroid: its depth is the mean depth of the points.
    if cc[0].z < 0.0 {
        for c in &mut cc {
            *c = -*c;
        }
    }
    // Σ_i (p_i^c − c₀^c)(p_i − c₀)ᵀ = n Σ_j (c_j^c − c₀^c)(c_j − c₀)ᵀ for PCA
    // control points (Σ_i α_ij α_il = n δ_jl for j, l ≥ 1).
    let mut h = Matrix3::zeros();
    for j in 1..NC {
        h += (cc[j] - cc[0]) * (frame.cw[j] - frame.cw[0]).transpose();
    }
    let r = polar_rotation(&h)?;
    let pose = ObjToCam::new(r, cc[0] - r * frame.cw[0].coords);
    pose.is_finite().then_some(pose)
}

/// The rotation of the polar decomposition `H = R S` (S symmetric positive),
/// which is the rotation maximising `tr(Rᵀ H)`: the Procrustes solution.
/// Higham's scaled Newton iteration `X ← (γ X + X⁻ᵀ/γ) / 2`,
/// `γ = (‖X⁻¹‖_F / ‖X‖_F)^½` (Higham 1986), converges quadratically from `H`
/// and costs a few 3 × 3 inverses; it needs `det H > 0`. Otherwise (a
/// reflection, or the rank-2 `H` of the planar case) the SVD of
/// [`nearest_rotation`] is used.
fn polar_rotation(h: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    let scale = h.amax();
    if h.determinant() > POLAR_MIN_DET * scale * scale * scale {
        let mut x = *h;
        for _ in 0..POLAR_MAX_ITERS {
            let Some(inv) = x.try_inverse() else {
                break;
            };
            let g = math::sqrt(math::sqrt(inv.norm_squared() / x.norm_squared()));
            let next = (x * g + inv.transpose() / g) * 0.5;
            let moved = (next - x).amax();
            x = next;
            if moved <= POLAR_TOL {
                return Some(Rotation3::from_matrix_unchecked(x));
            }
        }
    }
    nearest_rotation(h).ok()
}

/// Step 8: `Σ_i ‖π(pose · p_i) − u_i‖²` [px²], or `None` when a point lies on or
/// behind the camera plane.
fn reprojection_cost(
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
    pose: &ObjToCam,
) -> Option<f64> {
    let mut cost = 0.0;
    for (p, m) in p_obj.iter().zip(uv) {
        let pc = pose.transform_point(p);
        if !(pc.z > 0.0) {
            return None;
        }
        cost += (k.project_unchecked(&pc) - m).norm_squared();
    }
    cost.is_finite().then_some(cost)
}

/// The scored closed-form hypotheses.
struct Candidates {
    poses: [ObjToCam; MAX_CANDIDATES],
    costs: [f64; MAX_CANDIDATES],
    n: usize,
    /// A hypothesis produced a pose that failed the cheirality test.
    saw_behind: bool,
}

impl Candidates {
    fn new() -> Self {
        Self {
            poses: [ObjToCam::identity(); MAX_CANDIDATES],
            costs: [f64::INFINITY; MAX_CANDIDATES],
            n: 0,
            saw_behind: false,
        }
    }

    /// Scores `pose` and keeps it when every point is in front.
    fn push(&mut self, pose: ObjToCam, p_obj: &[Point3<f64>], uv: &[Point2<f64>], k: &Intrinsics) {
        if self.n == MAX_CANDIDATES {
            return;
        }
        match reprojection_cost(p_obj, uv, k, &pose) {
            Some(cost) => {
                self.poses[self.n] = pose;
                self.costs[self.n] = cost;
                self.n += 1;
            }
            None => self.saw_behind = true,
        }
    }

    /// The pose of least cost, and the cost.
    fn best(&self) -> Option<(ObjToCam, f64)> {
        (0..self.n)
            .min_by(|&a, &b| self.costs[a].total_cmp(&self.costs[b]))
            .map(|i| (self.poses[i], self.costs[i]))
    }

    /// Why there is no candidate.
    fn failure(&self) -> GeomError {
        if self.saw_behind {
            GeomError::BehindCamera
        } else {
            GeomError::Degenerate
        }
    }
}

/// Steps 5–8 for NC control points: every β hypothesis, polished, scored.
#[allow(clippy::too_many_arguments)]
fn hypotheses<const NC: usize, const P: usize, const Q: usize>(
    frame: &ControlFrame,
    kernel: &Kernel<NC>,
    pairs: &[(usize, usize); P],
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
    cfg: &EpnpConfig,
    cands: &mut Candidates,
) {
    let w = distance_forms(kernel, pairs);
    let l = l_matrix::<NC, P, Q>(&w);
    let rho = rho(&frame.cw, pairs);
    // N = 1, N = 2 and N = 3; with 3 control points (planar) only three
    // distances constrain N = 3, so its linearisation is the first row
    // `β11 β12 β13` (square, 3 × 3) instead of `β11 β12 β22 β13 β23`.
    let approx: [Option<[f64; NC]>; 3] = [
        betas_approx_n1(kernel, &frame.cw, pairs),
        betas_approx_2_3::<NC, P, Q, 3>(&l, &rho),
        if NC == 4 {
            betas_approx_2_3::<NC, P, Q, 5>(&l, &rho)
        } else {
            betas_first_row::<NC, P, Q>(&l, &rho)
        },
    ];
    let mut done = [[0.0; NC]; 3];
    let mut n_done = 0;
    for mut betas in approx.into_iter().flatten() {
        // A hypothesis that meets one polished before converges to it:
        // its polish stops there and it is not scored again.
        if gauss_newton(
            &w,
            &rho,
            &mut betas,
            cfg.gauss_newton_iters,
            &done[..n_done],
        ) {
            continue;
        }
        done[n_done] = sign_normalised(&betas);
        n_done += 1;
        let betas = done[n_done - 1];
        if let Some(pose) = pose_from_betas(kernel, &betas, frame) {
            cands.push(pose, p_obj, uv, k);
        }
    }
}

fn closed_form_nonplanar(
    frame: &ControlFrame,
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
    cfg: &EpnpConfig,
    cands: &mut Candidates,
) -> Result<(), GeomError> {
    let mtm = accumulate_mtm::<4>(frame, p_obj, uv, k);
    let kernel = null_space(&mtm).ok_or(GeomError::Degenerate)?;
    hypotheses::<4, 6, 10>(frame, &kernel, &PAIRS_4, p_obj, uv, k, cfg, cands);
    Ok(())
}

fn closed_form_planar(
    frame: &ControlFrame,
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
    cfg: &EpnpConfig,
    cands: &mut Candidates,
) -> Result<(), GeomError> {
    let mtm = accumulate_mtm::<3>(frame, p_obj, uv, k);
    let kernel = null_space(&mtm).ok_or(GeomError::Degenerate)?;
    hypotheses::<3, 3, 6>(frame, &kernel, &PAIRS_3, p_obj, uv, k, cfg, cands);
    Ok(())
}

/// n = 4: the P3P poses of each of the four point triples.
fn p3p_candidates(
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
    cands: &mut Candidates,
) {
    let ray = |m: &Point2<f64>| {
        let xy = k.normalize(m);
        Vector3::new(xy.x, xy.y, 1.0).normalize()
    };
    let mut sols = [ObjToCam::identity(); P3P_MAX_SOLUTIONS];
    for skip in 0..EPNP_MIN_POINTS {
        let idx: [usize; 3] = array::from_fn(|i| if i < skip { i } else { i + 1 });
        let tri = idx.map(|i| p_obj[i]);
        let rays = idx.map(|i| ray(&uv[i]));
        let n = p3p_grunert(&tri, &rays, &mut sols);
        for pose in &sols[..n] {
            cands.push(*pose, p_obj, uv, k);
        }
    }
}

/// The other pose of the two-fold planar ambiguity (the flip that IPPE, Collins
/// & Bartoli 2014, makes exact): the camera points mirrored about the plane
/// through their centroid perpendicular to the line of sight,
/// `R' = S R D`, `S = I − 2 v vᵀ` (v: unit ray to the centroid), `D = I − 2 m mᵀ`
/// (m: the plane normal in the object frame, which makes `R'` proper without
/// moving points of the plane). Under weak perspective it reprojects like
/// `pose`; refinement then settles it.
fn planar_flip(pose: &ObjToCam, frame: &ControlFrame) -> ObjToCam {
    let c_obj = frame.cw[0].coords;
    let c_cam = pose.cam_r_obj * c_obj + pose.cam_t_obj;
    let v = c_cam.normalize();
    let m = frame.axes.column(2).into_owned();
    let s = Matrix3::identity() - v * v.transpose() * 2.0;
    let d = Matrix3::identity() - m * m.transpose() * 2.0;
    let r = Rotation3::from_matrix_unchecked(s * pose.cam_r_obj.matrix() * d);
    ObjToCam::new(r, c_cam - r * c_obj)
}

/// Cost, `JᵀJ` and `Jᵀr` of the reprojection residuals at `pose`, for the
/// update `R ← exp([ω]ₓ) R`, `t ← t + δt` (parameters `ω, δt`). `None` when a
/// point is on or behind the camera plane.
fn normal_equations(
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
    pose: &ObjToCam,
) -> Option<(f64, Matrix6<f64>, Vector6<f64>)> {
    let mut cost = 0.0;
    // Upper triangle of JᵀJ and Jᵀr, as plain arrays (written out below:
    // the zeros of ∂π/∂p_c are skipped, which the compiler may not do).
    let mut a = [[0.0f64; 6]; 6];
    let mut g = [0.0f64; 6];
    for (p, m) in p_obj.iter().zip(uv) {
        let rp = pose.cam_r_obj * p.coords;
        let pc = rp + pose.cam_t_obj;
        if !(pc.z > 0.0) {
            return None;
        }
        let inv_z = 1.0 / pc.z;
        let (xn, yn) = (pc.x * inv_z, pc.y * inv_z);
        let ru = k.fx * xn + k.cx - m.x;
        let rv = k.fy * yn + k.cy - m.y;
        cost += ru * ru + rv * rv;
        // ∂u/∂p_c = (u0, 0, u2), ∂v/∂p_c = (0, v1, v2); with
        // ∂p_c/∂ω = −[R p]ₓ the rotation parts are (R p) × ∂u/∂p_c, ….
        let (u0, u2) = (k.fx * inv_z, -k.fx * xn * inv_z);
        let (v1, v2) = (k.fy * inv_z, -k.fy * yn * inv_z);
        let ju = [rp.y * u2, rp.z * u0 - rp.x * u2, -rp.y * u0, u0, 0.0, u2];
        let jv = [rp.y * v2 - rp.z * v1, -rp.x * v2, rp.x * v1, 0.0, v1, v2];
        for r in 0..3 {
            for c in r..3 {
                a[r][c] += ju[r] * ju[c] + jv[r] * jv[c];
            }
            a[r][3] += ju[r] * u0;
            a[r][4] += jv[r] * v1;
            a[r][5] += ju[r] * u2 + jv[r] * v2;
            g[r] += ju[r] * ru + jv[r] * rv;
        }
        a[3][3] += u0 * u0;
        a[3][5] += u0 * u2;
        a[4][4] += v1 * v1;
        a[4][5] += v1 * v2;
        a[5][5] += u2 * u2 + v2 * v2;
        g[3] += u0 * ru;
        g[4] += v1 * rv;
        g[5] += u2 * ru + v2 * rv;
    }
    let jtj = Matrix6::from_fn(|r, c| a[r.min(c)][r.max(c)]);
    cost.is_finite().then_some((cost, jtj, Vector6::from(g)))
}

/// Step 9: Levenberg-Marquardt (Marquardt's diagonal scaling) on the
/// reprojection error from `start`. Returns the pose, its cost [px²] and the
/// iterations used. Steps that put a point behind the camera are rejected.
fn refine_lm(
    p_obj: &[Point3<f64>],
    uv: &[Point2<f64>],
    k: &Intrinsics,
    start: &ObjToCam,
    cfg: &EpnpConfig,
) -> (ObjToCam, f64, u32) {
    let mut pose = *start;
    let Some((mut cost, mut jtj, mut jtr)) = normal_equations(p_obj, uv, k, &pose) else {
        return (pose, f64::INFINITY, 0);
    };
    let mut lambda = LM_LAMBDA_INIT;
    let mut iters = 0;
    while iters < cfg.lm_max_iters && cost > 0.0 {
        iters += 1;
        let mut a: [[f64; 6]; 6] = jtj.into();
        for (d, row) in a.iter_mut().enumerate() {
            row[d] += lambda * jtj[(d, d)].max(f64::MIN_POSITIVE);
        }
        let Some(step) = solve_spd(&a, &jtr.into()) else {
            lambda *= LM_LAMBDA_FACTOR;
            if lambda > LM_LAMBDA_MAX {
                break;
            }
            continue;
        };
        let step = -Vector6::from(step);
        // Decrease the linear model predicts: −(2 δ·Jᵀr + δᵀJᵀJδ). When it is
        // below the tolerance the step is not worth an evaluation.
        let predicted = -(2.0 * step.dot(&jtr) + step.dot(&(jtj * step)));
        if predicted <= cfg.lm_cost_tol * cost {
            break;
        }
        let omega = Vector3::new(step[0], step[1], step[2]);
        let dt = Vector3::new(step[3], step[4], step[5]);
        let trial = ObjToCam::new(
            Rotation3::from_scaled_axis(omega) * pose.cam_r_obj,
            pose.cam_t_obj + dt,
        );
        match normal_equations(p_obj, uv, k, &trial) {
            Some((c, j, r)) if c < cost => {
                let decrease = cost - c;
                let converged = decrease <= cfg.lm_cost_tol * cost
                    || (omega.norm() <= cfg.lm_step_tol
                        && dt.norm() <= cfg.lm_step_tol * pose.cam_t_obj.norm());
                (pose, cost, jtj, jtr) = (trial, c, j, r);
                lambda = (lambda / LM_LAMBDA_FACTOR).max(f64::MIN_POSITIVE);
                if converged {
                    break;
                }
            }
            _ => {
                lambda *= LM_LAMBDA_FACTOR;
                if lambda > LM_LAMBDA_MAX {
                    break;
                }
            }
        }
    }
    (pose, cost, iters)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{project_into, rotation_error_deg, Bbox3};

    fn k_linemod() -> Intrinsics {
        Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap()
    }

    fn pose(euler: (f64, f64, f64), t: (f64, f64, f64)) -> ObjToCam {
        ObjToCam::new(
            Rotation3::from_euler_angles(euler.0, euler.1, euler.2),
            Vector3::new(t.0, t.1, t.2),
        )
    }

    /// SplitMix64 → uniform in [lo, hi): deterministic noise for the tests.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
        }
        /// Standard normal (Box-Muller).
        fn normal(&mut self) -> f64 {
            let u1 = self.uniform(f64::MIN_POSITIVE, 1.0);
            let u2 = self.uniform(0.0, 1.0);
            math::sqrt(-2.0 * libm::log(u1)) * math::cos(2.0 * core::f64::consts::PI * u2)
        }
    }

    fn project<const N: usize>(p: &[Point3<f64>; N], gt: &ObjToCam) -> [Point2<f64>; N] {
        let mut uv = [Point2::origin(); N];
        project_into(p, gt, &k_linemod(), &mut uv).unwrap();
        uv
    }

    #[test]
    fn control_points_are_pca_and_barycentric_reproduces_points() {
        let p = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(100.0, 0.0, 0.0),
            Point3::new(0.0, 50.0, 0.0),
            Point3::new(0.0, 0.0, 20.0),
            Point3::new(30.0, 20.0, 10.0),
        ];
        let f = choose_control_points(&p).unwrap();
        assert!(!f.planar);
        for q in &p {
            let a = f.barycentric::<4>(q);
            assert!((a.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let back = (0..4).fold(Vector3::zeros(), |s, j| s + f.cw[j].coords * a[j]);
            assert!((back - q.coords).norm() < 1e-9);
        }
        // Σ_i α_ij α_il = n δ_jl over j, l ≥ 1 (used by pose_from_betas).
        for j in 1..4 {
            for l in 1..4 {
                let s: f64 = p
                    .iter()
                    .map(|q| {
                        let a = f.barycentric::<4>(q);
                        a[j] * a[l]
                    })
                    .sum();
                let want = if j == l { p.len() as f64 } else { 0.0 };
                assert!((s - want).abs() < 1e-9, "({j},{l}): {s}");
            }
        }
    }

    #[test]
    fn planar_and_degenerate_sets_are_classified() {
        let plane = [
            Point3::new(0.0, 0.0, 5.0),
            Point3::new(10.0, 0.0, 5.0),
            Point3::new(0.0, 10.0, 5.0),
            Point3::new(10.0, 10.0, 5.0),
        ];
        assert!(choose_control_points(&plane).unwrap().planar);
        let line = [1.0, 2.0, 3.0, 4.0].map(|s| Point3::new(s, 2.0 * s, -s));
        assert_eq!(
            choose_control_points(&line).err(),
            Some(GeomError::Degenerate)
        );
        let same = [Point3::new(1.0, 2.0, 3.0); 4];
        assert_eq!(
            choose_control_points(&same).err(),
            Some(GeomError::Degenerate)
        );
    }

    #[test]
    fn mtm_matches_the_explicit_2n_by_12_product() {
        let bbox = Bbox3::from_extents([-30.0, -20.0, -40.0], [60.0, 40.0, 80.0]).unwrap();
        let p = bbox.corners();
        let gt = pose((0.4, 0.2, -1.0), (10.0, 20.0, 700.0));
        let uv = project(&p, &gt);
        let k = k_linemod();
        let f = choose_control_points(&p).unwrap();
        let mtm: SMatrix<f64, 12, 12> = accumulate_mtm::<4>(&f, &p, &uv, &k).to_matrix();
        let mut want = SMatrix::<f64, 12, 12>::zeros();
        for (q, m) in p.iter().zip(uv.iter()) {
            let a = f.barycentric::<4>(q);
            let xy = k.normalize(m);
            let mut r1 = SVector::<f64, 12>::zeros();
            let mut r2 = SVector::<f64, 12>::zeros();
            for j in 0..4 {
                r1[3 * j] = a[j];
                r1[3 * j + 2] = -a[j] * xy.x;
                r2[3 * j + 1] = a[j];
                r2[3 * j + 2] = -a[j] * xy.y;
            }
            want += r1 * r1.transpose() + r2 * r2.transpose();
        }
        assert!((mtm - want).amax() < 1e-9);
        // At zero noise the true camera control points are in the kernel.
        let x = SVector::<f64, 12>::from_fn(|i, _| gt.transform_point(&f.cw[i / 3])[i % 3]);
        assert!((mtm * x).norm() < 1e-9 * x.norm());
    }

    #[test]
    fn q_index_is_opencv_order() {
        let order: [(usize, usize); 10] = [
            (0, 0),
            (0, 1),
            (1, 1),
            (0, 2),
            (1, 2),
            (2, 2),
            (0, 3),
            (1, 3),
            (2, 3),
            (3, 3),
        ];
        for (i, &(a, b)) in order.iter().enumerate() {
            assert_eq!(q_index(a, b), i);
        }
    }

    #[test]
    fn gauss_newton_restores_perturbed_betas() {
        let bbox = Bbox3::from_extents([-30.0, -20.0, -40.0], [60.0, 40.0, 80.0]).unwrap();
        let p = bbox.corners();
        let gt = pose((0.4, 0.2, -1.0), (10.0, 20.0, 700.0));
        let uv = project(&p, &gt);
        let k = k_linemod();
        let f = choose_control_points(&p).unwrap();
        let kernel = null_space(&accumulate_mtm::<4>(&f, &p, &uv, &k)).unwrap();
        let w = distance_forms(&kernel, &PAIRS_4);
        let l = l_matrix::<4, 6, 10>(&w);
        let rho = rho(&f.cw, &PAIRS_4);
        let mut betas = betas_approx_n1(&kernel, &f.cw, &PAIRS_4).unwrap();
        let exact = betas;
        // The exact betas meet the distance constraints, in both forms:
        // L β̄ = ρ (eq. 13) and βᵀ W_p β = ρ_p.
        let bbar = SVector::<f64, 10>::from_fn(|q, _| {
            let (a, b) = (0..4)
                .flat_map(|b| (0..=b).map(move |a| (a, b)))
                .find(|&(a, b)| q_index(a, b) == q)
                .unwrap();
            exact[a] * exact[b]
        });
        assert!((l * bbar - rho).norm() < 1e-9 * rho.norm());
        for (p, want) in rho.iter().enumerate() {
            let q: f64 = (0..4)
                .flat_map(|a| (0..4).map(move |b| (a, b)))
                .map(|(a, b)| exact[a] * w[a][b][p] * exact[b])
                .sum();
            assert!((q - want).abs() < 1e-9 * want);
        }
        betas[0] *= 1.05;
        betas[1] = 3.0;
        assert!(!gauss_newton(&w, &rho, &mut betas, 10, &[]));
        // n = 8 corners with perspective: the kernel is 1-dimensional, the N = 1
        // solution is exact and GN returns to it.
        assert!((betas[0].abs() - exact[0].abs()).abs() < 1e-6 * exact[0].abs());
        let pose = pose_from_betas(&kernel, &betas, &f).unwrap();
        assert!(rotation_error_deg(&pose.cam_r_obj, &gt.cam_r_obj) < 1e-6);
        // A start that meets a polished hypothesis (up to sign) stops there
        // and is reported; one far from every polished hypothesis is not.
        let done = [sign_normalised(&betas)];
        let mut near = betas.map(|b| -b * (1.0 + 1e-6));
        assert!(gauss_newton(&w, &rho, &mut near, 10, &done));
        let mut far = exact;
        far[0] *= 1.05;
        far[1] = 3.0;
        let other = [[exact[0].abs() * 2.0, 0.0, 0.0, 0.0]];
        assert!(!gauss_newton(&w, &rho, &mut far, 10, &other));
    }

    #[test]
    fn exact_on_box_corners_cloud4_and_planar() {
        let cfgs = [EpnpConfig::default(), EpnpConfig::default().refine(false)];
        let bbox = Bbox3::from_extents([-37.9, -38.8, -45.9], [75.9, 77.6, 91.8]).unwrap();
        let cloud4 = [
            Point3::new(-50.0, 10.0, 30.0),
            Point3::new(40.0, -45.0, 12.0),
            Point3::new(5.0, 52.0, -33.0),
            Point3::new(20.0, 25.0, 55.0),
        ];
        let plane: [Point3<f64>; 6] = array::from_fn(|i| {
            Point3::new(
                (i % 3) as f64 * 40.0 - 40.0,
                (i / 3) as f64 * 50.0 - 25.0,
                0.0,
            )
        });
        let gts = [
            pose((0.3, -1.1, 2.4), (12.0, -40.0, 900.0)),
            pose((2.9, 0.1, 0.2), (-120.0, 90.0, 400.0)),
            pose((-0.5, 0.6, -2.0), (60.0, 10.0, 1450.0)),
        ];
        for cfg in &cfgs {
            for gt in &gts {
                let c = bbox.corners();
                let s = epnp(&c, &project(&c, gt), &k_linemod(), cfg).unwrap();
                assert!(rotation_error_deg(&s.pose.cam_r_obj, &gt.cam_r_obj) < 1e-7);
                let s = epnp(&cloud4, &project(&cloud4, gt), &k_linemod(), cfg).unwrap();
                assert!(!s.planar);
                assert!(
                    rotation_error_deg(&s.pose.cam_r_obj, &gt.cam_r_obj) < 1e-6,
                    "{s:?}"
                );
                let s = epnp(&plane, &project(&plane, gt), &k_linemod(), cfg).unwrap();
                assert!(s.planar);
                assert!(
                    rotation_error_deg(&s.pose.cam_r_obj, &gt.cam_r_obj) < 1e-6,
                    "{s:?}"
                );
            }
        }
    }

    #[test]
    fn refinement_lowers_the_reprojection_error_under_noise() {
        let bbox = Bbox3::from_extents([-37.9, -38.8, -45.9], [75.9, 77.6, 91.8]).unwrap();
        let c = bbox.corners();
        let gt = pose((0.3, -1.1, 2.4), (12.0, -40.0, 900.0));
        let mut uv = project(&c, &gt);
        let mut rng = Rng(7);
        for m in &mut uv {
            m.x += rng.normal();
            m.y += rng.normal();
        }
        let k = k_linemod();
        let s = epnp(&c, &uv, &k, &EpnpConfig::default()).unwrap();
        assert!(s.reprojection_rmse_px <= s.closed_form_rmse_px);
        assert!(s.lm_iterations >= 1 && s.lm_iterations <= EPNP_LM_MAX_ITERS);
        // The refined pose is a stationary point: one more pass moves nothing.
        let (_, jtj, jtr) = normal_equations(&c, &uv, &k, &s.pose).unwrap();
        let step = Vector6::from(solve_spd(&jtj.into(), &jtr.into()).unwrap());
        assert!(step.fixed_rows::<3>(0).norm() < 1e-7, "{step}");
    }

    #[test]
    fn lm_jacobian_matches_finite_differences() {
        let bbox = Bbox3::from_extents([-30.0, -20.0, -40.0], [60.0, 40.0, 80.0]).unwrap();
        let c = bbox.corners();
        let p0 = pose((0.4, 0.2, -1.0), (10.0, 20.0, 700.0));
        let mut uv = project(&c, &p0);
        uv[0].x += 3.0;
        uv[5].y -= 2.0;
        let k = k_linemod();
        let (cost0, _, jtr) = normal_equations(&c, &uv, &k, &p0).unwrap();
        // ∂cost/∂θ = 2 Jᵀr.
        let h = 1e-6;
        for d in 0..6 {
            let mut e = Vector6::zeros();
            e[d] = h;
            let moved = ObjToCam::new(
                Rotation3::from_scaled_axis(Vector3::new(e[0], e[1], e[2])) * p0.cam_r_obj,
                p0.cam_t_obj + Vector3::new(e[3], e[4], e[5]),
            );
            let c1 = reprojection_cost(&c, &uv, &k, &moved).unwrap();
            let fd = (c1 - cost0) / h;
            assert!(
                (fd - 2.0 * jtr[d]).abs() < 1e-3 * (1.0 + fd.abs()),
                "param {d}: {fd} vs {}",
                2.0 * jtr[d]
            );
        }
    }

    #[test]
    fn bad_config_is_out_of_range() {
        let bbox = Bbox3::from_extents([-1.0; 3], [2.0; 3]).unwrap();
        let c = bbox.corners();
        let uv = project(&c, &pose((0.0, 0.0, 0.0), (0.0, 0.0, 100.0)));
        let cfg = EpnpConfig::default().lm_step_tol(-1.0);
        assert_eq!(
            epnp(&c, &uv, &k_linemod(), &cfg),
            Err(GeomError::OutOfRange)
        );
        let cfg = EpnpConfig::default().lm_cost_tol(f64::NAN);
        assert_eq!(
            epnp(&c, &uv, &k_linemod(), &cfg),
            Err(GeomError::OutOfRange)
        );
    }

    /// Limitation "small objects at range": a 40 mm box at 3 m, 1 px noise.
    /// Pins the current envelope of the median rotation error over 31 draws.
    #[test]
    fn limitation_small_object_at_range() {
        let bbox = Bbox3::from_extents([-20.0; 3], [40.0; 3]).unwrap();
        let c = bbox.corners();
        let k = k_linemod();
        let mut rng = Rng(11);
        let mut errs = [0.0; 31];
        let mut rmse_max = 0.0f64;
        for e in &mut errs {
            let gt = pose(
                (
                    rng.uniform(-3.0, 3.0),
                    rng.uniform(-1.5, 1.5),
                    rng.uniform(-3.0, 3.0),
                ),
                (rng.uniform(-50.0, 50.0), rng.uniform(-50.0, 50.0), 3000.0),
            );
            let mut uv = project(&c, &gt);
            for m in &mut uv {
                m.x += rng.normal();
                m.y += rng.normal();
            }
            let s = epnp(&c, &uv, &k, &EpnpConfig::default()).unwrap();
            *e = rotation_error_deg(&s.pose.cam_r_obj, &gt.cam_r_obj);
            rmse_max = rmse_max.max(s.reprojection_rmse_px);
        }
        errs.sort_unstable_by(f64::total_cmp);
        let median = errs[15];
        // Measured: 8.7°.
        assert!((4.0..20.0).contains(&median), "median {median}°");
        assert!(rmse_max < 2.0, "rmse {rmse_max}");
    }

    /// Limitation "planar two-fold ambiguity": a 60 mm square target of 9
    /// points at 2.5 m, 1 px noise. The lower-reprojection pose is the
    /// mirrored one in some draws.
    #[test]
    fn limitation_planar_flip_at_range() {
        let plane: [Point3<f64>; 9] = array::from_fn(|i| {
            Point3::new(
                (i % 3) as f64 * 30.0 - 30.0,
                (i / 3) as f64 * 30.0 - 30.0,
                0.0,
            )
        });
        let k = k_linemod();
        let mut rng = Rng(5);
        let (mut flips, mut worst_rmse) = (0, 0.0f64);
        for _ in 0..40 {
            let gt = pose(
                (
                    rng.uniform(-0.6, 0.6),
                    rng.uniform(-0.6, 0.6),
                    rng.uniform(-3.0, 3.0),
                ),
                (rng.uniform(-50.0, 50.0), rng.uniform(-50.0, 50.0), 2500.0),
            );
            let mut uv = project(&plane, &gt);
            for m in &mut uv {
                m.x += rng.normal();
                m.y += rng.normal();
            }
            let s = epnp(&plane, &uv, &k, &EpnpConfig::default()).unwrap();
            if rotation_error_deg(&s.pose.cam_r_obj, &gt.cam_r_obj) > 20.0 {
                flips += 1;
            }
            worst_rmse = worst_rmse.max(s.reprojection_rmse_px);
        }
        // Measured: 24 of 40.
        assert!((12..=36).contains(&flips), "{flips} of 40 mirrored");
        assert!(worst_rmse < 2.0);
    }

    /// Nearly coplanar points (a box 1e-3 as thick as it is wide,
    /// λ₃/λ₁ = 1e-6, above the planar threshold) go through the general
    /// branch and stay exact, with or without refinement.
    #[test]
    fn nearly_coplanar_points_use_the_general_branch() {
        let bbox = Bbox3::from_extents([-50.0, -50.0, -0.05], [100.0, 100.0, 0.1]).unwrap();
        let c = bbox.corners();
        assert!(!choose_control_points(&c).unwrap().planar);
        let k = k_linemod();
        for gt in [
            pose((0.3, -0.4, 2.4), (12.0, -40.0, 900.0)),
            pose((2.5, 0.1, 0.2), (-100.0, 90.0, 500.0)),
            pose((-0.5, 0.6, -2.0), (60.0, 10.0, 1400.0)),
        ] {
            let uv = project(&c, &gt);
            for cfg in [EpnpConfig::default(), EpnpConfig::default().refine(false)] {
                let s = epnp(&c, &uv, &k, &cfg).unwrap();
                assert!(
                    rotation_error_deg(&s.pose.cam_r_obj, &gt.cam_r_obj) < 1e-6,
                    "{s:?}"
                );
            }
        }
    }

    /// Limitation "fewer than four distinct points": a duplicated point gives
    /// an exact reprojection without an error, and the pose is one of P3P's.
    #[test]
    fn limitation_duplicate_point_is_not_detected() {
        let p = [
            Point3::new(-40.0, 10.0, 5.0),
            Point3::new(30.0, -20.0, 15.0),
            Point3::new(5.0, 35.0, -25.0),
            Point3::new(5.0, 35.0, -25.0),
        ];
        let gt = pose((0.3, -1.1, 2.4), (12.0, -40.0, 600.0));
        let uv = project(&p, &gt);
        let s = epnp(&p, &uv, &k_linemod(), &EpnpConfig::default()).unwrap();
        assert!(s.planar, "three distinct points are coplanar");
        assert!(s.reprojection_rmse_px < 1e-6, "{s:?}");
    }
}
