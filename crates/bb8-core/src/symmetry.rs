//! Objects with an axis of symmetry: the rotation angle β of a pose, its range
//! label (the classifier `k` target), reduction of training poses to the
//! restricted range, the run-time undo, and BOP's symmetry transforms for the
//! MSSD/MSPD metrics (paper §3.3; Hodaň et al., BOP, ECCV 2018/2020).
//!
//! # The rotation angle β
//! β is the azimuth, about the symmetry axis, of the camera centre expressed
//! in the object frame (`c = −Rᵀt`, [`ObjToCam::camera_center_obj`]):
//!
//! ```text
//! d = c − p0,   β = atan2(d·e2, d·e1)      (p0 on the axis, e1 ⊥ a, e2 = a × e1)
//! ```
//!
//! Why this definition is sound:
//! - *Roll-free.* Two cameras at the same centre see the same object up to an
//!   image-plane rotation; only the viewing direction relative to the axis
//!   creates the ambiguity the paper removes, and β depends on nothing else.
//! - *Symmetries shift β by α.* Composing a pose with the object-frame
//!   rotation `T(θ)` about the axis (`pose ∘ T(θ)`, [`SymmetryAxis::rotation`])
//!   moves the camera centre to `T(θ)⁻¹ c`, i.e. `β ↦ β − θ`. For a symmetry
//!   (`θ = kα`) the image is unchanged, so every pose has an equivalent one
//!   with β ∈ [0, α).
//! - *Mirroring maps β to α − β.* Mirroring the image is the camera-frame
//!   reflection `S = diag(−1, 1, 1)`; for an object with a mirror plane `P`
//!   containing the axis, the mirrored image shows the pose `R' = S·R·P`,
//!   `t' = S·t` ([`crate::mirror`]), whose camera centre is
//!   `−R'ᵀt' = −P·Rᵀ·S·S·t = P·c`. With e1 in the mirror plane (e2 along its
//!   normal), `P` flips the e2 component: `β ↦ −β ≡ α − β (mod α)` — the
//!   paper's "appears with rotation angle α − β".
//!
//! The reference e1 is the unit vector `a × n` (`n` the mirror-plane normal)
//! for [`Symmetry::Discrete`] and [`Symmetry::Revolution`]. For
//! [`Symmetry::NearlySymmetric`] the π rotation is only approximately a
//! symmetry, so the paper's rule ("mirror r2, r4; add π for r3, r4") needs
//! the mirror to map β to `π − β` exactly (not only mod π); that holds with
//! e1 = n (the mirror plane at β = π/2), which is the reference used there.
//! The camera on the axis itself (d ∥ a, to [`AXIS_POLE_REL_TOL`]) has no
//! azimuth; β = 0 there.
//!
//! # Ranges (paper §3.3)
//! - Discrete, order n, `α = 2π/n`: `r1 = [0, α/2)`, `r2 = [α/2, α)` of β mod α.
//!   Training poses are rotated by a multiple of α into [0, α); those in r2
//!   are replaced by their mirrored equivalent (`β ↦ α − β ∈ r1`) and the
//!   training image must be mirrored.
//! - Revolution (angle of symmetry 0): every pose is canonicalised to β = 0;
//!   the ranges are the halves `[0, π)`, `[π, 2π)` of β, and r2 poses are
//!   mirrored ("mirror the training images with angles of rotation in r2").
//! - Nearly symmetric (period 2π, approximate order 2): `r1..r4` are the
//!   quarter turns of β; r3, r4 are rotated by π (approximately the same
//!   appearance) and r2, r4 are mirrored. At run time, π is added back for
//!   r3, r4 ([`Symmetry::restore_from_window`]).
//!
//! A range boundary is half-open in the paper. Because mirroring maps the
//! boundary α/2 onto itself and rounding moves recomputed angles by ~1e-15,
//! the unmirrored ranges here are widened by [`RANGE_EDGE_TOL_RAD`] on both
//! sides (so `[−tol, α/2 + tol]` for r1): reduction is then idempotent and its
//! mirrored outputs land strictly inside r1.
//!
//! # Known limitations
//! - One axis only. Symmetry groups with several rotation axes (a cube, a
//!   cylinder with a flip symmetry) are rejected with
//!   [`GeomError::BadSymmetry`]; their BOP transforms still work with
//!   [`bop_symmetry_transforms`], which is independent of [`Symmetry`].
//! - Mirroring assumes the object has a mirror plane containing the axis,
//!   with its normal along an object axis ([`MirrorPlane`]). The constructors
//!   idealise: the axis is projected into the plane (tilt at most
//!   [`MAX_MIRROR_TILT_DEG`]) and its point onto the plane, so the laws above
//!   hold exactly for the idealised object. The 4-range case is the paper's
//!   α = π (T-LESS object 5).

use nalgebra::{Matrix3, Point3, Rotation3, Unit, Vector2, Vector3};

use crate::mirror::{mirror_pose, MirrorPlane};
use crate::pose::{rotation_from_matrix, rotation_to_exp_map, ROTATION_TOL};
use crate::{math, GeomError, ObjToCam};

use core::f64::consts::{FRAC_PI_2, PI, TAU};

/// Widening of the unmirrored ranges at their edges \[rad\], so that reduction
/// is idempotent under rounding (recomputed angles move by ~1e-15 rad).
pub const RANGE_EDGE_TOL_RAD: f64 = 1e-9;

/// A camera centre closer to the axis than this fraction of its distance
/// to the axis point counts as on the axis (β = 0): below it the azimuth is
/// rounding noise (the camera centre `−Rᵀt` carries ~1e-16·|t| of it).
pub const AXIS_POLE_REL_TOL: f64 = 1e-12;

/// Largest deviation \[deg\] of a BOP discrete symmetry's rotation angle from a
/// multiple of `2π/n`. LM-O glue (obj 11) is 1.53° off 180°, eggbox (obj 10)
/// 0.19°. Capped at α/4 for high orders.
pub const MAX_ORDER_ANGLE_ERR_DEG: f64 = 3.0;

/// Largest angle \[deg\] between the axes of the transforms of one symmetry.
pub const MAX_AXIS_SPREAD_DEG: f64 = 3.0;

/// Largest angle \[deg\] between the symmetry axis and its mirror plane.
/// The LM-O eggbox axis is 0.51° off the object z axis, glue 0.14°.
pub const MAX_MIRROR_TILT_DEG: f64 = 3.0;

/// Largest residual \[mm\] of a BOP discrete symmetry's translation against a
/// pure rotation about the fitted axis line. LM-O eggbox shows a 0.075 mm
/// screw component along its axis, glue 0.031 mm.
pub const MAX_SYMMETRY_RESIDUAL_MM: f64 = 1.0;

/// bop_toolkit's default `max_sym_disc_step` (eval_calc_errors.py): the
/// largest fraction of the object diameter that a vertex travels between two
/// consecutive discretised rotations of a continuous symmetry.
pub const BOP_MAX_SYM_DISC_STEP: f64 = 0.01;

/// Upper bound on the discretisation steps of one continuous symmetry, which
/// keeps [`bop_symmetry_count`] from overflowing on a tiny step.
pub const MAX_CONTINUOUS_STEPS: usize = 1 << 20;

/// A BOP `symmetries_continuous` entry: rotation axis (any length > 0) and a
/// point on it \[mm\], in the object frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousSymmetry {
    /// Axis direction (normalised on use).
    pub axis: [f64; 3],
    /// A point on the axis \[mm\] (BOP `offset`).
    pub offset_mm: [f64; 3],
}

