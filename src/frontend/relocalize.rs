//! Pose from nothing by the model's learned appearance (issue: frames that
//! need no prior), as ViSP's `vpKeyPoint`, COLMAP's image registration and
//! ORB-SLAM's relocalization do it: the frame's keypoints ([`super::orb`])
//! matched to the descriptors the model points learned (nearest, ratio and
//! mutual tests), then the minimal solvers' consensus (MSAC over P3P, as
//! PoseLib), refined and judged by the same verdicts as any solve.
//!
//! Learning ([`learn`]) attaches a frame's keypoints to the model at a
//! known pose: to a model point the frame observes when the point projects
//! onto the keypoint, and, on a model with faces, to the 3D point where the
//! keypoint's ray meets a visible face (a new keypoint of the model, with
//! the covariance of that cast: [`crate::model::Model::keypoints`], for pose
//! from nothing only, as ViSP keeps `vpKeyPoint`'s learned points apart
//! from its CAD model).

use super::edges::{self, EdgeOptions};
use super::image::Gray;
use super::orb::{self, Keypoint, MatchRule, OrbOptions};
use crate::estimators::{
    estimate_pose_without_initial, PointCorrespondence, PoseEstimate, PoseProblem, RobustOptions, SamplingOptions,
    SolveOptions, Variant,
};
use crate::geometry::{Intrinsics, Mat6, Pose, Vec2};
use crate::model::appearance::Descriptor;
use crate::model::visibility::Visibility;
use crate::model::{Model, ModelPoint, Status};
use std::collections::{BTreeMap, BTreeSet};

/// Learning's and pose from nothing's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct AppearanceOptions {
    pub orb: OrbOptions,
    pub rule: MatchRule,
    /// A keypoint is a model point's when the point projects within this
    /// many pixels of it, times its level's scale. Default 2.5: the
    /// features front end's 2 px corner accuracy with some slack.
    pub attach_px: f64,
    /// A matched keypoint's accuracy at level 0, pixels (times its level's
    /// scale above). Default 2.
    pub sigma_px: f64,
    /// Matches a frame needs to try a pose. Default 12.
    pub min_matches: usize,
    /// ... and inliers its consensus needs. Default 12, beyond the
    /// verdicts: their support tests take a match's noise at its level's
    /// scale, up to 7 px, where a few chance matches can agree
    /// (docs/methods.md, Pose from nothing; ORB-SLAM asks 10 of its PnP
    /// consensus and 50 after guided matching).
    pub min_inliers: usize,
    /// Keypoints cast onto a face this close to its outline are left, pixels. Default 5.
    pub border_px: f64,
    /// The consensus and its refinement. Default `msac_mod` (MSAC over the
    /// model-space error, PoseLib's way of starting from nothing).
    pub variant: Variant,
    /// Learning also describes the frame as seen obliquely: ASIFT's
    /// simulated tilts (Morel and Yu 2009), each at `longitudes`
    /// directions. Default sqrt 2 and 2 at 4 (docs/methods.md says what
    /// they gain).
    pub tilts: Vec<f64>,
    pub longitudes: usize,
    /// What a pose from nothing's prediction adds to its estimate's
    /// covariance for the error its keypoints share (their learning
    /// frame's): rotation, degrees per axis, and center, a fraction of the
    /// distance to the model. Defaults 1.5 and 0.03, one frame of the
    /// motion model's noise ([`crate::frame::PredictOptions`]; tighter,
    /// the features front end matched worse from it).
    pub shared_sigma_deg: f64,
    pub shared_sigma_rel: f64,
    /// A point keeps a descriptor only when it differs from each it has by
    /// more than this many bits. Default 24.
    pub distinct_bits: u32,
}

