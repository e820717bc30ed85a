//! Matches the data cannot confirm: an inlier whose measurement another
//! model feature of its kind fits just as well at the estimate, where that
//! feature's own measurement is rejected. That is what a swap of ids looks
//! like (the feature's own image taken for its neighbour's, its id given
//! to another measurement): repeated structure (a row of lamp posts, the
//! parallel edges of a box seen nearly edge-on) lets a consensus take such
//! a match in, and the residuals, support and leaving one inlier out all
//! pass, since the match fits. Whether it is the right match only the
//! rest of the data can say, so the pose's covariance counts only the
//! rest: the information of the confusable inliers is taken out of it
//! (the pose itself stays, since they fit it). Where the rest leaves the
//! pose undetermined (its variance along some direction over [`BOUND`]
//! times larger), the verdict calls it suspect.
//!
//! Feature matchers guard against this before the pose, by the ratio of
//! the best to the second-best descriptor distance (Lowe 2004); this is
//! the same guard after it, in the pose's geometry, for matches (a model's
//! ids, a tracker's) that carry no descriptor (docs/methods.md, Verdicts,
//! Confusable matches, has what it changed).

use super::residuals::{beyond_ends, Objective, E3};
use super::solver::{variance_ratio, Prior};
pub use super::verdict::{Confusion, CONFUSION_BOUND as BOUND};
use super::{PoseEstimate, PoseProblem};
use crate::geometry::{Mat6, Pose, Vec2};

/// Per inlier, the first rejected observation of its kind whose model
/// feature (of other geometry) also fits the inlier's measurement within
/// `cut` at the estimate, in the scorer's normalized error: a point's
/// image distance over `sqrt(2) sigma`, a line's RMS end point distance
/// from the other line's projection over its sigma (E_3's rows), with the
/// run past the other's ends where the model's line ends are exact.
pub fn confusable(problem: &PoseProblem, est: &PoseEstimate, cut: f64) -> Vec<(usize, usize)> {
    confusable_at(problem, &est.pose, &|i| est.observations.get(i).is_some_and(|o| o.inlier), cut)
}

/// [`confusable`] at any `pose`, whose consensus takes in the observations
/// `inlier` says (a rival's, `robust::challenge`).
pub fn confusable_at(
    problem: &PoseProblem,
    pose: &Pose,
    inlier: &dyn Fn(usize) -> bool,
    cut: f64,
) -> Vec<(usize, usize)> {
    let np = problem.points.len();
    let (r, c) = (pose.matrix(), pose.center());
    let k = &problem.camera;
    // (distinct geometry: far apart next to the scene's size)
    let scale = problem.landmark_points().map(|x| (x - c).norm()).fold(0.0, f64::max);
    let same = 1e-9 * scale;
    let mut pairs = Vec::new();
    // the rejected points' projections, sorted by u: an inlier looks only
    // within its reach of its own u
    let mut rejected: Vec<(Vec2, usize)> = (0..np)
        .filter(|&j| !inlier(j))
        .filter_map(|j| k.project(&(r * (problem.points[j].xyz - c))).map(|x| (x, j)))
        .collect();
    rejected.sort_by(|a, b| a.0.x.total_cmp(&b.0.x));
    for (i, p) in problem.points.iter().enumerate().filter(|(i, _)| inlier(*i)) {
        let reach = std::f64::consts::SQRT_2 * cut * p.sigma_max();
        let from = rejected.partition_point(|(x, _)| x.x < p.uv.x - reach);
        let hit = rejected[from..]
            .iter()
            .take_while(|(x, _)| x.x <= p.uv.x + reach)
            .find(|(x, j)| (x - p.uv).norm() <= reach && (problem.points[*j].xyz - p.xyz).norm() > same);
        if let Some((_, j)) = hit {
            pairs.push((i, *j));
        }
    }
    let kinv = k.k_inv();
    for (i, l) in problem.lines.iter().enumerate().filter(|(i, _)| inlier(np + i)) {
        let dir = (l.b - l.a).normalize();
        let off = |x: &crate::geometry::Vec3| {
            let v = x - l.a;
            (v - dir * v.dot(&dir)).norm()
        };
        let fits = |m: &super::LineCorrespondence| {
            // the same infinite line is the same constraint, whichever id it has
            if off(&m.a) <= same && off(&m.b) <= same {
                return false;
            }
            let swapped = super::LineCorrespondence { a: m.a, b: m.b, ..l.clone() };
            let Some(pl) = E3::projected_line(&kinv, &r, &c, &swapped) else { return false };
            let [da, db] = pl.distances(&swapped);
            let mut e = ((da * da + db * db) / 2.0).sqrt() / l.rms_sigma();
            if problem.exact_line_ends {
                if let Some(b) = beyond_ends(k, &r, &c, &swapped) {
                    e = e.max(b / l.rms_sigma());
                }
            }
            e <= cut
        };
        let hit = (0..problem.lines.len()).find(|&j| j != i && !inlier(np + j) && fits(&problem.lines[j]));
        if let Some(j) = hit {
            pairs.push((np + i, np + j));
        }
    }
    pairs
}

