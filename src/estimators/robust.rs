//! Robust pose (thesis ch. 3): M-estimators by iteratively reweighted least
//! squares (section 3.3), least median of squares over random subsets
//! (section 3.4), and MSAC with local optimization, the consensus baseline
//! of PoseLib and COLMAP. All of them wrap the one solver: a subset or a
//! weighting is a set of observation weights on the variant's objective.
//!
//! Errors are scored per observation as `u`, the RMS of its rows' residuals
//! over their sigmas ([`Objective::normalized_errors`]): about 1 for an
//! inlier whatever the mix of points and lines.

use super::estimate::{finish, PoseEstimate, Task};
use super::residuals::Objective;
use super::rows::Row;
use super::solver::{minimize, Params, Prior, Solution, SolveOptions};
pub use super::variant::LossKind;
use super::variant::{Method, Variant};
pub use super::verdict::{Rival, RivalKind};
use super::{PoseError, PoseProblem};
use crate::error::Invalid;
use crate::geometry::{Mat3, Pose, Vec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// A robust loss `rho(u)` of a normalized residual, and its IRLS weight
/// `psi(u) / u` (eq. 3.8). Losses are tiny types, as in PoseLib.
pub trait Loss {
    fn rho(&self, u: f64) -> f64;
    fn weight(&self, u: f64) -> f64;
}

/// Tukey's biweight, eqs. 3.4 and 3.7: quadratic near 0, constant beyond `a`.
#[derive(Clone, Copy, Debug)]
pub struct Tukey {
    pub a: f64,
}

impl Loss for Tukey {
    fn rho(&self, u: f64) -> f64 {
        let a2 = self.a * self.a;
        if u.abs() <= self.a {
            let u2 = u * u;
            u2 / 2.0 - u2 * u2 / (2.0 * a2) + u2 * u2 * u2 / (6.0 * a2 * a2)
        } else {
            a2 / 6.0
        }
    }
    fn weight(&self, u: f64) -> f64 {
        if u.abs() <= self.a {
            let t = 1.0 - (u / self.a).powi(2);
            t * t
        } else {
            0.0
        }
    }
}

/// Huber's minimax, eq. 3.3: quadratic up to `a`, linear beyond.
#[derive(Clone, Copy, Debug)]
pub struct Huber {
    pub a: f64,
}

impl Loss for Huber {
    fn rho(&self, u: f64) -> f64 {
        if u.abs() <= self.a {
            0.5 * u * u
        } else {
            self.a * u.abs() - 0.5 * self.a * self.a
        }
    }
    fn weight(&self, u: f64) -> f64 {
        if u.abs() <= self.a {
            1.0
        } else {
            self.a / u.abs()
        }
    }
}

/// The truncated quadratic `min(u^2, a^2) / 2`: MSAC's score.
#[derive(Clone, Copy, Debug)]
pub struct TruncatedQuadratic {
    pub a: f64,
}

impl Loss for TruncatedQuadratic {
    fn rho(&self, u: f64) -> f64 {
        0.5 * u.abs().min(self.a).powi(2)
    }
    fn weight(&self, u: f64) -> f64 {
        if u.abs() <= self.a {
            1.0
        } else {
            0.0
        }
    }
}

/// MSAC's score of `pose` on `problem`: the truncated quadratic at `cut` of
/// every observation's normalized error (the variant's error models),
/// summed; lower is better. It ranks two consensus poses of one problem.
pub fn consensus_score(problem: &PoseProblem, variant: Variant, pose: &Pose, cut: f64) -> f64 {
    let (pm, lm) = variant.models();
    let scorer = Objective::new(problem, pm, lm, pose);
    let (mut rows, mut u) = (Vec::new(), Vec::new());
    scorer.normalized_errors(pose, &mut rows, &mut u);
    let loss = TruncatedQuadratic { a: cut };
    u.iter().map(|e| loss.rho(*e)).sum()
}

/// Settings of the robust estimators, with the defaults every caller gets
/// (written once, in `Default`; the command line takes them as
/// `--tukey-a` ... `--threshold`).
#[derive(Clone, Debug, PartialEq, clap::Args)]
pub struct RobustOptions {
    /// Tukey's `a` in units of the scale. Default 4 (section 3.3.1).
    #[arg(long, default_value_t = RobustOptions::default().tukey_a)]
    pub tukey_a: f64,
    /// Huber's `a`. Default 1.345, the 95 %-efficiency value of modern use
    /// (the thesis plots a = 2 but does not fix it).
    #[arg(long, default_value_t = RobustOptions::default().huber_a)]
    pub huber_a: f64,
    /// A fixed scale, in units of the observations' sigma; `None` (default):
    /// eq. 3.5 from the residuals, re-estimated every iteration, and never
    /// below [`INLIER_SCALE`], what eq. 3.5 gives on inliers of the stated noise.
    #[arg(long)]
    pub scale: Option<f64>,
    /// IRLS iterations at most. Default 50.
    #[arg(skip = RobustOptions::default().max_irls)]
    pub max_irls: usize,
    /// Subset size m of LMedS and MSAC. Default 6 (the thesis found m = 3 leads to local minima).
    #[arg(long, default_value_t = RobustOptions::default().subset_size)]
    pub subset_size: usize,
    /// Subsets k. Default 500 (section 3.5); MSAC stops earlier when its
    /// inlier ratio says it may (eq. 3.15 at `confidence`).
    #[arg(long, default_value_t = RobustOptions::default().subsets)]
    pub subsets: usize,
    /// Expected outlier fraction: when given, LMedS draws k from eq. 3.15.
    #[arg(long)]
    pub outlier_fraction: Option<f64>,
    /// Probability that one subset is outlier-free. Default 0.99.
    #[arg(long, default_value_t = RobustOptions::default().confidence)]
    pub confidence: f64,
    /// The order statistic LMedS minimizes. Default 0.5 (the median).
    #[arg(long, default_value_t = RobustOptions::default().quantile)]
    pub quantile: f64,
    /// Outliers lie beyond `threshold` times the scale. Default 2 (section 3.4, step 4).
    #[arg(long, default_value_t = RobustOptions::default().threshold)]
    pub threshold: f64,
    /// Seed of the subset draws. Default 0.
    #[arg(skip = RobustOptions::default().seed)]
    pub seed: u64,
    /// A consensus scores each landmark by its best observation only:
    /// observations that share an id are alternative candidates for one
    /// landmark (the front end's wide first pass), of which at most one is
    /// right, and a subset never takes two of them. Default false (each
    /// observation counts, as the thesis' LMedS and MSAC count them).
    #[arg(skip = RobustOptions::default().one_per_landmark)]
    pub one_per_landmark: bool,
    /// The covariance counts only the matches the data confirm: an inlier
    /// that another model feature (whose own match is rejected) fits as
    /// well adds no information to it ([`super::confusion`]). Default true;
    /// false gives the fit's covariance as it is (for comparison).
    #[arg(skip = RobustOptions::default().confirm_matches)]
    pub confirm_matches: bool,
    /// A consensus variant weighs the other consensuses its search drew
    /// (and those it was given: a minimal solver's, from nothing) as rivals
    /// of its estimate (`RunnersUp`). Default true; the front end's wide
    /// first pass, whose rival it verifies as a second hypothesis, takes
    /// the challenge's rivals alone.
    #[arg(skip = RobustOptions::default().runners_up)]
    pub runners_up: bool,
}

impl Default for RobustOptions {
    fn default() -> Self {
        RobustOptions {
            tukey_a: 4.0,
            huber_a: 1.345,
            scale: None,
            max_irls: 50,
            subset_size: 6,
            subsets: 500,
            outlier_fraction: None,
            confidence: 0.99,
            quantile: 0.5,
            threshold: 2.0,
            seed: 0,
            one_per_landmark: false,
            confirm_matches: true,
            runners_up: true,
        }
    }
}

impl RobustOptions {
    pub fn check(&self) -> Result<(), Invalid> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.tukey_a) || !pos(self.huber_a) || !pos(self.threshold) || self.scale.is_some_and(|s| !pos(s)) {
            return Err(Invalid::new("robust: tukey_a, huber_a, threshold and scale must be positive"));
        }
        if self.subset_size < 3 || self.subsets == 0 {
            return Err(Invalid::new("robust: subsets of at least 3 correspondences, at least one subset"));
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0 && self.quantile > 0.0 && self.quantile < 1.0) {
            return Err(Invalid::new("robust: confidence and quantile lie strictly between 0 and 1"));
        }
        if self.outlier_fraction.is_some_and(|e| !(0.0..1.0).contains(&e)) {
            return Err(Invalid::new("robust: the outlier fraction lies in [0, 1)"));
        }
        Ok(())
    }

    /// Eq. 3.15 solved for k: subsets so that one is outlier-free with `confidence`.
    pub fn subsets_needed(&self, outlier_fraction: f64, m: usize) -> usize {
        let good = (1.0 - outlier_fraction).powi(m as i32);
        if good >= 1.0 {
            return 1;
        }
        if good <= 0.0 {
            return self.subsets;
        }
        ((1.0 - self.confidence).ln() / (1.0 - good).ln()).ceil().max(1.0) as usize
    }
}

