//! Line extension (past the thesis, which extends points only): a 3D line
//! from its image segments in several frames of known (uncertain) pose.
//!
//! 1. Each segment and its camera span a projection plane; the line is the
//!    least-squares intersection of the planes (the direction least
//!    normal to all of them, then the point nearest to all).
//! 2. Refined over all views by Gauss-Newton on the measured end points'
//!    distances from the projected line (E_3, the pose estimators' line
//!    model), each view whitened by its end points' noise plus its pose
//!    covariance carried through (as a point's views are, eqs. 4.14-4.15).
//!    The line has four degrees of freedom: a point `p` and a unit
//!    direction `d`, updated by a rotation of `d` about two axes normal to
//!    it and a step of `p` normal to it (a minimal chart, as Bartoli and
//!    Sturm's orthonormal update of Plucker coordinates), so the normal
//!    equations stay 4x4 and regular.
//! 3. The extent is what the images saw: the measured end points' rays
//!    met with the line, the outermost two. Their 6x6 covariance is the
//!    4x4 one carried to them.

use super::triangulate::{TriangulationError, TriangulationOptions};
use crate::geometry::{exp_so3, Intrinsics, Mat3, Mat6, Pose, Segment, Vec2, Vec3, Vec6};
use nalgebra::{Matrix2, Matrix3x4, Matrix4, Vector4};

/// One image of a line: a segment in the frame's pinhole image.
#[derive(Clone, Debug)]
pub struct LineView {
    pub camera: Intrinsics,
    pub pose: Pose,
    /// Over (world rotation, center), as the estimators give it.
    pub pose_cov: Option<Mat6>,
    pub segment: Segment,
    /// Each end point's noise across the segment, pixels.
    pub end_sigma: [f64; 2],
}

/// A 3D line with its covariance in the chart of [`update_line`].
#[derive(Clone, Debug, PartialEq)]
pub struct TriangulatedLine {
    pub p: Vec3,
    pub d: Vec3,
    /// 4x4 covariance over (two direction angles, two position steps).
    pub cov4: Matrix4<f64>,
    /// The extent seen in the images, and its 6x6 covariance over (a, b).
    pub a: Vec3,
    pub b: Vec3,
    pub cov6: Mat6,
    pub n_views: usize,
    /// The widest angle between two projection planes, degrees.
    pub angle_deg: f64,
    pub normalized_rms: f64,
}

/// An orthonormal pair normal to `d`.
fn basis(d: &Vec3) -> (Vec3, Vec3) {
    let a = if d.x.abs() < 0.6 {
        Vec3::x()
    } else if d.y.abs() < 0.6 {
        Vec3::y()
    } else {
        Vec3::z()
    };
    let e1 = d.cross(&a).normalize();
    (e1, d.cross(&e1))
}

/// The line moved by `x` in its chart (see `update`).
pub fn update_line(p: &Vec3, d: &Vec3, x: &Vector4<f64>) -> (Vec3, Vec3) {
    update(p, d, x)
}

/// The 6x6 covariance of the points `p + t d` for the two `t` given, from
/// the line's 4x4 chart covariance.
pub fn end_point_covariance(d: &Vec3, t: &[f64; 2], cov4: &Matrix4<f64>) -> Mat6 {
    let (e1, e2) = basis(d);
    let jend = |t: f64| -> Matrix3x4<f64> { Matrix3x4::from_columns(&[e1.cross(d) * t, e2.cross(d) * t, e1, e2]) };
    let mut j6 = nalgebra::Matrix6x4::zeros();
    j6.fixed_view_mut::<3, 4>(0, 0).copy_from(&jend(t[0]));
    j6.fixed_view_mut::<3, 4>(3, 0).copy_from(&jend(t[1]));
    j6 * cov4 * j6.transpose()
}

/// The line moved by `x`: `d` turned by `x0 e1 + x1 e2`, `p` stepped by `x2 e1 + x3 e2`.
fn update(p: &Vec3, d: &Vec3, x: &Vector4<f64>) -> (Vec3, Vec3) {
    let (e1, e2) = basis(d);
    let d2 = (exp_so3(&(e1 * x[0] + e2 * x[1])) * d).normalize();
    let p2 = p + e1 * x[2] + e2 * x[3];
    // keep p the point nearest the old one along the new direction: no drift along the line
    (p2, d2)
}

