//! Robust pose (thesis ch. 3): the outliers experiment at its default
//! trial count, checked against what section 3.5 and the issue ask; and the
//! per-observation report (weights, inliers, leverage).

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use waymark::estimators::*;
use waymark::geometry::*;
use waymark::research::experiments::outliers::{self, Row};

fn find<'a>(rows: &'a [Row], scene: &str, case: &str, alg: Variant, prior: &str, pct: f64) -> &'a Row {
    rows.iter()
        .find(|r| {
            r.scene == scene
                && r.case == case
                && r.algorithm == alg
                && r.prior == prior
                && (r.case != "random" || r.outlier_pct == pct)
        })
        .unwrap_or_else(|| panic!("row {scene} {case} {alg} {prior} {pct}"))
}

/// 100 trials a row: a success rate of 0.95 has a standard error of about
/// 0.02, so the bounds below are those of the issue, not loosened.
#[test]
fn outliers_experiment_meets_the_robustness_goals() {
    let rows = outliers::run(100, 1);
    for scene in ["hallway", "outdoor"] {
        let ls = find(&rows, scene, "random", Variant::RAndTMod, "high", 10.0);
        assert!(ls.success_rate <= 0.2, "{scene}: least squares should break down at 10 %: {ls:?}");
        for pct in [0.0, 10.0, 20.0, 30.0, 40.0] {
            let r = find(&rows, scene, "random", Variant::MedRAndTMod, "high", pct);
            assert!(r.success_rate >= 0.95, "{scene} {pct}%: {r:?}");
        }
        let r = find(&rows, scene, "random", Variant::MedRAndTMod, "high", 45.0);
        assert!(r.success_rate >= 0.8, "{scene} 45%: {r:?}");
        let r = find(&rows, scene, "random", Variant::TukWts, "high", 20.0);
        assert!(r.success_rate >= 0.9, "{scene} tuk_wts 20%: {r:?}");
        for alg in [Variant::MedRAndTMod, Variant::MsacMod] {
            let r = find(&rows, scene, "random", alg, "high", 30.0);
            assert!(r.precision.unwrap() >= 0.9 && r.recall.unwrap() >= 0.9, "{scene} {alg} 30%: {r:?}");
        }
    }
    // section 3.5.3: the low prior pins the height and finds the camera
    let low = find(&rows, "hallway", "indoor-frame-8", Variant::MedRAndTMod, "low", 0.0);
    assert!(low.median_center_err < 0.1, "{low:?}");
    let high = find(&rows, "hallway", "indoor-frame-8", Variant::MedRAndTMod, "high", 0.0);
    let lost_in_depth: usize =
        high.lost_inliers.iter().filter(|(id, _)| id == "baseboard_left" || id == "ceiling_left").map(|(_, n)| n).sum();
    assert!(lost_in_depth > 0 && high.median_center_err > low.median_center_err, "{high:?}");
    // section 3.5.4: least squares fails, and the near walkway line has the largest leverage
    let ls = find(&rows, "outdoor", "outdoor-frame-3", Variant::RAndTMod, "high", 0.0);
    assert_eq!(ls.success_rate, 0.0);
    for alg in [Variant::RAndTMod, Variant::MedRAndTMod, Variant::TukWts] {
        let r = find(&rows, "outdoor", "outdoor-frame-3", alg, "high", 0.0);
        let (id, n) = r.top_leverage.clone().unwrap();
        // tuk_wts (E_2): the sidewalk runs out of the image, so its far model
        // end point carries the measured line's noise from far along it,
        // and it is the top in 83 of 100 trials (the E_3 variants: 90+)
        let share = if alg == Variant::TukWts { 0.75 } else { 0.9 };
        assert!(id == "sidewalk" && n as f64 >= share * r.trials as f64, "{alg}: {r:?}");
    }
}

fn points_problem(n: usize, out_frac: f64, seed: u64) -> (PoseProblem, Pose, Vec<usize>) {
    noisy_points_problem(n, out_frac, 1.0, seed)
}

