//! Section 4.3.1: model extension and refinement over a run. Every point
//! observation of a solved frame is a view (the frame's pose and its
//! covariance, the pixel, the image noise). A track (an id not in the
//! model) seen in enough frames becomes a new point; a model point with a
//! covariance is re-measured and fused with it (eqs. 4.16-4.17), refined.
//! In batch mode all frames are used at once; in sequential mode batches of
//! `n` frames are triangulated and fused one after the other.

use super::{fuse, triangulate, TriangulationOptions, View};
use crate::model::{Landmark, Model, ModelPoint, Status};
use crate::pipeline::FrameResult;
use crate::sequence::{Measurement, Sequence};
use std::collections::BTreeMap;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExtendMode {
    Batch,
    /// Batches of this many frames (at least 2), fused in turn.
    Sequential(usize),
}

impl std::str::FromStr for ExtendMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "batch" => Ok(ExtendMode::Batch),
            "sequential" => Ok(ExtendMode::Sequential(2)),
            _ => match s.strip_prefix("sequential:").map(str::parse::<usize>) {
                Some(Ok(n)) if n >= 2 => Ok(ExtendMode::Sequential(n)),
                _ => Err(format!("'{s}' is not batch, sequential or sequential:N with N >= 2")),
            },
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct ExtendOptions {
    pub mode: ExtendMode,
    pub triangulation: TriangulationOptions,
    /// Views a new point needs. Default 2 (the minimum, section 4.3).
    pub min_views: usize,
}

impl Default for ExtendOptions {
    fn default() -> Self {
        ExtendOptions { mode: ExtendMode::Batch, triangulation: TriangulationOptions::default(), min_views: 2 }
    }
}

/// The extended model and what stayed out of it.
#[derive(Clone, Debug)]
pub struct Extension {
    pub model: Model,
    /// Tracks that were not added, with the reason.
    pub rejected: Vec<(String, String)>,
}

impl Extension {
    pub fn count(&self, status: Status) -> usize {
        self.model.points.iter().filter(|p| p.status == status).count()
    }
}

/// Extends and refines `seq.model` from one variant's results.
pub fn extend_model(seq: &Sequence, results: &[FrameResult], opts: &ExtendOptions) -> Extension {
    // every point observation of a solved frame, by id, in frame order
    let mut views: BTreeMap<String, Vec<(usize, View)>> = BTreeMap::new();
    for r in results {
        let Ok(e) = &r.result else { continue };
        for o in seq.frame_observations(r.frame) {
            if let Measurement::Point(uv) = &o.measurement {
                if matches!(seq.model.find(&o.id), Some(Landmark::Line(_))) {
                    continue;
                }
                let v = View {
                    camera: seq.camera_for(r.frame),
                    pose: e.pose,
                    pose_cov: Some(e.covariance),
                    uv: *uv,
                    sigma: o.sigma.unwrap_or(seq.pixel_sigma),
                };
                views.entry(o.id.clone()).or_default().push((r.frame, v));
            }
        }
    }
    let mut model = seq.model.clone();
    let mut rejected = Vec::new();
    for (id, vs) in &views {
        let batches: Vec<Vec<View>> = match opts.mode {
            ExtendMode::Batch => vec![vs.iter().map(|(_, v)| v.clone()).collect()],
            ExtendMode::Sequential(n) => {
                let mut groups: BTreeMap<usize, Vec<View>> = BTreeMap::new();
                for (f, v) in vs {
                    groups.entry(f / n).or_default().push(v.clone());
                }
                groups.into_values().collect()
            }
        };
        let existing = model.points.iter().position(|p| &p.id == id);
        // the running estimate: a model point's given position and covariance, or none
        let mut est = existing.and_then(|i| model.points[i].cov.map(|c| (model.points[i].xyz, c)));
        let (mut used, mut angle, mut last_err) = (0usize, 0.0f64, None);
        for b in batches.iter().filter(|b| b.len() >= 2) {
            match triangulate(b, &opts.triangulation) {
                Ok(t) => {
                    est = match est {
                        Some((p, c)) => fuse(&p, &c, &t.xyz, &t.cov).or(Some((t.xyz, t.cov))),
                        None => Some((t.xyz, t.cov)),
                    };
                    used += t.n_views;
                    angle = angle.max(t.angle_deg);
                }
                Err(e) => last_err = Some(e.to_string()),
            }
        }
        match (existing, est) {
            (Some(i), Some((p, c))) if used > 0 && model.points[i].cov.is_some() => {
                let mp = &mut model.points[i];
                mp.xyz = p;
                mp.cov = Some(c);
                mp.status = Status::Refined;
                mp.n_views = used;
                mp.angle_deg = Some(angle);
            }
            (Some(i), _) => model.points[i].n_views = vs.len(),
            (None, Some((p, c))) if used >= opts.min_views => model.points.push(ModelPoint {
                id: id.clone(),
                xyz: p,
                cov: Some(c),
                status: Status::New,
                n_views: used,
                angle_deg: Some(angle),
            }),
            (None, _) => {
                let why = last_err.unwrap_or_else(|| format!("seen in {} frame(s) of a batch", vs.len()));
                rejected.push((id.clone(), why));
            }
        }
    }
    Extension { model, rejected }
}
