//! Monte-Carlo reproductions of the thesis' synthetic tables
//! (`waymark experiment NAME`). Each experiment returns typed rows; the
//! CLI prints them beside the thesis' numbers and writes their CSV.

pub mod box_extension;
pub mod camera_errors;
pub mod consistency;
pub mod covariance;
pub mod fragmentation;
pub mod ls_lines;
pub mod outliers;
pub mod sampling;
// (the scenes sit below both the experiments and `synth`)
pub use crate::research::scenes;
pub mod thesis_tables;

use crate::error::Invalid;
use crate::estimators::{LineCorrespondence, PointCorrespondence, PoseProblem};
use crate::geometry::{Intrinsics, Pose, Segment, Vec3, Vec6};
use rand::rngs::StdRng;
use rand::SeedableRng;

/// What every experiment prints and writes.
pub struct Report {
    /// The table for the terminal, ours beside the thesis'.
    pub table: String,
    /// The CSV, header included.
    pub csv: String,
    /// Further CSVs: (suffix put before the file's extension, CSV).
    pub extra: Vec<(String, String)>,
}

impl Report {
    pub fn new(table: String, csv: String) -> Self {
        Report { table, csv, extra: Vec::new() }
    }
}

/// `dir/name.csv` with `suffix` before the extension: `dir/name-noise.csv`.
pub fn suffixed(path: &std::path::Path, suffix: &str) -> std::path::PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match path.extension() {
        Some(e) => format!("{stem}{suffix}.{}", e.to_string_lossy()),
        None => format!("{stem}{suffix}"),
    };
    path.with_file_name(name)
}

/// The experiments `waymark experiment` knows, with their default trial counts (the thesis').
pub const EXPERIMENTS: &[(&str, usize, &str)] = &[
    ("ls-lines", 100, "Tables 2.3-2.4: r_and_t against r_then_t on the outdoor scene"),
    ("fragmentation", 1000, "Tables 2.5-2.6: r_and_t_img against r_and_t_mod under line fragmentation"),
    ("covariance", 1000, "Table 4.1 (image-noise rows): computed against experimental pose std"),
    ("sampling", 1, "Table 2.2: the 12 tetrahedral starts without an initial estimate"),
    ("box", 50, "Table 4.2: model extension and refinement on the box, batch mode, 0-20 mm model noise"),
    ("box-sequence", 50, "Fig. 4.3: the box in sequential mode (batches of 2 frames), 5 mm model noise"),
    ("consistency", 500, "NEES of poses and triangulated points, and the fraction inside the 3-sigma ellipsoids"),
    (
        "center-offset",
        500,
        "Tables 5.2-5.3: induced-stereo depth error from a wrong principal point, and against image noise",
    ),
    ("focal", 1, "Table 5.4 (synthetic): the pose with the focal length scaled"),
    ("outliers", 100, "Section 3.5: robust estimators under 0-50 % mismatched lines, and the two hard cases"),
];

/// Runs one experiment by name.
pub fn run(name: &str, trials: Option<usize>, seed: u64) -> Result<Report, Invalid> {
    let default = EXPERIMENTS.iter().find(|e| e.0 == name).map(|e| e.1).ok_or_else(|| {
        let names: Vec<_> = EXPERIMENTS.iter().map(|e| e.0).collect();
        Invalid(format!("unknown experiment '{name}' (expected one of: {})", names.join(", ")))
    })?;
    let trials = trials.unwrap_or(default);
    if trials == 0 {
        return Err(Invalid::new("--trials must be at least 1"));
    }
    Ok(match name {
        "ls-lines" => ls_lines::report(&ls_lines::run(trials, seed)),
        "fragmentation" => fragmentation::report(&fragmentation::run(trials, seed)),
        "covariance" => covariance::report(&covariance::run(trials, seed)),
        "outliers" => outliers::report(&outliers::run(trials, seed)),
        "consistency" => consistency::report(&consistency::run(trials, seed)),
        "center-offset" => {
            let (a, b) = camera_errors::offsets_report(&camera_errors::run_offsets(trials, seed));
            Report { table: format!("{}\n{}", a.table, b.table), csv: a.csv, extra: vec![("-noise".into(), b.csv)] }
        }
        "focal" => camera_errors::focal_report(&camera_errors::run_focal()),
        "box" => box_extension::box_report(&box_extension::run_box(trials, seed)),
        "box-sequence" => box_extension::sequence_report(&box_extension::run_sequence(trials, seed)),
        _ => sampling::report(&sampling::run(seed)),
    })
}

