//! Chapter 5 on synthetic data: `center-offset` (section 5.3.1, Tables 5.2
//! and 5.3) and `focal` (section 5.4, Table 5.4's synthetic rows).
//!
//! The scene of section 5.3.1: a hallway like that of chapter 2 (8 ft wide,
//! 10 ft high, a door 40 ft away), 20 points on the door, the far corners
//! and the walls 32-40 ft away, 9 of which (spread in height and depth)
//! give each frame's pose
//! (`r_and_t`); a 512 x 512 camera with a 24 degree field of view, 5 ft up,
//! two frames 2 ft apart sideways, both looking at the door's center. Depths
//! are triangulated from the two frames (section 4.3) in the first frame's
//! camera axes.
//!
//! Eq. 5.29 is first order. With parallel optical axes instead, each camera
//! sees the scene off-center on its own side, the second-order terms move
//! the two centers along their axes in opposite directions (about 0.013 ft
//! at 37 ft), the baseline turns, and the computed depth errors come out at
//! about half the prediction (measured: 0.039 against 0.088 % at 10,10 px).

use super::{num, offset_start, trial_rng, Report};
use crate::estimators::{estimate_pose, PointCorrespondence, PoseProblem, SolveOptions, Variant};
use crate::extension::{triangulate, TriangulationOptions, View};
use crate::geometry::{Intrinsics, Pose, Vec2, Vec3};
use crate::research::sensitivity::{predicted_depth_error_pct, Setting};
use rand::Rng;

/// Table 5.2's offsets (pixels).
pub const OFFSETS: [(f64, f64); 5] = [(10.0, 0.0), (10.0, 10.0), (20.0, 20.0), (30.0, 30.0), (50.0, 50.0)];
/// Table 5.3's uniform image noise, +/- pixels.
pub const NOISE_PX: [f64; 10] = [0.0, 0.1, 0.2, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0];
/// Table 5.3's offset.
pub const NOISE_OFFSET: (f64, f64) = (30.0, 30.0);
/// Table 5.4's focal scales and more.
pub const FOCAL_SCALES: [f64; 5] = [1.0, 0.928, 1.045, 1.1, 0.8];

pub struct Scene {
    pub camera: Intrinsics,
    pub poses: [Pose; 2],
    pub points: Vec<(String, Vec3)>,
    /// Indices into `points` of the 9 that give the pose.
    pub pose_points: Vec<usize>,
}

pub fn scene() -> Scene {
    let mut pts: Vec<Vec3> = vec![
        Vec3::new(-1.5, 40.0, 0.0),
        Vec3::new(1.5, 40.0, 7.0),
        Vec3::new(1.5, 40.0, 0.0),
        Vec3::new(-1.5, 40.0, 7.0),
        Vec3::new(-4.0, 40.0, 0.0),
        Vec3::new(4.0, 40.0, 10.0),
        Vec3::new(4.0, 40.0, 0.0),
        Vec3::new(-4.0, 40.0, 10.0),
    ];
    for (i, y) in [32.0, 36.0, 38.5].iter().enumerate() {
        for (x, z) in [(-4.0, 1.5), (4.0, 8.5), (4.0, 2.0), (-4.0, 8.0)] {
            pts.push(Vec3::new(x, *y, z + 0.3 * i as f64));
        }
    }
    let points: Vec<(String, Vec3)> = pts.into_iter().enumerate().map(|(i, p)| (format!("s{i}"), p)).collect();
    let target = Vec3::new(0.0, 40.0, 4.5);
    let side = Vec3::new(1.0, 0.0, 0.0);
    let eye = Vec3::new(0.0, 0.0, 5.0);
    let poses = [Pose::look_at(&(eye - side), &target, &Vec3::z()), Pose::look_at(&(eye + side), &target, &Vec3::z())];
    // the model that gives the pose: door and corner ends and wall points, as
    // many above the camera as below and 32-40 ft deep (a frontal plane of
    // pose points would let T_x, T_y trade with the rotation, section 5.2)
    let pose_points = vec![0, 1, 5, 7, 8, 9, 14, 15, 18];
    Scene { camera: Intrinsics::from_fov(512.0, 512.0, 24.0, 24.0), poses, points, pose_points }
}