impl Default for AppearanceOptions {
    fn default() -> Self {
        AppearanceOptions {
            orb: OrbOptions::default(),
            rule: MatchRule::default(),
            attach_px: 2.5,
            sigma_px: 2.0,
            min_matches: 12,
            min_inliers: 12,
            border_px: 5.0,
            variant: Variant::MsacMod,
            tilts: vec![std::f64::consts::SQRT_2, 2.0],
            longitudes: 4,
            distinct_bits: 24,
            shared_sigma_deg: 1.5,
            shared_sigma_rel: 0.03,
        }
    }
}

/// What one frame taught: descriptors of existing points, and new
/// keypoints on the faces with theirs.
#[derive(Clone, Debug, Default)]
pub struct Learned {
    pub descriptors: Vec<(String, Descriptor)>,
    pub new_points: Vec<(ModelPoint, Descriptor)>,
}

/// A frame at a known pose, for learning: its image (pinhole pixels), the
/// model, camera, pose and pose covariance, the ids the frame observes,
/// and what the pose sees of the faces (`None`: every face).
pub struct KnownView<'a> {
    pub img: &'a Gray,
    /// A keypoint's pixel (the image's own) in the pinhole image, `None`
    /// where the lens cannot say.
    pub pinhole: &'a dyn Fn(&Vec2) -> Option<Vec2>,
    pub model: &'a Model,
    pub k: Intrinsics,
    pub pose: Pose,
    pub pose_cov: Mat6,
    pub observed: &'a BTreeSet<String>,
    pub seen: Option<&'a Visibility>,
}

/// Attaches the view's keypoints to the model. Each observed model point
/// takes, per pyramid level, the keypoint nearest its projection (within
/// `attach_px` times the level's scale); with faces, each keypoint left is
/// cast onto the visible face its ray meets first (ids `a<first_id>`, ...).
/// Then the same is done in the view's affine simulations
/// ([`AppearanceOptions::tilts`]), whose keypoints attach to the observed
/// points and the new ones alike.
pub fn learn(view: &KnownView, first_id: usize, o: &AppearanceOptions) -> Learned {
    let (kps, descs) = orb::detect_and_describe(view.img, &o.orb);
    let at: Vec<Option<Vec2>> = kps.iter().map(|k| (view.pinhole)(&k.uv)).collect();
    let mut targets: Vec<(String, Vec2)> = view
        .model
        .points
        .iter()
        .filter(|p| view.observed.contains(&p.id))
        .filter_map(|p| Some((p.id.clone(), view.k.project(&view.pose.transform(&p.xyz))?)))
        .collect();
    let mut out = Learned::default();
    let taken = attach(&targets, &kps, &at, &descs, o.attach_px, o, &mut out.descriptors);
    if !view.model.faces.is_empty() {
        let solved = super::klt::SolvedView {
            model: view.model,
            k: view.k,
            pose: view.pose,
            pose_cov: view.pose_cov,
            seen: view.seen,
        };
        for (i, k) in kps.iter().enumerate().filter(|(i, _)| !taken[*i]) {
            let sigma = o.sigma_px * o.orb.scale.powi(k.level as i32);
            let Some(uv) = at[i] else { continue };
            if let Some((xyz, cov)) = super::klt::cast(&solved, &uv, sigma, o.border_px) {
                let id = format!("a{}", first_id + out.new_points.len());
                targets.push((id.clone(), uv));
                let point = ModelPoint { id, xyz, cov: Some(cov), status: Status::New, n_views: 1, angle_deg: None };
                out.new_points.push((point, descs[i]));
            }
        }
    }
    for a in simulated_tilts(&o.tilts, o.longitudes) {
        let (img, to_view) = affine_view(view.img, &a);
        let (kps, descs) = orb::detect_and_describe(&img, &o.orb);
        let at: Vec<Option<Vec2>> = kps.iter().map(|k| (view.pinhole)(&to_view(&k.uv))).collect();
        let tilt = tilt_of(&a);
        attach(&targets, &kps, &at, &descs, o.attach_px * tilt, o, &mut out.descriptors);
    }
    out
}

