//! Point tracks and segment tracks across frames: stable ids, Lucas-Kanade
//! with the forward-backward check between consecutive frames, re-detection
//! to keep a target number of live tracks.

use super::corners::{detect as detect_corners, CornerOptions};
use super::image::{Gray, Pyramid};
use super::lk::{track, LkOptions};
use super::lsd::{detect as detect_segments, LsdOptions};
use crate::geometry::{ImageLine, Segment, Vec2};
use std::collections::HashSet;

/// One live point track.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Stable across frames: `c<n>`.
    pub id: String,
    /// Where it is in the current frame.
    pub pos: Vec2,
    /// Its last positions, oldest first, current last (at most `history`).
    pub path: Vec<Vec2>,
    /// Frames it has been seen in.
    pub age: usize,
    /// The model landmark it was matched to, if any (kept while verified).
    pub landmark: Option<String>,
}

/// One segment of the current frame, with the id of the segment track it continues.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentTrack {
    /// `s<n>`.
    pub id: String,
    pub segment: Segment,
    pub age: usize,
    /// The model line it was matched to, if any (kept while verified).
    pub landmark: Option<String>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TrackerOptions {
    pub corners: CornerOptions,
    pub lk: LkOptions,
    pub lsd: LsdOptions,
    /// Live tracks to keep; re-detection tops up to this. Default 400.
    pub target_tracks: usize,
    /// Positions kept per track for display. Default 10.
    pub history: usize,
    /// Segment continuity: angle (degrees), end-point distance to the
    /// predicted line (px). Defaults 5 and 3.
    pub segment_angle_deg: f64,
    pub segment_distance_px: f64,
    /// The tracking mode (`None`: detect every frame, the default): the
    /// corners and segments of the last frame are followed (LK, and each
    /// segment's edge searched along its normal), and each is detected
    /// only where it runs short: corners once the tracks fall under this
    /// fraction of `target_tracks`, segments once the model lines they
    /// carry fall under this fraction of those carried after the last
    /// detection ([`Tracker::step`]).
    pub detect_below: Option<f64>,
    /// The tracking mode: how far each way along its normal a segment is
    /// searched for from where it is predicted (px). Default 8, the
    /// teabox's moving-edge range (ViSP's `<ecm><range>`): a prediction
    /// from the point flow is often 1-2 px off, and a thin line's two
    /// flanks must both be within reach for its center to be found.
    pub follow_reach_px: f64,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            corners: CornerOptions::default(),
            lk: LkOptions::default(),
            lsd: LsdOptions::default(),
            target_tracks: 400,
            history: 10,
            segment_angle_deg: 5.0,
            segment_distance_px: 3.0,
            detect_below: None,
            follow_reach_px: 8.0,
        }
    }
}

/// What one frame gave the tracker.
#[derive(Clone, Debug, Default)]
pub struct FrameFeatures {
    /// Corners detected this frame (new tracks among them).
    pub detected: Vec<Vec2>,
    /// Tracks continued from the last frame.
    pub continued: usize,
    /// Tracks lost (LK failed or the backward check).
    pub lost: usize,
    pub segments: Vec<SegmentTrack>,
    /// The segments were detected (not only followed: the tracking mode).
    pub segments_detected: bool,
    /// Time spent, ms: corners, tracking, segments.
    pub corner_ms: f64,
    pub track_ms: f64,
    pub segment_ms: f64,
}

#[derive(Clone, Debug)]
pub struct Tracker {
    pub opts: TrackerOptions,
    pub tracks: Vec<Track>,
    pub segments: Vec<SegmentTrack>,
    prev: Option<Pyramid>,
    next_id: usize,
    next_seg: usize,
    /// Tracking mode: the segments the last detection left.
    detected_segments: usize,
    /// Tracking mode: the model lines the segments carried in the first
    /// frame after the last detection (`None` until that frame).
    reference: Option<usize>,
}

impl Tracker {
    pub fn new(opts: TrackerOptions) -> Self {
        Tracker {
            opts,
            tracks: Vec::new(),
            segments: Vec::new(),
            prev: None,
            next_id: 0,
            next_seg: 0,
            detected_segments: 0,
            reference: None,
        }
    }

    /// Forgets the tracks (a frame that could not be read, or a blank one):
    /// the next frame starts afresh.
    pub fn reset(&mut self) {
        self.tracks.clear();
        self.segments.clear();
        self.prev = None;
        self.reference = None;
    }

