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

pub use super::rows::{Behind, Row};
use super::PoseProblem;
use crate::geometry::{Mat3, Pose, Vec2, Vec3};
use nalgebra::RowVector6;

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
    /// E_1 scales, per line end point: what carries an image distance onto
    /// the projection plane at the start pose (section 2.4.1; see `new`).
    e1_scales: Vec<[f64; 2]>,
    /// Per line (E_1, E_2), the model end points projected at the start
    /// pose, where the measured line's noise is taken
    /// ([`line_distance_cov`]); `None` when the start puts either end behind
    /// the camera or farther than [`START_TRUST`] allows from the measured
    /// line: then the pose at hand gives them.
    start_ends: Vec<Option<[Vec2; 2]>>,
    e1_point_weights: Vec<f64>,
    /// K^-1, once.
    kinv: Mat3,
    /// The points as arrays for E_p1's fused normal equations
    /// ([`super::fused`]), built at the first [`Objective::normal_equations`];
    /// `None` for E_1 or when a point has a model covariance.
    point_block: std::sync::OnceLock<Option<super::fused::PointBlock>>,
}

impl<'a> Objective<'a> {
    /// `start` fixes the E_1 weights: image sigma times distance over focal length.
    pub fn new(problem: &'a PoseProblem, points: PointModel, lines: LineModel, start: &Pose) -> Self {
        let k = &problem.camera;
        let f = k.focal();
        let c0 = start.center();
        let image_lines: Vec<_> = problem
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
        // (only the E_1 models read them) a row n . p_c, with n = K^T l / |K^T l|
        // and l the measured line scaled to unit (l_0, l_1), is z d / |K^T l|
        // for an end point at depth z whose projection is d pixels from
        // the line: the image noise reaches the row times z / |K^T l|, z at
        // the start pose (the thesis' distance over the focal length is
        // this on the optical axis)
        let r0 = start.matrix();
        let e1_scales = match lines {
            LineModel::E1 => problem
                .lines
                .iter()
                .zip(&image_lines)
                .map(|(l, (line, _)): (_, &(crate::geometry::ImageLine, Vec3))| {
                    let kl = (k.k().transpose() * line.l).norm();
                    let scale = |p: &Vec3| {
                        let z = (r0 * (p - c0)).z;
                        (if z > 0.0 { z } else { (p - c0).norm() }).max(1e-12) / kl
                    };
                    [scale(&l.a), scale(&l.b)]
                })
                .collect(),
            _ => Vec::new(),
        };
        let start_ends = match lines {
            LineModel::E1 | LineModel::E2 => problem
                .lines
                .iter()
                .zip(&image_lines)
                .map(|(l, (line, _))| {
                    let x = [l.a, l.b].map(|p| k.project(&(r0 * (p - c0))));
                    let trust = (START_TRUST * k.width.hypot(k.height)).max(10.0 * l.rms_sigma());
                    let near = |x: &Option<Vec2>| x.is_some_and(|x| line.distance(&x).abs() <= trust);
                    (near(&x[0]) && near(&x[1])).then(|| x.map(|x| x.expect("checked")))
                })
                .collect(),
            _ => Vec::new(),
        };
        // a point with a full image covariance is whitened by it (below): unit sigma here
        let e1_point_weights = match points {
            PointModel::E1 => {
                problem.points.iter().map(|p| w_of(&p.xyz, if p.cov.is_some() { 1.0 } else { p.sigma })).collect()
            }
            PointModel::Ep1 => Vec::new(),
        };
        Objective {
            problem,
            points,
            lines,
            obs_weights: vec![1.0; problem.n_obs()],
            image_lines,
            e1_scales,
            start_ends,
            e1_point_weights,
            kinv: k.k_inv(),
            point_block: std::sync::OnceLock::new(),
        }
    }