/// Each point's pixels in both frames, with uniform noise of +/- `noise`.
fn pixels(s: &Scene, noise: f64, rng: &mut impl Rng) -> Vec<[Vec2; 2]> {
    let mut jitter = || if noise > 0.0 { rng.gen_range(-noise..noise) } else { 0.0 };
    s.points
        .iter()
        .map(|(_, p)| {
            let f = |pose: &Pose| s.camera.project(&pose.transform(p)).expect("in front");
            let (a, b) = (f(&s.poses[0]), f(&s.poses[1]));
            [a + Vec2::new(jitter(), jitter()), b + Vec2::new(jitter(), jitter())]
        })
        .collect()
}

/// A frame's pose from the 9 pose points under the assumed intrinsics.
fn solve(s: &Scene, k: &Intrinsics, frame: usize, uvs: &[[Vec2; 2]], sigma: f64) -> Option<Pose> {
    let mut prob = PoseProblem::new(*k);
    for &i in &s.pose_points {
        prob.points.push(PointCorrespondence {
            id: s.points[i].0.clone(),
            xyz: s.points[i].1,
            uv: uvs[i][frame],
            sigma,
            model_cov: None,
            cov: None,
        });
    }
    estimate_pose(&prob, Variant::RAndT, &offset_start(&s.poses[frame], 40.0), None, &SolveOptions::default())
        .ok()
        .map(|e| e.pose)
}

/// Per point: (estimated depth, true depth, eq. 5.29's prediction) in the
/// first frame's camera, under the assumed intrinsics `k`.
fn depths(s: &Scene, k: &Intrinsics, uvs: &[[Vec2; 2]], sigma: f64, offset: (f64, f64)) -> Vec<(f64, f64, f64)> {
    let (Some(p0), Some(p1)) = (solve(s, k, 0, uvs, sigma), solve(s, k, 1, uvs, sigma)) else { return Vec::new() };
    let opts = TriangulationOptions { min_angle_deg: 0.0, max_relative_sigma: f64::INFINITY, ..Default::default() };
    s.points
        .iter()
        .zip(uvs)
        .filter_map(|((_, x), uv)| {
            let view = |pose: Pose, uv: Vec2| View {
                camera: *k,
                pose,
                pose_cov: None,
                uv,
                sigma,
                cov: None,
                model_terms: None,
            };
            let t = triangulate(&[view(p0, uv[0]), view(p1, uv[1])], &opts).ok()?;
            let truth = s.poses[0].transform(x);
            let r = truth.normalize();
            Some((p0.transform(&t.xyz).z, truth.z, predicted_depth_error_pct(offset.0, offset.1, s.camera.focal(), &r)))
        })
        .collect()
}

#[derive(Clone, Debug)]
pub struct OffsetRow {
    pub offset_x: f64,
    pub offset_y: f64,
    /// Mean |eq. 5.29| over the 20 points, percent.
    pub predicted_pct: f64,
    /// Mean |depth error| over the 20 points, percent.
    pub computed_pct: f64,
}

#[derive(Clone, Debug)]
pub struct NoiseRow {
    pub noise_px: f64,
    pub noise_only_pct: f64,
    pub with_offset_pct: f64,
    pub trials: usize,
}

fn mean_abs_pct(d: &[(f64, f64, f64)]) -> (f64, f64) {
    let n = d.len().max(1) as f64;
    let computed = d.iter().map(|(e, t, _)| (100.0 * (e - t) / t).abs()).sum::<f64>() / n;
    let predicted = d.iter().map(|(_, _, p)| p.abs()).sum::<f64>() / n;
    (computed, predicted)
}

