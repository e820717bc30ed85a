//! KLT points on the model's visible faces, the second half of ViSP's
//! hybrid tracker (`vpMbGenericTracker` with edges and KLT): corners found
//! inside the faces a solved frame sees are cast onto the faces' planes at
//! that frame's pose (model extension: each point carries its covariance,
//! from the pose's and the corner's), then followed frame to frame by
//! pyramidal Lucas-Kanade, which holds motions far beyond the moving edges'
//! search range. Their correspondences join the moving edges' fits, so the
//! first fit of a frame is pulled to its pose even where the edges lock
//! onto others.

use super::corners::{self, CornerOptions};
use super::image::{Gray, Pyramid};
use super::lk::{self, LkOptions};
use crate::estimators::PointCorrespondence;
use crate::geometry::{Intrinsics, Mat3, Mat6, Pose, Vec2, Vec3, Vec6};
use crate::model::visibility::Visibility;
use crate::model::Model;

/// The KLT part's settings; the corner defaults are `teabox.xml`'s `<klt>`.
#[derive(Clone, Debug, PartialEq)]
pub struct KltOptions {
    pub corners: CornerOptions,
    pub lk: LkOptions,
    /// A point's corner accuracy, pixels. Default 2 (the features front end's).
    pub sigma_px: f64,
    /// Corners are found when fewer points than this are tracked. Default 100.
    pub min_points: usize,
    /// Corners this close to a face's outline, pixels, are left (they may
    /// lie on the background). Default 5 (ViSP's `mask_border`).
    pub border_px: f64,
    /// A model without faces (points only, as the Model House): a corner
    /// within this many pixels of a visible model point's projection at the
    /// solved pose, and twice as far from any other's, follows that point;
    /// one that has since drifted as far from it is dropped. Default 2.5
    /// (pose from nothing's `attach_px`); 0 attaches none.
    pub attach_px: f64,
}

impl Default for KltOptions {
    fn default() -> Self {
        KltOptions {
            corners: CornerOptions { max_corners: 300, quality: 0.015, min_distance: 8.0, ..CornerOptions::default() },
            lk: LkOptions::default(),
            sigma_px: 2.0,
            min_points: 100,
            border_px: 5.0,
            attach_px: 2.5,
        }
    }
}

/// One point on a face: where it was last seen (pinhole pixels), its 3D
/// position and that position's covariance; `landmark`, the model point
/// it follows when the model has no faces (its index).
#[derive(Clone, Debug, PartialEq)]
pub struct FacePoint {
    pub id: usize,
    pub uv: Vec2,
    pub xyz: Vec3,
    pub cov: Mat3,
    pub landmark: Option<usize>,
}

/// A solved frame as the points are cast at it: the model, the camera, the
/// pose and its covariance (the estimators' rotation-and-center
/// parameters), and what the pose sees (`None`: every face).
pub struct SolvedView<'a> {
    pub model: &'a Model,
    pub k: Intrinsics,
    pub pose: Pose,
    pub pose_cov: Mat6,
    pub seen: Option<&'a Visibility>,
}

/// The face points between frames, with the last frame's pyramid.
pub struct FacePoints {
    pub points: Vec<FacePoint>,
    prev: Option<Pyramid>,
    next_id: usize,
    o: KltOptions,
}

impl FacePoints {
    pub fn new(o: KltOptions) -> Self {
        FacePoints { points: Vec::new(), prev: None, next_id: 0, o }
    }

    /// Forgets every point (a failed frame).
    pub fn reset(&mut self) {
        self.points.clear();
        self.prev = None;
    }

    /// The points followed into `img` (those lost, or failing the
    /// forward-backward check, dropped); `img` becomes the last frame.
    pub fn track(&mut self, img: &Gray) {
        let next = Pyramid::new(img, self.o.lk.levels);
        if let Some(prev) = &self.prev {
            let from: Vec<Vec2> = self.points.iter().map(|p| p.uv).collect();
            let mut to = lk::track(prev, &next, &from, &self.o.lk);
            corners::settle(&next, &mut to, self.o.corners.subpix_radius);
            let mut kept = Vec::with_capacity(self.points.len());
            for (p, q) in self.points.drain(..).zip(to) {
                if let Some(uv) = q {
                    kept.push(FacePoint { uv, ..p });
                }
            }
            self.points = kept;
        } else {
            self.points.clear();
        }
        self.prev = Some(next);
    }

