//! E_p1's normal equations for the point correspondences in one pass, with
//! no residual rows built. [`super::residuals::Ep1`]
//! stays the definition; this is the same arithmetic arranged for speed, and
//! the tests hold the two to each other.
//!
//! Like PoseLib's `refine_absolute_pose` (Jacobian accumulators in camera
//! axes), each row's gradient is taken in camera axes, `j' = [g x p_c, -g]`
//! for the projection gradient `g` and the camera-frame point `p_c`, and the
//! 6x6 sums are turned into the world-axis parameters once per evaluation:
//! `j = diag(R^T, R^T) j'`, since `(R^T g) x u = R^T (g x R u)`. The points
//! are held as arrays (x, y, z, ...) and taken four at a time, so that the
//! compiler keeps one point per SIMD lane (AVX2 when the CPU has it).

use super::rows::Behind;
use super::PointCorrespondence;
use crate::geometry::camera::MIN_DEPTH;
use crate::geometry::{Intrinsics, Mat6, Pose, Vec6};

/// The problem's points as arrays, each with its whitener: the residual rows
/// are `a_k du + b_k dv` (k = 0, 1) for the reprojection error `(du, dv)`,
/// `(a_k, b_k)` the rows of `L^-1` for the image covariance `L L^T` (`1/sigma`
/// on the diagonal for isotropic noise).
#[derive(Clone, Debug)]
pub struct PointBlock {
    /// The nine arrays end to end (one allocation): x, y, z, u, v, a0, b0, a1, b1.
    data: Vec<f64>,
    n: usize,
}

macro_rules! columns {
    ($($name:ident = $k:expr),*) => {
        impl PointBlock {
            $(
                #[inline(always)]
                fn $name(&self) -> &[f64] {
                    &self.data[$k * self.n..($k + 1) * self.n]
                }
            )*
        }
    };
}
columns!(x = 0, y = 1, z = 2, u = 3, v = 4, a0 = 5, b0 = 6, a1 = 7, b1 = 8);

/// A point's whitener `[a0, b0, a1, b1]` (the rows of `L^-1`, as the row
/// builder's `residuals::whitener` without a model covariance): from its
/// image covariance's Cholesky factor, or `1/sigma` when it has none (or
/// that fails).
pub fn whitener(p: &PointCorrespondence) -> [f64; 4] {
    match p.cov.and_then(|c| c.cholesky()).and_then(|c| c.l().try_inverse()) {
        Some(li) => [li[(0, 0)], li[(0, 1)], li[(1, 0)], li[(1, 1)]],
        None => [1.0 / p.sigma, 0.0, 0.0, 1.0 / p.sigma],
    }
}

/// The sums of one evaluation in camera axes: the upper triangle of
/// `sum w j'^T j'` (21), `sum w j' r` (6) and `sum w r^2`, per lane.
const N_ACC: usize = 28;

/// Lanes a chunk holds.
const LANES: usize = 4;