/// The estimate's [`Confusion`], when it has confusable inliers, with the
/// information of its fit without them: its inliers at their weights (and
/// the prior) at the estimate, in `fit`'s error model (whose observation
/// weights are overwritten), less the confusable ones; `None` as the
/// information when that leaves the pose undetermined.
pub fn confusion(
    fit: &mut Objective,
    est: &PoseEstimate,
    prior: Option<&Prior>,
    cut: f64,
) -> Option<(Confusion, Option<Mat6>)> {
    let pairs = confusable(fit.problem, est, cut);
    if pairs.is_empty() {
        return None;
    }
    let mut rows = Vec::new();
    let mut information = |fit: &mut Objective, keep: &dyn Fn(usize) -> bool| -> Option<Mat6> {
        for (i, w) in fit.obs_weights.iter_mut().enumerate() {
            let o = &est.observations[i];
            *w = if o.inlier && keep(i) { o.weight } else { 0.0 };
        }
        let (a, _, _) = fit.normal_equations(&est.pose, &mut rows).ok()?;
        Some(a + prior.map_or(Mat6::zeros(), |p| p.information))
    };
    let with = information(fit, &|_| true)?;
    let without = information(fit, &|i| !pairs.iter().any(|(c, _)| *c == i))?;
    let ratio = variance_ratio(&with, &without);
    let kept = (ratio.is_finite() && super::solver::checked_covariance(&without).is_ok()).then_some(without);
    Some((Confusion { pairs, ratio: if kept.is_some() { ratio } else { f64::INFINITY } }, kept))
}

