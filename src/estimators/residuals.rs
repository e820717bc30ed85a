//! The thesis' error models as residual-and-Jacobian functions over the pose
//! parameters `x = (dphi, dC)` of [`Pose::perturbed`]: a small rotation of the
//! camera about world axes and a step of its center.
//!
//! The thesis linearizes in camera axes (`dT`, `domega`, eqs. 2.35-2.42); ours
//! is the same linear system in world axes (`domega = -R dphi`, and `dT`
//! follows from `dC`), chosen so that a prior on the camera center or on the
//! orientation about a world axis is a prior on single parameters (section 2.4.5).
//!
//! For the rational objectives (E_2, E_3, E_p1) the thesis holds the
//! denominator fixed within an iteration; like PoseLib and COLMAP we use the
//! exact Jacobian of the rational function, which converges to the true
//! minimum of the image-space error rather than to a fixed point near it.

use super::PoseProblem;
use crate::geometry::{Mat3, Pose, Vec2, Vec3};
use nalgebra::RowVector6;

/// One linearized scalar residual with its weight and the observation it belongs to.
#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub r: f64,
    pub j: RowVector6<f64>,
    pub w: f64,
    pub obs: usize,
}

/// Which error model the point correspondences contribute.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointModel {
    /// Eq. 2.34: image distance of the projected model point to the measured point.
    Ep1,
    /// The point's two pixel planes (through the optical center and the
    /// pixel's image row and column), 3D distance: E_1 for points.
    E1,
}

/// Which error model the line correspondences contribute.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LineModel {
    /// Eq. 2.30: cosine between the projection-plane normal and the rotated model direction.
    ER,
    /// Eq. 2.31: 3D distance of the model end points from the projection plane.
    E1,
    /// Eq. 2.32: image distance of the projected model end points from the infinite image line.
    E2,
    /// Eq. 2.33: image distance of the image end points from the infinite projected model line.
    E3,
}

/// An objective: the error models and what they need, precomputed once per solve.
pub struct Objective<'a> {
    pub problem: &'a PoseProblem,
    pub points: PointModel,
    pub lines: LineModel,
    /// Per observation, a weight factor on top of 1/sigma^2 (robust weights; 1 by default).
    pub obs_weights: Vec<f64>,
    /// Observed image line of each line correspondence and its plane normal (camera axes).
    image_lines: Vec<(crate::geometry::ImageLine, Vec3)>,
    /// E_1 weights, per line end point (or point plane pair): the image noise
    /// carried back onto the projection plane at the start pose (section 2.4.1).
    e1_weights: Vec<[f64; 2]>,
    e1_point_weights: Vec<f64>,
    /// K^-1, once.
    kinv: Mat3,
}

/// The point is behind the camera (or on its plane): the model cannot be evaluated.
#[derive(Clone, Copy, Debug)]
pub struct Behind {
    pub obs: usize,
}

impl<'a> Objective<'a> {
    /// `start` fixes the E_1 weights: image sigma times distance over focal length.
    pub fn new(problem: &'a PoseProblem, points: PointModel, lines: LineModel, start: &Pose) -> Self {
        let k = &problem.camera;
        let f = k.focal();
        let c0 = start.center();
        let image_lines = problem
            .lines
            .iter()
            .map(|l| {
                let line = l.segment.line().expect("checked: segment has length");
                (line, line.plane_normal(k))
            })
            .collect();
        let w_of = |p: &Vec3, sigma: f64| {
            let s3 = sigma * (p - c0).norm().max(1e-12) / f;
            1.0 / (s3 * s3)
        };
        let e1_weights = problem.lines.iter().map(|l| [w_of(&l.a, l.sigma), w_of(&l.b, l.sigma)]).collect();
        let e1_point_weights = problem.points.iter().map(|p| w_of(&p.xyz, p.sigma)).collect();
        Objective {
            problem,
            points,
            lines,
            obs_weights: vec![1.0; problem.n_obs()],
            image_lines,
            e1_weights,
            e1_point_weights,
            kinv: k.k_inv(),
        }
    }

    /// All residual rows at `pose`, into `rows` (cleared first); observations
    /// with weight 0 are left out.
    pub fn linearize(&self, pose: &Pose, rows: &mut Vec<Row>) -> Result<(), Behind> {
        rows.clear();
        let r = pose.matrix();
        let c = pose.center();
        for i in 0..self.problem.n_obs() {
            let ow = self.obs_weights[i];
            if ow != 0.0 {
                self.linearize_obs(i, ow, &r, &c, rows)?;
            }
        }
        Ok(())
    }

