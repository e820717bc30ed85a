//! Chapter 5: what an error in the principal point or the focal length does
//! to the poses and to induced-stereo depths. A [`Setting`] changes the
//! intrinsics every frame is solved with; [`compare`] sets a perturbed run
//! against the unchanged one frame by frame (Tables 5.1 and 5.4), and
//! [`pair_depths`] triangulates the points two frames share under both
//! (Table 5.2, with the prediction of eq. 5.29).

use crate::error::Invalid;
use crate::estimators::Variant;
use crate::extension::{triangulate, TriangulationOptions, View};
use crate::geometry::{Intrinsics, Pose, Vec3};
use crate::io::sequence::Sequence;
use crate::pipeline::{Features, FrameResult};
use std::fmt;

/// One change of the camera parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Setting {
    /// The assumed principal point moved by (dx, dy) pixels.
    Center { dx: f64, dy: f64 },
    /// Both focal lengths multiplied by this.
    Focal(f64),
    /// Every lens coefficient multiplied by this (0: the lens ignored).
    Distortion(f64),
}

impl Setting {
    /// The name in the CSV and the text: `cx+20,cy+20` or `f*0.928`.
    pub fn name(&self) -> String {
        match self {
            Setting::Center { dx, dy } => format!("cx{},cy{}", signed(*dx), signed(*dy)),
            Setting::Focal(s) => format!("f*{s}"),
            Setting::Distortion(s) => format!("lens*{s}"),
        }
    }

    /// A Rerun entity name (letters, digits, `_`, `-` and `.` only).
    pub fn entity(&self) -> String {
        match self {
            Setting::Center { dx, dy } => format!("center_{dx}_{dy}"),
            Setting::Focal(s) => format!("focal_{s}"),
            Setting::Distortion(s) => format!("distortion_{s}"),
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
            Setting::Distortion(_) => {}
        }
        k
    }

    /// The lens the frames are solved with under this setting.
    pub fn apply_lens(&self, lens: &crate::geometry::Lens) -> crate::geometry::Lens {
        match *self {
            Setting::Distortion(s) => lens.scaled(s),
            _ => *lens,
        }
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
pub fn parse_offsets(s: &str) -> Result<Vec<Setting>, Invalid> {
    s.split(';')
        .filter(|p| !p.trim().is_empty())
        .map(|p| {
            let v: Vec<&str> = p.split(',').map(str::trim).collect();
            let num = |x: &str| x.parse::<f64>().ok().filter(|v| v.is_finite());
            match v.as_slice() {
                [a, b] => match (num(a), num(b)) {
                    (Some(dx), Some(dy)) => Ok(Setting::Center { dx, dy }),
                    _ => Err(Invalid(format!("center offset '{p}': expected two numbers 'dx,dy'"))),
                },
                _ => Err(Invalid(format!("center offset '{p}': expected 'dx,dy'"))),
            }
        })
        .collect()
}

/// `"0.928,1.045"` as focal scales.
pub fn parse_scales(s: &str) -> Result<Vec<Setting>, Invalid> {
    s.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| match p.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => Ok(Setting::Focal(v)),
            _ => Err(Invalid(format!("focal scale '{p}': expected a positive number"))),
        })
        .collect()
}

/// `"0,0.5,1.5"` as lens coefficient scales.
pub fn parse_distortion_scales(s: &str) -> Result<Vec<Setting>, Invalid> {
    s.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| match p.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(Setting::Distortion(v)),
            _ => Err(Invalid(format!("distortion scale '{p}': expected a number, 0 or more"))),
        })
        .collect()
}

/// The sequence as solved under `setting`: every frame's intrinsics (or lens) changed.
pub fn perturbed(seq: &Sequence, setting: &Setting) -> Sequence {
    let mut s = seq.clone();
    s.camera = setting.apply(&seq.camera);
    for k in s.cameras.values_mut() {
        *k = setting.apply(k);
    }
    s.lens = setting.apply_lens(&seq.lens);
    for l in s.lenses.values_mut() {
        *l = setting.apply_lens(l);
    }
    s
}

