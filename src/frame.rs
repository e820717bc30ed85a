//! The per-frame tracking vocabulary every stage shares: which
//! correspondences a frame's problem holds ([`frame_problem`]), how the
//! last poses predict the next ([`predict`]), and what a frame's solve
//! came to ([`FrameResult`] with its verdict). It sits below the front end,
//! the extension and the pipeline, which all speak it.

use crate::error::Invalid;
use crate::estimators::{LineCorrespondence, PointCorrespondence, PoseError, PoseEstimate, PoseProblem, Variant};
use crate::geometry::{exp_so3, log_so3, Pose};
use crate::io::sequence::{Measurement, Pinhole, Sequence};
use crate::model::Landmark;

/// Which correspondences the estimators use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Features {
    Points,
    Lines,
    Both,
}

impl std::fmt::Display for Features {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Features::Points => "points",
            Features::Lines => "lines",
            Features::Both => "both",
        })
    }
}

impl std::str::FromStr for Features {
    type Err = Invalid;
    fn from_str(s: &str) -> Result<Self, Invalid> {
        match s {
            "points" => Ok(Features::Points),
            "lines" => Ok(Features::Lines),
            "both" => Ok(Features::Both),
            _ => Err(Invalid(format!("'{s}' is not points, lines or both"))),
        }
    }
}

/// How the previous poses predict the next one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    /// The last good pose.
    Static,
    /// The last two good poses' rotation and center rates, carried on.
    ConstantVelocity,
}

impl std::fmt::Display for Motion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Motion::Static => "static",
            Motion::ConstantVelocity => "constant-velocity",
        })
    }
}

impl std::str::FromStr for Motion {
    type Err = Invalid;
    fn from_str(s: &str) -> Result<Self, Invalid> {
        match s {
            "static" => Ok(Motion::Static),
            "constant-velocity" => Ok(Motion::ConstantVelocity),
            _ => Err(Invalid(format!("'{s}' is not static or constant-velocity"))),
        }
    }
}

/// Where a frame's start came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StartKind {
    PriorFile,
    Motion,
    Sampling,
    /// Pose from nothing: the frame's keypoints matched to the model's
    /// learned appearance ([`crate::frontend::relocalize`]).
    Relocalized,
}

/// One frame solved by one variant.
#[derive(Clone, Debug)]
pub struct FrameResult {
    pub frame: usize,
    pub variant: Variant,
    pub result: Result<PoseEstimate, PoseError>,
    /// The frame's problem; `obs_index[i]` is problem observation i's index
    /// into the frame's observations (`Sequence::frame_observations(frame)`).
    pub problem: PoseProblem,
    pub obs_index: Vec<usize>,
    pub start_kind: StartKind,
    /// The track's motion test of the estimate, when the motion model
    /// predicted it from the track.
    pub motion: Option<MotionTest>,
    pub time_ms: f64,
}

/// A frame's verdict, as a class (the recording colors by it, the summary counts it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VerdictClass {
    Ok,
    Suspect,
    Failed,
}

impl VerdictClass {
    pub fn name(self) -> &'static str {
        match self {
            VerdictClass::Ok => "ok",
            VerdictClass::Suspect => "suspect",
            VerdictClass::Failed => "failed",
        }
    }
}

impl FrameResult {
    pub fn n_obs(&self) -> usize {
        self.problem.n_obs()
    }

    pub fn class(&self) -> VerdictClass {
        match &self.result {
            Ok(e) if e.verdict.is_ok() => VerdictClass::Ok,
            Ok(_) => VerdictClass::Suspect,
            Err(_) => VerdictClass::Failed,
        }
    }

    /// `ok`, `suspect: reason` or `failed: reason`, as `poses.json` writes it.
    pub fn status(&self) -> String {
        match &self.result {
            Ok(e) => e.verdict.status(),
            Err(why) => format!("failed: {why}"),
        }
    }

    /// The estimate when its verdict is `ok`.
    pub fn ok_estimate(&self) -> Option<&PoseEstimate> {
        self.result.as_ref().ok().filter(|e| e.verdict.is_ok())
    }
}

