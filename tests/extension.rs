//! Model extension past the thesis (issue 15): sequential mode as good as
//! batch at a constant cost per frame.

mod common;

use waymark::estimators::Variant;
use waymark::extension::{extend_model, mean_error, ExtendMode, ExtendOptions, ExtensionBuilder};
use waymark::io::sequence::Sequence;
use waymark::model::Status;
use waymark::pipeline::{solve_sequence, FrameResult, RunOptions};
use waymark::research::synth::{scene, synthesize, SynthOptions};

/// A synthetic hallway of `frames` frames (not rendered) and its poses by r_and_t_mod.
fn solved_hallway(frames: usize, seed: u64) -> (Sequence, Vec<FrameResult>) {
    let opts = SynthOptions { frames, seed, render: false, ..SynthOptions::default() };
    let seq = synthesize(&scene("hallway", frames, seed).unwrap(), &opts).sequence;
    let results = solve_sequence(
        &seq,
        &RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() },
        &mut |_, _| {},
    )
    .remove(0);
    (seq, results)
}

fn extended(seq: &Sequence, results: &[FrameResult], mode: ExtendMode) -> (f64, usize) {
    let ext = extend_model(seq, results, &ExtendOptions { mode, ..ExtendOptions::default() });
    let (err, n) = mean_error(seq, &ext.model).expect("ground truth for the tracks");
    assert_eq!(n, ext.count(Status::New) + ext.count(Status::Refined));
    (err, ext.count(Status::New))
}

/// The synthetic hallway, 100 frames: sequential:N for N = 2, 5, 10, 25
/// within 1.1x the batch mean error of the new points, with as many new
/// points (measured: 0.0705-0.0706 ft against 0.0705, all 12 in every mode;
/// the thesis' per-batch fusion gave 0 to 12 points at 0.20-0.26 ft).
#[test]
fn sequential_extension_matches_batch_on_100_frames() {
    let (seq, results) = solved_hallway(100, 1);
    let (batch, n_batch) = extended(&seq, &results, ExtendMode::Batch);
    assert_eq!(n_batch, 12);
    for n in [2, 5, 10, 25] {
        let (err, count) = extended(&seq, &results, ExtendMode::Sequential(n));
        eprintln!("100 frames, sequential:{n}: {err:.4} ft ({count} new) against batch {batch:.4} ({n_batch})");
        assert!(err <= 1.1 * batch, "sequential:{n}: {err} against batch {batch}");
        assert_eq!(count, n_batch, "sequential:{n}");
    }
}

/// 1000 frames: sequential:2 and :10 within 1.1x batch with as many new
/// points (measured 0.0518 ft in all three); and the cost per frame does
/// not grow with the frames seen: the view terms the running sums compute
/// per track view added are at most 20 over the whole run (measured 6.5;
/// re-linearizing every track at every batch of 2 frames would cost about
/// half the views so far, hundreds, per view), and over the last 100
/// frames at most 1.5x the run's (measured 4.1: the rebuilds, when an
/// estimate moves by 1 % of its sigma, come early and thin out). Exact
/// model points are counted, not summed, so the terms are the tracks'
/// alone. Counted, not timed, so that the check cannot flake; the times
/// are printed.
#[test]
fn sequential_extension_over_1000_frames_costs_the_same_per_frame() {
    let (seq, results) = solved_hallway(1000, 1);
    let (batch, n_batch) = extended(&seq, &results, ExtendMode::Batch);
    for n in [2, 10] {
        let (err, count) = extended(&seq, &results, ExtendMode::Sequential(n));
        eprintln!("1000 frames, sequential:{n}: {err:.4} ft ({count} new) against batch {batch:.4} ({n_batch})");
        assert!(err <= 1.1 * batch, "sequential:{n}: {err} against batch {batch}");
        assert_eq!(count, n_batch);
    }
    let opts = ExtendOptions { mode: ExtendMode::Sequential(2), ..ExtendOptions::default() };
    let mut b = ExtensionBuilder::new(&seq, &opts);
    let (mut per_view, mut times, mut all_views) = (Vec::new(), Vec::new(), 0);
    for chunk in results.chunks(100) {
        let (before, t) = (b.sequential_terms(), std::time::Instant::now());
        b.add(&seq, chunk);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        let views: usize = chunk
            .iter()
            .filter(|r| r.ok_estimate().is_some())
            .map(|r| seq.frame_observations(r.frame).iter().filter(|o| seq.model.find(&o.id).is_none()).count())
            .sum();
        per_view.push((b.sequential_terms() - before) as f64 / views.max(1) as f64);
        all_views += views;
    }
    let run = b.sequential_terms() as f64 / all_views as f64;
    eprintln!("view terms per track view: {run:.2} over the run, per 100 frames {per_view:.2?}; ms: {times:.2?}");
    assert!(run <= 20.0, "{run} terms per view");
    assert!(per_view[9] <= 1.5 * run, "{per_view:?} against {run}");
    assert!(per_view[9] > 0.0, "the last frames' views are summed");
}