    /// Tracks into `img` and tops up with new corners; finds and links segments.
    pub fn step(&mut self, img: &Gray) -> FrameFeatures {
        let mut ff = FrameFeatures::default();
        let t0 = std::time::Instant::now();
        let pyr = Pyramid::new(img, self.opts.lk.levels);
        let seg_flow = self.track_points(&pyr, &mut ff);
        ff.track_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = std::time::Instant::now();
        self.top_up(img, &mut ff);
        ff.corner_ms = t1.elapsed().as_secs_f64() * 1e3;
        let t2 = std::time::Instant::now();
        match self.opts.detect_below {
            Some(below) if self.prev.is_some() => self.follow_or_detect(img, &seg_flow, below, &mut ff),
            _ => self.detect_and_link(img, &seg_flow, &mut ff),
        }
        ff.segments = self.segments.clone();
        ff.segment_ms = t2.elapsed().as_secs_f64() * 1e3;
        self.prev = Some(pyr);
        ff
    }

    /// The point tracks carried into `pyr` (each re-localized on the new
    /// frame's corner, so that tracks do not drift with appearance); returns
    /// where the previous segments' ends are predicted to have moved: as the
    /// point tracks near their middle did (the mean flow within 40 px; none:
    /// in place), which predicts where to look for them without tracking
    /// edges, whose flow along the edge is unobservable anyway.
    fn track_points(&mut self, pyr: &Pyramid, ff: &mut FrameFeatures) -> Vec<Option<Vec2>> {
        let Some(prev) = &self.prev else {
            ff.lost = self.tracks.len();
            self.tracks.clear();
            return Vec::new();
        };
        let pts: Vec<Vec2> = self.tracks.iter().map(|t| t.pos).collect();
        let mut moved = track(prev, pyr, &pts, &self.opts.lk);
        super::corners::settle(pyr, &mut moved, self.opts.corners.subpix_radius);
        let mut kept = Vec::with_capacity(self.tracks.len());
        for (mut t, m) in std::mem::take(&mut self.tracks).into_iter().zip(&moved) {
            match m {
                Some(q) => {
                    t.pos = *q;
                    t.path.push(*q);
                    if t.path.len() > self.opts.history {
                        t.path.remove(0);
                    }
                    t.age += 1;
                    kept.push(t);
                }
                None => ff.lost += 1,
            }
        }
        ff.continued = kept.len();
        let flows: Vec<(Vec2, Vec2)> = pts.iter().zip(&moved).filter_map(|(p, m)| m.map(|q| (*p, q - p))).collect();
        let seg_flow = self
            .segments
            .iter()
            .flat_map(|sg| {
                let mid = (sg.segment.a + sg.segment.b) / 2.0;
                let (mut sum, mut n) = (Vec2::zeros(), 0);
                for (p, d) in &flows {
                    if (p - mid).norm_squared() < 1600.0 {
                        sum += d;
                        n += 1;
                    }
                }
                let d = if n > 0 { sum / n as f64 } else { Vec2::zeros() };
                [Some(sg.segment.a + d), Some(sg.segment.b + d)]
            })
            .collect();
        self.tracks = kept;
        seg_flow
    }

    /// New corners where the tracks fall short of the target (in the
    /// tracking mode, only once they fall under its fraction of it).
    fn top_up(&mut self, img: &Gray, ff: &mut FrameFeatures) {
        let want = self.opts.target_tracks.saturating_sub(self.tracks.len());
        let short =
            self.opts.detect_below.is_none_or(|b| (self.tracks.len() as f64) < b * self.opts.target_tracks as f64);
        if want == 0 || (self.prev.is_some() && !short) {
            return;
        }
        let occupied: Vec<Vec2> = self.tracks.iter().map(|t| t.pos).collect();
        let co = CornerOptions { max_corners: want, ..self.opts.corners.clone() };
        ff.detected = detect_corners(img, &co, &occupied);
        for p in &ff.detected {
            self.tracks.push(Track {
                id: format!("c{}", self.next_id),
                pos: *p,
                path: vec![*p],
                age: 1,
                landmark: None,
            });
            self.next_id += 1;
        }
    }

