//! No initial estimate with outliers: success and median time of a robust
//! variant over 40 random problems of 200 points a row (20-80 % outliers).
//! `cargo run --release --example no_initial [msac|med_r_and_t|...]`
use rand::SeedableRng;
use waymark::estimators::sampling::{estimate_pose_without_initial, SamplingOptions};
use waymark::estimators::Variant;

fn main() {
    let variant: Variant = std::env::args().nth(1).unwrap_or("msac".into()).parse().unwrap();
    for frac in [0.2, 0.4, 0.6, 0.7, 0.8] {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let (mut ok, mut times) = (0, Vec::new());
        for _ in 0..40 {
            let (p, truth) = waymark::research::experiments::mismatched_problem(&mut rng, 200, frac);
            let t = std::time::Instant::now();
            let so = SamplingOptions { refine: variant, ..SamplingOptions::default() };
            let r = estimate_pose_without_initial(&p, &so, &Default::default());
            times.push(t.elapsed().as_secs_f64() * 1e3);
            if let Ok(r) = r {
                if r.best.pose.angle_to(&truth).to_degrees() < 1.0
                    && (r.best.pose.center() - truth.center()).norm() < 0.1
                {
                    ok += 1;
                }
            }
        }
        times.sort_by(f64::total_cmp);
        println!("{variant}: {:.0} % outliers: {ok}/40 in {:.2} ms median", frac * 100.0, times[20]);
    }
}
