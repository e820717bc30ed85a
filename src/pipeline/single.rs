//! One problem at a time, from a JSON file ([`crate::io::problems`]):
//! `waymark pose` (every problem of the file solved) and `waymark
//! triangulate` (one point from its views).

use crate::error::{Error, Result, SeqError};
use crate::geometry::Vec2;
use crate::io::problems::{read_json, read_problems, Loaded, ResultJson, TriangulateJson};
use std::path::Path;

/// `waymark pose`: every problem of a JSON file solved with `variant` (from
/// its `initial` pose, or with none by sampling `samples` rotations), as
/// `{"results": [...]}`; each solved `repeat` times (at least once), its
/// `time_ms` the least of them.
pub fn solve_file(
    file: &Path,
    variant: crate::estimators::Variant,
    samples: usize,
    repeat: usize,
) -> Result<serde_json::Value> {
    use crate::estimators::{estimate_pose, estimate_pose_without_initial, SamplingOptions, SolveOptions};
    let group = crate::geometry::RotationGroup::from_size(samples)
        .ok_or_else(|| Error::Options(format!("--samples must be 12, 24 or 60, not {samples}")))?;
    let opts = SolveOptions::default();
    let sampling = SamplingOptions { group, refine: variant, ..SamplingOptions::default() };
    let solve = |loaded: &Loaded| match &loaded.initial {
        Some(start) => estimate_pose(&loaded.problem, variant, start, None, &opts),
        None => estimate_pose_without_initial(&loaded.problem, &sampling, &opts).map(|r| r.best),
    };
    let mut out = Vec::new();
    for loaded in read_problems(file)? {
        let t0 = std::time::Instant::now();
        let result = solve(&loaded);
        let mut best = t0.elapsed().as_secs_f64() * 1e3;
        for _ in 1..repeat {
            let t0 = std::time::Instant::now();
            let _ = solve(&loaded);
            best = best.min(t0.elapsed().as_secs_f64() * 1e3);
        }
        out.push(ResultJson::from_result(&result, best));
    }
    Ok(serde_json::json!({ "results": out }))
}

/// `waymark triangulate`: the point of a JSON file's views, however loosely
/// they fix it (its `cov` says how loosely: model extension's uncertainty
/// gate is off), as `{"xyz", "cov", "angle_deg", "n_views"}`.
pub fn triangulate_file(file: &Path) -> Result<serde_json::Value> {
    let views = read_views(file)?;
    let opts = crate::extension::TriangulationOptions { max_relative_sigma: f64::INFINITY, ..Default::default() };
    let t = crate::extension::triangulate(&views, &opts).map_err(|e| SeqError::file(file, e.to_string()))?;
    let cov: Vec<f64> = t.cov.transpose().iter().copied().collect();
    Ok(
        serde_json::json!({"xyz": [t.xyz.x, t.xyz.y, t.xyz.z], "cov": cov, "angle_deg": t.angle_deg, "n_views": t.n_views}),
    )
}

/// Reads the views of a `waymark triangulate` file.
pub fn read_views(path: &Path) -> Result<Vec<crate::extension::View>, SeqError> {
    let t: TriangulateJson = read_json(path)?;
    t.views
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            v.camera.check().map_err(|e| e.context(format!("view {i}: camera")).in_file(path))?;
            let pose = v.pose.to_pose().map_err(|e| e.context(format!("view {i}")).in_file(path))?;
            let sigma = v.sigma.unwrap_or(1.0);
            if !(sigma.is_finite() && sigma > 0.0 && v.uv.iter().all(|x| x.is_finite())) {
                return Err(SeqError::file(path, format!("view {i}: uv must be finite and sigma positive")));
            }
            Ok(crate::extension::View {
                camera: v.camera,
                pose,
                pose_cov: None,
                uv: Vec2::from(v.uv),
                sigma,
                cov: None,
                model_terms: None,
            })
        })
        .collect()
}
