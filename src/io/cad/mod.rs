//! CAD models in: ViSP's `.cao` (the model file of its model-based
//! trackers), Wavefront `.obj`, `.ply` (ASCII or binary) and VRML 2.0
//! `.wrl` (`IndexedFaceSet`s, as ViSP writes them) meshes read into
//! a [`Model`] of corners, edges and faces, with the edges' ends exact
//! (`"line_ends": "exact"`). `sequence.toml` may name such a file as its
//! model, read at run time, and `waymark import cad FILE --out MODEL.json`
//! writes it in the sequence format. A mesh's edges are its feature edges
//! (see `from_mesh`), as CAD viewers draw them; a `.cao` names its own.
//!
//! The `.cao` format (version `V1`), as ViSP's `vpMbTracker::loadCAOModel`
//! reads it, `#` starting a comment to the end of its line:
//!
//! ```text
//! V1
//! load("part.cao", t=[0.1, 0, 0], tu=[0, 0, 90deg])   # includes, any number, nested
//! 8                   # points, then one "x y z" a line
//! ...
//! 0                   # lines, then "i j" (point indices) a line
//! 0                   # faces from lines: "n l_1 .. l_n" (line indices)
//! 6                   # faces from points: "n p_1 .. p_n" (point indices)
//! 4 0 1 2 3
//! ...
//! 0                   # cylinders (refused by name until supported)
//! 0                   # circles (likewise)
//! ```
//!
//! Indices are the file's own (an included part's count from its own 0).
//! An include's `t` (translation) and `tu` (rotation vector, radians, or
//! degrees with `deg`) place the part: a point `x` of it is `R(tu) x + t`
//! in the including file's frame. A line or face may end in `name=...`
//! (its id) and ViSP's level-of-detail settings (`useLod=`,
//! `minLineLengthThreshold=`, `minPolygonAreaThreshold=`), which are read
//! and not used. A face's points run counter-clockwise seen from outside.
//!
//! The model: every point (`p0`, `p1`, ... in reading order, includes
//! first), every line and every face side once (`l0`, ... or its name), and
//! the faces (`f0`, ... or their names).

use crate::error::SeqError;
use crate::geometry::{Mat3, Vec3};
use crate::model::{Model, ModelFace, ModelLine, ModelPoint, Status};
use std::path::{Path, PathBuf};

mod vrml;

/// Whether `path` names a CAD file this module reads (by its extension).
pub fn is_cad(path: &Path) -> bool {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    matches!(ext.as_deref(), Some("cao" | "obj" | "ply" | "wrl"))
}

/// Reads a CAD file into a model: `.cao` as written, `.obj`, `.ply` and
/// VRML `.wrl` meshes through their feature edges (`from_mesh`).
pub fn read(path: &Path) -> Result<Model, SeqError> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    match ext.as_str() {
        "obj" => Ok(from_mesh(read_obj(path)?, path)?.into_model()),
        "ply" => Ok(from_mesh(read_ply(path)?, path)?.into_model()),
        "wrl" => Ok(from_mesh(vrml::read(path)?, path)?.into_model()),
        _ => Ok(read_cao(path, &mut Vec::new())?.into_model()),
    }
}

/// A polygon mesh: vertices and faces of vertex indices.
#[derive(Default)]
struct Mesh {
    vertices: Vec<Vec3>,
    faces: Vec<Vec<usize>>,
}

