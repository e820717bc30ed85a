//! The data of one frame's pose problem: intrinsics and model-image correspondences.

use super::PoseError;
use crate::geometry::{Intrinsics, Segment, Vec2, Vec3};

/// A model point and the pixel where it is seen.
#[derive(Clone, Debug, PartialEq)]
pub struct PointCorrespondence {
    pub id: String,
    pub xyz: Vec3,
    pub uv: Vec2,
    /// Image noise standard deviation, pixels.
    pub sigma: f64,
    /// The full 2x2 image covariance (pixels squared) when it is not
    /// `sigma^2 I`: a measurement undistorted through a lens has
    /// `sigma^2 J J^T` ([`crate::geometry::Intrinsics::undistort_point`]).
    pub cov: Option<nalgebra::Matrix2<f64>>,
    /// Covariance of the model point (model units squared), when the model
    /// is noisy: section 4.2 carries it into the image (eqs. 4.9-4.10).
    pub model_cov: Option<crate::geometry::Mat3>,
}

/// A model line (any two points on it) and an image segment of it. The
/// segment's end points need not correspond to the model's end points.
#[derive(Clone, Debug, PartialEq)]
pub struct LineCorrespondence {
    pub id: String,
    pub a: Vec3,
    pub b: Vec3,
    pub segment: Segment,
    /// Noise of the segment's end points across the line, pixels.
    pub sigma: f64,
    /// Per end point, the noise across the line when the two differ (a
    /// segment undistorted through a lens:
    /// [`crate::geometry::Intrinsics::undistort_segment`]); `None`: `sigma` at both.
    pub end_sigma: Option<[f64; 2]>,
    /// 3x3 covariance of each model end point (model units squared) when the
    /// model is noisy: carried into the image like a point's (section 4.2,
    /// "easily modified for line correspondences").
    pub model_cov: Option<crate::geometry::Mat3>,
}

impl PointCorrespondence {
    /// The image covariance of `uv`: `cov`, or `sigma^2 I`.
    pub fn image_cov(&self) -> nalgebra::Matrix2<f64> {
        self.cov.unwrap_or_else(|| nalgebra::Matrix2::identity() * (self.sigma * self.sigma))
    }

    /// The largest standard deviation of `uv` in any direction (the scale
    /// of gates and search radii).
    pub fn sigma_max(&self) -> f64 {
        self.cov.map_or(self.sigma, |c| c.symmetric_eigenvalues().max().max(0.0).sqrt())
    }
}

impl LineCorrespondence {
    /// The noise across the line at end point `e` (0: `segment.a`, 1: `segment.b`).
    pub fn end_sigma(&self, e: usize) -> f64 {
        self.end_sigma.map_or(self.sigma, |s| s[e])
    }

    /// The root mean square of the two end points' noise: the scale of an
    /// error model whose rows are not the measured end points' (E_R, E_2).
    pub fn rms_sigma(&self) -> f64 {
        self.end_sigma.map_or(self.sigma, |[a, b]| ((a * a + b * b) / 2.0).sqrt())
    }
}

/// Everything one pose solve needs.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseProblem {
    pub camera: Intrinsics,
    pub points: Vec<PointCorrespondence>,
    pub lines: Vec<LineCorrespondence>,
    /// The model lines end where their edges do ([`crate::model::Model::exact_line_ends`]):
    /// a line measured mostly past its model's ends is an outlier to the
    /// robust methods ([`super::residuals::Objective::normalized_error`]).
    pub exact_line_ends: bool,
}

impl PoseProblem {
    pub fn new(camera: Intrinsics) -> Self {
        PoseProblem { camera, points: Vec::new(), lines: Vec::new(), exact_line_ends: false }
    }

    /// Observations are indexed points first, then lines.
    pub fn n_obs(&self) -> usize {
        self.points.len() + self.lines.len()
    }

