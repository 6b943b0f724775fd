//! EPnP properties on random problems (proptest, fixed seed) and one test per
//! error of its input checks.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use bb8_core::epnp::{epnp, epnp_corners, EpnpConfig};
use bb8_core::nalgebra::{Matrix3, Point2, Point3, Rotation3, Vector3};
use bb8_core::{project_into, rotation_error_deg, Bbox3, GeomError, Intrinsics, ObjToCam};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// Agreement of poses recovered from exact projections [deg], [mm], [px].
const ROT_TOL_DEG: f64 = 1e-6;
const T_TOL_REL: f64 = 1e-8;
const REPROJ_TOL_PX: f64 = 1e-6;

fn k() -> Intrinsics {
    Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap()
}

fn config() -> Config {
    Config {
        cases: 256,
        rng_seed: RngSeed::Fixed(0x00b8_e9a9),
        failure_persistence: None,
        ..Config::default()
    }
}

/// A random pose with the object origin in front of the camera, as in
/// `testdata/pnp` (t in mm).
fn pose() -> impl Strategy<Value = ObjToCam> {
    (
        prop::array::uniform3(-1.0f64..1.0),
        0.0f64..core::f64::consts::PI,
        -150.0f64..150.0,
        -120.0f64..120.0,
        350.0f64..1500.0,
    )
        .prop_filter("axis", |(a, ..)| Vector3::from(*a).norm() > 1e-3)
        .prop_map(|(a, angle, x, y, z)| {
            let axis = Vector3::from(a).normalize();
            ObjToCam::new(
                Rotation3::from_scaled_axis(axis * angle),
                Vector3::new(x, y, z),
            )
        })
}

/// The eigenvalues of the points' covariance, descending.
fn spread(p: &[Point3<f64>]) -> [f64; 3] {
    let c = p.iter().fold(Vector3::zeros(), |s, q| s + q.coords) / p.len() as f64;
    let cov = p.iter().fold(Matrix3::zeros(), |s, q| {
        s + (q.coords - c) * (q.coords - c).transpose()
    });
    let mut e: Vec<f64> = cov.symmetric_eigenvalues().iter().copied().collect();
    e.sort_by(|a, b| b.total_cmp(a));
    [e[0], e[1], e[2]]
}

fn points(
    n: std::ops::RangeInclusive<usize>,
    half_mm: f64,
) -> impl Strategy<Value = Vec<Point3<f64>>> {
    prop::collection::vec(prop::array::uniform3(-half_mm..half_mm), n)
        .prop_map(|v| v.into_iter().map(Point3::from).collect())
}

fn planar_points(n: std::ops::RangeInclusive<usize>) -> impl Strategy<Value = Vec<Point3<f64>>> {
    prop::collection::vec(prop::array::uniform2(-80.0f64..80.0), n)
        .prop_map(|v| v.into_iter().map(|[x, y]| Point3::new(x, y, 0.0)).collect())
}