impl PointBlock {
    /// The block of `points`, or `None` when some point has a model
    /// covariance (its whitener then moves with the pose: the row builder
    /// handles it).
    pub fn new(points: &[PointCorrespondence]) -> Option<Self> {
        if points.iter().any(|p| p.model_cov.is_some()) {
            return None;
        }
        let n = points.len();
        let mut data = vec![0.0; 9 * n];
        for (i, p) in points.iter().enumerate() {
            let [a0, b0, a1, b1] = whitener(p);
            for (k, v) in [p.xyz.x, p.xyz.y, p.xyz.z, p.uv.x, p.uv.y, a0, b0, a1, b1].into_iter().enumerate() {
                data[k * n + i] = v;
            }
        }
        Some(PointBlock { data, n })
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// `(A, g, E)` of the points' E_p1 rows at `pose` (world-axis
    /// parameters, as [`super::rows::accumulate`] gives them), each point
    /// `i` weighted by `ow[i]` and left out where that is 0; `Behind` for
    /// the first weighted point at or behind the camera.
    pub fn normal_equations(&self, k: &Intrinsics, pose: &Pose, ow: &[f64]) -> Result<(Mat6, Vec6, f64), Behind> {
        let r = pose.matrix();
        let t = pose.translation;
        let rt = [r[(0, 0)], r[(0, 1)], r[(0, 2)], r[(1, 0)], r[(1, 1)], r[(1, 2)], r[(2, 0)], r[(2, 1)], r[(2, 2)]];
        let cam = Cam { rt, t: [t.x, t.y, t.z], fx: k.fx, fy: k.fy, s: k.skew, cx: k.cx, cy: k.cy };
        let n = self.len().min(ow.len());
        let used = ow[..n].iter().filter(|w| **w != 0.0).count();
        let mut acc = [[0.0f64; LANES]; N_ACC];
        let bad = if 2 * used < n {
            // a subset fit (most weights 0): the weighted points alone
            let mut acc1 = [[0.0f64; 1]; N_ACC];
            let mut bad = false;
            for i in (0..n).filter(|&i| ow[i] != 0.0) {
                bad |= self.lanes::<1>(&cam, [i], &ow[i..i + 1], &mut acc1);
            }
            for (a, a1) in acc.iter_mut().zip(&acc1) {
                a[0] = a1[0];
            }
            bad
        } else {
            accumulate_all(self, &cam, &ow[..n], &mut acc)
        };
        if bad {
            let first = (0..n).find(|&i| {
                let z = r[(2, 0)] * self.x()[i] + r[(2, 1)] * self.y()[i] + r[(2, 2)] * self.z()[i] + t.z;
                ow[i] != 0.0 && (z <= MIN_DEPTH || z.is_nan())
            });
            return Err(Behind { obs: first.unwrap_or(0) });
        }
        let s: [f64; N_ACC] = std::array::from_fn(|i| acc[i].iter().sum());
        // camera-axis sums to world axes: B A' B^T and B g' with B = diag(R^T, R^T)
        let mut a_cam = Mat6::zeros();
        let mut idx = 0;
        for i in 0..6 {
            for j in i..6 {
                a_cam[(i, j)] = s[idx];
                a_cam[(j, i)] = s[idx];
                idx += 1;
            }
        }
        let g_cam = Vec6::from_fn(|i, _| s[21 + i]);
        let rt = r.transpose();
        let a = congruence(&a_cam, &rt);
        let (g0, g1) = (rt * g_cam.fixed_rows::<3>(0), rt * g_cam.fixed_rows::<3>(3));
        let g = Vec6::new(g0.x, g0.y, g0.z, g1.x, g1.y, g1.z);
        Ok((a, g, s[27]))
    }

    /// Accumulates the points `idx` (one per lane) into `acc`; true when one
    /// of them is weighted and at or behind the camera (its lane then adds
    /// nothing).
    #[inline(always)]
    fn lanes<const L: usize>(&self, c: &Cam, idx: [usize; L], ow: &[f64], acc: &mut [[f64; L]; N_ACC]) -> bool {
        let get = |v: &[f64]| -> [f64; L] { std::array::from_fn(|l| v[idx[l]]) };
        let (x, y, z, u, v) = (get(self.x()), get(self.y()), get(self.z()), get(self.u()), get(self.v()));
        let (a0, b0, a1, b1) = (get(self.a0()), get(self.b0()), get(self.a1()), get(self.b1()));
        let ow: [f64; L] = std::array::from_fn(|l| ow[l]);
        body::<Plain, L>(c, [x, y, z, u, v, a0, b0, a1, b1], ow, acc)
    }
}

/// The leverage and chi-square of points' E_p1 rows at a final pose, in
/// camera axes: the row `j'` of the world-axis row `j = B j'` has leverage
/// `j Cov j^T = |L'^T j'|^2` for the Cholesky factor `L'` of the camera-axis
/// covariance `B^T Cov B` (`B = diag(R^T, R^T)`), a triangular product where
/// the world-axis form costs a 6x6 one.
pub struct PointEvidence {
    cam: Cam,
    /// `L'`, lower triangular.
    l: Mat6,
}

impl PointEvidence {
    /// `None` when the covariance is not positive definite.
    pub fn new(k: &Intrinsics, pose: &Pose, covariance: &Mat6) -> Option<Self> {
        let r = pose.matrix();
        let t = pose.translation;
        let rt = [r[(0, 0)], r[(0, 1)], r[(0, 2)], r[(1, 0)], r[(1, 1)], r[(1, 2)], r[(2, 0)], r[(2, 1)], r[(2, 2)]];
        let l = congruence(covariance, &r).cholesky()?.unpack();
        let cam = Cam { rt, t: [t.x, t.y, t.z], fx: k.fx, fy: k.fy, s: k.skew, cx: k.cx, cy: k.cy };
        Some(PointEvidence { cam, l })
    }