    /// The normal equations `(A, g, E)` of all weighted rows at `pose`, as
    /// [`super::rows::accumulate`] of [`Objective::linearize`]'s rows gives
    /// them: the points' E_p1 rows fused ([`super::fused`]), the other rows
    /// built into `rows` (cleared first) and summed.
    pub fn normal_equations(
        &self,
        pose: &Pose,
        rows: &mut Vec<Row>,
    ) -> Result<(crate::geometry::Mat6, crate::geometry::Vec6, f64), Behind> {
        let block = self.point_block.get_or_init(|| {
            (self.points == PointModel::Ep1 && !self.problem.points.is_empty())
                .then(|| super::fused::PointBlock::new(&self.problem.points))
                .flatten()
        });
        let Some(block) = block else {
            self.linearize(pose, rows)?;
            return Ok(super::rows::accumulate(rows));
        };
        let np = block.len();
        let (mut a, mut g, mut e) = block.normal_equations(&self.problem.camera, pose, &self.obs_weights[..np])?;
        rows.clear();
        if self.problem.n_obs() > np {
            let (r, c) = (pose.matrix(), pose.center());
            for i in np..self.problem.n_obs() {
                let ow = self.obs_weights[i];
                if ow != 0.0 {
                    self.obs_rows(i, ow, &r, &c, true, rows)?;
                }
            }
            let (a2, g2, e2) = super::rows::accumulate(rows);
            a += a2;
            g += g2;
            e += e2;
        }
        Ok((a, g, e))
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
                self.obs_rows(i, ow, &r, &c, true, rows)?;
            }
        }
        Ok(())
    }

    /// Observation `i`'s residual rows at `pose` with their Jacobians, at
    /// weight 1 whatever `obs_weights` says, into `rows` (cleared first).
    pub fn observation_rows(&self, i: usize, pose: &Pose, rows: &mut Vec<Row>) -> Result<(), Behind> {
        rows.clear();
        self.obs_rows(i, 1.0, &pose.matrix(), &pose.center(), true, rows)
    }

    /// Per observation, the RMS of its rows' residuals over their sigmas
    /// (about 1 for an inlier), at weight 1 whatever `obs_weights` says;
    /// infinity where the landmark is behind the camera. The robust
    /// estimators score poses by this: the rows of the observation's error
    /// model (the same rows the fit uses, model covariance included), with
    /// their Jacobians left out.
    pub fn normalized_errors(&self, pose: &Pose, rows: &mut Vec<Row>, out: &mut Vec<f64>) {
        out.clear();
        let (r, c) = (pose.matrix(), pose.center());
        let (np, k) = (self.problem.points.len(), &self.problem.camera);
        for i in 0..self.problem.n_obs() {
            // E_p1 of a point with isotropic noise and an exact model point:
            // its two rows' sum without building them (the same arithmetic,
            // so the same bits; RANSAC scores thousands of poses this way)
            if i < np && self.points == PointModel::Ep1 {
                let p = &self.problem.points[i];
                if p.model_cov.is_none() && p.cov.is_none() {
                    let e = match k.project(&(r * (p.xyz - c))) {
                        Some(uv) => {
                            let (d, w) = (uv - p.uv, 1.0 / (p.sigma * p.sigma));
                            ((w * d.x * d.x + w * d.y * d.y) / 2.0).sqrt()
                        }
                        None => f64::INFINITY,
                    };
                    out.push(if e.is_finite() { e } else { f64::INFINITY });
                    continue;
                }
            }
            out.push(self.normalized_error(i, &r, &c, rows));
        }
    }

    /// Observation `i`'s entry of [`Objective::normalized_errors`]; for a
    /// line of a model whose line ends are exact, at least its measured
    /// segment's run past them ([`beyond_ends`]) in sigmas.
    pub fn normalized_error(&self, i: usize, r: &Mat3, c: &Vec3, rows: &mut Vec<Row>) -> f64 {
        rows.clear();
        let mut e = match self.obs_rows(i, 1.0, r, c, false, rows) {
            Ok(()) if !rows.is_empty() => {
                (rows.iter().map(|row| row.w * row.r * row.r).sum::<f64>() / rows.len() as f64).sqrt()
            }
            _ => f64::INFINITY,
        };
        let np = self.problem.points.len();
        if self.problem.exact_line_ends && i >= np && e.is_finite() {
            let l = &self.problem.lines[i - np];
            if let Some(beyond) = beyond_ends(&self.problem.camera, r, c, l) {
                e = e.max(beyond / l.rms_sigma());
            }
        }
        if e.is_finite() {
            e
        } else {
            f64::INFINITY
        }
    }

    /// The rows of observation `i` at its nominal weight, appended to `rows`.
    pub fn rows_of(&self, i: usize, r: &Mat3, c: &Vec3, rows: &mut Vec<Row>) -> Result<(), Behind> {
        self.obs_rows(i, 1.0, r, c, true, rows)
    }

    /// The rows of observation `i` at weight factor `ow`, from its error
    /// model (one type per equation below); with `jacobian` false the rows'
    /// Jacobians are left zero (scoring needs the residuals only).
    fn obs_rows(
        &self,
        i: usize,
        ow: f64,
        r: &Mat3,
        c: &Vec3,
        jacobian: bool,
        rows: &mut Vec<Row>,
    ) -> Result<(), Behind> {
        let at = At { o: self, i, ow, r, c, jacobian };
        let np = self.problem.points.len();
        if i < np {
            match self.points {
                PointModel::Ep1 => Ep1.rows(&at, rows),
                PointModel::E1 => PixelPlanes.rows(&at, rows),
            }
        } else {
            match self.lines {
                LineModel::ER => ER.rows(&at, rows),
                LineModel::E1 => E1.rows(&at, rows),
                LineModel::E2 => E2.rows(&at, rows),
                LineModel::E3 => E3.rows(&at, rows),
            }
        }
    }

    /// Observation `i`'s image-space error in pixels at the pose `(r, c)`
    /// (rotation, center): a point's reprojection distance; a line's RMS
    /// distance of its image end points from the projected model line (the
    /// "fitting error" of Table 2.2). `None` where the landmark is behind
    /// the camera. `kinv`: the camera's K^-1.
    pub fn image_error(problem: &PoseProblem, r: &Mat3, c: &Vec3, kinv: &Mat3, i: usize) -> Option<f64> {
        let np = problem.points.len();
        if i < np {
            let p = &problem.points[i];
            return problem.camera.project(&(r * (p.xyz - c))).map(|uv| (uv - p.uv).norm());
        }
        let l = &problem.lines[i - np];
        E3::projected_line(kinv, r, c, l).map(|pl| {
            let [da, db] = pl.distances(l);
            ((da * da + db * db) / 2.0).sqrt()
        })
    }
}

/// Where and how one observation's rows are asked for.
pub struct At<'o, 'a> {
    o: &'o Objective<'a>,
    /// The observation (points first, then lines).
    i: usize,
    /// Weight factor on top of the model's own weights.
    ow: f64,
    r: &'o Mat3,
    c: &'o Vec3,
    /// Fill in the Jacobians (else zero: scoring needs residuals only).
    jacobian: bool,
}

impl At<'_, '_> {
    /// [`chain`], or zero when the Jacobians are not wanted.
    fn chain(&self, u: &Vec3, g: &Vec3) -> RowVector6<f64> {
        if self.jacobian {
            chain(self.r, u, g)
        } else {
            RowVector6::zeros()
        }
    }
    fn point(&self) -> &super::PointCorrespondence {
        &self.o.problem.points[self.i]
    }
    fn line_index(&self) -> usize {
        self.i - self.o.problem.points.len()
    }
    fn line(&self) -> &super::LineCorrespondence {
        &self.o.problem.lines[self.line_index()]
    }
}

/// One error model of the thesis: the residual rows of one observation at
/// a pose, each with its weight and its Jacobian over the pose parameters
/// (eqs. 2.35-2.42 in world axes). Written once per equation; the fit, the
/// robust scoring ([`Objective::normalized_errors`]), the hat matrix and
/// the covariance all read these rows.
pub trait ErrorModel {
    fn rows(&self, at: &At, rows: &mut Vec<Row>) -> Result<(), Behind>;
}

/// A world point through the camera at a pose: its pixel, and the pixel's
/// Jacobians by the pose parameters (2x6, via [`chain`]) and by the world
/// point (2x3). E_p1's projection, which the front end's gates and
/// triangulation use too.
pub struct PointProjection {
    pub uv: Vec2,
    /// By the camera-frame point.
    pub d_camera: nalgebra::Matrix2x3<f64>,
    pub d_pose: nalgebra::Matrix2x6<f64>,
    pub d_world: nalgebra::Matrix2x3<f64>,
}

impl PointProjection {
    /// `None` behind the camera.
    pub fn new(k: &crate::geometry::Intrinsics, r: &Mat3, c: &Vec3, x: &Vec3) -> Option<Self> {
        let u = x - c;
        let (uv, jp) = k.project_with_jacobian(&(r * u))?;
        let mut d_pose = nalgebra::Matrix2x6::zeros();
        for row in 0..2 {
            let g = Vec3::new(jp[(row, 0)], jp[(row, 1)], jp[(row, 2)]);
            d_pose.set_row(row, &chain(r, &u, &g));
        }
        Some(PointProjection { uv, d_camera: jp, d_pose, d_world: jp * r })
    }
}

/// Eq. 2.34 (E_p1): the projected model point's image distance from the
/// measured point, two rows; with a model covariance the rows are whitened
/// by `V = s^2 I + J_p Lambda_p J_p^T` (eqs. 4.7-4.10), so that the fit is
/// the BLUE of eq. C.3.
pub struct Ep1;

