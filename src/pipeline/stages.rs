//! The stage order of `waymark run`, in the library: the image front end
//! (when it runs) -> pose per frame and variant -> model extension ->
//! results. Whatever watches the run (the recording, a progress bar, a
//! user's own code) is an [`Observer`]; the stages do not know who listens.

use super::{FrameResult, RunOptions, Summary};
use crate::estimators::Variant;
use crate::extension::{ExtendMode, ExtendOptions, Extension};
use crate::frontend::{FrameReport, FrontendOptions};
use crate::geometry::Vec3;
use crate::io::sequence::Sequence;
use crate::model::Model;
use crate::{Error, Result};
use std::time::Instant;

/// When the image front end runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum FrontendMode {
    /// When the sequence has frames but no observations.
    #[default]
    Auto,
    /// Always (its matches extend the given observations).
    On,
    Off,
}

/// What a run keeps of its frames: an option of [`run_sequence`].
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Keep {
    /// Every frame's results (and the front end's reports) stay in the
    /// report, which [`RunReport::write_results`] writes.
    #[default]
    Frames,
    /// None: each frame's results go to the observer, the summaries, the
    /// extension and (with `results`) the results folder, then are dropped;
    /// a sequence opened with [`crate::io::sequence::open_sequence`] is read a
    /// window of frames at a time. Memory stays flat however many frames
    /// there are (beyond the extension's tracks); the numbers and files are
    /// those of [`Keep::Frames`].
    Stream { results: Option<std::path::PathBuf> },
}

/// Everything `waymark run` is told, as the command line takes it.
#[derive(Clone, Debug, clap::Args)]
pub struct PipelineOptions {
    /// The solves' settings; its `variants` empty (the default here): the
    /// plan's (r_and_t,r_and_t_mod; with the image front end
    /// med_r_and_t_mod,msac_mod).
    #[command(flatten)]
    pub run: RunOptions,
    /// Extend and refine the model by induced stereo (section 4.3): batch, or sequential:N.
    #[arg(long)]
    pub extend: Option<ExtendMode>,
    /// The variant whose poses extension uses (default: the first of --variants).
    #[arg(long)]
    pub extend_with: Option<Variant>,
    /// The image front end (corners, tracks, segments, model-guided
    /// matching): auto runs it when the sequence has frames but no
    /// observations.csv.
    #[arg(long, value_enum, default_value_t)]
    pub frontend: FrontendMode,
    /// Through a real lens, how the front end reaches the pinhole image:
    /// features (undistort the features' coordinates) or image (resample each frame).
    #[arg(long, value_enum, default_value_t)]
    pub undistort: crate::frontend::Undistort,
    /// What the front end measures: features (corners and segments detected,
    /// tracked and matched), edges (moving edges searched along each visible
    /// model line from the prediction; no detection) or hybrid (edges and
    /// KLT points on the model's faces, or on its points without faces).
    #[arg(long, value_enum, default_value_t)]
    pub measure: crate::frontend::Measure,
    /// When the features front end detects corners and segments: every-frame,
    /// or when-short (the tracking mode: followed from frame to frame, and
    /// detected only where they run short: docs/methods.md).
    #[arg(long, value_enum, default_value_t)]
    pub detect: crate::frontend::Detect,
    /// Learn the model's appearance: keypoint descriptors attached to the
    /// model points at the first variant's `ok` poses (and, with faces, new
    /// keypoints where the frames' keypoints lie on them), written to the
    /// results' `model.json` for pose from nothing later.
    #[arg(long)]
    pub learn: bool,
    /// The front end's settings (its features follow `--features`, its
    /// undistortion `--undistort`, its measurements `--measure`).
    #[arg(skip)]
    pub frontend_options: FrontendOptions,
    /// Set (by a signal handler, say) to stop the run: the frame in hand is
    /// finished, the results are written for the frames done, and the
    /// report's `interrupted` says how many.
    #[arg(skip)]
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// What the run keeps of its frames (default: all of them).
    #[arg(skip)]
    pub keep: Keep,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions {
            run: RunOptions { variants: Vec::new(), ..RunOptions::default() },
            extend: None,
            extend_with: None,
            frontend: FrontendMode::Auto,
            undistort: crate::frontend::Undistort::default(),
            measure: crate::frontend::Measure::default(),
            detect: crate::frontend::Detect::default(),
            learn: false,
            frontend_options: FrontendOptions::default(),
            stop: None,
            keep: Keep::Frames,
        }
    }
}

/// What a run will do, decided from the options and the sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub variants: Vec<Variant>,
    pub frontend: bool,
    /// The extension's mode and the variant whose poses it takes.
    pub extend: Option<(ExtendMode, Variant)>,
}

