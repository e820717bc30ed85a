//! `waymark import vgg`: the Oxford multi-view data into a sequence folder,
//! in each layout the sets are published in ([`Layout`]): `NAME.NNN.*`
//! under `3D/`, `correspondences/` and `images/` (Model House, Corridor);
//! `2D/NNN.*` with `3D/p3d`, `3D/l3d` and `images/NNN.jpg` (Merton College,
//! Wadham, Library); or every file in one folder (many mirrors).
//!
//! Whether the reference world is mirrored with respect to the cameras is
//! read from the data: each `P` is signed so that the 3D points lie in
//! front of it (`(P X)_3 > 0`), and when then `det M < 0` for the cameras
//! (the Model House, see its README) every 3D coordinate is negated (`P' =
//! P diag(-1,-1,-1,1)`, `X' = -X`); with `det M > 0` the world is taken as
//! published. Either way the RQ decomposition of each camera gives `K [R | t]`
//! with a proper rotation and the points in front. Intrinsics go per frame into
//! `cameras.csv` (they differ, skew included), the reference poses into
//! `ground_truth.csv`, the n-view matches into `observations.csv`; a random
//! `model_fraction` of the points and lines forms `model.json` and the rest
//! are observed as tracks, with their positions in `ground_truth_points.csv`.

use crate::error::{Error, Invalid, Result, SeqError};
use crate::geometry::{Intrinsics, Mat3, Pose, Segment, Vec2, Vec3};
use crate::io::sequence::{Measurement, Observation, Sequence};
use crate::model::{Model, ModelLine, ModelPoint};
use nalgebra::{Matrix3x4, UnitQuaternion};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where a dataset's files are.
#[derive(Clone, Debug)]
pub struct Layout {
    /// `NAME.NNN`, `2D/NNN` or `flat`.
    pub name: &'static str,
    pub cameras: Vec<PathBuf>,
    pub images: Vec<PathBuf>,
    pub corners: Vec<PathBuf>,
    pub lines: Vec<PathBuf>,
    pub points3d: PathBuf,
    pub lines3d: Option<PathBuf>,
    pub nview_corners: PathBuf,
    pub nview_lines: Option<PathBuf>,
}

const IMAGE_EXTENSIONS: [&str; 4] = [".pgm", ".png", ".jpg", ".jpeg"];

/// Files in `dir/sub` whose name ends with one of `suffixes`, sorted.
fn files(dir: &Path, sub: &str, suffixes: &[&str]) -> Vec<PathBuf> {
    let d = if sub.is_empty() { dir.to_path_buf() } else { dir.join(sub) };
    let mut v: Vec<PathBuf> = std::fs::read_dir(&d)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| {
            let n = p.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
            suffixes.iter().any(|s| n.ends_with(s))
        })
        .collect();
    v.sort();
    v
}

