//! A pose estimate with its evidence: the covariance, the per-observation
//! report (residual, weight, inlier flag, leverage), the fit statistics and
//! the verdict; and `finish`, which every estimator ends with.

use super::residuals::{Objective, PointModel};
use super::solver::{self, Prior, SolveOptions};
use super::variant::Variant;
use super::{PoseError, PoseProblem};
use crate::geometry::{Mat6, Pose};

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
    /// RMS of `image_errors` (over the inliers for a robust variant).
    pub rms_px: f64,
    /// Per observation: residual, weight, inlier flag and leverage.
    pub observations: Vec<ObsReport>,
    /// Chi-square of the kept observations' residuals at their nominal
    /// weights (the stated noise, and the model's covariance carried into
    /// the image), prior excluded.
    pub chi2: f64,
    /// Their residual rows less the 6 parameters.
    pub dof: usize,
    /// `sqrt(chi2 / dof)`, the a posteriori standard deviation of unit
    /// weight (1 when the stated noise is right); `None` when `dof` is 0.
    pub sigma0: Option<f64>,
    /// A robust variant's inlier threshold on the normalized error.
    pub inlier_cut: Option<f64>,
    /// A consensus variant's best-scoring pose outside the estimate's
    /// 99.9 % region, when it found one ([`super::verdict::Rival`]).
    pub rival: Option<super::verdict::Rival>,
    /// A consensus variant's inliers that carry the pose, each tested
    /// against the others ([`super::verdict::Pinned`]).
    pub pinned: Vec<super::verdict::Pinned>,
    /// A robust variant's inliers that another model feature fits as well,
    /// and their share of the information ([`super::confusion`]).
    pub confusion: Option<super::verdict::Confusion>,
    /// What the estimate's own evidence says of it ([`super::verdict`]).
    pub verdict: super::verdict::Verdict,
    /// Where the covariance's noise model was taken (E_1's distances, and
    /// where along each measured line E_1 and E_2 take its noise): the
    /// start, as the fit held it; `r_then_t`'s own pose.
    pub noise_from: Pose,
}

/// What a fit says of one observation (points first, then lines).
#[derive(Clone, Debug, PartialEq)]
pub struct ObsReport {
    /// Image error in pixels (as `PoseEstimate::image_errors`).
    pub residual_px: f64,
    /// Final weight: 1 in least squares, the loss's weight in an M-estimator,
    /// 1 or 0 for the consensus methods.
    pub weight: f64,
    pub inlier: bool,
    /// Diagonal of the hat matrix of the final fit (Appendix C): the largest
    /// over the observation's rows, `w j (A + L^-1)^-1 j^T`, at nominal weight.
    pub hat: f64,
    /// `hat > 2p/n` (p = 6, n = the fit's residual rows), for inliers.
    pub high_leverage: bool,
    /// Sum over the observation's rows of the squared residual at nominal
    /// weight (infinite where it cannot be evaluated).
    pub chi2: f64,
    /// Its residual rows.
    pub rows: usize,
}

impl PoseEstimate {
    pub fn n_inliers(&self) -> usize {
        self.observations.iter().filter(|o| o.inlier).count()
    }

    /// Computes `chi2`, `dof`, `sigma0` and the verdict from the final
    /// inlier flags (and the prior the estimate was solved with).
    pub fn judge(&mut self, problem: &PoseProblem, prior: Option<&Prior>) {
        let kept: Vec<bool> = self.observations.iter().map(|o| o.inlier).collect();
        let chi2: Vec<f64> = self.observations.iter().map(|o| o.chi2).collect();
        let rows: Vec<usize> = self.observations.iter().map(|o| o.rows).collect();
        let ev = super::verdict::Evidence {
            problem,
            pose: &self.pose,
            information: &self.information,
            kept: &kept,
            chi2: &chi2,
            rows: &rows,
            inlier_cut: self.inlier_cut,
            prior,
            rival: self.rival,
            pinned: &self.pinned,
            confusion: self.confusion.as_ref(),
            sampled: matches!(
                self.variant.method(),
                super::variant::Method::LeastMedian | super::variant::Method::Msac
            ),
        };
        let (c, _, dof) = super::verdict::fit_statistics(&ev);
        self.verdict = super::verdict::assess(&ev);
        self.chi2 = c;
        self.dof = dof;
        self.sigma0 = (dof > 0 && c.is_finite()).then(|| (c / dof as f64).sqrt());
    }
}

/// What a solve of one problem is given: the problem, the variant, its
/// start, its prior and the solver's settings. Every step of a robust solve
/// shares it, and [`finish`] judges what they found against it.
#[derive(Clone, Copy)]
pub(crate) struct Task<'a> {
    pub problem: &'a PoseProblem,
    pub variant: Variant,
    pub start: &'a Pose,
    /// Other poses a consensus weighs as rivals of what it finds (a
    /// minimal solver's runners-up, when there was no estimate).
    pub others: &'a [Pose],
    pub prior: Option<&'a Prior>,
    pub solve: &'a SolveOptions,
}

