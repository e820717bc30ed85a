//! Profiling aid (`perf record`): the bench's least-squares refine (100
//! points, 10 deg / 10 % start) solved N times, or with `--kernel` its fused
//! normal equations alone evaluated N times.
//! `cargo run --release --example refine_loop [N] [--kernel]`
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use waymark::estimators::*;
use waymark::geometry::*;

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200_000);
    let k = Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0);
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let truth = Pose::from_center(exp_so3(&Vec3::new(0.2, -0.1, 0.3)), &Vec3::new(1.0, -0.5, 0.2));
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut p = PoseProblem::new(k);
    for i in 0..100 {
        let uv = Vec2::new(rng.gen_range(20.0..620.0), rng.gen_range(20.0..460.0));
        let xyz = truth.rotation.inverse() * (k.backproject(&uv, rng.gen_range(4.0..12.0)) - truth.translation);
        let obs = uv + Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng));
        p.points.push(PointCorrespondence {
            id: format!("p{i}"),
            xyz,
            uv: obs,
            sigma: 1.0,
            model_cov: None,
            cov: None,
        });
    }
    let a = Vec3::new(1.0, -2.0, 0.5).normalize() * 10f64.to_radians();
    let c = Vec3::new(0.3, 1.0, -0.6).normalize() * 0.8;
    let s = truth.perturbed(&Vec6::new(a.x, a.y, a.z, c.x, c.y, c.z));
    if std::env::args().any(|a| a == "--kernel") {
        kernel_only(&p, &s, n);
        return;
    }
    let opts = SolveOptions::default();
    // the least of five rounds (this VM's timings move by 20 %)
    let mut best = f64::INFINITY;
    let mut it = 0;
    for _ in 0..5 {
        let t = std::time::Instant::now();
        for _ in 0..n / 5 {
            it = estimate_pose(std::hint::black_box(&p), Variant::RAndT, &s, None, &opts).unwrap().iterations;
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e6 / (n / 5) as f64);
    }
    println!("{best:.2} us a solve ({it} iterations; least of 5 rounds)");
}

fn kernel_only(p: &PoseProblem, s: &Pose, n: usize) {
    let blk = waymark::estimators::fused::PointBlock::new(&p.points).unwrap();
    let ow = vec![1.0; p.points.len()];
    let t = std::time::Instant::now();
    let mut acc = 0.0;
    for _ in 0..n {
        acc += blk.normal_equations(&p.camera, std::hint::black_box(s), &ow).unwrap().2;
    }
    println!("{:.3} us an evaluation ({acc:e})", t.elapsed().as_secs_f64() * 1e6 / n as f64);
}