/// Each target (id, pinhole pixel) takes, per pyramid level, the keypoint
/// (at `at`, pinhole pixels) nearest it within `reach` times the level's
/// scale. Returns which keypoints were taken.
fn attach(
    targets: &[(String, Vec2)],
    kps: &[Keypoint],
    at: &[Option<Vec2>],
    descs: &[Descriptor],
    reach: f64,
    o: &AppearanceOptions,
    out: &mut Vec<(String, Descriptor)>,
) -> Vec<bool> {
    let mut taken = vec![false; kps.len()];
    for (id, uv) in targets {
        let mut nearest: Vec<Option<(f64, usize)>> = vec![None; o.orb.levels];
        for (i, k) in kps.iter().enumerate() {
            let Some(kuv) = at[i] else { continue };
            let d = (kuv - uv).norm();
            if d <= reach * o.orb.scale.powi(k.level as i32) && nearest[k.level].is_none_or(|(b, _)| d < b) {
                nearest[k.level] = Some((d, i));
            }
        }
        for (_, i) in nearest.into_iter().flatten() {
            taken[i] = true;
            out.push((id.clone(), descs[i]));
        }
    }
    taken
}

/// ASIFT's simulated views (Morel and Yu 2009): for each tilt t and each of
/// `longitudes` directions phi in [0, 180), the map that compresses the
/// image by 1 / t along phi, `R(-phi) diag(1 / t, 1) R(phi)`.
fn simulated_tilts(tilts: &[f64], longitudes: usize) -> Vec<nalgebra::Matrix2<f64>> {
    let mut out = Vec::new();
    for &t in tilts.iter().filter(|t| **t > 1.0) {
        for j in 0..longitudes {
            let phi = std::f64::consts::PI * j as f64 / longitudes as f64;
            let r = nalgebra::Rotation2::new(phi).into_inner();
            out.push(r.transpose() * nalgebra::Matrix2::new(1.0 / t, 0.0, 0.0, 1.0) * r);
        }
    }
    out
}

/// The strongest compression of the linear map `a` (1 over its smaller
/// singular value; 1 for none).
fn tilt_of(a: &nalgebra::Matrix2<f64>) -> f64 {
    let s = a.singular_values().min();
    if s > 0.0 {
        (1.0 / s).max(1.0)
    } else {
        1.0
    }
}

/// `img` under the linear map `a` (anti-aliased by a blur of 0.8 sqrt(t^2 - 1)
/// first, t the strongest compression, as ASIFT), on a canvas that holds it
/// all, and the map from the canvas' pixels back to `img`'s.
fn affine_view(img: &Gray, a: &nalgebra::Matrix2<f64>) -> (Gray, impl Fn(&Vec2) -> Vec2) {
    let inv = a.try_inverse().unwrap_or_else(nalgebra::Matrix2::identity);
    let t = tilt_of(a).min(8.0);
    let src = super::image::blur(img, (0.8 * (t * t - 1.0).max(0.0).sqrt()) as f32);
    let (w, h) = (img.w as f64, img.h as f64);
    let corners = [Vec2::new(0.0, 0.0), Vec2::new(w, 0.0), Vec2::new(0.0, h), Vec2::new(w, h)].map(|c| a * c);
    let lo = corners.iter().fold(Vec2::repeat(f64::INFINITY), |m, c| m.inf(c));
    let hi = corners.iter().fold(Vec2::repeat(f64::NEG_INFINITY), |m, c| m.sup(c));
    let (cw, ch) = ((hi.x - lo.x).ceil() as usize, (hi.y - lo.y).ceil() as usize);
    let mut out = Gray::new(cw, ch);
    let back = move |uv: &Vec2| inv * (uv + lo);
    for y in 0..ch {
        for x in 0..cw {
            let p = back(&Vec2::new(x as f64, y as f64));
            let inside = p.x >= 0.0 && p.y >= 0.0 && p.x <= w - 1.0 && p.y <= h - 1.0;
            // outside the frame: the mean grey, which makes no corners
            out.data[y * cw + x] = if inside { src.sample(p.x as f32, p.y as f32) } else { 128.0 };
        }
    }
    (out, back)
}

