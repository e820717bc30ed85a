//! Model-guided matching, the milestone verification of the thesis' Fig.
//! 1.1: every model point and line is projected through the predicted pose
//! with its 2x2 image covariance (the pose covariance and the landmark's own
//! carried through, plus the image noise), and candidates are gated by
//! Mahalanobis distance. Points go to the nearest corner in the gate unless
//! a second one is nearly as close; lines go to every segment whose
//! direction, end points' perpendicular distances and overlap along the
//! line fit (several fragments of one model line are allowed).

use super::tracks::{overlap, segment_angle_deg, SegmentTrack, Track};
use crate::geometry::{Intrinsics, Mat3, Mat6, Pose, Segment, Vec2, Vec3};
use crate::model::visibility::Visibility;
use crate::model::Model;
use nalgebra::Matrix2;

#[derive(Clone, Debug, PartialEq)]
pub struct MatchOptions {
    /// Point gate: chi-square, 2 dof. Default 9.21 (99 %).
    pub gate_chi2: f64,
    /// Line gate on each end point's perpendicular distance: chi-square, 1 dof. Default 6.63 (99 %).
    pub line_gate_chi2: f64,
    /// A point match is ambiguous when the nearest candidate's Mahalanobis
    /// distance is above this fraction of the second's. Default 0.7.
    pub ambiguity: f64,
    /// Least angle tolerance between a segment and a projected line, degrees
    /// (the projection's own angular uncertainty, 3 sigma, is added). Default 2.
    pub line_angle_deg: f64,
    /// Fraction of a segment that must lie over the projected model line. Default 0.5.
    pub min_overlap: f64,
    /// Segments shorter than this are not matched, pixels. Default 15.
    pub min_segment_px: f64,
    /// Candidates kept per landmark point: 1 (the default) is the nearest
    /// with the ambiguity test; more keeps the nearest few in the gate with
    /// no test, for a consensus estimator to choose among (the first,
    /// wide-gated pass).
    pub candidates: usize,
    /// The first, wide-gated pass: candidates kept per landmark point. Default 4.
    pub first_pass_candidates: usize,
    /// ... the consensus that chooses among them, and its subsets. Defaults
    /// `msac_mod`, subsets of 4, at most 5000 of them (many candidates are
    /// wrong by design, so subsets are small and many).
    pub first_pass_variant: crate::estimators::Variant,
    pub first_pass_subset_size: usize,
    pub first_pass_subsets: usize,
    /// With this many tracks carrying their landmark from the last frame,
    /// the first consensus uses those alone. Default 10.
    pub min_verified_tracks: usize,
    /// With this many distinct landmark points among the candidates, the
    /// first consensus uses the points alone (lines are the weaker
    /// hypotheses under wide gates). Default 12.
    pub min_point_landmarks: usize,
}

impl Default for MatchOptions {
    fn default() -> Self {
        MatchOptions {
            gate_chi2: 9.21,
            line_gate_chi2: 6.63,
            ambiguity: 0.7,
            line_angle_deg: 2.0,
            min_overlap: 0.5,
            min_segment_px: 15.0,
            candidates: 1,
            first_pass_candidates: 4,
            first_pass_variant: crate::estimators::Variant::MsacMod,
            first_pass_subset_size: 4,
            first_pass_subsets: 5000,
            min_verified_tracks: 10,
            min_point_landmarks: 12,
        }
    }
}

/// A projected landmark point with its image covariance.
#[derive(Clone, Debug)]
pub struct Projected {
    pub id: String,
    pub uv: Vec2,
    pub cov: Matrix2<f64>,
}

#[derive(Clone, Debug)]
pub struct PointMatch {
    pub landmark: String,
    /// Index into the tracks given.
    pub track: usize,
    pub uv: Vec2,
    /// Squared Mahalanobis distance.
    pub d2: f64,
}

#[derive(Clone, Debug)]
pub struct LineMatch {
    pub landmark: String,
    /// Index into the segments given.
    pub segment: usize,
    pub fragment: Segment,
}

#[derive(Clone, Debug, Default)]
pub struct Matches {
    pub points: Vec<PointMatch>,
    pub lines: Vec<LineMatch>,
    /// Landmark points in view with candidates but no unambiguous one.
    pub ambiguous: Vec<String>,
    /// Landmark points in view with no candidate in their gate.
    pub unmatched: Vec<Projected>,
    /// Every landmark point in view, projected.
    pub projected: Vec<Projected>,
    /// Landmark lines in view with no segment.
    pub unmatched_lines: Vec<String>,
}

impl Matches {
    pub fn rejected(&self) -> usize {
        self.ambiguous.len()
    }
}

