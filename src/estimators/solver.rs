//! The one Gauss-Newton solver over the six pose parameters (eqs. 2.35-2.42),
//! with the Levenberg-Marquardt fallback of section 2.4.3 and the prior of
//! section 2.4.5 (eq. 2.44). Every estimator in the crate calls this.

use super::residuals::Objective;
pub use super::rows::accumulate;
use super::rows::Row;
use super::PoseError;
use crate::error::Invalid;
use crate::geometry::{Mat3, Mat6, Pose, Vec3, Vec6};

/// Solver settings. Defaults are the ones every estimator uses unless told otherwise.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveOptions {
    /// Cap on accepted Gauss-Newton steps. Default 30.
    pub max_iterations: usize,
    /// Stop when the rotation step (radians) and the center step relative
    /// to the landmarks' distance are both below this. Default 1e-9.
    pub step_tolerance: f64,
    /// Factor on the diagonal of A after a step that raised the error (section 2.4.3). Default 10.
    pub lm_factor: f64,
    /// Damped retries of one step before the solver stops. Default 10.
    pub max_lm_retries: usize,
    /// Refuse an ill-conditioned final information matrix. Default true;
    /// the robust estimators' subset fits skip it (a failed Cholesky still
    /// rejects a singular subset) and check the final fit instead.
    pub condition_check: bool,
    /// Take every Gauss-Newton step without evaluating the error after it
    /// (no Levenberg-Marquardt fallback). Default false; the consensus
    /// estimators' subset fits use it, since they score the pose anyway.
    /// The returned information and rows are then those before the last step.
    pub unchecked_steps: bool,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            max_iterations: 30,
            step_tolerance: 1e-9,
            lm_factor: 10.0,
            max_lm_retries: 10,
            condition_check: true,
            unchecked_steps: false,
        }
    }
}

impl SolveOptions {
    /// Rejects settings the solver cannot run with (COLMAP's `Check()`).
    pub fn check(&self) -> Result<(), Invalid> {
        if self.max_iterations == 0 {
            return Err(Invalid::new("max_iterations must be at least 1"));
        }
        if self.step_tolerance.is_nan()
            || self.step_tolerance <= 0.0
            || self.lm_factor.is_nan()
            || self.lm_factor <= 1.0
        {
            return Err(Invalid::new("step_tolerance must be positive and lm_factor above 1"));
        }
        Ok(())
    }
}

/// A prior pose (eq. 2.44): the mean and the inverse of its covariance
/// Lambda_Q over (small rotation in world axes, radians; camera center).
#[derive(Clone, Debug, PartialEq)]
pub struct Prior {
    pub mean: Pose,
    pub information: Mat6,
}

impl Prior {
    /// A diagonal prior: orientation sigmas about the world axes (degrees)
    /// and camera-center sigmas along them (model units).
    pub fn from_sigmas(mean: Pose, sigma_rot_deg: [f64; 3], sigma_center: [f64; 3]) -> Self {
        let mut info = Mat6::zeros();
        for i in 0..3 {
            info[(i, i)] = 1.0 / sigma_rot_deg[i].to_radians().powi(2);
            info[(i + 3, i + 3)] = 1.0 / sigma_center[i].powi(2);
        }
        Prior { mean, information: info }
    }

    /// The prior from its 6x6 covariance; `None` if that is not positive definite.
    pub fn from_covariance(mean: Pose, cov: &Mat6) -> Option<Self> {
        let info = cov.cholesky()?.inverse();
        Some(Prior { mean, information: info })
    }
}

/// Which parameters move.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Params {
    All,
    /// Rotation only, for the first stage of `r_then_t` (eq. 2.30).
    RotationOnly,
    /// Center only: with the rotation fixed E_1 is linear in it, so this is
    /// the linear least squares of `r_then_t`'s second stage (eq. 2.31).
    CenterOnly,
}

impl Params {
    fn range(self) -> std::ops::Range<usize> {
        match self {
            Params::All => 0..6,
            Params::RotationOnly => 0..3,
            Params::CenterOnly => 3..6,
        }
    }
}