/// Table 5.2 (exact data) and Table 5.3 (`trials` draws of uniform noise a row).
pub fn run_offsets(trials: usize, seed: u64) -> (Vec<OffsetRow>, Vec<NoiseRow>) {
    let s = scene();
    let exact = pixels(&s, 0.0, &mut trial_rng(seed, 0, 0));
    let offsets = OFFSETS
        .iter()
        .map(|&(dx, dy)| {
            let k = Setting::Center { dx, dy }.apply(&s.camera);
            let (computed_pct, predicted_pct) = mean_abs_pct(&depths(&s, &k, &exact, 1.0, (dx, dy)));
            OffsetRow { offset_x: dx, offset_y: dy, predicted_pct, computed_pct }
        })
        .collect();
    let k_off = Setting::Center { dx: NOISE_OFFSET.0, dy: NOISE_OFFSET.1 }.apply(&s.camera);
    let noise = NOISE_PX
        .iter()
        .enumerate()
        .map(|(row, &n)| {
            let (mut plain, mut off, mut count) = (0.0, 0.0, 0usize);
            let reps = if n == 0.0 { 1 } else { trials };
            for t in 0..reps {
                // the same noisy pixels with and without the offset
                let uvs = pixels(&s, n, &mut trial_rng(seed, 10 + row as u64, t as u64));
                let sigma = (n / 3f64.sqrt()).max(0.1);
                let (a, b) =
                    (depths(&s, &s.camera, &uvs, sigma, (0.0, 0.0)), depths(&s, &k_off, &uvs, sigma, NOISE_OFFSET));
                if a.is_empty() || b.is_empty() {
                    continue;
                }
                plain += mean_abs_pct(&a).0;
                off += mean_abs_pct(&b).0;
                count += 1;
            }
            let c = count.max(1) as f64;
            NoiseRow { noise_px: n, noise_only_pct: plain / c, with_offset_pct: off / c, trials: count }
        })
        .collect();
    (offsets, noise)
}

pub fn offsets_report(rows: &(Vec<OffsetRow>, Vec<NoiseRow>)) -> (Report, Report) {
    let (offsets, noise) = rows;
    let th2 = super::thesis_tables::TABLE_5_2;
    let mut table = String::from(
        "Table 5.2: % depth error from a wrong principal point, synthetic hallway, 2 ft baseline (thesis in brackets)\n",
    );
    table += &format!("{:>10}{:>10}{:>22}{:>22}\n", "offset x", "offset y", "predicted % (5.29)", "computed %");
    let mut csv = String::from("offset_x,offset_y,predicted_pct,computed_pct\n");
    for r in offsets {
        let th = th2.iter().find(|t| t[0] == r.offset_x && t[1] == r.offset_y);
        let b = |i: usize| th.map_or(String::new(), |t| format!("[{:.3}]", t[i]));
        table += &format!(
            "{:>10.0}{:>10.0}{:>12.3}{:>10}{:>12.3}{:>10}\n",
            r.offset_x,
            r.offset_y,
            r.predicted_pct,
            b(2),
            r.computed_pct,
            b(3)
        );
        csv += &format!("{},{},{},{}\n", num(r.offset_x), num(r.offset_y), num(r.predicted_pct), num(r.computed_pct));
    }
    let th3 = super::thesis_tables::TABLE_5_3;
    let mut t3 = format!(
        "Table 5.3: % depth error with uniform image noise, without and with a {},{} px offset, {} trials a row (thesis in brackets)\n",
        NOISE_OFFSET.0,
        NOISE_OFFSET.1,
        noise.iter().map(|r| r.trials).max().unwrap_or(0)
    );
    t3 += &format!("{:>10}{:>22}{:>22}\n", "+/- px", "noise only %", "with offset %");
    let mut csv3 = String::from("noise_px,noise_only_pct,with_offset_pct\n");
    for r in noise {
        let th = th3.iter().find(|t| t[0] == r.noise_px);
        let b = |i: usize| th.map_or(String::new(), |t| format!("[{:.3}]", t[i]));
        t3 += &format!(
            "{:>10.1}{:>12.3}{:>10}{:>12.3}{:>10}\n",
            r.noise_px,
            r.noise_only_pct,
            b(1),
            r.with_offset_pct,
            b(2)
        );
        csv3 += &format!("{},{},{}\n", num(r.noise_px), num(r.noise_only_pct), num(r.with_offset_pct));
    }
    (Report::new(table, csv), Report::new(t3, csv3))
}