/// A pose found from nothing: the estimate and the matches it came from
/// (pinhole pixels; the consensus' inliers and outliers both).
#[derive(Clone, Debug)]
pub struct Found {
    pub estimate: PoseEstimate,
    pub matches: Vec<PointCorrespondence>,
    pub keypoints: usize,
}

/// Why a frame found no pose from nothing.
#[derive(Clone, Debug, thiserror::Error)]
pub enum NotFound {
    #[error("the model has no learned appearance (run a frame of known pose with --learn)")]
    NoAppearance,
    #[error("{matches} keypoint matches of {keypoints} keypoints (at least {needed} needed)")]
    TooFewMatches { matches: usize, keypoints: usize, needed: usize },
    #[error("the consensus of {matches} matches: {error}")]
    Solve { matches: usize, error: crate::estimators::PoseError },
    #[error("the consensus of {matches} matches is {status}")]
    Contradicted { matches: usize, status: String },
    #[error("{inliers} inliers of {matches} matches (at least {needed} needed)")]
    TooFewInliers { inliers: usize, matches: usize, needed: usize },
}

/// The learned descriptors by point index ([`orb::match_descriptors`]' form).
pub fn learned_descriptors(model: &Model) -> Vec<(usize, Descriptor)> {
    let mut out = Vec::new();
    for (i, p) in model.points.iter().chain(&model.keypoints).enumerate() {
        if let Some(ds) = model.appearance.get(&p.id) {
            out.extend(ds.iter().map(|d| (i, *d)));
        }
    }
    out
}

/// The frame's pose from its keypoints and the model's appearance alone.
/// `pinhole` maps a keypoint (the frame's own pixels) to the pinhole
/// image, `None` where the lens cannot.
pub fn pose_from_nothing(
    img: &Gray,
    model: &Model,
    learned: &[(usize, Descriptor)],
    k: Intrinsics,
    pinhole: &dyn Fn(&Vec2) -> Option<Vec2>,
    settings: (&RobustOptions, &SolveOptions),
    o: &AppearanceOptions,
) -> Result<Found, NotFound> {
    if learned.is_empty() {
        return Err(NotFound::NoAppearance);
    }
    let (kps, descs) = orb::detect_and_describe(img, &o.orb);
    let matched = orb::match_descriptors(&descs, learned, &o.rule);
    let points: Vec<&ModelPoint> = model.points.iter().chain(&model.keypoints).collect();
    let mut problem = PoseProblem::new(k);
    for (fi, pi, _) in &matched {
        let (kp, p) = (&kps[*fi], points[*pi]);
        let Some(uv) = pinhole(&kp.uv) else { continue };
        problem.points.push(PointCorrespondence {
            id: p.id.clone(),
            xyz: p.xyz,
            uv,
            sigma: o.sigma_px * o.orb.scale.powi(kp.level as i32),
            cov: None,
            model_cov: p.cov,
        });
    }
    let n = problem.points.len();
    if n < o.min_matches {
        return Err(NotFound::TooFewMatches { matches: n, keypoints: kps.len(), needed: o.min_matches });
    }
    let (robust, solve) = settings;
    let sampling = SamplingOptions { refine: o.variant, robust: robust.clone(), ..SamplingOptions::default() };
    let found = estimate_pose_without_initial(&problem, &sampling, solve)
        .map_err(|error| NotFound::Solve { matches: n, error })?;
    let estimate = found.best;
    if !estimate.verdict.is_ok() {
        return Err(NotFound::Contradicted { matches: n, status: estimate.verdict.status() });
    }
    if estimate.n_inliers() < o.min_inliers {
        return Err(NotFound::TooFewInliers { inliers: estimate.n_inliers(), matches: n, needed: o.min_inliers });
    }
    Ok(Found { estimate, matches: problem.points, keypoints: kps.len() })
}