/// The scale eq. 3.5 gives for pure inliers: `u` is the RMS of two N(0, 1)
/// components, whose median is sqrt(ln 2), so median(u) / 0.6745 = 1.234.
/// The scale estimates never go below it (nor below the stated noise).
pub const INLIER_SCALE: f64 = 0.832_554_611_157_697_7 / 0.6745;

fn median_scale(u: &[f64]) -> f64 {
    // eq. 3.5: s = median |e| / 0.6745
    let mut v: Vec<f64> = u.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::INFINITY;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2] / 0.6745
}

pub(super) fn quantile(u: &[f64], q: f64, buf: &mut Vec<f64>) -> f64 {
    buf.clear();
    buf.extend(u.iter().map(|x| x * x));
    let k = ((buf.len() as f64 * q).ceil() as usize).clamp(1, buf.len()) - 1;
    let (_, v, _) = buf.select_nth_unstable_by(k, f64::total_cmp);
    *v
}

/// Entry point for every robust variant.
pub fn estimate_robust(
    problem: &PoseProblem,
    variant: Variant,
    (start, others): (&Pose, &[Pose]),
    prior: Option<&Prior>,
    solve: &SolveOptions,
    opts: &RobustOptions,
) -> Result<PoseEstimate, PoseError> {
    let task = Task { problem, variant, start, others, prior, solve };
    let (pm, lm) = variant.models();
    let scorer = Objective::new(problem, pm, lm, start);
    match variant.method() {
        Method::MEstimator(kind) => irls(&task, kind, &scorer, opts),
        Method::LeastMedian | Method::Msac => consensus(&task, &scorer, opts),
        Method::LeastSquares => unreachable!("least squares is not robust"),
    }
}

/// Two poses judged on one problem by MSAC's score (the truncated
/// quadratic at `threshold` times [`INLIER_SCALE`], each landmark by its
/// best observation): how the front end compares hypotheses verified on
/// different matches, over the union of them. Returns both scores; four
/// times their difference is the likelihood-ratio statistic that
/// [`super::verdict`]'s ambiguity test takes.
pub fn msac_scores(problem: &PoseProblem, variant: Variant, opts: &RobustOptions, a: &Pose, b: &Pose) -> (f64, f64) {
    let (pm, lm) = variant.models();
    let scorer = Objective::new(problem, pm, lm, a);
    let cut = opts.threshold * opts.scale.unwrap_or(INLIER_SCALE);
    let scoring = Scoring {
        msac: true,
        quantile: opts.quantile,
        trunc: TruncatedQuadratic { a: cut },
        groups: Groups::of(problem),
    };
    let (mut rows, mut u, mut buf) = (Vec::new(), Vec::new(), Vec::new());
    let mut score = |p: &Pose| {
        scorer.normalized_errors(p, &mut rows, &mut u);
        scoring.score(&u, &mut buf)
    };
    (score(a), score(b))
}

/// The loss's weight of each normalized error at `scale` (0 where infinite).
fn weights_of(loss: &dyn Loss, u: &[f64], scale: f64) -> Vec<f64> {
    u.iter().map(|e| if e.is_finite() { loss.weight(e / scale) } else { 0.0 }).collect()
}

/// The fits of one robust solve: the objective each fit sets the
/// observation weights of, the scorer that judges a pose (the variant's
/// objective at unit weights), the prior, and scratch for their rows and
/// normalized errors (`u`, the scorer's errors at the last pose scored).
struct Fitting<'a, 'p> {
    fit: Objective<'p>,
    scorer: &'a Objective<'p>,
    prior: Option<&'a Prior>,
    rows: Vec<Row>,
    u: Vec<f64>,
}

