//! `waymark run`: every frame of a sequence solved by every variant.
//!
//! A frame's start and prior come from `priors.csv` when it has a row there;
//! else from the variant's last good poses through the motion model (with
//! the prior covariance the options set, or none); else, for a first frame
//! with nothing given, with no initial estimate: the minimal solvers'
//! consensus and rotation sampling (section 2.4.4; `--start sampling`: the
//! thesis' way alone). A frame that
//! cannot be solved is recorded as failed with its reason, and the next one
//! starts from the last good pose.

use crate::error::Invalid;
use crate::estimators::least_squares::Method;
use crate::estimators::{
    estimate, estimate_pose_without_initial, PoseError, PoseEstimate, RobustOptions, SamplingOptions, SolveOptions,
    Variant,
};
use crate::geometry::RotationGroup;
use crate::io::sequence::Sequence;
use std::time::Instant;

pub mod results;
pub mod single;
mod stages;
pub use crate::frame::{
    frame_problem, predict, prediction, Features, FrameResult, Motion, PredictOptions, Prediction, StartKind, Tracked,
    VerdictClass,
};
pub use stages::{
    learn_at_known_poses, run_frontend, run_sequence, ExtensionReport, FrontendMode, FrontendTotals, Keep,
    LearnedReport, NoObserver, Observer, Observers, PipelineOptions, Plan, RunReport, Stage, StageTimes,
};

/// Options of a run, with the defaults `waymark run` uses (written once,
/// in `Default`; the command line shows them).
#[derive(Clone, Debug, clap::Args)]
pub struct RunOptions {
    /// Comma-separated estimators (default r_and_t,r_and_t_mod; with the
    /// image front end med_r_and_t_mod,msac_mod).
    // (RunOptions::default() holds r_and_t,r_and_t_mod; in a PipelineOptions
    // an empty list is the plan's default, as the command line leaves it)
    #[arg(long, value_delimiter = ',')]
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
    /// How a frame with nothing to start from is solved: `minimal` (MSAC
    /// over the minimal solvers' hypotheses for a robust variant, their P3P
    /// poses among the least squares' starts) or `sampling` (the thesis:
    /// rotation samples, and for a robust variant the thesis' subsets
    /// solved by them). Default minimal.
    #[arg(long, default_value_t = RunOptions::default().start)]
    pub start: Start,
    /// Threads (0: all cores): a frame's variants are solved in parallel,
    /// and an LMedS variant's subsets. The results are the same whatever
    /// the number. Default 0.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Frame-to-frame tracking: on (each frame predicted from the poses
    /// before it) or off (every frame solved from nothing: its prior, its
    /// observations, or with the image front end its keypoints matched to
    /// the model's learned appearance; for unordered images).
    #[arg(long, value_enum, default_value_t)]
    pub tracking: Tracking,
}

/// Whether frames are predicted from the ones before ([`RunOptions::tracking`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Tracking {
    #[default]
    On,
    Off,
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
            start: Start::Minimal,
            jobs: 0,
            tracking: Tracking::On,
        }
    }
}

/// How a frame with no prior and no prediction is started ([`RunOptions::start`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    Minimal,
    Sampling,
}

impl std::fmt::Display for Start {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Start::Minimal => "minimal",
            Start::Sampling => "sampling",
        })
    }
}

impl std::str::FromStr for Start {
    type Err = Invalid;
    fn from_str(s: &str) -> Result<Self, Invalid> {
        match s {
            "minimal" => Ok(Start::Minimal),
            "sampling" => Ok(Start::Sampling),
            _ => Err(Invalid(format!("'{s}' is not minimal or sampling"))),
        }
    }
}

impl RunOptions {
    /// The pose-from-nothing settings for `variant` ([`RunOptions::start`]).
    pub fn sampling_options(&self, variant: Variant) -> SamplingOptions {
        let thesis = self.start == Start::Sampling;
        SamplingOptions {
            group: self.sampling_group,
            refine: variant,
            robust: self.robust.clone(),
            thesis_robust_start: thesis,
            minimal_starts: if thesis { 0 } else { SamplingOptions::default().minimal_starts },
            ..SamplingOptions::default()
        }
    }

