//! waymark: model-based camera pose and model extension from image
//! sequences, after R. Kumar, "Model Dependent Inference of 3D Information
//! from a Sequence of 2D Images" (UMass, 1992).
//!
//! The library computes; the `waymark` binary parses arguments and prints.

pub mod estimators;
pub mod experiments;
pub mod geometry;
pub mod problem_io;
