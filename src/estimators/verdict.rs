//! The verdict on a pose estimate, from its own evidence: how well the kept
//! observations fit at the stated noise, whether a robust consensus is
//! large enough to mean anything, whether the support is degenerate, and
//! whether the estimate agrees with its prior.
//!
//! The thesis reports the least-squares estimate and its covariance; it
//! never asks whether the data support them. Photogrammetric adjustment
//! does (the a posteriori variance of unit weight and its chi-square test,
//! Baarda's global test), COLMAP's registration checks the inlier count and
//! ratio before it accepts an image, and a Kalman filter gates on the
//! normalized innovation squared. These are those three tests, at 99.9 %:
//! an estimate that fails one keeps its pose and fields but is `suspect`.

use super::problem::PoseProblem;
use super::solver::Prior;
use crate::geometry::{Mat3, Mat6};
use crate::numeric::ln_gamma;
use std::fmt;

/// The one-sided level of every test: a correct estimate at the stated
/// noise fails one with probability 0.1 %.
pub const CONFIDENCE: f64 = 0.999;

/// The smallest set that determines a pose (P3P, P3L): a consensus needs
/// twice this many inliers before it says anything.
pub const MINIMAL_SET: usize = 3;

/// The 99.9 % point of the chi-square distribution with `dof` degrees of
/// freedom, solved from the regularized incomplete gamma function (to a
/// relative 1e-10; the Wilson-Hilferty approximation is percents high at
/// the few degrees of freedom used here).
pub fn chi_square_999(dof: usize) -> f64 {
    // solved once per dof and thread (a bisection over the incomplete
    // gamma function costs a fair part of a least-squares solve)
    thread_local! {
        static CACHE: std::cell::RefCell<std::collections::HashMap<usize, f64>> = Default::default();
    }
    let dof = dof.max(1);
    CACHE.with(|c| *c.borrow_mut().entry(dof).or_insert_with(|| chi_square_quantile(dof, CONFIDENCE)))
}

/// The `p` quantile of the chi-square distribution with `dof` degrees of freedom.
pub fn chi_square_quantile(dof: usize, p: f64) -> f64 {
    let a = dof as f64 / 2.0;
    crate::numeric::quantile_by_bisection(|x| gamma_p(a, x / 2.0), p, dof as f64 + 20.0 * (dof as f64).sqrt() + 50.0)
}

/// The regularized lower incomplete gamma function P(a, x): its series
/// below a + 1, Lentz's continued fraction for the upper tail above.
fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let front = (-x + a * x.ln() - ln_gamma(a)).exp();
    if x < a + 1.0 {
        let (mut term, mut sum, mut n) = (1.0 / a, 1.0 / a, a);
        for _ in 0..1000 {
            n += 1.0;
            term *= x / n;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (sum * front).min(1.0)
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (1.0 - front * h).max(0.0)
    }
}

/// The smallest `k` with `P(X > k) < 0.1 %` for `X ~ Poisson(mu)`: more
/// inliers than this are not chance.
pub fn poisson_999(mu: f64) -> usize {
    poisson_bound(mu, 1.0 - CONFIDENCE)
}

/// The smallest `k` with `P(X > k) < alpha` for `X ~ Poisson(mu)` (the
/// upper tail summed term by term, so that an `alpha` far below the
/// rounding of `1 - cdf` still resolves).
pub fn poisson_bound(mu: f64, alpha: f64) -> usize {
    if !(mu.is_finite() && mu > 0.0) {
        return 0;
    }
    // the terms past k0 by their recurrence from one computed in log space
    // (no underflow of exp(-mu)); past the mode they fall at least
    // geometrically, and 20 standard deviations and 400 terms more bound
    // the tail to rounding. The bound is not below the mean for alpha
    // under a half (the tail there is about a half).
    let k0 = if alpha < 0.5 { mu.floor() as usize } else { 0 };
    let span = (20.0 * mu.sqrt()) as usize + 400;
    let mut pmf = (-mu + (k0 + 1) as f64 * mu.ln() - crate::numeric::ln_gamma((k0 + 2) as f64)).exp();
    let mut terms = Vec::with_capacity(span);
    for j in k0 + 1..=k0 + span {
        terms.push(pmf);
        pmf *= mu / (j + 1) as f64;
    }
    // P(X > k0 + i) is the sum of terms[i..], summed from the small end
    let mut tails = vec![0.0; span + 1];
    for i in (0..span).rev() {
        tails[i] = tails[i + 1] + terms[i];
    }
    k0 + tails.iter().position(|t| *t < alpha).unwrap_or(span)
}

/// Why an estimate is suspect. Each names the number that failed its test.
#[derive(Clone, Debug, PartialEq)]
pub enum Suspicion {
    /// The kept observations' chi-square exceeds its 99.9 % point.
    Residuals { sigma0: f64, dof: usize },
    /// As many residual rows as parameters: nothing checks the fit.
    NoRedundancy { rows: usize },
    /// A robust consensus of fewer than `needed` inliers.
    TooFewInliers { inliers: usize, needed: usize },
    /// No more inliers than the minimal sample and chance give at the
    /// method's threshold over the search's hypotheses (the Poisson bound
    /// at 0.1 % over their number, on `chance` expected per pose).
    ChanceSupport { inliers: usize, chance: f64, bound: usize },
    /// More observations just past a robust variant's threshold than its
    /// inliers' tail and chance can explain: the threshold (the stated
    /// noise) is too tight for the data. `sigma0` is the inliers' own fit.
    NearMisses { near: usize, expected: f64, bound: usize, sigma0: f64 },
    /// The kept observations' rays lie in one plane through the camera center.
    DegenerateSupport { inliers: usize, ratio: f64 },
    /// A robust consensus on one plane that every observation off it refutes.
    PlanarConsensus { inliers: usize, thickness: f64, off_plane_outliers: usize },
    /// The estimate's departure from its prior, as a chi-square with 6 dof.
    PriorDisagreement { nis: f64, bound: f64, rot_deg: f64, center: f64 },
    /// A second consensus outside the estimate's 99.9 % region scores
    /// nearly as well: the likelihood-ratio statistic between the two
    /// (`lr`, four times the score gap) is below `bound`, the 99 % point of a
    /// chi-square with 1 dof (the choice between two poses).
    Ambiguous { lr: f64, bound: f64, rot_deg: f64, center: f64, sigmas: f64 },
    /// An M-estimator's inliers alone put the pose outside its 99 % region
    /// (6 dof): the outliers it keeps a weight for pull it.
    OutlierPull { rot_deg: f64, center: f64, sigmas: f64 },
    /// One inlier of high leverage carries the pose (without it the pose
    /// moves `sigmas` of its own standard deviations), and the other
    /// inliers refute it ([`Pinned`]): its residual as they predict it is
    /// a chi-square `stat` over `bound`, the 99 % point of its rows.
    Pinned { id: String, hat: f64, sigmas: f64, stat: f64, bound: f64 },
    /// The pose departs from the track's motion ([`motion_departure`]): on
    /// one axis its innovation is `ratio` times the spread of the last
    /// `frames` innovations (with its own variance), over `bound`.
    Motion { rot_deg: f64, center: f64, ratio: f64, bound: f64, frames: usize },
    /// The pose rests on matches the data cannot confirm
    /// ([`super::confusion`]): `count` inliers fit the model feature of a
    /// rejected observation as well as their own (`pairs`, the first
    /// three, inlier then feature), and without them the pose's variance
    /// along one direction is `ratio` times larger (infinite: undetermined),
    /// over `bound`.
    Confusable { pairs: Vec<(String, String)>, count: usize, ratio: f64, bound: f64 },
}

impl fmt::Display for Suspicion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Suspicion::Residuals { sigma0, dof } => {
                let factor = if *sigma0 >= 10.0 { format!("{sigma0:.0}") } else { format!("{sigma0:.1}") };
                write!(
                    f,
                    "residuals {factor}x the stated noise (sigma0 {sigma0:.2}, dof {dof}): is pixel_sigma right, \
                     or is the model in another frame?"
                )
            }
            Suspicion::NoRedundancy { rows } => {
                write!(f, "no redundancy ({rows} residual rows for 6 parameters): the fit cannot be checked")
            }
            Suspicion::TooFewInliers { inliers, needed } => {
                write!(f, "{inliers} inliers, fewer than the {needed} a consensus needs")
            }
            Suspicion::ChanceSupport { inliers, chance, bound } => write!(
                f,
                "{inliers} inliers, no more than a minimal sample and chance give at the threshold ({chance:.2} \
                 expected by chance, up to {bound} over the search's hypotheses)"
            ),
            Suspicion::NearMisses { near, expected, bound, sigma0 } if *sigma0 > 1.0 => write!(
                f,
                "{near} observations just past the inlier threshold ({expected:.1} expected, up to {bound}) and \
                 the inliers fit at sigma0 {sigma0:.2}: the residuals are larger than the stated noise: is \
                 pixel_sigma right?"
            ),
            Suspicion::NearMisses { near, expected, bound, sigma0 } => write!(
                f,
                "{near} observations just past the inlier threshold ({expected:.1} expected, up to {bound}), more \
                 than the inliers' heavy tail explains, though the inliers fit (sigma0 {sigma0:.2}): the threshold \
                 cuts into the data: is pixel_sigma right?"
            ),
            Suspicion::DegenerateSupport { inliers, ratio } => write!(
                f,
                "degenerate support: the {inliers} inliers lie in one plane through the camera center \
                 (spread ratio {ratio:.1e})"
            ),
            Suspicion::PlanarConsensus { inliers, thickness, off_plane_outliers } => write!(
                f,
                "the {inliers} inliers lie on one plane (thickness {:.1} % of their extent) and the \
                 {off_plane_outliers} observations off it are outliers: a planar consensus cannot tell the \
                 scene from its mirror image (is the model point-reflected?)",
                100.0 * thickness
            ),
            Suspicion::PriorDisagreement { nis, bound, rot_deg, center } => write!(
                f,
                "disagrees with the prior by {rot_deg:.2} deg and {center:.3} units (chi-square {nis:.1}, 6 dof, \
                 99.9 % point {bound:.1})"
            ),
            Suspicion::Ambiguous { lr, bound, rot_deg, center, sigmas } => write!(
                f,
                "ambiguous: another consensus {rot_deg:.2} deg and {center:.3} units away ({sigmas:.0} sigma) fits \
                 nearly as well (likelihood ratio {lr:.1}, under the 99 % point {bound:.1} of 1 dof): the data do \
                 not pin the pose down"
            ),
            Suspicion::OutlierPull { rot_deg, center, sigmas } => write!(
                f,
                "the outliers pull the pose: the inliers alone put it {rot_deg:.2} deg and {center:.3} units away \
                 ({sigmas:.0} sigma)"
            ),
            Suspicion::Pinned { id, hat, sigmas, stat, bound } => write!(
                f,
                "{id} (leverage {hat:.2}) carries the pose ({sigmas:.0} sigma away without it) and the other \
                 inliers refute it: its residual predicted from them is chi-square {stat:.1}, over {bound:.1}: a \
                 mismatch near a feature of its own?"
            ),
            Suspicion::Confusable { pairs, count, ratio, bound } => {
                let named: Vec<String> = pairs.iter().map(|(a, b)| format!("{a} fits {b}")).collect();
                let more =
                    if *count > pairs.len() { format!(" and {} more", count - pairs.len()) } else { String::new() };
                let how = if ratio.is_finite() {
                    format!("{:.0}x less certain along one direction (over {:.0}x)", ratio.sqrt(), bound.sqrt())
                } else {
                    "undetermined".to_string()
                };
                write!(
                    f,
                    "rests on matches another model feature explains as well: {}{more}, whose own match is \
                     rejected (swapped ids?); without them the pose is {how}",
                    named.join(", ")
                )
            }
            Suspicion::Motion { rot_deg, center, ratio, bound, frames } => write!(
                f,
                "departs from the track: {rot_deg:.2} deg and {center:.3} units from its motion model's \
                 prediction, {ratio:.1} times the spread of the last {frames} frames' departures on one axis \
                 (over {bound:.1}, the 99.9 % point): a jump the camera did not make, or mismatches the track \
                 does not continue?"
            ),
        }
    }
}

