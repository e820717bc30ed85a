//! The thesis' synthetic tables, run at the thesis' trial counts, checked
//! against what chapter 2 and section 4.2.1 report about them.

use waymark::estimators::Variant;
use waymark::research::experiments::{
    box_extension, camera_errors, consistency, covariance, fragmentation, ls_lines, sampling,
};

fn sum(v: &[f64]) -> f64 {
    v.iter().sum()
}

/// Tables 2.3-2.4: zero noise gives zero error; every noisy row of r_and_t
/// beats r_then_t in rotation and in translation (summed over the axes);
/// errors grow with the noise.
#[test]
fn ls_lines_r_and_t_beats_r_then_t() {
    let rows = ls_lines::run(100, 1);
    let find = |alg, n, th, rho| {
        rows.iter()
            .find(|r: &&ls_lines::Row| {
                r.algorithm == alg && r.lines == n && r.noise_theta_deg == th && r.noise_rho_px == rho
            })
            .unwrap_or_else(|| panic!("row {alg} {n} {th} {rho}"))
    };
    for r in &rows {
        if r.noise_theta_deg == 0.0 && r.noise_rho_px == 0.0 {
            // exact data: the solver reaches the true pose to rounding
            assert!(sum(&r.rot_deg) < 1e-6 && sum(&r.t) < 1e-6, "zero-noise row {r:?}");
            assert_eq!(r.failures, 0);
            continue;
        }
        if r.algorithm != Variant::RAndT {
            continue;
        }
        assert_eq!(r.failures, 0, "r_and_t failed trials in {r:?}");
        let other = find(Variant::RThenT, r.lines, r.noise_theta_deg, r.noise_rho_px);
        assert!(sum(&r.rot_deg) < sum(&other.rot_deg), "rotation: {r:?} vs {other:?}");
        assert!(sum(&r.t) < sum(&other.t), "translation: {r:?} vs {other:?}");
    }
    for alg in [Variant::RAndT, Variant::RThenT] {
        for n in [5, 10, 14, 30] {
            let (lo, hi) = (find(alg, n, 1.0, 1.0), find(alg, n, 5.0, 5.0));
            assert!(sum(&hi.rot_deg) > 2.0 * sum(&lo.rot_deg), "{alg} {n} lines: rotation does not grow");
            assert!(sum(&hi.t) > 2.0 * sum(&lo.t), "{alg} {n} lines: translation does not grow");
        }
        // 5 lines: (1,5) and (5,1) lie between (1,1) and (5,5)
        let (lo, hi) = (find(alg, 5, 1.0, 1.0), find(alg, 5, 5.0, 5.0));
        for mid in [find(alg, 5, 1.0, 5.0), find(alg, 5, 5.0, 1.0)] {
            let (a, b, c) =
                (sum(&lo.t) + sum(&lo.rot_deg), sum(&mid.t) + sum(&mid.rot_deg), sum(&hi.t) + sum(&hi.rot_deg));
            assert!(a <= b * 1.05 && b <= c * 1.05, "{alg}: {a} {b} {c}");
        }
    }
}