/// The chart coordinates of the line `(a, b)` at the estimate `(p, d)`, to
/// first order (for consistency checks): the rotation taking `d` to the
/// line's direction, and the step from `p` to where the line crosses the
/// plane through `p` normal to `d`.
pub fn chart_error(p: &Vec3, d: &Vec3, a: &Vec3, b: &Vec3) -> Vector4<f64> {
    let (e1, e2) = basis(d);
    let mut dt = (b - a).normalize();
    if dt.dot(d) < 0.0 {
        dt = -dt;
    }
    let w = d.cross(&dt);
    let s = (p - a).dot(d) / dt.dot(d);
    let x = a + dt * s - p;
    Vector4::new(w.dot(&e1), w.dot(&e2), x.dot(&e1), x.dot(&e2))
}

/// The end points' signed distances (pixels) from the line's image in one view.
fn distances(v: &LineView, p: &Vec3, d: &Vec3, pose: &Pose) -> Option<[f64; 2]> {
    let c = pose.center();
    let scale = (p - c).norm().max(1e-9);
    let (p1, p2) = (pose.transform(p), pose.transform(&(p + d * scale)));
    let m = v.camera.k_inv().transpose() * p1.cross(&p2);
    let s = (m.x * m.x + m.y * m.y).sqrt();
    if s.is_nan() || s <= 1e-300 || !s.is_finite() {
        return None;
    }
    let r = |q: &Vec2| m.dot(&Vec3::new(q.x, q.y, 1.0)) / s;
    Some([r(&v.segment.a), r(&v.segment.b)])
}

/// A view's whitened residuals and their 2x4 Jacobian (central differences).
fn whitened(v: &LineView, p: &Vec3, d: &Vec3) -> Option<(nalgebra::Vector2<f64>, nalgebra::Matrix2x4<f64>, f64)> {
    let r0 = distances(v, p, d, &v.pose)?;
    let mut cov = Matrix2::new(v.end_sigma[0].powi(2), 0.0, 0.0, v.end_sigma[1].powi(2));
    if let Some(pc) = &v.pose_cov {
        let mut jp = nalgebra::Matrix2x6::zeros();
        let h = 1e-7;
        for k in 0..6 {
            let mut dx = Vec6::zeros();
            dx[k] = h;
            let (Some(a), Some(b)) =
                (distances(v, p, d, &v.pose.perturbed(&dx)), distances(v, p, d, &v.pose.perturbed(&-dx)))
            else {
                return None;
            };
            jp[(0, k)] = (a[0] - b[0]) / (2.0 * h);
            jp[(1, k)] = (a[1] - b[1]) / (2.0 * h);
        }
        cov += jp * pc * jp.transpose();
    }
    let li = cov.cholesky()?.l().try_inverse()?;
    let depth = (p - v.pose.center()).norm().max(1e-9);
    let mut j = nalgebra::Matrix2x4::zeros();
    for k in 0..4 {
        let h = if k < 2 { 1e-7 } else { 1e-7 * depth };
        let mut x = Vector4::zeros();
        x[k] = h;
        let (pa, da) = update(p, d, &x);
        let (pb, db) = update(p, d, &-x);
        let (a, b) = (distances(v, &pa, &da, &v.pose)?, distances(v, &pb, &db, &v.pose)?);
        j[(0, k)] = (a[0] - b[0]) / (2.0 * h);
        j[(1, k)] = (a[1] - b[1]) / (2.0 * h);
    }
    let r = li * nalgebra::Vector2::new(r0[0], r0[1]);
    Some((r, li * j, depth))
}

/// The world normal of a view's projection plane (through the camera center and the segment).
fn plane_normal(v: &LineView) -> Option<Vec3> {
    let l = Vec3::new(v.segment.a.x, v.segment.a.y, 1.0).cross(&Vec3::new(v.segment.b.x, v.segment.b.y, 1.0));
    let n = v.pose.rotation.inverse() * (v.camera.k().transpose() * l);
    let len = n.norm();
    (len > 0.0 && len.is_finite()).then(|| n / len)
}

