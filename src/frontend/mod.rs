//! The image front end (thesis Fig. 1.1, sections 1.1 and 4.3): corners and
//! line segments found in each frame, tracked between frames, and matched to
//! the model from the predicted pose.

pub mod corners;
pub mod edges;
pub mod image;
pub mod klt;
pub mod lk;
pub mod lsd;
pub mod matching;
pub mod orb;
pub mod relocalize;
pub mod tracks;

use crate::estimators::{
    estimate, LineCorrespondence, PointCorrespondence, PoseError, PoseEstimate, PoseProblem, Prior, RobustOptions,
    SolveOptions, Variant,
};
use crate::frame::{Features, Prediction};
use crate::geometry::{Pose, Segment, Vec2};
use crate::io::sequence::{Measurement, Observation, Sequence};
use crate::model::visibility::{FaceAngles, Sight, Visibility};
use matching::{match_model, MatchOptions, Matches};
use std::time::Instant;
use tracks::{SegmentTrack, Tracker, TrackerOptions};

pub use crate::numeric::simd_enabled;

/// Settings of the front end, with its defaults.
#[derive(Clone, Debug)]
pub struct FrontendOptions {
    pub tracker: TrackerOptions,
    pub matching: MatchOptions,
    /// The robust estimator between the two matching passes. Default `med_r_and_t_mod`.
    pub variant: Variant,
    pub features: Features,
    pub robust: RobustOptions,
    pub solve: SolveOptions,
    /// A frame needs this many inliers of the robust fit. Default 8.
    pub min_inliers: usize,
    /// ... and this fraction of its matches as inliers. Default 0.4.
    pub min_inlier_fraction: f64,
    /// Frames whose pixel standard deviation is below this are blank. Default 2.
    pub blank_std: f32,
    /// Accuracy of the front end's features, pixels: gates and solves use
    /// the larger of it and the sequence's `pixel_sigma`, and the
    /// observations carry it. Default 2.0: corners land 1-2 px from a
    /// model's reference points, and on the Model House the second pass's
    /// fits gave sigma0 1.2-1.6 at 1.5 px (1.8-2.4 px accuracy), which the
    /// verdict rightly flagged.
    pub feature_sigma_px: f64,
    /// Through a real lens, how the front end reaches the pinhole image its
    /// matching needs. Default [`Undistort::Features`]: on the distorted
    /// hallway both ways solve every frame, features with 23 % less time
    /// and centers at most 0.13 % of the depth off against 0.23 %
    /// (`tests/frontend.rs`; docs/sequence-format.md, Lenses).
    pub undistort: Undistort,
    /// A model with faces: the angles at which a face appears and
    /// disappears (ViSP's hysteresis). Default 70 and 80 degrees.
    pub faces: FaceAngles,
    /// What the frames are measured by. Default [`Measure::Features`].
    pub measure: Measure,
    /// The moving edges' settings ([`Measure::Edges`], [`Measure::Hybrid`]).
    pub edges: edges::EdgeOptions,
    /// The KLT points' settings ([`Measure::Hybrid`]).
    pub klt: klt::KltOptions,
    /// Keypoints and their matching to the model's learned appearance
    /// (pose from nothing, relocalization: [`relocalize`]).
    pub appearance: relocalize::AppearanceOptions,
    /// Frame-to-frame tracking. Default on; off, every frame starts afresh
    /// (no tracks, sites or points carried over) and, with no prior and no
    /// observations, from nothing (`waymark run --tracking off`).
    pub tracking: bool,
}

/// What the front end measures in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Measure {
    /// Corners and line segments detected over the frame, tracked between
    /// frames and matched to the model from the prediction.
    #[default]
    Features,
    /// Moving edges ([`edges`]): each visible model line searched along its
    /// normal from the prediction, no detection; each line's kept sites
    /// are one line observation of the frame.
    Edges,
    /// Moving edges with KLT points on the model's visible faces
    /// ([`klt`], ViSP's hybrid), or on its points when it has no faces:
    /// the points join the edges' fits.
    Hybrid,
}

impl std::fmt::Display for Measure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Measure::Features => "features",
            Measure::Edges => "edges",
            Measure::Hybrid => "hybrid",
        })
    }
}

/// How the front end works through a lens. Either way its report and the
/// observations it makes are in the frame's own (distorted) pixels, as the
/// sequence format measures them, and the pipeline's pose problem
/// undistorts them with their covariances like any other observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Undistort {
    /// Detect and track in the frame as taken; undistort the features'
    /// coordinates for matching (exact: Newton to 1e-10 px per feature).
    #[default]
    Features,
    /// Resample the frame into the pinhole image once (a map precomputed
    /// per camera, bilinear), detect and track there, and distort the
    /// features back for the report.
    Image,
}

/// When the features front end detects corners and segments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Detect {
    /// Over every frame (corners topping the tracks up to their target).
    #[default]
    EveryFrame,
    /// The tracking mode: the last frame's corners and segments followed
    /// (LK; each segment's edge searched along its normal), each detected
    /// only where it runs short (under [`DETECT_BELOW`]: corners of the
    /// target, segments' model lines of those after the last detection;
    /// [`tracks::TrackerOptions::detect_below`]).
    WhenShort,
}

/// The tracking mode's share of the last detection under which it detects again.
pub const DETECT_BELOW: f64 = 0.7;

impl Detect {
    /// The tracker's [`TrackerOptions::detect_below`] for this mode.
    pub fn below(self) -> Option<f64> {
        match self {
            Detect::EveryFrame => None,
            Detect::WhenShort => Some(DETECT_BELOW),
        }
    }
}

impl Default for FrontendOptions {
    fn default() -> Self {
        FrontendOptions {
            tracker: TrackerOptions::default(),
            matching: MatchOptions::default(),
            variant: Variant::MedRAndTMod,
            features: Features::Both,
            robust: RobustOptions::default(),
            solve: SolveOptions::default(),
            min_inliers: 8,
            min_inlier_fraction: 0.4,
            blank_std: 2.0,
            feature_sigma_px: 2.0,
            undistort: Undistort::default(),
            faces: FaceAngles::default(),
            measure: Measure::default(),
            edges: edges::EdgeOptions::default(),
            klt: klt::KltOptions::default(),
            appearance: relocalize::AppearanceOptions::default(),
            tracking: true,
        }
    }
}