impl<'a, 'p> Fitting<'a, 'p> {
    fn new(task: &Task<'p>, scorer: &'a Objective<'p>) -> Self
    where
        'p: 'a,
    {
        let (pm, lm) = task.variant.models();
        Fitting {
            fit: Objective::new(task.problem, pm, lm, task.start),
            scorer,
            prior: task.prior,
            rows: Vec::new(),
            u: Vec::new(),
        }
    }

    /// The scorer's normalized errors at `pose`, into `self.u`.
    fn score_errors(&mut self, pose: &Pose) {
        self.scorer.normalized_errors(pose, &mut self.rows, &mut self.u);
    }

    /// Iteratively reweighted least squares (eqs. 3.8-3.9, the modified-
    /// weights method): weights from the loss at the current errors and
    /// `scale_of` them, one Gauss-Newton step, until the pose settles.
    /// Returns the pose, the steps taken, whether it settled and the last scale.
    fn reweight(
        &mut self,
        mut pose: Pose,
        solve: &SolveOptions,
        loss: &dyn Loss,
        scale_of: &dyn Fn(&[f64]) -> f64,
        max_iterations: usize,
    ) -> Result<(Pose, usize, bool, f64), PoseError> {
        let step = SolveOptions { max_iterations: 1, condition_check: false, ..solve.clone() };
        let scale_3d = self.fit.problem.landmark_points().map(|p| (p - pose.center()).norm()).fold(1e-12, f64::max);
        let mut scale = 1.0;
        for it in 0..max_iterations {
            self.score_errors(&pose);
            scale = scale_of(&self.u);
            self.fit.obs_weights = weights_of(loss, &self.u, scale);
            if self.fit.obs_weights.iter().filter(|w| **w > 0.0).count() < 3 {
                return Err(PoseError::Degenerate("fewer than 3 observations keep a weight".into()));
            }
            let sol = minimize(&self.fit, &pose, self.prior, Params::All, &step)?;
            let d = sol.pose.difference(&pose);
            pose = sol.pose;
            if Vec3::new(d[0], d[1], d[2]).norm() < 1e-9 && Vec3::new(d[3], d[4], d[5]).norm() < 1e-9 * scale_3d {
                return Ok((pose, it + 1, true, scale));
            }
        }
        Ok((pose, max_iterations, false, scale))
    }

    /// One subset's least-squares pose from the start (and the prior).
    fn subset(&mut self, subset: &[usize], start: &Pose, opts: &SolveOptions) -> Option<Pose> {
        self.fit.obs_weights.iter_mut().for_each(|w| *w = 0.0);
        for &i in subset {
            self.fit.obs_weights[i] = 1.0;
        }
        minimize(&self.fit, start, self.prior, Params::All, opts).ok().map(|s| s.pose)
    }

    /// Least-squares fit on the inliers (errors within `cut`) from `pose`,
    /// then the inliers again with the new pose, until they settle (at most
    /// `rounds`); `self.u` holds the errors at the pose returned.
    fn refit(&mut self, pose: Pose, opts: &SolveOptions, cut: f64, rounds: usize) -> (Pose, Vec<bool>, usize) {
        let mut pose = pose;
        self.score_errors(&pose);
        let mut inl: Vec<bool> = self.u.iter().map(|e| *e <= cut).collect();
        let mut iters = 0;
        for _ in 0..rounds {
            if inl.iter().filter(|b| **b).count() < 3 {
                break;
            }
            for (w, b) in self.fit.obs_weights.iter_mut().zip(&inl) {
                *w = if *b { 1.0 } else { 0.0 };
            }
            let Ok(sol) = minimize(&self.fit, &pose, self.prior, Params::All, opts) else {
                break;
            };
            iters += sol.iterations;
            pose = sol.pose;
            self.score_errors(&pose);
            let next: Vec<bool> = self.u.iter().map(|e| *e <= cut).collect();
            if next == inl {
                break;
            }
            inl = next;
        }
        (pose, inl, iters)
    }

    /// The refit on the inliers, then (as PoseLib ends its RANSAC) a robust
    /// refinement over all the data, Tukey's biweight with a = 2 cut, so
    /// that an inlier just past the cut, which in an impoverished set may
    /// carry the depth, still pulls; should the refinement fail, the
    /// refit's pose stands. `self.u` holds the errors at the pose returned.
    fn refit_soft(&mut self, pose: Pose, solve: &SolveOptions, cut: f64, max_irls: usize) -> (Pose, usize) {
        let (pose, _, iters) = self.refit(pose, solve, cut, 4);
        let soft = Tukey { a: 2.0 * cut };
        let pose = self.reweight(pose, solve, &soft, &|_: &[f64]| 1.0, max_irls).map(|r| r.0).unwrap_or(pose);
        self.score_errors(&pose);
        (pose, iters)
    }
}

/// Section 3.3.1, the modified-weights method: weights from the loss at the
/// current residuals (eq. 3.8), the scale re-estimated each iteration
/// (eq. 3.5), one Gauss-Newton step, until the pose settles.
fn irls(task: &Task, kind: LossKind, scorer: &Objective, opts: &RobustOptions) -> Result<PoseEstimate, PoseError> {
    let loss: Box<dyn Loss> = match kind {
        LossKind::Tukey => Box::new(Tukey { a: opts.tukey_a }),
        LossKind::Huber => Box::new(Huber { a: opts.huber_a }),
    };
    let mut fits = Fitting::new(task, scorer);
    let scale_of = |u: &[f64]| opts.scale.unwrap_or_else(|| median_scale(u).max(INLIER_SCALE));
    let variant = task.variant;
    let (pose, iterations, converged, scale) = fits
        .reweight(*task.start, task.solve, loss.as_ref(), &scale_of, opts.max_irls)
        .map_err(|e| PoseError::Degenerate(format!("{variant}: {e}")))?;
    fits.score_errors(&pose);
    // An observation beyond Tukey's a (in scale units) is an outlier; Tukey
    // gives it weight 0, Huber a small weight, and both flag it.
    let cut = opts.tukey_a * scale;
    let weights = weights_of(loss.as_ref(), &fits.u, scale);
    let mut est = finish(task, pose, iterations, converged, &weights, None)?;
    for (o, e) in est.observations.iter_mut().zip(&fits.u) {
        o.inlier = e.is_finite() && *e <= cut;
        o.high_leverage &= o.inlier;
    }
    est.inlier_cut = Some(cut);
    est.rival = inliers_alone(&mut fits.fit, &est, task.prior, task.solve);
    super::confusion::apply(&mut est, &mut fits.fit, task.prior, cut, opts.confirm_matches);
    // (without an outlier the inliers alone are every observation, and the
    // offset is the loss's reweighting of noise, not a pull)
    if let Some(alone) = est.rival.as_ref().map(|r| r.pose).filter(|_| est.observations.iter().any(|o| !o.inlier)) {
        with_pull(&mut est, &alone);
    }
    Ok(est)
}

/// An M-estimator's covariance with its outliers' pull in it: `C + b b^T`,
/// where `b` is the estimate's offset from its inliers' own fit
/// ([`inliers_alone`]), the mean square error about the truth when the
/// inliers are right (the outliers' share of the estimate is a bias, not
/// noise: Baarda's external reliability reads it so). The pull test
/// ([`RivalKind::InliersAlone`]) calls a pull beyond the 99 % point of 6
/// dof suspect; under it, a dozen mismatches pulling one way could leave
/// Huber's estimate `ok` and outside its covariance, which now holds it
/// (the figures: docs/methods.md, "The outliers' pull"). Without outliers
/// `b` is the loss' reweighting of noise, and the caller leaves the
/// covariance as it is.
fn with_pull(est: &mut PoseEstimate, alone: &Pose) {
    let b = est.pose.difference(alone);
    let covariance = est.covariance + b * b.transpose();
    // (the inverse of a covariance is checked as an information's is)
    if let Ok(information) = super::solver::checked_covariance(&covariance) {
        est.information = information;
        est.covariance = covariance;
    }
}

/// An M-estimator's pose refitted on its inliers alone (least squares from
/// the estimate): Huber's loss leaves every outlier a weight `a / |u|`, and
/// many of them, mismatched the same way, pull the pose off the truth by
/// more than its covariance allows while every test of the inliers passes.
/// The verdict reads the refit's distance ([`RivalKind::InliersAlone`]).
fn inliers_alone(
    fit: &mut Objective,
    est: &PoseEstimate,
    prior: Option<&Prior>,
    solve: &SolveOptions,
) -> Option<Rival> {
    for (w, o) in fit.obs_weights.iter_mut().zip(&est.observations) {
        *w = if o.inlier { 1.0 } else { 0.0 };
    }
    if est.observations.iter().filter(|o| o.inlier).count() < 4 {
        return None;
    }
    let sol = minimize(fit, &est.pose, prior, Params::All, solve).ok()?;
    Some(rival(RivalKind::InliersAlone, 0.0, est, &sol.pose))
}

/// The degeneracies a subset is rejected for before it is solved: lines
/// all (nearly) parallel, or (three lines) directions nearly coplanar (the
/// determinant test of section 3.4); points nearly collinear.
pub(super) fn degenerate_subset(problem: &PoseProblem, subset: &[usize]) -> bool {
    let np = problem.points.len();
    let (pts, lines): (Vec<usize>, Vec<usize>) = subset.iter().partition(|&&i| i < np);
    if !pts.is_empty() && lines.is_empty() {
        let c: Vec<Vec3> = pts.iter().map(|&i| problem.points[i].xyz).collect();
        let mean = c.iter().sum::<Vec3>() / c.len() as f64;
        let mut s = Mat3::zeros();
        for p in &c {
            let d = p - mean;
            s += d * d.transpose();
        }
        let ev = s.symmetric_eigenvalues();
        let mut v = [ev[0], ev[1], ev[2]];
        v.sort_by(f64::total_cmp);
        // collinear: the second principal spread vanishes
        return v[1] <= 1e-6 * v[2];
    }
    if pts.is_empty() {
        let d: Vec<Vec3> = lines
            .iter()
            .map(|&i| {
                let l = &problem.lines[i - np];
                (l.b - l.a).normalize()
            })
            .collect();
        if d.iter().all(|x| x.cross(&d[0]).norm() < 0.02) {
            return true;
        }
        if d.len() == 3 {
            let m = Mat3::from_rows(&[d[0].transpose(), d[1].transpose(), d[2].transpose()]);
            return m.determinant().abs() < 0.05;
        }
    }
    false
}

/// How a consensus scores its hypotheses: LMedS by the `quantile` of the
/// squared errors, MSAC by the truncated quadratic at the fixed cut; with
/// `groups`, each landmark by its best candidate (its least error).
struct Scoring {
    msac: bool,
    quantile: f64,
    trunc: TruncatedQuadratic,
    groups: Option<Groups>,
}

/// Observations that share an id, as alternatives for one landmark.
#[derive(Clone)]
struct Groups {
    /// Each observation's group.
    of: Vec<usize>,
    n: usize,
}

impl Groups {
    /// The problem's groups, or `None` when every id is observed once (the
    /// grouped score is then the plain one).
    fn of(problem: &PoseProblem) -> Option<Groups> {
        let ids = problem.points.iter().map(|p| p.id.as_str()).chain(problem.lines.iter().map(|l| l.id.as_str()));
        let mut index = std::collections::HashMap::new();
        let of: Vec<usize> = ids
            .map(|id| {
                let n = index.len();
                *index.entry(id).or_insert(n)
            })
            .collect();
        (index.len() < of.len()).then_some(Groups { n: index.len(), of })
    }

    /// Each group's least value of `u`.
    fn least(&self, u: &[f64], buf: &mut Vec<f64>) {
        buf.clear();
        buf.resize(self.n, f64::INFINITY);
        for (e, &g) in u.iter().zip(&self.of) {
            buf[g] = buf[g].min(*e);
        }
    }

    /// Whether `subset` takes two candidates of one landmark.
    fn repeats(&self, subset: &[usize]) -> bool {
        subset.iter().enumerate().any(|(i, a)| subset[..i].iter().any(|b| self.of[*a] == self.of[*b]))
    }
}

impl Scoring {
    fn score(&self, u: &[f64], buf: &mut Vec<f64>) -> f64 {
        let mut least = Vec::new();
        let u = match &self.groups {
            Some(g) => {
                g.least(u, &mut least);
                &least[..]
            }
            None => u,
        };
        if self.msac {
            u.iter().map(|e| self.trunc.rho(*e)).sum::<f64>()
        } else {
            quantile(u, self.quantile, buf)
        }
    }

    /// The fraction of observations within the cut: MSAC's inlier ratio
    /// for eq. 3.15, the chance that one draw is an inlier (grouped or not:
    /// a subset draws observations, not landmarks).
    fn inlier_ratio(&self, u: &[f64]) -> f64 {
        u.iter().filter(|e| **e <= self.trunc.a).count() as f64 / u.len().max(1) as f64
    }

