//! The crate's error: what a user needs to find the problem (the file, line
//! and field of a bad input; the frame and variant of a failed solve; the
//! path of a file that could not be written). A frame that cannot be solved
//! is not an error of the run: it is a `FrameResult` holding its
//! [`PoseError`](crate::estimators::PoseError). This module imports nothing
//! of the crate, so every other module may use it.

use std::fmt;
use std::path::{Path, PathBuf};
use thiserror::Error as ThisError;

#[derive(Debug, ThisError)]
pub enum Error {
    /// A sequence folder's file, line and field.
    #[error(transparent)]
    Sequence(#[from] SeqError),
    /// A file or folder that could not be read or written.
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
    /// The Rerun recording could not be written.
    #[error("recording: {0}")]
    Recording(String),
    /// Options that do not make sense together, or out of range.
    #[error("{0}")]
    Options(String),
    /// A value that is not valid where no file is involved (an option, a
    /// structure built in code).
    #[error(transparent)]
    Invalid(#[from] Invalid),
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, e: impl std::fmt::Display) -> Self {
        Error::Io { path: path.into(), message: e.to_string() }
    }
}

/// What is wrong with a value, before it is known where the value came
/// from: the helpers that check intrinsics, a lens, a face or an option
/// return it, and the reader that knows the file, line and field attaches
/// them ([`Invalid::at`], [`Invalid::in_file`]); a caller with no file makes it
/// an [`Error::Invalid`].
#[derive(Clone, Debug, PartialEq, ThisError)]
#[error("{0}")]
pub struct Invalid(pub String);

impl From<Invalid> for String {
    /// The message alone, for a constructor that attaches the location
    /// ([`SeqError::at`] and its kin).
    fn from(e: Invalid) -> String {
        e.0
    }
}

impl Invalid {
    pub fn new(msg: impl Into<String>) -> Self {
        Invalid(msg.into())
    }
    /// Located at a file's line and field.
    pub fn at(self, file: &Path, line: usize, field: &str) -> SeqError {
        SeqError::at(file, line, field, self.0)
    }
    /// Located at a file's line.
    pub fn at_line(self, file: &Path, line: usize) -> SeqError {
        SeqError::line(file, line, self.0)
    }
    /// Located in a file.
    pub fn in_file(self, file: &Path) -> SeqError {
        SeqError::file(file, self.0)
    }
    /// The message with a prefix naming what it is about (`camera 3: ...`).
    pub fn context(self, what: impl fmt::Display) -> Invalid {
        Invalid(format!("{what}: {}", self.0))
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A problem with a sequence folder, located as precisely as it can be.
#[derive(Clone, Debug, PartialEq)]
pub struct SeqError {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub field: Option<String>,
    pub message: String,
}

impl SeqError {
    pub fn file(file: &Path, msg: impl Into<String>) -> Self {
        SeqError { file: file.to_path_buf(), line: None, field: None, message: msg.into() }
    }
    pub fn line(file: &Path, line: usize, msg: impl Into<String>) -> Self {
        SeqError { file: file.to_path_buf(), line: Some(line), field: None, message: msg.into() }
    }
    pub fn at(file: &Path, line: usize, field: &str, msg: impl Into<String>) -> Self {
        SeqError { file: file.to_path_buf(), line: Some(line), field: Some(field.to_string()), message: msg.into() }
    }
    pub fn field(file: &Path, field: &str, msg: impl Into<String>) -> Self {
        SeqError { file: file.to_path_buf(), line: None, field: Some(field.to_string()), message: msg.into() }
    }
}

impl fmt::Display for SeqError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if let Some(field) = &self.field {
            write!(f, ": field '{field}'")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for SeqError {}
