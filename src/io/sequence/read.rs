//! Reading a sequence folder.

use super::csv::{Csv, CsvLines, Head, Row};
use super::{Measurement, Observation, ObservationFile, ObservationRun, PriorRecord, SeqError, Sequence};
use crate::geometry::{Intrinsics, Lens, LensModel, Mat3, Pose, Segment, Vec2, Vec3};
use crate::model::appearance::Descriptor;
use crate::model::{Model, ModelLine, ModelPoint, Status};
use nalgebra::{Quaternion, UnitQuaternion};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Component, Path, PathBuf};

pub const FORMAT: &str = "waymark-sequence/1";

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SequenceToml {
    format: String,
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    units: Option<String>,
    #[serde(default)]
    frames: Option<String>,
    #[serde(default)]
    model: Option<String>,
    #[serde(default)]
    model_units: Option<String>,
    #[serde(default)]
    observations: Option<String>,
    #[serde(default)]
    cameras: Option<String>,
    #[serde(default)]
    priors: Option<String>,
    #[serde(default)]
    ground_truth: Option<String>,
    #[serde(default)]
    ground_truth_points: Option<String>,
    #[serde(default)]
    ground_truth_lines: Option<String>,
    camera: CameraToml,
    #[serde(default)]
    noise: Option<NoiseToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraToml {
    width: f64,
    height: f64,
    fx: Option<f64>,
    fy: Option<f64>,
    fov_x_deg: Option<f64>,
    fov_y_deg: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    #[serde(default)]
    skew: f64,
    #[serde(default)]
    model: Option<String>,
    k1: Option<f64>,
    k2: Option<f64>,
    p1: Option<f64>,
    p2: Option<f64>,
    k3: Option<f64>,
    k4: Option<f64>,
    k5: Option<f64>,
    k6: Option<f64>,
}

/// The coefficient names of every lens model (spec: "Camera models").
const LENS_COEFFICIENTS: [&str; 8] = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseToml {
    pixel_sigma: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelJson {
    #[serde(default)]
    points: Vec<PointJson>,
    #[serde(default)]
    lines: Vec<LineJson>,
    /// `"exact"` or `"approximate"` (the default).
    #[serde(default)]
    line_ends: Option<String>,
    /// `"drawn"` or `"steps"` (the default).
    #[serde(default)]
    edges: Option<String>,
    #[serde(default)]
    faces: Vec<FaceJson>,
    /// Learned keypoints (points for pose from nothing alone).
    #[serde(default)]
    keypoints: Vec<PointJson>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FaceJson {
    id: String,
    vertices: Vec<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PointJson {
    id: String,
    xyz: [f64; 3],
    #[serde(default)]
    sigma: Option<f64>,
    #[serde(default)]
    cov: Option<Vec<f64>>,
    /// Learned appearance: 256-bit descriptors, 64 hex digits each.
    #[serde(default)]
    descriptors: Vec<String>,
    /// What a results `model.json` adds (read so that it can be a model
    /// again, as a learned one is; not used).
    #[serde(default)]
    #[allow(dead_code)]
    status: Option<Status>,
    #[serde(default)]
    #[allow(dead_code)]
    n_views: Option<usize>,
    #[serde(default)]
    #[allow(dead_code)]
    angle_deg: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LineJson {
    id: String,
    a: [f64; 3],
    b: [f64; 3],
    #[serde(default)]
    sigma: Option<f64>,
    #[serde(default)]
    cov: Option<Vec<f64>>,
    /// Learned edge contrast, grey levels (signed).
    #[serde(default)]
    contrast: Option<f64>,
    /// As a point's: what a results `model.json` adds.
    #[serde(default)]
    #[allow(dead_code)]
    status: Option<Status>,
    #[serde(default)]
    #[allow(dead_code)]
    n_views: Option<usize>,
}

/// A results `model.json`'s line covariance (36 numbers over both end
/// points) as an input line's (one 3x3 for each end): the mean of the two
/// end points' blocks. Any other length is left for [`cov_of`] to refuse.
fn end_point_cov(cov: Option<Vec<f64>>) -> Option<Vec<f64>> {
    match cov {
        Some(c) if c.len() == 36 => {
            Some((0..9).map(|i| (c[(i / 3) * 6 + i % 3] + c[(i / 3 + 3) * 6 + i % 3 + 3]) / 2.0).collect())
        }
        c => c,
    }
}

/// A path named inside the sequence, refused if it leaves the folder.
fn inside(root: &Path, from: &Path, field: &str, rel: &str) -> Result<PathBuf, SeqError> {
    let p = Path::new(rel);
    let leaves = p.is_absolute()
        || p.components().any(|c| matches!(c, Component::ParentDir | Component::RootDir | Component::Prefix(_)));
    if leaves || rel.is_empty() {
        return Err(SeqError::field(from, field, format!("path '{rel}' leaves the sequence folder")));
    }
    let full = root.join(p);
    // a symbolic link may still lead out
    if let (Ok(r), Ok(f)) = (root.canonicalize(), full.canonicalize()) {
        if !f.starts_with(&r) {
            return Err(SeqError::field(from, field, format!("path '{rel}' leads out of the sequence folder")));
        }
    }
    Ok(full)
}

/// The 1-based line of the `n`-th (0-based) occurrence of `needle` in `text`.
/// The line of `key = ...` inside `[section]` of a TOML text.
fn toml_key_line(text: &str, section: &str, key: &str) -> Option<usize> {
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if let Some(name) = t.strip_prefix('[').and_then(|r| r.split(']').next()) {
            current = name.trim().to_string();
        } else if current == section {
            if let Some(rest) = t.strip_prefix(key) {
                if rest.trim_start().starts_with('=') {
                    return Some(i + 1);
                }
            }
        }
    }
    None
}

fn line_of(text: &str, needle: &str, n: usize) -> Option<usize> {
    let pos = text.match_indices(needle).nth(n)?.0;
    Some(text[..pos].matches('\n').count() + 1)
}

fn cov_of(
    file: &Path,
    text: &str,
    id: &str,
    sigma: Option<f64>,
    cov: Option<Vec<f64>>,
) -> Result<Option<Mat3>, SeqError> {
    let line = line_of(text, &format!("\"{id}\""), 0).unwrap_or(1);
    match (sigma, cov) {
        (Some(_), Some(_)) => Err(SeqError::at(file, line, "sigma", format!("{id}: give sigma or cov, not both"))),
        (Some(s), None) => {
            if !(s.is_finite() && s >= 0.0) {
                return Err(SeqError::at(file, line, "sigma", format!("{id}: {s} must be finite and not negative")));
            }
            Ok((s > 0.0).then(|| Mat3::identity() * (s * s)))
        }
        (None, Some(c)) => {
            if c.len() != 9 || !c.iter().all(|v| v.is_finite()) {
                return Err(SeqError::at(
                    file,
                    line,
                    "cov",
                    format!("{id}: cov must be 9 finite numbers (row-major 3x3)"),
                ));
            }
            let m = Mat3::from_row_slice(&c);
            if (m - m.transpose()).norm() > 1e-9 * (1.0 + m.norm()) {
                return Err(SeqError::at(file, line, "cov", format!("{id}: cov is not symmetric")));
            }
            if m.symmetric_eigenvalues().iter().any(|e| *e < -1e-12 * (1.0 + m.norm())) {
                return Err(SeqError::at(file, line, "cov", format!("{id}: cov is not positive semi-definite")));
            }
            Ok(Some(m))
        }
        (None, None) => Ok(None),
    }
}

fn read_model(path: &Path) -> Result<Model, SeqError> {
    if crate::io::cad::is_cad(path) {
        return crate::io::cad::read(path);
    }
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
    let m: ModelJson = serde_json::from_str(&text).map_err(|e| SeqError::line(path, e.line(), e.to_string()))?;
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut check_id = |id: &str| -> Result<(), SeqError> {
        let n = seen.entry(id.to_string()).or_insert(0);
        *n += 1;
        if id.is_empty() {
            return Err(SeqError::line(path, line_of(&text, "\"id\": \"\"", 0).unwrap_or(1), "empty id"));
        }
        if *n > 1 {
            let line = line_of(&text, &format!("\"{id}\""), 1).unwrap_or(1);
            return Err(SeqError::at(
                path,
                line,
                "id",
                format!("duplicate id '{id}' (ids are unique across points and lines)"),
            ));
        }
        Ok(())
    };
    let exact_line_ends = match m.line_ends.as_deref() {
        None | Some("approximate") => false,
        Some("exact") => true,
        Some(other) => {
            let line = line_of(&text, "\"line_ends\"", 0).unwrap_or(1);
            return Err(SeqError::at(
                path,
                line,
                "line_ends",
                format!("'{other}': expected \"exact\" or \"approximate\""),
            ));
        }
    };
    let drawn_edges = match m.edges.as_deref() {
        None | Some("steps") => false,
        Some("drawn") => true,
        Some(other) => {
            let line = line_of(&text, "\"edges\"", 0).unwrap_or(1);
            return Err(SeqError::at(path, line, "edges", format!("'{other}': expected \"drawn\" or \"steps\"")));
        }
    };
    let mut model = Model { exact_line_ends, drawn_edges, ..Model::default() };
    let n_points = m.points.len();
    for (i, p) in m.points.into_iter().chain(m.keypoints).enumerate() {
        check_id(&p.id)?;
        let cov = cov_of(path, &text, &p.id, p.sigma, p.cov)?;
        if !p.descriptors.is_empty() {
            let ds = p.descriptors.iter().map(|d| Descriptor::from_hex(d)).collect::<Result<Vec<_>, _>>();
            let ds = ds.map_err(|e| {
                let line = line_of(&text, &format!("\"{}\"", p.id), 0).unwrap_or(1);
                SeqError::at(path, line, "descriptors", format!("point {}: {e}", p.id))
            })?;
            model.appearance.insert(p.id.clone(), ds);
        }
        let point =
            ModelPoint { id: p.id, xyz: Vec3::from(p.xyz), cov, status: Status::Model, n_views: 0, angle_deg: None };
        if i < n_points {
            model.points.push(point);
        } else {
            model.keypoints.push(point);
        }
    }
    for l in m.lines {
        check_id(&l.id)?;
        model_line(path, &text, l, &mut model)?;
    }
    for f in m.faces {
        check_id(&f.id)?;
        let face = crate::model::ModelFace { vertices: f.vertices.iter().map(|v| Vec3::from(*v)).collect(), id: f.id };
        if let Err(e) = face.check() {
            let line = line_of(&text, &format!("\"{}\"", face.id), 0).unwrap_or(1);
            return Err(SeqError::at(path, line, "vertices", format!("face {}: {e}", face.id)));
        }
        model.faces.push(face);
    }
    Ok(model)
}

/// A line of `model.json` (`text`, at `path`) into `model`: its
/// covariance, its end points apart, and its learned contrast, never 0.
fn model_line(path: &Path, text: &str, l: LineJson, model: &mut Model) -> Result<(), SeqError> {
    let at = || line_of(text, &format!("\"{}\"", l.id), 0).unwrap_or(1);
    let cov = cov_of(path, text, &l.id, l.sigma, end_point_cov(l.cov))?;
    if (Vec3::from(l.a) - Vec3::from(l.b)).norm() == 0.0 {
        return Err(SeqError::at(path, at(), "b", format!("line {}: end points coincide", l.id)));
    }
    if let Some(c) = l.contrast {
        if c == 0.0 {
            let why = format!("line {}: 0 (a learned contrast is signed, never 0)", l.id);
            return Err(SeqError::at(path, at(), "contrast", why));
        }
        model.contrast.insert(l.id.clone(), c);
    }
    model.lines.push(ModelLine {
        id: l.id,
        a: Vec3::from(l.a),
        b: Vec3::from(l.b),
        cov,
        cov6: None,
        status: Status::Model,
        n_views: 0,
    });
    Ok(())
}

fn unit_quaternion(row: &super::csv::Row, cols: [&str; 4]) -> Result<UnitQuaternion<f64>, SeqError> {
    let v = [row.f64(cols[0])?, row.f64(cols[1])?, row.f64(cols[2])?, row.f64(cols[3])?];
    let q = Quaternion::new(v[0], v[1], v[2], v[3]);
    let n = q.norm();
    if (n - 1.0).abs() > 1e-3 {
        return Err(row.err(cols[0], format!("quaternion norm {n:.6} is not 1")));
    }
    Ok(UnitQuaternion::new_normalize(q))
}

fn check_frame(row: &super::csv::Row, frame: usize, n_images: Option<usize>) -> Result<(), SeqError> {
    if let Some(n) = n_images {
        if frame >= n {
            return Err(row.err("frame", format!("frame {frame} but frames/ holds {n} images")));
        }
    }
    Ok(())
}

/// Reads and checks a whole sequence folder.
pub fn read_sequence(root: &Path) -> Result<Sequence, SeqError> {
    read(root, true)
}

/// Checks a whole sequence folder as [`read_sequence`] does, but keeps
/// `observations.csv` on disk, indexed by frame: the sequence's
/// `observations` stay empty until [`Sequence::load_frames`] reads a range
/// of frames' rows (a long run streams its frames in windows; memory does
/// not grow with their number).
pub fn open_sequence(root: &Path) -> Result<Sequence, SeqError> {
    read(root, false)
}

/// A sequence folder being read: its root, its `sequence.toml` (path,
/// text, parsed), and what the files read so far say of the frames.
struct Folder<'a> {
    root: &'a Path,
    toml_path: PathBuf,
    text: String,
    cfg: SequenceToml,
    /// The number of images in `frames/`, when the sequence has the folder.
    n_images: Option<usize>,
}

/// Per-frame intrinsics and lenses (`cameras.csv`).
type FrameCameras = (BTreeMap<usize, Intrinsics>, BTreeMap<usize, Lens>);

/// The frame keys of a per-frame file, for the count of frames.
fn frames_past<T>(rows: &BTreeMap<usize, T>) -> usize {
    rows.keys().next_back().map_or(0, |f| f + 1)
}

impl Folder<'_> {
    fn open(root: &Path) -> Result<Folder<'_>, SeqError> {
        let toml_path = root.join("sequence.toml");
        if !root.is_dir() {
            return Err(SeqError::file(root, "not a sequence folder (no such directory)"));
        }
        let text =
            std::fs::read_to_string(&toml_path).map_err(|e| SeqError::file(&toml_path, format!("cannot read: {e}")))?;
        let cfg: SequenceToml = toml::from_str(&text).map_err(|e| {
            let line = e.span().map(|s| text[..s.start].matches('\n').count() + 1);
            SeqError { file: toml_path.clone(), line, field: None, message: e.message().to_string() }
        })?;
        let folder = Folder { root, toml_path, text, cfg, n_images: None };
        if folder.cfg.format != FORMAT {
            let msg = format!("'{}' is not '{FORMAT}'", folder.cfg.format);
            return Err(SeqError::at(&folder.toml_path, folder.tline("format"), "format", msg));
        }
        Ok(folder)
    }

    /// The line of a key of `sequence.toml` (1 when not found).
    fn tline(&self, key: &str) -> usize {
        line_of(&self.text, key, 0).unwrap_or(1)
    }

    /// An error at a field of the `[camera]` section.
    fn camera_err(&self, f: &str, m: String) -> SeqError {
        let line = toml_key_line(&self.text, "camera", f).unwrap_or_else(|| self.tline("[camera]"));
        SeqError::at(&self.toml_path, line, &format!("camera.{f}"), m)
    }

    /// The `[camera]` section: intrinsics (focal lengths or fields of view)
    /// and the lens, each checked.
    fn camera(&self) -> Result<(Intrinsics, Lens), SeqError> {
        let c = &self.cfg.camera;
        let field_err = |f: &str, m: String| self.camera_err(f, m);
        for (name, v) in [
            ("width", Some(c.width)),
            ("height", Some(c.height)),
            ("fx", c.fx),
            ("fy", c.fy),
            ("fov_x_deg", c.fov_x_deg),
            ("fov_y_deg", c.fov_y_deg),
            ("cx", c.cx),
            ("cy", c.cy),
            ("skew", Some(c.skew)),
        ] {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Err(field_err(name, format!("{v} is not finite")));
                }
            }
        }
        if c.width <= 0.0 || c.height <= 0.0 {
            return Err(field_err("width", "width and height must be positive".into()));
        }
        let camera = match (c.fx, c.fy, c.fov_x_deg, c.fov_y_deg) {
            (Some(fx), Some(fy), None, None) => Intrinsics {
                width: c.width,
                height: c.height,
                fx,
                fy,
                cx: c.cx.unwrap_or(c.width / 2.0),
                cy: c.cy.unwrap_or(c.height / 2.0),
                skew: c.skew,
            },
            (None, None, Some(ax), Some(ay)) => {
                if !(ax > 0.0 && ax < 180.0 && ay > 0.0 && ay < 180.0) {
                    return Err(field_err("fov_x_deg", "fields of view must be between 0 and 180 degrees".into()));
                }
                let mut k = Intrinsics::from_fov(c.width, c.height, ax, ay);
                k.cx = c.cx.unwrap_or(k.cx);
                k.cy = c.cy.unwrap_or(k.cy);
                k.skew = c.skew;
                k
            }
            _ => return Err(field_err("fx", "give fx and fy, or fov_x_deg and fov_y_deg".into())),
        };
        camera.check().map_err(|m| field_err("fx", m.0))?;
        let model = match &c.model {
            Some(m) => m.parse::<LensModel>().map_err(|e| field_err("model", e.0))?,
            None => LensModel::Pinhole,
        };
        let given = [c.k1, c.k2, c.p1, c.p2, c.k3, c.k4, c.k5, c.k6];
        let named: Vec<(&str, f64)> =
            LENS_COEFFICIENTS.iter().zip(given).filter_map(|(n, v)| v.map(|v| (*n, v))).collect();
        let lens = Lens::new(model, &named).map_err(|e| {
            let bad = named.iter().find(|(n, v)| !model.coefficients().contains(n) || !v.is_finite());
            field_err(bad.map_or("model", |(n, _)| *n), e.0)
        })?;
        camera.check_lens(&lens).map_err(|e| field_err(if c.model.is_some() { "model" } else { "k1" }, e.0))?;
        Ok((camera, lens))
    }

    /// The images of `frames/` (or the folder `frames` names), sorted, each
    /// of the camera's size; sets `n_images` when there is a folder.
    fn frames(&mut self, camera: &Intrinsics) -> Result<Vec<PathBuf>, SeqError> {
        let mut frames = Vec::new();
        let frames_dir = match &self.cfg.frames {
            Some(rel) => Some(inside(self.root, &self.toml_path, "frames", rel)?),
            None => Some(self.root.join("frames")).filter(|p| p.is_dir()),
        };
        if let Some(dir) = &frames_dir {
            let entries = std::fs::read_dir(dir)
                .map_err(|e| SeqError::file(dir, format!("cannot list the frames folder: {e}")))?;
            for e in entries {
                let p = e.map_err(|e| SeqError::file(dir, e.to_string()))?.path();
                let ext = p.extension().and_then(|x| x.to_str()).map(|x| x.to_ascii_lowercase());
                if matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg" | "pgm")) {
                    frames.push(p);
                }
            }
            frames.sort();
            for p in &frames {
                let dims = image::ImageReader::open(p)
                    .and_then(|r| r.with_guessed_format())
                    .map_err(|e| SeqError::file(p, format!("unreadable image: {e}")))?
                    .into_dimensions()
                    .map_err(|e| SeqError::file(p, format!("unreadable image: {e}")))?;
                if dims.0 as f64 != camera.width || dims.1 as f64 != camera.height {
                    return Err(SeqError::file(
                        p,
                        format!("image is {}x{}, the camera says {}x{}", dims.0, dims.1, camera.width, camera.height),
                    ));
                }
            }
        }
        self.n_images = (!frames.is_empty() || frames_dir.is_some()).then_some(frames.len());
        Ok(frames)
    }

    /// The model file, in the sequence's units (`model_units` scaled).
    fn model(&self) -> Result<Model, SeqError> {
        let model_path =
            inside(self.root, &self.toml_path, "model", self.cfg.model.as_deref().unwrap_or("model.json"))?;
        let mut model = read_model(&model_path)?;
        if let Some(mu) = self.cfg.model_units.as_deref() {
            let bad = |what: &str, u: &str| {
                let known = crate::model::UNITS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ");
                SeqError::field(&self.toml_path, what, format!("'{u}' is not a length unit this reads ({known})"))
            };
            let units = self.cfg.units.as_deref().unwrap_or_default();
            let from = crate::model::meters_per(mu).ok_or_else(|| bad("model_units", mu))?;
            let to = crate::model::meters_per(units).ok_or_else(|| bad("units", units))?;
            model.scale(from / to);
        }
        Ok(model)
    }

    /// An optional file: named in sequence.toml (then it must exist) or by its default name.
    fn named(&self, field: &str, given: &Option<String>, default: &str) -> Result<Option<PathBuf>, SeqError> {
        match given {
            Some(rel) => {
                let p = inside(self.root, &self.toml_path, field, rel)?;
                if !p.exists() {
                    return Err(SeqError::field(&self.toml_path, field, format!("'{rel}' does not exist")));
                }
                Ok(Some(p))
            }
            None => Ok(Some(self.root.join(default)).filter(|p| p.exists())),
        }
    }

    /// `cameras.csv`: per-frame intrinsics, and lenses when it has lens columns.
    fn cameras(&self, camera: &Intrinsics, lens: &Lens) -> Result<FrameCameras, SeqError> {
        let (mut cameras, mut lenses) = (BTreeMap::new(), BTreeMap::new());
        let Some(p) = self.named("cameras", &self.cfg.cameras, "cameras.csv")? else { return Ok((cameras, lenses)) };
        let mut optional = vec!["skew", "model"];
        optional.extend(LENS_COEFFICIENTS);
        let csv = Csv::read(&p, &["frame", "fx", "fy", "cx", "cy"], &optional)?;
        let lens_columns = csv.has("model") || LENS_COEFFICIENTS.iter().any(|c| csv.has(c));
        for row in csv.iter() {
            let frame = row.index("frame")?;
            check_frame(&row, frame, self.n_images)?;
            let k = Intrinsics {
                width: camera.width,
                height: camera.height,
                fx: row.positive("fx")?,
                fy: row.positive("fy")?,
                cx: row.f64("cx")?,
                cy: row.f64("cy")?,
                skew: row.opt_f64("skew")?.unwrap_or(0.0),
            };
            k.check().map_err(|m| row.err("fx", m))?;
            if lens_columns {
                let l = row_lens(&row, lens)?;
                k.check_lens(&l).map_err(|e| row.err("model", e))?;
                lenses.insert(frame, l);
            } else {
                k.check_lens(lens).map_err(|e| row.err("fx", format!("with the [camera] lens: {e}")))?;
            }
            if cameras.insert(frame, k).is_some() {
                return Err(row.err("frame", format!("frame {frame} is listed twice")));
            }
        }
        Ok((cameras, lenses))
    }

    /// `priors.csv`: per-frame prior poses and their sigmas.
    fn priors(&self) -> Result<BTreeMap<usize, PriorRecord>, SeqError> {
        let mut priors = BTreeMap::new();
        let Some(p) = self.named("priors", &self.cfg.priors, "priors.csv")? else { return Ok(priors) };
        let cols =
            ["frame", "qw", "qx", "qy", "qz", "cx", "cy", "cz", "sigma_rot_deg", "sigma_cx", "sigma_cy", "sigma_cz"];
        let csv = Csv::read(&p, &cols, &[])?;
        for row in csv.iter() {
            let frame = row.index("frame")?;
            check_frame(&row, frame, self.n_images)?;
            let q = unit_quaternion(&row, ["qw", "qx", "qy", "qz"])?;
            let c = Vec3::new(row.f64("cx")?, row.f64("cy")?, row.f64("cz")?);
            let s = row.positive("sigma_rot_deg")?;
            let rec = PriorRecord {
                pose: Pose::from_center(q, &c),
                sigma_rot_deg: [s; 3],
                sigma_center: [row.positive("sigma_cx")?, row.positive("sigma_cy")?, row.positive("sigma_cz")?],
            };
            if priors.insert(frame, rec).is_some() {
                return Err(row.err("frame", format!("frame {frame} is listed twice")));
            }
        }
        Ok(priors)
    }

    /// `ground_truth.csv`: per-frame poses, by translation or by center.
    fn ground_truth(&self) -> Result<BTreeMap<usize, Pose>, SeqError> {
        let mut ground_truth = BTreeMap::new();
        let Some(p) = self.named("ground_truth", &self.cfg.ground_truth, "ground_truth.csv")? else {
            return Ok(ground_truth);
        };
        let head = std::fs::read_to_string(&p).unwrap_or_default();
        let centers = head.lines().next().is_some_and(|h| h.split(',').any(|c| c.trim() == "cx"));
        let tcols = if centers { ["cx", "cy", "cz"] } else { ["tx", "ty", "tz"] };
        let req = ["frame", "qw", "qx", "qy", "qz", tcols[0], tcols[1], tcols[2]];
        let csv = Csv::read(&p, &req, &[])?;
        for row in csv.iter() {
            let frame = row.index("frame")?;
            check_frame(&row, frame, self.n_images)?;
            let q = unit_quaternion(&row, ["qw", "qx", "qy", "qz"])?;
            let v = Vec3::new(row.f64(tcols[0])?, row.f64(tcols[1])?, row.f64(tcols[2])?);
            let pose = if centers { Pose::from_center(q, &v) } else { Pose::new(q, v) };
            if ground_truth.insert(frame, pose).is_some() {
                return Err(row.err("frame", format!("frame {frame} is listed twice")));
            }
        }
        Ok(ground_truth)
    }

    /// `ground_truth_points.csv`: the held-out truth of tracked points.
    fn ground_truth_points(&self) -> Result<BTreeMap<String, Vec3>, SeqError> {
        let mut points = BTreeMap::new();
        let given = &self.cfg.ground_truth_points;
        let Some(p) = self.named("ground_truth_points", given, "ground_truth_points.csv")? else { return Ok(points) };
        let csv = Csv::read(&p, &["id", "x", "y", "z"], &[])?;
        for row in csv.iter() {
            let id = row.text("id")?.to_string();
            let xyz = Vec3::new(row.f64("x")?, row.f64("y")?, row.f64("z")?);
            if points.insert(id.clone(), xyz).is_some() {
                return Err(row.err("id", format!("'{id}' is listed twice")));
            }
        }
        Ok(points)
    }

    /// `ground_truth_lines.csv`: the held-out truth of tracked lines.
    fn ground_truth_lines(&self) -> Result<BTreeMap<String, (Vec3, Vec3)>, SeqError> {
        let mut lines = BTreeMap::new();
        let given = &self.cfg.ground_truth_lines;
        let Some(p) = self.named("ground_truth_lines", given, "ground_truth_lines.csv")? else { return Ok(lines) };
        let csv = Csv::read(&p, &["id", "ax", "ay", "az", "bx", "by", "bz"], &[])?;
        for row in csv.iter() {
            let id = row.text("id")?.to_string();
            let a = Vec3::new(row.f64("ax")?, row.f64("ay")?, row.f64("az")?);
            let b = Vec3::new(row.f64("bx")?, row.f64("by")?, row.f64("bz")?);
            if (b - a).norm() <= 1e-12 * (1.0 + a.norm()) {
                return Err(row.err("bx", format!("'{id}': the two points coincide")));
            }
            if lines.insert(id.clone(), (a, b)).is_some() {
                return Err(row.err("id", format!("'{id}' is listed twice")));
            }
        }
        Ok(lines)
    }
}

