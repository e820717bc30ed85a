//! Section 4.4.1: model extension and refinement on the box sequence
//! (Table 4.2, batch mode; Fig. 4.3, sequential mode).
//!
//! The box of `waymark synth box` (200 x 150 x 120 mm, on a turntable turning
//! 3.6 degrees a frame in front of a fixed camera 650 mm from its top front
//! corner, 256 x 242 pixels, 23 degree field of view), with 30 marks on the
//! three faces the camera sees in all 8 frames, as in Fig. 4.2: every other
//! mark is the model ("crosses"), the rest are new ("circles"). Each trial
//! builds the sequence in memory and runs what `waymark run --variants
//! r_and_t --features points --extend ...` runs: poses by `r_and_t` with the
//! model noise carried into the image (section 4.2), the first frame from
//! rotation sampling, then triangulation and fusion (section 4.3).
//!
//! The thesis' marks were measured by hand on real images; ours get Gaussian
//! image noise of [`IMAGE_SIGMA_PX`], and the errors are pooled over the
//! trials (RMS over every point of every trial).

use super::{num, trial_rng, Report};
use crate::estimators::Variant;
use crate::extension::{extend_model, ExtendMode, ExtendOptions};
use crate::geometry::{Mat3, Pose, Vec2, Vec3};
use crate::io::sequence::{Measurement, Observation, Sequence};
use crate::model::{Model, ModelPoint, Status};
use crate::pipeline::{self, Features, FrameResult, RunOptions};
use rand::rngs::StdRng;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Table 4.2's uniform model noise, +/- mm on each coordinate.
pub const NOISE_MM: [f64; 8] = [0.0, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 20.0];
/// The box sequence's frames.
pub const FRAMES: usize = 8;
/// Image noise of every mark, pixels (the thesis' box images were digitized
/// to 256 x 242; a quarter pixel is what a careful corner localizer gets).
pub const IMAGE_SIGMA_PX: f64 = 0.25;
/// The turntable's step, degrees a frame; the sign keeps the front and right
/// faces in view for all 8 frames.
pub const STEP_DEG: f64 = -3.6;
/// Fig. 4.3's model noise, +/- mm.
pub const SEQUENCE_NOISE_MM: f64 = 5.0;

/// The 30 marks: (id, true position, whether it is in the model).
pub fn marks() -> Vec<(String, Vec3, bool)> {
    let (hx, hy, h) = (100.0, 75.0, 120.0);
    let mut all = Vec::new();
    // top face: the four corners and a 4 x 2 grid
    for (x, y) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        all.push(Vec3::new(x * hx, y * hy, h));
    }
    for u in [-0.6, -0.2, 0.2, 0.6] {
        for v in [-0.45, 0.45] {
            all.push(Vec3::new(u * hx, v * hy, h));
        }
    }
    // front face (y = -hy): 5 x 2
    for u in [-0.7, -0.35, 0.0, 0.35, 0.7] {
        for v in [0.3, 0.7] {
            all.push(Vec3::new(u * hx, -hy, v * h));
        }
    }
    // right face (x = +hx): 4 x 2
    for u in [-0.6, -0.2, 0.2, 0.6] {
        for v in [0.3, 0.7] {
            all.push(Vec3::new(hx, u * hy, v * h));
        }
    }
    all.into_iter()
        .enumerate()
        .map(|(i, p)| {
            let model = i % 2 == 0;
            (format!("{}{}", if model { "m" } else { "n" }, i / 2), p, model)
        })
        .collect()
}

/// One trial's sequence: the marks' noisy pixels in every frame, and the
/// model points moved by uniform noise of +/- `noise` with its covariance.
pub fn sequence(noise: f64, sigma_px: f64, rng: &mut StdRng) -> (Sequence, Vec<Pose>) {
    let camera = crate::research::synth::box_camera();
    let poses = crate::research::synth::box_path(FRAMES, STEP_DEG);
    let marks = marks();
    let mut model = Model::default();
    for (id, p, is_model) in &marks {
        if *is_model {
            let e = if noise > 0.0 { Vec3::from_fn(|_, _| rng.gen_range(-noise..noise)) } else { Vec3::zeros() };
            model.points.push(ModelPoint {
                id: id.clone(),
                xyz: p + e,
                // uniform on +/- a has variance a^2 / 3
                cov: (noise > 0.0).then(|| Mat3::identity() * (noise * noise / 3.0)),
                status: Status::Model,
                n_views: 0,
                angle_deg: None,
            });
        }
    }
    let n01 = Normal::new(0.0, 1.0).expect("unit normal");
    let mut observations = Vec::new();
    for (f, pose) in poses.iter().enumerate() {
        for (id, p, _) in &marks {
            let Some(uv) = camera.project(&pose.transform(p)) else { continue };
            let uv = uv + Vec2::new(n01.sample(rng), n01.sample(rng)) * sigma_px;
            observations.push(Observation {
                frame: f,
                id: id.clone(),
                measurement: Measurement::Point(uv),
                sigma: None,
            });
        }
    }
    let seq = Sequence {
        root: "box".into(),
        observations,
        ground_truth: poses.iter().copied().enumerate().collect(),
        ground_truth_points: marks.iter().map(|(id, p, _)| (id.clone(), *p)).collect(),
        ..Sequence::new("box", "mm", camera, sigma_px, model, FRAMES)
    };
    (seq, poses)
}