/// A Wavefront `.obj` (every object and group, polygons as given), through `tobj`.
fn read_obj(path: &Path) -> Result<Mesh, SeqError> {
    let opts = tobj::LoadOptions { single_index: false, triangulate: false, ignore_points: true, ignore_lines: true };
    let text = std::fs::read(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
    let (models, _) = tobj::load_obj_buf(&mut std::io::BufReader::new(text.as_slice()), &opts, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| SeqError::file(path, format!("not a readable .obj: {e}")))?;
    let mut mesh = Mesh::default();
    for m in models {
        let off = mesh.vertices.len();
        let p = &m.mesh.positions;
        mesh.vertices.extend((0..p.len() / 3).map(|i| Vec3::new(p[3 * i], p[3 * i + 1], p[3 * i + 2])));
        let arities: Vec<usize> = if m.mesh.face_arities.is_empty() {
            vec![3; m.mesh.indices.len() / 3]
        } else {
            m.mesh.face_arities.iter().map(|&a| a as usize).collect()
        };
        let mut at = 0;
        for a in arities {
            mesh.faces.push(m.mesh.indices[at..at + a].iter().map(|&i| i as usize + off).collect());
            at += a;
        }
    }
    Ok(mesh)
}

/// A `.ply` mesh, ASCII or binary (its `vertex` x, y, z and `face`
/// `vertex_indices` or `vertex_index`), through `ply-rs-bw`.
fn read_ply(path: &Path) -> Result<Mesh, SeqError> {
    use ply_rs_bw::ply::Property;
    let f = std::fs::File::open(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let ply = parser
        .read_ply(&mut std::io::BufReader::new(f))
        .map_err(|e| SeqError::file(path, format!("not a readable .ply: {e}")))?;
    let num = |p: Option<&Property>| -> Option<f64> {
        Some(match p? {
            Property::Float(x) => f64::from(*x),
            Property::Double(x) => *x,
            Property::Int(x) => f64::from(*x),
            Property::UInt(x) => f64::from(*x),
            Property::Short(x) => f64::from(*x),
            Property::UShort(x) => f64::from(*x),
            Property::Char(x) => f64::from(*x),
            Property::UChar(x) => f64::from(*x),
            _ => return None,
        })
    };
    let mut mesh = Mesh::default();
    for (k, v) in ply.payload.get("vertex").map(Vec::as_slice).unwrap_or_default().iter().enumerate() {
        let (x, y, z) = (num(v.get("x")), num(v.get("y")), num(v.get("z")));
        let (Some(x), Some(y), Some(z)) = (x, y, z) else {
            return Err(SeqError::field(path, "vertex", format!("vertex {k} has no numeric x, y and z")));
        };
        mesh.vertices.push(Vec3::new(x, y, z));
    }
    for (k, f) in ply.payload.get("face").map(Vec::as_slice).unwrap_or_default().iter().enumerate() {
        let list = f.get("vertex_indices").or_else(|| f.get("vertex_index"));
        let idx: Option<Vec<i64>> = match list {
            Some(Property::ListInt(v)) => Some(v.iter().map(|&i| i64::from(i)).collect()),
            Some(Property::ListUInt(v)) => Some(v.iter().map(|&i| i64::from(i)).collect()),
            Some(Property::ListShort(v)) => Some(v.iter().map(|&i| i64::from(i)).collect()),
            Some(Property::ListUShort(v)) => Some(v.iter().map(|&i| i64::from(i)).collect()),
            Some(Property::ListChar(v)) => Some(v.iter().map(|&i| i64::from(i)).collect()),
            Some(Property::ListUChar(v)) => Some(v.iter().map(|&i| i64::from(i)).collect()),
            _ => None,
        };
        let idx = idx.ok_or_else(|| SeqError::field(path, "face", format!("face {k} has no vertex_indices list")))?;
        mesh.faces.push(idx.into_iter().map(|i| i.max(-1) as usize).collect());
    }
    if mesh.faces.is_empty() {
        return Err(SeqError::field(path, "face", "no faces (a point cloud has no edges)"));
    }
    Ok(mesh)
}

/// The dihedral angle over which a mesh edge is a feature edge (an edge of
/// the object, not of its triangulation), as CAD viewers draw them.
pub const FEATURE_ANGLE_DEG: f64 = 30.0;

/// A mesh's model: its faces as they are (welded: vertices closer than 1e-9
/// of the mesh's size are one), its lines the feature edges (a dihedral
/// angle over [`FEATURE_ANGLE_DEG`], or a boundary or non-manifold edge)
/// with collinear pieces merged, its points the corners where three or more
/// feature edges meet.
fn from_mesh(mesh: Mesh, path: &Path) -> Result<Part, SeqError> {
    let n = mesh.vertices.len();
    if let Some(k) = mesh.vertices.iter().position(|v| !v.iter().all(|x| x.is_finite())) {
        return Err(SeqError::field(path, "vertex", format!("vertex {k} is not finite")));
    }
    // weld
    let lo = mesh.vertices.iter().fold(Vec3::repeat(f64::INFINITY), |a, v| a.inf(v));
    let hi = mesh.vertices.iter().fold(Vec3::repeat(f64::NEG_INFINITY), |a, v| a.sup(v));
    let q = 1e-9 * (hi - lo).norm().max(f64::MIN_POSITIVE);
    let mut welded: std::collections::HashMap<[i64; 3], usize> = std::collections::HashMap::new();
    let mut points: Vec<Vec3> = Vec::new();
    let mut map = vec![0; n];
    for (i, v) in mesh.vertices.iter().enumerate() {
        let key = [(v.x / q).round() as i64, (v.y / q).round() as i64, (v.z / q).round() as i64];
        map[i] = *welded.entry(key).or_insert_with(|| {
            points.push(*v);
            points.len() - 1
        });
    }
    let mut faces: Vec<Vec<usize>> = Vec::new();
    for (k, f) in mesh.faces.iter().enumerate() {
        if let Some(&bad) = f.iter().find(|&&i| i >= n) {
            return Err(SeqError::field(path, "face", format!("face {k}: vertex {bad} of {n}")));
        }
        let mut g: Vec<usize> = f.iter().map(|&i| map[i]).collect();
        g.dedup();
        while g.len() > 1 && g.first() == g.last() {
            g.pop();
        }
        let face = ModelFace { id: String::new(), vertices: g.iter().map(|&i| points[i]).collect() };
        if g.len() >= 3 && face.normal().is_some() {
            faces.push(g);
        }
    }
    let (lines, at) = feature_lines(&points, &faces);
    let corners: Vec<usize> = (0..points.len()).filter(|&v| at[v].len() >= 3).collect();
    // the model's points are the corners; lines and faces keep their coordinates
    let mut part = Part { points: corners.iter().map(|&v| points[v]).collect(), ..Part::default() };
    let mut index: std::collections::HashMap<usize, usize> = corners.iter().enumerate().map(|(k, &v)| (v, k)).collect();
    let mut place = |v: usize, part: &mut Part| -> usize {
        *index.entry(v).or_insert_with(|| {
            part.points.push(points[v]);
            part.points.len() - 1
        })
    };
    let n_corners = part.points.len();
    for (e, name) in lines {
        let (a, b) = (place(e[0], &mut part), place(e[1], &mut part));
        part.lines.push(([a, b], name));
    }
    for f in faces {
        let g: Vec<usize> = f.iter().map(|&v| place(v, &mut part)).collect();
        part.faces.push((g, None));
    }
    part.corners = Some(n_corners);
    Ok(part)
}

/// An edge between two vertices, with its name when the file gives one.
type NamedEdge = ([usize; 2], Option<String>);

/// The mesh's feature edges (dihedral angle over [`FEATURE_ANGLE_DEG`], or
/// a boundary or non-manifold edge) as lines, collinear pieces merged
/// through vertices of exactly two feature edges; and each vertex's
/// feature edges (a corner has three or more).
fn feature_lines(points: &[Vec3], faces: &[Vec<usize>]) -> (Vec<NamedEdge>, Vec<Vec<usize>>) {
    let normal =
        |f: &[usize]| ModelFace { id: String::new(), vertices: f.iter().map(|&i| points[i]).collect() }.normal();
    let normals: Vec<Vec3> = faces.iter().map(|f| normal(f).unwrap_or_else(Vec3::zeros)).collect();
    // each undirected edge's faces
    let mut edge_faces: std::collections::BTreeMap<[usize; 2], Vec<usize>> = std::collections::BTreeMap::new();
    for (k, f) in faces.iter().enumerate() {
        for i in 0..f.len() {
            let (a, b) = (f[i], f[(i + 1) % f.len()]);
            edge_faces.entry([a.min(b), a.max(b)]).or_default().push(k);
        }
    }
    let cos_feature = FEATURE_ANGLE_DEG.to_radians().cos();
    let feature: Vec<[usize; 2]> = edge_faces
        .iter()
        .filter(|(_, fs)| fs.len() != 2 || normals[fs[0]].dot(&normals[fs[1]]) < cos_feature)
        .map(|(e, _)| *e)
        .collect();
    // merge collinear pieces through vertices of exactly two feature edges
    let mut at: Vec<Vec<usize>> = vec![Vec::new(); points.len()];
    for (k, e) in feature.iter().enumerate() {
        at[e[0]].push(k);
        at[e[1]].push(k);
    }
    let straight = |v: usize| -> Option<[usize; 2]> {
        let [e1, e2] = at[v].as_slice() else { return None };
        let other = |e: usize| if feature[e][0] == v { feature[e][1] } else { feature[e][0] };
        let (d1, d2) = ((points[other(*e1)] - points[v]).normalize(), (points[other(*e2)] - points[v]).normalize());
        (d1.dot(&d2) < -1.0 + 1e-9).then_some([*e1, *e2])
    };
    let mut used = vec![false; feature.len()];
    let mut lines: Vec<NamedEdge> = Vec::new();
    for k in 0..feature.len() {
        if used[k] {
            continue;
        }
        used[k] = true;
        let mut ends = feature[k];
        for end in ends.iter_mut() {
            let mut e = k;
            loop {
                let v = *end;
                let Some(pair) = straight(v) else { break };
                let next = if pair[0] == e { pair[1] } else { pair[0] };
                if used[next] {
                    break;
                }
                used[next] = true;
                *end = if feature[next][0] == v { feature[next][1] } else { feature[next][0] };
                e = next;
            }
        }
        lines.push((ends, None));
    }
    (lines, at)
}

/// `waymark import cad FILE --out MODEL.json`: the model written in the
/// sequence format (whole); returns the one-line report.
pub fn import(file: &Path, out: &Path) -> Result<String, crate::Error> {
    let model = read(file)?;
    let json = serde_json::to_string_pretty(&model.to_input_json()).map_err(|e| crate::Error::io(out, e))?;
    crate::io::write_atomic(out, json.as_bytes())?;
    Ok(format!(
        "wrote {}: {} points, {} lines, {} faces from {}",
        out.display(),
        model.points.len(),
        model.lines.len(),
        model.faces.len(),
        file.display()
    ))
}

/// Includes nested deeper than this are refused (a cycle is caught first).
const MAX_DEPTH: usize = 16;

/// A file's geometry, its includes merged in, indices its own.
#[derive(Default)]
struct Part {
    points: Vec<Vec3>,
    /// For a mesh: its first `n` points are the model's (the corners); the
    /// rest are vertices of its lines and faces only.
    corners: Option<usize>,
    /// Point index pairs and the line's name.
    lines: Vec<([usize; 2], Option<String>)>,
    /// Point index loops and the face's name.
    faces: Vec<(Vec<usize>, Option<String>)>,
}

impl Part {
    /// Appends `other` placed by `(r, t)`.
    fn merge(&mut self, other: Part, r: &Mat3, t: &Vec3) {
        let off = self.points.len();
        self.points.extend(other.points.iter().map(|p| r * p + t));
        self.lines.extend(other.lines.into_iter().map(|([a, b], n)| ([a + off, b + off], n)));
        self.faces.extend(other.faces.into_iter().map(|(f, n)| (f.into_iter().map(|i| i + off).collect(), n)));
    }

    fn into_model(self) -> Model {
        let mut model = Model { exact_line_ends: true, ..Model::default() };
        for (i, p) in self.points.iter().take(self.corners.unwrap_or(usize::MAX)).enumerate() {
            model.points.push(ModelPoint {
                id: format!("p{i}"),
                xyz: *p,
                cov: None,
                status: Status::Model,
                n_views: 0,
                angle_deg: None,
            });
        }
        // every edge once, undirected: the lines', then the faces' sides
        let mut edges: Vec<([usize; 2], Option<String>)> = Vec::new();
        let mut add = |e: [usize; 2], name: Option<String>| {
            let key = [e[0].min(e[1]), e[0].max(e[1])];
            if !edges.iter().any(|(k, _)| *k == key) {
                edges.push((key, name));
            }
        };
        for (e, n) in &self.lines {
            add(*e, n.clone());
        }
        // (a mesh's lines are its feature edges, not its triangles' sides)
        for (f, _) in self.faces.iter().filter(|_| self.corners.is_none()) {
            for k in 0..f.len() {
                add([f[k], f[(k + 1) % f.len()]], None);
            }
        }
        for (k, ([a, b], name)) in edges.into_iter().enumerate() {
            model.lines.push(ModelLine {
                id: name.unwrap_or_else(|| format!("l{k}")),
                a: self.points[a],
                b: self.points[b],
                cov: None,
                cov6: None,
                status: Status::Model,
                n_views: 0,
            });
        }
        for (k, (f, name)) in self.faces.into_iter().enumerate() {
            model.faces.push(ModelFace {
                id: name.unwrap_or_else(|| format!("f{k}")),
                vertices: f.iter().map(|&i| self.points[i]).collect(),
            });
        }
        model
    }
}

/// The lines of a file that hold something: (line number, text without its comment).
struct Lines<'a> {
    path: &'a Path,
    rows: Vec<(usize, String)>,
    at: usize,
}

impl Lines<'_> {
    fn next(&mut self, what: &str) -> Result<(usize, String), SeqError> {
        let r = self.rows.get(self.at).cloned().ok_or_else(|| {
            let last = self.rows.last().map_or(1, |r| r.0);
            SeqError::at(self.path, last, what, format!("the file ends before its {what}"))
        })?;
        self.at += 1;
        Ok(r)
    }

    fn peek(&self) -> Option<&(usize, String)> {
        self.rows.get(self.at)
    }

    /// A section's count: one whole number alone on its line.
    fn count(&mut self, what: &str) -> Result<usize, SeqError> {
        let (n, text) = self.next(what)?;
        let t: Vec<&str> = text.split_whitespace().collect();
        match t.as_slice() {
            [c] => c.parse().map_err(|_| SeqError::at(self.path, n, what, format!("'{c}' is not a count"))),
            _ => Err(SeqError::at(self.path, n, what, format!("'{text}': expected the number of {what}"))),
        }
    }
}

