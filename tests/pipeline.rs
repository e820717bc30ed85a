//! `waymark run` on synthetic and real sequences.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use waymark::estimators::Variant;
use waymark::pipeline::{solve_sequence, summarize, Features, RunOptions};
use waymark::research::synth::{scene, synthesize, write, SynthOptions};

fn waymark(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_waymark")).args(args).output().expect("runs")
}

fn synth_dir(name: &str, opts: &SynthOptions) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join(name);
    let s = scene(name, opts.frames, opts.seed).unwrap();
    write(&synthesize(&s, opts), &dir).unwrap();
    (tmp, dir)
}

/// Mean distance from each ground-truth camera to the model landmarks it sees.
fn mean_depth(seq: &waymark::io::sequence::Sequence) -> f64 {
    let (mut sum, mut n) = (0.0, 0);
    for (f, gt) in &seq.ground_truth {
        for o in seq.frame_observations(*f) {
            if let Some(waymark::model::Landmark::Point(p)) = seq.model.find(&o.id) {
                sum += gt.transform(&p.xyz).z;
                n += 1;
            }
        }
    }
    sum / n as f64
}

/// The check: on `synth hallway` (1 px) every frame is solved by
/// r_and_t_mod with median center error under 1 % of the mean landmark depth.
#[test]
fn synthetic_scenes_are_solved_every_frame() {
    for name in ["hallway", "outdoor", "box"] {
        let (_tmp, dir) = synth_dir(name, &SynthOptions::default());
        let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
        let opts = RunOptions { variants: vec![Variant::RAndTMod, Variant::RAndT], ..RunOptions::default() };
        let all = solve_sequence(&seq, &opts, &mut |_, _| {});
        let depth = mean_depth(&seq);
        for results in &all {
            let s = summarize(&seq, results);
            assert_eq!(
                s.solved,
                s.frames,
                "{name} {}: {:?}",
                s.variant,
                results.iter().map(|r| &r.result).filter(|r| r.is_err()).collect::<Vec<_>>()
            );
            let (med, _) = s.center_err.unwrap();
            assert!(med < 0.01 * depth, "{name} {}: median center error {med} vs depth {depth}", s.variant);
        }
    }
}

