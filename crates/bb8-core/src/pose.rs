//! Rigid object poses, model-to-camera as in BOP: `x_cam = R · x_obj + t`,
//! lengths in millimetres.

use nalgebra::{Matrix3, Point3, Rotation3, Unit, UnitQuaternion, Vector3};

use crate::{math, GeomError};

/// Tolerance on ‖RᵀR − I‖ (max abs entry) and |det R − 1| for a matrix to be
/// accepted as a rotation. BOP files store R with 8–9 significant digits.
pub const ROTATION_TOL: f64 = 1e-5;

/// A rigid transform that maps object-frame points \[mm\] to camera-frame
/// points \[mm\]: `p_cam = cam_r_obj · p_obj + cam_t_obj`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjToCam {
    /// Rotation from the object frame to the camera frame.
    pub cam_r_obj: Rotation3<f64>,
    /// Position of the object origin in the camera frame \[mm\].
    pub cam_t_obj: Vector3<f64>,
}

impl Default for ObjToCam {
    fn default() -> Self {
        Self::identity()
    }
}

impl ObjToCam {
    /// The identity pose (object frame = camera frame).
    pub fn identity() -> Self {
        Self {
            cam_r_obj: Rotation3::identity(),
            cam_t_obj: Vector3::zeros(),
        }
    }

    /// Builds a pose from a rotation and a translation \[mm\].
    pub fn new(cam_r_obj: Rotation3<f64>, cam_t_obj: Vector3<f64>) -> Self {
        Self {
            cam_r_obj,
            cam_t_obj,
        }
    }

    /// Builds a pose from a row-major 3×3 rotation (BOP `cam_R_m2c`) and a
    /// translation \[mm\] (BOP `cam_t_m2c`).
    ///
    /// The matrix must be a rotation to within [`ROTATION_TOL`]; it is then
    /// re-orthonormalised exactly (nearest rotation in the Frobenius sense).
    pub fn from_row_major(r: &[f64; 9], t_mm: &[f64; 3]) -> Result<Self, GeomError> {
        if r.iter().chain(t_mm.iter()).any(|v| !v.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        let m = Matrix3::from_row_slice(r);
        Ok(Self::new(
            rotation_from_matrix(&m, ROTATION_TOL)?,
            Vector3::from_row_slice(t_mm),
        ))
    }

    /// The rotation as a row-major array (BOP `cam_R_m2c` order).
    pub fn r_row_major(&self) -> [f64; 9] {
        let m = self.cam_r_obj.matrix();
        [
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
        ]
    }

    /// Builds a pose from an exponential map (axis × angle \[rad\], object to
    /// camera) and a translation \[mm\].
    pub fn from_exp_map(e: &Vector3<f64>, t_mm: &Vector3<f64>) -> Result<Self, GeomError> {
        if !(e.iter().chain(t_mm.iter()).all(|v| v.is_finite())) {
            return Err(GeomError::NonFinite);
        }
        Ok(Self::new(Rotation3::from_scaled_axis(*e), *t_mm))
    }

    /// The exponential map (axis × angle \[rad\], angle in [0, π]) of the rotation.
    pub fn exp_map(&self) -> Vector3<f64> {
        rotation_to_exp_map(&self.cam_r_obj)
    }

    /// The rotation as a unit quaternion.
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&self.cam_r_obj)
    }

    /// Builds a pose from a unit quaternion and a translation \[mm\].
    pub fn from_quaternion(q: &UnitQuaternion<f64>, t_mm: &Vector3<f64>) -> Self {
        Self::new(q.to_rotation_matrix(), *t_mm)
    }

    /// Maps an object-frame point \[mm\] to the camera frame \[mm\].
    #[inline]
    pub fn transform_point(&self, p_obj: &Point3<f64>) -> Point3<f64> {
        self.cam_r_obj * p_obj + self.cam_t_obj
    }

    /// The inverse transform (camera to object), returned in the same type.
    pub fn inverse(&self) -> Self {
        let r_inv = self.cam_r_obj.inverse();
        Self::new(r_inv, -(r_inv * self.cam_t_obj))
    }

    /// Composition `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Self) -> Self {
        Self::new(
            self.cam_r_obj * other.cam_r_obj,
            self.cam_r_obj * other.cam_t_obj + self.cam_t_obj,
        )
    }

    /// The camera centre expressed in the object frame \[mm\]: `−Rᵀ t`.
    pub fn camera_center_obj(&self) -> Point3<f64> {
        Point3::from(-(self.cam_r_obj.inverse() * self.cam_t_obj))
    }

    /// Whether all entries are finite.
    pub fn is_finite(&self) -> bool {
        self.cam_r_obj.matrix().iter().all(|v| v.is_finite())
            && self.cam_t_obj.iter().all(|v| v.is_finite())
    }
}

/// Angle of the relative rotation `R_est R_gtᵀ` \[deg\], in [0, 180].
///
/// Computed as `2·atan2(‖q_v‖, |q_w|)` of the relative quaternion, which is
/// accurate down to 1e-14° (the `acos` form of BOP's `re`, kept in
/// [`crate::metrics`], loses precision below about 1e-6°).
///
/// # Example
/// ```
/// # use bb8_core::rotation_error_deg;
/// # use nalgebra::{Rotation3, Vector3};
/// let a = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3);
/// let b = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.5);
/// assert!((rotation_error_deg(&a, &b) - 0.2f64.to_degrees()).abs() < 1e-9);
/// ```
pub fn rotation_error_deg(r_est: &Rotation3<f64>, r_gt: &Rotation3<f64>) -> f64 {
    let rel = r_est * r_gt.inverse();
    let q = UnitQuaternion::from_rotation_matrix(&rel);
    (2.0 * math::atan2(q.imag().norm(), math::abs(q.w))).to_degrees()
}

