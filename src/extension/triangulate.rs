//! Section 4.3: a point seen in n >= 2 frames. Step 1, the pseudo-
//! intersection of the projection rays (eq. 4.11, linear); step 2, the
//! image-space refinement (eqs. 4.12-4.15) weighted by the image noise and
//! each frame's pose covariance, solved as the best linear unbiased
//! estimate (eq. C.2) with its 3x3 covariance (eq. C.3). Where the thesis
//! holds the depth denominator fixed, we use the exact Jacobian, as in the
//! pose solver.

use crate::geometry::{Intrinsics, Mat3, Mat6, Pose, Vec2, Vec3};
use nalgebra::{Matrix2, Matrix2x3, Matrix2x6};
use thiserror::Error;

/// One frame's view of the point.
#[derive(Clone, Debug)]
pub struct View {
    pub camera: Intrinsics,
    pub pose: Pose,
    /// The pose covariance over (world rotation, center), as the estimators
    /// give it, shared by the frame's views (one 6x6 a frame, not a view);
    /// `None` for an exact pose.
    pub pose_cov: Option<std::sync::Arc<Mat6>>,
    pub uv: Vec2,
    /// Image noise, pixels.
    pub sigma: f64,
    /// The full image covariance when it is not `sigma^2 I` (an undistorted
    /// measurement: `sigma^2 J J^T`).
    pub cov: Option<Matrix2<f64>>,
    /// The frame's pose error shared with the other frames through the
    /// model: per model point `(id, S, Lambda)` with `d pose = S d X`
    /// ([`crate::estimators::model_point_sensitivity`]) and the point's
    /// covariance. `None`: the pose errors of the views are independent.
    pub model_terms: Option<ModelTerms>,
}

/// The model points' shares of one frame's pose error, shared by its views.
pub type ModelTerms = std::sync::Arc<Vec<(String, nalgebra::Matrix6x3<f64>, Mat3)>>;

/// Gates and iteration cap, with their defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct TriangulationOptions {
    /// The widest angle between two of the rays must reach this. Default 1 degree.
    pub min_angle_deg: f64,
    /// The refined point's RMS residual, in units of each view's combined
    /// sigma, must stay below this. Default 3.
    pub max_normalized_rms: f64,
    /// Gauss-Newton iterations of step 2 at most. Default 10.
    pub max_iterations: usize,
    /// The point's largest standard deviation over its distance from the
    /// nearest camera must stay below this: a point the views barely fix
    /// (poor poses, rays nearly parallel) stays out. Default 0.05.
    pub max_relative_sigma: f64,
}

