//! Image lines: segments, homogeneous 3-vectors and the (rho, theta) form of eq. 2.8.

use super::{Intrinsics, Vec2, Vec3};

/// An image segment from `a` to `b`, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub a: Vec2,
    pub b: Vec2,
}

impl Segment {
    pub fn new(a: Vec2, b: Vec2) -> Self {
        Segment { a, b }
    }
    pub fn length(&self) -> f64 {
        (self.b - self.a).norm()
    }
    /// The infinite line through the segment, `None` for a zero-length one.
    pub fn line(&self) -> Option<ImageLine> {
        ImageLine::through(&self.a, &self.b)
    }
}

/// An infinite image line `l . (u, v, 1) = 0`, scaled so that `l0^2 + l1^2 = 1`:
/// then `l . (u, v, 1)` is the signed distance of a pixel from the line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageLine {
    pub l: Vec3,
}

impl ImageLine {
    /// Normalizes a homogeneous line; `None` for the line at infinity.
    pub fn from_homogeneous(l: Vec3) -> Option<Self> {
        let n = (l.x * l.x + l.y * l.y).sqrt();
        if n.is_nan() || n <= 1e-300 || !l.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(ImageLine { l: l / n })
    }

    /// The line through two pixels.
    pub fn through(a: &Vec2, b: &Vec2) -> Option<Self> {
        Self::from_homogeneous(Vec3::new(a.x, a.y, 1.0).cross(&Vec3::new(b.x, b.y, 1.0)))
    }

    /// Eq. 2.8, `I_x cos(theta) + I_y sin(theta) = rho`, with pixel coordinates
    /// taken relative to `origin` (the thesis measures from the image center).
    pub fn from_rho_theta(rho: f64, theta: f64, origin: &Vec2) -> Self {
        let (c, s) = (theta.cos(), theta.sin());
        // c (u - ox) + s (v - oy) - rho = 0
        ImageLine { l: Vec3::new(c, s, -rho - c * origin.x - s * origin.y) }
    }

    /// (rho, theta) about `origin`, theta in (-pi, pi] and rho >= 0.
    pub fn rho_theta(&self, origin: &Vec2) -> (f64, f64) {
        let (c, s) = (self.l.x, self.l.y);
        let mut rho = -(self.l.z + c * origin.x + s * origin.y);
        let mut theta = s.atan2(c);
        if rho < 0.0 {
            rho = -rho;
            theta = if theta > 0.0 { theta - std::f64::consts::PI } else { theta + std::f64::consts::PI };
        }
        (rho, theta)
    }

    /// Signed perpendicular distance of a pixel from the line.
    pub fn distance(&self, p: &Vec2) -> f64 {
        self.l.x * p.x + self.l.y * p.y + self.l.z
    }

    /// The foot of the perpendicular from `p` on the line.
    pub fn closest_point(&self, p: &Vec2) -> Vec2 {
        let d = self.distance(p);
        p - Vec2::new(self.l.x, self.l.y) * d
    }

    /// Eq. 2.10 for general intrinsics: the unit normal, in camera axes, of
    /// the projection plane through the optical center and this line.
    pub fn plane_normal(&self, k: &Intrinsics) -> Vec3 {
        (k.k().transpose() * self.l).normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rho_theta_round_trip_and_distance() {
        let o = Vec2::new(256.0, 242.0);
        let line = ImageLine::through(&Vec2::new(10.0, 20.0), &Vec2::new(300.0, 100.0)).unwrap();
        let (rho, theta) = line.rho_theta(&o);
        let back = ImageLine::from_rho_theta(rho, theta, &o);
        for p in [Vec2::new(10.0, 20.0), Vec2::new(300.0, 100.0)] {
            assert!(back.distance(&p).abs() < 1e-9);
        }
        let off = Vec2::new(100.0, 100.0);
        assert!((line.distance(&off).abs() - back.distance(&off).abs()).abs() < 1e-9);
        assert!(line.distance(&line.closest_point(&off)).abs() < 1e-9);
    }

    #[test]
    fn plane_normal_is_perpendicular_to_rays_of_the_line() {
        let k = Intrinsics::new(640.0, 480.0, 500.0, 510.0, 320.0, 240.0);
        let (a, b) = (Vec2::new(50.0, 60.0), Vec2::new(400.0, 300.0));
        let n = ImageLine::through(&a, &b).unwrap().plane_normal(&k);
        assert!(n.dot(&k.ray(&a)).abs() < 1e-12 && n.dot(&k.ray(&b)).abs() < 1e-12);
    }
}