/// Translation error ‖t_est − t_gt‖ \[mm\], as BOP's `te`.
pub fn translation_error_mm(t_est: &Vector3<f64>, t_gt: &Vector3<f64>) -> f64 {
    (t_est - t_gt).norm()
}

/// The exponential map (axis × angle \[rad\], angle in [0, π]) of a rotation.
///
/// Robust at angles near 0 and π (computed through the quaternion).
pub fn rotation_to_exp_map(r: &Rotation3<f64>) -> Vector3<f64> {
    let q = UnitQuaternion::from_rotation_matrix(r);
    // Take the quaternion with w ≥ 0 so that the angle lies in [0, π].
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let s = v.norm();
    if s < f64::EPSILON {
        // First-order: angle·axis ≈ 2 v.
        return v * 2.0;
    }
    let angle = 2.0 * math::atan2(s, w);
    v * (angle / s)
}

/// The rotation about the unit `axis` by `angle_rad` (right hand).
pub fn rotation_about(axis: &Unit<Vector3<f64>>, angle_rad: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(axis, angle_rad)
}

/// The nearest rotation to `m` (Frobenius norm), after checking that `m` is a
/// rotation to within `tol` (max abs entry of `mᵀm − I`, and |det − 1|).
pub fn rotation_from_matrix(m: &Matrix3<f64>, tol: f64) -> Result<Rotation3<f64>, GeomError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(GeomError::NonFinite);
    }
    let ortho = (m.transpose() * m - Matrix3::identity()).amax();
    if ortho > tol || math::abs(m.determinant() - 1.0) > tol {
        return Err(GeomError::Degenerate);
    }
    nearest_rotation(m)
}

/// The rotation nearest to any 3×3 matrix in the Frobenius sense (SVD with
/// the sign fix that keeps det = +1). Errors on a non-finite input or a
/// failed decomposition.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Result<Rotation3<f64>, GeomError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(GeomError::NonFinite);
    }
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(GeomError::Degenerate);
    };
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Ok(Rotation3::from_matrix_unchecked(u * d * v_t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_pose() -> ObjToCam {
        ObjToCam::new(
            Rotation3::from_euler_angles(0.3, -1.1, 2.4),
            Vector3::new(12.0, -40.0, 900.0),
        )
    }

    #[test]
    fn inverse_composes_to_identity() {
        let p = sample_pose();
        let id = p.compose(&p.inverse());
        assert!(rotation_error_deg(&id.cam_r_obj, &Rotation3::identity()) < 1e-9);
        assert!(id.cam_t_obj.norm() < 1e-9);
    }

    #[test]
    fn exp_map_round_trip_including_pi() {
        for angle in [
            0.0,
            1e-9,
            0.5,
            3.0,
            core::f64::consts::PI - 1e-9,
            core::f64::consts::PI,
        ] {
            let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
            let r = Rotation3::from_scaled_axis(axis * angle);
            let e = rotation_to_exp_map(&r);
            let r2 = Rotation3::from_scaled_axis(e);
            assert!(rotation_error_deg(&r, &r2) < 1e-6, "angle {angle}");
            assert!(e.norm() <= core::f64::consts::PI + 1e-12);
        }
    }

    #[test]
    fn quaternion_round_trip() {
        let p = sample_pose();
        let q = p.quaternion();
        let p2 = ObjToCam::from_quaternion(&q, &p.cam_t_obj);
        assert!(rotation_error_deg(&p.cam_r_obj, &p2.cam_r_obj) < 1e-9);
    }

    #[test]
    fn row_major_round_trip_and_rejects_non_rotations() {
        let p = sample_pose();
        let r = p.r_row_major();
        let t = [p.cam_t_obj.x, p.cam_t_obj.y, p.cam_t_obj.z];
        let q = ObjToCam::from_row_major(&r, &t).unwrap();
        assert!(rotation_error_deg(&p.cam_r_obj, &q.cam_r_obj) < 1e-9);
        let mut bad = r;
        bad[0] *= 2.0;
        assert_eq!(
            ObjToCam::from_row_major(&bad, &t),
            Err(GeomError::Degenerate)
        );
        // A reflection is not a rotation.
        let refl = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0];
        assert_eq!(
            ObjToCam::from_row_major(&refl, &t),
            Err(GeomError::Degenerate)
        );
        let mut nan = r;
        nan[4] = f64::NAN;
        assert_eq!(
            ObjToCam::from_row_major(&nan, &t),
            Err(GeomError::NonFinite)
        );
    }

    #[test]
    fn errors_hand_computed() {
        let a = Rotation3::identity();
        let b = Rotation3::from_axis_angle(&Vector3::x_axis(), core::f64::consts::FRAC_PI_2);
        assert!((rotation_error_deg(&a, &b) - 90.0).abs() < 1e-9);
        assert_eq!(rotation_error_deg(&b, &b), 0.0);
        let t = translation_error_mm(&Vector3::new(3.0, 4.0, 0.0), &Vector3::zeros());
        assert!((t - 5.0).abs() < 1e-12);
    }

    #[test]
    fn camera_center_maps_to_origin() {
        let p = sample_pose();
        let c = p.camera_center_obj();
        assert!(p.transform_point(&c).coords.norm() < 1e-9);
    }
}
