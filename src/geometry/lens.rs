//! Lens distortion: the camera models of OpenCV and COLMAP (the table
//! "Camera models" of the sequence format), on normalized image
//! coordinates `x = K^-1 u` of the pinhole: [`Lens::distort`], its 2x2
//! Jacobian, and [`Lens::undistort`] by Newton's method to 1e-10 px with a
//! convergence check. Coefficient names and meaning are OpenCV's.

use super::{Intrinsics, Pose, Segment, Vec2, Vec3};
use crate::error::Invalid;
use nalgebra::Matrix2;
use serde::{Deserialize, Serialize};

/// The lens model, by its COLMAP name in lower case.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LensModel {
    #[default]
    Pinhole,
    /// `k1` (COLMAP SIMPLE_RADIAL).
    SimpleRadial,
    /// `k1, k2` (COLMAP RADIAL).
    Radial,
    /// `k1, k2, p1, p2`: OpenCV's 4 coefficients (COLMAP OPENCV).
    Opencv,
    /// `k1, k2, p1, p2, k3, k4, k5, k6`: OpenCV's rational model (COLMAP FULL_OPENCV).
    FullOpencv,
    /// `k1, k2, k3, k4`: OpenCV `fisheye` (COLMAP OPENCV_FISHEYE).
    OpencvFisheye,
}

impl LensModel {
    pub const ALL: [LensModel; 6] = [
        LensModel::Pinhole,
        LensModel::SimpleRadial,
        LensModel::Radial,
        LensModel::Opencv,
        LensModel::FullOpencv,
        LensModel::OpencvFisheye,
    ];

    pub fn name(self) -> &'static str {
        match self {
            LensModel::Pinhole => "pinhole",
            LensModel::SimpleRadial => "simple_radial",
            LensModel::Radial => "radial",
            LensModel::Opencv => "opencv",
            LensModel::FullOpencv => "full_opencv",
            LensModel::OpencvFisheye => "opencv_fisheye",
        }
    }

    /// The model's coefficients, in order.
    pub fn coefficients(self) -> &'static [&'static str] {
        match self {
            LensModel::Pinhole => &[],
            LensModel::SimpleRadial => &["k1"],
            LensModel::Radial => &["k1", "k2"],
            LensModel::Opencv => &["k1", "k2", "p1", "p2"],
            LensModel::FullOpencv => &["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
            LensModel::OpencvFisheye => &["k1", "k2", "k3", "k4"],
        }
    }
}

impl std::str::FromStr for LensModel {
    type Err = Invalid;
    fn from_str(s: &str) -> Result<Self, Invalid> {
        LensModel::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            let names: Vec<&str> = LensModel::ALL.iter().map(|m| m.name()).collect();
            Invalid(format!("unknown lens model '{s}' (expected one of: {})", names.join(", ")))
        })
    }
}

/// A lens: its model and coefficients (by name; absent = 0).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Lens {
    pub model: LensModel,
    /// `k1, k2, p1, p2, k3, k4, k5, k6`: OpenCV's order (fisheye: `k1..k4` in the first four).
    c: [f64; 8],
}

impl Lens {
    /// A lens from named coefficients; a name the model does not have, or a
    /// value that is not finite, is an error naming it.
    pub fn new(model: LensModel, named: &[(&str, f64)]) -> Result<Lens, Invalid> {
        let mut c = [0.0; 8];
        for (name, v) in named {
            let Some(i) = model.coefficients().iter().position(|n| n == name) else {
                return Err(Invalid(format!(
                    "lens model {} has no coefficient {name} (it has: {})",
                    model.name(),
                    model.coefficients().join(", ")
                )));
            };
            if !v.is_finite() {
                return Err(Invalid(format!("coefficient {name} = {v} is not finite")));
            }
            c[i] = *v;
        }
        Ok(Lens { model, c })
    }

    /// Every coefficient multiplied by `s` (0: the lens ignored, a pinhole).
    pub fn scaled(&self, s: f64) -> Lens {
        Lens { model: self.model, c: self.c.map(|v| v * s) }
    }

