//! Chapter 5: what an error in the principal point or the focal length does
//! to the poses and to induced-stereo depths. A [`Setting`] changes the
//! intrinsics every frame is solved with; [`compare`] sets a perturbed run
//! against the unchanged one frame by frame (Tables 5.1 and 5.4), and
//! [`pair_depths`] triangulates the points two frames share under both
//! (Table 5.2, with the prediction of eq. 5.29).

use crate::extension::{triangulate, TriangulationOptions, View};
use crate::geometry::{Intrinsics, Pose, Vec3};
use crate::pipeline::FrameResult;
use crate::sequence::{Measurement, Sequence};
use std::fmt;

/// One change of the camera parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Setting {
    /// The assumed principal point moved by (dx, dy) pixels.
    Center { dx: f64, dy: f64 },
    /// Both focal lengths multiplied by this.
    Focal(f64),
}

impl Setting {
    /// The name in the CSV and the text: `cx+20,cy+20` or `f*0.928`.
    pub fn name(&self) -> String {
        match self {
            Setting::Center { dx, dy } => format!("cx{},cy{}", signed(*dx), signed(*dy)),
            Setting::Focal(s) => format!("f*{s}"),
        }
    }

    /// A Rerun entity name (letters, digits, `_`, `-` and `.` only).
    pub fn entity(&self) -> String {
        match self {
            Setting::Center { dx, dy } => format!("center_{dx}_{dy}"),
            Setting::Focal(s) => format!("focal_{s}"),
        }
    }

    pub fn apply(&self, k: &Intrinsics) -> Intrinsics {
        let mut k = *k;
        match *self {
            Setting::Center { dx, dy } => {
                k.cx += dx;
                k.cy += dy;
            }
            Setting::Focal(s) => {
                k.fx *= s;
                k.fy *= s;
                k.skew *= s;
            }
        }
        k
    }
}

fn signed(v: f64) -> String {
    if v < 0.0 {
        format!("{v}")
    } else {
        format!("+{v}")
    }
}

impl fmt::Display for Setting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// `"10,0;10,10;20,20"` as center offsets.
pub fn parse_offsets(s: &str) -> Result<Vec<Setting>, String> {
    s.split(';')
        .filter(|p| !p.trim().is_empty())
        .map(|p| {
            let v: Vec<&str> = p.split(',').map(str::trim).collect();
            let num = |x: &str| x.parse::<f64>().ok().filter(|v| v.is_finite());
            match v.as_slice() {
                [a, b] => match (num(a), num(b)) {
                    (Some(dx), Some(dy)) => Ok(Setting::Center { dx, dy }),
                    _ => Err(format!("center offset '{p}': expected two numbers 'dx,dy'")),
                },
                _ => Err(format!("center offset '{p}': expected 'dx,dy'")),
            }
        })
        .collect()
}

/// `"0.928,1.045"` as focal scales.
pub fn parse_scales(s: &str) -> Result<Vec<Setting>, String> {
    s.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| match p.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => Ok(Setting::Focal(v)),
            _ => Err(format!("focal scale '{p}': expected a positive number")),
        })
        .collect()
}

/// The sequence as solved under `setting`: every frame's intrinsics changed.
pub fn perturbed(seq: &Sequence, setting: &Setting) -> Sequence {
    let mut s = seq.clone();
    s.camera = setting.apply(&seq.camera);
    for k in s.cameras.values_mut() {
        *k = setting.apply(k);
    }
    s
}

/// One frame under one setting against the unchanged run.
#[derive(Clone, Debug)]
pub struct FrameChange {
    pub frame: usize,
    pub setting: Setting,
    /// Camera location under the setting minus the unchanged one, world axes.
    pub center_shift: Vec3,
    /// `|center_shift|` over the distance from the (unchanged) camera to the
    /// centroid of the landmarks the frame sees.
    pub center_shift_rel: f64,
    /// The rotation `R_setting R^T` (world to camera), as angle and unit axis
    /// in camera axes (eq. 5.9's Delta_R).
    pub rot_change_deg: f64,
    pub rot_axis: Vec3,
    /// Translation (world origin in camera axes) and rotation angle and axis
    /// of the pose under the setting (Table 5.4's columns).
    pub pose: Pose,
}

