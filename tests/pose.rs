//! Least-squares pose (thesis ch. 2) seen from the library's API:
//! convergence, priors, sampling and degenerate data.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use waymark::estimators::*;
use waymark::geometry::*;

fn camera() -> Intrinsics {
    Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0)
}

/// `n` random points 4-12 units in front of a camera at the origin, seen with `sigma` px noise.
fn random_points(n: usize, sigma: f64, seed: u64) -> (PoseProblem, Pose) {
    let k = camera();
    let truth = Pose::from_center(exp_so3(&Vec3::new(0.05, -0.1, 0.02)), &Vec3::new(0.2, -0.1, 0.3));
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma.max(1e-300)).unwrap();
    let mut p = PoseProblem::new(k);
    while p.points.len() < n {
        let z = rng.gen_range(4.0..12.0);
        let uv = Vec2::new(rng.gen_range(20.0..620.0), rng.gen_range(20.0..460.0));
        let xyz = truth.rotation.inverse() * (k.backproject(&uv, z) - truth.translation);
        let obs = uv + Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng)) * (sigma > 0.0) as u8 as f64;
        p.points.push(PointCorrespondence {
            id: format!("p{}", p.points.len()),
            xyz,
            uv: obs,
            sigma: sigma.max(1.0),
            model_cov: None,
            cov: None,
        });
    }
    (p, truth)
}

/// A start 10 degrees and 10 % of the scene distance off the truth.
fn far_start(truth: &Pose, dist: f64) -> Pose {
    let axis = Vec3::new(1.0, -2.0, 0.5).normalize();
    let dc = Vec3::new(0.3, 1.0, -0.6).normalize() * (0.1 * dist);
    let a = axis * 10f64.to_radians();
    truth.perturbed(&Vec6::new(a.x, a.y, a.z, dc.x, dc.y, dc.z))
}

/// The convergence goal: 100 points from 10 deg and 10 % off in at most 6 iterations.
#[test]
fn hundred_points_converge_in_six_iterations() {
    for seed in 0..5 {
        let (prob, truth) = random_points(100, 1.0, seed);
        let est =
            estimate_pose(&prob, Variant::RAndT, &far_start(&truth, 8.0), None, &SolveOptions::default()).unwrap();
        assert!(est.converged);
        assert!(est.iterations <= 6, "seed {seed}: {} iterations", est.iterations);
        // 1 px noise on 100 points: the pose is good to a fraction of a degree
        assert!(est.pose.angle_to(&truth).to_degrees() < 0.2);
        assert!((est.rms_px - 1.41).abs() < 0.3, "rms {} px for 1 px per axis", est.rms_px);
    }
}

/// Exact data: every variant recovers the pose from 10 deg and 10 % off,
/// from lines alone and from points and lines together.
#[test]
fn every_variant_recovers_exact_poses() {
    let k = camera();
    let truth = Pose::look_at(&Vec3::new(1.0, -8.0, 1.5), &Vec3::new(0.0, 0.0, 1.0), &Vec3::z());
    let corners: Vec<Vec3> = [
        [-2., -2., 0.],
        [2., -2., 0.],
        [2., 2., 0.],
        [-2., 2., 0.],
        [-2., -2., 3.],
        [2., -2., 3.],
        [2., 2., 3.],
        [-2., 2., 3.],
    ]
    .iter()
    .map(|c| Vec3::from(*c))
    .collect();
    let edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)];
    let mut lines = PoseProblem::new(k);
    for (i, (a, b)) in edges.iter().enumerate() {
        let (pa, pb) = (corners[*a], corners[*b]);
        // image segments shorter than the model lines: their end points do not correspond
        let s = Segment::new(
            k.project(&truth.transform(&(pa + (pb - pa) * 0.2))).unwrap(),
            k.project(&truth.transform(&(pa + (pb - pa) * 0.7))).unwrap(),
        );
        lines.lines.push(LineCorrespondence {
            id: format!("e{i}"),
            a: pa,
            b: pb,
            segment: s,
            sigma: 1.0,
            model_cov: None,
            end_sigma: None,
        });
    }
    let mut mixed = lines.clone();
    mixed.lines.truncate(4);
    for (i, c) in corners.iter().enumerate() {
        mixed.points.push(PointCorrespondence {
            id: format!("c{i}"),
            xyz: *c,
            uv: k.project(&truth.transform(c)).unwrap(),
            sigma: 1.0,
            model_cov: None,
            cov: None,
        });
    }
    for prob in [&lines, &mixed] {
        for v in Variant::ALL {
            let start = if v == Variant::RThenT {
                truth.perturbed(&Vec6::new(0.1, -0.1, 0.05, 0.0, 0.0, 0.0))
            } else {
                far_start(&truth, 8.0)
            };
            let est =
                estimate_pose(prob, v, &start, None, &SolveOptions::default()).unwrap_or_else(|e| panic!("{v}: {e}"));
            assert!(est.pose.angle_to(&truth) < 1e-7, "{v}: {} rad", est.pose.angle_to(&truth));
            assert!((est.pose.center() - truth.center()).norm() < 1e-6, "{v}");
            assert!(est.rms_px < 1e-6);
        }
    }
}