impl Default for TriangulationOptions {
    fn default() -> Self {
        TriangulationOptions {
            min_angle_deg: 1.0,
            max_normalized_rms: 3.0,
            max_iterations: 10,
            max_relative_sigma: 0.05,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Triangulated {
    pub xyz: Vec3,
    /// Covariance, model units squared (eq. C.3).
    pub cov: Mat3,
    /// The widest angle between two rays, degrees.
    pub angle_deg: f64,
    /// RMS of the views' residuals in units of their combined sigma.
    pub normalized_rms: f64,
    pub n_views: usize,
    /// How the point moves with the errors of the model points behind the
    /// views' poses, to first order: `d xyz = sum gain_j d X_j` (empty
    /// without model terms). A model point refined by its own views is
    /// correlated with its given position through this.
    pub model_gain: Vec<(String, Mat3)>,
}

#[derive(Clone, Debug, Error, PartialEq)]
pub enum TriangulationError {
    #[error("{n} view(s): at least 2 are needed")]
    TooFewViews { n: usize },
    #[error("rays at most {deg:.3} degrees apart: too small a baseline")]
    SmallAngle { deg: f64 },
    #[error("the point falls behind a camera")]
    Behind,
    #[error("the rays do not determine the point")]
    Singular,
    #[error("normalized RMS residual {rms:.2} beyond the gate")]
    Residual { rms: f64 },
    #[error("standard deviation {rel:.3} of the distance from the cameras: too uncertain")]
    Uncertain { rel: f64 },
}

/// Step 1 (eq. 4.11): the point nearest to all the rays, by linear least
/// squares: `sum (I - r r^T)` over the world-frame unit rays `r` through the centers.
pub fn pseudo_intersection(views: &[View]) -> Option<Vec3> {
    let (mut a, mut b) = (Mat3::zeros(), Vec3::zeros());
    for v in views {
        let r = (v.pose.rotation.inverse() * v.camera.ray(&v.uv)).normalize();
        let p = Mat3::identity() - r * r.transpose();
        let c = v.pose.center();
        a += p;
        b += p * c;
    }
    a.try_inverse().map(|ai| ai * b).filter(|x| x.iter().all(|v| v.is_finite()))
}

fn widest_angle_deg(views: &[View], x: &Vec3) -> f64 {
    let dirs: Vec<Vec3> = views.iter().map(|v| (x - v.pose.center()).normalize()).collect();
    let mut best = 0.0f64;
    for i in 0..dirs.len() {
        for j in i + 1..dirs.len() {
            best = best.max(dirs[i].dot(&dirs[j]).clamp(-1.0, 1.0).acos());
        }
    }
    best.to_degrees()
}

/// Residual, its 2x3 Jacobian in the point and the whitening `L^-1` of its
/// 2x2 covariance `s^2 I + J_pose Lambda_pose J_pose^T` (eqs. 4.14-4.15).
fn linearize(v: &View, x: &Vec3) -> Option<(Vec2, Matrix2x3<f64>, Matrix2<f64>)> {
    linearize_with_pose(v, x).map(|(d, jx, li, _)| (d, jx, li))
}

/// Residual, point Jacobian, whitening and pose Jacobian of one view.
type Linearized = (Vec2, Matrix2x3<f64>, Matrix2<f64>, Matrix2x6<f64>);

/// As [`linearize`], with the residual's pose Jacobian too.
fn linearize_with_pose(v: &View, x: &Vec3) -> Option<Linearized> {
    let proj = crate::estimators::residuals::PointProjection::new(&v.camera, &v.pose.matrix(), &v.pose.center(), x)?;
    let (uv, jx, jpose) = (proj.uv, proj.d_world, proj.d_pose);
    let mut cov = v.cov.unwrap_or_else(|| Matrix2::identity() * (v.sigma * v.sigma));
    if let Some(pc) = &v.pose_cov {
        cov += jpose * **pc * jpose.transpose();
    }
    let li = cov.cholesky()?.l().try_inverse()?;
    Some((uv - v.uv, jx, li, jpose))
}

/// Steps 1 and 2 of section 4.3, with the angle and residual gates.
pub fn triangulate(views: &[View], opts: &TriangulationOptions) -> Result<Triangulated, TriangulationError> {
    if views.len() < 2 {
        return Err(TriangulationError::TooFewViews { n: views.len() });
    }
    let mut x = pseudo_intersection(views).ok_or(TriangulationError::Singular)?;
    let angle = widest_angle_deg(views, &x);
    if angle.is_nan() || angle < opts.min_angle_deg {
        return Err(TriangulationError::SmallAngle { deg: angle });
    }
    let mut info = Mat3::zeros();
    for _ in 0..opts.max_iterations.max(1) {
        let (mut a, mut g) = (Mat3::zeros(), Vec3::zeros());
        for v in views {
            let (d, jx, li) = linearize(v, &x).ok_or(TriangulationError::Behind)?;
            let (wd, wj) = (li * d, li * jx);
            a += wj.transpose() * wj;
            g += wj.transpose() * wd;
        }
        let step = -(a.cholesky().ok_or(TriangulationError::Singular)?.solve(&g));
        x += step;
        info = a;
        if step.norm() <= 1e-12 * (1.0 + x.norm()) {
            break;
        }
    }
    // the covariance and residual at the final point (eq. C.3)
    let (mut a, mut e2) = (Mat3::zeros(), 0.0);
    for v in views {
        let (d, jx, li) = linearize(v, &x).ok_or(TriangulationError::Behind)?;
        let wj = li * jx;
        a += wj.transpose() * wj;
        e2 += (li * d).norm_squared();
    }
    if a.iter().all(|v| v.is_finite()) {
        info = a;
    }
    let mut cov = info.cholesky().ok_or(TriangulationError::Singular)?.inverse();
    let mut model_gain = Vec::new();
    if let Some((extra, sums)) = shared_model_term(views, &x) {
        // the views' pose errors share the model's: their cross terms,
        // which the independent weighting leaves out, added back (the
        // estimator stays the same; its covariance becomes honest)
        model_gain = sums.into_iter().map(|(id, sa)| (id, -(cov * sa))).collect();
        let full = cov + cov * extra * cov;
        if full.symmetric_eigenvalues().min() > 0.0 {
            cov = (full + full.transpose()) * 0.5;
        }
    }
    let normalized_rms = (e2 / (2 * views.len()) as f64).sqrt();
    if normalized_rms > opts.max_normalized_rms {
        return Err(TriangulationError::Residual { rms: normalized_rms });
    }
    let nearest = views.iter().map(|v| (v.pose.center() - x).norm()).fold(f64::INFINITY, f64::min);
    let rel = cov.symmetric_eigenvalues().max().max(0.0).sqrt() / nearest;
    if rel.is_nan() || rel > opts.max_relative_sigma {
        return Err(TriangulationError::Uncertain { rel });
    }
    Ok(Triangulated { xyz: x, cov, angle_deg: angle, normalized_rms, n_views: views.len(), model_gain })
}

/// One point's triangulation kept as running sums, for sequential model
/// extension (past the thesis' fusion of per-batch triangulations, whose
/// short baselines bias each batch and whose covariances then do not
/// describe it). The Gauss-Newton normal equations of step 2 over all the
/// views so far, `H = sum J^T W J`, `g = sum J^T W r` and `e = sum r^T W r`
/// at a linearization point, with the shared-model sums of the covariance;
/// adding views adds their terms. The estimate is the minimizer of the
/// linearized problem, and the sums are rebuilt at the estimate (from all
/// views: rare, as a converging point stops moving) whenever it moves so
/// far from the linearization point `x0` that a view's residual misses
/// more than 1 % of the image noise, `f |x - x0|^2 / (2 z^2)` (z the
/// distance from the nearest camera), which would move the estimate by
/// more than about 1 % of its standard deviation. So the
/// estimate after any view is batch [`triangulate`]'s over the views so far
/// at a constant cost per view, as the recursive estimators of monocular
/// SLAM keep their landmarks. The angle gate uses the measured rays (the two
/// most divergent so far), which need no estimate.
#[derive(Clone, Debug, Default)]
pub struct RunningPoint {
    /// Views summed so far (a prefix of the views given).
    n: usize,
    lin: Option<Vec3>,
    h: Mat3,
    g: Vec3,
    e: f64,
    /// Per model point: (sum A, sum A Lambda A^T, Lambda), as in `shared_model_term`.
    model: std::collections::BTreeMap<String, (Mat3, Mat3, Mat3)>,
    /// The two most divergent world rays so far.
    rays: Option<(Vec3, Vec3)>,
    /// Distance of the nearest camera center from the linearization point,
    /// and the views' largest focal length and smallest pixel sigma.
    nearest: f64,
    focal: f64,
    pixel_sigma: f64,
    /// How often the sums were rebuilt, and how many view terms were
    /// computed in all (the work done, for the cost-per-frame checks).
    pub rebuilds: usize,
    pub terms: usize,
}

impl RunningPoint {
    pub fn views(&self) -> usize {
        self.n
    }

    /// Adds `vs[self.views()..]` (the views given are the same list, grown).
    pub fn fold(&mut self, vs: &[(usize, View)]) {
        for (_, v) in &vs[self.n.min(vs.len())..] {
            let r = (v.pose.rotation.inverse() * v.camera.ray(&v.uv)).normalize();
            self.rays = Some(match self.rays {
                None => (r, r),
                Some((a, b)) => {
                    let (ab, ar, br) = (a.dot(&b), a.dot(&r), b.dot(&r));
                    if ar < ab && ar <= br {
                        (a, r)
                    } else if br < ab {
                        (r, b)
                    } else {
                        (a, b)
                    }
                }
            });
            if let Some(x) = self.lin {
                if !self.add_view(v, &x) {
                    // behind a camera at the running estimate: start again from all views
                    self.lin = None;
                }
            }
        }
        self.n = vs.len();
    }

    fn add_view(&mut self, v: &View, x: &Vec3) -> bool {
        self.terms += 1;
        self.focal = self.focal.max(v.camera.focal());
        let s = v.cov.map_or(v.sigma, |c| c.symmetric_eigenvalues().min().max(0.0).sqrt());
        self.pixel_sigma = if self.pixel_sigma > 0.0 { self.pixel_sigma.min(s) } else { s };
        let Some((d, jx, li, jpose)) = linearize_with_pose(v, x) else { return false };
        let (wd, wj) = (li * d, li * jx);
        self.h += wj.transpose() * wj;
        self.g += wj.transpose() * wd;
        self.e += wd.norm_squared();
        self.nearest = self.nearest.min((v.pose.center() - x).norm());
        if let Some(terms) = &v.model_terms {
            let gp = wj.transpose() * (li * jpose);
            for (id, s, lam) in terms.iter() {
                let a = gp * s;
                let e = self.model.entry(id.clone()).or_insert((Mat3::zeros(), Mat3::zeros(), *lam));
                e.0 += a;
                e.1 += a * lam * a.transpose();
            }
        }
        true
    }

    fn rebuild(&mut self, vs: &[(usize, View)], x: &Vec3) -> Result<(), TriangulationError> {
        (self.h, self.g, self.e, self.nearest) = (Mat3::zeros(), Vec3::zeros(), 0.0, f64::INFINITY);
        self.model.clear();
        self.lin = Some(*x);
        self.rebuilds += 1;
        for (_, v) in &vs[..self.n] {
            if !self.add_view(v, x) {
                self.lin = None;
                return Err(TriangulationError::Behind);
            }
        }
        Ok(())
    }

    /// The widest angle between the measured rays so far, degrees.
    pub fn angle_deg(&self) -> f64 {
        self.rays.map_or(0.0, |(a, b)| a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees())
    }

    /// The point from the views summed so far, with [`triangulate`]'s gates.
    pub fn solve(
        &mut self,
        vs: &[(usize, View)],
        opts: &TriangulationOptions,
    ) -> Result<Triangulated, TriangulationError> {
        if self.n < 2 {
            return Err(TriangulationError::TooFewViews { n: self.n });
        }
        let angle = self.angle_deg();
        if angle.is_nan() || angle < opts.min_angle_deg {
            return Err(TriangulationError::SmallAngle { deg: angle });
        }
        if self.lin.is_none() {
            let views: Vec<View> = vs[..self.n].iter().map(|(_, v)| v.clone()).collect();
            let x0 = pseudo_intersection(&views).ok_or(TriangulationError::Singular)?;
            self.rebuild(vs, &x0)?;
        }
        let mut dx = Vec3::zeros();
        for _ in 0..opts.max_iterations.max(1) {
            let lin = self.lin.ok_or(TriangulationError::Singular)?;
            dx = -(self.h.cholesky().ok_or(TriangulationError::Singular)?.solve(&self.g));
            if !dx.iter().all(|v| v.is_finite()) {
                return Err(TriangulationError::Singular);
            }
            // a view's residual misses its second-order term, about
            // f |dx|^2 / (2 z^2) px (z the distance from the nearest
            // camera): kept under 1 % of the image noise, where it moves
            // the estimate by under 1 % of its standard deviation
            let tol = self.nearest * (0.02 * self.pixel_sigma / self.focal.max(1e-300)).sqrt();
            if dx.norm() <= tol {
                break;
            }
            self.rebuild(vs, &(lin + dx))?;
            dx = Vec3::zeros();
        }
        let x = self.lin.ok_or(TriangulationError::Singular)? + dx;
        let mut cov = self.h.cholesky().ok_or(TriangulationError::Singular)?.inverse();
        let mut model_gain = Vec::new();
        if !self.model.is_empty() {
            let extra: Mat3 = self.model.values().map(|(sa, sala, lam)| sa * lam * sa.transpose() - sala).sum();
            model_gain = self.model.iter().map(|(id, (sa, _, _))| (id.clone(), -(cov * sa))).collect();
            let full = cov + cov * extra * cov;
            if full.symmetric_eigenvalues().min() > 0.0 {
                cov = (full + full.transpose()) * 0.5;
            }
        }
        // the linearized residual at x: e + 2 g^T dx + dx^T H dx
        let chi2 = (self.e + 2.0 * self.g.dot(&dx) + dx.dot(&(self.h * dx))).max(0.0);
        let normalized_rms = (chi2 / (2 * self.n) as f64).sqrt();
        if normalized_rms > opts.max_normalized_rms {
            return Err(TriangulationError::Residual { rms: normalized_rms });
        }
        let rel = cov.symmetric_eigenvalues().max().max(0.0).sqrt() / self.nearest;
        if rel.is_nan() || rel > opts.max_relative_sigma {
            return Err(TriangulationError::Uncertain { rel });
        }
        Ok(Triangulated { xyz: x, cov, angle_deg: angle, normalized_rms, n_views: self.n, model_gain })
    }
}

/// `sum_id [(sum_k A_k) Lambda (sum_k A_k)^T - sum_k A_k Lambda A_k^T]` with
/// `A_k = (L^-1 G_k)^T (L^-1 P_k) S_k,id`: the covariance between views that
/// a model point's error causes through their poses. `None` when no view
/// carries model terms. Also each model point's `sum_k A_k` (the point's
/// error is `-H^-1 sum_j (sum_k A_k,j) d X_j`).
fn shared_model_term(views: &[View], x: &Vec3) -> Option<(Mat3, Vec<(String, Mat3)>)> {
    use std::collections::BTreeMap;
    let mut per_id: BTreeMap<&str, (Mat3, Mat3, Mat3)> = BTreeMap::new(); // (sum A, sum A L A^T, Lambda)
    let mut any = false;
    for v in views {
        let Some(terms) = &v.model_terms else { continue };
        let (_, jx, li, jpose) = linearize_with_pose(v, x)?;
        let (gw, pw) = (li * jx, li * jpose);
        let gp = gw.transpose() * pw; // 3x6
        for (id, s, lam) in terms.iter() {
            let a = gp * s;
            let e = per_id.entry(id.as_str()).or_insert((Mat3::zeros(), Mat3::zeros(), *lam));
            e.0 += a;
            e.1 += a * lam * a.transpose();
            any = true;
        }
    }
    if !any {
        return None;
    }
    let extra = per_id.values().map(|(sa, sala, lam)| sa * lam * sa.transpose() - sala).sum();
    Some((extra, per_id.into_iter().map(|(id, (sa, _, _))| (id.to_string(), sa)).collect()))
}

/// Two estimates of one point with correlated errors, `cross = Cov(e1, e2)`:
/// the best linear unbiased combination `p1 + K (q - p1)`, `K = (C1 - X)
/// (C1 + C2 - X - X^T)^-1`. With `cross` zero it is eqs. 4.16-4.17.
pub fn fuse_correlated(p1: &Vec3, cov1: &Mat3, q: &Vec3, cov_q: &Mat3, cross: &Mat3) -> Option<(Vec3, Mat3)> {
    let s = cov1 + cov_q - cross - cross.transpose();
    let k = (cov1 - cross) * s.cholesky()?.inverse();
    let cov = cov1 - k * (cov1 - cross).transpose();
    let cov = (cov + cov.transpose()) * 0.5;
    (cov.symmetric_eigenvalues().min() > 0.0).then(|| (p1 + k * (q - p1), cov))
}

/// Eqs. 4.16-4.17: two estimates of one point fused by their covariances.
pub fn fuse(p1: &Vec3, cov1: &Mat3, q: &Vec3, cov_q: &Mat3) -> Option<(Vec3, Mat3)> {
    let (i1, iq) = (cov1.cholesky()?.inverse(), cov_q.cholesky()?.inverse());
    let cov = (i1 + iq).cholesky()?.inverse();
    Some((cov * (i1 * p1 + iq * q), cov))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec6;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn cameras() -> Vec<Pose> {
        (0..4)
            .map(|i| Pose::look_at(&Vec3::new(-1.5 + i as f64, -6.0, 0.5), &Vec3::new(0.0, 0.0, 0.5), &Vec3::z()))
            .collect()
    }

    #[test]
    fn exact_views_give_the_point() {
        let k = Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0);
        let x = Vec3::new(0.3, 0.5, 1.1);
        let views: Vec<View> = cameras()
            .into_iter()
            .map(|p| View {
                camera: k,
                pose: p,
                pose_cov: None,
                uv: k.project(&p.transform(&x)).unwrap(),
                sigma: 1.0,
                cov: None,
                model_terms: None,
            })
            .collect();
        assert!((pseudo_intersection(&views).unwrap() - x).norm() < 1e-9);
        let t = triangulate(&views, &TriangulationOptions::default()).unwrap();
        assert!((t.xyz - x).norm() < 1e-9 && t.normalized_rms < 1e-6 && t.angle_deg > 10.0);
        let two = triangulate(&views[..1], &TriangulationOptions::default());
        assert_eq!(two.unwrap_err(), TriangulationError::TooFewViews { n: 1 });
        // one camera twice: no baseline
        let same = vec![views[0].clone(), views[0].clone()];
        assert!(matches!(
            triangulate(&same, &TriangulationOptions::default()),
            Err(TriangulationError::SmallAngle { .. })
        ));
    }

    /// The covariance is honest: with image noise and pose noise drawn from
    /// the covariances the views state, the mean normalized estimation
    /// error squared is 3 (the point's dof); 2000 trials put its standard
    /// error near 0.06, so 15 % is a wide but real bound.
    #[test]
    fn covariance_is_consistent_with_image_and_pose_noise() {
        let k = Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0);
        let x = Vec3::new(0.3, 0.5, 1.1);
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let n01 = Normal::new(0.0, 1.0).unwrap();
        let pose_sd = Vec6::new(0.002, 0.002, 0.002, 0.02, 0.02, 0.02);
        let pose_cov = Mat6::from_diagonal(&pose_sd.component_mul(&pose_sd));
        let (mut nees, trials) = (0.0, 2000);
        for _ in 0..trials {
            let views: Vec<View> = cameras()
                .into_iter()
                .map(|truth| {
                    // the estimate the view carries is the truth moved by its stated noise
                    let est = truth.perturbed(&pose_sd.map(|s| s * n01.sample(&mut rng)));
                    let uv = k.project(&truth.transform(&x)).unwrap()
                        + Vec2::new(n01.sample(&mut rng), n01.sample(&mut rng));
                    View {
                        camera: k,
                        pose: est,
                        pose_cov: Some(std::sync::Arc::new(pose_cov)),
                        uv,
                        sigma: 1.0,
                        cov: None,
                        model_terms: None,
                    }
                })
                .collect();
            let t = triangulate(&views, &TriangulationOptions::default()).unwrap();
            let e = t.xyz - x;
            nees += (e.transpose() * t.cov.try_inverse().unwrap() * e)[(0, 0)];
        }
        let mean = nees / trials as f64;
        eprintln!("mean NEES over {trials} trials: {mean:.3}");
        assert!((mean - 3.0).abs() < 0.15 * 3.0, "mean NEES {mean}");
    }

    #[test]
    fn fusion_is_the_information_weighted_mean() {
        let (p, q) = (Vec3::new(1.0, 0.0, 0.0), Vec3::new(3.0, 0.0, 0.0));
        let (c1, c2) = (Mat3::identity(), Mat3::identity() * 3.0);
        let (f, c) = fuse(&p, &c1, &q, &c2).unwrap();
        // weights 1 and 1/3: (1 + 3 * 1/3) / (4/3) = 1.5
        assert!((f - Vec3::new(1.5, 0.0, 0.0)).norm() < 1e-12);
        assert!((c - Mat3::identity() * 0.75).norm() < 1e-12);
    }
}