/// What the solver returns.
#[derive(Clone, Debug)]
pub struct Solution {
    pub pose: Pose,
    /// `A + Lambda_Q^-1` at the final pose (eq. 2.44); its inverse is the covariance.
    pub information: Mat6,
    /// Weighted sum of squares, prior term included.
    pub cost: f64,
    pub iterations: usize,
    pub converged: bool,
    /// `information^-1`, when the solve checked the condition of all six
    /// parameters ([`checked_covariance`]).
    pub covariance: Option<Mat6>,
}

struct State {
    pose: Pose,
    a: Mat6,
    g: Vec6,
    cost: f64,
}

fn evaluate(obj: &Objective, prior: Option<&Prior>, pose: Pose, rows: &mut Vec<Row>) -> Option<State> {
    let (mut a, mut g, mut cost) = obj.normal_equations(&pose, rows).ok()?;
    if let Some(p) = prior {
        // eq. 2.44: (A + L^-1) dx = f - L^-1 (theta - Q), f = -g
        let d = pose.difference(&p.mean);
        a += p.information;
        g += p.information * d;
        cost += d.dot(&(p.information * d));
    }
    if !cost.is_finite() {
        return None;
    }
    Some(State { pose, a, g, cost })
}

/// Scale for the center step: the landmarks' distance from the camera.
fn scene_scale(obj: &Objective, pose: &Pose) -> f64 {
    let c = pose.center();
    let mut s = 0.0f64;
    for p in obj.problem.landmark_points() {
        s = s.max((p - c).norm());
    }
    s.max(1e-12)
}

/// Minimizes the objective from `start`.
pub fn minimize(
    obj: &Objective,
    start: &Pose,
    prior: Option<&Prior>,
    params: Params,
    opts: &SolveOptions,
) -> Result<Solution, PoseError> {
    let mut rows = Vec::with_capacity(2 * obj.problem.n_obs() + 2);
    let mut st = match evaluate(obj, prior, *start, &mut rows) {
        Some(s) => s,
        None => return Err(behind_error(obj, start)),
    };
    let n = params.range();
    let mut iterations = 0;
    let mut converged = false;
    if opts.unchecked_steps {
        let mut pose = st.pose;
        for it in 0..opts.max_iterations {
            let Some(step) = solve_step(&st.a, &st.g, n.clone(), 1.0) else {
                return Err(PoseError::SingularInformation { rcond: 0.0 });
            };
            pose = pose.perturbed(&step);
            iterations += 1;
            if it + 1 < opts.max_iterations {
                st = evaluate(obj, prior, pose, &mut rows).ok_or_else(|| behind_error(obj, &pose))?;
            }
        }
        if !pose.is_finite() {
            return Err(PoseError::NonFinite("pose estimate".into()));
        }
        return Ok(Solution { pose, information: st.a, cost: st.cost, iterations, converged: false, covariance: None });
    }
    let mut trial_rows = Vec::with_capacity(rows.capacity());
    // the landmarks' distance, for the relative center tolerance: once per solve
    let scale = scene_scale(obj, start);
    while iterations < opts.max_iterations {
        let mut damping = 1.0;
        let mut accepted = None;
        for _ in 0..=opts.max_lm_retries {
            let step = solve_step(&st.a, &st.g, n.clone(), damping);
            let Some(step) = step else {
                if damping == 1.0 {
                    // The undamped system has no solution: singular information.
                    return Err(PoseError::SingularInformation { rcond: rcond(&st.a, n.clone()) });
                }
                damping *= opts.lm_factor;
                continue;
            };
            let cand = st.pose.perturbed(&step);
            match evaluate(obj, prior, cand, &mut trial_rows) {
                Some(new) if new.cost <= st.cost * (1.0 + 1e-12) + 1e-300 => {
                    accepted = Some((new, step));
                    break;
                }
                _ => damping = if damping == 1.0 { opts.lm_factor } else { damping * opts.lm_factor },
            }
        }
        let Some((new, step)) = accepted else {
            // No step lowers the error: we are at the minimum to working precision.
            converged = true;
            break;
        };
        iterations += 1;
        let rot = Vec3::new(step[0], step[1], step[2]).norm();
        let ctr = Vec3::new(step[3], step[4], step[5]).norm() / scale;
        st = new;
        std::mem::swap(&mut rows, &mut trial_rows);
        if rot < opts.step_tolerance && ctr < opts.step_tolerance {
            converged = true;
            break;
        }
    }
    if !st.pose.is_finite() {
        return Err(PoseError::NonFinite("pose estimate".into()));
    }
    let mut covariance = None;
    if opts.condition_check {
        if n == Params::All.range() {
            covariance = Some(checked_covariance(&st.a)?);
        } else {
            check_condition(&st.a, n)?;
        }
    }
    Ok(Solution { pose: st.pose, information: st.a, cost: st.cost, iterations, converged, covariance })
}

