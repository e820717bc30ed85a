//! The results folder (`waymark run --results DIR`): `poses.json`,
//! `model.json` and `trajectory_<variant>.tum`, each written whole.

use crate::frame::FrameResult;
use crate::io::write_atomic;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::Path;

/// One `poses.json` record; a failed frame has `null` pose fields, never NaN.
pub fn pose_record(r: &FrameResult) -> Value {
    match &r.result {
        Ok(e) => {
            let outliers: Vec<&str> = e
                .observations
                .iter()
                .enumerate()
                .filter(|(_, o)| !o.inlier)
                .map(|(i, _)| r.problem.obs_id(i))
                .collect();
            let leverage: serde_json::Map<String, Value> = e
                .observations
                .iter()
                .enumerate()
                .map(|(i, o)| (r.problem.obs_id(i).to_string(), json!(o.hat)))
                .collect();
            // (q and -q are one rotation: written with w >= 0)
            let q = canonical(e.pose.rotation.quaternion());
            let t = e.pose.translation;
            let c = e.pose.center();
            json!({
                "frame": r.frame, "variant": r.variant.name(), "status": r.status(),
                "q": [q.w, q.i, q.j, q.k], "t": [t.x, t.y, t.z], "center": [c.x, c.y, c.z],
                "cov": e.covariance.transpose().iter().copied().collect::<Vec<f64>>(),
                "rms_px": e.rms_px, "sigma0": e.sigma0, "dof": e.dof, "n_obs": r.n_obs(), "n_inliers": e.n_inliers(), "outliers": outliers,
                "leverage": leverage, "iterations": e.iterations, "time_ms": r.time_ms,
            })
        }
        Err(why) => json!({
            "frame": r.frame, "variant": r.variant.name(), "status": format!("failed: {why}"),
            "q": null, "t": null, "center": null, "cov": null, "rms_px": null, "sigma0": null, "dof": null,
            "n_obs": r.n_obs(), "n_inliers": 0, "outliers": Vec::<String>::new(),
            "leverage": {}, "iterations": null, "time_ms": r.time_ms,
        }),
    }
}

/// The record that ends the `poses.json` of an interrupted run.
pub fn interrupted_record(done: usize, total: usize) -> Value {
    json!({
        "frame": done, "variant": null, "status": format!("interrupted: {done} of {total} frames done"),
        "q": null, "t": null, "center": null, "cov": null, "rms_px": null, "sigma0": null, "dof": null,
        "n_obs": null, "n_inliers": null, "outliers": Vec::<String>::new(), "leverage": {}, "iterations": null,
        "time_ms": null,
    })
}

/// TUM trajectory lines `frame tx ty tz qx qy qz qw`, camera to world.
pub fn tum(results: &[FrameResult]) -> String {
    tum_poses(results.iter().filter_map(|r| r.result.as_ref().ok().map(|e| (r.frame, e.pose))))
}

/// A unit quaternion with `w >= 0` (the same rotation).
fn canonical(q: &nalgebra::Quaternion<f64>) -> nalgebra::Quaternion<f64> {
    if q.w < 0.0 {
        -q
    } else {
        *q
    }
}

/// The same layout for any poses (the ground truth's, say).
pub fn tum_poses(poses: impl Iterator<Item = (usize, crate::geometry::Pose)>) -> String {
    let mut s = String::from("# frame tx ty tz qx qy qz qw (camera to world)\n");
    for (frame, pose) in poses {
        let c = pose.center();
        let q = pose.rotation.inverse();
        let q = canonical(q.quaternion());
        // (+ 0.0 writes a negative zero as 0)
        let v = [c.x, c.y, c.z, q.i, q.j, q.k, q.w].map(|x| x + 0.0);
        let _ = writeln!(s, "{frame} {} {} {} {} {} {} {}", v[0], v[1], v[2], v[3], v[4], v[5], v[6]);
    }
    s
}

/// Writes the whole results folder, and `trajectory_ground_truth.tum` when
/// there is ground truth, in the variants' layout (so that `evo_ape tum
/// trajectory_ground_truth.tum trajectory_<variant>.tum` works as it is).
pub fn write_results(
    dir: &Path,
    model: &crate::model::Model,
    per_variant: &[Vec<FrameResult>],
    ground_truth: &std::collections::BTreeMap<usize, crate::geometry::Pose>,
) -> Result<(), crate::Error> {
    let variants: Vec<_> = per_variant.iter().filter_map(|v| v.first().map(|r| r.variant)).collect();
    let mut w = ResultsWriter::create(dir, &variants, ground_truth)?;
    let frames = per_variant.iter().map(|v| v.len()).max().unwrap_or(0);
    let mut this = Vec::new();
    for f in 0..frames {
        this.clear();
        this.extend(per_variant.iter().filter_map(|v| v.get(f)));
        w.frame_refs(&this)?;
    }
    w.finish(model, None)
}

