//! Pose overlays: the projected 3D box of an object, or for an object of
//! revolution a cylinder about its axis, drawn on an RGB image — the pictures
//! of the paper's Fig. 1 (ground truth green, estimate blue) and Fig. 7
//! (T-LESS objects of revolution drawn as cylinders).
//!
//! [`draw_pose`] picks the shape from the object's [`Symmetry`]; [`draw_box`],
//! [`draw_cylinder`] and [`draw_line`] are the pieces. Lines are anti-aliased
//! and [`LINE_WIDTH_PX`] wide, clipped to the image; 3D segments are clipped
//! to the plane `z = NEAR_PLANE_MM` first, so the parts of a shape on or
//! behind the camera plane are not drawn (and never project to huge or
//! non-finite pixels).
//!
//! ```
//! # use bb8_core::{Bbox3, Intrinsics, ObjToCam, Symmetry};
//! # use bb8_core::nalgebra::{Rotation3, Vector3};
//! # use bb8_data::viz::{draw_pose, ESTIMATE_BLUE};
//! let mut img = image::RgbImage::new(640, 480);
//! let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap();
//! let pose = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 800.0));
//! let bbox = Bbox3::from_extents([-40.0, -40.0, -40.0], [80.0, 80.0, 80.0]).unwrap();
//! draw_pose(&mut img, &k, &pose, &bbox, &Symmetry::None, ESTIMATE_BLUE).unwrap();
//! assert!(img.pixels().any(|p| *p == ESTIMATE_BLUE));
//! ```

use bb8_core::nalgebra::{Point2, Point3, Vector3};
use bb8_core::{Bbox3, GeomError, Intrinsics, ObjToCam, Symmetry, SymmetryAxis};
use image::{Rgb, RgbImage};

/// Colour of ground-truth poses (the paper's Fig. 1 draws them green).
pub const GT_GREEN: Rgb<u8> = Rgb([0, 255, 0]);

/// Colour of estimated poses (the paper's Fig. 1 draws them blue).
pub const ESTIMATE_BLUE: Rgb<u8> = Rgb([0, 0, 255]);

/// Width of the drawn lines \[px\]: 2 px stays visible on a 640×480 LM-O
/// image without hiding the small objects (the ape is about 60 px wide).
pub const LINE_WIDTH_PX: f64 = 2.0;

/// Camera-frame depth \[mm\] below which 3D segments are cut off before
/// projection. Any positive value keeps projections finite; 1 mm is well in
/// front of every object a camera can focus on.
pub const NEAR_PLANE_MM: f64 = 1.0;

/// Straight segments per circle of a cylinder: at 48 a circle of 100 px
/// radius deviates from its polygon by 100·(1 − cos(π/48)) ≈ 0.2 px.
pub const CIRCLE_SEGMENTS: usize = 48;

/// The 12 edges of the box as corner-index pairs, in bb8-core's corner
/// order ([`bb8_core::bbox::CORNER_BITS`]): the pairs whose indices differ
/// in exactly one bit (4 edges along z, 4 along y, 4 along x).
pub const BOX_EDGES: [[usize; 2]; 12] = [
    [0, 1],
    [2, 3],
    [4, 5],
    [6, 7],
    [0, 2],
    [1, 3],
    [4, 6],
    [5, 7],
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7],
];

/// Draws the pose of an object: its 3D box `bbox_obj` \[mm, object frame\],
/// or, for [`Symmetry::Revolution`], the cylinder about the symmetry axis
/// that the box bounds ([`draw_cylinder`]). `pose` maps object to camera,
/// `k` is the image's intrinsics.
///
/// Errors: [`GeomError::BadIntrinsics`], or [`GeomError::NonFinite`] for a
/// non-finite pose. A shape entirely behind the camera or outside the image
/// draws nothing and is not an error.
pub fn draw_pose(
    img: &mut RgbImage,
    k: &Intrinsics,
    pose: &ObjToCam,
    bbox_obj: &Bbox3,
    symmetry: &Symmetry,
    colour: Rgb<u8>,
) -> Result<(), GeomError> {
    match symmetry {
        Symmetry::Revolution { axis } => draw_cylinder(img, k, pose, bbox_obj, axis, colour),
        _ => draw_box(img, k, pose, bbox_obj, colour),
    }
}

