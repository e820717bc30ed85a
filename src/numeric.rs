//! Special functions the tests of significance need (LSD's NFA, the
//! verdicts' chi-square quantiles), and the closed-form eigenvalues of a
//! symmetric 3x3 matrix the verdict's degeneracy test takes.

use std::f64::consts::PI;

/// ln Gamma(x), Lanczos.
pub fn ln_gamma(x: f64) -> f64 {
    // Lanczos approximation (g = 7, n = 9), accurate to ~1e-15 for x > 0.5
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        return (PI / (PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularized incomplete beta function I_x(a, b): the continued
/// fraction (modified Lentz) on the side where it converges fast.
pub fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front = (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - incomplete_beta(b, a, 1.0 - x);
    }
    let tiny = 1e-300;
    let (mut c, mut d) = (1.0, 1.0 - (a + b) * x / (a + 1.0));
    d = 1.0 / if d.abs() < tiny { tiny } else { d };
    let mut h = d;
    for m in 1..500 {
        let m = m as f64;
        for num in [
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + num * d;
            d = 1.0 / if d.abs() < tiny { tiny } else { d };
            c = 1.0 + num / c;
            if c.abs() < tiny {
                c = tiny;
            }
            h *= d * c;
        }
        if (d * c - 1.0).abs() < 1e-15 {
            break;
        }
    }
    front * h / a
}

/// The `p` quantile of Snedecor's F distribution with (`d1`, `d2`)
/// degrees of freedom: `x` with P(F <= x) = I_{d1 x/(d1 x + d2)}(d1/2, d2/2)
/// = p, by bisection to a relative 1e-10. F(1, n) is Student's t with n, squared.
pub fn f_quantile(d1: usize, d2: usize, p: f64) -> f64 {
    let (d1, d2) = (d1.max(1) as f64, d2.max(1) as f64);
    quantile_by_bisection(|x| incomplete_beta(d1 / 2.0, d2 / 2.0, d1 * x / (d1 * x + d2)), p, 1.0)
}

/// The `p` quantile of a distribution on x >= 0 from its increasing `cdf`:
/// the bracket [0, `hi`] doubled until it holds it, then bisected to a
/// relative 1e-10.
pub fn quantile_by_bisection(cdf: impl Fn(f64) -> f64, p: f64, mut hi: f64) -> f64 {
    while cdf(hi) < p && hi < 1e300 {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..300 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-10 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// The eigenvalues of a symmetric 3x3 matrix, ascending, in closed form
/// (Smith 1961, the trigonometric solution of the characteristic cubic; as
/// Eigen's `SelfAdjointEigenSolver::computeDirect`), about ten times
/// cheaper than an iterative solve. The smallest is accurate to a few ulps
/// of the largest; the other two to about 1e-8 of it when they nearly
/// coincide (the cubic's double root: its error is the square root of the
/// rounding). The verdict asks for the ratio of the smallest two against
/// 1e-4, which neither error touches.
pub fn symmetric3_eigenvalues(m: &nalgebra::Matrix3<f64>) -> [f64; 3] {
    // scaled to unit magnitude, so that the squares below neither over- nor underflow
    let scale = m.amax();
    if !(scale > 0.0 && scale.is_finite()) {
        let d = m.diagonal();
        let mut e = [d[0], d[1], d[2]];
        e.sort_by(f64::total_cmp);
        return e;
    }
    let a = m / scale;
    let p1 = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let q = a.trace() / 3.0;
    let p2 = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let mut e = if p == 0.0 {
        [a[(0, 0)], a[(1, 1)], a[(2, 2)]]
    } else {
        let b = (a - nalgebra::Matrix3::identity() * q) / p;
        let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
        let phi = r.acos() / 3.0;
        let hi = q + 2.0 * p * phi.cos();
        let lo = q + 2.0 * p * (phi + 2.0 * PI / 3.0).cos();
        [lo, 3.0 * q - hi - lo, hi]
    };
    e.sort_by(f64::total_cmp);
    e.map(|v| v * scale)
}

/// Whether the AVX2/FMA builds of the kernels (the image filters, corner
/// response and LK; the fused least-squares sums) are used: the CPU has both features and the environment
/// variable `WAYMARK_NO_SIMD` is not set. `WAYMARK_NO_SIMD=1` forces the
/// scalar paths, so that tests (and a user with a suspicion) can compare
/// the two on the same input. Read once per process.
pub fn simd_enabled() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *ON.get_or_init(|| {
            std::env::var_os("WAYMARK_NO_SIMD").is_none()
                && std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {

    /// F(1, n) is Student's t with n squared: its tables' two-sided points
    /// (t(10) 97.5 % 2.228, t(5) 99.5 % 4.032, t(30) 99.95 % 3.646); F(6,
    /// 10) at 99.9 % is 9.926 and F(3, 20) at 95 % 3.098 (the F tables);
    /// I_x(1, 1) = x.
    #[test]
    fn f_quantiles_are_the_tables() {
        for (n, p, t) in [(10, 0.95, 2.228_139), (5, 0.99, 4.032_143), (30, 0.999, 3.645_959), (1, 0.5, 1.0)] {
            let q = f_quantile(1, n, p).sqrt();
            assert!((q - t).abs() < 1e-5, "t({n}) at two-sided {p}: {q} against {t}");
        }
        for (d1, d2, p, f) in [(6, 10, 0.999, 9.926), (3, 20, 0.95, 3.098)] {
            let q = f_quantile(d1, d2, p);
            assert!((q - f).abs() < 2e-3, "F({d1}, {d2}) at {p}: {q} against {f}");
        }
        assert!((incomplete_beta(1.0, 1.0, 0.3) - 0.3).abs() < 1e-12);
        assert!((incomplete_beta(2.0, 3.0, 0.4) - 0.5248).abs() < 1e-12);
    }

    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn closed_form_eigenvalues_are_the_iterative_ones() {
        // random scatters of unit rays, nearly planar ones (the case the
        // verdict looks for: smallest eigenvalue 1e-6 to 1e-12 of the
        // largest) and diagonal ones, against nalgebra's QR iteration: the
        // smallest to 1e-13 of the largest, the others to 1e-7 (their
        // error near a double root is the square root of the rounding)
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut worst = [0.0f64; 3];
        for trial in 0..3000 {
            let flat = [1.0, 1e-3, 1e-6, 1e-9][trial % 4];
            let mut m = nalgebra::Matrix3::zeros();
            let n = rng.gen_range(3..40);
            let axes = nalgebra::Rotation3::from_scaled_axis(nalgebra::Vector3::new(
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
            ));
            for _ in 0..n {
                let v: nalgebra::Vector3<f64> = nalgebra::Vector3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    flat * rng.gen_range(-1.0..1.0),
                );
                let b = axes * v;
                let b = b / b.norm();
                m += b * b.transpose();
            }
            if trial % 50 == 0 {
                m = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(2.0, 2.0, rng.gen_range(0.0..2.0)));
            }
            let e = symmetric3_eigenvalues(&m);
            let mut r: Vec<f64> = m.symmetric_eigenvalues().iter().copied().collect();
            r.sort_by(f64::total_cmp);
            for k in 0..3 {
                worst[k] = worst[k].max((e[k] - r[k]).abs() / r[2]);
            }
        }
        assert!(worst[0] < 1e-13, "smallest off by {:e}", worst[0]);
        assert!(worst[1] < 1e-7 && worst[2] < 1e-7, "others off by {:e} and {:e}", worst[1], worst[2]);
        assert_eq!(symmetric3_eigenvalues(&nalgebra::Matrix3::zeros()), [0.0; 3]);
    }
}