/// The poses of one trial, as `waymark run --variants r_and_t --features points` gives them.
pub fn solve(seq: &Sequence) -> Vec<FrameResult> {
    let opts = RunOptions { variants: vec![Variant::RAndT], features: Features::Points, ..RunOptions::default() };
    pipeline::solve_sequence(seq, &opts, &mut |_, _| {}).pop().unwrap_or_default()
}

/// Sums of squared errors, by kind, pooled over trials.
#[derive(Clone, Debug, Default)]
struct Pool {
    input: (f64, usize),
    refined: (f64, usize),
    new: (f64, usize),
    new_pct: (f64, usize),
    new_expected: usize,
    failed_frames: usize,
}

impl Pool {
    fn add(&mut self, seq: &Sequence, model: &Model, first: &Pose) {
        for p in &model.points {
            let Some(truth) = seq.ground_truth_points.get(&p.id) else { continue };
            let e2 = (p.xyz - truth).norm_squared();
            match p.status {
                Status::New => {
                    self.new.0 += e2;
                    self.new.1 += 1;
                    self.new_pct.0 += 100.0 * e2.sqrt() / first.transform(truth).z;
                    self.new_pct.1 += 1;
                }
                _ => {
                    self.refined.0 += e2;
                    self.refined.1 += 1;
                }
            }
        }
        for p in &seq.model.points {
            self.input.0 += (p.xyz - seq.ground_truth_points[&p.id]).norm_squared();
            self.input.1 += 1;
        }
        self.new_expected += seq.ground_truth_points.len() - seq.model.points.len();
    }
}

fn rms((s, n): (f64, usize)) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

fn mean((s, n): (f64, usize)) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// One row of Table 4.2.
#[derive(Clone, Debug)]
pub struct BoxRow {
    pub noise_mm: f64,
    pub rms_input_mm: f64,
    pub rms_refined_mm: f64,
    pub rms_new_mm: f64,
    /// Mean new-point error over its depth in the first frame, percent.
    pub new_pct_depth: f64,
    /// New points located, over all trials, and how many there were to locate.
    pub located: usize,
    pub to_locate: usize,
    pub failed_frames: usize,
    pub trials: usize,
}

pub fn run_box(trials: usize, seed: u64) -> Vec<BoxRow> {
    let opts = ExtendOptions { mode: ExtendMode::Batch, ..ExtendOptions::default() };
    NOISE_MM
        .iter()
        .enumerate()
        .map(|(row, &noise)| {
            let mut pool = Pool::default();
            for t in 0..trials {
                let mut rng = trial_rng(seed, row as u64, t as u64);
                let (seq, poses) = sequence(noise, IMAGE_SIGMA_PX, &mut rng);
                let results = solve(&seq);
                pool.failed_frames += results.iter().filter(|r| r.result.is_err()).count();
                let ext = extend_model(&seq, &results, &opts);
                pool.add(&seq, &ext.model, &poses[0]);
            }
            BoxRow {
                noise_mm: noise,
                rms_input_mm: rms(pool.input),
                rms_refined_mm: rms(pool.refined),
                rms_new_mm: rms(pool.new),
                new_pct_depth: mean(pool.new_pct),
                located: pool.new.1,
                to_locate: pool.new_expected,
                failed_frames: pool.failed_frames,
                trials,
            }
        })
        .collect()
}