/// The observations the fit uses (weight above 0) that lie behind the
/// camera at `pose`: a 3D objective (E_1) is as happy with the mirror image
/// behind the camera as with the scene in front.
fn behind_camera(problem: &PoseProblem, pose: &Pose, weights: &[f64]) -> Vec<String> {
    let np = problem.points.len();
    let (r, c) = (pose.matrix(), pose.center());
    let depth = |x: &crate::geometry::Vec3| r.row(2).dot(&(x - c).transpose());
    let points = problem
        .points
        .iter()
        .enumerate()
        .filter(|(i, p)| weights[*i] > 0.0 && depth(&p.xyz) <= 0.0)
        .map(|(_, p)| p.id.clone());
    let lines = problem
        .lines
        .iter()
        .enumerate()
        .filter(|(i, l)| weights[np + i] > 0.0 && depth(&l.a) <= 0.0 && depth(&l.b) <= 0.0)
        .map(|(_, l)| l.id.clone());
    points.chain(lines).collect()
}

/// The information, cost (prior included) and covariance of the variant's
/// own objective at the final pose, with the fit's weights (an outlier adds
/// no information) and its E_1 weights from `weights_from`.
fn final_information(
    task: &Task,
    pose: &Pose,
    weights_from: &Pose,
    weights: &[f64],
) -> Result<(Mat6, f64, Mat6), PoseError> {
    let (pm, lm) = task.variant.models();
    let mut obj = Objective::new(task.problem, pm, lm, weights_from);
    obj.obs_weights = weights.to_vec();
    let (mut information, _, mut cost) =
        obj.normal_equations(pose, &mut Vec::new()).map_err(|_| solver::behind_error(&obj, pose))?;
    if let Some(p) = task.prior {
        let d = pose.difference(&p.mean);
        information += p.information;
        cost += d.dot(&(p.information * d));
    }
    let covariance = solver::checked_covariance(&information)?;
    Ok((information, cost, covariance))
}

/// Per observation at the final pose: its image error (infinite behind the
/// camera: `null` in the results), its leverage (Appendix C: h = w j A^-1
/// j^T per row, at the nominal weight 1/sigma^2, so that an outlier shows
/// the leverage it would have had), its chi-square at nominal weight and
/// its number of rows.
struct PerObservation {
    image_errors: Vec<f64>,
    hat: Vec<f64>,
    chi2: Vec<f64>,
    rows: Vec<usize>,
}

fn per_observation(task: &Task, pose: &Pose, weights_from: &Pose, covariance: &Mat6) -> PerObservation {
    let (problem, (pm, lm)) = (task.problem, task.variant.models());
    let (np, n) = (problem.points.len(), problem.n_obs());
    let (r, c) = (pose.matrix(), pose.center());
    let mut out = PerObservation {
        image_errors: vec![f64::INFINITY; n],
        hat: vec![0.0; n],
        chi2: vec![f64::INFINITY; n],
        rows: vec![0; n],
    };
    // E_p1 points without a model covariance: their rows' leverage and
    // chi-square in camera axes (`fused::PointEvidence`), no rows built;
    // the other observations' rows from the variant's objective
    let fused = (pm == PointModel::Ep1 && problem.points.iter().all(|p| p.model_cov.is_none()))
        .then(|| super::fused::PointEvidence::new(&problem.camera, pose, covariance))
        .flatten();
    // (built at the first observation that needs it)
    let mut nominal: Option<Objective> = None;
    let kinv = problem.camera.k_inv();
    let mut one = Vec::new();
    for i in 0..n {
        let (h_rows, chi, n_rows): ([f64; 2], f64, usize) = match &fused {
            Some(ev) if i < np => match ev.point(&problem.points[i]) {
                Some((h_rows, chi, e)) => {
                    out.image_errors[i] = e;
                    (h_rows, chi, 2)
                }
                None => continue,
            },
            _ => {
                out.image_errors[i] = Objective::image_error(problem, &r, &c, &kinv, i).unwrap_or(f64::INFINITY);
                let nominal = nominal.get_or_insert_with(|| Objective::new(problem, pm, lm, weights_from));
                one.clear();
                if nominal.rows_of(i, &r, &c, &mut one).is_err() {
                    continue;
                }
                let mut h_max = 0.0f64;
                for row in &one {
                    h_max = h_max.max(row.w * (row.j * covariance * row.j.transpose())[(0, 0)]);
                }
                ([h_max, 0.0], one.iter().map(|row| row.w * row.r * row.r).sum(), one.len())
            }
        };
        out.hat[i] = h_rows.iter().fold(0.0, |h: f64, h0| h.max(*h0));
        out.chi2[i] = chi;
        out.rows[i] = n_rows;
    }
    out
}

