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
    /// A panic inside the solve: a bug in waymark, not in the data. The
    /// frame fails with it and the run goes on.
    #[error("internal error (a bug in waymark; please report it with the frame's data): {0}")]
    Internal(String),
}

impl PoseError {
    /// The error of a solve that panicked, from the panic's payload.
    pub fn from_panic(payload: &(dyn std::any::Any + Send)) -> PoseError {
        let text = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic without a message".into());
        PoseError::Internal(text)
    }
}
