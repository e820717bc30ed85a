//! Why a pose could not be estimated. A failed frame is a value, never a panic.

use thiserror::Error;

#[derive(Clone, Debug, Error, PartialEq)]
pub enum PoseError {
    #[error("too few correspondences: {n} given, at least 3 are needed (section 2.2.3)")]
    TooFewCorrespondences { n: usize },
    #[error("degenerate geometry: {0}")]
    Degenerate(String),
    #[error("landmarks behind the camera: {}", ids.join(", "))]
    BehindCamera { ids: Vec<String> },
    #[error("singular information matrix (reciprocal condition {rcond:.1e}): the pose is not determined by these correspondences")]
    SingularInformation { rcond: f64 },
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error("non-finite value in {0}")]
    NonFinite(String),
}
