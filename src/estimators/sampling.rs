//! Pose without an initial estimate (section 2.4.4, Appendix B): every
//! rotation of a polyhedral group starts `r_then_t`, whose result starts the
//! chosen variant; the lowest alignment error wins, and the distinct local
//! minima are reported as Table 2.2 lists P0-P3.

use super::dispatch::estimate_pose;
use super::estimate::PoseEstimate;
use super::residuals::Objective;
use super::solver::SolveOptions;
use super::variant::Variant;
use super::{PoseError, PoseProblem};
use crate::geometry::{Pose, RotationGroup, Vec3};
use nalgebra::UnitQuaternion;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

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
    /// Also start from the linear DLT pose when there are six or more
    /// points (a start beyond the thesis'). Default true.
    pub linear_start: bool,
    /// A robust variant's start from the thesis' subsets (solved by rotation
    /// sampling) rather than MSAC over the minimal solvers' hypotheses
    /// ([`minimal_consensus`]). Default false.
    pub thesis_robust_start: bool,
    /// Also start from this many P3P poses (beyond the thesis: the best by
    /// a truncated reprojection error over all the points, of the poses of
    /// up to 200 triples; [`super::minimal::p3p`]). Default 3; 0 for the
    /// thesis' starts alone.
    pub minimal_starts: usize,
}