/// Innovations a track needs before its motion is tested ([`motion_departure`]).
pub const MOTION_MIN_FRAMES: usize = 5;

/// A tracked frame's departure from its motion model's prediction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Innovation {
    /// The departure of the estimate from the prediction, as
    /// [`crate::geometry::Pose::difference`] gives it (world rotation,
    /// center; the test takes its squares, so the sign is of no matter).
    pub v: crate::geometry::Vec6,
    /// How much a prediction this many frames ahead spreads, against one
    /// frame ahead (1 for one frame): the constant-velocity extrapolation's
    /// growth, ((1 + s)^2 + s^2) / 5 over s frames (the motion model
    /// carries each pose's error to the prediction by those factors).
    pub growth: f64,
    /// Its ratio to the spread when it was tested ([`motion_ratio`]; 0
    /// when it was not).
    pub ratio: f64,
}

/// The motion test of a tracked frame, a Kalman filter's innovation test
/// with the innovation spread estimated from the track itself, as an
/// adaptive filter does (Mehra 1970): the motion model's stated noise is a
/// search gate, loose on purpose, and the estimates' covariances do not
/// say how their errors run from frame to frame. On each of the 6 axes
/// (world rotation, center) the frame's innovation `v` squared is taken
/// over the past innovations' mean square (each over its growth, times
/// this one's `growth`) plus the estimate's own variance there (`cov`, a
/// frame of weaker support departs more): F(1, n) distributed, n the past
/// innovations, for a track that moves as it has. The largest axis is
/// tested at the verdicts' 0.1 % over the six (Bonferroni). Fewer than
/// [`MOTION_MIN_FRAMES`] innovations: no test.
pub fn motion_departure(now: &Innovation, cov: &Mat6, past: &[Innovation]) -> Option<Suspicion> {
    let (ratio, bound, frames) = motion_ratio(now, cov, past)?;
    (ratio > bound).then(|| Suspicion::Motion {
        rot_deg: now.v.fixed_rows::<3>(0).norm().to_degrees(),
        center: now.v.fixed_rows::<3>(3).norm(),
        ratio,
        bound,
        frames,
    })
}

/// [`motion_departure`]'s statistic: the largest axis' ratio of the
/// innovation to its spread, the bound, and the past innovations taken;
/// `None` under [`MOTION_MIN_FRAMES`].
pub fn motion_ratio(now: &Innovation, cov: &Mat6, past: &[Innovation]) -> Option<(f64, f64, usize)> {
    let n = past.len();
    if n < MOTION_MIN_FRAMES {
        return None;
    }
    let v = &now.v;
    let ratio2 = (0..6)
        .map(|j| {
            let ms = past.iter().map(|p| p.v[j] * p.v[j] / p.growth).sum::<f64>() / n as f64;
            v[j] * v[j] / (ms * now.growth + cov[(j, j)].max(0.0)).max(1e-300)
        })
        .fold(0.0, f64::max);
    // solved once per n and thread (a bisection over the incomplete beta
    // function, for every tracked frame of every variant otherwise)
    thread_local! {
        static BOUNDS: std::cell::RefCell<std::collections::HashMap<usize, f64>> = Default::default();
    }
    let bound2 = BOUNDS.with(|b| {
        *b.borrow_mut().entry(n).or_insert_with(|| crate::numeric::f_quantile(1, n, 1.0 - (1.0 - CONFIDENCE) / 6.0))
    });
    Some((ratio2.sqrt(), bound2.sqrt(), n))
}

/// The verdict of one estimate.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Verdict {
    /// Empty: `ok`.
    pub suspicions: Vec<Suspicion>,
}

impl Verdict {
    pub fn is_ok(&self) -> bool {
        self.suspicions.is_empty()
    }

    /// `ok` or `suspect: reason; reason`, as `poses.json` writes it.
    pub fn status(&self) -> String {
        if self.is_ok() {
            "ok".into()
        } else {
            let why: Vec<String> = self.suspicions.iter().map(|s| s.to_string()).collect();
            format!("suspect: {}", why.join("; "))
        }
    }

    /// The goodness-of-fit test alone failed (or passed).
    pub fn residuals_fail(&self) -> bool {
        self.suspicions.iter().any(|s| matches!(s, Suspicion::Residuals { .. }))
    }
}

/// What the verdict reads of an estimate.
pub struct Evidence<'a> {
    pub problem: &'a PoseProblem,
    pub pose: &'a crate::geometry::Pose,
    /// `A + Lambda_Q^-1` at the estimate.
    pub information: &'a Mat6,
    /// Per observation: kept (inlier), its chi-square at nominal weight and its residual rows.
    pub kept: &'a [bool],
    pub chi2: &'a [f64],
    pub rows: &'a [usize],
    /// A robust variant's inlier threshold on the normalized error `u`
    /// (the RMS of an observation's rows over their sigmas); `None` for least squares.
    pub inlier_cut: Option<f64>,
    pub prior: Option<&'a Prior>,
    /// A consensus variant's best pose outside the estimate's 99.9 % region.
    pub rival: Option<Rival>,
    /// A consensus variant's inliers that carry the pose, each tested against the others.
    pub pinned: &'a [Pinned],
    /// A robust variant's inliers that another model feature fits as well.
    pub confusion: Option<&'a Confusion>,
    /// The inliers are the best of a search over minimal samples (LMedS,
    /// MSAC), not of one descent from a start (the M-estimators).
    pub sampled: bool,
}

/// The kept observations' chi-square, residual rows and `dof = rows - 6`.
pub fn fit_statistics(e: &Evidence) -> (f64, usize, usize) {
    let (mut chi2, mut rows) = (0.0, 0usize);
    for i in 0..e.kept.len() {
        if e.kept[i] {
            chi2 += e.chi2[i];
            rows += e.rows[i];
        }
    }
    (chi2, rows, rows.saturating_sub(6))
}

/// All the tests; the verdict lists every one that failed.
pub fn assess(e: &Evidence) -> Verdict {
    let mut s = Vec::new();
    let (chi2, rows, dof) = fit_statistics(e);
    if dof == 0 {
        s.push(Suspicion::NoRedundancy { rows });
    } else if chi2 > chi_square_999(dof) {
        s.push(Suspicion::Residuals { sigma0: (chi2 / dof as f64).sqrt(), dof });
    }
    let inliers = e.kept.iter().filter(|k| **k).count();
    if let Some(cut) = e.inlier_cut {
        let sigma0 = if dof > 0 { (chi2 / dof as f64).sqrt() } else { f64::INFINITY };
        support(e, cut, inliers, sigma0, &mut s);
        if let Some((thickness, off)) = planar_consensus(e) {
            s.push(Suspicion::PlanarConsensus { inliers, thickness, off_plane_outliers: off });
        }
    }
    if let Some(ratio) = planar_support(e) {
        s.push(Suspicion::DegenerateSupport { inliers, ratio });
    }
    if let Some(p) = e.prior {
        if let Some(d) = prior_disagreement(e, p) {
            s.push(d);
        }
    }
    if let Some(a) = e.rival.and_then(ambiguity) {
        s.push(a);
    }
    if let Some(p) = pinned(e.problem, e.pinned, noise_variance(chi2, dof)) {
        s.push(p);
    }
    if let Some(c) = e.confusion.and_then(|c| confusable(e.problem, c)) {
        s.push(c);
    }
    Verdict { suspicions: s }
}

/// A rival consensus ([`Rival`]) the data cannot tell from
/// the estimate: its truncated-quadratic score is a quarter of the
/// chi-square of the two-row observations that make it, so four times the
/// gap is the likelihood-ratio statistic (-2 log) of the rival against the
/// estimate; below the 99 % point of 1 dof (6.63: the data prefer the
/// estimate by less than 28 to 1), the estimate is not preferred at 1 %.
fn ambiguity(r: Rival) -> Option<Suspicion> {
    // The distance is in the M-estimate's covariance, wider than that of
    // the difference of the two fits of one set of data (Hausman's test
    // takes the difference of their covariances): conservative, so the
    // 99 % point keeps false alarms well under 1 %.
    if r.kind == RivalKind::InliersAlone {
        return (r.distance2 > chi_square_quantile(6, 0.99)).then(|| Suspicion::OutlierPull {
            rot_deg: r.rot_deg,
            center: r.center,
            sigmas: r.distance2.sqrt(),
        });
    }
    let (lr, bound) = (4.0 * r.score_gap, chi_square_quantile(1, 0.99));
    (lr < bound).then(|| Suspicion::Ambiguous {
        lr,
        bound,
        rot_deg: r.rot_deg,
        center: r.center,
        sigmas: r.distance2.sqrt(),
    })
}

/// Confusable inliers ([`super::confusion`]) that carry the pose: without
/// them its variance along one direction is over [`CONFUSION_BOUND`]
/// times larger, or unbounded.
fn confusable(problem: &PoseProblem, c: &Confusion) -> Option<Suspicion> {
    let bound = CONFUSION_BOUND;
    if c.ratio <= bound {
        return None;
    }
    let pairs = c.pairs.iter().take(3).map(|&(i, j)| (problem.obs_id(i).to_string(), problem.obs_id(j).to_string()));
    Some(Suspicion::Confusable { pairs: pairs.collect(), count: c.pairs.len(), ratio: c.ratio, bound })
}

/// The noise the Pinned test takes, as a multiple of the stated
/// variance: the stated noise (1), unless the residuals test refutes it
/// (`chi2` past its 99.9 % point with `dof` > 0), the fit's own sigma0
/// squared then.
fn noise_variance(chi2: f64, dof: usize) -> f64 {
    if dof > 0 && chi2 > chi_square_999(dof) {
        chi2 / dof as f64
    } else {
        1.0
    }
}

