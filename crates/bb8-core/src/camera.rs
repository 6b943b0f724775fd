//! Pinhole camera intrinsics (OpenCV / BOP convention, no distortion).
//!
//! The camera looks along +z; image `u` grows to the right and `v` down, in
//! pixels, with the centre of the top-left pixel at (0, 0):
//! `u = fx · x / z + cx`, `v = fy · y / z + cy` for a camera-frame point
//! (x, y, z) in millimetres.

use nalgebra::{Matrix3, Point2, Point3};

use crate::GeomError;

/// Pinhole intrinsics: focal lengths and principal point, all in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along u \[px\].
    pub fx: f64,
    /// Focal length along v \[px\].
    pub fy: f64,
    /// Principal point u \[px\].
    pub cx: f64,
    /// Principal point v \[px\].
    pub cy: f64,
}

impl Intrinsics {
    /// Builds validated intrinsics: focal lengths finite and > 0, centre finite.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self, GeomError> {
        let k = Self { fx, fy, cx, cy };
        k.validate()?;
        Ok(k)
    }

    /// Reads intrinsics from a row-major 3×3 `K` (BOP `cam_K`), checking that it
    /// has the pinhole form `[fx 0 cx; 0 fy cy; 0 0 1]` (skew must be 0).
    pub fn from_k_row_major(k: &[f64; 9]) -> Result<Self, GeomError> {
        if k.iter().any(|v| !v.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        const K_FORM_TOL: f64 = 1e-9;
        let off = [k[1], k[3], k[6], k[7]];
        if off.iter().any(|v| crate::math::abs(*v) > K_FORM_TOL)
            || crate::math::abs(k[8] - 1.0) > K_FORM_TOL
        {
            return Err(GeomError::BadIntrinsics);
        }
        Self::new(k[0], k[4], k[2], k[5])
    }

    /// Checks that the focal lengths are finite and positive and the centre finite.
    pub fn validate(&self) -> Result<(), GeomError> {
        let ok = self.fx.is_finite()
            && self.fy.is_finite()
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0;
        if ok {
            Ok(())
        } else {
            Err(GeomError::BadIntrinsics)
        }
    }

    /// The 3×3 camera matrix `K`.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Projects a camera-frame point \[mm\] to pixels, without checks: the caller
    /// guarantees `p_cam.z > 0`. Used in inner loops after validation.
    #[inline]
    pub fn project_unchecked(&self, p_cam: &Point3<f64>) -> Point2<f64> {
        let inv_z = 1.0 / p_cam.z;
        Point2::new(
            self.fx * p_cam.x * inv_z + self.cx,
            self.fy * p_cam.y * inv_z + self.cy,
        )
    }

    /// Projects a camera-frame point \[mm\] to pixels.
    ///
    /// Errors: [`GeomError::NonFinite`] for a non-finite point,
    /// [`GeomError::BehindCamera`] when `z ≤ 0`.
    ///
    /// # Example
    /// ```
    /// # use bb8_core::Intrinsics;
    /// # use nalgebra::Point3;
    /// let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0).unwrap();
    /// let uv = k.project(&Point3::new(10.0, -20.0, 1000.0)).unwrap();
    /// assert!((uv.x - 325.0).abs() < 1e-12 && (uv.y - 230.0).abs() < 1e-12);
    /// ```
    pub fn project(&self, p_cam: &Point3<f64>) -> Result<Point2<f64>, GeomError> {
        if !(p_cam.x.is_finite() && p_cam.y.is_finite() && p_cam.z.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        if p_cam.z <= 0.0 {
            return Err(GeomError::BehindCamera);
        }
        Ok(self.project_unchecked(p_cam))
    }

    /// Normalised image coordinates `((u − cx)/fx, (v − cy)/fy)` of a pixel.
    #[inline]
    pub fn normalize(&self, uv: &Point2<f64>) -> Point2<f64> {
        Point2::new((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy)
    }

    /// Back-projects a pixel at depth `z_mm` (> 0) to the camera-frame point \[mm\].
    ///
    /// # Example
    /// ```
    /// # use bb8_core::Intrinsics;
    /// # use nalgebra::Point2;
    /// let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0).unwrap();
    /// let p = k.unproject(&Point2::new(325.0, 230.0), 1000.0).unwrap();
    /// assert!((p.x - 10.0).abs() < 1e-9 && (p.y + 20.0).abs() < 1e-9);
    /// ```
    pub fn unproject(&self, uv: &Point2<f64>, z_mm: f64) -> Result<Point3<f64>, GeomError> {
        if !(uv.x.is_finite() && uv.y.is_finite() && z_mm.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        if z_mm <= 0.0 {
            return Err(GeomError::BehindCamera);
        }
        let n = self.normalize(uv);
        Ok(Point3::new(n.x * z_mm, n.y * z_mm, z_mm))
    }

    /// The intrinsics of a crop: the window whose top-left pixel is at
    /// `(u0, v0)` of this image, scaled by `scale` (output px per input px).
    ///
    /// A pixel `u` of the image maps to `(u − u0) · scale` of the window, so
    /// pixel centres are kept at integer coordinates when `scale == 1`.
    pub fn crop(&self, u0: f64, v0: f64, scale: f64) -> Result<Self, GeomError> {
        if !(u0.is_finite() && v0.is_finite() && scale.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        if scale <= 0.0 {
            return Err(GeomError::OutOfRange);
        }
        Self::new(
            self.fx * scale,
            self.fy * scale,
            (self.cx - u0) * scale,
            (self.cy - v0) * scale,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_focal_lengths() {
        assert_eq!(
            Intrinsics::new(0.0, 1.0, 0.0, 0.0),
            Err(GeomError::BadIntrinsics)
        );
        assert_eq!(
            Intrinsics::new(1.0, -1.0, 0.0, 0.0),
            Err(GeomError::BadIntrinsics)
        );
        assert_eq!(
            Intrinsics::new(f64::NAN, 1.0, 0.0, 0.0),
            Err(GeomError::BadIntrinsics)
        );
        assert_eq!(
            Intrinsics::new(1.0, 1.0, f64::INFINITY, 0.0),
            Err(GeomError::BadIntrinsics)
        );
    }

    #[test]
    fn project_unproject_round_trip() {
        let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap();
        let p = Point3::new(31.0, -12.5, 812.0);
        let uv = k.project(&p).unwrap();
        let q = k.unproject(&uv, p.z).unwrap();
        assert!((p - q).norm() < 1e-9);
    }

    #[test]
    fn project_rejects_behind_and_nan() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0).unwrap();
        assert_eq!(
            k.project(&Point3::new(0.0, 0.0, 0.0)),
            Err(GeomError::BehindCamera)
        );
        assert_eq!(
            k.project(&Point3::new(0.0, 0.0, -5.0)),
            Err(GeomError::BehindCamera)
        );
        assert_eq!(
            k.project(&Point3::new(f64::NAN, 0.0, 5.0)),
            Err(GeomError::NonFinite)
        );
    }

    #[test]
    fn k_matrix_form_is_checked() {
        let good = [
            572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0,
        ];
        let k = Intrinsics::from_k_row_major(&good).unwrap();
        assert_eq!(k.fx, 572.4114);
        let mut skew = good;
        skew[1] = 0.5;
        assert_eq!(
            Intrinsics::from_k_row_major(&skew),
            Err(GeomError::BadIntrinsics)
        );
    }

    #[test]
    fn crop_moves_the_principal_point() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0).unwrap();
        let p = Point3::new(10.0, 20.0, 700.0);
        let c = k.crop(100.0, 50.0, 2.0).unwrap();
        let uv = k.project(&p).unwrap();
        let w = c.project(&p).unwrap();
        assert!(((uv.x - 100.0) * 2.0 - w.x).abs() < 1e-9);
        assert!(((uv.y - 50.0) * 2.0 - w.y).abs() < 1e-9);
    }
}
