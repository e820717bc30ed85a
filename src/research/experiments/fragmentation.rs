//! Tables 2.5 and 2.6: `r_and_t_img` against `r_and_t_mod` on the 10-line
//! hallway under line fragmentation: end points with Gaussian noise of 1 px
//! across the line and a percentage of its length along it; standard
//! deviations of the errors in world axes, with the high and the low prior.

use super::{cells, column_stats, num, scenes, thesis_tables, trial_rng, Report};
use crate::estimators::{estimate_pose, Prior, SolveOptions, Variant};
use crate::geometry::{Segment, Vec2};
use rand::Rng;
use rand_distr::{Distribution, Normal};

pub const ALONG_PCT: [f64; 6] = [1.0, 5.0, 10.0, 20.0, 30.0, 40.0];
pub const PERP_PX: f64 = 1.0;

#[derive(Clone, Debug)]
pub struct Row {
    pub algorithm: Variant,
    /// `high` (57.3 deg, 94.86 ft) or `low` (57.3 deg; 3, 3, 0.001 ft).
    pub prior: &'static str,
    pub lines: usize,
    pub along_pct: f64,
    pub perp_px: f64,
    /// Std of the rotation error about the world axes, degrees.
    pub rot_deg: [f64; 3],
    /// Std of the camera-center error along the world axes, ft.
    pub t: [f64; 3],
    pub trials: usize,
    pub failures: usize,
}

/// The two priors of the tables, centered on the true pose (the experiments
/// measure how the prior's spread, not its bias, changes the estimate).
pub fn prior(kind: &str) -> Prior {
    let truth = scenes::hallway_pose();
    match kind {
        "high" => Prior::from_sigmas(truth, [57.3; 3], [94.86; 3]),
        // the height (world z) pinned to 0.001 ft, as a robot's camera height is known
        _ => Prior::from_sigmas(truth, [57.3; 3], [3.0, 3.0, 0.001]),
    }
}

/// One noisy image segment of a projected segment (a, b): each end point
/// moved by N(0, perp) across and N(0, along * length) along the line.
/// Fragments shorter than 2 px are drawn again (a line extractor would not
/// report them).
pub fn fragment<R: Rng>(rng: &mut R, a: &Vec2, b: &Vec2, along_pct: f64, perp: f64) -> Segment {
    let d = b - a;
    let len = d.norm();
    let u = d / len;
    let n = Vec2::new(-u.y, u.x);
    let across = Normal::new(0.0, perp).expect("positive sigma");
    let along = Normal::new(0.0, along_pct / 100.0 * len).expect("positive sigma");
    loop {
        let pa = a + u * along.sample(rng) + n * across.sample(rng);
        let pb = b + u * along.sample(rng) + n * across.sample(rng);
        if (pb - pa).norm() >= 2.0 {
            return Segment::new(pa, pb);
        }
    }
}

pub fn run(trials: usize, seed: u64) -> Vec<Row> {
    let k = scenes::outdoor_camera();
    let truth = scenes::hallway_pose();
    let lines = scenes::hallway_lines();
    let opts = SolveOptions::default();
    let mut out = Vec::new();
    for pk in ["high", "low"] {
        let pr = prior(pk);
        for algorithm in [Variant::RAndTImg, Variant::RAndTMod] {
            for (ai, &along) in ALONG_PCT.iter().enumerate() {
                let mut errs = Vec::new();
                let mut failures = 0;
                for t in 0..trials {
                    // Common random numbers across priors and algorithms, so
                    // that their rows differ by the method, not by the draws.
                    let mut rng = trial_rng(seed, ai as u64, t as u64);
                    let segs = lines
                        .iter()
                        .map(|l| {
                            let a = k.project(&truth.transform(&l.a)).expect("in view");
                            let b = k.project(&truth.transform(&l.b)).expect("in view");
                            fragment(&mut rng, &a, &b, along, PERP_PX)
                        })
                        .collect();
                    let prob = super::line_problem(k, &lines, segs, PERP_PX);
                    match estimate_pose(&prob, algorithm, &pr.mean, Some(&pr), &opts) {
                        Ok(est) => {
                            let d = est.pose.difference(&truth);
                            errs.push([d[0].to_degrees(), d[1].to_degrees(), d[2].to_degrees(), d[3], d[4], d[5]]);
                        }
                        Err(_) => failures += 1,
                    }
                }
                let (_, sd) = column_stats(&errs);
                out.push(Row {
                    algorithm,
                    prior: pk,
                    lines: lines.len(),
                    along_pct: along,
                    perp_px: PERP_PX,
                    rot_deg: [sd[0], sd[1], sd[2]],
                    t: [sd[3], sd[4], sd[5]],
                    trials,
                    failures,
                });
            }
        }
    }
    out
}

pub fn report(rows: &[Row]) -> Report {
    let mut table = String::new();
    for (pk, name) in [("high", "Table 2.5"), ("low", "Table 2.6")] {
        table += &format!(
            "{name}: std of the error in world axes, {pk} prior (ours; thesis below)\n\
             algorithm    along%  perp |  rot_x  rot_y  rot_z (deg) |    t_x    t_y    t_z (ft) | failed\n"
        );
        for r in rows.iter().filter(|r| r.prior == pk) {
            table += &format!(
                "{:<12} {:>6.1} {:>5.1} |{} |{} | {}/{}\n",
                r.algorithm.name(),
                r.along_pct,
                r.perp_px,
                cells(&r.rot_deg, 7, 2),
                cells(&r.t, 7, 3),
                r.failures,
                r.trials
            );
            let hit = thesis_tables::TABLE_2_5_2_6
                .iter()
                .find(|(a, p, al, _)| *a == r.algorithm.name() && *p == pk && *al == r.along_pct);
            if let Some((_, _, _, v)) = hit {
                table += &format!("       thesis             |{} |{} |\n", cells(&v[..3], 7, 2), cells(&v[3..], 7, 3));
            }
        }
        table.push('\n');
    }
    let mut csv = String::from("algorithm,prior,lines,along_pct,perp_px,rot_x_deg,rot_y_deg,rot_z_deg,t_x,t_y,t_z\n");
    for r in rows {
        let v: Vec<String> = r.rot_deg.iter().chain(&r.t).map(|x| num(*x)).collect();
        csv += &format!("{},{},{},{},{},{}\n", r.algorithm, r.prior, r.lines, r.along_pct, r.perp_px, v.join(","));
    }
    Report::new(table, csv)
}