/// An inlier that carries the pose, refuted by the others: its predicted
/// residual's chi-square over the 99 % point of its rows, as the rival
/// tests ([`ambiguity`]) judge the choice between two poses. At most
/// [`super::robust`]'s three challengers are tested a frame, and only those
/// that move the pose beyond its 99.9 % region, so right poses are rarely
/// flagged (the measured rates are in `docs/methods.md`). The chi-square
/// is in the fit's own noise where the residuals test refutes the stated
/// one (over `variance`, sigma0 squared then), as an externally
/// studentized residual takes the estimated scale: residuals far above the
/// stated noise make every prediction miss, and the Residuals test already
/// says so. Within that test's bound the stated noise stands: a consensus
/// a mismatch carries fits a little worse than the truth would, and that
/// is no reason to excuse it.
fn pinned(problem: &PoseProblem, tested: &[Pinned], variance: f64) -> Option<Suspicion> {
    // each at the 99 % point of its own rows; the one reported, the most
    // refuted (the largest multiple of its bound)
    let (p, stat, bound) = tested
        .iter()
        .map(|p| (p, p.stat / variance, chi_square_quantile(p.rows, 0.99)))
        .filter(|(_, stat, bound)| stat > bound)
        .max_by(|a, b| (a.1 / a.2).total_cmp(&(b.1 / b.2)))?;
    let mut ids = problem.points.iter().map(|p| &p.id).chain(problem.lines.iter().map(|l| &l.id));
    let id = ids.nth(p.obs).cloned().unwrap_or_else(|| format!("observation {}", p.obs));
    Some(Suspicion::Pinned { id, hat: p.hat, sigmas: p.shift2.sqrt(), stat, bound })
}

/// Consensus support: twice the minimal set, and more than chance. An
/// outlier lands uniformly in the image; the chance that it passes the
/// threshold is the area of its acceptance region over the image's: a disk
/// of radius `sqrt(2) cut sigma` for a point (`u` is the RMS of two
/// components), for a segment the band of that half-width about the
/// projected line, taken over the image's diagonal (one end point's
/// chance: an upper bound on both ends').
fn support(e: &Evidence, cut: f64, inliers: usize, sigma0: f64, s: &mut Vec<Suspicion>) {
    let needed = 2 * MINIMAL_SET;
    if inliers < needed {
        s.push(Suspicion::TooFewInliers { inliers, needed });
        return;
    }
    let k = &e.problem.camera;
    let area = (k.width * k.height).max(1.0);
    let diag = k.width.hypot(k.height);
    let r = |sigma: f64| std::f64::consts::SQRT_2 * cut * sigma;
    let chance: f64 =
        e.problem.points.iter().map(|p| (std::f64::consts::PI * r(p.sigma_max()).powi(2) / area).min(1.0)).sum::<f64>()
            + e.problem.lines.iter().map(|l| (2.0 * r(l.rms_sigma()) * diag / area).min(1.0)).sum::<f64>();
    // A contrario (Moisan and Stival's ORSA, AC-RANSAC in OpenMVG): the
    // search fitted its minimal sample exactly, so MINIMAL_SET inliers are
    // free; the rest must beat chance among the other observations, at the
    // level divided by the hypotheses it could have tried (up to four
    // poses from each of the C(n, 3) triples), since the best of that many
    // is what it kept.
    // An M-estimator's inliers come from one descent: one pose's bound.
    let n = e.kept.len();
    let bound = if e.sampled {
        let rest = chance * n.saturating_sub(MINIMAL_SET) as f64 / n.max(1) as f64;
        let triples = (n as f64) * (n as f64 - 1.0) * (n as f64 - 2.0) / 6.0;
        let hypotheses = (4.0 * triples).max(1.0);
        MINIMAL_SET + poisson_bound(rest, (1.0 - CONFIDENCE) / hypotheses)
    } else {
        poisson_999(chance)
    };
    if inliers <= bound {
        s.push(Suspicion::ChanceSupport { inliers, chance, bound });
    }
    near_misses(e, cut, inliers, sigma0, s);
}

/// The share of true inliers that real feature errors put past a robust
/// threshold of about 2.5 sigma, beyond the Gaussian's `exp(-cut^2)`:
/// corner and segment errors have heavier tails than a Gaussian (a
/// Student t of 3-5 dof is the usual fit; COLMAP and PoseLib cut at a
/// fixed pixel threshold for that reason). A near-miss excess within this
/// share is taken as that tail when the inliers themselves fit.
pub const HEAVY_TAIL: f64 = 0.05;

/// Rejections just past the threshold: `u` in (cut, NEAR cut]. A correct
/// fit at the stated noise puts an inlier there with probability
/// `exp(-cut^2)` (`u^2` of two rows is chi-square(2) / 2), and an outlier
/// landing uniformly with the annulus' (or band's) share of the image.
/// With the stated noise 20 times too small, the true inliers all land
/// there; with honest mismatches few do. The annulus reaches 20 cuts, so
/// that a noise understated that much still falls in it.
///
/// When the inliers fit at or under the stated noise (`sigma0 <= 1`), an
/// understated noise is not what the residuals say, and a modest excess is
/// the heavy tail of real feature errors: then the count must also pass
/// the bound with [`HEAVY_TAIL`] of the inliers added to the expectation.
/// An understated noise still fails it: the near misses then outnumber a
/// consensus that kept only the lucky few.
fn near_misses(e: &Evidence, cut: f64, inliers: usize, sigma0: f64, s: &mut Vec<Suspicion>) {
    const NEAR: f64 = 20.0;
    let k = &e.problem.camera;
    let area = (k.width * k.height).max(1.0);
    let diag = k.width.hypot(k.height);
    let np = e.problem.points.len();
    let (mut near, mut expected) = (0usize, 0.0f64);
    for i in 0..e.kept.len() {
        if e.kept[i] {
            expected += (-cut * cut).exp();
            continue;
        }
        let u = (e.chi2[i] / e.rows[i].max(1) as f64).sqrt();
        if u > cut && u <= NEAR * cut {
            near += 1;
        }
        let (sigma, r) =
            if i < np { (e.problem.points[i].sigma_max(), 0) } else { (e.problem.lines[i - np].rms_sigma(), 1) };
        let (r0, r1) = (std::f64::consts::SQRT_2 * cut * sigma, std::f64::consts::SQRT_2 * NEAR * cut * sigma);
        expected += if r == 0 {
            (std::f64::consts::PI * (r1 * r1 - r0 * r0) / area).min(1.0)
        } else {
            (2.0 * (r1 - r0) * diag / area).min(1.0)
        };
    }
    if sigma0 <= 1.0 {
        expected += HEAVY_TAIL * inliers as f64;
    }
    let bound = poisson_999(expected);
    if near > bound {
        s.push(Suspicion::NearMisses { near, expected, bound, sigma0 });
    }
}

/// A consensus on one plane (the kept points' thickness under 6 % of
/// their extent) while the observations off that plane (farther than 5
/// thicknesses and 5 % of the extent) are outliers: at least 6 of them,
/// 10 % of all, and four times as many as the kept ones off it. A plane
/// is its own mirror image, so a pose can fit it exactly in a world that
/// is point-reflected (or with the planar pose ambiguity); the rest of
/// the model is what refutes it. Measured on the Model House reflected:
/// msac's consensus is one wall at 0.3-4.2 % thickness with 91-182 of the
/// off-wall observations rejected; the true pose keeps 20-30 %.
fn planar_consensus(e: &Evidence) -> Option<(f64, usize)> {
    let np = e.problem.points.len();
    let mut kept = Vec::new();
    let mut rejected = Vec::new();
    for (i, p) in e.problem.points.iter().enumerate() {
        if e.kept[i] {
            kept.push(vec![p.xyz])
        } else {
            rejected.push(vec![p.xyz])
        }
    }
    for (i, l) in e.problem.lines.iter().enumerate() {
        if e.kept[np + i] {
            kept.push(vec![l.a, l.b])
        } else {
            rejected.push(vec![l.a, l.b])
        }
    }
    // the plane of the kept points (lines, fewer and longer, are tested against it)
    let kept_points: Vec<crate::geometry::Vec3> = kept.iter().filter(|x| x.len() == 1).flatten().copied().collect();
    let pts: Vec<crate::geometry::Vec3> =
        if kept_points.len() >= 4 { kept_points } else { kept.iter().flatten().copied().collect() };
    if pts.len() < 3 || rejected.len() < 2 * MINIMAL_SET || rejected.len() * 10 < e.kept.len() {
        return None;
    }
    let (mean, normal, thick, extent) = thin_plane(&pts)?;
    let far = (5.0 * thick).max(0.05 * extent);
    let off = |x: &Vec<crate::geometry::Vec3>| x.iter().any(|p| normal.dot(&(p - mean)).abs() > far);
    let off_rejected = rejected.iter().filter(|x| off(x)).count();
    let off_kept = kept.iter().filter(|x| off(x)).count();
    let enough = off_rejected >= 2 * MINIMAL_SET && off_rejected * 10 >= e.kept.len() && off_rejected >= 4 * off_kept;
    enough.then_some((thick / extent, off_rejected))
}

/// The plane through `pts` when they lie on one, as [`planar_consensus`]
/// and [`super::robust`]'s planar rival take it: the RMS distance from the
/// least-squares plane (the thickness) under 6 % of the RMS spread along
/// the widest direction (the extent). (Centroid, unit normal, thickness,
/// extent), or `None`.
pub(super) fn thin_plane(
    pts: &[crate::geometry::Vec3],
) -> Option<(crate::geometry::Vec3, crate::geometry::Vec3, f64, f64)> {
    let n = pts.len() as f64;
    let mean = pts.iter().sum::<crate::geometry::Vec3>() / n;
    let mut m = Mat3::zeros();
    for p in pts {
        let d = p - mean;
        m += d * d.transpose();
    }
    let eig = m.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]));
    let thick = (eig.eigenvalues[order[0]].max(0.0) / n).sqrt();
    let extent = (eig.eigenvalues[order[2]].max(0.0) / n).sqrt();
    if extent.is_nan() || extent <= 0.0 || thick >= 0.06 * extent {
        return None;
    }
    Some((mean, eig.eigenvectors.column(order[0]).into_owned(), thick, extent))
}

/// The ratio of the smallest to the middle eigenvalue of the kept rays'
/// scatter `sum b b^T` (unit bearings from the camera center to each point
/// and line end point), when it is below 1e-4: all rays in one plane
/// through the center (collinear points, or points and lines on one plane
/// seen edge-on), where the pose turns freely about that plane.
fn planar_support(e: &Evidence) -> Option<f64> {
    let c = e.pose.center();
    let mut m = Mat3::zeros();
    let mut n = 0;
    let mut add = |x: &crate::geometry::Vec3| {
        let d = x - c;
        let len = d.norm();
        if len > 0.0 && len.is_finite() {
            let b = d / len;
            m += b * b.transpose();
            n += 1;
        }
    };
    let np = e.problem.points.len();
    for (i, p) in e.problem.points.iter().enumerate() {
        if e.kept[i] {
            add(&p.xyz);
        }
    }
    for (i, l) in e.problem.lines.iter().enumerate() {
        if e.kept[np + i] {
            add(&l.a);
            add(&l.b);
        }
    }
    if n < 3 {
        return None;
    }
    let ev = crate::numeric::symmetric3_eigenvalues(&m);
    let ratio = ev[0].max(0.0) / ev[1].max(1e-300);
    (ratio < 1e-4).then_some(ratio)
}