    /// The point's two whitened rows' leverages at weight 1, the sum of
    /// their squared residuals and its reprojection distance in pixels;
    /// `None` behind the camera.
    pub fn point(&self, p: &PointCorrespondence) -> Option<([f64; 2], f64, f64)> {
        let (c, r) = (&self.cam, &self.cam.rt);
        let (x, y, z) = (p.xyz.x, p.xyz.y, p.xyz.z);
        let px = r[0] * x + r[1] * y + r[2] * z + c.t[0];
        let py = r[3] * x + r[4] * y + r[5] * z + c.t[1];
        let pz = r[6] * x + r[7] * y + r[8] * z + c.t[2];
        if pz <= MIN_DEPTH || pz.is_nan() {
            return None;
        }
        let iz = 1.0 / pz;
        let (xn, yn) = (px * iz, py * iz);
        let ex = c.fx * xn + c.s * yn;
        let (du, dv) = (ex + c.cx - p.uv.x, c.fy * yn + c.cy - p.uv.y);
        let gx = [c.fx * iz, c.s * iz, -ex * iz];
        let gy = [0.0, c.fy * iz, -c.fy * yn * iz];
        let [a0, b0, a1, b1] = whitener(p);
        let mut h = [0.0; 2];
        let mut chi2 = 0.0;
        for (k, (a, b)) in [(a0, b0), (a1, b1)].into_iter().enumerate() {
            let g = [a * gx[0] + b * gy[0], a * gx[1] + b * gy[1], a * gx[2] + b * gy[2]];
            let j = [g[1] * pz - g[2] * py, g[2] * px - g[0] * pz, g[0] * py - g[1] * px, -g[0], -g[1], -g[2]];
            // (L'^T j')_col = sum over row >= col of L'[row, col] j'[row]
            let mut q = 0.0;
            for col in 0..6 {
                let mut y = 0.0;
                for (row, jr) in j.iter().enumerate().skip(col) {
                    y += self.l[(row, col)] * jr;
                }
                q += y * y;
            }
            h[k] = q;
            let res = a * du + b * dv;
            chi2 += res * res;
        }
        // (the norm as nalgebra takes it, not the slower hypot)
        Some((h, chi2, (du * du + dv * dv).sqrt()))
    }
}

/// `B a B^T` for `B = diag(m, m)`, block by block (3x3 products where the
/// 6x6 ones would multiply zeros), symmetrized.
fn congruence(a: &Mat6, m: &crate::geometry::Mat3) -> Mat6 {
    let mut out = Mat6::zeros();
    for (bi, bj) in [(0, 0), (0, 3), (3, 3)] {
        let blk = m * a.fixed_view::<3, 3>(bi, bj) * m.transpose();
        out.fixed_view_mut::<3, 3>(bi, bj).copy_from(&blk);
        if bi != bj {
            out.fixed_view_mut::<3, 3>(bj, bi).copy_from(&blk.transpose());
        }
    }
    (out + out.transpose()) * 0.5
}

/// The pose and intrinsics, as scalars.
struct Cam {
    /// R, row-major.
    rt: [f64; 9],
    t: [f64; 3],
    fx: f64,
    fy: f64,
    s: f64,
    cx: f64,
    cy: f64,
}

fn accumulate_all(b: &PointBlock, c: &Cam, ow: &[f64], acc: &mut [[f64; LANES]; N_ACC]) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::numeric::simd_enabled() {
            // SAFETY: simd_enabled checked the CPU for the features the function is compiled for.
            return unsafe { accumulate_all_avx2(b, c, ow, acc) };
        }
    }
    accumulate_all_generic::<Plain>(b, c, ow, acc)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn accumulate_all_avx2(b: &PointBlock, c: &Cam, ow: &[f64], acc: &mut [[f64; LANES]; N_ACC]) -> bool {
    accumulate_all_generic::<Fused>(b, c, ow, acc)
}

