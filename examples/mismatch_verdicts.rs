//! Held-out check of the verdicts under mismatches: the three synthetic
//! scenes at 0, 30, 50 and 60 % mismatched model observations, seeds 101-110
//! (no test uses them), every robust variant, no priors. A frame is *wrong
//! but ok* when its verdict is `ok` while its center is more than 1 % of the
//! depth from the truth and outside its own covariance (center NEES over
//! 21.1, the 99.99 % point of a chi-square with 3 dof).
//!
//! `--approximate-ends` reads the scenes' line ends as approximate (as a
//! reconstructed model's), without the extent check of `beyond_ends`.
//!
//! `--unconfirmed` lets the covariance count confusable inliers too
//! (`RobustOptions::confirm_matches` false), as before it took them out.
//!
//! `--scenes` and `--variants` (comma-separated names) narrow the scan.
//!
//!     cargo run --release --example mismatch_verdicts [-- --seeds 101-110] [--rates 0,0.3,0.5,0.6] [--scenes box] [--variants huber_img] [--approximate-ends] [--unconfirmed]

use waymark::estimators::{Method, Variant};
use waymark::pipeline::{solve_sequence, RunOptions, VerdictClass};
use waymark::research::synth::{scene, synthesize, SynthOptions};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (first, last) = args
        .iter()
        .position(|a| a == "--seeds")
        .and_then(|i| args.get(i + 1))
        .and_then(|r| r.split_once('-'))
        .and_then(|(a, b)| Some((a.parse::<u64>().ok()?, b.parse::<u64>().ok()?)))
        .unwrap_or((101, 110));
    // `--rates 0,0.3` limits the mismatch rates (default 0, 30, 50, 60 %)
    let rates: Vec<f64> = args
        .iter()
        .position(|a| a == "--rates")
        .and_then(|i| args.get(i + 1))
        .map(|r| r.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_else(|| vec![0.0, 0.3, 0.5, 0.6]);
    let approximate = args.iter().any(|a| a == "--approximate-ends");
    // `--unconfirmed`: the covariance counts every inlier, confusable ones too
    // (`RobustOptions::confirm_matches` false), for comparison
    let confirm = !args.iter().any(|a| a == "--unconfirmed");
    // `--scenes box` and `--variants huber_img,huber_mod` narrow the scan
    let list = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .map(|l| l.split(',').map(String::from).collect::<Vec<_>>())
    };
    let scenes = list("--scenes").unwrap_or_else(|| vec!["hallway".into(), "outdoor".into(), "box".into()]);
    let named = list("--variants");
    let robust: Vec<Variant> = Variant::ALL
        .iter()
        .copied()
        .filter(|v| v.method() != Method::LeastSquares)
        .filter(|v| named.as_ref().is_none_or(|n| n.iter().any(|x| x == v.name())))
        .collect();
    println!("seeds {first}-{last}; variants {}", robust.iter().map(|v| v.name()).collect::<Vec<_>>().join(","));
    println!("{:<8} {:>5} {:>7} {:>7} {:>9} {:>14}", "scene", "rate", "frames", "ok", "not ok", "wrong but ok");
    let mut worst: Vec<String> = Vec::new();
    // the frames not ok without mismatches, and why
    let mut clean: Vec<String> = Vec::new();
    for name in scenes.iter().map(String::as_str) {
        for &rate in &rates {
            let (mut frames, mut ok, mut wrong) = (0, 0, 0);
            for seed in first..=last {
                let opts = SynthOptions { outliers: rate, seed, render: false, ..SynthOptions::default() };
                let s = scene(name, opts.frames, seed).expect("scene");
                let mut seq = synthesize(&s, &opts).sequence;
                seq.model.exact_line_ends &= !approximate;
                let ro = RunOptions {
                    variants: robust.clone(),
                    robust: waymark::estimators::RobustOptions { confirm_matches: confirm, ..Default::default() },
                    ..RunOptions::default()
                };
                for results in solve_sequence(&seq, &ro, &mut |_, _| {}) {
                    for r in &results {
                        frames += 1;
                        if r.class() != VerdictClass::Ok {
                            if rate == 0.0 {
                                let why = match &r.result {
                                    Ok(e) => e.verdict.status(),
                                    Err(e) => format!("failed: {e}"),
                                };
                                clean.push(format!("{name} seed {seed} frame {} {}: {why}", r.frame, r.variant));
                            }
                            continue;
                        }
                        ok += 1;
                        let (Ok(e), Some(truth)) = (&r.result, seq.ground_truth.get(&r.frame)) else { continue };
                        let c = truth.center();
                        let depth = {
                            let mut d: Vec<f64> = seq.model.points.iter().map(|p| (p.xyz - c).norm()).collect();
                            d.extend(seq.model.lines.iter().map(|l| (0.5 * (l.a + l.b) - c).norm()));
                            d.sort_by(f64::total_cmp);
                            d[d.len() / 2]
                        };
                        let dc = e.pose.center() - c;
                        let cc = e.covariance.fixed_view::<3, 3>(3, 3).into_owned();
                        let nees = cc.try_inverse().map_or(f64::INFINITY, |i| dc.dot(&(i * dc)));
                        if dc.norm() > 0.01 * depth && nees > 21.1 {
                            wrong += 1;
                            worst.push(format!(
                                "{name} {:.0} % seed {seed} frame {} {}: {:.2} % of the depth, NEES {nees:.0}",
                                100.0 * rate,
                                r.frame,
                                r.variant,
                                100.0 * dc.norm() / depth
                            ));
                        }
                    }
                }
            }
            println!("{name:<8} {:>4.0}% {frames:>7} {ok:>7} {:>9} {wrong:>14}", 100.0 * rate, frames - ok);
        }
    }
    for w in &worst {
        println!("wrong but ok: {w}");
    }
    for c in &clean {
        println!("not ok without mismatches: {c}");
    }
}
