//! The rotations of the problems with lines: `n1 . R v1 = 0` (a line's
//! direction in its image plane) and two equations `<C_k, R> = 0` linear in
//! the rotation's entries (`<C, R> = sum C_ij R_ij`).
//!
//! Every rotation with `R v1` orthogonal to `n1` is `R = Rot(n1, a) Rot(u, b)
//! R0`, with `u` a unit vector orthogonal to `n1` and `R0 v1 = u`: `a` turns
//! `R v1` in the plane, `b` turns about it. With `Rot(w, c) = w w' +
//! cos c (I - w w') + sin c [w]x`, each equation is bilinear in `(1, cos a, sin a)`
//! and `(1, cos b, sin b)`: `A_k cos b + B_k sin b + C_k = 0`, with `A_k`,
//! `B_k`, `C_k` linear in `(1, cos a, sin a)`. The two give `(cos b, sin b)`
//! by Cramer's rule, and `cos^2 b + sin^2 b = 1` is, in `t = tan(a/2)`, a
//! polynomial of degree 8 (PoseLib's p3ll reaches the same degree).

use super::real_roots;
use crate::geometry::{Mat3, Vec3};

/// A polynomial in `t`, ascending powers.
type Poly = Vec<f64>;

fn mul(p: &[f64], q: &[f64]) -> Poly {
    let mut out = vec![0.0; p.len() + q.len() - 1];
    for (i, a) in p.iter().enumerate() {
        for (j, b) in q.iter().enumerate() {
            out[i + j] += a * b;
        }
    }
    out
}

fn sub(p: &[f64], q: &[f64]) -> Poly {
    let n = p.len().max(q.len());
    (0..n).map(|i| p.get(i).copied().unwrap_or(0.0) - q.get(i).copied().unwrap_or(0.0)).collect()
}

fn add(p: &[f64], q: &[f64]) -> Poly {
    let n = p.len().max(q.len());
    (0..n).map(|i| p.get(i).copied().unwrap_or(0.0) + q.get(i).copied().unwrap_or(0.0)).collect()
}

/// `Rot(w, c) = P0 + cos c P1 + sin c P2`.
fn parts(w: &Vec3) -> [Mat3; 3] {
    let ww = w * w.transpose();
    [ww, Mat3::identity() - ww, w.cross_matrix()]
}

fn rot(p: &[Mat3; 3], c: f64, s: f64) -> Mat3 {
    p[0] + p[1] * c + p[2] * s
}

/// Every rotation (up to 8) with `n1 . R v1 = 0` and `<c[k], R> = 0`.
pub(super) fn rotations(n1: &Vec3, v1: &Vec3, c: [&Mat3; 2]) -> Vec<Mat3> {
    let (n1, v1) = (n1.normalize(), v1.normalize());
    if !(n1.iter().all(|x| x.is_finite()) && v1.iter().all(|x| x.is_finite())) {
        return Vec::new();
    }
    // u: orthogonal to n1; R0 takes v1 to u (a half turn when they are opposite)
    let helper = if n1.x.abs() < 0.8 { Vec3::x() } else { Vec3::y() };
    let u = n1.cross(&helper).normalize();
    let r0 = match nalgebra::Rotation3::rotation_between(&v1, &u) {
        Some(r) => *r.matrix(),
        None => {
            let axis = v1.cross(&helper).normalize();
            2.0 * axis * axis.transpose() - Mat3::identity()
        }
    };
    let (p, q) = (parts(&n1), parts(&u));
    // m[k][i][j] = <C_k, P_i Q_j R0>: the coefficient of basis_i(a) basis_j(b)
    let mut m = [[[0.0; 3]; 3]; 2];
    for (k, ck) in c.iter().enumerate() {
        for i in 0..3 {
            for j in 0..3 {
                m[k][i][j] = ck.component_mul(&(p[i] * q[j] * r0)).sum();
            }
        }
    }
    // a linear form x0 + x1 cos a + x2 sin a, times (1 + t^2), in t
    let quad = |x: [f64; 3]| vec![x[0] + x[1], 2.0 * x[2], x[0] - x[1]];
    let form = |k: usize, j: usize| quad([m[k][0][j], m[k][1][j], m[k][2][j]]);
    // A_k: cos b's coefficient (j = 1), B_k: sin b's (j = 2), C_k: the rest (j = 0)
    let (a0, b0, c0) = (form(0, 1), form(0, 2), form(0, 0));
    let (a1, b1, c1) = (form(1, 1), form(1, 2), form(1, 0));
    let cos_num = sub(&mul(&b0, &c1), &mul(&b1, &c0));
    let sin_num = sub(&mul(&a1, &c0), &mul(&a0, &c1));
    let den = sub(&mul(&a0, &b1), &mul(&a1, &b0));
    let f = sub(&add(&mul(&cos_num, &cos_num), &mul(&sin_num, &sin_num)), &mul(&den, &den));
    let scale = f.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return Vec::new();
    }
    let mut angles: Vec<f64> = real_roots(&f).into_iter().map(|t| 2.0 * t.atan()).collect();
    // a = pi is t = infinity: the degree drops there
    if f.len() == 9 && f[8].abs() <= 1e-9 * scale {
        angles.push(std::f64::consts::PI);
    }
    let lin = |k: usize, j: usize, ca: f64, sa: f64| m[k][0][j] + m[k][1][j] * ca + m[k][2][j] * sa;
    let mut out: Vec<Mat3> = Vec::new();
    for a in angles {
        let (sa, ca) = a.sin_cos();
        let (ka0, kb0, kc0) = (lin(0, 1, ca, sa), lin(0, 2, ca, sa), lin(0, 0, ca, sa));
        let (ka1, kb1, kc1) = (lin(1, 1, ca, sa), lin(1, 2, ca, sa), lin(1, 0, ca, sa));
        let d = ka0 * kb1 - ka1 * kb0;
        let size = ka0.abs().max(kb0.abs()).max(ka1.abs()).max(kb1.abs());
        if d.is_nan() || d.abs() <= 1e-12 * size * size {
            continue;
        }
        let (cb, sb) = ((kb0 * kc1 - kb1 * kc0) / d, (ka1 * kc0 - ka0 * kc1) / d);
        let norm = cb.hypot(sb);
        if !(norm.is_finite() && (norm - 1.0).abs() < 1e-3) {
            continue;
        }
        let r = rot(&p, ca, sa) * rot(&q, cb / norm, sb / norm) * r0;
        if out.iter().all(|o| (o - r).norm() > 1e-9) {
            out.push(r);
        }
    }
    out
}