/// A `cameras.csv` row's lens: a row without a model keeps the [camera]
/// section's; an empty coefficient is 0, a non-zero one the model lacks is
/// an error.
fn row_lens(row: &super::csv::Row, camera_lens: &Lens) -> Result<Lens, SeqError> {
    let model = match row.str("model").trim() {
        "" => camera_lens.model,
        m => m.parse::<LensModel>().map_err(|e| row.err("model", e))?,
    };
    let mut named = Vec::new();
    for c in LENS_COEFFICIENTS {
        let Some(v) = row.opt_f64(c)? else { continue };
        if model.coefficients().contains(&c) {
            named.push((c, v));
        } else if v != 0.0 {
            let msg = format!(
                "lens model {} has no coefficient {c} (it has: {})",
                model.name(),
                model.coefficients().join(", ")
            );
            return Err(row.err(c, msg));
        }
    }
    Lens::new(model, &named).map_err(|e| row.err("model", e))
}

fn read(root: &Path, keep: bool) -> Result<Sequence, SeqError> {
    let mut folder = Folder::open(root)?;
    let (camera, lens) = folder.camera()?;
    let pixel_sigma = folder.cfg.noise.as_ref().map(|n| n.pixel_sigma).unwrap_or(1.0);
    if !(pixel_sigma.is_finite() && pixel_sigma > 0.0) {
        let line = folder.tline("pixel_sigma");
        return Err(SeqError::at(&folder.toml_path, line, "noise.pixel_sigma", "must be positive and finite"));
    }
    let frames = folder.frames(&camera)?;
    let n_images = folder.n_images;
    let model = folder.model()?;
    let toml_path = folder.toml_path.clone();
    // observations.csv
    let given = folder.cfg.observations.as_deref();
    let obs_path = inside(root, &toml_path, "observations", given.unwrap_or("observations.csv"))?;
    let (mut observations, mut observation_file) = (Vec::new(), None);
    if obs_path.exists() || given.is_some() {
        let scan = scan_observations(&obs_path, &model, n_images, keep)?;
        observations = scan.observations;
        observation_file = Some(scan.file);
    } else if frames.is_empty() {
        return Err(SeqError::file(&obs_path, "missing: a sequence without frames needs observations.csv"));
    }
    let (cameras, lenses) = folder.cameras(&camera, &lens)?;
    let priors = folder.priors()?;
    let ground_truth = folder.ground_truth()?;
    let ground_truth_points = folder.ground_truth_points()?;
    let ground_truth_lines = folder.ground_truth_lines()?;
    let observed = observation_file.as_ref().and_then(|f| f.runs.last()).map(|r| r.frame + 1).unwrap_or(0);
    let last_frame = observed.max(frames_past(&cameras)).max(frames_past(&priors)).max(frames_past(&ground_truth));
    let n_frames = n_images.unwrap_or(last_frame);
    if let Some((f, pose)) =
        priors.iter().next().map(|(f, p)| (*f, p.pose)).or(ground_truth.iter().next().map(|(f, g)| (*f, *g)))
    {
        check_scale(&toml_path, &model, &camera, f, &pose, folder.cfg.model_units.is_some())?;
    }
    let cfg = folder.cfg;
    Ok(Sequence {
        root: root.to_path_buf(),
        name: cfg
            .name
            .unwrap_or_else(|| root.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()),
        units: cfg.units.unwrap_or_default(),
        camera,
        lens,
        pixel_sigma,
        model,
        observations,
        observation_file: if keep { None } else { observation_file.map(std::sync::Arc::new) },
        frames,
        n_frames,
        cameras,
        lenses,
        priors,
        ground_truth,
        ground_truth_points,
        ground_truth_lines,
    })
}