    /// Per observation, the RMS of its rows' residuals over their sigmas
    /// (about 1 for an inlier), at weight 1 whatever `obs_weights` says;
    /// infinity where the landmark is behind the camera. The robust
    /// estimators score poses by this, so it computes residuals only: the
    /// same numbers as the rows of [`Objective::linearize`] without their Jacobians.
    pub fn normalized_errors(&self, pose: &Pose, _rows: &mut Vec<Row>, out: &mut Vec<f64>) {
        out.clear();
        let k = &self.problem.camera;
        let r = pose.matrix();
        let c = pose.center();
        let kit = k.k_inv().transpose();
        let inf = f64::INFINITY;
        for p in &self.problem.points {
            let pc = r * (p.xyz - c);
            let e = match self.points {
                PointModel::Ep1 => match k.project_with_jacobian(&pc) {
                    None => inf,
                    Some((uv, jp)) => {
                        let d = uv - p.uv;
                        match whitener(p, &jp, &r) {
                            Some(li) => ((li * d).norm_squared() / 2.0).sqrt(),
                            None => d.norm() / (2f64.sqrt() * p.sigma),
                        }
                    }
                },
                PointModel::E1 => {
                    let i = out.len();
                    let w = self.e1_point_weights[i];
                    let [n1, n2] = pixel_planes(k, &p.uv);
                    (w * (n1.dot(&pc).powi(2) + n2.dot(&pc).powi(2)) / 2.0).sqrt()
                }
            };
            out.push(e);
        }
        for (li, l) in self.problem.lines.iter().enumerate() {
            let (line, n) = &self.image_lines[li];
            let (pa, pb) = (r * (l.a - c), r * (l.b - c));
            let e = match self.lines {
                LineModel::ER => {
                    let f = k.focal();
                    (n.dot(&(r * (l.b - l.a).normalize())) * f / l.sigma).abs()
                }
                LineModel::E1 => {
                    let w = &self.e1_weights[li];
                    ((w[0] * n.dot(&pa).powi(2) + w[1] * n.dot(&pb).powi(2)) / 2.0).sqrt()
                }
                LineModel::E2 => match (k.project(&pa), k.project(&pb)) {
                    (Some(ua), Some(ub)) => {
                        ((line.distance(&ua).powi(2) + line.distance(&ub).powi(2)) / 2.0).sqrt() / l.sigma
                    }
                    _ => inf,
                },
                LineModel::E3 => {
                    let m = kit * pa.cross(&pb);
                    let s = (m.x * m.x + m.y * m.y).sqrt();
                    if (pa.z <= 0.0 && pb.z <= 0.0) || s.is_nan() || s <= 1e-300 {
                        inf
                    } else {
                        let d = |q: &Vec2| (m.x * q.x + m.y * q.y + m.z) / s;
                        ((d(&l.segment.a).powi(2) + d(&l.segment.b).powi(2)) / 2.0).sqrt() / l.sigma
                    }
                }
            };
            out.push(if e.is_finite() { e } else { inf });
        }
    }

    /// The rows of observation `i` at its nominal weight, appended to `rows`.
    pub fn rows_of(&self, i: usize, r: &Mat3, c: &Vec3, rows: &mut Vec<Row>) -> Result<(), Behind> {
        self.linearize_obs(i, 1.0, r, c, rows)
    }

