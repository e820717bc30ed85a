//! The least-squares pose estimators of chapter 2, as named variants over the
//! one solver.

use super::estimate::{finish, PoseEstimate, Task};
use super::residuals::{LineModel, Objective, PointModel};
use super::solver::{minimize, Params, Prior, SolveOptions};
use super::variant::Variant;
use super::{LineCorrespondence, PoseError, PoseProblem};
use crate::geometry::{Pose, Segment};

// (the variants' names live in `variant`; re-exported here for the paths users know)
pub use super::variant::Method;

/// The least-squares variants' solve (no verdict yet: [`super::estimate`] judges).
pub(super) fn solve(
    problem: &PoseProblem,
    variant: Variant,
    start: &Pose,
    prior: Option<&Prior>,
    opts: &SolveOptions,
) -> Result<PoseEstimate, PoseError> {
    let (pm, lm) = variant.models();
    let n = problem.n_obs();
    let task = Task { problem, variant, start, others: &[], prior, solve: opts };
    match variant {
        Variant::RThenT => {
            let (pose, iterations, converged) = r_then_t(problem, start, prior, opts)?;
            finish(&task, pose, iterations, converged, &vec![1.0; n], None)
        }
        _ => {
            let obj = Objective::new(problem, pm, lm, start);
            let sol = minimize(&obj, start, prior, Params::All, opts)?;
            // the checked solver's normal equations are those of its final
            // pose, with the objective finish would build (weights from the
            // start, all 1), and its condition is checked
            let fit = sol.covariance.filter(|_| !opts.unchecked_steps).map(|cov| (sol.information, sol.cost, cov));
            finish(&task, sol.pose, sol.iterations, sol.converged, &vec![1.0; n], fit)
        }
    }
}

/// Section 2.4.1: rotation alone from E_R, from the start rotation; then the
/// translation by the linear least squares of E_1 given that rotation. Point
/// correspondences take part through virtual lines between pairs of points
/// (rotation) and through their two pixel planes (translation), after Liu,
/// Huang and Faugeras [53].
fn r_then_t(
    problem: &PoseProblem,
    start: &Pose,
    prior: Option<&Prior>,
    opts: &SolveOptions,
) -> Result<(Pose, usize, bool), PoseError> {
    let rot_problem = with_virtual_lines(problem);
    if rot_problem.lines.len() < 3 {
        return Err(PoseError::TooFewCorrespondences { n: rot_problem.lines.len() });
    }
    let obj = Objective::new(&rot_problem, PointModel::E1, LineModel::ER, start);
    let rot = minimize(&obj, start, prior, Params::RotationOnly, opts)?;
    // E_1 is linear in the center once R is fixed; its weights depend on the
    // distances, so solve twice, the second time weighted from the first.
    let mut pose = rot.pose;
    for _ in 0..2 {
        let obj = Objective::new(problem, PointModel::E1, LineModel::E1, &pose);
        pose = minimize(&obj, &pose, prior, Params::CenterOnly, opts)?.pose;
    }
    Ok((pose, rot.iterations, rot.converged))
}

/// The problem's lines, and virtual lines between pairs of its points (each
/// point with its next two, in order: O(n) lines rather than all O(n^2) pairs).
fn with_virtual_lines(problem: &PoseProblem) -> PoseProblem {
    let mut out = PoseProblem { points: Vec::new(), ..problem.clone() };
    let pts = &problem.points;
    for i in 0..pts.len() {
        for j in [i + 1, i + 2] {
            if j >= pts.len() {
                continue;
            }
            let (p, q) = (&pts[i], &pts[j]);
            if (p.xyz - q.xyz).norm() < 1e-12 || (p.uv - q.uv).norm() < 1e-6 {
                continue;
            }
            // each end's noise across the virtual line, from its point's covariance
            let end_sigma = (p.cov.is_some() || q.cov.is_some()).then(|| {
                let d = (q.uv - p.uv).normalize();
                let n = crate::geometry::Vec2::new(-d.y, d.x);
                [p, q].map(|c| (n.dot(&(c.image_cov() * n))).max(0.0).sqrt())
            });
            out.lines.push(LineCorrespondence {
                id: format!("{}-{}", p.id, q.id),
                a: p.xyz,
                b: q.xyz,
                segment: Segment::new(p.uv, q.uv),
                sigma: p.sigma.max(q.sigma),
                model_cov: None,
                end_sigma,
            });
        }
    }
    out
}