/// Units that disagree by a large factor show at the first known pose
/// (prior or ground truth): a model in m read into a sequence in mm images
/// as a speck, under 2 px across; a closed object far too large puts the
/// camera inside it, every face turned away. Either is named, with the
/// field that sets the units. A model far too large with the camera
/// outside it cannot be told from a building seen close up, nor one
/// around the camera from a room seen from inside: those pass.
fn check_scale(
    toml_path: &Path,
    model: &Model,
    camera: &Intrinsics,
    frame: usize,
    pose: &crate::geometry::Pose,
    converted: bool,
) -> Result<(), SeqError> {
    let xs: Vec<Vec3> = model
        .points
        .iter()
        .map(|p| p.xyz)
        .chain(model.lines.iter().flat_map(|l| [l.a, l.b]))
        .chain(model.faces.iter().flat_map(|f| f.vertices.iter().copied()))
        .collect();
    if xs.is_empty() {
        return Ok(());
    }
    let lo = xs.iter().fold(Vec3::repeat(f64::INFINITY), |a, x| a.inf(x));
    let hi = xs.iter().fold(Vec3::repeat(f64::NEG_INFINITY), |a, x| a.sup(x));
    let (extent, depth) = ((hi - lo).norm(), pose.transform(&((lo + hi) / 2.0)).z);
    let px = camera.fx.max(camera.fy) * extent / depth;
    // inside a closed object (the box around the camera, every face turned
    // away from it): an object in mm around a camera placed in m
    let c = pose.center();
    let inside = (0..3).all(|i| lo[i] < c[i] && c[i] < hi[i])
        && !model.faces.is_empty()
        && model.faces.iter().all(|f| {
            let m = f.vertices.iter().sum::<Vec3>() / f.vertices.len() as f64;
            f.normal().is_none_or(|n| n.dot(&(c - m)) <= 0.0)
        });
    if inside {
        let hint = if converted { "is model_units right?" } else { "is the model in other units (set model_units)?" };
        return Err(SeqError::field(
            toml_path,
            if converted { "model_units" } else { "units" },
            format!("frame {frame}'s known pose puts the camera inside the model ({extent:.3e} across, every face turned away): {hint}"),
        ));
    }
    if depth > 0.0 && extent > 0.0 && px < 2.0 {
        let hint = if converted { "is model_units right?" } else { "is the model in other units (set model_units)?" };
        return Err(SeqError::field(
            toml_path,
            if converted { "model_units" } else { "units" },
            format!(
                "the model is {extent:.3e} across and frame {frame}'s known pose puts it {depth:.3e} away: it would image {px:.2} px across; {hint}"
            ),
        ));
    }
    Ok(())
}

