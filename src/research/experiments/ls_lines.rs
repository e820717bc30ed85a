//! Tables 2.3 and 2.4: `r_and_t` against `r_then_t` on the outdoor scene,
//! uniform noise on each image line's (rho, theta), average absolute errors
//! in camera axes over the trials.

use super::{cells, num, offset_start, scenes, thesis_tables, trial_rng, Report};
use crate::estimators::{estimate_pose, SolveOptions, Variant};
use crate::geometry::{ImageLine, Segment};
use rand::Rng;

#[derive(Clone, Debug)]
pub struct Row {
    pub algorithm: Variant,
    pub lines: usize,
    pub noise_theta_deg: f64,
    pub noise_rho_px: f64,
    /// Mean |rotation error| about the camera axes, degrees.
    pub rot_deg: [f64; 3],
    /// Mean |translation error| along the camera axes, ft.
    pub t: [f64; 3],
    pub trials: usize,
    pub failures: usize,
}

/// The table's noise settings per line set (zero-noise rows included).
pub fn settings() -> Vec<(usize, f64, f64)> {
    let mut v = Vec::new();
    for n in [5, 10, 14, 30] {
        v.push((n, 0.0, 0.0));
        v.push((n, 1.0, 1.0));
        v.push((n, 5.0, 5.0));
        if n == 5 {
            v.push((n, 1.0, 5.0));
            v.push((n, 5.0, 1.0));
        }
    }
    v
}

pub fn run(trials: usize, seed: u64) -> Vec<Row> {
    let k = scenes::outdoor_camera();
    let truth = scenes::outdoor_pose();
    let origin = crate::geometry::Vec2::new(k.cx, k.cy);
    let opts = SolveOptions::default();
    let mut out = Vec::new();
    for &(n, nth, nrho) in settings().iter() {
        let lines = scenes::outdoor_lines(n);
        for algorithm in [Variant::RAndT, Variant::RThenT] {
            let mut errs = Vec::new();
            let mut failures = 0;
            for t in 0..trials {
                // Common random numbers: the same draws, scaled by the noise
                // level, for both algorithms and every noise row of a line set.
                let mut rng = trial_rng(seed, n as u64, t as u64);
                let segs: Vec<Segment> = lines
                    .iter()
                    .map(|l| {
                        let a = k.project(&truth.transform(&l.a)).expect("scene in view");
                        let b = k.project(&truth.transform(&l.b)).expect("scene in view");
                        let (rho, theta) = ImageLine::through(&a, &b).expect("segment").rho_theta(&origin);
                        let dth = nth * rng.gen_range(-1.0..=1.0);
                        let drho = nrho * rng.gen_range(-1.0..=1.0);
                        let noisy = ImageLine::from_rho_theta(rho + drho, theta + dth.to_radians(), &origin);
                        Segment::new(noisy.closest_point(&a), noisy.closest_point(&b))
                    })
                    .collect();
                // uniform noise of half-width h has std h/sqrt(3); weights are equal anyway
                let sigma = (nrho.max(1.0)) / 3f64.sqrt();
                let prob = super::line_problem(k, &lines, segs, sigma);
                let start = offset_start(&truth, 300.0);
                match estimate_pose(&prob, algorithm, &start, None, &opts) {
                    Ok(est) => {
                        let r = est.pose.rotation_error_camera(&truth);
                        let dt = est.pose.translation - truth.translation;
                        errs.push([
                            r.x.to_degrees().abs(),
                            r.y.to_degrees().abs(),
                            r.z.to_degrees().abs(),
                            dt.x.abs(),
                            dt.y.abs(),
                            dt.z.abs(),
                        ]);
                    }
                    Err(_) => failures += 1,
                }
            }
            let (mean, _) = super::column_stats(&errs);
            out.push(Row {
                algorithm,
                lines: n,
                noise_theta_deg: nth,
                noise_rho_px: nrho,
                rot_deg: [mean[0], mean[1], mean[2]],
                t: [mean[3], mean[4], mean[5]],
                trials,
                failures,
            });
        }
    }
    out
}

pub fn report(rows: &[Row]) -> Report {
    let mut table = String::new();
    for alg in [Variant::RAndT, Variant::RThenT] {
        let (name, published) = match alg {
            Variant::RAndT => ("Table 2.3", thesis_tables::TABLE_2_3),
            _ => ("Table 2.4", thesis_tables::TABLE_2_4),
        };
        table += &format!(
            "{name}: average absolute error in camera axes, algorithm {alg} (ours; thesis below)\n\
             lines theta  rho |  rot_x  rot_y  rot_z (deg) |    t_x    t_y    t_z (ft) | failed\n"
        );
        for r in rows.iter().filter(|r| r.algorithm == alg) {
            table += &format!(
                "{:>5} {:>5.1} {:>4.1} |{} |{} | {}/{}\n",
                r.lines,
                r.noise_theta_deg,
                r.noise_rho_px,
                cells(&r.rot_deg, 7, 2),
                cells(&r.t, 7, 2),
                r.failures,
                r.trials
            );
            let key = (r.lines, r.noise_theta_deg, r.noise_rho_px);
            if let Some((_, _, _, v)) = published.iter().find(|(n, a, b, _)| (*n, *a, *b) == key) {
                table += &format!("       thesis    |{} |{} |\n", cells(&v[..3], 7, 2), cells(&v[3..], 7, 2));
            }
        }
        table.push('\n');
    }
    let mut csv =
        String::from("algorithm,lines,noise_theta_deg,noise_rho_px,rot_x_deg,rot_y_deg,rot_z_deg,t_x,t_y,t_z\n");
    for r in rows {
        let v: Vec<String> = r.rot_deg.iter().chain(&r.t).map(|x| num(*x)).collect();
        csv += &format!("{},{},{},{},{}\n", r.algorithm, r.lines, r.noise_theta_deg, r.noise_rho_px, v.join(","));
    }
    Report::new(table, csv)
}
