//! Section 3.5: robust pose under mismatched lines. For 0-50 % mismatches
//! on the hallway and outdoor scenes, the success rate (camera center
//! within 1 % of the landmarks' mean depth and orientation within 0.5
//! degree: both strictly better than the start, see [`success`]), median errors and the
//! precision and recall of the flagged outliers; and the two hard cases of
//! section 3.5: `indoor-frame-8` (19 lines, 8 mismatched, only the lines
//! near the left wall correct) and `outdoor-frame-3` (15 lines about 300 ft
//! away and one near line, 3 mismatched), each with the high and low prior.

use super::{num, scenes, trial_rng, Report};
use crate::estimators::{
    estimate, LineCorrespondence, PoseEstimate, PoseProblem, Prior, RobustOptions, SolveOptions, Variant,
};
use crate::geometry::{Pose, Segment, Vec2, Vec3, Vec6};
use rand::Rng;
use rand_distr::{Distribution, Normal};

pub const OUTLIER_PCT: [f64; 7] = [0.0, 10.0, 20.0, 30.0, 40.0, 45.0, 50.0];
pub const ALGORITHMS: [Variant; 5] =
    [Variant::RAndTMod, Variant::TukWts, Variant::TukeyMod, Variant::MedRAndTMod, Variant::MsacMod];

#[derive(Clone, Debug)]
pub struct Row {
    pub scene: &'static str,
    pub case: &'static str,
    pub algorithm: Variant,
    pub prior: &'static str,
    pub outlier_pct: f64,
    pub trials: usize,
    pub success_rate: f64,
    pub median_rot_deg: f64,
    pub median_center_err: f64,
    pub mean_outliers_found: f64,
    /// `None` where nothing was flagged (precision) or nothing was mismatched (recall).
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    /// The line of largest leverage, and in how many trials it was (the hard cases).
    pub top_leverage: Option<(String, usize)>,
    /// Correct lines flagged as outliers, with the trials they were lost in.
    pub lost_inliers: Vec<(String, usize)>,
}

/// A scene for the experiment: camera, pose, lines, and the distance that
/// scales success.
pub struct LineScene {
    pub name: &'static str,
    pub camera: crate::geometry::Intrinsics,
    pub truth: Pose,
    pub lines: Vec<(String, Vec3, Vec3)>,
    /// Lines not in the model whose images the fixed mismatches take, in
    /// order (section 3.5.4: the telephone pole matched to a street light);
    /// empty: mismatched lines swap segments among themselves.
    pub decoys: Vec<(Vec3, Vec3)>,
}

impl LineScene {
    pub fn depth(&self) -> f64 {
        let c = self.truth.center();
        self.lines.iter().map(|l| ((l.1 + l.2) / 2.0 - c).norm()).sum::<f64>() / self.lines.len() as f64
    }
}

/// The hallway of the synthetic sequence (26 lines), 40 ft from the door.
pub fn hallway() -> LineScene {
    let s = crate::research::synth::scene("hallway", 1, 1).expect("scene");
    LineScene { name: "hallway", camera: s.camera, truth: scenes::hallway_pose(), lines: s.lines, decoys: vec![] }
}

/// The outdoor walkway (section 2.6.1): the 30-line set.
pub fn outdoor() -> LineScene {
    let lines = scenes::outdoor_lines(30).into_iter().map(|l| (l.id, l.a, l.b)).collect();
    LineScene {
        name: "outdoor",
        camera: scenes::outdoor_camera(),
        truth: scenes::outdoor_pose(),
        lines,
        decoys: vec![],
    }
}

/// Section 3.5.3's indoor frame 8: 11 correct lines on or near the left
/// wall (two of them in depth: the left baseboard and ceiling line; the
/// rest clustered near the door) and 8 lines on the right given wrong ids.
pub fn indoor_frame_8() -> (LineScene, Vec<usize>) {
    let h = hallway();
    let pick = |id: &str| h.lines.iter().find(|l| l.0 == id).cloned().expect("hallway line");
    let correct = [
        "baseboard_left",
        "ceiling_left",
        "corner_left",
        "door_left",
        "door_top",
        "floor_far",
        "window_e0",
        "window_e1",
        "window_e2",
        "window_e3",
        "door_right",
    ];
    let wrong = [
        "corner_right",
        "baseboard_right",
        "ceiling_right",
        "poster_e0",
        "poster_e1",
        "poster_e2",
        "poster_e3",
        "cabinet_e1",
    ];
    let mut lines: Vec<_> = correct.iter().map(|i| pick(i)).collect();
    lines.extend(wrong.iter().map(|i| pick(i)));
    // the camera 30 ft from the door, as the indoor frames of section 3.5
    let truth = Pose::look_at(&Vec3::new(0.4, 10.0, 5.0), &Vec3::new(-0.5, 40.0, 4.6), &Vec3::z());
    let outliers = (correct.len()..lines.len()).collect();
    (LineScene { name: "hallway", camera: h.camera, truth, lines, decoys: vec![] }, outliers)
}