/// The frame's correspondences with the model, as a pose problem.
pub fn frame_problem(seq: &Sequence, frame: usize, features: Features) -> (PoseProblem, Vec<usize>) {
    let mut p = PoseProblem::new(seq.camera_for(frame));
    p.exact_line_ends = seq.model.exact_line_ends;
    let (mut pi, mut li) = (Vec::new(), Vec::new());
    for (k, o) in seq.frame_observations(frame).iter().enumerate() {
        let want = match (seq.model.find(&o.id), &o.measurement) {
            (Some(Landmark::Point(_)), Measurement::Point(_)) => features != Features::Lines,
            (Some(Landmark::Line(_)), Measurement::Line(_)) => features != Features::Points,
            _ => false,
        };
        // undistorted once, here (spec: "Camera models")
        let Some(ph) = want.then(|| seq.pinhole(o)).flatten() else { continue };
        match (seq.model.find(&o.id), ph) {
            (Some(Landmark::Point(m)), Pinhole::Point { uv, sigma, cov }) => {
                p.points.push(PointCorrespondence { id: o.id.clone(), xyz: m.xyz, uv, sigma, model_cov: m.cov, cov });
                pi.push(k);
            }
            (Some(Landmark::Line(m)), Pinhole::Line { segment, sigma, end_sigma }) => {
                p.lines.push(LineCorrespondence {
                    id: o.id.clone(),
                    a: m.a,
                    b: m.b,
                    segment,
                    sigma,
                    model_cov: m.cov,
                    end_sigma,
                });
                li.push(k);
            }
            _ => {}
        }
    }
    pi.extend(li);
    (p, pi)
}

/// The motion model's prediction for `frame` from the good poses so far.
pub fn predict(history: &[(usize, Pose)], frame: usize, motion: Motion) -> Option<Pose> {
    let &(f2, p2) = history.last()?;
    if motion == Motion::Static || history.len() < 2 {
        return Some(p2);
    }
    let (f1, p1) = history[history.len() - 2];
    let steps = (f2 - f1) as f64;
    let ahead = (frame as f64 - f2 as f64) / steps;
    let w = log_so3(&(p2.rotation * p1.rotation.inverse())) * ahead;
    let dc = (p2.center() - p1.center()) * ahead;
    Some(Pose::from_center(exp_so3(&w) * p2.rotation, &(p2.center() + dc)))
}

/// A frame's pose solved, as the predictor keeps it.
#[derive(Clone, Copy, Debug)]
pub struct Tracked {
    pub frame: usize,
    pub pose: crate::geometry::Pose,
    /// The estimate's covariance (world rotation, center).
    pub cov: crate::geometry::Mat6,
    /// Its departure from the motion model's prediction, when the motion
    /// model predicted it from the track.
    pub innovation: Option<crate::estimators::verdict::Innovation>,
    /// The motion test passed (or did not run): the predictor follows only
    /// trusted poses.
    pub trusted: bool,
    /// The earlier pose this frame's motion test refuted ([`MotionTest`]).
    pub refutes: Option<usize>,
}

impl Tracked {
    /// A solved frame as the track keeps it: trusted unless the motion test flagged it.
    pub fn of(r: &FrameResult) -> Option<Tracked> {
        let e = r.result.as_ref().ok()?;
        let trusted = !e.verdict.suspicions.iter().any(|s| matches!(s, crate::estimators::Suspicion::Motion { .. }));
        let (innovation, refutes) = r.motion.map_or((None, None), |m| (Some(m.innovation), m.refutes));
        Some(Tracked { frame: r.frame, pose: e.pose, cov: e.covariance, innovation, trusted, refutes })
    }
}

/// How many past innovations the motion test takes (the last of the track's).
pub const MOTION_WINDOW: usize = 20;

