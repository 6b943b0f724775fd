//! Depth from the located 2D box: an optional last step after EPnP (not in
//! the paper).
//!
//! A regression net that is unsure of the rotation pulls its 8 corner
//! projections towards their mean, so EPnP on them puts the object too far
//! away (on held-out synthetic frames with known boxes, the estimated depth
//! was 0.99–1.06× the truth where the rotation was within 15° and
//! 1.10–1.36× where it was not). The located box (segmentation or known)
//! measures the object's image size independently of the corner net. This
//! step keeps the pose's rotation and the image point its origin projects
//! to, and scales its distance from the camera, `t ← t / s`, which scales
//! the silhouette's image size by about `s` (exactly, for a weak-perspective
//! object), choosing `s` from the box of the projected model vertices (the
//! silhouette's box) and the located box:
//!
//! - [`BoxDepth::Cover`]: `s = max(1, w_loc / w_sil, h_loc / h_sil)`, the
//!   nearest move that makes the silhouette's box at least as wide and as
//!   tall as the located box. Occlusion only shrinks the located box, so this
//!   never moves an object away and is safe under occlusion.
//! - [`BoxDepth::Match`]: `s = max(w_loc / w_sil, h_loc / h_sil)`, the
//!   silhouette's box made to match the located box in its larger ratio; it
//!   also moves objects away (an occluder usually cuts one side only, which
//!   the larger ratio ignores).

use nalgebra::Point3;

use crate::{Box2, GeomError, Intrinsics, ObjToCam};

/// Smallest side \[px\] of a located or silhouette box that the step uses;
/// below it the ratio is rounding noise and the pose is left as it is.
pub const MIN_BOX_SIDE_PX: f64 = 1.0;

/// Largest factor by which one step moves an object nearer or farther:
/// a larger one means the located box and the pose disagree about what the
/// object is, and the pose is left as it is.
pub const MAX_DEPTH_SCALE: f64 = 4.0;

/// Which depth correction to apply (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoxDepth {
    /// The pose as EPnP gave it (the paper's method).
    #[default]
    Off,
    /// Move nearer until the silhouette's box covers the located box.
    Cover,
    /// Move nearer or farther until the silhouette's box matches the located
    /// box in its larger ratio.
    Match,
}

/// The box \[px\] of the model's vertices \[mm\] projected under `pose`.
///
/// Errors: [`GeomError::TooFewPoints`] for no vertices,
/// [`GeomError::BehindCamera`] when a vertex is not in front of the camera,
/// [`GeomError::NonFinite`] for a non-finite vertex or pose, and the
/// intrinsics' own errors.
pub fn silhouette_box_px(
    vertices_mm: &[Point3<f64>],
    pose: &ObjToCam,
    k: &Intrinsics,
) -> Result<Box2, GeomError> {
    k.validate()?;
    let mut b = None;
    for p in vertices_mm {
        b = Some(Box2::grown(b, &k.project(&pose.transform_point(p))?)?);
    }
    b.ok_or(GeomError::TooFewPoints { needed: 1, got: 0 })
}

/// The factor `s` of the step (module docs) for a silhouette box and a
/// located box \[px\]; 1 (no change) for [`BoxDepth::Off`], for a box side
/// below [`MIN_BOX_SIDE_PX`], a non-finite box, or a factor beyond
/// [`MAX_DEPTH_SCALE`] either way.
pub fn box_depth_scale(silhouette_px: &Box2, located_px: &Box2, rule: BoxDepth) -> f64 {
    let sides = [
        silhouette_px.width(),
        silhouette_px.height(),
        located_px.width(),
        located_px.height(),
    ];
    if rule == BoxDepth::Off || !sides.iter().all(|s| s.is_finite() && *s >= MIN_BOX_SIDE_PX) {
        return 1.0;
    }
    let larger = (sides[2] / sides[0]).max(sides[3] / sides[1]);
    let s = match rule {
        BoxDepth::Off => 1.0,
        BoxDepth::Cover => larger.max(1.0),
        BoxDepth::Match => larger,
    };
    if (1.0 / MAX_DEPTH_SCALE..=MAX_DEPTH_SCALE).contains(&s) {
        s
    } else {
        1.0
    }
}

