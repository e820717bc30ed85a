//! COLMAP sparse models in and out: `waymark import colmap` reads a
//! reconstruction (text `cameras.txt`, `images.txt`, `points3D.txt`, or the
//! binary `.bin` files) into a sequence; `waymark export colmap` writes a
//! run's poses and model as a text model that COLMAP and pycolmap open.
//!
//! Pixels: COLMAP puts the center of the top-left pixel at (0.5, 0.5);
//! waymark (as OpenCV) at (0, 0). Coordinates and principal points are
//! shifted by 0.5 px each way. Poses are world to camera in both.

use crate::error::{Error, Invalid, Result, SeqError};
use crate::geometry::{Intrinsics, Lens, LensModel, Pose, Vec2, Vec3};
use crate::io::sequence::{Measurement, Observation, Sequence};
use crate::model::{Model, ModelPoint, Status};
use nalgebra::{Quaternion, UnitQuaternion};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One COLMAP camera, as intrinsics in waymark's pixel convention.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub id: u64,
    pub intrinsics: Intrinsics,
    pub lens: Lens,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub id: u64,
    pub camera: u64,
    pub name: String,
    /// World to camera.
    pub pose: Pose,
    /// 2D points (waymark's pixel convention) and their 3D point, if any.
    pub points: Vec<(Vec2, Option<u64>)>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub id: u64,
    pub xyz: Vec3,
    /// Mean reprojection error, pixels.
    pub error: f64,
    /// (image id, index of the 2D point in it).
    pub track: Vec<(u64, usize)>,
}

/// A sparse reconstruction; images in name order (the sequence's frame order).
#[derive(Clone, Debug, Default)]
pub struct Reconstruction {
    pub cameras: BTreeMap<u64, Camera>,
    pub images: Vec<Image>,
    pub points: BTreeMap<u64, Point>,
}

/// COLMAP's camera models as intrinsics and a lens (spec: "Camera
/// models"; COLMAP's distortion parameters are OpenCV's, in OpenCV's
/// order). COLMAP's pixel centers are at +0.5.
fn intrinsics(model: &str, width: f64, height: f64, p: &[f64]) -> Result<(Intrinsics, Lens), Invalid> {
    let Some((lens_model, n)) = colmap_lens(model) else {
        return Err(Invalid(format!(
            "camera model {model} has no waymark lens (it takes SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, \
             OPENCV, FULL_OPENCV and OPENCV_FISHEYE)"
        )));
    };
    if p.len() != n {
        return Err(Invalid(format!("{model} with {} parameters (it has {n})", p.len())));
    }
    // one focal length (f, cx, cy, ...) or two (fx, fy, cx, cy, ...)
    let simple = matches!(model, "SIMPLE_PINHOLE" | "SIMPLE_RADIAL" | "RADIAL");
    let (fx, fy, cx, cy, rest) =
        if simple { (p[0], p[0], p[1], p[2], &p[3..]) } else { (p[0], p[1], p[2], p[3], &p[4..]) };
    let k = Intrinsics::new(width, height, fx, fy, cx - 0.5, cy - 0.5);
    k.check()?;
    let named: Vec<(&str, f64)> = lens_model.coefficients().iter().copied().zip(rest.iter().copied()).collect();
    let lens = Lens::new(lens_model, &named)?;
    k.check_lens(&lens)?;
    Ok((k, lens))
}

/// A COLMAP camera model's lens model and parameter count.
fn colmap_lens(model: &str) -> Option<(LensModel, usize)> {
    Some(match model {
        "SIMPLE_PINHOLE" => (LensModel::Pinhole, 3),
        "PINHOLE" => (LensModel::Pinhole, 4),
        "SIMPLE_RADIAL" => (LensModel::SimpleRadial, 4),
        "RADIAL" => (LensModel::Radial, 5),
        "OPENCV" => (LensModel::Opencv, 8),
        "FULL_OPENCV" => (LensModel::FullOpencv, 12),
        "OPENCV_FISHEYE" => (LensModel::OpencvFisheye, 8),
        _ => return None,
    })
}

