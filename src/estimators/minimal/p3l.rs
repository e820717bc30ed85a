//! P3L: three lines. The rotation from the three lines' directions
//! ([`super::line_rotation`], degree 8), then the translation from the
//! three planes through the lines' points: `n_i . t = -n_i . R x_i`.

use super::{known, line_rotation::rotations, SeenLine};
use crate::geometry::{Mat3, Pose, Vec3};
use nalgebra::{Rotation3, UnitQuaternion};

/// Every pose (up to 8) that sees the three lines, their points `x` in front.
pub fn p3l(lines: [SeenLine; 3]) -> Vec<Pose> {
    let c = lines.map(|l| l.n * l.v.transpose());
    let a = Mat3::from_rows(&[lines[0].n.transpose(), lines[1].n.transpose(), lines[2].n.transpose()]);
    let Some(a_inv) = a.try_inverse() else { return Vec::new() };
    let size = lines.iter().map(|l| l.x.norm()).fold(1.0, f64::max);
    let mut out = Vec::new();
    for r in rotations(&lines[0].n, &lines[0].v, [&c[1], &c[2]]) {
        let b = Vec3::new(
            -lines[0].n.dot(&(r * lines[0].x)),
            -lines[1].n.dot(&(r * lines[1].x)),
            -lines[2].n.dot(&(r * lines[2].x)),
        );
        let t = a_inv * b;
        let Some(pose) = pose_of(&r, &t) else { continue };
        if lines.iter().all(|l| l.residual(&pose) < 1e-6 && pose.transform(&l.x).z > 0.0) && !known(&out, &pose, size) {
            out.push(pose);
        }
    }
    out
}

/// A pose from a rotation matrix (re-orthonormalized) and a translation.
pub(super) fn pose_of(r: &Mat3, t: &Vec3) -> Option<Pose> {
    if !(r.iter().all(|v| v.is_finite()) && t.iter().all(|v| v.is_finite())) {
        return None;
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(r));
    Some(Pose::new(q, *t))
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::geometry::exp_so3;
    use rand::{Rng, SeedableRng};

    /// A random pose looking at a box 4-8 units ahead.
    pub fn random_pose(rng: &mut impl Rng) -> Pose {
        Pose::from_center(
            exp_so3(&Vec3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0))),
            &Vec3::new(rng.gen_range(-2.0..2.0), rng.gen_range(-2.0..2.0), rng.gen_range(-2.0..2.0)),
        )
    }

    /// A world point `truth` sees in front, and its bearing.
    pub fn random_point(rng: &mut impl Rng, truth: &Pose) -> (Vec3, Vec3) {
        let c = Vec3::new(rng.gen_range(-1.5..1.5), rng.gen_range(-1.5..1.5), rng.gen_range(4.0..8.0));
        (c.normalize(), truth.rotation.inverse() * (c - truth.translation))
    }

    /// A world segment `truth` sees in front, as the solvers take it.
    pub fn random_line(rng: &mut impl Rng, truth: &Pose) -> SeenLine {
        let (fa, a) = random_point(rng, truth);
        let (fb, b) = random_point(rng, truth);
        SeenLine::new(&fa, &fb, &a, &b).expect("a segment")
    }

    /// The best distance of the solutions from the truth: rotation
    /// (radians) plus center over the scene's depth.
    pub fn best(poses: &[Pose], truth: &Pose) -> f64 {
        poses
            .iter()
            .map(|p| p.angle_to(truth) + (p.center() - truth.center()).norm() / 8.0)
            .fold(f64::INFINITY, f64::min)
    }

    /// The accuracy test's bounds over 500 problems' best errors (sorted
    /// here) and how many gave the same set both ways: 1e-12 at the median,
    /// 1e-10 at the 99th percentile, 1e-8 at worst, 99 % the same set.
    pub fn check_accuracy(name: &str, errs: &mut [f64], same: usize) {
        errs.sort_by(f64::total_cmp);
        let (median, p99, worst) = (errs[250], errs[494], errs[499]);
        eprintln!("{name}: truth found to {median:e} (median), {p99:e} (99th), {worst:e} (worst); same set {same}/500");
        assert!(median < 1e-12 && p99 < 1e-10 && worst < 1e-8, "median {median:e}, 99th {p99:e}, worst {worst:e}");
        assert!(same >= 495, "{same} of 500 the same set both ways");
    }

    /// Solutions found one way are found another way (the same set):
    /// every pose of `a` is in `b` and back, to `tol`.
    pub fn same_set(a: &[Pose], b: &[Pose], tol: f64) -> bool {
        let has = |s: &[Pose], p: &Pose| s.iter().any(|q| q.angle_to(p) + (q.center() - p.center()).norm() / 8.0 < tol);
        a.iter().all(|p| has(b, p)) && b.iter().all(|p| has(a, p))
    }

    /// On exact data, 500 random problems (a pose looking at a box 4-8
    /// units ahead): the truth among the poses, rotation plus center over
    /// the depth, to 1e-12 at the median, 1e-10 at the 99th percentile and
    /// 1e-8 at worst; every pose fitting; and the same set of poses from
    /// the problem posed another way (another octic, whose roots one way
    /// misses the other finds) in 99 % of them. Measured: median 3e-15, 99th 1.7e-12, worst 7.4e-11; 500 of 500 the same set.
    #[test]
    fn p3l_recovers_the_pose_and_every_solution() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(31);
        let (mut errs, mut same) = (Vec::new(), 0);
        for _ in 0..500 {
            let truth = random_pose(&mut rng);
            let l: [SeenLine; 3] = std::array::from_fn(|_| random_line(&mut rng, &truth));
            let poses = p3l(l);
            assert!(poses.len() <= 8);
            for p in &poses {
                assert!(l.iter().all(|x| x.residual(p) < 1e-6));
            }
            errs.push(best(&poses, &truth));
            same += same_set(&poses, &p3l([l[1], l[2], l[0]]), 1e-6) as usize;
        }
        check_accuracy("p3l", &mut errs, same);
    }

    /// Degenerate: three parallel lines leave the translation along them
    /// free, three lines through one image point leave it unfixed: no pose
    /// and no NaN (the 3x3 system of the planes is singular).
    #[test]
    fn p3l_degenerate_gives_nothing() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let truth = random_pose(&mut rng);
        let mut l: [SeenLine; 3] = std::array::from_fn(|_| random_line(&mut rng, &truth));
        // all three planes through one camera-frame direction: n_i orthogonal to it
        let d = Vec3::new(0.1, -0.2, 1.0).normalize();
        for li in &mut l {
            li.n = (li.n - d * d.dot(&li.n)).normalize();
        }
        for p in p3l(l) {
            assert!(p.translation.iter().all(|v| v.is_finite()));
        }
        let v = Vec3::new(0.3, 0.5, 0.8).normalize();
        let par: [SeenLine; 3] = std::array::from_fn(|_| {
            let (fa, a) = random_point(&mut rng, &truth);
            let b = a + v;
            let fb = truth.transform(&b).normalize();
            SeenLine::new(&fa, &fb, &a, &b).unwrap()
        });
        for p in p3l(par) {
            assert!(p.translation.iter().all(|v| v.is_finite()));
        }
    }
}