/// The first free number of a new point's id `a<n>` in `model` (a learned
/// model learned again keeps its points' ids).
fn next_new_id(model: &Model) -> usize {
    let ids = model.points.iter().chain(&model.keypoints);
    let n = ids.filter_map(|p| p.id.strip_prefix('a')?.parse::<usize>().ok()).max();
    n.map_or(0, |n| n + 1)
}

/// A frame at a known pose, for its lines' edge contrasts: its image in
/// pinhole pixels, the model, camera, pose and what the pose sees.
pub struct EdgesAt<'a> {
    pub img: &'a Gray,
    pub model: &'a Model,
    pub k: Intrinsics,
    pub pose: &'a Pose,
    pub seen: Option<&'a Visibility>,
}

/// Each visible line's edge contrast at a known pose, by line index: its
/// sites' median (moving edges searched as a tracked frame's last search
/// is, from the pose over the narrower `refine_range`, each edge to its
/// nearest line). A line needs four sites, over two thirds of them on the
/// median's side, or its edge is not one step (a printed border beside
/// it, texture) and it learns nothing.
pub fn line_contrasts(at: &EdgesAt, o: &EdgeOptions) -> Vec<(usize, f64)> {
    let (solve, robust) = (SolveOptions::default(), RobustOptions::default());
    let input = edges::EdgeInput {
        img: at.img,
        model: at.model,
        k: at.k,
        sigma: o.sigma_px,
        points: &[],
        points_measured: false,
        solve: &solve,
        robust: &robust,
    };
    let search = EdgeOptions { range: o.refine_range.min(o.range), ..o.clone() };
    let mut out = Vec::new();
    for ls in edges::track(&input, at.pose, at.seen, &[], &search, true) {
        let c = ls.contrast();
        let same = ls.sites.iter().filter(|s| s.contrast * c > 0.0).count();
        if ls.sites.len() >= 4 && 3 * same > 2 * ls.sites.len() {
            out.push((ls.line, c));
        }
    }
    out
}

/// Learning over a run ([`learn`] on each frame whose pose is `ok`): the
/// descriptors gathered per point (at most `max_per_point`, the first
/// ones), the new keypoints on faces and the lines' edge contrasts
/// ([`line_contrasts`]), for the results' `model.json`.
pub struct Learner {
    o: AppearanceOptions,
    faces: crate::model::visibility::FaceAngles,
    edges: EdgeOptions,
    pub appearance: crate::model::appearance::Appearance,
    pub new_points: Vec<ModelPoint>,
    /// Each line's contrast in the frames learned from, by line id.
    pub contrasts: BTreeMap<String, Vec<f64>>,
    /// Frames learned from.
    pub frames: usize,
    max_per_point: usize,
}

impl Learner {
    pub fn new(o: AppearanceOptions, faces: crate::model::visibility::FaceAngles, edges: EdgeOptions) -> Self {
        Learner {
            o,
            faces,
            edges,
            appearance: Default::default(),
            new_points: Vec::new(),
            contrasts: BTreeMap::new(),
            frames: 0,
            max_per_point: 8,
        }
    }