    /// The predictor's settings (the motion model's gate noise at its defaults).
    pub fn predict_options(&self) -> PredictOptions {
        PredictOptions {
            motion: self.motion,
            prior_sigma_deg: self.prior_sigma_deg,
            prior_sigma_center: self.prior_sigma_center,
            tracking: self.tracking == Tracking::On,
            ..PredictOptions::default()
        }
    }

    pub fn check(&self) -> Result<(), Invalid> {
        if self.variants.is_empty() {
            return Err(Invalid::new("at least one variant is needed"));
        }
        for (name, v) in
            [("--prior-sigma-deg", self.prior_sigma_deg), ("--prior-sigma-center", self.prior_sigma_center)]
        {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(Invalid(format!("{name} must be positive, not {v}")));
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
    solve_frame_from(seq, frame, variant, history, opts, None)
}

/// [`solve_frame`], started from `start` when given (the front end's pose
/// from nothing, which its observations came from) instead of the
/// variant's own prediction.
fn solve_frame_from(
    seq: &Sequence,
    frame: usize,
    variant: Variant,
    history: &[Tracked],
    opts: &RunOptions,
    start: Option<&crate::frame::Prediction>,
) -> FrameResult {
    let t0 = Instant::now();
    let (problem, obs_index) = frame_problem(seq, frame, opts.features);
    let predicted = start.cloned().or_else(|| prediction(seq, frame, history, &opts.predict_options()));
    let start_kind = predicted.as_ref().map_or(StartKind::Sampling, |p| p.kind);
    // A panic here is a bug of waymark's, not the data's: the frame fails
    // with it (the default hook has printed where) and the run goes on. A
    // producer thread of `run_windows` dying in a solve would also leave the
    // others waiting for it. (Only `problem` and `predicted` are shared
    // with the closure, and neither is read after a panic.)
    let solved = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut result = solve_predicted(&problem, variant, predicted, opts);
        // the track's motion test (a frame the motion model predicted)
        let motion = match (start_kind, &mut result) {
            (StartKind::Motion, Ok(e)) => crate::frame::motion_test(history, frame, opts.predict_options().motion, e),
            _ => None,
        };
        (result, motion)
    }));
    let (result, motion) = solved.unwrap_or_else(|panic| (Err(PoseError::from_panic(&*panic)), None));
    let time_ms = t0.elapsed().as_secs_f64() * 1e3;
    FrameResult { frame, variant, result, problem, obs_index, start_kind, motion, time_ms }
}

/// A frame's solve from its prediction (a prior's, the motion model's, the
/// front end's), or from nothing without one.
fn solve_predicted(
    problem: &crate::estimators::PoseProblem,
    variant: Variant,
    predicted: Option<crate::frame::Prediction>,
    opts: &RunOptions,
) -> Result<PoseEstimate, PoseError> {
    let Some(p) = predicted else {
        return estimate_pose_without_initial(problem, &opts.sampling_options(variant), &opts.solve).map(|r| r.best);
    };
    let result = estimate(problem, variant, &p.pose, p.prior.as_ref(), &opts.solve, &opts.robust);
    if p.kind == StartKind::PriorFile || p.prior.is_some() {
        // the prior is the user's word (and with it, costs differ by the
        // prior's term): no second opinion
        return result;
    }
    match variant.method() {
        Method::LeastSquares => least_squares_second_opinion(problem, variant, result, opts),
        _ => robust_second_opinion(problem, variant, result, opts),
    }
}

/// Verifies a least-squares hypothesis: a fit whose cost the noise cannot
/// explain (beyond the 99.9 % point of its chi-square) may be a local
/// minimum the prediction led into; solved from rotation sampling too, the
/// lower cost is kept.
fn least_squares_second_opinion(
    problem: &crate::estimators::PoseProblem,
    variant: Variant,
    result: Result<PoseEstimate, PoseError>,
    opts: &RunOptions,
) -> Result<PoseEstimate, PoseError> {
    let implausible = result.as_ref().map_or(true, |e| e.verdict.residuals_fail());
    if !implausible {
        return result;
    }
    match estimate_pose_without_initial(problem, &opts.sampling_options(variant), &opts.solve) {
        Ok(s) if result.as_ref().map_or(true, |e| s.best.cost < e.cost) => Ok(s.best),
        _ => result,
    }
}

