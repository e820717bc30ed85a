//! `waymark run`: every frame of a sequence solved by every variant.
//!
//! A frame's start and prior come from `priors.csv` when it has a row there;
//! else from the variant's last good poses through the motion model (with
//! the prior covariance the options set, or none); else, for a first frame
//! with nothing given, from rotation sampling (section 2.4.4). A frame that
//! cannot be solved is recorded as failed with its reason, and the next one
//! starts from the last good pose.

use crate::estimators::least_squares::Method;
use crate::estimators::{
    estimate, estimate_pose_without_initial, LineCorrespondence, PointCorrespondence, PoseError, PoseEstimate,
    PoseProblem, Prior, RobustOptions, SamplingOptions, SolveOptions, Variant,
};
use crate::geometry::{exp_so3, log_so3, Pose, RotationGroup};
use crate::model::Landmark;
use crate::sequence::{Measurement, Sequence};
use std::time::Instant;

mod stages;
pub use stages::{
    run_sequence, ExtensionReport, FrontendMode, NoObserver, Observer, Observers, PipelineOptions, Plan, RunReport,
    Stage, StageTimes,
};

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
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "points" => Ok(Features::Points),
            "lines" => Ok(Features::Lines),
            "both" => Ok(Features::Both),
            _ => Err(format!("'{s}' is not points, lines or both")),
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
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "static" => Ok(Motion::Static),
            "constant-velocity" => Ok(Motion::ConstantVelocity),
            _ => Err(format!("'{s}' is not static or constant-velocity")),
        }
    }
}

/// Options of a run, with the defaults `waymark run` uses (written once,
/// in `Default`; the command line shows them).
#[derive(Clone, Debug, clap::Args)]
pub struct RunOptions {
    /// Default: `r_and_t` and `r_and_t_mod` (the command line's
    /// `--variants` is [`PipelineOptions::variants`]).
    #[arg(skip = RunOptions::default().variants)]
    pub variants: Vec<Variant>,
    /// Which correspondences the estimators use: points, lines or both.
    #[arg(long, default_value_t = RunOptions::default().features)]
    pub features: Features,
    /// How the last good poses predict the next frame: static or constant-velocity.
    #[arg(long, default_value_t = RunOptions::default().motion)]
    pub motion: Motion,
    /// Prior sigma of the predicted orientation, degrees per world axis.
    /// `None` (the default): the prediction is a starting guess only.
    #[arg(long)]
    pub prior_sigma_deg: Option<f64>,
    /// Prior sigma of the predicted camera center, model units per axis. Default `None`.
    #[arg(long)]
    pub prior_sigma_center: Option<f64>,
    #[arg(skip)]
    pub solve: SolveOptions,
    /// Settings of the robust variants (defaults: [`RobustOptions`]).
    #[command(flatten)]
    pub robust: RobustOptions,
    /// Starting rotations for a first frame with no prior. Default: tetrahedral.
    #[arg(skip = RotationGroup::Tetrahedral)]
    pub sampling_group: RotationGroup,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            variants: vec![Variant::RAndT, Variant::RAndTMod],
            features: Features::Both,
            motion: Motion::ConstantVelocity,
            prior_sigma_deg: None,
            prior_sigma_center: None,
            solve: SolveOptions::default(),
            robust: RobustOptions::default(),
            sampling_group: RotationGroup::Tetrahedral,
        }
    }
}

impl RunOptions {
    pub fn check(&self) -> Result<(), String> {
        if self.variants.is_empty() {
            return Err("at least one variant is needed".into());
        }
        for (name, v) in
            [("--prior-sigma-deg", self.prior_sigma_deg), ("--prior-sigma-center", self.prior_sigma_center)]
        {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!("{name} must be positive, not {v}"));
                }
            }
        }
        self.robust.check()?;
        self.solve.check()
    }
}

/// Where a frame's start came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StartKind {
    PriorFile,
    Motion,
    Sampling,
}

