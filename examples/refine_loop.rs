//! Profiling aid (`perf record`): a least-squares refine of 100 points
//! (`experiments::mismatched_problem` without mismatches, from a start 10
//! degrees and 10 % off, as the bench's) solved N times, or with `--kernel`
//! its fused normal equations alone evaluated N times.
//! `cargo run --release --example refine_loop [N] [--kernel]`
use rand::SeedableRng;
use waymark::estimators::*;
use waymark::geometry::*;

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200_000);
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let (p, truth) = waymark::research::experiments::mismatched_problem(&mut rng, 100, 0.0);
    let a = Vec3::new(1.0, -2.0, 0.5).normalize() * 10f64.to_radians();
    let c = Vec3::new(0.3, 1.0, -0.6).normalize() * 0.6;
    let s = truth.perturbed(&Vec6::new(a.x, a.y, a.z, c.x, c.y, c.z));
    if std::env::args().any(|a| a == "--kernel") {
        let blk = fused::PointBlock::new(&p.points).expect("no model covariances");
        let ow = vec![1.0; p.points.len()];
        let t = std::time::Instant::now();
        let mut acc = 0.0;
        for _ in 0..n {
            acc += blk.normal_equations(&p.camera, std::hint::black_box(&s), &ow).map_or(0.0, |r| r.2);
        }
        println!("{:.3} us an evaluation ({acc:e})", t.elapsed().as_secs_f64() * 1e6 / n as f64);
        return;
    }
    let opts = SolveOptions::default();
    // the least of five rounds (this VM's timings move by 20 %)
    let (mut best, mut it) = (f64::INFINITY, 0);
    for _ in 0..5 {
        let t = std::time::Instant::now();
        for _ in 0..n / 5 {
            it = estimate_pose(std::hint::black_box(&p), Variant::RAndT, &s, None, &opts).map_or(0, |e| e.iterations);
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e6 / (n / 5) as f64);
    }
    println!("{best:.2} us a solve ({it} iterations; least of 5 rounds)");
}