/// What the front end found and did in one frame.
#[derive(Clone, Debug, Default)]
pub struct FrameReport {
    pub frame: usize,
    /// The frame's observations in the sequence format: matched model
    /// points and line fragments under the landmarks' ids, unmodeled tracks
    /// under their own (`c<n>`).
    pub observations: Vec<Observation>,
    /// The front end's pose (after the second matching pass), or why not.
    pub pose: Option<PoseEstimate>,
    pub failure: Option<String>,
    pub corners: Vec<Vec2>,
    pub segments: Vec<SegmentTrack>,
    /// Each live track's recent path.
    pub paths: Vec<(String, Vec<Vec2>)>,
    /// Moving edges: each site's line, where it was found, the sample it
    /// searched from and its robust weight (its pair's).
    pub sites: Vec<EdgeSite>,
    /// Moving edges, an `ok` frame: each line's contrast that the next
    /// frame continues (its last search's sites' median), by model line
    /// index; `--learn` learns these.
    pub edge_contrast: Vec<(usize, f64)>,
    /// Hybrid: the KLT points (on faces, or on the model's points) tracked into the frame (its own
    /// pixels) and their weights in the edges' last fit.
    pub klt: Vec<(Vec2, f64)>,
    /// (landmark, feature id, pixel) of the matched points.
    pub matched: Vec<(String, String, Vec2)>,
    /// (landmark, fragment) of the matched lines.
    pub matched_lines: Vec<(String, Segment)>,
    /// Landmark points in view left unmatched, at their projections.
    pub unmatched: Vec<(String, Vec2)>,
    pub live_tracks: usize,
    pub rejected: usize,
    /// The frame's prediction came from nothing: its keypoints matched to
    /// the model's learned appearance ([`relocalize::pose_from_nothing`]).
    pub relocalized: bool,
    /// That prediction (the variants start from it too).
    pub relocalization: Option<Prediction>,
    /// Those keypoint matches (landmark, the frame's own pixels), the
    /// consensus' inliers first flagged `true`.
    pub keypoint_matches: Vec<(String, Vec2, bool)>,
    /// The whole frame, and its parts: corner detection, tracking, segments.
    pub time_ms: f64,
    pub corner_ms: f64,
    pub track_ms: f64,
    pub segment_ms: f64,
    /// The frame's segments were detected (with `--detect when-short`, only
    /// some frames' are; the rest are followed).
    pub segments_detected: bool,
}

/// One moving-edge site in a frame's report (the frame's own pixels).
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeSite {
    pub landmark: String,
    pub uv: Vec2,
    /// The search line: the sample's normal over the search range, both ways.
    pub search: Segment,
    pub weight: f64,
}

impl FrameReport {
    pub fn n_matches(&self) -> usize {
        self.matched.len() + self.matched_lines.len()
    }
}

/// The matches (in the pinhole image) as a pose problem; through a lens,
/// each feature's noise (stated in the frame as taken) is carried through
/// the undistortion's Jacobian at its raw pixel, as the pipeline's problems are.
fn problem_from(seq: &Sequence, frame: usize, m: &Matches, features: Features, sigma: f64) -> PoseProblem {
    let (k, lens) = (seq.camera_for(frame), seq.lens_for(frame));
    let mut p = PoseProblem::new(k);
    p.exact_line_ends = seq.model.exact_line_ends;
    let raw = |uv: &Vec2| k.distort_pixel(&lens, uv);
    if features != Features::Lines {
        for pm in &m.points {
            if let Some(crate::model::Landmark::Point(mp)) = seq.model.find(&pm.landmark) {
                let cov = if lens.is_pinhole() {
                    None
                } else {
                    k.undistort_point(&lens, &raw(&pm.uv), sigma).and_then(|(_, c)| c)
                };
                p.points.push(PointCorrespondence {
                    id: pm.landmark.clone(),
                    xyz: mp.xyz,
                    uv: pm.uv,
                    sigma,
                    model_cov: mp.cov,
                    cov,
                });
            }
        }
    }
    if features != Features::Points {
        for lm in &m.lines {
            if let Some(crate::model::Landmark::Line(ml)) = seq.model.find(&lm.landmark) {
                let end_sigma = if lens.is_pinhole() {
                    None
                } else {
                    let s = Segment::new(raw(&lm.fragment.a), raw(&lm.fragment.b));
                    k.undistort_segment(&lens, &s, sigma).and_then(|(_, e)| e)
                };
                p.lines.push(LineCorrespondence {
                    id: lm.landmark.clone(),
                    a: ml.a,
                    b: ml.b,
                    segment: lm.fragment,
                    sigma,
                    model_cov: ml.cov,
                    end_sigma,
                });
            }
        }
    }
    p
}

/// The pixel map of [`Undistort::Image`] for one camera and lens: for each
/// pinhole pixel, where the lens puts it in the frame.
struct UndistortMap {
    k: crate::geometry::Intrinsics,
    lens: crate::geometry::Lens,
    map: Vec<(f32, f32)>,
}

impl UndistortMap {
    fn new(k: crate::geometry::Intrinsics, lens: crate::geometry::Lens, w: usize, h: usize) -> Self {
        let mut map = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let d = k.distort_pixel(&lens, &Vec2::new(x as f64, y as f64));
                map.push((d.x as f32, d.y as f32));
            }
        }
        UndistortMap { k, lens, map }
    }

    /// The frame resampled into the pinhole image (border replicated).
    fn apply(&self, img: &image::Gray) -> image::Gray {
        let mut out = image::Gray::new(img.w, img.h);
        for (o, &(x, y)) in out.data.iter_mut().zip(&self.map) {
            *o = img.sample(x, y);
        }
        out
    }
}

/// Coordinates between the frame as taken (raw) and the pinhole image.
#[derive(Clone, Copy)]
pub(crate) struct LensPixels {
    pub(crate) k: crate::geometry::Intrinsics,
    pub(crate) lens: crate::geometry::Lens,
}

