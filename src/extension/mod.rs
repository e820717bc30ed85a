//! Model extension and refinement by induced stereo (thesis ch. 4): points
//! located in the model's world frame from their images in several frames
//! of known (uncertain) pose, with their covariances, and fused over time.

pub mod extend;
pub mod lines;
pub mod triangulate;

pub use extend::{
    extend_model, frame_rays, line_errors, mean_error, snapshot_frames, ExtendMode, ExtendOptions, Extension,
    ExtensionBuilder,
};

pub use lines::{triangulate_line, LineView, TriangulatedLine};
pub use triangulate::{
    fuse, fuse_correlated, pseudo_intersection, triangulate, ModelTerms, Triangulated, TriangulationError,
    TriangulationOptions, View,
};
