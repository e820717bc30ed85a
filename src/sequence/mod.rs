//! The sequence folder of `spec/sequence-format.md` (format 1): reading it
//! with errors that name the file, the line and the field, and writing it.

pub mod csv;
pub mod read;
pub mod write;

use crate::geometry::{Intrinsics, Pose, Segment, Vec2, Vec3};
use crate::model::Model;
use std::collections::BTreeMap;

use std::path::PathBuf;

pub use read::read_sequence;
pub use write::write_sequence;

/// What was measured in one frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Measurement {
    Point(Vec2),
    Line(Segment),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    pub frame: usize,
    pub id: String,
    pub measurement: Measurement,
    /// Overrides the sequence's pixel sigma for this row.
    pub sigma: Option<f64>,
}

/// A prior pose from `priors.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorRecord {
    pub pose: Pose,
    pub sigma_rot_deg: [f64; 3],
    pub sigma_center: [f64; 3],
}

/// A sequence as read from its folder.
#[derive(Clone, Debug)]
pub struct Sequence {
    pub root: PathBuf,
    pub name: String,
    pub units: String,
    /// Intrinsics of every frame not in `cameras.csv`.
    pub camera: Intrinsics,
    pub pixel_sigma: f64,
    pub model: Model,
    /// Sorted by frame, then as in the file.
    pub observations: Vec<Observation>,
    /// Image files, in frame order (empty without `frames/`).
    pub frames: Vec<PathBuf>,
    pub n_frames: usize,
    pub cameras: BTreeMap<usize, Intrinsics>,
    pub priors: BTreeMap<usize, PriorRecord>,
    pub ground_truth: BTreeMap<usize, Pose>,
    pub ground_truth_points: BTreeMap<String, Vec3>,
}

impl Sequence {
    pub fn camera_for(&self, frame: usize) -> Intrinsics {
        self.cameras.get(&frame).copied().unwrap_or(self.camera)
    }

    /// The observations of one frame.
    pub fn frame_observations(&self, frame: usize) -> &[Observation] {
        let lo = self.observations.partition_point(|o| o.frame < frame);
        let hi = self.observations.partition_point(|o| o.frame <= frame);
        &self.observations[lo..hi]
    }
}

pub use crate::error::SeqError;