impl ErrorModel for Ep1 {
    fn rows(&self, at: &At, rows: &mut Vec<Row>) -> Result<(), Behind> {
        let (p, r, obs) = (at.point(), at.r, at.i);
        let u = p.xyz - at.c;
        let (uv, jp) = at.o.problem.camera.project_with_jacobian(&(r * u)).ok_or(Behind { obs })?;
        let d = uv - p.uv;
        let gx = Vec3::new(jp[(0, 0)], jp[(0, 1)], jp[(0, 2)]);
        let gy = Vec3::new(jp[(1, 0)], jp[(1, 1)], jp[(1, 2)]);
        let (jx, jy) = (at.chain(&u, &gx), at.chain(&u, &gy));
        match whitener(p, &jp, r) {
            Some(li) => {
                for row in 0..2 {
                    let (a, b) = (li[(row, 0)], li[(row, 1)]);
                    rows.push(Row { r: a * d.x + b * d.y, j: jx * a + jy * b, w: at.ow, obs });
                }
            }
            None => {
                let w = at.ow / (p.sigma * p.sigma);
                rows.push(Row { r: d.x, j: jx, w, obs });
                rows.push(Row { r: d.y, j: jy, w, obs });
            }
        }
        Ok(())
    }
}

/// E_1 for a point: its 3D distance from the two planes through the
/// optical center and the measured pixel's row and column
/// ([`pixel_planes`]), weighted by the image noise carried back to them.
pub struct PixelPlanes;

impl ErrorModel for PixelPlanes {
    fn rows(&self, at: &At, rows: &mut Vec<Row>) -> Result<(), Behind> {
        let p = at.point();
        let u = p.xyz - at.c;
        let pc = at.r * u;
        let w = at.ow * at.o.e1_point_weights[at.i];
        let [n0, n1] = pixel_planes(&at.o.problem.camera, &p.uv);
        let (r0, r1) = (n0.dot(&pc), n1.dot(&pc));
        let (j0, j1) = (at.chain(&u, &n0), at.chain(&u, &n1));
        match p.cov.and_then(|c| c.cholesky()).and_then(|c| c.l().try_inverse()) {
            // the planes' distances are the pixel residuals (u, v) scaled by
            // depth over focal length: whitened by the pixel covariance
            Some(li) => {
                for row in 0..2 {
                    let (a, b) = (li[(row, 0)], li[(row, 1)]);
                    rows.push(Row { r: a * r0 + b * r1, j: j0 * a + j1 * b, w, obs: at.i });
                }
            }
            None => {
                rows.push(Row { r: r0, j: j0, w, obs: at.i });
                rows.push(Row { r: r1, j: j1, w, obs: at.i });
            }
        }
        Ok(())
    }
}

/// Eq. 2.30 (E_R): the cosine between the projection plane's normal and
/// the rotated model direction, one row over the rotation alone.
pub struct ER;

impl ErrorModel for ER {
    fn rows(&self, at: &At, rows: &mut Vec<Row>) -> Result<(), Behind> {
        let l = at.line();
        let (_, n) = &at.o.image_lines[at.line_index()];
        // d(R d)/d(dphi) = R [d]x (see Pose::perturbed)
        let d = (l.b - l.a).normalize();
        let rd = at.r * d;
        let j = if at.jacobian {
            let jphi = (at.r.transpose() * n).cross(&d);
            RowVector6::new(jphi[0], jphi[1], jphi[2], 0.0, 0.0, 0.0)
        } else {
            RowVector6::zeros()
        };
        let f = at.o.problem.camera.focal();
        let w = at.ow * (f * f) / (l.rms_sigma() * l.rms_sigma());
        rows.push(Row { r: n.dot(&rd), j, w, obs: at.i });
        Ok(())
    }
}

/// Eq. 2.31 (E_1): the model end points' 3D distances from the projection
/// plane, one row each: the measured line's noise at the end points'
/// projections ([`line_distance_cov`]) carried back to the plane (section
/// 2.4.1, the scales fixed at the start pose) plus the end points' model
/// noise, the two rows whitened together.
pub struct E1;

impl ErrorModel for E1 {
    fn rows(&self, at: &At, rows: &mut Vec<Row>) -> Result<(), Behind> {
        let (l, li) = (at.line(), at.line_index());
        let (_, n) = &at.o.image_lines[li];
        let k = at.o.e1_scales[li];
        let camera = &at.o.problem.camera;
        let mut two = [(0.0, RowVector6::zeros(), None, 0.0); 2];
        for (e, p) in [&l.a, &l.b].into_iter().enumerate() {
            let u = p - at.c;
            let pc = at.r * u;
            two[e] = (n.dot(&pc), at.chain(&u, n), camera.project(&pc), model_variance(l, at.r, n));
        }
        // an end point behind the camera keeps the noise of the measured end
        // point in its place (the order along the line is the same)
        let x = at.o.start_ends[li]
            .unwrap_or_else(|| [0, 1].map(|e| two[e].2.unwrap_or(if e == 0 { l.segment.a } else { l.segment.b })));
        let mut v = line_distance_cov(l, x);
        for (e, t) in two.iter().enumerate() {
            for f in 0..2 {
                v[(e, f)] *= k[e] * k[f];
            }
            v[(e, e)] += t.3;
        }
        push_whitened(at, [(two[0].0, two[0].1), (two[1].0, two[1].1)], &v, rows)
    }
}

/// How far a line's measured segment runs past the ends of its projected
/// model segment at the pose `(r, c)`, in pixels, when the two share less
/// than half the shorter of them (each end given 3 sigmas of slack); `None`
/// when they overlap more, or the model segment reaches behind the camera
/// (no finite extent in the image). A line may be measured in part (cut by
/// the border, occluded, fragmented) or merged with collinear edges into a
/// longer segment (a detector's), and either overlaps its model segment; when
/// the model's ends are the edge's own ([`super::PoseProblem::exact_line_ends`])
/// a measurement that lies mostly beside them is of another stretch of the
/// image line, which the distances across the line cannot see: the edges of
/// a face seen edge-on, projected onto one image line and matched among
/// themselves.
pub fn beyond_ends(k: &crate::geometry::Intrinsics, r: &Mat3, c: &Vec3, l: &super::LineCorrespondence) -> Option<f64> {
    let (p0, p1) = (k.project(&(r * (l.a - c)))?, k.project(&(r * (l.b - c)))?);
    let len = (p1 - p0).norm();
    if len.is_nan() || len <= 0.0 {
        return None;
    }
    let u = (p1 - p0) / len;
    let (ta, tb) = ((l.segment.a - p0).dot(&u), (l.segment.b - p0).dot(&u));
    let (m0, m1) = (ta.min(tb), ta.max(tb));
    let slack = 3.0 * l.rms_sigma();
    let (lo, hi) = (-slack, len + slack);
    let overlap = (m1.min(hi) - m0.max(lo)).max(0.0);
    let beyond = (m1.min(lo) - m0).max(0.0) + (m1 - m0.max(hi)).max(0.0);
    (overlap < 0.5 * (m1 - m0).min(len) && beyond > 0.0).then_some(beyond)
}