fn read_cao(path: &Path, stack: &mut Vec<PathBuf>) -> Result<Part, SeqError> {
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
    let canonical = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    if stack.contains(&canonical) {
        return Err(SeqError::file(path, "includes itself (a load() cycle)"));
    }
    if stack.len() >= MAX_DEPTH {
        return Err(SeqError::file(path, format!("load() nested deeper than {MAX_DEPTH}")));
    }
    stack.push(canonical);
    let rows = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim().to_string()))
        .filter(|(_, l)| !l.is_empty())
        .collect();
    let mut lines = Lines { path, rows, at: 0 };
    let mut part = Part::default();
    if lines.peek().is_some_and(|(_, l)| l.eq_ignore_ascii_case("v1")) {
        lines.at += 1;
    }
    while let Some((n, l)) = lines.peek().cloned() {
        if !l.starts_with("load") {
            break;
        }
        lines.at += 1;
        let (file, r, t) = parse_load(path, n, &l)?;
        let inc = path.parent().unwrap_or(Path::new(".")).join(&file);
        let sub = read_cao(&inc, stack).map_err(|e| match e.line {
            // an include that cannot be opened is named where it is included
            None if !inc.is_file() => SeqError::at(path, n, "load", format!("{}: not found", inc.display())),
            _ => e,
        })?;
        part.merge(sub, &r, &t);
    }
    let own = read_body(&mut lines)?;
    part.merge(own, &Mat3::identity(), &Vec3::zeros());
    if let Some((n, l)) = lines.peek() {
        return Err(SeqError::line(path, *n, format!("'{l}' after the circles: the file should end there")));
    }
    stack.pop();
    Ok(part)
}

