//! Left-right image mirroring of poses, intrinsics and projected box corners
//! (paper §3.3, Fig. 3 (d)–(f)).
//!
//! # The geometry
//! Mirroring an image left to right maps pixel `u` to `W − 1 − u` (pixel
//! centres at integer coordinates, as in [`crate::camera`]). In the camera
//! frame this is the reflection `S = diag(−1, 1, 1)`: a camera-frame point `x`
//! that projects to `u = fx·x/z + cx` appears in the mirrored image at
//! `W − 1 − u = fx·(−x)/z + (W − 1 − cx)`, i.e. the mirrored image is the
//! projection of `S·x` with the intrinsics `K' = (fx, fy, W − 1 − cx, cy)`
//! ([`mirrored_intrinsics`]).
//!
//! `S·R` is not a rotation (det = −1), so the mirrored image shows a pose only
//! for an object with a mirror plane `P` (a reflection of the object frame
//! that maps the object onto itself). Then the mirrored image shows the same
//! object under the proper pose ([`mirror_pose`])
//!
//! ```text
//! R' = S · R · P,   t' = S · t        (det R' = (−1)(+1)(−1) = +1)
//! ```
//!
//! The planes supported here pass through the object origin (the box centre,
//! BOP convention) with their normal along an object axis ([`MirrorPlane`]),
//! so `P` maps the 3D box onto itself and permutes its corners:
//! `P·X_i = X_perm(i)` with `perm = i ^ 4` (normal x), `i ^ 2` (y), `i ^ 1`
//! (z) in the corner order of [`crate::bbox`].
//!
//! # What the pose net predicts on a mirrored window
//! Run on the mirrored window, the net predicts the corners of `R'`: corner
//! `i` of `R'` is `S·R·P·X_i + S·t = S·(R·X_perm(i) + t)`, which projects with
//! `K'` to the mirror of the real image's corner `perm(i)`. Hence
//!
//! ```text
//! uv'_i = mirror(uv_perm(i))   and, perm being an involution,   uv_j = mirror(uv'_perm(j))
//! ```
//!
//! — the same map both ways: [`mirror_corners`] turns real-image corners into
//! the mirrored pose's corners (training targets) and [`unmirror_corners`]
//! turns the net's output back into real-image corners, each output corner
//! keeping its identity `i`. [`mirror_pose`] is likewise an involution.
//!
//! # Known limitations
//! - Only left-right mirroring. Top-bottom mirroring (`v ↦ H − 1 − v`,
//!   `S = diag(1, −1, 1)`), which the paper suggests when the symmetry axis is
//!   closer to horizontal in the image, obeys the same algebra but is not
//!   provided.
//! - The mirror plane must be a coordinate plane of the object frame through
//!   its origin; an oblique mirror plane would not permute the box corners.

use nalgebra::{Matrix3, Point2, Rotation3, Unit, Vector3};

use crate::{Corners2, GeomError, Intrinsics, ObjToCam};

/// Corner permutation of a mirror plane with its normal along the object x
/// axis: corner `i ↔ i ^ 4` (the x bit of [`crate::bbox::CORNER_BITS`] flips).
pub const MIRROR_PERM_X: [u8; 8] = [4, 5, 6, 7, 0, 1, 2, 3];
/// Corner permutation of a mirror plane with its normal along the object y
/// axis: corner `i ↔ i ^ 2`.
pub const MIRROR_PERM_Y: [u8; 8] = [2, 3, 0, 1, 6, 7, 4, 5];
/// Corner permutation of a mirror plane with its normal along the object z
/// axis: corner `i ↔ i ^ 1`.
pub const MIRROR_PERM_Z: [u8; 8] = [1, 0, 3, 2, 5, 4, 7, 6];

/// The camera-frame reflection of a left-right image mirror, `S = diag(−1, 1, 1)`.
pub fn camera_mirror() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0))
}

