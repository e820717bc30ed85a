//! P3P: three points, Grunert's quartic (Haralick et al. 1994, "Review
//! and analysis of solutions of the three point perspective pose estimation
//! problem", section 2.1), the roots polished by Newton's method, and the
//! pose from the three camera-frame points by the triad of each triangle
//! (exact for congruent triangles; Horn's absolute orientation, an SVD, is
//! for more points).

use super::{quartic_roots, triad_pose};
use crate::geometry::{Pose, Vec3};

/// Every pose (up to four) that sees the world points `x` along the unit
/// bearings `f` (camera frame, `f_i ~ R x_i + t`), points in front.
pub fn p3p(f: [Vec3; 3], x: [Vec3; 3]) -> Vec<Pose> {
    let f = f.map(|v| v.normalize());
    // sides opposite the points: a = |x2 - x3|, b = |x1 - x3|, c = |x1 - x2|
    let (a2, b2, c2) = ((x[1] - x[2]).norm_squared(), (x[0] - x[2]).norm_squared(), (x[0] - x[1]).norm_squared());
    if a2 <= 0.0 || b2 <= 0.0 || c2 <= 0.0 {
        return Vec::new();
    }
    let (ca, cb, cg) = (f[1].dot(&f[2]), f[0].dot(&f[2]), f[0].dot(&f[1]));
    let (amc, apc) = ((a2 - c2) / b2, (a2 + c2) / b2);
    let (bmc, bma) = ((b2 - c2) / b2, (b2 - a2) / b2);
    let k4 = (amc - 1.0).powi(2) - 4.0 * c2 / b2 * ca * ca;
    let k3 = 4.0 * (amc * (1.0 - amc) * cb - (1.0 - apc) * ca * cg + 2.0 * c2 / b2 * ca * ca * cb);
    let k2 = 2.0
        * (amc * amc - 1.0 + 2.0 * amc * amc * cb * cb + 2.0 * bmc * ca * ca - 4.0 * apc * ca * cb * cg
            + 2.0 * bma * cg * cg);
    let k1 = 4.0 * (-amc * (1.0 + amc) * cb + 2.0 * a2 / b2 * cg * cg * cb - (1.0 - apc) * ca * cg);
    let k0 = (1.0 + amc).powi(2) - 4.0 * a2 / b2 * cg * cg;
    let mut out = Vec::new();
    for v in quartic_roots([k4, k3, k2, k1, k0]) {
        if v <= 0.0 {
            continue;
        }
        let den = 2.0 * (cg - v * ca);
        if den.abs() < 1e-14 {
            continue;
        }
        let u = ((-1.0 + amc) * v * v - 2.0 * amc * cb * v + 1.0 + amc) / den;
        let s1sq = b2 / (1.0 + v * v - 2.0 * v * cb);
        if u <= 0.0 || s1sq.is_nan() || s1sq <= 0.0 {
            continue;
        }
        // the depths, polished by Newton's method on the three laws of
        // cosines themselves (the quartic's root loses digits near a double
        // root; these equations are the problem's, and two steps take the
        // depths to working precision wherever the root was close)
        let d = polish_depths([s1sq.sqrt(), u * s1sq.sqrt(), v * s1sq.sqrt()], [ca, cb, cg], [a2, b2, c2]);
        let q = [f[0] * d[0], f[1] * d[1], f[2] * d[2]];
        if let Some(pose) = triad_pose(&x, &q) {
            // the three distances must hold (a spurious root does not)
            let fit = (0..3).map(|i| (pose.transform(&x[i]) - q[i]).norm()).fold(0.0, f64::max);
            let size = b2.sqrt().max(c2.sqrt());
            if fit <= 1e-6 * size
                && out
                    .iter()
                    .all(|p: &Pose| p.angle_to(&pose) > 1e-9 || (p.translation - pose.translation).norm() > 1e-9 * size)
            {
                out.push(pose);
            }
        }
    }
    out
}