/// Finds the dataset's files in one of the published layouts; the error
/// lists what was looked for.
pub fn locate(dir: &Path) -> Result<Layout, SeqError> {
    // (layout, cameras' folder, 2D folder, 3D folder, images' folder)
    let layouts: [(&'static str, &str, &str, &str, &str); 3] = [
        ("NAME.NNN", "3D", "correspondences", "3D", "images"),
        ("2D/NNN", "2D", "2D", "3D", "images"),
        ("flat", "", "", "", ""),
    ];
    for (name, cams, two, three, imgs) in layouts {
        let cameras = files(dir, cams, &[".p"]);
        if cameras.is_empty() {
            continue;
        }
        let one = |sub: &str, suffix: &str| files(dir, sub, &[suffix]).into_iter().next();
        let need = |sub: &str, suffix: &str| {
            one(sub, suffix).ok_or_else(|| {
                SeqError::file(dir, format!("layout {name}: no *{suffix} file in {}", dir.join(sub).display()))
            })
        };
        let mut images = files(dir, imgs, &IMAGE_EXTENSIONS);
        if images.is_empty() && !imgs.is_empty() {
            images = files(dir, "", &IMAGE_EXTENSIONS);
        }
        return Ok(Layout {
            name,
            images,
            corners: files(dir, two, &[".corners"]),
            lines: files(dir, two, &[".lines"]),
            points3d: need(three, "p3d")?,
            lines3d: one(three, "l3d"),
            nview_corners: need(two, "nview-corners")?,
            nview_lines: one(two, "nview-lines"),
            cameras,
        });
    }
    Err(SeqError::file(
        dir,
        "no Oxford multi-view layout found: looked for camera matrices (*.P) in 3D/ (NAME.NNN.P, as the \
         Model House), in 2D/ (NNN.P, as Merton College) and in the folder itself (flat)",
    ))
}

/// A file's rows of numbers.
type Rows = Vec<Vec<f64>>;

/// Rows of whitespace-separated numbers, each with at least `min` of them.
fn numbers_at_least(path: &Path, min: usize) -> Result<Vec<Vec<f64>>, SeqError> {
    let rows = numbers(path)?;
    if let Some((i, _)) = rows.iter().enumerate().find(|(_, r)| r.len() < min) {
        return Err(SeqError::file(path, format!("row {}: at least {min} numbers are expected", i + 1)));
    }
    Ok(rows)
}

fn numbers(path: &Path) -> Result<Vec<Vec<f64>>, SeqError> {
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, e.to_string()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            l.split_whitespace()
                .map(|t| t.parse::<f64>().map_err(|_| SeqError::line(path, i + 1, format!("'{t}' is not a number"))))
                .collect()
        })
        .collect()
}

/// Match table rows: per view, an index or `None` for `*`; every row has
/// one column per view.
fn matches(path: &Path, views: usize) -> Result<Vec<Vec<Option<usize>>>, SeqError> {
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, e.to_string()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let row: Vec<Option<usize>> = l
                .split_whitespace()
                .map(|t| {
                    if t == "*" {
                        Ok(None)
                    } else {
                        t.parse::<usize>()
                            .map(Some)
                            .map_err(|_| SeqError::line(path, i + 1, format!("'{t}' is not an index or *")))
                    }
                })
                .collect::<Result<_, _>>()?;
            if row.len() != views {
                return Err(SeqError::line(path, i + 1, format!("{} columns for {views} views", row.len())));
            }
            Ok(row)
        })
        .collect()
}

/// Whether the world is point-reflected with respect to the cameras: each
/// `P` signed so that the points lie in front of it (the median of `(P
/// X)_3` positive), then the sign of `det M`. The cameras must agree.
fn mirrored(matrices: &[Matrix3x4<f64>], points: &[Vec3], paths: &[PathBuf]) -> Result<bool, SeqError> {
    let mut votes = Vec::with_capacity(matrices.len());
    for (p, path) in matrices.iter().zip(paths) {
        let mut w: Vec<f64> = points.iter().map(|x| (p * nalgebra::Vector4::new(x.x, x.y, x.z, 1.0))[2]).collect();
        w.sort_by(f64::total_cmp);
        let s = if w.get(w.len() / 2).is_some_and(|m| *m < 0.0) { -1.0 } else { 1.0 };
        let m: Mat3 = p.fixed_view::<3, 3>(0, 0).into();
        let det = s * s * s * m.determinant();
        if !det.is_finite() || det == 0.0 {
            return Err(SeqError::file(path, "the camera matrix is singular"));
        }
        votes.push(det < 0.0);
    }
    match (votes.iter().all(|v| *v), votes.iter().all(|v| !*v)) {
        (true, _) => Ok(true),
        (_, true) => Ok(false),
        _ => Err(SeqError::file(
            paths.first().map(PathBuf::as_path).unwrap_or(Path::new("")),
            "the cameras disagree on the world's handedness (det M < 0 for some, > 0 for others)",
        )),
    }
}