/// A mirror plane of the object through its origin (the 3D box centre), named
/// by the object axis its normal points along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MirrorPlane {
    /// The y–z plane (normal along object x).
    X,
    /// The x–z plane (normal along object y).
    Y,
    /// The x–y plane (normal along object z).
    Z,
}

impl MirrorPlane {
    /// The corner permutation `perm` with `P·X_i = X_perm(i)`.
    pub const fn perm(self) -> [u8; 8] {
        match self {
            Self::X => MIRROR_PERM_X,
            Self::Y => MIRROR_PERM_Y,
            Self::Z => MIRROR_PERM_Z,
        }
    }

    /// The index (0, 1, 2) of the object axis along the plane normal.
    pub const fn axis_index(self) -> usize {
        match self {
            Self::X => 0,
            Self::Y => 1,
            Self::Z => 2,
        }
    }

    /// The unit plane normal in the object frame.
    pub fn normal_obj(self) -> Unit<Vector3<f64>> {
        match self {
            Self::X => Vector3::x_axis(),
            Self::Y => Vector3::y_axis(),
            Self::Z => Vector3::z_axis(),
        }
    }

    /// The object-frame reflection `P` (identity with −1 on the normal axis).
    pub fn reflection_obj(self) -> Matrix3<f64> {
        let mut d = Vector3::new(1.0, 1.0, 1.0);
        d[self.axis_index()] = -1.0;
        Matrix3::from_diagonal(&d)
    }
}

/// Mirrors a u coordinate \[px\] in an image `width_px` wide: `W − 1 − u`.
///
/// An involution for any width (it reflects about `u = (W − 1)/2`).
///
/// # Example
/// ```
/// # use bb8_core::mirror::mirror_u;
/// assert_eq!(mirror_u(0.0, 128), 127.0);
/// assert_eq!(mirror_u(mirror_u(31.25, 128), 128), 31.25);
/// ```
#[inline]
pub fn mirror_u(u_px: f64, width_px: u32) -> f64 {
    f64::from(width_px) - 1.0 - u_px
}

/// The intrinsics of the left-right mirrored image `width_px` wide:
/// `(fx, fy, W − 1 − cx, cy)`.
///
/// Projecting `S·x` with them gives the mirror of projecting `x` with `k`.
/// Errors: invalid `k`, or a zero width ([`GeomError::OutOfRange`]).
pub fn mirrored_intrinsics(k: &Intrinsics, width_px: u32) -> Result<Intrinsics, GeomError> {
    k.validate()?;
    if width_px == 0 {
        return Err(GeomError::OutOfRange);
    }
    Intrinsics::new(k.fx, k.fy, mirror_u(k.cx, width_px), k.cy)
}

/// The pose shown by the left-right mirrored image of an object with the
/// mirror plane `plane`: `R' = S·R·P`, `t' = S·t` (see the module docs).
///
/// An involution: `mirror_pose(mirror_pose(p)) = p`. The pose frames do not
/// depend on the window, so the same function serves full images and crops.
///
/// # Example
/// ```
/// # use bb8_core::{mirror::{mirror_pose, MirrorPlane}, ObjToCam, rotation_error_deg};
/// # use nalgebra::{Rotation3, Vector3};
/// let p = ObjToCam::new(Rotation3::from_euler_angles(0.1, 0.2, 0.3), Vector3::new(5.0, 0.0, 800.0));
/// let m = mirror_pose(&p, MirrorPlane::X);
/// assert!((m.cam_t_obj.x + 5.0).abs() < 1e-12);
/// let back = mirror_pose(&m, MirrorPlane::X);
/// assert!(rotation_error_deg(&back.cam_r_obj, &p.cam_r_obj) < 1e-9);
/// ```
pub fn mirror_pose(pose: &ObjToCam, plane: MirrorPlane) -> ObjToCam {
    let s = camera_mirror();
    let r = s * pose.cam_r_obj.matrix() * plane.reflection_obj();
    // S·R·P of a rotation is exactly orthonormal with det +1 (signed
    // permutations of rows and columns), so no re-projection is needed.
    ObjToCam::new(Rotation3::from_matrix_unchecked(r), s * pose.cam_t_obj)
}