    /// Whether a subset cannot be drawn: degenerate (section 3.4), or two
    /// candidates of one landmark.
    fn rejects(&self, problem: &PoseProblem, subset: &[usize]) -> bool {
        degenerate_subset(problem, subset) || self.groups.as_ref().is_some_and(|g| g.repeats(subset))
    }
}

/// LMedS's fixed number of subsets, each judged alone: the same subsets
/// (drawn in order from the one generator), solved in parallel, and the
/// first least score kept, as the sequential loop would keep it; the same
/// answer with one thread or many.
fn lmeds_in_parallel(
    task: &Task,
    scorer: &Objective,
    subsets: &[Vec<usize>],
    sub_opts: &SolveOptions,
    scoring: &Scoring,
    best: &mut Option<(f64, Pose)>,
    seconds: &mut RunnersUp,
) {
    use rayon::prelude::*;
    // a few chunks a thread: each subset is microseconds of work
    let chunk = subsets.len().div_ceil(4 * rayon::current_num_threads()).max(1);
    // (a subset's score, pose and errors, for the runners-up)
    type Scored = (f64, Pose, Vec<f64>);
    let scored: Vec<Vec<Option<Scored>>> = subsets
        .par_chunks(chunk)
        .map(|part| {
            let mut fits = Fitting::new(task, scorer);
            let mut buf = Vec::new();
            part.iter()
                .map(|subset| {
                    if scoring.rejects(task.problem, subset) {
                        return None;
                    }
                    let pose = fits.subset(subset, task.start, sub_opts)?;
                    fits.score_errors(&pose);
                    Some((scoring.score(&fits.u, &mut buf), pose, fits.u.clone()))
                })
                .collect()
        })
        .collect();
    for (score, pose, u) in scored.into_iter().flatten().flatten() {
        seconds.offer(score, &pose, &u);
        if best.as_ref().is_none_or(|(b, _)| score < *b) {
            *best = Some((score, pose));
        }
    }
}

/// Least median of squares (section 3.4, steps 1-5) or MSAC with local
/// optimization: random subsets of m correspondences, each solved by the
/// variant's least squares from the start; the pose with the least
/// `quantile` of squared errors (LMedS) or the least truncated-quadratic cost
/// (MSAC) wins; outliers lie beyond `threshold` times the scale; the final
/// least-squares fit runs on the rest.
fn consensus(task: &Task, scorer: &Objective, opts: &RobustOptions) -> Result<PoseEstimate, PoseError> {
    let (problem, variant, start) = (task.problem, task.variant, task.start);
    let n = problem.n_obs();
    let m = opts.subset_size.min(n.saturating_sub(1)).max(3);
    if n < 4 {
        return Err(PoseError::TooFewCorrespondences { n });
    }
    let msac = variant.method() == Method::Msac;
    let mut fits = Fitting::new(task, scorer);
    let sub_opts = subset_options(task.solve);
    let mut rng = StdRng::seed_from_u64(opts.seed);
    let mut buf = Vec::new();
    let mut idx: Vec<usize> = (0..n).collect();
    let fixed_cut = opts.threshold * opts.scale.unwrap_or(INLIER_SCALE);
    let groups = if opts.one_per_landmark { Groups::of(problem) } else { None };
    let scoring = Scoring { msac, quantile: opts.quantile, trunc: TruncatedQuadratic { a: fixed_cut }, groups };
    let mut k = match (msac, opts.outlier_fraction) {
        (false, Some(eps)) => opts.subsets_needed(eps, m).min(opts.subsets.max(1) * 10),
        _ => opts.subsets,
    };
    let mut seconds = RunnersUp::new(fixed_cut);
    let mut best = first_hypotheses(task, &mut fits, &scoring, &mut seconds);
    if msac && best.is_some() {
        k = k.min(opts.subsets_needed(1.0 - scoring.inlier_ratio(&fits.u), m).max(1));
    }
    let mut drawn = 0;
    let draw = |rng: &mut StdRng, idx: &mut Vec<usize>| {
        for i in 0..m {
            let j = rng.gen_range(i..n);
            idx.swap(i, j);
        }
    };
    if !msac && k >= 16 && rayon::current_num_threads() > 1 {
        let subsets: Vec<Vec<usize>> = (0..k)
            .map(|_| {
                draw(&mut rng, &mut idx);
                idx[..m].to_vec()
            })
            .collect();
        drawn = k;
        lmeds_in_parallel(task, scorer, &subsets, &sub_opts, &scoring, &mut best, &mut seconds);
    }
    while drawn < k {
        drawn += 1;
        draw(&mut rng, &mut idx);
        let subset = &idx[..m];
        if scoring.rejects(problem, subset) {
            continue;
        }
        let Some(pose) = fits.subset(subset, start, &sub_opts) else {
            continue;
        };
        fits.score_errors(&pose);
        let score = scoring.score(&fits.u, &mut buf);
        seconds.offer(score, &pose, &fits.u);
        if best.as_ref().is_none_or(|(b, _)| score < *b) {
            let mut cand = (score, pose);
            if msac {
                // local optimization: least squares on the inliers, kept if it scores better
                let (p2, _, _) = fits.refit(pose, &sub_opts, fixed_cut, 2);
                let s2 = scoring.score(&fits.u, &mut buf);
                seconds.offer(s2, &p2, &fits.u);
                if s2 < score {
                    cand = (s2, p2);
                }
                k = k.min(opts.subsets_needed(1.0 - scoring.inlier_ratio(&fits.u), m).max(drawn));
            }
            best = Some(cand);
        }
    }
    let Some((best_score, best_pose)) = best else {
        return Err(PoseError::Degenerate(format!("{variant}: no subset gave a pose")));
    };
    // Step 3: the scale from the best median (eq. 3.5), unless fixed; MSAC's threshold is fixed.
    let cut = if msac {
        fixed_cut
    } else {
        let s = opts.scale.unwrap_or_else(|| (best_score.sqrt() / 0.6745).max(INLIER_SCALE));
        opts.threshold * s
    };
    // Step 5: the refit and the soft refinement over all the data; then the
    // outliers are those beyond the cut at the final pose.
    let (pose, iters) = fits.refit_soft(best_pose, task.solve, cut, opts.max_irls);
    let weights = soft_weights(&Tukey { a: 2.0 * cut }, &fits.u, cut);
    let est = finish(task, pose, iters.max(1), true, &weights, None)?;
    challenge(task, scorer, est, cut, scoring.groups, opts, &seconds.poses())
}

/// A subset's pose only has to rank: three plain Gauss-Newton steps from
/// the start (quadratic convergence takes 10 degrees to about 1e-4), the
/// score judges them; the refit on the inliers polishes the winner.
fn subset_options(solve: &SolveOptions) -> SolveOptions {
    SolveOptions {
        max_iterations: 3,
        step_tolerance: 1e-6,
        condition_check: false,
        unchecked_steps: true,
        ..solve.clone()
    }
}

/// The consensus' first hypotheses: the task's other poses (a minimal
/// solver's runners-up) offered to the runners-up, then the start (a
/// prediction, or a minimal solver's consensus when there was no
/// estimate), which a subset must beat: its score, when it has one;
/// `fits.u` ends at the start.
fn first_hypotheses(
    task: &Task,
    fits: &mut Fitting,
    scoring: &Scoring,
    seconds: &mut RunnersUp,
) -> Option<(f64, Pose)> {
    let mut buf = Vec::new();
    for other in task.others {
        fits.score_errors(other);
        seconds.offer(scoring.score(&fits.u, &mut buf), other, &fits.u);
    }
    fits.score_errors(task.start);
    let score = scoring.score(&fits.u, &mut buf);
    seconds.offer(score, task.start, &fits.u);
    score.is_finite().then_some((score, *task.start))
}

/// A consensus' final weights: the soft refinement's within the cut, 0 beyond.
fn soft_weights(soft: &Tukey, u: &[f64], cut: f64) -> Vec<f64> {
    u.iter().map(|e| if *e <= cut { soft.weight(*e) } else { 0.0 }).collect()
}

/// How many distinct consensuses a search keeps for [`challenge`] ([`RunnersUp`]).
const RUNNERS_UP: usize = 4;

/// The best-scoring hypotheses of a consensus search that are distinct
/// consensuses: their inlier sets (within the search's cut) differ by
/// [`MIN_JOINERS`] or more either way; a hypothesis of one kept consensus
/// replaces it when it scores better. RANSAC keeps its best hypothesis
/// alone; on repeated structure (a row of lamp posts, every post's id
/// given to the next) a wrong consensus can score as well as the true one,
/// and the first drawn wins. Kept, the others are refitted and judged as
/// rivals ([`challenge`]), so that such a tie is reported, not decided by
/// the order of the draws.
pub(super) struct RunnersUp {
    cut: f64,
    kept: Vec<(f64, Pose, Vec<bool>)>,
}

impl RunnersUp {
    pub(super) fn new(cut: f64) -> Self {
        RunnersUp { cut, kept: Vec::new() }
    }