pub fn box_report(rows: &[BoxRow]) -> Report {
    let thesis = super::thesis_tables::TABLE_4_2;
    let mut table = format!(
        "Table 4.2: box, {FRAMES} frames, batch mode, {IMAGE_SIGMA_PX} px image noise, {} trials pooled (thesis in brackets)\n\
         {:>8}{:>16}{:>18}{:>16}{:>10}{:>10}{:>8}\n",
        rows.first().map_or(0, |r| r.trials),
        "+/- mm",
        "rms input mm",
        "rms refined mm",
        "rms new mm",
        "new %",
        "located",
        "failed"
    );
    for r in rows {
        let th = thesis.iter().find(|t| t[0] == r.noise_mm);
        let b = |i: usize| th.map_or(String::new(), |t| format!("[{:.2}]", t[i]));
        table += &format!(
            "{:>8.0}{:>8.2}{:>8}{:>9.2}{:>9}{:>8.2}{:>8}{:>10.3}{:>6}/{:<4}{:>6}\n",
            r.noise_mm,
            r.rms_input_mm,
            b(1),
            r.rms_refined_mm,
            b(2),
            r.rms_new_mm,
            b(3),
            r.new_pct_depth,
            r.located,
            r.to_locate,
            r.failed_frames
        );
    }
    let mut csv = String::from("noise_mm,rms_input_mm,rms_refined_mm,rms_new_mm\n");
    for r in rows {
        csv +=
            &format!("{},{},{},{}\n", num(r.noise_mm), num(r.rms_input_mm), num(r.rms_refined_mm), num(r.rms_new_mm));
    }
    Report::new(table, csv)
}

/// One point of Fig. 4.3: the errors once the batch ending at `frame` is fused.
#[derive(Clone, Debug)]
pub struct SequenceRow {
    pub frame: usize,
    pub rms_new_mm: f64,
    pub rms_refined_mm: f64,
    pub trials: usize,
}

/// Fig. 4.3: sequential mode, batches of 2 frames each fused with the
/// estimate so far (eqs. 4.16-4.17), +/- 5 mm of model noise. A frame is
/// used once: the batches are (0, 1), (2, 3), ...; reusing a frame in two
/// batches would count its measurements twice in the fused covariance.
pub fn run_sequence(trials: usize, seed: u64) -> Vec<SequenceRow> {
    let opts = ExtendOptions { mode: ExtendMode::Sequential(2), ..ExtendOptions::default() };
    let ends: Vec<usize> = (1..FRAMES).step_by(2).collect();
    let mut pools = vec![Pool::default(); ends.len()];
    for t in 0..trials {
        let mut rng = trial_rng(seed, 100, t as u64);
        let (seq, poses) = sequence(SEQUENCE_NOISE_MM, IMAGE_SIGMA_PX, &mut rng);
        let results = solve(&seq);
        for (pool, &end) in pools.iter_mut().zip(&ends) {
            let ext = extend_model(&seq, &results[..=end], &opts);
            pool.add(&seq, &ext.model, &poses[0]);
        }
    }
    ends.iter()
        .zip(pools)
        .map(|(&frame, p)| SequenceRow { frame, rms_new_mm: rms(p.new), rms_refined_mm: rms(p.refined), trials })
        .collect()
}

pub fn sequence_report(rows: &[SequenceRow]) -> Report {
    let mut table = format!(
        "Fig. 4.3: box, sequential mode (batches of 2 frames), +/- {SEQUENCE_NOISE_MM} mm model noise, \
         {IMAGE_SIGMA_PX} px image noise, {} trials pooled\n\
         (thesis: new points 6.5 mm after the first pair to about 3.7 mm; model points 4.49 mm to about 2.8 mm)\n\
         {:>6}{:>14}{:>18}\n",
        rows.first().map_or(0, |r| r.trials),
        "frame",
        "rms new mm",
        "rms refined mm"
    );
    let mut csv = String::from("frame,rms_new_mm,rms_refined_mm\n");
    for r in rows {
        table += &format!("{:>6}{:>14.2}{:>18.2}\n", r.frame, r.rms_new_mm, r.rms_refined_mm);
        csv += &format!("{},{},{}\n", r.frame, num(r.rms_new_mm), num(r.rms_refined_mm));
    }
    Report::new(table, csv)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fig. 4.2's marks are tracked over all 8 frames: every mark faces the
    /// camera and projects inside the image in every frame.
    #[test]
    fn every_mark_is_seen_in_every_frame() {
        let k = crate::research::synth::box_camera();
        let poses = crate::research::synth::box_path(FRAMES, STEP_DEG);
        let marks = marks();
        assert_eq!(marks.len(), 30);
        assert_eq!(marks.iter().filter(|m| m.2).count(), 15);
        let normal = |p: &Vec3| {
            if p.z == 120.0 {
                Vec3::z()
            } else if p.y == -75.0 {
                -Vec3::y()
            } else {
                Vec3::x()
            }
        };
        for pose in &poses {
            for (id, p, _) in &marks {
                let uv = k.project(&pose.transform(p)).unwrap_or_else(|| panic!("{id} behind"));
                assert!(uv.x > 0.0 && uv.x < 256.0 && uv.y > 0.0 && uv.y < 242.0, "{id} at {uv:?}");
                assert!(normal(p).dot(&(pose.center() - p)) > 0.0, "{id} faces away");
            }
        }
    }
}