/// Applies the step: the pose with its translation divided by the factor
/// of [`box_depth_scale`] for the model's silhouette under `pose` and the
/// located box; rotation and the origin's image point are unchanged.
///
/// Errors: as [`silhouette_box_px`].
pub fn correct_depth(
    vertices_mm: &[Point3<f64>],
    pose: &ObjToCam,
    k: &Intrinsics,
    located_px: &Box2,
    rule: BoxDepth,
) -> Result<ObjToCam, GeomError> {
    if rule == BoxDepth::Off {
        return Ok(*pose);
    }
    let sil = silhouette_box_px(vertices_mm, pose, k)?;
    let s = box_depth_scale(&sil, located_px, rule);
    Ok(ObjToCam::new(pose.cam_r_obj, pose.cam_t_obj / s))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    fn k() -> Intrinsics {
        Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap()
    }

    fn cube(h: f64) -> [Point3<f64>; 8] {
        core::array::from_fn(|i| {
            Point3::new(
                if i & 1 == 0 { -h } else { h },
                if i & 2 == 0 { -h } else { h },
                if i & 4 == 0 { -h } else { h },
            )
        })
    }

    fn pose(z: f64) -> ObjToCam {
        ObjToCam::new(
            Rotation3::from_euler_angles(0.3, -0.2, 0.5),
            Vector3::new(40.0, -25.0, z),
        )
    }

    #[test]
    fn a_pose_too_far_is_brought_to_the_depth_whose_silhouette_fills_the_box() {
        let v = cube(50.0);
        let truth = pose(800.0);
        let located = silhouette_box_px(&v, &truth, &k()).unwrap();
        let too_far = ObjToCam::new(truth.cam_r_obj, truth.cam_t_obj * 1.25);
        for rule in [BoxDepth::Cover, BoxDepth::Match] {
            let c = correct_depth(&v, &too_far, &k(), &located, rule).unwrap();
            // Perspective makes the box scale only about as 1/z: within 1 %.
            assert!((c.cam_t_obj.z / 800.0 - 1.0).abs() < 0.01, "{rule:?} {c:?}");
            assert_eq!(c.cam_r_obj, truth.cam_r_obj);
            // The origin still projects to the same pixel.
            let (a, b) = (
                k().project(&Point3::from(too_far.cam_t_obj)).unwrap(),
                k().project(&Point3::from(c.cam_t_obj)).unwrap(),
            );
            assert!((a - b).norm() < 1e-9);
        }
    }

    #[test]
    fn cover_never_moves_an_object_away_and_match_does() {
        let v = cube(50.0);
        let truth = pose(800.0);
        let located = silhouette_box_px(&v, &truth, &k()).unwrap();
        let too_near = ObjToCam::new(truth.cam_r_obj, truth.cam_t_obj * 0.8);
        let c = correct_depth(&v, &too_near, &k(), &located, BoxDepth::Cover).unwrap();
        assert_eq!(c, too_near);
        let m = correct_depth(&v, &too_near, &k(), &located, BoxDepth::Match).unwrap();
        assert!((m.cam_t_obj.z / 800.0 - 1.0).abs() < 0.01, "{m:?}");
    }

    #[test]
    fn off_degenerate_and_extreme_boxes_leave_the_pose() {
        let v = cube(50.0);
        let p = pose(800.0);
        let sil = silhouette_box_px(&v, &p, &k()).unwrap();
        assert_eq!(correct_depth(&v, &p, &k(), &sil, BoxDepth::Off).unwrap(), p);
        let dot = Box2 {
            u_min: 10.0,
            v_min: 10.0,
            u_max: 10.5,
            v_max: 30.0,
        };
        assert_eq!(box_depth_scale(&sil, &dot, BoxDepth::Match), 1.0);
        let huge = Box2 {
            u_min: 0.0,
            v_min: 0.0,
            u_max: 10.0 * sil.width(),
            v_max: 10.0 * sil.height(),
        };
        assert_eq!(box_depth_scale(&sil, &huge, BoxDepth::Cover), 1.0);
        let nan = Box2 {
            u_max: f64::NAN,
            ..sil
        };
        assert_eq!(box_depth_scale(&sil, &nan, BoxDepth::Match), 1.0);
    }

    #[test]
    fn bad_input_is_an_error() {
        let p = pose(800.0);
        assert!(matches!(
            silhouette_box_px(&[], &p, &k()),
            Err(GeomError::TooFewPoints { .. })
        ));
        let behind = ObjToCam::new(p.cam_r_obj, Vector3::new(0.0, 0.0, -500.0));
        assert!(silhouette_box_px(&cube(50.0), &behind, &k()).is_err());
        let nan = [Point3::new(f64::NAN, 0.0, 0.0)];
        assert!(silhouette_box_px(&nan, &p, &k()).is_err());
    }
}