    /// Offers a hypothesis of `score` (lower is better) whose normalized errors are `u`.
    pub(super) fn offer(&mut self, score: f64, pose: &Pose, u: &[f64]) {
        if !score.is_finite() {
            return;
        }
        let cut = self.cut;
        let same = |m: &[bool]| {
            let (mut joins, mut leaves) = (0, 0);
            for (e, k) in u.iter().zip(m) {
                match (*e <= cut, *k) {
                    (true, false) => joins += 1,
                    (false, true) => leaves += 1,
                    _ => {}
                }
            }
            joins < MIN_JOINERS && leaves < MIN_JOINERS
        };
        let slot = match self.kept.iter().position(|(_, _, m)| same(m)) {
            Some(i) if score < self.kept[i].0 => i,
            Some(_) => return,
            None if self.kept.len() < RUNNERS_UP => {
                self.kept.push((f64::INFINITY, *pose, Vec::new()));
                self.kept.len() - 1
            }
            None => {
                let worst =
                    (0..self.kept.len()).max_by(|&a, &b| self.kept[a].0.total_cmp(&self.kept[b].0)).unwrap_or(0);
                if score >= self.kept[worst].0 {
                    return;
                }
                worst
            }
        };
        self.kept[slot] = (score, *pose, u.iter().map(|e| *e <= cut).collect());
    }

    pub(super) fn poses(&self) -> Vec<Pose> {
        self.kept.iter().map(|(_, p, _)| *p).collect()
    }
}

/// How many of the most influential inliers [`challenge`] leaves out, one at a time.
const CHALLENGERS: usize = 3;

/// The observations a rival must take in that the estimate rejects: one
/// is what a true inlier just past the cut gives when a lone observation
/// that pins a direction is left out and the pose slides along it; two
/// make a second consensus.
const MIN_JOINERS: usize = 2;

/// The consensus challenged: each of its [`CHALLENGERS`] inliers of
/// highest leverage left out in turn, the rest refitted from the pose
/// (least squares, then the consensus' refit and soft refinement over all
/// the data, so that observations may join or leave). A mismatch that lands
/// near a feature of its own (a line parallel to its true one) can carry a
/// pose that its own residuals, leverage and support all pass, a basin
/// away from the truth; without it the others fall back into the true
/// basin. The best-scoring pose of all wins (a better consensus found this
/// way replaces the estimate), and the best-scoring one of those outside
/// the winner's 99.9 % region (6 dof) is kept as its [`Rival`]: the
/// verdict calls the pose ambiguous when the rival's score is close.
/// RANSAC as PoseLib and COLMAP run it keeps the best score alone; this is
/// the regression diagnostics of deleting an influential observation
/// (Belsley, Kuh and Welsch), in the consensus' own score.
fn challenge(
    task: &Task,
    scorer: &Objective,
    est: PoseEstimate,
    cut: f64,
    groups: Option<Groups>,
    opts: &RobustOptions,
    runners_up: &[Pose],
) -> Result<PoseEstimate, PoseError> {
    let mut fits = Fitting::new(task, scorer);
    // every candidate judged by MSAC's score at the consensus' cut, whatever the method
    let scoring = Scoring { msac: true, quantile: 0.5, trunc: TruncatedQuadratic { a: cut }, groups };
    let soft = Tukey { a: 2.0 * cut };
    let (mut rows, mut u, mut buf) = (Vec::new(), Vec::new(), Vec::new());
    let mut score = |p: &Pose, rows: &mut Vec<Row>, u: &mut Vec<f64>| {
        scorer.normalized_errors(p, rows, u);
        scoring.score(u, &mut buf)
    };
    let mut candidates = vec![(score(&est.pose, &mut rows, &mut u), est.pose)];
    let mut pinned = Vec::new();
    let mut influential: Vec<usize> = (0..est.observations.len()).filter(|&i| est.observations[i].inlier).collect();
    influential.sort_by(|&a, &b| est.observations[b].hat.total_cmp(&est.observations[a].hat));
    for &left_out in influential.iter().take(CHALLENGERS) {
        for (i, w) in fits.fit.obs_weights.iter_mut().enumerate() {
            *w = if i != left_out && est.observations[i].inlier { 1.0 } else { 0.0 };
        }
        if fits.fit.obs_weights.iter().filter(|w| **w > 0.0).count() < 4 {
            continue;
        }
        let Ok(sol) = minimize(&fits.fit, &est.pose, task.prior, Params::All, task.solve) else { continue };
        // still inside the estimate's region without it: the same consensus
        // (the refit would return there), neither a rival nor a better one;
        // most frames stop here, at one least-squares solve per challenger
        let d = est.pose.difference(&sol.pose);
        let shift2 = d.dot(&(est.information * d));
        if shift2 <= super::verdict::chi_square_999(6) {
            continue;
        }
        // it carries the pose: do the others refute it?
        pinned.extend(deleted_residual(scorer, left_out, &sol, est.observations[left_out].hat, shift2));
        let (pose, _) = fits.refit_soft(sol.pose, task.solve, cut, opts.max_irls);
        let s = score(&pose, &mut rows, &mut u);
        if s.is_finite() {
            candidates.push((s, pose));
        }
    }
    // a plane's other pose, when the inliers are points on one plane
    let mut flip = None;
    if let Some(start) = planar_flip(task.problem, &est) {
        for (w, o) in fits.fit.obs_weights.iter_mut().zip(&est.observations) {
            *w = if o.inlier { 1.0 } else { 0.0 };
        }
        if let Ok(sol) = minimize(&fits.fit, &start, task.prior, Params::All, task.solve) {
            let (pose, _) = fits.refit_soft(sol.pose, task.solve, cut, opts.max_irls);
            let s = score(&pose, &mut rows, &mut u);
            if s.is_finite() {
                flip = Some(candidates.len());
                candidates.push((s, pose));
            }
        }
    }
    // the search's other consensuses, refitted all (a subset's pose only ranks)
    let members = |u: &[f64]| -> Vec<bool> { u.iter().map(|e| *e <= cut).collect() };
    score(&est.pose, &mut rows, &mut u);
    let first = members(&u);
    for p in runners_up.iter().filter(|_| opts.runners_up) {
        score(p, &mut rows, &mut u);
        let joins = members(&u).iter().zip(&first).filter(|(t, o)| **t && !**o).count();
        if joins < MIN_JOINERS {
            continue;
        }
        let (pose, _) = fits.refit_soft(*p, task.solve, cut, opts.max_irls);
        let s = score(&pose, &mut rows, &mut u);
        if s.is_finite() {
            candidates.push((s, pose));
        }
    }
    let best = (0..candidates.len()).min_by(|&a, &b| candidates[a].0.total_cmp(&candidates[b].0)).unwrap_or(0);
    let mut est = est;
    // a strictly better consensus replaces the estimate (and the estimate
    // becomes a rival like any other)
    if best != 0 && candidates[best].0 < candidates[0].0 * (1.0 - 1e-9) {
        let pose = candidates[best].1;
        score(&pose, &mut rows, &mut u);
        let weights = soft_weights(&soft, &u, cut);
        if let Ok(better) = finish(task, pose, est.iterations + 1, true, &weights, None) {
            est = better;
        }
    }
    est.inlier_cut = Some(cut);
    // (a better consensus found is another estimate: its inliers were not the ones tested)
    est.pinned = if best == 0 { pinned } else { Vec::new() };
    // rivals of the pose kept (the better one, or the estimate should the
    // better one's finish have failed)
    let poses: Vec<Pose> = candidates.iter().map(|c| c.1).collect();
    est.rival =
        consensus_rival(task.problem, scorer, &scoring, &est, &poses, |i| flip.is_some_and(|f| i == f || i == 0));
    super::confusion::apply(&mut est, &mut fits.fit, task.prior, cut, opts.confirm_matches);
    Ok(est)
}

/// The best-scoring of `candidates` (the estimate's among them) outside the
/// estimate's 99.9 % region that is another consensus: support of its own
/// that the estimate rejects ([`MIN_JOINERS`]), not merely the estimate's
/// with one observation fewer (which is the same consensus, pinned by
/// that observation); a plane's other pose (`same_support`: the flip's
/// refit, or the consensus it replaced) needs none, being the same support
/// seen from elsewhere. The two are compared on the matches both confirm:
/// an inlier of either that another model feature explains as well
/// ([`super::confusion::confusable_at`]: a lamp post's id on its
/// neighbour's image) is evidence for neither, and its errors are left out
/// of both scores.
fn consensus_rival(
    problem: &PoseProblem,
    scorer: &Objective,
    scoring: &Scoring,
    est: &PoseEstimate,
    candidates: &[Pose],
    same_support: impl Fn(usize) -> bool,
) -> Option<Rival> {
    let cut = scoring.trunc.a;
    let (mut rows, mut u, mut buf) = (Vec::new(), Vec::new(), Vec::new());
    let members = |u: &[f64]| -> Vec<bool> { u.iter().map(|e| *e <= cut).collect() };
    let unconfirmed = |pose: &Pose, inliers: &[bool]| -> Vec<usize> {
        let pairs = super::confusion::confusable_at(problem, pose, &|i| inliers[i], cut);
        pairs.into_iter().map(|(i, _)| i).collect()
    };
    scorer.normalized_errors(&est.pose, &mut rows, &mut u);
    let (ours, ours_u) = (members(&u), u.clone());
    let ours_unconfirmed = unconfirmed(&est.pose, &ours);
    candidates
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            scorer.normalized_errors(p, &mut rows, &mut u);
            let theirs = members(&u);
            let joins = theirs.iter().zip(&ours).filter(|(t, o)| **t && !**o).count();
            let mut ours_u = ours_u.clone();
            for j in ours_unconfirmed.iter().chain(&unconfirmed(p, &theirs)) {
                (ours_u[*j], u[*j]) = (0.0, 0.0);
            }
            let gap = scoring.score(&u, &mut buf) - scoring.score(&ours_u, &mut buf);
            let rival = rival(RivalKind::Consensus, gap.max(0.0), est, p);
            let other = joins >= MIN_JOINERS || same_support(i);
            (rival.distance2 > super::verdict::chi_square_999(6) && other).then_some(rival)
        })
        .min_by(|a, b| a.score_gap.total_cmp(&b.score_gap))
}