/// Section 3.5.4's outdoor frame 3: the building and lampposts about
/// 300 ft away, one near line (the walkway), and three lamppost lines
/// matched to the image of a street light that is not in the model (its
/// pole, arm and head, 120 ft away on the other side of the walkway).
pub fn outdoor_frame_3() -> (LineScene, Vec<usize>) {
    let mut lines: Vec<(String, Vec3, Vec3)> =
        scenes::outdoor_lines(14).into_iter().filter(|l| l.id != "pole").map(|l| (l.id, l.a, l.b)).collect();
    lines.push(("window2".into(), Vec3::new(40.0, 327.0, 8.0), Vec3::new(40.0, 327.0, 32.0)));
    // near line last but one: the walkway edge from 32 ft out
    let outliers: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| ["lamp0", "lamp2", "lamp4"].contains(&l.0.as_str()))
        .map(|(i, _)| i)
        .collect();
    let decoys = vec![
        (Vec3::new(14.0, 120.0, 0.0), Vec3::new(14.0, 120.0, 18.0)),
        (Vec3::new(14.0, 120.0, 18.0), Vec3::new(8.0, 120.0, 19.0)),
        (Vec3::new(8.0, 120.0, 19.0), Vec3::new(8.0, 120.0, 16.5)),
    ];
    (
        LineScene { name: "outdoor", camera: scenes::outdoor_camera(), truth: scenes::outdoor_pose(), lines, decoys },
        outliers,
    )
}

/// The two priors of section 3.5 around `mean`.
fn prior(kind: &str, mean: Pose) -> Prior {
    match kind {
        "high" => Prior::from_sigmas(mean, [57.3; 3], [94.86; 3]),
        _ => Prior::from_sigmas(mean, [57.3; 3], [3.0, 3.0, 0.001]),
    }
}

/// Success (section 3.5's "center within 1 % of the depth", and the
/// orientation within 0.5 degree), each strictly better than the start:
/// the start is 2 degrees and exactly 1 % of the depth off, so an
/// estimator that returned it, or only its center, must fail on the center
/// alone. "Strictly" is past rounding: the center must be within 1 % less
/// one part in a million, as the start's offset, computed through a pose,
/// can come out a few ulps under 1 %.
pub fn success(scene: &LineScene, pose: &Pose) -> bool {
    let ce = (pose.center() - scene.truth.center()).norm();
    ce < START_CENTER * scene.depth() * (1.0 - 1e-6) && pose.angle_to(&scene.truth).to_degrees() < 0.5
}

/// The start's center offset, a fraction of the depth.
pub const START_CENTER: f64 = 0.01;

/// The start (and prior mean): the truth turned 2 degrees and moved 1 % of
/// the depth sideways, the accuracy of a dead-reckoning prediction; the
/// height is kept (the low prior pins it).
pub fn start(scene: &LineScene) -> Pose {
    let d = 2f64.to_radians() / 3f64.sqrt();
    let c = START_CENTER * scene.depth() / 2f64.sqrt();
    scene.truth.perturbed(&Vec6::new(d, -d, d, c, -c, 0.0))
}