/// The centroid of the landmarks a frame's problem holds (line midpoints for lines).
fn landmark_centroid(r: &FrameResult) -> Option<Vec3> {
    let pts: Vec<Vec3> =
        r.problem.points.iter().map(|p| p.xyz).chain(r.problem.lines.iter().map(|l| (l.a + l.b) / 2.0)).collect();
    (!pts.is_empty()).then(|| pts.iter().sum::<Vec3>() / pts.len() as f64)
}

/// Frame-by-frame changes of a perturbed run against the unchanged one;
/// frames that failed in either are left out.
pub fn compare(base: &[FrameResult], other: &[FrameResult], setting: Setting) -> Vec<FrameChange> {
    base.iter()
        .zip(other)
        .filter_map(|(b, o)| {
            let (Ok(eb), Ok(eo)) = (&b.result, &o.result) else { return None };
            let shift = eo.pose.center() - eb.pose.center();
            let dist = landmark_centroid(b).map(|c| (c - eb.pose.center()).norm())?;
            let d = eo.pose.rotation * eb.pose.rotation.inverse();
            let (axis, angle) = d.axis_angle().map(|(a, t)| (a.into_inner(), t)).unwrap_or((Vec3::z(), 0.0));
            Some(FrameChange {
                frame: b.frame,
                setting,
                center_shift: shift,
                center_shift_rel: shift.norm() / dist,
                rot_change_deg: angle.to_degrees(),
                rot_axis: axis,
                pose: eo.pose,
            })
        })
        .collect()
}

/// One point seen in both frames of a pair.
#[derive(Clone, Debug)]
pub struct PairDepth {
    pub id: String,
    /// Depth in the first frame's camera axes, unchanged and under the setting.
    pub depth: f64,
    pub depth_setting: f64,
    /// `100 (depth_setting - depth) / depth`.
    pub computed_pct: f64,
    /// Eq. 5.29's first-order prediction (center offsets only).
    pub predicted_pct: Option<f64>,
}

/// Eq. 5.29: the depth error, percent, that a principal point moved by
/// (dx, dy) causes for a point on the unit ray `r` (camera axes) of the
/// first frame, to first order in the field of view. The rays turn by
/// Delta_R with Omega_x = dy/f and Omega_y = -dx/f (eqs. 5.5-5.6 with the
/// image shift ΔC = -(dx, dy)), so the depth s (r . z) gains s (Omega x r)_z:
/// `100 (dx r_x + dy r_y) / (f r_z)`. (Eq. 5.29 as printed pairs ΔC_y with
/// r_x and ΔC_x with r_y; from eqs. 5.5, 5.6 and 5.28 the pairing is as here.)
pub fn predicted_depth_error_pct(dx: f64, dy: f64, f: f64, r: &Vec3) -> f64 {
    100.0 * (dx * r.x + dy * r.y) / (f * r.z)
}

fn point_views(seq: &Sequence, r: &FrameResult) -> Vec<(String, View)> {
    let Ok(e) = &r.result else { return Vec::new() };
    seq.frame_observations(r.frame)
        .iter()
        .filter_map(|o| match &o.measurement {
            Measurement::Point(uv) => Some((
                o.id.clone(),
                View {
                    camera: seq.camera_for(r.frame),
                    pose: e.pose,
                    pose_cov: Some(e.covariance),
                    uv: *uv,
                    sigma: o.sigma.unwrap_or(seq.pixel_sigma),
                    model_terms: None,
                },
            )),
            Measurement::Line(_) => None,
        })
        .collect()
}

