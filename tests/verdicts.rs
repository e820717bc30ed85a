//! Honest verdicts: an estimate is `ok` only when its own evidence (fit at
//! the stated noise, consensus support, agreement with its prior) does not
//! contradict it. Each test runs the case the verdict must call and, where
//! the call could pass by accident, the case it must not.

mod common;

use std::path::Path;
use std::process::Command;
use waymark::estimators::{estimate, Method, Prior, RobustOptions, SolveOptions, Suspicion, Variant};
use waymark::io::sequence::{read_sequence, Sequence};
use waymark::pipeline::{solve_sequence, FrameResult, RunOptions, VerdictClass};
use waymark::research::synth::{scene, synthesize, SynthOptions};

fn synthetic(name: &str, opts: &SynthOptions) -> Sequence {
    let s = scene(name, opts.frames, opts.seed).unwrap();
    synthesize(&s, opts).sequence
}

fn solve(seq: &Sequence, variants: &[Variant]) -> Vec<Vec<FrameResult>> {
    let opts = RunOptions { variants: variants.to_vec(), ..RunOptions::default() };
    solve_sequence(seq, &opts, &mut |_, _| {})
}

fn not_ok(results: &[FrameResult]) -> usize {
    results.iter().filter(|r| r.class() != VerdictClass::Ok).count()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The variants judged by the joint error they minimize: all but
/// `r_then_t`, whose two-stage estimate does not minimize the joint E_1 it
/// is judged by (suspect on 25-50 % of frames).
fn joint() -> Vec<Variant> {
    Variant::ALL.iter().copied().filter(|v| *v != Variant::RThenT).collect()
}

/// No false alarms: 3 scenes x 8 seeds x 10 frames (240 frames) at their
/// stated 1 px, 13 variants. The tests are at 99.9 %, so about 0.1 % of
/// correct frames are expected to fail one; at most 0.5 % may (measured:
/// none of 3120). E_1 and E_2 (`r_and_t`, `r_and_t_img` and the robust
/// variants built on them) carry the measured line's noise to the model end
/// points; with the end points' sigma at every point, as the thesis has it,
/// they were flagged on 20-25 % of hallway frames, whose baseboards run out
/// of the image (their model end points far from the measured part).
#[test]
fn no_false_alarms_at_the_stated_noise() {
    let (mut bad, mut total) = (0, 0);
    let variants = joint();
    for name in ["hallway", "outdoor", "box"] {
        for seed in 1..=8 {
            let seq = synthetic(name, &SynthOptions { seed, ..SynthOptions::default() });
            for results in solve(&seq, &variants) {
                total += results.len();
                bad += not_ok(&results);
                for r in results.iter().filter(|r| r.class() != VerdictClass::Ok) {
                    eprintln!("{name} seed {seed} frame {} {}: {}", r.frame, r.variant, r.status());
                }
            }
        }
    }
    assert_eq!(total, 240 * variants.len());
    assert!(bad as f64 <= 0.005 * total as f64, "{bad} of {total} frames not ok");
}

/// sigma0 on the shipped hallway is about 1 (its noise is the stated 1 px):
/// the median over 10 frames of a chi-square with ~80 dof has a spread of
/// about 0.03, so 0.8-1.25 is wide; a sigma0 computed from the wrong rows
/// or with the wrong weights (the prior included, or sigma not squared)
/// lands outside it.
#[test]
fn sigma0_is_one_at_the_stated_noise() {
    let seq = read_sequence(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway")).unwrap();
    let all = solve(&seq, &[Variant::RAndTMod, Variant::MsacMod]);
    for results in &all {
        let s0 = median(results.iter().filter_map(|r| r.result.as_ref().ok()?.sigma0).collect());
        eprintln!("{}: median sigma0 {s0:.3}", results[0].variant);
        assert!((0.8..=1.25).contains(&s0), "{}: median sigma0 {s0}", results[0].variant);
        for r in results {
            let e = r.result.as_ref().unwrap();
            // dof: 2 rows an observation, less the 6 parameters
            assert_eq!(e.dof, 2 * e.n_inliers() - 6, "frame {}", r.frame);
        }
    }
}

/// Stated noise 20x too small: every frame is suspect and says why
/// (measured: 50 of 50; msac_mod's consensus of 4-6 inliers at its 0.12 px
/// threshold fits, but the rest pile up just past it); 20x too large: every frame is `ok` with
/// sigma0 about 0.05, which the summary and README turn into advice.
#[test]
fn a_wrong_pixel_sigma_shows() {
    let mut seq = read_sequence(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway")).unwrap();
    let variants = [Variant::RAndT, Variant::RAndTMod, Variant::MsacMod, Variant::MedRAndTMod, Variant::TukeyMod];
    seq.pixel_sigma = 0.05;
    let all = solve(&seq, &variants);
    let n: usize = all.iter().map(|v| v.len()).sum();
    let suspect: Vec<&FrameResult> = all.iter().flatten().filter(|r| r.class() == VerdictClass::Suspect).collect();
    assert_eq!(suspect.len(), n, "{} of {n} suspect", suspect.len());
    let named = suspect.iter().filter(|r| r.status().contains("pixel_sigma")).count();
    assert!(named as f64 >= 0.8 * n as f64, "{named} of {n} name pixel_sigma");
    seq.pixel_sigma = 20.0;
    for results in solve(&seq, &variants) {
        assert_eq!(not_ok(&results), 0, "{}", results[0].variant);
        let s0 = median(results.iter().filter_map(|r| r.result.as_ref().ok()?.sigma0).collect());
        assert!((0.04..0.07).contains(&s0), "{}: sigma0 {s0} at 20x the noise", results[0].variant);
    }
}

/// A corridor with 30 % mismatched landmarks: least squares fits them all
/// and must be suspect on every frame; the consensus variants reject them
/// and must be `ok` on every frame (three seeds; measured: 30/30 each).
#[test]
fn mismatches_make_least_squares_suspect_and_leave_consensus_ok() {
    for seed in [5, 6, 7] {
        let seq = synthetic("hallway", &SynthOptions { outliers: 0.3, seed, ..SynthOptions::default() });
        let ls = solve(&seq, &[Variant::RAndT, Variant::RAndTImg, Variant::RAndTMod]);
        for results in &ls {
            assert_eq!(not_ok(results), results.len(), "seed {seed} {}", results[0].variant);
        }
        for results in solve(&seq, &[Variant::MsacMod, Variant::MedRAndTMod]) {
            let why: Vec<String> =
                results.iter().filter(|r| r.class() != VerdictClass::Ok).map(|r| r.status()).collect();
            assert!(why.is_empty(), "seed {seed} {}: {why:?}", results[0].variant);
        }
    }
}

fn model_house() -> Option<(tempfile::TempDir, Sequence)> {
    let data = common::dataset("vgg-model-house")?;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("house");
    waymark::io::oxford::import(&data, &dir, 1.0, 1).unwrap();
    let seq = read_sequence(&dir).unwrap();
    Some((tmp, seq))
}

/// The Model House as imported: every frame of every variant but the
/// two-stage `r_then_t` is `ok` (measured: all 130, least squares included:
/// sigma0 0.63-0.67 at the stated 0.7 px). Point-reflected (every model
/// coordinate negated, the mistake of issue 11): no frame of any variant
/// is `ok`, with points and lines or points alone. Least squares is caught
/// by its residuals (sigma0 12-90); the consensus variants fit one wall of
/// the house, which is its own mirror image, and are caught by the rest of
/// the model refuting that plane.
#[test]
fn the_model_house_is_ok_and_its_mirror_image_is_not() {
    let Some((_tmp, mut seq)) = model_house() else { return };
    let variants: Vec<Variant> = Variant::ALL.iter().copied().filter(|v| *v != Variant::RThenT).collect();
    for results in solve(&seq, &variants) {
        let why: Vec<String> = results.iter().filter(|r| r.class() != VerdictClass::Ok).map(|r| r.status()).collect();
        assert!(why.is_empty(), "{}: {why:?}", results[0].variant);
    }
    for p in &mut seq.model.points {
        p.xyz = -p.xyz;
    }
    for l in &mut seq.model.lines {
        l.a = -l.a;
        l.b = -l.b;
    }
    for features in [waymark::pipeline::Features::Both, waymark::pipeline::Features::Points] {
        let opts = RunOptions { variants: Variant::ALL.to_vec(), features, ..RunOptions::default() };
        for results in solve_sequence(&seq, &opts, &mut |_, _| {}) {
            let ok: Vec<usize> = results.iter().filter(|r| r.class() == VerdictClass::Ok).map(|r| r.frame).collect();
            assert!(ok.is_empty(), "{features:?} {}: frames {ok:?} ok in a mirrored world", results[0].variant);
        }
    }
}

/// A prior the data contradict is reported; the same prior at the truth is
/// not. Frame 3 of the shipped hallway with a prior 3 degrees off at 0.5
/// degree and 0.05 ft: its normalized innovation is far beyond 22.5 (the
/// 99.9 % point of 6 dof); the prior at the true pose passes.
#[test]
fn a_contradicted_prior_is_suspect() {
    let seq = read_sequence(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway")).unwrap();
    let (problem, _) = waymark::pipeline::frame_problem(&seq, 3, waymark::pipeline::Features::Both);
    let truth = seq.ground_truth[&3];
    let solve = SolveOptions::default();
    let robust = RobustOptions::default();
    let turned = waymark::geometry::Pose::from_center(
        waymark::geometry::exp_so3(&waymark::geometry::Vec3::new(0.0, 3f64.to_radians(), 0.0)) * truth.rotation,
        &truth.center(),
    );
    for variant in [Variant::RAndTMod, Variant::MsacMod] {
        let at_truth = Prior::from_sigmas(truth, [0.5; 3], [0.05; 3]);
        let e = estimate(&problem, variant, &truth, Some(&at_truth), &solve, &robust).unwrap();
        assert!(e.verdict.is_ok(), "{variant}: {}", e.verdict.status());
        let off = Prior::from_sigmas(turned, [0.5; 3], [0.05; 3]);
        let e = estimate(&problem, variant, &turned, Some(&off), &solve, &robust).unwrap();
        let nis = e.verdict.suspicions.iter().find_map(|s| match s {
            Suspicion::PriorDisagreement { nis, .. } => Some(*nis),
            _ => None,
        });
        assert!(nis.is_some_and(|n| n > 22.5), "{variant}: {}", e.verdict.status());
        assert!(e.verdict.status().contains("disagrees with the prior"));
    }
}

/// Model extension takes views from `ok` frames only: on the shipped
/// hallway `r_then_t` is suspect on frames 4, 6 and 7 (its two-stage
/// estimate does not minimize the E_1 it is judged by), and their views
/// stay out.
#[test]
fn extension_leaves_out_frames_that_are_not_ok() {
    let seq = read_sequence(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway")).unwrap();
    let all = solve(&seq, &[Variant::RThenT, Variant::RAndTMod]);
    let eo = waymark::extension::ExtendOptions::default();
    let suspect = not_ok(&all[0]);
    assert!(suspect >= 1, "r_then_t: every frame ok");
    let e = waymark::extension::extend_model(&seq, &all[0], &eo);
    assert_eq!(e.skipped_frames, suspect);
    assert!(e.skipped_views > 0);
    let e = waymark::extension::extend_model(&seq, &all[1], &eo);
    assert_eq!((e.skipped_frames, e.skipped_views), (0, 0));
}

fn waymark(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_waymark")).args(args).output().expect("runs")
}

/// `--strict` exits 2 when a frame is not `ok` (after writing the results)
/// and 0 when every frame is; without it a run with suspect frames exits 0.
#[test]
fn strict_gates_on_the_verdicts() {
    let tmp = tempfile::tempdir().unwrap();
    let hallway = Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway");
    let seq = hallway.to_str().unwrap();
    let res = tmp.path().join("res");
    let out = waymark(&["run", seq, "--variants", "r_and_t_mod", "--strict"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let out = waymark(&["run", seq, "--variants", "r_then_t", "--strict", "--results", res.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let poses: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
    let suspect: Vec<&serde_json::Value> =
        poses.as_array().unwrap().iter().filter(|p| p["status"].as_str().unwrap().starts_with("suspect: ")).collect();
    assert!(!suspect.is_empty());
    // a suspect frame keeps its pose and gains sigma0 and dof
    for p in &suspect {
        assert!(p["q"].is_array() && p["sigma0"].as_f64().unwrap() > 1.0 && p["dof"].as_u64().unwrap() > 0, "{p}");
    }
    let out = waymark(&["run", seq, "--variants", "r_then_t"]);
    assert_eq!(out.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("suspect frames"), "{stdout}");
}

/// E_1 carries the model's covariance into its weights (eq. 4.9 with the
/// model term): on a hallway whose model is 0.1 ft noisy and says so, `r_and_t`
/// fits at the stated noise on every frame of two seeds (measured: sigma0
/// median 1.00-1.05, 20 of 20 `ok`). Without the model term its weights
/// are the image noise alone and sigma0 is about 3 (measured 2.9-3.1):
/// the control strips the model covariance from the same sequence and must
/// see it, or this test could not tell the two apart.
#[test]
fn e1_weights_carry_the_model_covariance() {
    for seed in [2, 3] {
        let mut seq = synthetic("hallway", &SynthOptions { model_noise: 0.1, seed, ..SynthOptions::default() });
        let results = &solve(&seq, &[Variant::RAndT])[0];
        let s0 = median(results.iter().filter_map(|r| r.result.as_ref().ok()?.sigma0).collect());
        let ok = results.len() - not_ok(results);
        eprintln!(
            "seed {seed}: r_and_t with the model covariance: median sigma0 {s0:.3}, {ok} of {} ok",
            results.len()
        );
        // sigma0 of ~80 dof spreads by about 0.08 at 1; 1.25 is 3 spreads away
        assert!((0.8..=1.25).contains(&s0), "seed {seed}: median sigma0 {s0}");
        assert!(ok + 1 >= results.len(), "seed {seed}: {ok} of {} ok", results.len());
        for p in &mut seq.model.points {
            p.cov = None;
        }
        for l in &mut seq.model.lines {
            l.cov = None;
            l.cov6 = None;
        }
        let results = &solve(&seq, &[Variant::RAndT])[0];
        let s0 = median(results.iter().filter_map(|r| r.result.as_ref().ok()?.sigma0).collect());
        eprintln!("seed {seed}: without it: median sigma0 {s0:.3}");
        assert!(s0 > 2.0, "seed {seed}: the model noise is invisible without its covariance (sigma0 {s0})");
    }
}

/// Points on a plane through the camera center project onto one image
/// line; the pose turns freely about that plane however well the points
/// fit. 20 noisy points on such a plane are `suspect: degenerate support`;
/// the same points lifted off the plane (a 3-D scatter) are `ok`.
#[test]
fn points_on_a_plane_through_the_camera_are_degenerate_support() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use waymark::estimators::{PointCorrespondence, PoseProblem};
    use waymark::geometry::{Intrinsics, Pose, Vec2, Vec3};
    let k = Intrinsics::new(640.0, 480.0, 800.0, 800.0, 320.0, 240.0);
    let truth = Pose::identity();
    let mut rng = rand::rngs::StdRng::seed_from_u64(21);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let problem = |lift: f64, rng: &mut rand::rngs::StdRng| {
        let mut p = PoseProblem::new(k);
        for i in 0..20 {
            // the plane y = 0.2 z holds the camera center (the origin)
            let z = 5.0 + (i % 7) as f64;
            let x = -2.0 + 0.2 * i as f64;
            let y = 0.2 * z + lift * (((i * 7) % 5) as f64 - 2.0);
            let xyz = Vec3::new(x, y, z);
            let uv = k.project(&truth.transform(&xyz)).unwrap() + Vec2::new(noise.sample(rng), noise.sample(rng));
            p.points.push(PointCorrespondence { id: format!("p{i}"), xyz, uv, sigma: 1.0, model_cov: None, cov: None });
        }
        p
    };
    let (solve, robust) = (SolveOptions::default(), RobustOptions::default());
    for variant in [Variant::RAndT, Variant::MsacMod] {
        let flat = problem(0.0, &mut rng);
        let e = estimate(&flat, variant, &truth, None, &solve, &robust);
        let degenerate = e.as_ref().is_ok_and(|e| {
            e.verdict.suspicions.iter().any(|s| matches!(s, Suspicion::DegenerateSupport { inliers: 20, .. }))
        });
        let why = e.as_ref().map(|e| e.verdict.status()).unwrap_or_else(|e| e.to_string());
        assert!(degenerate, "{variant}: {why}");
        let lifted = problem(0.5, &mut rng);
        let e = estimate(&lifted, variant, &truth, None, &solve, &robust).unwrap();
        assert!(e.verdict.is_ok(), "{variant} off the plane: {}", e.verdict.status());
    }
}

/// A prior much stronger than the data, 0.1 degree off the truth at 0.002
/// degree (the data alone pin a frame's rotation to about 0.01 degree):
/// the estimate stays near the prior, so its own departure is small
/// (`d'Ld` about 4) but the data's pull against it is not (the
/// innovation's `(Ld)'A^-1(Ld)` term: about 0.1^2 / (0.01^2 + 0.002^2),
/// near 100, over the 22.5 of 6 dof at 99.9 %). Every frame of the shipped
/// hallway is `suspect: disagrees with the prior`; with the same prior at
/// the truth none is (at most one frame of ten may fail at 99.9 %). (At
/// 0.05 degree the whole statistic is about 24, on the bound itself.)
#[test]
fn a_tight_prior_against_the_data_is_suspect() {
    let seq = read_sequence(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway")).unwrap();
    let (solve, robust) = (SolveOptions::default(), RobustOptions::default());
    for variant in [Variant::RAndTMod, Variant::MsacMod] {
        let (mut contradicted, mut clean) = (0, 0);
        for frame in 0..seq.n_frames {
            let (problem, _) = waymark::pipeline::frame_problem(&seq, frame, waymark::pipeline::Features::Both);
            let truth = seq.ground_truth[&frame];
            let turned = waymark::geometry::Pose::from_center(
                waymark::geometry::exp_so3(&waymark::geometry::Vec3::new(0.1f64.to_radians(), 0.0, 0.0))
                    * truth.rotation,
                &truth.center(),
            );
            let off = Prior::from_sigmas(turned, [0.002; 3], [0.001; 3]);
            let e = estimate(&problem, variant, &turned, Some(&off), &solve, &robust).unwrap();
            if e.verdict.suspicions.iter().any(|s| matches!(s, Suspicion::PriorDisagreement { .. })) {
                contradicted += 1;
            }
            let at_truth = Prior::from_sigmas(truth, [0.002; 3], [0.001; 3]);
            let e = estimate(&problem, variant, &truth, Some(&at_truth), &solve, &robust).unwrap();
            if e.verdict.is_ok() {
                clean += 1;
            }
        }
        eprintln!(
            "{variant}: {contradicted} of {} frames contradict a prior 0.1 deg off; {clean} ok at the truth",
            seq.n_frames
        );
        assert_eq!(contradicted, seq.n_frames, "{variant}");
        assert!(clean + 1 >= seq.n_frames, "{variant}: {clean} of {} ok with the prior at the truth", seq.n_frames);
    }
}

/// Mismatches of one kind pull Huber's estimate: its loss keeps every
/// outlier a weight `a / |u|`, and the box's mismatched corners (a cyclic
/// shift among its visible ones) pull together. Refitted on its inliers
/// alone the pose moves past the 99 % point of 6 dof in its own
/// covariance: `suspect: the outliers pull the pose`. Box, 30 %
/// mismatches, seeds 31-33 (30 frames): at least 80 % of `huber_mod`'s
/// frames say so (measured 92 % over seeds 31-40), at most 10 % of
/// `tukey_mod`'s (its outliers weigh nothing; measured 2 %); without
/// mismatches no frame of either (measured 0 of 200 over seeds 31-40).
#[test]
fn huber_pulled_by_mismatches_is_suspect() {
    let pulled = |rate: f64, v: Variant| -> (usize, usize) {
        let (mut n, mut pull) = (0, 0);
        for seed in 31..=33 {
            let seq =
                synthetic("box", &SynthOptions { outliers: rate, seed, render: false, ..SynthOptions::default() });
            for r in solve(&seq, &[v]).into_iter().flatten() {
                n += 1;
                let Ok(e) = &r.result else { continue };
                pull += e.verdict.suspicions.iter().any(|s| matches!(s, Suspicion::OutlierPull { .. })) as usize;
            }
        }
        (pull, n)
    };
    let (p, n) = pulled(0.3, Variant::HuberMod);
    assert!(p as f64 >= 0.8 * n as f64, "huber_mod at 30 %: {p} of {n} frames pulled");
    let (p, n) = pulled(0.3, Variant::TukeyMod);
    assert!(p as f64 <= 0.1 * n as f64, "tukey_mod at 30 %: {p} of {n} frames pulled");
    for v in [Variant::HuberMod, Variant::TukeyMod] {
        let (p, n) = pulled(0.0, v);
        assert_eq!(p, 0, "{v} without mismatches: {p} of {n} frames pulled");
    }
}

/// A pull that the pull test lets pass is still in the covariance: on the
/// box at 30 % mismatches (seeds 7, 24 and 29), Huber's `ok` frames that
/// its outliers pulled 3-4 % of the depth off the truth were outside their
/// own covariance (center NEES 24-30, over the 21.1 of `wrong`) in five
/// frame-variants before the covariance took the pull in (`C + b b^T`, `b`
/// the estimate's offset from its inliers' own fit). The control: those
/// frames are still `ok` and off by over 1 % of the depth (at least 3 of
/// them; 8 are), so the test is of the covariance, not of a verdict that stopped
/// passing them.
#[test]
fn huber_pulled_by_mismatches_is_within_its_covariance() {
    let (mut wrong_ok, mut off_ok) = (Vec::new(), 0);
    for seed in [7, 24, 29] {
        let seq = synthetic("box", &SynthOptions { outliers: 0.3, seed, render: false, ..SynthOptions::default() });
        for (v, results) in
            [Variant::HuberImg, Variant::HuberMod].into_iter().zip(solve(&seq, &[Variant::HuberImg, Variant::HuberMod]))
        {
            for r in results {
                let Ok(e) = &r.result else { continue };
                if !e.verdict.is_ok() {
                    continue;
                }
                let c = seq.ground_truth[&r.frame].center();
                off_ok += ((e.pose.center() - c).norm() > 0.01 * c.norm()) as usize;
                if wrong(&seq, r.frame, e) {
                    wrong_ok.push(format!("seed {seed} frame {} {v}", r.frame));
                }
            }
        }
    }
    assert!(wrong_ok.is_empty(), "ok but outside its covariance: {wrong_ok:?}");
    assert!(off_ok >= 3, "only {off_ok} ok frames off by over 1 % of the distance: nothing tested");
}

/// A start far off leaves the covariance of a start near: E_1 and E_2
/// hold the measured lines' noise where the start projects the model end
/// points, and from 30 degrees off (about six axes) that noise can be
/// nearly singular where the estimate's is not. On the box (seeds 1-5, no
/// mismatches), `r_and_t` and `r_and_t_img` from each such start, where
/// they reach the fit from the truth (within 0.1 % of the distance), give
/// a covariance within a variance ratio of 2 (`dispatch::NOISE_MOVED`, a
/// factor sqrt 2 in standard deviation, in every direction) of that fit's:
/// measured 1.41 (on scenes this test did not grow up with: the hallway
/// 1.79, the street 1.98); with the covariance of the noise held from the
/// start, up to 4.59 on the box (9 of the starts over 2) and 31.6 on the
/// hallway. At least 300 of the 600 starts must reach it (353 do).
#[test]
fn a_start_far_off_leaves_the_covariance_of_a_start_near() {
    let turns = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [1.0, 0.0, 1.0]]
        .map(|axis| {
            let w = nalgebra::Vector3::from(axis).normalize() * 30f64.to_radians();
            nalgebra::Vector6::new(w.x, w.y, w.z, 0.0, 0.0, 0.0)
        });
    let (reached, worst) = from_far_starts(&[Variant::RAndT, Variant::RAndTImg], false, &turns);
    assert!(reached >= 300, "only {reached} of 600 starts reached the fit from the truth");
    assert!(worst.0 <= 2.0, "variance ratio {:.2} to the fit from the truth ({})", worst.0, worst.1);
}

/// The box (seeds 1-5, no mismatches, its points alone when `points_only`)
/// solved by each of `variants` from the truth and from the truth moved by
/// each of `steps` (`Pose::perturbed`): how many of the moved starts reach
/// the fit from the truth (within 0.1 % of the distance), and the worst
/// variance ratio (either way) of their covariance to that fit's, with
/// where it was.
fn from_far_starts(
    variants: &[Variant],
    points_only: bool,
    steps: &[nalgebra::Vector6<f64>],
) -> (usize, (f64, String)) {
    use waymark::estimators::solver::variance_ratio;
    let (mut reached, mut worst) = (0, (0.0, String::new()));
    let opts = (SolveOptions::default(), RobustOptions::default());
    for seed in 1..=5 {
        let seq = synthetic("box", &SynthOptions { outliers: 0.0, seed, render: false, ..SynthOptions::default() });
        for f in 0..SynthOptions::default().frames {
            let (mut problem, _) = waymark::frame::frame_problem(&seq, f, waymark::frame::Features::Both);
            if points_only {
                problem.lines.clear();
            }
            let truth = seq.ground_truth[&f];
            for &v in variants {
                let Ok(near) = estimate(&problem, v, &truth, None, &opts.0, &opts.1) else { continue };
                for step in steps {
                    let Ok(far) = estimate(&problem, v, &truth.perturbed(step), None, &opts.0, &opts.1) else {
                        continue;
                    };
                    if far.pose.difference(&near.pose).norm() > 1e-3 * truth.center().norm() {
                        continue;
                    }
                    reached += 1;
                    let ratio = variance_ratio(&far.covariance, &near.covariance)
                        .max(variance_ratio(&near.covariance, &far.covariance));
                    if ratio > worst.0 {
                        worst = (ratio, format!("seed {seed} frame {f} {v} from {step:?}"));
                    }
                }
            }
        }
    }
    (reached, worst)
}

/// `r_then_t` takes E_1's weights (each point's distance from the center)
/// at its own pose, so its covariance owes nothing to the start and the
/// exchange of the noise model must leave it alone: on the box's points
/// alone (seeds 1-5), from centers moved by half the first camera's distance
/// along six directions (all 300 reach the fit from the truth), the
/// covariance is within a variance ratio of 1.01 of that fit's (measured
/// 1.00; exchanged as if its noise were the start's, 1.72).
#[test]
fn r_then_t_owes_its_covariance_nothing_from_the_start() {
    let half = 0.5
        * synthetic("box", &SynthOptions { render: false, seed: 1, ..SynthOptions::default() }).ground_truth[&0]
            .center()
            .norm();
    let moves =
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
            .map(|d| nalgebra::Vector6::new(0.0, 0.0, 0.0, d[0] * half, d[1] * half, d[2] * half));
    let (reached, worst) = from_far_starts(&[Variant::RThenT], true, &moves);
    assert!(reached >= 250, "only {reached} of 300 starts reached the fit from the truth");
    assert!(worst.0 <= 1.01, "variance ratio {:.2} to the fit from the truth ({})", worst.0, worst.1);
}

/// A consensus that leaving out one influential inlier turns into another
/// of nearly the same score is ambiguous. Outdoor, 50 % mismatches, seed
/// 9, frame 3, `msac` from a prediction 3 units above the truth: it settles on a consensus whose challenge finds a
/// rival (of its 3 inliers of highest leverage each left out in turn, one
/// refit settles outside the estimate's 99.9 % region with two or more
/// observations the estimate rejects, and four times the score gap is
/// under the 99 % point of 1 dof, 6.63). The flag is earned: the estimate
/// is outside its own covariance (center NEES 284, over 21.1). From a
/// prediction 3 units below the search now draws both consensuses (its
/// runners-up, `robust::RunnersUp`): the wrong one scores a little better
/// (LR 4.7) and is kept, and its rival, the pose that was `ok` and right
/// from there before (NEES 9), makes it ambiguous (NEES 34.8). Without
/// mismatches, from the start above, the frame is `ok` and right (NEES 2,
/// measured). The model's line
/// ends are read as approximate (as a reconstructed model's): with the
/// scene's exact ends, the mismatched line measured beside its model
/// line's ends is an outlier to the consensus and the frame is solved
/// right. (Until the consensus from nothing refitted its new bests, the
/// pipeline's second opinion reached this consensus from the motion
/// model's prediction; it now finds the truth's basin, and its estimate,
/// NEES 23, is suspect for a pinned line.)
#[test]
fn a_consensus_with_a_close_rival_is_ambiguous() {
    let frame = |rate: f64, dz: f64| -> (waymark::estimators::PoseEstimate, f64) {
        let mut seq =
            synthetic("outdoor", &SynthOptions { outliers: rate, seed: 9, render: false, ..SynthOptions::default() });
        seq.model.exact_line_ends = false;
        let (problem, _) = waymark::pipeline::frame_problem(&seq, 3, waymark::pipeline::Features::Both);
        let truth = seq.ground_truth[&3];
        let up = truth.center() + waymark::geometry::Vec3::new(0.0, 0.0, dz);
        let start = waymark::geometry::Pose::from_center(truth.rotation, &up);
        let e = estimate(&problem, Variant::Msac, &start, None, &SolveOptions::default(), &RobustOptions::default())
            .unwrap();
        let dc = e.pose.center() - truth.center();
        let cc = e.covariance.fixed_view::<3, 3>(3, 3).into_owned();
        let nees = dc.dot(&(cc.try_inverse().unwrap() * dc));
        (e, nees)
    };
    for dz in [3.0, -3.0] {
        let (e, nees) = frame(0.5, dz);
        let amb = e.verdict.suspicions.iter().find(|s| matches!(s, Suspicion::Ambiguous { .. }));
        assert!(amb.is_some(), "from {dz}: not ambiguous: {} (NEES {nees:.0})", e.verdict.status());
        assert!(nees > 21.1, "from {dz}: the flag is not earned: NEES {nees:.1}, {}", e.verdict.status());
    }
    let (e, nees) = frame(0.0, 3.0);
    assert!(e.verdict.is_ok() && nees < 21.1, "without mismatches: {} (NEES {nees:.1})", e.verdict.status());
}

/// The center of `e` more than 1 % of the depth from the truth and outside
/// its own covariance (NEES over 21.1, the 99.99 % point of 3 dof): the
/// held-out scan's wrong answer (`examples/mismatch_verdicts`).
fn wrong(seq: &Sequence, frame: usize, e: &waymark::estimators::PoseEstimate) -> bool {
    let c = seq.ground_truth[&frame].center();
    let mut d: Vec<f64> = seq.model.points.iter().map(|p| (p.xyz - c).norm()).collect();
    d.extend(seq.model.lines.iter().map(|l| (0.5 * (l.a + l.b) - c).norm()));
    d.sort_by(f64::total_cmp);
    let dc = e.pose.center() - c;
    let cc = e.covariance.fixed_view::<3, 3>(3, 3).into_owned();
    let nees = cc.try_inverse().map_or(f64::INFINITY, |i| dc.dot(&(i * dc)));
    dc.norm() > 0.01 * d[d.len() / 2] && nees > 21.1
}

/// A face seen edge-on projects its edges onto one image line, and edges
/// mismatched among themselves fit across the line: the box at 30 %
/// mismatches, seed 28, frame 2 (edge1's model measured where edge6 is,
/// each beside the other's ends). With the scene's exact line ends such a
/// measurement is an outlier to every robust variant, and none of the ten
/// is `ok` and wrong; with the ends read as approximate (the control), at
/// least 8 of the 10 are (all 10 when this was written). Over seeds 1-100
/// at 30, 50 and 60 %, the check takes the wrong-but-ok frames of all three
/// scenes from 227 to 78, the box's from 163 to 27.
#[test]
fn edges_measured_beside_their_exact_ends_are_outliers() {
    let robust: Vec<Variant> = Variant::ALL.iter().copied().filter(|v| v.method() != Method::LeastSquares).collect();
    let count = |exact: bool| -> usize {
        let mut seq =
            synthetic("box", &SynthOptions { outliers: 0.3, seed: 28, render: false, ..SynthOptions::default() });
        assert!(seq.model.exact_line_ends, "synth writes exact line ends");
        seq.model.exact_line_ends = exact;
        let all = solve(&seq, &robust);
        let mut n = 0;
        for r in all.iter().flatten().filter(|r| r.frame == 2) {
            if let (Ok(e), VerdictClass::Ok) = (&r.result, r.class()) {
                n += usize::from(wrong(&seq, 2, e));
            }
        }
        n
    };
    let (with, without) = (count(true), count(false));
    assert_eq!(with, 0, "{with} of 10 variants ok and wrong with exact line ends");
    assert!(without >= 8, "the control: {without} of 10 ok and wrong with approximate ends");
}

/// A mismatch that lands on a feature like its own (a lamp post's line
/// labelled with another post's id) can carry a pose that every other
/// test passes: outdoor, 50 % mismatches, seed 80, frame 6, `msac`. The
/// observation named `lamp1` is lamp3's post; it has the consensus' highest
/// leverage, leaving it out moves the pose about 10 of its sigmas, and the
/// other inliers predict it 11-12 (chi-square, 2 rows) from where it was
/// measured, over the 99 % point (9.2). The flag is earned: the estimate is
/// 1.4 % of the depth from the truth, NEES over 100 (against 21.1). The
/// same frame without mismatches is `ok` and pinned by nothing. Over seeds
/// 1-100 at 30, 50 and 60 %, the six consensus variants: 76 frames are
/// suspect by this test alone, 9 of them wrong; seeds 101-110
/// (`examples/mismatch_verdicts`, held out) went from 10 wrong-but-ok
/// frames to 7.
#[test]
fn a_mismatch_that_carries_the_pose_alone_is_pinned() {
    let frame = |rate: f64| -> (waymark::estimators::PoseEstimate, bool) {
        let seq =
            synthetic("outdoor", &SynthOptions { outliers: rate, seed: 80, render: false, ..SynthOptions::default() });
        let r = solve(&seq, &[Variant::Msac]).into_iter().flatten().find(|r| r.frame == 6).unwrap();
        let e = r.result.unwrap();
        let w = wrong(&seq, 6, &e);
        (e, w)
    };
    let (e, w) = frame(0.5);
    let pinned = e.verdict.suspicions.iter().find_map(|s| match s {
        Suspicion::Pinned { id, stat, bound, .. } => Some((id.clone(), *stat, *bound)),
        _ => None,
    });
    let Some((id, stat, bound)) = pinned else { panic!("not pinned: {}", e.verdict.status()) };
    assert_eq!(id, "lamp1", "{}", e.verdict.status());
    assert!(stat > bound && (bound - 9.21).abs() < 0.01, "{stat} against {bound}");
    assert!(w, "the flag is not earned: {}", e.verdict.status());
    let (clean, w0) = frame(0.0);
    assert!(clean.verdict.is_ok() && !w0, "without mismatches: {}", clean.verdict.status());
    assert!(clean.pinned.iter().all(|p| p.stat < 9.21), "{:?}", clean.pinned);
}

/// The motion test (`departs from the track`): a frame whose observations
/// agree with one another on a pose off the track, as a consistent set of
/// mismatches makes them, passes every test of its own evidence; the track
/// refutes it. The hallway (40 frames, seed 31): frame 25 measured from a
/// pose 0.5 ft aside and 0.3 degree turned, the truth unchanged. Its
/// estimate lies there, wrong (over 1 % of the depth, center NEES over
/// 21.1), and its one suspicion is the motion test's; the next frame, on
/// the track again, is `ok` (the track goes on from the poses before the
/// departure). The control, the three scenes at 40 frames, seeds 31-33,
/// three variants (the motion test runs from frame 7 on): no frame departs
/// (the test is at 99.9 %; at most 0.5 % may; measured: none of 1080).
#[test]
fn a_frame_that_departs_from_its_track_is_suspect() {
    let variants = [Variant::RAndTMod, Variant::MsacMod, Variant::TukWts];
    let opts = |seed| SynthOptions { frames: 40, seed, render: false, ..SynthOptions::default() };
    let departs = |r: &FrameResult| {
        r.result.as_ref().is_ok_and(|e| e.verdict.suspicions.iter().any(|s| matches!(s, Suspicion::Motion { .. })))
    };
    let (mut flagged, mut total) = (0, 0);
    for name in ["hallway", "outdoor", "box"] {
        for seed in 31..=33 {
            for results in solve(&synthetic(name, &opts(seed)), &variants) {
                total += results.len();
                for r in results.iter().filter(|r| departs(r)) {
                    eprintln!("{name} seed {seed} frame {} {}: {}", r.frame, r.variant, r.status());
                    flagged += 1;
                }
            }
        }
    }
    assert!(flagged * 200 <= total, "{flagged} of {total} frames depart from their tracks");

    let mut seq = synthetic("hallway", &opts(31));
    let mut s = scene("hallway", 40, 31).unwrap();
    let p = s.poses[25];
    let turn = waymark::geometry::exp_so3(&waymark::geometry::Vec3::new(0.0, 0.3f64.to_radians(), 0.0));
    s.poses[25] = waymark::geometry::Pose::from_center(
        p.rotation * turn,
        &(p.center() + p.rotation.inverse() * waymark::geometry::Vec3::x() * 0.5),
    );
    let aside = synthesize(&s, &opts(31)).sequence;
    seq.observations.retain(|o| o.frame != 25);
    seq.observations.extend(aside.observations.into_iter().filter(|o| o.frame == 25));
    // (sorted by frame, as the sequence keeps them)
    seq.observations.sort_by_key(|o| o.frame);
    for (vi, results) in solve(&seq, &variants).iter().enumerate() {
        let r = results.iter().find(|r| r.frame == 25).unwrap();
        let e = r.result.as_ref().unwrap();
        assert!(wrong(&seq, 25, e), "{}: frame 25 is not off the truth: {}", variants[vi], e.verdict.status());
        assert!(
            e.verdict.suspicions.len() == 1 && departs(r),
            "{}: frame 25's verdict is not the motion test's alone: {}",
            variants[vi],
            e.verdict.status()
        );
        let next = results.iter().find(|r| r.frame == 26).unwrap();
        assert_eq!(next.class(), VerdictClass::Ok, "{}: frame 26: {}", variants[vi], next.status());
    }
}

/// A track along x at one unit a frame (identity rotation), frames
/// `0..n` at `step` frames apart, each pose from the second on with a
/// past innovation of 0.01 on every axis (so the track's spread is 0.01
/// an axis, one frame ahead).
fn straight_track(n: usize, step: usize) -> Vec<waymark::frame::Tracked> {
    use nalgebra::UnitQuaternion;
    use waymark::estimators::verdict::Innovation;
    use waymark::geometry::{Mat6, Pose, Vec3, Vec6};
    (0..n)
        .map(|k| waymark::frame::Tracked {
            frame: k * step,
            pose: Pose::from_center(UnitQuaternion::identity(), &Vec3::new((k * step) as f64, 0.0, 0.0)),
            cov: Mat6::identity() * 1e-8,
            innovation: (k >= 2).then(|| {
                let s = if k % 2 == 0 { 0.01 } else { -0.01 };
                Innovation { v: Vec6::repeat(s), growth: 1.0, ratio: 0.5 }
            }),
            trusted: true,
            refutes: None,
        })
        .collect()
}

/// An estimate (any solved frame's, its pose and covariance replaced) at
/// `center` on the x axis, its verdict clean.
fn estimate_at(center: f64) -> waymark::estimators::PoseEstimate {
    use nalgebra::UnitQuaternion;
    use waymark::geometry::{Mat6, Pose, Vec3};
    let seq = synthetic("hallway", &SynthOptions { frames: 1, seed: 3, render: false, ..SynthOptions::default() });
    let mut e = solve(&seq, &[Variant::RAndTMod]).remove(0).remove(0).result.unwrap();
    e.pose = Pose::from_center(UnitQuaternion::identity(), &Vec3::new(center, 0.0, 0.0));
    e.covariance = Mat6::identity() * 1e-8;
    e.verdict.suspicions.clear();
    e
}

/// The motion test of one frame, by hand: the track above predicts frame
/// 10 at x = 10 (constant velocity), its spread 0.01 an axis; the test's
/// ratio is the largest axis' departure over sqrt(spread^2 x growth +
/// the estimate's own 1e-8), against sqrt(F(1, n)) at 0.1 % / 6 for n
/// past innovations (here 8: about 5.7).
/// - 0.02 off passes (ratio 2.0); 0.3 off departs (ratio 30), and the track
///   without its last pose (0.3 over sqrt(1e-4 x 2.6) = 18.6) does not
///   explain it: the frame is flagged, nothing refuted.
/// - The last pose 0.05 off (passed at ratio 4): the frame at 10.01 departs
///   from the track with it (0.09 / 0.01 = 9) but fits it without it at
///   0.01 / sqrt(2.6e-4) = 0.62 (two frames ahead: growth ((1 + 2)^2 + 2^2)
///   / 5 = 2.6). Under the last pose's own 4: that pose is refuted and the
///   frame continues the track unflagged; had the last pose passed at 0.5
///   (under 0.62) the frame would be flagged instead. A last pose never
///   judged (no innovation) is not refuted.
/// - Untrusted poses are not followed; a spacing of 2 frames, 3 ahead,
///   grows by ((1 + 1.5)^2 + 1.5^2) / 5 = 1.7; under 5 past innovations
///   there is no test; one pose cannot predict at constant velocity.
#[test]
fn the_motion_test_flags_the_frame_or_refutes_the_last_pose() {
    use waymark::frame::{motion_test, Motion};
    let cv = Motion::ConstantVelocity;
    let bound = waymark::numeric::f_quantile(1, 8, 1.0 - 0.001 / 6.0).sqrt();
    // to 0.1 %: the figures above are rounded (30 is 29.9985, 2.6 exact)
    let close = |a: f64, b: f64, what: &str| assert!((a - b).abs() <= 1e-3 * b.max(1.0), "{what}: {a} against {b}");
    let motion = |s: &Suspicion| matches!(s, Suspicion::Motion { .. });
    let track = straight_track(10, 1);

    let mut e = estimate_at(10.02);
    let t = motion_test(&track, 10, cv, &mut e).unwrap();
    close(t.innovation.ratio, 0.02 / (1e-4f64 + 1e-8).sqrt(), "0.02 off: ratio");
    close(t.innovation.v[3].abs(), 0.02, "0.02 off: innovation in x");
    close(t.innovation.growth, 1.0, "one frame ahead: growth");
    assert!(
        t.refutes.is_none() && e.verdict.suspicions.is_empty(),
        "0.02 off: {:?}, {}",
        t.refutes,
        e.verdict.status()
    );

    let mut e = estimate_at(10.3);
    let t = motion_test(&track, 10, cv, &mut e).unwrap();
    close(t.innovation.ratio, 0.3 / (1e-4f64 + 1e-8).sqrt(), "0.3 off: ratio");
    assert!(t.refutes.is_none(), "0.3 off refutes frame {:?}", t.refutes);
    match e.verdict.suspicions.as_slice() {
        [Suspicion::Motion { ratio, bound: b, frames, center, .. }] => {
            close(*ratio, 30.0, "0.3 off: the suspicion's ratio");
            close(*b, bound, "the bound");
            assert_eq!(*frames, 8, "past innovations taken");
            close(*center, 0.3, "0.3 off: the center's departure");
        }
        other => panic!("0.3 off: {other:?}"),
    }

    for (last_ratio, refuted) in [(4.0, true), (0.5, false)] {
        let mut off = track.clone();
        off[9].pose =
            waymark::geometry::Pose::from_center(off[9].pose.rotation, &waymark::geometry::Vec3::new(9.05, 0.0, 0.0));
        off[9].innovation.as_mut().unwrap().ratio = last_ratio;
        let mut e = estimate_at(10.01);
        let t = motion_test(&off, 10, cv, &mut e).unwrap();
        if refuted {
            assert_eq!(t.refutes, Some(9), "the last pose passed at 4 is not refuted");
            assert!(e.verdict.suspicions.is_empty(), "a refuting frame is flagged: {}", e.verdict.status());
            close(t.innovation.growth, 2.6, "two frames ahead: growth");
            close(t.innovation.ratio, 0.01 / (2.6e-4f64 + 1e-8).sqrt(), "without the last pose: ratio");
        } else {
            assert!(t.refutes.is_none(), "the last pose passed at 0.5 is refuted");
            assert!(e.verdict.suspicions.iter().any(motion), "not flagged: {}", e.verdict.status());
            close(t.innovation.ratio, 0.09 / (1e-4f64 + 1e-8).sqrt(), "with the last pose: ratio");
        }
    }

    // a last pose the motion test never judged (no innovation: a restart,
    // a prior) is not refuted, even by a frame on the track without it
    let mut untested = track.clone();
    untested[9].pose =
        waymark::geometry::Pose::from_center(untested[9].pose.rotation, &waymark::geometry::Vec3::new(9.05, 0.0, 0.0));
    untested[9].innovation = None;
    let mut e = estimate_at(10.0);
    let t = motion_test(&untested, 10, cv, &mut e).unwrap();
    assert!(t.refutes.is_none(), "an untested last pose refuted");
    assert!(e.verdict.suspicions.iter().any(motion), "off an untested last pose, not flagged: {}", e.verdict.status());

    let mut wild = track.clone();
    wild[9].pose =
        waymark::geometry::Pose::from_center(wild[9].pose.rotation, &waymark::geometry::Vec3::new(50.0, 0.0, 0.0));
    wild[9].trusted = false;
    let mut e = estimate_at(10.0);
    let t = motion_test(&wild, 10, cv, &mut e).unwrap();
    assert!(
        t.innovation.ratio < 0.1 && e.verdict.suspicions.is_empty(),
        "an untrusted pose followed: {}",
        t.innovation.ratio
    );
    close(t.innovation.growth, 2.6, "past an untrusted pose: growth");

    let mut e = estimate_at(21.0);
    let t = motion_test(&straight_track(10, 2), 21, cv, &mut e).unwrap();
    close(t.innovation.growth, 1.7, "1.5 spacings ahead: growth");
    let mut e = estimate_at(10.0);
    close(motion_test(&track, 10, Motion::Static, &mut e).unwrap().innovation.growth, 1.0, "static: growth");

    let mut e = estimate_at(13.0);
    let t = motion_test(&track[..6], 6, cv, &mut e).unwrap();
    assert!(
        t.innovation.ratio == 0.0 && e.verdict.suspicions.is_empty(),
        "tested on 4 innovations: {}",
        e.verdict.status()
    );
    assert!(motion_test(&track[..1], 1, cv, &mut estimate_at(1.0)).is_none(), "one pose predicts at constant velocity");
}

/// The track's memory (`pipeline::remember`): the last 40 poses; a pose a
/// later frame refutes is distrusted (that one only); three flagged in a
/// row restart the track on them (trusted, their innovations forgotten,
/// what came before dropped); two in a row, or three apart, do not.
#[test]
fn a_track_remembers_refutes_and_restarts() {
    use waymark::pipeline::remember;
    let push = |h: &mut Vec<waymark::frame::Tracked>, frame: usize, trusted: bool, refutes: Option<usize>| {
        let mut t = straight_track(frame + 1, 1).pop().unwrap();
        (t.trusted, t.refutes) = (trusted, refutes);
        remember(h, t);
    };
    let frames = |h: &[waymark::frame::Tracked]| h.iter().map(|t| t.frame).collect::<Vec<_>>();

    let mut h = Vec::new();
    for f in 0..50 {
        push(&mut h, f, true, None);
    }
    assert_eq!(frames(&h), (10..50).collect::<Vec<_>>(), "the last 40 kept");

    let mut h = straight_track(6, 1);
    push(&mut h, 6, true, Some(4));
    let trusted: Vec<bool> = h.iter().map(|t| t.trusted).collect();
    assert_eq!(trusted, [true, true, true, true, false, true, true], "refuting frame 4");

    let mut h = straight_track(6, 1);
    push(&mut h, 6, false, None);
    push(&mut h, 7, false, None);
    assert_eq!(h.len(), 8, "two flagged in a row restart the track");
    assert!(!h[6].trusted && !h[7].trusted, "flagged poses trusted");
    push(&mut h, 8, false, None);
    assert_eq!(frames(&h), [6, 7, 8], "three flagged in a row: the track restarts on them");
    assert!(h.iter().all(|t| t.trusted && t.innovation.is_none()), "a restarted track: {h:?}");

    let mut h = straight_track(6, 1);
    for (f, trusted) in [(6, false), (7, true), (8, false), (9, false)] {
        push(&mut h, f, trusted, None);
    }
    assert_eq!(h.len(), 10, "three flagged apart restart the track");
    assert_eq!(h.iter().filter(|t| !t.trusted).count(), 3, "flags kept");
}

/// A robust consensus from the motion model's prediction that holds only
/// half the observations is no majority: it gets the minimal solvers'
/// second opinion from nothing like one under half, and the better MSAC
/// score wins. The street at 50 % mismatches, seed 85, frame 6: the
/// consensus from the prediction took 11 of 22, a pose 3-7 % of the depth
/// off (NEES 116-655) that every verdict passed; from nothing the truth's
/// consensus scores better. Every frame of the sequence, the three MSAC
/// variants: none `ok` and wrong (the 1 % and NEES 21.1 of
/// `examples/mismatch_verdicts`), and at least 9 of 10 `ok` (measured: 10
/// each; the truth found, not the frame given up).
#[test]
fn a_consensus_of_half_the_observations_gets_a_second_opinion() {
    let variants = [Variant::Msac, Variant::MsacImg, Variant::MsacMod];
    let seq = synthetic("outdoor", &SynthOptions { outliers: 0.5, seed: 85, render: false, ..SynthOptions::default() });
    for (vi, results) in solve(&seq, &variants).iter().enumerate() {
        for r in results {
            if let (VerdictClass::Ok, Ok(e)) = (r.class(), &r.result) {
                assert!(!wrong(&seq, r.frame, e), "{} frame {} ok and wrong", variants[vi], r.frame);
            }
        }
        let ok = results.iter().filter(|r| r.class() == VerdictClass::Ok).count();
        assert!(ok >= 9, "{}: only {ok} of 10 frames ok", variants[vi]);
    }
}

/// A plane's two poses: 40 points on a 1 x 1 square tilted 30 degrees
/// from the line of sight, 1 px noise (fx 800), solved from nothing by
/// `msac_mod`. Seen from 30 units (the square 27 px across), the pose
/// tilted the other way fits as well and the verdict is `ambiguous` (the
/// rival is the refit from the mirrored normal, `robust::planar_flip`);
/// seen from 3 (the control, 270 px across, perspective tells the tilts
/// apart) the frame is `ok` and right (its center within its covariance:
/// NEES under 21.1, the 99.99 % point of 3 dof). Five seeds each; the odd
/// ones also see two of the square's sides as lines, in its plane and as
/// ambiguous.
#[test]
fn a_far_plane_is_ambiguous_and_a_near_one_is_not() {
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};
    use waymark::estimators::sampling::{estimate_pose_without_initial, SamplingOptions};
    use waymark::estimators::{PointCorrespondence, PoseProblem};
    use waymark::geometry::{Intrinsics, Pose, Vec2, Vec3};
    let k = Intrinsics::new(640.0, 480.0, 800.0, 800.0, 320.0, 240.0);
    for seed in 0..5u64 {
        for distance in [30.0, 3.0] {
            let mut rng = rand::rngs::StdRng::seed_from_u64(40 + seed);
            let tilt = 30f64.to_radians();
            let eye = Vec3::new(distance * tilt.sin(), -distance * tilt.cos(), 0.0);
            let truth = Pose::look_at(&eye, &Vec3::zeros(), &Vec3::z());
            let noise = Normal::new(0.0, 1.0).unwrap();
            let mut p = PoseProblem::new(k);
            for i in 0..40 {
                let x = Vec3::new(rng.gen_range(-0.5..0.5), 0.0, rng.gen_range(-0.5..0.5));
                let uv = k.project(&truth.transform(&x)).unwrap()
                    + Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                p.points.push(PointCorrespondence {
                    id: format!("p{i}"),
                    xyz: x,
                    uv,
                    sigma: 1.0,
                    cov: None,
                    model_cov: None,
                });
            }
            if seed % 2 == 1 {
                // two of the square's sides as lines: in its plane, as ambiguous
                for (a, b) in [
                    (Vec3::new(-0.5, 0.0, -0.5), Vec3::new(0.5, 0.0, -0.5)),
                    (Vec3::new(0.5, 0.0, -0.5), Vec3::new(0.5, 0.0, 0.5)),
                ] {
                    let (ua, ub) = (k.project(&truth.transform(&a)).unwrap(), k.project(&truth.transform(&b)).unwrap());
                    let segment = waymark::geometry::Segment::new(ua, ub);
                    p.lines.push(waymark::estimators::LineCorrespondence {
                        id: format!("l{}", p.lines.len()),
                        a,
                        b,
                        segment,
                        sigma: 1.0,
                        end_sigma: None,
                        model_cov: None,
                    });
                }
            }
            let so = SamplingOptions { refine: Variant::MsacMod, ..SamplingOptions::default() };
            let e = estimate_pose_without_initial(&p, &so, &SolveOptions::default()).unwrap().best;
            let off = (e.pose.center() - truth.center()).norm() / distance;
            let ambiguous = e.verdict.suspicions.iter().any(|s| matches!(s, Suspicion::Ambiguous { .. }));
            if distance > 10.0 {
                assert!(
                    ambiguous,
                    "seed {seed}, far: {} ({:.1} % off) rival {:?} sd {:?}",
                    e.verdict.status(),
                    100.0 * off,
                    e.rival.map(|r| (r.score_gap, r.distance2, r.center)),
                    e.covariance.fixed_view::<3, 3>(3, 3).diagonal().map(f64::sqrt)
                );
            } else {
                let dc = e.pose.center() - truth.center();
                let nees = dc.dot(&(e.covariance.fixed_view::<3, 3>(3, 3).into_owned().try_inverse().unwrap() * dc));
                assert!(
                    e.verdict.is_ok() && nees < 21.1,
                    "seed {seed}, near: {} ({:.2} % off, NEES {nees:.1})",
                    e.verdict.status(),
                    100.0 * off
                );
            }
        }
    }
}

/// An inlier that another model feature fits as well, where that feature's
/// own match is rejected, is what a swap of ids looks like: the covariance
/// counts only the other inliers (`RobustOptions::confirm_matches`,
/// `estimators::confusion`). Outdoor, 50 % mismatches, seed 57, frame 8,
/// and hallway, 60 %, seed 17, frame 2, `msac`: with every inlier counted
/// the truth lies at a center NEES of 102 and 129 (2.7 % and 5.5 % of the
/// depth off): `ok` and wrong (the control). Each has one confusable inlier,
/// without which the pose's variance along one direction is 10 and 17
/// times larger (measured); taking its information out leaves the pose
/// where it was and puts the truth at NEES 14 and 11, under 21.1 (the
/// 99.99 % point of 3 dof). Without mismatches neither frame has a
/// confusable inlier and nothing changes.
#[test]
fn matches_another_feature_explains_as_well_are_not_counted() {
    let frame = |scene: &str, rate: f64, seed: u64, frame: usize, confirm: bool| {
        let seq = synthetic(scene, &SynthOptions { outliers: rate, seed, render: false, ..SynthOptions::default() });
        let opts = RunOptions {
            variants: vec![Variant::Msac],
            robust: RobustOptions { confirm_matches: confirm, ..RobustOptions::default() },
            ..RunOptions::default()
        };
        let r = solve_sequence(&seq, &opts, &mut |_, _| {}).into_iter().flatten().find(|r| r.frame == frame).unwrap();
        let ok = r.class() == VerdictClass::Ok;
        let e = r.result.unwrap();
        let dc = e.pose.center() - seq.ground_truth[&frame].center();
        let cc = e.covariance.fixed_view::<3, 3>(3, 3).into_owned();
        let nees = cc.try_inverse().map_or(f64::INFINITY, |i| dc.dot(&(i * dc)));
        let w = wrong(&seq, frame, &e);
        (e, ok, nees, w)
    };
    for (scene, seed, f, rate) in [("outdoor", 57, 8, 0.5), ("hallway", 17, 2, 0.6)] {
        let (e, ok, nees, w) = frame(scene, rate, seed, f, true);
        let (e0, ok0, nees0, w0) = frame(scene, rate, seed, f, false);
        let tag = format!("{scene} seed {seed} frame {f}");
        assert!(ok0 && w0, "{tag}, the control: {} and wrong {w0} (NEES {nees0:.1})", e0.verdict.status());
        let c = e.confusion.as_ref().expect("a confusable inlier");
        assert!(!c.pairs.is_empty() && c.ratio > 2.0 && c.ratio.is_finite(), "{tag}: {c:?}");
        assert!(ok && !w && nees < 21.1, "{tag}: {} and wrong {w} (NEES {nees:.1})", e.verdict.status());
        assert!((e.pose.center() - e0.pose.center()).norm() < 1e-9 * (1.0 + e0.pose.center().norm()), "{tag}: moved");
        let (e, _, nees, _) = frame(scene, 0.0, seed, f, true);
        let (_, _, nees0, _) = frame(scene, 0.0, seed, f, false);
        assert!(e.confusion.is_none() && nees == nees0, "{tag} at 0 %: {:?}, NEES {nees} against {nees0}", e.confusion);
    }
}
