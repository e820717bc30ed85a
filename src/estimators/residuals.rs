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
use crate::geometry::{skew, Mat3, Pose, Vec2, Vec3, Vec6};
use nalgebra::{Matrix3x6, RowVector3, RowVector6};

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
}

/// The point is behind the camera (or on its plane): the model cannot be evaluated.
#[derive(Clone, Copy, Debug)]
pub struct Behind {
    pub obs: usize,
}

impl<'a> Objective<'a> {
    /// `start` fixes the E_1 weights: image sigma times distance over focal length.
    pub fn new(
        problem: &'a PoseProblem,
        points: PointModel,
        lines: LineModel,
        start: &Pose,
    ) -> Self {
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
        let e1_weights = problem
            .lines
            .iter()
            .map(|l| [w_of(&l.a, l.sigma), w_of(&l.b, l.sigma)])
            .collect();
        let e1_point_weights = problem
            .points
            .iter()
            .map(|p| w_of(&p.xyz, p.sigma))
            .collect();
        Objective {
            problem,
            points,
            lines,
            obs_weights: vec![1.0; problem.n_obs()],
            image_lines,
            e1_weights,
            e1_point_weights,
        }
    }

    /// All residual rows at `pose`, into `rows` (cleared first).
    pub fn linearize(&self, pose: &Pose, rows: &mut Vec<Row>) -> Result<(), Behind> {
        rows.clear();
        let k = &self.problem.camera;
        let r = pose.matrix();
        let c = pose.center();
        let np = self.problem.points.len();
        for (i, p) in self.problem.points.iter().enumerate() {
            let ow = self.obs_weights[i];
            if ow == 0.0 {
                continue;
            }
            let (pc, jpc) = point_jacobian(&r, &c, &p.xyz);
            match self.points {
                PointModel::Ep1 => {
                    let (uv, jp) = k.project_with_jacobian(&pc).ok_or(Behind { obs: i })?;
                    let j = jp * jpc;
                    let w = ow / (p.sigma * p.sigma);
                    let d = uv - p.uv;
                    rows.push(Row {
                        r: d.x,
                        j: j.row(0).into(),
                        w,
                        obs: i,
                    });
                    rows.push(Row {
                        r: d.y,
                        j: j.row(1).into(),
                        w,
                        obs: i,
                    });
                }
                PointModel::E1 => {
                    let w = ow * self.e1_point_weights[i];
                    for n in pixel_planes(k, &p.uv) {
                        rows.push(Row {
                            r: n.dot(&pc),
                            j: n.transpose() * jpc,
                            w,
                            obs: i,
                        });
                    }
                }
            }
        }
        for (li, l) in self.problem.lines.iter().enumerate() {
            let obs = np + li;
            let ow = self.obs_weights[obs];
            if ow == 0.0 {
                continue;
            }
            let (line, n) = &self.image_lines[li];
            let w_img = ow / (l.sigma * l.sigma);
            match self.lines {
                LineModel::ER => {
                    // eq. 2.30; d(R d)/d(dphi) = R [d]x (see Pose::perturbed)
                    let d = (l.b - l.a).normalize();
                    let rd = r * d;
                    let jphi = n.transpose() * r * skew(&d);
                    let f = k.focal();
                    let w = ow * (f * f) / (l.sigma * l.sigma);
                    let j = RowVector6::new(jphi[0], jphi[1], jphi[2], 0.0, 0.0, 0.0);
                    rows.push(Row {
                        r: n.dot(&rd),
                        j,
                        w,
                        obs,
                    });
                }
                LineModel::E1 => {
                    // eq. 2.31, one row per model end point
                    for (e, p) in [&l.a, &l.b].into_iter().enumerate() {
                        let (pc, jpc) = point_jacobian(&r, &c, p);
                        let w = ow * self.e1_weights[li][e];
                        rows.push(Row {
                            r: n.dot(&pc),
                            j: n.transpose() * jpc,
                            w,
                            obs,
                        });
                    }
                }
                LineModel::E2 => {
                    // eq. 2.32: projected model end point to the infinite image line
                    let lrow = RowVector3::new(line.l.x, line.l.y, 0.0);
                    for p in [&l.a, &l.b] {
                        let (pc, jpc) = point_jacobian(&r, &c, p);
                        let (uv, jp) = k.project_with_jacobian(&pc).ok_or(Behind { obs })?;
                        let j = lrow.fixed_columns::<2>(0) * jp * jpc;
                        rows.push(Row {
                            r: line.distance(&uv),
                            j,
                            w: w_img,
                            obs,
                        });
                    }
                }
                LineModel::E3 => {
                    // eq. 2.33: image end point to the infinite projected model line,
                    // the line m = K^-T (p_c1 x p_c2) (eqs. 2.17-2.21 for general K)
                    let (pc1, j1) = point_jacobian(&r, &c, &l.a);
                    let (pc2, j2) = point_jacobian(&r, &c, &l.b);
                    if pc1.z <= 0.0 && pc2.z <= 0.0 {
                        return Err(Behind { obs });
                    }
                    let kit = k.k_inv().transpose();
                    let m = kit * pc1.cross(&pc2);
                    let s = (m.x * m.x + m.y * m.y).sqrt();
                    if s.is_nan() || s <= 1e-300 {
                        return Err(Behind { obs });
                    }
                    // dm/dx = K^-T (-[p_c2]x J1 + [p_c1]x J2)
                    let dm: Matrix3x6<f64> = kit * (skew(&pc1) * j2 - skew(&pc2) * j1);
                    for q in [&l.segment.a, &l.segment.b] {
                        let h = Vec3::new(q.x, q.y, 1.0);
                        let mh = m.dot(&h);
                        let dr_dm =
                            h.transpose() / s - RowVector3::new(m.x, m.y, 0.0) * (mh / (s * s * s));
                        rows.push(Row {
                            r: mh / s,
                            j: dr_dm * dm,
                            w: w_img,
                            obs,
                        });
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
            out.push(
                k.project(&pose.transform(&p.xyz))
                    .map(|uv| (uv - p.uv).norm()),
            );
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

/// `p_c = R (p - C)` and its 3x6 Jacobian `[R [p - C]x | -R]` (from eq. 2.35 in world axes).
pub fn point_jacobian(r: &Mat3, c: &Vec3, p: &Vec3) -> (Vec3, Matrix3x6<f64>) {
    let u = p - c;
    let pc = r * u;
    let mut j = Matrix3x6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(r * skew(&u)));
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-r));
    (pc, j)
}

/// Unit normals (camera axes) of the planes through the optical center and
/// the image column and row of a pixel: a point lies on both exactly when it
/// projects to the pixel. The E_1 form of a point correspondence.
pub fn pixel_planes(k: &crate::geometry::Intrinsics, uv: &Vec2) -> [Vec3; 2] {
    let kt = k.k().transpose();
    [
        (kt * Vec3::new(1.0, 0.0, -uv.x)).normalize(),
        (kt * Vec3::new(0.0, 1.0, -uv.y)).normalize(),
    ]
}

/// The 6-vector view of a row, for accumulating.
pub fn row_vec(j: &RowVector6<f64>) -> Vec6 {
    j.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::{LineCorrespondence, PointCorrespondence};
    use crate::geometry::{exp_so3, Intrinsics, Segment};

    fn problem() -> (PoseProblem, Pose) {
        let mut k = Intrinsics::new(640.0, 480.0, 500.0, 520.0, 310.0, 250.0);
        k.skew = 3.0;
        let pose = Pose::from_center(
            exp_so3(&Vec3::new(0.1, -0.2, 0.05)),
            &Vec3::new(0.5, -0.3, -6.0),
        );
        let mut prob = PoseProblem::new(k);
        for (i, p) in [Vec3::new(1.0, 0.5, 2.0), Vec3::new(-1.0, 1.0, 0.0)]
            .iter()
            .enumerate()
        {
            let uv = k.project(&pose.transform(p)).unwrap() + Vec2::new(0.7, -0.4);
            prob.points.push(PointCorrespondence {
                id: format!("p{i}"),
                xyz: *p,
                uv,
                sigma: 1.0,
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
        });
        (prob, pose)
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
                    let sign = if rp[i].r * row.r < 0.0 && row.r.abs() > 1e-3 {
                        -1.0
                    } else {
                        1.0
                    };
                    let num = (sign * rp[i].r - sign * rm[i].r) / (2.0 * h);
                    let tol = 1e-5 * (1.0 + row.j.norm());
                    assert!(
                        (num - row.j[k]).abs() < tol,
                        "{pm:?}/{lm:?} row {i} param {k}: {num} vs {}",
                        row.j[k]
                    );
                }
            }
        }
    }
}
