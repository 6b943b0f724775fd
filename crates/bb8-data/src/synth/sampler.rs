//! Random object poses for synthetic training images (paper §3.5): viewpoints
//! over the viewing sphere, an in-plane rotation and a distance range.
//!
//! A pose is built as "camera on a sphere around the object, looking at its
//! origin": the camera centre in the object frame is `c = d · v` for a unit
//! viewing direction `v`, the optical axis points from `c` to the origin,
//! and the camera is then rolled by the in-plane angle about that axis.
//! The object is finally placed at a chosen image position at depth `d`,
//! which shifts it off the principal point without changing its rotation.

use bb8_core::nalgebra::{Matrix3, Point2, Rotation3, Unit, Vector3};
use bb8_core::{Intrinsics, ObjToCam};

use super::rng::Pcg32;

/// LM-O test poses lie between about 300 mm and 1500 mm from the camera.
pub const LMO_DISTANCE_RANGE_MM: (f64, f64) = (300.0, 1500.0);

/// Largest in-plane roll of the LM-O prior \[rad\] (45°): LINEMOD scenes
/// were filmed with a hand-held camera kept roughly upright around objects
/// standing on a table, so the object's up axis stays near the image's.
pub const LMO_MAX_ROLL_RAD: f64 = core::f64::consts::FRAC_PI_4;

/// Which part of the viewing sphere the camera may be on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewSphere {
    /// Every direction.
    Full,
    /// Directions with a non-negative component along the object's `+z`
    /// (objects that stand on a table and are never seen from below).
    UpperHemisphere,
}

/// How distances are drawn from [`PoseSamplerConfig::distance_mm`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DistanceLaw {
    /// Uniform in inverse distance: apparent sizes are uniform, so half of
    /// the samples of 300–1500 mm are nearer than 500 mm.
    UniformSize,
    /// Uniform in distance: as many far views as near ones (a hand-held
    /// camera around a table, mostly about a metre away).
    UniformDepth,
}

/// How to draw poses.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct PoseSamplerConfig {
    /// Part of the sphere the viewpoints come from.
    pub sphere: ViewSphere,
    /// Camera-to-object distance range \[mm\].
    pub distance_mm: (f64, f64),
    /// How distances are spread over that range.
    pub distance_law: DistanceLaw,
    /// Largest in-plane roll of the camera about its optical axis \[rad\];
    /// π gives any roll.
    pub max_inplane_rad: f64,
}

impl Default for PoseSamplerConfig {
    fn default() -> Self {
        Self {
            sphere: ViewSphere::Full,
            distance_mm: LMO_DISTANCE_RANGE_MM,
            distance_law: DistanceLaw::UniformSize,
            max_inplane_rad: core::f64::consts::PI,
        }
    }
}

impl PoseSamplerConfig {
    /// The LM-O prior: objects stand on a table (model `+z` up, as in the
    /// LINEMOD models), so the camera is on the upper hemisphere, rolled at
    /// most [`LMO_MAX_ROLL_RAD`], at [`LMO_DISTANCE_RANGE_MM`] drawn uniformly
    /// in depth (LINEMOD was filmed around a table from about a metre; the
    /// uniform-size law put half the training objects nearer than 500 mm and
    /// made the segmentation weakest on the small far objects of the test
    /// frames). A smaller pose range than the full sphere is much easier to
    /// learn from scratch.
    pub fn lmo() -> Self {
        Self {
            sphere: ViewSphere::UpperHemisphere,
            distance_mm: LMO_DISTANCE_RANGE_MM,
            distance_law: DistanceLaw::UniformDepth,
            max_inplane_rad: LMO_MAX_ROLL_RAD,
        }
    }

    /// Sets the viewing sphere.
    #[must_use]
    pub fn sphere(mut self, sphere: ViewSphere) -> Self {
        self.sphere = sphere;
        self
    }

    /// Sets the distance range \[mm\].
    #[must_use]
    pub fn distance_mm(mut self, near_mm: f64, far_mm: f64) -> Self {
        self.distance_mm = (near_mm, far_mm);
        self
    }

    /// Sets how distances are spread over the range.
    #[must_use]
    pub fn distance_law(mut self, law: DistanceLaw) -> Self {
        self.distance_law = law;
        self
    }

    /// Sets the largest in-plane roll \[rad\].
    #[must_use]
    pub fn max_inplane_rad(mut self, max_inplane_rad: f64) -> Self {
        self.max_inplane_rad = max_inplane_rad;
        self
    }

