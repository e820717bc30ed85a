//! The 3D model: landmark points and lines with optional covariances
//! (`model.json` of the sequence format).

pub mod appearance;
pub mod visibility;

use crate::error::Invalid;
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

impl ModelPoint {
    /// A model point given without a covariance (exact), not yet seen.
    pub fn exact(id: impl Into<String>, xyz: Vec3) -> Self {
        ModelPoint { id: id.into(), xyz, cov: None, status: Status::Model, n_views: 0, angle_deg: None }
    }
}

impl ModelLine {
    /// A model line given without a covariance (exact), not yet seen.
    pub fn exact(id: impl Into<String>, a: Vec3, b: Vec3) -> Self {
        ModelLine { id: id.into(), a, b, cov: None, cov6: None, status: Status::Model, n_views: 0 }
    }
}

/// A planar polygon of the model's surface (a CAD model's face), its
/// vertices in order counter-clockwise seen from outside: the right-hand
/// normal of that order points out of the object.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelFace {
    pub id: String,
    pub vertices: Vec<Vec3>,
}

impl ModelFace {
    /// The outward unit normal (Newell's method: exact for a planar
    /// polygon, the best plane's for a slightly warped one); `None` for a
    /// polygon of no area.
    pub fn normal(&self) -> Option<Vec3> {
        let n = self.vertices.len();
        let mut s = Vec3::zeros();
        for i in 0..n {
            let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
            s += Vec3::new((a.y - b.y) * (a.z + b.z), (a.z - b.z) * (a.x + b.x), (a.x - b.x) * (a.y + b.y));
        }
        let extent = self.extent();
        (s.norm() > 1e-12 * extent * extent).then(|| s.normalize())
    }

    /// The face as triangles of its vertex indices, counter-clockwise from
    /// outside like the face: ear clipping in the face's plane, so a
    /// concave face (an L-shaped wall) is covered exactly, not fanned over
    /// its notch. Empty for a face of no area.
    pub fn triangles(&self) -> Vec<[usize; 3]> {
        let Some(n) = self.normal() else { return Vec::new() };
        // 2D coordinates in the plane, counter-clockwise seen along -n
        let u = if n.x.abs() < 0.9 { Vec3::x().cross(&n).normalize() } else { Vec3::y().cross(&n).normalize() };
        let v = n.cross(&u);
        let p: Vec<(f64, f64)> = self.vertices.iter().map(|x| (x.dot(&u), x.dot(&v))).collect();
        let cross = |a: usize, b: usize, c: usize| {
            (p[b].0 - p[a].0) * (p[c].1 - p[a].1) - (p[b].1 - p[a].1) * (p[c].0 - p[a].0)
        };
        // (corners within rounding of straight are not convex: no ear of no area)
        let eps = 1e-12 * self.extent().powi(2);
        let mut left: Vec<usize> = (0..p.len()).collect();
        let mut out = Vec::new();
        while left.len() > 3 {
            let m = left.len();
            let ear = (0..m).find(|&i| {
                let (a, b, c) = (left[(i + m - 1) % m], left[i], left[(i + 1) % m]);
                cross(a, b, c) > eps
                    && left.iter().all(|&q| {
                        q == a
                            || q == b
                            || q == c
                            || cross(a, b, q) < -eps
                            || cross(b, c, q) < -eps
                            || cross(c, a, q) < -eps
                    })
            });
            // (a warped or self-touching polygon may have no clean ear: the
            // sharpest corner is cut so that the loop ends)
            let i = ear.unwrap_or(0);
            out.push([left[(i + m - 1) % m], left[i], left[(i + 1) % m]]);
            left.remove(i);
        }
        if left.len() == 3 {
            out.push([left[0], left[1], left[2]]);
        }
        out
    }

    /// The largest distance of a vertex from the first (the face's size).
    pub fn extent(&self) -> f64 {
        self.vertices.iter().map(|v| (v - self.vertices[0]).norm()).fold(0.0, f64::max)
    }