impl PipelineOptions {
    /// Checks the options against each other and decides the plan.
    pub fn plan(&self, seq: &Sequence) -> Result<Plan> {
        let frontend = match self.frontend {
            FrontendMode::On => true,
            FrontendMode::Off => false,
            FrontendMode::Auto => !seq.frames.is_empty() && !seq.has_observations(),
        };
        if frontend && seq.frames.is_empty() {
            return Err(Error::Options(format!(
                "{}: --frontend on needs frames (the sequence has none)",
                seq.root.display()
            )));
        }
        let variants = match self.run.variants.as_slice() {
            // moving edges give a line one observation each: a box's 7-9
            // lines are too few for a consensus' support test, not for
            // Tukey's weights (ViSP's)
            [] if frontend && self.measure != crate::frontend::Measure::Features => vec![Variant::TukWts],
            [] if frontend => vec![Variant::MedRAndTMod, Variant::MsacMod],
            [] => vec![Variant::RAndT, Variant::RAndTMod],
            given => given.to_vec(),
        };
        RunOptions { variants: variants.clone(), ..self.run.clone() }.check()?;
        let extend = match (self.extend, self.extend_with) {
            (None, Some(_)) => return Err(Error::Options("--extend-with needs --extend".into())),
            (None, None) => None,
            (Some(mode), with) => {
                let v = with.unwrap_or(variants[0]);
                if !variants.contains(&v) {
                    return Err(Error::Options(format!("--extend-with {v} is not one of --variants")));
                }
                Some((mode, v))
            }
        };
        Ok(Plan { variants, frontend, extend })
    }
}

/// A stage of the run, for progress reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// `waymark features`: the front end alone.
    FrontEnd,
    /// The frames (with the front end when it runs, and the extension,
    /// which takes each frame as it comes).
    Pose,
}

/// Watches a run. Every method has a default that does nothing; an error
/// stops the run (the recording could not be written, say).
pub trait Observer {
    /// Before anything runs: the sequence and what will be done.
    fn start(&mut self, _seq: &Sequence, _plan: &Plan) -> Result<()> {
        Ok(())
    }
    /// A stage begins with this many steps.
    fn stage(&mut self, _stage: Stage, _steps: usize) {}
    /// The front end finished a frame.
    fn frontend_frame(&mut self, _seq: &Sequence, _report: &FrameReport) -> Result<()> {
        Ok(())
    }
    /// Every variant solved a frame (`seq` holds the observations solved from).
    fn frame(&mut self, _seq: &Sequence, _frame: usize, _results: &[FrameResult]) -> Result<()> {
        Ok(())
    }
    /// Whether [`Observer::extension`] should see the model as it grows
    /// (computing it costs a solve of the extension per snapshot).
    fn wants_extension_snapshots(&self) -> bool {
        false
    }
    /// The extension from the frames up to `frame`, the rays of that frame
    /// to the new and refined points, and the mean error against
    /// `ground_truth_points.csv` when there is one.
    fn extension(&mut self, _frame: usize, _ext: &Extension, _rays: &[(Vec3, Vec3)], _mean: Option<f64>) -> Result<()> {
        Ok(())
    }
}

/// An observer that watches nothing.
pub struct NoObserver;
impl Observer for NoObserver {}

/// Several observers, each told everything in turn.
pub struct Observers<'a>(pub Vec<&'a mut dyn Observer>);

impl Observer for Observers<'_> {
    fn start(&mut self, seq: &Sequence, plan: &Plan) -> Result<()> {
        self.0.iter_mut().try_for_each(|o| o.start(seq, plan))
    }
    fn stage(&mut self, stage: Stage, steps: usize) {
        self.0.iter_mut().for_each(|o| o.stage(stage, steps))
    }
    fn frontend_frame(&mut self, seq: &Sequence, report: &FrameReport) -> Result<()> {
        self.0.iter_mut().try_for_each(|o| o.frontend_frame(seq, report))
    }
    fn frame(&mut self, seq: &Sequence, frame: usize, results: &[FrameResult]) -> Result<()> {
        self.0.iter_mut().try_for_each(|o| o.frame(seq, frame, results))
    }
    fn wants_extension_snapshots(&self) -> bool {
        self.0.iter().any(|o| o.wants_extension_snapshots())
    }
    fn extension(&mut self, frame: usize, ext: &Extension, rays: &[(Vec3, Vec3)], mean: Option<f64>) -> Result<()> {
        self.0.iter_mut().try_for_each(|o| o.extension(frame, ext, rays, mean))
    }
}

/// The extension a run made.
#[derive(Clone, Debug)]
pub struct ExtensionReport {
    pub mode: ExtendMode,
    pub variant: Variant,
    pub extension: Extension,
    /// Mean error of the new and refined points against `ground_truth_points.csv`, and over how many.
    pub mean_error: Option<(f64, usize)>,
    /// Per new or refined line with a true one: (id, angle deg, end-point offset over depth).
    pub line_errors: Vec<(String, f64, f64)>,
}