/// A robust variant's consensus from the prediction can settle on a wrong
/// structure that passes every test when most observations are mismatched
/// and the prediction is off. When half or fewer are inliers, or the
/// verdict or the solve failed, the minimal solvers' consensus from
/// nothing (as PoseLib always starts) is a second opinion, and the better
/// MSAC score at the variant's cut wins. Frames with a majority of inliers
/// are kept as solved.
fn robust_second_opinion(
    problem: &crate::estimators::PoseProblem,
    variant: Variant,
    result: Result<PoseEstimate, PoseError>,
    opts: &RunOptions,
) -> Result<PoseEstimate, PoseError> {
    let weak = result.as_ref().map_or(true, |e| 2 * e.n_inliers() <= problem.n_obs() || !e.verdict.is_ok());
    if !weak {
        return result;
    }
    let Ok(s) = estimate_pose_without_initial(problem, &opts.sampling_options(variant), &opts.solve) else {
        return result;
    };
    let better = match &result {
        Ok(e) => {
            let cut = e.inlier_cut.or(s.best.inlier_cut).unwrap_or(opts.robust.threshold);
            let score =
                |p: &crate::geometry::Pose| crate::estimators::robust::consensus_score(problem, variant, p, cut);
            score(&s.best.pose) < score(&e.pose)
        }
        Err(_) => true,
    };
    if better {
        Ok(s.best)
    } else {
        result
    }
}

/// The poses a variant's predictor keeps: the motion model reads the last
/// two trusted ones, the motion test the innovations of the last
/// [`crate::frame::MOTION_WINDOW`] (and a few flagged between them).
const HISTORY: usize = 2 * crate::frame::MOTION_WINDOW;

/// Flagged poses in a row after which the track follows them: the camera
/// did move so (a new track starts there, its motion unknown).
const RESTART: usize = 3;

/// Appends a solved pose to a variant's history (of the last `HISTORY`),
/// and distrusts the earlier pose it refutes ([`crate::frame::MotionTest`]).
/// After `RESTART` poses in a row that the motion test flagged, the
/// track restarts on them: they are trusted, and what came before is
/// forgotten.
pub fn remember(history: &mut Vec<Tracked>, t: Tracked) {
    if let Some(f) = t.refutes {
        for old in history.iter_mut().filter(|o| o.frame == f) {
            old.trusted = false;
        }
    }
    history.push(t);
    let flagged = history.iter().rev().take_while(|t| !t.trusted).count();
    if flagged >= RESTART {
        history.drain(..history.len() - flagged);
        for t in history.iter_mut() {
            (t.trusted, t.innovation) = (true, None);
        }
    }
    if history.len() > HISTORY {
        history.drain(..history.len() - HISTORY);
    }
}

/// Solves one frame with every variant, each from its own history, and
/// appends the solved poses to the histories.
pub(crate) fn solve_frame_all(
    seq: &Sequence,
    frame: usize,
    histories: &mut [Vec<Tracked>],
    opts: &RunOptions,
    start: Option<&crate::frame::Prediction>,
) -> Vec<FrameResult> {
    // each variant from its own history: independent, so they run in
    // parallel (on the pool of `run`, or rayon's global one) with the same
    // results as one after the other
    use rayon::prelude::*;
    let solve = |(vi, h): (usize, &mut Vec<Tracked>)| {
        let r = solve_frame_from(seq, frame, opts.variants[vi], h, opts, start);
        if let Some(t) = Tracked::of(&r) {
            remember(h, t);
        }
        r
    };
    if rayon::current_num_threads() == 1 || opts.variants.len() < 2 {
        histories.iter_mut().enumerate().map(solve).collect()
    } else {
        histories.par_iter_mut().enumerate().map(solve).collect()
    }
}

/// Solves every frame with every variant from its given observations (no
/// front end, no extension, no observer: the estimators' part of
/// [`run_sequence`]); `on_frame` sees each frame's results (all variants) as
/// soon as they exist.
pub fn solve_sequence(
    seq: &Sequence,
    opts: &RunOptions,
    on_frame: &mut dyn FnMut(usize, &[FrameResult]),
) -> Vec<Vec<FrameResult>> {
    let nv = opts.variants.len();
    let mut all: Vec<Vec<FrameResult>> = vec![Vec::new(); nv];
    let pool = job_pool(opts.jobs);
    let mut histories: Vec<Vec<Tracked>> = vec![Vec::new(); nv];
    run_frames(seq, 0..seq.n_frames, &mut histories, opts, pool.as_ref(), &mut |frame, this| {
        on_frame(frame, &this);
        for (vi, r) in this.into_iter().enumerate() {
            all[vi].push(r);
        }
    });
    all
}