    /// Frame `f` of `seq`, solved `ok` at `pose` (covariance `cov`): its observed ids
    /// (given, or the front end's matches) and the points learned so far
    /// take its keypoints, and its lines their edge contrasts: those moving
    /// edges measured (`edge_contrast`, by line index, what a tracked run
    /// continues into the next frame), else those found at the pose
    /// ([`line_contrasts`]). A frame whose image cannot be read teaches
    /// nothing and says why.
    pub fn add(
        &mut self,
        seq: &crate::io::sequence::Sequence,
        f: usize,
        pose: &Pose,
        cov: &Mat6,
        edge_contrast: &[(usize, f64)],
    ) -> Result<(), super::Failure> {
        let img = super::read_frame(seq, f, 0.0)?;
        let px = super::LensPixels { k: seq.camera_for(f), lens: seq.lens_for(f) };
        let (k, pinhole) = (px.k, |uv: &Vec2| px.pinhole(uv));
        let mut observed: BTreeSet<String> = seq.frame_observations(f).iter().map(|o| o.id.clone()).collect();
        // the keypoints learned before (the model's and this run's) take
        // descriptors as the observed points do
        let with_keypoints;
        let model = if self.new_points.is_empty() && seq.model.keypoints.is_empty() {
            &seq.model
        } else {
            let mut m = seq.model.clone();
            m.points.extend(seq.model.keypoints.iter().chain(&self.new_points).cloned());
            observed.extend(seq.model.keypoints.iter().chain(&self.new_points).map(|p| p.id.clone()));
            with_keypoints = m;
            &with_keypoints
        };
        let seen = crate::model::visibility::Sight::new(self.faces, f64::INFINITY).at(model, &k, pose);
        let view = KnownView {
            img: &img,
            pinhole: &pinhole,
            model,
            k,
            pose: *pose,
            pose_cov: *cov,
            observed: &observed,
            seen: seen.as_ref(),
        };
        let learned = learn(&view, next_new_id(&seq.model) + self.new_points.len(), &self.o);
        // a new point's own keypoint's descriptor first, then the rest
        let own = learned.new_points.iter().map(|(p, d)| (p.id.clone(), *d));
        for (id, d) in own.chain(learned.descriptors) {
            let v = self.appearance.entry(id).or_default();
            // a near copy of one it has adds time to every match, not information
            if v.len() < self.max_per_point && v.iter().all(|e| e.distance(&d) > self.o.distinct_bits) {
                v.push(d);
            }
        }
        self.new_points.extend(learned.new_points.into_iter().map(|(p, _)| p));
        if !edge_contrast.is_empty() {
            for &(li, c) in edge_contrast {
                self.contrasts.entry(seq.model.lines[li].id.clone()).or_default().push(c);
            }
        } else if !seq.model.lines.is_empty() {
            let pinhole_img =
                (!px.lens.is_pinhole()).then(|| super::UndistortMap::new(k, px.lens, img.w, img.h).apply(&img));
            let at =
                EdgesAt { img: pinhole_img.as_ref().unwrap_or(&img), model: &seq.model, k, pose, seen: seen.as_ref() };
            for (li, c) in line_contrasts(&at, &self.edges) {
                self.contrasts.entry(seq.model.lines[li].id.clone()).or_default().push(c);
            }
        }
        self.frames += 1;
        Ok(())
    }

    /// Descriptors learned in all (existing and new points).
    pub fn n_descriptors(&self) -> usize {
        self.appearance.values().map(Vec::len).sum()
    }

    /// Lines that learned a contrast.
    pub fn n_contrasts(&self) -> usize {
        self.contrasts.len()
    }