/// Projected corners \[px\] of the mirrored pose `R' = S·R·P` in the mirrored
/// image, from the real image's corners: `out[i] = mirror(uv[perm(i)])`.
///
/// Each output corner keeps its identity: `out[i]` is corner `i` of `R'`.
/// Errors: a zero width ([`GeomError::OutOfRange`]) or a non-finite corner
/// ([`GeomError::NonFinite`]).
///
/// # Example
/// ```
/// # use bb8_core::mirror::{mirror_corners, unmirror_corners, MirrorPlane};
/// # use nalgebra::Point2;
/// let uv: [Point2<f64>; 8] = core::array::from_fn(|i| Point2::new(i as f64, 10.0 * i as f64));
/// let m = mirror_corners(&uv, 100, MirrorPlane::Y).unwrap();
/// assert_eq!(m[0], Point2::new(99.0 - 2.0, 20.0)); // corner 0 comes from corner 0 ^ 2
/// assert_eq!(unmirror_corners(&m, 100, MirrorPlane::Y).unwrap(), uv);
/// ```
pub fn mirror_corners(
    uv_px: &Corners2,
    width_px: u32,
    plane: MirrorPlane,
) -> Result<Corners2, GeomError> {
    if width_px == 0 {
        return Err(GeomError::OutOfRange);
    }
    if uv_px.iter().any(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err(GeomError::NonFinite);
    }
    let perm = plane.perm();
    let mut out = [Point2::origin(); 8];
    for (o, &src) in out.iter_mut().zip(perm.iter()) {
        let p = uv_px[usize::from(src)];
        *o = Point2::new(mirror_u(p.x, width_px), p.y);
    }
    Ok(out)
}