/// Triangulates every point frames `i` and `j` both see, from the unchanged
/// poses and from the poses under `setting`, and compares the depths in
/// frame `i`'s camera. Points either triangulation rejects are left out.
pub fn pair_depths(
    seq: &Sequence,
    base: &[FrameResult],
    seq_setting: &Sequence,
    other: &[FrameResult],
    (i, j): (usize, usize),
    setting: Setting,
) -> Vec<PairDepth> {
    let find = |rs: &[FrameResult], f: usize| rs.iter().find(|r| r.frame == f).cloned();
    let (Some(bi), Some(bj), Some(oi), Some(oj)) = (find(base, i), find(base, j), find(other, i), find(other, j))
    else {
        return Vec::new();
    };
    let (Ok(ebi), Ok(eoi)) = (&bi.result, &oi.result) else { return Vec::new() };
    let (vbi, vbj, voi, voj) =
        (point_views(seq, &bi), point_views(seq, &bj), point_views(seq_setting, &oi), point_views(seq_setting, &oj));
    // the pair's own points, however narrow the baseline: no angle or uncertainty gate
    let opts = TriangulationOptions { min_angle_deg: 0.0, max_relative_sigma: f64::INFINITY, ..Default::default() };
    let k = seq.camera_for(i);
    let mut out = Vec::new();
    for (id, v1) in &vbi {
        let (Some(v2), Some(w1), Some(w2)) = (
            vbj.iter().find(|x| &x.0 == id).map(|x| &x.1),
            voi.iter().find(|x| &x.0 == id).map(|x| &x.1),
            voj.iter().find(|x| &x.0 == id).map(|x| &x.1),
        ) else {
            continue;
        };
        let (Ok(tb), Ok(to)) =
            (triangulate(&[v1.clone(), v2.clone()], &opts), triangulate(&[w1.clone(), w2.clone()], &opts))
        else {
            continue;
        };
        let (db, dob) = (ebi.pose.transform(&tb.xyz).z, eoi.pose.transform(&to.xyz).z);
        if db <= 0.0 || dob <= 0.0 {
            continue;
        }
        let predicted_pct = match setting {
            Setting::Center { dx, dy } => {
                let r = ebi.pose.transform(&tb.xyz).normalize();
                Some(predicted_depth_error_pct(dx, dy, k.focal(), &r))
            }
            Setting::Focal(_) => None,
        };
        out.push(PairDepth {
            id: id.clone(),
            depth: db,
            depth_setting: dob,
            computed_pct: 100.0 * (dob - db) / db,
            predicted_pct,
        });
    }
    out
}

/// A sequence solved unchanged and under each setting, with one variant.
pub struct SensitivityRun {
    pub base: Vec<FrameResult>,
    /// Per setting: the sequence as solved (changed intrinsics) and its results.
    pub runs: Vec<(Setting, Sequence, Vec<FrameResult>)>,
}

impl SensitivityRun {
    /// Every setting's frame-by-frame changes, in setting order.
    pub fn changes(&self) -> Vec<FrameChange> {
        self.runs.iter().flat_map(|(s, _, r)| compare(&self.base, r, *s)).collect()
    }
}

/// Solves `seq` with `opts` (its first variant only) unchanged and under
/// every setting; `progress` is called after each run.
pub fn run(
    seq: &Sequence,
    opts: &crate::pipeline::RunOptions,
    settings: &[Setting],
    progress: &mut dyn FnMut(),
) -> SensitivityRun {
    let one = crate::pipeline::RunOptions { variants: opts.variants.iter().take(1).copied().collect(), ..opts.clone() };
    let solve = |s: &Sequence| crate::pipeline::run(s, &one, &mut |_, _| {}).pop().unwrap_or_default();
    let base = solve(seq);
    progress();
    let runs = settings
        .iter()
        .map(|st| {
            let s = perturbed(seq, st);
            let r = solve(&s);
            progress();
            (*st, s, r)
        })
        .collect();
    SensitivityRun { base, runs }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_parse_name_and_apply() {
        let s = parse_offsets("10,0; 20,-20").unwrap();
        assert_eq!(s, vec![Setting::Center { dx: 10.0, dy: 0.0 }, Setting::Center { dx: 20.0, dy: -20.0 }]);
        assert_eq!(s[1].name(), "cx+20,cy-20");
        assert_eq!(parse_scales("0.928,1.045").unwrap()[0].name(), "f*0.928");
        assert!(parse_offsets("10").is_err() && parse_offsets("a,b").is_err() && parse_scales("0").is_err());
        let k = Intrinsics::new(512.0, 512.0, 1200.0, 1200.0, 256.0, 256.0);
        let c = Setting::Center { dx: 20.0, dy: 20.0 }.apply(&k);
        assert_eq!((c.cx, c.cy, c.fx), (276.0, 276.0, 1200.0));
        let f = Setting::Focal(0.5).apply(&k);
        assert_eq!((f.fx, f.fy, f.cx), (600.0, 600.0, 256.0));
    }
}