/// A distortion setting's lenses must stay invertible over the image
/// (`lens*2` of a strong lens may fold it over): the first frame's camera
/// that does not, named.
pub fn check_setting(seq: &Sequence, setting: &Setting) -> Result<(), Invalid> {
    if !matches!(setting, Setting::Distortion(_)) {
        return Ok(());
    }
    if !seq.has_distortion() {
        return Err(Invalid(format!("{setting}: the sequence has no lens to scale (its camera model is pinhole)")));
    }
    let s = perturbed(seq, setting);
    for f in std::iter::once(0).chain(s.lenses.keys().copied()) {
        s.camera_for(f).check_lens(&s.lens_for(f)).map_err(|e| e.context(format!("{setting}: frame {f}")))?;
    }
    Ok(())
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
    let pose_cov = std::sync::Arc::new(e.covariance);
    seq.frame_observations(r.frame)
        .iter()
        .filter_map(|o| crate::extension::extend::point_view(seq, o, e, &pose_cov, None).map(|v| (o.id.clone(), v)))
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
            Setting::Focal(_) | Setting::Distortion(_) => None,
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
    /// `frame F, V (setting): failed: why` for every frame that failed.
    pub fn failures(&self) -> Vec<String> {
        let named = self.base.iter().map(|r| ("unchanged".to_string(), r));
        let perturbed = self.runs.iter().flat_map(|(s, _, rs)| rs.iter().map(move |r| (s.to_string(), r)));
        named
            .chain(perturbed)
            .filter_map(|(s, r)| {
                r.result.as_ref().err().map(|why| format!("frame {}, {} ({s}): failed: {why}", r.frame, r.variant))
            })
            .collect()
    }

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
    let solve = |s: &Sequence| crate::pipeline::solve_sequence(s, &one, &mut |_, _| {}).pop().unwrap_or_default();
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
        let d = parse_distortion_scales("0, 1.5").unwrap();
        assert_eq!(d, vec![Setting::Distortion(0.0), Setting::Distortion(1.5)]);
        assert_eq!((d[1].name(), d[1].entity()), ("lens*1.5".to_string(), "distortion_1.5".to_string()));
        assert!(parse_distortion_scales("-1").is_err() && parse_distortion_scales("x").is_err());
        let lens =
            crate::geometry::Lens::new(crate::geometry::LensModel::Radial, &[("k1", -0.2), ("k2", 0.04)]).unwrap();
        assert_eq!(d[1].apply_lens(&lens).values(), &[-0.2 * 1.5, 0.04 * 1.5]);
        assert!(d[0].apply_lens(&lens).is_pinhole());
        assert_eq!(d[1].apply(&k), k);
    }
}

/// The printed report of a run (Tables 5.1/5.4 per setting and, with a
/// pair, Table 5.2): what `waymark sensitivity` shows.
pub fn report_table(
    seq: &Sequence,
    run: &SensitivityRun,
    variant: Variant,
    features: Features,
    pair: Option<(usize, usize)>,
) -> String {
    use std::fmt::Write as _;
    let mut text = String::new();
    macro_rules! o {
        ($($t:tt)*) => {{
            let _ = writeln!(text, $($t)*);
        }};
    }
    let changes = run.changes();
    let seq_dir = &seq.root;
    o!("{} frames of {} ({}), {variant}, {features:?}", seq.n_frames, seq.name, seq_dir.display());
    for (s, _, _) in &run.runs {
        o!("\n{s}: change against the unchanged run ({})", seq.units);
        o!(
            "{:>6} {:>11} {:>11} {:>11} {:>11} {:>10} {:>10} {:>22}",
            "frame",
            "dC_x",
            "dC_y",
            "dC_z",
            "|dC|",
            "rel",
            "rot_deg",
            "axis (camera)"
        );
        for c in changes.iter().filter(|c| c.setting == *s) {
            o!(
                "{:>6} {:>11.4} {:>11.4} {:>11.4} {:>11.4} {:>10.5} {:>10.4} {:>7.3},{:>6.3},{:>6.3}",
                c.frame,
                c.center_shift.x,
                c.center_shift.y,
                c.center_shift.z,
                c.center_shift.norm(),
                c.center_shift_rel,
                c.rot_change_deg,
                c.rot_axis.x,
                c.rot_axis.y,
                c.rot_axis.z
            );
        }
        let mut rel: Vec<f64> = changes.iter().filter(|c| c.setting == *s).map(|c| c.center_shift_rel).collect();
        let mut rot: Vec<f64> = changes.iter().filter(|c| c.setting == *s).map(|c| c.rot_change_deg).collect();
        if !rel.is_empty() {
            rel.sort_by(f64::total_cmp);
            rot.sort_by(f64::total_cmp);
            let predicted = match s {
                Setting::Center { dx, dy } => {
                    format!(
                        "; first order (section 5.2): no location change, rotation {:.4} deg",
                        (dx.hypot(*dy) / seq.camera.focal()).atan().to_degrees()
                    )
                }
                Setting::Focal(_) => String::from("; first order (section 5.4): T_z alone"),
                Setting::Distortion(x) => {
                    let (k, lens) = (seq.camera, seq.lens);
                    format!(
                        "; the lens as assumed is up to {:.2} px from the true one ({:.1} pixel sigmas)",
                        k.lens_difference_px(&lens, &lens.scaled(*x)),
                        k.lens_difference_px(&lens, &lens.scaled(*x)) / seq.pixel_sigma
                    )
                }
            };
            o!(
                "  median rel shift {:.5}, median rotation {:.4} deg over {} frames{predicted}",
                rel[rel.len() / 2],
                rot[rot.len() / 2],
                rel.len()
            );
        }
        if let Some(pair) = pair {
            text += &pair_table(seq, run, s, pair);
        }
    }
    text
}

