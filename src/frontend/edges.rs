//! Moving edges along the model (ViSP's `vpMe`, Harris' RAPID): each model
//! line the pose sees is projected, sampled every `step` pixels, and each
//! sample searches up to `range` pixels along the line's normal for the
//! intensity edge parallel to it, with an oriented mask; the site found is
//! a point on the model line's image, measured directly (the thesis' E_3
//! distance, one row a site).
//!
//! ViSP convolves the image with one of 180 precomputed integer masks at
//! integer pixels and keeps the strongest site; here the 5 x 5 mask is laid
//! along the projected line itself (bilinear samples, no quantized
//! orientation) and the strongest response is refined to a fraction of a
//! pixel by a parabola through it and its two neighbours along the normal.
//! As in ViSP, a site's contrast must continue its line's contrast of the
//! last frame (the likelihood test with `mu1`, `mu2`: between `1 - mu1` and
//! `1 + mu2` times it, same sign) and exceed `threshold` grey levels; of
//! the candidates left, ViSP keeps the strongest, and here the strongest
//! weighted by a Gaussian of its offset (sigma half the range), so that a
//! stronger edge a few pixels off (a texture edge, a neighbouring line)
//! does not take the site from the one the prediction is on. On a model
//! whose lines are drawn ([`crate::model::Model::drawn_edges`]) a thin
//! stroke's two flanks give one site at its center; an object's edges are
//! steps, ViSP's only kind.

use super::image::Gray;
use crate::estimators::{
    estimate, LineCorrespondence, PointCorrespondence, PoseError, PoseEstimate, PoseProblem, Prior, RobustOptions,
    SolveOptions, Variant,
};
use crate::geometry::{Intrinsics, Pose, Segment, Vec2};
use crate::model::visibility::{Sight, Visibility};
use crate::model::Model;

/// The moving-edge settings; defaults are `teabox.xml`'s `<ecm>`.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeOptions {
    /// Mask size (pixels, odd): its half is the reach across the edge. Default 5.
    pub mask_size: usize,
    /// Search range along the normal, pixels each way. Default 8.
    pub range: usize,
    /// Least contrast of a site, grey levels (ViSP's normalized threshold). Default 20.
    pub threshold: f64,
    /// The contrast continuity test: a site's contrast within `1 - mu1` and
    /// `1 + mu2` of its line's last one. Defaults 0.5 and 0.5.
    pub mu1: f64,
    pub mu2: f64,
    /// Distance between samples along a projected line, pixels. Default 4.
    pub step: f64,
    /// A kept site's accuracy across its line, pixels: the noise its
    /// observations carry (the larger of it and the sequence's
    /// `pixel_sigma`). Default 2, as the features front end's: a real
    /// object's edges are rounded, doubled and bowed, a rendered one's sites
    /// lie well under a pixel from its lines (docs/methods.md).
    pub sigma_px: f64,
    /// A clean site's accuracy, pixels: the searches' robust fits take it
    /// as their noise, so that Tukey's weight drops a site beyond 4 robust
    /// scales of the fit and never nearer than 4 x 1.234 = 4.9 px
    /// ([`crate::estimators::robust::INLIER_SCALE`]). Sites on another edge
    /// (a texture edge, the lid's second edge) are dropped there, before
    /// the frame's observations are made. Default 1.
    pub fit_sigma_px: f64,
    /// Searches a frame, each from the last one's pose. Default 2.
    pub passes: usize,
    /// The search range of the searches after the first, pixels each way
    /// (their preference for the nearer edge narrows with it: a Gaussian of
    /// half the range): they start from a fitted pose, near the lines, where
    /// a second edge 2-3 px off (a sign's outline, a lid's second edge)
    /// would otherwise take sites from their own. Default 5 (of 3, 4, 5
    /// and 8 on the rendered scenes and the teabox, never the worst).
    pub refine_range: usize,
    /// A frame needs this share of its samples (along the visible model
    /// lines, at the last search) to have found a site its fit kept, or it
    /// does not match the model. At a wrong pose most samples find nothing,
    /// or find an edge the fit rejects; at right poses most find their own
    /// (docs/methods.md has the measured shares). Default 0.5.
    pub min_coverage: f64,
    /// ... and at least this share of the coverage its track had (the
    /// median over the last five `ok` frames): a drop means the searches
    /// found other edges. In a real photograph's texture a wrong pose near
    /// the last one can still keep half its samples, while right poses stay
    /// near their track's share (docs/methods.md). Default 2/3. The reference is kept
    /// through failed frames, so a track once lost stays lost until a
    /// frame's prior (`priors.csv`) starts it again.
    pub coverage_drop: f64,
    /// The robust solve of the sites. Default `tuk_wts`, ViSP's Tukey
    /// weights (`vpMbEdgeTracker`'s IRLS).
    pub variant: Variant,
}

impl Default for EdgeOptions {
    fn default() -> Self {
        EdgeOptions {
            mask_size: 5,
            range: 8,
            threshold: 20.0,
            mu1: 0.5,
            mu2: 0.5,
            step: 4.0,
            sigma_px: 2.0,
            fit_sigma_px: 1.0,
            passes: 2,
            refine_range: 5,
            min_coverage: 0.5,
            coverage_drop: 2.0 / 3.0,
            variant: Variant::TukWts,
        }
    }
}

