//! The error type of `bb8-candle`.

use std::fmt;

/// What went wrong loading weights or running the nets.
#[derive(Debug)]
#[non_exhaustive]
pub enum Error {
    /// A tensor operation failed.
    Candle(candle_core::Error),
    /// A geometric step (EPnP, projection, …) failed.
    Geom(bb8_core::GeomError),
    /// The weights file is not a readable safetensors file (truncated,
    /// corrupt header, offsets past the end, too large, …).
    BadFile {
        /// What is wrong.
        what: String,
    },
    /// A tensor the architecture needs is absent from the file.
    MissingTensor {
        /// Its name.
        name: String,
    },
    /// The file holds a tensor the architecture does not use.
    ExtraTensor {
        /// Its name.
        name: String,
    },
    /// A tensor has the wrong shape.
    BadShape {
        /// Its name.
        name: String,
        /// The shape the architecture needs.
        expected: Vec<usize>,
        /// The shape in the file.
        got: Vec<usize>,
    },
    /// A tensor has a dtype other than F32 or F16.
    BadDtype {
        /// Its name.
        name: String,
        /// The dtype in the file.
        got: String,
    },
    /// A tensor holds NaN or infinite values.
    NonFiniteWeights {
        /// Its name.
        name: String,
    },
    /// A metadata key is missing, unparsable or inconsistent.
    BadMetadata {
        /// The key.
        key: String,
        /// What is wrong.
        what: String,
    },
    /// An object mesh of the weights file is unusable (format 1.1 meshes).
    BadMesh {
        /// The object's BOP id.
        obj_id: u32,
        /// What is wrong.
        what: String,
    },
    /// An input (image, intrinsics, option) is invalid.
    BadInput {
        /// What is wrong.
        what: String,
    },
}

impl Error {
    /// A [`Error::BadMetadata`].
    pub fn metadata(key: impl Into<String>, what: impl Into<String>) -> Self {
        Self::BadMetadata {
            key: key.into(),
            what: what.into(),
        }
    }

    /// A [`Error::BadInput`].
    pub fn input(what: impl Into<String>) -> Self {
        Self::BadInput { what: what.into() }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Candle(e) => write!(f, "tensor error: {e}"),
            Self::Geom(e) => write!(f, "geometry error: {e}"),
            Self::BadFile { what } => write!(f, "not a valid weights file: {what}"),
            Self::MissingTensor { name } => write!(f, "weights file lacks tensor `{name}`"),
            Self::ExtraTensor { name } => {
                write!(
                    f,
                    "weights file has tensor `{name}`, which the architecture does not use"
                )
            }
            Self::BadShape {
                name,
                expected,
                got,
            } => write!(
                f,
                "tensor `{name}` has shape {got:?}, the architecture needs {expected:?}"
            ),
            Self::BadDtype { name, got } => {
                write!(
                    f,
                    "tensor `{name}` has dtype {got}; only F32 and F16 are supported"
                )
            }
            Self::NonFiniteWeights { name } => {
                write!(f, "tensor `{name}` holds NaN or infinite values")
            }
            Self::BadMetadata { key, what } => write!(f, "metadata `{key}`: {what}"),
            Self::BadMesh { obj_id, what } => write!(f, "mesh of object {obj_id}: {what}"),
            Self::BadInput { what } => write!(f, "invalid input: {what}"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Candle(e) => Some(e),
            Self::Geom(e) => Some(e),
            _ => None,
        }
    }
}

impl From<candle_core::Error> for Error {
    fn from(e: candle_core::Error) -> Self {
        Self::Candle(e)
    }
}

impl From<bb8_core::GeomError> for Error {
    fn from(e: bb8_core::GeomError) -> Self {
        Self::Geom(e)
    }
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
