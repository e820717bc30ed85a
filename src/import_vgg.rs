//! `waymark import vgg`: the Oxford multi-view layout (as in the "Model
//! House" data) into a sequence folder.
//!
//! The reference world is mirrored with respect to the cameras (see the
//! dataset's README): every 3D coordinate is negated (`P' = P diag(-1,-1,-1,1)`),
//! after which the RQ decomposition of each `P'` gives `K [R | t]` with a
//! proper rotation and the points in front. Intrinsics go per frame into
//! `cameras.csv` (they differ, skew included), the reference poses into
//! `ground_truth.csv`, the n-view matches into `observations.csv`; a random
//! `model_fraction` of the points and lines forms `model.json` and the rest
//! are observed as tracks, with their positions in `ground_truth_points.csv`.

use crate::geometry::{Intrinsics, Mat3, Pose, Segment, Vec2, Vec3};
use crate::model::{Model, ModelLine, ModelPoint, Status};
use crate::sequence::{Measurement, Observation, Sequence};
use nalgebra::{Matrix3x4, UnitQuaternion};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Rows of whitespace-separated numbers, each with at least `min` of them.
fn numbers_at_least(path: &Path, min: usize) -> Result<Vec<Vec<f64>>, String> {
    let rows = numbers(path)?;
    if let Some((i, _)) = rows.iter().enumerate().find(|(_, r)| r.len() < min) {
        return Err(format!("{}: row {}: at least {min} numbers are expected", path.display(), i + 1));
    }
    Ok(rows)
}

fn numbers(path: &Path) -> Result<Vec<Vec<f64>>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            l.split_whitespace()
                .map(|t| t.parse::<f64>().map_err(|_| format!("{}:{}: '{t}' is not a number", path.display(), i + 1)))
                .collect()
        })
        .collect()
}

/// Match table rows: per view, an index or `None` for `*`.
fn matches(path: &Path) -> Result<Vec<Vec<Option<usize>>>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            l.split_whitespace()
                .map(|t| {
                    if t == "*" {
                        Ok(None)
                    } else {
                        t.parse::<usize>()
                            .map(Some)
                            .map_err(|_| format!("{}:{}: '{t}' is not an index or *", path.display(), i + 1))
                    }
                })
                .collect()
        })
        .collect()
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
pub fn decompose(p: &Matrix3x4<f64>, width: f64, height: f64) -> Result<(Intrinsics, Pose), String> {
    let mut p = *p;
    let m: Mat3 = p.fixed_view::<3, 3>(0, 0).into();
    if m.determinant() < 0.0 {
        p = -p;
    }
    let m: Mat3 = p.fixed_view::<3, 3>(0, 0).into();
    let (k, r) = rq(&m);
    if (r.determinant() - 1.0).abs() > 1e-6 {
        return Err("camera matrix does not decompose into a proper rotation".into());
    }
    let t = k.try_inverse().ok_or("singular camera matrix")? * p.column(3);
    let kn = k / k[(2, 2)];
    let intr =
        Intrinsics { width, height, fx: kn[(0, 0)], fy: kn[(1, 1)], cx: kn[(0, 2)], cy: kn[(1, 2)], skew: kn[(0, 1)] };
    let q = UnitQuaternion::from_matrix(&r);
    Ok((intr, Pose::new(q, t)))
}

/// Settings of `waymark import vgg`.
#[derive(Clone, Debug, clap::Args)]
pub struct ImportOptions {
    /// Fraction of the 3D points (and, unless --line-fraction, lines) that
    /// form the model; the rest are tracks with their truth held out.
    #[arg(long, default_value_t = 1.0)]
    pub model_fraction: f64,
    /// Fraction of the lines that form the model (default: --model-fraction).
    #[arg(long)]
    pub line_fraction: Option<f64>,
    /// Seed of the split.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl ImportOptions {
    /// Imports with these settings; returns the one-line report.
    pub fn import(&self, dir: &Path, out: &Path) -> Result<String, String> {
        let lf = self.line_fraction.unwrap_or(self.model_fraction);
        import_with(dir, out, self.model_fraction, lf, self.seed)
    }
}

/// Converts the dataset at `dir` into a sequence at `out`; returns a one-line report.
pub fn import(dir: &Path, out: &Path, model_fraction: f64, seed: u64) -> Result<String, String> {
    import_with(dir, out, model_fraction, model_fraction, seed)
}