/// A model point stated at 1 px, with no covariances.
fn point_at(id: String, xyz: Vec3, uv: Vec2) -> PointCorrespondence {
    PointCorrespondence { id, xyz, uv, sigma: 1.0, model_cov: None, cov: None }
}

/// `n` points stated at 1 px, measured with `px` px of noise, the first
/// `out_frac` of them mismatched among themselves.
fn noisy_points_problem(n: usize, out_frac: f64, px: f64, seed: u64) -> (PoseProblem, Pose, Vec<usize>) {
    let k = Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0);
    let truth = Pose::from_center(exp_so3(&Vec3::new(0.1, 0.2, -0.1)), &Vec3::new(0.5, -0.2, 0.1));
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, px).unwrap();
    let mut p = PoseProblem::new(k);
    for i in 0..n {
        let uv = Vec2::new(rng.gen_range(20.0..620.0), rng.gen_range(20.0..460.0));
        let xyz = truth.rotation.inverse() * (k.backproject(&uv, rng.gen_range(4.0..12.0)) - truth.translation);
        let obs = uv + Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng));
        p.points.push(point_at(format!("p{i}"), xyz, obs));
    }
    let m = (out_frac * n as f64) as usize;
    let uvs: Vec<Vec2> = p.points[..m].iter().map(|q| q.uv).collect();
    for i in 0..m {
        p.points[i].uv = uvs[(i + 1) % m];
    }
    (p, truth, (0..m).collect())
}

/// Every robust variant recovers a point pose with 40 % mismatches (the
/// consensus ones) or 20 % (the M-estimators) and names the mismatches.
#[test]
fn robust_point_variants_find_the_pose_and_the_outliers() {
    let opts = SolveOptions::default();
    for (alg, frac) in
        [(Variant::MedRAndT, 0.4), (Variant::Msac, 0.4), (Variant::TukWts, 0.2), (Variant::HuberImg, 0.1)]
    {
        let (p, truth, outl) = points_problem(60, frac, 3);
        let start = truth.perturbed(&Vec6::new(0.03, -0.02, 0.02, 0.2, 0.1, -0.1));
        let e = estimate(&p, alg, &start, None, &opts, &RobustOptions::default()).unwrap();
        assert!(e.pose.angle_to(&truth).to_degrees() < 0.3, "{alg}: {} deg", e.pose.angle_to(&truth).to_degrees());
        let flagged: Vec<usize> =
            e.observations.iter().enumerate().filter(|(_, o)| !o.inlier).map(|(i, _)| i).collect();
        let tp = flagged.iter().filter(|i| outl.contains(i)).count();
        assert!(tp as f64 >= 0.9 * outl.len() as f64, "{alg}: found {tp} of {}", outl.len());
        assert!(flagged.len() - tp <= 2, "{alg}: {} inliers flagged", flagged.len() - tp);
        assert!(e.covariance.iter().all(|v| v.is_finite()));
        // leverage is an inlier's (an outlier has no say in the fit), and
        // of 60 points in general position only a few stand out
        assert!(e.observations.iter().all(|o| o.inlier || !o.high_leverage), "{alg}: an outlier of high leverage");
        let high = e.observations.iter().filter(|o| o.high_leverage).count();
        assert!(high <= 6, "{alg}: {high} of 60 of high leverage");
    }
}