/// How long each stage took, milliseconds.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimes {
    pub frontend_ms: f64,
    /// The solves themselves (the sum of the frames' `time_ms`).
    pub solve_ms: f64,
    /// The pose stage with its observers.
    pub pose_stage_ms: f64,
    pub extension_ms: f64,
}

/// What a run found.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// The sequence as solved: with the front end, its observations in
    /// place of (or after) the given ones. (A streamed run keeps none.)
    pub sequence: Sequence,
    pub plan: Plan,
    /// Per variant (in `plan.variants` order), per frame; empty per
    /// variant when the run kept no frame ([`Keep::Stream`]).
    pub results: Vec<Vec<FrameResult>>,
    pub summaries: Vec<Summary>,
    /// The front end's reports per frame ([`Keep::Frames`] only).
    pub frontend: Option<Vec<FrameReport>>,
    /// The front end's totals over the frames (either way).
    pub frontend_totals: Option<FrontendTotals>,
    pub extension: Option<ExtensionReport>,
    /// The model after extension (the input model without it).
    pub model: Model,
    pub times: StageTimes,
    /// The run kept no frame ([`Keep::Stream`]): its results went to their
    /// folder as the frames came, and `results` is empty.
    pub streamed: bool,
    /// `Some(n)`: stopped by [`PipelineOptions::stop`] after its first `n`
    /// frames (everything here, results and extension, is of those frames).
    pub interrupted: Option<usize>,
    /// `--learn`: what was learned, and the frames that could not be read.
    pub learned: Option<LearnedReport>,
}

/// What `--learn` learned.
#[derive(Clone, Debug, Default)]
pub struct LearnedReport {
    pub frames: usize,
    /// Model points that took descriptors, and new keypoints on faces.
    pub points: usize,
    pub new_points: usize,
    pub descriptors: usize,
    /// Model lines that learned their edge contrast.
    pub lines: usize,
    pub skipped: Vec<(usize, String)>,
}

impl LearnedReport {
    /// The summary's lines on it.
    pub fn text(&self) -> String {
        let mut t = format!(
            "learned: {} descriptors on {} model points and {} new keypoints on faces, and the edge contrast of {} lines, from {} frames\n",
            self.descriptors, self.points, self.new_points, self.lines, self.frames
        );
        for (f, why) in &self.skipped {
            t += &format!("  learning skipped frame {f}: {why}\n");
        }
        t
    }
}

/// The front end's counts summed over a run's frames (the summary's line).
#[derive(Clone, Copy, Debug, Default)]
pub struct FrontendTotals {
    pub frames: usize,
    pub matched_frames: usize,
    pub corners: usize,
    pub live_tracks: usize,
    pub segments: usize,
    pub point_matches: usize,
    pub line_matches: usize,
    pub rejected: usize,
    /// Frames started from nothing (keypoints matched to the learned appearance).
    pub relocalized: usize,
    /// Frames whose segments were detected (all the features front end's,
    /// but in its tracking mode; none with moving edges).
    pub segments_detected: usize,
    pub time_ms: f64,
}

impl FrontendTotals {
    fn add(&mut self, r: &FrameReport) {
        self.frames += 1;
        self.matched_frames += r.failure.is_none() as usize;
        self.corners += r.corners.len();
        self.live_tracks += r.live_tracks;
        self.segments += r.segments.len();
        self.point_matches += r.matched.len();
        self.line_matches += r.matched_lines.len();
        self.rejected += r.rejected;
        self.relocalized += r.relocalized as usize;
        self.segments_detected += r.segments_detected as usize;
        self.time_ms += r.time_ms;
    }
}

impl RunReport {
    /// Every frame of every variant is `ok`.
    pub fn all_ok(&self) -> bool {
        self.summaries.iter().all(|s| s.ok == s.frames)
    }

    /// Writes `poses.json`, `model.json` and the trajectories (each whole).
    /// (A streamed run wrote them as it went: there is nothing here to write.)
    pub fn write_results(&self, dir: &std::path::Path) -> Result<()> {
        if self.streamed {
            return Err(Error::Options("a streamed run keeps no frames: give Keep::Stream the results folder".into()));
        }
        crate::pipeline::results::write_results(dir, &self.model, &self.results, &self.sequence.ground_truth)
    }
}

/// Runs a sequence, the one way to: the front end when the plan says so,
/// every frame with every variant, the extension when asked for; the
/// observer sees each step. `opts.keep` says what the report holds: every
/// frame's results ([`Keep::Frames`], the default), or none, each written
/// and dropped as it comes ([`Keep::Stream`], for runs too long to hold).
/// The sequence is `&mut` so that one opened with
/// [`crate::io::sequence::open_sequence`] can read its frames a window at a
/// time; a sequence read whole is left as it was.
pub fn run_sequence(seq: &mut Sequence, opts: &PipelineOptions, observer: &mut dyn Observer) -> Result<RunReport> {
    match &opts.keep {
        Keep::Frames => drive(seq, opts, observer, None, true),
        Keep::Stream { results } => drive(seq, opts, observer, results.as_deref(), false),
    }
}