/// Checks the final pose and attaches the covariance, the image errors and
/// the per-observation report. `weights` are the final observation weights
/// (0 for an outlier); the covariance is that of the weighted fit.
/// `fit`: the solver's information, cost (prior included) and checked
/// covariance at `pose` when it has them for the same objective and
/// weights, so that they are not evaluated again.
pub(crate) fn finish(
    task: &Task,
    pose: Pose,
    iterations: usize,
    converged: bool,
    weights: &[f64],
    fit: Option<(Mat6, f64, Mat6)>,
) -> Result<PoseEstimate, PoseError> {
    let (problem, variant) = (task.problem, task.variant);
    let behind = behind_camera(problem, &pose, weights);
    if !behind.is_empty() {
        return Err(PoseError::BehindCamera { ids: behind });
    }
    // The information of the variant's own objective at the final pose
    // (its E_1 weights taken from the start, as the solve had them).
    let weights_from = if variant == Variant::RThenT { pose } else { *task.start };
    let (information, cost, covariance) = match fit {
        Some(fit) => fit,
        None => final_information(task, &pose, &weights_from, weights)?,
    };
    let PerObservation { image_errors, mut hat, chi2, rows } = per_observation(task, &pose, &weights_from, &covariance);
    // an observation the fit left out (weight 0) adds nothing to the
    // covariance: the leverage it would have had is that of the row added
    // to the fit, h0 / (1 + h0) (a rank-one update)
    for (h, w) in hat.iter_mut().zip(weights) {
        if *w <= 0.0 {
            *h /= 1.0 + *h;
        }
    }
    // an outlier (weight 0) may lie behind the camera; an observation the fit uses may not
    if image_errors.iter().zip(weights).any(|(e, w)| *w > 0.0 && !e.is_finite()) {
        return Err(PoseError::NonFinite("image errors at the final pose".into()));
    }
    let (mut sq, mut n_in, mut n_fit_rows) = (0.0, 0usize, 0usize);
    for ((e, w), r) in image_errors.iter().zip(weights).zip(&rows) {
        if *w > 0.0 {
            sq += e * e;
            n_in += 1;
            n_fit_rows += r;
        }
    }
    let rms_px = (sq / n_in.max(1) as f64).sqrt();
    let n_rows = n_fit_rows.max(1) as f64;
    let observations = (0..problem.n_obs())
        .map(|i| {
            let inlier = weights[i] > 0.0;
            ObsReport {
                residual_px: image_errors[i],
                weight: weights[i],
                inlier,
                hat: hat[i],
                high_leverage: inlier && hat[i] > 2.0 * 6.0 / n_rows,
                chi2: chi2[i],
                rows: rows[i],
            }
        })
        .collect();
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
        observations,
        chi2: 0.0,
        dof: 0,
        sigma0: None,
        inlier_cut: None,
        rival: None,
        pinned: Vec::new(),
        confusion: None,
        verdict: Default::default(),
        noise_from: weights_from,
    })
}

/// The model points' share of a pose estimate's error (eq. C.2 taken
/// apart): for each point correspondence with a model covariance that the
/// fit used, the 6x3 matrix `S_i` with `d pose = S_i d X_i` to first order,
/// `S_i = -Cov J_i^T V_i^-1 M_i` (`J_i`, `M_i`: the point's image residual
/// differentiated by the pose and by its model position; `V_i = s^2 I +
/// M_i Lambda_i M_i^T`). Frames solved from the same noisy model share these
/// errors, which independent pose covariances cannot say. Image-space point
/// models only (`r_then_t`'s E_1 gives none).
pub fn model_point_sensitivity(problem: &PoseProblem, est: &PoseEstimate) -> Vec<(String, nalgebra::Matrix6x3<f64>)> {
    let (pm, _) = est.variant.models();
    if pm != PointModel::Ep1 {
        return Vec::new();
    }
    let r = est.pose.rotation.to_rotation_matrix().into_inner();
    let c = est.pose.center();
    let mut out = Vec::new();
    for (i, p) in problem.points.iter().enumerate() {
        let (Some(lc), Some(obs)) = (p.model_cov.as_ref(), est.observations.get(i)) else { continue };
        if obs.weight <= 0.0 {
            continue;
        }
        let Some(proj) = super::residuals::PointProjection::new(&problem.camera, &r, &c, &p.xyz) else { continue };
        let (j, m) = (proj.d_pose, proj.d_world);
        let v = p.image_cov() + m * lc * m.transpose();
        let Some(vi) = v.try_inverse() else { continue };
        out.push((p.id.clone(), -(est.covariance * j.transpose() * vi * m) * obs.weight));
    }
    out
}
