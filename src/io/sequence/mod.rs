//! The sequence folder of `docs/sequence-format.md` (format 1): reading it
//! with errors that name the file, the line and the field, and writing it.

pub mod csv;
pub mod read;
pub mod write;

use crate::geometry::{Intrinsics, Lens, Pose, Segment, Vec2, Vec3};
use crate::model::Model;
use std::collections::BTreeMap;

use std::path::PathBuf;

pub use read::{open_sequence, read_sequence};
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

/// A measurement in its frame's pinhole (undistorted) image, with its
/// noise: the estimators, covariances and verdicts work on these, so that
/// they stay pinhole and exact (spec: "Camera models"). For a pinhole lens
/// the measurement is unchanged and `cov`, `end_sigma` are `None`.
#[derive(Clone, Debug, PartialEq)]
pub enum Pinhole {
    Point { uv: Vec2, sigma: f64, cov: Option<nalgebra::Matrix2<f64>> },
    Line { segment: Segment, sigma: f64, end_sigma: Option<[f64; 2]> },
}

/// `observations.csv`, checked and indexed by frame (see [`open_sequence`]).
#[derive(Clone, Debug)]
pub struct ObservationFile {
    pub head: csv::Head,
    /// Runs of consecutive rows of one frame, sorted by frame, then by offset.
    pub runs: Vec<ObservationRun>,
    /// The file's data rows.
    pub rows: usize,
}

/// Consecutive rows of one frame in `observations.csv`.
#[derive(Clone, Copy, Debug)]
pub struct ObservationRun {
    pub frame: usize,
    /// Where the first row's line starts (bytes) and its number.
    pub offset: u64,
    pub line: usize,
    pub rows: usize,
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
    /// The lens of every frame not in `cameras.csv` (pinhole by default).
    pub lens: Lens,
    pub pixel_sigma: f64,
    pub model: Model,
    /// Sorted by frame, then as in the file. A sequence opened with
    /// [`open_sequence`] holds only the frames [`Sequence::load_frames`]
    /// loaded last.
    pub observations: Vec<Observation>,
    /// `observations.csv` indexed by frame, for a sequence opened with
    /// [`open_sequence`] (`None`: `observations` holds every frame).
    pub observation_file: Option<std::sync::Arc<ObservationFile>>,
    /// Image files, in frame order (empty without `frames/`).
    pub frames: Vec<PathBuf>,
    pub n_frames: usize,
    pub cameras: BTreeMap<usize, Intrinsics>,
    /// Per-frame lenses from `cameras.csv` (its frames without lens
    /// columns keep `lens`).
    pub lenses: BTreeMap<usize, Lens>,
    pub priors: BTreeMap<usize, PriorRecord>,
    pub ground_truth: BTreeMap<usize, Pose>,
    pub ground_truth_points: BTreeMap<String, Vec3>,
    /// `ground_truth_lines.csv`: two points on each true line.
    pub ground_truth_lines: BTreeMap<String, (Vec3, Vec3)>,
}

impl Sequence {
    /// A sequence of `n_frames` frames of one pinhole camera and a model, with
    /// nothing else yet (no observations, images, per-frame cameras, priors
    /// or ground truth; no folder): the one way importers, `synth` and the
    /// experiments make one, setting the rest with struct update syntax
    /// (`Sequence { observations, ..Sequence::new(..) }`).
    pub fn new(
        name: &str,
        units: &str,
        camera: Intrinsics,
        pixel_sigma: f64,
        model: Model,
        n_frames: usize,
    ) -> Sequence {
        Sequence {
            root: PathBuf::new(),
            name: name.to_string(),
            units: units.to_string(),
            camera,
            lens: Lens::default(),
            pixel_sigma,
            model,
            observations: Vec::new(),
            observation_file: None,
            frames: Vec::new(),
            n_frames,
            cameras: BTreeMap::new(),
            lenses: BTreeMap::new(),
            priors: BTreeMap::new(),
            ground_truth: BTreeMap::new(),
            ground_truth_points: BTreeMap::new(),
            ground_truth_lines: BTreeMap::new(),
        }
    }