/// Frames read (for a streamed sequence) and solved at a time: the
/// variants run through a window in parallel and wait for each other at
/// its end.
const WINDOW: usize = 32;

/// What a run gathers from its frames as they come.
struct Tally {
    keep: bool,
    results: Vec<Vec<FrameResult>>,
    summaries: Vec<crate::pipeline::SummaryBuilder>,
    writer: Option<crate::pipeline::results::ResultsWriter>,
    extension: Option<ExtensionTally>,
    reports: Vec<FrameReport>,
    frontend: FrontendTotals,
    solve_ms: f64,
    extension_ms: f64,
    /// `--learn`: the model's appearance from the first variant's `ok` frames.
    learner: Option<crate::frontend::relocalize::Learner>,
    /// Frames learning could not read, and why.
    learn_skipped: Vec<(usize, String)>,
}

/// The extension fed a frame at a time, and, for an observer that asks,
/// the model as it grows: at up to 200 frames, each from the frames up to it.
struct ExtensionTally {
    vi: usize,
    mode: ExtendMode,
    variant: Variant,
    builder: crate::extension::ExtensionBuilder,
    snapshots: Option<Vec<usize>>,
    report: Option<ExtensionReport>,
}

impl ExtensionTally {
    /// The report of the extension as it stands (line errors, which need
    /// every frame's ground truth, come after the run).
    fn report_of(&self, extension: Extension, mean_error: Option<(f64, usize)>) -> ExtensionReport {
        ExtensionReport { mode: self.mode, variant: self.variant, extension, mean_error, line_errors: Vec::new() }
    }
}

impl Tally {
    fn new(
        seq: &Sequence,
        plan: &Plan,
        observer: &dyn Observer,
        keep: bool,
        writer: Option<crate::pipeline::results::ResultsWriter>,
    ) -> Tally {
        let extension = plan.extend.map(|(mode, variant)| {
            let eo = ExtendOptions { mode, ..Default::default() };
            ExtensionTally {
                vi: plan.variants.iter().position(|v| *v == variant).expect("plan: among the variants"),
                mode,
                variant,
                builder: crate::extension::ExtensionBuilder::new(seq, &eo),
                snapshots: observer
                    .wants_extension_snapshots()
                    .then(|| crate::extension::snapshot_frames(seq.n_frames, 200)),
                report: None,
            }
        });
        Tally {
            keep,
            results: vec![Vec::new(); plan.variants.len()],
            summaries: plan.variants.iter().map(|v| crate::pipeline::SummaryBuilder::new(*v)).collect(),
            writer,
            extension,
            reports: Vec::new(),
            frontend: FrontendTotals::default(),
            solve_ms: 0.0,
            extension_ms: 0.0,
            learner: None,
            learn_skipped: Vec::new(),
        }
    }

    /// A frame solved by every variant (`seq` holds its observations),
    /// with its lines' edge contrasts when moving edges measured it
    /// ([`FrameReport::edge_contrast`]).
    fn frame(
        &mut self,
        seq: &Sequence,
        f: usize,
        rs: Vec<FrameResult>,
        edge_contrast: &[(usize, f64)],
        observer: &mut dyn Observer,
    ) -> Result<()> {
        observer.frame(seq, f, &rs)?;
        for (b, r) in self.summaries.iter_mut().zip(&rs) {
            b.add(seq, r);
            self.solve_ms += r.time_ms;
        }
        if let Some(w) = &mut self.writer {
            w.frame(&rs)?;
        }
        if let (Some(l), Some(e)) = (&mut self.learner, rs.first().and_then(|r| r.ok_estimate())) {
            if let Err(why) = l.add(seq, f, &e.pose, &e.covariance, edge_contrast) {
                self.learn_skipped.push((f, why.to_string()));
            }
        }
        if let Some(x) = &mut self.extension {
            let t = Instant::now();
            let mine = &rs[x.vi..=x.vi];
            x.builder.add(seq, mine);
            let last = f + 1 == seq.n_frames;
            let snapshot = x.snapshots.as_ref().is_some_and(|s| s.binary_search(&f).is_ok());
            if snapshot && !last {
                let e = x.builder.extension();
                let rays = crate::extension::frame_rays(seq, &mine[0], &e.model);
                let mean = crate::extension::mean_error(seq, &e.model).map(|m| m.0);
                observer.extension(f, &e, &rays, mean)?;
            }
            if last {
                let e = x.builder.extension();
                let mean_error = crate::extension::mean_error(seq, &e.model);
                if x.snapshots.is_some() {
                    let rays = crate::extension::frame_rays(seq, &mine[0], &e.model);
                    observer.extension(f, &e, &rays, mean_error.map(|m| m.0))?;
                }
                x.report = Some(x.report_of(e, mean_error));
            }
            self.extension_ms += t.elapsed().as_secs_f64() * 1e3;
        }
        if self.keep {
            for (vi, r) in rs.into_iter().enumerate() {
                self.results[vi].push(r);
            }
        }
        Ok(())
    }