/// Table 5.2 for one setting: the depths of the points frames `i` and `j`
/// share, computed against predicted (eq. 5.29).
fn pair_table(seq: &Sequence, run: &SensitivityRun, s: &Setting, (i, j): (usize, usize)) -> String {
    use std::fmt::Write as _;
    let mut text = String::new();
    macro_rules! o {
        ($($t:tt)*) => {{
            let _ = writeln!(text, $($t)*);
        }};
    }
    let sr = run.runs.iter().find(|x| x.0 == *s).expect("setting run");
    let d = pair_depths(seq, &run.base, &sr.1, &sr.2, (i, j), *s);
    o!("  pair {i},{j}: {} points seen in both", d.len());
    if !d.is_empty() {
        o!("  {:>14} {:>12} {:>12} {:>12} {:>14}", "id", "depth", "depth_set", "computed_%", "predicted_%");
        const SHOWN: usize = 15;
        for p in d.iter().take(SHOWN) {
            let pred = p.predicted_pct.map(|v| format!("{v:.4}")).unwrap_or("-".into());
            o!("  {:>14} {:>12.4} {:>12.4} {:>12.4} {:>14}", p.id, p.depth, p.depth_setting, p.computed_pct, pred);
        }
        if d.len() > SHOWN {
            o!("  ... and {} more", d.len() - SHOWN);
        }
        let n = d.len() as f64;
        let mc = d.iter().map(|p| p.computed_pct.abs()).sum::<f64>() / n;
        let mp: Option<f64> = d.iter().map(|p| p.predicted_pct.map(f64::abs)).sum::<Option<f64>>().map(|v| v / n);
        o!(
            "  mean |depth error| computed {mc:.4} %, predicted (eq. 5.29) {}",
            mp.map(|v| format!("{v:.4} %")).unwrap_or("-".into())
        );
    }
    text
}

/// `frame,setting,center_shift,center_shift_rel,rot_change_deg`, the
/// setting quoted (`cx+20,cy+20` holds a comma).
pub fn report_csv(run: &SensitivityRun) -> String {
    let mut text = String::from("frame,setting,center_shift,center_shift_rel,rot_change_deg\n");
    for c in &run.changes() {
        text += &format!(
            "{},\"{}\",{},{},{}\n",
            c.frame,
            c.setting,
            super::num(c.center_shift.norm()),
            super::num(c.center_shift_rel),
            super::num(c.rot_change_deg)
        );
    }
    text
}

/// What `waymark sensitivity` is asked, as the command line takes it.
#[derive(Clone, Debug, clap::Args)]
pub struct SensitivityOptions {
    #[arg(long, default_value = "r_and_t_mod")]
    pub variant: Variant,
    #[arg(long, default_value_t = Features::Both)]
    pub features: Features,
    /// Principal point offsets, pixels: "dx,dy;dx,dy;..." (default, with no
    /// --focal-scales either: "10,0;10,10;20,20").
    #[arg(long)]
    pub center_offsets: Option<String>,
    /// Focal length scales: "s1,s2,..." (default, with no --center-offsets
    /// either: "0.928,1.045").
    #[arg(long)]
    pub focal_scales: Option<String>,
    /// Lens coefficient scales: "s1,s2,..." (0: the lens ignored; with no
    /// other settings, only these run).
    #[arg(long)]
    pub distortion_scales: Option<String>,
    /// Two frames whose shared points are triangulated: the depths under each setting (Table 5.2).
    #[arg(long)]
    pub pair: Option<String>,
}

impl SensitivityOptions {
    /// The settings asked for, or the defaults.
    pub fn settings(&self) -> Result<Vec<Setting>, Invalid> {
        let mut settings = Vec::new();
        if self.center_offsets.is_none() && self.focal_scales.is_none() && self.distortion_scales.is_none() {
            settings.extend(parse_offsets("10,0;10,10;20,20")?);
            settings.extend(parse_scales("0.928,1.045")?);
        }
        if let Some(s) = &self.center_offsets {
            settings.extend(parse_offsets(s)?);
        }
        if let Some(s) = &self.focal_scales {
            settings.extend(parse_scales(s)?);
        }
        if let Some(s) = &self.distortion_scales {
            settings.extend(parse_distortion_scales(s)?);
        }
        if settings.is_empty() {
            return Err(Invalid::new(
                "no settings: --center-offsets, --focal-scales and --distortion-scales are empty",
            ));
        }
        Ok(settings)
    }

    /// `--pair I,J`, checked against the sequence's frames.
    pub fn pair(&self, n_frames: usize) -> Result<Option<(usize, usize)>, Invalid> {
        let Some(s) = &self.pair else { return Ok(None) };
        let v: Vec<Option<usize>> = s.split(',').map(|x| x.trim().parse().ok()).collect();
        match v.as_slice() {
            [Some(i), Some(j)] if i != j => {
                if (*i).max(*j) >= n_frames {
                    return Err(Invalid(format!(
                        "--pair {i},{j}: the sequence has frames 0 to {}",
                        n_frames.saturating_sub(1)
                    )));
                }
                Ok(Some((*i, *j)))
            }
            _ => Err(Invalid(format!("--pair '{s}': expected two different frame numbers 'I,J'"))),
        }
    }
}
