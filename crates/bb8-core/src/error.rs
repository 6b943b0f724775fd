//! The one error type of `bb8-core`.

use core::fmt;

/// Why a geometric computation could not produce a result.
///
/// Every fallible function of the crate returns this; none panics on its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum GeomError {
    /// Fewer correspondences (or vertices) than the computation needs.
    TooFewPoints {
        /// The minimum count.
        needed: u8,
        /// The count given.
        got: usize,
    },
    /// Two slices that must pair up element by element differ in length.
    LengthMismatch {
        /// Length of the first slice (object points, vertices, …).
        obj: usize,
        /// Length of the second slice (image points, colours, …).
        img: usize,
    },
    /// An input number is NaN or infinite.
    NonFinite,
    /// The configuration is degenerate: coincident, collinear or otherwise
    /// ill-conditioned points, a singular system, a zero-length axis.
    Degenerate,
    /// A point lies on or behind the camera plane (z ≤ 0 in the camera frame).
    BehindCamera,
    /// Camera intrinsics are invalid: a focal length ≤ 0 or a non-finite value.
    BadIntrinsics,
    /// A caller-provided buffer is smaller than the computation needs.
    BufferTooSmall {
        /// Elements needed.
        needed: usize,
        /// Elements provided.
        got: usize,
    },
    /// A mesh is empty or a face indexes past its vertices.
    BadMesh,
    /// A symmetry description is invalid (not a rotation, order < 2, …).
    BadSymmetry,
    /// An argument is outside its documented range (a size of zero, a
    /// threshold outside [0, 1], …).
    OutOfRange,
}

impl fmt::Display for GeomError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::TooFewPoints { needed, got } => {
                write!(f, "too few points: {needed} needed, {got} given")
            }
            Self::LengthMismatch { obj, img } => {
                write!(f, "slice lengths differ: {obj} against {img}")
            }
            Self::NonFinite => write!(f, "an input value is NaN or infinite"),
            Self::Degenerate => write!(f, "degenerate configuration"),
            Self::BehindCamera => write!(f, "a point lies on or behind the camera plane"),
            Self::BadIntrinsics => write!(
                f,
                "invalid camera intrinsics: focal lengths must be finite and positive, centre finite"
            ),
            Self::BufferTooSmall { needed, got } => {
                write!(f, "buffer too small: {needed} elements needed, {got} given")
            }
            Self::BadMesh => write!(f, "mesh is empty or a face indexes past its vertices"),
            Self::BadSymmetry => write!(f, "invalid symmetry description"),
            Self::OutOfRange => write!(f, "an argument is outside its valid range"),
        }
    }
}

impl core::error::Error for GeomError {}
