//! Table 4.1: `r_and_t` on the 9 points of the A211 room with Gaussian
//! image noise, and with Gaussian noise on the model points whose
//! covariance section 4.2 carries into the image; the experimental standard
//! deviations of the pose errors (world axes) against the average computed
//! ones (the square roots of the diagonal of `(J^T V^-1 J)^-1`, eq. C.3).

use super::{cells, column_stats, num, offset_start, scenes, thesis_tables, trial_rng, Report};
use crate::estimators::{estimate_pose, SolveOptions, Variant};
use rand_distr::{Distribution, Normal};

pub const IMG_SIGMA_PX: [f64; 3] = [1.0, 3.0, 5.0];

/// The rows of Table 4.1: (image sigma px, model sigma ft). The model-noise
/// rows carry each model point's covariance into the image (section 4.2).
pub const SETTINGS: [(f64, f64); 6] = [(1.0, 0.0), (3.0, 0.0), (5.0, 0.0), (1.0, 0.5), (1.0, 1.0), (3.0, 1.0)];

#[derive(Clone, Debug)]
pub struct Row {
    /// `experimental` or `computed`.
    pub kind: &'static str,
    pub points: usize,
    pub img_sigma_px: f64,
    pub model_sigma: f64,
    /// Std of the camera-center error along the world axes, ft.
    pub t: [f64; 3],
    /// Std of the rotation error about the world axes, degrees.
    pub rot_deg: [f64; 3],
    pub trials: usize,
    pub failures: usize,
}

pub fn run(trials: usize, seed: u64) -> Vec<Row> {
    run_settings(&SETTINGS, trials, seed, true)
}

/// [`run`] over other (image sigma, model sigma) settings; with
/// `carry_model_cov` false the estimator is not told the model's
/// covariance (the negative control of section 4.2).
pub fn run_settings(settings: &[(f64, f64)], trials: usize, seed: u64, carry_model_cov: bool) -> Vec<Row> {
    let k = scenes::room_camera();
    let truth = scenes::room_pose();
    let pts = scenes::room_points();
    let opts = SolveOptions::default();
    let mut out = Vec::new();
    for (si, &(sigma, model_sigma)) in settings.iter().enumerate() {
        let noise = Normal::new(0.0, sigma).expect("positive sigma");
        let model_noise = Normal::new(0.0, model_sigma.max(1e-300)).expect("sigma");
        let mut errs = Vec::new();
        let mut computed = Vec::new();
        let mut failures = 0;
        for t in 0..trials {
            let mut rng = trial_rng(seed, si as u64, t as u64);
            let uvs = pts
                .iter()
                .map(|(_, p)| {
                    let uv = k.project(&truth.transform(p)).expect("in view");
                    uv + crate::geometry::Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng))
                })
                .collect();
            let mut prob = super::point_problem(k, &pts, uvs, sigma);
            if model_sigma > 0.0 {
                // the model the estimator is given: the points moved by the
                // model noise, with that covariance
                for p in &mut prob.points {
                    p.xyz += crate::geometry::Vec3::from_fn(|_, _| model_noise.sample(&mut rng));
                    if carry_model_cov {
                        p.model_cov = Some(crate::geometry::Mat3::identity() * model_sigma * model_sigma);
                    }
                }
            }
            match estimate_pose(&prob, Variant::RAndT, &offset_start(&truth, 14.0), None, &opts) {
                Ok(est) => {
                    let d = est.pose.difference(&truth);
                    errs.push([d[3], d[4], d[5], d[0].to_degrees(), d[1].to_degrees(), d[2].to_degrees()]);
                    let c = est.covariance;
                    computed.push([
                        c[(3, 3)].sqrt(),
                        c[(4, 4)].sqrt(),
                        c[(5, 5)].sqrt(),
                        c[(0, 0)].sqrt().to_degrees(),
                        c[(1, 1)].sqrt().to_degrees(),
                        c[(2, 2)].sqrt().to_degrees(),
                    ]);
                }
                Err(_) => failures += 1,
            }
        }
        let (_, sd) = column_stats(&errs);
        let (avg, _) = column_stats(&computed);
        for (kind, v) in [("experimental", sd), ("computed", avg)] {
            out.push(Row {
                kind,
                points: pts.len(),
                img_sigma_px: sigma,
                model_sigma,
                t: [v[0], v[1], v[2]],
                rot_deg: [v[3], v[4], v[5]],
                trials,
                failures,
            });
        }
    }
    out
}

pub fn report(rows: &[Row]) -> Report {
    let mut table = String::from(
        "Table 4.1: std of the pose error in world axes, r_and_t on 9 points (ours; thesis below)\n\
         kind          img_px model |    t_x    t_y    t_z (ft) |  rot_x  rot_y  rot_z (deg) | failed\n",
    );
    for kind in ["experimental", "computed"] {
        for r in rows.iter().filter(|r| r.kind == kind) {
            table += &format!(
                "{:<13} {:>6.1} {:>5.1} |{} |{} | {}/{}\n",
                r.kind,
                r.img_sigma_px,
                r.model_sigma,
                cells(&r.t, 7, 3),
                cells(&r.rot_deg, 7, 3),
                r.failures,
                r.trials
            );
            let hit = thesis_tables::TABLE_4_1
                .iter()
                .find(|(k, s, m, _)| *k == kind && *s == r.img_sigma_px && *m == r.model_sigma);
            if let Some((_, _, _, v)) = hit {
                table += &format!("       thesis              |{} |{} |\n", cells(&v[..3], 7, 3), cells(&v[3..], 7, 3));
            }
        }
    }
    let mut csv = String::from("kind,points,img_sigma_px,model_sigma,t_x,t_y,t_z,rot_x_deg,rot_y_deg,rot_z_deg\n");
    for r in rows {
        let v: Vec<String> = r.t.iter().chain(&r.rot_deg).map(|x| num(*x)).collect();
        csv += &format!("{},{},{},{},{}\n", r.kind, r.points, r.img_sigma_px, r.model_sigma, v.join(","));
    }
    Report::new(table, csv)
}