/// The COLMAP camera line's model and parameters of intrinsics and a lens
/// (the inverse of `intrinsics`): PINHOLE for a pinhole, otherwise the
/// lens' own model, with `fx, fy` where COLMAP's model has them (the one-
/// focal models take `fx = fy`; with `fx != fy` a SIMPLE_RADIAL or RADIAL
/// lens is written as OPENCV, whose coefficients extend it exactly).
pub fn camera_params(k: &Intrinsics, lens: &Lens) -> (&'static str, Vec<f64>) {
    let (cx, cy) = (k.cx + 0.5, k.cy + 0.5);
    let c = |n: &str| lens.model.coefficients().iter().position(|x| *x == n).map_or(0.0, |i| lens.values()[i]);
    let two = vec![k.fx, k.fy, cx, cy];
    match lens.model {
        _ if lens.is_pinhole() => ("PINHOLE", two),
        LensModel::SimpleRadial if k.fx == k.fy => ("SIMPLE_RADIAL", vec![k.fx, cx, cy, c("k1")]),
        LensModel::Radial if k.fx == k.fy => ("RADIAL", vec![k.fx, cx, cy, c("k1"), c("k2")]),
        LensModel::SimpleRadial | LensModel::Radial | LensModel::Opencv | LensModel::Pinhole => {
            ("OPENCV", [two, vec![c("k1"), c("k2"), c("p1"), c("p2")]].concat())
        }
        LensModel::FullOpencv => (
            "FULL_OPENCV",
            [two, ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"].iter().map(|n| c(n)).collect()].concat(),
        ),
        LensModel::OpencvFisheye => ("OPENCV_FISHEYE", [two, vec![c("k1"), c("k2"), c("k3"), c("k4")]].concat()),
    }
}

fn pose(q: [f64; 4], t: [f64; 3]) -> Result<Pose, Invalid> {
    let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
    let n = quat.norm();
    if !(n.is_finite() && (n - 1.0).abs() < 1e-3) || t.iter().any(|v| !v.is_finite()) {
        return Err(Invalid(format!("pose ({q:?}, {t:?}) is not a unit quaternion and a finite translation")));
    }
    Ok(Pose::new(UnitQuaternion::from_quaternion(quat), Vec3::new(t[0], t[1], t[2])))
}

/// Reads a model folder: the text files when `cameras.txt` is there, else the binary ones.
pub fn read(dir: &Path) -> Result<Reconstruction, SeqError> {
    if dir.join("cameras.txt").exists() {
        read_text(dir)
    } else if dir.join("cameras.bin").exists() {
        read_binary(dir)
    } else {
        Err(SeqError::file(dir, "no COLMAP model (cameras.txt, images.txt, points3D.txt or their .bin)"))
    }
}

/// The data lines of a text file, with their line numbers.
fn text_lines(path: &Path) -> Result<Vec<(usize, Vec<String>)>, SeqError> {
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, e.to_string()))?;
    Ok(text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with('#'))
        .map(|(i, l)| (i + 1, l.split_whitespace().map(String::from).collect()))
        .collect())
}

fn parse<T: std::str::FromStr>(path: &Path, line: usize, field: &str, t: Option<&String>) -> Result<T, SeqError> {
    let t = t.ok_or_else(|| SeqError::at(path, line, field, "missing"))?;
    t.parse().map_err(|_| SeqError::at(path, line, field, format!("'{t}' is not a number")))
}