/// One frame solved by one variant.
#[derive(Clone, Debug)]
pub struct FrameResult {
    pub frame: usize,
    pub variant: Variant,
    pub result: Result<PoseEstimate, PoseError>,
    /// The frame's problem; `obs_index[i]` is problem observation i's index
    /// into `Sequence::observations`.
    pub problem: PoseProblem,
    pub obs_index: Vec<usize>,
    pub start_kind: StartKind,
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
    let (mut pi, mut li) = (Vec::new(), Vec::new());
    let base = seq.observations.partition_point(|o| o.frame < frame);
    for (k, o) in seq.frame_observations(frame).iter().enumerate() {
        let sigma = o.sigma.unwrap_or(seq.pixel_sigma);
        match (seq.model.find(&o.id), &o.measurement) {
            (Some(Landmark::Point(m)), Measurement::Point(uv)) if features != Features::Lines => {
                p.points.push(PointCorrespondence { id: o.id.clone(), xyz: m.xyz, uv: *uv, sigma, model_cov: m.cov });
                pi.push(base + k);
            }
            (Some(Landmark::Line(m)), Measurement::Line(s)) if features != Features::Points => {
                p.lines.push(LineCorrespondence {
                    id: o.id.clone(),
                    a: m.a,
                    b: m.b,
                    segment: *s,
                    sigma,
                    model_cov: m.cov,
                });
                li.push(base + k);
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

pub use crate::estimators::verdict::chi_square_999;

/// Solves one frame with one variant.
pub fn solve_frame(
    seq: &Sequence,
    frame: usize,
    variant: Variant,
    history: &[(usize, Pose)],
    opts: &RunOptions,
) -> FrameResult {
    let t0 = Instant::now();
    let (problem, obs_index) = frame_problem(seq, frame, opts.features);
    let big = 1e12;
    let (start_kind, result) = if let Some(rec) = seq.priors.get(&frame) {
        let prior = Prior::from_sigmas(rec.pose, rec.sigma_rot_deg, rec.sigma_center);
        (StartKind::PriorFile, estimate(&problem, variant, &rec.pose, Some(&prior), &opts.solve, &opts.robust))
    } else if let Some(pred) = predict(history, frame, opts.motion) {
        let prior = (opts.prior_sigma_deg.is_some() || opts.prior_sigma_center.is_some()).then(|| {
            let d = opts.prior_sigma_deg.unwrap_or(big);
            let c = opts.prior_sigma_center.unwrap_or(big);
            Prior::from_sigmas(pred, [d; 3], [c; 3])
        });
        let mut result = estimate(&problem, variant, &pred, prior.as_ref(), &opts.solve, &opts.robust);
        // Verify the hypothesis: a least-squares fit whose cost the noise
        // cannot explain (beyond the 99.9 % point of its chi-square) may be a
        // local minimum the prediction led into; solve from rotation sampling
        // too and keep the lower cost. (With a prior the costs differ by the
        // prior's term, and the prior is the user's word: no re-solve.)
        if variant.method() == Method::LeastSquares && prior.is_none() {
            let implausible = match &result {
                Ok(e) => e.verdict.residuals_fail(),
                Err(_) => true,
            };
            if implausible {
                let sampling =
                    SamplingOptions { group: opts.sampling_group, refine: variant, ..SamplingOptions::default() };
                if let Ok(s) = estimate_pose_without_initial(&problem, &sampling, &opts.solve) {
                    if result.as_ref().map_or(true, |e| s.best.cost < e.cost) {
                        result = Ok(s.best);
                    }
                }
            }
        }
        (StartKind::Motion, result)
    } else {
        let sampling = SamplingOptions {
            group: opts.sampling_group,
            refine: variant,
            robust: opts.robust.clone(),
            ..SamplingOptions::default()
        };
        (StartKind::Sampling, estimate_pose_without_initial(&problem, &sampling, &opts.solve).map(|r| r.best))
    };
    FrameResult { frame, variant, result, problem, obs_index, start_kind, time_ms: t0.elapsed().as_secs_f64() * 1e3 }
}

/// Solves every frame with every variant; `on_frame` sees each frame's
/// results (all variants) as soon as they exist.
pub fn run(
    seq: &Sequence,
    opts: &RunOptions,
    on_frame: &mut dyn FnMut(usize, &[FrameResult]),
) -> Vec<Vec<FrameResult>> {
    let mut histories: Vec<Vec<(usize, Pose)>> = vec![Vec::new(); opts.variants.len()];
    let mut all: Vec<Vec<FrameResult>> = vec![Vec::new(); opts.variants.len()];
    for frame in 0..seq.n_frames {
        let mut this = Vec::with_capacity(opts.variants.len());
        for (vi, &v) in opts.variants.iter().enumerate() {
            let r = solve_frame(seq, frame, v, &histories[vi], opts);
            if let Ok(e) = &r.result {
                histories[vi].push((frame, e.pose));
            }
            this.push(r);
        }
        on_frame(frame, &this);
        for (vi, r) in this.into_iter().enumerate() {
            all[vi].push(r);
        }
    }
    all
}

/// One variant's summary over the run.
#[derive(Clone, Debug)]
pub struct Summary {
    pub variant: Variant,
    pub frames: usize,
    /// Frames with a pose (`ok` or `suspect`).
    pub solved: usize,
    pub ok: usize,
    pub suspect: usize,
    pub failed: usize,
    /// Median `sigma0` over the frames with a pose.
    pub median_sigma0: Option<f64>,
    /// Against `ground_truth.csv`, when there is one, over the `ok` frames: (median, max).
    pub rot_err_deg: Option<(f64, f64)>,
    pub center_err: Option<(f64, f64)>,
    /// The same over the `suspect` frames, shown apart.
    pub suspect_rot_err_deg: Option<(f64, f64)>,
    pub suspect_center_err: Option<(f64, f64)>,
    pub mean_inliers: f64,
    pub mean_time_ms: f64,
    pub total_time_ms: f64,
}

fn median_max(mut v: Vec<f64>) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let med = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
    Some((med, v[n - 1]))
}

pub fn summarize(seq: &Sequence, results: &[FrameResult]) -> Summary {
    let variant = results.first().map(|r| r.variant).unwrap_or(Variant::RAndT);
    let ok: Vec<(&FrameResult, &PoseEstimate)> =
        results.iter().filter_map(|r| r.result.as_ref().ok().map(|e| (r, e))).collect();
    let errors = |class: VerdictClass| {
        let (mut rot, mut ctr) = (Vec::new(), Vec::new());
        for (r, e) in ok.iter().filter(|(r, _)| r.class() == class) {
            if let Some(gt) = seq.ground_truth.get(&r.frame) {
                rot.push(e.pose.angle_to(gt).to_degrees());
                ctr.push((e.pose.center() - gt.center()).norm());
            }
        }
        (median_max(rot), median_max(ctr))
    };
    let (rot, ctr) = errors(VerdictClass::Ok);
    let (srot, sctr) = errors(VerdictClass::Suspect);
    let count = |c: VerdictClass| results.iter().filter(|r| r.class() == c).count();
    let sigma0 = median_max(ok.iter().filter_map(|(_, e)| e.sigma0).collect()).map(|m| m.0);
    let total: f64 = results.iter().map(|r| r.time_ms).sum();
    Summary {
        variant,
        frames: results.len(),
        solved: ok.len(),
        ok: count(VerdictClass::Ok),
        suspect: count(VerdictClass::Suspect),
        failed: count(VerdictClass::Failed),
        median_sigma0: sigma0,
        rot_err_deg: rot,
        center_err: ctr,
        suspect_rot_err_deg: srot,
        suspect_center_err: sctr,
        mean_inliers: if ok.is_empty() {
            0.0
        } else {
            ok.iter().map(|(_, e)| e.n_inliers() as f64).sum::<f64>() / ok.len() as f64
        },
        mean_time_ms: if results.is_empty() { 0.0 } else { total / results.len() as f64 },
        total_time_ms: total,
    }
}