/// Eq. 3.5's scale follows the data when the stated noise is too small. The
/// normalized error `u` of a point is the RMS of its two components, so at
/// `px` times the stated noise its median is `px sqrt(ln 2)` and the scale
/// `median / 0.6745` is `px` x [`robust::INLIER_SCALE`]; the inlier cut is
/// the variant's `a` times that. The median of 400 such errors has a relative
/// standard error of 0.72 / sqrt(400) = 3.6 %, so 12 % is over 3 of them.
/// At 1 px (the control) the scale is held at its floor, `INLIER_SCALE`;
/// at 3 px a scale that did not follow (a wrong constant, the floor alone)
/// would cut at a third of it.
#[test]
fn the_robust_scale_follows_noise_larger_than_stated() {
    let opts = SolveOptions::default();
    let ro = RobustOptions::default();
    for (alg, a) in [(Variant::TukWts, ro.tukey_a), (Variant::HuberImg, ro.tukey_a), (Variant::MedRAndT, ro.threshold)]
    {
        for px in [1.0, 3.0] {
            let (p, truth, _) = noisy_points_problem(400, 0.0, px, 17);
            let start = truth.perturbed(&Vec6::new(0.01, -0.01, 0.01, 0.05, 0.05, -0.05));
            let e = estimate(&p, alg, &start, None, &opts, &ro).unwrap();
            let scale = e.inlier_cut.unwrap() / a;
            let expected = px * robust::INLIER_SCALE;
            assert!(
                (scale / expected - 1.0).abs() < 0.12,
                "{alg} at {px} px: scale {scale:.3}, expected {expected:.3}"
            );
            let kept = e.observations.iter().filter(|o| o.inlier).count();
            assert!(kept >= 392, "{alg} at {px} px: {kept} of 400 inliers kept");
        }
    }
}

/// Appendix C: the reported hat diagonal is that of an independent
/// computation: the design matrix built by central differences of the
/// projection (not by the library's Jacobians), whitened, and
/// `H = J (J^T J)^-1 J^T`; an observation's `hat` is the larger of its two
/// rows'. Central differences at h = 1e-6 are good to about 1e-8 relative
/// here; the bound 1e-5 leaves room and still fails for a wrong Jacobian
/// row, a wrong covariance or the hat of the wrong rows. A lone near point
/// has the highest leverage, and the diagonal sums to p = 6.
#[test]
fn hat_diagonal_matches_an_independent_design_matrix() {
    let (mut p, truth, _) = points_problem(20, 0.0, 9);
    // one point much nearer than the rest
    let k = p.camera;
    let near = truth.rotation.inverse() * (k.backproject(&Vec2::new(600.0, 450.0), 0.8) - truth.translation);
    p.points.push(PointCorrespondence {
        id: "near".into(),
        xyz: near,
        uv: k.project(&truth.transform(&near)).unwrap(),
        sigma: 1.0,
        model_cov: None,
        cov: None,
    });
    let e = estimate_pose(&p, Variant::RAndT, &truth, None, &SolveOptions::default()).unwrap();
    let n = p.points.len();
    let h = 1e-6;
    let mut j = nalgebra::DMatrix::<f64>::zeros(2 * n, 6);
    for c in 0..6 {
        let mut dx = Vec6::zeros();
        dx[c] = h;
        let (plus, minus) = (e.pose.perturbed(&dx), e.pose.perturbed(&-dx));
        for (i, q) in p.points.iter().enumerate() {
            let d = (k.project(&plus.transform(&q.xyz)).unwrap() - k.project(&minus.transform(&q.xyz)).unwrap())
                / (2.0 * h * q.sigma);
            j[(2 * i, c)] = d.x;
            j[(2 * i + 1, c)] = d.y;
        }
    }
    let jtj = (j.transpose() * &j).try_inverse().unwrap();
    let hat = &j * &jtj * j.transpose();
    let mut worst = 0.0f64;
    for (i, o) in e.observations.iter().enumerate() {
        let mine = hat[(2 * i, 2 * i)].max(hat[(2 * i + 1, 2 * i + 1)]);
        worst = worst.max((o.hat - mine).abs() / mine.max(1e-3));
    }
    assert!(worst < 1e-5, "reported hat differs from the design matrix's by {worst:.2e} (relative)");
    assert!((hat.trace() - 6.0).abs() < 1e-6, "trace {}", hat.trace());
    let top = e.observations.iter().enumerate().max_by(|a, b| a.1.hat.total_cmp(&b.1.hat)).unwrap().0;
    assert_eq!(p.points[top].id, "near");
    assert!(e.observations[top].high_leverage);
    // and the covariance is that design matrix's (J^T J)^-1, at the stated noise
    let cov = nalgebra::DMatrix::from_iterator(6, 6, e.covariance.iter().copied());
    let rel = (&cov - &jtj).norm() / jtj.norm();
    assert!(rel < 1e-5, "covariance differs from (J^T J)^-1 by {rel:.2e}");
}