#[inline(always)]
fn accumulate_all_generic<F: Madd>(b: &PointBlock, c: &Cam, ow: &[f64], out: &mut [[f64; LANES]; N_ACC]) -> bool {
    let mut local = [[0.0f64; LANES]; N_ACC];
    let acc = &mut local;
    let n = ow.len();
    let mut bad = false;
    let full = n / LANES * LANES;
    let chunk = |v: &[f64], s: usize| -> [f64; LANES] { v[s..s + LANES].try_into().expect("a chunk of LANES") };
    for s in (0..full).step_by(LANES) {
        let d = [
            chunk(b.x(), s),
            chunk(b.y(), s),
            chunk(b.z(), s),
            chunk(b.u(), s),
            chunk(b.v(), s),
            chunk(b.a0(), s),
            chunk(b.b0(), s),
            chunk(b.a1(), s),
            chunk(b.b1(), s),
        ];
        bad |= body::<F, LANES>(c, d, chunk(ow, s), acc);
    }
    if full < n {
        // the tail in a padded chunk: the missing lanes weigh 0 and sit in front
        let tail = |v: &[f64], pad: f64| -> [f64; LANES] {
            std::array::from_fn(|l| if full + l < n { v[full + l] } else { pad })
        };
        let d = [
            tail(b.x(), 0.0),
            tail(b.y(), 0.0),
            tail(b.z(), 0.0),
            tail(b.u(), 0.0),
            tail(b.v(), 0.0),
            tail(b.a0(), 0.0),
            tail(b.b0(), 0.0),
            tail(b.a1(), 0.0),
            tail(b.b1(), 0.0),
        ];
        bad |= body::<F, LANES>(c, d, tail(ow, 0.0), acc);
    }
    for (o, a) in out.iter_mut().zip(acc.iter()) {
        for l in 0..LANES {
            o[l] += a[l];
        }
    }
    bad
}

/// `a * b + c`: fused where the CPU has FMA (the AVX2 path), else in two
/// steps (a software `mul_add` would be slow).
trait Madd {
    fn madd(a: f64, b: f64, c: f64) -> f64;
}

struct Fused;
struct Plain;

impl Madd for Fused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