/// The damped Gauss-Newton step on the parameters in `n` (the rest stay 0).
fn solve_step(a: &Mat6, g: &Vec6, n: std::ops::Range<usize>, damping: f64) -> Option<Vec6> {
    let mut m = *a;
    if damping != 1.0 {
        for i in 0..6 {
            m[(i, i)] *= damping;
        }
    }
    let mut step = Vec6::zeros();
    if n.len() == 6 {
        step = -(m.cholesky()?.solve(g));
    } else {
        let o = n.start;
        let m3: Mat3 = m.fixed_view::<3, 3>(o, o).into();
        let g3 = Vec3::new(g[o], g[o + 1], g[o + 2]);
        let s = -(m3.cholesky()?.solve(&g3));
        step.fixed_rows_mut::<3>(o).copy_from(&s);
    }
    step.iter().all(|v| v.is_finite()).then_some(step)
}

/// The least reciprocal condition ([`rcond`]) an information matrix may have.
pub const MIN_RCOND: f64 = 1e-12;

/// Refuses an information matrix whose [`rcond`] is at most [`MIN_RCOND`]
/// (or NaN). A cheap lower bound decides first: for the Jacobi-scaled `S`,
/// `lambda_max <= |S|_inf` and `1 / lambda_min <= |S^-1|_inf` (any induced
/// norm bounds the spectral radius), so `rcond >= 1 / (|S|_inf |S^-1|_inf)`,
/// LAPACK's condition estimate in exact form. The eigenvalues are computed
/// only when that bound does not clear the limit, so the decision is the one
/// the eigenvalues give.
pub fn check_condition(a: &Mat6, n: std::ops::Range<usize>) -> Result<(), PoseError> {
    let mut s = Mat6::identity();
    for i in n.clone() {
        for j in n.clone() {
            s[(i, j)] = a[(i, j)];
        }
    }
    let inv = s.cholesky().map(|c| c.inverse());
    condition_from_inverse(&s, inv.as_ref(), a, n)
}

/// The covariance `a^-1` of a checked information matrix: refused as
/// [`check_condition`] refuses it, with the bound taken from the inverse
/// itself (`S^-1 = D^1/2 a^-1 D^1/2`), so that one factorization serves both.
pub fn checked_covariance(a: &Mat6) -> Result<Mat6, PoseError> {
    let cov = a.cholesky().map(|c| c.inverse());
    condition_from_inverse(a, cov.as_ref(), a, 0..6)?;
    match cov {
        Some(cov) if cov.iter().all(|v| v.is_finite()) => Ok(cov),
        Some(_) => Err(PoseError::NonFinite("pose covariance".into())),
        None => Err(PoseError::SingularInformation { rcond: rcond(a, 0..6) }),
    }
}

/// The largest generalized eigenvalue of `with` against `without`: the
/// largest ratio, over directions, of the variance `without` gives to the
/// variance `with` gives; infinite when `without` is singular.
pub fn variance_ratio(with: &Mat6, without: &Mat6) -> f64 {
    // Jacobi scaling first, so that rotation and translation (radians and
    // model units) do not set the numerical floor
    let d = with.map_diagonal(|x| if x > 0.0 { 1.0 / x.sqrt() } else { 1.0 });
    let s = Mat6::from_diagonal(&d);
    let (w, wo) = (s * with * s, s * without * s);
    let Some(chol) = wo.cholesky() else { return f64::INFINITY };
    let l_inv = chol.l().try_inverse().unwrap_or_else(Mat6::zeros);
    let m = l_inv * w * l_inv.transpose();
    let top = m.symmetric_eigen().eigenvalues.max();
    // an information without that is nearly singular leaves the pose
    // undetermined by the others: as good as infinite
    if top.is_finite() && wo.symmetric_eigen().eigenvalues.min() > 1e-12 * w.symmetric_eigen().eigenvalues.max() {
        top
    } else {
        f64::INFINITY
    }
}

