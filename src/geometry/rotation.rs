//! Rotations (Appendix A): unit quaternions for large rotations, rotation
//! vectors for small ones, and the uniform samplings of Appendix B.

use super::{Mat3, Vec3};
use nalgebra::{Quaternion, UnitQuaternion};

/// The cross-product matrix `[v]x`, so that `[v]x w = v x w`.
pub fn skew(v: &Vec3) -> Mat3 {
    Mat3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Rotation vector to unit quaternion (Rodrigues, eq. 2.36; Appendix A's
/// "3D rotation vector for small angles", composed as a quaternion).
pub fn exp_so3(w: &Vec3) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*w)
}

/// Unit quaternion to rotation vector, angle in [0, pi].
pub fn log_so3(q: &UnitQuaternion<f64>) -> Vec3 {
    q.scaled_axis()
}

/// The rotation groups of the regular polyhedra, used as uniform samples of
/// the rotation space when no initial estimate exists (section 2.4.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RotationGroup {
    /// 12 rotations of the tetrahedron (Appendix B, first set).
    Tetrahedral,
    /// 24 rotations of the octahedron and cube (Appendix B, second set).
    Octahedral,
    /// 60 rotations of the icosahedron and dodecahedron (Horn, ref. 35).
    Icosahedral,
}

impl RotationGroup {
    pub fn from_size(n: usize) -> Option<Self> {
        match n {
            12 => Some(RotationGroup::Tetrahedral),
            24 => Some(RotationGroup::Octahedral),
            60 => Some(RotationGroup::Icosahedral),
            _ => None,
        }
    }

    /// The group's unit quaternions, one of each +-q pair, identity first and
    /// the tetrahedral twelve in the order of Table 2.2.
    pub fn samples(self) -> Vec<UnitQuaternion<f64>> {
        let b = 0.5;
        let mut qs: Vec<[f64; 4]> = vec![
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [b, b, b, b],
            [-b, b, b, b],
            [b, -b, b, b],
            [b, b, -b, b],
            [b, b, b, -b],
            [b, b, -b, -b],
            [b, -b, b, -b],
            [b, -b, -b, b],
        ];
        match self {
            RotationGroup::Tetrahedral => {}
            RotationGroup::Octahedral => {
                // The 12 quaternions with two entries +-1/sqrt(2) (sign-normalized).
                let c = std::f64::consts::FRAC_1_SQRT_2;
                for i in 0..4 {
                    for j in (i + 1)..4 {
                        for s in [1.0, -1.0] {
                            let mut q = [0.0; 4];
                            q[i] = c;
                            q[j] = s * c;
                            qs.push(q);
                        }
                    }
                }
            }
            RotationGroup::Icosahedral => {
                // The binary icosahedral group: the 24 Hurwitz units above and
                // the 96 even permutations of (0, +-1, +-phi, +-1/phi)/2, halved by +-q.
                let phi = (1.0 + 5f64.sqrt()) / 2.0;
                let base = [0.0, 0.5, 0.5 * phi, 0.5 / phi];
                let even_perms = even_permutations_of_4();
                let mut extra = Vec::new();
                for p in &even_perms {
                    for signs in 0..8u32 {
                        let mut q = [0.0; 4];
                        let mut bit = 0;
                        for (slot, &src) in p.iter().enumerate() {
                            let mut v = base[src];
                            if src != 0 {
                                if signs >> bit & 1 == 1 {
                                    v = -v;
                                }
                                bit += 1;
                            }
                            q[slot] = v;
                        }
                        extra.push(q);
                    }
                }
                for q in extra {
                    // keep one of each antipodal pair: first nonzero entry positive
                    let first = q.iter().find(|v| v.abs() > 1e-12).copied().unwrap_or(1.0);
                    if first > 0.0 {
                        qs.push(q);
                    }
                }
            }
        }
        qs.iter().map(|q| UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3]))).collect()
    }
}

fn even_permutations_of_4() -> Vec<[usize; 4]> {
    let mut out = Vec::new();
    for a in 0..4 {
        for b in 0..4 {
            for c in 0..4 {
                for d in 0..4 {
                    let p = [a, b, c, d];
                    let distinct = (0..4).all(|i| (i + 1..4).all(|j| p[i] != p[j]));
                    if distinct && inversions(&p) % 2 == 0 {
                        out.push(p);
                    }
                }
            }
        }
    }
    out
}

fn inversions(p: &[usize; 4]) -> usize {
    (0..4).map(|i| (i + 1..4).filter(|&j| p[i] > p[j]).count()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rotation group is closed under composition: every product of two
    /// samples is (up to sign) a sample again, and all samples are distinct.
    fn assert_group(g: RotationGroup, n: usize) {
        let s = g.samples();
        assert_eq!(s.len(), n);
        let same = |a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>| a.angle_to(b) < 1e-9;
        for (i, a) in s.iter().enumerate() {
            for b in &s[i + 1..] {
                assert!(!same(a, b), "{g:?} has a repeated sample");
            }
        }
        for a in &s {
            for b in &s {
                let ab = a * b;
                assert!(s.iter().any(|c| same(c, &ab)), "{g:?} not closed");
            }
        }
    }

    #[test]
    fn rotation_groups_are_closed_groups_of_the_right_size() {
        assert_group(RotationGroup::Tetrahedral, 12);
        assert_group(RotationGroup::Octahedral, 24);
        assert_group(RotationGroup::Icosahedral, 60);
    }

    #[test]
    fn exp_and_log_are_inverse_and_match_rodrigues() {
        let w = Vec3::new(0.3, -0.2, 0.5);
        let q = exp_so3(&w);
        assert!((log_so3(&q) - w).norm() < 1e-12);
        // Rodrigues (eq. 2.36) applied to a vector
        let r = Vec3::new(1.0, 2.0, -0.5);
        let th = w.norm();
        let k = w / th;
        let rod = r * th.cos() + k.cross(&r) * th.sin() + k * k.dot(&r) * (1.0 - th.cos());
        assert!((q * r - rod).norm() < 1e-12);
        assert!((skew(&w) * r - w.cross(&r)).norm() < 1e-15);
    }
}