/// Solves `frames` with every variant, each from its history (which it
/// extends), on `pool` (or rayon's global one); `on_frame` takes each
/// frame's results (all variants), in frame order, as soon as they exist.
pub(crate) fn run_frames(
    seq: &Sequence,
    frames: std::ops::Range<usize>,
    histories: &mut [Vec<Tracked>],
    opts: &RunOptions,
    pool: Option<&rayon::ThreadPool>,
    on_frame: &mut dyn FnMut(usize, Vec<FrameResult>),
) {
    let windows = Windows::whole(seq);
    let first = frames.start;
    let frames = first..frames.end.min(seq.n_frames);
    // (a whole sequence has no window to read: nothing can fail here)
    let _ = run_windows(&windows, frames, histories, opts, pool, &mut |_, f, rs| {
        on_frame(f, rs);
        true
    });
}

/// Where the variants read the frames' observations: the sequence itself
/// when it holds them all, or, for a sequence opened with
/// [`crate::io::sequence::open_sequence`], windows of `size` frames
/// ([`Sequence::window`]: their observations and per-frame rows) read on
/// first use and dropped once every variant and the consumer are past them.
pub(crate) struct Windows<'a> {
    seq: &'a Sequence,
    size: usize,
    cache: std::sync::Mutex<std::collections::BTreeMap<usize, std::sync::Arc<Sequence>>>,
}

/// One window of a [`Windows`]: the sequence with those frames' observations.
#[derive(Clone)]
pub(crate) enum Window<'a> {
    Whole(&'a Sequence),
    Part(std::sync::Arc<Sequence>),
}

impl std::ops::Deref for Window<'_> {
    type Target = Sequence;
    fn deref(&self) -> &Sequence {
        match self {
            Window::Whole(s) => s,
            Window::Part(s) => s,
        }
    }
}

impl<'a> Windows<'a> {
    /// The sequence's observations as they are (all of them in memory).
    pub fn whole(seq: &'a Sequence) -> Self {
        Windows { seq, size: seq.n_frames.max(1), cache: Default::default() }
    }

    /// Windows of `size` frames when the sequence is opened for streaming, else [`Windows::whole`].
    pub fn new(seq: &'a Sequence, size: usize) -> Self {
        match seq.observation_file {
            Some(_) => Windows { seq, size: size.max(1), cache: Default::default() },
            None => Self::whole(seq),
        }
    }

    pub fn size(&self) -> usize {
        self.size
    }

    /// The window that holds `frame`'s observations (read on first use).
    pub fn get(&self, frame: usize) -> std::result::Result<Window<'a>, crate::io::sequence::SeqError> {
        if self.seq.observation_file.is_none() {
            return Ok(Window::Whole(self.seq));
        }
        let w = frame / self.size;
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = cache.get(&w) {
            return Ok(Window::Part(s.clone()));
        }
        let s = std::sync::Arc::new(self.seq.window(w * self.size..((w + 1) * self.size).min(self.seq.n_frames))?);
        cache.insert(w, s.clone());
        Ok(Window::Part(s))
    }

    /// Drops the windows before the one of `frame`.
    fn release_before(&self, frame: usize) {
        let w = frame / self.size;
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        cache.retain(|k, _| *k >= w);
    }
}

/// Windows a variant may run ahead of the slowest one (and so of the
/// consumer): bounds the results and windows held.
const LEAD_WINDOWS: usize = 2;

/// What the variants' threads and the consumer share: frames consumed,
/// solve permits free (the `--jobs` threads), and whether to stop.
struct Gate {
    state: std::sync::Mutex<(usize, usize, bool)>,
    cv: std::sync::Condvar,
}

impl Gate {
    fn lock(&self) -> std::sync::MutexGuard<'_, (usize, usize, bool)> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Waits until `ok` holds (or the run stops: then false).
    fn wait(&self, mut ok: impl FnMut(&mut (usize, usize, bool)) -> bool) -> bool {
        let mut s = self.lock();
        loop {
            if s.2 {
                return false;
            }
            if ok(&mut s) {
                return true;
            }
            s = self.cv.wait(s).unwrap_or_else(|e| e.into_inner());
        }
    }