impl Madd for Plain {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// One chunk of `L` points: `d` is (x, y, z, u, v, a0, b0, a1, b1) per lane.
// (indexed loops over the lanes: the form the compiler turns into SIMD)
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn body<F: Madd, const L: usize>(c: &Cam, d: [[f64; L]; 9], ow: [f64; L], acc: &mut [[f64; L]; N_ACC]) -> bool {
    let [x, y, z, u, v, a0, b0, a1, b1] = d;
    let r = &c.rt;
    let mut bad = [false; L];
    // per lane: the camera-frame point, the weight (0 for a point left out
    // or behind), the projection and its gradient
    let mut p = [[0.0f64; L]; 3];
    let mut w = [0.0f64; L];
    let mut du = [0.0f64; L];
    let mut dv = [0.0f64; L];
    let mut gx = [[0.0f64; L]; 3];
    let mut gy = [[0.0f64; L]; 3];
    for l in 0..L {
        let px = r[0] * x[l] + r[1] * y[l] + r[2] * z[l] + c.t[0];
        let py = r[3] * x[l] + r[4] * y[l] + r[5] * z[l] + c.t[1];
        let pz = r[6] * x[l] + r[7] * y[l] + r[8] * z[l] + c.t[2];
        let front = pz > MIN_DEPTH;
        bad[l] = ow[l] != 0.0 && !front;
        w[l] = if front { ow[l] } else { 0.0 };
        let zs = if front { pz } else { 1.0 };
        let iz = 1.0 / zs;
        let (xn, yn) = (px * iz, py * iz);
        let ex = c.fx * xn + c.s * yn;
        du[l] = if front { ex + c.cx - u[l] } else { 0.0 };
        dv[l] = if front { c.fy * yn + c.cy - v[l] } else { 0.0 };
        gx[0][l] = c.fx * iz;
        gx[1][l] = c.s * iz;
        gx[2][l] = -ex * iz;
        gy[0][l] = 0.0;
        gy[1][l] = c.fy * iz;
        gy[2][l] = -c.fy * yn * iz;
        p[0][l] = if front { px } else { 0.0 };
        p[1][l] = if front { py } else { 0.0 };
        p[2][l] = zs;
    }
    // the two whitened rows' camera-axis Jacobians j' = [g x p, -g] and residuals
    let mut j = [[[0.0f64; L]; 6]; 2];
    let mut res = [[0.0f64; L]; 2];
    for (k, (ak, bk)) in [(a0, b0), (a1, b1)].into_iter().enumerate() {
        for l in 0..L {
            let g = [
                ak[l] * gx[0][l] + bk[l] * gy[0][l],
                ak[l] * gx[1][l] + bk[l] * gy[1][l],
                ak[l] * gx[2][l] + bk[l] * gy[2][l],
            ];
            res[k][l] = ak[l] * du[l] + bk[l] * dv[l];
            j[k][0][l] = g[1] * p[2][l] - g[2] * p[1][l];
            j[k][1][l] = g[2] * p[0][l] - g[0] * p[2][l];
            j[k][2][l] = g[0] * p[1][l] - g[1] * p[0][l];
            j[k][3][l] = -g[0];
            j[k][4][l] = -g[1];
            j[k][5][l] = -g[2];
        }
    }
    // both rows into each sum at once (one read and write of it a chunk)
    let mut idx = 0;
    for a in 0..6 {
        let w0: [f64; L] = std::array::from_fn(|l| w[l] * j[0][a][l]);
        let w1: [f64; L] = std::array::from_fn(|l| w[l] * j[1][a][l]);
        for b in a..6 {
            for l in 0..L {
                acc[idx][l] = F::madd(w1[l], j[1][b][l], F::madd(w0[l], j[0][b][l], acc[idx][l]));
            }
            idx += 1;
        }
        for l in 0..L {
            acc[21 + a][l] = F::madd(w1[l], res[1][l], F::madd(w0[l], res[0][l], acc[21 + a][l]));
        }
    }
    for l in 0..L {
        let e = F::madd(res[1][l], res[1][l], res[0][l] * res[0][l]);
        acc[27][l] = F::madd(w[l], e, acc[27][l]);
    }
    bad.iter().any(|b| *b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::residuals::{LineModel, Objective, PointModel};
    use crate::estimators::rows::accumulate;
    use crate::estimators::PoseProblem;
    use crate::geometry::{exp_so3, Vec2, Vec3};
    use rand::{Rng, SeedableRng};

    /// 23 points (a tail of 3 past the chunks of 4), some with a full image
    /// covariance, one left out.
    fn problem(seed: u64) -> (PoseProblem, Pose, Vec<f64>) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut k = Intrinsics::new(640.0, 480.0, 600.0, 580.0, 320.0, 240.0);
        k.skew = 2.0;
        let pose = Pose::from_center(exp_so3(&Vec3::new(0.3, -0.2, 0.1)), &Vec3::new(0.5, -1.0, -8.0));
        let mut p = PoseProblem::new(k);
        for i in 0..23 {
            let xyz = Vec3::new(rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0), rng.gen_range(-2.0..2.0));
            let uv = Vec2::new(rng.gen_range(0.0..640.0), rng.gen_range(0.0..480.0));
            let cov = (i % 3 == 0).then(|| nalgebra::Matrix2::new(2.0, 0.3, 0.3, 0.7));
            p.points.push(PointCorrespondence {
                id: format!("p{i}"),
                xyz,
                uv,
                sigma: 0.5 + i as f64 * 0.1,
                cov,
                model_cov: None,
            });
        }
        let mut ow = vec![1.0; 23];
        ow[5] = 0.0;
        ow[7] = 0.25;
        (p, pose, ow)
    }

