//! The crate's error: what a user needs to find the problem (the file, line
//! and field of a bad input; the frame and variant of a failed solve; the
//! path of a file that could not be written). A frame that cannot be solved
//! is not an error of the run: it is a `FrameResult` holding its
//! [`PoseError`](crate::estimators::PoseError).

use crate::estimators::{PoseError, Variant};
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
    /// One frame's solve, where a caller needs it as an error.
    #[error("frame {frame}, {variant}: {error}")]
    Pose { frame: usize, variant: Variant, error: PoseError },
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, e: impl std::fmt::Display) -> Self {
        Error::Io { path: path.into(), message: e.to_string() }
    }
}

impl From<Error> for String {
    fn from(e: Error) -> String {
        e.to_string()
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