impl LensPixels {
    fn raw(&self, uv: &Vec2) -> Vec2 {
        if self.lens.is_pinhole() {
            *uv
        } else {
            self.k.distort_pixel(&self.lens, uv)
        }
    }
    fn raw_segment(&self, s: &Segment) -> Segment {
        Segment::new(self.raw(&s.a), self.raw(&s.b))
    }
    /// `None` where the lens cannot be inverted (outside the checked image).
    pub(crate) fn pinhole(&self, uv: &Vec2) -> Option<Vec2> {
        if self.lens.is_pinhole() {
            return Some(*uv);
        }
        self.k.undistort_pixel(&self.lens, uv).map(|(u, _)| u)
    }
}

/// The front end as a matcher: it keeps the tracks between frames and, given
/// a frame's prediction (from the one predictor, [`crate::frame::prediction`]),
/// finds, tracks and matches the frame's features and returns them as
/// observations. It verifies its matches by a robust consensus of its own
/// (hypothesize and verify), whose pose it reports for the recording only;
/// the frame's poses are the pipeline's solves of these observations.
pub struct Matcher {
    o: FrontendOptions,
    tracker: Tracker,
    map: Option<UndistortMap>,
    /// What the model's faces let the camera see, carried frame to frame.
    sight: Sight,
    /// Moving edges: the last frame's sites (their contrasts carry on).
    edge_sites: Vec<edges::LineSites>,
    /// Moving edges: the kept coverage of the last `ok` frames (the track's reference).
    edge_coverage: Vec<f64>,
    /// Hybrid: the KLT points on the faces.
    klt: klt::FacePoints,
    /// The model's learned descriptors by point index (made at the first frame).
    learned: Option<Vec<(usize, crate::model::appearance::Descriptor)>>,
    /// The last frame failed: the next tries pose from nothing first.
    lost: bool,
}

impl Matcher {
    pub fn new(o: &FrontendOptions) -> Self {
        Matcher {
            o: o.clone(),
            tracker: Tracker::new(o.tracker.clone()),
            map: None,
            sight: Sight::new(o.faces, f64::INFINITY),
            edge_sites: Vec::new(),
            edge_coverage: Vec::new(),
            klt: klt::FacePoints::new(o.klt.clone()),
            learned: None,
            lost: false,
        }
    }

    /// Frame `f` from its prediction (or why there is none). A frame with
    /// nothing to start from, or after a failed one, tries pose from
    /// nothing first when the model has learned appearance.
    pub fn frame(
        &mut self,
        seq: &Sequence,
        f: usize,
        pred: Result<Prediction, crate::frame::NoPrediction>,
    ) -> FrameReport {
        let rep = self.frame_from(seq, f, pred);
        self.lost = rep.failure.is_some();
        rep
    }

    /// Forgets what tracking carries from frame to frame.
    fn forget(&mut self) {
        self.tracker.reset();
        self.sight.reset();
        self.edge_sites.clear();
        self.klt.reset();
    }

    fn frame_from(
        &mut self,
        seq: &Sequence,
        f: usize,
        pred: Result<Prediction, crate::frame::NoPrediction>,
    ) -> FrameReport {
        let t0 = Instant::now();
        let mut rep = FrameReport { frame: f, ..FrameReport::default() };
        if !self.o.tracking {
            self.forget();
        }
        let gray = match read_frame(seq, f, self.o.blank_std) {
            Ok(g) => g,
            Err(why) => {
                self.forget();
                rep.failure = Some(why.to_string());
                rep.time_ms = t0.elapsed().as_secs_f64() * 1e3;
                return rep;
            }
        };
        let k = seq.camera_for(f);
        let px = LensPixels { k, lens: seq.lens_for(f) };
        // where the tracker works: the frame as taken, or (Image) resampled
        // into the pinhole image; `in_pinhole` says which its coordinates are
        let edges = self.o.measure != Measure::Features;
        // moving edges search along straight projected lines: the pinhole image
        let in_pinhole = !px.lens.is_pinhole() && (self.o.undistort == Undistort::Image || edges);
        let gray = if in_pinhole { self.pinhole_image(gray, px) } else { gray };
        let pred = self.relocalize(seq, &gray, pred, px, in_pinhole, &mut rep);
        if edges {
            self.edge_frame(seq, &gray, pred, px, &mut rep);
        } else {
            self.features_frame(seq, &gray, pred, px, in_pinhole, &mut rep);
        }
        rep.time_ms = t0.elapsed().as_secs_f64() * 1e3;
        rep
    }

    /// The features front end on frame `rep.frame`: the tracks carried and
    /// topped up, the segments detected or followed, matched to the model
    /// from the prediction and solved; its observations into the report.
    fn features_frame(
        &mut self,
        seq: &Sequence,
        gray: &image::Gray,
        pred: Result<Prediction, crate::frame::NoPrediction>,
        px: LensPixels,
        in_pinhole: bool,
        rep: &mut FrameReport,
    ) {
        let (f, k) = (rep.frame, px.k);
        let ff = self.tracker.step(gray);
        // the report is in the frame's own pixels
        let to_raw = |uv: &Vec2| if in_pinhole { px.raw(uv) } else { *uv };
        rep.corners = ff.detected.iter().map(to_raw).collect();
        (rep.corner_ms, rep.track_ms, rep.segment_ms) = (ff.corner_ms, ff.track_ms, ff.segment_ms);
        rep.segments_detected = ff.segments_detected;
        rep.segments = ff.segments.clone();
        if in_pinhole {
            for s in &mut rep.segments {
                s.segment = px.raw_segment(&s.segment);
            }
        }
        let (tracks, segments) = pinhole_features(&self.tracker, px, in_pinhole);
        match pred {
            Err(e) => rep.failure = Some(e.to_string()),
            Ok(p) => {
                let input = FrameInput { seq, f, k, tracks: &tracks, segments: &segments };
                let solved = match_and_solve(&input, &p, &self.o, &mut self.sight);
                carry_associations(rep, &mut self.tracker, solved, px);
            }
        }
        let fsig = (self.o.feature_sigma_px > seq.pixel_sigma).then_some(self.o.feature_sigma_px);
        rep.observations = frame_observations(seq, f, rep, &self.tracker, fsig, px, in_pinhole);
        let tracker = &self.tracker;
        rep.paths = tracker.tracks.iter().map(|t| (t.id.clone(), t.path.iter().map(to_raw).collect())).collect();
        rep.live_tracks = tracker.tracks.len();
    }