fn read_text(dir: &Path) -> Result<Reconstruction, SeqError> {
    let mut rec = Reconstruction::default();
    let path = dir.join("cameras.txt");
    for (n, f) in text_lines(&path)?.into_iter().filter(|(_, f)| !f.is_empty()) {
        let id: u64 = parse(&path, n, "CAMERA_ID", f.first())?;
        let model = f.get(1).ok_or_else(|| SeqError::at(&path, n, "MODEL", "missing"))?;
        let w: f64 = parse(&path, n, "WIDTH", f.get(2))?;
        let h: f64 = parse(&path, n, "HEIGHT", f.get(3))?;
        let p: Vec<f64> = (4..f.len()).map(|i| parse(&path, n, "PARAMS", f.get(i))).collect::<Result<_, SeqError>>()?;
        let (k, lens) = intrinsics(model, w, h, &p).map_err(|e| e.context(format!("camera {id}")).at_line(&path, n))?;
        rec.cameras.insert(id, Camera { id, intrinsics: k, lens });
    }
    let path = dir.join("images.txt");
    let lines = text_lines(&path)?;
    let mut it = lines.into_iter();
    while let Some((n, f)) = it.next() {
        if f.is_empty() {
            continue;
        }
        let num = |i: usize, name: &str| -> Result<f64, SeqError> { parse(&path, n, name, f.get(i)) };
        let id: u64 = parse(&path, n, "IMAGE_ID", f.first())?;
        let q = [num(1, "QW")?, num(2, "QX")?, num(3, "QY")?, num(4, "QZ")?];
        let t = [num(5, "TX")?, num(6, "TY")?, num(7, "TZ")?];
        let camera: u64 = parse(&path, n, "CAMERA_ID", f.get(8))?;
        let name = f.get(9).cloned().ok_or_else(|| SeqError::at(&path, n, "NAME", "missing"))?;
        let pose = pose(q, t).map_err(|e| e.at_line(&path, n))?;
        if !rec.cameras.contains_key(&camera) {
            return Err(SeqError::at(&path, n, "CAMERA_ID", format!("camera {camera} is not in cameras.txt")));
        }
        // the points line (may be empty)
        let (m, pts) = it.next().unwrap_or((n + 1, Vec::new()));
        if pts.len() % 3 != 0 {
            return Err(SeqError::at(&path, m, "POINTS2D", "must come in threes (X Y POINT3D_ID)"));
        }
        let mut points = Vec::with_capacity(pts.len() / 3);
        for c in pts.chunks(3) {
            let x: f64 = parse(&path, m, "X", c.first())?;
            let y: f64 = parse(&path, m, "Y", c.get(1))?;
            let pid: i64 = parse(&path, m, "POINT3D_ID", c.get(2))?;
            points.push((Vec2::new(x - 0.5, y - 0.5), u64::try_from(pid).ok()));
        }
        rec.images.push(Image { id, camera, name, pose, points });
    }
    let path = dir.join("points3D.txt");
    for (n, f) in text_lines(&path)?.into_iter().filter(|(_, f)| !f.is_empty()) {
        let id: u64 = parse(&path, n, "POINT3D_ID", f.first())?;
        let xyz = Vec3::new(
            parse(&path, n, "X", f.get(1))?,
            parse(&path, n, "Y", f.get(2))?,
            parse(&path, n, "Z", f.get(3))?,
        );
        let error: f64 = parse(&path, n, "ERROR", f.get(7))?;
        if f.len() < 8 || (f.len() - 8) % 2 != 0 {
            return Err(SeqError::at(&path, n, "TRACK", "must come in pairs (IMAGE_ID POINT2D_IDX)"));
        }
        let track = (8..f.len())
            .step_by(2)
            .map(|i| Ok((parse(&path, n, "IMAGE_ID", f.get(i))?, parse(&path, n, "POINT2D_IDX", f.get(i + 1))?)))
            .collect::<Result<_, SeqError>>()?;
        rec.points.insert(id, Point { id, xyz, error, track });
    }
    finish(rec).map_err(|e| e.in_file(dir))
}

/// A little-endian reader of COLMAP's binary files that names the file and
/// the byte offset of what it could not read.
struct Bin {
    path: PathBuf,
    bytes: Vec<u8>,
    at: usize,
}