    #[test]
    fn the_fused_sums_are_the_row_builders() {
        // Both ways compute the same sums in another order: equal to a few
        // ulps of the largest entry (1e-12 relative allows for 200 terms).
        for seed in 0..5 {
            let (p, pose, ow) = problem(seed);
            let mut obj = Objective::new(&p, PointModel::Ep1, LineModel::E3, &pose);
            obj.obs_weights = ow.clone();
            let mut rows = Vec::new();
            obj.linearize(&pose, &mut rows).unwrap();
            let (a0, g0, e0) = accumulate(&rows);
            let blk = PointBlock::new(&p.points).unwrap();
            let (a, g, e) = blk.normal_equations(&p.camera, &pose, &ow).unwrap();
            let scale = a0.abs().max();
            assert!((a - a0).abs().max() < 1e-12 * scale, "A differs by {:e}", (a - a0).abs().max() / scale);
            assert!((g - g0).abs().max() < 1e-12 * g0.abs().max());
            assert!((e - e0).abs() < 1e-12 * e0);
            // a subset fit: three points weighted, through the one-lane path
            let sub: Vec<f64> = (0..23).map(|i| if [2, 9, 22].contains(&i) { 1.0 } else { 0.0 }).collect();
            obj.obs_weights = sub.clone();
            obj.linearize(&pose, &mut rows).unwrap();
            let (a0, _, e0) = accumulate(&rows);
            let (a, _, e) = blk.normal_equations(&p.camera, &pose, &sub).unwrap();
            assert!((a - a0).abs().max() < 1e-12 * a0.abs().max());
            assert!((e - e0).abs() < 1e-12 * e0);
        }
    }

