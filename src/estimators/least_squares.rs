//! The least-squares pose estimators of chapter 2, as named variants over the
//! one solver.

use super::residuals::{LineModel, Objective, PointModel};
use super::solver::{self, minimize, Params, Prior, SolveOptions};
use super::{LineCorrespondence, PoseError, PoseProblem};
use crate::geometry::{Mat6, Pose, Segment};
use std::fmt;
use std::str::FromStr;

/// The estimators of section 2.4, named as in the thesis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variant {
    /// Rotation from E_R (eq. 2.30), then translation from E_1 (eq. 2.31).
    RThenT,
    /// Points by E_p1 (eq. 2.34), lines by E_1 (eq. 2.31), jointly.
    RAndT,
    /// Lines by E_2 (eq. 2.32): model end points to the infinite image line.
    RAndTImg,
    /// Lines by E_3 (eq. 2.33): image end points to the infinite projected model line.
    RAndTMod,
}

impl Variant {
    pub const ALL: [Variant; 4] = [
        Variant::RThenT,
        Variant::RAndT,
        Variant::RAndTImg,
        Variant::RAndTMod,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Variant::RThenT => "r_then_t",
            Variant::RAndT => "r_and_t",
            Variant::RAndTImg => "r_and_t_img",
            Variant::RAndTMod => "r_and_t_mod",
        }
    }

    /// The error models of the joint solve (for `r_then_t`, of its covariance).
    pub fn models(self) -> (PointModel, LineModel) {
        match self {
            Variant::RThenT => (PointModel::E1, LineModel::E1),
            Variant::RAndT => (PointModel::Ep1, LineModel::E1),
            Variant::RAndTImg => (PointModel::Ep1, LineModel::E2),
            Variant::RAndTMod => (PointModel::Ep1, LineModel::E3),
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Variant {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Variant::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Variant::ALL.iter().map(|v| v.name()).collect();
                format!(
                    "unknown variant '{s}' (expected one of: {})",
                    names.join(", ")
                )
            })
    }
}

/// A pose with its uncertainty and how it was found.
#[derive(Clone, Debug)]
pub struct PoseEstimate {
    pub variant: Variant,
    pub pose: Pose,
    /// Covariance over (small rotation of the camera in world axes, radians;
    /// camera center, model units): `(A + Lambda_Q^-1)^-1` (eq. 2.44). For
    /// `r_then_t` it is that of the joint E_1 fit at its pose, a lower bound
    /// on the two-stage estimate's true spread.
    pub covariance: Mat6,
    /// `A + Lambda_Q^-1` at the final pose.
    pub information: Mat6,
    pub iterations: usize,
    pub converged: bool,
    /// The minimized weighted sum of squares (prior included).
    pub cost: f64,
    /// Per observation (points first, then lines), the image error in pixels.
    pub image_errors: Vec<f64>,
    /// RMS of `image_errors`.
    pub rms_px: f64,
}

/// Estimates the pose of one frame from `start` (and `prior`, when given).
pub fn estimate_pose(
    problem: &PoseProblem,
    variant: Variant,
    start: &Pose,
    prior: Option<&Prior>,
    opts: &SolveOptions,
) -> Result<PoseEstimate, PoseError> {
    problem.check()?;
    opts.check().map_err(PoseError::InvalidInput)?;
    let (pm, lm) = variant.models();
    let (pose, iterations, converged) = match variant {
        Variant::RThenT => r_then_t(problem, start, prior, opts)?,
        _ => {
            let obj = Objective::new(problem, pm, lm, start);
            let sol = minimize(&obj, start, prior, Params::All, opts)?;
            (sol.pose, sol.iterations, sol.converged)
        }
    };
    finish(problem, variant, pose, start, prior, iterations, converged)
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
        return Err(PoseError::TooFewCorrespondences {
            n: rot_problem.lines.len(),
        });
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
    let mut out = PoseProblem {
        camera: problem.camera,
        points: Vec::new(),
        lines: problem.lines.clone(),
    };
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
            out.lines.push(LineCorrespondence {
                id: format!("{}-{}", p.id, q.id),
                a: p.xyz,
                b: q.xyz,
                segment: Segment::new(p.uv, q.uv),
                sigma: p.sigma.max(q.sigma),
            });
        }
    }
    out
}

/// Checks the final pose and attaches the covariance and image errors.
fn finish(
    problem: &PoseProblem,
    variant: Variant,
    pose: Pose,
    start: &Pose,
    prior: Option<&Prior>,
    iterations: usize,
    converged: bool,
) -> Result<PoseEstimate, PoseError> {
    let (pm, lm) = variant.models();
    // A 3D objective (E_1) is as happy with the mirror image behind the
    // camera as with the scene in front: reject that here.
    let behind: Vec<String> = problem
        .points
        .iter()
        .filter(|p| pose.transform(&p.xyz).z <= 0.0)
        .map(|p| p.id.clone())
        .chain(
            problem
                .lines
                .iter()
                .filter(|l| pose.transform(&l.a).z <= 0.0 && pose.transform(&l.b).z <= 0.0)
                .map(|l| l.id.clone()),
        )
        .collect();
    if !behind.is_empty() {
        return Err(PoseError::BehindCamera { ids: behind });
    }
    // The information of the variant's own objective at the final pose
    // (its E_1 weights taken from the start, as the solve had them).
    let weights_from = if variant == Variant::RThenT {
        pose
    } else {
        *start
    };
    let obj = Objective::new(problem, pm, lm, &weights_from);
    let mut rows = Vec::new();
    obj.linearize(&pose, &mut rows)
        .map_err(|_| solver::behind_error(&obj, &pose))?;
    let (mut information, _, mut cost) = solver::accumulate(&rows);
    if let Some(p) = prior {
        let d = pose.difference(&p.mean);
        information += p.information;
        cost += d.dot(&(p.information * d));
    }
    let rc = solver::rcond(&information, 0..6);
    if rc.is_nan() || rc <= 1e-12 {
        return Err(PoseError::SingularInformation { rcond: rc });
    }
    let covariance = solver::covariance(&information)?;
    let errs = Objective::image_errors(problem, &pose);
    let image_errors: Vec<f64> = errs.iter().map(|e| e.unwrap_or(f64::INFINITY)).collect();
    if image_errors.iter().any(|e| !e.is_finite()) {
        return Err(PoseError::NonFinite(
            "image errors at the final pose".into(),
        ));
    }
    let rms_px =
        (image_errors.iter().map(|e| e * e).sum::<f64>() / image_errors.len() as f64).sqrt();
    Ok(PoseEstimate {
        variant,
        pose,
        covariance,
        information,
        iterations,
        converged,
        cost,
        image_errors,
        rms_px,
    })
}