/// Real-image corners \[px\] from the corners the net predicts on the mirrored
/// window (corners of `R'`). The same involution as [`mirror_corners`].
pub fn unmirror_corners(
    uv_mirrored_px: &Corners2,
    width_px: u32,
    plane: MirrorPlane,
) -> Result<Corners2, GeomError> {
    mirror_corners(uv_mirrored_px, width_px, plane)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbox::CORNER_BITS;
    use crate::{project_corners, rotation_error_deg, Bbox3};
    use nalgebra::{Point3, Vector3};
    use proptest::prelude::*;

    const PLANES: [MirrorPlane; 3] = [MirrorPlane::X, MirrorPlane::Y, MirrorPlane::Z];

    #[test]
    fn permutations_are_involutions_flipping_one_bit() {
        for plane in PLANES {
            let perm = plane.perm();
            let a = plane.axis_index();
            for i in 0..8 {
                let j = usize::from(perm[i]);
                assert_eq!(usize::from(perm[j]), i, "{plane:?} not an involution");
                for (b, (bi, bj)) in CORNER_BITS[i].iter().zip(CORNER_BITS[j]).enumerate() {
                    assert_eq!(*bi != bj, b == a, "{plane:?} corner {i} axis {b}");
                }
            }
        }
    }

    #[test]
    fn reflection_maps_box_corners_by_the_permutation() {
        let b = Bbox3::from_extents([-30.0, -20.0, -10.0], [60.0, 40.0, 20.0]).unwrap();
        let c = b.corners();
        for plane in PLANES {
            let p = plane.reflection_obj();
            for i in 0..8 {
                let mapped = Point3::from(p * c[i].coords);
                assert_eq!(mapped, c[usize::from(plane.perm()[i])]);
            }
        }
    }

    #[test]
    fn rejects_zero_width_and_nan() {
        let uv = [Point2::new(1.0, 2.0); 8];
        assert_eq!(
            mirror_corners(&uv, 0, MirrorPlane::X),
            Err(GeomError::OutOfRange)
        );
        let mut bad = uv;
        bad[3].y = f64::NAN;
        assert_eq!(
            mirror_corners(&bad, 64, MirrorPlane::X),
            Err(GeomError::NonFinite)
        );
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0).unwrap();
        assert_eq!(mirrored_intrinsics(&k, 0), Err(GeomError::OutOfRange));
        let m = mirrored_intrinsics(&k, 640).unwrap();
        assert_eq!(m.cx, 319.0);
    }

    fn arb_pose() -> impl Strategy<Value = ObjToCam> {
        (
            -3.2..3.2f64,
            -1.6..1.6f64,
            -3.2..3.2f64,
            -80.0..80.0f64,
            -60.0..60.0f64,
            500.0..1500.0f64,
        )
            .prop_map(|(a, b, c, x, y, z)| {
                ObjToCam::new(Rotation3::from_euler_angles(a, b, c), Vector3::new(x, y, z))
            })
    }

    fn arb_plane() -> impl Strategy<Value = MirrorPlane> {
        prop_oneof![
            Just(MirrorPlane::X),
            Just(MirrorPlane::Y),
            Just(MirrorPlane::Z)
        ]
    }

    proptest! {
        #[test]
        fn mirror_u_twice_is_identity(u in -1000.0..1000.0f64, w in 1u32..4096) {
            // Two roundings of W − 1 − u: exact up to a few ulps of |u| + W.
            let back = mirror_u(mirror_u(u, w), w);
            prop_assert!((back - u).abs() <= 4.0 * f64::EPSILON * (u.abs() + f64::from(w)));
            // Exact on the quarter-pixel lattice.
            let q = (u * 4.0).round() / 4.0;
            prop_assert_eq!(mirror_u(mirror_u(q, w), w), q);
        }

        #[test]
        fn mirror_corners_twice_is_identity(
            pts in proptest::array::uniform8((-500.0..900.0f64, -500.0..900.0f64)),
            w in 1u32..2048,
            plane in arb_plane(),
        ) {
            let uv: Corners2 = core::array::from_fn(|i| Point2::new(pts[i].0, pts[i].1));
            let m = mirror_corners(&uv, w, plane).unwrap();
            let back = unmirror_corners(&m, w, plane).unwrap();
            for i in 0..8 {
                prop_assert!((back[i] - uv[i]).norm() < 1e-9);
            }
        }

        #[test]
        fn mirror_pose_is_an_involution_and_a_rotation(p in arb_pose(), plane in arb_plane()) {
            let m = mirror_pose(&p, plane);
            prop_assert!((m.cam_r_obj.matrix().determinant() - 1.0).abs() < 1e-12);
            let back = mirror_pose(&m, plane);
            prop_assert!(rotation_error_deg(&back.cam_r_obj, &p.cam_r_obj) < 1e-9);
            prop_assert!((back.cam_t_obj - p.cam_t_obj).norm() < 1e-12);
        }

        /// Mirroring the projected corners of a pose equals projecting the
        /// corners of the mirrored pose with the mirrored intrinsics.
        #[test]
        fn mirrored_corners_are_the_mirrored_pose_projected(
            p in arb_pose(),
            plane in arb_plane(),
            cx in 200.0..440.0f64,
        ) {
            let w = 640u32;
            let k = Intrinsics::new(572.4, 573.6, cx, 242.0).unwrap();
            let k_m = mirrored_intrinsics(&k, w).unwrap();
            let b = Bbox3::from_extents([-37.0, -52.0, -20.0], [74.0, 104.0, 40.0]).unwrap();
            let uv = project_corners(&b, &p, &k).unwrap();
            let uv_m = project_corners(&b, &mirror_pose(&p, plane), &k_m).unwrap();
            let mirrored = mirror_corners(&uv, w, plane).unwrap();
            for i in 0..8 {
                prop_assert!((mirrored[i] - uv_m[i]).norm() < 1e-8, "corner {}", i);
            }
            let back = unmirror_corners(&uv_m, w, plane).unwrap();
            for i in 0..8 {
                prop_assert!((back[i] - uv[i]).norm() < 1e-8);
            }
        }
    }
}