    /// The learned appearance, new keypoints and contrasts (each line's
    /// median over its frames) into `model` (the run's model, after
    /// extension when it ran).
    pub fn apply(self, model: &mut Model) {
        model.keypoints.extend(self.new_points);
        // a line that had learned its contrast before keeps it
        for (id, mut cs) in self.contrasts {
            cs.sort_by(f64::total_cmp);
            model.contrast.entry(id).or_insert(cs[cs.len() / 2]);
        }
        // a model that had learned before keeps what it had, and takes the
        // new descriptors that differ from those, up to twice a run's cap
        for (id, ds) in self.appearance {
            let v = model.appearance.entry(id).or_default();
            for d in ds {
                if v.len() < 2 * self.max_per_point && v.iter().all(|e| e.distance(&d) > self.o.distinct_bits) {
                    v.push(d);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bright rectangle (200) on a dark field (40), seen at a known pose:
    /// its top and right edges learn +160 (the step, brighter on the
    /// normal's side), the top traversed the other way -160; a line over
    /// the flat field learns nothing, nor does one whose edge changes side
    /// halfway (its sites split between the signs).
    #[test]
    fn lines_learn_their_edge_contrast_at_a_known_pose() {
        let (w, h) = (240usize, 150usize);
        let mut img = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let rect = (60..140).contains(&x) && (40..110).contains(&y);
                let split = if y < 75 { x >= 191 } else { (170..191).contains(&x) };
                img.data[y * w + x] = if rect || split { 200.0 } else { 40.0 };
            }
        }
        let k = Intrinsics::new(w as f64, h as f64, 100.0, 100.0, 120.0, 75.0);
        let at = |u: f64, v: f64| crate::geometry::Vec3::new((u - 120.0) / 100.0, (v - 75.0) / 100.0, 1.0);
        let line =
            |id: &str, a: (f64, f64), b: (f64, f64)| crate::model::ModelLine::exact(id, at(a.0, a.1), at(b.0, b.1));
        let model = Model {
            lines: vec![
                line("top", (70.0, 39.5), (130.0, 39.5)),
                line("top_back", (130.0, 39.5), (70.0, 39.5)),
                line("right", (139.5, 50.0), (139.5, 100.0)),
                line("flat", (70.0, 130.0), (130.0, 130.0)),
                line("split", (190.5, 20.0), (190.5, 130.0)),
            ],
            ..Model::default()
        };
        let pose = Pose::identity();
        let view = EdgesAt { img: &img, model: &model, k, pose: &pose, seen: None };
        let learned: BTreeMap<&str, f64> = line_contrasts(&view, &EdgeOptions::default())
            .into_iter()
            .map(|(l, c)| (model.lines[l].id.as_str(), c))
            .collect();
        let near = |id: &str, c: f64| learned.get(id).is_some_and(|l| (l - c).abs() < 8.0);
        assert!(near("top", 160.0) && near("top_back", -160.0) && near("right", 160.0), "{learned:?}");
        assert_eq!(learned.len(), 3, "{learned:?}");
    }

    /// Each simulated view maps its canvas back onto the frame: a bright
    /// spot's brightest canvas pixel lands within 1.5 px of the spot (the
    /// canvas is sampled at whole pixels, compressed up to 2x), for every
    /// tilt and direction; and the tilts are ASIFT's (t = sqrt 2 and 2).
    #[test]
    fn simulated_views_map_back_onto_the_frame() {
        let (w, h) = (200, 150);
        let mut img = Gray::new(w, h);
        let spot = Vec2::new(120.0, 60.0);
        for y in 0..h {
            for x in 0..w {
                let d2 = (x as f64 - spot.x).powi(2) + (y as f64 - spot.y).powi(2);
                img.data[y * w + x] = 20.0 + 200.0 * (-d2 / 8.0).exp() as f32;
            }
        }
        let o = AppearanceOptions::default();
        let views = simulated_tilts(&o.tilts, o.longitudes);
        assert_eq!(views.len(), 8);
        let tilts: Vec<f64> = views.iter().map(tilt_of).collect();
        assert!(tilts.iter().all(|t| (t - 2f64.sqrt()).abs() < 1e-9 || (t - 2.0).abs() < 1e-9), "{tilts:?}");
        for a in &views {
            let (canvas, back) = affine_view(&img, a);
            let i = (0..canvas.data.len()).max_by(|&i, &j| canvas.data[i].total_cmp(&canvas.data[j])).unwrap();
            let at = back(&Vec2::new((i % canvas.w) as f64, (i / canvas.w) as f64));
            assert!((at - spot).norm() < 1.5, "{a}: the spot maps back to {at}");
        }
    }
}
