//! The error type of `bb8-data`: every failure names the file and what is wrong.

use std::fmt;
use std::path::{Path, PathBuf};

/// What went wrong while reading or writing a data file.
#[derive(Debug)]
#[non_exhaustive]
pub enum DataError {
    /// The file could not be opened, read or written.
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// The file was read but its content is malformed; `what` says how
    /// (with a line or record number where there is one).
    Format {
        /// The file.
        path: PathBuf,
        /// One lowercase sentence naming the problem.
        what: String,
    },
    /// A geometric check on the file's content failed.
    Geom {
        /// The file.
        path: PathBuf,
        /// What was being checked.
        context: String,
        /// The underlying error.
        source: bb8_core::GeomError,
    },
}

impl DataError {
    /// A [`DataError::Format`] for `path`.
    pub fn format(path: impl AsRef<Path>, what: impl Into<String>) -> Self {
        Self::Format {
            path: path.as_ref().to_path_buf(),
            what: what.into(),
        }
    }

    /// A [`DataError::Io`] for `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A [`DataError::Geom`] for `path`.
    pub fn geom(
        path: impl AsRef<Path>,
        context: impl Into<String>,
        source: bb8_core::GeomError,
    ) -> Self {
        Self::Geom {
            path: path.as_ref().to_path_buf(),
            context: context.into(),
            source,
        }
    }

    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Self::Io { path, .. } | Self::Format { path, .. } | Self::Geom { path, .. } => path,
        }
    }
}

impl fmt::Display for DataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, source } => write!(f, "{}: {source}", path.display()),
            Self::Format { path, what } => write!(f, "{}: {what}", path.display()),
            Self::Geom {
                path,
                context,
                source,
            } => write!(f, "{}: {context}: {source}", path.display()),
        }
    }
}

impl std::error::Error for DataError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            Self::Geom { source, .. } => Some(source),
            Self::Format { .. } => None,
        }
    }
}

/// `Result` with [`DataError`].
pub type Result<T, E = DataError> = std::result::Result<T, E>;