/// Projects a world point with its 2x2 covariance: the pose covariance
/// (world rotation, center) through `J_pose`, the point's own through
/// `J_X`, and `sigma^2 I`. `None` behind the camera.
pub fn project_with_cov(
    k: &Intrinsics,
    pose: &Pose,
    pose_cov: &Mat6,
    x: &Vec3,
    x_cov: Option<&Mat3>,
    sigma: f64,
) -> Option<(Vec2, Matrix2<f64>)> {
    let (r, c) = (pose.matrix(), pose.center());
    if (r * (x - c)).z <= 0.0 {
        return None;
    }
    let p = crate::estimators::residuals::PointProjection::new(k, &r, &c, x)?;
    let mut cov = p.d_pose * pose_cov * p.d_pose.transpose();
    if let Some(lc) = x_cov {
        cov += p.d_world * lc * p.d_world.transpose();
    }
    let uv = p.uv;
    cov += Matrix2::identity() * (sigma * sigma);
    Some((uv, cov))
}

fn in_view(k: &Intrinsics, uv: &Vec2, margin: f64) -> bool {
    uv.x >= -margin && uv.y >= -margin && uv.x <= k.width - 1.0 + margin && uv.y <= k.height - 1.0 + margin
}

/// Where the model is matched from: the camera, a pose and its covariance,
/// the image noise, and (a model with faces) what the pose sees.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    pub k: &'a Intrinsics,
    pub pose: &'a Pose,
    pub pose_cov: &'a Mat6,
    pub sigma: f64,
    /// What the pose sees (`visibility::Sight::at`); `None`: all of the model.
    pub seen: Option<&'a Visibility>,
}

/// Matches the model to the frame's tracks and segments from a view: only
/// what it sees is projected and matched.
pub fn match_model(
    model: &Model,
    view: &View,
    tracks: &[Track],
    segments: &[SegmentTrack],
    o: &MatchOptions,
) -> Matches {
    let mut m = Matches::default();
    match_points(model, view, tracks, o, &mut m);
    match_lines(model, view, segments, o, &mut m);
    m
}

/// Whether the view hides item `i` of a landmark list of its visibility.
fn hidden(view: &View, v: fn(&Visibility) -> &Vec<bool>, i: usize) -> bool {
    view.seen.is_some_and(|s| !v(s).get(i).copied().unwrap_or(true))
}

/// The tracks inside one projected point's gate: the nearest, the second
/// nearest's distance, the one carrying the landmark from the last frame,
/// and all of them, by squared Mahalanobis distance.
#[derive(Default)]
struct Gated {
    best: Option<(usize, f64)>,
    second: f64,
    verified: Option<(usize, f64)>,
    all: Vec<(usize, f64)>,
}

fn gate_tracks(tracks: &[Track], id: &str, uv: &Vec2, cov: &nalgebra::Matrix2<f64>, gate_chi2: f64) -> Option<Gated> {
    let inv = cov.try_inverse()?;
    // the gate's bounding radius, to skip far tracks cheaply
    let reach2 = gate_chi2 * cov.symmetric_eigenvalues().max();
    let mut g = Gated { second: f64::INFINITY, ..Gated::default() };
    for (ti, t) in tracks.iter().enumerate() {
        let d = t.pos - uv;
        if d.norm_squared() > reach2 {
            continue;
        }
        let d2 = (d.transpose() * inv * d)[(0, 0)];
        if d2 > gate_chi2 {
            continue;
        }
        if t.landmark.as_deref() == Some(id) {
            g.verified = Some((ti, d2));
        }
        g.all.push((ti, d2));
        match g.best {
            Some((_, b)) if d2 >= b => g.second = g.second.min(d2),
            _ => {
                if let Some((_, b)) = g.best {
                    g.second = g.second.min(b);
                }
                g.best = Some((ti, d2));
            }
        }
    }
    Some(g)
}