    /// The coefficient values, in the model's order.
    pub fn values(&self) -> &[f64] {
        &self.c[..self.model.coefficients().len()]
    }

    pub fn is_pinhole(&self) -> bool {
        self.model == LensModel::Pinhole || self.c.iter().all(|v| *v == 0.0)
    }

    /// The distorted normalized point and the 2x2 Jacobian of the distortion.
    pub fn distort_with_jacobian(&self, p: &Vec2) -> (Vec2, Matrix2<f64>) {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        match self.model {
            LensModel::Pinhole => (*p, Matrix2::identity()),
            LensModel::OpencvFisheye => {
                let [k1, k2, k3, k4, ..] = self.c;
                let r = r2.sqrt();
                if r < 1e-12 {
                    return (*p, Matrix2::identity());
                }
                let t = r.atan();
                let t2 = t * t;
                let td = t * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
                let dtd = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
                let s = td / r;
                // ds/dr = (dtd/dr r - td) / r^2, dt/dr = 1 / (1 + r^2)
                let ds = (dtd / (1.0 + r2) * r - td) / r2;
                let j = Matrix2::new(s + ds * x * x / r, ds * x * y / r, ds * x * y / r, s + ds * y * y / r);
                (Vec2::new(s * x, s * y), j)
            }
            _ => {
                let [k1, k2, p1, p2, k3, k4, k5, k6] = self.c;
                let num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                let den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
                let rad = num / den;
                let dnum = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3);
                let dden = k4 + r2 * (2.0 * k5 + r2 * 3.0 * k6);
                // d rad / d(r^2), and d(r^2)/dx = 2x
                let drad = (dnum * den - num * dden) / (den * den);
                let xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                let yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
                let j = Matrix2::new(
                    rad + x * drad * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x,
                    x * drad * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y,
                    y * drad * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y,
                    rad + y * drad * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x,
                );
                (Vec2::new(xd, yd), j)
            }
        }
    }

    pub fn distort(&self, p: &Vec2) -> Vec2 {
        self.distort_with_jacobian(p).0
    }

    /// The undistorted normalized point of a distorted one, by Newton's
    /// method from the point itself, to `tol` (normalized units); `None`
    /// when it does not converge in 50 steps or the Jacobian is singular.
    pub fn undistort(&self, pd: &Vec2, tol: f64) -> Option<Vec2> {
        if self.is_pinhole() {
            return Some(*pd);
        }
        let mut p = *pd;
        for _ in 0..50 {
            let (d, j) = self.distort_with_jacobian(&p);
            let e = d - pd;
            if e.norm() <= tol {
                return Some(p);
            }
            let step = j.try_inverse()? * e;
            p -= step;
            if !(p.x.is_finite() && p.y.is_finite()) {
                return None;
            }
        }
        let e = self.distort(&p) - pd;
        (e.norm() <= tol).then_some(p)
    }
}

impl Intrinsics {
    /// The 2x2 linear part of K (pixels per normalized unit).
    fn k2(&self) -> Matrix2<f64> {
        Matrix2::new(self.fx, self.skew, 0.0, self.fy)
    }

    /// The normalized point of a pixel (K^-1), and back.
    pub fn normalize(&self, uv: &Vec2) -> Vec2 {
        let y = (uv.y - self.cy) / self.fy;
        Vec2::new((uv.x - self.cx - self.skew * y) / self.fx, y)
    }
    pub fn denormalize(&self, p: &Vec2) -> Vec2 {
        Vec2::new(self.fx * p.x + self.skew * p.y + self.cx, self.fy * p.y + self.cy)
    }

    /// The pixel a lens puts an undistorted pixel at.
    pub fn distort_pixel(&self, lens: &Lens, uv: &Vec2) -> Vec2 {
        self.denormalize(&lens.distort(&self.normalize(uv)))
    }