/// The results folder written as the frames come (a long run keeps none
/// of them): `poses.json` and the trajectories grow in temporary files,
/// renamed into place with `model.json` by [`ResultsWriter::finish`]. The
/// files are byte for byte those [`write_results`] writes.
pub struct ResultsWriter {
    dir: std::path::PathBuf,
    poses: crate::io::AtomicFile,
    records: usize,
    tums: Vec<(crate::estimators::Variant, crate::io::AtomicFile)>,
}

impl ResultsWriter {
    /// Creates `dir` and writes `trajectory_ground_truth.tum` (when there is ground truth).
    pub fn create(
        dir: &Path,
        variants: &[crate::estimators::Variant],
        ground_truth: &std::collections::BTreeMap<usize, crate::geometry::Pose>,
    ) -> Result<ResultsWriter, crate::Error> {
        std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))?;
        if !ground_truth.is_empty() {
            let text = tum_poses(ground_truth.iter().map(|(f, p)| (*f, *p)));
            write_atomic(&dir.join("trajectory_ground_truth.tum"), text.as_bytes())?;
        }
        let poses = crate::io::AtomicFile::create(&dir.join("poses.json"))?;
        let mut tums = Vec::new();
        for &v in variants {
            let mut f = crate::io::AtomicFile::create(&dir.join(format!("trajectory_{}.tum", v.name())))?;
            f.write(tum_poses(std::iter::empty()).as_bytes())?;
            tums.push((v, f));
        }
        Ok(ResultsWriter { dir: dir.to_path_buf(), poses, records: 0, tums })
    }

    /// One frame's results (every variant's), in frame order.
    pub fn frame(&mut self, results: &[FrameResult]) -> Result<(), crate::Error> {
        let refs: Vec<&FrameResult> = results.iter().collect();
        self.frame_refs(&refs)
    }

    fn frame_refs(&mut self, results: &[&FrameResult]) -> Result<(), crate::Error> {
        for r in results {
            // as serde_json pretty-prints an array: each element on lines
            // of its own, indented by two spaces (a JSON string holds no
            // raw newline, so indenting every line is exact)
            let text = serde_json::to_string_pretty(&pose_record(r)).map_err(|e| crate::Error::io(&self.dir, e))?;
            let mut piece = String::with_capacity(text.len() + text.len() / 8 + 4);
            piece.push_str(if self.records == 0 { "[\n" } else { ",\n" });
            for (i, line) in text.lines().enumerate() {
                if i > 0 {
                    piece.push('\n');
                }
                piece.push_str("  ");
                piece.push_str(line);
            }
            self.poses.write(piece.as_bytes())?;
            self.records += 1;
            if let (Some((_, tum)), Ok(e)) = (self.tums.iter_mut().find(|(v, _)| *v == r.variant), &r.result) {
                let line = tum_poses(std::iter::once((r.frame, e.pose)));
                tum.write(line.split_once('\n').map_or("", |(_, rest)| rest).as_bytes())?;
            }
        }
        Ok(())
    }

    /// Closes `poses.json` and the trajectories and writes `model.json`.
    /// `interrupted`: `(frames done, frames)` of a run stopped early, which
    /// `poses.json` ends with a record of its own saying so (`variant` and
    /// every pose field null, `frame` the first frame not done).
    pub fn finish(
        mut self,
        model: &crate::model::Model,
        interrupted: Option<(usize, usize)>,
    ) -> Result<(), crate::Error> {
        if let Some((done, total)) = interrupted {
            let text = serde_json::to_string_pretty(&interrupted_record(done, total))
                .map_err(|e| crate::Error::io(&self.dir, e))?;
            let mut piece = String::from(if self.records == 0 { "[\n" } else { ",\n" });
            piece.push_str(&text.lines().map(|l| format!("  {l}")).collect::<Vec<_>>().join("\n"));
            self.poses.write(piece.as_bytes())?;
            self.records += 1;
        }
        self.poses.write(if self.records == 0 { b"[]" } else { b"\n]" })?;
        self.poses.commit()?;
        let text =
            serde_json::to_string_pretty(&model.to_results_json()).map_err(|e| crate::Error::io(&self.dir, e))?;
        write_atomic(&self.dir.join("model.json"), text.as_bytes())?;
        for (_, f) in self.tums {
            f.commit()?;
        }
        Ok(())
    }
}