    /// The rows of observation `i` at weight factor `ow`, appended to `rows`.
    /// Each row's Jacobian is its gradient `g` with respect to the camera-
    /// frame point chained through `[R [u]x | -R]` ([`chain`]): no 3x6
    /// matrices are formed.
    fn linearize_obs(&self, i: usize, ow: f64, r: &Mat3, c: &Vec3, rows: &mut Vec<Row>) -> Result<(), Behind> {
        let k = &self.problem.camera;
        let np = self.problem.points.len();
        if i < np {
            let p = &self.problem.points[i];
            let u = p.xyz - c;
            let pc = r * u;
            match self.points {
                PointModel::Ep1 => {
                    let (uv, jp) = k.project_with_jacobian(&pc).ok_or(Behind { obs: i })?;
                    let d = uv - p.uv;
                    let gx = Vec3::new(jp[(0, 0)], jp[(0, 1)], jp[(0, 2)]);
                    let gy = Vec3::new(jp[(1, 0)], jp[(1, 1)], jp[(1, 2)]);
                    let (jx, jy) = (chain(r, &u, &gx), chain(r, &u, &gy));
                    match whitener(p, &jp, r) {
                        // eqs. 4.7-4.10: the model's noise carried into the image,
                        // V = s^2 I + J_p Lambda_p J_p^T; the rows are whitened by
                        // L^-1 (V = L L^T), so that A is the BLUE's J^T V^-1 J (eq. C.3)
                        Some(li) => {
                            for row in 0..2 {
                                let (a, b) = (li[(row, 0)], li[(row, 1)]);
                                rows.push(Row { r: a * d.x + b * d.y, j: jx * a + jy * b, w: ow, obs: i });
                            }
                        }
                        None => {
                            let w = ow / (p.sigma * p.sigma);
                            rows.push(Row { r: d.x, j: jx, w, obs: i });
                            rows.push(Row { r: d.y, j: jy, w, obs: i });
                        }
                    }
                }
                PointModel::E1 => {
                    let w = ow * self.e1_point_weights[i];
                    for n in pixel_planes(k, &p.uv) {
                        rows.push(Row { r: n.dot(&pc), j: chain(r, &u, &n), w, obs: i });
                    }
                }
            }
            return Ok(());
        }
        let li = i - np;
        let obs = i;
        let l = &self.problem.lines[li];
        let (line, n) = &self.image_lines[li];
        let w_img = ow / (l.sigma * l.sigma);
        match self.lines {
            LineModel::ER => {
                // eq. 2.30; d(R d)/d(dphi) = R [d]x (see Pose::perturbed)
                let d = (l.b - l.a).normalize();
                let rd = r * d;
                let rn = r.transpose() * n;
                let jphi = rn.cross(&d);
                let f = k.focal();
                let w = ow * (f * f) / (l.sigma * l.sigma);
                let j = RowVector6::new(jphi[0], jphi[1], jphi[2], 0.0, 0.0, 0.0);
                rows.push(Row { r: n.dot(&rd), j, w, obs });
            }
            LineModel::E1 => {
                // eq. 2.31, one row per model end point
                for (e, p) in [&l.a, &l.b].into_iter().enumerate() {
                    let u = p - c;
                    // the end point's model noise adds n^T R Lambda R^T n to the row's variance
                    let w = ow / (1.0 / self.e1_weights[li][e] + model_variance(l, r, n));
                    rows.push(Row { r: n.dot(&(r * u)), j: chain(r, &u, n), w, obs });
                }
            }
            LineModel::E2 => {
                // eq. 2.32: projected model end point to the infinite image line
                for p in [&l.a, &l.b] {
                    let u = p - c;
                    let (uv, jp) = k.project_with_jacobian(&(r * u)).ok_or(Behind { obs })?;
                    let g = Vec3::new(
                        line.l.x * jp[(0, 0)] + line.l.y * jp[(1, 0)],
                        line.l.x * jp[(0, 1)] + line.l.y * jp[(1, 1)],
                        line.l.x * jp[(0, 2)] + line.l.y * jp[(1, 2)],
                    );
                    let w = ow / (l.sigma * l.sigma + model_variance(l, r, &g));
                    rows.push(Row { r: line.distance(&uv), j: chain(r, &u, &g), w, obs });
                }
            }
            LineModel::E3 => {
                // eq. 2.33: image end point to the infinite projected model line,
                // the line m = K^-T (p_c1 x p_c2) (eqs. 2.17-2.21 for general K)
                let (u1, u2) = (l.a - c, l.b - c);
                let (pc1, pc2) = (r * u1, r * u2);
                if pc1.z <= 0.0 && pc2.z <= 0.0 {
                    return Err(Behind { obs });
                }
                let kinv = &self.kinv;
                let m = kinv.tr_mul(&pc1.cross(&pc2));
                let s = (m.x * m.x + m.y * m.y).sqrt();
                if s.is_nan() || s <= 1e-300 {
                    return Err(Behind { obs });
                }
                let mut two = [(0.0, RowVector6::zeros(), Vec3::zeros(), Vec3::zeros()); 2];
                for (k2, q) in [&l.segment.a, &l.segment.b].into_iter().enumerate() {
                    let h = Vec3::new(q.x, q.y, 1.0);
                    let mh = m.dot(&h);
                    // dr/dm, then through K^-T to dr/dn: q = K^-1 (dr/dm)^T;
                    // dn = -[p_c2]x dp_c1 + [p_c1]x dp_c2, and q^T [a]x = (q x a)^T
                    let dr_dm = h / s - Vec3::new(m.x, m.y, 0.0) * (mh / (s * s * s));
                    let qv = kinv * dr_dm;
                    let (g1, g2) = (pc2.cross(&qv), qv.cross(&pc1));
                    two[k2] = (mh / s, chain(r, &u1, &g1) + chain(r, &u2, &g2), g1, g2);
                }
                match &l.model_cov {
                    // Both rows depend on both model end points: V = s^2 I +
                    // J Lambda J^T is a full 2x2 block (J: 2x6 over the end
                    // points, world axes), whitened like a point's.
                    Some(cov) => {
                        let wa = |g: &Vec3| r.tr_mul(g);
                        let (a0, b0, a1, b1) = (wa(&two[0].2), wa(&two[0].3), wa(&two[1].2), wa(&two[1].3));
                        let cv = |x: &Vec3, y: &Vec3| x.dot(&(cov * y));
                        let s2 = l.sigma * l.sigma;
                        let v = nalgebra::Matrix2::new(
                            s2 + cv(&a0, &a0) + cv(&b0, &b0),
                            cv(&a0, &a1) + cv(&b0, &b1),
                            cv(&a1, &a0) + cv(&b1, &b0),
                            s2 + cv(&a1, &a1) + cv(&b1, &b1),
                        );
                        let li = v.cholesky().ok_or(Behind { obs })?.l().try_inverse().ok_or(Behind { obs })?;
                        for row in 0..2 {
                            let (a, b) = (li[(row, 0)], li[(row, 1)]);
                            let (ra, rb) = (two[0].0, two[1].0);
                            rows.push(Row { r: a * ra + b * rb, j: two[0].1 * a + two[1].1 * b, w: ow, obs });
                        }
                    }
                    None => {
                        for (res, j, _, _) in two {
                            rows.push(Row { r: res, j, w: w_img, obs });
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Per observation, its image-space error in pixels at `pose`: a point's
    /// reprojection distance; a line's RMS distance of its image end points
    /// from the projected model line (the "fitting error" of Table 2.2).
    /// `None` where the landmark is behind the camera.
    pub fn image_errors(problem: &PoseProblem, pose: &Pose) -> Vec<Option<f64>> {
        let k = &problem.camera;
        let mut out = Vec::with_capacity(problem.n_obs());
        for p in &problem.points {
            out.push(k.project(&pose.transform(&p.xyz)).map(|uv| (uv - p.uv).norm()));
        }
        for l in &problem.lines {
            let (pa, pb) = (pose.transform(&l.a), pose.transform(&l.b));
            let m = k.k_inv().transpose() * pa.cross(&pb);
            let line = crate::geometry::ImageLine::from_homogeneous(m);
            out.push(match line {
                Some(line) if pa.z > 0.0 || pb.z > 0.0 => {
                    let (da, db) = (line.distance(&l.segment.a), line.distance(&l.segment.b));
                    Some(((da * da + db * db) / 2.0).sqrt())
                }
                _ => None,
            });
        }
        out
    }
}

/// `L^-1` with `L L^T = s^2 I + J_p Lambda_p J_p^T` (eqs. 4.9-4.10): the
/// whitening of a point's two image residuals when its model position has
/// covariance `Lambda_p`; `None` for an exact model point.
fn whitener(p: &super::PointCorrespondence, jp: &nalgebra::Matrix2x3<f64>, r: &Mat3) -> Option<nalgebra::Matrix2<f64>> {
    let cov = p.model_cov.as_ref()?;
    let jw = jp * r;
    let v = nalgebra::Matrix2::identity() * (p.sigma * p.sigma) + jw * cov * jw.transpose();
    v.cholesky()?.l().try_inverse()
}

/// The variance a line's model end-point noise adds to a row whose
/// gradient with respect to that camera-frame end point is `g`: `w^T Lambda w`
/// with `w = R^T g` (zero for an exact model).
fn model_variance(l: &super::LineCorrespondence, r: &Mat3, g: &Vec3) -> f64 {
    l.model_cov.as_ref().map_or(0.0, |cov| {
        let w = r.tr_mul(g);
        w.dot(&(cov * w))
    })
}

/// The Jacobian row `g^T [R [u]x | -R] = [(R^T g) x u, -R^T g]` of a residual
/// whose gradient with respect to the camera-frame point `p_c = R u` is `g`
/// (`u = p - C`; from eq. 2.35 in world axes).
pub fn chain(r: &Mat3, u: &Vec3, g: &Vec3) -> RowVector6<f64> {
    let w = r.tr_mul(g);
    let a = w.cross(u);
    RowVector6::new(a.x, a.y, a.z, -w.x, -w.y, -w.z)
}

/// Unit normals (camera axes) of the planes through the optical center and
/// the image column and row of a pixel: a point lies on both exactly when it
/// projects to the pixel. The E_1 form of a point correspondence.
pub fn pixel_planes(k: &crate::geometry::Intrinsics, uv: &Vec2) -> [Vec3; 2] {
    let kt = k.k().transpose();
    [(kt * Vec3::new(1.0, 0.0, -uv.x)).normalize(), (kt * Vec3::new(0.0, 1.0, -uv.y)).normalize()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::{LineCorrespondence, PointCorrespondence};
    use crate::geometry::{exp_so3, Intrinsics, Segment, Vec6};

    fn problem() -> (PoseProblem, Pose) {
        let mut k = Intrinsics::new(640.0, 480.0, 500.0, 520.0, 310.0, 250.0);
        k.skew = 3.0;
        let pose = Pose::from_center(exp_so3(&Vec3::new(0.1, -0.2, 0.05)), &Vec3::new(0.5, -0.3, -6.0));
        let mut prob = PoseProblem::new(k);
        for (i, p) in [Vec3::new(1.0, 0.5, 2.0), Vec3::new(-1.0, 1.0, 0.0)].iter().enumerate() {
            let uv = k.project(&pose.transform(p)).unwrap() + Vec2::new(0.7, -0.4);
            prob.points.push(PointCorrespondence { id: format!("p{i}"), xyz: *p, uv, sigma: 1.0, model_cov: None });
        }
        let (a, b) = (Vec3::new(-1.0, -1.0, 1.0), Vec3::new(2.0, 0.5, -1.0));
        let seg = Segment::new(
            k.project(&pose.transform(&a)).unwrap() + Vec2::new(3.0, 1.0),
            k.project(&pose.transform(&(a + (b - a) * 0.7))).unwrap() + Vec2::new(-1.0, 2.0),
        );
        prob.lines.push(LineCorrespondence { id: "l0".into(), a, b, segment: seg, sigma: 1.0, model_cov: None });
        (prob, pose)
    }

    /// The residual-only scoring gives the RMS of each observation's rows.
    #[test]
    fn normalized_errors_match_the_rows() {
        let (prob, pose) = problem();
        let off = pose.perturbed(&Vec6::new(0.01, 0.02, -0.01, 0.1, -0.1, 0.05));
        for (pm, lm) in [
            (PointModel::Ep1, LineModel::E3),
            (PointModel::E1, LineModel::E1),
            (PointModel::Ep1, LineModel::E2),
            (PointModel::Ep1, LineModel::ER),
        ] {
            let obj = Objective::new(&prob, pm, lm, &pose);
            let (mut rows, mut out) = (Vec::new(), Vec::new());
            obj.normalized_errors(&off, &mut rows, &mut out);
            obj.linearize(&off, &mut rows).unwrap();
            for (i, e) in out.iter().enumerate() {
                let mine: Vec<&Row> = rows.iter().filter(|r| r.obs == i).collect();
                let rms = (mine.iter().map(|r| r.w * r.r * r.r).sum::<f64>() / mine.len() as f64).sqrt();
                assert!((rms - e).abs() < 1e-9 * (1.0 + rms), "{pm:?}/{lm:?} obs {i}: {rms} vs {e}");
            }
        }
    }

    /// Every error model's analytic Jacobian agrees with central differences
    /// of its residual along each pose parameter (to 1e-5 relative: the
    /// difference step is 1e-6 and the residuals are smooth).
    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let (prob, pose) = problem();
        let models = [
            (PointModel::Ep1, LineModel::E3),
            (PointModel::E1, LineModel::E1),
            (PointModel::Ep1, LineModel::E2),
            (PointModel::Ep1, LineModel::ER),
        ];
        for (pm, lm) in models {
            let obj = Objective::new(&prob, pm, lm, &pose);
            let mut rows = Vec::new();
            obj.linearize(&pose, &mut rows).unwrap();
            let h = 1e-6;
            for k in 0..6 {
                let mut dx = Vec6::zeros();
                dx[k] = h;
                let (mut rp, mut rm) = (Vec::new(), Vec::new());
                obj.linearize(&pose.perturbed(&dx), &mut rp).unwrap();
                obj.linearize(&pose.perturbed(&-dx), &mut rm).unwrap();
                for (i, row) in rows.iter().enumerate() {
                    // E_3 line orientation may flip sign between evaluations: compare magnitudes consistently
                    let sign = if rp[i].r * row.r < 0.0 && row.r.abs() > 1e-3 { -1.0 } else { 1.0 };
                    let num = (sign * rp[i].r - sign * rm[i].r) / (2.0 * h);
                    let tol = 1e-5 * (1.0 + row.j.norm());
                    assert!((num - row.j[k]).abs() < tol, "{pm:?}/{lm:?} row {i} param {k}: {num} vs {}", row.j[k]);
                }
            }
        }
    }
}