/// A tracked frame's motion test ([`motion_test`]).
#[derive(Clone, Copy, Debug)]
pub struct MotionTest {
    /// The frame's departure from the track's prediction.
    pub innovation: crate::estimators::verdict::Innovation,
    /// The track's last pose, which this frame refutes: the frame departs
    /// from the track with it and continues the track without it (a pose
    /// the test passed that was off).
    pub refutes: Option<usize>,
}

/// The motion test of `est` (frame `frame`) against the motion model's
/// prediction from the trusted poses of `history`
/// ([`crate::estimators::verdict::motion_departure`]). When it departs,
/// the track's last pose may be the one off (it passed its own test, near
/// the bound): when the track without it predicts this frame better than
/// it predicted that pose (a smaller ratio, within the bound), that pose
/// is refuted instead and this frame continues the track. Otherwise the
/// estimate's verdict gains the Motion suspicion. `None` when the motion
/// model cannot predict from the track (too few poses).
pub fn motion_test(
    history: &[Tracked],
    frame: usize,
    motion: Motion,
    est: &mut crate::estimators::PoseEstimate,
) -> Option<MotionTest> {
    let track: Vec<&Tracked> = history.iter().filter(|t| t.trusted).collect();
    let (innovation, departs) = departure(&track, frame, motion, est)?;
    let Some(departs) = departs else {
        return Some(MotionTest { innovation, refutes: None });
    };
    let last = *track.last()?;
    if let Some((without, None)) = departure(&track[..track.len() - 1], frame, motion, est) {
        if without.ratio < last.innovation.map_or(0.0, |i| i.ratio) {
            return Some(MotionTest { innovation: without, refutes: Some(last.frame) });
        }
    }
    est.verdict.suspicions.push(departs);
    Some(MotionTest { innovation, refutes: None })
}

/// `est`'s departure from the prediction of `track` (trusted poses), its
/// ratio to the track's spread filled in (0 before the test runs), and the
/// Motion suspicion when it departs
/// ([`crate::estimators::verdict::motion_departure`]).
fn departure(
    track: &[&Tracked],
    frame: usize,
    motion: Motion,
    est: &crate::estimators::PoseEstimate,
) -> Option<(crate::estimators::verdict::Innovation, Option<crate::estimators::Suspicion>)> {
    use crate::estimators::verdict::{motion_departure, motion_ratio, Innovation};
    let last = *track.last()?;
    // how far ahead, in the spacing of the poses it extrapolates
    let growth = match motion {
        Motion::Static => 1.0,
        Motion::ConstantVelocity => {
            let before = track.get(track.len().checked_sub(2)?)?;
            let s =
                frame.saturating_sub(last.frame).max(1) as f64 / last.frame.saturating_sub(before.frame).max(1) as f64;
            ((1.0 + s).powi(2) + s * s) / 5.0
        }
    };
    let poses: Vec<(usize, Pose)> = track.iter().map(|t| (t.frame, t.pose)).collect();
    let pred = predict(&poses, frame, motion)?;
    let past: Vec<Innovation> = track.iter().rev().filter_map(|t| t.innovation).take(MOTION_WINDOW).collect();
    let mut now = Innovation { v: pred.difference(&est.pose), growth, ratio: 0.0 };
    now.ratio = motion_ratio(&now, &est.covariance, &past).map_or(0.0, |(ratio, _, _)| ratio);
    let departs = motion_departure(&now, &est.covariance, &past);
    Some((now, departs))
}

/// A frame's prediction: where its camera is expected, how uncertain that
/// is (the front end's gates), and the prior its solve gets, if any.
#[derive(Clone, Debug)]
pub struct Prediction {
    pub pose: Pose,
    pub cov: crate::geometry::Mat6,
    pub prior: Option<crate::estimators::Prior>,
    pub kind: StartKind,
}