    pub fn obs_id(&self, i: usize) -> &str {
        if i < self.points.len() {
            &self.points[i].id
        } else {
            &self.lines[i - self.points.len()].id
        }
    }

    /// All model points the problem touches (point landmarks and line end points).
    pub fn landmark_points(&self) -> impl Iterator<Item = &Vec3> {
        self.points.iter().map(|p| &p.xyz).chain(self.lines.iter().flat_map(|l| [&l.a, &l.b]))
    }

    /// Rejects what no estimator can use: non-finite numbers, zero sigmas,
    /// zero-length lines, too few correspondences, and the degenerate line
    /// configurations of section 2.4.3 (all parallel, all through one point).
    pub fn check(&self) -> Result<(), PoseError> {
        self.camera.check().map_err(|e| PoseError::InvalidInput(e.0))?;
        for p in &self.points {
            let finite = p.xyz.iter().chain(p.uv.iter()).all(|v| v.is_finite());
            if !finite {
                return Err(PoseError::NonFinite(format!("point {}", p.id)));
            }
            if !(p.sigma > 0.0 && p.sigma.is_finite()) {
                return Err(PoseError::InvalidInput(format!("point {}: sigma must be positive", p.id)));
            }
            if let Some(c) = &p.cov {
                if !(c.iter().all(|v| v.is_finite()) && c.determinant() > 0.0 && c[(0, 0)] > 0.0) {
                    return Err(PoseError::InvalidInput(format!(
                        "point {}: image covariance is not positive definite",
                        p.id
                    )));
                }
            }
        }
        for l in &self.lines {
            let finite = l.a.iter().chain(l.b.iter()).chain(l.segment.a.iter()).chain(l.segment.b.iter());
            if !finite.clone().all(|v| v.is_finite()) {
                return Err(PoseError::NonFinite(format!("line {}", l.id)));
            }
            let sigmas = [l.sigma, l.end_sigma(0), l.end_sigma(1)];
            if !sigmas.iter().all(|s| *s > 0.0 && s.is_finite()) {
                return Err(PoseError::InvalidInput(format!("line {}: sigma must be positive", l.id)));
            }
            if (l.b - l.a).norm() <= 1e-12 * (1.0 + l.a.norm()) {
                return Err(PoseError::Degenerate(format!("model line {} has zero length", l.id)));
            }
            if l.segment.length() <= 1e-9 {
                return Err(PoseError::Degenerate(format!("image segment of line {} has zero length", l.id)));
            }
        }
        let n = self.n_obs();
        if n < 3 {
            return Err(PoseError::TooFewCorrespondences { n });
        }
        if self.points.is_empty() {
            self.check_line_configuration()?;
        }
        Ok(())
    }

    fn check_line_configuration(&self) -> Result<(), PoseError> {
        let dirs: Vec<Vec3> = self.lines.iter().map(|l| (l.b - l.a).normalize()).collect();
        let parallel = dirs.iter().all(|d| d.cross(&dirs[0]).norm() < 1e-9);
        if parallel {
            return Err(PoseError::Degenerate("all lines are parallel".into()));
        }
        // The point closest to all lines (least squares); if it lies on every
        // line, the lines meet in one point and the translation is free along
        // rays through it.
        let mut m = crate::geometry::Mat3::zeros();
        let mut v = Vec3::zeros();
        for (l, d) in self.lines.iter().zip(&dirs) {
            let p = crate::geometry::Mat3::identity() - d * d.transpose();
            m += p;
            v += p * l.a;
        }
        if let Some(x) = m.try_inverse().map(|mi| mi * v) {
            let scale = self.lines.iter().map(|l| (l.b - l.a).norm()).fold(0.0, f64::max);
            let far = self.lines.iter().zip(&dirs).map(|(l, d)| (x - l.a).cross(d).norm()).fold(0.0, f64::max);
            if far <= 1e-9 * scale.max(1.0) {
                return Err(PoseError::Degenerate("all lines meet in one point".into()));
            }
        }
        Ok(())
    }
}