impl Bin {
    fn open(path: PathBuf) -> Result<Self, SeqError> {
        let bytes = std::fs::read(&path).map_err(|e| SeqError::file(&path, e.to_string()))?;
        Ok(Bin { path, bytes, at: 0 })
    }
    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N], SeqError> {
        let end = self.at.checked_add(N).filter(|e| *e <= self.bytes.len()).ok_or_else(|| {
            self.err(self.at, format!("the file ends inside {what} (truncated or not a COLMAP file)"))
        })?;
        let mut b = [0u8; N];
        b.copy_from_slice(&self.bytes[self.at..end]);
        self.at = end;
        Ok(b)
    }
    fn u64(&mut self, what: &str) -> Result<u64, SeqError> {
        self.take::<8>(what).map(u64::from_le_bytes)
    }
    fn i64(&mut self, what: &str) -> Result<i64, SeqError> {
        self.take::<8>(what).map(i64::from_le_bytes)
    }
    fn i32(&mut self, what: &str) -> Result<i32, SeqError> {
        self.take::<4>(what).map(i32::from_le_bytes)
    }
    fn f64(&mut self, what: &str) -> Result<f64, SeqError> {
        self.take::<8>(what).map(f64::from_le_bytes)
    }
    /// A count, checked against what the rest of the file can hold.
    fn count(&mut self, what: &str, min_bytes_each: usize) -> Result<usize, SeqError> {
        let n = self.u64(what)?;
        let left = (self.bytes.len() - self.at) as u64;
        if n.saturating_mul(min_bytes_each as u64) > left {
            return Err(self.err(self.at - 8, format!("{what} {n} does not fit in the file")));
        }
        Ok(n as usize)
    }
    /// An error at a byte offset of the file.
    fn err(&self, byte: usize, msg: String) -> SeqError {
        SeqError::file(&self.path, format!("byte {byte}: {msg}"))
    }
    fn string(&mut self) -> Result<String, SeqError> {
        let start = self.at;
        let end = self.bytes[start..]
            .iter()
            .position(|b| *b == 0)
            .ok_or_else(|| self.err(start, "an image name without its end".into()))?;
        self.at = start + end + 1;
        String::from_utf8(self.bytes[start..start + end].to_vec())
            .map_err(|_| self.err(start, "the image name is not UTF-8".into()))
    }
}

/// COLMAP's camera model ids and their parameter counts.
fn model_name(id: i32) -> Option<(&'static str, usize)> {
    Some(match id {
        0 => ("SIMPLE_PINHOLE", 3),
        1 => ("PINHOLE", 4),
        2 => ("SIMPLE_RADIAL", 4),
        3 => ("RADIAL", 5),
        4 => ("OPENCV", 8),
        5 => ("OPENCV_FISHEYE", 8),
        6 => ("FULL_OPENCV", 12),
        _ => return None,
    })
}

fn read_binary(dir: &Path) -> Result<Reconstruction, SeqError> {
    let mut rec = Reconstruction::default();
    let mut b = Bin::open(dir.join("cameras.bin"))?;
    for _ in 0..b.count("the number of cameras", 24)? {
        let id = b.i32("a camera id")? as u64;
        let at = b.at;
        let model = b.i32("a camera model")?;
        let (name, np) =
            model_name(model).ok_or_else(|| b.err(at, format!("camera model id {model} is not COLMAP's")))?;
        let (w, h) = (b.u64("a width")? as f64, b.u64("a height")? as f64);
        let p: Vec<f64> = (0..np).map(|_| b.f64("a camera parameter")).collect::<Result<_, _>>()?;
        let (k, lens) = intrinsics(name, w, h, &p).map_err(|e| e.context(format!("camera {id}")).in_file(&b.path))?;
        rec.cameras.insert(id, Camera { id, intrinsics: k, lens });
    }
    let mut b = Bin::open(dir.join("images.bin"))?;
    for _ in 0..b.count("the number of images", 64)? {
        let id = b.i32("an image id")? as u64;
        let q = [b.f64("qw")?, b.f64("qx")?, b.f64("qy")?, b.f64("qz")?];
        let t = [b.f64("tx")?, b.f64("ty")?, b.f64("tz")?];
        let camera = b.i32("a camera id")? as u64;
        let name = b.string()?;
        let pose = pose(q, t).map_err(|e| e.context(format!("image {id}")).in_file(&b.path))?;
        let mut points = Vec::new();
        for _ in 0..b.count("the number of 2D points", 24)? {
            let (x, y) = (b.f64("x")?, b.f64("y")?);
            let pid = b.i64("a 3D point id")?;
            points.push((Vec2::new(x - 0.5, y - 0.5), u64::try_from(pid).ok()));
        }
        rec.images.push(Image { id, camera, name, pose, points });
    }
    let mut b = Bin::open(dir.join("points3D.bin"))?;
    for _ in 0..b.count("the number of 3D points", 51)? {
        let id = b.u64("a point id")?;
        let xyz = Vec3::new(b.f64("x")?, b.f64("y")?, b.f64("z")?);
        b.take::<3>("a color")?;
        let error = b.f64("an error")?;
        let track = (0..b.count("a track length", 8)?)
            .map(|_| Ok((b.i32("an image id")? as u64, b.i32("a 2D point index")? as usize)))
            .collect::<Result<_, SeqError>>()?;
        rec.points.insert(id, Point { id, xyz, error, track });
    }
    finish(rec).map_err(|e| e.in_file(dir))
}