    /// The undistorted pixel of a measured one (to 1e-10 px), and the 2x2
    /// Jacobian of the undistortion there, which carries a measurement's
    /// covariance into the pinhole image; `None` where it does not converge.
    pub fn undistort_pixel(&self, lens: &Lens, uv: &Vec2) -> Option<(Vec2, Matrix2<f64>)> {
        let tol = 1e-10 / self.fx.abs().max(self.fy.abs()).max(1.0);
        let p = lens.undistort(&self.normalize(uv), tol)?;
        let (_, jd) = lens.distort_with_jacobian(&p);
        let k = self.k2();
        let ju = k * jd.try_inverse()? * k.try_inverse()?;
        Some((self.denormalize(&p), ju))
    }

    /// A measured point carried into the pinhole image: its undistorted
    /// pixel and, for a real lens, its covariance `s^2 J J^T` through the
    /// undistortion's Jacobian (`None` for a pinhole: `s^2 I`, unchanged).
    pub fn undistort_point(&self, lens: &Lens, uv: &Vec2, sigma: f64) -> Option<(Vec2, Option<Matrix2<f64>>)> {
        if lens.is_pinhole() {
            return Some((*uv, None));
        }
        let (u, j) = self.undistort_pixel(lens, uv)?;
        Some((u, Some(j * j.transpose() * (sigma * sigma))))
    }

    /// A measured segment carried into the pinhole image: its end points
    /// undistorted (a straight 3D line's image is a curve through them, so
    /// the undistorted segment lies on the line's pinhole image), and, for
    /// a real lens, each end point's noise across the undistorted segment,
    /// `s |J^T n|` (`None` for a pinhole: `s` at both ends).
    pub fn undistort_segment(&self, lens: &Lens, seg: &Segment, sigma: f64) -> Option<(Segment, Option<[f64; 2]>)> {
        if lens.is_pinhole() {
            return Some((*seg, None));
        }
        let (a, ja) = self.undistort_pixel(lens, &seg.a)?;
        let (b, jb) = self.undistort_pixel(lens, &seg.b)?;
        let d = b - a;
        let len = d.norm();
        if len.is_nan() || len <= 0.0 {
            return None;
        }
        let n = Vec2::new(-d.y, d.x) / len;
        Some((Segment::new(a, b), Some([sigma * (ja.transpose() * n).norm(), sigma * (jb.transpose() * n).norm()])))
    }

    /// The largest distance, over a 21 x 21 grid of the image, between
    /// where `lens` and `other` put the same scene point (pixels).
    pub fn lens_difference_px(&self, lens: &Lens, other: &Lens) -> f64 {
        let mut worst = 0.0f64;
        for i in 0..=20 {
            for j in 0..=20 {
                let uv = Vec2::new(self.width * i as f64 / 20.0 - 0.5, self.height * j as f64 / 20.0 - 0.5);
                if let Some((u, _)) = self.undistort_pixel(lens, &uv) {
                    worst = worst.max((self.distort_pixel(other, &u) - uv).norm());
                }
            }
        }
        worst
    }

    /// The lens is invertible over the image: on a 21 x 21 grid of the
    /// image (borders included) every pixel undistorts, the distortion's
    /// Jacobian keeps a positive determinant there, and distorting back
    /// lands within 1e-6 px.
    pub fn check_lens(&self, lens: &Lens) -> Result<(), Invalid> {
        if lens.is_pinhole() {
            return Ok(());
        }
        for i in 0..=20 {
            for j in 0..=20 {
                let uv = Vec2::new(self.width * i as f64 / 20.0 - 0.5, self.height * j as f64 / 20.0 - 0.5);
                let bad = || {
                    Invalid(format!(
                        "the {} distortion is not invertible at pixel ({:.1}, {:.1})",
                        lens.model.name(),
                        uv.x,
                        uv.y
                    ))
                };
                let (u, _) = self.undistort_pixel(lens, &uv).ok_or_else(bad)?;
                let (_, jd) = lens.distort_with_jacobian(&self.normalize(&u));
                if jd.determinant() <= 0.0 || (self.distort_pixel(lens, &u) - uv).norm() > 1e-6 {
                    return Err(bad());
                }
            }
        }
        Ok(())
    }
}