    pub fn camera_for(&self, frame: usize) -> Intrinsics {
        self.cameras.get(&frame).copied().unwrap_or(self.camera)
    }

    pub fn lens_for(&self, frame: usize) -> Lens {
        self.lenses.get(&frame).copied().unwrap_or(self.lens)
    }

    /// Whether any frame has a real lens (observations are undistorted).
    pub fn has_distortion(&self) -> bool {
        !self.lens.is_pinhole() || self.lenses.values().any(|l| !l.is_pinhole())
    }

    /// An observation carried into its frame's pinhole image (see
    /// [`Pinhole`]); `None` where the lens cannot be inverted at it
    /// (outside the image it was checked over).
    pub fn pinhole(&self, o: &Observation) -> Option<Pinhole> {
        let (k, lens) = (self.camera_for(o.frame), self.lens_for(o.frame));
        let sigma = o.sigma.unwrap_or(self.pixel_sigma);
        Some(match &o.measurement {
            Measurement::Point(uv) => {
                let (uv, cov) = k.undistort_point(&lens, uv, sigma)?;
                Pinhole::Point { uv, sigma, cov }
            }
            Measurement::Line(s) => {
                let (segment, end_sigma) = k.undistort_segment(&lens, s, sigma)?;
                Pinhole::Line { segment, sigma, end_sigma }
            }
        })
    }

    /// Whether the sequence has any observations (loaded or on disk).
    pub fn has_observations(&self) -> bool {
        !self.observations.is_empty() || self.observation_file.as_ref().is_some_and(|f| f.rows > 0)
    }

    /// For a sequence opened with [`open_sequence`]: reads the observations
    /// of `frames` in place of those loaded before. (A sequence read whole
    /// holds every frame already: nothing changes.)
    pub fn load_frames(&mut self, frames: std::ops::Range<usize>) -> Result<(), SeqError> {
        if let Some(file) = &self.observation_file {
            self.observations = file.load(frames)?;
        }
        Ok(())
    }

    /// The sequence as `frames` see it, for a streamed run: their
    /// observations (read from the file, for a sequence opened with
    /// [`open_sequence`]) and their rows of `cameras.csv`, `priors.csv` and
    /// `ground_truth.csv`; the rest as it is. A window holds nothing that
    /// grows with the other frames, but the image paths.
    pub fn window(&self, frames: std::ops::Range<usize>) -> Result<Sequence, SeqError> {
        fn rows<T: Clone>(m: &BTreeMap<usize, T>, r: &std::ops::Range<usize>) -> BTreeMap<usize, T> {
            m.range(r.clone()).map(|(k, v)| (*k, v.clone())).collect()
        }
        let observations = match &self.observation_file {
            Some(file) => file.load(frames.clone())?,
            None => {
                let lo = self.observations.partition_point(|o| o.frame < frames.start);
                let hi = self.observations.partition_point(|o| o.frame < frames.end);
                self.observations[lo..hi].to_vec()
            }
        };
        Ok(Sequence {
            root: self.root.clone(),
            name: self.name.clone(),
            units: self.units.clone(),
            camera: self.camera,
            lens: self.lens,
            pixel_sigma: self.pixel_sigma,
            model: self.model.clone(),
            observations,
            observation_file: self.observation_file.clone(),
            frames: self.frames.clone(),
            n_frames: self.n_frames,
            cameras: rows(&self.cameras, &frames),
            lenses: rows(&self.lenses, &frames),
            priors: rows(&self.priors, &frames),
            ground_truth: rows(&self.ground_truth, &frames),
            ground_truth_points: self.ground_truth_points.clone(),
            ground_truth_lines: self.ground_truth_lines.clone(),
        })
    }

    /// The observations of one frame.
    pub fn frame_observations(&self, frame: usize) -> &[Observation] {
        let lo = self.observations.partition_point(|o| o.frame < frame);
        let hi = self.observations.partition_point(|o| o.frame <= frame);
        &self.observations[lo..hi]
    }
}

pub use crate::error::SeqError;