/// RQ decomposition `M = K R`, K upper triangular with a positive diagonal, R orthonormal.
pub fn rq(m: &Mat3) -> (Mat3, Mat3) {
    let j = Mat3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (j * m).transpose().qr();
    let (q, r) = (qr.q(), qr.r());
    let mut k = j * r.transpose() * j;
    let mut rot = j * q.transpose();
    for i in 0..3 {
        if k[(i, i)] < 0.0 {
            k.column_mut(i).neg_mut();
            rot.row_mut(i).neg_mut();
        }
    }
    (k, rot)
}

/// A camera matrix (of the mirrored world) as intrinsics and a pose.
pub fn decompose(p: &Matrix3x4<f64>, width: f64, height: f64) -> Result<(Intrinsics, Pose), Invalid> {
    let mut p = *p;
    let m: Mat3 = p.fixed_view::<3, 3>(0, 0).into();
    if m.determinant() < 0.0 {
        p = -p;
    }
    let m: Mat3 = p.fixed_view::<3, 3>(0, 0).into();
    let (k, r) = rq(&m);
    if (r.determinant() - 1.0).abs() > 1e-6 {
        return Err(Invalid::new("camera matrix does not decompose into a proper rotation"));
    }
    let t = k.try_inverse().ok_or_else(|| Invalid::new("singular camera matrix"))? * p.column(3);
    let kn = k / k[(2, 2)];
    let intr =
        Intrinsics { width, height, fx: kn[(0, 0)], fy: kn[(1, 1)], cx: kn[(0, 2)], cy: kn[(1, 2)], skew: kn[(0, 1)] };
    let q = UnitQuaternion::from_matrix(&r);
    Ok((intr, Pose::new(q, t)))
}

/// Converts the dataset at `dir` into a sequence at `out`; returns a one-line report.
pub fn import(dir: &Path, out: &Path, model_fraction: f64, seed: u64) -> Result<String> {
    import_with(dir, out, model_fraction, model_fraction, seed)
}

/// Each frame's intrinsics and reference pose, and whether the world was
/// point-reflected to put the points in front of the cameras.
struct Cameras {
    intrinsics: BTreeMap<usize, Intrinsics>,
    poses: BTreeMap<usize, Pose>,
    mirror: bool,
}

/// The cameras of a layout: each `P` decomposed into intrinsics and a pose,
/// in a world point-reflected when the published one is.
fn cameras(layout: &Layout, width: f64, height: f64, raw_points: &[Vec3]) -> Result<Cameras, SeqError> {
    let mut matrices = Vec::with_capacity(layout.cameras.len());
    for path in &layout.cameras {
        let rows = numbers(path)?;
        if rows.len() != 3 || rows.iter().any(|r| r.len() != 4) {
            return Err(SeqError::file(path, "a 3x4 matrix is expected"));
        }
        matrices.push(Matrix3x4::from_fn(|i, j| rows[i][j]));
    }
    let mirror = mirrored(&matrices, raw_points, &layout.cameras)?;
    let mut cameras = BTreeMap::new();
    let mut ground_truth = BTreeMap::new();
    for (f, (p, path)) in matrices.iter().zip(&layout.cameras).enumerate() {
        let mut p = *p;
        if mirror {
            // P' = P diag(-1, -1, -1, 1)
            for j in 0..3 {
                p.column_mut(j).neg_mut();
            }
        }
        let (k, pose) = decompose(&p, width, height).map_err(|e| e.in_file(path))?;
        cameras.insert(f, k);
        ground_truth.insert(f, pose);
    }
    Ok(Cameras { intrinsics: cameras, poses: ground_truth, mirror })
}

/// A random `fraction` of `n` items, as a mask.
fn pick(n: usize, fraction: f64, rng: &mut rand::rngs::StdRng) -> Vec<bool> {
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(rng);
    let keep = (fraction * n as f64).round() as usize;
    let mut v = vec![false; n];
    for &i in &idx[..keep] {
        v[i] = true;
    }
    v
}

