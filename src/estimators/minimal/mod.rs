//! Minimal solvers: poses from the fewest correspondences that fix them,
//! as hypotheses for the starts of the estimators (modern systems'
//! practice, PoseLib and OpenCV among them: the thesis samples rotations
//! instead, whose basins a small field of view makes narrow). One file per
//! problem, as PoseLib has them:
//!
//! - [`p3p`]: three points (Grunert's quartic);
//! - [`p2p1l`]: two points and a line; [`p1p2l`]: a point and two lines;
//!   [`p3l`]: three lines. The three with lines share one core
//!   (`line_rotation`): every rotation that keeps one line's direction in
//!   its image plane and satisfies two more equations linear in the
//!   rotation's entries, from a polynomial of degree 8 (the problems' known
//!   degree; PoseLib's p2p1ll / p1p2ll / p3ll solve the same problems).
//!
//! A point is a unit bearing `f` (camera frame) and its world point `x`:
//! `f ~ R x + t`. A line is a [`SeenLine`].

mod line_rotation;
mod p1p2l;
mod p2p1l;
mod p3l;
mod p3p;

use crate::geometry::{Mat3, Pose, Vec3};
use nalgebra::{Rotation3, UnitQuaternion};

pub use p1p2l::p1p2l;
pub use p2p1l::p2p1l;
pub use p3l::p3l;
pub use p3p::p3p;

/// A model line as an image sees it: `n`, the unit normal (camera frame)
/// of the plane through the camera center and the image segment; `x`, a
/// point of the 3D line (its segment's midpoint: the solvers ask it to be
/// in front of the camera), `v` its direction (world frame). A pose sees it
/// when `n . (R x + t) = 0` and `n . (R v) = 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeenLine {
    pub n: Vec3,
    pub x: Vec3,
    pub v: Vec3,
}

impl SeenLine {
    /// From the segment's end points as camera-frame rays and the model
    /// segment's end points `a`, `b`; `None` when either is degenerate.
    pub fn new(ray_a: &Vec3, ray_b: &Vec3, a: &Vec3, b: &Vec3) -> Option<SeenLine> {
        let n = ray_a.cross(ray_b);
        let v = b - a;
        let (nn, vn) = (n.norm(), v.norm());
        (nn > 1e-12 * ray_a.norm() * ray_b.norm() && vn > 0.0 && nn.is_finite() && vn.is_finite()).then(|| SeenLine {
            n: n / nn,
            x: (a + b) / 2.0,
            v: v / vn,
        })
    }

    /// The pose's larger residual of the two line equations, over the
    /// distance of `x` (so that it is an angle, radians).
    pub fn residual(&self, pose: &Pose) -> f64 {
        let c = pose.transform(&self.x);
        (self.n.dot(&c).abs() / c.norm().max(1e-300)).max(self.n.dot(&(pose.rotation * self.v)).abs())
    }
}

/// The pose's residual of a point: the angle (radians) between the bearing
/// `f` and the point in the camera frame; `f64::INFINITY` behind the camera.
pub fn point_residual(pose: &Pose, f: &Vec3, x: &Vec3) -> f64 {
    let c = pose.transform(x);
    let cos = c.dot(f) / (c.norm() * f.norm());
    if cos > 0.0 {
        (1.0 - cos.min(1.0)).max(0.0).sqrt() * std::f64::consts::SQRT_2
    } else {
        f64::INFINITY
    }
}

/// Whether `pose` is already in `poses` (rotation and translation to 1e-9
/// of `size`).
fn known(poses: &[Pose], pose: &Pose, size: f64) -> bool {
    poses.iter().any(|p| p.angle_to(pose) <= 1e-9 && (p.translation - pose.translation).norm() <= 1e-9 * size)
}

/// The point solvers' last step: the pose with rotation `r` that puts the
/// world point `x` at depth `s` along the unit bearing `f` (`t = s f - R x`),
/// added to `out` when `s` is a positive depth, the pose `fits` (every
/// constraint of the problem holds) and `out` does not hold it already.
fn add_anchored(out: &mut Vec<Pose>, r: &Mat3, f: &Vec3, x: &Vec3, s: f64, size: f64, fits: impl Fn(&Pose) -> bool) {
    if s.is_nan() || s <= 0.0 {
        return;
    }
    if let Some(pose) = p3l::pose_of(r, &(f * s - r * x)) {
        if point_residual(&pose, f, x) < 1e-6 && fits(&pose) && !known(out, &pose, size) {
            out.push(pose);
        }
    }
}

