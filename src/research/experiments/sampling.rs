//! Table 2.2: the 12 tetrahedral starting rotations on the 9-point A211
//! scene with no initial estimate; the local minimum each start reaches.

use super::{num, scenes, thesis_tables, trial_rng, Report};
use crate::estimators::{estimate_pose_without_initial, SamplingOptions, SamplingResult, SolveOptions};
use rand_distr::{Distribution, Normal};

/// Image noise of the scene's measurements, pixels: the thesis' real
/// frame fitted to 0.26 px, so a few tenths.
pub const IMG_SIGMA_PX: f64 = 0.3;

pub struct Outcome {
    pub result: Result<SamplingResult, crate::estimators::PoseError>,
    pub truth: crate::geometry::Pose,
}

pub fn run(seed: u64) -> Outcome {
    let k = scenes::room_camera();
    let truth = scenes::room_pose();
    let pts = scenes::room_points();
    let mut rng = trial_rng(seed, 0, 0);
    let noise = Normal::new(0.0, IMG_SIGMA_PX).expect("positive sigma");
    let uvs = pts
        .iter()
        .map(|(_, p)| {
            k.project(&truth.transform(p)).expect("in view")
                + crate::geometry::Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng))
        })
        .collect();
    let prob = super::point_problem(k, &pts, uvs, IMG_SIGMA_PX);
    let result = estimate_pose_without_initial(
        &prob,
        &SamplingOptions { linear_start: false, minimal_starts: 0, ..SamplingOptions::default() },
        &SolveOptions::default(),
    );
    Outcome { result, truth }
}

pub fn report(o: &Outcome) -> Report {
    let mut csv = String::from("start,q0,q1,q2,q3,final,fitting_error_px,rot_err_deg,center_err\n");
    let mut table = String::from(
        "Table 2.2: r_then_t from the 12 tetrahedral rotations, refined by r_and_t (ours | thesis)\n\
         start     q0     q1     q2     q3 | final  fit_px  rot_err_deg  center_err | thesis\n",
    );
    let res = match &o.result {
        Ok(r) => r,
        Err(e) => {
            table += &format!("every start failed: {e}\n");
            return Report::new(table, csv);
        }
    };
    for (i, s) in res.starts.iter().enumerate() {
        let q = s.start.quaternion();
        let (w, x, y, z) = (q.w, q.i, q.j, q.k);
        let thesis = thesis_tables::TABLE_2_2.get(i).map(|(l, e)| format!("{l} {e:.2}")).unwrap_or_default();
        match (&s.result, s.minimum) {
            (Ok(est), Some(m)) => {
                let rot = est.pose.angle_to(&o.truth).to_degrees();
                let ce = (est.pose.center() - o.truth.center()).norm();
                let label = &res.minima[m].label;
                table += &format!(
                    "{:>5} {:>6.2} {:>6.2} {:>6.2} {:>6.2} | {:>5} {:>7.2} {:>12.4} {:>11.4} | {thesis}\n",
                    i + 1,
                    w,
                    x,
                    y,
                    z,
                    label,
                    est.rms_px,
                    rot,
                    ce
                );
                csv += &format!(
                    "{},{},{},{},{},{},{},{},{}\n",
                    i + 1,
                    num(w),
                    num(x),
                    num(y),
                    num(z),
                    label,
                    num(est.rms_px),
                    num(rot),
                    num(ce)
                );
            }
            (r, _) => {
                let why = r.as_ref().err().map(|e| e.to_string()).unwrap_or_default();
                table +=
                    &format!("{:>5} {:>6.2} {:>6.2} {:>6.2} {:>6.2} | failed: {why} | {thesis}\n", i + 1, w, x, y, z);
                csv += &format!("{},{},{},{},{},failed,,,\n", i + 1, num(w), num(x), num(y), num(z));
            }
        }
    }
    table += "\nlocal minima:\n";
    for m in &res.minima {
        let c = m.estimate.pose.center();
        let q = m.estimate.pose.rotation.quaternion();
        table += &format!(
            "{}: center ({:.2} {:.2} {:.2}) rotation ({:.4} {:.4} {:.4} {:.4}) fit {:.2} px, from {} start(s)\n",
            m.label, c.x, c.y, c.z, q.w, q.i, q.j, q.k, m.estimate.rms_px, m.starts
        );
    }
    Report::new(table, csv)
}
