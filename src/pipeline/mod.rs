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
    estimate, estimate_pose_without_initial, PoseEstimate, RobustOptions, SamplingOptions, SolveOptions, Variant,
};
use crate::geometry::RotationGroup;
use crate::sequence::Sequence;
use std::time::Instant;

mod stages;
pub use crate::tracking::{
    frame_problem, predict, prediction, Features, FrameResult, Motion, PredictOptions, Prediction, StartKind, Tracked,
    VerdictClass,
};
pub use stages::{
    run_frontend, run_sequence, ExtensionReport, FrontendMode, NoObserver, Observer, Observers, PipelineOptions, Plan,
    RunReport, Stage, StageTimes,
};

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
    /// The predictor's settings (the motion model's gate noise at its defaults).
    pub fn predict_options(&self) -> PredictOptions {
        PredictOptions {
            motion: self.motion,
            prior_sigma_deg: self.prior_sigma_deg,
            prior_sigma_center: self.prior_sigma_center,
            ..PredictOptions::default()
        }
    }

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

pub use crate::estimators::verdict::chi_square_999;

/// Solves one frame with one variant.
pub fn solve_frame(
    seq: &Sequence,
    frame: usize,
    variant: Variant,
    history: &[Tracked],
    opts: &RunOptions,
) -> FrameResult {
    let t0 = Instant::now();
    let (problem, obs_index) = frame_problem(seq, frame, opts.features);
    let (start_kind, result) = match prediction(seq, frame, history, &opts.predict_options()) {
        Some(p) if p.kind == StartKind::PriorFile => {
            (StartKind::PriorFile, estimate(&problem, variant, &p.pose, p.prior.as_ref(), &opts.solve, &opts.robust))
        }
        Some(p) => {
            let mut result = estimate(&problem, variant, &p.pose, p.prior.as_ref(), &opts.solve, &opts.robust);
            // Verify the hypothesis: a least-squares fit whose cost the noise
            // cannot explain (beyond the 99.9 % point of its chi-square) may be a
            // local minimum the prediction led into; solve from rotation sampling
            // too and keep the lower cost. (With a prior the costs differ by the
            // prior's term, and the prior is the user's word: no re-solve.)
            if variant.method() == Method::LeastSquares && p.prior.is_none() {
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
        }
        None => {
            let sampling = SamplingOptions {
                group: opts.sampling_group,
                refine: variant,
                robust: opts.robust.clone(),
                ..SamplingOptions::default()
            };
            (StartKind::Sampling, estimate_pose_without_initial(&problem, &sampling, &opts.solve).map(|r| r.best))
        }
    };
    FrameResult { frame, variant, result, problem, obs_index, start_kind, time_ms: t0.elapsed().as_secs_f64() * 1e3 }
}

/// Solves one frame with every variant, each from its own history, and
/// appends the solved poses to the histories.
pub fn solve_frame_all(
    seq: &Sequence,
    frame: usize,
    histories: &mut [Vec<Tracked>],
    opts: &RunOptions,
) -> Vec<FrameResult> {
    let mut this = Vec::with_capacity(opts.variants.len());
    for (vi, &v) in opts.variants.iter().enumerate() {
        let r = solve_frame(seq, frame, v, &histories[vi], opts);
        if let Ok(e) = &r.result {
            histories[vi].push(Tracked { frame, pose: e.pose, cov: e.covariance });
        }
        this.push(r);
    }
    this
}

/// Solves every frame with every variant; `on_frame` sees each frame's
/// results (all variants) as soon as they exist.
pub fn run(
    seq: &Sequence,
    opts: &RunOptions,
    on_frame: &mut dyn FnMut(usize, &[FrameResult]),
) -> Vec<Vec<FrameResult>> {
    let mut histories: Vec<Vec<Tracked>> = vec![Vec::new(); opts.variants.len()];
    let mut all: Vec<Vec<FrameResult>> = vec![Vec::new(); opts.variants.len()];
    for frame in 0..seq.n_frames {
        let this = solve_frame_all(seq, frame, &mut histories, opts);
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