/// The success criterion is strictly better than the start on each of its
/// two counts: an estimator that returned its start (2 degrees and exactly
/// 1 % of the depth off) fails it, and so does one that put the rotation
/// right but kept the start's center; one that moved the center 0.1 % of
/// the depth closer passes (the rotation right), and the truth passes.
#[test]
fn returning_the_start_is_not_a_success() {
    for scene in [outliers::hallway(), outliers::outdoor()] {
        let start = outliers::start(&scene);
        assert!(!outliers::success(&scene, &start), "{}", scene.name);
        let center_only = waymark::geometry::Pose::from_center(scene.truth.rotation, &start.center());
        assert!(!outliers::success(&scene, &center_only), "{}: the start's center passes", scene.name);
        let c = scene.truth.center() + (start.center() - scene.truth.center()) * 0.999;
        let closer = waymark::geometry::Pose::from_center(scene.truth.rotation, &c);
        assert!(outliers::success(&scene, &closer), "{}", scene.name);
        assert!(outliers::success(&scene, &scene.truth), "{}", scene.name);
    }
}

/// With no initial estimate, MSAC starts from MSAC over P3P hypotheses:
/// 200 points, 70 % of them mismatched (uniform in the image), 20 random
/// poses: every one found to 1 degree and 2 % of the distance (measured:
/// 40 of 40 up to 80 % in `examples/no_initial.rs`, 5 ms at 70 %; the
/// thesis' subsets solved by rotation sampling found 13 of 40 at 70 % in
/// 45 ms).
#[test]
fn no_initial_estimate_survives_70_percent_outliers() {
    use waymark::estimators::sampling::{estimate_pose_without_initial, SamplingOptions};
    let mut rng = rand::rngs::StdRng::seed_from_u64(70);
    for trial in 0..20 {
        let (p, truth) = waymark::research::experiments::mismatched_problem(&mut rng, 200, 0.7);
        let so = SamplingOptions { refine: Variant::Msac, ..SamplingOptions::default() };
        let r = estimate_pose_without_initial(&p, &so, &Default::default()).unwrap();
        let (rot, ctr) = (r.best.pose.angle_to(&truth).to_degrees(), (r.best.pose.center() - truth.center()).norm());
        assert!(rot < 1.0 && ctr < 0.02 * 6.0, "trial {trial}: {rot} deg, {ctr}");
    }
}