/// The sequential points' covariances are consistent (the box, 300 trials,
/// batches of 2 frames): mean NEES within 15 % of 3 (measured 3.05).
#[test]
fn sequential_points_are_consistent() {
    let opts = ExtendOptions { mode: ExtendMode::Sequential(2), ..ExtendOptions::default() };
    let rows = waymark::research::experiments::consistency::run_with(300, 2, 0.0, &opts);
    let point = rows.iter().find(|r| r.quantity == "point").unwrap();
    eprintln!("sequential:2 point NEES {:.3} over {}", point.mean_nees, point.samples);
    assert!((point.mean_nees - 3.0).abs() < 0.15 * 3.0, "{point:?}");
}

/// Held-out lines, per line: (seen in 3 or more ok frames, recovered), and
/// the recovered ones' angles (degrees) and end-point offsets over depth.
fn held_out_lines(seq: &Sequence, results: &[FrameResult]) -> (usize, usize, Vec<f64>, Vec<f64>) {
    let ext = extend_model(seq, results, &ExtendOptions::default());
    let ok: std::collections::BTreeSet<usize> =
        results.iter().filter(|r| r.ok_estimate().is_some()).map(|r| r.frame).collect();
    let seen3 = seq
        .ground_truth_lines
        .keys()
        .filter(|id| seq.observations.iter().filter(|o| &o.id == *id && ok.contains(&o.frame)).count() >= 3)
        .count();
    let errs = waymark::extension::line_errors(seq, &ext.model);
    let recovered = errs.len();
    (seen3, recovered, errs.iter().map(|e| e.1).collect(), errs.iter().map(|e| e.2).collect())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The Model House imported with 30 % of its points and 30 % of its lines
/// in the model: at least 80 % of the held-out lines seen in 3 or more
/// frames become new lines (measured 20 of 21), the median angle to the
/// true line under 0.15 degree (measured 0.065) and the median end-point
/// offset from it under 0.15 % of the depth (measured 0.058 %). The data
/// are fixed, so the measured figures move only with the code; the bounds
/// are a little over twice them, where a line fit in the wrong frame or a
/// dropped covariance lands several times farther.
#[test]
fn model_house_held_out_lines_are_recovered() {
    let Some(data) = common::dataset("vgg-model-house") else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("house");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_waymark"))
        .args(["import", "vgg", data.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--model-fraction", "0.3", "--line-fraction", "0.3"])
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let seq = waymark::io::sequence::read_sequence(&out).unwrap();
    assert!(seq.ground_truth_lines.len() > 10);
    let results = solve_sequence(
        &seq,
        &RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() },
        &mut |_, _| {},
    )
    .remove(0);
    let (seen3, recovered, angles, offsets) = held_out_lines(&seq, &results);
    let (ma, mo) = (median(angles), median(offsets));
    eprintln!(
        "Model House: {recovered} of {seen3} held-out lines; median angle {ma:.3} deg, offset {:.3} %",
        100.0 * mo
    );
    assert!(recovered as f64 >= 0.8 * seen3 as f64, "{recovered} of {seen3}");
    assert!(ma < 0.15 && mo < 0.0015, "{ma} deg, {mo}");
}

/// The synthetic hallway with half its lines held out, 40 seeds. The robot
/// drives along the corridor, so a line along it (baseboards, ceiling
/// edges) has all its projection planes nearly one plane and is not fixed
/// by the images: the uncertainty gate leaves those out (measured 76 of
/// 77). Of the other held-out lines seen in 3 or more frames at least 90 %
/// are recovered (measured 425 of 443), and their covariances describe
/// their errors: the NEES of the end points' offsets from the true line (4
/// dof, the rank of the 6x6) averages 4 within 20 % (measured 3.97). (Their
/// depths are weakly fixed by the forward motion, so their errors are
/// large, several degrees and about 2 % of the depth at the median, as the
/// points' are; they are also what the covariances say.)
#[test]
fn hallway_held_out_lines_are_recovered_with_consistent_covariances() {
    let (mut seen, mut got, mut nees) = (0, 0, Vec::new());
    let (mut angles, mut offsets) = (Vec::new(), Vec::new());
    for seed in 1..=40u64 {
        let opts = SynthOptions { seed, hold_out_lines: 0.5, render: false, ..SynthOptions::default() };
        let seq = synthesize(&scene("hallway", 10, seed).unwrap(), &opts).sequence;
        let results = solve_sequence(
            &seq,
            &RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() },
            &mut |_, _| {},
        )
        .remove(0);
        let ext = extend_model(&seq, &results, &ExtendOptions::default());
        let travel = (seq.ground_truth[&9].center() - seq.ground_truth[&0].center()).normalize();
        for (id, (a, b)) in &seq.ground_truth_lines {
            let views = seq.observations.iter().filter(|o| &o.id == id).count();
            if views >= 3 && (b - a).normalize().dot(&travel).abs() < 0.9 {
                seen += 1;
                got += usize::from(ext.model.lines.iter().any(|l| &l.id == id));
            }
        }
        for (_, a, o) in waymark::extension::line_errors(&seq, &ext.model) {
            angles.push(a);
            offsets.push(o);
        }
        for l in ext.model.lines.iter().filter(|l| l.status == Status::New) {
            let (ta, tb) = seq.ground_truth_lines[&l.id];
            let dt = (tb - ta).normalize();
            let mut err = nalgebra::Vector6::zeros();
            for (k, q) in [l.a, l.b].iter().enumerate() {
                // the end point's offset from the true line, normal to it
                let off = (q - ta) - dt * (q - ta).dot(&dt);
                err.fixed_rows_mut::<3>(3 * k).copy_from(&off);
            }
            let c6 = l.cov6.expect("a new line has its 6x6 covariance");
            let pinv = c6.svd(true, true).pseudo_inverse(1e-12 * c6.norm()).unwrap();
            nees.push(err.dot(&(pinv * err)));
        }
    }
    let mean = nees.iter().sum::<f64>() / nees.len() as f64;
    eprintln!(
        "hallway: {got} of {seen} held-out lines across the travel; NEES {mean:.2} over {}; median angle {:.2} deg, \
         offset {:.2} %",
        nees.len(),
        median(angles),
        100.0 * median(offsets)
    );
    assert!(got as f64 >= 0.9 * seen as f64, "{got} of {seen}");
    assert!((mean - 4.0).abs() < 0.2 * 4.0, "NEES {mean}");
}

/// Model lines with a covariance are refined: the hallway with model noise
/// of 0.05, 0.1 and 0.3 ft (10 seeds, 30 frames): the refined lines' median
/// end-point offset from the true line is below the given lines' (measured
/// 0.35 against 0.42 %, 0.66 against 0.80 %, 2.25 against 2.48 % of the
/// depth: the forward motion fixes the far wall's lines weakly, so the
/// measurement adds a little to a good model and more to a poor one).
#[test]
fn noisy_model_lines_are_refined() {
    for mn in [0.05, 0.1, 0.3] {
        let (mut given, mut refined) = (Vec::new(), Vec::new());
        for seed in 1..=10u64 {
            let opts = SynthOptions { seed, model_noise: mn, frames: 30, render: false, ..SynthOptions::default() };
            let seq = synthesize(&scene("hallway", 30, seed).unwrap(), &opts).sequence;
            let results = solve_sequence(
                &seq,
                &RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() },
                &mut |_, _| {},
            )
            .remove(0);
            let ext = extend_model(&seq, &results, &ExtendOptions::default());
            let mut input = seq.model.clone();
            for l in &mut input.lines {
                l.status = Status::Refined;
            }
            let before: std::collections::BTreeMap<String, f64> =
                waymark::extension::line_errors(&seq, &input).into_iter().map(|(id, _, o)| (id, o)).collect();
            for (id, _, o) in waymark::extension::line_errors(&seq, &ext.model) {
                assert_eq!(ext.model.lines.iter().find(|l| l.id == id).unwrap().status, Status::Refined);
                given.push(before[&id]);
                refined.push(o);
            }
        }
        let (g, r) = (median(given), median(refined));
        eprintln!("model noise {mn} ft: refined lines {:.3} % of depth off, given {:.3} %", 100.0 * r, 100.0 * g);
        assert!(r < g, "{mn}: refined {r} against given {g}");
    }
}