    fn update(&self, f: impl FnOnce(&mut (usize, usize, bool))) {
        f(&mut self.lock());
        self.cv.notify_all();
    }
}

/// Solves `frames` with every variant, each from its history (which it
/// extends), reading the observations from `windows`; `on_frame` takes each
/// frame's window, index and results (all variants), in frame order, as
/// soon as they exist, and returns false to stop the run. With more than
/// one thread, each variant runs through the frames on a thread of its own
/// (it depends on its own poses only; with a prior for every frame, on
/// none, and a window's frames are solved in parallel), at most
/// [`LEAD_WINDOWS`] windows ahead of the slowest, its solves on one of the pool's threads' worth of
/// permits; no frame waits for the others' slowest variant, and an LMedS
/// variant's subsets spread over the pool. The results are the same
/// whatever the threads.
pub(crate) fn run_windows<'a>(
    windows: &Windows<'a>,
    frames: std::ops::Range<usize>,
    histories: &mut [Vec<Tracked>],
    opts: &RunOptions,
    pool: Option<&rayon::ThreadPool>,
    on_frame: &mut dyn FnMut(&Sequence, usize, Vec<FrameResult>) -> bool,
) -> std::result::Result<(), crate::io::sequence::SeqError> {
    let nv = opts.variants.len();
    let threads = pool.map_or_else(rayon::current_num_threads, |p| p.current_num_threads());
    let sequential = |histories: &mut [Vec<Tracked>],
                      on_frame: &mut dyn FnMut(&Sequence, usize, Vec<FrameResult>) -> bool| {
        for frame in frames.clone() {
            let win = windows.get(frame)?;
            let this = in_pool(pool, || solve_frame_all(&win, frame, histories, opts, None));
            if !on_frame(&win, frame, this) {
                break;
            }
            windows.release_before(frame);
        }
        Ok(())
    };
    // with a prior for every frame (priors.csv), no frame of a variant
    // depends on the one before: a variant's frames run in parallel too
    let independent = frames.clone().all(|f| windows.seq.priors.contains_key(&f));
    if threads == 1 || (nv < 2 && !independent) {
        return sequential(histories, on_frame);
    }
    // the solves run on the pool's threads (the variants' own threads only
    // wait for them): allocation stays in the pool's few malloc arenas,
    // where freed memory is reused (solved on five threads, glibc's
    // per-thread arenas grew the peak memory by a third over 3000 frames)
    let own;
    let pool = match pool {
        Some(p) => p,
        None => match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
            Ok(p) => {
                own = p;
                &own
            }
            Err(_) => return sequential(histories, on_frame),
        },
    };
    let (size, first) = (windows.size(), frames.start);
    let gate = Gate { state: std::sync::Mutex::new((first, threads, false)), cv: std::sync::Condvar::new() };
    let (tx, rx) = std::sync::mpsc::channel::<Sent>();
    let producers = Producers { windows, frames: frames.clone(), opts, pool, gate: &gate, size, independent };
    std::thread::scope(|s| {
        for (vi, history) in histories.iter_mut().enumerate() {
            let (tx, producers) = (tx.clone(), &producers);
            s.spawn(move || {
                // a producer that panics stops the others (the consumer then
                // sees every sender gone), and the scope passes the panic on
                let _stop = StopOnPanic(producers.gate);
                producers.produce(vi, history, &tx)
            });
        }
        drop(tx);
        // the producers stop when the consumer is done, or panics
        let _stop = Stop(&gate);
        consume(windows, &rx, first, nv, &gate, on_frame)
    })
}

/// Stops a [`run_windows`]'s producers when dropped.
struct Stop<'g>(&'g Gate);

impl Drop for Stop<'_> {
    fn drop(&mut self) {
        self.0.update(|st| st.2 = true);
    }
}

/// Stops them when dropped by a panic (a producer thread that dies).
struct StopOnPanic<'g>(&'g Gate);

impl Drop for StopOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.update(|st| st.2 = true);
        }
    }
}

/// A variant's frame result (or the window that could not be read), sent
/// from its producer thread to the consumer.
type Sent = (usize, std::result::Result<FrameResult, crate::io::sequence::SeqError>);