    fn frontend_frame(&mut self, rep: FrameReport) {
        self.frontend.add(&rep);
        if self.keep {
            self.reports.push(rep);
        }
    }
}

/// One run's settings as its two drivers see them.
struct Run<'a> {
    opts: &'a PipelineOptions,
    run_opts: &'a RunOptions,
    pool: Option<&'a rayon::ThreadPool>,
    keep: bool,
    window: usize,
    streamed: bool,
}

type Histories = Vec<Vec<crate::frame::Tracked>>;

impl Run<'_> {
    /// A signal asked the run to stop.
    fn stopped(&self) -> bool {
        self.opts.stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::SeqCst))
    }

    /// The image front end's run, one tracking stage: per frame, the
    /// predictor's prediction (from the first variant's poses), the front
    /// end's matches from it, then every variant's solve of the frame's
    /// observations (the run's robust settings reach the front end's
    /// consensus too). Returns the sequence with the matched observations
    /// (kept frames) and the frame a signal stopped it at.
    fn tracking(
        &self,
        seq: &mut Sequence,
        tally: &mut Tally,
        observer: &mut dyn Observer,
        histories: &mut Histories,
    ) -> Result<(Sequence, Option<usize>)> {
        let mut interrupted = None;
        let mut fo = FrontendOptions {
            features: self.run_opts.features,
            robust: self.run_opts.robust.clone(),
            undistort: self.opts.undistort,
            measure: self.opts.measure,
            tracking: self.run_opts.tracking == super::Tracking::On,
            ..self.opts.frontend_options.clone()
        };
        if let Some(below) = self.opts.detect.below() {
            fo.tracker.detect_below = Some(below);
        }
        let mut matcher = crate::frontend::Matcher::new(&fo);
        let mut solved = seq.clone();
        solved.observations.clear();
        solved.observation_file = None;
        for f in 0..seq.n_frames {
            if self.streamed && f % self.window == 0 {
                seq.load_frames(f..(f + self.window).min(seq.n_frames))?;
            }
            let rep = track_frame(seq, f, histories, self.run_opts, &fo, &mut matcher);
            observer.frontend_frame(seq, &rep)?;
            if !self.keep {
                solved.observations.clear();
            }
            solved.observations.extend(rep.observations.iter().cloned());
            let rs = super::in_pool(self.pool, || {
                super::solve_frame_all(&solved, f, histories, self.run_opts, rep.relocalization.as_ref())
            });
            tally.frame(&solved, f, rs, &rep.edge_contrast, observer)?;
            tally.frontend_frame(rep);
            if self.stopped() && f + 1 < seq.n_frames {
                interrupted = Some(f + 1);
                break;
            }
        }
        if !self.keep {
            solved.observations.clear();
        }
        Ok((solved, interrupted))
    }

    /// The given observations' run: window by window of frames (one window
    /// of all of them when the sequence is in memory).
    fn given(
        &self,
        seq: &mut Sequence,
        tally: &mut Tally,
        observer: &mut dyn Observer,
        histories: &mut Histories,
    ) -> Result<(Sequence, Option<usize>)> {
        let mut interrupted = None;
        let mut failure = None;
        let windows = super::Windows::new(seq, self.window);
        super::run_windows(&windows, 0..seq.n_frames, histories, self.run_opts, self.pool, &mut |s, f, rs| {
            failure = tally.frame(s, f, rs, &[], observer).err();
            if failure.is_none() && self.stopped() && f + 1 < s.n_frames {
                interrupted = Some(f + 1);
                return false;
            }
            failure.is_none()
        })?;
        if let Some(e) = failure {
            return Err(e);
        }
        let mut s = seq.clone();
        if self.streamed {
            s.observations.clear();
        }
        Ok((s, interrupted))
    }
}

