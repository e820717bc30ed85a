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
    estimate_among(problem, variant, (start, &[]), prior, opts, robust)
}

/// [`estimate`] with other poses a consensus variant weighs as rivals of
/// what it finds from `start` (a minimal solver's runners-up; the others
/// ignore them).
pub(crate) fn estimate_among(
    problem: &PoseProblem,
    variant: Variant,
    (start, others): (&Pose, &[Pose]),
    prior: Option<&Prior>,
    opts: &SolveOptions,
    robust: &RobustOptions,
) -> Result<PoseEstimate, PoseError> {
    problem.check()?;
    opts.check().map_err(|e| PoseError::InvalidInput(e.0))?;
    if variant.method() != Method::LeastSquares {
        robust.check().map_err(|e| PoseError::InvalidInput(e.0))?;
    }
    let mut est = if variant.method() != Method::LeastSquares {
        super::robust::estimate_robust(problem, variant, (start, others), prior, opts, robust)?
    } else {
        super::least_squares::solve(problem, variant, start, prior, opts)?
    };
    noise_at_the_estimate(problem, variant, &mut est);
    est.judge(problem, prior);
    Ok(est)
}

/// The variance ratio (either way, in the worst direction) between the
/// data's information at the estimate with the noise model taken at the
/// start and with it taken at the estimate, past which the covariance
/// takes the estimate's ([`noise_at_the_estimate`]): a standard deviation
/// off by more than a factor sqrt 2.
pub const NOISE_MOVED: f64 = 2.0;

/// The covariance with the noise model of the estimate when the one the
/// fit held differs materially. E_1's distance scales, and where along a
/// measured line E_1 and E_2 take its noise (section 2.4.1,
/// `residuals::Objective::new`), are taken at the start and held through
/// the fit, as the thesis holds them (taken at each step's pose,
/// Gauss-Newton wanders), and the covariance has them from there
/// (`PoseEstimate::noise_from`; `r_then_t`'s are its own pose's). The
/// thesis' starts are close; a start far off (a motion model's prediction
/// tens of degrees from the truth) can put both ends of a line's
/// projection at one place along its measured segment, where the two
/// distances' noise is nearly singular, and the covariance then trusts
/// that line's turn far too much. The data's information at the estimate
/// is computed with both noise models (the estimate's weights); when they
/// differ by more than [`NOISE_MOVED`] in variance along some direction,
/// the data's part of the covariance is exchanged:
/// `C - H_from^-1 + H_est^-1`, which keeps what the robust estimators
/// added to it (the confusable inliers taken out, the outliers' pull). The
/// pose stays: fitted again with the noise held at the estimate, rightly
/// suspect frames settled on wrong poses that their own noise passed, since
/// the noise at the estimate lets the estimate choose where its lines are
/// uncertain. Starts near the truth leave the two near each other and
/// nothing changes. The figures: docs/methods.md, "A start far off".
fn noise_at_the_estimate(problem: &PoseProblem, variant: Variant, est: &mut PoseEstimate) {
    use super::residuals::{LineModel, Objective, PointModel};
    let (pm, lm) = variant.models();
    let lines_move = !problem.lines.is_empty() && matches!(lm, LineModel::E1 | LineModel::E2);
    let start = est.noise_from;
    // (E_p1 and E_3 take nothing from the start; `r_then_t`'s noise is its
    // own pose's already)
    if pm != PointModel::E1 && !lines_move || start == est.pose {
        return;
    }
    let information = |from: &Pose| {
        let mut obj = Objective::new(problem, pm, lm, from);
        for (w, o) in obj.obs_weights.iter_mut().zip(&est.observations) {
            *w = o.weight;
        }
        obj.normal_equations(&est.pose, &mut Vec::new()).ok().map(|r| r.0)
    };
    let (Some(held), Some(here)) = (information(&start), information(&est.pose)) else { return };
    // (a singular information either way: nothing to compare)
    if super::solver::within_variance_ratio(&held, &here, NOISE_MOVED) != Some(false) {
        return;
    }
    let (Some(c_held), Some(c_here)) = (held.try_inverse(), here.try_inverse()) else { return };
    let c = est.covariance - c_held + c_here;
    let c = (c + c.transpose()) * 0.5;
    // (kept only when it is a covariance: positive definite, well conditioned)
    if let Ok(information) = super::solver::checked_covariance(&c) {
        est.covariance = c;
        est.information = information;
    }
}