/// What every variant's producer thread of [`run_windows`] shares.
struct Producers<'w, 'a> {
    windows: &'w Windows<'a>,
    frames: std::ops::Range<usize>,
    opts: &'w RunOptions,
    pool: &'w rayon::ThreadPool,
    gate: &'w Gate,
    size: usize,
    /// Every frame has its prior: no frame depends on the one before.
    independent: bool,
}

impl Producers<'_, '_> {
    /// Variant `vi`'s frames solved in order from its history, each sent to
    /// the consumer; no more than [`LEAD_WINDOWS`] windows ahead of it, and
    /// no more solves at once than the pool has threads.
    fn produce(&self, vi: usize, history: &mut Vec<Tracked>, tx: &std::sync::mpsc::Sender<Sent>) {
        let (frames, gate, size, opts) = (&self.frames, self.gate, self.size, self.opts);
        let mut frame = frames.start;
        while frame < frames.end {
            if !gate.wait(|st| frame < st.0 + LEAD_WINDOWS * size) {
                return;
            }
            let win = match self.windows.get(frame) {
                Ok(w) => w,
                Err(e) => {
                    let _ = tx.send((vi, Err(e)));
                    return;
                }
            };
            let seq: &Sequence = &win;
            let end = ((frame / size + 1) * size).min(frames.end);
            let variant = opts.variants[vi];
            if self.independent {
                // the window's frames are solved in parallel (the history is never read)
                use rayon::prelude::*;
                let rs: Vec<FrameResult> = self.pool.install(|| {
                    (frame..end).into_par_iter().map(|f| solve_frame(seq, f, variant, &[], opts)).collect()
                });
                for r in rs {
                    if tx.send((vi, Ok(r))).is_err() {
                        return;
                    }
                }
                frame = end;
                continue;
            }
            for f in frame..end {
                let permit = gate.wait(|st| {
                    let free = st.1 > 0;
                    if free {
                        st.1 -= 1;
                    }
                    free
                });
                if !permit {
                    return;
                }
                let r = self.pool.install(|| solve_frame(seq, f, variant, history, opts));
                gate.update(|st| st.1 += 1);
                if let Some(t) = Tracked::of(&r) {
                    remember(history, t);
                }
                if tx.send((vi, Ok(r))).is_err() {
                    return;
                }
            }
            frame = end;
        }
    }
}

/// The consumer of [`run_windows`]: each frame's results of every variant,
/// in frame order, handed to `on_frame` (until it says stop), the windows
/// behind released and the producers let on.
fn consume(
    windows: &Windows,
    rx: &std::sync::mpsc::Receiver<Sent>,
    first: usize,
    nv: usize,
    gate: &Gate,
    on_frame: &mut dyn FnMut(&Sequence, usize, Vec<FrameResult>) -> bool,
) -> std::result::Result<(), crate::io::sequence::SeqError> {
    let mut pending: Vec<std::collections::VecDeque<FrameResult>> = vec![Default::default(); nv];
    let mut frame = first;
    while let Ok((vi, r)) = rx.recv() {
        pending[vi].push_back(r?);
        while pending.iter().all(|q| !q.is_empty()) {
            let this: Vec<FrameResult> = pending.iter_mut().filter_map(|q| q.pop_front()).collect();
            let win = windows.get(frame)?;
            if !on_frame(&win, frame, this) {
                return Ok(());
            }
            frame += 1;
            windows.release_before(frame.saturating_sub(1));
            gate.update(|st| st.0 = frame);
        }
    }
    Ok(())
}

/// A pool of `jobs` threads; `None` for rayon's global pool (0: all cores).
pub(crate) fn job_pool(jobs: usize) -> Option<rayon::ThreadPool> {
    (jobs > 0).then(|| rayon::ThreadPoolBuilder::new().num_threads(jobs).build().ok()).flatten()
}

/// `f` on `pool`, or where it is called without one.
pub(crate) fn in_pool<R: Send>(pool: Option<&rayon::ThreadPool>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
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
    let mut b = SummaryBuilder::new(results.first().map(|r| r.variant).unwrap_or(Variant::RAndT));
    for r in results {
        b.add(seq, r);
    }
    b.finish()
}