/// One site found: where, its contrast (signed: the side of the normal
/// that is brighter), and the sample it searched from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Site {
    pub uv: Vec2,
    pub contrast: f64,
    pub from: Vec2,
}

/// The sites of one model line, with the projected line they searched from.
#[derive(Clone, Debug, PartialEq)]
pub struct LineSites {
    pub line: usize,
    pub projected: Segment,
    pub sites: Vec<Site>,
    /// Samples that found no site (no edge, too weak, or contrast broken).
    pub missed: usize,
}

impl LineSites {
    /// The line's contrast: the median of its sites' (0 without sites).
    pub fn contrast(&self) -> f64 {
        let mut c: Vec<f64> = self.sites.iter().map(|s| s.contrast).collect();
        if c.is_empty() {
            return 0.0;
        }
        c.sort_by(f64::total_cmp);
        c[c.len() / 2]
    }
}

/// The oriented mask's responses at `from + j n` for j in -reach..=reach:
/// at each, the mean of the mask's samples on the normal's side less the
/// mean on the other (grey levels; a step edge of contrast C across the
/// line gives C). The positions are a pixel apart along the normal, so the
/// mask's rows are shared: each row across the normal is sampled once, as
/// its sum along the line (`2 half + 1` samples), and a response is
/// differences of those sums, a third of the samples of masking each
/// position on its own.
fn responses(img: &Gray, from: &Vec2, t: &Vec2, n: &Vec2, half: i32, reach: i32, out: &mut Vec<f64>) {
    let (tx, ty, nx, ny) = (t.x as f32, t.y as f32, n.x as f32, n.y as f32);
    let rows: Vec<f32> = (-reach - half..=reach + half)
        .map(|m| {
            let (x, y) = (from.x as f32 + m as f32 * nx, from.y as f32 + m as f32 * ny);
            (-half..=half).map(|a| img.sample(x + a as f32 * tx, y + a as f32 * ty)).sum()
        })
        .collect();
    let norm = f64::from((2 * half + 1) * half);
    out.clear();
    for j in 0..=2 * reach as usize {
        let c = j + half as usize;
        let s: f32 = (1..=half as usize).map(|b| rows[c + b] - rows[c - b]).sum();
        out.push(f64::from(s) / norm);
    }
}

/// A segment found again near where it is predicted (`predicted`), without
/// detection (the features front end's tracking mode): sampled every 4 px
/// (closer on a short one, six samples at least), each sample's step edges
/// searched for within `reach` px along the normal (local peaks of 8 grey
/// levels or more; a thin line's two flanks give its center, as LSD's
/// segments of a thin line are merged into its midline). The contrast is
/// the sign most samples' strongest peak has, and each sample keeps its
/// peak of that sign nearest the prediction (the strongest may be a
/// neighbouring parallel edge). The line through them is Siegel's repeated
/// median (half of them may be on another edge, as where two edges meet),
/// the edges within 1 px of it are refitted (total least squares), and the
/// segment runs between the extreme ones' feet, then on past each end
/// while the edge does (two missed samples end it): a followed segment
/// grows with the view, as a detected one would. `None` when under half
/// the samples, or under 4, are kept, or the kept stray over 0.5 px from
/// their line (rms): the segment is lost.
pub fn refind_segment(img: &Gray, predicted: &Segment, reach: f64) -> Option<Segment> {
    const MIN_STEP: f64 = 8.0;
    let (half, reach) = (2, reach.ceil().max(1.0) as i32);
    let len = predicted.length();
    if len < 8.0 {
        return None;
    }
    let t = (predicted.b - predicted.a) / len;
    let n = Vec2::new(-t.y, t.x);
    let border = f64::from(reach + half + 1);
    let inside =
        |q: &Vec2| q.x >= border && q.y >= border && q.x < img.w as f64 - border && q.y < img.h as f64 - border;
    // every 4 px, closer on a short segment (six samples at least)
    let step = (len / 6.0).clamp(1.5, 4.0);
    let samples = (len / step).floor() as usize;
    let mut r = Vec::new();
    // each sample's peaks: (offset along the normal, sign), strongest first
    let mut found: Vec<(Vec2, Vec<(f64, f64)>)> = Vec::new();
    for i in 0..samples {
        let from = predicted.a + t * (step * (i as f64 + 0.5) + (len - step * samples as f64) / 2.0);
        if !inside(&from) {
            continue;
        }
        responses(img, &from, &t, &n, half, reach, &mut r);
        let mut peaks: Vec<(f64, f64, f64)> = (1..r.len() - 1)
            .filter(|&k| r[k].abs() >= MIN_STEP && r[k].abs() >= r[k - 1].abs() && r[k].abs() >= r[k + 1].abs())
            .map(|k| {
                let (at, first) = match ridge(&r, k, 4) {
                    Some((first, x)) => (f64::from(k as i32 - reach) + x, first),
                    None => (f64::from(k as i32 - reach) + peak_offset(&r, k), r[k]),
                };
                (at, first.signum(), r[k].abs())
            })
            .collect();
        peaks.sort_by(|a, b| b.2.total_cmp(&a.2));
        if !peaks.is_empty() {
            found.push((from, peaks.into_iter().map(|p| (p.0, p.1)).collect()));
        }
    }
    let positive = found.iter().filter(|f| f.1[0].1 > 0.0).count();
    let sign = if 2 * positive >= found.len() { 1.0 } else { -1.0 };
    let pts: Vec<Vec2> = found
        .iter()
        .filter_map(|(from, peaks)| {
            let near = peaks.iter().filter(|p| p.1 == sign).min_by(|a, b| a.0.abs().total_cmp(&b.0.abs()))?;
            Some(from + n * near.0)
        })
        .collect();
    let enough = |kept: usize| kept >= 4 && 2 * kept >= samples;
    if !enough(pts.len()) {
        return None;
    }
    let pts = within_repeated_median(pts, &predicted.a, &t, &n, 1.0);
    if !enough(pts.len()) {
        return None;
    }
    let (c, dir, rms) = principal_line(&pts);
    if rms > 0.5 {
        return None;
    }
    // the predicted direction kept (LSD's segments are oriented by their contrast)
    let dir = if dir.dot(&t) < 0.0 { -dir } else { dir };
    let nrm = Vec2::new(-dir.y, dir.x);
    // the contrast as seen along `nrm` (the normal of the refitted line)
    let along = sign * nrm.dot(&n).signum();
    let goes_on = |at: f64, r: &mut Vec<f64>| {
        let from = c + dir * at;
        inside(&from) && {
            responses(img, &from, &dir, &nrm, half, 2, r);
            // within a pixel of the line, the same contrast
            (1..=3).any(|m| along * r[m] >= MIN_STEP)
        }
    };
    let (mut lo, mut hi) = extent(&pts, &c, &dir);
    for (end, way) in [(&mut hi, 1.0), (&mut lo, -1.0)] {
        let (mut at, mut misses) = (*end, 0);
        while misses < 2 && (at - *end).abs() < len {
            at += way * step;
            if goes_on(at, &mut r) {
                (*end, misses) = (at, 0);
            } else {
                misses += 1;
            }
        }
    }
    Some(Segment::new(c + dir * lo, c + dir * hi))
}