/// The printed summary and poses.json tell the same story.
#[test]
fn summary_agrees_with_poses_json_and_results_are_whole() {
    let (tmp, dir) = synth_dir("hallway", &SynthOptions::default());
    let res = tmp.path().join("res");
    let rrd = tmp.path().join("out.rrd");
    let out =
        waymark(&["run", dir.to_str().unwrap(), "--out", rrd.to_str().unwrap(), "--results", res.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let poses: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
    let poses = poses.as_array().unwrap();
    assert_eq!(poses.len(), 20, "10 frames x 2 variants");
    let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    for v in ["r_and_t", "r_and_t_mod"] {
        let mine: Vec<&serde_json::Value> = poses.iter().filter(|p| p["variant"] == v).collect();
        let ok = mine.iter().filter(|p| p["status"] == "ok").count();
        let suspect = mine.iter().filter(|p| p["status"].as_str().unwrap().starts_with("suspect: ")).count();
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            }
        };
        // errors against the truth over the ok frames
        let errs: Vec<f64> = mine
            .iter()
            .filter(|p| p["status"] == "ok")
            .map(|p| {
                let c: Vec<f64> = p["center"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
                let gt = seq.ground_truth[&(p["frame"].as_u64().unwrap() as usize)].center();
                ((c[0] - gt.x).powi(2) + (c[1] - gt.y).powi(2) + (c[2] - gt.z).powi(2)).sqrt()
            })
            .collect();
        let med = median(errs);
        let sigma0 = median(mine.iter().filter_map(|p| p["sigma0"].as_f64()).collect());
        let row = stdout.lines().find(|l| l.starts_with(&format!("{v} "))).expect("summary row");
        let cols: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(cols[1], format!("{ok}/10"), "{row}");
        assert_eq!(cols[2], suspect.to_string(), "{row}");
        assert_eq!(cols[3], (10 - ok - suspect).to_string(), "{row}");
        let printed: f64 = cols[4].parse().unwrap();
        assert!((printed - sigma0).abs() < 1e-3, "{v}: printed sigma0 {printed}, poses.json gives {sigma0}");
        let printed: f64 = cols[7].parse().unwrap();
        assert!((printed - med).abs() < 1e-4, "{v}: printed median {printed}, poses.json gives {med}");
        assert!(std::fs::read_to_string(res.join(format!("trajectory_{v}.tum"))).unwrap().lines().count() == 11);
    }
    // the ground truth in the same TUM layout: camera centers and camera-to-world rotations
    let gt_tum = std::fs::read_to_string(res.join("trajectory_ground_truth.tum")).unwrap();
    for line in gt_tum.lines().skip(1) {
        let v: Vec<f64> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();
        let gt = seq.ground_truth[&(v[0] as usize)];
        let q = gt.rotation.inverse();
        let c = gt.center();
        assert!((c - waymark::geometry::Vec3::new(v[1], v[2], v[3])).norm() < 1e-12, "{line}");
        assert!((q.i - v[4]).abs() + (q.j - v[5]).abs() + (q.k - v[6]).abs() + (q.w - v[7]).abs() < 1e-12, "{line}");
    }
    assert_eq!(gt_tum.lines().count(), 11);
    assert!(!std::fs::read_to_string(res.join("poses.json")).unwrap().contains("NaN"));
    let model: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("model.json")).unwrap()).unwrap();
    assert_eq!(model["points"].as_array().unwrap().len(), seq.model.points.len());
    assert!(std::fs::metadata(&rrd).unwrap().len() > 100_000, "the recording holds the images");
    assert!(!std::fs::read_dir(&res).unwrap().any(|e| e.unwrap().file_name().to_string_lossy().contains(".tmp")));
}

/// A frame that cannot be solved is reported as failed; the next frame
/// starts from the last good pose and is solved.
#[test]
fn a_failed_frame_is_reported_and_the_run_goes_on() {
    let (_tmp, dir) = synth_dir("hallway", &SynthOptions::default());
    let obs = dir.join("observations.csv");
    let text = std::fs::read_to_string(&obs).unwrap();
    let mut kept = 0;
    let filtered: Vec<&str> = text
        .lines()
        .filter(|l| {
            if !l.starts_with("4,") {
                return true;
            }
            kept += 1;
            kept <= 2
        })
        .collect();
    std::fs::write(&obs, filtered.join("\n") + "\n").unwrap();
    let out = waymark(&["run", dir.to_str().unwrap(), "--variants", "r_and_t_mod"]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("frame 4, r_and_t_mod: failed: too few correspondences"), "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).contains(" 9/10 "));
    // the library keeps the estimator's error value: matched by kind
    let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    let all = solve_sequence(
        &seq,
        &RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() },
        &mut |_, _| {},
    );
    assert_eq!(all[0][4].result.as_ref().err(), Some(&waymark::estimators::PoseError::TooFewCorrespondences { n: 2 }));
    assert!(all[0][5].ok_estimate().is_some(), "frame 5 starts from frame 3's pose and is solved");
}

/// `sequences/hallway` is what its documented command makes.
#[test]
fn shipped_hallway_is_rebuilt_by_its_command() {
    let (_tmp, dir) = synth_dir("hallway", &SynthOptions::default());
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway");
    for f in ["sequence.toml", "model.json", "observations.csv", "ground_truth.csv", "ground_truth_points.csv"] {
        assert_eq!(std::fs::read(dir.join(f)).unwrap(), std::fs::read(shipped.join(f)).unwrap(), "{f} differs");
    }
    assert_eq!(
        std::fs::read(dir.join("frames/0003.png")).unwrap(),
        std::fs::read(shipped.join("frames/0003.png")).unwrap()
    );
}