impl Intrinsics {
    /// The part of a 3D segment in front of the camera, projected and clipped
    /// to the image (Liang-Barsky), or `None` when too little of it is seen.
    pub fn visible_segment(&self, pose: &Pose, a: &Vec3, b: &Vec3, min_len: f64) -> Option<Segment> {
        let k = self;
        let (mut pa, mut pb) = (pose.transform(a), pose.transform(b));
        let near = 1e-3 * (pa.norm() + pb.norm()).max(1e-9);
        if pa.z < near && pb.z < near {
            return None;
        }
        if pa.z < near {
            pa = pa + (pb - pa) * ((near - pa.z) / (pb.z - pa.z));
        } else if pb.z < near {
            pb = pb + (pa - pb) * ((near - pb.z) / (pa.z - pb.z));
        }
        let (ua, ub) = (k.project(&pa)?, k.project(&pb)?);
        let d = ub - ua;
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (p, q) in [(-d.x, ua.x), (d.x, k.width - ua.x), (-d.y, ua.y), (d.y, k.height - ua.y)] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        if t0 >= t1 {
            return None;
        }
        let s = Segment::new(ua + d * t0, ua + d * t1);
        (s.length() >= min_len).then_some(s)
    }

    /// The pixel a lens puts a camera-frame point at; `None` behind the camera
    /// or past the lens' invertible range (where a polynomial folds back and
    /// undistorting the pixel would not give the point).
    pub fn project_through(&self, lens: &Lens, pc: &Vec3) -> Option<Vec2> {
        let k = self;
        let uv = k.project(pc)?;
        if lens.is_pinhole() {
            return Some(uv);
        }
        let d = k.distort_pixel(lens, &uv);
        let (back, _) = k.undistort_pixel(lens, &d)?;
        ((back - uv).norm() <= 1e-6 * (1.0 + uv.norm())).then_some(d)
    }

