//! The 3D model: landmark points and lines with optional covariances
//! (`model.json` of the sequence format).

use crate::geometry::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

/// Where a landmark came from (results `model.json`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Model,
    Refined,
    New,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ModelPoint {
    pub id: String,
    pub xyz: Vec3,
    /// 3x3 covariance, model units squared; `None` when exact.
    pub cov: Option<Mat3>,
    pub status: Status,
    pub n_views: usize,
    /// The widest angle between the rays that located it (new and refined points), degrees.
    pub angle_deg: Option<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ModelLine {
    pub id: String,
    pub a: Vec3,
    pub b: Vec3,
    /// Covariance of each end point, when given.
    pub cov: Option<Mat3>,
    /// For a new or refined line: the 6x6 covariance over its end points (a, b).
    pub cov6: Option<crate::geometry::Mat6>,
    pub status: Status,
    pub n_views: usize,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Model {
    pub points: Vec<ModelPoint>,
    pub lines: Vec<ModelLine>,
    /// The lines' end points are the edges' own ends (a CAD or surveyed
    /// model, a synthetic scene): a line is measured within them
    /// (`model.json`'s `"line_ends": "exact"`). A reconstructed model's lines
    /// end where its views happened to see them, and a measurement may run
    /// past them.
    pub exact_line_ends: bool,
}

/// A landmark by id.
#[derive(Clone, Copy, Debug)]
pub enum Landmark<'a> {
    Point(&'a ModelPoint),
    Line(&'a ModelLine),
}

impl Model {
    pub fn find(&self, id: &str) -> Option<Landmark<'_>> {
        if let Some(p) = self.points.iter().find(|p| p.id == id) {
            return Some(Landmark::Point(p));
        }
        self.lines.iter().find(|l| l.id == id).map(Landmark::Line)
    }

    /// The JSON of the results folder: the input schema plus `status`, `cov` and `n_views`.
    pub fn to_results_json(&self) -> serde_json::Value {
        let cov = |c: &Option<Mat3>| match c {
            Some(m) => serde_json::json!(m.transpose().iter().copied().collect::<Vec<f64>>()),
            None => serde_json::Value::Null,
        };
        let points: Vec<_> = self
            .points
            .iter()
            .map(|p| {
                serde_json::json!({"id": p.id, "xyz": [p.xyz.x, p.xyz.y, p.xyz.z], "status": p.status,
                                   "cov": cov(&p.cov), "n_views": p.n_views, "angle_deg": p.angle_deg})
            })
            .collect();
        let lines: Vec<_> = self
            .lines
            .iter()
            .map(|l| {
                // 36 numbers over (a, b) (spec: model.json); a given line's
                // end points are independent, each with its own 3x3
                let c6 = l.cov6.or_else(|| {
                    l.cov.map(|c| {
                        let mut m = crate::geometry::Mat6::zeros();
                        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&c);
                        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&c);
                        m
                    })
                });
                let cov6 = c6.map_or(serde_json::Value::Null, |m| {
                    serde_json::json!(m.transpose().iter().copied().collect::<Vec<f64>>())
                });
                serde_json::json!({"id": l.id, "a": [l.a.x, l.a.y, l.a.z], "b": [l.b.x, l.b.y, l.b.z],
                                   "status": l.status, "cov": cov6, "n_views": l.n_views})
            })
            .collect();
        self.with_line_ends(serde_json::json!({ "points": points, "lines": lines }))
    }

    /// `line_ends` added when they are exact.
    fn with_line_ends(&self, mut v: serde_json::Value) -> serde_json::Value {
        if self.exact_line_ends {
            v["line_ends"] = serde_json::json!("exact");
        }
        v
    }

    /// The input-format JSON (as `waymark synth` and `import` write it).
    pub fn to_input_json(&self) -> serde_json::Value {
        let sig = |c: &Option<Mat3>| c.map(|m| (m.trace() / 3.0).sqrt());
        let points: Vec<_> = self
            .points
            .iter()
            .map(|p| {
                let mut v = serde_json::json!({"id": p.id, "xyz": [p.xyz.x, p.xyz.y, p.xyz.z]});
                if let Some(s) = sig(&p.cov) {
                    v["sigma"] = serde_json::json!(s);
                }
                v
            })
            .collect();
        let lines: Vec<_> = self
            .lines
            .iter()
            .map(|l| {
                let mut v = serde_json::json!({"id": l.id, "a": [l.a.x, l.a.y, l.a.z], "b": [l.b.x, l.b.y, l.b.z]});
                if let Some(s) = sig(&l.cov) {
                    v["sigma"] = serde_json::json!(s);
                }
                v
            })
            .collect();
        self.with_line_ends(serde_json::json!({ "points": points, "lines": lines }))
    }
}