/// Checks what the files refer to each other by and puts the images in name order.
fn finish(mut rec: Reconstruction) -> Result<Reconstruction, Invalid> {
    for im in &rec.images {
        if !rec.cameras.contains_key(&im.camera) {
            return Err(Invalid(format!(
                "image {} ({}) refers to camera {}, which is not in the model",
                im.id, im.name, im.camera
            )));
        }
        if let Some(p) = im.points.iter().filter_map(|(_, p)| *p).find(|p| !rec.points.contains_key(p)) {
            return Err(Invalid(format!(
                "image {} ({}) refers to 3D point {p}, which is not in the model",
                im.id, im.name
            )));
        }
    }
    if rec.points.values().any(|p| !p.xyz.iter().all(|v| v.is_finite()) || !p.error.is_finite()) {
        return Err(Invalid::new("a 3D point or its error is not finite"));
    }
    rec.images.sort_by(|a, b| a.name.cmp(&b.name));
    if rec.images.is_empty() {
        return Err(Invalid::new("the model has no images"));
    }
    Ok(rec)
}

/// `waymark import colmap`: the reconstruction as a sequence. Frames in
/// image-name order, intrinsics per frame in `cameras.csv`, COLMAP's poses
/// as ground truth, every 2D point with a 3D point as an observation
/// (`p<POINT3D_ID>`), a `model_fraction` of the 3D points as the model and
/// the rest as tracks with their positions in `ground_truth_points.csv`.
/// The noise is the median of the points' reprojection errors (at least
/// 0.5 px); a model point's `sigma` is its error carried to its distance
/// from the cameras that saw it, `error * depth / f / sqrt(track length)`
/// (a triangulation's spread from its views), so that section 4.2 weighs it.
pub fn import(dir: &Path, out: &Path, images: Option<&Path>, model_fraction: f64, seed: u64) -> Result<String> {
    use rand::seq::SliceRandom;
    use rand::SeedableRng;
    if !(0.0..=1.0).contains(&model_fraction) {
        return Err(Error::Options("--model-fraction is between 0 and 1".into()));
    }
    let rec = read(dir)?;
    let frame_of: BTreeMap<u64, usize> = rec.images.iter().enumerate().map(|(f, im)| (im.id, f)).collect();
    let mut ids: Vec<u64> = rec.points.keys().copied().collect();
    ids.shuffle(&mut rand::rngs::StdRng::seed_from_u64(seed));
    let keep: std::collections::BTreeSet<u64> =
        ids[..(model_fraction * ids.len() as f64).round() as usize].iter().copied().collect();
    let mut model = Model::default();
    let mut gt_points = BTreeMap::new();
    for p in rec.points.values() {
        let id = format!("p{}", p.id);
        if !keep.contains(&p.id) {
            gt_points.insert(id, p.xyz);
            continue;
        }
        let depths: Vec<f64> = p
            .track
            .iter()
            .filter_map(|(im, _)| frame_of.get(im).map(|f| (&rec.images[*f], *im)))
            .map(|(im, _)| (im.pose.transform(&p.xyz).z, rec.cameras[&im.camera].intrinsics.focal()))
            .map(|(z, f)| z.abs() / f)
            .collect();
        let mean = depths.iter().sum::<f64>() / depths.len().max(1) as f64;
        let sigma = p.error.max(1e-3) * mean / (p.track.len().max(1) as f64).sqrt();
        let cov = (sigma > 0.0 && sigma.is_finite()).then(|| crate::geometry::Mat3::identity() * (sigma * sigma));
        model.points.push(ModelPoint { id, xyz: p.xyz, cov, status: Status::Model, n_views: 0, angle_deg: None });
    }
    let mut observations = Vec::new();
    let (mut cameras, mut lenses, mut ground_truth) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    let mut dropped = 0usize;
    for (f, im) in rec.images.iter().enumerate() {
        let cam = &rec.cameras[&im.camera];
        cameras.insert(f, cam.intrinsics);
        lenses.insert(f, cam.lens);
        ground_truth.insert(f, im.pose);
        let (kept, n_dropped) = best_observation_per_point(im, &rec.points, cam);
        dropped += n_dropped;
        for (pid, uv) in kept {
            let measurement = Measurement::Point(uv);
            observations.push(Observation { frame: f, id: format!("p{pid}"), measurement, sigma: None });
        }
    }
    let mut errors: Vec<f64> = rec.points.values().map(|p| p.error).collect();
    errors.sort_by(f64::total_cmp);
    let pixel_sigma = errors.get(errors.len() / 2).copied().unwrap_or(1.0).max(0.5);
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or("colmap".into());
    let camera0 = cameras[&0];
    let seq = Sequence {
        root: out.to_path_buf(),
        observations,
        lens: lenses[&0],
        cameras,
        lenses,
        ground_truth,
        ground_truth_points: gt_points,
        ..Sequence::new(&name, "colmap", camera0, pixel_sigma, model, rec.images.len())
    };
    // every image is there before anything is written
    if let Some(src) = images {
        if let Some(im) = rec.images.iter().find(|im| !src.join(&im.name).is_file()) {
            return Err(SeqError::file(src, format!("image {} ({}) is not there", im.id, im.name)).into());
        }
    }
    let with_frames = images.is_some();
    crate::io::sequence::write_sequence(&seq, out, with_frames)?;
    if let Some(src) = images {
        let fdir = out.join("frames");
        std::fs::create_dir_all(&fdir).map_err(|e| Error::io(&fdir, e))?;
        for (f, im) in rec.images.iter().enumerate() {
            let from = src.join(&im.name);
            let ext = from.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or("png".into());
            let to = fdir.join(format!("{f:04}.{ext}"));
            std::fs::copy(&from, &to).map_err(|e| Error::io(&to, format!("copied from {}: {e}", from.display())))?;
        }
    }
    let repeated = if dropped > 0 {
        format!(
            "; {dropped} observations dropped where a track holds an image twice (the one nearer the point's \
             projection kept)"
        )
    } else {
        String::new()
    };
    Ok(format!(
        "wrote {}: {} frames, {} observations, {} cameras, model of {} points ({} held out), pixel_sigma {:.3}{repeated}",
        out.display(),
        seq.n_frames,
        seq.observations.len(),
        rec.cameras.len(),
        seq.model.points.len(),
        seq.ground_truth_points.len(),
        pixel_sigma
    ))
}