    /// The frame's segments, each continuing the previous frame's segment
    /// it lines up with at its predicted place (`seg_flow`), or a new track.
    fn link_segments(&mut self, img: &Gray, seg_flow: &[Option<Vec2>]) {
        let found = merge_thin_lines(detect_segments(img, &self.opts.lsd).into_iter().map(|d| d.segment).collect());
        let predicted: Vec<(usize, Segment)> = self
            .segments
            .iter()
            .enumerate()
            .filter_map(|(i, _)| match (seg_flow.get(2 * i), seg_flow.get(2 * i + 1)) {
                (Some(Some(a)), Some(Some(b))) => Some((i, Segment::new(*a, *b))),
                _ => None,
            })
            .collect();
        let mut taken = vec![false; self.segments.len()];
        let mut next = Vec::with_capacity(found.len());
        // each prediction's line and direction once; the angle test as
        // |cos| against cos(tolerance) (the same test as the angle's, with
        // no acos per pair)
        let pred: Vec<(usize, Segment, Option<ImageLine>, Vec2)> =
            predicted.iter().map(|(i, p)| (*i, *p, p.line(), unit(p))).collect();
        let cos_tol = self.opts.segment_angle_deg.to_radians().cos();
        for s in found {
            let ds = unit(&s);
            let best = pred
                .iter()
                .filter(|(i, ..)| !taken[*i])
                .filter_map(|(i, p, line, dp)| {
                    if ds.dot(dp).abs() < cos_tol {
                        return None;
                    }
                    let line = line.as_ref()?;
                    let dist = line.distance(&s.a).abs().max(line.distance(&s.b).abs());
                    (dist <= self.opts.segment_distance_px && overlap(&s, p) > 0.3).then_some((*i, dist))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((i, _)) => {
                    taken[i] = true;
                    let prev = &self.segments[i];
                    next.push(SegmentTrack {
                        id: prev.id.clone(),
                        segment: s,
                        age: prev.age + 1,
                        landmark: prev.landmark.clone(),
                    });
                }
                None => {
                    next.push(SegmentTrack { id: format!("s{}", self.next_seg), segment: s, age: 1, landmark: None });
                    self.next_seg += 1;
                }
            }
        }
        self.segments = next;
    }
}

impl Tracker {
    /// Segments detected (LSD) and linked to the last frame's.
    fn detect_and_link(&mut self, img: &Gray, seg_flow: &[Option<Vec2>], ff: &mut FrameFeatures) {
        self.link_segments(img, seg_flow);
        self.detected_segments = self.segments.len();
        self.reference = None;
        ff.segments_detected = true;
    }

    /// The tracking mode's segments: the last frame's followed
    /// ([`Self::follow_segments`]), or detected when the followed run
    /// short. What runs short is the measurements: the model lines the
    /// followed segments still carry, against those carried after the last
    /// detection (the first frame after it, once matching has named them),
    /// or, where none was matched (a model without lines), the segments
    /// themselves against what the last detection found.
    fn follow_or_detect(&mut self, img: &Gray, seg_flow: &[Option<Vec2>], below: f64, ff: &mut FrameFeatures) {
        let measured = |v: &[SegmentTrack]| v.iter().filter_map(|s| s.landmark.as_ref()).collect::<HashSet<_>>().len();
        let reference = *self.reference.get_or_insert_with(|| measured(&self.segments));
        let followed = self.follow_segments(img, seg_flow);
        let short = if reference > 0 {
            (measured(&followed) as f64) < below * reference as f64
        } else {
            (followed.len() as f64) < below * self.detected_segments as f64
        };
        if short {
            self.detect_and_link(img, seg_flow, ff);
        } else {
            self.segments = followed;
        }
    }