/// The points within `tol` px of the line through them by Siegel's
/// repeated median (robust to half of them off it), in a frame at `origin`
/// with unit axes `t` and `n`: each point's offset `o` along `n` against
/// its position `s` along `t`, the line `o = alpha + beta s` with `beta` the
/// median over points of the median slope to the others, `alpha` the
/// median intercept.
fn within_repeated_median(pts: Vec<Vec2>, origin: &Vec2, t: &Vec2, n: &Vec2, tol: f64) -> Vec<Vec2> {
    let so: Vec<(f64, f64)> = pts.iter().map(|p| ((p - origin).dot(t), (p - origin).dot(n))).collect();
    let mut inner = Vec::with_capacity(so.len());
    let mut slopes: Vec<f64> = so
        .iter()
        .map(|(si, oi)| {
            inner.clear();
            inner.extend(so.iter().filter(|(sj, _)| sj != si).map(|(sj, oj)| (oj - oi) / (sj - si)));
            median_of(&mut inner)
        })
        .collect();
    let beta = median_of(&mut slopes);
    let mut at: Vec<f64> = so.iter().map(|(s, o)| o - beta * s).collect();
    let alpha = median_of(&mut at);
    let scale = (1.0 + beta * beta).sqrt();
    pts.into_iter().zip(&so).filter(|(_, (s, o))| (o - alpha - beta * s).abs() / scale <= tol).map(|(p, _)| p).collect()
}

/// The median (the upper one of an even count) of `v`, reordered; `v` is not empty.
fn median_of(v: &mut [f64]) -> f64 {
    let k = v.len() / 2;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

/// The least and greatest of the points' positions along `dir` from `c`.
fn extent(pts: &[Vec2], c: &Vec2, dir: &Vec2) -> (f64, f64) {
    pts.iter().map(|p| (p - c).dot(dir)).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)))
}

/// The total least squares line through `pts`: its centroid, its unit
/// direction (the scatter's principal axis) and the points' rms distance from it.
fn principal_line(pts: &[Vec2]) -> (Vec2, Vec2, f64) {
    let c = pts.iter().sum::<Vec2>() / pts.len() as f64;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let d = p - c;
        (sxx, sxy, syy) = (sxx + d.x * d.x, sxy + d.x * d.y, syy + d.y * d.y);
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let dir = Vec2::new(theta.cos(), theta.sin());
    let nrm = Vec2::new(-dir.y, dir.x);
    let rms = (pts.iter().map(|p| (p - c).dot(&nrm).powi(2)).sum::<f64>() / pts.len() as f64).sqrt();
    (c, dir, rms)
}