/// The run itself: window by window of frames (one window of all of them
/// when the sequence is in memory), each frame's results gathered by a
/// [`Tally`] as it comes.
fn drive(
    seq: &mut Sequence,
    opts: &PipelineOptions,
    observer: &mut dyn Observer,
    results_dir: Option<&std::path::Path>,
    keep: bool,
) -> Result<RunReport> {
    let plan = opts.plan(seq)?;
    if plan.extend.is_some() && seq.n_frames == 0 {
        return Err(Error::Options("the sequence has no frames".into()));
    }
    observer.start(seq, &plan)?;
    let run_opts = RunOptions { variants: plan.variants.clone(), ..opts.run.clone() };
    let writer = match results_dir {
        Some(dir) => Some(crate::pipeline::results::ResultsWriter::create(dir, &plan.variants, &seq.ground_truth)?),
        None => None,
    };
    if opts.learn && seq.frames.is_empty() {
        return Err(Error::Options("--learn needs the sequence's frames (its images)".into()));
    }
    let mut tally = Tally::new(seq, &plan, observer, keep, writer);
    if opts.learn {
        let fo = &opts.frontend_options;
        tally.learner =
            Some(crate::frontend::relocalize::Learner::new(fo.appearance.clone(), fo.faces, fo.edges.clone()));
    }
    let streamed = seq.observation_file.is_some();
    let window = if streamed { WINDOW } else { seq.n_frames.max(1) };
    let t = Instant::now();
    observer.stage(Stage::Pose, seq.n_frames);
    let mut histories: Vec<Vec<crate::frame::Tracked>> = vec![Vec::new(); plan.variants.len()];
    let pool = super::job_pool(run_opts.jobs);
    let run = Run { opts, run_opts: &run_opts, pool: pool.as_ref(), keep, window, streamed };
    let (solved, interrupted) = if plan.frontend {
        run.tracking(seq, &mut tally, observer, &mut histories)?
    } else {
        run.given(seq, &mut tally, observer, &mut histories)?
    };
    // (the extension runs along with the frames; the pose stage's time is shown without it)
    let times = StageTimes {
        frontend_ms: tally.frontend.time_ms,
        solve_ms: tally.solve_ms,
        pose_stage_ms: t.elapsed().as_secs_f64() * 1e3 - tally.extension_ms,
        extension_ms: tally.extension_ms,
    };
    if interrupted.is_some() {
        // the extension of the frames done, as its last frame would have made it
        if let Some(x) = tally.extension.as_mut().filter(|x| x.report.is_none()) {
            let e = x.builder.extension();
            let mean_error = crate::extension::mean_error(seq, &e.model);
            x.report = Some(x.report_of(e, mean_error));
        }
    }
    let mut extension = tally.extension.and_then(|x| x.report);
    if let Some(x) = &mut extension {
        x.line_errors = crate::extension::line_errors(seq, &x.extension.model);
    }
    let mut model = extension.as_ref().map(|e| e.extension.model.clone()).unwrap_or_else(|| seq.model.clone());
    let learned = tally.learner.take().map(|l| {
        let report = LearnedReport {
            frames: l.frames,
            points: l.appearance.len() - l.new_points.len(),
            new_points: l.new_points.len(),
            descriptors: l.n_descriptors(),
            lines: l.n_contrasts(),
            skipped: std::mem::take(&mut tally.learn_skipped),
        };
        l.apply(&mut model);
        report
    });
    if let Some(w) = tally.writer {
        w.finish(&model, interrupted.map(|n| (n, seq.n_frames)))?;
    }
    Ok(RunReport {
        sequence: solved,
        frontend: (plan.frontend && keep).then_some(tally.reports),
        frontend_totals: plan.frontend.then_some(tally.frontend),
        plan,
        results: tally.results,
        summaries: tally.summaries.iter().map(|b| b.finish()).collect(),
        extension,
        model,
        times,
        streamed: !keep,
        interrupted,
        learned,
    })
}