/// The real roots of `c[0] x^4 + c[1] x^3 + c[2] x^2 + c[3] x + c[4]`, in
/// closed form (Ferrari: the depressed quartic split into two quadratics
/// by a root of its resolvent cubic; a small negative discriminant, a
/// double root under rounding, read as zero), each polished by Newton's
/// method on the quartic itself. A hundred nanoseconds, where the companion
/// matrix's eigenvalues took microseconds (P3P runs once per RANSAC sample).
pub fn quartic_roots(c: [f64; 5]) -> Vec<f64> {
    let scale = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) || c[0].abs() < 1e-14 * scale {
        return Vec::new();
    }
    let (a, b, cc, d) = (c[1] / c[0], c[2] / c[0], c[3] / c[0], c[4] / c[0]);
    // x = y - a/4: y^4 + p y^2 + q y + r
    let a2 = a * a;
    let p = b - 3.0 * a2 / 8.0;
    let q = cc - a * b / 2.0 + a2 * a / 8.0;
    let r = d - a * cc / 4.0 + a2 * b / 16.0 - 3.0 * a2 * a2 / 256.0;
    let size = 1.0 + p.abs() + q.abs().sqrt() + r.abs().sqrt();
    let mut ys: Vec<f64> = Vec::with_capacity(4);
    let mut quadratic = |s: f64, t: f64| {
        // y^2 + s y + t = 0
        let disc = s * s - 4.0 * t;
        let disc = if disc < 0.0 && disc > -1e-10 * size * size { 0.0 } else { disc };
        if disc >= 0.0 {
            let sq = disc.sqrt();
            ys.push((-s + sq) / 2.0);
            if sq > 0.0 {
                ys.push((-s - sq) / 2.0);
            }
        }
    };
    if q.abs() <= 1e-14 * size * size * size {
        // biquadratic: y^2 = z, z^2 + p z + r = 0
        let disc = p * p - 4.0 * r;
        let disc = if disc < 0.0 && disc > -1e-10 * size.powi(4) { 0.0 } else { disc };
        if disc >= 0.0 {
            for z in [(-p + disc.sqrt()) / 2.0, (-p - disc.sqrt()) / 2.0] {
                if z >= 0.0 {
                    ys.push(z.sqrt());
                    ys.push(-z.sqrt());
                } else if z > -1e-10 * size * size {
                    ys.push(0.0);
                }
            }
        }
    } else {
        // the resolvent cubic 8 m^3 + 8 p m^2 + (2 p^2 - 8 r) m - q^2 = 0 has a positive root
        let m = largest_cubic_root(1.0, p, p * p / 4.0 - r, -q * q / 8.0);
        if !(m > 0.0 && m.is_finite()) {
            return Vec::new();
        }
        let s = (2.0 * m).sqrt();
        quadratic(-s, p / 2.0 + m + q / (2.0 * s));
        quadratic(s, p / 2.0 + m - q / (2.0 * s));
    }
    let f = |x: f64| (((c[0] * x + c[1]) * x + c[2]) * x + c[3]) * x + c[4];
    let df = |x: f64| ((4.0 * c[0] * x + 3.0 * c[1]) * x + 2.0 * c[2]) * x + c[3];
    ys.into_iter().filter_map(|y| polish(y - a / 4.0, f, df, 8)).collect()
}

/// Newton's method from `x` on `f` (derivative `df`), at most `steps`
/// steps, until a step is below 1e-15 of `x`; `None` if it leaves the reals.
fn polish(mut x: f64, f: impl Fn(f64) -> f64, df: impl Fn(f64) -> f64, steps: usize) -> Option<f64> {
    for _ in 0..steps {
        let dv = df(x);
        if dv == 0.0 {
            break;
        }
        let step = f(x) / dv;
        x -= step;
        if step.abs() <= 1e-15 * (1.0 + x.abs()) {
            break;
        }
    }
    x.is_finite().then_some(x)
}