/// Draws the 12 edges of the projected box `bbox_obj` \[mm, object frame\]
/// under `pose` ([`BOX_EDGES`]).
///
/// Errors as [`draw_pose`].
pub fn draw_box(
    img: &mut RgbImage,
    k: &Intrinsics,
    pose: &ObjToCam,
    bbox_obj: &Bbox3,
    colour: Rgb<u8>,
) -> Result<(), GeomError> {
    check(k, pose)?;
    let c = bbox_obj.corners();
    for [a, b] in BOX_EDGES {
        draw_segment_3d(img, k, pose, &c[a], &c[b], colour)?;
    }
    Ok(())
}

/// Draws the cylinder of an object of revolution: the circles at both ends
/// of the axis and the two silhouette lines (the generators where the
/// viewing rays graze the side), as the paper's Fig. 7.
///
/// The cylinder is the one `bbox_obj` bounds: it spans the box along the
/// axis, and its radius is the largest distance from the axis to a box face
/// in the plane across the axis, which is the object's radius when the axis
/// is parallel to a box axis (BOP's boxes are the models' tight boxes).
/// When the camera centre lies inside the cylinder's infinite extension
/// there is no silhouette and only the circles are drawn.
///
/// Errors as [`draw_pose`].
pub fn draw_cylinder(
    img: &mut RgbImage,
    k: &Intrinsics,
    pose: &ObjToCam,
    bbox_obj: &Bbox3,
    axis: &SymmetryAxis,
    colour: Rgb<u8>,
) -> Result<(), GeomError> {
    check(k, pose)?;
    let cyl = Cylinder::bounded_by(bbox_obj, axis);
    let point = |angle_rad: f64, h_mm: f64| -> Point3<f64> {
        cyl.base_mm
            + cyl.e1 * (cyl.radius_mm * angle_rad.cos())
            + cyl.e2 * (cyl.radius_mm * angle_rad.sin())
            + cyl.axis * h_mm
    };
    let step = std::f64::consts::TAU / CIRCLE_SEGMENTS as f64;
    for h in [cyl.h_min_mm, cyl.h_max_mm] {
        for i in 0..CIRCLE_SEGMENTS {
            let (a0, a1) = (i as f64 * step, (i + 1) as f64 * step);
            draw_segment_3d(img, k, pose, &point(a0, h), &point(a1, h), colour)?;
        }
    }
    // Silhouette generators: n(φ) · (C − base) = r, with n the radial unit
    // vector at azimuth φ and C the camera centre in the object frame.
    let d = pose.camera_center_obj() - cyl.base_mm;
    let (dx, dy) = (d.dot(&cyl.e1), d.dot(&cyl.e2));
    let rho = dx.hypot(dy);
    if rho > cyl.radius_mm {
        let psi = dy.atan2(dx);
        let half = (cyl.radius_mm / rho).acos();
        for phi in [psi - half, psi + half] {
            let (p0, p1) = (point(phi, cyl.h_min_mm), point(phi, cyl.h_max_mm));
            draw_segment_3d(img, k, pose, &p0, &p1, colour)?;
        }
    }
    Ok(())
}

