//! Real lenses (spec: "Camera models"): observations measured in the
//! distorted image are undistorted once, with their covariances carried
//! through the undistortion's Jacobian, so that the estimators see the
//! pinhole problem they would have seen without a lens.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use waymark::estimators::{estimate, PointCorrespondence, PoseProblem, RobustOptions, SolveOptions, Variant};
use waymark::geometry::{exp_so3, Intrinsics, Lens, LensModel, Pose, Vec2, Vec3};
use waymark::io::sequence::Sequence;
use waymark::pipeline::{solve_sequence, FrameResult, RunOptions, VerdictClass};
use waymark::research::synth::{scene, synthesize, SynthOptions};

const ISSUE_LENS: &str = "k1=-0.25,k2=0.08,p1=0.001,p2=-0.0005";

fn hallway(seed: u64, distortion: Option<&str>) -> Sequence {
    let opts = SynthOptions { seed, distortion: distortion.map(String::from), ..SynthOptions::default() };
    synthesize(&scene("hallway", opts.frames, seed).unwrap(), &opts).sequence
}

fn solve(seq: &Sequence) -> Vec<FrameResult> {
    let opts = RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() };
    solve_sequence(seq, &opts, &mut |_, _| {}).remove(0)
}

fn center_errors(seq: &Sequence, results: &[FrameResult]) -> Vec<f64> {
    results
        .iter()
        .map(|r| {
            let e = r.result.as_ref().expect("every hallway frame solves");
            (e.pose.center() - seq.ground_truth[&r.frame].center()).norm()
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The hallway (4 seeds x 10 frames) rendered and measured through the
/// issue's lens (up to 9 px at the corners of this 24-degree camera): with
/// the lens in the sequence, the median center error is that of the same
/// scene without a lens (ratio 0.9-1.1; measured 1.00), and every frame is
/// `ok`. With the lens ignored (pinhole on the distorted data) the median
/// center error is at least twice as large (measured 4x).
#[test]
fn a_lens_costs_no_accuracy_and_ignoring_it_does() {
    let (mut plain, mut lensed, mut ignored) = (Vec::new(), Vec::new(), Vec::new());
    let mut not_ok = 0;
    for seed in 1..=4 {
        let p = hallway(seed, None);
        plain.extend(center_errors(&p, &solve(&p)));
        let mut d = hallway(seed, Some(ISSUE_LENS));
        assert_eq!(d.lens.model, LensModel::Opencv);
        let rs = solve(&d);
        not_ok += rs.iter().filter(|r| r.class() != VerdictClass::Ok).count();
        lensed.extend(center_errors(&d, &rs));
        d.lens = Lens::default();
        ignored.extend(center_errors(&d, &solve(&d)));
    }
    let (m0, m1, m2) = (median(plain), median(lensed), median(ignored));
    eprintln!("median center error (ft): no lens {m0:.4}, lens {m1:.4}, lens ignored {m2:.4}; {not_ok} of 40 not ok");
    assert!((0.9..=1.1).contains(&(m1 / m0)), "with the lens {m1} against {m0} without");
    assert!(m2 >= 2.0 * m0, "ignoring the lens: {m2} against {m0}");
    assert!(not_ok <= 1, "{not_ok} of 40 frames through the lens are not ok");
}

/// The covariances stay exact through a strong lens: a 640 x 480 camera,
/// f = 320, with an OpenCV fisheye lens (its corners 72 degrees off axis:
/// the undistortion magnifies the noise anisotropically, up to 6x there),
/// 30 points, 1 px in the distorted image, 400 trials. The pose NEES (6
/// dof) averages 6 within 4 standard errors (0.7; measured 5.94), and the
/// chi-square per degree of freedom, sigma0^2, averages 1 within 0.05
/// (measured 0.992). Taking the undistorted points as if their noise were
/// still 1 px (the Jacobian dropped) is caught by both: the NEES and
/// sigma0^2 leave those bands (measured 18.7 and 2.06).
#[test]
fn covariances_go_through_the_undistortion_jacobian() {
    let k = Intrinsics::new(640.0, 480.0, 320.0, 320.0, 319.5, 239.5);
    let lens =
        Lens::new(LensModel::OpencvFisheye, &[("k1", -0.02), ("k2", 0.01), ("k3", -0.004), ("k4", 0.0005)]).unwrap();
    k.check_lens(&lens).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(14);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let trials = 400;
    let (mut nees, mut s2) = ([0.0f64; 2], [0.0f64; 2]);
    let mut magnification = 1.0f64;
    for _ in 0..trials {
        let truth = Pose::from_center(
            exp_so3(&Vec3::new(rng.gen_range(-0.1..0.1), rng.gen_range(-0.1..0.1), rng.gen_range(-0.1..0.1))),
            &Vec3::new(rng.gen_range(-0.5..0.5), rng.gen_range(-0.5..0.5), 0.0),
        );
        let mut with_j = PoseProblem::new(k);
        while with_j.points.len() < 30 {
            let p = Vec3::new(rng.gen_range(-6.0..6.0), rng.gen_range(-4.5..4.5), rng.gen_range(4.0..8.0));
            let Some(raw) = k.project_through(&lens, &truth.transform(&p)) else { continue };
            let raw = raw + Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng));
            if raw.x < 0.0 || raw.y < 0.0 || raw.x > k.width || raw.y > k.height {
                continue;
            }
            let (uv, cov) = k.undistort_point(&lens, &raw, 1.0).unwrap();
            let c = cov.unwrap();
            magnification = magnification.max(c.symmetric_eigenvalues().max().sqrt());
            with_j.points.push(PointCorrespondence {
                id: format!("p{}", with_j.points.len()),
                xyz: p,
                uv,
                sigma: 1.0,
                model_cov: None,
                cov,
            });
        }
        let mut without_j = with_j.clone();
        for p in &mut without_j.points {
            p.cov = None;
        }
        let start = truth.perturbed(&waymark::geometry::Vec6::new(0.02, -0.01, 0.01, 0.1, 0.05, -0.1));
        for (i, prob) in [&with_j, &without_j].into_iter().enumerate() {
            let e =
                estimate(prob, Variant::RAndTMod, &start, None, &SolveOptions::default(), &RobustOptions::default())
                    .unwrap();
            let d = e.pose.difference(&truth);
            nees[i] += d.dot(&e.covariance.cholesky().unwrap().solve(&d)) / trials as f64;
            s2[i] += e.sigma0.unwrap().powi(2) / trials as f64;
        }
    }
    eprintln!(
        "fisheye 90 deg: noise magnified up to {magnification:.2}x; NEES {:.2} (Jacobian) / {:.2} (dropped), \
         sigma0^2 {:.3} / {:.3}",
        nees[0], nees[1], s2[0], s2[1]
    );
    // NEES of 6 dof has variance 12: standard error sqrt(12 / 400) = 0.17
    let se = (12.0f64 / trials as f64).sqrt();
    assert!((nees[0] - 6.0).abs() < 4.0 * se, "NEES {} with the Jacobian", nees[0]);
    assert!((s2[0] - 1.0).abs() < 0.05, "sigma0^2 {} with the Jacobian", s2[0]);
    assert!((nees[1] - 6.0).abs() > 4.0 * se && (s2[1] - 1.0).abs() > 0.05, "dropping the Jacobian went unseen");
    assert!(magnification > 2.0, "the lens is not strong enough to tell: {magnification}");
}

/// `waymark sensitivity --distortion-scales 0,0.5,1.5` on the hallway
/// through the issue's lens: ignoring the lens moves the cameras by about
/// 1 % of their distance to the landmarks (measured 0.88 %), and to first
/// order the change is proportional to the
/// lens error: scale 0.5 moves them half as far as 0 (ratio 1.7-2.3;
/// measured 1.99) and as far as 1.5 (0.8-1.25; measured 0.98).
#[test]
fn sensitivity_to_a_mis_scaled_lens_is_first_order() {
    use waymark::research::sensitivity::{check_setting, parse_distortion_scales, run as sensitivity};
    let seq = hallway(1, Some(ISSUE_LENS));
    let settings = parse_distortion_scales("0,0.5,1.5").unwrap();
    for s in &settings {
        check_setting(&seq, s).unwrap();
    }
    assert!(check_setting(&seq, &parse_distortion_scales("40").unwrap()[0])
        .unwrap_err()
        .to_string()
        .contains("not invertible"));
    assert!(check_setting(&hallway(1, None), &settings[0]).unwrap_err().to_string().contains("no lens"));
    let opts = RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() };
    let r = sensitivity(&seq, &opts, &settings, &mut || {});
    let changes = r.changes();
    let med = |s: &waymark::research::sensitivity::Setting| {
        median(changes.iter().filter(|c| c.setting == *s).map(|c| c.center_shift_rel).collect())
    };
    let (m0, m05, m15) = (med(&settings[0]), med(&settings[1]), med(&settings[2]));
    eprintln!("lens ignored: median rel shift {m0:.5}; x0.5 {m05:.5}; x1.5 {m15:.5}");
    assert!((0.004..0.02).contains(&m0), "{m0}");
    assert!((1.7..2.3).contains(&(m0 / m05)), "{m0} / {m05}");
    assert!((0.8..1.25).contains(&(m05 / m15)), "{m05} / {m15}");
}