const OBSERVATION_COLUMNS: [&str; 7] = ["frame", "kind", "id", "u", "v", "u2", "v2"];

/// One row of `observations.csv`, parsed (the checks against the model and
/// the frames are [`scan_observations`]').
fn parse_observation(row: &Row, head: &Head) -> Result<Observation, SeqError> {
    let frame = row.index("frame")?;
    let id = row.text("id")?.to_string();
    let kind = row.text("kind")?;
    let (u, v) = (row.f64("u")?, row.f64("v")?);
    let measurement = match kind {
        "point" => {
            if !row.str("u2").is_empty() || !row.str("v2").is_empty() {
                return Err(row.err("u2", "a point row leaves u2 and v2 empty"));
            }
            Measurement::Point(Vec2::new(u, v))
        }
        "line" => {
            let (u2, v2) = (row.f64("u2")?, row.f64("v2")?);
            if (u2 - u).hypot(v2 - v) < 1e-9 {
                return Err(row.err("u2", "the segment has zero length"));
            }
            Measurement::Line(Segment::new(Vec2::new(u, v), Vec2::new(u2, v2)))
        }
        other => return Err(row.err("kind", format!("'{other}' is not 'point' or 'line'"))),
    };
    let sigma = if head.has("sigma") && !row.str("sigma").is_empty() { Some(row.positive("sigma")?) } else { None };
    Ok(Observation { frame, id, measurement, sigma })
}