/// Takes the confusable inliers' information out of the estimate's
/// covariance ([`confusion`]) when `confirm` (`RobustOptions::confirm_matches`);
/// keeps it where the others leave the pose undetermined (infinite ratio;
/// the verdict then says so, as it does over [`BOUND`]).
pub fn apply(est: &mut PoseEstimate, fit: &mut Objective, prior: Option<&Prior>, cut: f64, confirm: bool) {
    if !confirm {
        return;
    }
    let Some((c, without)) = confusion(fit, est, prior, cut) else { return };
    if let Some(information) = without {
        if let Ok(covariance) = super::solver::checked_covariance(&information) {
            est.information = information;
            est.covariance = covariance;
        }
    }
    est.confusion = Some(c);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The problem of the confusion tests, at a known pose with cut 2.5
    /// (in0, in1 and l_in stated at 2 px, the rest at 1): inliers in0-in3
    /// and l_in measured where they project;
    /// rejected near0 (6.8 px beside in0), off1, v2, same3, l_par (4 px beside
    /// l_in) and l_same (on l_in's 3D line), measured far off.
    struct Fixture {
        prob: PoseProblem,
        est: PoseEstimate,
        np: usize,
        pose: crate::geometry::Pose,
        line: fn(
            &str,
            crate::geometry::Vec3,
            crate::geometry::Vec3,
            crate::geometry::Segment,
        ) -> crate::estimators::LineCorrespondence,
        a: crate::geometry::Vec3,
        b: crate::geometry::Vec3,
        off_seg: crate::geometry::Segment,
    }

    fn fixture() -> Fixture {
        use crate::estimators::{LineCorrespondence, PointCorrespondence, Variant};
        use crate::geometry::{exp_so3, Intrinsics, Pose, Segment, Vec3};
        let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
        let pose = Pose::from_center(exp_so3(&Vec3::new(0.05, -0.1, 0.02)), &Vec3::new(0.2, 0.1, -8.0));
        let r = pose.matrix();
        let uv = |x: &Vec3| k.project(&pose.transform(x)).unwrap();
        // a model point whose projection is `d` px from that of `x`
        let beside = |x: &Vec3, d: Vec2| {
            let z = (r * (x - pose.center())).z;
            x + r.transpose() * Vec3::new(d.x * z / 500.0, d.y * z / 500.0, 0.0)
        };
        let point = |id: &str, xyz: Vec3, uv: Vec2| PointCorrespondence {
            id: id.into(),
            xyz,
            uv,
            sigma: 1.0,
            model_cov: None,
            cov: None,
        };
        let mut prob = PoseProblem::new(k);
        let xs = [
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.5),
            Vec3::new(-1.0, 1.0, 1.0),
            Vec3::new(1.0, 1.0, -0.5),
        ];
        // inliers 0-3, each measured where it projects (in0 and in1 at 2 px)
        for (i, x) in xs.iter().enumerate() {
            prob.points.push(point(&format!("in{i}"), *x, uv(x)));
        }
        prob.points[0].sigma = 2.0;
        prob.points[1].sigma = 2.0;
        // rejected (their measurements elsewhere): beside in0 by 6.8 px (confusable),
        // in1 by 7.5 px (outside the u window), in2 by (0.5, 4) px (inside the
        // window, outside the reach), in3's own geometry under another id
        let far = Vec2::new(600.0, 400.0);
        prob.points.push(point("near0", beside(&xs[0], Vec2::new(6.8, 0.0)), far));
        prob.points.push(point("off1", beside(&xs[1], Vec2::new(7.5, 0.0)), far));
        prob.points.push(point("v2", beside(&xs[2], Vec2::new(0.5, 4.0)), far));
        prob.points.push(point("same3", xs[3], far));
        let np = prob.points.len();
        // lines: an inlier, a rejected parallel one 1 px beside it in the image,
        // a rejected one on the same 3D line, and (exact ends) one collinear in the
        // image but far past the measured segment
        let (a, b) = (Vec3::new(-1.5, 0.0, 0.2), Vec3::new(1.5, 0.3, 0.2));
        let line = |id: &str, a: Vec3, b: Vec3, seg: Segment| LineCorrespondence {
            id: id.into(),
            a,
            b,
            segment: seg,
            sigma: 1.0,
            model_cov: None,
            end_sigma: None,
        };
        let seg = Segment::new(uv(&(a + (b - a) * 0.2)), uv(&(a + (b - a) * 0.8)));
        let off_seg = Segment::new(far, far + Vec2::new(0.0, 30.0));
        prob.lines.push(line("l_in", a, b, seg));
        // (l_in stated at 2 px: l_par's RMS distance is 2 sigma)
        prob.lines[0].sigma = 2.0;
        let up = |x: &Vec3| beside(x, Vec2::new(0.0, 4.0));
        prob.lines.push(line("l_par", up(&a), up(&b), off_seg));
        prob.lines.push(line("l_same", a + (b - a) * 2.0, a + (b - a) * 3.0, off_seg));
        let mut est = crate::estimators::estimate(
            &prob,
            Variant::RAndT,
            &pose,
            None,
            &crate::estimators::SolveOptions::default(),
            &crate::estimators::RobustOptions::default(),
        )
        .unwrap();
        est.pose = pose;
        for (i, o) in est.observations.iter_mut().enumerate() {
            o.inlier = i < 4 || i == np;
        }
        Fixture { prob, est, np, pose, line, a, b, off_seg }
    }

    /// Which inliers are confusable, at a known pose with cut 2.5 (a
    /// point's reach sqrt(2) 2.5 sigma: 7.07 px at in0's and in1's 2 px,
    /// 3.54 px at 1 px): a point 6.8 px from a rejected point's projection is,
    /// 7.5 px off (in u) or 4 px (in v only: inside the u window, outside
    /// the reach) is not, nor is a rejected point of the same geometry, nor
    /// a rejected point beside an outlier; a segment of 2 px sigma 4 px
    /// beside a rejected parallel line's projection is (2 sigma), a rejected
    /// line on the same infinite 3D line is not (without the parallel one,
    /// nothing is), one that shares an end with it and is 1 px off at the
    /// other is, one through a measured end and 10 px off the other is not
    /// (3.5 sigma), and a rejected line on
    /// the same image line whose ends lie past the segment is only with
    /// approximate line ends.
    #[test]
    fn confusable_inliers_fit_a_rejected_feature_of_other_geometry() {
        let Fixture { mut prob, est, np, pose, line, a, b, off_seg } = fixture();
        assert_eq!(confusable(&prob, &est, 2.5), vec![(0, 4), (np, np + 1)]);
        let mut alone = prob.clone();
        alone.lines.remove(1);
        assert_eq!(confusable(&alone, &est, 2.5), vec![(0, 4)], "l_same is l_in's line");
        let up = |x: &crate::geometry::Vec3, px: f64| {
            let z = (pose.matrix() * (x - pose.center())).z;
            x + pose.matrix().transpose() * crate::geometry::Vec3::new(0.0, px * z / 500.0, 0.0)
        };
        let mut tilt = alone.clone();
        tilt.lines.push(line("l_tilt", a, up(&b, 1.0), off_seg));
        assert_eq!(confusable(&tilt, &est, 2.5), vec![(0, 4), (np, np + 2)], "l_tilt shares an end only");
        // through one measured end, 10 px off at the other: an RMS of 10 /
        // sqrt(2) px, 3.5 sigma
        let at = |t: f64| a + (b - a) * t;
        alone.lines.push(line("l_wide", at(0.2), up(&at(0.8), 10.0), off_seg));
        assert_eq!(confusable(&alone, &est, 2.5), vec![(0, 4)], "l_wide is 3.5 sigma off");
        // the parallel line alone is what makes l_in confusable; with exact
        // ends, a line far along the same image line is not
        // (on the rays through the points 1.5 and 2.5 of the way along l_in,
        // 1.3 times as far: the same image line, another 3D line)
        let c = pose.center();
        let ray = |t: f64| c + (a + (b - a) * t - c) * 1.3;
        prob.lines.truncate(1);
        prob.lines.push(line("l_far", ray(1.5), ray(2.5), off_seg));
        prob.exact_line_ends = false;
        assert!(confusable(&prob, &est, 2.5).contains(&(np, np + 1)), "approximate ends: l_far fits");
        prob.exact_line_ends = true;
        assert_eq!(confusable(&prob, &est, 2.5), vec![(0, 4)], "exact ends: l_far is past the segment");
    }

    /// Two model points are one geometry when they are within 1e-9 of the
    /// scene's size (its farthest landmark from the camera, about 9 here)
    /// of each other, wherever the scene lies: a rejected point 1e-6 from in1
    /// is another feature (confusable with it), one 2e-9 from in2 is in2's;
    /// so again with the scene and camera 2e5 from the origin (georeferenced
    /// coordinates), where the landmarks' own distance from the origin would
    /// make 1e-6 the same.
    #[test]
    fn the_same_geometry_is_the_same_to_a_billionth_of_the_scene() {
        use crate::geometry::Vec3;
        let Fixture { mut prob, mut est, pose, .. } = fixture();
        let mut twin = |id: &str, of: usize, d: f64| {
            let mut p = prob.points[of].clone();
            (p.id, p.xyz.x, p.uv) = (id.into(), p.xyz.x + d, Vec2::new(600.0, 400.0));
            prob.points.push(p);
        };
        twin("twin1", 1, 1e-6);
        twin("twin2", 2, 2e-9);
        let (t1, t2) = (prob.points.len() - 2, prob.points.len() - 1);
        // (the observations are indexed points first: the estimate's reports
        // for the lines move along, the twins' are absent: rejected)
        let (pts, lines) = est.observations.split_at(4 + 4);
        est.observations =
            pts.iter().cloned().chain([pts[4].clone(), pts[4].clone()]).chain(lines.iter().cloned()).collect();
        let pairs = confusable(&prob, &est, 2.5);
        assert!(pairs.contains(&(1, t1)) && !pairs.iter().any(|p| p.1 == t2), "{pairs:?}");
        let far = Vec3::new(1e5, -2e5, 3e4);
        for p in &mut prob.points {
            p.xyz += far;
        }
        for l in &mut prob.lines {
            (l.a, l.b) = (l.a + far, l.b + far);
        }
        est.pose = crate::geometry::Pose::from_center(pose.rotation, &(pose.center() + far));
        let moved = confusable(&prob, &est, 2.5);
        assert_eq!(moved, pairs, "the same pairs 2e5 from the origin");
    }

    /// An inlier within its reach of the image's left edge looks left of
    /// itself too: one measured at u = 2 px (1 px sigma, reach 3.54 px) and
    /// a rejected point projecting 1.7 px to its left are a pair.
    #[test]
    fn an_inlier_at_the_left_edge_looks_left_of_it_too() {
        let Fixture { mut prob, mut est, pose, .. } = fixture();
        let k = prob.camera;
        let at = |u: f64| pose.rotation.inverse() * (k.backproject(&Vec2::new(u, 240.0), 8.0) - pose.translation);
        let mut p = prob.points[2].clone();
        (p.id, p.xyz, p.uv) = ("edge".into(), at(2.0), Vec2::new(2.0, 240.0));
        let mut q = p.clone();
        (q.id, q.xyz, q.uv) = ("left".into(), at(0.3), Vec2::new(600.0, 400.0));
        prob.points.extend([p, q]);
        let (pts, lines) = est.observations.split_at(8);
        let (inlier, rejected) = (pts[0].clone(), pts[4].clone());
        est.observations = pts.iter().cloned().chain([inlier, rejected]).chain(lines.iter().cloned()).collect();
        assert!(confusable(&prob, &est, 2.5).contains(&(8, 9)), "{:?}", confusable(&prob, &est, 2.5));
    }

    /// The covariance `apply` leaves is that of the inliers at their own
    /// weights and the prior, less the confusable ones (in0 and l_in): it
    /// equals the information built by hand from the other inliers (to
    /// 1e-9 of its size), the ratio is that of the two informations, and
    /// `confirm` false leaves the estimate as it was. With in3 rejected
    /// too, the other inliers (in1 and in2: four rows) leave the pose
    /// undetermined: the ratio is infinite and the covariance stays.
    #[test]
    fn confusable_inliers_information_is_taken_out_of_the_covariance() {
        use crate::estimators::Variant;
        use crate::geometry::Vec6;
        let Fixture { prob, mut est, np, pose, .. } = fixture();
        // in1 at half weight, so that the weights are seen to be kept
        est.observations[1].weight = 0.5;
        let prior = Prior { mean: pose, information: Mat6::from_diagonal(&Vec6::new(10.0, 20.0, 30.0, 1.0, 2.0, 3.0)) };
        let (pm, lm) = Variant::RAndT.models();
        let info_of = |weights: &[f64]| {
            let mut obj = Objective::new(&prob, pm, lm, &pose);
            obj.obs_weights = weights.to_vec();
            obj.normal_equations(&pose, &mut Vec::new()).unwrap().0 + prior.information
        };
        let n = prob.n_obs();
        let weights = |skip: &[usize]| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    let o = &est.observations[i];
                    if o.inlier && !skip.contains(&i) {
                        o.weight
                    } else {
                        0.0
                    }
                })
                .collect()
        };
        let (with, without) = (info_of(&weights(&[])), info_of(&weights(&[0, np])));
        let before = est.clone();
        let mut fit = Objective::new(&prob, pm, lm, &pose);
        apply(&mut est, &mut fit, Some(&prior), 2.5, false);
        assert_eq!(est.covariance, before.covariance, "confirm false changes nothing");
        assert!(est.confusion.is_none());
        apply(&mut est, &mut fit, Some(&prior), 2.5, true);
        let c = est.confusion.clone().expect("in0 and l_in are confusable");
        assert_eq!(c.pairs, vec![(0, 4), (np, np + 1)]);
        let size = without.norm();
        assert!((est.information - without).norm() < 1e-9 * size, "{}", (est.information - without).norm() / size);
        let cov = without.try_inverse().unwrap();
        assert!((est.covariance - cov).norm() < 1e-9 * cov.norm());
        let ratio = variance_ratio(&with, &without);
        assert!(ratio > 1.5 && (c.ratio - ratio).abs() < 1e-9 * ratio, "{} against {ratio}", c.ratio);
        // without the prior, in1 and in2 alone leave the pose undetermined
        let Fixture { mut est, .. } = fixture();
        est.observations[3].inlier = false;
        let before = est.clone();
        apply(&mut est, &mut fit, None, 2.5, true);
        assert_eq!(est.confusion.as_ref().map(|c| c.ratio), Some(f64::INFINITY));
        assert_eq!(est.covariance, before.covariance, "an undetermined pose keeps its covariance");
    }
}