impl Default for SamplingOptions {
    fn default() -> Self {
        SamplingOptions {
            group: RotationGroup::Tetrahedral,
            refine: Variant::RAndT,
            same_rotation_deg: 0.5,
            same_center_rel: 0.01,
            robust: super::RobustOptions::default(),
            linear_start: true,
            thesis_robust_start: false,
            minimal_starts: 3,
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
    if opts.refine.method() != super::variant::Method::LeastSquares {
        // outliers would mislead r_then_t: find the start by consensus first
        let starts = robust_start(problem, opts.refine, opts, solve, &opts.robust)?;
        let start = starts[0];
        // from a minimal solver's consensus, the variant's own consensus has
        // the start as its first hypothesis and little left to find: a few
        // subsets, then its refinement (the consensus over the thesis'
        // subsets drew hundreds here, for nothing; PoseLib too ends with a
        // local refinement of the minimal solvers' best)
        let minimal = opts.minimal_starts > 0 && !opts.thesis_robust_start && problem.points.len() >= 4;
        let robust = if minimal {
            super::RobustOptions { subsets: opts.robust.subsets.min(16), ..opts.robust.clone() }
        } else {
            opts.robust.clone()
        };
        let best = super::dispatch::estimate_among(problem, opts.refine, (&start, &starts[1..]), None, solve, &robust)?;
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
    // With six or more points in general position, the linear DLT start
    // (OpenCV's and PoseLib's practice for initialization) also seeds a
    // refinement: small fields of view put the true minimum in a basin the
    // twelve rotation samples can miss.
    if let Some(start) = dlt_start(problem).filter(|_| opts.linear_start) {
        let result = estimate_pose(problem, opts.refine, &start, None, solve);
        starts.push(StartOutcome { start: start.rotation, result, minimum: None });
    }
    // P3P hypotheses: a small field of view makes the rotation samples'
    // basins narrow, and with a noisy model every start may settle in a
    // wrong minimum (`waymark experiment box-sequence` shows it)
    for start in p3p_starts(problem, opts.minimal_starts) {
        let result = estimate_pose(problem, opts.refine, &start, None, solve);
        starts.push(StartOutcome { start: start.rotation, result, minimum: None });
    }
    cluster(starts, &centroid, scale, opts)
}

/// The starts' successful results clustered into distinct minima (the same
/// rotation and center within the options' tolerances), ranked by their
/// image error; the best is the least alignment error of the refined fits
/// (section 2.4.4, footnote 7). Every start failed: the first one's reason.
fn cluster(
    mut starts: Vec<StartOutcome>,
    centroid: &Vec3,
    scale: f64,
    opts: &SamplingOptions,
) -> Result<SamplingResult, PoseError> {
    let mut reps: Vec<(PoseEstimate, usize)> = Vec::new();
    let mut assignment = vec![None; starts.len()];
    for (i, s) in starts.iter().enumerate() {
        let Ok(est) = &s.result else { continue };
        let dist = (est.pose.center() - *centroid).norm().max(scale);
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

/// The `keep` best P3P poses of the problem's points: every triple when
/// there are at most 200, else 200 random ones (a fixed seed), each pose
/// scored over all the points by the truncated squared error in sigmas of
/// E_p1, model covariance included (MSAC's score, at 3 sigma), distinct
/// poses only.
pub fn p3p_starts(problem: &PoseProblem, keep: usize) -> Vec<Pose> {
    let pts = &problem.points;
    let n = pts.len();
    if keep == 0 || n < 4 {
        return Vec::new();
    }
    let k = &problem.camera;
    let bearing = |i: usize| k.ray(&pts[i].uv).normalize();
    let mut triples = Vec::new();
    if n * (n - 1) * (n - 2) / 6 <= 200 {
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    triples.push([a, b, c]);
                }
            }
        }
    } else {
        let mut rng = StdRng::seed_from_u64(0x9393);
        while triples.len() < 200 {
            let t = [rng.gen_range(0..n), rng.gen_range(0..n), rng.gen_range(0..n)];
            if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                triples.push(t);
            }
        }
    }
    // the points' errors in sigmas of E_p1 (image noise and model
    // covariance, eqs. 4.9-4.10), lines left out
    let only_points = PoseProblem { points: pts.clone(), lines: Vec::new(), ..PoseProblem::new(problem.camera) };
    let (mut rows, mut u) = (Vec::new(), Vec::new());
    let mut score = |pose: &Pose| -> f64 {
        let o = Objective::new(&only_points, super::residuals::PointModel::Ep1, super::residuals::LineModel::E3, pose);
        o.normalized_errors(pose, &mut rows, &mut u);
        u.iter().map(|e| (e * e).min(9.0)).sum()
    };
    let mut scored: Vec<(f64, Pose)> = Vec::new();
    for t in triples {
        for pose in super::minimal::p3p(t.map(bearing), t.map(|i| pts[i].xyz)) {
            scored.push((score(&pose), pose));
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<Pose> = Vec::new();
    for (_, p) in scored {
        if out.len() >= keep {
            break;
        }
        if out.iter().all(|q| q.angle_to(&p).to_degrees() > 1.0) {
            out.push(p);
        }
    }
    out
}

/// Triples [`minimal_consensus`] draws at the least, whatever eq. 3.15
/// says. Eq. 3.15 counts the samples for one free of outliers, and takes
/// any such sample's pose for a good one; a sample of inliers near a
/// degenerate configuration (three points of a far, small plane) can give
/// a wrong pose that most of the data fit, and stop the count there
/// (docs/methods.md, Robust estimators, has the frame that showed it).
/// PoseLib draws at least 1000 (`RansacOptions::min_iterations`); 100
/// keeps the cost a fraction of PoseLib's (docs/benchmarks.md).
pub const MIN_TRIPLES: usize = 100;

/// MSAC over minimal-solver hypotheses (PoseLib's and OpenCV's start for a
/// pose with no estimate): random triples of the observations, points and
/// lines alike, each solved by the minimal solver of its kind (P3P, P2P1L,
/// P1P2L or P3L, as PoseLib's `estimate_absolute_pose_pnpl` draws them),
/// each pose scored over all the observations (E_p1 for points, E_3 for
/// lines), truncated at the robust threshold; as many triples as eq. 3.15
/// asks for the best inlier fraction so far at the robust confidence (three
/// observations a sample), at least [`MIN_TRIPLES`], up to 50 times
/// `subsets`. `None` with fewer than four observations or no pose.
pub fn minimal_consensus(problem: &PoseProblem, opts: &super::RobustOptions) -> Option<Pose> {
    minimal_hypotheses(problem, opts).first().copied()
}

/// How many observations' truncation (an outlier's cost, the cut squared)
/// a minimal solver's hypothesis may score past the best and still be kept
/// as a runner-up ([`minimal_hypotheses`]); the quick score stops summing
/// there.
const RUNNER_UP_MARGIN: f64 = 2.0;

/// [`minimal_consensus`]'s pose first, then the best-scoring hypotheses of
/// other consensuses (inlier sets two or more apart, `robust::RunnersUp`)
/// within [`RUNNER_UP_MARGIN`] of it: on repeated structure a wrong
/// consensus can win by a little, and the variant's consensus weighs these
/// as its rivals. Empty where [`minimal_consensus`] is `None`.
pub fn minimal_hypotheses(problem: &PoseProblem, opts: &super::RobustOptions) -> Vec<Pose> {
    use super::minimal::{p1p2l, p2p1l, p3l, p3p, SeenLine};
    let (pts, np) = (&problem.points, problem.points.len());
    let n = np + problem.lines.len();
    if n < 4 {
        return Vec::new();
    }
    // hypotheses are scored by the measurements' own error models (E_p1,
    // E_3), whose rows do not depend on a start: one scorer for all
    let scorer =
        Objective::new(problem, super::residuals::PointModel::Ep1, super::residuals::LineModel::E3, &Pose::identity());
    let k = &problem.camera;
    let bearings: Vec<Vec3> = pts.iter().map(|p| k.ray(&p.uv).normalize()).collect();
    let lines: Vec<Option<SeenLine>> =
        problem.lines.iter().map(|l| SeenLine::new(&k.ray(&l.segment.a), &k.ray(&l.segment.b), &l.a, &l.b)).collect();
    let cut = opts.threshold * opts.scale.unwrap_or(super::robust::INLIER_SCALE);
    let quick = QuickScore::new(problem);
    let mut rng = StdRng::seed_from_u64(opts.seed ^ 0x9393_0003);
    let (mut rows, mut u) = (Vec::new(), Vec::new());
    let mut best: Option<(f64, usize, Pose)> = None;
    let mut others = super::robust::RunnersUp::new(cut);
    let mut fit =
        Objective::new(problem, super::residuals::PointModel::Ep1, super::residuals::LineModel::E3, &Pose::identity());
    let cap = opts.subsets.max(1) * 50;
    let mut needed = cap;
    let mut drawn = 0;
    while drawn < needed.min(cap) {
        drawn += 1;
        let mut t = [rng.gen_range(0..n), rng.gen_range(0..n), rng.gen_range(0..n)];
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            continue;
        }
        // points first, then lines (a stable sort: a triple of points keeps its order)
        t.sort_by_key(|&i| i >= np);
        let line = |i: usize| lines[i - np];
        let hypotheses = match t.iter().filter(|&&i| i < np).count() {
            3 => p3p(t.map(|i| bearings[i]), t.map(|i| pts[i].xyz)),
            2 => match line(t[2]) {
                Some(l) => p2p1l([bearings[t[0]], bearings[t[1]]], [pts[t[0]].xyz, pts[t[1]].xyz], l),
                None => continue,
            },
            1 => match (line(t[1]), line(t[2])) {
                (Some(a), Some(b)) => p1p2l(bearings[t[0]], pts[t[0]].xyz, [a, b]),
                _ => continue,
            },
            _ => match (line(t[0]), line(t[1]), line(t[2])) {
                (Some(a), Some(b), Some(c)) => p3l([a, b, c]),
                _ => continue,
            },
        };
        for pose in hypotheses {
            let bound = best.as_ref().map_or(f64::INFINITY, |b| b.0 + RUNNER_UP_MARGIN * cut * cut);
            let score = quick.score(&scorer, &pose, cut * cut, bound, &mut rows);
            if score >= bound {
                continue;
            }
            scorer.normalized_errors(&pose, &mut rows, &mut u);
            let (pose, score) = if best.as_ref().is_none_or(|(b, _, _)| score < *b) {
                let (pose, score) = local_optimization(&mut fit, &quick, &scorer, (pose, score), cut, &mut u);
                let inliers = u.iter().filter(|e| **e <= cut).count();
                needed =
                    opts.subsets_needed(1.0 - inliers as f64 / problem.n_obs() as f64, 3).max(drawn).max(MIN_TRIPLES);
                best = Some((score, inliers, pose));
                (pose, score)
            } else {
                (pose, score)
            };
            others.offer(score, &pose, &u);
        }
    }
    let Some((_, _, pose)) = best.filter(|(_, inl, _)| *inl >= 4) else { return Vec::new() };
    let mut out = vec![pose];
    out.extend(others.poses().into_iter().filter(|p| *p != pose));
    out
}

/// LO-RANSAC's local optimization (Chum, Matas and Kittler 2003; PoseLib
/// runs it on every new best): a new best hypothesis refitted by least
/// squares on its inliers (errors within `cut`, `u` the errors at it), the
/// inliers taken again at the refit, twice; the refit is kept where it
/// scores better. A hypothesis from three noisy observations scores its
/// consensus by where those three put it: a true consensus of 20 whose
/// minimal poses scatter lost to a wrong one of 14 until it was refitted
/// (`no_initial_estimate_refits_its_best_consensus`). `u` ends at the pose
/// returned.
fn local_optimization(
    fit: &mut Objective,
    quick: &QuickScore,
    scorer: &Objective,
    (mut pose, mut score): (Pose, f64),
    cut: f64,
    u: &mut Vec<f64>,
) -> (Pose, f64) {
    use super::solver::{minimize, Params};
    let opts = SolveOptions {
        max_iterations: 3,
        step_tolerance: 1e-6,
        condition_check: false,
        unchecked_steps: true,
        ..SolveOptions::default()
    };
    let mut rows = Vec::new();
    for _ in 0..2 {
        fit.obs_weights = u.iter().map(|e| if *e <= cut { 1.0 } else { 0.0 }).collect();
        if fit.obs_weights.iter().filter(|w| **w > 0.0).count() < 4 {
            break;
        }
        let Ok(sol) = minimize(fit, &pose, None, Params::All, &opts) else { break };
        let s = quick.score(scorer, &sol.pose, cut * cut, score, &mut rows);
        if s.is_nan() || s >= score {
            break;
        }
        (pose, score) = (sol.pose, s);
        scorer.normalized_errors(&pose, &mut rows, u);
    }
    (pose, score)
}

/// A consensus score, truncated at `cut2`, of the sum of squared
/// normalized errors ([`Objective::normalized_errors`] squared, E_p1 and
/// E_3): the points with isotropic noise and exact model points (most of
/// them) in a tight loop over their coordinates laid out column by column
/// (which the compiler vectorizes), exact model lines by E_3's distances
/// alone, the rest (model covariances, a point's full image covariance) by
/// their error models' rows.
struct QuickScore {
    k: crate::geometry::Intrinsics,
    kinv: crate::geometry::Mat3,
    x: [Vec<f64>; 3],
    uv: [Vec<f64>; 2],
    w: Vec<f64>,
    /// Lines of exact model segments: E_3's two distances, each over its
    /// end point's sigma, without the rows' Jacobian machinery.
    lines: Vec<usize>,
    rest: Vec<usize>,
}

impl QuickScore {
    fn new(problem: &PoseProblem) -> Self {
        let mut q = QuickScore {
            k: problem.camera,
            kinv: problem.camera.k_inv(),
            x: Default::default(),
            uv: Default::default(),
            w: Vec::new(),
            lines: Vec::new(),
            rest: Vec::new(),
        };
        for (i, p) in problem.points.iter().enumerate() {
            if p.model_cov.is_none() && p.cov.is_none() {
                for a in 0..3 {
                    q.x[a].push(p.xyz[a]);
                }
                q.uv[0].push(p.uv.x);
                q.uv[1].push(p.uv.y);
                q.w.push(1.0 / (p.sigma * p.sigma));
            } else {
                q.rest.push(i);
            }
        }
        for (i, l) in problem.lines.iter().enumerate() {
            if l.model_cov.is_none() {
                q.lines.push(i);
            } else {
                q.rest.push(problem.points.len() + i);
            }
        }
        q
    }

    /// The score, or (once it passes `bound`, the best so far) a partial
    /// sum at least `bound`: the sum only grows, and only a score under the
    /// best matters.
    fn score(&self, scorer: &Objective, pose: &Pose, cut2: f64, bound: f64, rows: &mut Vec<super::rows::Row>) -> f64 {
        let (r, c) = (pose.matrix(), pose.center());
        let k = &self.k;
        let mut s = 0.0;
        // 32 points at a time: their terms in a loop without branches or
        // bounds checks (vectorized: four divisions at once), then summed in order
        let mut terms = [0.0f64; 32];
        let n = self.w.len();
        let mut j0 = 0;
        while j0 < n {
            let j1 = (j0 + 32).min(n);
            let pts = self.x[0][j0..j1]
                .iter()
                .zip(&self.x[1][j0..j1])
                .zip(&self.x[2][j0..j1])
                .zip(self.uv[0][j0..j1].iter().zip(&self.uv[1][j0..j1]).zip(&self.w[j0..j1]));
            for (t, (((x0, x1), x2), ((u, v), w))) in terms.iter_mut().zip(pts) {
                let (dx, dy, dz) = (x0 - c.x, x1 - c.y, x2 - c.z);
                let pz = r[(2, 0)] * dx + r[(2, 1)] * dy + r[(2, 2)] * dz;
                let px = r[(0, 0)] * dx + r[(0, 1)] * dy + r[(0, 2)] * dz;
                let py = r[(1, 0)] * dx + r[(1, 1)] * dy + r[(1, 2)] * dz;
                let iz = 1.0 / pz;
                let (x, y) = (px * iz, py * iz);
                let ex = k.fx * x + k.skew * y + k.cx - u;
                let ey = k.fy * y + k.cy - v;
                let e2 = (w * ex * ex + w * ey * ey) / 2.0;
                // behind the camera (or not a number): the full cut
                *t = if pz > crate::geometry::camera::MIN_DEPTH && e2 < cut2 { e2 } else { cut2 };
            }
            for t in &terms[..j1 - j0] {
                s += t;
            }
            if s >= bound {
                return s;
            }
            j0 = j1;
        }
        for &i in &self.lines {
            let l = &scorer.problem.lines[i];
            let e2 = match super::residuals::E3::projected_line(&self.kinv, &r, &c, l) {
                Some(pl) => {
                    let d = pl.distances(l);
                    let (s0, s1) = (l.end_sigma(0), l.end_sigma(1));
                    (d[0] * d[0] / (s0 * s0) + d[1] * d[1] / (s1 * s1)) / 2.0
                }
                None => f64::INFINITY,
            };
            s += if e2 < cut2 { e2 } else { cut2 };
            if s >= bound {
                return s;
            }
        }
        for &i in &self.rest {
            let e = scorer.normalized_error(i, &r, &c, rows);
            s += (e * e).min(cut2);
        }
        s
    }
}

/// The direct linear transform for a calibrated camera: `[R | t]` from six
/// or more point correspondences in normalized coordinates (3D points
/// centered and scaled first, as Hartley advises), projected onto a
/// rotation by the SVD, with the sign that puts the points in front.
/// `None` for fewer than 6 points or a degenerate (e.g. coplanar) layout.
pub fn dlt_start(problem: &PoseProblem) -> Option<Pose> {
    use nalgebra::{DMatrix, Matrix3, Rotation3};
    let pts = &problem.points;
    if pts.len() < 6 {
        return None;
    }
    let n = pts.len() as f64;
    let centroid: Vec3 = pts.iter().map(|p| p.xyz).sum::<Vec3>() / n;
    let scale = (pts.iter().map(|p| (p.xyz - centroid).norm_squared()).sum::<f64>() / n).sqrt();
    if scale.is_nan() || scale <= 0.0 {
        return None;
    }
    let k_inv = problem.camera.k_inv();
    let mut a = DMatrix::<f64>::zeros(2 * pts.len(), 12);
    for (i, p) in pts.iter().enumerate() {
        let x = (p.xyz - centroid) / scale;
        let m = k_inv * Vec3::new(p.uv.x, p.uv.y, 1.0);
        let (u, v) = (m.x / m.z, m.y / m.z);
        let xh = [x.x, x.y, x.z, 1.0];
        for j in 0..4 {
            a[(2 * i, j)] = xh[j];
            a[(2 * i, 8 + j)] = -u * xh[j];
            a[(2 * i + 1, 4 + j)] = xh[j];
            a[(2 * i + 1, 8 + j)] = -v * xh[j];
        }
    }
    let svd = (a.transpose() * &a).symmetric_eigen();
    let (imin, _) = svd.eigenvalues.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1))?;
    let mut sorted: Vec<f64> = svd.eigenvalues.iter().copied().collect();
    sorted.sort_by(f64::total_cmp);
    // a second null direction: the layout does not fix the projection
    if sorted[1] <= 1e-10 * sorted[11].max(1e-300) {
        return None;
    }
    let h = svd.eigenvectors.column(imin);
    let mut p = nalgebra::Matrix3x4::<f64>::from_fn(|r, c| h[4 * r + c]);
    // the sign that makes the left 3x3 block a rotation times a positive scale
    let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into();
    if m.determinant() < 0.0 {
        p = -p;
    }
    let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into();
    let svd3 = m.svd(true, true);
    let (u, vt) = (svd3.u?, svd3.v_t?);
    let r = u * vt;
    // the points must lie in front: the centroid (the origin of the scaled frame)
    if r.determinant() < 0.0 || p[(2, 3)] <= 0.0 {
        return None;
    }
    let s = svd3.singular_values.mean();
    if s.is_nan() || s <= 0.0 {
        return None;
    }
    let t_scaled: Vec3 = p.column(3).into_owned() / s;
    // x_cam = R (X - c) / scale + t_scaled, so in model units: R X + (scale t_scaled - R c)
    let t = t_scaled * scale - r * centroid;
    let rot = nalgebra::UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let pose = Pose::new(rot, t);
    pose.translation.iter().all(|v| v.is_finite()).then_some(pose)
}