struct Scan {
    /// Sorted by frame, then as in the file (empty unless kept).
    observations: Vec<Observation>,
    file: ObservationFile,
}

/// Reads `observations.csv` a line at a time, checks every row (the
/// frame, the kind against the model, a point seen twice in a frame),
/// and indexes the rows by frame; keeps the observations when `keep`.
/// A file in frame order (as waymark writes it) is checked with one
/// frame's ids at a time; one out of order is checked again with all.
fn scan_observations(path: &Path, model: &Model, n_images: Option<usize>, keep: bool) -> Result<Scan, SeqError> {
    let mut in_order = true;
    'pass: loop {
        let mut lines = CsvLines::open(path, &OBSERVATION_COLUMNS, &["sigma"])?;
        let head = lines.head.clone();
        let (mut seen, mut observations, mut runs) = (HashSet::new(), Vec::new(), Vec::<ObservationRun>::new());
        let mut rows = 0;
        while let Some(raw) = lines.next_row()? {
            let row = head.row(raw.line, &raw.fields);
            let o = parse_observation(&row, &head)?;
            check_frame(&row, o.frame, n_images)?;
            match (model.find(&o.id), &o.measurement) {
                (Some(crate::model::Landmark::Line(_)), Measurement::Point(_)) => {
                    return Err(row.err("kind", format!("'{}' is a model line, the row says point", o.id)))
                }
                (Some(crate::model::Landmark::Point(_)), Measurement::Line(_)) => {
                    return Err(row.err("kind", format!("'{}' is a model point, the row says line", o.id)))
                }
                _ => {}
            }
            if let Some(last) = runs.last() {
                if in_order && o.frame < last.frame {
                    in_order = false;
                    continue 'pass;
                }
                if in_order && o.frame > last.frame {
                    seen.clear();
                }
            }
            // Several fragments of one model line may be seen in a frame; a
            // point is seen once.
            if matches!(o.measurement, Measurement::Point(_)) && !seen.insert((o.frame, o.id.clone())) {
                return Err(row.err("id", format!("'{}' is observed twice in frame {}", o.id, o.frame)));
            }
            match runs.last_mut() {
                Some(r) if r.frame == o.frame => r.rows += 1,
                _ => runs.push(ObservationRun { frame: o.frame, offset: raw.offset, line: raw.line, rows: 1 }),
            }
            rows += 1;
            if keep {
                observations.push(o);
            }
        }
        observations.sort_by_key(|o| o.frame);
        runs.sort_by_key(|r| (r.frame, r.offset));
        return Ok(Scan { observations, file: ObservationFile { head, runs, rows } });
    }
}

impl ObservationFile {
    /// The rows of the frames in `frames`, sorted by frame, then as in the file.
    pub fn load(&self, frames: std::ops::Range<usize>) -> Result<Vec<Observation>, SeqError> {
        let lo = self.runs.partition_point(|r| r.frame < frames.start);
        let hi = self.runs.partition_point(|r| r.frame < frames.end);
        let mut out = Vec::new();
        for run in &self.runs[lo..hi] {
            let mut lines = CsvLines::resume(&self.head, run.offset, run.line)?;
            for _ in 0..run.rows {
                let Some(raw) = lines.next_row()? else {
                    return Err(SeqError::file(&self.head.path, "changed while it was read (fewer rows than checked)"));
                };
                out.push(parse_observation(&self.head.row(raw.line, &raw.fields), &self.head)?);
            }
        }
        Ok(out)
    }
}