/// Tables 2.5-2.6: the two agree without fragmentation; r_and_t_img breaks
/// down at 40 % along-line noise where r_and_t_mod does not; the low prior
/// pins the height and lowers the errors. (With E_2 given the measured
/// line's noise at the model end points, r_and_t_img agrees with
/// r_and_t_mod up to 30 %, where the thesis' grows from 20 %.)
#[test]
fn fragmentation_favours_r_and_t_mod_and_the_low_prior_pins_height() {
    let rows = fragmentation::run(1000, 1);
    let find = |alg, prior: &str, along| {
        rows.iter()
            .find(|r: &&fragmentation::Row| r.algorithm == alg && r.prior == prior && r.along_pct == along)
            .expect("row")
    };
    for prior in ["high", "low"] {
        for along in [1.0, 10.0] {
            let (img, m) = (find(Variant::RAndTImg, prior, along), find(Variant::RAndTMod, prior, along));
            // 10 %: the two model the same 1 px across the line; 1000 trials
            // put about 2.2 % sampling error on each std
            for (a, b) in img.rot_deg.iter().chain(&img.t).zip(m.rot_deg.iter().chain(&m.t)) {
                if *b > 1e-3 {
                    assert!((a - b).abs() <= 0.10 * b, "{prior} {along}%: {img:?} vs {m:?}");
                }
            }
        }
        let (img, m) = (find(Variant::RAndTImg, prior, 40.0), find(Variant::RAndTMod, prior, 40.0));
        let worst = |v: &[f64; 3]| v.iter().cloned().fold(0.0, f64::max);
        assert!(worst(&img.rot_deg) >= 1.5 * worst(&m.rot_deg), "40 %: {img:?} vs {m:?}");
    }
    for r in rows.iter().filter(|r| r.prior == "low") {
        assert!(r.t[2] < 0.01, "height not pinned: {r:?}");
        assert_eq!(r.failures, 0);
        // r_and_t_img at 40 %: its std is that of one trial in 1000 (a 2 px
        // fragment far along its line) that settles on a wrong minimum,
        // sigma0 25-30, under either prior; the other 999 are as tight as
        // r_and_t_mod's
        if r.algorithm == Variant::RAndTImg && r.along_pct == 40.0 {
            continue;
        }
        let high = find(r.algorithm, "high", r.along_pct);
        let norm = |v: &[f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(norm(&r.t) < norm(&high.t), "center std: {r:?} vs {high:?}");
        assert!(norm(&r.rot_deg) < norm(&high.rot_deg), "rotation std: {r:?} vs {high:?}");
    }
}

/// The largest relative difference between the experimental and the
/// computed std over the six columns of a Table 4.1 setting.
fn covariance_gap(rows: &[covariance::Row], sigma: f64, model: f64) -> f64 {
    let get = |kind| {
        rows.iter()
            .find(|r: &&covariance::Row| r.kind == kind && r.img_sigma_px == sigma && r.model_sigma == model)
            .expect("row")
    };
    let (e, c) = (get("experimental"), get("computed"));
    assert_eq!(e.failures, 0);
    e.t.iter().chain(&e.rot_deg).zip(c.t.iter().chain(&c.rot_deg)).map(|(a, b)| (a - b).abs() / a).fold(0.0, f64::max)
}

/// Table 4.1: computed and experimental standard deviations agree within
/// 15 % in every column for image noise and for 0.5 ft of model noise
/// (1000 trials give about 2.2 % sampling error on an experimental std;
/// measured at most 5 %). At 1 ft of model noise on a room of 10-20 ft the
/// first-order propagation of eqs. 4.7-4.10 is off by 21 % (measured), so
/// those rows get 25 %; that this is linearization and not a wrong
/// covariance is shown below it: the same propagation is within 10 % at
/// 0.1 and 0.25 ft, and without the model's covariance carried into the
/// image (the negative control) the computed std is off by more than 50 %.
#[test]
fn covariance_computed_matches_experimental() {
    let rows = covariance::run(1000, 1);
    for (sigma, model) in covariance::SETTINGS {
        let tol = if model < 1.0 { 0.15 } else { 0.25 };
        let gap = covariance_gap(&rows, sigma, model);
        assert!(gap <= tol, "sigma {sigma}, model {model}: computed std off by {gap:.3}");
    }
    let ladder = covariance::run_settings(&[(1.0, 0.1), (1.0, 0.25)], 1000, 2, true);
    for model in [0.1, 0.25] {
        let gap = covariance_gap(&ladder, 1.0, model);
        assert!(gap <= 0.10, "model {model}: computed std off by {gap:.3}");
    }
    let without = covariance::run_settings(&[(1.0, 0.5)], 1000, 1, false);
    let gap = covariance_gap(&without, 1.0, 0.5);
    assert!(gap > 0.5, "without the model covariance the computed std is only {gap:.3} off");
}

/// Table 2.2: the best of the 12 tetrahedral starts reaches the true pose.
#[test]
fn sampling_best_start_reaches_the_true_pose() {
    let o = sampling::run(1);
    let res = o.result.as_ref().expect("some start succeeds");
    assert_eq!(res.starts.len(), 12);
    let best = &res.best;
    let rot = best.pose.angle_to(&o.truth).to_degrees();
    assert!(rot < 0.1, "best start is {rot} deg off");
    assert!(best.rms_px < 1.0, "fitting error {} px", best.rms_px);
    assert_eq!(res.minima[0].label, "P0");
    assert!(res.minima[0].starts >= 2, "P0 reached from {} starts", res.minima[0].starts);
}

/// Table 4.2 (50 trials pooled, 750 new points a row). Without model noise
/// the new points come within 0.25 % of their depth (the thesis: 1.38 mm,
/// 0.25 % at 650 mm); from 3 mm up the refined model beats its input by a
/// third at least (measured: 0.51-0.55 of it, 10.9 mm at 20 mm against the
/// thesis' 10.3); and at every noise the new points stay within 1.5 times
/// the input error (the thesis' worst ratio is 0.94 at 20 mm; ours 0.74 at
/// 3 mm, 0.91 at 20 mm), every one located. (Before the first frame's
/// starts included P3P poses, 16 of 50 first frames at 20 mm settled in a
/// minimum of twice the chi-square of the one near the truth, and the row
/// read 16.0 refined and 28.4 new.)
#[test]
fn box_refines_the_model_and_locates_new_points() {
    let rows = box_extension::run_box(50, 1);
    let row = |mm: f64| rows.iter().find(|r| r.noise_mm == mm).expect("row");
    let zero = row(0.0);
    assert_eq!(zero.failed_frames, 0);
    assert_eq!(zero.located, zero.to_locate, "every new point located without model noise");
    assert!(zero.new_pct_depth < 0.25, "new points at {:.3} % of depth", zero.new_pct_depth);
    assert!(zero.rms_refined_mm == 0.0, "an exact model stays as given");
    for r in rows.iter().filter(|r| r.noise_mm >= 3.0) {
        assert!(r.rms_refined_mm < 0.67 * r.rms_input_mm, "{r:?}");
        assert!(r.rms_new_mm < 1.5 * r.rms_input_mm, "{r:?}");
        assert!(r.located as f64 >= 0.99 * r.to_locate as f64, "{r:?}");
    }
    // errors grow with the model noise
    for w in rows.windows(2) {
        assert!(w[1].rms_refined_mm >= w[0].rms_refined_mm && w[1].rms_new_mm >= w[0].rms_new_mm, "{w:?}");
    }
}

/// Fig. 4.3: in sequential mode both errors fall from the first batch to
/// the last (the thesis: 6.5 to 3.7 mm new, 4.49 to 2.8 mm model).
#[test]
fn box_sequence_errors_fall_batch_by_batch() {
    let rows = box_extension::run_sequence(50, 1);
    assert_eq!(rows.len(), 4);
    for w in rows.windows(2) {
        assert!(w[1].rms_new_mm < w[0].rms_new_mm && w[1].rms_refined_mm < w[0].rms_refined_mm, "{w:?}");
    }
    let (first, last) = (&rows[0], &rows[3]);
    assert!(last.rms_new_mm < 0.6 * first.rms_new_mm, "{first:?} -> {last:?}");
    // the input RMS of +/- 5 mm uniform noise is 5 mm; the end is well below it
    assert!(last.rms_refined_mm < 0.7 * 5.0, "{last:?}");
}

/// Consistency (500 trials: 4000 poses, 7500 points): mean NEES within 15 %
/// of the dof, and the fraction inside the 3-sigma ellipsoids within three
/// standard errors of 97.07 %.
#[test]
fn covariances_are_consistent() {
    let rows = consistency::run(500, 1);
    for r in &rows {
        assert!((r.mean_nees - r.dof as f64).abs() < 0.15 * r.dof as f64, "{r:?}");
        let d = (r.inside_3sigma - consistency::INSIDE_3SIGMA_3DOF).abs();
        assert!(d < 3.0 * r.inside_stderr(), "{r:?}: {d} off");
    }
    assert!(rows[0].samples >= 3900 && rows[1].samples >= 7000, "{rows:?}");
}

/// Table 5.2: eq. 5.29's first-order prediction and the computed depth
/// error agree within 30 % (or 0.02 points) at every offset, and both grow
/// with the offset. Table 5.3 (500 trials a row): from 0.5 px of noise up,
/// the offset changes the depth error by less than a quarter.
#[test]
fn center_offset_depth_errors_follow_eq_5_29() {
    let (offsets, noise) = camera_errors::run_offsets(500, 1);
    assert_eq!(offsets.len(), 5);
    for r in &offsets {
        let tol = (0.3 * r.predicted_pct).max(0.02);
        assert!((r.computed_pct - r.predicted_pct).abs() <= tol, "{r:?}");
    }
    // sorted by offset size: (10,0), (10,10), (20,20), (30,30), (50,50)
    for w in offsets.windows(2) {
        assert!(w[1].computed_pct > w[0].computed_pct && w[1].predicted_pct > w[0].predicted_pct, "{w:?}");
    }
    for r in noise.iter().filter(|r| r.noise_px >= 0.5) {
        let rel = (r.with_offset_pct - r.noise_only_pct).abs() / r.noise_only_pct;
        assert!(rel < 0.25, "{r:?}: {rel:.3}");
        assert_eq!(r.trials, 500, "{r:?}");
    }
    let zero = &noise[0];
    assert!(zero.noise_only_pct < 1e-6 && zero.with_offset_pct > 0.1, "{zero:?}");
}

/// Table 5.4: a focal length scaled by s scales the landmarks' mean depth
/// by s (within 2 %), while T_x, T_y move by under 1 % of that depth and
/// the rotation angle by under 0.5 degree.
#[test]
fn focal_scale_moves_mostly_t_z() {
    let rows = camera_errors::run_focal();
    assert_eq!(rows.len(), camera_errors::FOCAL_SCALES.len());
    let base = rows.iter().find(|r| r.focal_scale == 1.0).expect("scale 1");
    for r in &rows {
        let ratio = r.mean_depth / base.mean_depth;
        assert!((ratio / r.focal_scale - 1.0).abs() < 0.02, "{r:?}: depth ratio {ratio}");
        let lateral = ((r.t.x - base.t.x).powi(2) + (r.t.y - base.t.y).powi(2)).sqrt();
        assert!(lateral < 0.01 * base.mean_depth, "{r:?}: T_x, T_y moved {lateral}");
        assert!((r.angle_deg - base.angle_deg).abs() < 0.5, "{r:?}");
    }
}

/// With +/- 3 mm of model noise every frame's pose shares the model's
/// error; the triangulated points' covariance carries that shared part
/// (without it the mean NEES was 14), and a refined model point is fused
/// with its given position knowing they are correlated (plain fusion gave
/// 3.75): mean NEES within 15 % of 3 for new and refined points over 300
/// trials, and the poses' within 15 % of 6.
#[test]
fn point_covariances_stay_consistent_with_a_noisy_model() {
    let rows = consistency::run_with_model_noise(300, 1, 3.0);
    assert_eq!(rows.iter().map(|r| r.quantity).collect::<Vec<_>>(), ["pose", "point", "refined"]);
    for r in &rows {
        assert!((r.mean_nees - r.dof as f64).abs() < 0.15 * r.dof as f64, "{r:?}");
    }
}