/// With no initial estimate and lines among the observations, MSAC draws
/// triples of points and lines alike and solves each by its minimal solver
/// (P3P, P2P1L, P1P2L, P3L): lines alone (60 segments, 50 % mismatched),
/// and 20 points with 60 lines (60 % of both mismatched), 10 random poses
/// each: the consensus alone within 3 degrees (without the line solvers a
/// problem of lines alone has none: rotation sampling had to find it, 10x
/// slower), and the refined pose to 1 degree and 2 % of the distance.
#[test]
fn no_initial_estimate_from_lines_and_points() {
    use waymark::estimators::sampling::{estimate_pose_without_initial, SamplingOptions};
    let mut rng = rand::rngs::StdRng::seed_from_u64(72);
    for (n_points, outliers) in [(0usize, 0.5), (20, 0.6)] {
        for trial in 0..10 {
            let (mut p, truth) =
                waymark::research::experiments::mismatched_problem(&mut rng, n_points.max(1), outliers);
            p.points.truncate(n_points);
            let k = p.camera;
            let noise = Normal::new(0.0, 1.0).unwrap();
            while p.lines.len() < 60 {
                let ends: Vec<(Vec3, Vec2)> = (0..2)
                    .filter_map(|_| {
                        let c = Vec3::new(rng.gen_range(-2.0..2.0), rng.gen_range(-1.5..1.5), rng.gen_range(4.0..8.0));
                        let uv = k.project(&c)?;
                        Some((truth.rotation.inverse() * (c - truth.translation), uv))
                    })
                    .collect();
                if ends.len() < 2 || (ends[0].1 - ends[1].1).norm() < 30.0 {
                    continue;
                }
                let mut seg: Vec<Vec2> =
                    ends.iter().map(|e| e.1 + Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng))).collect();
                if rng.gen::<f64>() < outliers {
                    seg = (0..2).map(|_| Vec2::new(rng.gen_range(0.0..640.0), rng.gen_range(0.0..480.0))).collect();
                }
                p.lines.push(waymark::estimators::LineCorrespondence {
                    id: format!("l{}", p.lines.len()),
                    a: ends[0].0,
                    b: ends[1].0,
                    segment: Segment::new(seg[0], seg[1]),
                    sigma: 1.0,
                    model_cov: None,
                    end_sigma: None,
                });
            }
            // the consensus alone (a minimal sample's pose, unrefined) is near already
            let start = waymark::estimators::sampling::minimal_consensus(&p, &RobustOptions::default())
                .expect("a consensus from the minimal solvers");
            let rot0 = start.angle_to(&truth).to_degrees();
            assert!(rot0 < 3.0, "{n_points} points, trial {trial}: the consensus is {rot0} deg off");
            let so = SamplingOptions { refine: Variant::Msac, ..SamplingOptions::default() };
            let r = estimate_pose_without_initial(&p, &so, &Default::default()).unwrap();
            let (rot, ctr) =
                (r.best.pose.angle_to(&truth).to_degrees(), (r.best.pose.center() - truth.center()).norm());
            assert!(rot < 1.0 && ctr < 0.02 * 6.0, "{n_points} points, trial {trial}: {rot} deg, {ctr}");
        }
    }
}

/// A consensus needs a subset and one observation more to check it: with
/// three correspondences (a valid problem: the least-squares variants solve
/// it) LMedS and MSAC refuse, naming the count; with four they find the
/// pose of noise-free points to 1e-6 degrees.
#[test]
fn a_consensus_needs_four_correspondences() {
    let opts = SolveOptions::default();
    for alg in [Variant::MedRAndT, Variant::Msac] {
        for n in [3usize, 4] {
            let (p, truth, _) = noisy_points_problem(n, 0.0, 1e-9, 11);
            let start = truth.perturbed(&Vec6::new(0.01, -0.01, 0.01, 0.05, 0.02, -0.02));
            let r = estimate(&p, alg, &start, None, &opts, &RobustOptions::default());
            match (n, r) {
                (3, Err(PoseError::TooFewCorrespondences { n: 3 })) => {}
                (4, Ok(e)) => {
                    let rot = e.pose.angle_to(&truth).to_degrees();
                    assert!(rot < 1e-6, "{alg}, 4 points: {rot} deg");
                }
                (n, r) => panic!("{alg}, {n} points: {r:?}"),
            }
        }
    }
}