/// Draws an anti-aliased line from `a_px` to `b_px` of width `width_px`,
/// clipped to the image. Pixel centres sit at integer coordinates (bb8-core's
/// [`Intrinsics`] convention); a pixel at distance `d` from the segment gets
/// coverage `clamp(width/2 + 0.5 − d, 0, 1)` and is blended towards `colour`
/// by it, so a 2 px horizontal line paints one row fully and its two
/// neighbours half.
///
/// Errors: [`GeomError::NonFinite`] for a non-finite end,
/// [`GeomError::OutOfRange`] for a width that is not finite and > 0.
pub fn draw_line(
    img: &mut RgbImage,
    a_px: Point2<f64>,
    b_px: Point2<f64>,
    colour: Rgb<u8>,
    width_px: f64,
) -> Result<(), GeomError> {
    if !(a_px.x.is_finite() && a_px.y.is_finite() && b_px.x.is_finite() && b_px.y.is_finite()) {
        return Err(GeomError::NonFinite);
    }
    if !(width_px.is_finite() && width_px > 0.0) {
        return Err(GeomError::OutOfRange);
    }
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Ok(());
    }
    let half = 0.5 * width_px;
    let pad = half + 1.0;
    let Some((a, b)) = clip_to_rect(
        a_px,
        b_px,
        -pad,
        -pad,
        w as f64 - 1.0 + pad,
        h as f64 - 1.0 + pad,
    ) else {
        return Ok(());
    };
    // Walk the major axis; on each step only the pixels within `pad` of the
    // segment across it are tested.
    let steep = (b.y - a.y).abs() > (b.x - a.x).abs();
    let (a_m, b_m) = if steep {
        (Point2::new(a.y, a.x), Point2::new(b.y, b.x))
    } else {
        (a, b)
    };
    let (major_len, minor_len) = if steep { (h, w) } else { (w, h) };
    let (lo, hi) = (a_m.x.min(b_m.x), a_m.x.max(b_m.x));
    let first = clamp_index((lo - pad).floor(), major_len);
    let last = clamp_index((hi + pad).ceil(), major_len);
    let dm = b_m.x - a_m.x;
    for m in first..=last {
        // The part of the segment whose major coordinate is within `pad` of m.
        let (t0, t1) = if dm.abs() <= f64::EPSILON {
            (0.0, 1.0)
        } else {
            let ta = ((m as f64 - pad - a_m.x) / dm).clamp(0.0, 1.0);
            let tb = ((m as f64 + pad - a_m.x) / dm).clamp(0.0, 1.0);
            (ta.min(tb), ta.max(tb))
        };
        let (y0, y1) = (a_m.y + t0 * (b_m.y - a_m.y), a_m.y + t1 * (b_m.y - a_m.y));
        let n0 = clamp_index((y0.min(y1) - pad).floor(), minor_len);
        let n1 = clamp_index((y0.max(y1) + pad).ceil(), minor_len);
        for n in n0..=n1 {
            let q = Point2::new(m as f64, n as f64);
            let coverage = (half + 0.5 - distance_to_segment(q, a_m, b_m)).clamp(0.0, 1.0);
            if coverage > 0.0 {
                let (x, y) = if steep { (n, m) } else { (m, n) };
                blend(img, x as u32, y as u32, colour, coverage);
            }
        }
    }
    Ok(())
}

/// The cylinder an object's box bounds about a symmetry axis (object frame).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cylinder {
    /// The axis point nearest to the object origin \[mm\].
    base_mm: Point3<f64>,
    /// Unit axis.
    axis: Vector3<f64>,
    /// Unit vectors across the axis, `e1 × e2 = axis`.
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    /// Radius \[mm\].
    radius_mm: f64,
    /// Extent along the axis from `base_mm` \[mm\].
    h_min_mm: f64,
    h_max_mm: f64,
}

impl Cylinder {
    fn bounded_by(bbox: &Bbox3, axis: &SymmetryAxis) -> Self {
        let a = axis.axis_obj.into_inner();
        // Any unit vector across the axis: cross with the coordinate axis
        // least aligned with it.
        let helper = match a.iamin() {
            0 => Vector3::x(),
            1 => Vector3::y(),
            _ => Vector3::z(),
        };
        let e1 = a.cross(&helper).normalize();
        let e2 = a.cross(&e1);
        let base = axis.point_obj_mm;
        let corners = bbox.corners();
        let extent = |dir: &Vector3<f64>| {
            corners
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
                    let s = (c - base).dot(dir);
                    (lo.min(s), hi.max(s))
                })
        };
        let (h_min, h_max) = extent(&a);
        let (u_min, u_max) = extent(&e1);
        let (v_min, v_max) = extent(&e2);
        let radius = [-u_min, u_max, -v_min, v_max]
            .into_iter()
            .fold(0.0f64, f64::max);
        Self {
            base_mm: base,
            axis: a,
            e1,
            e2,
            radius_mm: radius,
            h_min_mm: h_min,
            h_max_mm: h_max,
        }
    }
}

