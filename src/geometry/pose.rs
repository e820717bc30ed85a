//! Camera pose, world to camera (eq. 2.1): `p_c = R p + t`, center `C = -R^T t` (eq. 2.3).

use super::{exp_so3, log_so3, Mat3, Vec3, Vec6};
use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};

/// A camera pose. The rotation takes world axes to camera axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub rotation: UnitQuaternion<f64>,
    pub translation: Vec3,
}

impl Pose {
    pub fn identity() -> Self {
        Pose { rotation: UnitQuaternion::identity(), translation: Vec3::zeros() }
    }

    pub fn new(rotation: UnitQuaternion<f64>, translation: Vec3) -> Self {
        Pose { rotation, translation }
    }

    /// The pose of a camera with orientation `rotation` (world to camera) at `center`.
    pub fn from_center(rotation: UnitQuaternion<f64>, center: &Vec3) -> Self {
        Pose { rotation, translation: -(rotation * center) }
    }

    /// A camera at `center` looking at `target`, with `up` (world) mapped to
    /// image "up" (camera -y) as far as it can be.
    pub fn look_at(center: &Vec3, target: &Vec3, up: &Vec3) -> Self {
        let z = (target - center).normalize();
        let x = z.cross(up).normalize();
        let y = z.cross(&x);
        // rows of R are the camera axes in world coordinates
        let r = Mat3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        let q = UnitQuaternion::from_matrix(&r);
        Pose::from_center(q, center)
    }

    /// Eq. 2.3: the camera center in world coordinates.
    pub fn center(&self) -> Vec3 {
        -(self.rotation.inverse() * self.translation)
    }

    pub fn matrix(&self) -> Mat3 {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// Eq. 2.1.
    pub fn transform(&self, p: &Vec3) -> Vec3 {
        self.rotation * p + self.translation
    }

    /// The pose moved by the parameter step `x = (dphi, dC)`: the camera
    /// turned by the small rotation `dphi` about world axes (camera-to-world
    /// rotation `R_cw' = exp(dphi) R_cw`, so `R' = R exp(-dphi)`) and its
    /// center moved by `dC`. This is the parametrization the solver uses, so
    /// that a prior on "the robot's height" is a prior on one parameter.
    pub fn perturbed(&self, x: &Vec6) -> Pose {
        let dphi = Vec3::new(x[0], x[1], x[2]);
        let dc = Vec3::new(x[3], x[4], x[5]);
        let r = self.rotation * exp_so3(&-dphi);
        Pose::from_center(r, &(self.center() + dc))
    }

    /// The step `x` with `other.perturbed(x) == self`.
    pub fn difference(&self, other: &Pose) -> Vec6 {
        // exp(dphi) = R_self^T R_other
        let dphi = log_so3(&(self.rotation.inverse() * other.rotation));
        let dc = self.center() - other.center();
        Vec6::new(dphi.x, dphi.y, dphi.z, dc.x, dc.y, dc.z)
    }

    /// Rotation error `log(R_self R_other^T)` in camera axes (Tables 2.3-2.4).
    pub fn rotation_error_camera(&self, other: &Pose) -> Vec3 {
        log_so3(&(self.rotation * other.rotation.inverse()))
    }

    /// Angle between the two orientations, radians.
    pub fn angle_to(&self, other: &Pose) -> f64 {
        self.rotation.angle_to(&other.rotation)
    }

    pub fn is_finite(&self) -> bool {
        self.rotation.coords.iter().all(|v| v.is_finite()) && self.translation.iter().all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn center_is_minus_rt_t() {
        let q = exp_so3(&Vec3::new(0.1, 0.7, -0.3));
        let c = Vec3::new(3.0, -2.0, 5.0);
        let pose = Pose::from_center(q, &c);
        assert!((pose.center() - c).norm() < 1e-12);
        assert!(pose.transform(&c).norm() < 1e-12, "the center maps to the camera origin");
    }

    #[test]
    fn perturbed_and_difference_are_inverse() {
        let base = Pose::from_center(exp_so3(&Vec3::new(0.4, -0.1, 0.2)), &Vec3::new(1.0, 2.0, 3.0));
        let x = Vec6::new(0.01, -0.02, 0.03, 0.5, -0.25, 0.125);
        let moved = base.perturbed(&x);
        assert!((moved.difference(&base) - x).norm() < 1e-12);
    }

    #[test]
    fn world_axis_rotation_turns_the_camera_about_that_axis() {
        // A camera looking along world +x, turned by +90 deg about world z,
        // looks along world +y.
        let pose = Pose::look_at(&Vec3::zeros(), &Vec3::x(), &Vec3::z());
        let turned = pose.perturbed(&Vec6::new(0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0));
        let optical_axis_world = turned.rotation.inverse() * Vec3::z();
        assert!((optical_axis_world - Vec3::y()).norm() < 1e-12);
        // look_at keeps world up as image up (camera -y)
        assert!((pose.rotation * Vec3::z() - Vec3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    }
}