/// Points, lines, faces (from lines, from points), cylinders and circles.
fn read_body(lines: &mut Lines) -> Result<Part, SeqError> {
    let path = lines.path;
    let mut part = Part::default();
    let np = lines.count("points")?;
    for k in 0..np {
        let (n, l) = lines.next("points")?;
        let t: Vec<&str> = l.split_whitespace().collect();
        let xyz: Vec<f64> = t.iter().filter_map(|s| s.parse().ok()).collect();
        if t.len() != 3 || xyz.len() != 3 || !xyz.iter().all(|x| x.is_finite()) {
            return Err(SeqError::at(path, n, "points", format!("point {k}: '{l}' is not three finite numbers")));
        }
        part.points.push(Vec3::new(xyz[0], xyz[1], xyz[2]));
    }
    let point = |n: usize, s: &str, what: &str| -> Result<usize, SeqError> {
        let i: usize = s.parse().map_err(|_| SeqError::at(path, n, what, format!("'{s}' is not an index")))?;
        if i >= np {
            return Err(SeqError::at(path, n, what, format!("point {i} of {np} (indices count from 0)")));
        }
        Ok(i)
    };
    let nl = lines.count("lines")?;
    for _ in 0..nl {
        let (n, l) = lines.next("lines")?;
        let (idx, name) = split_params(path, n, &l, "lines")?;
        if idx.len() != 2 {
            return Err(SeqError::at(path, n, "lines", format!("'{l}': a line is two point indices")));
        }
        let e = [point(n, idx[0], "lines")?, point(n, idx[1], "lines")?];
        if e[0] == e[1] || part.points[e[0]] == part.points[e[1]] {
            return Err(SeqError::at(path, n, "lines", format!("'{l}': the line's end points coincide")));
        }
        part.lines.push((e, name));
    }
    let nfl = lines.count("faces from lines")?;
    for _ in 0..nfl {
        let (n, l) = lines.next("faces from lines")?;
        let (idx, name) = split_params(path, n, &l, "faces from lines")?;
        let sides = counted(path, n, &idx, "faces from lines")?;
        let mut ls = Vec::new();
        for s in sides {
            let i: usize =
                s.parse().map_err(|_| SeqError::at(path, n, "faces from lines", format!("'{s}' is not an index")))?;
            let e = part.lines.get(i).map(|l| l.0).ok_or_else(|| {
                SeqError::at(path, n, "faces from lines", format!("line {i} of {nl} (indices count from 0)"))
            })?;
            ls.push(e);
        }
        let face = chain(&ls).ok_or_else(|| {
            SeqError::at(path, n, "faces from lines", format!("'{l}': its lines do not close one loop"))
        })?;
        part.faces.push((face, name));
    }
    let nfp = lines.count("faces from points")?;
    for _ in 0..nfp {
        let (n, l) = lines.next("faces from points")?;
        let (idx, name) = split_params(path, n, &l, "faces from points")?;
        let vs = counted(path, n, &idx, "faces from points")?;
        let face: Vec<usize> = vs.iter().map(|s| point(n, s, "faces from points")).collect::<Result<_, _>>()?;
        part.faces.push((face, name));
    }
    for (k, (f, _)) in part.faces.iter().enumerate() {
        let face = ModelFace { id: String::new(), vertices: f.iter().map(|&i| part.points[i]).collect() };
        if let Err(e) = face.check() {
            return Err(SeqError::field(path, "faces", format!("face {k}: {e}")));
        }
    }
    // the sections ViSP added later may be missing from an older file
    for what in ["cylinders", "circles"] {
        if lines.peek().is_none() {
            break;
        }
        let (n, _) = lines.peek().cloned().unwrap_or_default();
        let c = lines.count(what)?;
        if c > 0 {
            return Err(SeqError::at(
                path,
                n,
                what,
                format!("{c} {what}: not supported yet (points, lines and faces are)"),
            ));
        }
    }
    Ok(part)
}

