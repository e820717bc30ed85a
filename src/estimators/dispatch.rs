//! The one entry point of every variant: [`estimate`] checks the problem
//! and the options and hands the solve to the least squares of chapter 2
//! or the robust estimators of chapter 3, then judges the result.

use super::estimate::PoseEstimate;
use super::robust::RobustOptions;
use super::solver::{Prior, SolveOptions};
use super::variant::{Method, Variant};
use super::{PoseError, PoseProblem};
use crate::geometry::Pose;

/// Estimates the pose of one frame from `start` (and `prior`, when given).
pub fn estimate_pose(
    problem: &PoseProblem,
    variant: Variant,
    start: &Pose,
    prior: Option<&Prior>,
    opts: &SolveOptions,
) -> Result<PoseEstimate, PoseError> {
    estimate(problem, variant, start, prior, opts, &RobustOptions::default())
}

/// [`estimate_pose`] with the robust estimators' options.
pub fn estimate(
    problem: &PoseProblem,
    variant: Variant,
    start: &Pose,
    prior: Option<&Prior>,
    opts: &SolveOptions,
    robust: &RobustOptions,
) -> Result<PoseEstimate, PoseError> {
    problem.check()?;
    opts.check().map_err(|e| PoseError::InvalidInput(e.0))?;
    if variant.method() != Method::LeastSquares {
        robust.check().map_err(|e| PoseError::InvalidInput(e.0))?;
        let mut est = super::robust::estimate_robust(problem, variant, start, prior, opts, robust)?;
        est.judge(problem, prior);
        return Ok(est);
    }
    let mut est = super::least_squares::solve(problem, variant, start, prior, opts)?;
    est.judge(problem, prior);
    Ok(est)
}
