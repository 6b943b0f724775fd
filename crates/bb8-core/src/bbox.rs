//! The object's 3D bounding box, its 8 corners in one fixed order, and their
//! projections — the 2D targets of the pose net (paper §3.2).
//!
//! # Corner order
//! Corner `i` has bits `(bx, by, bz) = (i >> 2 & 1, i >> 1 & 1, i & 1)`; a
//! bit 0 takes the box minimum on that axis and 1 the maximum. So x varies
//! slowest and z fastest, min before max:
//!
//! | i | 0 | 1 | 2 | 3 | 4 | 5 | 6 | 7 |
//! |---|---|---|---|---|---|---|---|---|
//! | x | min | min | min | min | max | max | max | max |
//! | y | min | min | max | max | min | min | max | max |
//! | z | min | max | min | max | min | max | min | max |
//!
//! This order is written into every weights file (`bb8.bbox_corners_mm`).

use nalgebra::{Point2, Point3, Vector3};

use crate::{GeomError, Intrinsics, ObjToCam};

/// The 8 corners of a 3D box in the object frame \[mm\], in [`CORNER_BITS`] order.
pub type Corners3 = [Point3<f64>; 8];

/// The 8 projected corners \[px\], in [`CORNER_BITS`] order.
pub type Corners2 = [Point2<f64>; 8];

/// Corner `i` → which end (0 = min, 1 = max) of the box it takes on x, y, z.
#[rustfmt::skip]
pub const CORNER_BITS: [[u8; 3]; 8] = [
    [0, 0, 0], [0, 0, 1], [0, 1, 0], [0, 1, 1],
    [1, 0, 0], [1, 0, 1], [1, 1, 0], [1, 1, 1],
];

/// An axis-aligned box in the object frame \[mm\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bbox3 {
    /// Minimum corner \[mm\].
    pub min_mm: Point3<f64>,
    /// Maximum corner \[mm\].
    pub max_mm: Point3<f64>,
}

impl Bbox3 {
    /// Builds the box from BOP `models_info.json` extents: `min_x, min_y,
    /// min_z` and `size_x, size_y, size_z` \[mm\]. Sizes must be finite and > 0.
    pub fn from_extents(min_mm: [f64; 3], size_mm: [f64; 3]) -> Result<Self, GeomError> {
        if min_mm.iter().chain(size_mm.iter()).any(|v| !v.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        if size_mm.iter().any(|&s| s <= 0.0) {
            return Err(GeomError::Degenerate);
        }
        let min = Point3::from(min_mm);
        Ok(Self {
            min_mm: min,
            max_mm: min + Vector3::from(size_mm),
        })
    }

    /// The tight box of a vertex slice \[mm\]. Errors on an empty slice, a
    /// non-finite vertex or a box that is flat along some axis.
    pub fn from_points(points_mm: &[Point3<f64>]) -> Result<Self, GeomError> {
        let first = points_mm.first().ok_or(GeomError::BadMesh)?;
        let mut min = *first;
        let mut max = *first;
        for p in points_mm {
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                return Err(GeomError::NonFinite);
            }
            for a in 0..3 {
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
            }
        }
        let size = max - min;
        Self::from_extents([min.x, min.y, min.z], [size.x, size.y, size.z])
    }

    /// Box size along x, y, z \[mm\].
    pub fn size_mm(&self) -> Vector3<f64> {
        self.max_mm - self.min_mm
    }

    /// Box centre \[mm\].
    pub fn center_mm(&self) -> Point3<f64> {
        nalgebra::center(&self.min_mm, &self.max_mm)
    }

    /// Length of the box diagonal \[mm\].
    pub fn diagonal_mm(&self) -> f64 {
        self.size_mm().norm()
    }

    /// The 8 corners in the documented order.
    ///
    /// # Example
    /// ```
    /// # use bb8_core::Bbox3;
    /// let b = Bbox3::from_extents([-1.0, -2.0, -3.0], [2.0, 4.0, 6.0]).unwrap();
    /// let c = b.corners();
    /// assert_eq!(c[0].coords.as_slice(), &[-1.0, -2.0, -3.0]);
    /// assert_eq!(c[1].coords.as_slice(), &[-1.0, -2.0, 3.0]);
    /// assert_eq!(c[4].coords.as_slice(), &[1.0, -2.0, -3.0]);
    /// ```
    pub fn corners(&self) -> Corners3 {
        let mut out = [Point3::origin(); 8];
        for (c, bits) in out.iter_mut().zip(CORNER_BITS.iter()) {
            for a in 0..3 {
                c[a] = if bits[a] == 0 {
                    self.min_mm[a]
                } else {
                    self.max_mm[a]
                };
            }
        }
        out
    }
}

/// A 2D axis-aligned box in pixels: `[u_min, v_min] – [u_max, v_max]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Box2 {
    /// Smallest u \[px\].
    pub u_min: f64,
    /// Smallest v \[px\].
    pub v_min: f64,
    /// Largest u \[px\].
    pub u_max: f64,
    /// Largest v \[px\].
    pub v_max: f64,
}

impl Box2 {
    /// The tight box of a non-empty point slice \[px\]. Errors on an empty slice
    /// or a non-finite point.
    pub fn from_points(uv: &[Point2<f64>]) -> Result<Self, GeomError> {
        let mut b: Option<Self> = None;
        for p in uv {
            b = Some(Self::grown(b, p)?);
        }
        b.ok_or(GeomError::TooFewPoints { needed: 1, got: 0 })
    }