    /// Moving edges on frame `rep.frame` (`gray` in the pinhole image): the
    /// search and solve from the prediction, with the prediction's
    /// covariance as the solve's prior ([`edges::search_and_solve`]), and
    /// the KLT points with [`Measure::Hybrid`]. Only an `ok` solve
    /// with the coverage its track needs gives the frame its observations
    /// (a segment a line); any other is the frame's failure.
    fn edge_frame(
        &mut self,
        seq: &Sequence,
        gray: &image::Gray,
        pred: Result<Prediction, crate::frame::NoPrediction>,
        px: LensPixels,
        rep: &mut FrameReport,
    ) {
        let pred = match pred {
            Ok(p) => p,
            Err(e) => {
                rep.failure = Some(e.to_string());
                self.edge_sites.clear();
                return;
            }
        };
        // priors.csv's prior when the frame has one, else the motion model's
        // prediction with its covariance
        let prior = pred.prior.clone().or_else(|| crate::estimators::Prior::from_covariance(pred.pose, &pred.cov));
        let sigma = seq.pixel_sigma.max(self.o.edges.sigma_px);
        let hybrid = self.o.measure == Measure::Hybrid;
        if hybrid {
            self.klt.track(gray);
        }
        let points = if hybrid { self.klt.correspondences() } else { Vec::new() };
        let input = edges::EdgeInput {
            img: gray,
            model: &seq.model,
            k: px.k,
            sigma,
            points: &points,
            points_measured: seq.model.faces.is_empty(),
            solve: &self.o.solve,
            robust: &self.o.robust,
        };
        let mut solved = edges::search_and_solve(
            &input,
            &pred.pose,
            prior.as_ref(),
            &mut self.sight,
            &self.edge_sites,
            &self.o.edges,
        );
        self.report_sites(seq, &solved, &points, px, rep);
        let pass = solved.passes;
        let (kept, samples) = solved.kept_sites();
        let coverage = kept as f64 / samples.max(1) as f64;
        let (needed, reference) = self.coverage_needed(pred.kind);
        // a model's own points followed (no faces) must carry a frame the
        // motion model predicted: in a photograph's texture the lines alone
        // lock onto others and still fit (the Model House, docs/methods.md)
        let followed = solved.point_weights.iter().filter(|w| **w > 0.0).count();
        let points_needed = hybrid && seq.model.faces.is_empty() && pred.prior.is_none();
        let estimate = std::mem::replace(&mut solved.estimate, Err(PoseError::TooFewCorrespondences { n: 0 }));
        let failure = match estimate {
            Ok(_) if coverage < needed => Some(Failure::EdgesLost { kept, samples, needed, reference }),
            Ok(_) if points_needed && followed < edges::POINTS_PRIOR_MIN => {
                Some(Failure::FewFollowed { followed, needed: edges::POINTS_PRIOR_MIN })
            }
            Ok(e) if e.verdict.is_ok() => {
                self.edges_ok(seq, gray, px, solved, e, rep);
                self.edge_coverage.push(coverage);
                if self.edge_coverage.len() > 5 {
                    self.edge_coverage.remove(0);
                }
                None
            }
            Ok(e) => Some(Failure::Contradicted { pass, status: e.verdict.status() }),
            Err(error) => Some(Failure::Solve { pass, error }),
        };
        if let Some(why) = failure {
            rep.failure = Some(why.to_string());
            self.edge_sites.clear();
            self.sight.reset();
        }
        self.edge_observations(seq, px, sigma, rep);
    }

    /// An `ok` moving-edges frame: what it saw, its KLT points renewed
    /// (hybrid), its matches, pose and sites into the report, and its sites
    /// carried to the next frame.
    fn edges_ok(
        &mut self,
        seq: &Sequence,
        gray: &image::Gray,
        px: LensPixels,
        solved: edges::EdgeSolve,
        e: PoseEstimate,
        rep: &mut FrameReport,
    ) {
        let seen = self.sight.at(&seq.model, &px.k, &e.pose);
        // the followed model points the fit weighted are the frame's point observations
        rep.matched = self.klt.followed(&solved.point_weights, &seq.model);
        for (_, _, uv) in &mut rep.matched {
            *uv = px.raw(uv);
        }
        if self.o.measure == Measure::Hybrid {
            let keep: Vec<bool> = solved.point_weights.iter().map(|w| *w > 0.0).collect();
            let view = klt::SolvedView {
                model: &seq.model,
                k: px.k,
                pose: e.pose,
                pose_cov: e.covariance,
                seen: seen.as_ref(),
            };
            self.klt.renew(gray, &view, &keep);
        }
        self.sight.settle(seen);
        rep.matched_lines = solved.problem.lines.iter().map(|l| (l.id.clone(), px.raw_segment(&l.segment))).collect();
        rep.pose = Some(e);
        rep.edge_contrast = solved.sites.iter().map(|l| (l.line, l.contrast())).filter(|c| c.1 != 0.0).collect();
        self.edge_sites = solved.sites;
    }

    /// A moving-edges frame's observations: its lines at the sites' noise
    /// (`sigma`), the model points its KLT points followed at theirs.
    fn edge_observations(&self, seq: &Sequence, px: LensPixels, sigma: f64, rep: &mut FrameReport) {
        let f = rep.frame;
        let fsig = (sigma > seq.pixel_sigma).then_some(sigma);
        rep.observations = frame_observations(seq, f, rep, &self.tracker, fsig, px, false);
        let ksig = self.o.klt.sigma_px.max(seq.pixel_sigma);
        let followed: std::collections::HashSet<&str> = rep.matched.iter().map(|m| m.0.as_str()).collect();
        let given = seq.frame_observations(f).len();
        for ob in rep.observations.iter_mut().skip(given) {
            if matches!(ob.measurement, Measurement::Point(_)) && followed.contains(ob.id.as_str()) {
                ob.sigma = (ksig > seq.pixel_sigma).then_some(ksig);
            }
        }
    }