/// How far the start pose may put a model end point from the measured line
/// (a fraction of the image diagonal, at least 10 sigmas) for a fit to take
/// the line's noise at the start's projections. A fit holds that noise
/// fixed, as the thesis holds E_1's weights: taken at the pose at hand, it
/// grows as a step carries the end points farther along the line, and
/// Gauss-Newton, which leaves that derivative out, wanders (hallway frames
/// took up to 30-50 iterations, 5-12 with it fixed). A start farther off (a
/// garbage start, a mismatch) gives no place along the line to trust.
const START_TRUST: f64 = 0.1;

/// The covariance of the measured image line's signed distances at two
/// image points `x`: the line runs through the measured end points, each
/// with its noise across the line (`end_sigma`), so at the point a fraction
/// `s` of the way from the first to the second its distance has variance
/// `(1 - s)^2 s_a^2 + s^2 s_b^2`, and two points share the noise of both
/// ends. The thesis takes the end points' sigma for every point; a model end
/// point whose projection lies beyond the measured segment (a line cut by
/// the image border or by an occluder: the hallway's baseboards) is then
/// given far too much weight, its distance growing with how far the line is
/// carried past its measured part.
pub fn line_distance_cov(l: &super::LineCorrespondence, x: [Vec2; 2]) -> nalgebra::Matrix2<f64> {
    let (qa, qb) = (l.segment.a, l.segment.b);
    let d = qb - qa;
    let dd = d.norm_squared().max(1e-300);
    let s = x.map(|x| (x - qa).dot(&d) / dd);
    let (va, vb) = (l.end_sigma(0).powi(2), l.end_sigma(1).powi(2));
    let c = |i: usize, j: usize| (1.0 - s[i]) * (1.0 - s[j]) * va + s[i] * s[j] * vb;
    nalgebra::Matrix2::new(c(0, 0), c(0, 1), c(1, 0), c(1, 1))
}

/// Two rows of one observation whitened by their 2x2 covariance `v`:
/// `L^-1 r` with `L L^T = v` (its diagonal raised by a part in 1e9 of its
/// trace, so that two rows at the same place along the measured line,
/// whose difference carries none of its noise, stay finite).
fn push_whitened(
    at: &At,
    two: [(f64, RowVector6<f64>); 2],
    v: &nalgebra::Matrix2<f64>,
    rows: &mut Vec<Row>,
) -> Result<(), Behind> {
    let obs = at.i;
    let eps = 1e-9 * (v[(0, 0)] + v[(1, 1)]);
    let l11 = (v[(0, 0)] + eps).sqrt();
    let l21 = v[(1, 0)] / l11;
    let l22 = (v[(1, 1)] + eps - l21 * l21).sqrt();
    if !(l11 > 0.0 && l22 > 0.0 && l11.is_finite() && l22.is_finite()) {
        return Err(Behind { obs });
    }
    let (r0, j0) = two[0];
    let (r1, j1) = two[1];
    rows.push(Row { r: r0 / l11, j: j0 / l11, w: at.ow, obs });
    let a = -l21 / (l11 * l22);
    rows.push(Row { r: a * r0 + r1 / l22, j: j0 * a + j1 / l22, w: at.ow, obs });
    Ok(())
}

/// Eq. 2.32 (E_2): the projected model end points' image distances from
/// the infinite measured image line, one row each, whitened together by
/// the measured line's noise at those points ([`line_distance_cov`]) plus
/// the end points' model noise.
pub struct E2;

impl ErrorModel for E2 {
    fn rows(&self, at: &At, rows: &mut Vec<Row>) -> Result<(), Behind> {
        let l = at.line();
        let (line, _) = &at.o.image_lines[at.line_index()];
        let obs = at.i;
        let mut two = [(0.0, RowVector6::zeros(), Vec2::zeros(), 0.0); 2];
        for (e, p) in [&l.a, &l.b].into_iter().enumerate() {
            let u = p - at.c;
            let (uv, jp) = at.o.problem.camera.project_with_jacobian(&(at.r * u)).ok_or(Behind { obs })?;
            let g = Vec3::new(
                line.l.x * jp[(0, 0)] + line.l.y * jp[(1, 0)],
                line.l.x * jp[(0, 1)] + line.l.y * jp[(1, 1)],
                line.l.x * jp[(0, 2)] + line.l.y * jp[(1, 2)],
            );
            two[e] = (line.distance(&uv), at.chain(&u, &g), uv, model_variance(l, at.r, &g));
        }
        let x = at.o.start_ends[at.line_index()].unwrap_or([two[0].2, two[1].2]);
        let mut v = line_distance_cov(l, x);
        v[(0, 0)] += two[0].3;
        v[(1, 1)] += two[1].3;
        push_whitened(at, [(two[0].0, two[0].1), (two[1].0, two[1].1)], &v, rows)
    }
}

/// Eq. 2.33 (E_3): the measured image end points' distances from the
/// infinite projected model line `m = K^-T (p_c1 x p_c2)` (eqs. 2.17-2.21
/// for a general K), one row each; with a model covariance both rows
/// depend on both end points and are whitened by their full 2x2 block.
pub struct E3;

/// The model line projected into the image, `m = K^-T (p_c1 x p_c2)`, with
/// `s = |(m_x, m_y)|` and the camera-frame end points.
pub struct ProjectedLine {
    pub m: Vec3,
    pub s: f64,
    pub pc1: Vec3,
    pub pc2: Vec3,
}

impl ProjectedLine {
    /// The signed pixel distances of the measured segment's end points from the line.
    pub fn distances(&self, l: &super::LineCorrespondence) -> [f64; 2] {
        [&l.segment.a, &l.segment.b].map(|q| self.m.dot(&Vec3::new(q.x, q.y, 1.0)) / self.s)
    }
}

impl E3 {
    /// `None` when both end points are behind the camera or the line
    /// passes through the optical center.
    pub fn projected_line(kinv: &Mat3, r: &Mat3, c: &Vec3, l: &super::LineCorrespondence) -> Option<ProjectedLine> {
        let (pc1, pc2) = (r * (l.a - c), r * (l.b - c));
        if pc1.z <= 0.0 && pc2.z <= 0.0 {
            return None;
        }
        let m = kinv.tr_mul(&pc1.cross(&pc2));
        let s = (m.x * m.x + m.y * m.y).sqrt();
        (!s.is_nan() && s > 1e-300).then_some(ProjectedLine { m, s, pc1, pc2 })
    }
}