    /// Checks that the distances are finite and 0 < near ≤ far and the roll
    /// is finite and non-negative; returns a sentence naming the problem.
    pub fn validate(&self) -> Result<(), &'static str> {
        let (near, far) = self.distance_mm;
        if !(near.is_finite() && far.is_finite()) || near <= 0.0 || near > far {
            return Err("distance range must satisfy 0 < near <= far (mm)");
        }
        if !self.max_inplane_rad.is_finite() || self.max_inplane_rad < 0.0 {
            return Err("in-plane rotation range must be finite and >= 0");
        }
        Ok(())
    }
}

/// The rotation of a camera at `dir_obj` (unit vector from the object origin
/// to the camera, object frame) that looks at the object origin, rolled by
/// `inplane_rad` about its optical axis.
pub fn look_at_rotation(dir_obj: &Unit<Vector3<f64>>, inplane_rad: f64) -> Rotation3<f64> {
    // Camera axes expressed in the object frame: z_c looks at the origin.
    let z_c = -dir_obj.into_inner();
    // A reference "up" that is not parallel to the optical axis.
    let up = if z_c.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    // Image v grows downwards, so y_c points along −up projected: with
    // x_c = z_c × up, y_c = z_c × x_c = −up + (up · z_c) z_c. (Until session
    // 8 this was up × z_c, which put the object's up axis pointing down the
    // image: every LM-O training view was upside down next to the real ones.)
    let x_c = z_c.cross(&up).normalize();
    let y_c = z_c.cross(&x_c);
    // Rows of cam_R_obj are the camera axes in object coordinates.
    let r = Matrix3::from_rows(&[x_c.transpose(), y_c.transpose(), z_c.transpose()]);
    let roll = Rotation3::from_axis_angle(&Vector3::z_axis(), inplane_rad);
    roll * Rotation3::from_matrix_unchecked(r)
}

/// Places an object with rotation `cam_r_obj` so that its origin projects to
/// `uv_px` at depth `z_mm`.
pub fn place_at(
    cam_r_obj: Rotation3<f64>,
    uv_px: &Point2<f64>,
    z_mm: f64,
    k: &Intrinsics,
) -> ObjToCam {
    let n = k.normalize(uv_px);
    ObjToCam::new(cam_r_obj, Vector3::new(n.x * z_mm, n.y * z_mm, z_mm))
}

/// Draws object rotations and distances.
#[derive(Debug, Clone)]
pub struct PoseSampler {
    cfg: PoseSamplerConfig,
}