/// `n i_1 .. i_n`: the n indices, checked against the count.
fn counted<'s>(path: &Path, n: usize, idx: &[&'s str], what: &str) -> Result<Vec<&'s str>, SeqError> {
    let c: usize = idx
        .first()
        .and_then(|c| c.parse().ok())
        .ok_or_else(|| SeqError::at(path, n, what, "expected the number of indices first"))?;
    if idx.len() != c + 1 {
        return Err(SeqError::at(path, n, what, format!("{c} indices announced, {} given", idx.len() - 1)));
    }
    if c < 3 {
        return Err(SeqError::at(path, n, what, format!("{c} sides: a face needs at least 3")));
    }
    Ok(idx[1..].to_vec())
}

/// A line's tokens and its `name=` (ViSP's level-of-detail settings read and dropped).
fn split_params<'s>(path: &Path, n: usize, l: &'s str, what: &str) -> Result<(Vec<&'s str>, Option<String>), SeqError> {
    let (mut idx, mut name) = (Vec::new(), None);
    for t in l.split_whitespace() {
        match t.split_once('=') {
            None => idx.push(t),
            Some(("name", v)) => name = Some(v.trim_matches('"').to_string()),
            Some(("useLod" | "minLineLengthThreshold" | "minPolygonAreaThreshold", _)) => {}
            Some((k, _)) => return Err(SeqError::at(path, n, what, format!("unknown parameter '{k}'"))),
        }
    }
    Ok((idx, name))
}

/// The loop of point indices that the undirected `lines` close, in order.
fn chain(lines: &[[usize; 2]]) -> Option<Vec<usize>> {
    let mut left: Vec<[usize; 2]> = lines.to_vec();
    let first = left.remove(0);
    let mut face = vec![first[0], first[1]];
    while !left.is_empty() {
        let end = *face.last()?;
        let k = left.iter().position(|e| e[0] == end || e[1] == end)?;
        let e = left.remove(k);
        let next = if e[0] == end { e[1] } else { e[0] };
        if left.is_empty() {
            return (next == face[0]).then_some(face);
        }
        face.push(next);
    }
    None
}

/// `load("file", t=[x, y, z], tu=[a, b, c])`: the file and its placement
/// (`t` and `tu` optional, each three numbers apart by commas, semicolons or
/// spaces; `tu` in radians, or degrees with `deg`).
fn parse_load(path: &Path, n: usize, l: &str) -> Result<(String, Mat3, Vec3), SeqError> {
    let err = |m: String| SeqError::at(path, n, "load", m);
    let inner = l
        .strip_prefix("load")
        .map(str::trim)
        .and_then(|s| s.strip_prefix('('))
        .and_then(|s| s.trim_end().strip_suffix(')'))
        .ok_or_else(|| err(format!("'{l}': expected load(\"file.cao\", t=[..], tu=[..])")))?;
    let mut q = inner.splitn(3, '"');
    let (before, file, rest) = (q.next().unwrap_or(""), q.next(), q.next());
    let (Some(file), Some(rest), true) = (file, rest, before.trim().is_empty()) else {
        return Err(err(format!("'{l}': the file name is not quoted")));
    };
    let mut t = Vec3::zeros();
    let mut r = Mat3::identity();
    let mut rest = rest.trim().trim_start_matches(',').trim();
    while !rest.is_empty() {
        let (key, after) = rest.split_once('=').ok_or_else(|| err(format!("'{rest}': expected t=[..] or tu=[..]")))?;
        let after = after.trim_start();
        let body = after.strip_prefix('[').and_then(|a| a.split_once(']'));
        let Some((nums, tail)) = body else {
            return Err(err(format!("{}: expected [three numbers]", key.trim())));
        };
        let key = key.trim();
        let angles = key == "tu";
        let v = numbers(nums, angles).ok_or_else(|| err(format!("{key}=[{nums}]: expected three finite numbers")))?;
        match key {
            "t" => t = v,
            "tu" => r = *nalgebra::Rotation3::new(v).matrix(),
            _ => return Err(err(format!("unknown parameter '{key}' (t and tu are known)"))),
        }
        rest = tail.trim().trim_start_matches(',').trim();
    }
    Ok((file.to_string(), r, t))
}