    /// The points as correspondences, their 3D covariance as the model's.
    pub fn correspondences(&self) -> Vec<PointCorrespondence> {
        self.points
            .iter()
            .map(|p| PointCorrespondence {
                id: format!("k{}", p.id),
                xyz: p.xyz,
                uv: p.uv,
                sigma: self.o.sigma_px,
                model_cov: Some(p.cov),
                cov: None,
            })
            .collect()
    }

    /// The points following a model point (a model without faces) that
    /// `weights` (theirs, in [`FacePoints::correspondences`]' order) keep:
    /// (model point id, point id, pinhole pixel), as the features front end
    /// reports its matches.
    pub fn followed(&self, weights: &[f64], model: &Model) -> Vec<(String, String, Vec2)> {
        let kept = self.points.iter().zip(weights).filter(|(_, w)| **w > 0.0);
        kept.filter_map(|(p, _)| {
            let m = model.points.get(p.landmark?)?;
            Some((m.id.clone(), format!("k{}", p.id), p.uv))
        })
        .collect()
    }

    /// After a solved frame (`view`): keeps the points `keep` says, and
    /// when fewer than `min_points` are left, finds corners in `img` away
    /// from them and casts each onto the nearest visible face it lies
    /// inside (by more than `border_px`). A model without faces has its
    /// points followed instead ([`KltOptions::attach_px`]): the corners
    /// that lie on a model point's projection take its position, and a
    /// followed point that has drifted off its model point's projection is
    /// dropped, so that LK's drift, which builds up frame on frame, stays
    /// under `attach_px` (a fresh corner takes the point up again).
    pub fn renew(&mut self, img: &Gray, view: &SolvedView, keep: &[bool]) {
        let mut i = 0;
        self.points.retain(|_| {
            i += 1;
            keep.get(i - 1).copied().unwrap_or(true)
        });
        let faceless = view.model.faces.is_empty();
        if faceless {
            let reach = self.o.attach_px;
            self.points.retain(|p| project_point(view, &p.xyz).is_some_and(|q| (q - p.uv).norm() <= reach));
        }
        if self.points.len() >= self.o.min_points || (faceless && self.o.attach_px <= 0.0) {
            return;
        }
        let occupied: Vec<Vec2> = self.points.iter().map(|p| p.uv).collect();
        let found = corners::detect(img, &self.o.corners, &occupied);
        if faceless {
            let att = attach(view, &found, &self.points, self.o.attach_px);
            for (uv, landmark) in att {
                let m = &view.model.points[landmark];
                let cov = m.cov.unwrap_or_else(Mat3::zeros);
                let p = FacePoint { id: self.next_id, uv, xyz: m.xyz, cov, landmark: Some(landmark) };
                self.points.push(p);
                self.next_id += 1;
            }
            return;
        }
        for uv in found {
            if let Some((xyz, cov)) = cast(view, &uv, self.o.sigma_px, self.o.border_px) {
                self.points.push(FacePoint { id: self.next_id, uv, xyz, cov, landmark: None });
                self.next_id += 1;
            }
        }
    }
}

/// Where the view's pose projects a model position (pinhole pixels), if in front of it.
fn project_point(view: &SolvedView, xyz: &Vec3) -> Option<Vec2> {
    view.k.project(&view.pose.transform(xyz))
}