/// A frame carried by points and lines alike, solved from nothing: the rendered
/// hallway at 60 % mismatches (seed 413, not otherwise used), frame 2, 50
/// observations of which 20 are right (10 points, 10 lines). Each variant's
/// consensus from nothing must land within 1 % of the mean depth (33.9
/// ft) of the truth, the held-out checks' bound for a wrong pose
/// (measured: 0.156 ft, 0.46 %, the three alike). Without the local optimization of the
/// minimal consensus' new bests (`sampling::local_optimization`, the
/// control, measured: 4.48 ft off), the three-observation poses of the true consensus
/// scatter too far to outscore a wrong one of 14 observations with the
/// camera 4.5 ft back along the corridor, whose axis the lines along it
/// do not fix, and every variant below started there: `msac_img` ended
/// `ok` 4.48 ft off, 7.2 degrees, in a run (the second opinion of a weak
/// frame).
#[test]
fn no_initial_estimate_refits_its_best_consensus() {
    use waymark::estimators::sampling::{estimate_pose_without_initial, SamplingOptions};
    use waymark::research::synth::{scene, synthesize, SynthOptions};
    let opts = SynthOptions { outliers: 0.6, seed: 413, render: false, ..SynthOptions::default() };
    let seq = synthesize(&scene("hallway", opts.frames, opts.seed).unwrap(), &opts).sequence;
    let (problem, _) = waymark::pipeline::frame_problem(&seq, 2, waymark::pipeline::Features::Both);
    assert_eq!((problem.points.len() + problem.lines.len()), 50);
    let gt = seq.ground_truth[&2];
    let z: Vec<f64> = seq.model.points.iter().map(|p| gt.transform(&p.xyz).z).filter(|z| *z > 0.0).collect();
    let depth = z.iter().sum::<f64>() / z.len() as f64;
    for refine in [Variant::MsacImg, Variant::Msac, Variant::MsacMod] {
        let so = SamplingOptions { refine, ..SamplingOptions::default() };
        let r = estimate_pose_without_initial(&problem, &so, &Default::default()).unwrap();
        let off = (r.best.pose.center() - gt.center()).norm();
        assert!(off < 0.01 * depth, "{refine}: {off} ft from the truth (depth {depth}): {:?}", r.best.pose.center());
    }
}

/// A real pose problem from nothing (`tests/data/problems/far_wall.json`):
/// a rendered hallway's frame (seed 11, frame 5) whose keypoints matched
/// the appearance learned on frame 0, 82 matches, 63 of them learned
/// keypoints on the far end wall (one plane 35 ft away, 2-3 ft across,
/// through a 24-degree field of view), at their pyramid levels' noise (2-7
/// px). Solved as pose from nothing solves it (`msac_mod` from nothing):
/// the center within 1 % of the wall's distance of the truth (measured
/// 0.23 ft, 0.66 %: the learned keypoints carry their learning frame's
/// error). With eq. 3.15's count alone (`MIN_TRIPLES` 1, the control)
/// MSAC stopped after four triples at a pose 5.1 ft off, the camera near
/// the floor, that 74 of the 82 fit: `ok` and wrong.
#[test]
fn no_initial_estimate_is_not_taken_in_by_a_far_wall() {
    use waymark::estimators::sampling::{estimate_pose_without_initial, SamplingOptions};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/problems/far_wall.json");
    let p = waymark::io::problems::read_problems(&path).unwrap().remove(0).problem;
    assert_eq!(p.points.len(), 82);
    let truth = Vec3::new(0.29999003, 5.26315789, 5.04838308);
    let so = SamplingOptions { refine: Variant::MsacMod, ..SamplingOptions::default() };
    let r = estimate_pose_without_initial(&p, &so, &Default::default()).unwrap();
    let off = (r.best.pose.center() - truth).norm();
    assert!(off < 0.01 * 34.7, "{off} ft from the truth: {:?}", r.best.pose.center());
}

/// The robust options are checked for the robust variants and only for
/// them: a threshold of zero is an invalid input to `msac` and `tuk_wts`
/// (named in the error), and no concern of `r_and_t`, which solves.
#[test]
fn robust_options_are_checked_for_robust_variants_only() {
    let (p, truth, _) = points_problem(30, 0.0, 7);
    let bad = RobustOptions { threshold: 0.0, ..RobustOptions::default() };
    for v in [Variant::Msac, Variant::TukWts] {
        match estimate(&p, v, &truth, None, &SolveOptions::default(), &bad) {
            Err(PoseError::InvalidInput(why)) => assert!(why.contains("threshold"), "{v}: {why}"),
            other => panic!("{v} with a zero threshold: {:?}", other.map(|e| e.verdict.status())),
        }
    }
    let e = estimate(&p, Variant::RAndT, &truth, None, &SolveOptions::default(), &bad).unwrap();
    assert!(e.pose.difference(&truth).norm() < 1e-2, "r_and_t off: {:?}", e.pose.difference(&truth));
}