/// Three numbers apart by commas, semicolons or spaces; with `angles`, each
/// may end in `deg` (degrees) or `rad`.
fn numbers(s: &str, angles: bool) -> Option<Vec3> {
    let v: Vec<f64> = s
        .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| match (angles, t.strip_suffix("deg"), t.strip_suffix("rad")) {
            (true, Some(d), _) => d.trim().parse::<f64>().ok().map(f64::to_radians),
            (true, _, Some(r)) => r.trim().parse().ok(),
            _ => t.parse().ok(),
        })
        .collect::<Option<_>>()?;
    (v.len() == 3 && v.iter().all(|x| x.is_finite())).then(|| Vec3::new(v[0], v[1], v[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    const CUBE: &str = "V1\n8\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n0\n0\n\
        6\n4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7\n0\n0\n";

    /// A unit cube by its faces: 8 corners, 12 edges (each side of two faces
    /// once), 6 faces whose normals point away from its center.
    #[test]
    fn a_cube_of_faces_has_its_corners_edges_and_outward_normals() {
        let dir = tempfile::tempdir().unwrap();
        let m = read(&write(dir.path(), "cube.cao", CUBE)).unwrap();
        assert_eq!((m.points.len(), m.lines.len(), m.faces.len()), (8, 12, 6));
        assert!(m.exact_line_ends);
        let center = Vec3::new(0.5, 0.5, 0.5);
        for f in &m.faces {
            let c = f.vertices.iter().sum::<Vec3>() / 4.0;
            let n = f.normal().unwrap();
            assert!((n.dot(&(c - center).normalize()) - 1.0).abs() < 1e-12, "{}: normal {n:?}", f.id);
        }
        for l in &m.lines {
            assert!(((l.a - l.b).norm() - 1.0).abs() < 1e-12, "{} is not an edge", l.id);
        }
    }

    /// Two cubes included with their transforms, one nested in an include
    /// and rotated in degrees, one in radians: the corners are where the
    /// transforms put them, composed.
    #[test]
    fn nested_loads_place_their_parts() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "cube.cao", CUBE);
        // inner: the cube turned 90 degrees about z, then moved 10 along x
        write(dir.path(), "inner.cao", "V1\nload(\"cube.cao\", t=[10, 0, 0], tu=[0, 0, 90deg])\n0\n0\n0\n0\n");
        let top = write(
            dir.path(),
            "top.cao",
            "V1\n# two parts\nload(\"inner.cao\", t=[0; 0; 5], tu=[0 0 0])\nload(\"cube.cao\", tu=[3.141592653589793, 0, 0])\n\
             1\n7 7 7\n0\n0\n0\n",
        );
        let m = read(&top).unwrap();
        assert_eq!((m.points.len(), m.lines.len(), m.faces.len()), (17, 24, 12));
        // the cube's corner (1, 0, 0) turned 90 degrees about z is (0, 1, 0),
        // then (10, 1, 0) in inner, then (10, 1, 5) in top
        assert!((m.points[1].xyz - Vec3::new(10.0, 1.0, 5.0)).norm() < 1e-12, "{:?}", m.points[1].xyz);
        // the second part: (0, 1, 1) turned 180 degrees about x is (0, -1, -1)
        assert!((m.points[8 + 7].xyz - Vec3::new(0.0, -1.0, -1.0)).norm() < 1e-12, "{:?}", m.points[15].xyz);
        assert_eq!(m.points[16].xyz, Vec3::new(7.0, 7.0, 7.0));
        for f in &m.faces {
            f.check().unwrap();
        }
    }

    /// Faces given by their lines close into the same loops as by points.
    #[test]
    fn faces_from_lines_are_chained() {
        let dir = tempfile::tempdir().unwrap();
        let text = "V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4\n0 1\n2 1\n2 3 name=top\n3 0\n1\n4 0 2 1 3\n0\n0\n0\n";
        let m = read(&write(dir.path(), "sq.cao", text)).unwrap();
        assert_eq!((m.lines.len(), m.faces.len()), (4, 1));
        assert_eq!(m.lines[2].id, "top");
        assert_eq!(m.faces[0].normal().unwrap(), Vec3::new(0.0, 0.0, 1.0));
    }

    /// The unit cube's corners and its 12 triangles (two per face, split
    /// along a diagonal), counter-clockwise from outside.
    fn cube_triangles() -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
        let v = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [1.0, 1.0, 1.0],
            [0.0, 1.0, 1.0],
        ];
        let quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]];
        let t = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        (v, t)
    }

    /// The cube as a model: 8 corners and 12 edges, each edge a unit side.
    fn assert_cube(m: &Model, what: &str) {
        assert_eq!((m.points.len(), m.lines.len()), (8, 12), "{what}");
        for l in &m.lines {
            assert!(((l.a - l.b).norm() - 1.0).abs() < 1e-9, "{what}: {} is not a side", l.id);
        }
        let mut corners: Vec<[i64; 3]> =
            m.points.iter().map(|p| [p.xyz.x as i64, p.xyz.y as i64, p.xyz.z as i64]).collect();
        corners.sort();
        corners.dedup();
        assert_eq!(corners.len(), 8, "{what}: the corners are not the cube's");
    }

    /// A triangulated cube as .obj (one vertex list, and the same with every
    /// triangle's vertices apart, welded on reading), as ASCII .ply and as
    /// binary .ply: its 12 edges (the diagonals lie between coplanar
    /// triangles) and 8 corners, the faces its 12 triangles.
    #[test]
    fn a_triangulated_cube_gives_its_edges_and_corners() {
        let dir = tempfile::tempdir().unwrap();
        let (v, t) = cube_triangles();
        let mut obj = String::new();
        for p in &v {
            obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
        }
        for f in &t {
            obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        let m = read(&write(dir.path(), "cube.obj", &obj)).unwrap();
        assert_cube(&m, "obj");
        assert_eq!(m.faces.len(), 12);
        // the same triangles, each with its own three vertices
        let mut soup = String::new();
        for (k, f) in t.iter().enumerate() {
            for &i in f {
                soup += &format!("v {} {} {}\n", v[i][0], v[i][1], v[i][2]);
            }
            soup += &format!("f {} {} {}\n", 3 * k + 1, 3 * k + 2, 3 * k + 3);
        }
        assert_cube(&read(&write(dir.path(), "soup.obj", &soup)).unwrap(), "obj, unwelded");
        let header = |format: &str| {
            format!(
                "ply\nformat {format} 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n\
                 element face 12\nproperty list uchar int vertex_indices\nend_header\n"
            )
        };
        let mut ascii = header("ascii");
        for p in &v {
            ascii += &format!("{} {} {}\n", p[0], p[1], p[2]);
        }
        for f in &t {
            ascii += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
        }
        assert_cube(&read(&write(dir.path(), "cube.ply", &ascii)).unwrap(), "ascii ply");
        let mut bin = header("binary_little_endian").into_bytes();
        for p in &v {
            for x in p {
                bin.extend((*x as f32).to_le_bytes());
            }
        }
        for f in &t {
            bin.push(3);
            for &i in f {
                bin.extend((i as i32).to_le_bytes());
            }
        }
        let path = dir.path().join("binary.ply");
        std::fs::write(&path, bin).unwrap();
        let b = read(&path).unwrap();
        assert_cube(&b, "binary ply");
        // the same edges (the readers number vertices in their own orders)
        let edges = |m: &Model| {
            let mut e: Vec<[[i64; 3]; 2]> = m
                .lines
                .iter()
                .map(|l| {
                    let (a, b) = ([l.a.x, l.a.y, l.a.z].map(|x| x as i64), [l.b.x, l.b.y, l.b.z].map(|x| x as i64));
                    [a.min(b), a.max(b)]
                })
                .collect();
            e.sort();
            e
        };
        assert_eq!(edges(&b), edges(&m), "binary ply and obj give other edges");
    }

    /// Edges cut into pieces (a face split in two quads, its sides through
    /// the cut's end points) are merged back: still 12 edges and 8 corners.
    #[test]
    fn collinear_pieces_are_one_edge() {
        let dir = tempfile::tempdir().unwrap();
        // the cube with its top (z = 1) split at x = 0.5: two extra vertices,
        // which also cut the front and back faces' top sides
        let v = ["0 0 0", "1 0 0", "1 1 0", "0 1 0", "0 0 1", "1 0 1", "1 1 1", "0 1 1", "0.5 0 1", "0.5 1 1"];
        let faces = ["1 4 3 2", "5 9 10 8", "9 6 7 10", "1 2 6 9 5", "2 3 7 6", "3 4 8 10 7", "4 1 5 8"];
        let mut obj = String::new();
        for p in v {
            obj += &format!("v {p}\n");
        }
        for f in faces {
            obj += &format!("f {f}\n");
        }
        let m = read(&write(dir.path(), "split.obj", &obj)).unwrap();
        assert_cube(&m, "split top");
    }

    /// The unit cube as a VRML 2.0 file: quads in one IndexedFaceSet, under
    /// `transform` (a Transform's fields, or none), `ccw` as given.
    fn cube_wrl(transform: &str, ccw: &str) -> String {
        let quads = "0,3,2,1,-1, 4,5,6,7,-1, 0,1,5,4,-1, 1,2,6,5,-1, 2,3,7,6,-1, 3,0,4,7,-1";
        let points = "0 0 0, 1 0 0, 1 1 0, 0 1 0, 0 0 1, 1 0 1, 1 1 1, 0 1 1";
        let shape = format!(
            "Shape {{ appearance Appearance {{ material Material {{ diffuseColor 0.8 0.8 0.8 }} }}\n\
             geometry DEF cube IndexedFaceSet {{ solid TRUE {ccw}\n coord DEF c Coordinate {{ point [ {points} ] }}\n\
             coordIndex [ {quads} ] }} }}"
        );
        format!("#VRML V2.0 utf8\n# a cube\nDEF g Group {{ children [\n Transform {{ {transform} children [ {shape} ] }}\n] }}\n")
    }

    /// VRML as ViSP writes it: the cube's 12 edges and 8 corners, normals
    /// out; a Transform's scale, rotation and translation place it (T R S,
    /// VRML's order: a corner where the composed transform puts it); `ccw
    /// FALSE` faces are turned round so that normals still point out.
    #[test]
    fn a_vrml_cube_and_its_transforms() {
        let dir = tempfile::tempdir().unwrap();
        let outward = |m: &Model, center: Vec3| {
            m.faces.iter().all(|f| {
                let c = f.vertices.iter().sum::<Vec3>() / f.vertices.len() as f64;
                f.normal().unwrap().dot(&(c - center).normalize()) > 0.999
            })
        };
        let m = read(&write(dir.path(), "cube.wrl", &cube_wrl("", ""))).unwrap();
        assert_cube(&m, "wrl");
        assert_eq!(m.faces.len(), 6);
        assert!(outward(&m, Vec3::repeat(0.5)));
        // given clockwise and said so: the same outward normals
        let mut cw = cube_wrl("", "ccw FALSE");
        cw = cw.replace(
            "0,3,2,1,-1, 4,5,6,7,-1, 0,1,5,4,-1, 1,2,6,5,-1, 2,3,7,6,-1, 3,0,4,7,-1",
            "1,2,3,0,-1, 7,6,5,4,-1, 4,5,1,0,-1, 5,6,2,1,-1, 6,7,3,2,-1, 7,4,0,3,-1",
        );
        let m = read(&write(dir.path(), "cw.wrl", &cw)).unwrap();
        assert!(outward(&m, Vec3::repeat(0.5)), "ccw FALSE");
        // scale 2, a quarter turn about z, then 10 along x: corner (1, 0, 0)
        // goes to (10, 2, 0), the center to (9, 1, 1)
        let t = "translation 10 0 0 rotation 0 0 1 1.5707963267948966 scale 2 2 2";
        let m = read(&write(dir.path(), "placed.wrl", &cube_wrl(t, ""))).unwrap();
        assert!(m.points.iter().any(|p| (p.xyz - Vec3::new(10.0, 2.0, 0.0)).norm() < 1e-12), "{:?}", m.points);
        assert!(outward(&m, Vec3::new(9.0, 1.0, 1.0)));
        assert!(m.lines.iter().all(|l| ((l.a - l.b).norm() - 2.0).abs() < 1e-12), "sides of 2");
        // mirrored in x: the cube at x in [-1, 0], its faces still facing out
        let m = read(&write(dir.path(), "mirror.wrl", &cube_wrl("scale -1 1 1", ""))).unwrap();
        assert!(outward(&m, Vec3::new(-0.5, 0.5, 0.5)), "a mirroring scale");
        // nested past 64 nodes: named, no stack overflow
        let deep = format!("#VRML V2.0 utf8\n{}{}\n", "Group { children [ ".repeat(200), "] } ".repeat(200));
        let e = read(&write(dir.path(), "deep.wrl", &deep)).unwrap_err().to_string();
        assert!(e.contains("deep.wrl") && e.contains("nested deeper than 64"), "{e}");
        // damaged: named with the file, line and field
        let cases: &[(String, &str, &[&str])] = &[
            ("#VRML V1.0 ascii\n".into(), "v1.wrl", &[":1", "not a VRML 2.0 file"]),
            (
                cube_wrl("", "").replace("1,2,6,5", "1,2,9,5"),
                "range.wrl",
                &[":7", "field 'coordIndex'", "9 is not a point of the 8"],
            ),
            (cube_wrl("", "").replace("0 1 1 ]", "0 1 ]"), "triples.wrl", &["field 'point'", "23 numbers"]),
            (cube_wrl("center 1 0 0", ""), "center.wrl", &[":4", "field 'center'", "not supported"]),
            (cube_wrl("", "").replace("coord DEF c Coordinate", "coord USE c #"), "use.wrl", &["field 'coord'", "USE"]),
            (
                cube_wrl("", "").replace("0 0 0, 1 0 0", "0 0 0, 1 x 0"),
                "nan.wrl",
                &[":6", "field 'point'", "'x' is not a finite number"],
            ),
            ("#VRML V2.0 utf8\nGroup { children [ ] }\n".into(), "empty.wrl", &["no IndexedFaceSet"]),
            (
                "#VRML V2.0 utf8\nGroup { children [ Shape { geometry IndexedFaceSet { coordIndex [ 0 1 2 -1 ]\n"
                    .into(),
                "cut.wrl",
                &[":2", "the file ends here"],
            ),
        ];
        for (text, name, expect) in cases {
            let msg = read(&write(dir.path(), name, text)).unwrap_err().to_string();
            assert!(msg.contains(name), "{name}: {msg}");
            for e in *expect {
                assert!(msg.contains(e), "{name}: '{msg}' lacks '{e}'");
            }
        }
    }

    /// Damaged files name the file, the line and what is wrong.
    #[test]
    fn damaged_cao_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let cases: &[(&str, &str, &[&str])] = &[
            ("V1\n2\n0 0 0\n1 x 0\n", "bad_point.cao", &[":4", "field 'points'", "point 1"]),
            ("V1\n2\n0 0 0\n1 0 0\n1\n0 2\n", "bad_index.cao", &[":6", "field 'lines'", "point 2 of 2"]),
            ("V1\n3\n0 0 0\n1 0 0\n2 0 0\n0\n0\n1\n3 0 1 2\n0\n0\n", "flat.cao", &["field 'faces'", "no area"]),
            ("V1\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 1\n0\n0\n1\n4 0 1 2 3\n0\n0\n", "warped.cao", &["not planar"]),
            ("V1\n1\n0 0 0\n0\n0\n0\n1\n0 0 0 1\n", "cyl.cao", &[":7", "field 'cylinders'", "not supported"]),
            ("V1\n1\n0 0 0\n0\n0\n0\n0\n2\n", "circ.cao", &[":8", "field 'circles'", "2 circles"]),
            ("V1\nload(\"nowhere.cao\")\n0\n0\n0\n0\n", "missing.cao", &[":2", "field 'load'", "not found"]),
            ("V1\nload(\"loop.cao\")\n0\n0\n0\n0\n", "loop.cao", &["loop.cao", "includes itself"]),
            ("V1\nload(\"x.cao\", s=[1,2,3])\n0\n0\n0\n0\n", "param.cao", &[":2", "unknown parameter 's'"]),
            ("V1\n2\n0 0 0\n", "short.cao", &[":3", "ends before its points"]),
            ("V1\n1\n0 0 0\n0\n0\n1\n4 0 0 0\n", "count.cao", &[":7", "4 indices announced, 3 given"]),
            ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n", "novertex.ply", &["field 'vertex'", "no numeric x, y and z"]),
            ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n", "cloud.ply", &["field 'face'", "no faces"]),
            ("v 0 0 0\nv 1 0 0\nf 1 2 3\n", "bad.obj", &["not a readable .obj"]),
            ("not a ply at all\n", "garbage.ply", &["not a readable .ply"]),
        ];
        for (text, name, expect) in cases {
            let msg = read(&write(dir.path(), name, text)).unwrap_err().to_string();
            assert!(msg.contains(name), "{name}: {msg}");
            for e in *expect {
                assert!(msg.contains(e), "{name}: '{msg}' lacks '{e}'");
            }
        }
    }
}