/// The model (the picked points and lines, exact) and the held-out truth of the rest.
struct Split {
    model: Model,
    gt_points: BTreeMap<String, Vec3>,
    gt_lines: BTreeMap<String, (Vec3, Vec3)>,
}

fn split(pts3: &[Vec3], lines3: &[(Vec3, Vec3)], model_fraction: f64, line_fraction: f64, seed: u64) -> Split {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let in_model_p = pick(pts3.len(), model_fraction, &mut rng);
    let in_model_l = pick(lines3.len(), line_fraction, &mut rng);
    let mut out = Split { model: Model::default(), gt_points: BTreeMap::new(), gt_lines: BTreeMap::new() };
    for (i, p) in pts3.iter().enumerate() {
        let id = format!("p{i}");
        if in_model_p[i] {
            out.model.points.push(ModelPoint::exact(id, *p));
        } else {
            out.gt_points.insert(id, *p);
        }
    }
    for (i, (a, b)) in lines3.iter().enumerate() {
        if in_model_l[i] {
            out.model.lines.push(ModelLine::exact(format!("l{i}"), *a, *b));
        } else {
            out.gt_lines.insert(format!("l{i}"), (*a, *b));
        }
    }
    out
}

/// Every view's corners and segments named by the n-view match tables, as observations.
fn observations(dir: &Path, layout: &Layout, views: usize) -> Result<Vec<Observation>, SeqError> {
    let per_view = |kind: &str, found: &[PathBuf]| -> Result<(), SeqError> {
        if found.len() != views {
            let msg = format!("{} *.{kind} files for {views} views (*.P) in layout {}", found.len(), layout.name);
            return Err(SeqError::file(dir, msg));
        }
        Ok(())
    };
    per_view("corners", &layout.corners)?;
    let corners: Vec<Rows> = layout.corners.iter().map(|p| numbers(p)).collect::<Result<_, _>>()?;
    let nv_c = matches(&layout.nview_corners, views)?;
    let (segs, nv_l): (Vec<Rows>, Vec<Vec<Option<usize>>>) = match &layout.nview_lines {
        Some(nv) if !layout.lines.is_empty() => {
            per_view("lines", &layout.lines)?;
            (layout.lines.iter().map(|p| numbers(p)).collect::<Result<_, _>>()?, matches(nv, views)?)
        }
        _ => (vec![Vec::new(); views], Vec::new()),
    };
    let nv_lines = layout.nview_lines.as_deref().unwrap_or(Path::new("nview-lines"));
    let mut observations = Vec::new();
    for f in 0..views {
        for (i, row) in nv_c.iter().enumerate() {
            if let Some(Some(c)) = row.get(f) {
                let xy = corners[f].get(*c).filter(|r| r.len() >= 2).ok_or_else(|| {
                    let (file, n) = (layout.corners[f].display(), corners[f].len());
                    SeqError::line(
                        &layout.nview_corners,
                        i + 1,
                        format!("corner {c} of view {f} is not in {file} ({n} corners)"),
                    )
                })?;
                let measurement = Measurement::Point(Vec2::new(xy[0], xy[1]));
                observations.push(Observation { frame: f, id: format!("p{i}"), measurement, sigma: None });
            }
        }
        for (i, row) in nv_l.iter().enumerate() {
            if let Some(Some(s)) = row.get(f) {
                let v = segs[f].get(*s).filter(|r| r.len() >= 4).ok_or_else(|| {
                    let (file, n) = (layout.lines[f].display(), segs[f].len());
                    SeqError::line(nv_lines, i + 1, format!("segment {s} of view {f} is not in {file} ({n} segments)"))
                })?;
                let measurement = Measurement::Line(Segment::new(Vec2::new(v[0], v[1]), Vec2::new(v[2], v[3])));
                observations.push(Observation { frame: f, id: format!("l{i}"), measurement, sigma: None });
            }
        }
    }
    Ok(observations)
}