/// The largest real root of `a m^3 + b m^2 + c m + d` (a != 0), by the
/// trigonometric or Cardano form and two Newton steps.
fn largest_cubic_root(a: f64, b: f64, c: f64, d: f64) -> f64 {
    let (b, c, d) = (b / a, c / a, d / a);
    // m = z - b/3: z^3 + pz + q
    let p = c - b * b / 3.0;
    let q = 2.0 * b * b * b / 27.0 - b * c / 3.0 + d;
    let disc = q * q / 4.0 + p * p * p / 27.0;
    let z = if disc > 0.0 {
        let sq = disc.sqrt();
        (-q / 2.0 + sq).cbrt() + (-q / 2.0 - sq).cbrt()
    } else if p < 0.0 {
        // three real roots: the largest of 2 sqrt(-p/3) cos((acos(...) - 2 pi k) / 3)
        let rr = (-p / 3.0).sqrt();
        let arg = (3.0 * q / (2.0 * p * rr)).clamp(-1.0, 1.0);
        2.0 * rr * (arg.acos() / 3.0).cos()
    } else {
        (-q).cbrt()
    };
    let mut m = z - b / 3.0;
    for _ in 0..2 {
        let fv = ((m + b) * m + c) * m + d;
        let dv = (3.0 * m + 2.0 * b) * m + c;
        if dv != 0.0 {
            m -= fv / dv;
        }
    }
    m
}

/// The pose taking three world points `x` to the camera-frame points `q`
/// when their triangles are congruent (a minimal solver's output): the
/// rotation from the two triangles' orthonormal frames (the triad method),
/// the translation from the centroids. `None` for a degenerate triangle.
pub fn triad_pose(x: &[Vec3; 3], q: &[Vec3; 3]) -> Option<Pose> {
    let frame = |p: &[Vec3; 3]| -> Option<Mat3> {
        let e1 = (p[1] - p[0]).try_normalize(1e-300)?;
        let e3 = e1.cross(&(p[2] - p[0])).try_normalize(1e-300)?;
        Some(Mat3::from_columns(&[e1, e3.cross(&e1), e3]))
    };
    let r = frame(q)? * frame(x)?.transpose();
    if !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let r = *rot.to_rotation_matrix().matrix();
    Some(Pose::new(rot, (q[0] + q[1] + q[2]) / 3.0 - r * ((x[0] + x[1] + x[2]) / 3.0)))
}

/// The real roots of the polynomial with coefficients `c` (ascending
/// powers: `c[0] + c[1] x + ...`), of any degree: leading coefficients
/// below 1e-13 of the largest dropped, the roots of the companion matrix
/// with an imaginary part under 1e-6 of their size kept, each polished by
/// Newton's method.
pub fn real_roots(c: &[f64]) -> Vec<f64> {
    let scale = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return Vec::new();
    }
    let mut d = c.len();
    while d > 0 && c[d - 1].abs() <= 1e-13 * scale {
        d -= 1;
    }
    if d < 2 {
        return Vec::new();
    }
    let f = |x: f64| c[..d].iter().rev().fold(0.0, |acc, v| acc * x + v);
    let df = |x: f64| c[1..d].iter().enumerate().rev().fold(0.0, |acc, (i, v)| acc * x + (i + 1) as f64 * v);
    // nalgebra's `complex_eigenvalues` iterates its Schur decomposition
    // without a bound, and a companion matrix with nearly double roots can
    // keep its shifts from converging for ever. Bounded, as
    // LAPACK's hseqr bounds it (30 sweeps an eigenvalue); when that fails,
    // the reversed polynomial (roots 1/x), then the companion matrix
    // perturbed by 1e-12 of its scale (Newton then polishes the roots
    // back onto the polynomial's own).
    let reversed: Vec<f64> = c[..d].iter().rev().copied().collect();
    let candidates = companion_roots(&c[..d], 0.0)
        .or_else(|| {
            (c[0].abs() > 1e-13 * scale)
                .then(|| companion_roots(&reversed, 0.0))
                .flatten()
                .map(|r| r.into_iter().filter(|x| *x != 0.0).map(|x| 1.0 / x).collect())
        })
        .or_else(|| companion_roots(&c[..d], 1e-12))
        .unwrap_or_default();
    // (Newton halves the error of a double root a step: 40 steps at most)
    candidates.into_iter().filter_map(|x| polish(x, f, df, 40)).collect()
}