/// An image's observations of 3D points, one per point. COLMAP lets a track
/// hold the same image twice (two keypoints merged into one point); the
/// sequence format does not, so the observation nearest the point's
/// projection through the image's pose and lens is kept and the others are
/// dropped (their count is the second value). Points behind the camera or
/// outside the lens' range keep their first observation.
fn best_observation_per_point(im: &Image, points: &BTreeMap<u64, Point>, cam: &Camera) -> (Vec<(u64, Vec2)>, usize) {
    let mut best: BTreeMap<u64, (usize, f64)> = BTreeMap::new();
    let mut dropped = 0;
    for (i, (uv, pid)) in im.points.iter().enumerate() {
        let Some(pid) = pid else { continue };
        let err = points
            .get(pid)
            .and_then(|p| cam.intrinsics.project_through(&cam.lens, &im.pose.transform(&p.xyz)))
            .map_or(f64::INFINITY, |x| (x - uv).norm());
        match best.get_mut(pid) {
            None => {
                best.insert(*pid, (i, err));
            }
            Some(b) => {
                dropped += 1;
                if err < b.1 {
                    *b = (i, err);
                }
            }
        }
    }
    let mut kept: Vec<(usize, u64)> = best.iter().map(|(pid, (i, _))| (*i, *pid)).collect();
    kept.sort();
    (kept.into_iter().map(|(i, pid)| (pid, im.points[i].0)).collect(), dropped)
}

/// `waymark export FORMAT SEQ RESULTS`: `colmap` is the one format.
pub fn export_as(format: &str, seq: &Path, results: &Path, variant: &str, out: &Path) -> Result<String> {
    if format != "colmap" {
        return Err(Error::Options(format!("unknown export format '{format}' (expected: colmap)")));
    }
    let seq = crate::io::sequence::read_sequence(seq)?;
    export(&seq, results, variant, out)
}