/// Mismatches are listed in ground_truth_outliers.csv, at the asked fraction.
#[test]
fn synthetic_outliers_are_listed() {
    let opts = SynthOptions { outliers: 0.2, ..SynthOptions::default() };
    let (_tmp, dir) = synth_dir("hallway", &opts);
    let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    let listed = std::fs::read_to_string(dir.join("ground_truth_outliers.csv")).unwrap().lines().count() - 1;
    let model_obs = seq.observations.iter().filter(|o| seq.model.find(&o.id).is_some()).count();
    let frac = listed as f64 / model_obs as f64;
    assert!((frac - 0.2).abs() < 0.03, "{listed} of {model_obs} model observations mismatched");
}

/// The worst absolute rotation error (deg) and center error over the
/// distance to the scene's centroid against the reference poses. (The
/// frame-to-frame rotation used before would cancel an error common to
/// every frame, such as a mirrored or rotated world.)
fn worst_absolute(seq: &waymark::io::sequence::Sequence, poses: &[(usize, waymark::geometry::Pose)]) -> (f64, f64) {
    let n = seq.model.points.len() as f64;
    let centroid = seq.model.points.iter().map(|p| p.xyz).sum::<waymark::geometry::Vec3>() / n;
    let (mut rot, mut ctr) = (0.0f64, 0.0f64);
    for (f, p) in poses {
        let g = seq.ground_truth[f];
        rot = rot.max(p.angle_to(&g).to_degrees());
        ctr = ctr.max((p.center() - g.center()).norm() / (g.center() - centroid).norm());
    }
    (rot, ctr)
}

/// The Model House: every frame solved, and `ok`, from points (r_and_t) and
/// from lines (r_and_t_mod), against the reference poses absolutely.
/// Measured: points 0.00028 degree and 0.0005 % of the distance at worst
/// (the reference cameras were computed from these very points), lines
/// 0.46 degree and 0.85 %; the bounds are 2-6 times those.
#[test]
fn model_house_is_solved_from_points_and_from_lines() {
    let Some(data) = common::dataset("vgg-model-house") else { return };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("house");
    waymark::io::oxford::import(&data, &dir, 1.0, 1).unwrap();
    let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    assert_eq!(seq.n_frames, 10);
    for (variant, features, rot_limit, ctr_limit) in
        [(Variant::RAndT, Features::Points, 0.001, 3e-5), (Variant::RAndTMod, Features::Lines, 1.5, 0.02)]
    {
        let opts = RunOptions { variants: vec![variant], features, ..RunOptions::default() };
        let all = solve_sequence(&seq, &opts, &mut |_, _| {});
        let poses: Vec<(usize, waymark::geometry::Pose)> =
            all[0].iter().filter_map(|r| r.ok_estimate().map(|e| (r.frame, e.pose))).collect();
        assert_eq!(poses.len(), 10, "{variant}: {:?}", all[0].iter().map(|r| r.status()).collect::<Vec<_>>());
        let (rot, ctr) = worst_absolute(&seq, &poses);
        eprintln!("{variant} {features:?}: worst {rot:.5} deg, {:.4} % of the distance", 100.0 * ctr);
        assert!(rot < rot_limit && ctr < ctr_limit, "{variant}: {rot} deg, {ctr} of the distance");
    }
}