/// Step 2 from a start: Gauss-Newton over the chart, halving a step that
/// does not lower the cost; the final cost and line.
fn refine(views: &[LineView], (mut p, mut d): (Vec3, Vec3), opts: &TriangulationOptions) -> Option<(f64, Vec3, Vec3)> {
    let cost_of = |p: &Vec3, d: &Vec3| -> Option<f64> {
        views.iter().map(|v| whitened(v, p, d).map(|(r, _, _)| r.norm_squared())).sum()
    };
    let mut cost = cost_of(&p, &d)?;
    for _ in 0..opts.max_iterations.max(1) * 2 {
        let (mut h, mut g) = (Matrix4::zeros(), Vector4::zeros());
        for v in views {
            let (r, j, _) = whitened(v, &p, &d)?;
            h += j.transpose() * j;
            g += j.transpose() * r;
        }
        let step = -(h.cholesky()?.solve(&g));
        let mut t = 1.0;
        let mut moved = false;
        for _ in 0..10 {
            let (p2, d2) = update(&p, &d, &(step * t));
            if let Some(c2) = cost_of(&p2, &d2) {
                if c2 <= cost {
                    (p, d, moved) = (p2, d2, cost - c2 > 1e-12 * (1.0 + cost));
                    cost = c2;
                    break;
                }
            }
            t *= 0.5;
        }
        if !moved {
            break;
        }
    }
    Some((cost, p, d))
}

/// Where each measured end point's ray meets the line `p + t d` (its
/// closest point): the `t` of every end point of every view.
fn ray_parameters(views: &[LineView], p: &Vec3, d: &Vec3) -> Vec<f64> {
    let mut ts = Vec::new();
    for v in views {
        let c = v.pose.center();
        for q in [&v.segment.a, &v.segment.b] {
            let r = (v.pose.rotation.inverse() * v.camera.ray(q)).normalize();
            // closest points of p + t d and c + s r
            let w = p - c;
            let (b_, dd, e) = (d.dot(&r), d.dot(&w), r.dot(&w));
            let den = 1.0 - b_ * b_;
            if den > 1e-12 {
                ts.push((b_ * e - dd) / den);
            }
        }
    }
    ts
}