    /// The last frame's segments, each searched for at its predicted place
    /// (`seg_flow`) along its normal, `follow_reach_px` each way
    /// ([`super::edges::refind_segment`]); a segment not found again is lost.
    fn follow_segments(&self, img: &Gray, seg_flow: &[Option<Vec2>]) -> Vec<SegmentTrack> {
        let mut out = Vec::with_capacity(self.segments.len());
        for (i, st) in self.segments.iter().enumerate() {
            let (Some(Some(a)), Some(Some(b))) = (seg_flow.get(2 * i), seg_flow.get(2 * i + 1)) else { continue };
            if let Some(segment) = super::edges::refind_segment(img, &Segment::new(*a, *b), self.opts.follow_reach_px) {
                out.push(SegmentTrack { segment, age: st.age + 1, ..st.clone() });
            }
        }
        out
    }
}

/// A segment's unit direction (zero for a point).
fn unit(s: &Segment) -> Vec2 {
    let d = s.b - s.a;
    let n = d.norm();
    if n > 0.0 {
        d / n
    } else {
        Vec2::zeros()
    }
}

/// The angle between two segments' directions, degrees in [0, 90].
pub fn segment_angle_deg(a: &Segment, b: &Segment) -> f64 {
    let (da, db) = ((a.b - a.a).normalize(), (b.b - b.a).normalize());
    da.dot(&db).abs().min(1.0).acos().to_degrees()
}

/// How much of segment `s` lies over segment `p` along `p`'s direction, as
/// a fraction of the shorter one.
pub fn overlap(s: &Segment, p: &Segment) -> f64 {
    let d = p.b - p.a;
    let len = d.norm();
    if len <= 0.0 {
        return 0.0;
    }
    let u = d / len;
    let (t0, t1) = ((s.a - p.a).dot(&u), (s.b - p.a).dot(&u));
    let (lo, hi) = (t0.min(t1).max(0.0), t0.max(t1).min(len));
    ((hi - lo).max(0.0)) / (t1 - t0).abs().min(len).max(1e-9)
}

/// A thin line gives LSD two edges, antiparallel and a line width apart:
/// each such pair (within 4 px and 3 degrees, overlapping by 30 %) becomes
/// its midline over the overlap, so the line is measured at its center.
pub fn merge_thin_lines(segs: Vec<Segment>) -> Vec<Segment> {
    let mut used = vec![false; segs.len()];
    let dirs: Vec<Vec2> = segs.iter().map(unit).collect();
    let cos_3deg = 3f64.to_radians().cos();
    let mut out = Vec::with_capacity(segs.len());
    for i in 0..segs.len() {
        if used[i] {
            continue;
        }
        let a = segs[i];
        let Some(la) = a.line() else {
            out.push(a);
            continue;
        };
        let da = (a.b - a.a).normalize();
        let mut best: Option<(usize, f64)> = None;
        for (j, b) in segs.iter().enumerate().skip(i + 1) {
            // antiparallel within 3 degrees: cos below -cos(3 deg) (the angle
            // test without an acos per pair)
            if used[j] || dirs[j].dot(&da) > -cos_3deg {
                continue;
            }
            let d = la.distance(&b.a).abs().max(la.distance(&b.b).abs());
            if d <= 4.0 && overlap(b, &a) >= 0.3 && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((j, d));
            }
        }
        match best {
            Some((j, _)) => {
                used[j] = true;
                let b = segs[j];
                // b's end points in a's direction, then the overlap along a
                let (b0, b1) = (b.b, b.a);
                let t = |p: &Vec2| (p - a.a).dot(&da);
                let (lo, hi) = (t(&a.a).max(t(&b0)), t(&a.b).min(t(&b1)));
                let mid = |s: f64| {
                    let pa = a.a + da * s;
                    // b's point at the same abscissa along a's direction
                    let pb = b0 + (b1 - b0) * ((s - t(&b0)) / (t(&b1) - t(&b0)).max(1e-9));
                    (pa + pb) / 2.0
                };
                out.push(Segment::new(mid(lo), mid(hi)));
            }
            None => out.push(a),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_edges_of_a_thin_line_become_its_midline() {
        let a = Segment::new(Vec2::new(10.0, 20.9), Vec2::new(110.0, 20.9));
        let b = Segment::new(Vec2::new(100.0, 19.1), Vec2::new(0.0, 19.1));
        let lone = Segment::new(Vec2::new(10.0, 60.0), Vec2::new(60.0, 60.0));
        let m = merge_thin_lines(vec![a, b, lone]);
        assert_eq!(m.len(), 2);
        let mid = m[0];
        assert!(
            (mid.a - Vec2::new(10.0, 20.0)).norm() < 1e-9 && (mid.b - Vec2::new(100.0, 20.0)).norm() < 1e-9,
            "{mid:?}"
        );
        assert_eq!(m[1], lone);
        // parallel (same direction) edges are two edges, not a line
        let c = Segment::new(Vec2::new(0.0, 19.1), Vec2::new(100.0, 19.1));
        assert_eq!(merge_thin_lines(vec![a, c]).len(), 2);
    }
}