/// Section 2.4.5: a prior of 0.001 on the height pins it, and the output
/// covariance reports that; a weak prior leaves the estimate as it was.
#[test]
fn prior_pins_the_height() {
    let (prob, truth) = random_points(6, 2.0, 7);
    let opts = SolveOptions::default();
    let free = estimate_pose(&prob, Variant::RAndT, &truth, None, &opts).unwrap();
    let mut mean = truth;
    mean = mean.perturbed(&Vec6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.05));
    let tight = Prior::from_sigmas(mean, [57.3; 3], [100.0, 100.0, 0.001]);
    let pinned = estimate_pose(&prob, Variant::RAndT, &truth, Some(&tight), &opts).unwrap();
    assert!((pinned.pose.center().z - mean.center().z).abs() < 0.002, "height {}", pinned.pose.center().z);
    assert!(pinned.covariance[(5, 5)].sqrt() <= 0.001 + 1e-9);
    assert!(free.covariance[(5, 5)].sqrt() > 0.005, "the free solve has a looser height");
    let weak = Prior::from_sigmas(mean, [1e4; 3], [1e4; 3]);
    let loose = estimate_pose(&prob, Variant::RAndT, &truth, Some(&weak), &opts).unwrap();
    assert!((loose.pose.center() - free.pose.center()).norm() < 1e-6);
}

/// Section 2.4.4: with no initial estimate, every rotation group finds the truth.
#[test]
fn no_initial_estimate_finds_the_pose() {
    let (prob, truth) = random_points(12, 0.5, 3);
    for group in [RotationGroup::Tetrahedral, RotationGroup::Octahedral, RotationGroup::Icosahedral] {
        // the rotation samples alone, as in the thesis
        let opts = SamplingOptions { group, linear_start: false, minimal_starts: 0, ..SamplingOptions::default() };
        let res = estimate_pose_without_initial(&prob, &opts, &SolveOptions::default()).unwrap();
        assert_eq!(res.starts.len(), group.samples().len());
        assert!(res.best.pose.angle_to(&truth).to_degrees() < 0.2, "{group:?}");
        assert_eq!(res.minima[0].label, "P0");
        // with the DLT start too: one start more, the same answer
        let opts = SamplingOptions { group, minimal_starts: 0, ..SamplingOptions::default() };
        let lin = estimate_pose_without_initial(&prob, &opts, &SolveOptions::default()).unwrap();
        assert_eq!(lin.starts.len(), group.samples().len() + 1);
        assert!(lin.best.pose.angle_to(&res.best.pose).to_degrees() < 1e-6, "{group:?}");
        // and with the three best P3P poses: three starts more, the same answer
        let opts = SamplingOptions { group, ..SamplingOptions::default() };
        let p3p = estimate_pose_without_initial(&prob, &opts, &SolveOptions::default()).unwrap();
        assert_eq!(p3p.starts.len(), group.samples().len() + 4);
        assert!(p3p.best.pose.angle_to(&res.best.pose).to_degrees() < 1e-6, "{group:?}");
    }
}