impl PoseSampler {
    /// A sampler for a validated config.
    pub fn new(cfg: PoseSamplerConfig) -> Result<Self, &'static str> {
        cfg.validate()?;
        Ok(Self { cfg })
    }

    /// The config.
    pub fn config(&self) -> &PoseSamplerConfig {
        &self.cfg
    }

    /// A random viewing direction (object frame, from the origin to the camera).
    pub fn view_direction(&self, rng: &mut Pcg32) -> Unit<Vector3<f64>> {
        let v = rng.unit_vector();
        match self.cfg.sphere {
            ViewSphere::Full => v,
            ViewSphere::UpperHemisphere if v.z < 0.0 => {
                Unit::new_unchecked(Vector3::new(v.x, v.y, -v.z))
            }
            ViewSphere::UpperHemisphere => v,
        }
    }

    /// A random distance \[mm\] between the configured bounds, spread as
    /// [`PoseSamplerConfig::distance_law`] says.
    pub fn distance_mm(&self, rng: &mut Pcg32) -> f64 {
        let (near, far) = self.cfg.distance_mm;
        match self.cfg.distance_law {
            DistanceLaw::UniformSize => 1.0 / rng.uniform(1.0 / far, 1.0 / near),
            DistanceLaw::UniformDepth => rng.uniform(near, far),
        }
    }

    /// A random rotation: a viewpoint and an in-plane roll.
    pub fn rotation(&self, rng: &mut Pcg32) -> Rotation3<f64> {
        let dir = self.view_direction(rng);
        let roll = rng.uniform(-self.cfg.max_inplane_rad, self.cfg.max_inplane_rad);
        look_at_rotation(&dir, roll)
    }

    /// A random pose whose origin projects to `uv_px`.
    pub fn pose_at(&self, rng: &mut Pcg32, uv_px: &Point2<f64>, k: &Intrinsics) -> ObjToCam {
        let r = self.rotation(rng);
        let d = self.distance_mm(rng);
        place_at(r, uv_px, d, k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bb8_core::nalgebra::Point3;

    fn k() -> Intrinsics {
        Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap()
    }

    #[test]
    fn look_at_puts_the_origin_on_the_optical_axis() {
        let mut rng = Pcg32::new(5, 0);
        for _ in 0..200 {
            let dir = rng.unit_vector();
            let r = look_at_rotation(&dir, rng.uniform(-3.0, 3.0));
            let pose = ObjToCam::new(r, -(r * (dir.into_inner() * 800.0)));
            let o = pose.transform_point(&Point3::origin());
            assert!(o.x.abs() < 1e-9 && o.y.abs() < 1e-9 && (o.z - 800.0).abs() < 1e-9);
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn unrolled_cameras_see_the_up_axis_pointing_up_the_image() {
        // A camera beside or above the object, not rolled: the object's +z
        // (up when it stands on a table) goes up the image (−v), as in LM-O.
        let mut rng = Pcg32::new(8, 0);
        for _ in 0..200 {
            let d = rng.unit_vector().into_inner();
            let dir = Unit::new_normalize(Vector3::new(d.x, d.y, 0.8 * d.z.abs()));
            if dir.z >= 0.9 {
                continue; // Nearly overhead: the reference "up" is the x axis.
            }
            let r = look_at_rotation(&dir, 0.0);
            let up_cam = r * Vector3::z();
            assert!(
                up_cam.y < 0.0,
                "{dir:?}: up axis {up_cam:?} in the camera frame"
            );
            // No sideways lean: the up axis stays in the camera's y-z plane.
            assert!(up_cam.x.abs() < 1e-12, "{up_cam:?}");
        }
        // Rolled by +30° about the optical axis (x towards y), a level view's
        // up axis (0, −1, 0) turns to (sin 30°, −cos 30°, 0).
        let dir = Unit::new_normalize(Vector3::new(1.0, 0.0, 0.0));
        let roll = 30f64.to_radians();
        let up_cam = look_at_rotation(&dir, roll) * Vector3::z();
        assert!(
            (up_cam - Vector3::new(roll.sin(), -roll.cos(), 0.0)).norm() < 1e-12,
            "{up_cam:?}"
        );
    }

    #[test]
    fn upper_hemisphere_sees_from_above() {
        let s = PoseSampler::new(PoseSamplerConfig::default().sphere(ViewSphere::UpperHemisphere))
            .unwrap();
        let mut rng = Pcg32::new(2, 0);
        for _ in 0..500 {
            let pose = s.pose_at(&mut rng, &Point2::new(k().cx, k().cy), &k());
            assert!(pose.camera_center_obj().z >= -1e-9);
        }
    }

    #[test]
    fn placed_origin_projects_where_asked_at_distances_in_range() {
        let s = PoseSampler::new(PoseSamplerConfig::default()).unwrap();
        let mut rng = Pcg32::new(11, 0);
        for _ in 0..500 {
            let uv = Point2::new(rng.uniform(0.0, 640.0), rng.uniform(0.0, 480.0));
            let pose = s.pose_at(&mut rng, &uv, &k());
            let p = k()
                .project(&pose.transform_point(&Point3::origin()))
                .unwrap();
            assert!((p - uv).norm() < 1e-9);
            let z = pose.cam_t_obj.z;
            assert!((300.0..=1500.0).contains(&z));
        }
    }

    #[test]
    fn distance_laws_put_the_median_where_they_say() {
        let median = |law| {
            let s = PoseSampler::new(PoseSamplerConfig::default().distance_law(law)).unwrap();
            let mut rng = Pcg32::new(5, 0);
            let mut d: Vec<f64> = (0..2001).map(|_| s.distance_mm(&mut rng)).collect();
            assert!(d.iter().all(|z| (300.0..=1500.0).contains(z)));
            d.sort_by(f64::total_cmp);
            d[1000]
        };
        // Uniform size: the median of 1/d is the mid-point of 1/1500..1/300.
        assert!((median(DistanceLaw::UniformSize) - 500.0).abs() < 25.0);
        assert!((median(DistanceLaw::UniformDepth) - 900.0).abs() < 40.0);
    }

    #[test]
    fn bad_configs_are_rejected() {
        assert!(PoseSampler::new(PoseSamplerConfig::default().distance_mm(0.0, 10.0)).is_err());
        assert!(PoseSampler::new(PoseSamplerConfig::default().distance_mm(20.0, 10.0)).is_err());
        assert!(
            PoseSampler::new(PoseSamplerConfig::default().distance_mm(f64::NAN, 10.0)).is_err()
        );
        assert!(PoseSampler::new(PoseSamplerConfig::default().max_inplane_rad(-1.0)).is_err());
    }
}