/// Whether `a` and `b` give variances within a factor `k` of each other in
/// every direction (`b / k <= a <= k b` in the Loewner order): `k a - b`
/// and `k b - a` both positive definite, two Cholesky factorizations and
/// no eigenvalues (the generalized eigenvalues of the pair all lie in
/// `(1/k, k)` exactly then). `None` when `a` or `b` is not positive
/// definite: nothing to compare. (No Jacobi scaling, unlike
/// [`variance_ratio`]'s eigenvalues: Cholesky in floating point does as
/// well as on the best diagonally scaled matrix, Demmel's result; the unit
/// test checks the decision in units spanning 1e-6 to 1e6.)
pub fn within_variance_ratio(a: &Mat6, b: &Mat6, k: f64) -> Option<bool> {
    a.cholesky()?;
    b.cholesky()?;
    Some((a * k - b).cholesky().is_some() && (b * k - a).cholesky().is_some())
}

/// [`check_condition`]'s decision for `m` (block `n` of `a`, the identity
/// elsewhere) given `m^-1` (`None`: not positive definite).
fn condition_from_inverse(m: &Mat6, inv: Option<&Mat6>, a: &Mat6, n: std::ops::Range<usize>) -> Result<(), PoseError> {
    if inv.and_then(|inv| rcond_lower_bound(m, inv)).is_some_and(|b| b > MIN_RCOND) {
        return Ok(());
    }
    let rc = rcond(a, n);
    if rc.is_nan() || rc <= MIN_RCOND {
        return Err(PoseError::SingularInformation { rcond: rc });
    }
    Ok(())
}

/// `1 / (|S|_inf |S^-1|_inf)` for the Jacobi scaling `S = D^-1/2 m D^-1/2`
/// (`D` the diagonal of `m`) from `m` and its inverse; `None` for a
/// diagonal that is not positive. (The identity outside a block changes
/// neither norm: a unit diagonal makes both at least 1.)
fn rcond_lower_bound(m: &Mat6, inv: &Mat6) -> Option<f64> {
    let d: [f64; 6] = std::array::from_fn(|i| m[(i, i)]);
    if d.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return None;
    }
    let sd = d.map(f64::sqrt);
    let (mut ns, mut ni) = (0.0f64, 0.0f64);
    for i in 0..6 {
        let (mut rs, mut ri) = (0.0, 0.0);
        for j in 0..6 {
            rs += (m[(i, j)] / (sd[i] * sd[j])).abs();
            ri += (inv[(i, j)] * sd[i] * sd[j]).abs();
        }
        ns = ns.max(rs);
        ni = ni.max(ri);
    }
    let b = 1.0 / (ns * ni);
    b.is_finite().then_some(b)
}

/// Reciprocal condition of the Jacobi-scaled information matrix (its
/// smallest over largest eigenvalue after scaling to a unit diagonal), so
/// that units of rotation and translation do not count as ill-conditioning.
pub fn rcond(a: &Mat6, n: std::ops::Range<usize>) -> f64 {
    let (o, n) = (n.start, n.len());
    let m = a.view((o, o), (n, n)).clone_owned();
    let d: Vec<f64> = (0..n).map(|i| m[(i, i)]).collect();
    if d.iter().any(|v| !v.is_finite() || *v <= 0.0) {
        return 0.0;
    }
    let mut s = m.clone();
    for i in 0..n {
        for j in 0..n {
            s[(i, j)] /= (d[i] * d[j]).sqrt();
        }
    }
    let ev = s.symmetric_eigenvalues();
    let (lo, hi) = ev.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    if hi > 0.0 {
        (lo / hi).max(0.0)
    } else {
        0.0
    }
}

