//! The per-frame tracking vocabulary every stage shares: which
//! correspondences a frame's problem holds ([`frame_problem`]), how the
//! last poses predict the next ([`predict`]), and what a frame's solve
//! came to ([`FrameResult`] with its verdict). It sits below the front end,
//! the extension and the pipeline, which all speak it.

use crate::estimators::{LineCorrespondence, PointCorrespondence, PoseError, PoseEstimate, PoseProblem, Variant};
use crate::geometry::{exp_so3, log_so3, Pose};
use crate::model::Landmark;
use crate::sequence::{Measurement, Sequence};

/// Which correspondences the estimators use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Features {
    Points,
    Lines,
    Both,
}

impl std::fmt::Display for Features {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Features::Points => "points",
            Features::Lines => "lines",
            Features::Both => "both",
        })
    }
}

impl std::str::FromStr for Features {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "points" => Ok(Features::Points),
            "lines" => Ok(Features::Lines),
            "both" => Ok(Features::Both),
            _ => Err(format!("'{s}' is not points, lines or both")),
        }
    }
}

/// How the previous poses predict the next one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    /// The last good pose.
    Static,
    /// The last two good poses' rotation and center rates, carried on.
    ConstantVelocity,
}

impl std::fmt::Display for Motion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Motion::Static => "static",
            Motion::ConstantVelocity => "constant-velocity",
        })
    }
}

impl std::str::FromStr for Motion {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "static" => Ok(Motion::Static),
            "constant-velocity" => Ok(Motion::ConstantVelocity),
            _ => Err(format!("'{s}' is not static or constant-velocity")),
        }
    }
}

/// Where a frame's start came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StartKind {
    PriorFile,
    Motion,
    Sampling,
}

/// One frame solved by one variant.
#[derive(Clone, Debug)]
pub struct FrameResult {
    pub frame: usize,
    pub variant: Variant,
    pub result: Result<PoseEstimate, PoseError>,
    /// The frame's problem; `obs_index[i]` is problem observation i's index
    /// into `Sequence::observations`.
    pub problem: PoseProblem,
    pub obs_index: Vec<usize>,
    pub start_kind: StartKind,
    pub time_ms: f64,
}

/// A frame's verdict, as a class (the recording colors by it, the summary counts it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VerdictClass {
    Ok,
    Suspect,
    Failed,
}

impl VerdictClass {
    pub fn name(self) -> &'static str {
        match self {
            VerdictClass::Ok => "ok",
            VerdictClass::Suspect => "suspect",
            VerdictClass::Failed => "failed",
        }
    }
}

impl FrameResult {
    pub fn n_obs(&self) -> usize {
        self.problem.n_obs()
    }

    pub fn class(&self) -> VerdictClass {
        match &self.result {
            Ok(e) if e.verdict.is_ok() => VerdictClass::Ok,
            Ok(_) => VerdictClass::Suspect,
            Err(_) => VerdictClass::Failed,
        }
    }

    /// `ok`, `suspect: reason` or `failed: reason`, as `poses.json` writes it.
    pub fn status(&self) -> String {
        match &self.result {
            Ok(e) => e.verdict.status(),
            Err(why) => format!("failed: {why}"),
        }
    }

    /// The estimate when its verdict is `ok`.
    pub fn ok_estimate(&self) -> Option<&PoseEstimate> {
        self.result.as_ref().ok().filter(|e| e.verdict.is_ok())
    }
}

/// The frame's correspondences with the model, as a pose problem.
pub fn frame_problem(seq: &Sequence, frame: usize, features: Features) -> (PoseProblem, Vec<usize>) {
    let mut p = PoseProblem::new(seq.camera_for(frame));
    let (mut pi, mut li) = (Vec::new(), Vec::new());
    let base = seq.observations.partition_point(|o| o.frame < frame);
    for (k, o) in seq.frame_observations(frame).iter().enumerate() {
        let sigma = o.sigma.unwrap_or(seq.pixel_sigma);
        match (seq.model.find(&o.id), &o.measurement) {
            (Some(Landmark::Point(m)), Measurement::Point(uv)) if features != Features::Lines => {
                p.points.push(PointCorrespondence { id: o.id.clone(), xyz: m.xyz, uv: *uv, sigma, model_cov: m.cov });
                pi.push(base + k);
            }
            (Some(Landmark::Line(m)), Measurement::Line(s)) if features != Features::Points => {
                p.lines.push(LineCorrespondence {
                    id: o.id.clone(),
                    a: m.a,
                    b: m.b,
                    segment: *s,
                    sigma,
                    model_cov: m.cov,
                });
                li.push(base + k);
            }
            _ => {}
        }
    }
    pi.extend(li);
    (p, pi)
}

/// The motion model's prediction for `frame` from the good poses so far.
pub fn predict(history: &[(usize, Pose)], frame: usize, motion: Motion) -> Option<Pose> {
    let &(f2, p2) = history.last()?;
    if motion == Motion::Static || history.len() < 2 {
        return Some(p2);
    }
    let (f1, p1) = history[history.len() - 2];
    let steps = (f2 - f1) as f64;
    let ahead = (frame as f64 - f2 as f64) / steps;
    let w = log_so3(&(p2.rotation * p1.rotation.inverse())) * ahead;
    let dc = (p2.center() - p1.center()) * ahead;
    Some(Pose::from_center(exp_so3(&w) * p2.rotation, &(p2.center() + dc)))
}