/// project → epnp → the same pose and the same pixels.
fn round_trip(p_obj: &[Point3<f64>], gt: &ObjToCam, cfg: &EpnpConfig) -> Result<(), TestCaseError> {
    let k = k();
    let mut uv = vec![Point2::origin(); p_obj.len()];
    // Every point in front of the camera.
    prop_assume!(project_into(p_obj, gt, &k, &mut uv).is_ok());
    prop_assume!(p_obj.iter().all(|p| gt.transform_point(p).z > 50.0));
    let s = epnp(p_obj, &uv, &k, cfg).map_err(|e| TestCaseError::fail(format!("{e}")))?;
    let e = rotation_error_deg(&s.pose.cam_r_obj, &gt.cam_r_obj);
    prop_assert!(e < ROT_TOL_DEG, "rotation {e}° ({s:?})");
    let dt = (s.pose.cam_t_obj - gt.cam_t_obj).norm();
    prop_assert!(
        dt < T_TOL_REL * gt.cam_t_obj.norm() + 1e-9,
        "translation {dt} mm"
    );
    let mut uv2 = vec![Point2::origin(); p_obj.len()];
    project_into(p_obj, &s.pose, &k, &mut uv2).unwrap();
    let worst = uv
        .iter()
        .zip(&uv2)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    prop_assert!(worst < REPROJ_TOL_PX, "reprojection {worst} px");
    prop_assert!(s.reprojection_rmse_px < REPROJ_TOL_PX);
    Ok(())
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn recovers_random_poses_of_random_clouds(gt in pose(), p in points(4..=40, 60.0)) {
        // Well spread in 3D: thickness ≥ 3 % of the extent.
        let e = spread(&p);
        prop_assume!(e[1] > 1e-2 * e[0] && e[2] > 1e-3 * e[0]);
        round_trip(&p, &gt, &EpnpConfig::default())?;
    }

    #[test]
    fn recovers_random_poses_of_four_points_without_refinement(gt in pose(), p in points(4..=4, 60.0)) {
        let e = spread(&p);
        prop_assume!(e[1] > 1e-2 * e[0] && e[2] > 1e-3 * e[0]);
        round_trip(&p, &gt, &EpnpConfig::default().refine(false))?;
    }

    #[test]
    fn recovers_random_poses_of_planar_sets(gt in pose(), p in planar_points(4..=30)) {
        let e = spread(&p);
        prop_assume!(e[1] > 1e-2 * e[0]);
        round_trip(&p, &gt, &EpnpConfig::default())?;
    }

    #[test]
    fn recovers_random_poses_of_random_boxes(
        gt in pose(),
        size in prop::array::uniform3(20.0f64..200.0),
        offset in prop::array::uniform3(-20.0f64..20.0),
    ) {
        let half = Vector3::from(size) * 0.5;
        let min = Vector3::from(offset) - half;
        let b = Bbox3::from_extents([min.x, min.y, min.z], size).unwrap();
        let c = b.corners();
        round_trip(&c, &gt, &EpnpConfig::default())?;
        // The corners convenience is the same call.
        let mut uv = [Point2::origin(); 8];
        if project_into(&c, &gt, &k(), &mut uv).is_ok() {
            prop_assert_eq!(
                epnp_corners(&c, &uv, &k(), &EpnpConfig::default()).ok(),
                epnp(&c, &uv, &k(), &EpnpConfig::default()).ok()
            );
        }
    }

    /// Noise: refinement never ends above the closed form, the result is
    /// finite and in front of the camera.
    #[test]
    fn noisy_problems_give_finite_poses_in_front(
        gt in pose(),
        p in points(6..=30, 60.0),
        noise in prop::collection::vec(prop::array::uniform2(-3.0f64..3.0), 30),
    ) {
        let e = spread(&p);
        prop_assume!(e[1] > 1e-2 * e[0] && e[2] > 1e-3 * e[0]);
        let k = k();
        let mut uv = vec![Point2::origin(); p.len()];
        prop_assume!(project_into(&p, &gt, &k, &mut uv).is_ok());
        for (m, d) in uv.iter_mut().zip(&noise) {
            m.x += d[0];
            m.y += d[1];
        }
        let s = epnp(&p, &uv, &k, &EpnpConfig::default()).unwrap();
        prop_assert!(s.pose.is_finite());
        prop_assert!(s.reprojection_rmse_px <= s.closed_form_rmse_px + 1e-12);
        prop_assert!(p.iter().all(|q| s.pose.transform_point(q).z > 0.0));
    }
}

fn box_problem() -> ([Point3<f64>; 8], [Point2<f64>; 8]) {
    let c = Bbox3::from_extents([-40.0; 3], [80.0; 3])
        .unwrap()
        .corners();
    let gt = ObjToCam::new(
        Rotation3::from_euler_angles(0.3, -0.4, 1.2),
        Vector3::new(10.0, -20.0, 800.0),
    );
    let mut uv = [Point2::origin(); 8];
    project_into(&c, &gt, &k(), &mut uv).unwrap();
    (c, uv)
}