fn check(k: &Intrinsics, pose: &ObjToCam) -> Result<(), GeomError> {
    k.validate()?;
    if pose.is_finite() {
        Ok(())
    } else {
        Err(GeomError::NonFinite)
    }
}

/// Draws the part of the object-frame segment `p`–`q` \[mm\] in front of
/// [`NEAR_PLANE_MM`].
fn draw_segment_3d(
    img: &mut RgbImage,
    k: &Intrinsics,
    pose: &ObjToCam,
    p_obj: &Point3<f64>,
    q_obj: &Point3<f64>,
    colour: Rgb<u8>,
) -> Result<(), GeomError> {
    let (mut p, mut q) = (pose.transform_point(p_obj), pose.transform_point(q_obj));
    if p.z < NEAR_PLANE_MM && q.z < NEAR_PLANE_MM {
        return Ok(());
    }
    if p.z < NEAR_PLANE_MM || q.z < NEAR_PLANE_MM {
        let t = (NEAR_PLANE_MM - p.z) / (q.z - p.z);
        let cut = p + (q - p) * t;
        if p.z < NEAR_PLANE_MM {
            p = cut;
        } else {
            q = cut;
        }
    }
    draw_line(img, k.project(&p)?, k.project(&q)?, colour, LINE_WIDTH_PX)
}

/// Liang–Barsky clipping of segment `a`–`b` to `[x0, x1] × [y0, y1]`.
fn clip_to_rect(
    a: Point2<f64>,
    b: Point2<f64>,
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
) -> Option<(Point2<f64>, Point2<f64>)> {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-d.x, a.x - x0),
        (d.x, x1 - a.x),
        (-d.y, a.y - y0),
        (d.y, y1 - a.y),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1).then(|| (a + d * t0, a + d * t1))
}

/// Euclidean distance from `q` to the segment `a`–`b`.
fn distance_to_segment(q: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    let d = b - a;
    let len2 = d.norm_squared();
    let t = if len2 <= f64::EPSILON {
        0.0
    } else {
        ((q - a).dot(&d) / len2).clamp(0.0, 1.0)
    };
    (q - (a + d * t)).norm()
}

/// `v` (already floored or ceiled) as an index in `0..len` (`len` ≥ 1).
fn clamp_index(v: f64, len: usize) -> usize {
    v.clamp(0.0, (len - 1) as f64) as usize
}