/// A results folder's JSON file, parsed.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| SeqError::file(path, e.to_string()).into())
}

/// One variant's `ok` poses from a results folder's `poses.json`, by frame.
fn read_ok_poses(results: &Path, variant: &str) -> Result<BTreeMap<usize, Pose>> {
    let poses_path = results.join("poses.json");
    let records: Vec<serde_json::Value> = read_json(&poses_path)?;
    let mut poses = BTreeMap::new();
    for r in records.iter().filter(|r| r["variant"] == variant && r["status"] == "ok") {
        let num = |v: &serde_json::Value, i: usize| v.get(i).and_then(|x| x.as_f64());
        let (q, t) = (&r["q"], &r["t"]);
        let (Some(f), Some(qw), Some(qx), Some(qy), Some(qz), Some(tx), Some(ty), Some(tz)) =
            (r["frame"].as_u64(), num(q, 0), num(q, 1), num(q, 2), num(q, 3), num(t, 0), num(t, 1), num(t, 2))
        else {
            return Err(SeqError::file(&poses_path, format!("a record of {variant} lacks its frame, q or t")).into());
        };
        poses.insert(f as usize, pose([qw, qx, qy, qz], [tx, ty, tz]).map_err(|e| e.in_file(&poses_path))?);
    }
    if poses.is_empty() {
        return Err(SeqError::file(&poses_path, format!("no ok frame of variant {variant}")).into());
    }
    Ok(poses)
}

/// A results folder's `model.json`: its points' ids and positions.
fn read_result_points(results: &Path) -> Result<Model> {
    let model_path = results.join("model.json");
    let json: serde_json::Value = read_json(&model_path)?;
    let mut model = Model::default();
    for (i, p) in json["points"].as_array().into_iter().flatten().enumerate() {
        let xyz: Vec<f64> = p["xyz"].as_array().into_iter().flatten().filter_map(|v| v.as_f64()).collect();
        let (Some(id), [x, y, z]) = (p["id"].as_str(), xyz.as_slice()) else {
            return Err(SeqError::file(&model_path, format!("point {i} lacks its id or xyz")).into());
        };
        model.points.push(ModelPoint {
            id: id.to_string(),
            xyz: Vec3::new(*x, *y, *z),
            cov: None,
            status: Status::Model,
            n_views: 0,
            angle_deg: None,
        });
    }
    Ok(model)
}