/// Noisy segments of the visible lines (1 px across each end point) and,
/// for `outliers`, a cyclic shift of their segments: each is given to
/// another line's id, a mismatch.
fn observe<R: Rng>(scene: &LineScene, outliers: &[usize], rng: &mut R) -> Option<PoseProblem> {
    let k = scene.camera;
    let noise = Normal::new(0.0, 1.0).expect("sigma");
    let mut p = PoseProblem::new(k);
    let mut segs = Vec::new();
    for (id, a, b) in &scene.lines {
        let s = k.visible_segment(&scene.truth, a, b, 15.0)?;
        let d = (s.b - s.a) / s.length();
        let n = Vec2::new(-d.y, d.x);
        let seg = Segment::new(s.a + n * noise.sample(rng), s.b + n * noise.sample(rng));
        segs.push(seg);
        p.lines.push(LineCorrespondence {
            id: id.clone(),
            a: *a,
            b: *b,
            segment: seg,
            sigma: 1.0,
            model_cov: None,
            end_sigma: None,
        });
    }
    if !scene.decoys.is_empty() {
        for (&i, (a, b)) in outliers.iter().zip(&scene.decoys) {
            let s = k.visible_segment(&scene.truth, a, b, 5.0)?;
            let d = (s.b - s.a) / s.length();
            let n = Vec2::new(-d.y, d.x);
            p.lines[i].segment = Segment::new(s.a + n * noise.sample(rng), s.b + n * noise.sample(rng));
        }
    } else if outliers.len() >= 2 {
        for (j, &i) in outliers.iter().enumerate() {
            p.lines[i].segment = segs[outliers[(j + 1) % outliers.len()]];
        }
    }
    Some(p)
}

struct Tally {
    ok: usize,
    rot: Vec<f64>,
    ctr: Vec<f64>,
    found: usize,
    tp: usize,
    fp: usize,
    fn_: usize,
    trials: usize,
    top: std::collections::BTreeMap<String, usize>,
    lost: std::collections::BTreeMap<String, usize>,
}

/// One row of the table: a scene, an estimator and a prior, over `trials`
/// draws of the outliers (`pct` percent at random, or the `fixed` ones).
struct Case<'a> {
    scene: &'a LineScene,
    case: &'static str,
    alg: Variant,
    prior: &'static str,
    pct: f64,
    fixed: Option<&'a [usize]>,
}

impl Tally {
    /// One trial's estimate against its planted outliers `outl`.
    fn add(&mut self, scene: &LineScene, prob: &PoseProblem, outl: &[usize], e: &PoseEstimate) {
        let ce = (e.pose.center() - scene.truth.center()).norm();
        self.rot.push(e.pose.angle_to(&scene.truth).to_degrees());
        self.ctr.push(ce);
        if success(scene, &e.pose) {
            self.ok += 1;
        }
        let flagged: Vec<usize> =
            e.observations.iter().enumerate().filter(|(_, o)| !o.inlier).map(|(i, _)| i).collect();
        self.found += flagged.len();
        self.tp += flagged.iter().filter(|i| outl.contains(i)).count();
        self.fp += flagged.iter().filter(|i| !outl.contains(i)).count();
        self.fn_ += outl.iter().filter(|i| !flagged.contains(i)).count();
        if let Some((i, _)) = e.observations.iter().enumerate().max_by(|a, b| a.1.hat.total_cmp(&b.1.hat)) {
            *self.top.entry(prob.lines[i].id.clone()).or_default() += 1;
        }
        for &i in flagged.iter().filter(|i| !outl.contains(i)) {
            *self.lost.entry(prob.lines[i].id.clone()).or_default() += 1;
        }
    }

