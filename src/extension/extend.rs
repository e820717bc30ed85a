//! Section 4.3.1: model extension and refinement over a run. Every point
//! observation of a solved frame is a view (the frame's pose and its
//! covariance, the pixel, the image noise). A track (an id not in the
//! model) seen in enough frames becomes a new point; a model point with a
//! covariance is re-measured and fused with it (eqs. 4.16-4.17), refined.
//! In batch mode all frames are used at once. In sequential mode every
//! track is updated after each batch of `n` frames from running sums of
//! all its views so far ([`super::triangulate::RunningPoint`]), at a cost
//! per frame that does not grow with the frames seen: the estimate after
//! each batch is the batch estimate of the frames so far. (The thesis
//! triangulates each batch alone and fuses the results, eqs. 4.16-4.17;
//! short batches have short baselines, their estimates are biased and their
//! covariances do not describe them, so that fused result got worse the
//! longer the sequence. The fusion with a model point's given position is
//! kept, once, as in batch mode.)

use super::lines::{chart_error, triangulate_line, LineView, TriangulatedLine};
use super::{fuse, fuse_correlated, triangulate, TriangulationOptions, View};
use crate::error::Invalid;
use crate::frame::FrameResult;
use crate::io::sequence::{Measurement, Sequence};
use crate::model::{Landmark, Model, ModelLine, ModelPoint, Status};
use std::collections::BTreeMap;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExtendMode {
    Batch,
    /// Every track updated after each batch of this many frames (at least 2).
    Sequential(usize),
}