/// The corners that lie on a visible model point's projection: within
/// `reach` of it, and no other point's projection within twice that (a
/// corner between two points follows neither); each model point taken
/// once, and none already followed by one of `followed`.
fn attach(view: &SolvedView, corners: &[Vec2], followed: &[FacePoint], reach: f64) -> Vec<(Vec2, usize)> {
    let mut taken: Vec<bool> = vec![false; view.model.points.len()];
    for p in followed {
        if let Some(t) = p.landmark.and_then(|l| taken.get_mut(l)) {
            *t = true;
        }
    }
    let seen = |i: usize| view.seen.is_none_or(|s| s.points.get(i).copied().unwrap_or(true));
    let projected: Vec<(usize, Vec2)> = (0..view.model.points.len())
        .filter(|i| seen(*i))
        .filter_map(|i| project_point(view, &view.model.points[i].xyz).map(|q| (i, q)))
        .collect();
    let mut out = Vec::new();
    for uv in corners {
        let mut near = projected.iter().filter(|(_, q)| (q - uv).norm() < 2.0 * reach);
        let (Some((i, q)), None) = (near.next(), near.next()) else { continue };
        if (q - uv).norm() <= reach && !taken[*i] {
            taken[*i] = true;
            out.push((*uv, *i));
        }
    }
    out
}