/// A symmetry axis line of the object frame and the mirror plane used with it.
///
/// Invariants (established by [`SymmetryAxis::new`]): `axis_obj` lies in the
/// mirror plane, `point_obj_mm` is the point of the axis line nearest to the
/// origin and lies in the plane, and the largest component of `axis_obj` is
/// positive (a deterministic sign for β).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct SymmetryAxis {
    /// Unit axis direction, object frame.
    pub axis_obj: Unit<Vector3<f64>>,
    /// The point of the axis nearest to the object origin \[mm\].
    pub point_obj_mm: Point3<f64>,
    /// The mirror plane of the object, containing the axis.
    pub mirror: MirrorPlane,
}

/// Where β is measured from (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reference {
    /// e1 = a × n lies in the mirror plane: mirroring maps β ↦ −β.
    InMirrorPlane,
    /// e1 = n: mirroring maps β ↦ π − β.
    MirrorNormal,
}

impl SymmetryAxis {
    /// Builds an axis line through `point_obj_mm` along `axis_obj` (any
    /// length > 0) with the mirror plane `mirror`, idealised so that the axis
    /// and its point lie in the plane.
    ///
    /// Errors: [`GeomError::NonFinite`]; [`GeomError::BadSymmetry`] for a zero
    /// axis or one tilted more than [`MAX_MIRROR_TILT_DEG`] out of the plane.
    pub fn new(
        axis_obj: Vector3<f64>,
        point_obj_mm: Point3<f64>,
        mirror: MirrorPlane,
    ) -> Result<Self, GeomError> {
        if !(axis_obj
            .iter()
            .chain(point_obj_mm.iter())
            .all(|v| v.is_finite()))
        {
            return Err(GeomError::NonFinite);
        }
        let norm = axis_obj.norm();
        if norm <= f64::EPSILON {
            return Err(GeomError::BadSymmetry);
        }
        let a = axis_obj / norm;
        let k = mirror.axis_index();
        if math::abs(a[k]) > math::sin(MAX_MIRROR_TILT_DEG.to_radians()) {
            return Err(GeomError::BadSymmetry);
        }
        let mut a = a;
        a[k] = 0.0;
        let mut a = a.normalize();
        let imax = a.iamax();
        if a[imax] < 0.0 {
            a = -a;
        }
        let mut p = point_obj_mm.coords;
        p -= a * p.dot(&a);
        p[k] = 0.0;
        Ok(Self {
            axis_obj: Unit::new_unchecked(a),
            point_obj_mm: Point3::from(p),
            mirror,
        })
    }

    /// The object-frame rotation `T(θ)` about the axis line by `angle_rad`
    /// (right hand about `axis_obj`), as an object-to-object transform:
    /// `x ↦ Rot(θ)(x − p0) + p0`. `pose ∘ T(θ)` has the angle `β − θ`.
    pub fn rotation(&self, angle_rad: f64) -> ObjToCam {
        let r = Rotation3::from_axis_angle(&self.axis_obj, angle_rad);
        let p0 = self.point_obj_mm.coords;
        ObjToCam::new(r, p0 - r * p0)
    }

    /// The unit reference directions (e1, e2) perpendicular to the axis.
    fn frame(&self, reference: Reference) -> (Vector3<f64>, Vector3<f64>) {
        let n = self.mirror.normal_obj().into_inner();
        let a = self.axis_obj.into_inner();
        // a ⊥ n exactly (SymmetryAxis::new), so both choices are unit vectors.
        let e1 = match reference {
            Reference::InMirrorPlane => a.cross(&n),
            Reference::MirrorNormal => n,
        };
        (e1, a.cross(&e1))
    }

    /// Azimuth of the camera centre about the axis \[rad\], in [−π, π].
    fn azimuth_rad(&self, pose: &ObjToCam, reference: Reference) -> Result<f64, GeomError> {
        if !pose.is_finite() {
            return Err(GeomError::NonFinite);
        }
        let d = pose.camera_center_obj() - self.point_obj_mm;
        let (e1, e2) = self.frame(reference);
        let (x, y) = (d.dot(&e1), d.dot(&e2));
        if math::sqrt(x * x + y * y) <= AXIS_POLE_REL_TOL * d.norm() {
            return Ok(0.0);
        }
        Ok(math::atan2(y, x))
    }
}

/// The range label of a pose: the classifier `k`'s target (paper §3.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoseRange {
    /// The training range (`[0, α/2)`, or the first quarter turn).
    R1,
    /// Second half (or quarter): mirrored.
    R2,
    /// Third quarter (4-range case): rotated by π.
    R3,
    /// Fourth quarter (4-range case): rotated by π and mirrored.
    R4,
}

impl PoseRange {
    /// The class index 0..=3 of the label.
    pub const fn index(self) -> u8 {
        match self {
            Self::R1 => 0,
            Self::R2 => 1,
            Self::R3 => 2,
            Self::R4 => 3,
        }
    }

    /// The label of a class index (0..=3), else [`GeomError::OutOfRange`].
    pub const fn from_index(index: u8) -> Result<Self, GeomError> {
        match index {
            0 => Ok(Self::R1),
            1 => Ok(Self::R2),
            2 => Ok(Self::R3),
            3 => Ok(Self::R4),
            _ => Err(GeomError::OutOfRange),
        }
    }

    /// Whether the window is mirrored for this range (r2, r4).
    pub const fn mirrored(self) -> bool {
        matches!(self, Self::R2 | Self::R4)
    }

    /// Whether π is subtracted in training and added back at run time (r3, r4).
    pub const fn shifted_by_pi(self) -> bool {
        matches!(self, Self::R3 | Self::R4)
    }
}

/// A training pose mapped into the restricted range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reduced {
    /// The pose to train the corner net on, with β in r1 (in the mirrored
    /// image's camera frame when `mirrored`).
    pub pose: ObjToCam,
    /// Whether the training image must be mirrored left to right.
    pub mirrored: bool,
    /// The range label of the input pose (the classifier target).
    pub range: PoseRange,
}

/// An object's rotational symmetry (paper §3.3). `Copy`, no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Symmetry {
    /// No symmetry: one range, poses are used as they are.
    None,
    /// Rotations by multiples of `α = 2π/order` about the axis are symmetries.
    /// Built with [`Symmetry::discrete`] or [`Symmetry::from_bop`].
    #[non_exhaustive]
    Discrete {
        /// The axis and mirror plane.
        axis: SymmetryAxis,
        /// The order n ≥ 2.
        order: u8,
    },
    /// Every rotation about the axis is a symmetry (angle of symmetry 0).
    Revolution {
        /// The axis and mirror plane.
        axis: SymmetryAxis,
    },
    /// The paper's "not exactly symmetrical" case: a rotation by π is nearly a
    /// symmetry; four ranges r1..r4 of β ∈ [0, 2π).
    NearlySymmetric {
        /// The axis and mirror plane.
        axis: SymmetryAxis,
    },
}

/// The range index (0..=m) of β ∈ [0, m·half); m means "wrap to 0". Odd
/// (mirrored) ranges shrink by [`RANGE_EDGE_TOL_RAD`] on each side.
fn split(beta: f64, half: f64, m: u8) -> u8 {
    let qf = math::floor(beta / half);
    let q0 = if qf <= 0.0 {
        0
    } else if qf >= f64::from(m - 1) {
        m - 1
    } else {
        qf as u8
    };
    let r = beta - f64::from(q0) * half;
    if q0 % 2 == 1 {
        if r < RANGE_EDGE_TOL_RAD {
            return q0 - 1;
        }
        if r > half - RANGE_EDGE_TOL_RAD {
            return q0 + 1;
        }
    }
    q0
}

impl Symmetry {
    /// A discrete symmetry of order `order` (≥ 2, else
    /// [`GeomError::BadSymmetry`]).
    pub fn discrete(axis: SymmetryAxis, order: u8) -> Result<Self, GeomError> {
        if order < 2 {
            return Err(GeomError::BadSymmetry);
        }
        Ok(Self::Discrete { axis, order })
    }