    /// A frame's sites (with their search lines) and KLT points, with their
    /// weights in the last fit, into its report, in the frame's own pixels.
    fn report_sites(
        &self,
        seq: &Sequence,
        solved: &edges::EdgeSolve,
        points: &[crate::estimators::PointCorrespondence],
        px: LensPixels,
        rep: &mut FrameReport,
    ) {
        rep.klt = points.iter().zip(&solved.point_weights).map(|(p, w)| (px.raw(&p.uv), *w)).collect();
        let reach = self.o.edges.range as f64;
        rep.sites = solved
            .weighted_sites()
            .into_iter()
            .map(|(l, s, weight, n)| EdgeSite {
                landmark: seq.model.lines[l].id.clone(),
                uv: px.raw(&s.uv),
                search: px.raw_segment(&Segment::new(s.from - n * reach, s.from + n * reach)),
                weight,
            })
            .collect();
    }

    /// Pose from nothing ([`relocalize::pose_from_nothing`]) as the frame's
    /// prediction, when the model has learned appearance and the frame has
    /// nothing else to start from, or comes after a failed frame (the
    /// motion model's prediction is then kept only where pose from nothing
    /// finds no pose). `gray` is in the pinhole image when `in_pinhole`.
    fn relocalize(
        &mut self,
        seq: &Sequence,
        gray: &image::Gray,
        pred: Result<Prediction, crate::frame::NoPrediction>,
        px: LensPixels,
        in_pinhole: bool,
        rep: &mut FrameReport,
    ) -> Result<Prediction, crate::frame::NoPrediction> {
        use crate::frame::{NoPrediction, StartKind};
        let wanted = match &pred {
            Err(NoPrediction::NothingGiven) => true,
            Ok(p) => p.kind == StartKind::Motion && self.lost,
            Err(_) => false,
        };
        let learned = self.learned.get_or_insert_with(|| relocalize::learned_descriptors(&seq.model));
        if !wanted || learned.is_empty() {
            return pred;
        }
        let pinhole = |uv: &Vec2| if in_pinhole { Some(*uv) } else { px.pinhole(uv) };
        let settings = (&self.o.robust, &self.o.solve);
        match relocalize::pose_from_nothing(gray, &seq.model, learned, px.k, &pinhole, settings, &self.o.appearance) {
            Ok(found) => {
                let e = &found.estimate;
                rep.relocalized = true;
                rep.keypoint_matches = found
                    .matches
                    .iter()
                    .zip(&e.observations)
                    .map(|(m, o)| (m.id.clone(), px.raw(&m.uv), o.inlier))
                    .collect();
                // what tracking carried belongs to another pose
                self.forget();
                // The learned keypoints share their learning frame's pose
                // error, which their own covariances (taken as independent)
                // average away: the prediction's (its gates, and the edges'
                // prior) adds `shared_sigma_*`, and the frame's own
                // measurements decide.
                let mut cov = e.covariance;
                let (deg, rel) = (self.o.appearance.shared_sigma_deg, self.o.appearance.shared_sigma_rel);
                let d = crate::frame::scene_distance(seq, &e.pose);
                for i in 0..3 {
                    cov[(i, i)] += deg.to_radians().powi(2);
                    cov[(i + 3, i + 3)] += (rel * d).powi(2);
                }
                let p = Prediction { pose: e.pose, cov, prior: None, kind: StartKind::Relocalized };
                rep.relocalization = Some(p.clone());
                Ok(p)
            }
            Err(why) => match pred {
                Err(NoPrediction::NothingGiven) => Err(NoPrediction::NotFound(why.to_string())),
                other => other,
            },
        }
    }

    /// The coverage a frame needs ([`edges::EdgeOptions::coverage_drop`]),
    /// and its track's reference (none after a frame's prior or a pose from
    /// nothing, which start the track again).
    fn coverage_needed(&mut self, start: crate::frame::StartKind) -> (f64, Option<f64>) {
        use crate::frame::StartKind;
        if matches!(start, StartKind::PriorFile | StartKind::Relocalized) {
            self.edge_coverage.clear();
        }
        let reference = (!self.edge_coverage.is_empty()).then(|| {
            let mut c = self.edge_coverage.clone();
            c.sort_by(f64::total_cmp);
            c[c.len() / 2]
        });
        let needed = reference.map_or(0.0, |r| r * self.o.edges.coverage_drop).max(self.o.edges.min_coverage);
        (needed, reference)
    }

    /// The frame resampled into the pinhole image (the map made once per camera and lens).
    fn pinhole_image(&mut self, gray: image::Gray, px: LensPixels) -> image::Gray {
        let fresh =
            self.map.as_ref().is_some_and(|m| m.k == px.k && m.lens == px.lens && m.map.len() == gray.data.len());
        if !fresh {
            self.map = Some(UndistortMap::new(px.k, px.lens, gray.w, gray.h));
        }
        match self.map.as_ref() {
            Some(m) => m.apply(&gray),
            None => gray,
        }
    }
}

/// Frame `f`'s image in gray, or why there is none to track: unreadable,
/// missing, or blank (pixel standard deviation under `blank_std`).
pub(crate) fn read_frame(seq: &Sequence, f: usize, blank_std: f32) -> Result<image::Gray, Failure> {
    let Some(path) = seq.frames.get(f) else { return Err(Failure::NoImage) };
    let img = ::image::open(path).map_err(|e| Failure::Unreadable(format!("{}: {e}", path.display())))?;
    let gray = image::Gray::from_image(&img);
    if gray.std_dev() < blank_std {
        return Err(Failure::Blank(gray.std_dev()));
    }
    Ok(gray)
}

/// The tracker's tracks and segments in the pinhole image, for matching (a
/// feature where the lens cannot be inverted matches nothing).
fn pinhole_features(tracker: &Tracker, px: LensPixels, in_pinhole: bool) -> (Vec<tracks::Track>, Vec<SegmentTrack>) {
    if px.lens.is_pinhole() || in_pinhole {
        return (tracker.tracks.clone(), tracker.segments.clone());
    }
    let nan = Vec2::new(f64::NAN, f64::NAN);
    let mut tracks = tracker.tracks.clone();
    for t in &mut tracks {
        t.pos = px.pinhole(&t.pos).unwrap_or(nan);
    }
    let mut segments = tracker.segments.clone();
    for s in &mut segments {
        let ends = px.pinhole(&s.segment.a).zip(px.pinhole(&s.segment.b));
        s.segment = ends.map_or(Segment::new(nan, nan), |(a, b)| Segment::new(a, b));
    }
    (tracks, segments)
}

