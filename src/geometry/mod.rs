//! Camera geometry: intrinsics, rotations, poses and image lines, in the
//! conventions of `docs/sequence-format.md` (world to camera `p_c = R p + t`,
//! camera frame x right / y down / z forward, pixels from the top-left corner).

pub mod camera;
pub mod lens;
pub mod line;
pub mod pose;
pub mod rotation;

pub use camera::Intrinsics;
pub use lens::{Lens, LensModel};
pub use line::{ImageLine, Segment};
pub use pose::Pose;
pub use rotation::{exp_so3, log_so3, skew, RotationGroup};

/// 3-vector, the only vector type most of the crate needs.
pub type Vec3 = nalgebra::Vector3<f64>;
/// Image point in pixels.
pub type Vec2 = nalgebra::Vector2<f64>;
/// Pose parameter vector: (small rotation in world axes, camera-center step).
pub type Vec6 = nalgebra::Vector6<f64>;
/// 6x6 matrices: information and covariance over the pose parameters.
pub type Mat6 = nalgebra::Matrix6<f64>;
pub type Mat3 = nalgebra::Matrix3<f64>;