#[test]
fn too_few_points() {
    let (c, uv) = box_problem();
    let cfg = EpnpConfig::default();
    for n in 0..4 {
        assert_eq!(
            epnp(&c[..n], &uv[..n], &k(), &cfg),
            Err(GeomError::TooFewPoints { needed: 4, got: n })
        );
    }
}

#[test]
fn mismatched_lengths() {
    let (c, uv) = box_problem();
    assert_eq!(
        epnp(&c, &uv[..7], &k(), &EpnpConfig::default()),
        Err(GeomError::LengthMismatch { obj: 8, img: 7 })
    );
}

#[test]
fn non_finite_inputs() {
    let (c, uv) = box_problem();
    let cfg = EpnpConfig::default();
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut c2 = c;
        c2[3].y = v;
        assert_eq!(epnp(&c2, &uv, &k(), &cfg), Err(GeomError::NonFinite));
        let mut uv2 = uv;
        uv2[6].x = v;
        assert_eq!(epnp(&c, &uv2, &k(), &cfg), Err(GeomError::NonFinite));
    }
}

#[test]
fn coincident_and_collinear_points() {
    let (_, uv) = box_problem();
    let cfg = EpnpConfig::default();
    let same = [Point3::new(5.0, -3.0, 2.0); 8];
    assert_eq!(epnp(&same, &uv, &k(), &cfg), Err(GeomError::Degenerate));
    let line: [Point3<f64>; 8] =
        std::array::from_fn(|i| Point3::new(i as f64 * 10.0, 5.0 - i as f64, 2.0 * i as f64));
    assert_eq!(epnp(&line, &uv, &k(), &cfg), Err(GeomError::Degenerate));
}

#[test]
fn bad_intrinsics() {
    let (c, uv) = box_problem();
    let cfg = EpnpConfig::default();
    for bad in [
        Intrinsics { fx: 0.0, ..k() },
        Intrinsics { fy: -1.0, ..k() },
        Intrinsics {
            cx: f64::NAN,
            ..k()
        },
    ] {
        assert_eq!(epnp(&c, &uv, &bad, &cfg), Err(GeomError::BadIntrinsics));
    }
}

/// An object that straddles the camera plane: the pixels of its points behind
/// the camera are what the pinhole formula gives for z < 0. EPnP recovers
/// that configuration exactly, and it is not a valid pose.
#[test]
fn solution_behind_the_camera() {
    let c = Bbox3::from_extents([-50.0; 3], [100.0; 3])
        .unwrap()
        .corners();
    let gt = ObjToCam::new(
        Rotation3::from_euler_angles(0.2, 0.3, 0.1),
        Vector3::new(0.0, 0.0, 20.0),
    );
    let kk = k();
    let uv = c.map(|p| kk.project_unchecked(&gt.transform_point(&p)));
    assert!(c.iter().any(|p| gt.transform_point(p).z < 0.0));
    for cfg in [EpnpConfig::default(), EpnpConfig::default().refine(false)] {
        assert_eq!(epnp(&c, &uv, &kk, &cfg), Err(GeomError::BehindCamera));
    }
}

#[test]
fn bad_tolerances() {
    let (c, uv) = box_problem();
    for cfg in [
        EpnpConfig::default().lm_step_tol(-1e-3),
        EpnpConfig::default().lm_cost_tol(f64::INFINITY),
    ] {
        assert_eq!(epnp(&c, &uv, &k(), &cfg), Err(GeomError::OutOfRange));
    }
}

/// Garbage pixels (all the same point) on a valid box still give a finite
/// pose or an error, never a NaN.
#[test]
fn garbage_pixels_never_give_nan() {
    let (c, _) = box_problem();
    for uv in [[Point2::new(320.0, 240.0); 8], [Point2::new(0.0, 0.0); 8]] {
        match epnp(&c, &uv, &k(), &EpnpConfig::default()) {
            Ok(s) => assert!(s.pose.is_finite() && s.reprojection_rmse_px.is_finite()),
            Err(e) => assert!(
                matches!(e, GeomError::Degenerate | GeomError::BehindCamera),
                "{e}"
            ),
        }
    }
}