/// Each seen model point to the tracks in its gate: with several
/// candidates (a first pass), up to `o.candidates` of them; else the
/// nearest unless a second is nearly as close, one landmark per track.
fn match_points(model: &Model, view: &View, tracks: &[Track], o: &MatchOptions, m: &mut Matches) {
    let (k, pose, pose_cov, sigma) = (view.k, view.pose, view.pose_cov, view.sigma);
    let mut claims: Vec<Option<(usize, f64)>> = vec![None; tracks.len()]; // track -> (landmark index in m.points, d2)
    for (pi, p) in model.points.iter().enumerate() {
        if hidden(view, |s| &s.points, pi) {
            continue;
        }
        let Some((uv, cov)) = project_with_cov(k, pose, pose_cov, &p.xyz, p.cov.as_ref(), sigma) else { continue };
        if !in_view(k, &uv, 0.0) {
            continue;
        }
        let Some(Gated { best, second, verified, mut all }) = gate_tracks(tracks, &p.id, &uv, &cov, o.gate_chi2) else {
            continue;
        };
        let proj = Projected { id: p.id.clone(), uv, cov };
        m.projected.push(proj.clone());
        let point_match = |ti: usize, d2: f64| PointMatch { landmark: p.id.clone(), track: ti, uv: tracks[ti].pos, d2 };
        if o.candidates > 1 {
            // a track that carries this landmark from the last frame, in the
            // gate, is the one candidate
            if let Some(v) = verified {
                all = vec![v];
            }
            all.sort_by(|a, b| a.1.total_cmp(&b.1));
            if all.is_empty() {
                m.unmatched.push(proj);
            }
            for &(ti, d2) in all.iter().take(o.candidates) {
                m.points.push(point_match(ti, d2));
            }
            continue;
        }
        // the nearest, unless a second candidate is nearly as close (also
        // for a track carrying this landmark: crowded features swap)
        let Some((ti, d2)) = best else {
            m.unmatched.push(proj);
            continue;
        };
        if d2.sqrt() > o.ambiguity * second.sqrt() {
            m.ambiguous.push(p.id.clone());
            continue;
        }
        // one landmark per track: the closer claim wins
        match claims[ti] {
            Some((_, od2)) if od2 <= d2 => m.ambiguous.push(p.id.clone()),
            Some((other, _)) => {
                let loser = m.points[other].landmark.clone();
                m.ambiguous.push(loser);
                m.points[other] = point_match(ti, d2);
                claims[ti] = Some((other, d2));
            }
            None => {
                claims[ti] = Some((m.points.len(), d2));
                m.points.push(point_match(ti, d2));
            }
        }
    }
}

/// Each segment to the seen model line that fits it best (by its ends'
/// distances in the projected line's noise, within the angle and overlap
/// gates; a segment continuing one matched to the line last frame wins),
/// then each line's accepted segments ([`accept_segments`]).
fn match_lines(model: &Model, view: &View, segments: &[SegmentTrack], o: &MatchOptions, m: &mut Matches) {
    let (k, pose, pose_cov, sigma) = (view.k, view.pose, view.pose_cov, view.sigma);
    let mut seg_best: Vec<Option<(usize, f64)>> = vec![None; segments.len()];
    let mut line_ids = Vec::new();
    for (li, l) in model.lines.iter().enumerate() {
        if hidden(view, |s| &s.lines, li) {
            continue;
        }
        let (Some((a, ca)), Some((b, cb))) = (
            project_with_cov(k, pose, pose_cov, &l.a, l.cov.as_ref(), sigma),
            project_with_cov(k, pose, pose_cov, &l.b, l.cov.as_ref(), sigma),
        ) else {
            continue;
        };
        let proj = Segment::new(a, b);
        let Some(line) = proj.line() else { continue };
        // the visible part must reach into the image
        if !(in_view(k, &a, 0.0) || in_view(k, &b, 0.0) || crosses_view(k, &proj)) {
            continue;
        }
        line_ids.push(li);
        let n = Vec2::new(line.l.x, line.l.y);
        let (sa, sb) = ((n.transpose() * ca * n)[(0, 0)], (n.transpose() * cb * n)[(0, 0)]);
        let len = proj.length().max(1e-9);
        let ang_sigma = ((sa + sb).sqrt() / len).to_degrees();
        let ang_tol = o.line_angle_deg.max(3.0 * ang_sigma);
        for (si, s) in segments.iter().enumerate() {
            let seg = &s.segment;
            if seg.length() < o.min_segment_px || segment_angle_deg(seg, &proj) > ang_tol {
                continue;
            }
            if overlap(seg, &proj) < o.min_overlap {
                continue;
            }
            let mut score = 0.0;
            let mut ok = true;
            for q in [seg.a, seg.b] {
                // the perpendicular variance where q falls along the projected line
                let t = (q - a).dot(&(b - a)) / (len * len);
                let var = (1.0 - t).powi(2) * sa + t * t * sb;
                let d2 = line.distance(&q).powi(2) / var.max(1e-12);
                if d2 > o.line_gate_chi2 {
                    ok = false;
                    break;
                }
                score += d2;
            }
            // a segment continuing one matched to this line last frame wins
            if s.landmark.as_deref() == Some(l.id.as_str()) {
                score = -1.0;
            }
            if ok && seg_best[si].is_none_or(|(_, sc)| score < sc) {
                seg_best[si] = Some((li, score));
            }
        }
    }
    accept_segments(model, segments, &seg_best, o, m);
    for li in line_ids {
        let id = &model.lines[li].id;
        if !m.lines.iter().any(|x| &x.landmark == id) {
            m.unmatched_lines.push(id.clone());
        }
    }
}