/// How the predictor turns the poses so far into the next frame's prediction.
#[derive(Clone, Debug)]
pub struct PredictOptions {
    pub motion: Motion,
    /// The motion prediction as a prior on the solve (degrees per world
    /// axis, model units per axis); `None`: a starting guess only.
    pub prior_sigma_deg: Option<f64>,
    pub prior_sigma_center: Option<f64>,
    /// The motion model's uncertainty per frame, for the front end's gates:
    /// rotation (degrees, each world axis) and center (fraction of the
    /// distance to the landmarks). Defaults 1.5 and 0.03.
    pub motion_sigma_deg: f64,
    pub motion_sigma_rel: f64,
    /// Predict from the poses so far. Default true; false: only `priors.csv`.
    pub tracking: bool,
}

impl Default for PredictOptions {
    fn default() -> Self {
        PredictOptions {
            motion: Motion::ConstantVelocity,
            prior_sigma_deg: None,
            prior_sigma_center: None,
            motion_sigma_deg: 1.5,
            motion_sigma_rel: 0.03,
            tracking: true,
        }
    }
}

/// The one predictor of every frame: `priors.csv` when the frame has a row
/// there (its pose, covariance and prior); else the motion model over the
/// poses solved so far (the last covariance grown by the motion noise per
/// frame; a prior only with `prior_sigma_*`); else none (the solve samples
/// rotations, the front end needs the frame's given observations).
/// Why a frame has no prediction to start from.
#[derive(Clone, Debug, thiserror::Error)]
pub enum NoPrediction {
    #[error("no prediction: give the first frame a prior (priors.csv) or observations")]
    NothingGiven,
    #[error("the frame's given observations: {0}")]
    GivenFailed(PoseError),
    /// No prior, no observations, and pose from nothing found no pose.
    #[error("no prediction, and no pose from nothing: {0}")]
    NotFound(String),
}

pub fn prediction(seq: &Sequence, frame: usize, history: &[Tracked], o: &PredictOptions) -> Option<Prediction> {
    use crate::estimators::Prior;
    use crate::geometry::Mat6;
    if let Some(rec) = seq.priors.get(&frame) {
        let mut cov = Mat6::zeros();
        for i in 0..3 {
            cov[(i, i)] = rec.sigma_rot_deg[i].to_radians().powi(2);
            cov[(i + 3, i + 3)] = rec.sigma_center[i].powi(2);
        }
        let prior = Prior::from_sigmas(rec.pose, rec.sigma_rot_deg, rec.sigma_center);
        return Some(Prediction { pose: rec.pose, cov, prior: Some(prior), kind: StartKind::PriorFile });
    }
    if !o.tracking {
        return None;
    }
    // the track: a pose the motion test flagged is not followed
    let track: Vec<&Tracked> = history.iter().filter(|t| t.trusted).collect();
    let poses: Vec<(usize, Pose)> = track.iter().map(|t| (t.frame, t.pose)).collect();
    let pose = predict(&poses, frame, o.motion)?;
    let last = track.last()?;
    let steps = (frame.saturating_sub(last.frame)).max(1) as f64;
    let d = scene_distance(seq, &pose);
    let mut cov = last.cov;
    for i in 0..3 {
        cov[(i, i)] += o.motion_sigma_deg.to_radians().powi(2) * steps;
        cov[(i + 3, i + 3)] += (o.motion_sigma_rel * d).powi(2) * steps;
    }
    let prior = (o.prior_sigma_deg.is_some() || o.prior_sigma_center.is_some()).then(|| {
        let big = 1e12;
        let (s, c) = (o.prior_sigma_deg.unwrap_or(big), o.prior_sigma_center.unwrap_or(big));
        Prior::from_sigmas(pose, [s; 3], [c; 3])
    });
    Some(Prediction { pose, cov, prior, kind: StartKind::Motion })
}

/// The distance from `pose`'s center to the model's centroid (points and line midpoints).
pub fn scene_distance(seq: &Sequence, pose: &Pose) -> f64 {
    let pts: Vec<_> =
        seq.model.points.iter().map(|p| p.xyz).chain(seq.model.lines.iter().map(|l| (l.a + l.b) / 2.0)).collect();
    if pts.is_empty() {
        return 1.0;
    }
    let c = pts.iter().sum::<crate::geometry::Vec3>() / pts.len() as f64;
    (c - pose.center()).norm().max(1e-9)
}