    fn row(mut self, c: &Case) -> Row {
        let med = |v: &mut Vec<f64>| {
            if v.is_empty() {
                return f64::INFINITY;
            }
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let n = c.scene.lines.len();
        let done = self.rot.len().max(1);
        let (tp, fp, fn_) = (self.tp, self.fp, self.fn_);
        Row {
            scene: c.scene.name,
            case: c.case,
            algorithm: c.alg,
            prior: c.prior,
            outlier_pct: match c.fixed {
                Some(f) => (100.0 * f.len() as f64 / n as f64).round(),
                None => c.pct,
            },
            trials: self.trials,
            success_rate: self.ok as f64 / self.trials.max(1) as f64,
            median_rot_deg: med(&mut self.rot),
            median_center_err: med(&mut self.ctr),
            mean_outliers_found: self.found as f64 / done as f64,
            precision: (tp + fp > 0).then(|| tp as f64 / (tp + fp) as f64),
            recall: (tp + fn_ > 0).then(|| tp as f64 / (tp + fn_) as f64),
            top_leverage: self.top.iter().max_by_key(|(_, n)| **n).map(|(k, n)| (k.clone(), *n)),
            lost_inliers: {
                let mut v: Vec<(String, usize)> = self.lost.into_iter().collect();
                v.sort_by_key(|b| std::cmp::Reverse(b.1));
                v
            },
        }
    }
}

fn run_case(c: &Case, trials: usize, seed: u64, row: u64) -> Row {
    let st = start(c.scene);
    let pr = prior(c.prior, st);
    let mut t = Tally {
        ok: 0,
        rot: vec![],
        ctr: vec![],
        found: 0,
        tp: 0,
        fp: 0,
        fn_: 0,
        trials,
        top: Default::default(),
        lost: Default::default(),
    };
    let n = c.scene.lines.len();
    for trial in 0..trials {
        let mut rng = trial_rng(seed, row, trial as u64);
        let outl: Vec<usize> = match c.fixed {
            Some(f) => f.to_vec(),
            None => {
                let mut idx: Vec<usize> = (0..n).collect();
                for i in 0..n {
                    let j = rng.gen_range(i..n);
                    idx.swap(i, j);
                }
                idx.truncate((c.pct / 100.0 * n as f64).round() as usize);
                idx
            }
        };
        let Some(prob) = observe(c.scene, &outl, &mut rng) else {
            continue;
        };
        let robust = RobustOptions { seed: trial as u64, ..RobustOptions::default() };
        match estimate(&prob, c.alg, &st, Some(&pr), &SolveOptions::default(), &robust) {
            Ok(e) => t.add(c.scene, &prob, &outl, &e),
            Err(_) => t.fn_ += outl.len(),
        }
    }
    t.row(c)
}

pub fn run(trials: usize, seed: u64) -> Vec<Row> {
    let mut out = Vec::new();
    let mut row = 0u64;
    for scene in [hallway(), outdoor()] {
        for (pi, &pct) in OUTLIER_PCT.iter().enumerate() {
            for alg in ALGORITHMS {
                // the same draws for every algorithm of a row (common random numbers)
                let c = Case { scene: &scene, case: "random", alg, prior: "high", pct, fixed: None };
                out.push(run_case(&c, trials, seed, 1000 * row + pi as u64));
            }
        }
        row += 1;
    }
    for (case, (scene, outl)) in [("indoor-frame-8", indoor_frame_8()), ("outdoor-frame-3", outdoor_frame_3())] {
        for pk in ["high", "low"] {
            for alg in ALGORITHMS {
                let c = Case { scene: &scene, case, alg, prior: pk, pct: 0.0, fixed: Some(&outl) };
                out.push(run_case(&c, trials, seed, 7000 + row));
            }
        }
        row += 1;
    }
    out
}

pub fn report(rows: &[Row]) -> Report {
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or("-".into());
    let mut table = String::from(
        "Section 3.5: robust pose under mismatched lines (success: center within 1 % of the depth, rotation within 0.5 deg)\n\
         scene    case             algorithm        prior  out% |  success  med_rot  med_ctr  found  precision  recall\n",
    );
    for r in rows {
        table += &format!(
            "{:<8} {:<16} {:<16} {:<5} {:>4.0} | {:>8.2} {:>8.3} {:>8.3} {:>6.1} {:>10} {:>7}\n",
            r.scene,
            r.case,
            r.algorithm.name(),
            r.prior,
            r.outlier_pct,
            r.success_rate,
            r.median_rot_deg,
            r.median_center_err,
            r.mean_outliers_found,
            opt(r.precision),
            opt(r.recall)
        );
        if r.case != "random" {
            let top =
                r.top_leverage.as_ref().map(|(k, n)| format!("{k} ({n}/{} trials)", r.trials)).unwrap_or("-".into());
            let lost: Vec<String> = r.lost_inliers.iter().map(|(k, n)| format!("{k} ({n})")).collect();
            table += &format!(
                "         largest leverage: {top}; correct lines flagged (trials): {}\n",
                if lost.is_empty() { "none".to_string() } else { lost.join(", ") }
            );
        }
    }
    table += "thesis (Tables 3.1-3.4): indoor frame 8, med_r_and_t_mod 0.05/0.38/0.32 ft (high prior, a line in depth lost), \
              0.04/0.01/0.00 ft (low prior); outdoor frame 3, 2.5 ft along the walkway for both priors\n";
    let mut csv = String::from(
        "scene,case,algorithm,prior,outlier_pct,trials,success_rate,median_rot_deg,median_center_err,mean_outliers_found,precision,recall\n",
    );
    for r in rows {
        csv += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.scene,
            r.case,
            r.algorithm,
            r.prior,
            r.outlier_pct,
            r.trials,
            num(r.success_rate),
            num(r.median_rot_deg),
            num(r.median_center_err),
            num(r.mean_outliers_found),
            r.precision.map(num).unwrap_or_default(),
            r.recall.map(num).unwrap_or_default()
        );
    }
    Report::new(table, csv)
}