#[derive(Clone, Debug)]
pub struct FocalRow {
    pub focal_scale: f64,
    /// The world origin in camera axes.
    pub t: Vec3,
    pub angle_deg: f64,
    pub axis: Vec3,
    /// Mean depth of the 9 pose points in the camera frame.
    pub mean_depth: f64,
}

/// Table 5.4's synthetic rows: the first frame's pose from the 9 points
/// (exact pixels) with the focal length scaled.
pub fn run_focal() -> Vec<FocalRow> {
    let s = scene();
    let uvs = pixels(&s, 0.0, &mut trial_rng(0, 0, 0));
    FOCAL_SCALES
        .iter()
        .filter_map(|&scale| {
            let k = Setting::Focal(scale).apply(&s.camera);
            let pose = solve(&s, &k, 0, &uvs, 1.0)?;
            let (axis, angle) =
                pose.rotation.axis_angle().map(|(a, t)| (a.into_inner(), t)).unwrap_or((Vec3::z(), 0.0));
            let mean_depth = s.pose_points.iter().map(|&i| pose.transform(&s.points[i].1).z).sum::<f64>()
                / s.pose_points.len() as f64;
            Some(FocalRow { focal_scale: scale, t: pose.translation, angle_deg: angle.to_degrees(), axis, mean_depth })
        })
        .collect()
}

pub fn focal_report(rows: &[FocalRow]) -> Report {
    let mut table = String::from(
        "Table 5.4 (synthetic): the pose with the focal length scaled; translation = world origin in camera axes (ft)\n",
    );
    table += &format!(
        "{:>7}{:>10}{:>10}{:>10}{:>11}{:>8}{:>8}{:>8}{:>12}\n",
        "scale", "T_x", "T_y", "T_z", "angle deg", "A_x", "A_y", "A_z", "mean depth"
    );
    let mut csv = String::from("focal_scale,t_x,t_y,t_z,angle_deg,axis_x,axis_y,axis_z,mean_depth\n");
    for r in rows {
        table += &format!(
            "{:>7.3}{:>10.3}{:>10.3}{:>10.3}{:>11.3}{:>8.3}{:>8.3}{:>8.3}{:>12.3}\n",
            r.focal_scale, r.t.x, r.t.y, r.t.z, r.angle_deg, r.axis.x, r.axis.y, r.axis.z, r.mean_depth
        );
        let v = [r.focal_scale, r.t.x, r.t.y, r.t.z, r.angle_deg, r.axis.x, r.axis.y, r.axis.z, r.mean_depth];
        csv += &(v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(",") + "\n");
    }
    table += "(thesis, synthetic: scale 1.000 T = (4.004, -3.994, 60.011), 120.015 deg; 0.928: (4.013, -4.002, 58.048), 120.016 deg)\n";
    Report::new(table, csv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scene_is_seen_by_both_frames() {
        let s = scene();
        assert_eq!((s.points.len(), s.pose_points.len()), (20, 9));
        for pose in &s.poses {
            for (id, p) in &s.points {
                let uv = s.camera.project(&pose.transform(p)).unwrap();
                assert!(s.camera.contains(&uv), "{id} at {uv:?}");
            }
        }
    }
}