/// A frame's solve into its report, and its verified associations onto the
/// tracks and segments (they carry on with them); a failed solve clears them.
fn carry_associations(rep: &mut FrameReport, tracker: &mut Tracker, solved: Solved, px: LensPixels) {
    for t in &mut tracker.tracks {
        t.landmark = None;
    }
    for s in &mut tracker.segments {
        s.landmark = None;
    }
    let unmatched = |m: &Matches| m.unmatched.iter().map(|p| (p.id.clone(), px.raw(&p.uv))).collect();
    match solved {
        Ok((est, m)) => {
            for pm in &m.points {
                tracker.tracks[pm.track].landmark = Some(pm.landmark.clone());
            }
            for lm in &m.lines {
                tracker.segments[lm.segment].landmark = Some(lm.landmark.clone());
            }
            rep.rejected = m.rejected();
            rep.matched = m
                .points
                .iter()
                .map(|p| (p.landmark.clone(), tracker.tracks[p.track].id.clone(), px.raw(&p.uv)))
                .collect();
            rep.matched_lines = m.lines.iter().map(|l| (l.landmark.clone(), px.raw_segment(&l.fragment))).collect();
            rep.unmatched = unmatched(&m);
            rep.pose = Some(est);
        }
        Err(b) => {
            let (why, m) = *b;
            if let Some(m) = m {
                rep.rejected = m.rejected();
                rep.unmatched = unmatched(&m);
            }
            rep.failure = Some(why.to_string());
        }
    }
}

/// A frame's observations: the given rows first, then the matches, then
/// the unmodeled tracks, then the unmatched segments under their tracks'
/// ids (`s<n>`: the segment tracks that line extension makes new lines of).
fn frame_observations(
    seq: &Sequence,
    f: usize,
    rep: &FrameReport,
    tracker: &Tracker,
    fsig: Option<f64>,
    px: LensPixels,
    in_pinhole: bool,
) -> Vec<Observation> {
    let obs =
        |id: &str, measurement: Measurement| Observation { frame: f, id: id.to_string(), measurement, sigma: fsig };
    let mut out = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for g in seq.frame_observations(f) {
        seen.insert(g.id.clone());
        out.push(g.clone());
    }
    for (lm, _, uv) in &rep.matched {
        if seen.insert(lm.clone()) {
            out.push(obs(lm, Measurement::Point(*uv)));
        }
    }
    for (lm, s) in &rep.matched_lines {
        out.push(obs(lm, Measurement::Line(*s)));
    }
    let to_raw = |uv: &Vec2| if in_pinhole { px.raw(uv) } else { *uv };
    for t in &tracker.tracks {
        if t.landmark.is_none() && seen.insert(t.id.clone()) {
            out.push(obs(&t.id, Measurement::Point(to_raw(&t.pos))));
        }
    }
    for st in &tracker.segments {
        if st.landmark.is_none() && seen.insert(st.id.clone()) {
            let seg = if in_pinhole { px.raw_segment(&st.segment) } else { st.segment };
            out.push(obs(&st.id, Measurement::Line(seg)));
        }
    }
    out
}

/// Why a frame has no pose, with the matches it had, if any.
type Failed = Box<(Failure, Option<Matches>)>;

type Solved = Result<(PoseEstimate, Matches), Failed>;

/// Why the front end gave a frame no pose (its report's `failure` is this, as text).
#[derive(Clone, Debug, thiserror::Error)]
pub enum Failure {
    #[error("no image for this frame")]
    NoImage,
    #[error("cannot read the frame: {0}")]
    Unreadable(String),
    /// The frame's pixel standard deviation, under the options' `blank_std`.
    #[error("blank frame (pixel std {0:.2})")]
    Blank(f32),
    /// No prediction to match from.
    #[error(transparent)]
    Prediction(#[from] crate::frame::NoPrediction),
    #[error("{matches} matches (pass {pass}): too few")]
    TooFewMatches { matches: usize, pass: usize },
    #[error("pass {pass}: {error}")]
    Solve { pass: usize, error: crate::estimators::PoseError },
    #[error("pass {pass}: the frame does not match the model: {status}")]
    Contradicted { pass: usize, status: String },
    #[error("{inliers} inliers of {matches} matches (pass {pass}): the frame does not match the model")]
    TooFewInliers { inliers: usize, matches: usize, pass: usize },
    #[error("no pass ran")]
    NoPass,
    /// Moving edges: too few of the samples along the visible model lines
    /// found an edge the fit kept.
    #[error(
        "{kept} of {samples} edge samples found and kept, under {:.0} %{}: the frame does not match the model",
        100.0 * needed,
        reference.map_or(String::new(), |r| format!(" (the track kept {:.0} %)", 100.0 * r))
    )]
    EdgesLost { kept: usize, samples: usize, needed: f64, reference: Option<f64> },
    /// Two hypotheses verified, far apart, that the frame's features fit alike.
    #[error(
        "two poses {rot_deg:.2} deg and {center:.3} units apart fit the features alike (likelihood ratio {lr:.1}, under the 99 % point {bound:.1} of 1 dof): they do not pin the pose down"
    )]
    Ambiguous { rot_deg: f64, center: f64, lr: f64, bound: f64 },
    /// Hybrid on a model without faces: too few of its points followed
    /// and kept for the lines to be trusted.
    #[error("{followed} model points followed and kept, under {needed}: the lines alone do not hold the frame")]
    FewFollowed { followed: usize, needed: usize },
    #[error("after dropping what its pose does not see: {0}")]
    AfterRecheck(Box<Failure>),
}

/// One frame's features to match, in the pinhole image.
struct FrameInput<'a> {
    seq: &'a Sequence,
    f: usize,
    k: crate::geometry::Intrinsics,
    tracks: &'a [tracks::Track],
    segments: &'a [SegmentTrack],
}