    /// Builds the symmetry from a BOP `models_info.json` entry:
    /// `symmetries_discrete` (row-major 4×4 object-to-object transforms,
    /// translation \[mm\]) and `symmetries_continuous`, with the object's
    /// mirror plane (which BOP does not record).
    ///
    /// No entries give [`Symmetry::None`]; continuous entries give
    /// [`Symmetry::Revolution`] (discrete entries must then be rotations about
    /// the same axis); discrete entries give [`Symmetry::Discrete`] with the
    /// order n recovered from the smallest rotation angle `2π/n`.
    ///
    /// Errors: [`GeomError::NonFinite`]; [`GeomError::BadSymmetry`] for a
    /// matrix that is not a rigid transform, an identity, axes that disagree
    /// by more than [`MAX_AXIS_SPREAD_DEG`], angles that are not multiples of
    /// `2π/n` (to [`MAX_ORDER_ANGLE_ERR_DEG`]), a translation that is not a
    /// rotation about one line (to [`MAX_SYMMETRY_RESIDUAL_MM`]), or an axis
    /// out of the mirror plane.
    ///
    /// # Example
    /// ```
    /// # use bb8_core::{mirror::MirrorPlane, symmetry::Symmetry};
    /// // LM-O eggbox (obj 10): one ≈180° rotation about ≈z.
    /// let eggbox = [[-0.999964, -0.00333777, -0.0077452, 0.232611,
    ///                0.00321462, -0.999869, 0.0158593, 0.694388,
    ///                -0.00779712, 0.0158338, 0.999844, -0.0792063,
    ///                0.0, 0.0, 0.0, 1.0]];
    /// let s = Symmetry::from_bop(&eggbox, &[], MirrorPlane::X).unwrap();
    /// assert!(matches!(s, Symmetry::Discrete { order: 2, .. }));
    /// assert!(s.axis().unwrap().axis_obj.z > 0.9999);
    /// ```
    pub fn from_bop(
        discrete: &[[f64; 16]],
        continuous: &[ContinuousSymmetry],
        mirror: MirrorPlane,
    ) -> Result<Self, GeomError> {
        if let Some(first) = continuous.first() {
            let a0 = continuous_axis(first)?;
            for c in continuous {
                let a = continuous_axis(c)?;
                if angle_between_lines_deg(&a, &a0) > MAX_AXIS_SPREAD_DEG {
                    return Err(GeomError::BadSymmetry);
                }
            }
            for m in discrete {
                let t = bop_transform(m)?;
                let e = rotation_to_exp_map(&t.cam_r_obj);
                if e.norm() < MAX_ORDER_ANGLE_ERR_DEG.to_radians()
                    || angle_between_lines_deg(&e, &a0) > MAX_AXIS_SPREAD_DEG
                {
                    return Err(GeomError::BadSymmetry);
                }
            }
            let axis = SymmetryAxis::new(a0, Point3::from(first.offset_mm), mirror)?;
            return Ok(Self::Revolution { axis });
        }
        let Some(first) = discrete.first() else {
            return Ok(Self::None);
        };
        let (ref_axis, _) = axis_angle(&bop_transform(first)?)?;
        // Sign-aligned axes and angles in (0, 2π).
        let mut axis_sum = Vector3::zeros();
        let mut min_angle = TAU;
        for m in discrete {
            let (a, ang) = aligned_axis_angle(&bop_transform(m)?, &ref_axis)?;
            if angle_between_lines_deg(&a, &ref_axis) > MAX_AXIS_SPREAD_DEG {
                return Err(GeomError::BadSymmetry);
            }
            axis_sum += a;
            min_angle = min_angle.min(ang.min(TAU - ang));
        }
        let axis_dir = axis_sum.normalize();
        let order_f = math::round(TAU / min_angle);
        if !(2.0..=f64::from(u8::MAX)).contains(&order_f) {
            return Err(GeomError::BadSymmetry);
        }
        let order = order_f as u8;
        let alpha = TAU / order_f;
        let tol = MAX_ORDER_ANGLE_ERR_DEG.to_radians().min(0.25 * alpha);
        // Fit the axis point p0 (⊥ axis) to t = (I − R) p0 by least squares in
        // the plane ⊥ axis: (I − R)ᵀ(I − R) = (2 − 2 cos θ) I there.
        let (e1, e2) = perpendicular_basis(&axis_dir);
        let mut rhs = Vector2::zeros();
        let mut weight = 0.0;
        for m in discrete {
            let t = bop_transform(m)?;
            let (_, ang) = aligned_axis_angle(&t, &axis_dir)?;
            let multiple = math::round(ang / alpha);
            if math::abs(ang - multiple * alpha) > tol || multiple == 0.0 || multiple == order_f {
                return Err(GeomError::BadSymmetry);
            }
            let (s, c) = (math::sin(ang), math::cos(ang));
            let tp = Vector2::new(t.cam_t_obj.dot(&e1), t.cam_t_obj.dot(&e2));
            rhs += Vector2::new((1.0 - c) * tp.x - s * tp.y, s * tp.x + (1.0 - c) * tp.y);
            weight += 2.0 - 2.0 * c;
        }
        let p2 = rhs / weight;
        let p0 = e1 * p2.x + e2 * p2.y;
        for m in discrete {
            let t = bop_transform(m)?;
            let residual = t.cam_t_obj - (p0 - t.cam_r_obj * p0);
            if residual.norm() > MAX_SYMMETRY_RESIDUAL_MM {
                return Err(GeomError::BadSymmetry);
            }
        }
        let axis = SymmetryAxis::new(axis_dir, Point3::from(p0), mirror)?;
        Self::discrete(axis, order)
    }

    /// The 4-range variant of an order-2 discrete symmetry (the paper's
    /// handling of T-LESS object 5); [`GeomError::BadSymmetry`] otherwise.
    pub fn into_nearly_symmetric(self) -> Result<Self, GeomError> {
        match self {
            Self::Discrete { axis, order: 2 } => Ok(Self::NearlySymmetric { axis }),
            Self::NearlySymmetric { .. } => Ok(self),
            _ => Err(GeomError::BadSymmetry),
        }
    }

    /// The symmetry axis, if any.
    pub fn axis(&self) -> Option<&SymmetryAxis> {
        match self {
            Self::None => None,
            Self::Discrete { axis, .. }
            | Self::Revolution { axis }
            | Self::NearlySymmetric { axis } => Some(axis),
        }
    }

    /// The paper's angle of symmetry α \[rad\]: `2π/n`, 0 for revolution, π
    /// (approximately) for the nearly symmetric case; `None` without symmetry.
    pub fn angle_of_symmetry_rad(&self) -> Option<f64> {
        match self {
            Self::None => None,
            Self::Discrete { order, .. } => Some(TAU / f64::from(*order)),
            Self::Revolution { .. } => Some(0.0),
            Self::NearlySymmetric { .. } => Some(PI),
        }
    }

    /// The number of ranges, i.e. of classifier classes: 1, 2, 2 or 4.
    pub const fn num_ranges(&self) -> u8 {
        match self {
            Self::None => 1,
            Self::Discrete { .. } | Self::Revolution { .. } => 2,
            Self::NearlySymmetric { .. } => 4,
        }
    }

    /// The rotation angle β of a pose \[rad\]: in [0, α) for a discrete
    /// symmetry, in [0, 2π) otherwise, 0 without symmetry (module docs).
    ///
    /// Errors: [`GeomError::NonFinite`] for a non-finite pose.
    pub fn angle_rad(&self, pose: &ObjToCam) -> Result<f64, GeomError> {
        match self {
            Self::None => {
                if pose.is_finite() {
                    Ok(0.0)
                } else {
                    Err(GeomError::NonFinite)
                }
            }
            Self::Discrete { axis, order } => Ok(math::rem_euclid(
                axis.azimuth_rad(pose, Reference::InMirrorPlane)?,
                TAU / f64::from(*order),
            )),
            Self::Revolution { axis } => Ok(math::rem_euclid(
                axis.azimuth_rad(pose, Reference::InMirrorPlane)?,
                TAU,
            )),
            Self::NearlySymmetric { axis } => Ok(math::rem_euclid(
                axis.azimuth_rad(pose, Reference::MirrorNormal)?,
                TAU,
            )),
        }
    }