/// The normalized innovation squared of the data against the prior. With
/// `L` the prior's information, `A` the data's (the estimate's information
/// less `L`) and `d` the estimate's departure from the prior mean, the
/// data-only estimate departs by `A^-1 (A + L) d` with covariance
/// `A^-1 + L^-1`, which gives `d^T L d + (L d)^T A^-1 (L d)` (a
/// pseudo-inverse where the data alone leave a direction free).
fn prior_disagreement(e: &Evidence, p: &Prior) -> Option<Suspicion> {
    let d = e.pose.difference(&p.mean);
    let l = &p.information;
    let a = e.information - l;
    let ld = l * d;
    let eig = nalgebra::SymmetricEigen::new(0.5 * (a + a.transpose()));
    let top = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
    let mut q = 0.0;
    for k in 0..6 {
        let lam = eig.eigenvalues[k];
        if lam > 1e-12 * top {
            q += eig.eigenvectors.column(k).dot(&ld).powi(2) / lam;
        }
    }
    let nis = d.dot(&ld) + q;
    let bound = chi_square_999(6);
    (nis.is_finite() && nis > bound).then(|| Suspicion::PriorDisagreement {
        nis,
        bound,
        rot_deg: e.pose.angle_to(&p.mean).to_degrees(),
        center: (e.pose.center() - p.mean.center()).norm(),
    })
}

/// Where a [`Rival`] comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RivalKind {
    /// A second consensus outside the estimate's 99.9 % region (the consensus's challenge, `robust::challenge`).
    Consensus,
    /// An M-estimator's inliers refitted alone (`robust::inliers_alone`; score gap 0).
    InliersAlone,
}

/// The variance ratio ([`Confusion::ratio`]) over which the pose rests on
/// the confusable matches (`estimators::confusion`): without them its standard deviation along one
/// direction grows more than tenfold (they carry over 99 % of its
/// information there), and the verdict calls it suspect. How it was chosen,
/// on the mismatch scan: docs/methods.md, Verdicts, Confusable matches.
pub const CONFUSION_BOUND: f64 = 100.0;

/// The confusable inliers of an estimate (`estimators::confusion`) and how
/// much of its information they carry.
#[derive(Clone, Debug, PartialEq)]
pub struct Confusion {
    /// (inlier, the rejected observation whose model feature it also fits),
    /// observations indexed points first, then lines.
    pub pairs: Vec<(usize, usize)>,
    /// The largest ratio of the pose's variance without the confusable
    /// inliers to its variance with them, over all directions (the largest
    /// generalized eigenvalue of the information with them against without);
    /// infinite when the others leave the pose undetermined.
    pub ratio: f64,
}

/// A second pose the estimate's own data support, and how far it lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rival {
    pub kind: RivalKind,
    /// Its consensus score (truncated quadratic at the cut) less the estimate's, at least 0.
    pub score_gap: f64,
    /// Its squared Mahalanobis distance from the estimate in the estimate's covariance (6 dof).
    pub distance2: f64,
    pub rot_deg: f64,
    pub center: f64,
    /// The rival pose itself (the front end verifies it as a second hypothesis).
    pub pose: crate::geometry::Pose,
}