/// Hypothesize and verify: match from the prediction, solve robustly, match
/// again from the refined pose and its covariance, solve again; then the
/// solved pose re-checks what it sees (a model with faces), and a match to
/// a line or point it does not see is dropped and the frame solved again.
fn match_and_solve(input: &FrameInput, pred: &Prediction, o: &FrontendOptions, sight: &mut Sight) -> Solved {
    let sigma = input.seq.pixel_sigma.max(o.feature_sigma_px);
    // pass 1: wide gates, a few candidates per landmark, MSAC chooses
    let starts = match hypothesize(input, pred, o, sight, sigma)? {
        // a second consensus of the wide candidates, a basin away, is a
        // hypothesis too (a band of parallel texture edges lines a model
        // line up either way): both are verified, and [`choose`] keeps one
        Some(h) => std::iter::once(h.pose).chain(h.rival.map(|r| r.pose)).map(|p| (p, h.covariance)).collect(),
        None => vec![(pred.pose, pred.cov)],
    };
    // pass 2: each hypothesis' tight gates, one unambiguous match each
    let verified: Vec<_> = starts.iter().map(|(pose, cov)| verify(input, pose, cov, pred, o, sight, sigma)).collect();
    let Verified { est, matches: m } = choose(input, o, sigma, verified)?;
    recheck(input, est, m, pred.prior.as_ref(), o, sight, sigma)
}

/// The first pass' hypothesis: `None` when its wide matches cannot be
/// solved at all (too few of a structure among the candidates: seen on a
/// frame found from nothing, its tracks new), or when its own pose does not
/// see most of its support (a camera put behind a wall); the second pass
/// then matches from the prediction. Too few matches or inliers fail the frame.
fn hypothesize(
    input: &FrameInput,
    pred: &Prediction,
    o: &FrontendOptions,
    sight: &mut Sight,
    sigma: f64,
) -> Result<Option<PoseEstimate>, Failed> {
    let (seq, k) = (input.seq, &input.k);
    let mo = MatchOptions { candidates: o.matching.first_pass_candidates, ..o.matching.clone() };
    let seen = sight.at(&seq.model, k, &pred.pose);
    let view = matching::View { k, pose: &pred.pose, pose_cov: &pred.cov, sigma, seen: seen.as_ref() };
    let mut m = match_model(&seq.model, &view, input.tracks, input.segments, &mo);
    let features = first_pass_features(&mut m, input.tracks, o);
    let problem = problem_from(seq, input.f, &m, features, sigma);
    let est = match solve_pass(&problem, 0, &pred.pose, pred.prior.as_ref(), o) {
        Ok(e) => e,
        Err(Failure::Solve { .. }) => return Ok(None),
        Err(why) => return Err(Box::new((why, Some(m)))),
    };
    Ok(sees_its_support(&seq.model, sight.at(&seq.model, k, &est.pose).as_ref(), &problem, &est).then_some(est))
}

/// A hypothesis verified: its estimate and its matches.
struct Verified {
    est: PoseEstimate,
    matches: Matches,
}

/// The second pass from one hypothesis: the model matched through its
/// tight gates and solved, verified as every estimate is.
fn verify(
    input: &FrameInput,
    pose: &Pose,
    cov: &crate::geometry::Mat6,
    pred: &Prediction,
    o: &FrontendOptions,
    sight: &mut Sight,
    sigma: f64,
) -> Result<Verified, Failed> {
    let (seq, k) = (input.seq, &input.k);
    let seen = sight.at(&seq.model, k, pose);
    let view = matching::View { k, pose, pose_cov: cov, sigma, seen: seen.as_ref() };
    let m = match_model(&seq.model, &view, input.tracks, input.segments, &o.matching);
    let problem = problem_from(seq, input.f, &m, o.features, sigma);
    match solve_pass(&problem, 1, pose, pred.prior.as_ref(), o) {
        Ok(est) => Ok(Verified { est, matches: m }),
        Err(why) => Err(Box::new((why, Some(m)))),
    }
}

