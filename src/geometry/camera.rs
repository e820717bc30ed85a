//! Pinhole intrinsics (eqs. 2.4-2.5), with a principal point and skew as
//! modern calibrations give them.

use super::{Mat3, Vec2, Vec3};
use nalgebra::Matrix2x3;
use serde::{Deserialize, Serialize};

/// Depth below which a point counts as behind the camera (model units).
pub const MIN_DEPTH: f64 = 1e-9;

/// Pinhole camera: `u = fx x/z + skew y/z + cx`, `v = fy y/z + cy`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: f64,
    pub height: f64,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub skew: f64,
}

impl Intrinsics {
    pub fn new(width: f64, height: f64, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Intrinsics { width, height, fx, fy, cx, cy, skew: 0.0 }
    }

    /// Eq. 2.5: `s_x = N_c/2 cot(phi_x/2)`, `s_y = N_r/2 cot(phi_y/2)`, with the
    /// principal point at the image center (as the thesis assumed).
    pub fn from_fov(width: f64, height: f64, fov_x_deg: f64, fov_y_deg: f64) -> Self {
        let fx = width / 2.0 / (fov_x_deg.to_radians() / 2.0).tan();
        let fy = height / 2.0 / (fov_y_deg.to_radians() / 2.0).tan();
        Intrinsics::new(width, height, fx, fy, width / 2.0, height / 2.0)
    }

    /// The calibration matrix K.
    pub fn k(&self) -> Mat3 {
        Mat3::new(self.fx, self.skew, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// K^-1, written out (upper triangular).
    pub fn k_inv(&self) -> Mat3 {
        let (fx, fy, s, cx, cy) = (self.fx, self.fy, self.skew, self.cx, self.cy);
        Mat3::new(1.0 / fx, -s / (fx * fy), (s * cy - cx * fy) / (fx * fy), 0.0, 1.0 / fy, -cy / fy, 0.0, 0.0, 1.0)
    }

    /// Mean focal length in pixels, the scale between image and 3D errors.
    pub fn focal(&self) -> f64 {
        0.5 * (self.fx + self.fy)
    }

    /// Eqs. 2.6-2.7: the pixel of a camera-frame point, `None` behind the camera.
    pub fn project(&self, pc: &Vec3) -> Option<Vec2> {
        if pc.z <= MIN_DEPTH {
            return None;
        }
        let (x, y) = (pc.x / pc.z, pc.y / pc.z);
        Some(Vec2::new(self.fx * x + self.skew * y + self.cx, self.fy * y + self.cy))
    }

    /// The pixel and its 2x3 Jacobian with respect to the camera-frame point.
    pub fn project_with_jacobian(&self, pc: &Vec3) -> Option<(Vec2, Matrix2x3<f64>)> {
        let uv = self.project(pc)?;
        let iz = 1.0 / pc.z;
        let (x, y) = (pc.x * iz, pc.y * iz);
        let j = Matrix2x3::new(
            self.fx * iz,
            self.skew * iz,
            -(self.fx * x + self.skew * y) * iz,
            0.0,
            self.fy * iz,
            -self.fy * y * iz,
        );
        Some((uv, j))
    }

    /// The ray `K^-1 (u, v, 1)` through a pixel (eq. 2.23's `B` for general K).
    pub fn ray(&self, uv: &Vec2) -> Vec3 {
        self.k_inv() * Vec3::new(uv.x, uv.y, 1.0)
    }

    /// Back-projection: the camera-frame point at depth `z` seen at pixel `uv`.
    pub fn backproject(&self, uv: &Vec2, z: f64) -> Vec3 {
        self.ray(uv) * z
    }

    /// Whether a pixel lies inside the image.
    pub fn contains(&self, uv: &Vec2) -> bool {
        uv.x >= 0.0 && uv.y >= 0.0 && uv.x <= self.width && uv.y <= self.height
    }

    /// Intrinsics that are finite and positive where they must be.
    pub fn check(&self) -> Result<(), crate::error::Invalid> {
        use crate::error::Invalid;
        let all = [self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.skew];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(Invalid::new("intrinsics must be finite"));
        }
        if self.width <= 0.0 || self.height <= 0.0 {
            return Err(Invalid::new("image width and height must be positive"));
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(Invalid::new("focal lengths fx and fy must be positive"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fov_focal_matches_eq_2_5() {
        // 512 px over 24 deg: 256 / tan(12 deg) = 1204.4 px.
        let k = Intrinsics::from_fov(512.0, 484.0, 24.0, 23.0);
        assert!((k.fx - 1204.39).abs() < 0.01, "fx = {}", k.fx);
        assert!((k.fy - 1189.47).abs() < 0.01, "fy = {}", k.fy);
    }

    #[test]
    fn project_and_backproject_round_trip_with_skew() {
        let mut k = Intrinsics::new(768.0, 576.0, 620.0, 610.0, 380.0, 290.0);
        k.skew = 20.0;
        let p = Vec3::new(0.3, -0.7, 4.2);
        let uv = k.project(&p).unwrap();
        let back = k.backproject(&uv, p.z);
        assert!((back - p).norm() < 1e-12);
        assert!((k.k() * k.k_inv() - Mat3::identity()).norm() < 1e-12);
        assert!(k.project(&Vec3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn projection_jacobian_matches_finite_differences() {
        let mut k = Intrinsics::new(640.0, 480.0, 500.0, 520.0, 320.0, 240.0);
        k.skew = 7.0;
        let p = Vec3::new(0.4, 0.2, 3.0);
        let (_, j) = k.project_with_jacobian(&p).unwrap();
        let h = 1e-6;
        for c in 0..3 {
            let mut dp = Vec3::zeros();
            dp[c] = h;
            let num = (k.project(&(p + dp)).unwrap() - k.project(&(p - dp)).unwrap()) / (2.0 * h);
            assert!((num - j.column(c)).norm() < 1e-6, "column {c}");
        }
    }
}