/// As [`import`], with the points' and the lines' model fractions apart.
pub fn import_with(dir: &Path, out: &Path, model_fraction: f64, line_fraction: f64, seed: u64) -> Result<String> {
    if !(0.0..=1.0).contains(&model_fraction) || !(0.0..=1.0).contains(&line_fraction) {
        return Err(Error::Options("--model-fraction and --line-fraction are between 0 and 1".into()));
    }
    let layout = locate(dir)?;
    let images = &layout.images;
    let views = layout.cameras.len();
    if images.len() != views {
        let msg = format!(
            "{views} camera matrices (*.P) but {} images (*.pgm, *.png, *.jpg) in layout {}",
            images.len(),
            layout.name
        );
        return Err(SeqError::file(dir, msg).into());
    }
    let (w, h) = image::image_dimensions(&images[0]).map_err(|e| Error::io(&images[0], e))?;
    let raw_points: Vec<Vec3> =
        numbers_at_least(&layout.points3d, 3)?.iter().map(|r| Vec3::new(r[0], r[1], r[2])).collect();
    let Cameras { intrinsics: cameras, poses: ground_truth, mirror } =
        cameras(&layout, w as f64, h as f64, &raw_points)?;
    let sign = if mirror { -1.0 } else { 1.0 };
    let pts3: Vec<Vec3> = raw_points.iter().map(|x| x * sign).collect();
    let lines3: Vec<(Vec3, Vec3)> = match &layout.lines3d {
        Some(path) => numbers_at_least(path, 6)?
            .iter()
            .map(|r| (Vec3::new(r[0], r[1], r[2]) * sign, Vec3::new(r[3], r[4], r[5]) * sign))
            .collect(),
        None => Vec::new(),
    };
    let observations = observations(dir, &layout, views)?;
    let Split { model, gt_points, gt_lines } = split(&pts3, &lines3, model_fraction, line_fraction, seed);
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or("vgg".into());
    let camera0 = cameras[&0];
    let seq = Sequence {
        root: out.to_path_buf(),
        observations,
        cameras,
        ground_truth,
        ground_truth_points: gt_points,
        ground_truth_lines: gt_lines,
        ..Sequence::new(&name, "reference", camera0, 0.7, model, views)
    };
    crate::io::sequence::write_sequence(&seq, out, true)?;
    let fdir = out.join("frames");
    std::fs::create_dir_all(&fdir).map_err(|e| Error::io(&fdir, e))?;
    for (i, img) in images.iter().enumerate() {
        let ext = img.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or("pgm".into());
        let dest = fdir.join(format!("{i:04}.{ext}"));
        std::fs::copy(img, &dest).map_err(|e| Error::io(&dest, format!("copied from {}: {e}", img.display())))?;
    }
    Ok(format!(
        "wrote {} (layout {}; {}): {} frames, {} observations, model of {} points and {} lines, {} held-out points",
        out.display(),
        layout.name,
        if mirror {
            "world point-reflected: the cameras have det M < 0 with the points in front"
        } else {
            "world as published: det M > 0"
        },
        seq.n_frames,
        seq.observations.len(),
        seq.model.points.len(),
        seq.model.lines.len(),
        seq.ground_truth_points.len()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rq_recovers_k_and_r() {
        let k = Mat3::new(600.0, 20.0, 380.0, 0.0, 620.0, 290.0, 0.0, 0.0, 1.0);
        let r = crate::geometry::exp_so3(&Vec3::new(0.3, -0.5, 0.2)).to_rotation_matrix().into_inner();
        let (k2, r2) = rq(&(k * r * 3.0));
        assert!((k2 / k2[(2, 2)] - k).norm() < 1e-9);
        assert!((r2 - r).norm() < 1e-12);
    }
}