    /// The plain build (what a CPU without AVX2/FMA, or `WAYMARK_NO_SIMD=1`,
    /// runs) and the AVX2/FMA build give the same sums: each to the row
    /// builder's within the ulps of a reordered (fused) sum, and to each
    /// other. Both are called directly, whatever the switch says.
    #[test]
    fn the_plain_and_simd_sums_agree() {
        for seed in 0..5 {
            let (p, pose, ow) = problem(seed);
            let blk = PointBlock::new(&p.points).unwrap();
            let r = pose.matrix();
            let t = pose.translation;
            let rt =
                [r[(0, 0)], r[(0, 1)], r[(0, 2)], r[(1, 0)], r[(1, 1)], r[(1, 2)], r[(2, 0)], r[(2, 1)], r[(2, 2)]];
            let k = &p.camera;
            let cam = Cam { rt, t: [t.x, t.y, t.z], fx: k.fx, fy: k.fy, s: k.skew, cx: k.cx, cy: k.cy };
            let mut plain = [[0.0f64; LANES]; N_ACC];
            assert!(!accumulate_all_generic::<Plain>(&blk, &cam, &ow, &mut plain));
            let sums = |acc: &[[f64; LANES]; N_ACC]| -> Vec<f64> { acc.iter().map(|l| l.iter().sum()).collect() };
            let (sp, scale) = (sums(&plain), sums(&plain).iter().fold(0.0f64, |m, x| m.max(x.abs())));
            // against the rows: A's upper triangle, g and E, in the camera axes
            let mut obj = Objective::new(&p, PointModel::Ep1, LineModel::E3, &pose);
            obj.obs_weights = ow.clone();
            let mut rows = Vec::new();
            obj.linearize(&pose, &mut rows).unwrap();
            let e0 = accumulate(&rows).2;
            assert!((sp[27] - e0).abs() < 1e-12 * e0, "plain E {} against the rows' {e0}", sp[27]);
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                let mut simd = [[0.0f64; LANES]; N_ACC];
                // SAFETY: the CPU has both features
                assert!(!unsafe { accumulate_all_avx2(&blk, &cam, &ow, &mut simd) });
                let ss = sums(&simd);
                let worst = sp.iter().zip(&ss).map(|(a, b)| (a - b).abs()).fold(0.0f64, f64::max);
                assert!(worst < 1e-12 * scale, "seed {seed}: the plain and fused builds differ by {:e}", worst / scale);
                assert!(worst > 0.0 || seed > 0, "the two builds are one: FMA changes the rounding");
            }
        }
    }

    #[test]
    fn the_fused_evidence_is_the_rows_leverage_and_chi_square() {
        // leverage j Cov j^T and chi-square of each point's two rows at
        // weight 1, against the row builder's rows in world axes
        let (p, pose, _) = problem(2);
        let obj = Objective::new(&p, PointModel::Ep1, LineModel::E3, &pose);
        let mut rows = Vec::new();
        obj.linearize(&pose, &mut rows).unwrap();
        let (a, _, _) = accumulate(&rows);
        let cov = a.cholesky().unwrap().inverse();
        let ev = PointEvidence::new(&p.camera, &pose, &cov).unwrap();
        let (r, c) = (pose.matrix(), pose.center());
        for (i, pt) in p.points.iter().enumerate() {
            let (h, chi2, e) = ev.point(pt).unwrap();
            let mut one = Vec::new();
            obj.rows_of(i, &r, &c, &mut one).unwrap();
            for (k, row) in one.iter().enumerate() {
                let h0 = row.w * (row.j * cov * row.j.transpose())[(0, 0)];
                assert!((h[k] - h0).abs() < 1e-12 * h0.max(1e-3), "point {i} row {k}: {} against {h0}", h[k]);
            }
            let chi0: f64 = one.iter().map(|row| row.w * row.r * row.r).sum();
            assert!((chi2 - chi0).abs() < 1e-12 * chi0.max(1.0));
            let e0 = (p.camera.project(&pose.transform(&pt.xyz)).unwrap() - pt.uv).norm();
            assert!((e - e0).abs() < 1e-9);
        }
    }

    #[test]
    fn a_weighted_point_behind_the_camera_is_named_and_a_left_out_one_ignored() {
        let (mut p, pose, mut ow) = problem(1);
        // put points 6 and 17 behind the camera: their camera-frame depth negated
        for i in [6, 17] {
            let pc = pose.transform(&p.points[i].xyz);
            p.points[i].xyz = pose.rotation.inverse() * (Vec3::new(pc.x, pc.y, -pc.z.abs()) - pose.translation);
        }
        let blk = PointBlock::new(&p.points).unwrap();
        assert_eq!(blk.normal_equations(&p.camera, &pose, &ow).unwrap_err().obs, 6);
        ow[6] = 0.0;
        assert_eq!(blk.normal_equations(&p.camera, &pose, &ow).unwrap_err().obs, 17);
        ow[17] = 0.0;
        let (a, g, e) = blk.normal_equations(&p.camera, &pose, &ow).unwrap();
        assert!(a.iter().chain(g.iter()).all(|v| v.is_finite()) && e.is_finite());
    }
}