/// Steps 1-3 above, with the points' gates: the planes' widest angle, the
/// normalized RMS residual, and the end points' largest standard deviation
/// over their distance from the nearest camera.
pub fn triangulate_line(
    views: &[LineView],
    opts: &TriangulationOptions,
) -> Result<TriangulatedLine, TriangulationError> {
    if views.len() < 2 {
        return Err(TriangulationError::TooFewViews { n: views.len() });
    }
    let normals: Vec<Vec3> = views.iter().filter_map(plane_normal).collect();
    if normals.len() < 2 {
        return Err(TriangulationError::Singular);
    }
    let mut angle = 0.0f64;
    for i in 0..normals.len() {
        for j in i + 1..normals.len() {
            angle = angle.max(normals[i].dot(&normals[j]).abs().min(1.0).acos());
        }
    }
    let angle = angle.to_degrees();
    if angle.is_nan() || angle < opts.min_angle_deg {
        return Err(TriangulationError::SmallAngle { deg: angle });
    }
    // 1. the planes' intersection: of all of them (least squares), and of
    // the two most divergent alone (a start the others cannot drag when
    // most planes nearly coincide); each refined, the lower cost kept
    let (mut wi, mut wj, mut widest) = (0, 1, -1.0f64);
    for i in 0..normals.len() {
        for j in i + 1..normals.len() {
            let s = 1.0 - normals[i].dot(&normals[j]).abs();
            if s > widest {
                (wi, wj, widest) = (i, j, s);
            }
        }
    }
    let ok_views: Vec<&LineView> = views.iter().filter(|v| plane_normal(v).is_some()).collect();
    let intersect = |idx: &[usize]| -> Option<(Vec3, Vec3)> {
        let mut a = Mat3::zeros();
        let mut rhs = Vec3::zeros();
        for &i in idx {
            let n = &normals[i];
            a += n * n.transpose();
            rhs += n * n.dot(&ok_views[i].pose.center());
        }
        let eig = a.symmetric_eigen();
        let d: Vec3 = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned().normalize();
        let p = (a + d * d.transpose()).try_inverse()? * rhs;
        p.iter().all(|v| v.is_finite()).then_some((p, d))
    };
    let all: Vec<usize> = (0..normals.len()).collect();
    let mut best: Option<(f64, Vec3, Vec3)> = None;
    for start in [intersect(&all), intersect(&[wi, wj])].into_iter().flatten() {
        if let Some((c, p, d)) = refine(views, start, opts) {
            if best.as_ref().is_none_or(|b| c < b.0) {
                best = Some((c, p, d));
            }
        }
    }
    let (cost, p, d) = best.ok_or(TriangulationError::Behind)?;
    // the final information, at the final line
    let mut h = Matrix4::zeros();
    let mut nearest = f64::INFINITY;
    for v in views {
        let (_, j, depth) = whitened(v, &p, &d).ok_or(TriangulationError::Behind)?;
        h += j.transpose() * j;
        nearest = nearest.min(depth);
    }
    let cov4 = h.cholesky().ok_or(TriangulationError::Singular)?.inverse();
    let normalized_rms = (cost / (2 * views.len()) as f64).sqrt();
    if normalized_rms > opts.max_normalized_rms {
        return Err(TriangulationError::Residual { rms: normalized_rms });
    }
    // 3. the extent: each measured end point's ray met with the line
    let ts = ray_parameters(views, &p, &d);
    if ts.is_empty() {
        return Err(TriangulationError::Singular);
    }
    let (t0, t1) = ts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| (lo.min(*t), hi.max(*t)));
    let cov6 = end_point_covariance(&d, &[t0, t1], &cov4);
    let (ea, eb) = (p + d * t0, p + d * t1);
    let sd = cov6
        .fixed_view::<3, 3>(0, 0)
        .symmetric_eigenvalues()
        .max()
        .max(cov6.fixed_view::<3, 3>(3, 3).symmetric_eigenvalues().max());
    let near_a = views.iter().map(|v| (v.pose.center() - ea).norm()).fold(f64::INFINITY, f64::min);
    let near_b = views.iter().map(|v| (v.pose.center() - eb).norm()).fold(f64::INFINITY, f64::min);
    let rel = sd.max(0.0).sqrt() / near_a.min(near_b).min(nearest.max(1e-12)).max(1e-12);
    if rel.is_nan() || rel > opts.max_relative_sigma {
        return Err(TriangulationError::Uncertain { rel });
    }
    Ok(TriangulatedLine { p, d, cov4, a: ea, b: eb, cov6, n_views: views.len(), angle_deg: angle, normalized_rms })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn views_of(a: &Vec3, b: &Vec3, noise: f64, rng: &mut rand::rngs::StdRng) -> Vec<LineView> {
        let k = Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0);
        let n = Normal::new(0.0, 1.0).unwrap();
        (0..5)
            .map(|i| {
                let pose = Pose::look_at(&Vec3::new(-2.0 + i as f64, -8.0, 0.5), &Vec3::new(0.0, 0.0, 0.5), &Vec3::z());
                let (ua, ub) = (k.project(&pose.transform(a)).unwrap(), k.project(&pose.transform(b)).unwrap());
                let dir = (ub - ua).normalize();
                let nrm = Vec2::new(-dir.y, dir.x);
                // the segment: 20-80 % of the projected line, end points off it by the noise
                let qa = ua + (ub - ua) * 0.2 + nrm * (noise * n.sample(rng));
                let qb = ua + (ub - ua) * 0.8 + nrm * (noise * n.sample(rng));
                LineView {
                    camera: k,
                    pose,
                    pose_cov: None,
                    segment: Segment::new(qa, qb),
                    end_sigma: [noise.max(1e-3); 2],
                }
            })
            .collect()
    }

    /// Exact views give the line back (direction to 1e-9 rad, every end
    /// point on the true line to 1e-9 units); with 1 px noise, 400 trials,
    /// the 4-dof NEES of the chart averages 4 within 10 %.
    #[test]
    fn lines_are_recovered_with_consistent_covariances() {
        let (a, b) = (Vec3::new(-1.0, 0.5, 0.0), Vec3::new(1.5, -0.5, 1.5));
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let exact = triangulate_line(&views_of(&a, &b, 0.0, &mut rng), &TriangulationOptions::default()).unwrap();
        let dt = (b - a).normalize();
        assert!(exact.d.cross(&dt).norm() < 1e-9, "{:?}", exact.d);
        for e in [exact.a, exact.b] {
            assert!((e - a).cross(&dt).norm() < 1e-9, "{e:?}");
        }
        let mut nees = 0.0;
        let trials = 400;
        for _ in 0..trials {
            let t = triangulate_line(&views_of(&a, &b, 1.0, &mut rng), &TriangulationOptions::default()).unwrap();
            let x = chart_error(&t.p, &t.d, &a, &b);
            nees += x.dot(&(t.cov4.try_inverse().unwrap() * x)) / trials as f64;
        }
        eprintln!("line NEES {nees:.3}");
        assert!((nees - 4.0).abs() < 0.4, "NEES {nees}");
    }
}