/// Observation `i` tested against the others' least-squares pose `sol`
/// (fitted without it): its rows' residual there, in its noise plus
/// `sol`'s covariance carried into them ([`super::verdict::Pinned`]).
/// `None` where it cannot be evaluated.
fn deleted_residual(
    scorer: &Objective,
    i: usize,
    sol: &Solution,
    hat: f64,
    shift2: f64,
) -> Option<super::verdict::Pinned> {
    let cov = sol.information.try_inverse()?;
    let mut rows = Vec::new();
    scorer.observation_rows(i, &sol.pose, &mut rows).ok()?;
    let m = rows.len();
    if m == 0 {
        return None;
    }
    let r = nalgebra::DVector::from_iterator(m, rows.iter().map(|x| x.r * x.w.sqrt()));
    let j = nalgebra::DMatrix::from_fn(m, 6, |a, b| rows[a].j[b] * rows[a].w.sqrt());
    let s = nalgebra::DMatrix::identity(m, m) + &j * cov * j.transpose();
    let stat = r.dot(&(s.try_inverse()? * &r));
    stat.is_finite().then_some(super::verdict::Pinned { obs: i, hat, stat, rows: m, shift2 })
}

/// The start of a plane's other pose: when the estimate's inliers (points
/// and lines' end points) lie on one plane ([`super::verdict::thin_plane`]), the plane's normal as
/// the camera sees it reflected about the line of sight to the inliers'
/// centroid, the centroid held where it is seen. A plane seen from afar,
/// or small in view, looks alike from two poses, tilted toward the camera
/// and away (the two solutions of IPPE, Collins and Bartoli 2014;
/// Schweighofer and Pinz 2006 reach the second from such a start); its
/// refit is [`challenge`]'s rival, which the verdict calls ambiguous when
/// the data cannot tell the two apart (docs/methods.md, Verdicts,
/// Ambiguity, has what it changed).
fn planar_flip(problem: &PoseProblem, est: &PoseEstimate) -> Option<Pose> {
    let np = problem.points.len();
    let mut pts = Vec::new();
    for (i, _) in est.observations.iter().enumerate().filter(|(_, o)| o.inlier) {
        match problem.points.get(i) {
            Some(p) => pts.push(p.xyz),
            None => {
                let l = problem.lines.get(i - np)?;
                pts.extend([l.a, l.b]);
            }
        }
    }
    if pts.len() < 4 {
        return None;
    }
    let (mean, normal, _, _) = super::verdict::thin_plane(&pts)?;
    let normal = est.pose.rotation * normal;
    let seen = est.pose.transform(&mean);
    let v = seen.normalize();
    let mirrored = 2.0 * v.dot(&normal) * v - normal;
    let turn = nalgebra::UnitQuaternion::rotation_between(&normal, &mirrored)?;
    let rotation = turn * est.pose.rotation;
    let pose = Pose::new(rotation, seen - rotation * mean);
    pose.translation.iter().all(|x| x.is_finite()).then_some(pose)
}