/// A [`Summary`] gathered a frame at a time (a long run keeps these
/// numbers, not its frames).
#[derive(Clone, Debug)]
pub struct SummaryBuilder {
    variant: Variant,
    frames: usize,
    solved: usize,
    counts: [usize; 3],
    sigma0: Vec<f64>,
    /// Errors against ground truth: rotation (deg) and center, of the `ok` and the `suspect` frames.
    rot: [Vec<f64>; 2],
    ctr: [Vec<f64>; 2],
    inliers: f64,
    time_ms: f64,
}

impl SummaryBuilder {
    pub fn new(variant: Variant) -> Self {
        SummaryBuilder {
            variant,
            frames: 0,
            solved: 0,
            counts: [0; 3],
            sigma0: Vec::new(),
            rot: Default::default(),
            ctr: Default::default(),
            inliers: 0.0,
            time_ms: 0.0,
        }
    }

    /// One frame's result (`seq` for its ground truth).
    pub fn add(&mut self, seq: &Sequence, r: &FrameResult) {
        let class = r.class();
        self.frames += 1;
        self.time_ms += r.time_ms;
        self.counts[class as usize] += 1;
        let Ok(e) = &r.result else { return };
        self.solved += 1;
        self.inliers += e.n_inliers() as f64;
        self.sigma0.extend(e.sigma0);
        if let Some(gt) = seq.ground_truth.get(&r.frame) {
            let k = if class == VerdictClass::Ok { 0 } else { 1 };
            self.rot[k].push(e.pose.angle_to(gt).to_degrees());
            self.ctr[k].push((e.pose.center() - gt.center()).norm());
        }
    }

    pub fn finish(&self) -> Summary {
        Summary {
            variant: self.variant,
            frames: self.frames,
            solved: self.solved,
            ok: self.counts[VerdictClass::Ok as usize],
            suspect: self.counts[VerdictClass::Suspect as usize],
            failed: self.counts[VerdictClass::Failed as usize],
            median_sigma0: median_max(self.sigma0.clone()).map(|m| m.0),
            rot_err_deg: median_max(self.rot[0].clone()),
            center_err: median_max(self.ctr[0].clone()),
            suspect_rot_err_deg: median_max(self.rot[1].clone()),
            suspect_center_err: median_max(self.ctr[1].clone()),
            mean_inliers: if self.solved == 0 { 0.0 } else { self.inliers / self.solved as f64 },
            mean_time_ms: if self.frames == 0 { 0.0 } else { self.time_ms / self.frames as f64 },
            total_time_ms: self.time_ms,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::research::synth::{scene, synthesize, SynthOptions};

    /// A consumer that panics mid-run (the recording's, a caller's
    /// `on_frame`) passes its panic on, and the variants' threads, waiting
    /// to run ahead of it, stop instead of waiting for ever: 12 frames in
    /// windows of 2, three variants on two threads, a panic at frame 3.
    #[test]
    fn a_panicking_consumer_stops_the_run() {
        let opts = SynthOptions { frames: 12, seed: 4, render: false, ..SynthOptions::default() };
        let seq = synthesize(&scene("hallway", 12, 4).unwrap(), &opts).sequence;
        let windows = Windows { seq: &seq, size: 2, cache: Default::default() };
        let ro =
            RunOptions { variants: vec![Variant::RAndT, Variant::MsacMod, Variant::TukWts], ..RunOptions::default() };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let mut histories = vec![Vec::new(); 3];
        let mut seen = Vec::new();
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run_windows(&windows, 0..12, &mut histories, &ro, Some(&pool), &mut |_, f, rs| {
                assert!(f != 3, "the consumer's panic");
                seen.push((f, rs.len()));
                true
            })
        }));
        assert!(run.is_err(), "the consumer's panic was not passed on");
        assert_eq!(seen, [(0, 3), (1, 3), (2, 3)], "frames consumed before the panic");
    }

    /// A panic inside a solve fails the frame with its message.
    #[test]
    fn a_panic_in_a_solve_is_an_internal_error() {
        let e = std::panic::catch_unwind(|| -> usize { panic!("index 11 out of range") }).unwrap_err();
        assert_eq!(PoseError::from_panic(&*e), PoseError::Internal("index 11 out of range".into()));
        let e = std::panic::catch_unwind(|| -> usize { panic!("{} of {}", 11, 10) }).unwrap_err();
        assert_eq!(PoseError::from_panic(&*e), PoseError::Internal("11 of 10".into()));
        assert!(PoseError::from_panic(&*e).to_string().starts_with("internal error (a bug in waymark"));
    }
}