    /// The range label of a pose (the classifier target).
    ///
    /// Errors: [`GeomError::NonFinite`] for a non-finite pose.
    pub fn range_of(&self, pose: &ObjToCam) -> Result<PoseRange, GeomError> {
        Ok(self.reduce(pose)?.range)
    }

    /// Maps a training pose into the restricted range: rotates the object by
    /// a symmetry (or, for r3/r4 of the nearly symmetric case, by π) and, in
    /// a mirrored range, replaces the pose by the one the mirrored image
    /// shows. See the module docs for each case.
    ///
    /// Errors: [`GeomError::NonFinite`] for a non-finite pose.
    ///
    /// # Example
    /// ```
    /// # use bb8_core::{mirror::MirrorPlane, symmetry::{PoseRange, Symmetry, SymmetryAxis}, ObjToCam};
    /// # use nalgebra::{Point3, Rotation3, Vector3};
    /// let axis = SymmetryAxis::new(Vector3::z(), Point3::origin(), MirrorPlane::X).unwrap();
    /// let s = Symmetry::discrete(axis, 4).unwrap(); // α = 90°
    /// // Camera centre at azimuth 60° (from e1 = z × x = y towards e2 = −x).
    /// let b = 60f64.to_radians();
    /// let c = Vector3::new(-b.sin(), b.cos(), 0.5) * 1000.0;
    /// let pose = ObjToCam::new(Rotation3::identity(), -c);
    /// let r = s.reduce(&pose).unwrap();
    /// assert_eq!((r.range, r.mirrored), (PoseRange::R2, true));
    /// assert!((s.angle_rad(&r.pose).unwrap() - 30f64.to_radians()).abs() < 1e-12);
    /// ```
    pub fn reduce(&self, pose: &ObjToCam) -> Result<Reduced, GeomError> {
        match self {
            Self::None => {
                if !pose.is_finite() {
                    return Err(GeomError::NonFinite);
                }
                Ok(Reduced {
                    pose: *pose,
                    mirrored: false,
                    range: PoseRange::R1,
                })
            }
            Self::Discrete { axis, order } => {
                let alpha = TAU / f64::from(*order);
                let phi = axis.azimuth_rad(pose, Reference::InMirrorPlane)?;
                // |φ| ≤ π and α ≥ 2π/255, so k fits an i32 easily.
                let mut k = math::floor(phi / alpha) as i32;
                let mut beta = phi - f64::from(k) * alpha;
                if beta >= alpha {
                    beta -= alpha;
                    k += 1;
                } else if beta < 0.0 {
                    beta += alpha;
                    k -= 1;
                }
                let mut q = split(beta, 0.5 * alpha, 2);
                if q == 2 {
                    q = 0;
                    k += 1;
                }
                let p1 = if k == 0 {
                    *pose
                } else {
                    pose.compose(&axis.rotation(f64::from(k) * alpha))
                };
                Ok(if q == 1 {
                    Reduced {
                        pose: mirror_pose(&p1, axis.mirror).compose(&axis.rotation(-alpha)),
                        mirrored: true,
                        range: PoseRange::R2,
                    }
                } else {
                    Reduced {
                        pose: p1,
                        mirrored: false,
                        range: PoseRange::R1,
                    }
                })
            }
            Self::Revolution { axis } => {
                let phi = axis.azimuth_rad(pose, Reference::InMirrorPlane)?;
                let q = split(math::rem_euclid(phi, TAU), PI, 2);
                let p1 = pose.compose(&axis.rotation(phi));
                Ok(if q == 1 {
                    Reduced {
                        pose: mirror_pose(&p1, axis.mirror),
                        mirrored: true,
                        range: PoseRange::R2,
                    }
                } else {
                    Reduced {
                        pose: p1,
                        mirrored: false,
                        range: PoseRange::R1,
                    }
                })
            }
            Self::NearlySymmetric { axis } => {
                let phi = axis.azimuth_rad(pose, Reference::MirrorNormal)?;
                let q = split(math::rem_euclid(phi, TAU), FRAC_PI_2, 4) % 4;
                let range = PoseRange::from_index(q)?;
                let p1 = if range.shifted_by_pi() {
                    pose.compose(&axis.rotation(PI))
                } else {
                    *pose
                };
                let mirrored = range.mirrored();
                Ok(Reduced {
                    pose: if mirrored {
                        mirror_pose(&p1, axis.mirror)
                    } else {
                        p1
                    },
                    mirrored,
                    range,
                })
            }
        }
    }

    /// Run time, after corner un-mirroring in 2D: the pose solved in the real
    /// image from the un-mirrored corners, with π added back for r3/r4 of
    /// the nearly symmetric case. For the other cases the pose is returned
    /// unchanged (it differs from the truth at most by a symmetry).
    ///
    /// Errors: [`GeomError::NonFinite`]; [`GeomError::OutOfRange`] for a
    /// range this symmetry does not have.
    pub fn restore_from_unmirrored(
        &self,
        pose_image: &ObjToCam,
        range: PoseRange,
    ) -> Result<ObjToCam, GeomError> {
        self.check_range(pose_image, range)?;
        match self {
            Self::NearlySymmetric { axis } if range.shifted_by_pi() => {
                Ok(pose_image.compose(&axis.rotation(-PI)))
            }
            _ => Ok(*pose_image),
        }
    }

    /// Run time: the pose of the real image from the pose solved in the
    /// window the corner net saw (mirrored when `range.mirrored()`, with the
    /// mirrored intrinsics of [`crate::mirror::mirrored_intrinsics`]): the
    /// pose is mirrored back, then π is added for r3/r4 (paper §3.3).
    ///
    /// Errors: as [`Symmetry::restore_from_unmirrored`].
    pub fn restore_from_window(
        &self,
        pose_window: &ObjToCam,
        range: PoseRange,
    ) -> Result<ObjToCam, GeomError> {
        self.check_range(pose_window, range)?;
        let unmirrored = match self.axis() {
            Some(axis) if range.mirrored() => mirror_pose(pose_window, axis.mirror),
            _ => *pose_window,
        };
        self.restore_from_unmirrored(&unmirrored, range)
    }

    fn check_range(&self, pose: &ObjToCam, range: PoseRange) -> Result<(), GeomError> {
        if !pose.is_finite() {
            return Err(GeomError::NonFinite);
        }
        if range.index() >= self.num_ranges() {
            return Err(GeomError::OutOfRange);
        }
        Ok(())
    }
}

/// The unit axis of a BOP continuous symmetry.
fn continuous_axis(c: &ContinuousSymmetry) -> Result<Vector3<f64>, GeomError> {
    let a = Vector3::from(c.axis);
    if !(a.iter().chain(c.offset_mm.iter()).all(|v| v.is_finite())) {
        return Err(GeomError::NonFinite);
    }
    let n = a.norm();
    if n <= f64::EPSILON {
        return Err(GeomError::BadSymmetry);
    }
    Ok(a / n)
}

/// Angle between two lines through their direction vectors \[deg\], in [0, 90].
fn angle_between_lines_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let cos = math::abs(a.dot(b)) / (a.norm() * b.norm());
    math::acos_clamped(cos).to_degrees()
}