/// Two consensuses of equal support: `na` points seen from the truth and
/// `nb` more (other model points) seen from a second pose 1.5 units to the
/// side, as a row of repeated features mismatched one along gives it,
/// noise-free, so that the two fit exactly alike. With 30 and 30 the data
/// cannot say which is right: MSAC keeps the first it draws unless its
/// search remembers the other (`robust::RunnersUp`, and
/// `sampling::minimal_hypotheses` from nothing), so the verdict must be
/// `ambiguous`, from a start near the truth and from nothing alike
/// (without the runners-up, the control: `ok` from both, from nothing at
/// the other pose, 1.5 off). From the start
/// the search must draw six of the other's points (1.2 % of the subsets):
/// at a confidence of 0.9999 (585 subsets) it misses with probability
/// 0.1 %. With 36 and 24 the truth has twelve points more: `ok` at the
/// truth, from both. With 30 and 29, two of the truth's 30 each 2 px from
/// another model point's projection whose own match is wrong (confusable:
/// `estimators::confusion`), the truth's one point more rests on matches
/// the data cannot confirm; left out of both scores, the two tie again:
/// `ambiguous` (scored with them, the control: `ok`).
#[test]
fn a_tie_between_two_consensuses_is_ambiguous() {
    use waymark::estimators::sampling::{estimate_pose_without_initial, SamplingOptions};
    let k = Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0);
    let truth = Pose::from_center(exp_so3(&Vec3::new(0.1, 0.2, -0.1)), &Vec3::new(0.5, -0.2, 0.1));
    // moved 1.5 sideways: every image 75-225 px from where the truth puts it
    let side = truth.rotation.inverse() * Vec3::x() * 1.5;
    let other = truth.perturbed(&Vec6::new(0.0, 0.0, 0.0, side.x, side.y, side.z));
    // (points from the truth, from the other pose, and how many of the
    // truth's have a model point 2 px beside them whose own match is
    // wrong; whether the data can tell the two)
    for (na, nb, nc, tie) in [(30, 30, 0, true), (36, 24, 0, false), (30, 29, 2, true)] {
        let mut rng = rand::rngs::StdRng::seed_from_u64(31);
        let mut p = PoseProblem::new(k);
        for i in 0..na + nb {
            let seen = if i < na { &truth } else { &other };
            let uv = Vec2::new(rng.gen_range(20.0..620.0), rng.gen_range(20.0..460.0));
            let z = rng.gen_range(4.0..12.0);
            let xyz = seen.rotation.inverse() * (k.backproject(&uv, z) - seen.translation);
            p.points.push(point_at(format!("p{i}"), xyz, uv));
            if i < nc {
                let xyz =
                    truth.rotation.inverse() * (k.backproject(&(uv + Vec2::new(2.0, 0.0)), z) - truth.translation);
                let far = Vec2::new((uv.x + 320.0) % 640.0, (uv.y + 240.0) % 480.0);
                p.points.push(point_at(format!("r{i}"), xyz, far));
            }
        }
        let start = truth.perturbed(&Vec6::new(0.01, -0.01, 0.01, 0.05, 0.02, -0.02));
        let ro = RobustOptions { confidence: 0.9999, ..RobustOptions::default() };
        let near = estimate(&p, Variant::Msac, &start, None, &SolveOptions::default(), &ro).unwrap();
        let so = SamplingOptions { refine: Variant::Msac, ..SamplingOptions::default() };
        let far = estimate_pose_without_initial(&p, &so, &Default::default()).unwrap().best;
        for (from, e) in [("a start near the truth", &near), ("nothing", &far)] {
            let ambiguous = e.verdict.suspicions.iter().any(|s| matches!(s, Suspicion::Ambiguous { .. }));
            let off = (e.pose.center() - truth.center()).norm();
            if tie {
                assert!(ambiguous, "{na}, {nb} and {nc} points, from {from}: {} ({off} off)", e.verdict.status());
            } else {
                assert!(
                    e.verdict.is_ok() && off < 1e-6,
                    "{na}, {nb} and {nc}, from {from}: {} ({off} off)",
                    e.verdict.status()
                );
            }
        }
    }
}