impl RunReport {
    /// The summary `waymark run` prints: per variant the verdict counts,
    /// median sigma0 and errors against ground truth over the `ok` frames
    /// (the suspect frames' on lines of their own), advice when the stated
    /// noise looks too large, and what the extension and the front end did.
    pub fn summary_text(&self) -> String {
        use std::fmt::Write as _;
        let mut text = String::new();
        macro_rules! o {
            ($($t:tt)*) => {{
                let _ = writeln!(text, $($t)*);
            }};
        }
        let summaries = &self.summaries;
        if let Some(done) = self.interrupted {
            o!("interrupted: {done} of {} frames done; what follows is of those frames", self.sequence.n_frames);
        }

        o!(
            "{:<16} {:>7} {:>7} {:>6} {:>7} {:>11} {:>11} {:>10} {:>10} {:>7} {:>8} {:>9}",
            "variant",
            "ok",
            "suspect",
            "failed",
            "sigma0",
            "rot_med_deg",
            "rot_max_deg",
            "ctr_med",
            "ctr_max",
            "inliers",
            "mean_ms",
            "total_ms"
        );
        let f = |v: Option<(f64, f64)>, i: usize| {
            v.map(|x| format!("{:.4}", if i == 0 { x.0 } else { x.1 })).unwrap_or("-".into())
        };
        for s in summaries {
            o!(
                "{:<16} {:>3}/{:<3} {:>7} {:>6} {:>7} {:>11} {:>11} {:>10} {:>10} {:>7.1} {:>8.3} {:>9.2}",
                s.variant.name(),
                s.ok,
                s.frames,
                s.suspect,
                s.failed,
                s.median_sigma0.map(|v| format!("{v:.3}")).unwrap_or("-".into()),
                f(s.rot_err_deg, 0),
                f(s.rot_err_deg, 1),
                f(s.center_err, 0),
                f(s.center_err, 1),
                s.mean_inliers,
                s.mean_time_ms,
                s.total_time_ms
            );
        }
        for s in summaries.iter().filter(|s| s.suspect_rot_err_deg.is_some()) {
            o!(
                "  {} suspect frames: rot med {} max {} deg, ctr med {} max {}",
                s.variant.name(),
                f(s.suspect_rot_err_deg, 0),
                f(s.suspect_rot_err_deg, 1),
                f(s.suspect_center_err, 0),
                f(s.suspect_center_err, 1)
            );
        }
        for s in summaries {
            if let Some(s0) = s.median_sigma0.filter(|v| *v < 0.2) {
                o!(
                "  {}: median sigma0 {s0:.3}: the residuals are {:.0}x smaller than the stated noise (pixel_sigma or the \
                 observations' sigma) says; the \
                 covariances are that much too wide (scale them by sigma0^2, see docs/methods.md, Verdicts)",
                s.variant.name(),
                1.0 / s0
            );
            }
        }

        if let Some(x) = &self.extension {
            text += &extension_text(x);
        }
        if let Some(l) = &self.learned {
            text += &l.text();
        }
        if let Some(t) = &self.frontend_totals {
            text += &t.text();
        }
        text
    }
}

impl FrontendTotals {
    /// The summary's lines on the front end.
    fn text(&self) -> String {
        use std::fmt::Write as _;
        let mut text = String::new();
        macro_rules! o {
            ($($t:tt)*) => {{
                let _ = writeln!(text, $($t)*);
            }};
        }
        let t = self;
        let n = t.frames.max(1) as f64;
        o!(
            "front end: {}/{} frames matched; per frame {:.1} corners detected, {:.1} live tracks, {:.1} \
             segments, {:.1} point and {:.1} line matches, {:.1} rejected; {:.1} ms",
            t.matched_frames,
            t.frames,
            t.corners as f64 / n,
            t.live_tracks as f64 / n,
            t.segments as f64 / n,
            t.point_matches as f64 / n,
            t.line_matches as f64 / n,
            t.rejected as f64 / n,
            t.time_ms / n
        );
        if t.relocalized > 0 {
            o!("  {} frames relocalized (pose from nothing by the learned appearance)", t.relocalized);
        }
        if t.segments_detected > 0 && t.segments_detected < t.frames {
            o!("  segments detected in {} of {} frames, followed in the others", t.segments_detected, t.frames);
        }
        text
    }
}

/// The summary's lines on model extension: its points and, when it has
/// any, its lines, against the truth where the sequence has it.
fn extension_text(x: &ExtensionReport) -> String {
    use std::fmt::Write as _;
    let mut text = String::new();
    macro_rules! o {
        ($($t:tt)*) => {{
            let _ = writeln!(text, $($t)*);
        }};
    }
    let e = &x.extension;
    let skipped = if e.skipped_frames > 0 {
        format!("; {} views of {} frame(s) not ok left out", e.skipped_views, e.skipped_frames)
    } else {
        String::new()
    };
    o!(
        "model extension ({}, {:?}): {} new points, {} refined, {} tracks left out{skipped}{}",
        x.variant,
        x.mode,
        e.count(crate::model::Status::New),
        e.count(crate::model::Status::Refined),
        e.rejected.len(),
        x.mean_error
            .map(|(m, n)| format!("; mean error against ground_truth_points {m:.4} over {n}"))
            .unwrap_or_default()
    );
    let (nl, rl) = (e.count_lines(crate::model::Status::New), e.count_lines(crate::model::Status::Refined));
    if nl + rl + e.rejected_lines.len() > 0 {
        let errs = &x.line_errors;
        let med = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let truth = if errs.is_empty() {
            String::new()
        } else {
            format!(
                    "; against ground_truth_lines: median angle {:.3} deg, median end-point offset {:.3} % of depth, over {}",
                    med(errs.iter().map(|e| e.1).collect()),
                    100.0 * med(errs.iter().map(|e| e.2).collect()),
                    errs.len()
                )
        };
        // (a segment track seen once is no line yet: counted apart, the
        // front end makes many)
        let n_once = e.rejected_lines.iter().filter(|(_, why)| why == "seen in 1 frame(s)").count();
        let once = if n_once > 0 { format!(" (and {n_once} seen in one frame)") } else { String::new() };
        let left = e.rejected_lines.len() - n_once;
        o!("  lines: {nl} new, {rl} refined, {left} segment tracks left out{once}{truth}");
    }
    text
}