/// As [`import`], with the points' and the lines' model fractions apart.
pub fn import_with(
    dir: &Path,
    out: &Path,
    model_fraction: f64,
    line_fraction: f64,
    seed: u64,
) -> Result<String, String> {
    if !(0.0..=1.0).contains(&model_fraction) || !(0.0..=1.0).contains(&line_fraction) {
        return Err("--model-fraction and --line-fraction are between 0 and 1".into());
    }
    let find = |sub: &str, suffix: &str| -> Result<Vec<PathBuf>, String> {
        let d = dir.join(sub);
        let mut v: Vec<PathBuf> = std::fs::read_dir(&d)
            .map_err(|e| format!("{}: {e}", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.to_string_lossy().ends_with(suffix))
            .collect();
        v.sort();
        Ok(v)
    };
    let p_files = find("3D", ".P")?;
    let images = find("images", ".pgm")?;
    if p_files.is_empty() || p_files.len() != images.len() {
        return Err(format!("{}: {} camera matrices but {} images", dir.display(), p_files.len(), images.len()));
    }
    let (w, h) = image::image_dimensions(&images[0]).map_err(|e| format!("{}: {e}", images[0].display()))?;
    let mirror = |v: &[f64]| Vec3::new(-v[0], -v[1], -v[2]);
    let mut cameras = BTreeMap::new();
    let mut ground_truth = BTreeMap::new();
    for (f, path) in p_files.iter().enumerate() {
        let rows = numbers(path)?;
        if rows.len() != 3 || rows.iter().any(|r| r.len() != 4) {
            return Err(format!("{}: a 3x4 matrix is expected", path.display()));
        }
        let mut p = Matrix3x4::from_fn(|i, j| rows[i][j]);
        // P' = P diag(-1, -1, -1, 1)
        for j in 0..3 {
            p.column_mut(j).neg_mut();
        }
        let (k, pose) = decompose(&p, w as f64, h as f64).map_err(|e| format!("{}: {e}", path.display()))?;
        cameras.insert(f, k);
        ground_truth.insert(f, pose);
    }
    let pts3: Vec<Vec3> =
        numbers_at_least(&dir.join("3D").join(find_name(dir, "3D", ".p3d")?), 3)?.iter().map(|r| mirror(r)).collect();
    let lines3: Vec<(Vec3, Vec3)> = numbers_at_least(&dir.join("3D").join(find_name(dir, "3D", ".l3d")?), 6)?
        .iter()
        .map(|r| (mirror(&r[0..3]), mirror(&r[3..6])))
        .collect();
    let corner_files = find("correspondences", ".corners")?;
    let line_files = find("correspondences", ".lines")?;
    let corners: Vec<Vec<Vec<f64>>> = corner_files.iter().map(|p| numbers(p)).collect::<Result<_, _>>()?;
    let segs: Vec<Vec<Vec<f64>>> = line_files.iter().map(|p| numbers(p)).collect::<Result<_, _>>()?;
    let nv_c = matches(&dir.join("correspondences").join(find_name(dir, "correspondences", ".nview-corners")?))?;
    let nv_l = matches(&dir.join("correspondences").join(find_name(dir, "correspondences", ".nview-lines")?))?;

    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let pick = |n: usize, fraction: f64, rng: &mut rand::rngs::StdRng| -> Vec<bool> {
        let mut idx: Vec<usize> = (0..n).collect();
        idx.shuffle(rng);
        let keep = (fraction * n as f64).round() as usize;
        let mut v = vec![false; n];
        for &i in &idx[..keep] {
            v[i] = true;
        }
        v
    };
    let in_model_p = pick(pts3.len(), model_fraction, &mut rng);
    let in_model_l = pick(lines3.len(), line_fraction, &mut rng);
    let mut model = Model::default();
    let mut gt_points = BTreeMap::new();
    for (i, p) in pts3.iter().enumerate() {
        let id = format!("p{i}");
        if in_model_p[i] {
            model.points.push(ModelPoint {
                id,
                xyz: *p,
                cov: None,
                status: Status::Model,
                n_views: 0,
                angle_deg: None,
            });
        } else {
            gt_points.insert(id, *p);
        }
    }
    for (i, (a, b)) in lines3.iter().enumerate() {
        if in_model_l[i] {
            model.lines.push(ModelLine {
                id: format!("l{i}"),
                a: *a,
                b: *b,
                cov: None,
                status: Status::Model,
                n_views: 0,
            });
        }
    }
    let mut observations = Vec::new();
    for f in 0..p_files.len() {
        for (i, row) in nv_c.iter().enumerate() {
            if let Some(Some(c)) = row.get(f) {
                let xy = corners[f]
                    .get(*c)
                    .ok_or_else(|| format!("nview-corners row {}: corner {c} not in view {f}", i + 1))?;
                observations.push(Observation {
                    frame: f,
                    id: format!("p{i}"),
                    measurement: Measurement::Point(Vec2::new(xy[0], xy[1])),
                    sigma: None,
                });
            }
        }
        for (i, row) in nv_l.iter().enumerate() {
            if let Some(Some(s)) = row.get(f) {
                let v =
                    segs[f].get(*s).ok_or_else(|| format!("nview-lines row {}: segment {s} not in view {f}", i + 1))?;
                let seg = Segment::new(Vec2::new(v[0], v[1]), Vec2::new(v[2], v[3]));
                observations.push(Observation {
                    frame: f,
                    id: format!("l{i}"),
                    measurement: Measurement::Line(seg),
                    sigma: None,
                });
            }
        }
    }
    let seq = Sequence {
        root: out.to_path_buf(),
        name: dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or("vgg".into()),
        units: "reference".into(),
        camera: cameras[&0],
        pixel_sigma: 0.7,
        model,
        observations,
        frames: Vec::new(),
        n_frames: p_files.len(),
        cameras,
        priors: BTreeMap::new(),
        ground_truth,
        ground_truth_points: gt_points,
    };
    crate::sequence::write_sequence(&seq, out, true)?;
    let fdir = out.join("frames");
    std::fs::create_dir_all(&fdir).map_err(|e| format!("{}: {e}", fdir.display()))?;
    for (i, img) in images.iter().enumerate() {
        let dest = fdir.join(format!("{i:04}.pgm"));
        std::fs::copy(img, &dest).map_err(|e| format!("{} -> {}: {e}", img.display(), dest.display()))?;
    }
    Ok(format!(
        "wrote {}: {} frames, {} observations, model of {} points and {} lines, {} held-out points",
        out.display(),
        seq.n_frames,
        seq.observations.len(),
        seq.model.points.len(),
        seq.model.lines.len(),
        seq.ground_truth_points.len()
    ))
}

fn find_name(dir: &Path, sub: &str, suffix: &str) -> Result<String, String> {
    let d = dir.join(sub);
    std::fs::read_dir(&d)
        .map_err(|e| format!("{}: {e}", d.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .find(|n| n.ends_with(suffix))
        .ok_or_else(|| format!("{}: no *{suffix} file", d.display()))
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