/// Per model line: the best segment, and fragments collinear with it that
/// do not overlap it, or the other edge of a thin line (opposite direction,
/// within 3 px); wide-gated, every gated segment.
fn accept_segments(
    model: &Model,
    segments: &[SegmentTrack],
    seg_best: &[Option<(usize, f64)>],
    o: &MatchOptions,
    m: &mut Matches,
) {
    let mut by_line: Vec<Vec<(usize, f64)>> = vec![Vec::new(); model.lines.len()];
    for (si, b) in seg_best.iter().enumerate() {
        if let Some((li, score)) = b {
            by_line[*li].push((si, *score));
        }
    }
    for (li, mut cands) in by_line.into_iter().enumerate() {
        cands.sort_by(|a, b| a.1.total_cmp(&b.1));
        let mut accepted: Vec<usize> = Vec::new();
        for (si, _) in cands {
            let s = &segments[si].segment;
            let ok = o.candidates > 1
                || accepted.iter().all(|&ai| {
                    let a = &segments[ai].segment;
                    let Some(line) = a.line() else { return false };
                    let near = line.distance(&s.a).abs().max(line.distance(&s.b).abs());
                    let opposite = (a.b - a.a).dot(&(s.b - s.a)) < 0.0;
                    if overlap(s, a) <= 0.2 {
                        near <= 2.0 && segment_angle_deg(s, a) <= 2.0
                    } else {
                        opposite && near <= 3.0
                    }
                });
            if ok {
                accepted.push(si);
                m.lines.push(LineMatch {
                    landmark: model.lines[li].id.clone(),
                    segment: si,
                    fragment: segments[si].segment,
                });
            }
        }
    }
}

/// Whether a segment crosses the image (both ends may lie outside).
fn crosses_view(k: &Intrinsics, s: &Segment) -> bool {
    (0..=20).any(|i| {
        let t = i as f64 / 20.0;
        in_view(k, &(s.a + (s.b - s.a) * t), 0.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ModelPoint, Status};

    fn track(id: &str, x: f64, y: f64) -> Track {
        Track { id: id.into(), pos: Vec2::new(x, y), path: vec![], age: 1, landmark: None }
    }

    fn view<'a>(k: &'a Intrinsics, pose: &'a Pose, pose_cov: &'a Mat6, sigma: f64) -> View<'a> {
        View { k, pose, pose_cov, sigma, seen: None }
    }

    /// The nearest corner in the gate is taken; a second one nearly as close
    /// makes the match ambiguous; nothing in the gate leaves it unmatched.
    #[test]
    fn gates_nearest_and_ambiguity() {
        let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
        let pose = Pose::look_at(&Vec3::new(0.0, -10.0, 0.0), &Vec3::zeros(), &Vec3::z());
        let mk = |id: &str, x: f64, z: f64| ModelPoint {
            id: id.into(),
            xyz: Vec3::new(x, 0.0, z),
            cov: None,
            status: Status::Model,
            n_views: 0,
            angle_deg: None,
        };
        let model = Model {
            points: vec![mk("a", 0.0, 0.0), mk("b", 2.0, 0.0), mk("c", -2.0, 1.0)],
            lines: vec![],
            ..Model::default()
        };
        let proj = |id: usize| k.project(&pose.transform(&model.points[id].xyz)).unwrap();
        let (pa, pb) = (proj(0), proj(1));
        // a: one corner 2 px off; b: two corners 2 and 2.2 px off; c: none near
        let tracks = vec![
            track("t0", pa.x + 2.0, pa.y),
            track("t1", pb.x, pb.y + 2.0),
            track("t2", pb.x - 2.2, pb.y),
            track("t3", 10.0, 10.0),
        ];
        let m = match_model(&model, &view(&k, &pose, &Mat6::zeros(), 1.5), &tracks, &[], &MatchOptions::default());
        assert_eq!(m.points.len(), 1);
        assert_eq!((m.points[0].landmark.as_str(), m.points[0].track), ("a", 0));
        assert_eq!(m.ambiguous, vec!["b".to_string()]);
        assert_eq!(m.unmatched.len(), 1);
        assert_eq!(m.unmatched[0].id, "c");
        // the pose's uncertainty widens the gate: 0.5 degree of rotation sigma
        // puts t0 well inside, as 2 px would be outside a 1.5 px / no-pose gate at 3 sigma * 0.5
        let tight = match_model(&model, &view(&k, &pose, &Mat6::zeros(), 0.5), &tracks, &[], &MatchOptions::default());
        assert!(tight.points.is_empty());
        let mut cov = Mat6::zeros();
        for i in 0..3 {
            cov[(i, i)] = 0.5f64.to_radians().powi(2);
        }
        let wide = match_model(&model, &view(&k, &pose, &cov, 0.5), &tracks, &[], &MatchOptions::default());
        assert!(wide.points.iter().any(|p| p.landmark == "a"));
    }
}
