//! The error of a subcommand: what `main` prints after `error: `.

use std::fmt;
use std::path::PathBuf;

use bb8_data::DataError;
use bb8_eval::EvalError;

/// Why a subcommand failed. Each variant's `Display` names the file and the
/// problem in one line.
#[derive(Debug)]
pub enum CliError {
    /// The scorer failed (a dataset or results file is missing, malformed
    /// or inconsistent).
    Eval(EvalError),
    /// A dataset or results file could not be read.
    Data(DataError),
    /// An output could not be written.
    Io {
        /// The file (`<stdout>` for the standard output).
        path: PathBuf,
        /// What was being done.
        doing: &'static str,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// The input files are readable but cannot be scored as asked.
    Input {
        /// One lowercase sentence, naming the file.
        what: String,
    },
}

impl CliError {
    /// A [`CliError::Io`].
    pub fn io(path: impl Into<PathBuf>, doing: &'static str, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            doing,
            source,
        }
    }

    /// A [`CliError::Input`].
    pub fn input(what: impl Into<String>) -> Self {
        Self::Input { what: what.into() }
    }
}

impl From<EvalError> for CliError {
    fn from(e: EvalError) -> Self {
        Self::Eval(e)
    }
}

impl From<DataError> for CliError {
    fn from(e: DataError) -> Self {
        Self::Data(e)
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Eval(e) => write!(f, "{e}"),
            Self::Data(e) => write!(f, "{e}"),
            Self::Io {
                path,
                doing,
                source,
            } => write!(f, "{}: {doing}: {source}", path.display()),
            Self::Input { what } => write!(f, "{what}"),
        }
    }
}

impl std::error::Error for CliError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Eval(e) => Some(e),
            Self::Data(e) => Some(e),
            Self::Io { source, .. } => Some(source),
            Self::Input { .. } => None,
        }
    }
}
