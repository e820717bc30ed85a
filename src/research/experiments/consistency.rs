//! Are the covariances waymark reports honest? Monte-Carlo trials on the box
//! of section 4.4.1 (see [`super::box_extension`]) with Gaussian image
//! noise: the average normalized estimation error squared (NEES,
//! `e^T C^-1 e`, Bar-Shalom's test) of every frame's pose (6 dof) and of
//! every triangulated new point (3 dof), and the fraction of true camera
//! centers and points inside the 3-sigma ellipsoids the recording draws
//! (`e^T C^-1 e <= 9`; a calibrated Gaussian puts 97.07 % inside for 3 dof).
//!
//! The model is exact here. With model noise every frame's pose shares the
//! model's error, so the views of a point are not independent as section
//! 4.3 takes them; the triangulation adds those cross terms back from each
//! pose's sensitivity to its model points, and
//! [`run_with_model_noise`] checks the result.

use super::box_extension::{marks, sequence, solve, IMAGE_SIGMA_PX};
use super::{num, trial_rng, Report};
use crate::extension::{extend_model, ExtendOptions};
use crate::geometry::{Mat3, Vec3};
use crate::model::Status;

/// P(chi-square with 3 dof <= 9).
pub const INSIDE_3SIGMA_3DOF: f64 = 0.970_709;

#[derive(Clone, Debug)]
pub struct Row {
    /// `pose` or `point`.
    pub quantity: &'static str,
    pub dof: usize,
    pub trials: usize,
    /// Samples (frames or points) over all trials.
    pub samples: usize,
    pub mean_nees: f64,
    /// For `pose`, of the camera center's 3x3 block.
    pub inside_3sigma: f64,
}

impl Row {
    /// Standard error of the mean NEES for independent samples: sqrt(2 dof / n).
    pub fn nees_stderr(&self) -> f64 {
        (2.0 * self.dof as f64 / self.samples.max(1) as f64).sqrt()
    }
    /// Standard error of the inside fraction: sqrt(p (1 - p) / n).
    pub fn inside_stderr(&self) -> f64 {
        (INSIDE_3SIGMA_3DOF * (1.0 - INSIDE_3SIGMA_3DOF) / self.samples.max(1) as f64).sqrt()
    }
}

fn mahalanobis2(e: &Vec3, c: &Mat3) -> Option<f64> {
    let l = c.cholesky()?;
    Some(e.dot(&l.solve(e)))
}

pub fn run(trials: usize, seed: u64) -> Vec<Row> {
    run_with_model_noise(trials, seed, 0.0)
}

/// As [`run`], with uniform noise of +/- `noise_mm` on the model points
/// (and its covariance given), for measuring the approximation above.
pub fn run_with_model_noise(trials: usize, seed: u64, noise_mm: f64) -> Vec<Row> {
    run_with(trials, seed, noise_mm, &ExtendOptions::default())
}

/// As [`run_with_model_noise`], extending the model with `extend` (e.g.
/// sequential mode).
pub fn run_with(trials: usize, seed: u64, noise_mm: f64, extend: &ExtendOptions) -> Vec<Row> {
    let (mut pose_nees, mut center_in, mut poses_n) = (0.0, 0usize, 0usize);
    let (mut point_nees, mut point_in, mut points_n) = (0.0, 0usize, 0usize);
    let (mut ref_nees, mut ref_in, mut refs_n) = (0.0, 0usize, 0usize);
    let new_ids: Vec<String> = marks().into_iter().filter(|m| !m.2).map(|m| m.0).collect();
    for t in 0..trials {
        let mut rng = trial_rng(seed, 200, t as u64);
        let (seq, truth) = sequence(noise_mm, IMAGE_SIGMA_PX, &mut rng);
        let results = solve(&seq);
        for (r, truth) in results.iter().zip(&truth) {
            let Ok(e) = &r.result else { continue };
            let d = e.pose.difference(truth);
            let Some(l) = e.covariance.cholesky() else { continue };
            pose_nees += d.dot(&l.solve(&d));
            let dc: Vec3 = d.fixed_rows::<3>(3).into_owned();
            let cc: Mat3 = e.covariance.fixed_view::<3, 3>(3, 3).into_owned();
            if mahalanobis2(&dc, &cc).is_some_and(|m| m <= 9.0) {
                center_in += 1;
            }
            poses_n += 1;
        }
        let ext = extend_model(&seq, &results, extend);
        for p in ext.model.points.iter().filter(|p| p.status == Status::New && new_ids.contains(&p.id)) {
            let (Some(c), Some(x)) = (p.cov, seq.ground_truth_points.get(&p.id)) else { continue };
            let Some(m) = mahalanobis2(&(p.xyz - x), &c) else { continue };
            point_nees += m;
            point_in += usize::from(m <= 9.0);
            points_n += 1;
        }
        // the model points refined by fusion (with a noisy model only)
        for p in ext.model.points.iter().filter(|p| p.status == Status::Refined) {
            let (Some(c), Some(x)) = (p.cov, seq.ground_truth_points.get(&p.id)) else { continue };
            let Some(m) = mahalanobis2(&(p.xyz - x), &c) else { continue };
            ref_nees += m;
            ref_in += usize::from(m <= 9.0);
            refs_n += 1;
        }
    }
    let frac = |a: usize, n: usize| if n == 0 { f64::NAN } else { a as f64 / n as f64 };
    let mut rows = vec![
        Row {
            quantity: "pose",
            dof: 6,
            trials,
            samples: poses_n,
            mean_nees: frac(1, poses_n) * pose_nees,
            inside_3sigma: frac(center_in, poses_n),
        },
        Row {
            quantity: "point",
            dof: 3,
            trials,
            samples: points_n,
            mean_nees: frac(1, points_n) * point_nees,
            inside_3sigma: frac(point_in, points_n),
        },
    ];
    if refs_n > 0 {
        rows.push(Row {
            quantity: "refined",
            dof: 3,
            trials,
            samples: refs_n,
            mean_nees: ref_nees / refs_n as f64,
            inside_3sigma: frac(ref_in, refs_n),
        });
    }
    rows
}

pub fn report(rows: &[Row]) -> Report {
    let mut table = format!(
        "Consistency: the box, {} frames a trial, {IMAGE_SIGMA_PX} px Gaussian image noise, exact model\n\
         (a calibrated covariance gives mean NEES = dof and {:.1} % inside the 3-sigma ellipsoid)\n\
         {:>8}{:>5}{:>8}{:>9}{:>12}{:>10}{:>12}{:>10}\n",
        super::box_extension::FRAMES,
        100.0 * INSIDE_3SIGMA_3DOF,
        "quantity",
        "dof",
        "trials",
        "samples",
        "mean NEES",
        "+/- se",
        "inside 3σ",
        "+/- se"
    );
    let mut csv = String::from("quantity,dof,trials,mean_nees,inside_3sigma\n");
    for r in rows {
        table += &format!(
            "{:>8}{:>5}{:>8}{:>9}{:>12.3}{:>10.3}{:>11.1}%{:>9.1}%\n",
            r.quantity,
            r.dof,
            r.trials,
            r.samples,
            r.mean_nees,
            r.nees_stderr(),
            100.0 * r.inside_3sigma,
            100.0 * r.inside_stderr()
        );
        csv += &format!("{},{},{},{},{}\n", r.quantity, r.dof, r.trials, num(r.mean_nees), num(r.inside_3sigma));
    }
    Report::new(table, csv)
}