/// The front end on one frame: the one predictor's prediction (the first
/// variant's poses so far, `priors.csv`, or the frame's given observations
/// solved with no initial estimate) and the matches from it. The report's
/// observations are the frame's: the given ones first, then the matches
/// and the unmodeled tracks.
fn track_frame(
    seq: &Sequence,
    f: usize,
    histories: &[Vec<crate::frame::Tracked>],
    opts: &RunOptions,
    fo: &FrontendOptions,
    matcher: &mut crate::frontend::Matcher,
) -> FrameReport {
    let pred = crate::frame::prediction(seq, f, &histories[0], &opts.predict_options())
        .map(Ok)
        .unwrap_or_else(|| given_prediction(seq, f, fo));
    matcher.frame(seq, f, pred)
}

/// The prediction of a frame with no prior and no poses before it: its
/// given observations solved with no initial estimate, robustly.
fn given_prediction(
    seq: &Sequence,
    f: usize,
    fo: &FrontendOptions,
) -> std::result::Result<crate::frame::Prediction, crate::frame::NoPrediction> {
    if seq.frame_observations(f).is_empty() {
        return Err(crate::frame::NoPrediction::NothingGiven);
    }
    let (problem, _) = crate::frame::frame_problem(seq, f, fo.features);
    let sampling =
        crate::estimators::SamplingOptions { refine: fo.variant, robust: fo.robust.clone(), ..Default::default() };
    let r = crate::estimators::estimate_pose_without_initial(&problem, &sampling, &fo.solve)
        .map_err(crate::frame::NoPrediction::GivenFailed)?;
    Ok(crate::frame::Prediction {
        pose: r.best.pose,
        cov: r.best.covariance,
        prior: None,
        kind: crate::frame::StartKind::Sampling,
    })
}

/// The image front end with the tracking it needs (`waymark features`): the
/// pipeline with the front end and one variant (the front end's own,
/// `med_r_and_t_mod` by default) solving each frame for the next one's
/// prediction; the observer sees the front end's frames.
pub fn run_frontend(seq: &Sequence, fo: &FrontendOptions, observer: &mut dyn Observer) -> Result<Vec<FrameReport>> {
    observer.start(seq, &Plan { variants: Vec::new(), frontend: true, extend: None })?;
    observer.stage(Stage::FrontEnd, seq.n_frames);
    let variant = if fo.measure == crate::frontend::Measure::Features { fo.variant } else { fo.edges.variant };
    let opts = RunOptions { variants: vec![variant], features: fo.features, ..RunOptions::default() };
    let mut matcher = crate::frontend::Matcher::new(fo);
    let mut solved = seq.clone();
    solved.observations.clear();
    let mut histories = vec![Vec::new()];
    let mut reps = Vec::with_capacity(seq.n_frames);
    for f in 0..seq.n_frames {
        let rep = track_frame(seq, f, &histories, &opts, fo, &mut matcher);
        observer.frontend_frame(seq, &rep)?;
        solved.observations.clear();
        solved.observations.extend(rep.observations.iter().cloned());
        super::solve_frame_all(&solved, f, &mut histories, &opts, rep.relocalization.as_ref());
        reps.push(rep);
    }
    Ok(reps)
}

/// `waymark import ... --learn`: the sequence folder `dir`'s model learns
/// its appearance from every frame with a `ground_truth.csv` pose (an
/// importer's known poses, taken as exact) and the frame's observations,
/// and its `model.json` is written again with the descriptors.
pub fn learn_at_known_poses(dir: &std::path::Path) -> Result<LearnedReport> {
    let seq = crate::io::sequence::read_sequence(dir)?;
    if seq.frames.is_empty() {
        return Err(Error::Options(format!("--learn: {} has no frames (colmap: give --images)", dir.display())));
    }
    let fo = FrontendOptions::default();
    let mut learner = crate::frontend::relocalize::Learner::new(fo.appearance.clone(), fo.faces, fo.edges.clone());
    let mut skipped = Vec::new();
    for (f, pose) in &seq.ground_truth {
        if let Err(why) = learner.add(&seq, *f, pose, &crate::geometry::Mat6::zeros(), &[]) {
            skipped.push((*f, why.to_string()));
        }
    }
    let report = LearnedReport {
        frames: learner.frames,
        points: learner.appearance.len() - learner.new_points.len(),
        new_points: learner.new_points.len(),
        descriptors: learner.n_descriptors(),
        lines: learner.n_contrasts(),
        skipped,
    };
    let mut model = seq.model.clone();
    learner.apply(&mut model);
    let text =
        serde_json::to_string_pretty(&model.to_input_json()).map_err(|e| Error::io(dir.join("model.json"), e))?;
    crate::io::write_atomic(&dir.join("model.json"), text.as_bytes())?;
    Ok(report)
}
