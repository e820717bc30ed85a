//! No initial estimate with outliers: success and median time of a robust
//! variant over 40 random problems of 200 points a row (20-80 % outliers).
//! `cargo run --release --example no_initial [msac|med_r_and_t|...]`
use rand::{Rng, SeedableRng};
use waymark::estimators::{
    sampling::{estimate_pose_without_initial, SamplingOptions},
    PointCorrespondence, PoseProblem, Variant,
};
use waymark::geometry::{exp_so3, Intrinsics, Pose, Vec2, Vec3};
fn main() {
    let variant: Variant = std::env::args().nth(1).unwrap_or("msac".into()).parse().unwrap();
    let k = Intrinsics::new(640.0, 480.0, 500.0, 500.0, 320.0, 240.0);
    for frac in [0.2, 0.4, 0.6, 0.7, 0.8] {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let (mut ok, mut times) = (0, Vec::new());
        for _ in 0..40 {
            let truth = Pose::from_center(
                exp_so3(&Vec3::new(rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0))),
                &Vec3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)),
            );
            let mut p = PoseProblem::new(k);
            while p.points.len() < 200 {
                let c = Vec3::new(rng.gen_range(-2.0..2.0), rng.gen_range(-1.5..1.5), rng.gen_range(4.0..8.0));
                let x = truth.rotation.inverse() * (c - truth.translation);
                let mut uv = k.project(&c).unwrap() + Vec2::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
                if rng.gen::<f64>() < frac {
                    uv = Vec2::new(rng.gen_range(0.0..640.0), rng.gen_range(0.0..480.0));
                }
                p.points.push(PointCorrespondence {
                    id: format!("p{}", p.points.len()),
                    xyz: x,
                    uv,
                    sigma: 1.0,
                    model_cov: None,
                    cov: None,
                });
            }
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