/// Unit axis and angle in [0, π] of a transform's rotation; an identity is a
/// [`GeomError::BadSymmetry`].
fn axis_angle(t: &ObjToCam) -> Result<(Vector3<f64>, f64), GeomError> {
    let e = rotation_to_exp_map(&t.cam_r_obj);
    let angle = e.norm();
    if angle < MAX_ORDER_ANGLE_ERR_DEG.to_radians() {
        return Err(GeomError::BadSymmetry);
    }
    Ok((e / angle, angle))
}

/// Axis with its sign aligned to `reference` and the angle in (0, 2π) about
/// that signed axis.
fn aligned_axis_angle(
    t: &ObjToCam,
    reference: &Vector3<f64>,
) -> Result<(Vector3<f64>, f64), GeomError> {
    let (a, angle) = axis_angle(t)?;
    Ok(if a.dot(reference) < 0.0 {
        (-a, TAU - angle)
    } else {
        (a, angle)
    })
}

/// Two unit vectors completing `a` (unit) to a right-handed orthonormal basis.
fn perpendicular_basis(a: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if math::abs(a.x) < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = a.cross(&helper).normalize();
    (e1, a.cross(&e1))
}

/// A BOP row-major 4×4 object-to-object transform (translation \[mm\]),
/// checked to be rigid: finite, last row `0 0 0 1`, rotation block a rotation
/// to within [`ROTATION_TOL`].
fn bop_transform(m: &[f64; 16]) -> Result<ObjToCam, GeomError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(GeomError::NonFinite);
    }
    let last_row_ok = m[12..15].iter().all(|v| math::abs(*v) <= ROTATION_TOL)
        && math::abs(m[15] - 1.0) <= ROTATION_TOL;
    if !last_row_ok {
        return Err(GeomError::BadSymmetry);
    }
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let rot = rotation_from_matrix(&r, ROTATION_TOL).map_err(|e| match e {
        GeomError::NonFinite => e,
        _ => GeomError::BadSymmetry,
    })?;
    Ok(ObjToCam::new(rot, Vector3::new(m[3], m[7], m[11])))
}

/// The number of transforms [`bop_symmetry_transforms`] writes:
/// `(1 + n_discrete) · max(1, n_continuous · ceil(π / max_sym_disc_step))`.
///
/// Errors: [`GeomError::NonFinite`] or [`GeomError::OutOfRange`] for a step
/// that is not finite and > 0, or one that needs more than
/// [`MAX_CONTINUOUS_STEPS`] steps (only checked with continuous symmetries).
pub fn bop_symmetry_count(
    n_discrete: usize,
    n_continuous: usize,
    max_sym_disc_step: f64,
) -> Result<usize, GeomError> {
    let steps = continuous_steps(n_continuous, max_sym_disc_step)?;
    let per_disc = n_continuous
        .checked_mul(steps)
        .ok_or(GeomError::OutOfRange)?;
    n_discrete
        .checked_add(1)
        .and_then(|n| n.checked_mul(per_disc.max(1)))
        .ok_or(GeomError::OutOfRange)
}

/// Steps of one continuous symmetry: bop_toolkit's
/// `ceil(π / max_sym_disc_step)` — a vertex at the largest distance from the
/// axis (at most half the diameter) then travels at most
/// `π · diameter / steps ≤ max_sym_disc_step · diameter` per step.
fn continuous_steps(n_continuous: usize, max_sym_disc_step: f64) -> Result<usize, GeomError> {
    if n_continuous == 0 {
        return Ok(0);
    }
    if max_sym_disc_step.is_nan() {
        return Err(GeomError::NonFinite);
    }
    if max_sym_disc_step <= 0.0 || max_sym_disc_step.is_infinite() {
        return Err(GeomError::OutOfRange);
    }
    let steps = math::ceil(PI / max_sym_disc_step);
    if steps > MAX_CONTINUOUS_STEPS as f64 {
        return Err(GeomError::OutOfRange);
    }
    Ok(steps as usize)
}

