//! `cargo bench`: the least-squares pose solve of the convergence
//! goal, 100 points with 1 px noise from a start 10 degrees and 10 % off, and
//! 20 lines by `r_and_t_mod`. `scripts/peer_timing.py` times OpenCV and
//! PoseLib on problems drawn the same way.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use waymark::estimators::*;
use waymark::geometry::*;

fn problem(seed: u64, n_points: usize, n_lines: usize) -> (PoseProblem, Pose) {
    let k = Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0);
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let truth = Pose::from_center(exp_so3(&Vec3::new(0.2, -0.1, 0.3)), &Vec3::new(1.0, -0.5, 0.2));
    let noise = Normal::new(0.0, 1.0).unwrap();
    let px = |rng: &mut rand::rngs::StdRng| Vec2::new(noise.sample(rng), noise.sample(rng));
    let mut p = PoseProblem::new(k);
    let world = |uv: Vec2, z: f64| truth.rotation.inverse() * (k.backproject(&uv, z) - truth.translation);
    for i in 0..n_points {
        let uv = Vec2::new(rng.gen_range(20.0..620.0), rng.gen_range(20.0..460.0));
        let xyz = world(uv, rng.gen_range(4.0..12.0));
        let obs = uv + px(&mut rng);
        p.points.push(PointCorrespondence {
            id: format!("p{i}"),
            xyz,
            uv: obs,
            sigma: 1.0,
            model_cov: None,
            cov: None,
        });
    }
    for i in 0..n_lines {
        let ua = Vec2::new(rng.gen_range(20.0..620.0), rng.gen_range(20.0..460.0));
        let ub = Vec2::new(rng.gen_range(20.0..620.0), rng.gen_range(20.0..460.0));
        let (a, b) = (world(ua, rng.gen_range(4.0..12.0)), world(ub, rng.gen_range(4.0..12.0)));
        let seg = Segment::new(ua + px(&mut rng), ub + px(&mut rng));
        p.lines.push(LineCorrespondence {
            id: format!("l{i}"),
            a,
            b,
            segment: seg,
            sigma: 1.0,
            model_cov: None,
            end_sigma: None,
        });
    }
    (p, truth)
}

/// Gives a fraction of the lines another line's segment (a mismatch).
fn mismatch_lines(p: &mut PoseProblem, frac: f64) {
    let n = (p.lines.len() as f64 * frac) as usize;
    let segs: Vec<Segment> = p.lines[..n].iter().map(|l| l.segment).collect();
    for i in 0..n {
        p.lines[i].segment = segs[(i + 1) % n];
    }
}

fn start(truth: &Pose) -> Pose {
    let a = Vec3::new(1.0, -2.0, 0.5).normalize() * 10f64.to_radians();
    let c = Vec3::new(0.3, 1.0, -0.6).normalize() * 0.8;
    truth.perturbed(&Vec6::new(a.x, a.y, a.z, c.x, c.y, c.z))
}

fn bench(c: &mut Criterion) {
    let opts = SolveOptions::default();
    let (pts, truth) = problem(1, 100, 0);
    let s = start(&truth);
    c.bench_function("r_and_t 100 points, 10 deg / 10 % start", |b| {
        b.iter(|| estimate_pose(black_box(&pts), Variant::RAndT, &s, None, &opts).unwrap())
    });
    let (lines, truth) = problem(2, 0, 20);
    let s = start(&truth);
    c.bench_function("r_and_t_mod 20 lines, 10 deg / 10 % start", |b| {
        b.iter(|| estimate_pose(black_box(&lines), Variant::RAndTMod, &s, None, &opts).unwrap())
    });
    let (pts, _) = problem(3, 9, 0);
    c.bench_function("no initial estimate, 9 points, 12 starts", |b| {
        b.iter(|| estimate_pose_without_initial(black_box(&pts), &SamplingOptions::default(), &opts).unwrap())
    });
    // the robust-pose issue's goals: 20 lines, 500 subsets (LMedS draws all
    // 500); 200 points with 40 % mismatched (MSAC stops when it may)
    let (mut lines, truth) = problem(4, 0, 20);
    mismatch_lines(&mut lines, 0.3);
    let s = start(&truth);
    let robust = RobustOptions::default();
    c.bench_function("med_r_and_t_mod 20 lines (30 % mismatched), 500 subsets, 10 deg / 10 % start", |b| {
        b.iter(|| estimate(black_box(&lines), Variant::MedRAndTMod, &s, None, &opts, &robust).unwrap())
    });
    // the same from the start a sequence gives: the motion model's prediction, 2 deg and 2 % off
    let near = {
        let a = Vec3::new(1.0, -2.0, 0.5).normalize() * 2f64.to_radians();
        let c = Vec3::new(0.3, 1.0, -0.6).normalize() * 0.16;
        truth.perturbed(&Vec6::new(a.x, a.y, a.z, c.x, c.y, c.z))
    };
    c.bench_function("med_r_and_t_mod 20 lines (30 % mismatched), 500 subsets, 2 deg / 2 % start", |b| {
        b.iter(|| estimate(black_box(&lines), Variant::MedRAndTMod, &near, None, &opts, &robust).unwrap())
    });
    let (mut pts, truth) = problem(5, 200, 0);
    let n_out = 80;
    let uvs: Vec<Vec2> = pts.points[..n_out].iter().map(|p| p.uv).collect();
    for i in 0..n_out {
        pts.points[i].uv = uvs[(i + 1) % n_out];
    }
    let s = start(&truth);
    c.bench_function("msac 200 points (40 % mismatched)", |b| {
        b.iter(|| estimate(black_box(&pts), Variant::Msac, &s, None, &opts, &robust).unwrap())
    });
    // issue 17: pose from nothing, MSAC over the minimal solvers (scripts/
    // peer_timing.py --no-initial compares PoseLib on problems drawn alike)
    let sampling = SamplingOptions { refine: Variant::Msac, ..SamplingOptions::default() };
    for frac in [0.4, 0.7] {
        let mut rng = rand::rngs::StdRng::seed_from_u64(70);
        let (p, _) = waymark::research::experiments::mismatched_problem(&mut rng, 200, frac);
        c.bench_function(&format!("msac, no initial estimate, 200 points ({:.0} % mismatched)", frac * 100.0), |b| {
            b.iter(|| estimate_pose_without_initial(black_box(&p), &sampling, &opts).unwrap())
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