/// Newton steps on `d2^2 + d3^2 - 2 d2 d3 cos_a = a^2` and its two
/// companions (the sides opposite each point), from `d`, while they lower
/// the largest residual and it is above rounding; at most three.
fn polish_depths(mut d: [f64; 3], cos: [f64; 3], side2: [f64; 3]) -> [f64; 3] {
    let [ca, cb, cg] = cos;
    let f = |d: &[f64; 3]| {
        [
            d[1] * d[1] + d[2] * d[2] - 2.0 * d[1] * d[2] * ca - side2[0],
            d[0] * d[0] + d[2] * d[2] - 2.0 * d[0] * d[2] * cb - side2[1],
            d[0] * d[0] + d[1] * d[1] - 2.0 * d[0] * d[1] * cg - side2[2],
        ]
    };
    let worst = |r: &[f64; 3]| r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut r = f(&d);
    // (a simple root is already exact to rounding: nothing to do)
    let tol = 1e-13 * side2.iter().fold(0.0f64, |m, v| m.max(*v));
    for _ in 0..3 {
        if worst(&r) <= tol {
            break;
        }
        let j = crate::geometry::Mat3::new(
            0.0,
            2.0 * (d[1] - d[2] * ca),
            2.0 * (d[2] - d[1] * ca),
            2.0 * (d[0] - d[2] * cb),
            0.0,
            2.0 * (d[2] - d[0] * cb),
            2.0 * (d[0] - d[1] * cg),
            2.0 * (d[1] - d[0] * cg),
            0.0,
        );
        let Some(step) = j.lu().solve(&Vec3::new(r[0], r[1], r[2])) else { break };
        let next = [d[0] - step[0], d[1] - step[1], d[2] - step[2]];
        let rn = f(&next);
        // (a NaN residual or depth stops it too)
        let (wn, w) = (worst(&rn), worst(&r));
        if wn.is_nan() || wn >= w || next.iter().any(|v| v.is_nan() || *v <= 0.0) {
            break;
        }
        (d, r) = (next, rn);
    }
    d
}

#[cfg(test)]
mod tests {
    use super::super::p3l::tests::{best, random_point, random_pose, same_set};
    use super::*;
    use rand::SeedableRng;

    /// A random pose and three points it sees: (bearings, world points).
    fn random_problem(rng: &mut impl rand::Rng) -> (Pose, [Vec3; 3], [Vec3; 3]) {
        let truth = random_pose(rng);
        let pts: [(Vec3, Vec3); 3] = std::array::from_fn(|_| random_point(rng, &truth));
        (truth, pts.map(|p| p.0), pts.map(|p| p.1))
    }

    /// On exact data one of P3P's poses is the truth (rotation, and center
    /// over the scene size) for 500 random configurations: measured 1.9e-14
    /// at the median and 3.4e-10 at worst with the depths polished (4.0e-7
    /// without: a near-double root of the quartic loses half the digits),
    /// asserted at 1e-13 and 1e-9; every pose it returns sees the three
    /// points along their bearings.
    #[test]
    fn p3p_recovers_the_pose() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(17);
        let mut errs = Vec::new();
        for _ in 0..500 {
            let (truth, f, x) = random_problem(&mut rng);
            let poses = p3p(f, x);
            assert!(!poses.is_empty() && poses.len() <= 4, "{} poses", poses.len());
            for p in &poses {
                for i in 0..3 {
                    let b = p.transform(&x[i]);
                    assert!(b.z > 0.0 && b.normalize().dot(&f[i]) > 1.0 - 1e-9);
                }
            }
            errs.push(best(&poses, &truth));
        }
        errs.sort_by(f64::total_cmp);
        let (median, worst) = (errs[250], errs[499]);
        assert!(median < 1e-13 && worst < 1e-9, "median {median}, worst {worst}");
    }

    /// Every real solution: the same three points taken in another order
    /// give the same set of poses (each of one within 1e-9 of one of the
    /// other), for 500 random configurations; measured 499 of 500.
    #[test]
    fn p3p_finds_the_same_solutions_in_any_order() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(23);
        let mut same = 0;
        for _ in 0..500 {
            let (_, f, x) = random_problem(&mut rng);
            let (a, b) = (p3p(f, x), p3p([f[2], f[0], f[1]], [x[2], x[0], x[1]]));
            same += (a.len() == b.len() && same_set(&a, &b, 1e-9)) as usize;
        }
        assert!(same >= 495, "the same solution set in {same} of 500");
    }

    /// Degenerate configurations give no pose or finite ones, never NaN:
    /// collinear world points, two coincident, bearings that coincide.
    #[test]
    fn p3p_degenerate_gives_no_nan() {
        let x = [Vec3::new(0.0, 0.0, 5.0), Vec3::new(1.0, 0.0, 5.0), Vec3::new(2.0, 0.0, 5.0)];
        let f = x.map(|p| p.normalize());
        let y = [Vec3::new(0.0, 0.0, 5.0), Vec3::new(0.0, 0.0, 5.0), Vec3::new(1.0, 1.0, 6.0)];
        let g = y.map(|p| p.normalize());
        let z = [Vec3::new(0.0, 0.0, 5.0), Vec3::new(1.0, 0.0, 5.0), Vec3::new(0.0, 1.0, 6.0)];
        let h = [z[0].normalize(), z[0].normalize(), z[2].normalize()];
        for (f, x) in [(f, x), (g, y), (h, z)] {
            for p in p3p(f, x) {
                assert!(p.is_finite(), "{p:?}");
            }
        }
    }
}