/// Degenerate data gives a typed error, never a panic or a NaN.
#[test]
fn degenerate_data_gives_typed_errors() {
    let opts = SolveOptions::default();
    let k = camera();
    let truth = Pose::look_at(&Vec3::new(0.0, -10.0, 1.0), &Vec3::zeros(), &Vec3::z());
    let seg = |a: Vec3, b: Vec3| {
        Segment::new(k.project(&truth.transform(&a)).unwrap(), k.project(&truth.transform(&b)).unwrap())
    };
    let line = |id: &str, a: Vec3, b: Vec3| LineCorrespondence {
        id: id.into(),
        a,
        b,
        segment: seg(a, b),
        sigma: 1.0,
        model_cov: None,
        end_sigma: None,
    };

    let (mut two, t2) = random_points(2, 0.0, 1);
    assert_eq!(
        estimate_pose(&two, Variant::RAndT, &t2, None, &opts).unwrap_err(),
        PoseError::TooFewCorrespondences { n: 2 }
    );

    let mut parallel = PoseProblem::new(k);
    for (i, x) in [-1.0, 0.0, 1.5, 2.0].iter().enumerate() {
        parallel.lines.push(line(
            &format!("v{i}"),
            Vec3::new(*x, (i as f64) * 0.5, 0.0),
            Vec3::new(*x, (i as f64) * 0.5, 2.0),
        ));
    }
    assert!(
        matches!(estimate_pose(&parallel, Variant::RAndTMod, &truth, None, &opts), Err(PoseError::Degenerate(m)) if m.contains("parallel"))
    );

    let mut star = PoseProblem::new(k);
    let o = Vec3::new(0.0, 0.0, 1.0);
    for (i, d) in [Vec3::x(), Vec3::z(), Vec3::new(1.0, 0.0, 1.0), Vec3::new(1.0, 1.0, 1.0)].iter().enumerate() {
        star.lines.push(line(&format!("s{i}"), o, o + d));
    }
    let r = estimate_pose(&star, Variant::RAndT, &truth, None, &opts);
    assert!(matches!(&r, Err(PoseError::Degenerate(m)) if m.contains("one point")), "{r:?}");

    // collinear points: rotation about their line is free
    let mut collinear = PoseProblem::new(k);
    for i in 0..5 {
        let p = Vec3::new(i as f64 * 0.5 - 1.0, 0.0, 0.5);
        collinear.points.push(PointCorrespondence {
            id: format!("c{i}"),
            xyz: p,
            uv: k.project(&truth.transform(&p)).unwrap(),
            sigma: 1.0,
            model_cov: None,
            cov: None,
        });
    }
    assert!(matches!(
        estimate_pose(&collinear, Variant::RAndT, &truth, None, &opts),
        Err(PoseError::SingularInformation { .. })
    ));

    // the start puts the points behind the camera
    let (prob, t) = random_points(8, 0.0, 2);
    let behind = t.perturbed(&Vec6::new(0.0, std::f64::consts::PI, 0.0, 0.0, 0.0, 0.0));
    assert!(matches!(estimate_pose(&prob, Variant::RAndT, &behind, None, &opts), Err(PoseError::BehindCamera { .. })));

    // non-finite input
    two.points.push(two.points[0].clone());
    two.points[2].uv.x = f64::NAN;
    assert!(matches!(estimate_pose(&two, Variant::RAndT, &t2, None, &opts), Err(PoseError::NonFinite(_))));
}

