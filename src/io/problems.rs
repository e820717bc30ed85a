//! JSON pose problems for `waymark pose`, `waymark triangulate` and
//! `waymark project` (solved by [`crate::pipeline::single`]): a way to
//! hand single frames to waymark from other tools (the cross-check scripts
//! use it) without writing a sequence folder.
//!
//! ```json
//! {"camera": {"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240},
//!  "points": [{"id": "p0", "xyz": [0, 0, 5], "uv": [320, 240], "sigma": 1.0}],
//!  "lines":  [{"id": "l0", "a": [0, 0, 5], "b": [1, 0, 5], "uv": [320, 240, 420, 240]}],
//!  "initial": {"q": [1, 0, 0, 0], "t": [0, 0, 0]}}
//! ```
//! `initial` is optional (without it the rotation groups are sampled); a file
//! may also hold `{"problems": [ ... ]}`.

use crate::error::{Invalid, SeqError};
use crate::estimators::{LineCorrespondence, PointCorrespondence, PoseEstimate, PoseProblem};
use crate::geometry::{Intrinsics, Pose, Segment, Vec2, Vec3};
use nalgebra::{Quaternion, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointJson {
    #[serde(default)]
    pub id: Option<String>,
    pub xyz: [f64; 3],
    pub uv: [f64; 2],
    #[serde(default)]
    pub sigma: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineJson {
    #[serde(default)]
    pub id: Option<String>,
    pub a: [f64; 3],
    pub b: [f64; 3],
    pub uv: [f64; 4],
    #[serde(default)]
    pub sigma: Option<f64>,
}

#[derive(Deserialize, Serialize, Clone, Copy)]
pub struct PoseJson {
    /// w, x, y, z; world to camera.
    pub q: [f64; 4],
    pub t: [f64; 3],
}

impl PoseJson {
    pub fn to_pose(&self) -> Result<Pose, Invalid> {
        let q = Quaternion::new(self.q[0], self.q[1], self.q[2], self.q[3]);
        let n = q.norm();
        if !(n.is_finite() && n > 1e-9 && self.t.iter().all(|v| v.is_finite())) {
            return Err(Invalid::new("pose: q must be a finite non-zero quaternion and t finite"));
        }
        Ok(Pose::new(UnitQuaternion::new_normalize(q), Vec3::from(self.t)))
    }
    pub fn from_pose(p: &Pose) -> Self {
        let q = p.rotation.quaternion();
        PoseJson { q: [q.w, q.i, q.j, q.k], t: p.translation.into() }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProblemJson {
    pub camera: Intrinsics,
    #[serde(default)]
    pub points: Vec<PointJson>,
    #[serde(default)]
    pub lines: Vec<LineJson>,
    #[serde(default)]
    pub initial: Option<PoseJson>,
    /// Pixel sigma for rows that give none. Default 1.
    #[serde(default)]
    pub pixel_sigma: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManyJson {
    problems: Vec<ProblemJson>,
}

/// One problem as read: the pose problem and its optional start.
pub struct Loaded {
    pub problem: PoseProblem,
    pub initial: Option<Pose>,
}

/// Reads a problem file; errors name the file, and serde's line and column.
pub fn read_problems(path: &Path) -> Result<Vec<Loaded>, SeqError> {
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, e.to_string()))?;
    let err = |e: serde_json::Error| SeqError::file(path, e.to_string());
    // Look at the top level first, then parse the concrete type from the
    // text, so that errors keep serde's line and column.
    let top: serde_json::Value = serde_json::from_str(&text).map_err(err)?;
    let list = if top.get("problems").is_some() {
        serde_json::from_str::<ManyJson>(&text).map_err(err)?.problems
    } else {
        vec![serde_json::from_str::<ProblemJson>(&text).map_err(err)?]
    };
    list.into_iter()
        .enumerate()
        .map(|(i, p)| convert(p).map_err(|e| e.context(format!("problem {i}")).in_file(path)))
        .collect()
}

fn convert(p: ProblemJson) -> Result<Loaded, Invalid> {
    p.camera.check()?;
    let default_sigma = p.pixel_sigma.unwrap_or(1.0);
    let mut problem = PoseProblem::new(p.camera);
    for (i, pt) in p.points.into_iter().enumerate() {
        problem.points.push(PointCorrespondence {
            id: pt.id.unwrap_or_else(|| format!("p{i}")),
            xyz: Vec3::from(pt.xyz),
            uv: Vec2::from(pt.uv),
            sigma: pt.sigma.unwrap_or(default_sigma),
            model_cov: None,
            cov: None,
        });
    }
    for (i, l) in p.lines.into_iter().enumerate() {
        problem.lines.push(LineCorrespondence {
            id: l.id.unwrap_or_else(|| format!("l{i}")),
            a: Vec3::from(l.a),
            b: Vec3::from(l.b),
            segment: Segment::new(Vec2::new(l.uv[0], l.uv[1]), Vec2::new(l.uv[2], l.uv[3])),
            sigma: l.sigma.unwrap_or(default_sigma),
            model_cov: None,
            end_sigma: None,
        });
    }
    let initial = p.initial.map(|j| j.to_pose()).transpose()?;
    Ok(Loaded { problem, initial })
}

/// One solved (or failed) problem, as `waymark pose` prints it.
#[derive(Serialize)]
pub struct ResultJson {
    pub status: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q: Option<[f64; 4]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t: Option<[f64; 3]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub center: Option<[f64; 3]>,
    /// Row-major 6x6 over (world rotation, center), as in `poses.json`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cov: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rms_px: Option<f64>,
    /// The a posteriori standard deviation of unit weight and its dof.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma0: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dof: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iterations: Option<usize>,
    pub time_ms: f64,
}

impl ResultJson {
    pub fn from_result(r: &Result<PoseEstimate, crate::estimators::PoseError>, time_ms: f64) -> Self {
        match r {
            Ok(e) => {
                let pj = PoseJson::from_pose(&e.pose);
                ResultJson {
                    status: e.verdict.status(),
                    q: Some(pj.q),
                    t: Some(pj.t),
                    center: Some(e.pose.center().into()),
                    cov: Some(e.covariance.transpose().iter().copied().collect()),
                    rms_px: Some(e.rms_px),
                    sigma0: e.sigma0,
                    dof: Some(e.dof),
                    iterations: Some(e.iterations),
                    time_ms,
                }
            }
            Err(err) => ResultJson {
                status: format!("failed: {err}"),
                q: None,
                t: None,
                center: None,
                cov: None,
                rms_px: None,
                sigma0: None,
                dof: None,
                iterations: None,
                time_ms,
            },
        }
    }
}

/// `waymark project`: a camera, a pose and 3D points.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProjectJson {
    pub camera: Intrinsics,
    pub pose: PoseJson,
    pub points: Vec<[f64; 3]>,
    /// A lens: `{"model": "opencv", "k1": ..., ...}` (coefficients absent = 0).
    #[serde(default)]
    pub lens: Option<std::collections::BTreeMap<String, serde_json::Value>>,
    /// Distorted pixels to undistort with the lens.
    #[serde(default)]
    pub undistort: Vec<[f64; 2]>,
}

/// The lens of a JSON object `{"model": ..., "k1": ...}`.
pub fn lens_from_json(
    m: &std::collections::BTreeMap<String, serde_json::Value>,
) -> Result<crate::geometry::Lens, Invalid> {
    let model: crate::geometry::LensModel = m
        .get("model")
        .and_then(|v| v.as_str())
        .ok_or_else(|| Invalid::new("lens: field 'model' is missing"))?
        .parse()?;
    let mut named = Vec::new();
    for (k, v) in m.iter().filter(|(k, _)| *k != "model") {
        named.push((k.as_str(), v.as_f64().ok_or_else(|| Invalid(format!("lens: field '{k}' is not a number")))?));
    }
    crate::geometry::Lens::new(model, &named)
}

/// `waymark project`: the points' pixels (`null` behind the camera), through
/// the lens when there is one; and, for `undistort`, the undistorted pixels
/// (`null` where the undistortion does not converge).
pub fn project(path: &Path) -> Result<serde_json::Value, SeqError> {
    let p: ProjectJson = read_json(path)?;
    p.camera.check().map_err(|e| e.context("camera").in_file(path))?;
    let pose = p.pose.to_pose().map_err(|e| e.in_file(path))?;
    let lens = p.lens.as_ref().map(lens_from_json).transpose().map_err(|e| e.in_file(path))?;
    let lens = lens.unwrap_or_default();
    let uv: Vec<Option<[f64; 2]>> = p
        .points
        .iter()
        .map(|x| p.camera.project(&pose.transform(&Vec3::from(*x))).map(|uv| p.camera.distort_pixel(&lens, &uv)))
        .map(|uv| uv.map(|uv| [uv.x, uv.y]))
        .collect();
    let und: Vec<Option<[f64; 2]>> = p
        .undistort
        .iter()
        .map(|d| p.camera.undistort_pixel(&lens, &Vec2::new(d[0], d[1])).map(|(u, _)| [u.x, u.y]))
        .collect();
    Ok(serde_json::json!({ "uv": uv, "undistorted": und }))
}

pub use crate::io::write_atomic;

/// A JSON file parsed; serde's message keeps its line and column.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, SeqError> {
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| SeqError::file(path, e.to_string()))
}

/// `waymark triangulate`: views of one point, each a camera, a pose and a pixel.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriangulateJson {
    pub views: Vec<ViewJson>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewJson {
    pub camera: Intrinsics,
    pub pose: PoseJson,
    pub uv: [f64; 2],
    #[serde(default)]
    pub sigma: Option<f64>,
}