impl std::str::FromStr for ExtendMode {
    type Err = Invalid;
    fn from_str(s: &str) -> Result<Self, Invalid> {
        match s {
            "batch" => Ok(ExtendMode::Batch),
            "sequential" => Ok(ExtendMode::Sequential(2)),
            _ => match s.strip_prefix("sequential:").map(str::parse::<usize>) {
                Some(Ok(n)) if n >= 2 => Ok(ExtendMode::Sequential(n)),
                _ => Err(Invalid(format!("'{s}' is not batch, sequential or sequential:N with N >= 2"))),
            },
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct ExtendOptions {
    pub mode: ExtendMode,
    pub triangulation: TriangulationOptions,
    /// Views a new point needs. Default 2 (the minimum, section 4.3).
    pub min_views: usize,
}

impl Default for ExtendOptions {
    fn default() -> Self {
        ExtendOptions { mode: ExtendMode::Batch, triangulation: TriangulationOptions::default(), min_views: 2 }
    }
}

/// The extended model and what stayed out of it.
#[derive(Clone, Debug)]
pub struct Extension {
    pub model: Model,
    /// Tracks that were not added, with the reason.
    pub rejected: Vec<(String, String)>,
    /// Segment tracks (and model lines) that were not added or refined, with the reason.
    pub rejected_lines: Vec<(String, String)>,
    /// Frames with a pose whose verdict is not `ok` (their views are left
    /// out: a suspect pose would carry its error into every point it sees),
    /// and the point views they had.
    pub skipped_frames: usize,
    pub skipped_views: usize,
}

impl Extension {
    pub fn count(&self, status: Status) -> usize {
        self.model.points.iter().filter(|p| p.status == status).count()
    }

    pub fn count_lines(&self, status: Status) -> usize {
        self.model.lines.iter().filter(|l| l.status == status).count()
    }
}

/// Extends and refines `seq.model` from one variant's results.
pub fn extend_model(seq: &Sequence, results: &[FrameResult], opts: &ExtendOptions) -> Extension {
    let mut b = ExtensionBuilder::new(seq, opts);
    b.add(seq, results);
    b.extension()
}

/// What one track (or model point) came to.
#[derive(Clone, Debug)]
enum TrackOutcome {
    /// A model point with a covariance, re-measured and fused.
    Refined {
        xyz: crate::geometry::Vec3,
        cov: crate::geometry::Mat3,
        used: usize,
        angle: f64,
    },
    /// A model point left as given (seen in this many views).
    Seen(usize),
    New(ModelPoint),
    Rejected(String),
}

/// The extension built as frames arrive: each frame's views are collected
/// once, and a track is estimated again only when it has gained views
/// since it was last estimated, so that showing the extension as it grows
/// (a snapshot every few frames) costs about one extension in all rather
/// than one per snapshot. [`ExtensionBuilder::extension`] at any point is
/// what [`extend_model`] over the frames added so far gives.
pub struct ExtensionBuilder {
    /// The model extended (the sequence's, as the builder began).
    model: Model,
    opts: ExtendOptions,
    /// Every point observation of a solved `ok` frame, by id, in frame order.
    views: BTreeMap<String, Vec<(usize, View)>>,
    skipped_frames: usize,
    skipped_views: usize,
    /// Per id: the views it had when last estimated, and the outcome.
    done: BTreeMap<String, (usize, TrackOutcome)>,
    /// Sequential mode: per id, the running sums of the views of the
    /// batches completed so far, and the batch now open.
    running: BTreeMap<String, super::triangulate::RunningPoint>,
    open_batch: Option<usize>,
    /// Every line observation of an `ok` frame whose id is not a model
    /// point (a segment track, or a model line), by id, in frame order.
    line_views: BTreeMap<String, Vec<LineView>>,
    lines_done: BTreeMap<String, (usize, LineOutcome)>,
    /// Views of exact model landmarks (no covariance: nothing to refine),
    /// counted, not kept: a long run keeps no per-frame state for them.
    exact_views: BTreeMap<String, usize>,
}

/// What one segment track (or model line) came to.
#[derive(Clone, Debug)]
enum LineOutcome {
    New(ModelLine),
    Refined(ModelLine),
    Seen(usize),
    Rejected(String),
}

impl ExtensionBuilder {
    pub fn new(seq: &Sequence, opts: &ExtendOptions) -> Self {
        ExtensionBuilder {
            model: seq.model.clone(),
            opts: opts.clone(),
            views: BTreeMap::new(),
            skipped_frames: 0,
            skipped_views: 0,
            done: BTreeMap::new(),
            running: BTreeMap::new(),
            open_batch: None,
            line_views: BTreeMap::new(),
            lines_done: BTreeMap::new(),
            exact_views: BTreeMap::new(),
        }
    }

    /// Sequential mode: the view terms computed so far over all tracks
    /// (they grow by a constant per view, whatever the frames seen: see
    /// [`super::triangulate::RunningPoint`]).
    pub fn sequential_terms(&self) -> usize {
        self.running.values().map(|r| r.terms).sum()
    }

    /// Sequential mode: the batch of frame `f`; when it opens a new batch,
    /// every track's views so far (all of the batches before) go into its
    /// running sums and its estimate is updated.
    fn enter_frame(&mut self, f: usize) {
        let ExtendMode::Sequential(n) = self.opts.mode else { return };
        let batch = f / n.max(1);
        if self.open_batch.is_some_and(|b| b != batch) {
            for (id, vs) in &self.views {
                let st = self.running.entry(id.clone()).or_default();
                if st.views() < vs.len() {
                    st.fold(vs);
                    // (a failed update leaves the sums for the next batch)
                    let _ = st.solve(vs, &self.opts.triangulation);
                }
            }
        }
        self.open_batch = Some(batch);
    }

    /// Adds frames' results (in frame order, after those added before);
    /// `seq` holds their observations (a sequence streamed in windows
    /// needs only theirs loaded).
    pub fn add(&mut self, seq: &Sequence, results: &[FrameResult]) {
        for r in results {
            self.enter_frame(r.frame);
            let (views, skipped_frames, skipped_views, line_views, exact_views) = (
                &mut self.views,
                &mut self.skipped_frames,
                &mut self.skipped_views,
                &mut self.line_views,
                &mut self.exact_views,
            );
            let Ok(e) = &r.result else { continue };
            if !e.verdict.is_ok() {
                *skipped_frames += 1;
                *skipped_views += seq
                    .frame_observations(r.frame)
                    .iter()
                    .filter(|o| {
                        matches!(o.measurement, Measurement::Point(_))
                            && !matches!(seq.model.find(&o.id), Some(Landmark::Line(_)))
                    })
                    .count();
                continue;
            }
            // the model points' shares of this frame's pose error (shared with
            // every other frame that saw them)
            let terms: Vec<_> = crate::estimators::model_point_sensitivity(&r.problem, e)
                .into_iter()
                .filter_map(|(id, s)| match seq.model.find(&id) {
                    Some(Landmark::Point(p)) => p.cov.map(|c| (id, s, c)),
                    _ => None,
                })
                .collect();
            let terms = (!terms.is_empty()).then(|| std::sync::Arc::new(terms));
            let pose_cov = std::sync::Arc::new(e.covariance);
            for o in seq.frame_observations(r.frame) {
                let exact = match seq.model.find(&o.id) {
                    Some(Landmark::Point(p)) => p.cov.is_none() && matches!(o.measurement, Measurement::Point(_)),
                    Some(Landmark::Line(l)) => l.cov.is_none() && matches!(o.measurement, Measurement::Line(_)),
                    None => false,
                };
                if exact {
                    if seq.pinhole(o).is_some() {
                        *exact_views.entry(o.id.clone()).or_default() += 1;
                    }
                    continue;
                }
                if let Some(crate::io::sequence::Pinhole::Line { segment, sigma, end_sigma }) = seq.pinhole(o) {
                    if !matches!(seq.model.find(&o.id), Some(Landmark::Point(_))) {
                        line_views.entry(o.id.clone()).or_default().push(LineView {
                            camera: seq.camera_for(r.frame),
                            pose: e.pose,
                            pose_cov: Some(e.covariance),
                            segment,
                            end_sigma: end_sigma.unwrap_or([sigma; 2]),
                        });
                    }
                    continue;
                }
                if matches!(seq.model.find(&o.id), Some(Landmark::Line(_))) {
                    continue;
                }
                if let Some(v) = point_view(seq, o, e, &pose_cov, terms.clone()) {
                    views.entry(o.id.clone()).or_default().push((r.frame, v));
                }
            }
        }
    }

    /// The extended and refined model from the frames added so far.
    pub fn extension(&mut self) -> Extension {
        let mut model = self.model.clone();
        let mut rejected = Vec::new();
        let mut rejected_lines = Vec::new();
        for (id, vs) in &self.views {
            let fresh = self.done.get(id).is_some_and(|(n, _)| *n == vs.len());
            if !fresh {
                let outcome = self.estimate(id, vs);
                self.done.insert(id.clone(), (vs.len(), outcome));
            }
            let existing = model.points.iter().position(|p| &p.id == id);
            match (&self.done[id].1, existing) {
                (TrackOutcome::Refined { xyz, cov, used, angle }, Some(i)) => {
                    let mp = &mut model.points[i];
                    mp.xyz = *xyz;
                    mp.cov = Some(*cov);
                    mp.status = Status::Refined;
                    mp.n_views = *used;
                    mp.angle_deg = Some(*angle);
                }
                (TrackOutcome::Seen(n), Some(i)) => model.points[i].n_views = *n,
                (TrackOutcome::New(p), _) => model.points.push(p.clone()),
                (TrackOutcome::Rejected(why), _) => rejected.push((id.clone(), why.clone())),
                _ => {}
            }
        }
        for (id, n) in &self.exact_views {
            if let Some(p) = model.points.iter_mut().find(|p| &p.id == id) {
                p.n_views = *n;
            } else if let Some(l) = model.lines.iter_mut().find(|l| &l.id == id) {
                l.n_views = *n;
            }
        }
        for (id, vs) in &self.line_views {
            let fresh = self.lines_done.get(id).is_some_and(|(n, _)| *n == vs.len());
            if !fresh {
                let outcome = self.estimate_line(id, vs);
                self.lines_done.insert(id.clone(), (vs.len(), outcome));
            }
            let existing = model.lines.iter().position(|l| &l.id == id);
            match (&self.lines_done[id].1, existing) {
                (LineOutcome::Refined(l), Some(i)) => model.lines[i] = l.clone(),
                (LineOutcome::Seen(n), Some(i)) => model.lines[i].n_views = *n,
                (LineOutcome::New(l), None) => model.lines.push(l.clone()),
                (LineOutcome::Rejected(why), _) => rejected_lines.push((id.clone(), why.clone())),
                _ => {}
            }
        }
        Extension {
            model,
            rejected,
            rejected_lines,
            skipped_frames: self.skipped_frames,
            skipped_views: self.skipped_views,
        }
    }

    /// One line id's views triangulated (all of them: lines are few, and
    /// a line's views cost a 4x4 system each) and, for a model line with a
    /// covariance, fused with its given position.
    fn estimate_line(&self, id: &str, vs: &[LineView]) -> LineOutcome {
        let given = self.model.lines.iter().find(|l| l.id == id);
        if let Some(l) = given {
            if l.cov.is_none() {
                return LineOutcome::Seen(vs.len());
            }
        }
        if vs.len() < self.opts.min_views.max(2) {
            return LineOutcome::Rejected(format!("seen in {} frame(s)", vs.len()));
        }
        let t = match triangulate_line(vs, &self.opts.triangulation) {
            Ok(t) => t,
            Err(super::TriangulationError::SmallAngle { deg }) => {
                return LineOutcome::Rejected(format!(
                    "projection planes at most {deg:.3} degrees apart: too small a baseline"
                ))
            }
            Err(e) => return LineOutcome::Rejected(e.to_string()),
        };
        match given {
            None => LineOutcome::New(ModelLine {
                id: id.to_string(),
                a: t.a,
                b: t.b,
                cov: None,
                cov6: Some(t.cov6),
                status: Status::New,
                n_views: t.n_views,
            }),
            Some(l) => match fuse_line(&t, l) {
                Some(f) => LineOutcome::Refined(f),
                None => LineOutcome::Rejected("the measured line does not fuse with the given one".into()),
            },
        }
    }

    /// One id's views triangulated (batch, or batch by batch and fused)
    /// and, for a model point with a covariance, fused with its given position.
    fn estimate(&self, id: &str, vs: &[(usize, View)]) -> TrackOutcome {
        let opts = &self.opts;
        let model = &self.model;
        // the views' own estimate: batch, or the running sums of the
        // completed batches with the open one's views added (on a copy,
        // so that the sums stay those of whole batches)
        let measured = match opts.mode {
            ExtendMode::Batch => {
                triangulate(&vs.iter().map(|(_, v)| v.clone()).collect::<Vec<_>>(), &opts.triangulation)
            }
            ExtendMode::Sequential(_) => {
                let mut st = self.running.get(id).cloned().unwrap_or_default();
                st.fold(vs);
                st.solve(vs, &opts.triangulation)
            }
        };
        let existing = model.points.iter().position(|p| p.id == id);
        // the running estimate: a model point's given position and covariance, or none
        let mut est = existing.and_then(|i| model.points[i].cov.map(|c| (model.points[i].xyz, c)));
        let (mut used, mut angle, mut last_err) = (0usize, 0.0f64, None);
        match measured {
            Ok(t) => {
                // a model point's views were posed from its own given
                // position: the measurement is correlated with it (Cov =
                // Lambda gain^T)
                let gain = t.model_gain.iter().find(|(g, _)| g == id).map(|(_, m)| *m);
                est = match est {
                    Some((p, c)) => match gain {
                        Some(g) => fuse_correlated(&p, &c, &t.xyz, &t.cov, &(c * g.transpose())),
                        None => fuse(&p, &c, &t.xyz, &t.cov),
                    }
                    .or(Some((t.xyz, t.cov))),
                    None => Some((t.xyz, t.cov)),
                };
                used = t.n_views;
                angle = t.angle_deg;
            }
            Err(e) => last_err = Some(e.to_string()),
        }
        match (existing, est) {
            (Some(i), Some((p, c))) if used > 0 && model.points[i].cov.is_some() => {
                TrackOutcome::Refined { xyz: p, cov: c, used, angle }
            }
            (Some(_), _) => TrackOutcome::Seen(vs.len()),
            (None, Some((p, c))) if used >= opts.min_views => TrackOutcome::New(ModelPoint {
                id: id.to_string(),
                xyz: p,
                cov: Some(c),
                status: Status::New,
                n_views: used,
                angle_deg: Some(angle),
            }),
            (None, _) => {
                TrackOutcome::Rejected(last_err.unwrap_or_else(|| format!("seen in {} frame(s) of a batch", vs.len())))
            }
        }
    }
}

/// A point observation as a view of its frame's estimated pose: undistorted
/// as the pose problem's (spec: "Camera models"); `None` for a segment or
/// where the lens cannot be inverted.
/// `pose_cov` is the estimate's covariance, one allocation a frame shared
/// by its views (a long run keeps many).
pub fn point_view(
    seq: &Sequence,
    o: &crate::io::sequence::Observation,
    e: &crate::estimators::PoseEstimate,
    pose_cov: &std::sync::Arc<crate::geometry::Mat6>,
    model_terms: Option<super::ModelTerms>,
) -> Option<View> {
    match seq.pinhole(o)? {
        crate::io::sequence::Pinhole::Point { uv, sigma, cov } => Some(View {
            camera: seq.camera_for(o.frame),
            pose: e.pose,
            pose_cov: Some(pose_cov.clone()),
            uv,
            sigma,
            cov,
            model_terms,
        }),
        crate::io::sequence::Pinhole::Line { .. } => None,
    }
}

/// A model line with a covariance (each end point's, `Lambda`) fused with
/// its measurement: in the measured line's chart, the given line is the
/// point `x0` with covariance `J diag(Lambda, Lambda) J^T` (J the chart's
/// derivative by the given end points), the measurement the origin with
/// `cov4`; their information-weighted mean is the refined line, whose end
/// points are the given ones moved onto it. (The correlation of a model
/// line with the poses it helped fix is left out: the points carry it, the
/// lines do not yet.)
fn fuse_line(t: &TriangulatedLine, l: &ModelLine) -> Option<ModelLine> {
    let lam = l.cov?;
    let x0 = chart_error(&t.p, &t.d, &l.a, &l.b);
    let mut j = nalgebra::Matrix4x6::zeros();
    let h = 1e-6 * (l.b - l.a).norm().max(1e-9);
    for k in 0..6 {
        let (mut a1, mut b1, mut a2, mut b2) = (l.a, l.b, l.a, l.b);
        if k < 3 {
            a1[k] += h;
            a2[k] -= h;
        } else {
            b1[k - 3] += h;
            b2[k - 3] -= h;
        }
        let c = (chart_error(&t.p, &t.d, &a1, &b1) - chart_error(&t.p, &t.d, &a2, &b2)) / (2.0 * h);
        j.set_column(k, &c);
    }
    let mut l6 = crate::geometry::Mat6::zeros();
    l6.fixed_view_mut::<3, 3>(0, 0).copy_from(&lam);
    l6.fixed_view_mut::<3, 3>(3, 3).copy_from(&lam);
    let c0 = j * l6 * j.transpose();
    let (i0, it) = (c0.try_inverse()?, t.cov4.try_inverse()?);
    let cov = (i0 + it).try_inverse()?;
    let x = cov * (i0 * x0);
    let (p, d) = super::lines::update_line(&t.p, &t.d, &x);
    let onto = |q: &crate::geometry::Vec3| p + d * (q - p).dot(&d);
    let (a, b) = (onto(&l.a), onto(&l.b));
    let cov6 = super::lines::end_point_covariance(&d, &[(a - p).dot(&d), (b - p).dot(&d)], &cov);
    Some(ModelLine {
        id: l.id.clone(),
        a,
        b,
        cov: l.cov,
        cov6: Some(cov6),
        status: Status::Refined,
        n_views: t.n_views,
    })
}

/// The frames at which a run shows the extension growing: every frame from
/// the second on, thinned to at most `max` (the last frame always in), so
/// that a long sequence does not redo the extension thousands of times.
pub fn snapshot_frames(n_frames: usize, max: usize) -> Vec<usize> {
    if n_frames < 2 || max == 0 {
        return n_frames.checked_sub(1).into_iter().collect();
    }
    let span = n_frames - 1;
    let step = span.div_ceil(max).max(1);
    let mut v: Vec<usize> = (1..n_frames).filter(|f| (n_frames - 1 - f) % step == 0).collect();
    if v.last() != Some(&(n_frames - 1)) {
        v.push(n_frames - 1);
    }
    v
}

/// Mean distance of the new and refined points from `ground_truth_points`,
/// and over how many; `None` without ground truth for any of them.
pub fn mean_error(seq: &Sequence, model: &Model) -> Option<(f64, usize)> {
    let errs: Vec<f64> = model
        .points
        .iter()
        .filter(|p| p.status != Status::Model)
        .filter_map(|p| seq.ground_truth_points.get(&p.id).map(|g| (p.xyz - g).norm()))
        .collect();
    (!errs.is_empty()).then(|| (errs.iter().sum::<f64>() / errs.len() as f64, errs.len()))
}

/// A new or refined line against `ground_truth_lines`: its id, the angle
/// to the true line (degrees), and its end points' largest distance from
/// the true line over their distance from the nearest true camera center.
pub fn line_errors(seq: &Sequence, model: &Model) -> Vec<(String, f64, f64)> {
    let centers: Vec<crate::geometry::Vec3> = seq.ground_truth.values().map(|p| p.center()).collect();
    model
        .lines
        .iter()
        .filter(|l| l.status != Status::Model)
        .filter_map(|l| {
            let (ta, tb) = seq.ground_truth_lines.get(&l.id)?;
            let dt = (tb - ta).normalize();
            let d = (l.b - l.a).normalize();
            let angle = d.cross(&dt).norm().min(1.0).asin().to_degrees();
            let rel = [l.a, l.b]
                .iter()
                .map(|e| {
                    let off = (e - ta).cross(&dt).norm();
                    let depth = centers.iter().map(|c| (c - e).norm()).fold(f64::INFINITY, f64::min);
                    off / if depth.is_finite() { depth } else { e.norm().max(1e-12) }
                })
                .fold(0.0, f64::max);
            Some((l.id.clone(), angle, rel))
        })
        .collect()
}

/// The rays of one solved frame to the new and refined points it sees:
/// (camera center, point) pairs; empty when the frame failed.
pub fn frame_rays(
    seq: &Sequence,
    result: &FrameResult,
    model: &Model,
) -> Vec<(crate::geometry::Vec3, crate::geometry::Vec3)> {
    let Ok(e) = &result.result else { return Vec::new() };
    let c = e.pose.center();
    seq.frame_observations(result.frame)
        .iter()
        .filter(|o| matches!(o.measurement, Measurement::Point(_)))
        .filter_map(|o| model.points.iter().find(|p| p.id == o.id && p.status != Status::Model))
        .map(|p| (c, p.xyz))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::snapshot_frames;

    #[test]
    fn snapshots_end_at_the_last_frame_and_stay_few() {
        assert_eq!(snapshot_frames(0, 10), Vec::<usize>::new());
        assert_eq!(snapshot_frames(1, 10), vec![0]);
        assert_eq!(snapshot_frames(5, 10), vec![1, 2, 3, 4]);
        let long = snapshot_frames(1001, 100);
        assert!(long.len() <= 101 && long.len() >= 90, "{}", long.len());
        assert_eq!(*long.last().unwrap(), 1000);
    }
}
