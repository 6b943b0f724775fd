//! The error type of `bb8-eval`.

use std::fmt;

use bb8_core::GeomError;
use bb8_data::DataError;

/// Why an evaluation could not produce a report.
#[derive(Debug)]
#[non_exhaustive]
pub enum EvalError {
    /// A dataset or results file is missing or malformed.
    Data(DataError),
    /// A pose error could not be computed.
    Geom {
        /// Which estimate and ground truth (scene, image, object, CSV row).
        context: String,
        /// The underlying error.
        source: GeomError,
    },
    /// The dataset files disagree with each other or with the targets (a
    /// target image without ground truth, an object without a model, …).
    Inconsistent {
        /// One lowercase sentence naming the problem.
        what: String,
    },
}

impl EvalError {
    pub(crate) fn inconsistent(what: impl Into<String>) -> Self {
        Self::Inconsistent { what: what.into() }
    }
}

impl From<DataError> for EvalError {
    fn from(e: DataError) -> Self {
        Self::Data(e)
    }
}

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Data(e) => write!(f, "{e}"),
            Self::Geom { context, source } => write!(f, "{context}: {source}"),
            Self::Inconsistent { what } => write!(f, "{what}"),
        }
    }
}

impl std::error::Error for EvalError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Data(e) => Some(e),
            Self::Geom { source, .. } => Some(source),
            Self::Inconsistent { .. } => None,
        }
    }
}

/// `Result` with [`EvalError`].
pub type Result<T, E = EvalError> = std::result::Result<T, E>;