/// Where the ray of pinhole pixel `uv` at the view's pose first meets a
/// visible face (at least `border_px` inside its outline), and that point's
/// covariance from the pose's and the pixel's (`sigma_px`), by central
/// differences.
pub(crate) fn cast(view: &SolvedView, uv: &Vec2, sigma_px: f64, border_px: f64) -> Option<(Vec3, Mat3)> {
    let (model, k, pose, seen) = (view.model, &view.k, &view.pose, view.seen);
    let hit = |pose: &Pose, uv: &Vec2| -> Option<(usize, Vec3)> {
        let c = pose.center();
        let r = pose.rotation.inverse() * (k.k_inv() * Vec3::new(uv.x, uv.y, 1.0));
        let mut best: Option<(f64, usize, Vec3)> = None;
        for (fi, f) in model.faces.iter().enumerate() {
            if seen.is_some_and(|s| !s.faces.get(fi).copied().unwrap_or(true)) {
                continue;
            }
            let Some(n) = f.normal() else { continue };
            let denom = n.dot(&r);
            if denom.abs() < 1e-12 {
                continue;
            }
            let t = n.dot(&(f.vertices[0] - c)) / denom;
            if t <= 0.0 || best.is_some_and(|(bt, _, _)| bt <= t) {
                continue;
            }
            let x = c + r * t;
            if crate::model::visibility::inside_face(f, &n, &x) {
                best = Some((t, fi, x));
            }
        }
        best.map(|(_, fi, x)| (fi, x))
    };
    let (face, x) = hit(pose, uv)?;
    // far enough inside its face's outline in the image
    let f = &model.faces[face];
    let m = f.vertices.len();
    let projected: Vec<Vec2> = f.vertices.iter().filter_map(|v| k.project(&pose.transform(v))).collect();
    if projected.len() < m {
        return None;
    }
    let near_edge = (0..m).any(|i| {
        let side = crate::geometry::Segment::new(projected[i], projected[(i + 1) % m]);
        super::edges::segment_distance(&side, uv) < border_px
    });
    if near_edge {
        return None;
    }
    // the point's covariance: through the same face, by central differences
    let on_face = |p: &Pose, q: &Vec2| hit(p, q).filter(|(fi, _)| *fi == face).map(|(_, x)| x);
    let mut jp = nalgebra::Matrix3x6::<f64>::zeros();
    for j in 0..6 {
        let h = 1e-6;
        let mut d = Vec6::zeros();
        d[j] = h;
        let (a, b) = (on_face(&pose.perturbed(&d), uv)?, on_face(&pose.perturbed(&-d), uv)?);
        jp.set_column(j, &((a - b) / (2.0 * h)));
    }
    let mut ju = nalgebra::Matrix3x2::<f64>::zeros();
    for j in 0..2 {
        let h = 1e-3;
        let mut d = Vec2::zeros();
        d[j] = h;
        let (a, b) = (on_face(pose, &(uv + d))?, on_face(pose, &(uv - d))?);
        ju.set_column(j, &((a - b) / (2.0 * h)));
    }
    let cov = jp * view.pose_cov * jp.transpose() + ju * ju.transpose() * (sigma_px * sigma_px);
    Some((x, cov))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ModelFace, ModelPoint};

    /// Without faces, a corner follows the model point it lies on: within
    /// `reach` (2.5 px) of its projection and no other's within twice that.
    /// Points A, B and C project to (300, 240), (400, 240) and (404, 240)
    /// (depth 5, f 500): a corner 1 px from A follows A; one between B and
    /// C (2 px from each) follows neither; one 3 px from A, none; a second
    /// corner on A does not take it again, nor does one on a point already
    /// followed.
    #[test]
    fn a_corner_follows_the_model_point_it_lies_on() {
        let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
        let at = |u: f64| Vec3::new((u - 320.0) * 5.0 / 500.0, 0.0, 5.0);
        let point = |id: &str, u: f64| ModelPoint {
            id: id.into(),
            xyz: at(u),
            cov: None,
            status: crate::model::Status::Model,
            n_views: 0,
            angle_deg: None,
        };
        let model = Model { points: vec![point("a", 300.0), point("b", 400.0), point("c", 404.0)], ..Model::default() };
        let view = SolvedView { model: &model, k, pose: Pose::identity(), pose_cov: Mat6::zeros(), seen: None };
        let c = |u: f64| Vec2::new(u, 240.0);
        let got = attach(&view, &[c(301.0), c(402.0), c(303.0), c(300.5)], &[], 2.5);
        assert_eq!(got, vec![(c(301.0), 0)], "{got:?}");
        // B already followed: a corner on B does not take it again (reach
        // 1.5, so that C, 4 px off, is beyond twice the reach); at 2.5 a
        // corner on C is within twice the reach of B's projection
        let followed = [FacePoint { id: 0, uv: c(400.0), xyz: at(400.0), cov: Mat3::zeros(), landmark: Some(1) }];
        assert!(attach(&view, &[c(400.2)], &followed, 1.5).is_empty(), "B is taken");
        assert_eq!(attach(&view, &[c(404.0)], &followed, 1.5), vec![(c(404.0), 2)]);
        assert!(attach(&view, &[c(404.0)], &followed, 2.5).is_empty(), "B's projection is within 5 px of C's");
    }

    /// A face of the plane z = 5 seen head on: a corner's ray meets it
    /// where the pixel back-projects at depth 5, and its covariance along
    /// the plane is the pixel's noise at that depth ((5 / f)^2 sigma^2) with
    /// an exact pose; off the plane (along z) it is 0. A pixel outside the
    /// face, or within `border_px` of its outline, casts nothing.
    #[test]
    fn a_corner_is_cast_onto_its_face_with_its_covariance() {
        let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
        let pose = Pose::identity();
        let face = ModelFace {
            id: "f".into(),
            vertices: vec![
                Vec3::new(-1.0, -1.0, 5.0),
                Vec3::new(-1.0, 1.0, 5.0),
                Vec3::new(1.0, 1.0, 5.0),
                Vec3::new(1.0, -1.0, 5.0),
            ],
        };
        let model = Model { faces: vec![face], ..Model::default() };
        let view = SolvedView { model: &model, k, pose, pose_cov: Mat6::zeros(), seen: None };
        let uv = Vec2::new(350.0, 260.0);
        let (x, cov) = cast(&view, &uv, 2.0, 5.0).expect("a hit");
        let expect = k.backproject(&uv, 5.0);
        assert!((x - expect).norm() < 1e-9, "{x} against {expect}");
        let along = (5.0 / 500.0f64 * 2.0).powi(2);
        assert!((cov[(0, 0)] / along - 1.0).abs() < 1e-4 && (cov[(1, 1)] / along - 1.0).abs() < 1e-4, "{cov}");
        assert!(cov[(2, 2)].abs() < 1e-12, "{cov}");
        // the face spans x in [220, 420] px: 430 is outside, 417 within 5 px of its side
        assert!(cast(&view, &Vec2::new(430.0, 240.0), 2.0, 5.0).is_none());
        assert!(cast(&view, &Vec2::new(417.0, 240.0), 2.0, 5.0).is_none());
    }
}