/// Writes the symmetry transforms of a BOP object into `out` and returns
/// their count, following bop_toolkit's `get_symmetry_transformations`
/// (misc.py): the identity and the given discrete transforms, each composed
/// with every discretised rotation of every continuous symmetry
/// (`R = R_c·R_d`, `t = R_c·t_d + t_c`, `t_c = offset − R_c·offset`), in that
/// order. Used by MSSD/MSPD.
///
/// Each [`ObjToCam`] here maps the object frame to itself (`x' = R x + t`,
/// \[mm\]). `max_sym_disc_step` is BOP's fraction of the diameter
/// ([`BOP_MAX_SYM_DISC_STEP`] by default); the diameter itself cancels out.
///
/// Errors: as [`bop_symmetry_count`]; [`GeomError::BufferTooSmall`];
/// [`GeomError::NonFinite`] / [`GeomError::BadSymmetry`] for an entry that is
/// not a finite rigid transform or a zero axis. Nothing is written on error.
pub fn bop_symmetry_transforms(
    discrete: &[[f64; 16]],
    continuous: &[ContinuousSymmetry],
    max_sym_disc_step: f64,
    out: &mut [ObjToCam],
) -> Result<usize, GeomError> {
    let needed = bop_symmetry_count(discrete.len(), continuous.len(), max_sym_disc_step)?;
    if out.len() < needed {
        return Err(GeomError::BufferTooSmall {
            needed,
            got: out.len(),
        });
    }
    for m in discrete {
        bop_transform(m)?;
    }
    for c in continuous {
        continuous_axis(c)?;
    }
    let steps = continuous_steps(continuous.len(), max_sym_disc_step)?;
    let mut slots = out.iter_mut();
    let identity = ObjToCam::identity();
    for d_index in 0..=discrete.len() {
        let d = match d_index.checked_sub(1) {
            None => identity,
            Some(i) => bop_transform(&discrete[i])?,
        };
        if continuous.is_empty() {
            if let Some(slot) = slots.next() {
                *slot = d;
            }
            continue;
        }
        for c in continuous {
            let axis = Unit::new_normalize(continuous_axis(c)?);
            let offset = Vector3::from(c.offset_mm);
            let step_rad = TAU / steps as f64;
            for i in 0..steps {
                let r_c = Rotation3::from_axis_angle(&axis, i as f64 * step_rad);
                let t_c = offset - r_c * offset;
                let cont = ObjToCam::new(r_c, t_c);
                if let Some(slot) = slots.next() {
                    *slot = cont.compose(&d);
                }
            }
        }
    }
    Ok(needed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mirror::camera_mirror;
    use crate::rotation_error_deg;
    use proptest::prelude::*;

    /// LM-O models_info.json, obj 10 (eggbox) `symmetries_discrete`.
    #[rustfmt::skip]
    const LMO_EGGBOX: [[f64; 16]; 1] = [[
        -0.999964, -0.00333777, -0.0077452, 0.232611,
        0.00321462, -0.999869, 0.0158593, 0.694388,
        -0.00779712, 0.0158338, 0.999844, -0.0792063,
        0.0, 0.0, 0.0, 1.0,
    ]];
    /// LM-O models_info.json, obj 11 (glue) `symmetries_discrete`.
    #[rustfmt::skip]
    const LMO_GLUE: [[f64; 16]; 1] = [[
        -0.999633, 0.026679, 0.00479336, -0.262139,
        -0.0266744, -0.999644, 0.00100504, -0.197966,
        0.00481847, 0.000876815, 0.999988, 0.0321652,
        0.0, 0.0, 0.0, 1.0,
    ]];

    /// The axis and order of a discrete symmetry.
    fn discrete_parts(s: &Symmetry) -> Option<(SymmetryAxis, u8)> {
        match *s {
            Symmetry::Discrete { axis, order } => Some((axis, order)),
            _ => None,
        }
    }

    /// Row-major 4×4 of a rotation about a line through `p` (object frame).
    #[rustfmt::skip]
    fn sym_matrix(axis: Vector3<f64>, angle: f64, p: Vector3<f64>) -> [f64; 16] {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle);
        let t = p - r * p;
        let m = r.matrix();
        [
            m[(0, 0)], m[(0, 1)], m[(0, 2)], t.x,
            m[(1, 0)], m[(1, 1)], m[(1, 2)], t.y,
            m[(2, 0)], m[(2, 1)], m[(2, 2)], t.z,
            0.0, 0.0, 0.0, 1.0,
        ]
    }

    #[test]
    fn lmo_eggbox_and_glue_are_order_two_about_z() {
        for (m, plane) in [(LMO_EGGBOX, MirrorPlane::X), (LMO_GLUE, MirrorPlane::Y)] {
            let s = Symmetry::from_bop(&m, &[], plane).unwrap();
            let (axis, order) = discrete_parts(&s).unwrap();
            assert_eq!(order, 2);
            assert!(axis.axis_obj.z > 0.9999, "{:?}", axis.axis_obj);
            assert!(axis.point_obj_mm.coords.norm() < 0.5);
            assert_eq!(s.num_ranges(), 2);
            assert!((s.angle_of_symmetry_rad().unwrap() - PI).abs() < 1e-15);
        }
    }

    #[test]
    fn from_bop_recovers_order_axis_and_point() {
        let p = Vector3::new(3.0, 0.0, 0.0);
        let axis = Vector3::new(0.0, 0.0, -1.0);
        let list: [[f64; 16]; 3] =
            core::array::from_fn(|i| sym_matrix(axis, (i + 1) as f64 * FRAC_PI_2, p));
        let s = Symmetry::from_bop(&list, &[], MirrorPlane::Y).unwrap();
        let (axis, order) = discrete_parts(&s).unwrap();
        assert_eq!(order, 4);
        // The sign is canonical (largest component positive).
        assert!((axis.axis_obj.into_inner() - Vector3::z()).norm() < 1e-12);
        assert!((axis.point_obj_mm.coords - p).norm() < 1e-9);
        // Order 3 from a single generator.
        let tri = [sym_matrix(Vector3::x(), TAU / 3.0, Vector3::zeros())];
        let s = Symmetry::from_bop(&tri, &[], MirrorPlane::Z).unwrap();
        assert!(matches!(s, Symmetry::Discrete { order: 3, .. }));
        assert_eq!(
            Symmetry::from_bop(&[], &[], MirrorPlane::X),
            Ok(Symmetry::None)
        );
    }

    #[test]
    fn from_bop_rejects_bad_input() {
        let z_half = sym_matrix(Vector3::z(), PI, Vector3::zeros());
        let x_half = sym_matrix(Vector3::x(), PI, Vector3::zeros());
        let bad = Err(GeomError::BadSymmetry);
        // Two different axes.
        assert_eq!(
            Symmetry::from_bop(&[z_half, x_half], &[], MirrorPlane::Y),
            bad
        );
        // Axis out of the mirror plane.
        assert_eq!(Symmetry::from_bop(&[z_half], &[], MirrorPlane::Z), bad);
        // Not a multiple of 2π/n: 100° gives n = 4 and misses 90° by 10°.
        let odd = sym_matrix(Vector3::z(), 100f64.to_radians(), Vector3::zeros());
        assert_eq!(Symmetry::from_bop(&[odd], &[], MirrorPlane::X), bad);
        // Not a rotation, a bad last row, an identity, a screw motion.
        let mut scaled = z_half;
        scaled[0] *= 1.1;
        assert_eq!(Symmetry::from_bop(&[scaled], &[], MirrorPlane::X), bad);
        let mut row = z_half;
        row[14] = 0.5;
        assert_eq!(Symmetry::from_bop(&[row], &[], MirrorPlane::X), bad);
        let id = sym_matrix(Vector3::z(), 0.0, Vector3::zeros());
        assert_eq!(Symmetry::from_bop(&[id], &[], MirrorPlane::X), bad);
        let mut screw = z_half;
        screw[11] = 5.0;
        assert_eq!(Symmetry::from_bop(&[screw], &[], MirrorPlane::X), bad);
        let mut nan = z_half;
        nan[5] = f64::NAN;
        assert_eq!(
            Symmetry::from_bop(&[nan], &[], MirrorPlane::X),
            Err(GeomError::NonFinite)
        );
        // Continuous with a perpendicular flip: two axes.
        let cont = ContinuousSymmetry {
            axis: [0.0, 0.0, 1.0],
            offset_mm: [0.0; 3],
        };
        assert_eq!(Symmetry::from_bop(&[x_half], &[cont], MirrorPlane::X), bad);
        let zero = ContinuousSymmetry {
            axis: [0.0; 3],
            offset_mm: [0.0; 3],
        };
        assert_eq!(Symmetry::from_bop(&[], &[zero], MirrorPlane::X), bad);
        let axis = SymmetryAxis::new(Vector3::z(), Point3::origin(), MirrorPlane::X).unwrap();
        assert_eq!(Symmetry::discrete(axis, 1), bad);
        assert_eq!(Symmetry::Revolution { axis }.into_nearly_symmetric(), bad);
    }

    #[test]
    fn continuous_gives_revolution() {
        let cont = ContinuousSymmetry {
            axis: [0.0, 2.0, 0.0],
            offset_mm: [1.0, 7.0, 0.0],
        };
        let s = Symmetry::from_bop(&[], &[cont], MirrorPlane::Z).unwrap();
        assert!(matches!(s, Symmetry::Revolution { .. }));
        let axis = *s.axis().unwrap();
        assert_eq!(axis.axis_obj.into_inner(), Vector3::y());
        // Idealised: the point nearest the origin, in the mirror plane z = 0.
        assert_eq!(axis.point_obj_mm, Point3::new(1.0, 0.0, 0.0));
    }

    #[test]
    fn bop_transforms_follow_the_toolkit_rule() {
        let mut out = [ObjToCam::identity(); 700];
        let n = bop_symmetry_transforms(&LMO_EGGBOX, &[], BOP_MAX_SYM_DISC_STEP, &mut out).unwrap();
        assert_eq!(n, 2);
        assert_eq!(out[0], ObjToCam::identity());
        assert!((out[1].cam_t_obj - Vector3::new(0.232611, 0.694388, -0.0792063)).norm() < 1e-12);

        let cont = ContinuousSymmetry {
            axis: [0.0, 0.0, 3.0],
            offset_mm: [2.0, -1.0, 0.0],
        };
        let n = bop_symmetry_transforms(&[], &[cont], BOP_MAX_SYM_DISC_STEP, &mut out).unwrap();
        // ceil(π / 0.01) = 315 steps.
        assert_eq!(n, 315);
        let diameter_mm = 100.0;
        // A vertex at the largest possible distance from the axis.
        let v = Point3::new(2.0 + 0.5 * diameter_mm, -1.0, 10.0);
        for (i, t) in out[..n].iter().enumerate() {
            // The offset is a fixed point; the rotation is about +z.
            let fixed = t.transform_point(&Point3::new(2.0, -1.0, 33.0));
            assert!((fixed - Point3::new(2.0, -1.0, 33.0)).norm() < 1e-9);
            let angle = i as f64 * TAU / 315.0;
            let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), angle);
            assert!(rotation_error_deg(&t.cam_r_obj, &expected) < 1e-9);
            let next = out[(i + 1) % n].transform_point(&v);
            let step_mm = (next - t.transform_point(&v)).norm();
            assert!(
                step_mm <= BOP_MAX_SYM_DISC_STEP * diameter_mm,
                "step {i}: {step_mm}"
            );
        }

        // Combined: each discrete transform composed with each step.
        let z_half = sym_matrix(Vector3::z(), PI, Vector3::new(2.0, -1.0, 0.0));
        let n =
            bop_symmetry_transforms(&[z_half], &[cont], BOP_MAX_SYM_DISC_STEP, &mut out).unwrap();
        assert_eq!(n, 630);
        let half = bop_transform(&z_half).unwrap();
        for i in [0usize, 1, 200, 314] {
            let c = out[i];
            assert_eq!(out[315 + i], c.compose(&half));
        }
        assert_eq!(bop_symmetry_count(1, 1, 0.01), Ok(630));
    }

    #[test]
    fn bop_transforms_reject_bad_input() {
        let mut small = [ObjToCam::identity(); 1];
        assert_eq!(
            bop_symmetry_transforms(&LMO_EGGBOX, &[], 0.01, &mut small),
            Err(GeomError::BufferTooSmall { needed: 2, got: 1 })
        );
        let cont = ContinuousSymmetry {
            axis: [0.0, 0.0, 1.0],
            offset_mm: [0.0; 3],
        };
        let mut out = [ObjToCam::identity(); 4];
        for step in [0.0, -1.0, f64::INFINITY, 1e-12] {
            assert_eq!(
                bop_symmetry_transforms(&[], &[cont], step, &mut out),
                Err(GeomError::OutOfRange),
                "step {step}"
            );
        }
        assert_eq!(
            bop_symmetry_transforms(&[], &[cont], f64::NAN, &mut out),
            Err(GeomError::NonFinite)
        );
        let mut scaled = LMO_EGGBOX;
        scaled[0][0] = 2.0;
        assert_eq!(
            bop_symmetry_transforms(&scaled, &[], 0.01, &mut out),
            Err(GeomError::BadSymmetry)
        );
        // No symmetry at all: just the identity, whatever the step.
        assert_eq!(bop_symmetry_transforms(&[], &[], f64::NAN, &mut out), Ok(1));
    }

    #[test]
    fn range_labels_round_trip_and_errors() {
        for i in 0..4 {
            assert_eq!(PoseRange::from_index(i).unwrap().index(), i);
        }
        assert_eq!(PoseRange::from_index(4), Err(GeomError::OutOfRange));
        let axis = SymmetryAxis::new(Vector3::z(), Point3::origin(), MirrorPlane::X).unwrap();
        let s = Symmetry::discrete(axis, 2).unwrap();
        let p = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 500.0));
        assert_eq!(
            s.restore_from_window(&p, PoseRange::R3),
            Err(GeomError::OutOfRange)
        );
        let mut nan = p;
        nan.cam_t_obj.x = f64::NAN;
        assert_eq!(s.reduce(&nan), Err(GeomError::NonFinite));
        assert_eq!(Symmetry::None.reduce(&nan), Err(GeomError::NonFinite));
        assert_eq!(
            SymmetryAxis::new(Vector3::zeros(), Point3::origin(), MirrorPlane::X),
            Err(GeomError::BadSymmetry)
        );
    }

    /// β of a pose whose camera centre sits at `c_obj` \[mm\].
    fn pose_at(c_obj: Vector3<f64>, roll: f64) -> ObjToCam {
        // Any rotation works: pick one, then t = −R c.
        let r = Rotation3::from_euler_angles(roll, 0.4, -0.3);
        ObjToCam::new(r, -(r * c_obj))
    }

    #[test]
    fn hand_computed_angles_and_ranges() {
        // Axis z, mirror plane x = 0: e1 = z × x = y, e2 = z × y = −x.
        let axis = SymmetryAxis::new(Vector3::z(), Point3::origin(), MirrorPlane::X).unwrap();
        let s = Symmetry::discrete(axis, 2).unwrap();
        let at = |deg: f64| {
            let b = deg.to_radians();
            pose_at(Vector3::new(-b.sin(), b.cos(), 0.3) * 800.0, 0.2)
        };
        assert!((s.angle_rad(&at(30.0)).unwrap() - 30f64.to_radians()).abs() < 1e-12);
        assert!((s.angle_rad(&at(200.0)).unwrap() - 20f64.to_radians()).abs() < 1e-12);
        assert_eq!(s.range_of(&at(30.0)).unwrap(), PoseRange::R1);
        assert_eq!(s.range_of(&at(120.0)).unwrap(), PoseRange::R2);
        assert_eq!(s.range_of(&at(-30.0)).unwrap(), PoseRange::R2);
        // The camera roll does not change β.
        let b = 50f64.to_radians();
        let c = Vector3::new(-b.sin(), b.cos(), 0.3) * 800.0;
        let (a1, a2) = (
            s.angle_rad(&pose_at(c, 0.0)).unwrap(),
            s.angle_rad(&pose_at(c, 2.0)).unwrap(),
        );
        assert!((a1 - a2).abs() < 1e-12);
        // Nearly symmetric: quarter turns from e1 = x towards e2 = z × x = y.
        let n = Symmetry::NearlySymmetric { axis };
        let q = |deg: f64| {
            let b = deg.to_radians();
            n.range_of(&pose_at(Vector3::new(b.cos(), b.sin(), 0.2) * 900.0, 0.1))
                .unwrap()
        };
        assert_eq!(
            [q(10.0), q(100.0), q(190.0), q(280.0)],
            [PoseRange::R1, PoseRange::R2, PoseRange::R3, PoseRange::R4]
        );
        // The camera on the axis: β = 0.
        assert_eq!(
            s.angle_rad(&pose_at(Vector3::new(0.0, 0.0, 700.0), 0.0))
                .unwrap(),
            0.0
        );
        assert_eq!(Symmetry::None.num_ranges(), 1);
    }

    // ---- property tests -------------------------------------------------

    /// (symmetry axis index, mirror plane) pairs with the axis in the plane.
    const AXIS_PLANES: [(usize, MirrorPlane); 6] = [
        (2, MirrorPlane::X),
        (2, MirrorPlane::Y),
        (0, MirrorPlane::Y),
        (0, MirrorPlane::Z),
        (1, MirrorPlane::X),
        (1, MirrorPlane::Z),
    ];

    fn make_axis(which: usize, offset: (f64, f64, f64)) -> SymmetryAxis {
        let (a, plane) = AXIS_PLANES[which];
        let mut dir = Vector3::zeros();
        dir[a] = 1.0;
        let p = Point3::new(offset.0, offset.1, offset.2);
        SymmetryAxis::new(dir, p, plane).unwrap()
    }

    /// A pose with the object in front of the camera.
    fn arb_pose() -> impl Strategy<Value = ObjToCam> {
        (
            -3.2..3.2f64,
            -1.6..1.6f64,
            -3.2..3.2f64,
            -80.0..80.0f64,
            -60.0..60.0f64,
            400.0..1500.0f64,
        )
            .prop_map(|(a, b, c, x, y, z)| {
                ObjToCam::new(Rotation3::from_euler_angles(a, b, c), Vector3::new(x, y, z))
            })
    }

    fn arb_axis() -> impl Strategy<Value = SymmetryAxis> {
        (0..6usize, -20.0..20.0f64, -20.0..20.0f64, -20.0..20.0f64)
            .prop_map(|(w, x, y, z)| make_axis(w, (x, y, z)))
    }

    /// Object-frame reflection in the mirror plane (through the origin).
    fn reflect(axis: &SymmetryAxis, x: &Point3<f64>) -> Point3<f64> {
        Point3::from(axis.mirror.reflection_obj() * x.coords)
    }

    /// A point cloud invariant under the dihedral group of order 2n:
    /// rotations by kα about the axis line and the mirror plane.
    fn dihedral_cloud(
        axis: &SymmetryAxis,
        n: u8,
        seeds: &[Point3<f64>],
        out: &mut [Point3<f64>],
    ) -> usize {
        let alpha = TAU / f64::from(n);
        let mut count = 0;
        for s in seeds {
            for mirrored in [false, true] {
                let x = if mirrored { reflect(axis, s) } else { *s };
                for k in 0..n {
                    out[count] = axis.rotation(f64::from(k) * alpha).transform_point(&x);
                    count += 1;
                }
            }
        }
        count
    }

    /// ADD-S \[mm\]: mean over `a` of the distance to the nearest point of `b`
    /// (brute force).
    fn add_s(a: &[Point3<f64>], b: &[Point3<f64>]) -> f64 {
        let total: f64 = a
            .iter()
            .map(|p| {
                b.iter()
                    .map(|q| (p - q).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .sum();
        total / a.len() as f64
    }

    /// Camera-frame points of `pts` under `pose`, reflected by S if `mirrored`.
    fn cam_points(pose: &ObjToCam, pts: &[Point3<f64>], mirrored: bool, out: &mut [Point3<f64>]) {
        let s = if mirrored {
            camera_mirror()
        } else {
            Matrix3::identity()
        };
        for (o, p) in out.iter_mut().zip(pts) {
            *o = Point3::from(s * pose.transform_point(p).coords);
        }
    }

    const SEEDS: [Point3<f64>; 4] = [
        Point3::new(31.0, -12.0, 40.0),
        Point3::new(-5.0, 27.0, -18.0),
        Point3::new(12.0, 8.0, 3.0),
        Point3::new(-40.0, -33.0, 21.0),
    ];

    /// Checks that `reduced` shows the same point set as `pose` (mirrored by
    /// S when `mirrored`) for a dihedral cloud of order n.
    fn equivalent(axis: &SymmetryAxis, n: u8, pose: &ObjToCam, r: &Reduced) -> f64 {
        let mut cloud = [Point3::origin(); 2 * 4 * 6];
        let m = dihedral_cloud(axis, n, &SEEDS, &mut cloud);
        let mut a = [Point3::origin(); 48];
        let mut b = [Point3::origin(); 48];
        cam_points(pose, &cloud[..m], r.mirrored, &mut a[..m]);
        cam_points(&r.pose, &cloud[..m], false, &mut b[..m]);
        add_s(&a[..m], &b[..m])
    }

    /// Angle tolerance for recomputed angles \[rad\].
    const ANGLE_TOL: f64 = 1e-7;

    fn close_poses(a: &ObjToCam, b: &ObjToCam) -> bool {
        rotation_error_deg(&a.cam_r_obj, &b.cam_r_obj) < 1e-7
            && (a.cam_t_obj - b.cam_t_obj).norm() < 1e-7
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn discrete_reduce_is_equivalent_in_range_and_idempotent(
            axis in arb_axis(), n in 2u8..=6, pose in arb_pose(),
        ) {
            let s = Symmetry::discrete(axis, n).unwrap();
            let alpha = TAU / f64::from(n);
            let r = s.reduce(&pose).unwrap();
            prop_assert_eq!(r.mirrored, r.range == PoseRange::R2);
            prop_assert!(equivalent(&axis, n, &pose, &r) < 1e-6);
            // Lands in r1 = [0, α/2] (raw azimuth, not only mod α).
            let phi = axis.azimuth_rad(&r.pose, Reference::InMirrorPlane).unwrap();
            prop_assert!((-ANGLE_TOL..=0.5 * alpha + ANGLE_TOL).contains(&phi), "φ = {}", phi);
            let again = s.reduce(&r.pose).unwrap();
            prop_assert!(!again.mirrored);
            prop_assert_eq!(again.range, PoseRange::R1);
            prop_assert!(close_poses(&again.pose, &r.pose));
            // The run-time undo gives a pose equivalent to the truth.
            let back = s.restore_from_window(&r.pose, r.range).unwrap();
            let undo = Reduced { pose: back, mirrored: false, range: PoseRange::R1 };
            prop_assert!(equivalent(&axis, n, &pose, &undo) < 1e-6);
        }

        /// The mirrored image maps β to α − β (mod α) and swaps r1 and r2.
        #[test]
        fn mirroring_maps_beta_to_alpha_minus_beta(axis in arb_axis(), n in 2u8..=6, pose in arb_pose()) {
            let s = Symmetry::discrete(axis, n).unwrap();
            let alpha = TAU / f64::from(n);
            let b = s.angle_rad(&pose).unwrap();
            let bm = s.angle_rad(&mirror_pose(&pose, axis.mirror)).unwrap();
            let d = math::rem_euclid(b + bm + 1e-6, alpha) - 1e-6;
            prop_assert!(d.abs() < ANGLE_TOL, "β = {}, mirrored {}", b, bm);
            let n4 = Symmetry::NearlySymmetric { axis };
            let b = n4.angle_rad(&pose).unwrap();
            let bm = n4.angle_rad(&mirror_pose(&pose, axis.mirror)).unwrap();
            let d = math::rem_euclid(b + bm - PI + 1e-6, TAU) - 1e-6;
            prop_assert!(d.abs() < ANGLE_TOL, "β = {}, mirrored {}", b, bm);
        }

        #[test]
        fn nearly_symmetric_reduce_and_exact_restore(axis in arb_axis(), pose in arb_pose()) {
            let s = Symmetry::NearlySymmetric { axis };
            let r = s.reduce(&pose).unwrap();
            prop_assert_eq!(r.mirrored, r.range.mirrored());
            // Equivalent under the approximate order-2 symmetry.
            prop_assert!(equivalent(&axis, 2, &pose, &r) < 1e-6);
            let phi = axis.azimuth_rad(&r.pose, Reference::MirrorNormal).unwrap();
            prop_assert!((-ANGLE_TOL..=FRAC_PI_2 + ANGLE_TOL).contains(&phi), "φ = {}", phi);
            let again = s.reduce(&r.pose).unwrap();
            prop_assert_eq!(again.range, PoseRange::R1);
            prop_assert!(close_poses(&again.pose, &r.pose));
            // The π rotation is not a symmetry: the undo must be exact.
            let back = s.restore_from_window(&r.pose, r.range).unwrap();
            prop_assert!(close_poses(&back, &pose));
            // Un-mirroring first (corners in 2D), then adding π, agrees.
            let unmirrored = if r.mirrored { mirror_pose(&r.pose, axis.mirror) } else { r.pose };
            let back2 = s.restore_from_unmirrored(&unmirrored, r.range).unwrap();
            prop_assert!(close_poses(&back2, &pose));
        }

        #[test]
        fn revolution_reduce_is_canonical_and_equivalent(axis in arb_axis(), pose in arb_pose()) {
            let s = Symmetry::Revolution { axis };
            let r = s.reduce(&pose).unwrap();
            let phi = axis.azimuth_rad(&r.pose, Reference::InMirrorPlane).unwrap();
            prop_assert!(phi.abs() < ANGLE_TOL);
            prop_assert_eq!(r.mirrored, r.range == PoseRange::R2);
            // q = reduced⁻¹ ∘ (S∘)pose maps the object frame to itself; it
            // must keep every point's height along the axis and radius.
            let s_m = if r.mirrored { camera_mirror() } else { Matrix3::identity() };
            let inv = r.pose.inverse();
            let a = axis.axis_obj.into_inner();
            for x in SEEDS {
                let y_cam = Point3::from(s_m * pose.transform_point(&x).coords);
                let y = inv.transform_point(&y_cam);
                let (dx, dy) = (x - axis.point_obj_mm, y - axis.point_obj_mm);
                prop_assert!((dx.dot(&a) - dy.dot(&a)).abs() < 1e-7);
                prop_assert!(((dx - a * dx.dot(&a)).norm() - (dy - a * dy.dot(&a)).norm()).abs() < 1e-7);
            }
            let again = s.reduce(&r.pose).unwrap();
            prop_assert!(!again.mirrored);
            prop_assert!(close_poses(&again.pose, &r.pose));
        }
    }
}