    /// A face has at least 3 finite vertices, an area, and lies in its
    /// plane to 1e-6 of its size (a CAD export's rounding).
    pub fn check(&self) -> Result<(), Invalid> {
        if self.vertices.len() < 3 {
            return Err(Invalid(format!("{} vertices: a face needs at least 3", self.vertices.len())));
        }
        if let Some(k) = self.vertices.iter().position(|v| !v.iter().all(|x| x.is_finite())) {
            return Err(Invalid(format!("vertex {k} is not finite")));
        }
        let n = self
            .normal()
            .ok_or_else(|| Invalid::new("the face has no area (its vertices are collinear or repeated)"))?;
        let c = self.vertices.iter().sum::<Vec3>() / self.vertices.len() as f64;
        let tol = 1e-6 * self.extent();
        for (k, v) in self.vertices.iter().enumerate() {
            let d = (v - c).dot(&n);
            if d.abs() > tol {
                return Err(Invalid(format!("not planar: vertex {k} is {:.3e} off the face's plane", d.abs())));
            }
        }
        Ok(())
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Model {
    pub points: Vec<ModelPoint>,
    pub lines: Vec<ModelLine>,
    /// The surface, when the model has one (a CAD model's faces): what
    /// hides what from a camera.
    pub faces: Vec<ModelFace>,
    /// The lines' end points are the edges' own ends (a CAD or surveyed
    /// model, a synthetic scene): a line is measured within them
    /// (`model.json`'s `"line_ends": "exact"`). A reconstructed model's lines
    /// end where its views happened to see them, and a measurement may run
    /// past them.
    pub exact_line_ends: bool,
    /// The lines are drawn in the images (a rendered line drawing, as
    /// `waymark synth` renders its scenes: each a thin dark stroke), where
    /// an object's edges are steps between surfaces (`model.json`'s
    /// `"edges": "drawn"`; the default `"steps"`). Moving edges take a
    /// stroke's center on a drawn line, and a step otherwise.
    pub drawn_edges: bool,
    /// The points' learned descriptors ([`appearance`]), by point id
    /// (of `points` and `keypoints`).
    pub appearance: appearance::Appearance,
    /// The lines' learned edge contrast ([`appearance::Contrasts`]), by line id.
    pub contrast: appearance::Contrasts,
    /// Learned keypoints: 3D points on the faces where keypoints of a
    /// frame of known pose were seen (`--learn`), with their covariance
    /// and descriptors, for pose from nothing alone. They are no landmarks:
    /// their errors are shared (their learning frame's pose) where a
    /// landmark's are its own, and the front end and the estimators leave them.
    pub keypoints: Vec<ModelPoint>,
}

/// A landmark by id.
#[derive(Clone, Copy, Debug)]
pub enum Landmark<'a> {
    Point(&'a ModelPoint),
    Line(&'a ModelLine),
}

/// Length units by name and their size in meters (`sequence.toml`'s
/// `units` and `model_units`).
pub const UNITS: [(&str, f64); 7] =
    [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0), ("km", 1e3), ("in", 0.0254), ("ft", 0.3048), ("yd", 0.9144)];

/// The size of a length unit in meters, by its name in [`UNITS`].
pub fn meters_per(unit: &str) -> Option<f64> {
    UNITS.iter().find(|(n, _)| *n == unit.trim()).map(|(_, m)| *m)
}

impl Model {
    /// Every coordinate times `s` (a change of units), covariances by `s^2`.
    pub fn scale(&mut self, s: f64) {
        for p in self.points.iter_mut().chain(&mut self.keypoints) {
            p.xyz *= s;
            p.cov = p.cov.map(|c| c * (s * s));
        }
        for l in &mut self.lines {
            (l.a, l.b) = (l.a * s, l.b * s);
            l.cov = l.cov.map(|c| c * (s * s));
            l.cov6 = l.cov6.map(|c| c * (s * s));
        }
        for f in &mut self.faces {
            f.vertices.iter_mut().for_each(|v| *v *= s);
        }
    }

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
        let point = |p: &ModelPoint| {
            let v = serde_json::json!({"id": p.id, "xyz": [p.xyz.x, p.xyz.y, p.xyz.z], "status": p.status,
                               "cov": cov(&p.cov), "n_views": p.n_views, "angle_deg": p.angle_deg});
            self.with_descriptors(&p.id, v)
        };
        let points: Vec<_> = self.points.iter().map(point).collect();
        let keypoints: Vec<_> = self.keypoints.iter().map(point).collect();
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
                let v = serde_json::json!({"id": l.id, "a": [l.a.x, l.a.y, l.a.z], "b": [l.b.x, l.b.y, l.b.z],
                                   "status": l.status, "cov": cov6, "n_views": l.n_views});
                self.with_contrast(&l.id, v)
            })
            .collect();
        let mut v = self.with_line_ends(serde_json::json!({ "points": points, "lines": lines }));
        if !keypoints.is_empty() {
            v["keypoints"] = serde_json::json!(keypoints);
        }
        v
    }

    /// A point's JSON with its learned descriptors, when it has any.
    fn with_descriptors(&self, id: &str, mut v: serde_json::Value) -> serde_json::Value {
        if let Some(ds) = self.appearance.get(id).filter(|d| !d.is_empty()) {
            v["descriptors"] = serde_json::json!(ds.iter().map(|d| d.to_hex()).collect::<Vec<_>>());
        }
        v
    }

    /// A line's JSON with its learned edge contrast, when it has one.
    fn with_contrast(&self, id: &str, mut v: serde_json::Value) -> serde_json::Value {
        if let Some(c) = self.contrast.get(id) {
            v["contrast"] = serde_json::json!(c);
        }
        v
    }

    /// `line_ends` added when they are exact, and the faces when there are any.
    fn with_line_ends(&self, mut v: serde_json::Value) -> serde_json::Value {
        if self.exact_line_ends {
            v["line_ends"] = serde_json::json!("exact");
        }
        if self.drawn_edges {
            v["edges"] = serde_json::json!("drawn");
        }
        if !self.faces.is_empty() {
            let faces: Vec<_> = self
                .faces
                .iter()
                .map(|f| {
                    let vs: Vec<[f64; 3]> = f.vertices.iter().map(|p| [p.x, p.y, p.z]).collect();
                    serde_json::json!({"id": f.id, "vertices": vs})
                })
                .collect();
            v["faces"] = serde_json::json!(faces);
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
                self.with_descriptors(&p.id, v)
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
                self.with_contrast(&l.id, v)
            })
            .collect();
        let mut v = self.with_line_ends(serde_json::json!({ "points": points, "lines": lines }));
        if !self.keypoints.is_empty() {
            // a keypoint's covariance in full (a face's cast is flat along its normal)
            let keypoints: Vec<_> = self
                .keypoints
                .iter()
                .map(|p| {
                    let mut k = serde_json::json!({"id": p.id, "xyz": [p.xyz.x, p.xyz.y, p.xyz.z]});
                    if let Some(c) = p.cov {
                        k["cov"] = serde_json::json!(c.transpose().iter().copied().collect::<Vec<f64>>());
                    }
                    self.with_descriptors(&p.id, k)
                })
                .collect();
            v["keypoints"] = serde_json::json!(keypoints);
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area(f: &ModelFace, tris: &[[usize; 3]]) -> f64 {
        let n = f.normal().unwrap();
        let v = &f.vertices;
        tris.iter().map(|t| (v[t[1]] - v[t[0]]).cross(&(v[t[2]] - v[t[0]])).dot(&n) / 2.0).sum()
    }

    /// An L-shaped face (area 3 of unit squares) in a tilted plane: ear
    /// clipping covers it with 4 triangles, each wound as the face
    /// (positive area along its normal), their areas summing to 3; a fan
    /// from vertex 0 would cover the notch with a triangle wound backwards.
    #[test]
    fn an_l_shaped_face_is_covered_by_ears_wound_as_the_face() {
        let flat = [(0., 0.), (2., 0.), (2., 1.), (1., 1.), (1., 2.), (0., 2.)];
        let r = crate::geometry::exp_so3(&Vec3::new(0.3, -0.5, 0.2));
        let f = ModelFace {
            id: "l".into(),
            vertices: flat.iter().map(|(x, y)| r * Vec3::new(*x, *y, 0.0) + Vec3::new(1.0, 2.0, 3.0)).collect(),
        };
        let tris = f.triangles();
        assert_eq!(tris.len(), 4);
        let n = f.normal().unwrap();
        for t in &tris {
            let v = &f.vertices;
            let a = (v[t[1]] - v[t[0]]).cross(&(v[t[2]] - v[t[0]])).dot(&n);
            assert!(a > 1e-9, "triangle {t:?} wound against the face ({a})");
        }
        assert!((area(&f, &tris) - 3.0).abs() < 1e-12, "area {}", area(&f, &tris));
        // a degenerate face has none
        let line = ModelFace { id: "d".into(), vertices: vec![Vec3::zeros(), Vec3::x(), Vec3::x() * 2.0] };
        assert!(line.triangles().is_empty());
    }
}