/// A parabola's vertex through the response at `i` and its neighbours,
/// as an offset from `i` (within half a pixel).
fn peak_offset(r: &[f64], i: usize) -> f64 {
    let (a, b, c) = (r[i - 1].abs(), r[i].abs(), r[i + 1].abs());
    let denom = a - 2.0 * b + c;
    if a.is_finite() && c.is_finite() && denom < 0.0 {
        (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// A thin line (a dark or bright stroke, as drawn edges and wires are)
/// gives the step mask two opposite peaks a few pixels apart, its flanks:
/// when the peak at `i` has an opposite local peak within `reach + 1`
/// pixels at least half as strong, the stroke's center is where the
/// response crosses zero between them. Returns the first flank's response
/// (along the normal) and the crossing's offset from `i`.
fn ridge(r: &[f64], i: usize, reach: usize) -> Option<(f64, f64)> {
    let lo = i.saturating_sub(reach + 1).max(1);
    let hi = (i + reach + 1).min(r.len() - 2);
    let opposite = (lo..=hi)
        .filter(|&m| m != i && r[m] * r[i] < 0.0 && r[m].abs() >= 0.5 * r[i].abs())
        .filter(|&m| r[m].abs() >= r[m - 1].abs() && r[m].abs() >= r[m + 1].abs())
        .min_by_key(|&m| m.abs_diff(i))?;
    let (a, b) = (i.min(opposite), i.max(opposite));
    let cross = (a..b).find(|&m| r[m] * r[m + 1] <= 0.0)?;
    let x = cross as f64 + r[cross] / (r[cross] - r[cross + 1]);
    Some((r[a], x - i as f64))
}

/// The sites along every model line `pose` sees (`seen`, or all without
/// faces), each line's contrast continued from `last` (the previous
/// frame's sites, by line index) when given, else from the contrast the
/// line learned ([`crate::model::Model::contrast`]) when it has one. `exclusive` (for a pose near
/// the truth: the searches after the first) gives an edge to the nearest
/// of the roughly parallel lines, not to every line whose range it is in.
pub fn track(
    input: &EdgeInput,
    pose: &Pose,
    seen: Option<&Visibility>,
    last: &[LineSites],
    o: &EdgeOptions,
    exclusive: bool,
) -> Vec<LineSites> {
    let (img, model, k) = (input.img, input.model, &input.k);
    let half = (o.mask_size / 2).max(1) as i32;
    let border = f64::from(half) + 1.0;
    let (w, h) = (img.w as f64, img.h as f64);
    let mut out = Vec::new();
    let visible: Vec<(usize, Segment)> = model
        .lines
        .iter()
        .enumerate()
        .filter(|(li, _)| seen.is_none_or(|s| s.lines.get(*li).copied().unwrap_or(true)))
        .filter_map(|(li, l)| Some((li, k.visible_segment(pose, &l.a, &l.b, 2.0 * o.step)?)))
        .collect();
    for &(li, projected) in &visible {
        let len = projected.length();
        let t = (projected.b - projected.a) / len;
        let n = Vec2::new(-t.y, t.x);
        // with `exclusive`, the other visible lines within 20 degrees of this one
        let neighbours: Vec<Segment> = visible
            .iter()
            .filter(|(lj, s)| {
                exclusive && *lj != li && ((s.b - s.a).dot(&t) / s.length().max(1e-12)).abs() > 20f64.to_radians().cos()
            })
            .map(|(_, s)| *s)
            .collect();
        // the previous frame's contrast, else the one the line learned
        let prev = last.iter().find(|s| s.line == li).map(LineSites::contrast).filter(|c| *c != 0.0);
        let prev = prev.or_else(|| model.contrast.get(&model.lines[li].id).copied());
        let mut ls = LineSites { line: li, projected, sites: Vec::new(), missed: 0 };
        let samples = (len / o.step).floor() as usize;
        let mut r = Vec::new();
        for i in 0..samples {
            let from = projected.a + t * (o.step * (i as f64 + 0.5) + (len - o.step * samples as f64) / 2.0);
            let range = o.range as i32;
            responses(img, &from, &t, &n, half, range + 1, &mut r);
            for (j, v) in (-range - 1..=range + 1).zip(r.iter_mut()) {
                let q = from + n * f64::from(j);
                if q.x < border || q.y < border || q.x > w - 1.0 - border || q.y > h - 1.0 - border {
                    *v = f64::NAN;
                }
            }
            let accept = |c: f64| {
                c.is_finite()
                    && c.abs() >= o.threshold
                    && prev.is_none_or(|p| {
                        c * p > 0.0 && c.abs() >= (1.0 - o.mu1) * p.abs() && c.abs() <= (1.0 + o.mu2) * p.abs()
                    })
            };
            // the strongest accepted response in range (index 0 and the last are its neighbours only)
            // (scored with a Gaussian of the offset, sigma half the range: of
            // two edges in range the one nearer the prediction wins unless
            // the farther is much the stronger)
            let score = |i: usize| {
                r[i].abs() * (-0.5 * ((i as f64 - f64::from(range) - 1.0) / (0.5 * f64::from(range))).powi(2)).exp()
            };
            // with `exclusive`, an edge nearer another visible model line
            // roughly parallel to this one is that line's (a door's top and
            // the sign above it, a few pixels apart)
            let own = |i: usize| {
                let j = i as f64 - f64::from(range) - 1.0;
                let q = from + n * j;
                neighbours.iter().all(|s| segment_distance(s, &q) >= j.abs())
            };
            let best =
                (1..r.len() - 1).filter(|&i| accept(r[i]) && own(i)).max_by(|&a, &b| score(a).total_cmp(&score(b)));
            let Some(bi) = best else {
                ls.missed += 1;
                continue;
            };
            let j = (bi as i32 - range - 1) as f64;
            // a drawn line (a rendered line drawing) is a stroke: its
            // center; an object's edge is a step, and a stroke beside it (a
            // border printed inside a box's face) is not its center
            let stroke = if model.drawn_edges { ridge(&r, bi, half as usize) } else { None };
            let (at, contrast) = match stroke {
                // a thin line: the zero crossing between its two flanks,
                // its contrast the first flank's along the normal
                Some((first, x)) => (j + x, first),
                None => (j + peak_offset(&r, bi), r[bi]),
            };
            ls.sites.push(Site { uv: from + n * at, contrast, from });
        }
        out.push(ls);
    }
    out
}

/// The distance from `q` to the segment `s` (to its nearer end beyond its ends).
pub(crate) fn segment_distance(s: &Segment, q: &Vec2) -> f64 {
    let d = s.b - s.a;
    let t = ((q - s.a).dot(&d) / d.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (s.a + d * t - q).norm()
}

/// A line's sites as measured segments for the pose problem: neighbouring
/// sites paired, so that every site is one end point of one segment (one
/// E_3 row) and a site caught by another edge spoils only its pair's
/// weight (pairing across the line would spread such sites over all of
/// its segments). E_1's and E_2's noise of a short segment's direction is
/// carried by their whitening.
pub fn segments(ls: &LineSites) -> Vec<Segment> {
    ls.sites.chunks_exact(2).map(|p| Segment::new(p[0].uv, p[1].uv)).collect()
}

/// What a frame's edges are searched with: its image (in the pinhole
/// image's pixels), the model, the camera, and the solve's settings.
pub struct EdgeInput<'a> {
    pub img: &'a Gray,
    pub model: &'a Model,
    pub k: Intrinsics,
    /// The kept sites' noise, pixels (the searches' fits take [`EdgeOptions::fit_sigma_px`]).
    pub sigma: f64,
    /// Points that join the searches' fits (KLT points on faces, the
    /// hybrid mode's): they pull a fit to the frame's pose where edges lock
    /// onto others. The frame's estimate is of its lines alone, unless
    /// `points_measured`.
    pub points: &'a [PointCorrespondence],
    /// The points are the model's own (corners followed on a model point's
    /// projection, a model without faces): measurements the frame's
    /// estimate keeps with its lines, those the last fit weighted. Points
    /// cast on faces at the last pose are not (their positions come from
    /// that pose: kept, the pose would be measured twice).
    pub points_measured: bool,
    pub solve: &'a SolveOptions,
    pub robust: &'a RobustOptions,
}

/// One frame's moving edges solved: the last search's sites, each pair's
/// weight in that search's robust fit (a segment of two neighbouring sites
/// each, in [`segments`]' order), the pose problem of the lines the fit
/// kept (one segment each through its kept sites, `line_fits`), and that
/// problem's solve.
#[derive(Clone, Debug)]
pub struct EdgeSolve {
    pub sites: Vec<LineSites>,
    pub fit_weights: Vec<f64>,
    /// The input points' weights in the last fit.
    pub point_weights: Vec<f64>,
    pub problem: PoseProblem,
    pub estimate: Result<PoseEstimate, PoseError>,
    /// The searches made.
    pub passes: usize,
}

impl EdgeSolve {
    /// The sites in the pairs the fit kept, and the samples searched (at the last search).
    pub fn kept_sites(&self) -> (usize, usize) {
        let samples = self.sites.iter().map(|l| l.sites.len() + l.missed).sum();
        (2 * self.fit_weights.iter().filter(|w| **w > 0.0).count(), samples)
    }

    /// Each site with its pair's weight in the last search's fit (0 for a
    /// site left unpaired, and for all of them when the fit failed) and its
    /// line's unit normal (the search's direction): (line index, site,
    /// weight, normal).
    pub fn weighted_sites(&self) -> Vec<(usize, Site, f64, Vec2)> {
        let mut out = Vec::new();
        let mut seg = 0;
        for ls in &self.sites {
            let t = (ls.projected.b - ls.projected.a) / ls.projected.length();
            let n = Vec2::new(-t.y, t.x);
            for (i, s) in ls.sites.iter().enumerate() {
                let paired = i < ls.sites.len() / 2 * 2;
                let w = if paired { self.fit_weights.get(seg + i / 2).copied().unwrap_or(0.0) } else { 0.0 };
                out.push((ls.line, *s, w, n));
            }
            seg += ls.sites.len() / 2;
        }
        out
    }
}

/// The sites as a pose problem: each of [`segments`] of a line a
/// measurement of that model line (the thesis' E_3 rows, two a segment).
pub fn edge_problem(model: &Model, k: &Intrinsics, sites: &[LineSites], sigma: f64) -> PoseProblem {
    let mut problem = PoseProblem::new(*k);
    problem.exact_line_ends = model.exact_line_ends;
    for ls in sites {
        let ml = &model.lines[ls.line];
        for segment in segments(ls) {
            problem.lines.push(LineCorrespondence {
                id: ml.id.clone(),
                a: ml.a,
                b: ml.b,
                segment,
                sigma,
                model_cov: ml.cov,
                end_sigma: None,
            });
        }
    }
    problem
}

/// A frame's moving edges: searched from `start`, fitted robustly with
/// `prior` (the motion model's prediction and its covariance, so that a
/// jump beyond the search range, whose sites lock onto other edges, is
/// contradicted rather than fitted), searched again from the fitted pose
/// and fitted again, `passes` times in all, each fit at the clean sites'
/// noise ([`EdgeOptions::fit_sigma_px`]). The lines the last fit kept are
/// then solved, a segment each at a site's noise (`input.sigma`), from its
/// pose: that is the frame's estimate, and its verdict. `last` carries each line's
/// contrast from the previous frame; `sight` what the faces let it see. A
/// failed fit ends the searches and is the frame's estimate.
pub fn search_and_solve(
    input: &EdgeInput,
    start: &Pose,
    prior: Option<&Prior>,
    sight: &mut Sight,
    last: &[LineSites],
    o: &EdgeOptions,
) -> EdgeSolve {
    let mut pose = *start;
    // the points alone first, when there are enough to fit: they follow
    // motions beyond the search range, where the first search's sites lock
    // onto other edges
    let mut own_prior = None;
    if input.points.len() >= 6 {
        let mut alone = PoseProblem::new(input.k);
        alone.points = input.points.to_vec();
        if let Ok(e) = estimate(&alone, o.variant, &pose, prior, input.solve, input.robust) {
            pose = e.pose;
            if prior.is_some() && !e.verdict.is_ok() {
                own_prior = points_prior(&alone, o, &pose, input);
            }
        }
    }
    // the points, where they contradict the prediction and are sure of
    // their own pose, stand in for it (ViSP's KLT has no motion model at all)
    let prior = match &own_prior {
        Some(p) => {
            pose = p.mean;
            Some(p)
        }
        None => prior,
    };
    let mut sites = Vec::new();
    let mut fit = Err(PoseError::TooFewCorrespondences { n: 0 });
    let mut problem = PoseProblem::new(input.k);
    let mut passes = 0;
    let refine = EdgeOptions { range: o.refine_range.min(o.range), ..o.clone() };
    for pass in 0..o.passes.max(1) {
        let seen = sight.at(input.model, &input.k, &pose);
        let search = if pass == 0 { o } else { &refine };
        sites = track(input, &pose, seen.as_ref(), last, search, pass > 0);
        problem = edge_problem(input.model, &input.k, &sites, o.fit_sigma_px);
        problem.points = input.points.to_vec();
        fit = estimate(&problem, o.variant, &pose, prior, input.solve, input.robust);
        passes += 1;
        match &fit {
            Ok(e) => pose = e.pose,
            Err(_) => break,
        }
    }
    let fit = match fit {
        Ok(e) => e,
        Err(error) => {
            let (fit_weights, point_weights) = (Vec::new(), Vec::new());
            return EdgeSolve { sites, fit_weights, point_weights, problem, estimate: Err(error), passes };
        }
    };
    let weights: Vec<f64> = fit.observations.iter().map(|ob| ob.weight).collect();
    let (point_weights, fit_weights) = weights.split_at(input.points.len().min(weights.len()));
    let (point_weights, fit_weights) = (point_weights.to_vec(), fit_weights.to_vec());
    let kept = line_fits(input, &sites, &fit_weights);
    let mut problem = PoseProblem { lines: kept, ..PoseProblem::new(input.k) };
    problem.exact_line_ends = input.model.exact_line_ends;
    if input.points_measured {
        let weighted = input.points.iter().zip(&point_weights).filter(|(_, w)| **w > 0.0);
        problem.points = weighted.map(|(p, _)| p.clone()).collect();
    }
    let estimate = estimate(&problem, o.variant, &fit.pose, prior, input.solve, input.robust);
    EdgeSolve { sites, fit_weights, point_weights, problem, estimate, passes }
}

/// The points followed alone, fitted without a prior from `start`: their
/// pose and covariance (scaled up by sigma0 squared where the fit is
/// rougher than stated) as a prior, when the fit is `ok` on at least
/// [`POINTS_PRIOR_MIN`] points. A camera that moves far faster than the
/// motion model allows (the Model House turns 10 degrees a frame) is
/// then followed, and the edges judged against its points.
fn points_prior(alone: &PoseProblem, o: &EdgeOptions, start: &Pose, input: &EdgeInput) -> Option<Prior> {
    let e = estimate(alone, o.variant, start, None, input.solve, input.robust).ok()?;
    let kept = e.observations.iter().filter(|ob| ob.weight > 0.0).count();
    if !e.verdict.is_ok() || kept < POINTS_PRIOR_MIN {
        return None;
    }
    let s0 = e.sigma0.unwrap_or(1.0).max(1.0);
    Prior::from_covariance(e.pose, &(e.covariance * (s0 * s0)))
}

/// The points an own prior needs: twice a minimal solver's 6 unknowns.
pub const POINTS_PRIOR_MIN: usize = 12;

/// Each line's kept sites (those of the pairs whose fit weight is above 0)
/// as one segment: the total least squares line through them, between
/// its extreme sites' feet; a line needs two kept pairs. Its noise is one
/// site's (`input.sigma`), not that over the square root of their number:
/// a line's sites share its errors (a rounded or doubled edge, a bowed
/// one, a model that is off), so its sites are one measurement; solved as
/// pairs they gave covariances far too small (docs/methods.md).
fn line_fits(input: &EdgeInput, sites: &[LineSites], fit_weights: &[f64]) -> Vec<LineCorrespondence> {
    let mut out = Vec::new();
    let mut seg = 0;
    for ls in sites {
        let pairs = ls.sites.len() / 2;
        let pts: Vec<Vec2> = (0..pairs)
            .filter(|k| fit_weights.get(seg + k).is_some_and(|w| *w > 0.0))
            .flat_map(|k| [ls.sites[2 * k].uv, ls.sites[2 * k + 1].uv])
            .collect();
        seg += pairs;
        if pts.len() < 4 {
            continue;
        }
        // the principal direction of the scatter
        let (c, t, _) = principal_line(&pts);
        let (lo, hi) = extent(&pts, &c, &t);
        let ml = &input.model.lines[ls.line];
        out.push(LineCorrespondence {
            id: ml.id.clone(),
            a: ml.a,
            b: ml.b,
            segment: Segment::new(c + t * lo, c + t * hi),
            sigma: input.sigma,
            model_cov: ml.cov,
            end_sigma: None,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec3;
    use crate::model::{ModelLine, Status};

    /// A dark square on a bright field, 60 grey levels apart, its left edge
    /// at x = 100.3 (anti-aliased): sites searched from a line 3 px off
    /// land within 0.1 px of the edge, with the contrast's sign; from 10 px
    /// off (beyond the range of 8) nothing is found; a contrast the last
    /// frame did not have (the opposite sign) is refused.
    #[test]
    fn sites_find_the_edge_along_the_normal() {
        let (w, h) = (200usize, 200usize);
        let mut img = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                // pixel x covers [x - 0.5, x + 0.5]: its dark share right of 100.3
                let dark = ((x as f64 + 0.5) - 100.3).clamp(0.0, 1.0);
                img.data[y * w + x] = (180.0 - 60.0 * dark) as f32;
            }
        }
        let k = Intrinsics::new(200.0, 200.0, 100.0, 100.0, 100.0, 100.0);
        let pose = Pose::identity();
        // a model line at x (image) = 100.3 + off, from y = 40 to 160, depth 1
        let line = |off: f64| {
            let x = (100.3 + off - 100.0) / 100.0;
            Model {
                lines: vec![ModelLine {
                    id: "e".into(),
                    a: Vec3::new(x, -0.6, 1.0),
                    b: Vec3::new(x, 0.6, 1.0),
                    cov: None,
                    cov6: None,
                    status: Status::Model,
                    n_views: 0,
                }],
                ..Model::default()
            }
        };
        let o = EdgeOptions::default();
        let (so, ro) = (SolveOptions::default(), RobustOptions::default());
        let search = |img: &Gray, m: &Model, last: &[LineSites]| {
            let input = EdgeInput {
                img,
                model: m,
                k,
                sigma: 1.0,
                points: &[],
                points_measured: false,
                solve: &so,
                robust: &ro,
            };
            track(&input, &pose, None, last, &o, false)
        };
        let found = search(&img, &line(3.0), &[]);
        let s = &found[0];
        assert!(s.sites.len() >= 25 && s.missed == 0, "{} sites, {} missed", s.sites.len(), s.missed);
        for site in &s.sites {
            assert!((site.uv.x - 100.3).abs() < 0.1, "site at {:?}", site.uv);
            assert!(site.contrast.abs() > 50.0, "contrast {}", site.contrast);
        }
        assert!(search(&img, &line(10.0), &[])[0].sites.is_empty());
        let mut flipped = found.clone();
        flipped[0].sites.iter_mut().for_each(|s| s.contrast = -s.contrast);
        assert!(search(&img, &line(3.0), &flipped)[0].sites.is_empty());
        // a learned contrast gates as the last frame's does: the opposite
        // sign or half the size finds nothing, the contrast found finds it
        // all; the last frame's, when given, goes first
        let c = found[0].contrast();
        // (a to b runs down the image, its normal (-t.y, t.x) to the left, the bright side)
        assert!(c > 50.0, "the bright side is the normal's: contrast {c}");
        let learned = |l: f64| {
            let mut m = line(3.0);
            m.contrast.insert("e".into(), l);
            m
        };
        assert!(search(&img, &learned(-c), &[])[0].sites.is_empty());
        assert!(search(&img, &learned(2.5 * c), &[])[0].sites.is_empty());
        assert_eq!(search(&img, &learned(c), &[])[0].sites.len(), s.sites.len());
        assert_eq!(search(&img, &learned(-c), &found)[0].sites.len(), s.sites.len());
        // a dark stroke 2 px wide centred at x = 60.5, on a drawn line:
        // sites at its center; on an object's edge (steps), at a flank
        let mut stroke = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let dark = if (59..=60).contains(&x) { 1.0 } else { 0.0 };
                stroke.data[y * w + x] = (200.0 - 120.0 * dark) as f32;
            }
        }
        let at = |x: f64, drawn: bool| {
            let mut m = line(0.0);
            m.lines[0].a.x = (x - 100.0) / 100.0;
            m.lines[0].b.x = (x - 100.0) / 100.0;
            m.drawn_edges = drawn;
            m
        };
        for off in [-3.0, 0.4, 2.5] {
            let s = &search(&stroke, &at(59.5 + off, true), &[])[0];
            assert!(s.sites.len() >= 25, "{} sites", s.sites.len());
            for site in &s.sites {
                assert!((site.uv.x - 59.5).abs() < 0.1, "stroke site at {:?} (from {off} px off)", site.uv);
            }
            let steps = &search(&stroke, &at(59.5 + off, false), &[])[0];
            for site in &steps.sites {
                assert!((site.uv.x - 59.5).abs() > 0.5, "a step site at the stroke's center {:?}", site.uv);
            }
        }
        let s = &search(&stroke, &at(59.5 + 2.5, true), &[])[0];
        // segments pair neighbouring sites: each site once, a step apart
        let segs = segments(s);
        assert_eq!(segs.len(), s.sites.len() / 2);
        assert!(segs.iter().all(|g| (g.length() - o.step).abs() < 0.5), "{segs:?}");
    }

    /// The rendered box (synth's frames, 1 px noise, textured sides) from
    /// its true poses, the lines its mesh lets each pose see: at least 90 %
    /// of the samples find a site, the sites' median distance from the true
    /// projected lines is under 0.25 px, and 95 % lie within 1.5 px (the
    /// rest caught by a texture edge or a neighbouring line within the
    /// range: the robust estimators' share). Measured when written: every
    /// sample found a site, median 0.16 px, 99.0 % within 1.5 px (seed 5,
    /// not tuned on: 0.15 px, 97.4 %). Frames 0, 7 and 14 (the box turned
    /// 0, 25 and 50 degrees).
    #[test]
    fn sites_on_the_rendered_box_lie_on_its_edges() {
        let scene = crate::research::synth::scene("box", 15, 3).unwrap();
        let syn = crate::research::synth::synthesize(
            &scene,
            &crate::research::synth::SynthOptions { frames: 15, seed: 3, ..Default::default() },
        );
        let m = &syn.sequence.model;
        let h = crate::model::visibility::Holders::of(m);
        let (mut d, mut samples) = (Vec::new(), 0);
        for f in [0, 7, 14] {
            let img = Gray::from_image(&image::DynamicImage::ImageLuma8(syn.images[f].clone()));
            let pose = scene.poses[f];
            let v = crate::model::visibility::visible(m, &h, &scene.camera, &pose, (Default::default(), 0.0), None);
            let (so, ro) = (SolveOptions::default(), RobustOptions::default());
            let input = EdgeInput {
                img: &img,
                model: m,
                k: scene.camera,
                sigma: 1.0,
                points: &[],
                points_measured: false,
                solve: &so,
                robust: &ro,
            };
            for ls in track(&input, &pose, Some(&v), &[], &EdgeOptions::default(), false) {
                let l = &m.lines[ls.line];
                let pl = scene.camera.k_inv().transpose() * pose.transform(&l.a).cross(&pose.transform(&l.b));
                let line = crate::geometry::ImageLine::from_homogeneous(pl).unwrap();
                samples += ls.sites.len() + ls.missed;
                d.extend(ls.sites.iter().map(|s| line.distance(&s.uv).abs()));
            }
        }
        d.sort_by(f64::total_cmp);
        let within = d.iter().filter(|x| **x < 1.5).count() as f64 / d.len() as f64;
        assert!(d.len() as f64 >= 0.9 * samples as f64, "{} sites of {samples} samples", d.len());
        assert!(d[d.len() / 2] < 0.25, "median {:.3} px", d[d.len() / 2]);
        assert!(within >= 0.95, "{:.1} % within 1.5 px", 100.0 * within);
    }

    /// The tracking mode's follower (`refind_segment`) on a bright field
    /// (180) with two dark vertical strokes 3 px wide, from y = 40 to 160:
    /// a faint one (40 grey levels) centered at x = 100.3 and a strong one
    /// (80) at x = 107. Predicted 1.2 px right of the faint one's center,
    /// over y 60-120, it is found at that center (to 0.15 px at both ends;
    /// the strong one, 5.5 px off, is not taken) and grown to its ends (to
    /// within one 4 px step). Searched 3 px each way instead of 8, its far
    /// flank is out of reach and a flank is taken for the center (over 1
    /// px off). Predicted over the blank field, it is lost.
    #[test]
    fn a_followed_segment_is_found_at_its_line_center() {
        let (w, h) = (200usize, 200usize);
        let mut img = Gray::new(w, h);
        // pixel x covers [x - 0.5, x + 0.5]: its share of a stroke 3 px wide at `c`
        let cover = |x: f64, c: f64| ((x + 0.5).min(c + 1.5) - (x - 0.5).max(c - 1.5)).max(0.0);
        for y in 0..h {
            for x in 0..w {
                let on = (40..=160).contains(&y);
                let (fx, strokes) = (x as f64, if on { 1.0 } else { 0.0 });
                let v = 180.0 - strokes * (40.0 * cover(fx, 100.3) + 80.0 * cover(fx, 107.0));
                img.data[y * w + x] = v as f32;
            }
        }
        let predicted = Segment::new(Vec2::new(101.5, 60.0), Vec2::new(101.5, 120.0));
        let s = refind_segment(&img, &predicted, 8.0).expect("the stroke is found");
        for end in [s.a, s.b] {
            assert!((end.x - 100.3).abs() < 0.15, "{s:?}");
        }
        let (top, bottom) = (s.a.y.min(s.b.y), s.a.y.max(s.b.y));
        assert!(top < 44.0 && top > 36.0 && bottom > 156.0 && bottom < 164.0, "grown to {top:.1}-{bottom:.1}");
        let near = refind_segment(&img, &predicted, 3.0).expect("a flank is found");
        assert!((near.a.x - 100.3).abs() > 1.0, "reach 3: {near:?}");
        let blank = Segment::new(Vec2::new(50.0, 60.0), Vec2::new(50.0, 120.0));
        assert!(refind_segment(&img, &blank, 8.0).is_none());
    }
}