/// With 30 % mismatches, the consensus variants solve every frame of the
/// hallway and outdoor sequences and flag the mismatches that
/// ground_truth_outliers.csv lists with precision and recall of at least 0.9.
#[test]
fn robust_variants_solve_sequences_with_mismatches() {
    for (name, seed) in [("hallway", 5), ("outdoor", 6)] {
        let opts = SynthOptions { outliers: 0.3, seed, ..SynthOptions::default() };
        let (tmp, dir) = synth_dir(name, &opts);
        let res = tmp.path().join("res");
        let out = waymark(&[
            "run",
            dir.to_str().unwrap(),
            "--variants",
            "med_r_and_t_mod,msac_mod,r_and_t_mod",
            "--results",
            res.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let poses: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
        let truth: std::collections::HashSet<(u64, String)> =
            std::fs::read_to_string(dir.join("ground_truth_outliers.csv"))
                .unwrap()
                .lines()
                .skip(1)
                .map(|l| {
                    let f: Vec<&str> = l.split(',').collect();
                    (f[0].parse().unwrap(), f[2].to_string())
                })
                .collect();
        let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
        let depth = mean_depth(&seq);
        for v in ["med_r_and_t_mod", "msac_mod"] {
            let (mut tp, mut fp, mut fn_) = (0, 0, 0);
            for p in poses.as_array().unwrap().iter().filter(|p| p["variant"] == v) {
                assert_eq!(p["status"], "ok", "{name} {v}: {p}");
                let f = p["frame"].as_u64().unwrap();
                let found: std::collections::HashSet<(u64, String)> =
                    p["outliers"].as_array().unwrap().iter().map(|i| (f, i.as_str().unwrap().to_string())).collect();
                let here: std::collections::HashSet<&(u64, String)> = truth.iter().filter(|t| t.0 == f).collect();
                tp += found.iter().filter(|x| here.contains(x)).count();
                fp += found.iter().filter(|x| !here.contains(x)).count();
                fn_ += here.iter().filter(|x| !found.contains(**x)).count();
                assert!(p["leverage"].as_object().unwrap().len() == p["n_obs"].as_u64().unwrap() as usize);
                let c: Vec<f64> = p["center"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
                let gt = seq.ground_truth[&(f as usize)].center();
                let err = ((c[0] - gt.x).powi(2) + (c[1] - gt.y).powi(2) + (c[2] - gt.z).powi(2)).sqrt();
                assert!(err < 0.01 * depth, "{name} {v} frame {f}: center error {err}");
            }
            let (prec, rec) = (tp as f64 / (tp + fp) as f64, tp as f64 / (tp + fn_) as f64);
            assert!(prec >= 0.9 && rec >= 0.9, "{name} {v}: precision {prec}, recall {rec}");
        }
    }
}

/// Issue 17's check: a hallway with half its observations mismatched and
/// no priors. The robust variants solve frame 0 with no initial estimate
/// (MSAC over the minimal solvers' hypotheses) and every later frame from
/// the motion prediction, with the minimal solvers' consensus as a second
/// opinion when the prediction's keeps fewer than half. MSAC solves every
/// frame within 1 % of the landmarks' depth (measured at most 0.15 units,
/// 0.9 %: the forward motion leaves the depth least fixed); every variant's
/// `ok` frame is that close, since a wrong frame must not be `ok` (seed 7's
/// frame 7 was, 1.4 units off with 10 of 43 inliers, before the second
/// opinion). Seeds 7 and 8: not the mismatched test's 5.
#[test]
fn half_mismatched_without_priors_is_solved_from_the_minimal_solvers() {
    let variants = [Variant::MsacMod, Variant::Msac, Variant::MedRAndTMod, Variant::TukeyMod];
    for seed in [7, 8] {
        let opts = SynthOptions { outliers: 0.5, seed, ..SynthOptions::default() };
        let (_tmp, dir) = synth_dir("hallway", &opts);
        let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
        assert!(seq.priors.is_empty());
        let depth = mean_depth(&seq);
        let all =
            solve_sequence(&seq, &RunOptions { variants: variants.to_vec(), ..RunOptions::default() }, &mut |_, _| {});
        for (v, results) in variants.iter().zip(&all) {
            assert_eq!(results[0].start_kind, waymark::frame::StartKind::Sampling, "seed {seed} {v}");
            for r in results {
                let err = r.result.as_ref().map(|e| (e.pose.center() - seq.ground_truth[&r.frame].center()).norm());
                let ok = r.result.as_ref().is_ok_and(|e| e.verdict.is_ok());
                if matches!(v, Variant::MsacMod | Variant::Msac) {
                    assert!(
                        ok,
                        "seed {seed} {v} frame {}: {:?}",
                        r.frame,
                        r.result.as_ref().map(|e| e.verdict.status())
                    );
                }
                if ok {
                    let err = err.unwrap();
                    assert!(err < 0.01 * depth, "seed {seed} {v} frame {}: ok at {err} (depth {depth})", r.frame);
                }
            }
        }
        // the thesis' start (`--start sampling`) solves frame 0 too, slower
        let thesis = RunOptions {
            variants: vec![Variant::MsacMod],
            start: waymark::pipeline::Start::Sampling,
            ..RunOptions::default()
        };
        let r = &solve_sequence(&seq, &thesis, &mut |_, _| {})[0][0];
        let e = r.result.as_ref().expect("frame 0 solved from the thesis' start");
        let err = (e.pose.center() - seq.ground_truth[&0].center()).norm();
        assert!(e.verdict.is_ok() && err < 0.01 * depth, "seed {seed}, --start sampling: {err}");
    }
}

/// Issue 5's Model House check: with 30 % of the points as the model and
/// `--extend batch --extend-with r_and_t`, at least 80 % of the held-out
/// points come back as new points seen in 3 or more frames, with median
/// error under 0.05 % of their distance from the cameras (measured 0.023 %;
/// the data are fixed, so about twice that leaves room for rounding only).
#[test]
fn model_house_held_out_points_are_located() {
    let Some(data) = common::dataset("vgg-model-house") else { return };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("house");
    waymark::io::oxford::import(&data, &dir, 0.3, 1).unwrap();
    let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    let opts = RunOptions { variants: vec![Variant::RAndT], features: Features::Points, ..RunOptions::default() };
    let all = solve_sequence(&seq, &opts, &mut |_, _| {});
    let ext = waymark::extension::extend_model(&seq, &all[0], &waymark::extension::ExtendOptions::default());
    let centers: Vec<_> = seq.ground_truth.values().map(|p| p.center()).collect();
    let mut rel = Vec::new();
    for (id, truth) in &seq.ground_truth_points {
        let Some(p) = ext.model.points.iter().find(|p| &p.id == id && p.status == waymark::model::Status::New) else {
            continue;
        };
        if p.n_views < 3 {
            continue;
        }
        let dist = centers.iter().map(|c| (truth - c).norm()).sum::<f64>() / centers.len() as f64;
        rel.push((p.xyz - truth).norm() / dist);
        assert!(p.cov.is_some() && p.angle_deg.unwrap() > 0.0);
    }
    let frac = rel.len() as f64 / seq.ground_truth_points.len() as f64;
    rel.sort_by(f64::total_cmp);
    let median = rel[rel.len() / 2];
    assert!(frac >= 0.8, "{} of {} held-out points located from 3+ frames", rel.len(), seq.ground_truth_points.len());
    // measured: a median of 0.023 % of the distance
    assert!(median < 0.0005, "median error {median} of the distance");
}

/// `--extend` writes new points with status, cov, n_views and angle into model.json.
#[test]
fn extension_reaches_model_json() {
    let (tmp, dir) = synth_dir("hallway", &SynthOptions::default());
    let res = tmp.path().join("res");
    // sequential mode keeps every track's views from batch to batch: all
    // 12 tracks come in, as in batch mode
    let seq_out = waymark(&["run", dir.to_str().unwrap(), "--variants", "r_and_t_mod", "--extend", "sequential:3"]);
    let text = String::from_utf8_lossy(&seq_out.stdout);
    assert!(seq_out.status.success() && text.contains("12 new points, 0 refined, 0 tracks left out"), "{text}");
    let out = waymark(&[
        "run",
        dir.to_str().unwrap(),
        "--variants",
        "r_and_t_mod",
        "--extend",
        "batch",
        "--results",
        res.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let model: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("model.json")).unwrap()).unwrap();
    let new: Vec<&serde_json::Value> =
        model["points"].as_array().unwrap().iter().filter(|p| p["status"] == "new").collect();
    assert_eq!(new.len(), 12, "the hallway's 12 tracks");
    for p in new {
        assert_eq!(p["cov"].as_array().unwrap().len(), 9);
        assert!(p["n_views"].as_u64().unwrap() >= 2 && p["angle_deg"].as_f64().unwrap() > 0.0);
    }
    let bad = waymark(&[
        "run",
        dir.to_str().unwrap(),
        "--variants",
        "r_and_t_mod",
        "--extend",
        "batch",
        "--extend-with",
        "r_and_t",
    ]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("not one of --variants"));
}

/// Section 5.2's small-field rule stops holding on the Model House (about
/// 60 degrees across): a 20,20 px principal point error moves the camera by
/// 0.5-2 % of its distance to the landmarks (the hallway at 24 degrees: 0.1
/// %), and turns it by 10-30 % less than the first-order atan(28.3 px / f).
#[test]
fn model_house_sensitivity_is_past_the_small_field_limit() {
    use waymark::research::sensitivity::{run as sensitivity, Setting};
    let Some(data) = common::dataset("vgg-model-house") else { return };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("house");
    waymark::io::oxford::import(&data, &dir, 1.0, 1).unwrap();
    let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    let opts = RunOptions { variants: vec![Variant::RAndT], features: Features::Points, ..RunOptions::default() };
    let run = sensitivity(&seq, &opts, &[Setting::Center { dx: 20.0, dy: 20.0 }], &mut || {});
    let ch = run.changes();
    assert_eq!(ch.len(), 10);
    let f = seq.camera_for(0).focal();
    let first_order = (20f64.hypot(20.0) / f).atan().to_degrees();
    for c in &ch {
        assert!(c.center_shift_rel > 0.004 && c.center_shift_rel < 0.03, "{c:?}");
        let less = 1.0 - c.rot_change_deg / first_order;
        assert!(less > 0.05 && less < 0.35, "frame {}: {} deg against {first_order}", c.frame, c.rot_change_deg);
    }
}

/// The extension built frame by frame (as the recording shows it growing)
/// is, at every step, the extension of the frames so far: the same model
/// to the bit as `extend_model` over that prefix, in batch and sequential
/// mode, whatever was cached from the steps before.
#[test]
fn the_incremental_extension_equals_the_batch_one_at_every_step() {
    let seq =
        waymark::io::sequence::read_sequence(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway")).unwrap();
    let all = solve_sequence(
        &seq,
        &RunOptions { variants: vec![Variant::RAndTMod], ..RunOptions::default() },
        &mut |_, _| {},
    );
    for mode in [waymark::extension::ExtendMode::Batch, waymark::extension::ExtendMode::Sequential(3)] {
        let eo = waymark::extension::ExtendOptions { mode, ..Default::default() };
        let mut b = waymark::extension::ExtensionBuilder::new(&seq, &eo);
        let mut added = 0;
        for end in [1, 2, 4, 7, 9] {
            b.add(&seq, &all[0][added..=end]);
            added = end + 1;
            let inc = b.extension();
            let whole = waymark::extension::extend_model(&seq, &all[0][..=end], &eo);
            assert_eq!(inc.model, whole.model, "{mode:?} up to frame {end}");
            assert_eq!(inc.rejected, whole.rejected, "{mode:?} up to frame {end}");
        }
        if mode == waymark::extension::ExtendMode::Batch {
            // (the shipped hallway's 12 tracks all become points in batch mode)
            assert_eq!(b.extension().count(waymark::model::Status::New), 12);
        }
    }
}

/// `--jobs`: the variants (each through all frames on its own) and an LMedS
/// variant's subsets run in parallel, with the same results as one thread:
/// a hallway with 30 % mismatches (so that the robust variants work), four
/// variants, poses and covariances equal to the bit, verdicts the same.
#[test]
fn results_are_the_same_whatever_the_jobs() {
    let (_tmp, dir) = synth_dir("hallway", &SynthOptions { outliers: 0.3, seed: 5, ..SynthOptions::default() });
    let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    // and with a prior for every frame (the truth, 1 degree and 0.3 ft),
    // where a variant's frames are solved in parallel too, one variant or four
    let mut with_priors = seq.clone();
    for (f, gt) in &seq.ground_truth {
        with_priors.priors.insert(
            *f,
            waymark::io::sequence::PriorRecord { pose: *gt, sigma_rot_deg: [1.0; 3], sigma_center: [0.3; 3] },
        );
    }
    let four = vec![Variant::RAndTMod, Variant::MedRAndTMod, Variant::MsacMod, Variant::TukeyMod];
    for (seq, variants) in [(&seq, four.clone()), (&with_priors, four), (&with_priors, vec![Variant::MsacMod])] {
        same_whatever_the_jobs(seq, &variants);
    }
}

fn same_whatever_the_jobs(seq: &waymark::io::sequence::Sequence, variants: &[Variant]) {
    let solve = |jobs: usize| {
        solve_sequence(seq, &RunOptions { variants: variants.to_vec(), jobs, ..RunOptions::default() }, &mut |_, _| {})
    };
    let one = solve(1);
    for jobs in [2, 0] {
        let many = solve(jobs);
        for (a, b) in one.iter().flatten().zip(many.iter().flatten()) {
            assert_eq!((a.frame, a.variant), (b.frame, b.variant));
            match (&a.result, &b.result) {
                (Ok(x), Ok(y)) => {
                    assert_eq!(
                        (x.pose, x.covariance),
                        (y.pose, y.covariance),
                        "jobs {jobs}, frame {}, {}",
                        a.frame,
                        a.variant
                    );
                    assert_eq!(x.verdict.status(), y.verdict.status());
                }
                (Err(x), Err(y)) => assert_eq!(x.to_string(), y.to_string()),
                _ => panic!("jobs {jobs}, frame {}, {}: one failed, the other did not", a.frame, a.variant),
            }
        }
    }
}

/// Watches how many observations the sequence holds at each frame.
struct Held(usize, usize);
impl waymark::pipeline::Observer for Held {
    fn frame(
        &mut self,
        seq: &waymark::io::sequence::Sequence,
        _f: usize,
        _r: &[waymark::pipeline::FrameResult],
    ) -> waymark::Result<()> {
        self.0 = self.0.max(seq.observations.len());
        self.1 += 1;
        Ok(())
    }
}

/// `poses.json` without the timings (which differ run to run).
fn poses_without_times(dir: &Path) -> Vec<serde_json::Value> {
    let mut v: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(dir.join("poses.json")).unwrap()).unwrap();
    for r in &mut v {
        r.as_object_mut().unwrap().remove("time_ms");
    }
    v
}

/// A streamed run (observations read 32 frames at a time, no frame kept)
/// gives what the in-memory run gives: the same poses.json (to the bit,
/// timings aside), trajectories, model and summaries, with sequential
/// extension; and it holds no more than a window of observations. The
/// same with observations.csv shuffled (rows out of frame order), which
/// the index reads back in order. 300 frames: ten windows.
#[test]
fn a_streamed_run_equals_the_in_memory_one_and_holds_a_window() {
    use waymark::pipeline::{run_sequence, Keep, NoObserver, PipelineOptions};
    let opts = SynthOptions { frames: 300, seed: 4, render: false, ..SynthOptions::default() };
    let (tmp, dir) = synth_dir("hallway", &opts);
    let popts = PipelineOptions {
        run: RunOptions { variants: vec![Variant::RAndTMod, Variant::MsacMod], ..PipelineOptions::default().run },
        extend: Some(waymark::extension::ExtendMode::Sequential(10)),
        ..PipelineOptions::default()
    };
    // rows out of frame order: reversed, header first
    let shuffled = tmp.path().join("shuffled");
    std::fs::create_dir_all(&shuffled).unwrap();
    for e in std::fs::read_dir(&dir).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), shuffled.join(e.file_name())).unwrap();
    }
    let text = std::fs::read_to_string(dir.join("observations.csv")).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[1..].reverse();
    std::fs::write(shuffled.join("observations.csv"), lines.join("\n") + "\n").unwrap();

    for src in [&dir, &shuffled] {
        // (the in-memory run of the same folder: within a frame, rows keep the file's order)
        let mut seq = waymark::io::sequence::read_sequence(src).unwrap();
        let whole = run_sequence(&mut seq, &popts, &mut NoObserver).unwrap();
        let mem_dir = tmp.path().join(format!("in_memory_{}", src.file_name().unwrap().to_string_lossy()));
        whole.write_results(&mem_dir).unwrap();
        let total = seq.observations.len();
        let mut open = waymark::io::sequence::open_sequence(src).unwrap();
        assert!(open.observations.is_empty(), "opened, nothing is loaded yet");
        assert_eq!(open.n_frames, 300);
        let out = tmp.path().join(format!("streamed_{}", src.file_name().unwrap().to_string_lossy()));
        let mut held = Held(0, 0);
        let stream = PipelineOptions { keep: Keep::Stream { results: Some(out.clone()) }, ..popts.clone() };
        let streamed = run_sequence(&mut open, &stream, &mut held).unwrap();
        assert_eq!(held.1, 300);
        // a window is 32 of the 300 frames: the observer sees exactly the
        // largest window's rows at once (not two windows, not the sequence)
        let mut per_window = vec![0usize; 300usize.div_ceil(32)];
        for o in &seq.observations {
            per_window[o.frame / 32] += 1;
        }
        let largest = *per_window.iter().max().unwrap();
        assert_eq!(held.0, largest, "held {} of {total} observations at once", held.0);
        assert!(largest * 8 < total, "a window of {largest} rows is not a window of {total}");
        assert!(streamed.results.iter().all(|v| v.is_empty()), "a streamed run keeps no frame");
        assert!(poses_without_times(&out) == poses_without_times(&mem_dir), "poses.json from {}", src.display());
        for f in ["model.json", "trajectory_r_and_t_mod.tum", "trajectory_msac_mod.tum", "trajectory_ground_truth.tum"]
        {
            let same = std::fs::read(out.join(f)).unwrap() == std::fs::read(mem_dir.join(f)).unwrap();
            assert!(same, "{f} from {}", src.display());
        }
        for (a, b) in streamed.summaries.iter().zip(&whole.summaries) {
            assert_eq!((a.ok, a.suspect, a.failed), (b.ok, b.suspect, b.failed));
            assert_eq!(a.rot_err_deg, b.rot_err_deg);
            assert_eq!(a.center_err, b.center_err);
            assert_eq!(a.median_sigma0, b.median_sigma0);
        }
        let (xa, xb) = (streamed.extension.as_ref().unwrap(), whole.extension.as_ref().unwrap());
        assert_eq!(xa.extension.model, xb.extension.model);
        assert_eq!(xa.mean_error, xb.mean_error);
        assert!(streamed.write_results(&out).is_err(), "a streamed report has nothing to write");
        // one thread: the variants frame by frame, the same numbers
        let out1 = out.with_extension("jobs1");
        let one = PipelineOptions {
            run: RunOptions { jobs: 1, ..popts.run.clone() },
            keep: Keep::Stream { results: Some(out1.clone()) },
            ..popts.clone()
        };
        let mut open = waymark::io::sequence::open_sequence(src).unwrap();
        run_sequence(&mut open, &one, &mut NoObserver).unwrap();
        assert!(poses_without_times(&out1) == poses_without_times(&mem_dir), "--jobs 1, {}", src.display());
    }
}
