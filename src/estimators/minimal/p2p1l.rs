//! P2P1L: two points and a line. With the first point's depth `s`, `t = s
//! f1 - R x1`; the line's point gives `s = -n . R (x - x1) / (n . f1)`, and
//! the second point's two equations `m_k . (R (x2 - x1) + s f1) = 0` (`m_k`
//! orthogonal to `f2`), times `n . f1`, are linear in the rotation's
//! entries; with the line's direction, [`super::line_rotation`] (degree 8).
//! (The point with the larger `|n . f|` anchors: the other may lie on the
//! line's plane.)

use super::{add_anchored, line_rotation::rotations, point_residual, SeenLine};
use crate::geometry::{Mat3, Pose, Vec3};

/// Two unit vectors orthogonal to `f` and to each other.
pub(super) fn orthogonal_pair(f: &Vec3) -> [Vec3; 2] {
    let helper = if f.x.abs() < 0.8 { Vec3::x() } else { Vec3::y() };
    let m1 = f.cross(&helper).normalize();
    [m1, f.cross(&m1).normalize()]
}

/// Every pose that sees the two points (bearings `f`, world points `x`)
/// and the line, points in front.
pub fn p2p1l(f: [Vec3; 2], x: [Vec3; 2], line: SeenLine) -> Vec<Pose> {
    let f = f.map(|v| v.normalize());
    let (i, j) = if line.n.dot(&f[0]).abs() >= line.n.dot(&f[1]).abs() { (0, 1) } else { (1, 0) };
    let (f1, x1, f2, x2) = (f[i], x[i], f[j], x[j]);
    let nf = line.n.dot(&f1);
    if nf.abs() < 1e-12 {
        return Vec::new();
    }
    let (d, e) = (x2 - x1, line.x - x1);
    let m = orthogonal_pair(&f2);
    let c: [Mat3; 2] = m.map(|mk| nf * mk * d.transpose() - mk.dot(&f1) * line.n * e.transpose());
    let size = d.norm().max(e.norm()).max(1e-300);
    let mut out = Vec::new();
    for r in rotations(&line.n, &line.v, [&c[0], &c[1]]) {
        let s = -line.n.dot(&(r * e)) / nf;
        add_anchored(&mut out, &r, &f1, &x1, s, size, |pose| {
            point_residual(pose, &f2, &x2) < 1e-6 && line.residual(pose) < 1e-6 && pose.transform(&line.x).z > 0.0
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::p3l::tests::{best, check_accuracy, random_line, random_point, random_pose, same_set};
    use super::*;
    use rand::SeedableRng;

    /// On exact data, 500 random problems (a pose looking at a box 4-8
    /// units ahead): the truth among the poses, rotation plus center over
    /// the depth, to 1e-12 at the median, 1e-10 at the 99th percentile and
    /// 1e-8 at worst; every pose fitting; and the same set of poses from
    /// the problem posed another way (another octic, whose roots one way
    /// misses the other finds) in 99 % of them. Measured: median 2.5e-15, 99th 1.7e-13, worst 1.4e-9; 498 of 500.
    #[test]
    fn p2p1l_recovers_the_pose_and_every_solution() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(41);
        let (mut errs, mut same) = (Vec::new(), 0);
        for _ in 0..500 {
            let truth = random_pose(&mut rng);
            let (pa, pb) = (random_point(&mut rng, &truth), random_point(&mut rng, &truth));
            let l = random_line(&mut rng, &truth);
            let poses = p2p1l([pa.0, pb.0], [pa.1, pb.1], l);
            assert!(poses.len() <= 8);
            errs.push(best(&poses, &truth));
            // the line's point moved along the line: the same problem, another polynomial
            let moved = SeenLine { x: l.x + 0.7 * l.v, ..l };
            same += same_set(&poses, &p2p1l([pa.0, pb.0], [pa.1, pb.1], moved), 1e-6) as usize;
        }
        check_accuracy("p2p1l", &mut errs, same);
    }

    /// Degenerate: the two points the same, or the line's plane through
    /// both bearings: nothing wrong comes out (no NaN; any pose fits).
    #[test]
    fn p2p1l_degenerate_gives_no_nan() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let truth = random_pose(&mut rng);
        let p = random_point(&mut rng, &truth);
        let l = random_line(&mut rng, &truth);
        for pose in p2p1l([p.0, p.0], [p.1, p.1], l) {
            assert!(pose.translation.iter().all(|v| v.is_finite()));
        }
        let on = SeenLine { n: p.0.cross(&Vec3::new(0.0, 0.0, 1.0)).normalize(), ..l };
        for pose in p2p1l([p.0, p.0], [p.1, p.1], on) {
            assert!(pose.translation.iter().all(|v| v.is_finite()));
        }
    }
}