/// No estimate holds NaN: a sweep of random small problems either fails
/// with a typed error or returns finite numbers.
#[test]
fn random_problems_never_give_nan() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    for trial in 0..300 {
        let n = rng.gen_range(3..8);
        let (mut prob, truth) = random_points(n, 3.0, trial);
        for p in &mut prob.points {
            if rng.gen_bool(0.2) {
                p.uv = Vec2::new(rng.gen_range(-1e4..1e4), rng.gen_range(-1e4..1e4));
            }
        }
        let start = truth.perturbed(&Vec6::from_fn(|_, _| rng.gen_range(-0.5..0.5)));
        for v in Variant::ALL {
            if let Ok(e) = estimate_pose(&prob, v, &start, None, &SolveOptions::default()) {
                assert!(e.pose.is_finite() && e.covariance.iter().all(|x| x.is_finite()) && e.rms_px.is_finite());
            }
        }
    }
}

/// Section 4.2 for lines: with Gaussian noise on the model's end points
/// (0.15 ft on a hallway 28-40 ft away) and 1 px across the segments, the
/// pose covariance that carries the model's covariance into the image
/// matches the experimental spread within 25 % (500 trials: the standard
/// error of a std is about 3 %), for E_2 and E_3; without the model
/// covariance the computed std is far too small.
#[test]
fn line_model_noise_is_carried_into_the_covariance() {
    use waymark::research::experiments::scenes;
    let k = Intrinsics::from_fov(512.0, 512.0, 24.0, 24.0);
    let truth = scenes::hallway_pose();
    let lines = scenes::hallway_lines();
    let (model_sigma, px) = (0.15, 1.0);
    let cov = Mat3::identity() * model_sigma * model_sigma;
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let n01 = Normal::new(0.0, 1.0).unwrap();
    for variant in [Variant::RAndTImg, Variant::RAndTMod] {
        let (mut errs, mut computed, mut naive) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..500 {
            let mut prob = PoseProblem::new(k);
            for l in &lines {
                let (a, b) = (k.project(&truth.transform(&l.a)).unwrap(), k.project(&truth.transform(&l.b)).unwrap());
                let nrm = Vec2::new(-(b - a).y, (b - a).x).normalize();
                let seg = Segment::new(a + nrm * (px * n01.sample(&mut rng)), b + nrm * (px * n01.sample(&mut rng)));
                let jitter = |rng: &mut rand::rngs::StdRng| Vec3::from_fn(|_, _| model_sigma * n01.sample(rng));
                prob.lines.push(LineCorrespondence {
                    id: l.id.clone(),
                    a: l.a + jitter(&mut rng),
                    b: l.b + jitter(&mut rng),
                    segment: seg,
                    sigma: px,
                    model_cov: Some(cov),
                    end_sigma: None,
                });
            }
            let est = estimate_pose(&prob, variant, &truth, None, &SolveOptions::default()).unwrap();
            errs.push(est.pose.difference(&truth));
            computed.push(est.covariance.diagonal().map(f64::sqrt));
            for l in &mut prob.lines {
                l.model_cov = None;
            }
            let plain = estimate_pose(&prob, variant, &truth, None, &SolveOptions::default()).unwrap();
            naive.push(plain.covariance.diagonal().map(f64::sqrt));
        }
        let n = errs.len() as f64;
        let mean_err: Vec6 = errs.iter().sum::<Vec6>() / n;
        let sd: Vec6 = errs
            .iter()
            .map(|e| (e - mean_err).component_mul(&(e - mean_err)))
            .sum::<Vec6>()
            .map(|v| (v / (n - 1.0)).sqrt());
        let avg: Vec6 = computed.iter().sum::<Vec6>() / n;
        let avg_naive: Vec6 = naive.iter().sum::<Vec6>() / n;
        eprintln!(
            "{variant}: computed / experimental std {:.3?}; without the model covariance {:.3?}",
            avg.component_div(&sd).as_slice(),
            avg_naive.component_div(&sd).as_slice()
        );
        for i in 0..6 {
            assert!(
                (avg[i] - sd[i]).abs() < 0.25 * sd[i],
                "{variant} axis {i}: computed {} experimental {}",
                avg[i],
                sd[i]
            );
        }
        assert!((0..6).any(|i| avg_naive[i] < 0.6 * sd[i]), "{variant}: ignoring the model noise is not optimistic?");
    }
}