/// The real eigenvalues (imaginary part under 1e-6 of their size) of the
/// companion matrix of `c` (ascending powers, `c[last]` not zero), each
/// off-diagonal entry perturbed by `jitter` of the matrix' scale; `None`
/// when the Schur decomposition does not converge in 30 sweeps an
/// eigenvalue.
fn companion_roots(c: &[f64], jitter: f64) -> Option<Vec<f64>> {
    let deg = c.len() - 1;
    let lead = c[deg];
    let mut m = nalgebra::DMatrix::<f64>::zeros(deg, deg);
    for j in 0..deg {
        m[(0, j)] = -c[deg - 1 - j] / lead;
    }
    for i in 1..deg {
        m[(i, i - 1)] = 1.0;
    }
    if jitter > 0.0 {
        let size = m.amax().max(1.0);
        for i in 1..deg {
            m[(i - 1, i)] += jitter * size * i as f64;
        }
    }
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let schur = nalgebra::linalg::Schur::try_new(m, f64::EPSILON, 30 * deg)?;
    Some(schur.complex_eigenvalues().iter().filter(|z| z.im.abs() <= 1e-6 * (1.0 + z.re.abs())).map(|z| z.re).collect())
}

/// Horn's absolute orientation: the rotation and translation with
/// `q_i = R p_i + t` in the least-squares sense (three or more pairs).
pub fn absolute_orientation(p: &[Vec3], q: &[Vec3]) -> Option<Pose> {
    let n = p.len().min(q.len());
    if n < 3 {
        return None;
    }
    let (cp, cq) = (p.iter().sum::<Vec3>() / n as f64, q.iter().sum::<Vec3>() / n as f64);
    let mut h = Mat3::zeros();
    for i in 0..n {
        h += (q[i] - cq) * (p[i] - cp).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    let r = u * Mat3::from_diagonal(&Vec3::new(1.0, 1.0, d)) * vt;
    if !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Some(Pose::new(rot, cq - r * cp))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartic_roots_of_a_known_polynomial() {
        // (x - 1)(x + 2)(x - 3)(x - 0.5)
        let mut r = quartic_roots([1.0, -2.5, -4.0, 8.5, -3.0]);
        r.sort_by(f64::total_cmp);
        let want = [-2.0, 0.5, 1.0, 3.0];
        assert_eq!(r.len(), 4);
        for (a, b) in r.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{r:?}");
        }
    }

    #[test]
    fn real_roots_of_a_known_octic() {
        // (x - 1)(x + 2)(x - 3)(x - 0.5)(x^2 + 1)(x + 0.25)(x - 4): six real roots
        let roots = [1.0, -2.0, 3.0, 0.5, -0.25, 4.0];
        let mut c = vec![1.0];
        let mul = |c: &[f64], q: &[f64]| {
            let mut out = vec![0.0; c.len() + q.len() - 1];
            for (i, a) in c.iter().enumerate() {
                for (j, b) in q.iter().enumerate() {
                    out[i + j] += a * b;
                }
            }
            out
        };
        for r in roots {
            c = mul(&c, &[-r, 1.0]);
        }
        c = mul(&c, &[1.0, 0.0, 1.0]);
        let mut got = real_roots(&c);
        got.sort_by(f64::total_cmp);
        let mut want = roots.to_vec();
        want.sort_by(f64::total_cmp);
        assert_eq!(got.len(), 6, "{got:?}");
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-10, "{got:?}");
        }
    }

    /// An octic from an outdoor frame's P1P2L whose companion matrix kept
    /// nalgebra's unbounded Schur iteration going for ever (nearly double
    /// roots at 1.0350065 and -0.9661775, numpy's `roots`): the roots come
    /// back, each a root of the polynomial, and the call returns.
    #[test]
    fn real_roots_of_nearly_double_roots_return() {
        let c = [
            3.5777477184324864e-8,
            -3.3198415368616145e-7,
            9.731953379967602e-6,
            2.360097318266765e-6,
            -1.948846047517518e-5,
            -2.3600973182667657e-6,
            9.731953379967607e-6,
            3.319841536861617e-7,
            3.577747718432493e-8,
        ];
        let roots = real_roots(&c);
        for want in [1.0350065, -0.9661775] {
            assert!(roots.iter().any(|r| (r - want).abs() < 1e-6), "{want} not in {roots:?}");
        }
        let f = |x: f64| c.iter().rev().fold(0.0, |acc, v| acc * x + v);
        assert!(roots.iter().all(|r| f(*r).abs() < 1e-16), "{roots:?}");
    }
}
