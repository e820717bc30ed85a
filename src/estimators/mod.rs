//! Pose estimators. Each error model of the thesis is a residual-and-Jacobian
//! function in [`residuals`]; one Gauss-Newton / Levenberg-Marquardt solver in
//! [`solver`] minimizes any of them; the named variants of chapter 2 are in
//! [`least_squares`] and the pose without an initial estimate in [`sampling`].

pub mod confusion;
pub mod dispatch;
pub mod error;
pub mod estimate;
pub mod fused;
pub mod least_squares;
pub mod minimal;
pub mod problem;
pub mod residuals;
pub mod robust;
pub mod rows;
pub mod sampling;
pub mod solver;
pub mod variant;
pub mod verdict;

pub use dispatch::{estimate, estimate_pose};
pub use error::PoseError;
pub use estimate::{model_point_sensitivity, ObsReport, PoseEstimate};
pub use problem::{LineCorrespondence, PointCorrespondence, PoseProblem};
pub use robust::RobustOptions;
pub use sampling::{estimate_pose_without_initial, LocalMinimum, SamplingOptions, SamplingResult};
pub use solver::{Prior, SolveOptions};
pub use variant::{Method, Variant};
pub use verdict::{Suspicion, Verdict};