    /// `b` grown to hold `p` \[px\] (the box of `p` alone for `None`), for
    /// building a box point by point without a buffer. Errors:
    /// [`GeomError::NonFinite`] for a non-finite point.
    pub fn grown(b: Option<Self>, p: &Point2<f64>) -> Result<Self, GeomError> {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        Ok(match b {
            None => Self {
                u_min: p.x,
                v_min: p.y,
                u_max: p.x,
                v_max: p.y,
            },
            Some(b) => Self {
                u_min: b.u_min.min(p.x),
                v_min: b.v_min.min(p.y),
                u_max: b.u_max.max(p.x),
                v_max: b.v_max.max(p.y),
            },
        })
    }

    /// Width \[px\].
    pub fn width(&self) -> f64 {
        self.u_max - self.u_min
    }

    /// Height \[px\].
    pub fn height(&self) -> f64 {
        self.v_max - self.v_min
    }

    /// Centre \[px\].
    pub fn center(&self) -> Point2<f64> {
        Point2::new(
            0.5 * (self.u_min + self.u_max),
            0.5 * (self.v_min + self.v_max),
        )
    }

    /// Intersection over union with `other` (0–1): 0 for boxes that do not
    /// overlap, and for two of zero area; NaN-free for finite boxes.
    pub fn iou(&self, other: &Self) -> f64 {
        let area = |b: &Self| b.width().max(0.0) * b.height().max(0.0);
        let w = self.u_max.min(other.u_max) - self.u_min.max(other.u_min);
        let h = self.v_max.min(other.v_max) - self.v_min.max(other.v_min);
        let inter = w.max(0.0) * h.max(0.0);
        let union = area(self) + area(other) - inter;
        if union > 0.0 {
            (inter / union).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// Projects the 8 corners of `bbox` under `pose` with intrinsics `k` \[px\].
///
/// Errors: bad intrinsics, non-finite pose, or a corner on or behind the
/// camera plane.
pub fn project_corners(
    bbox: &Bbox3,
    pose: &ObjToCam,
    k: &Intrinsics,
) -> Result<Corners2, GeomError> {
    project_points(&bbox.corners(), pose, k)
}

/// Projects 8 object-frame points \[mm\] under `pose` with intrinsics `k` \[px\].
pub fn project_points(
    p_obj: &Corners3,
    pose: &ObjToCam,
    k: &Intrinsics,
) -> Result<Corners2, GeomError> {
    k.validate()?;
    let mut out = [Point2::origin(); 8];
    for (o, p) in out.iter_mut().zip(p_obj.iter()) {
        *o = k.project(&pose.transform_point(p))?;
    }
    Ok(out)
}

/// Projects any number of object-frame points \[mm\] into `out` \[px\]
/// (allocation-free). `out.len()` must equal `p_obj.len()`.
pub fn project_into(
    p_obj: &[Point3<f64>],
    pose: &ObjToCam,
    k: &Intrinsics,
    out: &mut [Point2<f64>],
) -> Result<(), GeomError> {
    k.validate()?;
    if p_obj.len() != out.len() {
        return Err(GeomError::LengthMismatch {
            obj: p_obj.len(),
            img: out.len(),
        });
    }
    for (o, p) in out.iter_mut().zip(p_obj.iter()) {
        *o = k.project(&pose.transform_point(p))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn corners_follow_the_bit_table() {
        let b = Bbox3::from_extents([-37.9343, -38.7996, -45.8845], [75.8686, 77.5992, 91.769])
            .unwrap();
        let c = b.corners();
        for (i, p) in c.iter().enumerate() {
            assert_eq!(p.x > 0.0, i & 4 != 0);
            assert_eq!(p.y > 0.0, i & 2 != 0);
            assert_eq!(p.z > 0.0, i & 1 != 0);
        }
    }

    #[test]
    fn rejects_flat_and_nan_boxes() {
        assert_eq!(
            Bbox3::from_extents([0.0; 3], [1.0, 0.0, 1.0]),
            Err(GeomError::Degenerate)
        );
        assert_eq!(
            Bbox3::from_extents([f64::NAN, 0.0, 0.0], [1.0; 3]),
            Err(GeomError::NonFinite)
        );
        assert_eq!(Bbox3::from_points(&[]), Err(GeomError::BadMesh));
    }

    #[test]
    fn projection_and_2d_box() {
        let b = Bbox3::from_extents([-10.0; 3], [20.0; 3]).unwrap();
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0).unwrap();
        let pose = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 500.0));
        let uv = project_corners(&b, &pose, &k).unwrap();
        let bb = Box2::from_points(&uv).unwrap();
        // Nearest face at z = 490: half-size 10 · 500 / 490.
        let half = 10.0 * 500.0 / 490.0;
        assert!((bb.width() - 2.0 * half).abs() < 1e-9);
        assert!((bb.center().x - 320.0).abs() < 1e-9);
        let behind = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 5.0));
        assert_eq!(
            project_corners(&b, &behind, &k),
            Err(GeomError::BehindCamera)
        );
    }

    #[test]
    fn iou_of_boxes() {
        let b = |u0, v0, u1, v1| Box2 {
            u_min: u0,
            v_min: v0,
            u_max: u1,
            v_max: v1,
        };
        let a = b(0.0, 0.0, 10.0, 10.0);
        assert_eq!(a.iou(&a), 1.0);
        // Half of a overlaps b of the same size: 50 / 150.
        assert!((a.iou(&b(5.0, 0.0, 15.0, 10.0)) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(a.iou(&b(20.0, 20.0, 30.0, 30.0)), 0.0);
        assert_eq!(a.iou(&b(2.0, 2.0, 4.0, 4.0)), 0.04);
        let flat = b(1.0, 1.0, 1.0, 1.0);
        assert_eq!(flat.iou(&flat), 0.0);
    }
}