/// Blends pixel (x, y) towards `colour` by `coverage` in (0, 1].
fn blend(img: &mut RgbImage, x: u32, y: u32, colour: Rgb<u8>, coverage: f64) {
    let px = img.get_pixel_mut(x, y);
    for (p, c) in px.0.iter_mut().zip(colour.0) {
        let v = f64::from(*p) + (f64::from(c) - f64::from(*p)) * coverage;
        *p = v.round().clamp(0.0, 255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use bb8_core::nalgebra::Rotation3;
    use bb8_core::MirrorPlane;

    const K: Intrinsics = Intrinsics {
        fx: 500.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
    };
    const RED: Rgb<u8> = Rgb([255, 0, 0]);

    fn count(img: &RgbImage, pred: impl Fn(&Rgb<u8>) -> bool) -> usize {
        img.pixels().filter(|p| pred(p)).count()
    }

    fn at(t: [f64; 3]) -> ObjToCam {
        ObjToCam::new(Rotation3::identity(), Vector3::from(t))
    }

    #[test]
    fn horizontal_line_paints_one_full_row_and_two_half_rows() {
        let mut img = RgbImage::new(64, 48);
        draw_line(
            &mut img,
            Point2::new(10.0, 20.0),
            Point2::new(50.0, 20.0),
            RED,
            2.0,
        )
        .unwrap();
        // Full coverage on row 20 for x in 10..=50, half on rows 19 and 21.
        assert_eq!(count(&img, |p| *p == RED), 41);
        assert_eq!(count(&img, |p| p.0 == [128, 0, 0]), 2 * 41 + 2);
        for x in 10..=50 {
            assert_eq!(*img.get_pixel(x, 20), RED);
        }
        // Nothing more than 1.5 px away from the segment.
        assert_eq!(count(&img, |p| p.0 != [0, 0, 0]), 3 * 43);
        assert_eq!(img.get_pixel(30, 18).0, [0, 0, 0]);
        assert_eq!(img.get_pixel(30, 22).0, [0, 0, 0]);
    }

    #[test]
    fn steep_and_diagonal_lines_are_at_least_two_px_thick() {
        for (a, b) in [
            ((20.0f64, 2.0f64), (23.0f64, 45.0f64)),
            ((2.0, 2.0), (45.0, 45.0)),
        ] {
            let mut img = RgbImage::new(64, 48);
            draw_line(
                &mut img,
                Point2::new(a.0, a.1),
                Point2::new(b.0, b.1),
                RED,
                LINE_WIDTH_PX,
            )
            .unwrap();
            let len = f64::hypot(b.0 - a.0, b.1 - a.1);
            // Total ink (sum of coverages) ≈ width × length (+ the round ends).
            let ink: f64 = img.pixels().map(|p| f64::from(p.0[0]) / 255.0).sum();
            assert!(
                (ink - 2.0 * len).abs() < 0.1 * 2.0 * len,
                "ink {ink} for length {len}"
            );
        }
    }

    #[test]
    fn lines_are_clipped_to_the_image() {
        let mut img = RgbImage::new(64, 48);
        // A line from far outside through the image and out again.
        draw_line(
            &mut img,
            Point2::new(-1e9, 24.0),
            Point2::new(1e9, 24.0),
            RED,
            2.0,
        )
        .unwrap();
        assert_eq!(count(&img, |p| *p == RED), 64);
        // Entirely outside: nothing.
        let mut img = RgbImage::new(64, 48);
        draw_line(
            &mut img,
            Point2::new(-50.0, -10.0),
            Point2::new(100.0, -10.0),
            RED,
            2.0,
        )
        .unwrap();
        assert_eq!(count(&img, |p| p.0 != [0, 0, 0]), 0);
    }

    #[test]
    fn bad_line_input_is_an_error() {
        let mut img = RgbImage::new(8, 8);
        let o = Point2::new(1.0, 1.0);
        assert_eq!(
            draw_line(&mut img, Point2::new(f64::NAN, 0.0), o, RED, 2.0),
            Err(GeomError::NonFinite)
        );
        for w in [0.0, -1.0, f64::INFINITY] {
            assert_eq!(
                draw_line(&mut img, o, o, RED, w),
                Err(GeomError::OutOfRange)
            );
        }
        let mut empty = RgbImage::new(0, 0);
        assert_eq!(draw_line(&mut empty, o, o, RED, 2.0), Ok(()));
    }

    #[test]
    fn box_facing_the_camera_draws_two_squares_and_four_edges_between() {
        // A 100 mm cube at 1000 mm: the front face (z = 950) projects to a
        // square of side 500·100/950 ≈ 52.6 px, the back face to 500·100/1050 ≈ 47.6 px.
        let bbox = Bbox3::from_extents([-50.0; 3], [100.0; 3]).unwrap();
        let mut img = RgbImage::new(640, 480);
        draw_box(&mut img, &K, &at([0.0, 0.0, 1000.0]), &bbox, ESTIMATE_BLUE).unwrap();
        let front: f64 = 500.0 * 50.0 / 950.0;
        let back: f64 = 500.0 * 50.0 / 1050.0;
        // Every projected corner is painted fully.
        for (hu, hv) in [(-1.0f64, -1.0f64), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
            for s in [front, back] {
                let (u, v) = (320.0 + hu * s, 240.0 + hv * s);
                assert_eq!(
                    *img.get_pixel(u.round() as u32, v.round() as u32),
                    ESTIMATE_BLUE
                );
            }
        }
        // Mid-edge pixels of both squares are painted, the centre is not.
        assert_eq!(
            *img.get_pixel(320, (240.0 - front).round() as u32),
            ESTIMATE_BLUE
        );
        assert_eq!(
            *img.get_pixel(320, (240.0 - back).round() as u32),
            ESTIMATE_BLUE
        );
        assert_eq!(img.get_pixel(320, 240).0, [0, 0, 0]);
        // Ink ≈ width × total projected edge length (8 square sides + 4 short
        // diagonals of length (front − back)·√2); the overlaps at the
        // corners are small.
        let length = 8.0 * (front + back) + 4.0 * (front - back) * 2f64.sqrt();
        let ink: f64 = img.pixels().map(|p| f64::from(p.0[2]) / 255.0).sum();
        assert!(
            (ink - 2.0 * length).abs() < 0.1 * 2.0 * length,
            "ink {ink}, length {length}"
        );
        assert_eq!(count(&img, |p| p.0[0] != 0 || p.0[1] != 0), 0);
    }

    #[test]
    fn parts_behind_the_camera_are_skipped() {
        let bbox = Bbox3::from_extents([-50.0; 3], [100.0; 3]).unwrap();
        // Entirely behind: nothing.
        let mut img = RgbImage::new(640, 480);
        draw_box(&mut img, &K, &at([0.0, 0.0, -200.0]), &bbox, GT_GREEN).unwrap();
        assert_eq!(count(&img, |p| p.0 != [0, 0, 0]), 0);
        // Straddling the camera plane (z from −10 to 90): only the far face
        // at z = 90 and the parts of the side edges from z = 1 to 90 are
        // drawn; the cut points project far outside and are clipped.
        let bbox = Bbox3::from_extents([-10.0, -10.0, -50.0], [20.0, 20.0, 100.0]).unwrap();
        let mut img = RgbImage::new(640, 480);
        draw_box(&mut img, &K, &at([0.0, 0.0, 40.0]), &bbox, GT_GREEN).unwrap();
        let s: f64 = 500.0 * 10.0 / 90.0;
        for (hu, hv) in [(-1.0f64, -1.0f64), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
            let (u, v) = (320.0 + hu * s, 240.0 + hv * s);
            assert_eq!(*img.get_pixel(u.round() as u32, v.round() as u32), GT_GREEN);
        }
        // At least the far square's perimeter is painted in full.
        assert!(count(&img, |p| *p == GT_GREEN) as f64 > 0.9 * 8.0 * s);
        assert_eq!(img.get_pixel(320, 240).0, [0, 0, 0]);
    }

    #[test]
    fn bad_pose_or_intrinsics_is_an_error() {
        let bbox = Bbox3::from_extents([-50.0; 3], [100.0; 3]).unwrap();
        let mut img = RgbImage::new(64, 48);
        let bad_k = Intrinsics { fx: 0.0, ..K };
        assert_eq!(
            draw_box(&mut img, &bad_k, &at([0.0, 0.0, 500.0]), &bbox, RED),
            Err(GeomError::BadIntrinsics)
        );
        assert_eq!(
            draw_pose(
                &mut img,
                &K,
                &at([f64::NAN, 0.0, 500.0]),
                &bbox,
                &Symmetry::None,
                RED
            ),
            Err(GeomError::NonFinite)
        );
    }

    fn z_axis() -> SymmetryAxis {
        SymmetryAxis::new(Vector3::z(), Point3::origin(), MirrorPlane::X).unwrap()
    }

    fn y_axis() -> SymmetryAxis {
        SymmetryAxis::new(Vector3::y(), Point3::origin(), MirrorPlane::X).unwrap()
    }

    #[test]
    fn cylinder_bounded_by_a_box_has_the_box_radius_and_length() {
        let bbox = Bbox3::from_extents([-20.0, -20.0, -30.0], [40.0, 40.0, 60.0]).unwrap();
        let c = Cylinder::bounded_by(&bbox, &z_axis());
        assert!((c.radius_mm - 20.0).abs() < 1e-12);
        assert!((c.h_min_mm + 30.0).abs() < 1e-12 && (c.h_max_mm - 30.0).abs() < 1e-12);
        assert!((c.e1.cross(&c.e2) - c.axis).norm() < 1e-12);
    }

    #[test]
    fn cylinder_seen_along_its_axis_is_two_circles() {
        // Radius 20 mm, z from −30 to 30, at 500 mm: circles of radius
        // 500·20/470 ≈ 21.3 px and 500·20/530 ≈ 18.9 px; the camera is on the
        // axis, so there is no silhouette.
        let bbox = Bbox3::from_extents([-20.0, -20.0, -30.0], [40.0, 40.0, 60.0]).unwrap();
        let sym = Symmetry::Revolution { axis: z_axis() };
        let mut img = RgbImage::new(640, 480);
        draw_pose(&mut img, &K, &at([0.0, 0.0, 500.0]), &bbox, &sym, GT_GREEN).unwrap();
        let (near, far) = (500.0 * 20.0 / 470.0, 500.0 * 20.0 / 530.0);
        for r in [near, far] {
            for i in 0..16 {
                let a = i as f64 * std::f64::consts::TAU / 16.0;
                let (u, v) = (320.0 + r * a.cos(), 240.0 + r * a.sin());
                let p = img.get_pixel(u.round() as u32, v.round() as u32);
                assert!(p.0[1] >= 128, "radius {r} angle {a}: {p:?}");
            }
        }
        // Between the circles and inside them: untouched.
        assert_eq!(img.get_pixel(320, 240).0, [0, 0, 0]);
        assert_eq!(img.get_pixel(330, 240).0, [0, 0, 0]);
        // Not a box: the box's corners (±20 mm at the front) are not drawn.
        let corner = 320.0 + near;
        assert_eq!(
            img.get_pixel(corner.round() as u32, (240.0 + near).round() as u32)
                .0,
            [0, 0, 0]
        );
        // Ink ≈ width × the two circumferences.
        let ink: f64 = img.pixels().map(|p| f64::from(p.0[1]) / 255.0).sum();
        let length = std::f64::consts::TAU * (near + far);
        assert!(
            (ink - 2.0 * length).abs() < 0.1 * 2.0 * length,
            "ink {ink}, length {length}"
        );
    }

    #[test]
    fn cylinder_seen_from_the_side_has_two_silhouette_lines() {
        // Axis along y (the image's v), radius 20 mm, 60 mm long, at 500 mm:
        // the silhouette rays graze the side at u = cx ± fx·r/√(ρ² − r²).
        let bbox = Bbox3::from_extents([-20.0, -30.0, -20.0], [40.0, 60.0, 40.0]).unwrap();
        let sym = Symmetry::Revolution { axis: y_axis() };
        let mut img = RgbImage::new(640, 480);
        draw_pose(&mut img, &K, &at([0.0, 0.0, 500.0]), &bbox, &sym, GT_GREEN).unwrap();
        let du = 500.0 * 20.0 / (500.0f64 * 500.0 - 400.0).sqrt();
        for v in [230, 240, 250] {
            for u in [320.0 - du, 320.0 + du] {
                assert!(
                    img.get_pixel(u.round() as u32, v).0[1] >= 128,
                    "u {u} v {v}"
                );
            }
            // Between the silhouettes at mid height: nothing.
            assert_eq!(img.get_pixel(320, v).0, [0, 0, 0]);
            assert_eq!(img.get_pixel(310, v).0, [0, 0, 0]);
        }
    }
}