/// An inlier of a consensus tested against the others, where leaving it
/// out moves the pose beyond the estimate's 99.9 % region: its residual
/// at the others' least-squares pose, as a chi-square in its rows' noise
/// plus that pose's covariance carried into them (the predicted residual
/// of deleting it; Belsley, Kuh and Welsch). An inlier of high leverage
/// fits itself: its own residual is small whatever it is, and only the
/// others can check it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinned {
    /// The observation (points first, then lines).
    pub obs: usize,
    /// Its leverage in the estimate.
    pub hat: f64,
    /// Its chi-square at the others' pose, in the stated noise.
    pub stat: f64,
    /// Its residual rows (the chi-square's dof).
    pub rows: usize,
    /// How far leaving it out moves the pose: the squared Mahalanobis
    /// distance in the estimate's information (6 dof).
    pub shift2: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pinned inlier is suspect only past the 99 % point of its rows'
    /// chi-square (9.21 for 2 rows), in the fit's own variance when the
    /// residuals test refutes the stated noise, named by its id, with the
    /// shift it carries in sigmas; at or under the point it is not. Of
    /// several, each is judged at its own rows' point and the one named is
    /// the most refuted for its rows: a point's 18 (2 rows, 1.95x its 9.21)
    /// over two lines' 24 (4 rows, 1.81x their 13.28).
    /// The motion test's bound is the F(1, n) point at 0.1 % over six
    /// axes: past innovations of spread 2 on every axis (n = 10: the bound
    /// is 5.83 times the spread), a departure on one axis just under and
    /// just over it; the estimate's own variance and the prediction's
    /// growth widen the spread as they say, and past departures count per
    /// their own growth; under 5 innovations, no test.
    #[test]
    fn a_departure_from_the_track_is_judged_on_its_axis() {
        use crate::geometry::Vec6;
        let past: Vec<Innovation> = (0..10)
            .map(|k| Innovation { v: Vec6::repeat(if k % 2 == 0 { 2.0 } else { -2.0 }), growth: 1.0, ratio: 0.0 })
            .collect();
        let bound = crate::numeric::f_quantile(1, 10, 1.0 - 0.001 / 6.0).sqrt();
        assert!((bound - 5.83).abs() < 0.01, "{bound}");
        let at = |x: f64, axis: usize, growth: f64, var: f64| {
            let mut v = Vec6::zeros();
            v[axis] = x;
            motion_departure(&Innovation { v, growth, ratio: 0.0 }, &(Mat6::identity() * var), &past)
        };
        for axis in 0..6 {
            assert!(at(2.0 * bound * 0.99, axis, 1.0, 0.0).is_none());
            match at(2.0 * bound * 1.01, axis, 1.0, 0.0) {
                Some(Suspicion::Motion { ratio, bound: b, frames: 10, .. }) => {
                    assert!((ratio - 1.01 * bound).abs() < 1e-6 && (b - bound).abs() < 1e-9, "{ratio} {b}")
                }
                other => panic!("axis {axis}: {other:?}"),
            }
        }
        // past departures predicted twice as far (growth 4) and twice as
        // large are the same spread a frame ahead
        let far: Vec<Innovation> = past.iter().map(|p| Innovation { v: p.v * 2.0, growth: 4.0, ratio: 0.0 }).collect();
        let mut v = Vec6::zeros();
        v[2] = 2.0 * bound * 1.01;
        let once = Innovation { v, growth: 1.0, ratio: 0.0 };
        assert!(motion_departure(&once, &Mat6::zeros(), &far).is_some());
        v[2] = 2.0 * bound * 0.99;
        assert!(motion_departure(&Innovation { v, ..once }, &Mat6::zeros(), &far).is_none());
        // growth 4 doubles the spread; an own variance of 12 does too (4 + 12 = 16)
        assert!(at(4.0 * bound * 0.99, 4, 4.0, 0.0).is_none() && at(4.0 * bound * 1.01, 4, 4.0, 0.0).is_some());
        assert!(at(4.0 * bound * 0.99, 1, 1.0, 12.0).is_none() && at(4.0 * bound * 1.01, 1, 1.0, 12.0).is_some());
        let v = Vec6::new(0.0, 0.0, 1.0, 0.0, 100.0, 0.0);
        assert_eq!(motion_departure(&Innovation { v, growth: 1.0, ratio: 0.0 }, &Mat6::zeros(), &past[..4]), None);
        match motion_departure(&Innovation { v, growth: 1.0, ratio: 0.0 }, &Mat6::zeros(), &past[..5]) {
            Some(Suspicion::Motion { rot_deg, center, frames: 5, .. }) => {
                assert!((rot_deg - 1f64.to_degrees()).abs() < 1e-9 && (center - 100.0).abs() < 1e-9)
            }
            other => panic!("{other:?}"),
        }
    }

    /// Confusable inliers make the pose suspect only when they carry it:
    /// over the bound's variance ratio (100: tenfold in standard deviation)
    /// or where the others leave it undetermined, and the reason names the
    /// pairs (inlier, then the feature it also fits).
    #[test]
    fn confusable_inliers_are_suspect_only_past_the_bound() {
        use super::{Confusion, CONFUSION_BOUND as BOUND};
        let mut problem = PoseProblem::new(crate::geometry::Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0));
        for id in ["lamp1", "lamp3"] {
            problem.points.push(super::super::PointCorrespondence {
                id: id.into(),
                xyz: crate::geometry::Vec3::zeros(),
                uv: crate::geometry::Vec2::zeros(),
                sigma: 1.0,
                model_cov: None,
                cov: None,
            });
        }
        let at = |ratio: f64| confusable(&problem, &Confusion { pairs: vec![(0, 1)], ratio });
        assert!(at(0.99 * BOUND).is_none());
        match at(1.01 * BOUND) {
            Some(s @ Suspicion::Confusable { .. }) => {
                let text = s.to_string();
                assert!(text.contains("lamp1 fits lamp3") && text.contains("10x less certain"), "{text}");
            }
            other => panic!("{other:?}"),
        }
        let undetermined = at(f64::INFINITY).unwrap().to_string();
        assert!(undetermined.ends_with("undetermined"), "{undetermined}");
    }

    #[test]
    fn a_pinned_inlier_is_judged_at_the_99_percent_point() {
        use crate::estimators::LineCorrespondence;
        use crate::geometry::{Intrinsics, Segment, Vec2, Vec3};
        let mut problem = PoseProblem::new(Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0));
        for id in ["pole", "post"] {
            problem.lines.push(LineCorrespondence {
                id: id.into(),
                a: Vec3::zeros(),
                b: Vec3::z(),
                segment: Segment::new(Vec2::zeros(), Vec2::new(0.0, 10.0)),
                sigma: 1.0,
                end_sigma: None,
                model_cov: None,
            });
        }
        let test = |obs: usize, stat: f64, rows: usize| Pinned { obs, hat: 0.9, stat, rows, shift2: 100.0 };
        let at = |stat: f64, variance: f64| pinned(&problem, &[test(0, stat, 2)], variance);
        assert!(at(9.2, 1.0).is_none());
        // at the point itself, not yet
        assert!(at(chi_square_quantile(2, 0.99), 1.0).is_none());
        assert!(pinned(&problem, &[], 1.0).is_none());
        // in the fit's own noise: residuals 2x the stated noise take 4x the chi-square
        assert!(at(4.0 * 9.2, 4.0).is_none());
        assert!(at(4.0 * 9.3, 4.0).is_some());
        match at(9.3, 1.0) {
            Some(Suspicion::Pinned { id, sigmas, bound, .. }) => {
                assert_eq!(id, "pole");
                assert!((sigmas - 10.0).abs() < 1e-12 && (bound - 9.2103).abs() < 1e-3, "{sigmas} {bound}");
            }
            other => panic!("{other:?}"),
        }
        let named = |tested: &[Pinned]| match pinned(&problem, tested, 1.0) {
            Some(Suspicion::Pinned { id, stat, bound, .. }) => (id, stat, bound),
            other => panic!("{other:?}"),
        };
        // one under its point beside one over it: the one over is named, whatever the order
        assert_eq!(named(&[test(0, 5.0, 2), test(1, 9.3, 2)]).0, "post");
        assert_eq!(named(&[test(1, 9.3, 2), test(0, 5.0, 2)]).0, "post");
        for tested in [[test(1, 24.0, 4), test(0, 18.0, 2)], [test(0, 18.0, 2), test(1, 24.0, 4)]] {
            let (id, stat, bound) = named(&tested);
            assert!(id == "pole" && stat == 18.0 && (bound - 9.2103).abs() < 1e-3, "{id} {stat} {bound}");
        }
    }

    /// The Pinned test's noise: the stated one within the residuals test's
    /// bound (sigma0 0.5 or 1.2 over 40 dof: 1, not 0.25 or 1.44), the
    /// fit's own past it (sigma0 3 over 40 dof: 9), and the stated one
    /// where there is no redundancy to estimate another.
    #[test]
    fn the_pinned_test_takes_the_fits_noise_only_past_the_residuals_bound() {
        assert!(chi_square_999(40) > 1.44 * 40.0 && chi_square_999(40) < 9.0 * 40.0);
        assert_eq!(noise_variance(0.25 * 40.0, 40), 1.0);
        assert_eq!(noise_variance(1.44 * 40.0, 40), 1.0);
        assert!((noise_variance(9.0 * 40.0, 40) - 9.0).abs() < 1e-12);
        assert_eq!(noise_variance(100.0, 0), 1.0);
        // at the bound itself the residuals test has not fired (it takes `>`)
        assert_eq!(noise_variance(chi_square_999(40), 40), 1.0);
    }

    /// The residuals' factor is shown to one decimal under 10 and whole
    /// from 10 (the reason text, beside sigma0 to two decimals).
    #[test]
    fn the_residuals_factor_is_whole_from_ten() {
        let text = |sigma0: f64| Suspicion::Residuals { sigma0, dof: 40 }.to_string();
        assert!(text(3.04).starts_with("residuals 3.0x the stated noise (sigma0 3.04"), "{}", text(3.04));
        assert!(text(10.0).starts_with("residuals 10x "), "{}", text(10.0));
        assert!(text(12.3).starts_with("residuals 12x "), "{}", text(12.3));
    }

    #[test]
    fn chi_square_points_match_tables() {
        // tabulated 99.9 % points (to the tables' 5 digits): 1 dof 10.828,
        // 2 dof 13.816 (exactly -2 ln 0.001 = 13.8155), 3 dof 16.266, 6 dof 22.458, 100 dof 149.449
        for (dof, table, tol) in
            [(1, 10.828, 1e-4), (2, 13.8155, 1e-4), (3, 16.266, 1e-4), (6, 22.458, 1e-4), (100, 149.449, 1e-4)]
        {
            let got = chi_square_999(dof);
            assert!((got / table - 1.0).abs() < tol, "dof {dof}: {got} against {table}");
        }
    }

    /// The incomplete gamma function in both of its branches (the series
    /// below a + 1, the continued fraction above) against the closed form
    /// for integer a, `P(k, x) = 1 - exp(-x) sum_{j<k} x^j / j!`, to 1e-12;
    /// and quantiles away from 99.9 % (the bisection below the series'
    /// branch) against closed forms: 2 dof at p is `-2 ln(1 - p)`, 1 dof at
    /// 95 % is 3.841459 (tables).
    #[test]
    fn the_incomplete_gamma_matches_closed_forms() {
        for k in [1usize, 2, 3, 5, 10] {
            for x in [0.05, 0.5, 1.0, 1.9, 2.5, 4.0, 8.0, 15.0, 30.0] {
                let (mut term, mut sum) = (1.0f64, 0.0f64);
                for j in 0..k {
                    if j > 0 {
                        term *= x / j as f64;
                    }
                    sum += term;
                }
                let want = 1.0 - (-x).exp() * sum;
                let got = gamma_p(k as f64, x);
                assert!((got - want).abs() < 1e-12, "P({k}, {x}) = {got}, not {want}");
            }
        }
        assert_eq!(gamma_p(2.0, 0.0), 0.0);
        for p in [0.01, 0.5, 0.9, 0.999] {
            let want = -2.0 * (1.0f64 - p).ln();
            let got = chi_square_quantile(2, p);
            assert!((got / want - 1.0).abs() < 1e-8, "2 dof at {p}: {got} against {want}");
        }
        assert!((chi_square_quantile(1, 0.95) - 3.841459).abs() < 1e-5);
    }

    /// Past mu of about 745 `exp(-mu)` underflows: the bound, summed in
    /// log space, equals the exact quantile (its cdf summed from 0) at 800,
    /// 2000, 10000 and a million (its span of terms must reach 3.09 sigma past the mean); and an
    /// expectation that is not a finite positive number bounds nothing.
    #[test]
    fn poisson_bound_holds_past_the_underflow() {
        for mu in [800.0f64, 2000.0, 10_000.0, 1e6] {
            let (mut cdf, mut k) = (0.0f64, 0usize);
            loop {
                cdf += (-mu + k as f64 * mu.ln() - crate::numeric::ln_gamma(k as f64 + 1.0)).exp();
                if 1.0 - cdf < 1e-3 {
                    break;
                }
                k += 1;
            }
            assert_eq!(poisson_999(mu), k, "mu {mu}");
        }
        for mu in [f64::INFINITY, f64::NAN, -3.0, 0.0] {
            assert_eq!(poisson_999(mu), 0, "mu {mu}");
        }
    }

    /// The support test's edges: exactly twice the minimal set (6) is
    /// enough; and the chance expectation is the acceptance disks' share of
    /// the image at the points' own sigma (2.5 px here, so the disk's radius
    /// is sqrt(2) cut sigma, not cut alone): 20 points at a cut of 30 expect
    /// 20 pi (sqrt(2) 30 2.5)^2 / (640 480) = 2.30, to 1e-12.
    #[test]
    fn support_counts_at_its_edges() {
        let problem = problem_of(&scatter());
        let six: Vec<bool> = (0..20).map(|i| [0, 3, 7, 11, 13, 19].contains(&i)).collect();
        let v = judge(&problem, &six, &[2.0; 20], Some(2.47));
        assert!(!has(&v, |s| matches!(s, Suspicion::TooFewInliers { .. })), "{}", v.status());
        let mut wide = problem_of(&scatter());
        for p in &mut wide.points {
            p.sigma = 2.5;
        }
        let seven: Vec<bool> = (0..20).map(|i| i < 7).collect();
        let v = judge(&wide, &seven, &[2.0; 20], Some(30.0));
        let want = 20.0 * std::f64::consts::PI * (std::f64::consts::SQRT_2 * 30.0 * 2.5f64).powi(2) / (640.0 * 480.0);
        let chance = v.suspicions.iter().find_map(|s| match s {
            Suspicion::ChanceSupport { chance, .. } => Some(*chance),
            _ => None,
        });
        assert!(chance.is_some_and(|c| (c - want).abs() < 1e-12 * want), "{chance:?} against {want}: {}", v.status());
        // and two lines add their bands, 2 r diag / area each (r as for a point)
        push_two_lines(&mut wide, 2.5);
        let seven: Vec<bool> = (0..22).map(|i| i < 7).collect();
        let v = judge(&wide, &seven, &[2.0; 22], Some(30.0));
        let r = std::f64::consts::SQRT_2 * 30.0 * 2.5;
        let want = want + 2.0 * 2.0 * r * 640.0f64.hypot(480.0) / (640.0 * 480.0);
        let chance = v.suspicions.iter().find_map(|s| match s {
            Suspicion::ChanceSupport { chance, .. } => Some(*chance),
            _ => None,
        });
        assert!(chance.is_some_and(|c| (c - want).abs() < 1e-12 * want), "{chance:?} against {want}: {}", v.status());
    }

    /// Large dof (a frame of 850 point observations has 1694): the quantile
    /// against the Wilson-Hilferty approximation, which is within 1e-4
    /// relative at 1000 dof and better beyond (z = 3.0902 at 99.9 %): the
    /// bisection's bracket must hold the quantile however many rows.
    #[test]
    fn chi_square_points_hold_at_many_dof() {
        for dof in [1000usize, 1694, 10_000, 100_000] {
            let k = dof as f64;
            let c = 2.0 / (9.0 * k);
            let wh = k * (1.0 - c + 3.0902 * c.sqrt()).powi(3);
            let got = chi_square_999(dof);
            assert!((got / wh - 1.0).abs() < 2e-4, "dof {dof}: {got} against {wh}");
        }
    }

    /// A consensus of fewer than twice the minimal set is suspect however
    /// well it fits; with every observation kept it is not (the control);
    /// and a consensus no larger than chance at a wide threshold is suspect.
    #[test]
    fn consensus_support_is_tested() {
        use crate::estimators::PointCorrespondence;
        use crate::geometry::{Intrinsics, Pose, Vec2, Vec3};
        let mut problem = PoseProblem::new(Intrinsics::new(512.0, 484.0, 1200.0, 1200.0, 256.0, 242.0));
        for i in 0..20 {
            let xyz = Vec3::new((i % 5) as f64 - 2.0, (i / 5) as f64 - 1.5, 10.0 + (i % 3) as f64);
            problem.points.push(PointCorrespondence {
                id: format!("p{i}"),
                xyz,
                uv: Vec2::zeros(),
                sigma: 1.0,
                model_cov: None,
                cov: None,
            });
        }
        let (pose, info) = (Pose::identity(), Mat6::identity());
        let (chi2, rows) = (vec![2.0; 20], vec![2; 20]);
        let judge = |kept: &[bool], cut: f64| {
            assess(&Evidence {
                problem: &problem,
                pose: &pose,
                information: &info,
                kept,
                chi2: &chi2,
                rows: &rows,
                inlier_cut: Some(cut),
                prior: None,
                rival: None,
                pinned: &[],
                confusion: None,
                sampled: true,
            })
        };
        let five: Vec<bool> = (0..20).map(|i| i < 5).collect();
        let v = judge(&five, 2.47);
        assert!(v.suspicions.contains(&Suspicion::TooFewInliers { inliers: 5, needed: 6 }), "{}", v.status());
        assert!(judge(&[true; 20], 2.47).is_ok());
        // at a threshold of 60 sigma a point's acceptance disk covers 9 % of
        // the image: 20 points give 1.8 by chance, so 7 inliers are no evidence
        let seven: Vec<bool> = (0..20).map(|i| i < 7).collect();
        let v = judge(&seven, 60.0);
        assert!(
            v.suspicions.iter().any(|s| matches!(s, Suspicion::ChanceSupport { inliers: 7, .. })),
            "{}",
            v.status()
        );
        assert!(judge(&seven, 2.47).is_ok(), "{}", judge(&seven, 2.47).status());
        // a contrario: at a cut of 20 sigma one pose gets 0.20 inliers by
        // chance (its own 99.9 % bound: 3), but the search's 4 C(20, 3)
        // hypotheses and its minimal sample's 3 free inliers put the bound
        // at 8: eight inliers are suspect, nine are not
        let chance_of = |k: usize| {
            let kept: Vec<bool> = (0..20).map(|i| i < k).collect();
            judge(&kept, 20.0).suspicions.iter().any(|s| matches!(s, Suspicion::ChanceSupport { bound: 8, .. }))
        };
        assert_eq!(poisson_999(20.0 * 2.0 * std::f64::consts::PI * 400.0 / (512.0 * 484.0)), 3);
        assert!(chance_of(8), "eight inliers at a 20 sigma cut pass the search's bound");
        assert!(!chance_of(9), "nine inliers at a 20 sigma cut fail it");
        // ten inliers and ten rejections: just past the cut (u = 3, a noise
        // understated) is suspect; far past it (u = 200, mismatches) is not
        let ten: Vec<bool> = (0..20).map(|i| i < 10).collect();
        for (u, suspect) in [(3.0, true), (200.0, false)] {
            let chi2: Vec<f64> = (0..20).map(|i| if i < 10 { 2.0 } else { 2.0 * u * u }).collect();
            let v = assess(&Evidence {
                problem: &problem,
                pose: &pose,
                information: &info,
                kept: &ten,
                chi2: &chi2,
                rows: &rows,
                inlier_cut: Some(2.47),
                prior: None,
                rival: None,
                pinned: &[],
                confusion: None,
                sampled: true,
            });
            let near = v.suspicions.iter().any(|s| matches!(s, Suspicion::NearMisses { near: 10, .. }));
            assert_eq!(near, suspect, "u = {u}: {}", v.status());
        }
    }

    #[test]
    fn poisson_bound_is_the_999_quantile() {
        // P(X > k) for Poisson(mu), summed directly
        let tail = |mu: f64, k: usize| {
            let mut pmf = (-mu).exp();
            let mut cdf = pmf;
            for j in 1..=k {
                pmf *= mu / j as f64;
                cdf += pmf;
            }
            1.0 - cdf
        };
        for mu in [0.01, 0.5, 3.0, 20.0] {
            let k = poisson_999(mu);
            assert!(tail(mu, k) < 1e-3, "mu {mu}: k {k}");
            assert!(k == 0 || tail(mu, k - 1) >= 1e-3, "mu {mu}: k {k} is not the smallest");
        }
        assert_eq!(poisson_999(0.0), 0);
    }

    use crate::estimators::PointCorrespondence;
    use crate::geometry::{Intrinsics, Pose, Vec2, Vec3, Vec6};

    fn problem_of(xyz: &[Vec3]) -> PoseProblem {
        let mut problem = PoseProblem::new(Intrinsics::new(640.0, 480.0, 800.0, 800.0, 320.0, 240.0));
        for (i, x) in xyz.iter().enumerate() {
            problem.points.push(PointCorrespondence {
                id: format!("p{i}"),
                xyz: *x,
                uv: Vec2::zeros(),
                sigma: 1.0,
                model_cov: None,
                cov: None,
            });
        }
        problem
    }

    /// A 3-D scatter in front of the identity camera: 20 points 8-12 units away.
    fn scatter() -> Vec<Vec3> {
        (0..20).map(|i| Vec3::new((i % 5) as f64 - 2.0, (i / 5) as f64 - 1.5, 8.0 + (i % 3) as f64 * 2.0)).collect()
    }

    fn judge(problem: &PoseProblem, kept: &[bool], chi2: &[f64], cut: Option<f64>) -> Verdict {
        let rows = vec![2; kept.len()];
        let (pose, info) = (Pose::identity(), Mat6::identity());
        let e = Evidence {
            problem,
            pose: &pose,
            information: &info,
            kept,
            chi2,
            rows: &rows,
            inlier_cut: cut,
            prior: None,
            rival: None,
            pinned: &[],
            confusion: None,
            sampled: true,
        };
        assess(&e)
    }

    /// The verdict of 20 well-fitting points at `pose` whose data carry the
    /// information `a`, with `prior`.
    fn judge_prior(problem: &PoseProblem, pose: &Pose, a: &Mat6, prior: Prior) -> Verdict {
        let info = a + prior.information;
        let (kept, chi2, rows) = ([true; 20], [2.0; 20], [2; 20]);
        assess(&Evidence {
            problem,
            pose,
            information: &info,
            kept: &kept,
            chi2: &chi2,
            rows: &rows,
            inlier_cut: None,
            prior: Some(&prior),
            rival: None,
            pinned: &[],
            confusion: None,
            sampled: true,
        })
    }

    /// Two model lines with one image segment each, at `sigma`.
    fn push_two_lines(problem: &mut PoseProblem, sigma: f64) {
        for i in 0..2 {
            let (a, b) = (Vec3::new(-2.0, 1.0 + i as f64, 9.0), Vec3::new(2.0, 1.5 + i as f64, 11.0));
            problem.lines.push(crate::estimators::LineCorrespondence {
                id: format!("l{i}"),
                a,
                b,
                segment: crate::geometry::Segment::new(Vec2::new(10.0, 10.0), Vec2::new(200.0, 40.0)),
                sigma,
                end_sigma: None,
                model_cov: None,
            });
        }
    }

    fn has(v: &Verdict, kind: fn(&Suspicion) -> bool) -> bool {
        v.suspicions.iter().any(kind)
    }

    /// The goodness-of-fit test: 20 points of 2 rows (34 dof, 99.9 % point
    /// 65.2) at u = 1 (chi-square 40) pass; at u = 1.5 (chi-square 90,
    /// sigma0 sqrt(90 / 34) = 1.627) they fail with that sigma0. Just under
    /// and just over the 99.9 % point decide as it does.
    #[test]
    fn the_fit_is_tested_at_its_999_point() {
        let problem = problem_of(&scatter());
        let all = [true; 20];
        assert!(judge(&problem, &all, &[2.0; 20], None).is_ok());
        let v = judge(&problem, &all, &[4.5; 20], None);
        let s0 = v.suspicions.iter().find_map(|s| match s {
            Suspicion::Residuals { sigma0, dof: 34 } => Some(*sigma0),
            _ => None,
        });
        assert!(s0.is_some_and(|s| (s - (90.0f64 / 34.0).sqrt()).abs() < 1e-12), "{}", v.status());
        assert!(v.status().contains("sigma0 1.63, dof 34"), "{}", v.status());
        let point = chi_square_999(34);
        assert!(judge(&problem, &all, &[0.999 * point / 20.0; 20], None).is_ok());
        assert!(judge(&problem, &all, &[1.001 * point / 20.0; 20], None).residuals_fail());
        // rejected observations do not count: 10 kept at u = 1, 10 rejected far off
        let half: Vec<bool> = (0..20).map(|i| i < 10).collect();
        let chi2: Vec<f64> = (0..20).map(|i| if i < 10 { 2.0 } else { 1e6 }).collect();
        assert!(!judge(&problem, &half, &chi2, None).residuals_fail());
        assert_eq!(
            fit_statistics(&Evidence {
                problem: &problem,
                pose: &Pose::identity(),
                information: &Mat6::identity(),
                kept: &half,
                chi2: &chi2,
                rows: &[2; 20],
                inlier_cut: None,
                prior: None,
                rival: None,
                pinned: &[],
                confusion: None,
                sampled: true,
            }),
            (20.0, 20, 14)
        );
    }

    /// Three points of two rows are six rows for six parameters: nothing
    /// checks the fit, however large the residuals; four are not.
    #[test]
    fn no_redundancy_is_named() {
        let problem = problem_of(&scatter());
        let three: Vec<bool> = (0..20).map(|i| [0, 7, 13].contains(&i)).collect();
        let v = judge(&problem, &three, &[50.0; 20], None);
        assert_eq!(v.suspicions, vec![Suspicion::NoRedundancy { rows: 6 }], "{}", v.status());
        let four: Vec<bool> = (0..20).map(|i| [0, 7, 13, 19].contains(&i)).collect();
        let v = judge(&problem, &four, &[2.0; 20], None);
        assert!(v.is_ok(), "{}", v.status());
    }

    /// Kept points on a plane through the camera center (here y = 0.3 z)
    /// are degenerate support whatever their fit; the same points lifted
    /// off it by a unit are not; two points are too few to judge.
    #[test]
    fn support_on_a_plane_through_the_center_is_degenerate() {
        let flat: Vec<Vec3> = scatter().iter().map(|p| Vec3::new(p.x, 0.3 * p.z, p.z)).collect();
        let v = judge(&problem_of(&flat), &[true; 20], &[2.0; 20], None);
        assert!(has(&v, |s| matches!(s, Suspicion::DegenerateSupport { inliers: 20, ratio } if *ratio < 1e-10)));
        assert_eq!(v.suspicions.len(), 1, "{}", v.status());
        let lifted: Vec<Vec3> = flat.iter().enumerate().map(|(i, p)| p + Vec3::y() * ((i % 3) as f64 - 1.0)).collect();
        let v = judge(&problem_of(&lifted), &[true; 20], &[2.0; 20], None);
        assert!(v.is_ok(), "{}", v.status());
        // the plane is the kept points': rejected ones off it do not lift it
        let mixed: Vec<Vec3> = (0..20).map(|i| if i < 14 { flat[i] } else { lifted[i] }).collect();
        let kept: Vec<bool> = (0..20).map(|i| i < 14).collect();
        let chi2: Vec<f64> = (0..20).map(|i| if i < 14 { 2.0 } else { 1e8 }).collect();
        let v = judge(&problem_of(&mixed), &kept, &chi2, None);
        assert!(has(&v, |s| matches!(s, Suspicion::DegenerateSupport { inliers: 14, .. })), "{}", v.status());
    }

    /// A robust consensus on one plane (z = 10) with every observation off
    /// it rejected is a planar consensus; the controls: the off-plane
    /// observations kept as well, or the rejected ones on the plane too.
    #[test]
    fn a_planar_consensus_refuted_off_its_plane_is_named() {
        let mut xyz: Vec<Vec3> = (0..12).map(|i| Vec3::new((i % 4) as f64 - 1.5, (i / 4) as f64 - 1.0, 10.0)).collect();
        xyz.extend((0..8).map(|i| Vec3::new((i % 4) as f64 - 1.5, (i / 4) as f64 - 0.5, 13.0 + i as f64 * 0.5)));
        let kept: Vec<bool> = (0..20).map(|i| i < 12).collect();
        let chi2: Vec<f64> = (0..20).map(|i| if i < 12 { 2.0 } else { 2.0 * 500.0f64.powi(2) }).collect();
        let v = judge(&problem_of(&xyz), &kept, &chi2, Some(2.47));
        assert!(
            has(&v, |s| matches!(s, Suspicion::PlanarConsensus { inliers: 12, off_plane_outliers: 8, thickness }
                if *thickness < 1e-9)),
            "{}",
            v.status()
        );
        assert_eq!(v.suspicions.len(), 1, "{}", v.status());
        assert!(judge(&problem_of(&xyz), &[true; 20], &[2.0; 20], Some(2.47)).is_ok());
        let on_plane: Vec<Vec3> = xyz.iter().map(|p| Vec3::new(p.x + 5.0, p.y, 10.0)).collect();
        let v = judge(&problem_of(&on_plane), &kept, &chi2, Some(2.47));
        assert!(v.is_ok(), "{}", v.status());
        // least squares has no consensus to judge
        assert!(judge(&problem_of(&xyz), &kept, &chi2, None).is_ok());
    }

    /// Line `i` from `a` to `b` (its measured segment is not looked at here).
    fn line(a: Vec3, b: Vec3, i: usize) -> crate::estimators::LineCorrespondence {
        let segment = crate::geometry::Segment::new(Vec2::zeros(), Vec2::new(10.0, 0.0));
        crate::estimators::LineCorrespondence {
            id: format!("l{i}"),
            a,
            b,
            segment,
            sigma: 1.0,
            model_cov: None,
            end_sigma: None,
        }
    }

    /// A planar consensus with lines: the plane is the kept points' (12 on
    /// z = 10); the kept lines are tested against it, not fitted (kept lines
    /// off it, whose ends span a solid, so that a plane fitted to them is no
    /// plane), and the eight rejected lines off it refute it, while they are
    /// at least four times the kept ones off it: two kept off it are a
    /// planar consensus, three are not. (Each line's kept flag is its own,
    /// after the points'.)
    #[test]
    fn a_planar_consensus_is_the_kept_points_plane_with_lines_tested_against_it() {
        let pts: Vec<Vec3> = (0..12).map(|i| Vec3::new((i % 4) as f64 - 1.5, (i / 4) as f64 - 1.0, 10.0)).collect();
        let off_kept = [
            (Vec3::new(0.0, 0.0, 11.0), Vec3::new(1.0, 0.0, 12.0)),
            (Vec3::new(0.0, 1.0, 12.5), Vec3::new(-1.0, 0.0, 11.5)),
            (Vec3::new(1.0, 1.0, 11.0), Vec3::new(0.0, -1.0, 12.0)),
        ];
        let planar = |n_kept_lines: usize| {
            let mut problem = problem_of(&pts);
            for (i, (a, b)) in off_kept.iter().take(n_kept_lines).enumerate() {
                problem.lines.push(line(*a, *b, i));
            }
            for i in 0..8 {
                let (x, z) = ((i % 4) as f64 - 1.5, 13.0 + i as f64 * 0.5);
                problem.lines.push(line(Vec3::new(x, -0.5, z), Vec3::new(x, 0.5, z + 0.3), n_kept_lines + i));
            }
            let (n, k) = (12 + n_kept_lines + 8, 12 + n_kept_lines);
            let kept: Vec<bool> = (0..n).map(|i| i < k).collect();
            let chi2: Vec<f64> = (0..n).map(|i| if i < k { 2.0 } else { 2.0 * 500.0f64.powi(2) }).collect();
            let v = judge(&problem, &kept, &chi2, Some(2.47));
            let found = v.suspicions.iter().find_map(|s| match s {
                Suspicion::PlanarConsensus { off_plane_outliers, thickness, .. } => {
                    Some((*off_plane_outliers, *thickness))
                }
                _ => None,
            });
            (found, v.status())
        };
        let (two, status) = planar(2);
        assert!(two.is_some_and(|(off, t)| off == 8 && t < 1e-9), "{status}");
        let (three, status) = planar(3);
        assert!(three.is_none(), "{status}");
    }

    /// The plane's thickness, reported over its extent: 12 points on a 4 x 3
    /// grid at z = 10 +- d (signs uncorrelated with x and y), so that the
    /// thickness is d exactly and the extent sqrt(15 / 12) = 1.118; a plane
    /// is thinner than 6 % of its extent (d = 0.06 is one, d = 0.07 is not);
    /// three kept points are a plane (any three are), two are none.
    #[test]
    fn a_planar_consensus_reports_its_thickness_and_needs_three_points() {
        let sign = |i: usize| if i % 4 == 0 || i % 4 == 3 { 1.0 } else { -1.0 };
        let thickness = |d: f64, k: usize| {
            let mut xyz: Vec<Vec3> =
                (0..12).map(|i| Vec3::new((i % 4) as f64 - 1.5, (i / 4) as f64 - 1.0, 10.0 + d * sign(i))).collect();
            xyz.extend((0..8).map(|i| Vec3::new((i % 4) as f64 - 1.5, (i / 4) as f64 - 0.5, 13.0 + i as f64 * 0.5)));
            let chi2: Vec<f64> = (0..20).map(|i| if i < k { 2.0 } else { 2.0 * 500.0f64.powi(2) }).collect();
            let kept: Vec<bool> = (0..20).map(|i| i < k).collect();
            let v = judge(&problem_of(&xyz), &kept, &chi2, Some(2.47));
            v.suspicions.iter().find_map(|s| match s {
                Suspicion::PlanarConsensus { thickness, .. } => Some(*thickness),
                _ => None,
            })
        };
        let extent = (15.0f64 / 12.0).sqrt();
        for d in [0.01, 0.06] {
            let t = thickness(d, 12);
            assert!(t.is_some_and(|t| (t - d / extent).abs() < 1e-12), "d = {d}: {t:?} against {}", d / extent);
        }
        assert!(thickness(0.07, 12).is_none(), "0.07 is over 6 % of the extent");
        assert!(thickness(0.01, 3).is_some(), "three kept points");
        assert!(thickness(0.01, 2).is_none(), "two kept points");
        // five off-plane outliers are too few (six needed), though they are
        // over 10 % of the observations and none of the kept is off the plane
        let mut xyz: Vec<Vec3> =
            (0..12).map(|i| Vec3::new((i % 4) as f64 - 1.5, (i / 4) as f64 - 1.0, 10.0 + 0.01 * sign(i))).collect();
        xyz.extend(
            (0..8).map(|i| Vec3::new((i % 4) as f64 - 1.5, (i / 4) as f64 - 0.5, if i < 3 { 10.0 } else { 14.0 })),
        );
        let kept: Vec<bool> = (0..20).map(|i| i < 12).collect();
        let chi2: Vec<f64> = (0..20).map(|i| if i < 12 { 2.0 } else { 2.0 * 500.0f64.powi(2) }).collect();
        let v = judge(&problem_of(&xyz), &kept, &chi2, Some(2.47));
        assert!(!has(&v, |s| matches!(s, Suspicion::PlanarConsensus { .. })), "{}", v.status());
    }

    /// Degenerate support is judged from the pose's own center, each ray
    /// once whatever its length: points on a plane through a camera center
    /// at (1, 2, -3) are degenerate; a point at the center itself (no ray)
    /// is left out rather than spoiling the scatter; a kept line on the
    /// plane keeps it degenerate, a rejected one off it does not count; a
    /// single near point off the plane lifts it (its ray counts as much as
    /// the far ones'); three rays can be judged, two cannot. The ratio
    /// reported is the scatter's smallest eigenvalue over its middle one.
    #[test]
    fn degenerate_support_is_judged_from_the_pose_center() {
        let c = Vec3::new(1.0, 2.0, -3.0);
        let pose = Pose::from_center(nalgebra::UnitQuaternion::identity(), &c);
        let on_plane = |p: &Vec3| c + Vec3::new(p.x, 0.3 * p.z, p.z);
        let flat: Vec<Vec3> = scatter().iter().map(on_plane).chain(std::iter::once(c)).collect();
        // kept: the first `k` points and line 0 (on the plane); line 1 (off it) rejected
        let judge_at = |xyz: &[Vec3], k: usize| {
            let mut problem = problem_of(xyz);
            problem.lines.push(line(on_plane(&Vec3::new(-1.0, 0.0, 9.0)), on_plane(&Vec3::new(1.0, 0.0, 11.0)), 0));
            problem.lines.push(line(c + Vec3::new(0.0, 5.0, 9.0), c + Vec3::new(1.0, -4.0, 10.0), 1));
            let n = xyz.len() + 2;
            let kept: Vec<bool> = (0..n).map(|i| i < k || i == xyz.len()).collect();
            let (chi2, rows, info) = (vec![2.0; n], vec![2; n], Mat6::identity());
            assess(&Evidence {
                problem: &problem,
                pose: &pose,
                information: &info,
                kept: &kept,
                chi2: &chi2,
                rows: &rows,
                inlier_cut: None,
                prior: None,
                rival: None,
                pinned: &[],
                confusion: None,
                sampled: false,
            })
        };
        let ratio = |v: &Verdict| {
            v.suspicions.iter().find_map(|s| match s {
                Suspicion::DegenerateSupport { ratio, .. } => Some(*ratio),
                _ => None,
            })
        };
        let v = judge_at(&flat, flat.len());
        assert!(ratio(&v).is_some_and(|r| r < 1e-10), "{}", v.status());
        let lifted: Vec<Vec3> = flat.iter().enumerate().map(|(i, p)| p + Vec3::y() * ((i % 3) as f64 - 1.0)).collect();
        assert!(ratio(&judge_at(&lifted, lifted.len())).is_none());
        let mut near = flat.clone();
        near.push(c + Vec3::new(0.0, 0.35, 0.35));
        assert!(ratio(&judge_at(&near, near.len())).is_none(), "one near ray off the plane");
        // line 0 is one of the rays: with two points it makes four rays, three with one
        assert!(ratio(&judge_at(&flat, 1)).is_some(), "three rays");
        let none_kept = judge_at(&flat, 0);
        assert!(ratio(&none_kept).is_none(), "two rays: {}", none_kept.status());
        // slightly off the plane, the ratio is the eigenvalues' (computed here apart)
        let tilted: Vec<Vec3> = flat.iter().enumerate().map(|(i, p)| p + Vec3::y() * 1e-3 * ((i % 2) as f64)).collect();
        let mut m = Mat3::zeros();
        let ends = [on_plane(&Vec3::new(-1.0, 0.0, 9.0)), on_plane(&Vec3::new(1.0, 0.0, 11.0))];
        for x in tilted.iter().chain(&ends).filter(|x| (*x - c).norm() > 0.0) {
            let b = (x - c).normalize();
            m += b * b.transpose();
        }
        let mut ev: Vec<f64> = m.symmetric_eigenvalues().iter().copied().collect();
        ev.sort_by(f64::total_cmp);
        let want = ev[0] / ev[1];
        let got = ratio(&judge_at(&tilted, tilted.len()));
        assert!(want < 1e-4 && got.is_some_and(|r| (r - want).abs() < 1e-6 * want), "{got:?} against {want}");
    }

    /// At the bounds of a planar consensus's outliers: exactly six
    /// off-plane outliers (twice the minimal set), exactly 10 % of the
    /// observations (54 kept on z = 10, 6 rejected off it), are enough.
    #[test]
    fn a_planar_consensus_at_its_bounds_is_named() {
        let mut xyz: Vec<Vec3> = (0..54).map(|i| Vec3::new((i % 9) as f64 - 4.0, (i / 9) as f64 - 2.5, 10.0)).collect();
        xyz.extend((0..6).map(|i| Vec3::new((i % 3) as f64 - 1.0, (i / 3) as f64 - 0.5, 14.0 + i as f64)));
        let kept: Vec<bool> = (0..60).map(|i| i < 54).collect();
        let chi2: Vec<f64> = (0..60).map(|i| if i < 54 { 2.0 } else { 2.0 * 500.0f64.powi(2) }).collect();
        let v = judge(&problem_of(&xyz), &kept, &chi2, Some(2.47));
        assert!(has(&v, |s| matches!(s, Suspicion::PlanarConsensus { off_plane_outliers: 6, .. })), "{}", v.status());
        // "off the plane" is farther than 5 % of its extent (here 0.129): of
        // two more outliers, one 0.1 from the plane is on it, one 1.0 off
        xyz.push(Vec3::new(0.5, 0.5, 10.1));
        xyz.push(Vec3::new(-0.5, 0.5, 11.0));
        let kept: Vec<bool> = (0..62).map(|i| i < 54).collect();
        let chi2: Vec<f64> = (0..62).map(|i| if i < 54 { 2.0 } else { 2.0 * 500.0f64.powi(2) }).collect();
        let v = judge(&problem_of(&xyz), &kept, &chi2, Some(2.47));
        assert!(has(&v, |s| matches!(s, Suspicion::PlanarConsensus { off_plane_outliers: 7, .. })), "{}", v.status());
    }

    /// The prior test's statistic is the whole innovation, `d'Ld +
    /// (Ld)'A^-1(Ld)`, computed here by a plain inverse: equal to 1e-9. A
    /// departure under the 99.9 % point of 6 dof passes; the same data with
    /// a prior 3e4 times tighter fail, though `d'Ld` alone is under half the statistic.
    #[test]
    fn the_prior_test_takes_the_whole_innovation() {
        let problem = problem_of(&scatter());
        let mean = Pose::identity().perturbed(&Vec6::new(0.1, -0.2, 0.05, 1.0, -2.0, 3.0));
        let a = {
            // the data's information: a symmetric positive definite matrix with some coupling
            let m =
                nalgebra::Matrix6::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 * 0.1 + if i == j { 2.0 } else { 0.0 });
            (m * m.transpose()) * 1e4
        };
        let pose = mean.perturbed(&Vec6::new(0.004, -0.002, 0.003, 0.01, 0.02, -0.01));
        let d = pose.difference(&mean);
        let nis_of = |l: &Mat6| {
            let ld = l * d;
            d.dot(&ld) + ld.dot(&(a.try_inverse().unwrap() * ld))
        };
        let run = |l: Mat6| judge_prior(&problem, &pose, &a, Prior { mean, information: l });
        let weak = Mat6::identity() * 10.0;
        assert!(nis_of(&weak) < chi_square_999(6), "the weak prior's innovation {}", nis_of(&weak));
        assert!(run(weak).is_ok(), "{}", run(weak).status());
        let strong = Mat6::identity() * 3e5;
        let want = nis_of(&strong);
        let v = run(strong);
        let got = v.suspicions.iter().find_map(|s| match s {
            Suspicion::PriorDisagreement { nis, bound, .. } if (*bound - chi_square_999(6)).abs() < 1e-12 => Some(*nis),
            _ => None,
        });
        assert!(got.is_some_and(|g| (g - want).abs() <= 1e-9 * want), "{got:?} against {want}: {}", v.status());
        // and the message's departures are the pose's from the prior mean
        let said = v.suspicions.iter().find_map(|s| match s {
            Suspicion::PriorDisagreement { rot_deg, center, .. } => Some((*rot_deg, *center)),
            _ => None,
        });
        let (rot, ctr) = (pose.angle_to(&mean).to_degrees(), (pose.center() - mean.center()).norm());
        assert!(said.is_some_and(|(r, c)| (r - rot).abs() < 1e-12 && (c - ctr).abs() < 1e-12), "{said:?}");
        // the data's pull dominates: d'Ld alone would pass
        assert!(d.dot(&(strong * d)) < want / 2.0, "d'Ld {} of {want}", d.dot(&(strong * d)));
    }

    /// A direction the data leave free (its information 1e-9 against 1e4 in
    /// the others, under the pseudo-inverse's cut of 1e-12 of the largest) is
    /// not held against the prior: a departure of 0.05 along it with a weak
    /// prior passes, where a plain inverse would add (Ld)^2 / 1e-9 =
    /// (5e-4)^2 / 1e-9 = 250 to its chi-square (ten times the bound).
    #[test]
    fn a_direction_the_data_leave_free_is_not_held_against_the_prior() {
        let problem = problem_of(&scatter());
        let mean = Pose::identity();
        let mut a = Mat6::identity() * 1e4;
        a[(5, 5)] = 1e-9;
        let l = Mat6::identity() * 1e-2;
        let pose = mean.perturbed(&Vec6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.05));
        let v = judge_prior(&problem, &pose, &a, Prior { mean, information: l });
        assert!(v.is_ok(), "{}", v.status());
    }

    /// Real corners: 840 inliers that fit under the stated noise (u = 0.7,
    /// sigma0 0.70) and 12 rejections just past the cut (Gaussian noise
    /// and chance expect about 2.5, bound 8) are the detector's heavy tail,
    /// not an understated noise: `ok`. The same counts with the inliers at
    /// u = 1.2 (sigma0 1.20, the residuals over the noise) are suspect and
    /// say so; and a consensus of 8 that fits (u = 0.5) beside 40 near misses
    /// (the noise stated 20 times too small keeps only the lucky few) is
    /// suspect even though it fits, naming that.
    #[test]
    fn near_misses_allow_a_heavy_tail_when_the_inliers_fit() {
        let xyz: Vec<Vec3> = (0..852)
            .map(|i| Vec3::new((i % 29) as f64 * 0.2 - 2.8, (i / 29) as f64 * 0.2 - 2.9, 8.0 + (i % 7) as f64))
            .collect();
        let problem = problem_of(&xyz);
        let kept: Vec<bool> = (0..852).map(|i| i < 840).collect();
        let near_u = 4.0; // past the cut of 2.47, within 20 cuts
        let chi2_at = |u: f64| -> Vec<f64> {
            (0..852).map(|i| if i < 840 { 2.0 * u * u } else { 2.0 * near_u * near_u }).collect()
        };
        let near =
            |v: &Verdict| v.suspicions.iter().find(|s| matches!(s, Suspicion::NearMisses { near: 12, .. })).cloned();
        let good = judge(&problem, &kept, &chi2_at(0.7), Some(2.47));
        assert!(good.is_ok(), "{}", good.status());
        let over = judge(&problem, &kept, &chi2_at(1.2), Some(2.47));
        let n = near(&over).unwrap_or_else(|| panic!("{}", over.status()));
        assert!(matches!(n, Suspicion::NearMisses { sigma0, .. } if (sigma0 - 1.2).abs() < 0.01));
        assert!(over.status().contains("larger than the stated noise"), "{}", over.status());
        // the heavy-tail allowance is what passes the good fit: without it (u = 0.7 but
        // 12 near misses against 840 * 0.0022 + chance) the Gaussian bound is exceeded
        let gaussian: f64 = 840.0 * (-2.47f64 * 2.47).exp();
        assert!(poisson_999(gaussian + 0.5) < 12, "the case does not exceed the Gaussian bound");
        let small = problem_of(&xyz[..48]);
        let few: Vec<bool> = (0..48).map(|i| i < 8).collect();
        let chi2: Vec<f64> = (0..48).map(|i| if i < 8 { 0.5 } else { 2.0 * near_u * near_u }).collect();
        let v = judge(&small, &few, &chi2, Some(2.47));
        assert!(v.suspicions.iter().any(|s| matches!(s, Suspicion::NearMisses { near: 40, .. })), "{}", v.status());
        assert!(v.status().contains("though the inliers fit"), "{}", v.status());
    }

    /// A rival consensus within the likelihood-ratio bound (four times the
    /// score gap under 6.63, the 99 % point of 1 dof) is ambiguous, beyond
    /// it not; an M-estimator's inliers alone beyond the 99 % point pull
    /// the pose, within it not.
    #[test]
    fn rivals_are_judged_by_their_bounds() {
        use crate::estimators::robust::{Rival, RivalKind};
        let rival = |kind, score_gap, distance2| Rival {
            kind,
            score_gap,
            distance2,
            rot_deg: 1.0,
            center: 0.5,
            pose: crate::geometry::Pose::identity(),
        };
        let a = ambiguity(rival(RivalKind::Consensus, 1.6, 100.0));
        assert!(matches!(a, Some(Suspicion::Ambiguous { lr, .. }) if (lr - 6.4).abs() < 1e-12), "{a:?}");
        assert!(ambiguity(rival(RivalKind::Consensus, 1.7, 100.0)).is_none(), "LR 6.8 is past 6.63");
        let p = ambiguity(rival(RivalKind::InliersAlone, 0.0, 17.0));
        assert!(matches!(p, Some(Suspicion::OutlierPull { sigmas, .. }) if (sigmas - 17f64.sqrt()).abs() < 1e-12));
        assert!(ambiguity(rival(RivalKind::InliersAlone, 0.0, 16.5)).is_none(), "16.5 is inside 16.8");
        assert!(ambiguity(rival(RivalKind::Consensus, 0.0, 100.0)).unwrap().to_string().starts_with("ambiguous"));
        // at the bounds themselves: not past them (scaling by 4 is exact)
        let (lr_bound, pull_bound) = (chi_square_quantile(1, 0.99), chi_square_quantile(6, 0.99));
        assert!(ambiguity(rival(RivalKind::Consensus, lr_bound / 4.0, 100.0)).is_none(), "at the LR bound");
        assert!(ambiguity(rival(RivalKind::InliersAlone, 0.0, pull_bound)).is_none(), "at the pull bound");
    }
    /// The near-miss expectation term by term: each inlier's Gaussian tail
    /// `exp(-cut^2)`, each rejected point's annulus from `sqrt 2 cut sigma`
    /// to 20 times that over the image, each rejected line's band of that
    /// width along the diagonal, and 5 % of the inliers when they fit at or
    /// under the noise. Counted: past the cut (not at it) and up to 20 cuts
    /// (30 cuts is not near). The message at sigma0 exactly 1 is the
    /// heavy-tail one.
    #[test]
    fn near_misses_expect_what_their_regions_hold() {
        let mut problem = problem_of(&scatter());
        // the points' regions scale with their sigma (1.5 px), the lines'
        // with theirs (1 and 2: each line its own)
        for p in &mut problem.points {
            p.sigma = 1.5;
        }
        push_two_lines(&mut problem, 1.0);
        problem.lines[1].sigma = 2.0;
        assert_eq!(problem.lines[0].rms_sigma(), 1.0);
        let cut = 2.0;
        let kept: Vec<bool> = (0..22).map(|i| i < 8).collect();
        // point 8 exactly at the cut, 9-18 at u = 30 (20 cuts is 40: near),
        // 19 at 41 (beyond), the two lines at 3
        let u: Vec<f64> = (0..22)
            .map(|i| match i {
                8 => 2.0,
                9..=18 => 30.0,
                19 => 41.0,
                20 | 21 => 3.0,
                _ => 1.0,
            })
            .collect();
        let (r0, r1) = (std::f64::consts::SQRT_2 * cut, std::f64::consts::SQRT_2 * 20.0 * cut);
        let (area, diag) = (640.0 * 480.0, 640.0f64.hypot(480.0));
        let base = 8.0 * (-cut * cut).exp()
            + 12.0 * std::f64::consts::PI * 1.5f64.powi(2) * (r1 * r1 - r0 * r0) / area
            + 2.0 * (1.0 + 2.0) * (r1 - r0) * diag / area;
        for (inlier_u, want) in [(1.0, base), (0.5, base + 0.05 * 8.0)] {
            let chi2: Vec<f64> = (0..22).map(|i| 2.0 * if i < 8 { inlier_u } else { u[i] }.powi(2)).collect();
            let v = judge(&problem, &kept, &chi2, Some(cut));
            let got = v.suspicions.iter().find_map(|s| match s {
                Suspicion::NearMisses { near, expected, .. } => Some((*near, *expected)),
                _ => None,
            });
            let (near, expected) = got.unwrap_or_else(|| panic!("no near misses: {}", v.status()));
            assert_eq!(near, 12, "the point at the cut and the one past 20 cuts are not near");
            assert!((expected - want).abs() < 1e-12, "expected {expected} against {want} (inliers at u {inlier_u})");
        }
        let at_one = Suspicion::NearMisses { near: 9, expected: 1.0, bound: 5, sigma0: 1.0 }.to_string();
        assert!(at_one.contains("though the inliers fit"), "{at_one}");
    }
}