impl ErrorModel for E3 {
    fn rows(&self, at: &At, rows: &mut Vec<Row>) -> Result<(), Behind> {
        let (l, r, c, obs) = (at.line(), at.r, at.c, at.i);
        let (u1, u2) = (l.a - c, l.b - c);
        let kinv = &at.o.kinv;
        let pl = E3::projected_line(kinv, r, c, l).ok_or(Behind { obs })?;
        let dist = pl.distances(l);
        let ProjectedLine { m, s, pc1, pc2 } = pl;
        // the gradients by the camera-frame end points are needed for the
        // Jacobians and, with a model covariance, for the whitening
        let gradients = at.jacobian || l.model_cov.is_some();
        let mut two = [(0.0, RowVector6::zeros(), Vec3::zeros(), Vec3::zeros()); 2];
        for (k2, q) in [&l.segment.a, &l.segment.b].into_iter().enumerate() {
            let h = Vec3::new(q.x, q.y, 1.0);
            let mh = m.dot(&h);
            two[k2].0 = dist[k2];
            if gradients {
                // dr/dm, then through K^-T to dr/dn: q = K^-1 (dr/dm)^T;
                // dn = -[p_c2]x dp_c1 + [p_c1]x dp_c2, and q^T [a]x = (q x a)^T
                let dr_dm = h / s - Vec3::new(m.x, m.y, 0.0) * (mh / (s * s * s));
                let qv = kinv * dr_dm;
                let (g1, g2) = (pc2.cross(&qv), qv.cross(&pc1));
                two[k2] = (dist[k2], at.chain(&u1, &g1) + at.chain(&u2, &g2), g1, g2);
            }
        }
        match &l.model_cov {
            Some(cov) => {
                let wa = |g: &Vec3| r.tr_mul(g);
                let (a0, b0, a1, b1) = (wa(&two[0].2), wa(&two[0].3), wa(&two[1].2), wa(&two[1].3));
                let cv = |x: &Vec3, y: &Vec3| x.dot(&(cov * y));
                let (sa, sb) = (l.end_sigma(0), l.end_sigma(1));
                // symmetric (Lambda is): one cross term for both places, as
                // the Cholesky factorization reads only the lower triangle
                let cross = cv(&a1, &a0) + cv(&b1, &b0);
                let v = nalgebra::Matrix2::new(
                    sa * sa + cv(&a0, &a0) + cv(&b0, &b0),
                    cross,
                    cross,
                    sb * sb + cv(&a1, &a1) + cv(&b1, &b1),
                );
                let li = v.cholesky().ok_or(Behind { obs })?.l().try_inverse().ok_or(Behind { obs })?;
                for row in 0..2 {
                    let (a, b) = (li[(row, 0)], li[(row, 1)]);
                    let (ra, rb) = (two[0].0, two[1].0);
                    rows.push(Row { r: a * ra + b * rb, j: two[0].1 * a + two[1].1 * b, w: at.ow, obs });
                }
            }
            None => {
                for (e, (res, j, _, _)) in two.into_iter().enumerate() {
                    let s = l.end_sigma(e);
                    rows.push(Row { r: res, j, w: at.ow / (s * s), obs });
                }
            }
        }
        Ok(())
    }
}