/// The error for a pose at which some landmarks are behind the camera.
pub fn behind_error(obj: &Objective, pose: &Pose) -> PoseError {
    let p = obj.problem;
    let mut ids: Vec<String> = Vec::new();
    for pt in &p.points {
        if pose.transform(&pt.xyz).z <= 0.0 {
            ids.push(pt.id.clone());
        }
    }
    for l in &p.lines {
        if pose.transform(&l.a).z <= 0.0 || pose.transform(&l.b).z <= 0.0 {
            ids.push(l.id.clone());
        }
    }
    if ids.is_empty() {
        return PoseError::NonFinite("objective at the start pose".into());
    }
    PoseError::BehindCamera { ids }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ratio is the worst direction's variance ratio: a diagonal pair
    /// gives the largest ratio of their entries, whatever the scaling, and
    /// a singular `without` gives infinity.
    #[test]
    fn the_variance_ratio_is_the_worst_directions() {
        let with = Mat6::from_diagonal(&Vec6::new(4.0, 1e6, 9.0, 1.0, 2.0, 1e-4));
        let without = Mat6::from_diagonal(&Vec6::new(4.0, 2.5e5, 1.0, 1.0, 2.0, 1e-4));
        assert!((variance_ratio(&with, &without) - 9.0).abs() < 1e-9, "{}", variance_ratio(&with, &without));
        assert!((variance_ratio(&with, &with) - 1.0).abs() < 1e-9);
        let mut singular = without;
        singular[(2, 2)] = 0.0;
        assert_eq!(variance_ratio(&with, &singular), f64::INFINITY);
        // within a factor k both ways exactly when the larger one-way ratio
        // is under k, whichever comes first
        let rotated = {
            let q = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.5).into_inner();
            let mut r = Mat6::identity();
            r.fixed_view_mut::<3, 3>(0, 0).copy_from(&q);
            r * without * r.transpose()
        };
        for (a, b) in [(with, without), (without, with), (with, rotated), (rotated, with), (with, with * 1.5)] {
            let both = variance_ratio(&a, &b).max(variance_ratio(&b, &a));
            // and whatever the units (a change of units scales both alike)
            let units = Mat6::from_diagonal(&Vec6::new(1e-6, 1e-3, 1.0, 1e3, 1e6, 1.0));
            let (ua, ub) = (units * a * units, units * b * units);
            for k in [both * 0.99, both * 1.01] {
                assert_eq!(within_variance_ratio(&a, &b, k), Some(both < k), "k {k}, ratio {both}");
                assert_eq!(within_variance_ratio(&ua, &ub, k), Some(both < k), "in other units: k {k}, ratio {both}");
            }
        }
        assert_eq!(within_variance_ratio(&with, &singular, 2.0), None);
        assert_eq!(within_variance_ratio(&singular, &with, 2.0), None);
    }

    use rand::{Rng, SeedableRng};

    /// The norm bound never changes a decision: on random information
    /// matrices with conditions from 1 to 1e18 (scaled rows and columns, so
    /// that the Jacobi scaling matters), over all six parameters and the
    /// rotation or center block, `check_condition` accepts exactly when
    /// the eigenvalues' `rcond` exceeds `MIN_RCOND`, and `checked_covariance`
    /// agrees and inverts.
    #[test]
    fn the_condition_bound_decides_as_the_eigenvalues_do() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(17);
        let (mut accepted, mut refused) = (0, 0);
        for trial in 0..4000 {
            let q = nalgebra::Matrix6::<f64>::from_fn(|_, _| rng.gen_range(-1.0..1.0)).qr().q();
            let top = rng.gen_range(0.0..18.0);
            let ev = Vec6::from_fn(|i, _| 10f64.powf(-top * i as f64 / 5.0));
            let d = Mat6::from_diagonal(&Vec6::from_fn(|_, _| 10f64.powf(rng.gen_range(-3.0..3.0))));
            let a = d * q * Mat6::from_diagonal(&ev) * q.transpose() * d;
            let a = (a + a.transpose()) * 0.5;
            let n = [0..6, 0..3, 3..6][trial % 3].clone();
            let exact = rcond(&a, n.clone());
            let want = !exact.is_nan() && exact > MIN_RCOND;
            assert_eq!(check_condition(&a, n.clone()).is_ok(), want, "trial {trial}: rcond {exact:e}");
            if n == (0..6) {
                assert_eq!(checked_covariance(&a).is_ok(), want, "trial {trial}: rcond {exact:e}");
            }
            if want {
                accepted += 1;
            } else {
                refused += 1;
            }
        }
        // both sides of the limit were tried
        assert!(accepted > 300 && refused > 300, "{accepted} accepted, {refused} refused");
    }
}
