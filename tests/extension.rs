//! Model extension past the thesis (issue 15): sequential mode as good as
//! batch at a constant cost per frame.

use waymark::estimators::Variant;
use waymark::extension::{extend_model, mean_error, ExtendMode, ExtendOptions, ExtensionBuilder};
use waymark::model::Status;
use waymark::pipeline::{run, FrameResult, RunOptions};
use waymark::sequence::Sequence;
use waymark::synth::{scene, synthesize, SynthOptions};

/// A synthetic hallway of `frames` frames (not rendered) and its poses by r_and_t_mod.
fn solved_hallway(frames: usize, seed: u64) -> (Sequence, Vec<FrameResult>) {
    let opts = SynthOptions { frames, seed, render: false, ..SynthOptions::default() };
    let seq = synthesize(&scene("hallway", frames, seed).unwrap(), &opts).sequence;
    let results =
        run(&seq, &RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() }, &mut |_, _| {}).remove(0);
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
/// over the last 100 frames are at most 1.5x those of the first 100 in
/// which any track is estimated (frames 100-199: the robot drives toward
/// the tracks, which reach the 1-degree angle gate only there). Counted,
/// not timed, so that the check cannot flake; the times are printed
/// (measured: 15150 terms in 3.7 ms for frames 100-199, 9366 in 2.8 ms for
/// frames 900-999).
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
    let (mut terms, mut times) = (Vec::new(), Vec::new());
    for chunk in results.chunks(100) {
        let (before, t) = (b.sequential_terms(), std::time::Instant::now());
        b.add(chunk);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        terms.push(b.sequential_terms() - before);
    }
    eprintln!("view terms per 100 frames: {terms:?}; ms: {times:.2?}");
    let first = terms.iter().copied().find(|t| *t > 0).expect("some track is estimated");
    assert!(terms[9] as f64 <= 1.5 * first as f64, "{terms:?}");
    assert!(terms[9] > 0, "the last frames' views are summed");
}

/// The sequential points' covariances are consistent (the box, 300 trials,
/// batches of 2 frames): mean NEES within 15 % of 3 (measured 3.05).
#[test]
fn sequential_points_are_consistent() {
    let opts = ExtendOptions { mode: ExtendMode::Sequential(2), ..ExtendOptions::default() };
    let rows = waymark::experiments::consistency::run_with(300, 2, 0.0, &opts);
    let point = rows.iter().find(|r| r.quantity == "point").unwrap();
    eprintln!("sequential:2 point NEES {:.3} over {}", point.mean_nees, point.samples);
    assert!((point.mean_nees - 3.0).abs() < 0.15 * 3.0, "{point:?}");
}