/// `L^-1` with `L L^T = Sigma + J_p Lambda_p J_p^T` (eqs. 4.9-4.10): the
/// whitening of a point's two image residuals when its model position has
/// covariance `Lambda_p` or its image covariance `Sigma` is not `s^2 I`
/// (an undistorted measurement); `None` for an exact model point seen
/// with isotropic noise.
fn whitener(p: &super::PointCorrespondence, jp: &nalgebra::Matrix2x3<f64>, r: &Mat3) -> Option<nalgebra::Matrix2<f64>> {
    if p.model_cov.is_none() && p.cov.is_none() {
        return None;
    }
    let mut v = p.image_cov();
    if let Some(cov) = &p.model_cov {
        let jw = jp * r;
        v += jw * cov * jw.transpose();
    }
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
            prob.points.push(PointCorrespondence {
                id: format!("p{i}"),
                xyz: *p,
                uv,
                sigma: 1.0,
                model_cov: None,
                cov: None,
            });
        }
        let (a, b) = (Vec3::new(-1.0, -1.0, 1.0), Vec3::new(2.0, 0.5, -1.0));
        let seg = Segment::new(
            k.project(&pose.transform(&a)).unwrap() + Vec2::new(3.0, 1.0),
            k.project(&pose.transform(&(a + (b - a) * 0.7))).unwrap() + Vec2::new(-1.0, 2.0),
        );
        prob.lines.push(LineCorrespondence {
            id: "l0".into(),
            a,
            b,
            segment: seg,
            sigma: 1.0,
            model_cov: None,
            end_sigma: None,
        });
        (prob, pose)
    }

    /// A line whose measured segment covers only part of its projection (cut
    /// by the image border): E_1's and E_2's rows at the true pose are
    /// whitened by the noise the measured line has at the model end points,
    /// so their chi-square has 2 dof whatever part is measured. With the
    /// end points' sigma at every point (the thesis' weights), the model end
    /// point carried to s = -1.5 from a segment 0.4 of the projection long
    /// has variance 2.5^2 + 1.5^2 = 8.5 times the sigma^2 it was weighted by:
    /// a mean of about 9.5 instead of 2.
    #[test]
    fn a_cut_line_keeps_its_chi_square() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (mut prob, pose) = problem();
        prob.points.clear();
        let k = prob.camera;
        let (a, b) = (prob.lines[0].a, prob.lines[0].b);
        let at = |t: f64| k.project(&pose.transform(&(a + (b - a) * t))).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let noise = Normal::new(0.0, 1.0).unwrap();
        for (model, name) in [(LineModel::E1, "E_1"), (LineModel::E2, "E_2")] {
            for (t0, t1, sigmas) in [(0.6, 1.0, None), (0.0, 1.0, None), (0.3, 0.5, Some([0.5, 2.0]))] {
                let (p0, p1) = (at(t0), at(t1));
                let d = (p1 - p0).normalize();
                let n = Vec2::new(-d.y, d.x);
                let draws = 4000;
                let mut sum = 0.0;
                for _ in 0..draws {
                    let [sa, sb]: [f64; 2] = sigmas.unwrap_or([1.0, 1.0]);
                    prob.lines[0].end_sigma = sigmas;
                    prob.lines[0].segment =
                        Segment::new(p0 + n * (sa * noise.sample(&mut rng)), p1 + n * (sb * noise.sample(&mut rng)));
                    let o = Objective::new(&prob, PointModel::Ep1, model, &pose);
                    let e = o.normalized_error(0, &pose.matrix(), &pose.center(), &mut Vec::new());
                    sum += 2.0 * e * e;
                }
                let mean = sum / draws as f64;
                // chi-square of 2 dof: mean 2, sd of the mean 2 / sqrt(4000) = 0.032;
                // 0.15 is over 4 of them, and E_1's plane carries the noise to
                // first order only (a few % at these slopes)
                assert!((mean - 2.0).abs() < 0.15, "{name}, segment {t0}-{t1}: mean chi-square {mean:.3}, want 2");
            }
        }
    }

    /// A segment measured on its model line's image line but beside the
    /// projected ends is an outlier when the ends are exact, and only then:
    /// pieces within the ends, a longer segment holding them, and overlaps of
    /// half the shorter are not; the error is the run past the ends in sigmas.
    #[test]
    fn a_segment_beside_exact_ends_is_an_outlier() {
        // (the points stay: the line is observation np, after them)
        let (mut prob, pose) = problem();
        let np = prob.points.len();
        let k = prob.camera;
        let (a, b) = (prob.lines[0].a, prob.lines[0].b);
        // a fraction t along the projected model segment, in the image
        let (p0, p1) = (k.project(&pose.transform(&a)).unwrap(), k.project(&pose.transform(&b)).unwrap());
        let at = |t: f64| p0 + (p1 - p0) * t;
        let len = (p1 - p0).norm();
        let (r, c) = (pose.matrix(), pose.center());
        // (not 1: the slack is 3 sigmas, not 3 / sigma)
        prob.lines[0].sigma = 2.0;
        prob.lines[0].end_sigma = None;
        let sigma = prob.lines[0].rms_sigma();
        let slack = 3.0 * sigma / len;
        // (segment from t0 to t1 along the model line, expected run past the ends in px)
        for (t0, t1, beyond) in [
            (0.2, 0.7, None),                      // a piece
            (-0.5, 1.5, None),                     // a longer segment holding it
            (0.4, 1.8, None),                      // shares 0.6 (and the slack): over half the shorter (1)
            (0.6, 1.8, Some((0.8 - slack) * len)), // shares 0.4: under half
            (1.2, 2.0, Some(0.8 * len)),           // wholly past the end
            (-1.0, -0.3, Some(0.7 * len)),         // wholly before the start
        ] {
            prob.lines[0].segment = Segment::new(at(t0), at(t1));
            let got = beyond_ends(&k, &r, &c, &prob.lines[0]);
            match (got, beyond) {
                (None, None) => {}
                (Some(g), Some(w)) => assert!((g - w).abs() < 1e-6 * len, "{t0}-{t1}: {g} px past, want {w}"),
                (g, w) => panic!("{t0}-{t1}: {g:?} against {w:?}"),
            }
        }
        // the error: raised to the run past the ends only with exact ends
        prob.lines[0].segment = Segment::new(at(1.2), at(2.0));
        let mut rows = Vec::new();
        for exact in [false, true] {
            prob.exact_line_ends = exact;
            let o = Objective::new(&prob, PointModel::Ep1, LineModel::E3, &pose);
            let e = o.normalized_error(np, &r, &c, &mut rows);
            let want = if exact { 0.8 * len / sigma } else { 0.0 };
            assert!((e - want).abs() < 1e-6 * (1.0 + want), "exact ends {exact}: error {e}, want {want}");
        }
    }

    /// A line's 2x2 noise that cannot whiten (zero, not finite, not
    /// positive definite) is refused, not turned into rows; a proper one
    /// gives rows whose squares sum to `r' V^-1 r`.
    #[test]
    fn push_whitened_refuses_a_covariance_that_cannot_whiten() {
        let (prob, pose) = problem();
        let o = Objective::new(&prob, PointModel::Ep1, LineModel::E2, &pose);
        let (r, c) = (pose.matrix(), pose.center());
        let at = At { o: &o, i: prob.points.len(), ow: 1.0, r: &r, c: &c, jacobian: false };
        let two = [(1.0, RowVector6::zeros()), (2.0, RowVector6::zeros())];
        let m = nalgebra::Matrix2::new;
        for (v, why) in [
            (m(0.0, 0.0, 0.0, 0.0), "zero"),
            (m(f64::NAN, 0.0, 0.0, 1.0), "NaN first"),
            (m(1.0, 0.0, 0.0, f64::NAN), "NaN second"),
            (m(f64::INFINITY, 0.0, 0.0, 1.0), "infinite first"),
            (m(1.0, 0.0, 0.0, f64::INFINITY), "infinite second"),
            (m(1.0, 2.0, 2.0, 1.0), "not positive definite"),
            (m(1.0, 1.0, 1.0, 1.0), "singular (its 1e-9 raise aside)"),
        ] {
            let mut rows = Vec::new();
            let got = push_whitened(&at, two, &v, &mut rows);
            let refused = got.is_err() && rows.is_empty();
            // a singular V is raised by 1e-9 of its trace and whitens (to a large row)
            assert_eq!(refused, why != "singular (its 1e-9 raise aside)", "{why}: {got:?}, {} rows", rows.len());
        }
        let v = m(4.0, 1.0, 1.0, 2.0);
        let mut rows = Vec::new();
        push_whitened(&at, two, &v, &mut rows).unwrap();
        let rv = nalgebra::Vector2::new(1.0, 2.0);
        let want = (rv.transpose() * v.try_inverse().unwrap() * rv)[(0, 0)];
        let sum: f64 = rows.iter().map(|r| r.r * r.r).sum();
        assert!((sum - want).abs() < 1e-8 * want, "{sum} against {want}");
    }

    /// The residual-only scoring gives the RMS of each observation's rows:
    /// its shortcut for a plain point (no covariance) at sigma 2 too, and
    /// the full rows for a point with an image covariance only and one with
    /// a model covariance only; with two lines, so that lines lie past the
    /// points' indices on both sides of `np`.
    #[test]
    fn normalized_errors_match_the_rows() {
        let (mut prob, pose) = problem();
        prob.points[0].sigma = 2.0;
        let mut with_cov = prob.points[1].clone();
        with_cov.cov = Some(nalgebra::Matrix2::new(4.0, 1.0, 1.0, 2.0));
        let mut with_model = prob.points[1].clone();
        with_model.xyz += Vec3::new(0.3, -0.2, 0.1);
        with_model.model_cov = Some(crate::geometry::Mat3::from_diagonal(&Vec3::new(0.01, 0.02, 0.03)));
        prob.points.extend([with_cov, with_model]);
        let mut second = prob.lines[0].clone();
        second.segment = Segment::new(second.segment.a + Vec2::new(2.0, -1.0), second.segment.b + Vec2::new(-1.5, 0.5));
        prob.lines.push(second);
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

    /// E_1's point rows ([`PixelPlanes`]) weigh the pixel error by its
    /// noise. Exactly: a point at sigma 2 weighs a quarter of itself at 1,
    /// as much as itself with the covariance 4 I, and an observation weight
    /// of 0.5 halves it. Near the image center, the weighted squares of its
    /// two rows are its image error's chi-square, `|e|^2 / sigma^2`, or
    /// `e' C^-1 e` with a full covariance C (correlated), within 10 % (the
    /// rows are the pixel error carried to the point's depth, the weights
    /// take its range; measured 0.99 and 0.92 of it).
    #[test]
    fn pixel_planes_rows_weigh_the_pixel_error_by_its_noise() {
        let (mut prob, pose) = problem();
        let p0 = prob.points[0].clone();
        prob.points[0].sigma = 2.0;
        prob.points[1] = PointCorrespondence { id: "p1".into(), ..p0.clone() };
        let four = nalgebra::Matrix2::new(4.0, 0.0, 0.0, 4.0);
        prob.points.push(PointCorrespondence { id: "p2".into(), cov: Some(four), ..p0.clone() });
        let x = Vec3::new(0.5, -0.5, 1.0);
        let e = Vec2::new(0.9, -0.6);
        let uv = prob.camera.project(&pose.transform(&x)).unwrap() + e;
        let cov = nalgebra::Matrix2::new(4.0, 1.0, 1.0, 2.0);
        prob.points.push(PointCorrespondence {
            id: "p3".into(),
            xyz: x,
            uv,
            sigma: 1.0,
            model_cov: None,
            cov: Some(cov),
        });
        let o = Objective::new(&prob, PointModel::E1, LineModel::E1, &pose);
        let (r, c) = (pose.matrix(), pose.center());
        let chi = |i: usize, ow: f64| {
            let at = At { o: &o, i, ow, r: &r, c: &c, jacobian: true };
            let mut rows = Vec::new();
            PixelPlanes.rows(&at, &mut rows).unwrap();
            assert_eq!(rows.len(), 2);
            rows.iter().map(|r| r.w * r.r * r.r).sum::<f64>()
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
        assert!(close(4.0 * chi(0, 1.0), chi(1, 1.0)), "sigma 2 against 1");
        assert!(close(chi(0, 1.0), chi(2, 1.0)), "sigma 2 against the covariance 4 I");
        assert!(close(2.0 * chi(0, 0.5), chi(0, 1.0)), "the observation's weight");
        let offset = (prob.points[0].uv - prob.camera.project(&pose.transform(&p0.xyz)).unwrap()).norm_squared();
        let full = (e.transpose() * cov.try_inverse().unwrap() * e)[(0, 0)];
        for (i, want) in [(0, offset / 4.0), (3, full)] {
            let got = chi(i, 0.5);
            assert!((got / (0.5 * want) - 1.0).abs() < 0.1, "point {i}: {got} against {}", 0.5 * want);
        }
    }

    /// E_R's row (eq. 2.30) is the cosine between the measured line's
    /// projection plane normal and the rotated model direction `R (b - a)`
    /// (unit): 0 at the true rotation for a segment on the line's
    /// projection (to 1e-12), the sine of the tilt for a model direction
    /// tilted out of that plane (0.02 rad here, to 1e-9), weighted
    /// `(f / sigma)^2` times the observation's weight (exactly: sigma 2 a
    /// quarter of sigma 1, and a weight of 0.5 half).
    #[test]
    fn the_rotation_row_is_the_cosine_to_the_plane_normal() {
        let (mut prob, pose) = problem();
        let k = prob.camera;
        let l = prob.lines[0].clone();
        let ends = [l.a, l.a + (l.b - l.a) * 0.7].map(|p| k.project(&pose.transform(&p)).unwrap());
        prob.lines[0].segment = Segment::new(ends[0], ends[1]);
        let mut tilted = prob.lines[0].clone();
        // the model direction turned 0.02 rad about an axis in the plane, across the line
        let n_world = pose.matrix().transpose() * tilted.segment.line().unwrap().plane_normal(&k);
        let d = (l.b - l.a).normalize();
        let axis = n_world.cross(&d).normalize();
        tilted.b = tilted.a + exp_so3(&(axis * 0.02)) * (l.b - l.a);
        tilted.sigma = 2.0;
        tilted.id = "l1".into();
        prob.lines.push(tilted);
        let o = Objective::new(&prob, PointModel::Ep1, LineModel::ER, &pose);
        let (r, c) = (pose.matrix(), pose.center());
        let row = |i: usize, ow: f64| {
            let at = At { o: &o, i: prob.points.len() + i, ow, r: &r, c: &c, jacobian: true };
            let mut rows = Vec::new();
            ER.rows(&at, &mut rows).unwrap();
            assert_eq!(rows.len(), 1);
            rows[0]
        };
        assert!(row(0, 1.0).r.abs() < 1e-12, "{}", row(0, 1.0).r);
        assert!((row(1, 1.0).r.abs() - 0.02f64.sin()).abs() < 1e-9, "{}", row(1, 1.0).r);
        let f = k.focal();
        assert!((row(0, 1.0).w - f * f).abs() <= 1e-9 * f * f, "{}", row(0, 1.0).w);
        assert!((row(1, 0.5).w - 0.5 * f * f / 4.0).abs() <= 1e-9 * f * f, "{}", row(1, 0.5).w);
    }

    /// E_3's rows (eq. 2.33) are the measured segment's end points' pixel
    /// distances from the projected model line (to 1e-9 px, against the
    /// line through the model end points' projections), weighted by their
    /// noise (sigma 3: a ninth). The projected line exists while one end
    /// point is in front of the camera, and not when both are behind.
    #[test]
    fn e3_rows_are_the_segment_ends_pixel_distances() {
        let (mut prob, pose) = problem();
        prob.lines[0].sigma = 3.0;
        let (k, l) = (prob.camera, prob.lines[0].clone());
        let o = Objective::new(&prob, PointModel::Ep1, LineModel::E3, &pose);
        let (r, c) = (pose.matrix(), pose.center());
        let at = At { o: &o, i: prob.points.len(), ow: 1.0, r: &r, c: &c, jacobian: true };
        let mut rows = Vec::new();
        E3.rows(&at, &mut rows).unwrap();
        let projected = [l.a, l.b].map(|p| k.project(&pose.transform(&p)).unwrap());
        let line = crate::geometry::ImageLine::through(&projected[0], &projected[1]).unwrap();
        for (row, q) in rows.iter().zip([l.segment.a, l.segment.b]) {
            assert!((row.r.abs() - line.distance(&q).abs()).abs() < 1e-9, "{} against {}", row.r, line.distance(&q));
            assert!((row.w - 1.0 / 9.0).abs() < 1e-12, "{}", row.w);
        }
        // the camera looks along +z of its frame: a point 1 unit behind it
        let behind = pose.matrix().transpose() * Vec3::new(0.0, 0.0, -1.0) + c;
        let one = LineCorrespondence { b: behind, ..l.clone() };
        assert!(E3::projected_line(&o.kinv, &r, &c, &one).is_some(), "one end in front");
        let both = LineCorrespondence { a: behind + Vec3::new(0.1, 0.0, 0.0), b: behind, ..l };
        assert!(E3::projected_line(&o.kinv, &r, &c, &both).is_none(), "both ends behind");
    }

    /// With a model covariance on the end points, E_3's two rows are the
    /// segment ends' distances whitened by `L^-1`, `L L^T = V`, where `V` is
    /// each end's own noise (sigma_a^2, sigma_b^2 on the diagonal) plus
    /// `G_a Lambda G_a^T + G_b Lambda G_b^T`, `G_e` the distances' gradient by
    /// model end point `e`. Here `G_e` comes from central differences of the
    /// distances themselves (step 1e-5, smooth: agreement to 1e-6 of a row),
    /// and `Lambda` is correlated and anisotropic, so every entry of `V`
    /// (both ends' parts, the cross terms, the diagonal noise) moves the rows.
    /// The rows must carry it without a Jacobian asked for, too.
    #[test]
    fn e3_rows_with_a_model_covariance_are_whitened_by_its_gradients() {
        let (prob, pose) = problem();
        let lambda = crate::geometry::Mat3::new(0.04, 0.01, -0.005, 0.01, 0.02, 0.004, -0.005, 0.004, 0.09);
        let mut l = prob.lines[0].clone();
        l.model_cov = Some(lambda);
        l.end_sigma = Some([1.5, 0.7]);
        let mut prob = prob;
        prob.lines[0] = l.clone();
        let o = Objective::new(&prob, PointModel::Ep1, LineModel::E3, &pose);
        let (r, c) = (pose.matrix(), pose.center());
        let dist = |l: &LineCorrespondence| {
            let d = E3::projected_line(&o.kinv, &r, &c, l).unwrap().distances(l);
            nalgebra::Vector2::new(d[0], d[1])
        };
        let h = 1e-5;
        let mut v = nalgebra::Matrix2::new(1.5f64 * 1.5, 0.0, 0.0, 0.7 * 0.7);
        for end in 0..2 {
            let mut g = nalgebra::Matrix2x3::zeros();
            for k in 0..3 {
                let (mut lp, mut lm) = (l.clone(), l.clone());
                let (p, m) = if end == 0 { (&mut lp.a, &mut lm.a) } else { (&mut lp.b, &mut lm.b) };
                p[k] += h;
                m[k] -= h;
                g.set_column(k, &((dist(&lp) - dist(&lm)) / (2.0 * h)));
            }
            v += g * lambda * g.transpose();
        }
        // the model part is a sizable share of V, or the test would not see it
        assert!(v[(0, 0)] > 1.2 * 1.5 * 1.5 && v[(1, 1)] > 1.2 * 0.7 * 0.7, "{v}");
        assert!(v[(1, 0)].abs() > 0.05 * (v[(0, 0)] * v[(1, 1)]).sqrt(), "{v}");
        let li = v.cholesky().unwrap().l().try_inverse().unwrap();
        let want = li * dist(&l);
        // the rows' Jacobians are the whitened ones of the unit-weight rows
        let mut plain = prob.clone();
        plain.lines[0].model_cov = None;
        plain.lines[0].end_sigma = None;
        let op = Objective::new(&plain, PointModel::Ep1, LineModel::E3, &pose);
        let at = At { o: &op, i: prob.points.len(), ow: 1.0, r: &r, c: &c, jacobian: true };
        let mut unit = Vec::new();
        E3.rows(&at, &mut unit).unwrap();
        let want_j = [0, 1].map(|i| unit[0].j * li[(i, 0)] + unit[1].j * li[(i, 1)]);
        for jacobian in [false, true] {
            let at = At { o: &o, i: prob.points.len(), ow: 1.0, r: &r, c: &c, jacobian };
            let mut rows = Vec::new();
            E3.rows(&at, &mut rows).unwrap();
            assert_eq!(rows.len(), 2);
            for (row, w) in rows.iter().zip(want.iter()) {
                assert!((row.r - w).abs() < 1e-6 * (1.0 + w.abs()), "jacobian {jacobian}: {} against {w}", row.r);
                assert_eq!(row.w, 1.0);
            }
            if jacobian {
                for (row, j) in rows.iter().zip(want_j.iter()) {
                    assert!((row.j - j).norm() < 1e-9 * (1.0 + j.norm()), "{} against {j}", row.j);
                }
            }
        }
    }

    /// The image-space error: a point's reprojection distance in pixels (the
    /// problem's points are measured (0.7, -0.4) px off their projections:
    /// 0.806 px), a line's RMS distance of its measured end points from the
    /// projected model line; `None` for a point behind the camera.
    #[test]
    fn image_errors_are_pixel_distances() {
        let (mut prob, pose) = problem();
        let (r, c, kinv) = (pose.matrix(), pose.center(), prob.camera.k_inv());
        let want = Vec2::new(0.7, -0.4).norm();
        for i in 0..2 {
            let e = Objective::image_error(&prob, &r, &c, &kinv, i).unwrap();
            assert!((e - want).abs() < 1e-9, "point {i}: {e} against {want}");
        }
        let l = &prob.lines[0];
        let projected = [l.a, l.b].map(|p| prob.camera.project(&pose.transform(&p)).unwrap());
        let line = crate::geometry::ImageLine::through(&projected[0], &projected[1]).unwrap();
        let (da, db) = (line.distance(&l.segment.a), line.distance(&l.segment.b));
        let want = ((da * da + db * db) / 2.0).sqrt();
        let e = Objective::image_error(&prob, &r, &c, &kinv, 2).unwrap();
        assert!(want > 1.0 && (e - want).abs() < 1e-9, "line: {e} against {want}");
        // the camera looks along +z of its frame: a point 1 unit behind it
        prob.points[0].xyz = r.transpose() * Vec3::new(0.0, 0.0, -1.0) + c;
        assert_eq!(Objective::image_error(&prob, &r, &c, &kinv, 0), None);
    }

    /// Every error model's analytic Jacobian agrees with central differences
    /// of its residual along each pose parameter (to 1e-5 relative: the
    /// difference step is 1e-6 and the residuals are smooth), a point
    /// whitened by its full covariance among them.
    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let (mut prob, pose) = problem();
        // and a point with a full (correlated) image covariance, whitened by it
        let uv = prob.camera.project(&pose.transform(&Vec3::new(0.5, -0.5, 1.0))).unwrap() + Vec2::new(0.9, -0.6);
        let cov = Some(nalgebra::Matrix2::new(4.0, 1.0, 1.0, 2.0));
        prob.points.push(PointCorrespondence {
            id: "p2".into(),
            xyz: Vec3::new(0.5, -0.5, 1.0),
            uv,
            sigma: 1.0,
            model_cov: None,
            cov,
        });
        let models = [
            (PointModel::Ep1, LineModel::E3),
            (PointModel::E1, LineModel::E1),
            (PointModel::Ep1, LineModel::E2),
            (PointModel::Ep1, LineModel::ER),
        ];
        // (E_1's and E_2's whitening is the start pose's: fixed, as a fit has it)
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