/// The better of the verified hypotheses, by MSAC's score over the union
/// of their matches (each landmark by its best candidate). Two that lie
/// beyond each other's 99.9 % region and that the score cannot tell apart
/// (likelihood ratio under the 99 % point of 1 dof, as the verdicts'
/// ambiguity test) fail the frame: its features do not pin the pose down,
/// and whichever were reported its own verdict would pass.
fn choose(
    input: &FrameInput,
    o: &FrontendOptions,
    sigma: f64,
    verified: Vec<Result<Verified, Failed>>,
) -> Result<Verified, Failed> {
    use crate::estimators::verdict::{chi_square_999, chi_square_quantile};
    let mut oks = Vec::new();
    let mut first_err = None;
    for v in verified {
        match v {
            Ok(v) => oks.push(v),
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    if oks.len() < 2 {
        return oks.pop().ok_or_else(|| first_err.unwrap_or_else(|| Box::new((Failure::NoPass, None))));
    }
    let (b, a) = (oks.pop().expect("two"), oks.pop().expect("two"));
    let all = union(&a.matches, &b.matches);
    let problem = problem_from(input.seq, input.f, &all, o.features, sigma);
    let (sa, sb) = crate::estimators::robust::msac_scores(&problem, o.variant, &o.robust, &a.est.pose, &b.est.pose);
    let (win, lose, gap) = if sb < sa { (b, a, sa - sb) } else { (a, b, sb - sa) };
    let d = win.est.pose.difference(&lose.est.pose);
    let (lr, bound) = (4.0 * gap, chi_square_quantile(1, 0.99));
    if d.dot(&(win.est.information * d)) > chi_square_999(6) && lr < bound {
        let rot_deg = nalgebra::Vector3::new(d[0], d[1], d[2]).norm().to_degrees();
        let center = nalgebra::Vector3::new(d[3], d[4], d[5]).norm();
        return Err(Box::new((Failure::Ambiguous { rot_deg, center, lr, bound }, Some(win.matches))));
    }
    Ok(win)
}

/// Two match sets as one (each match once).
fn union(a: &Matches, b: &Matches) -> Matches {
    let mut m = a.clone();
    for p in &b.points {
        if !m.points.iter().any(|q| q.landmark == p.landmark && q.track == p.track) {
            m.points.push(p.clone());
        }
    }
    for l in &b.lines {
        if !m.lines.iter().any(|q| q.landmark == l.landmark && q.segment == l.segment) {
            m.lines.push(l.clone());
        }
    }
    m
}

/// Whether the pose of `est` sees at least half of its inliers (always, for
/// a model without faces).
fn sees_its_support(
    model: &crate::model::Model,
    seen: Option<&Visibility>,
    problem: &PoseProblem,
    est: &PoseEstimate,
) -> bool {
    let Some(seen) = seen else { return true };
    let shown = seen.by_id(model);
    let ids = problem.points.iter().map(|p| p.id.as_str()).chain(problem.lines.iter().map(|l| l.id.as_str()));
    let (mut support, mut hidden) = (0, 0);
    for (id, o) in ids.zip(&est.observations) {
        if o.inlier {
            support += 1;
            hidden += usize::from(shown.get(id) == Some(&false));
        }
    }
    2 * hidden <= support
}

/// The first pass's features: with enough tracks carrying their landmark
/// from the last frame, the consensus runs on those alone (the others are
/// mostly wrong candidates; the second pass brings the rest in). Lines are
/// the weaker hypotheses under wide gates (parallel edges pair with the
/// wrong model line consistently): the first consensus uses the points
/// alone when enough landmarks have candidates.
fn first_pass_features(m: &mut Matches, tracks: &[tracks::Track], o: &FrontendOptions) -> Features {
    let verified: Vec<_> =
        m.points.iter().filter(|p| tracks[p.track].landmark.as_deref() == Some(p.landmark.as_str())).cloned().collect();
    if verified.len() >= o.matching.min_verified_tracks {
        m.points = verified;
    }
    let distinct = m.points.iter().map(|p| p.landmark.as_str()).collect::<std::collections::BTreeSet<_>>().len();
    if distinct >= o.matching.min_point_landmarks && o.features == Features::Both {
        Features::Points
    } else {
        o.features
    }
}

/// One pass's robust solve of its matches from `pose`, verified: the
/// second pass's hypothesis is verified as every estimate is (a consensus
/// its support, degeneracy or prior contradict does not match the model;
/// the first pass is a hypothesis among wrong candidates by design, judged
/// by the second). Residuals above the stated noise alone say the features
/// are noisier than stated, not that the gated matches are wrong: the
/// frame's matches go on, and the pipeline's own solve reports it `suspect`.
fn solve_pass(
    problem: &PoseProblem,
    pass: usize,
    pose: &Pose,
    prior: Option<&Prior>,
    o: &FrontendOptions,
) -> Result<PoseEstimate, Failure> {
    if problem.n_obs() < o.min_inliers {
        return Err(Failure::TooFewMatches { matches: problem.n_obs(), pass: pass + 1 });
    }
    let (variant, robust) = if pass == 0 {
        let m = &o.matching;
        // several candidates a landmark, at most one of them right: a pose
        // that lines one model line up with a band of parallel texture
        // edges must not count each of them as support
        let robust = RobustOptions {
            subset_size: m.first_pass_subset_size,
            subsets: m.first_pass_subsets,
            one_per_landmark: true,
            runners_up: false,
            ..o.robust.clone()
        };
        (m.first_pass_variant, robust)
    } else {
        (o.variant, o.robust.clone())
    };
    let est = estimate(problem, variant, pose, prior, &o.solve, &robust)
        .map_err(|error| Failure::Solve { pass: pass + 1, error })?;
    let inl = est.n_inliers();
    // (pass 1 offers several candidates per landmark: most are wrong by design)
    let frac_ok = pass == 0 || (inl as f64) >= o.min_inlier_fraction * problem.n_obs() as f64;
    let contradicted =
        est.verdict.suspicions.iter().any(|s| !matches!(s, crate::estimators::Suspicion::Residuals { .. }));
    if pass == 1 && contradicted {
        return Err(Failure::Contradicted { pass: pass + 1, status: est.verdict.status() });
    }
    if inl < o.min_inliers || !frac_ok {
        return Err(Failure::TooFewInliers { inliers: inl, matches: problem.n_obs(), pass: pass + 1 });
    }
    Ok(est)
}

/// The solved pose re-checks visibility (a model with faces): matches to
/// what it does not see are dropped, and the frame is solved again from
/// its pose when any were; what the final pose sees is the next frame's
/// hysteresis.
fn recheck(
    input: &FrameInput,
    est: PoseEstimate,
    mut m: Matches,
    prior: Option<&Prior>,
    o: &FrontendOptions,
    sight: &mut Sight,
    sigma: f64,
) -> Solved {
    let model = &input.seq.model;
    let Some(seen) = sight.at(model, &input.k, &est.pose) else { return Ok((est, m)) };
    let shown = seen.by_id(model);
    let before = (m.points.len(), m.lines.len());
    m.points.retain(|p| shown.get(p.landmark.as_str()).copied().unwrap_or(true));
    m.lines.retain(|l| shown.get(l.landmark.as_str()).copied().unwrap_or(true));
    if (m.points.len(), m.lines.len()) == before {
        sight.settle(Some(seen));
        return Ok((est, m));
    }
    let problem = problem_from(input.seq, input.f, &m, o.features, sigma);
    let again = solve_pass(&problem, 1, &est.pose, prior, o)
        .map_err(|why| Box::new((Failure::AfterRecheck(Box::new(why)), Some(m.clone()))))?;
    let seen = sight.at(model, &input.k, &again.pose);
    sight.settle(seen);
    Ok((again, m))
}

/// The per-frame table `waymark features` prints: detections, tracks,
/// segments, matches, rejections, stage times and status.
pub fn report_table(reps: &[FrameReport]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "{:>6} {:>8} {:>8} {:>9} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}  status\n",
        "frame",
        "corners",
        "tracks",
        "segments",
        "points",
        "lines",
        "rejected",
        "ms",
        "corner_ms",
        "track_ms",
        "seg_ms"
    );
    for r in reps {
        let _ = writeln!(
            s,
            "{:>6} {:>8} {:>8} {:>9} {:>8} {:>8} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>9.1}  {}",
            r.frame,
            r.corners.len(),
            r.live_tracks,
            r.segments.len(),
            r.matched.len(),
            r.matched_lines.len(),
            r.rejected,
            r.time_ms,
            r.corner_ms,
            r.track_ms,
            r.segment_ms,
            r.failure.as_deref().map(|w| format!("failed: {w}")).unwrap_or("ok".into())
        );
    }
    s
}