/// `pose` as a rival of `est`: its distance in `est`'s information.
fn rival(kind: RivalKind, score_gap: f64, est: &PoseEstimate, pose: &Pose) -> Rival {
    let d = est.pose.difference(pose);
    Rival {
        kind,
        score_gap,
        distance2: d.dot(&(est.information * d)),
        rot_deg: Vec3::new(d[0], d[1], d[2]).norm().to_degrees(),
        center: Vec3::new(d[3], d[4], d[5]).norm(),
        pose: *pose,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MSAC's score is the truncated quadratic of the normalized errors (a
    /// point's is its two rows' rms, d / (sigma sqrt 2)): three points seen
    /// exactly and one 10 px off (sigma 1, 7.07) at the cut of 2.5 score
    /// 0.5 * 2.5^2 = 3.125 (the mismatch capped at the cut); 4 px off (2.83),
    /// inside a cut of 5, 0.5 * 8 = 4; a pose that moves every point scores
    /// more than the true one.
    #[test]
    fn the_consensus_score_is_the_truncated_quadratic() {
        use super::super::PointCorrespondence;
        use crate::geometry::{Intrinsics, Vec2};
        let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
        let truth = Pose::identity();
        let mut p = PoseProblem::new(k);
        let xyz = [
            Vec3::new(-1.0, -1.0, 5.0),
            Vec3::new(1.0, -0.5, 6.0),
            Vec3::new(0.5, 1.0, 4.0),
            Vec3::new(-0.5, 0.8, 5.5),
        ];
        for (i, x) in xyz.iter().enumerate() {
            let uv = k.project(x).unwrap() + if i == 3 { Vec2::new(10.0, 0.0) } else { Vec2::zeros() };
            p.points.push(PointCorrespondence {
                id: format!("p{i}"),
                xyz: *x,
                uv,
                sigma: 1.0,
                cov: None,
                model_cov: None,
            });
        }
        let v = Variant::MsacImg;
        let s = consensus_score(&p, v, &truth, 2.5);
        assert!((s - 3.125).abs() < 1e-9, "{s}");
        p.points[3].uv = k.project(&xyz[3]).unwrap() + Vec2::new(0.0, 4.0);
        let s = consensus_score(&p, v, &truth, 5.0);
        assert!((s - 4.0).abs() < 1e-9, "{s}");
        let off = truth.perturbed(&crate::geometry::Vec6::new(0.0, 0.0, 0.0, 0.05, 0.0, 0.0));
        assert!(consensus_score(&p, v, &off, 5.0) > s + 1.0);
    }

    /// A plane's other pose from the fewest points that make a plane: the
    /// four corners of a 1 x 1 square 10 units away, tilted 30 degrees from
    /// the line of sight, solved exactly (`r_and_t` from the truth, all four
    /// inliers). The flip turns the square's normal, as the camera sees it,
    /// to its mirror about the line of sight to the centroid: the tilt
    /// between the two poses is twice the normal's angle to that line (2 x
    /// 30 = 60 degrees, to 1e-6), and the centroid is seen where it was (to
    /// 1e-9). Three of the corners (no plane to flip) give none.
    #[test]
    fn four_points_on_a_plane_have_its_other_pose() {
        use super::super::dispatch::estimate_pose;
        use super::super::PointCorrespondence;
        use crate::geometry::Intrinsics;
        let k = Intrinsics::new(640.0, 480.0, 800.0, 800.0, 320.0, 240.0);
        let tilt = 30f64.to_radians();
        let eye = Vec3::new(10.0 * tilt.sin(), -10.0 * tilt.cos(), 0.0);
        let truth = Pose::look_at(&eye, &Vec3::zeros(), &Vec3::z());
        let corners = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)].map(|(x, z)| Vec3::new(x, 0.0, z));
        let mut p = PoseProblem::new(k);
        for (i, x) in corners.iter().enumerate() {
            let uv = k.project(&truth.transform(x)).unwrap();
            p.points.push(PointCorrespondence {
                id: format!("p{i}"),
                xyz: *x,
                uv,
                sigma: 1.0,
                cov: None,
                model_cov: None,
            });
        }
        let est = estimate_pose(&p, Variant::RAndT, &truth, None, &SolveOptions::default()).unwrap();
        assert!(est.observations.iter().all(|o| o.inlier));
        let flip = planar_flip(&p, &est).expect("four points on a plane have a flip");
        let normal_seen = |pose: &Pose| pose.rotation * Vec3::y();
        let v = truth.transform(&Vec3::zeros()).normalize();
        let before = normal_seen(&est.pose).dot(&v).abs().acos().to_degrees();
        let turned = normal_seen(&est.pose).angle(&normal_seen(&flip)).to_degrees();
        assert!((turned - 2.0 * before).abs() < 1e-6, "turned {turned} deg, normal at {before} deg to the sight line");
        assert!((before - 30.0).abs() < 1e-6, "{before}");
        assert!((flip.transform(&Vec3::zeros()) - est.pose.transform(&Vec3::zeros())).norm() < 1e-9);
        p.points.truncate(3);
        let est = estimate_pose(&p, Variant::RAndT, &truth, None, &SolveOptions::default()).unwrap();
        assert!(planar_flip(&p, &est).is_none(), "three points give no flip");
    }

    /// The subsets rejected before a solve (section 3.4): points nearly
    /// collinear, lines all nearly parallel, three line directions nearly
    /// coplanar; a subset of points and lines, or points in general
    /// position, is solved. Indices are points first, then lines.
    #[test]
    fn degenerate_subsets_are_the_ones_section_3_4_names() {
        use super::super::{LineCorrespondence, PointCorrespondence};
        use crate::geometry::{Intrinsics, Segment, Vec2};
        let mut p = PoseProblem::new(Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0));
        let point = |i: usize, xyz: Vec3| PointCorrespondence {
            id: format!("p{i}"),
            xyz,
            uv: Vec2::zeros(),
            sigma: 1.0,
            cov: None,
            model_cov: None,
        };
        // 0-2 on one line (1e-9 off it), 3 off it
        for (i, x) in [Vec3::new(0.0, 0.0, 5.0), Vec3::new(1.0, 1.0, 5.0), Vec3::new(2.0, 2.0 + 1e-9, 5.0)]
            .into_iter()
            .enumerate()
        {
            p.points.push(point(i, x));
        }
        p.points.push(point(3, Vec3::new(2.0, 0.0, 6.0)));
        let line = |i: usize, a: Vec3, d: Vec3| LineCorrespondence {
            id: format!("l{i}"),
            a,
            b: a + d,
            segment: Segment::new(Vec2::zeros(), Vec2::new(1.0, 0.0)),
            sigma: 1.0,
            model_cov: None,
            end_sigma: None,
        };
        // lines 4-5 parallel, 6 across them in their plane (coplanar
        // directions with 4-5), 7 out of it
        p.lines.push(line(0, Vec3::new(0.0, 0.0, 5.0), Vec3::new(1.0, 0.0, 0.0)));
        p.lines.push(line(1, Vec3::new(0.0, 1.0, 5.0), Vec3::new(1.0, 0.001, 0.0)));
        p.lines.push(line(2, Vec3::new(0.0, 2.0, 5.0), Vec3::new(0.0, 1.0, 0.01)));
        p.lines.push(line(3, Vec3::new(0.0, 3.0, 5.0), Vec3::new(0.0, 0.0, 1.0)));
        assert!(degenerate_subset(&p, &[0, 1, 2]), "collinear points");
        assert!(!degenerate_subset(&p, &[0, 1, 3]), "points in general position");
        assert!(degenerate_subset(&p, &[4, 5]), "parallel lines");
        assert!(degenerate_subset(&p, &[4, 5, 6]), "coplanar line directions");
        assert!(!degenerate_subset(&p, &[4, 6, 7]), "three independent directions");
        assert!(!degenerate_subset(&p, &[0, 4, 5]), "a point with lines");
        assert!(!degenerate_subset(&p, &[0, 1, 2, 4]), "collinear points with a line");
        // the collinearity test is relative to the spread: points 100 apart,
        // the middle one 1e-3 off their line (second spread about 7e-7,
        // under 1e-6 of the first, 5000) are collinear; 1 off, not
        let mut far = PoseProblem::new(p.camera);
        for (i, y) in [0.0, 1e-3, 0.0, 1.0].into_iter().enumerate() {
            let x = if i == 3 { 50.0 } else { 50.0 * i as f64 };
            far.points.push(point(i, Vec3::new(x, y, 5.0)));
        }
        assert!(degenerate_subset(&far, &[0, 1, 2]), "nearly collinear points far apart");
        assert!(!degenerate_subset(&far, &[0, 2, 3]), "a triangle far apart");
    }

    #[test]
    fn losses_follow_their_equations() {
        let t = Tukey { a: 4.0 };
        assert_eq!(t.weight(0.0), 1.0);
        assert_eq!(t.weight(4.5), 0.0);
        assert!((t.rho(10.0) - 16.0 / 6.0).abs() < 1e-12, "eq. 3.4: a^2/6 beyond a");
        // psi(u) = u (1 - u^2/a^2)^2 = u w(u) (eqs. 3.7, 3.8), and psi = d rho / du
        let h = 1e-6;
        for x in [0.3, 1.7, 3.2] {
            let psi = (t.rho(x + h) - t.rho(x - h)) / (2.0 * h);
            assert!((psi - x * t.weight(x)).abs() < 1e-6);
        }
        let hu = Huber { a: 2.0 };
        assert_eq!(hu.weight(1.0), 1.0);
        assert!((hu.weight(4.0) - 0.5).abs() < 1e-15);
        assert!((hu.rho(4.0) - (8.0 - 2.0)).abs() < 1e-12, "eq. 3.3");
        // Huber too: psi = d rho / du = u w(u) on both sides of a (quadratic
        // within, linear beyond), so rho's two branches meet at a
        for x in [0.5, 1.5, 3.0, -2.5] {
            let psi = (hu.rho(x + h) - hu.rho(x - h)) / (2.0 * h);
            assert!((psi - x * hu.weight(x)).abs() < 1e-6, "Huber psi at {x}: {psi}");
        }
        assert!((hu.rho(1.0) - 0.5).abs() < 1e-15 && (hu.rho(2.0) - 2.0).abs() < 1e-15, "eq. 3.3 within a");
        assert_eq!(TruncatedQuadratic { a: 2.0 }.rho(5.0), 2.0);
        // MSAC's loss: psi = u w(u) too, 1 within a and 0 beyond (its rho flat there)
        let tq = TruncatedQuadratic { a: 2.0 };
        for x in [0.5, 1.5, -1.9, 2.5, -3.0] {
            let psi = (tq.rho(x + h) - tq.rho(x - h)) / (2.0 * h);
            assert!((psi - x * tq.weight(x)).abs() < 1e-6, "truncated quadratic psi at {x}: {psi}");
        }
        assert_eq!((tq.weight(2.0), tq.weight(2.0 + 1e-9)), (1.0, 0.0), "the cut belongs to the inliers");
    }

    /// The options' check refuses each bad value alone and passes the
    /// defaults and values at the edges of their ranges.
    #[test]
    fn robust_options_are_checked_one_by_one() {
        let d = RobustOptions::default();
        assert!(d.check().is_ok());
        let edges = [
            RobustOptions { scale: Some(1e-9), outlier_fraction: Some(0.0), subset_size: 3, subsets: 1, ..d.clone() },
            RobustOptions { confidence: 1e-9, quantile: 1.0 - 1e-9, outlier_fraction: Some(0.999), ..d.clone() },
        ];
        for o in &edges {
            assert!(o.check().is_ok(), "{o:?}");
        }
        let bad = [
            RobustOptions { tukey_a: 0.0, ..d.clone() },
            RobustOptions { tukey_a: f64::INFINITY, ..d.clone() },
            RobustOptions { huber_a: -1.0, ..d.clone() },
            RobustOptions { threshold: f64::NAN, ..d.clone() },
            RobustOptions { scale: Some(0.0), ..d.clone() },
            RobustOptions { subset_size: 2, ..d.clone() },
            RobustOptions { subsets: 0, ..d.clone() },
            RobustOptions { confidence: 1.0, ..d.clone() },
            RobustOptions { confidence: 0.0, ..d.clone() },
            RobustOptions { quantile: 0.0, ..d.clone() },
            RobustOptions { quantile: 1.0, ..d.clone() },
            RobustOptions { outlier_fraction: Some(1.0), ..d.clone() },
            RobustOptions { outlier_fraction: Some(-0.1), ..d.clone() },
        ];
        for o in &bad {
            assert!(o.check().is_err(), "{o:?} passed");
        }
    }

    /// The runners-up keep one hypothesis a consensus, its best: inlier
    /// sets (errors within the cut of 1) that differ by one observation
    /// each way are one consensus, by two (MIN_JOINERS) another; a full
    /// pool takes a better consensus in place of its worst and refuses a
    /// worse one; scores that are not finite are never kept.
    #[test]
    fn runners_up_keep_the_best_hypothesis_of_each_consensus() {
        let pose = |x: f64| Pose::from_center(nalgebra::UnitQuaternion::identity(), &Vec3::new(x, 0.0, 0.0));
        // a consensus: the observations whose error is 0 (the others 5)
        let u = |inl: &[usize]| -> Vec<f64> { (0..10).map(|i| if inl.contains(&i) { 0.0 } else { 5.0 }).collect() };
        let mut r = RunnersUp::new(1.0);
        r.offer(10.0, &pose(0.0), &u(&[0, 1, 2, 3]));
        r.offer(9.0, &pose(1.0), &u(&[0, 1, 2, 4]));
        r.offer(11.0, &pose(2.0), &u(&[0, 1, 2, 4, 5]));
        assert_eq!(r.poses(), vec![pose(1.0)], "one consensus, one each way apart: its best kept");
        r.offer(f64::NAN, &pose(3.0), &u(&[6, 7, 8, 9]));
        r.offer(f64::INFINITY, &pose(3.0), &u(&[6, 7, 8, 9]));
        assert_eq!(r.poses().len(), 1, "no score, no runner-up");
        r.offer(20.0, &pose(4.0), &u(&[0, 1, 2, 5, 6]));
        assert_eq!(r.poses(), vec![pose(1.0), pose(4.0)], "two joined and two left: another consensus");
        for (x, inl) in [(5.0, [6, 7, 8, 9]), (6.0, [3, 4, 8, 9])] {
            r.offer(15.0 + x, &pose(x), &u(&inl));
        }
        assert_eq!(r.poses().len(), RUNNERS_UP);
        r.offer(30.0, &pose(7.0), &u(&[0, 5, 7, 9]));
        assert!(!r.poses().contains(&pose(7.0)), "a full pool refuses a consensus worse than all it holds");
        r.offer(12.0, &pose(8.0), &u(&[2, 3, 7, 8, 9]));
        assert_eq!(r.poses(), vec![pose(1.0), pose(4.0), pose(5.0), pose(8.0)], "a better one takes the worst's place");
    }

    #[test]
    fn subsets_needed_follows_eq_3_15() {
        let o = RobustOptions::default();
        // the thesis' example: 99 %, 30 % outliers, m = 3 -> 11 subsets (37 is for 20 lines of all 1140)
        let k = o.subsets_needed(0.3, 3);
        let p = (1.0 - 0.7f64.powi(3)).powi(k as i32);
        assert!(p <= 0.01 && (1.0 - 0.7f64.powi(3)).powi(k as i32 - 1) > 0.01, "k = {k}");
    }

    /// The deleted residual's chi-square is `r' (Sigma + J C J')^-1 r` in
    /// the rows' own units: the observation's rows at the others' pose,
    /// their noise `Sigma = 1 / w` (2 px stated here: the whitening by
    /// `sqrt(w)` must be undone exactly, and `w` is not 1) and the others'
    /// covariance `C` carried in by the rows' Jacobian `J`. Stating 4 px
    /// instead (every row's noise and the pose's covariance 4x) quarters
    /// it. The others' pose is known well here, so the chi-square is about
    /// the point's own: its offset of (-2, 2) px over 2 px, squared, 2.
    #[test]
    fn the_deleted_residual_is_a_chi_square_in_pixels() {
        use super::super::PointCorrespondence;
        use crate::geometry::{exp_so3, Intrinsics, Mat6, Vec2};
        let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
        let pose = Pose::from_center(exp_so3(&Vec3::new(0.05, -0.1, 0.02)), &Vec3::new(0.3, -0.2, 0.1));
        let with_sigma = |sigma: f64| {
            let mut p = PoseProblem::new(k);
            for (i, xyz) in [Vec3::new(0.5, 0.2, 6.0), Vec3::new(-1.0, 0.4, 7.0)].into_iter().enumerate() {
                let uv = k.project(&pose.transform(&xyz)).unwrap() + Vec2::new(3.0 - 5.0 * i as f64, 2.0);
                p.points.push(PointCorrespondence { id: format!("p{i}"), xyz, uv, sigma, cov: None, model_cov: None });
            }
            p
        };
        // the others' information: any positive definite matrix will do
        let a = Mat6::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0 + if i == j { 4.0 } else { 0.0 });
        let info = a * a.transpose() * 1e6;
        let stat = |p: &PoseProblem, info: Mat6| {
            let (pm, lm) = Variant::Msac.models();
            let scorer = Objective::new(p, pm, lm, &pose);
            let sol = Solution { pose, information: info, cost: 0.0, iterations: 0, converged: true, covariance: None };
            let t = deleted_residual(&scorer, 1, &sol, 0.9, 30.0).expect("evaluated");
            assert_eq!((t.obs, t.rows, t.hat, t.shift2), (1, 2, 0.9, 30.0));
            let mut rows = Vec::new();
            scorer.observation_rows(1, &pose, &mut rows).unwrap();
            let r = nalgebra::DVector::from_iterator(2, rows.iter().map(|x| x.r));
            let j = nalgebra::DMatrix::from_fn(2, 6, |a, b| rows[a].j[b]);
            let noise =
                nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(2, rows.iter().map(|x| 1.0 / x.w)));
            let c = nalgebra::DMatrix::from_iterator(6, 6, info.try_inverse().unwrap().iter().copied());
            let direct = r.dot(&((noise + &j * c * j.transpose()).try_inverse().unwrap() * &r));
            assert!((t.stat - direct).abs() < 1e-9 * direct, "{} against {direct}", t.stat);
            t.stat
        };
        let (at2, at4) = (stat(&with_sigma(2.0), info), stat(&with_sigma(4.0), info / 4.0));
        assert!((at2 - 2.0).abs() < 0.1 && (at4 - at2 / 4.0).abs() < 1e-9 * at2, "{at2} {at4}");
    }
    /// Candidates of one landmark are alternatives: a band of them that
    /// agrees with a wrong pose outvotes the truth when each counts (the
    /// plain MSAC score), not when the landmark counts once by its best
    /// candidate (`one_per_landmark`, [`msac_scores`]). Six landmarks seen
    /// right and a seventh ("band") seen once right and eight times where
    /// a pose 0.3 units off puts it: plain, the wrong pose scores 7 cuts
    /// against the truth's 8; grouped, 6 against 0. A subset with two
    /// candidates of one landmark is not drawn.
    #[test]
    fn a_landmark_counts_once_by_its_best_candidate() {
        use super::super::PointCorrespondence;
        use crate::geometry::{exp_so3, Intrinsics, Vec2};
        let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
        let truth = Pose::from_center(exp_so3(&Vec3::new(0.02, -0.05, 0.01)), &Vec3::new(0.1, -0.2, 0.0));
        let wrong = Pose::from_center(truth.rotation, &(truth.center() + Vec3::new(0.3, 0.0, 0.0)));
        let mut p = PoseProblem::new(k);
        let mut add = |id: &str, xyz: Vec3, at: &Pose, du: f64| {
            let uv = k.project(&at.transform(&xyz)).unwrap() + Vec2::new(du, 0.0);
            p.points.push(PointCorrespondence { id: id.into(), xyz, uv, sigma: 1.0, cov: None, model_cov: None });
        };
        for i in 0..6 {
            let xyz = Vec3::new(-1.0 + 0.4 * i as f64, 0.3 * (i % 3) as f64 - 0.3, 5.0 + 0.5 * i as f64);
            add(&format!("p{i}"), xyz, &truth, 0.2);
        }
        let band = Vec3::new(0.2, 0.1, 6.0);
        add("band", band, &truth, 0.0);
        for j in 0..8 {
            add("band", band, &wrong, 0.1 * j as f64 - 0.4);
        }
        let opts = RobustOptions::default();
        let (pm, lm) = Variant::MsacMod.models();
        let scorer = Objective::new(&p, pm, lm, &truth);
        let cut = opts.threshold * INLIER_SCALE;
        let plain = Scoring { msac: true, quantile: 0.5, trunc: TruncatedQuadratic { a: cut }, groups: None };
        let (mut rows, mut u, mut buf) = (Vec::new(), Vec::new(), Vec::new());
        let mut plain_score = |pose: &Pose| {
            scorer.normalized_errors(pose, &mut rows, &mut u);
            plain.score(&u, &mut buf)
        };
        let full = cut * cut / 2.0;
        let (pt, pw) = (plain_score(&truth), plain_score(&wrong));
        assert!((pt - 8.0 * full).abs() < 0.5 * full && (pw - 7.0 * full).abs() < 0.5 * full, "plain {pt} {pw}");
        let (gt, gw) = msac_scores(&p, Variant::MsacMod, &opts, &truth, &wrong);
        assert!(gt < 0.1 * full && (gw - 6.0 * full).abs() < 0.5 * full, "grouped {gt} {gw}");
        let groups = Groups::of(&p).expect("repeated ids");
        assert_eq!(groups.n, 7);
        assert!(groups.repeats(&[0, 6, 7]) && !groups.repeats(&[0, 1, 6]));
    }
}