    /// The part of a 3D segment a frame shows, as a polyline in its (distorted)
    /// image: the straight segment of [`Intrinsics::visible_segment`] for a pinhole; through
    /// a lens, the curve the segment images as, sampled at 128 points, the
    /// longest run inside the image, its ends found on the border by bisection
    /// (every vertex lies exactly on the curve).
    pub fn visible_curve(&self, lens: &Lens, pose: &Pose, a: &Vec3, b: &Vec3, min_len: f64) -> Option<Vec<Vec2>> {
        let k = self;
        if lens.is_pinhole() {
            return k.visible_segment(pose, a, b, min_len).map(|s| vec![s.a, s.b]);
        }
        let at = |t: f64| -> Option<Vec2> {
            let pc = pose.transform(&(a + (b - a) * t));
            let uv = k.project_through(lens, &pc)?;
            (uv.x >= 0.0 && uv.y >= 0.0 && uv.x <= k.width && uv.y <= k.height).then_some(uv)
        };
        const N: usize = 128;
        let ok: Vec<bool> = (0..=N).map(|i| at(i as f64 / N as f64).is_some()).collect();
        let (mut best, mut run) = ((0, 0), None::<usize>);
        for (i, &inside) in ok.iter().enumerate() {
            match (inside, run) {
                (true, None) => run = Some(i),
                (false, Some(s)) => {
                    if i - s > best.1 - best.0 {
                        best = (s, i);
                    }
                    run = None;
                }
                _ => {}
            }
        }
        if let Some(s) = run {
            if N + 1 - s > best.1 - best.0 {
                best = (s, N + 1);
            }
        }
        let (i0, i1) = (best.0, best.1.checked_sub(1)?);
        if i1 <= i0 {
            return None;
        }
        // bisection between the last sample in and the first out, at each end
        let edge = |inside: usize, outside: Option<usize>| -> f64 {
            let (mut t_in, Some(o)) = (inside as f64 / N as f64, outside) else { return inside as f64 / N as f64 };
            let mut t_out = o as f64 / N as f64;
            for _ in 0..40 {
                let m = (t_in + t_out) / 2.0;
                if at(m).is_some() {
                    t_in = m;
                } else {
                    t_out = m;
                }
            }
            t_in
        };
        let t0 = edge(i0, i0.checked_sub(1));
        let t1 = edge(i1, (i1 < N).then_some(i1 + 1));
        let mut curve = vec![at(t0)?];
        curve.extend((i0 + 1..i1).filter_map(|i| at(i as f64 / N as f64)));
        curve.push(at(t1)?);
        let chord = (curve[curve.len() - 1] - curve[0]).norm();
        (chord >= min_len).then_some(curve)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lenses() -> Vec<Lens> {
        vec![
            Lens::new(LensModel::SimpleRadial, &[("k1", -0.25)]).unwrap(),
            Lens::new(LensModel::Radial, &[("k1", -0.25), ("k2", 0.08)]).unwrap(),
            Lens::new(LensModel::Opencv, &[("k1", -0.25), ("k2", 0.08), ("p1", 0.001), ("p2", -0.0005)]).unwrap(),
            Lens::new(
                LensModel::FullOpencv,
                &[
                    ("k1", -0.2),
                    ("k2", 0.05),
                    ("p1", 0.001),
                    ("p2", -0.0005),
                    ("k3", 0.01),
                    ("k4", 0.1),
                    ("k5", 0.01),
                    ("k6", 0.001),
                ],
            )
            .unwrap(),
            Lens::new(LensModel::OpencvFisheye, &[("k1", 0.05), ("k2", -0.01), ("k3", 0.002), ("k4", -0.0003)])
                .unwrap(),
        ]
    }

    /// The analytic Jacobian against central differences (step 1e-6 on
    /// normalized coordinates of order 0.5: about 1e-10 relative), and
    /// undistortion inverting distortion to the tolerance asked.
    #[test]
    fn jacobian_and_inverse() {
        for lens in lenses() {
            for p in [Vec2::new(0.3, -0.2), Vec2::new(-0.45, 0.35), Vec2::new(0.01, 0.02)] {
                let (_, j) = lens.distort_with_jacobian(&p);
                let h = 1e-6;
                for c in 0..2 {
                    let mut dp = Vec2::zeros();
                    dp[c] = h;
                    let num = (lens.distort(&(p + dp)) - lens.distort(&(p - dp))) / (2.0 * h);
                    for r in 0..2 {
                        assert!(
                            (num[r] - j[(r, c)]).abs() < 1e-8,
                            "{:?} at {p:?}: d{r}/d{c} {} against {}",
                            lens.model,
                            j[(r, c)],
                            num[r]
                        );
                    }
                }
                let back = lens.undistort(&lens.distort(&p), 1e-13).unwrap();
                assert!((back - p).norm() < 1e-12, "{:?}: {back:?} against {p:?}", lens.model);
            }
        }
    }

    /// Names and values are checked; and a lens that folds the image over
    /// (k1 = -0.9 at a 90-degree field) is refused by name, while the issue's
    /// example lens on a 60-degree image is accepted.
    #[test]
    fn lenses_are_checked() {
        assert!(Lens::new(LensModel::Radial, &[("p1", 0.1)])
            .unwrap_err()
            .to_string()
            .contains("has no coefficient p1"));
        assert!(Lens::new(LensModel::Opencv, &[("k1", f64::NAN)]).unwrap_err().to_string().contains("not finite"));
        assert!("kannala".parse::<LensModel>().unwrap_err().to_string().contains("opencv_fisheye"));
        let wide = Intrinsics::new(640.0, 480.0, 320.0, 320.0, 319.5, 239.5);
        let folded = Lens::new(LensModel::SimpleRadial, &[("k1", -0.9)]).unwrap();
        assert!(wide.check_lens(&folded).unwrap_err().to_string().contains("not invertible"));
        let sixty = Intrinsics::new(640.0, 480.0, 554.0, 554.0, 319.5, 239.5);
        sixty.check_lens(&lenses()[2]).unwrap();
    }
}