/// A start for a robust variant with no initial estimate and no prior: the
/// consensus version of section 2.4.4. Random subsets (as many as eq. 3.15
/// asks for 40 % outliers at `confidence`, at most `subsets`) are each
/// solved with no initial estimate (rotation sampling, `r_then_t`, then the
/// variant's least squares); the pose with the least median error over all
/// the data wins. Modern systems use minimal solvers (P3P, P3L) here, and
/// so does this unless `thesis_robust_start`: their consensus first, then
/// their runners-up ([`minimal_hypotheses`]); the thesis' own machinery
/// does the same job at the cost of a few tens of milliseconds, once per
/// sequence, and gives one pose.
pub(super) fn robust_start(
    problem: &PoseProblem,
    variant: Variant,
    sampling: &SamplingOptions,
    solve: &SolveOptions,
    opts: &super::RobustOptions,
) -> Result<Vec<Pose>, PoseError> {
    if sampling.minimal_starts > 0 && !sampling.thesis_robust_start {
        let hypotheses = minimal_hypotheses(problem, opts);
        if !hypotheses.is_empty() {
            return Ok(hypotheses);
        }
    }
    let n = problem.n_obs();
    let m = opts.subset_size.min(n.saturating_sub(1)).max(3);
    let k = opts.subsets_needed(0.4, m).min(opts.subsets);
    let base = variant.base();
    let (pm, lm) = base.models();
    let mut rng = StdRng::seed_from_u64(opts.seed ^ 0x5eed);
    let mut idx: Vec<usize> = (0..n).collect();
    let (mut rows, mut u, mut buf) = (Vec::new(), Vec::new(), Vec::new());
    let inner = SamplingOptions { refine: base, ..sampling.clone() };
    let mut best: Option<(f64, Pose)> = None;
    let np = problem.points.len();
    for _ in 0..k {
        for i in 0..m {
            let j = rng.gen_range(i..n);
            idx.swap(i, j);
        }
        if super::robust::degenerate_subset(problem, &idx[..m]) {
            continue;
        }
        let mut sub = PoseProblem::new(problem.camera);
        for &i in &idx[..m] {
            if i < np {
                sub.points.push(problem.points[i].clone());
            } else {
                sub.lines.push(problem.lines[i - np].clone());
            }
        }
        let Ok(r) = estimate_pose_without_initial(&sub, &inner, solve) else {
            continue;
        };
        let scorer = Objective::new(problem, pm, lm, &r.best.pose);
        scorer.normalized_errors(&r.best.pose, &mut rows, &mut u);
        let score = super::robust::quantile(&u, opts.quantile, &mut buf);
        if best.as_ref().is_none_or(|(b, _)| score < *b) {
            best = Some((score, r.best.pose));
        }
    }
    best.map(|(_, p)| vec![p]).ok_or_else(|| {
        PoseError::Degenerate(format!("{variant}: no subset could be solved without an initial estimate"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::PointCorrespondence;
    use crate::geometry::{Intrinsics, Vec2};

    /// On exact data the DLT recovers the pose to rounding; on coplanar
    /// points it declines.
    #[test]
    fn dlt_recovers_an_exact_pose_and_declines_a_plane() {
        let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
        let truth = Pose::look_at(&Vec3::new(3.0, -8.0, 2.0), &Vec3::new(0.0, 0.0, 0.5), &Vec3::z());
        let mut prob = PoseProblem::new(k);
        for i in 0..10 {
            let f = i as f64;
            let x = Vec3::new((f * 1.3).sin() * 2.0, (f * 0.7).cos() * 1.5, (f * 2.1).sin() + 0.5);
            let uv: Vec2 = k.project(&truth.transform(&x)).unwrap();
            prob.points.push(PointCorrespondence {
                id: format!("p{i}"),
                xyz: x,
                uv,
                sigma: 1.0,
                model_cov: None,
                cov: None,
            });
        }
        let p = dlt_start(&prob).expect("general position");
        assert!(p.angle_to(&truth).to_degrees() < 1e-8, "{}", p.angle_to(&truth).to_degrees());
        assert!((p.center() - truth.center()).norm() < 1e-8);
        for c in &mut prob.points {
            c.xyz.z = 0.0;
            c.uv = k.project(&truth.transform(&c.xyz)).unwrap();
        }
        assert!(dlt_start(&prob).is_none());
    }
}