/// A reproducible generator for one (row, trial) of an experiment, so that
/// rows do not share noise and a row's numbers do not depend on the others.
pub fn trial_rng(seed: u64, row: u64, trial: u64) -> StdRng {
    let mix = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(row.wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add(trial.wrapping_mul(0x1656_67B1_9E37_79F9));
    StdRng::seed_from_u64(mix)
}

/// The pose a solve starts from: the truth turned 1 degree and moved by 1 %
/// of the scene distance, so that the zero-noise rows show convergence
/// rather than a start at the answer.
pub fn offset_start(truth: &Pose, scene_distance: f64) -> Pose {
    let d = 1f64.to_radians() / 3f64.sqrt();
    let c = 0.01 * scene_distance / 3f64.sqrt();
    truth.perturbed(&Vec6::new(d, -d, d, c, c, -c))
}

/// A line problem from true scene lines and their (noisy) image segments.
pub fn line_problem(
    camera: Intrinsics,
    lines: &[scenes::SceneLine],
    segments: Vec<Segment>,
    sigma: f64,
) -> PoseProblem {
    let mut p = PoseProblem::new(camera);
    for (l, s) in lines.iter().zip(segments) {
        p.lines.push(LineCorrespondence {
            id: l.id.clone(),
            a: l.a,
            b: l.b,
            segment: s,
            sigma,
            model_cov: None,
            end_sigma: None,
        });
    }
    p
}

/// A point problem from model points and their pixels.
pub fn point_problem(
    camera: Intrinsics,
    pts: &[(String, Vec3)],
    uvs: Vec<crate::geometry::Vec2>,
    sigma: f64,
) -> PoseProblem {
    let mut p = PoseProblem::new(camera);
    for ((id, xyz), uv) in pts.iter().zip(uvs) {
        p.points.push(PointCorrespondence { id: id.clone(), xyz: *xyz, uv, sigma, model_cov: None, cov: None });
    }
    p
}

/// A pose problem with no initial estimate and mismatches: a random pose
/// (rotation up to about 170 degrees, center within 1 unit), `n` points 4-8
/// units in front of it on a 640 x 480 camera (f = 500) with uniform noise
/// of 1 px, and each point's pixel replaced by a uniform one in the image
/// with probability `outliers`. Returns the problem and the true pose.
pub fn mismatched_problem(rng: &mut StdRng, n: usize, outliers: f64) -> (PoseProblem, Pose) {
    use rand::Rng;
    let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
    let axis = Vec3::new(rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0));
    let center = Vec3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
    let truth = Pose::from_center(crate::geometry::exp_so3(&axis), &center);
    let mut p = PoseProblem::new(k);
    while p.points.len() < n {
        let c = Vec3::new(rng.gen_range(-2.0..2.0), rng.gen_range(-1.5..1.5), rng.gen_range(4.0..8.0));
        let xyz = truth.rotation.inverse() * (c - truth.translation);
        let Some(uv) = k.project(&c) else { continue };
        let mut uv = uv + crate::geometry::Vec2::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
        if rng.gen::<f64>() < outliers {
            uv = crate::geometry::Vec2::new(rng.gen_range(0.0..640.0), rng.gen_range(0.0..480.0));
        }
        let id = format!("p{}", p.points.len());
        p.points.push(PointCorrespondence { id, xyz, uv, sigma: 1.0, model_cov: None, cov: None });
    }
    (p, truth)
}

/// Mean and sample standard deviation of each column.
pub fn column_stats<const N: usize>(rows: &[[f64; N]]) -> ([f64; N], [f64; N]) {
    let n = rows.len().max(1) as f64;
    let mut mean = [0.0; N];
    for r in rows {
        for i in 0..N {
            mean[i] += r[i] / n;
        }
    }
    let mut sd = [0.0; N];
    for r in rows {
        for i in 0..N {
            sd[i] += (r[i] - mean[i]).powi(2);
        }
    }
    let dof = (rows.len().max(2) - 1) as f64;
    for v in &mut sd {
        *v = (*v / dof).sqrt();
    }
    (mean, sd)
}

pub use super::{cells, num};
