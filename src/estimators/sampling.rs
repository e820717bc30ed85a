//! Pose without an initial estimate (section 2.4.4, Appendix B): every
//! rotation of a polyhedral group starts `r_then_t`, whose result starts the
//! chosen variant; the lowest alignment error wins, and the distinct local
//! minima are reported as Table 2.2 lists P0-P3.

use super::least_squares::{estimate_pose, PoseEstimate, Variant};
use super::solver::SolveOptions;
use super::{PoseError, PoseProblem};
use crate::geometry::{Pose, RotationGroup, Vec3};
use nalgebra::UnitQuaternion;

/// Settings of the rotation sampling.
#[derive(Clone, Debug, PartialEq)]
pub struct SamplingOptions {
    /// The starting rotations. Default: the 12 of the tetrahedral group,
    /// which the thesis found enough in practice.
    pub group: RotationGroup,
    /// The variant that refines each `r_then_t` result. Default `r_and_t`.
    pub refine: Variant,
    /// Two results are one local minimum when their orientations are closer
    /// than this (degrees) ... Default 0.5.
    pub same_rotation_deg: f64,
    /// ... and their centers closer than this fraction of the landmarks'
    /// distance. Default 0.01.
    pub same_center_rel: f64,
    /// For a robust `refine`: its settings (default [`super::RobustOptions`]).
    pub robust: super::RobustOptions,
}

impl Default for SamplingOptions {
    fn default() -> Self {
        SamplingOptions {
            group: RotationGroup::Tetrahedral,
            refine: Variant::RAndT,
            same_rotation_deg: 0.5,
            same_center_rel: 0.01,
            robust: super::RobustOptions::default(),
        }
    }
}

/// One distinct local minimum reached from the starts.
#[derive(Clone, Debug)]
pub struct LocalMinimum {
    /// `P0`, `P1`, ... in order of increasing fitting error.
    pub label: String,
    pub estimate: PoseEstimate,
    /// How many starts reached it.
    pub starts: usize,
}

/// One start and where it went.
#[derive(Clone, Debug)]
pub struct StartOutcome {
    pub start: UnitQuaternion<f64>,
    pub result: Result<PoseEstimate, PoseError>,
    /// Index into [`SamplingResult::minima`] when the start succeeded.
    pub minimum: Option<usize>,
}

#[derive(Clone, Debug)]
pub struct SamplingResult {
    /// The estimate with the least alignment error.
    pub best: PoseEstimate,
    pub minima: Vec<LocalMinimum>,
    pub starts: Vec<StartOutcome>,
}

/// Estimates a pose with no initial estimate and no prior.
pub fn estimate_pose_without_initial(
    problem: &PoseProblem,
    opts: &SamplingOptions,
    solve: &SolveOptions,
) -> Result<SamplingResult, PoseError> {
    problem.check()?;
    if opts.refine.method() != super::least_squares::Method::LeastSquares {
        // outliers would mislead r_then_t: find the start by consensus first
        let start = super::robust::robust_start(problem, opts.refine, opts, solve, &opts.robust)?;
        let best = super::estimate(problem, opts.refine, &start, None, solve, &opts.robust)?;
        let minima = vec![LocalMinimum { label: "P0".into(), estimate: best.clone(), starts: 1 }];
        let starts = vec![StartOutcome { start: start.rotation, result: Ok(best.clone()), minimum: Some(0) }];
        return Ok(SamplingResult { best, minima, starts });
    }
    // Only the rotation is sampled; r_then_t solves the center linearly, so
    // the start center only seeds its weights: put it at the landmarks' centroid.
    let n = problem.landmark_points().count() as f64;
    let centroid: Vec3 = problem.landmark_points().sum::<Vec3>() / n;
    let scale = problem.landmark_points().map(|p| (p - centroid).norm()).fold(0.0, f64::max).max(1e-12);
    let mut starts = Vec::new();
    for q in opts.group.samples() {
        let start = Pose::from_center(q, &(centroid - q.inverse() * Vec3::z() * (3.0 * scale)));
        let result = estimate_pose(problem, Variant::RThenT, &start, None, solve)
            .and_then(|rt| estimate_pose(problem, opts.refine, &rt.pose, None, solve));
        starts.push(StartOutcome { start: q, result, minimum: None });
    }
    // Cluster the successful results into distinct minima.
    let mut reps: Vec<(PoseEstimate, usize)> = Vec::new();
    let mut assignment = vec![None; starts.len()];
    for (i, s) in starts.iter().enumerate() {
        let Ok(est) = &s.result else { continue };
        let dist = (est.pose.center() - centroid).norm().max(scale);
        let found = reps.iter().position(|(r, _)| {
            r.pose.angle_to(&est.pose).to_degrees() < opts.same_rotation_deg
                && (r.pose.center() - est.pose.center()).norm() < opts.same_center_rel * dist
        });
        let k = match found {
            Some(k) => {
                reps[k].1 += 1;
                if est.cost < reps[k].0.cost {
                    reps[k].0 = est.clone();
                }
                k
            }
            None => {
                reps.push((est.clone(), 1));
                reps.len() - 1
            }
        };
        assignment[i] = Some(k);
    }
    if reps.is_empty() {
        // Every start failed: report the first start's reason.
        return Err(starts
            .into_iter()
            .next()
            .and_then(|s| s.result.err())
            .unwrap_or(PoseError::InvalidInput("no rotation samples".into())));
    }
    let mut order: Vec<usize> = (0..reps.len()).collect();
    order.sort_by(|&a, &b| reps[a].0.rms_px.total_cmp(&reps[b].0.rms_px));
    let mut rank = vec![0; reps.len()];
    for (r, &k) in order.iter().enumerate() {
        rank[k] = r;
    }
    for (s, a) in starts.iter_mut().zip(assignment) {
        s.minimum = a.map(|k| rank[k]);
    }
    let minima: Vec<LocalMinimum> = order
        .iter()
        .enumerate()
        .map(|(r, &k)| LocalMinimum { label: format!("P{r}"), estimate: reps[k].0.clone(), starts: reps[k].1 })
        .collect();
    // "Best" is the least alignment error of the refined fits (section 2.4.4, footnote 7).
    let best = minima
        .iter()
        .map(|m| &m.estimate)
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
        .expect("at least one minimum")
        .clone();
    Ok(SamplingResult { best, minima, starts })
}