/// `waymark export colmap`: one variant's `ok` frames and the results'
/// model (model, refined and new points) as a COLMAP text model, with each
/// point's track (its observations in those frames) and mean reprojection
/// error at the variant's poses.
pub fn export(seq: &Sequence, results: &Path, variant: &str, out: &Path) -> Result<String> {
    let poses = read_ok_poses(results, variant)?;
    let model = read_result_points(results)?;
    // cameras: one per distinct intrinsics and lens
    let mut cams: Vec<(Intrinsics, Lens)> = Vec::new();
    let mut cam_of = BTreeMap::new();
    for f in poses.keys() {
        let k = (seq.camera_for(*f), seq.lens_for(*f));
        let id = cams.iter().position(|c| *c == k).unwrap_or_else(|| {
            cams.push(k);
            cams.len() - 1
        });
        cam_of.insert(*f, id + 1);
    }
    let point_ids: BTreeMap<&str, usize> =
        model.points.iter().enumerate().map(|(i, p)| (p.id.as_str(), i + 1)).collect();
    let mut images = String::from("# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n");
    let mut tracks: BTreeMap<usize, Vec<(usize, usize, f64)>> = BTreeMap::new();
    for (n, (f, p)) in poses.iter().enumerate() {
        let image_id = n + 1;
        let q = p.rotation.quaternion();
        let name = seq
            .frames
            .get(*f)
            .and_then(|p| p.file_name())
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or(format!("{f:04}.png"));
        let _ = writeln!(
            images,
            "{image_id} {} {} {} {} {} {} {} {} {name}",
            q.w, q.i, q.j, q.k, p.translation.x, p.translation.y, p.translation.z, cam_of[f]
        );
        let (k, lens) = (seq.camera_for(*f), seq.lens_for(*f));
        let mut line = Vec::new();
        for o in seq.frame_observations(*f) {
            let (Measurement::Point(uv), Some(&pid)) = (&o.measurement, point_ids.get(o.id.as_str())) else { continue };
            let idx = line.len();
            line.push(format!("{} {} {pid}", uv.x + 0.5, uv.y + 0.5));
            // (2D points are as measured, in the distorted image, as COLMAP keeps them)
            let err = k
                .project_through(&lens, &p.transform(&model.points[pid - 1].xyz))
                .map_or(f64::INFINITY, |q| (q - uv).norm());
            tracks.entry(pid).or_default().push((image_id, idx, err));
        }
        let _ = writeln!(images, "{}", line.join(" "));
    }
    let mut cameras = String::from(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
    );
    for (i, (k, lens)) in cams.iter().enumerate() {
        if k.skew != 0.0 {
            return Err(Invalid(format!("camera {}: skew {} has no COLMAP model", i + 1, k.skew)).into());
        }
        let (name, params) = camera_params(k, lens);
        let params: Vec<String> = params.iter().map(|v| v.to_string()).collect();
        let _ = writeln!(cameras, "{} {name} {} {} {}", i + 1, k.width, k.height, params.join(" "));
    }
    let mut points = String::from("# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n");
    let mut written = 0;
    for (pid, track) in &tracks {
        let finite: Vec<f64> = track.iter().map(|t| t.2).filter(|e| e.is_finite()).collect();
        let err = if finite.is_empty() { 0.0 } else { finite.iter().sum::<f64>() / finite.len() as f64 };
        let x = model.points[pid - 1].xyz;
        let t: Vec<String> = track.iter().map(|(im, idx, _)| format!("{im} {idx}")).collect();
        let _ = writeln!(points, "{pid} {} {} {} 128 128 128 {err} {}", x.x, x.y, x.z, t.join(" "));
        written += 1;
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    for (name, text) in [("cameras.txt", cameras), ("images.txt", images), ("points3D.txt", points)] {
        crate::io::write_atomic(&out.join(name), text.as_bytes())?;
    }
    Ok(format!(
        "wrote {}: {} cameras, {} images ({variant}, ok frames), {written} points with tracks",
        out.display(),
        cams.len(),
        poses.len()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every lens model goes out as a COLMAP camera and comes back the
    /// same: with square pixels, SIMPLE_RADIAL and RADIAL as themselves;
    /// with fx != fy, as OPENCV (the same distortion, zeros added).
    #[test]
    fn camera_models_round_trip() {
        let coeffs = [("k1", -0.2), ("k2", 0.05), ("p1", 0.001), ("p2", -0.0005), ("k3", 0.01), ("k4", 0.1)];
        for model in LensModel::ALL {
            let named: Vec<(&str, f64)> =
                coeffs.iter().copied().filter(|(n, _)| model.coefficients().contains(n)).collect();
            let lens = Lens::new(model, &named).unwrap();
            for fy in [600.0, 610.0] {
                let k = Intrinsics::new(640.0, 480.0, 600.0, fy, 319.5, 239.5);
                let (name, params) = camera_params(&k, &lens);
                let (k2, lens2) = intrinsics(name, 640.0, 480.0, &params).unwrap();
                assert_eq!(k2, k, "{model:?} as {name}");
                let uv = Vec2::new(30.0, 450.0);
                assert!(
                    (k.distort_pixel(&lens, &uv) - k2.distort_pixel(&lens2, &uv)).norm() < 1e-12,
                    "{model:?} as {name}"
                );
                let expected = match (model, fy == 600.0) {
                    (LensModel::Pinhole, _) => "PINHOLE",
                    (LensModel::SimpleRadial, true) => "SIMPLE_RADIAL",
                    (LensModel::Radial, true) => "RADIAL",
                    (LensModel::SimpleRadial | LensModel::Radial | LensModel::Opencv, _) => "OPENCV",
                    (LensModel::FullOpencv, _) => "FULL_OPENCV",
                    (LensModel::OpencvFisheye, _) => "OPENCV_FISHEYE",
                };
                assert_eq!(name, expected);
            }
        }
    }
}
