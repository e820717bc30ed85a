//! The image front end on rendered frames: the synthetic truth says where
//! every landmark is, so matches and poses can be checked.

mod common;

use std::path::PathBuf;
use waymark::estimators::Variant;
use waymark::frontend::{FrameReport, FrontendOptions, Measure, Undistort};
use waymark::io::sequence::{read_sequence, PriorRecord, Sequence};
use waymark::model::Landmark;
use waymark::pipeline::{solve_sequence, RunOptions};
use waymark::research::synth::{scene, synthesize, write, SynthOptions};

/// The front end with the tracking it needs (the pipeline's predictor and
/// its own variant), as `waymark features` runs it.
fn frontend(seq: &Sequence, o: &FrontendOptions, _: &mut dyn FnMut(&FrameReport)) -> Vec<FrameReport> {
    waymark::pipeline::run_frontend(seq, o, &mut waymark::pipeline::NoObserver).unwrap()
}

/// A synthetic sequence with frames, read back without its observations
/// and with frame 0's true pose as a prior (1 degree, `center_sigma`).
fn frames_only(name: &str, frames: usize, center_sigma: f64) -> (tempfile::TempDir, PathBuf, Sequence) {
    frames_only_with(name, &SynthOptions { frames, ..SynthOptions::default() }, center_sigma)
}

fn frames_only_with(name: &str, opts: &SynthOptions, center_sigma: f64) -> (tempfile::TempDir, PathBuf, Sequence) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join(name);
    let s = scene(name, opts.frames, opts.seed).unwrap();
    write(&synthesize(&s, opts), &dir).unwrap();
    std::fs::remove_file(dir.join("observations.csv")).unwrap();
    let mut seq = read_sequence(&dir).unwrap();
    assert!(seq.observations.is_empty());
    let gt = seq.ground_truth[&0];
    seq.priors.insert(0, PriorRecord { pose: gt, sigma_rot_deg: [1.0; 3], sigma_center: [center_sigma; 3] });
    (tmp, dir, seq)
}

/// The mean depth of the model points in front of frame `f`'s true camera.
fn mean_depth(seq: &Sequence, f: usize) -> f64 {
    let gt = seq.ground_truth[&f];
    let d: Vec<f64> = seq.model.points.iter().map(|p| gt.transform(&p.xyz).z).filter(|z| *z > 0.0).collect();
    d.iter().sum::<f64>() / d.len() as f64
}

/// (correct, wrong) matches against the truth: a point within 3 px (3
/// sigma of the sequences' 1 px) of its landmark's true projection, a
/// segment with both ends within 3 px of its model line's true projection.
/// A wrong match is to another landmark: neighbouring features are 5 px
/// apart or more. Through a lens, a point is compared in the frame as taken
/// (the true projection distorted), a segment's ends undistorted against
/// the line's pinhole image.
fn score(seq: &Sequence, reps: &[FrameReport]) -> (usize, usize) {
    let (mut good, mut bad) = (0, 0);
    for r in reps {
        let (k, truth, lens) = (seq.camera_for(r.frame), seq.ground_truth[&r.frame], seq.lens_for(r.frame));
        for (lm, _, uv) in &r.matched {
            let Some(Landmark::Point(p)) = seq.model.find(lm) else { continue };
            let t = k.project_through(&lens, &truth.transform(&p.xyz)).unwrap();
            if (t - uv).norm() < 3.0 {
                good += 1;
            } else {
                bad += 1;
            }
        }
        for (lm, s) in &r.matched_lines {
            let Some(Landmark::Line(l)) = seq.model.find(lm) else { continue };
            let (a, b) = (k.project(&truth.transform(&l.a)).unwrap(), k.project(&truth.transform(&l.b)).unwrap());
            let line = waymark::geometry::Segment::new(a, b).line().unwrap();
            let (Some((sa, _)), Some((sb, _))) = (k.undistort_pixel(&lens, &s.a), k.undistort_pixel(&lens, &s.b))
            else {
                bad += 1;
                continue;
            };
            if line.distance(&sa).abs() < 3.0 && line.distance(&sb).abs() < 3.0 {
                good += 1;
            } else {
                bad += 1;
            }
        }
    }
    (good, bad)
}

/// The front end's observations solved by `med_r_and_t_mod`: per frame the
/// center error over the mean depth of the model landmarks it matched.
fn solve(seq: &Sequence, reps: &[FrameReport]) -> Vec<Option<f64>> {
    let mut s = seq.clone();
    s.observations = reps.iter().flat_map(|r| r.observations.clone()).collect();
    let opts = RunOptions { variants: vec![Variant::MedRAndTMod], ..RunOptions::default() };
    let all = solve_sequence(&s, &opts, &mut |_, _| {});
    all[0]
        .iter()
        .map(|r| {
            let e = r.result.as_ref().ok()?;
            let gt = seq.ground_truth[&r.frame];
            let depths: Vec<f64> = r.problem.points.iter().map(|p| gt.transform(&p.xyz).z).collect();
            let depth = depths.iter().sum::<f64>() / depths.len().max(1) as f64;
            Some((e.pose.center() - gt.center()).norm() / depth)
        })
        .collect()
}

/// The hallway's 10 rendered frames with no observations, frame 0's pose
/// given to 1 degree and 0.5 ft: every frame is matched and solved by
/// med_r_and_t_mod with the center within 0.5 % of the depth (measured: at
/// most 0.33 %; rendered frames, so only the code moves it), at least 97 % of the matches are right (measured: 500 of
/// 505, 99 %), and the unmodeled tracks become observations of their own.
#[test]
fn hallway_frames_alone_are_matched_and_solved() {
    let (_tmp, _dir, seq) = frames_only("hallway", 10, 0.5);
    let reps = frontend(&seq, &FrontendOptions::default(), &mut |_| {});
    assert!(reps.iter().all(|r| r.failure.is_none()), "{:?}", reps.iter().map(|r| &r.failure).collect::<Vec<_>>());
    let (good, bad) = score(&seq, &reps);
    eprintln!("hallway: {good} right, {bad} wrong matches");
    assert!(good as f64 >= 0.97 * (good + bad) as f64 && good > 400, "{good} right, {bad} wrong");
    let errs = solve(&seq, &reps);
    eprintln!("hallway center errors over depth: {errs:.4?}");
    assert!(errs.iter().all(|e| e.is_some_and(|e| e < 0.005)), "{errs:?}");
    let tracks = reps.iter().flat_map(|r| &r.observations).filter(|o| o.id.starts_with('c')).count();
    assert!(tracks > 100, "{tracks} unmodeled track observations");
}

/// The hallway rendered through the lens (k1 -0.25, k2 0.08, p1
/// 0.001, p2 -0.0005: up to 9 px at the corners), frames only, both ways of
/// undistorting: every frame solved with the center within 0.5 % of the
/// depth, and the matches as right as on the undistorted frames (at most 1
/// point lower in percent, and at least 95 % as many right ones).
#[test]
fn distorted_hallway_frames_alone_are_matched_and_solved() {
    let (_t0, _d0, plain) = frames_only("hallway", 10, 0.5);
    let (good0, bad0) = score(&plain, &frontend(&plain, &FrontendOptions::default(), &mut |_| {}));
    let lens = Some("k1=-0.25,k2=0.08,p1=0.001,p2=-0.0005".to_string());
    let (_tmp, _dir, seq) =
        frames_only_with("hallway", &SynthOptions { distortion: lens, ..SynthOptions::default() }, 0.5);
    assert!(!seq.lens.is_pinhole());
    for undistort in [Undistort::Features, Undistort::Image] {
        let t = std::time::Instant::now();
        let reps = frontend(&seq, &FrontendOptions { undistort, ..FrontendOptions::default() }, &mut |_| {});
        let ms = t.elapsed().as_secs_f64() * 1e3;
        assert!(
            reps.iter().all(|r| r.failure.is_none()),
            "{undistort:?}: {:?}",
            reps.iter().map(|r| &r.failure).collect::<Vec<_>>()
        );
        let (good, bad) = score(&seq, &reps);
        let errs = solve(&seq, &reps);
        eprintln!(
            "distorted hallway, {undistort:?}: {good} right, {bad} wrong (undistorted frames: {good0}, {bad0}); \
             center errors over depth {errs:.4?}; {ms:.0} ms"
        );
        let frac = |g: usize, b: usize| g as f64 / (g + b).max(1) as f64;
        assert!(
            frac(good, bad) >= frac(good0, bad0) - 0.01,
            "{undistort:?}: {good} right, {bad} wrong against {good0}, {bad0}"
        );
        assert!(good as f64 >= 0.95 * good0 as f64, "{undistort:?}: {good} right against {good0}");
        assert!(errs.iter().all(|e| e.is_some_and(|e| e < 0.005)), "{undistort:?}: {errs:?}");
    }
}

/// The box (256 x 242 pixels, a 190 px object): every frame is matched and
/// solved, at least 95 % of the matches are right (measured: 173 of 181,
/// 95.6 %, since the features' sigma became 2 px; 97 % at 1.5 px), and the
/// centers stay within 2 % of the depth (measured: median 0.9 %, worst 1.3 %; the same
/// scene's given observations at 1 px put them about 2 % off, its poses
/// being weakly conditioned).
#[test]
fn box_frames_alone_are_matched_and_solved() {
    let (_tmp, _dir, seq) = frames_only("box", 8, 10.0);
    let reps = frontend(&seq, &FrontendOptions::default(), &mut |_| {});
    assert!(reps.iter().all(|r| r.failure.is_none()), "{:?}", reps.iter().map(|r| &r.failure).collect::<Vec<_>>());
    let (good, bad) = score(&seq, &reps);
    eprintln!("box: {good} right, {bad} wrong matches");
    assert!(good as f64 >= 0.95 * (good + bad) as f64 && good > 100, "{good} right, {bad} wrong");
    let errs = solve(&seq, &reps);
    eprintln!("box center errors over depth: {errs:.4?}");
    assert!(errs.iter().all(|e| e.is_some_and(|e| e < 0.02)), "{errs:?}");
}

/// A blank frame and a frame of another scene are reported as failed, and
/// the frames after them are matched again.
#[test]
fn blank_and_foreign_frames_fail_and_tracking_recovers() {
    let (_tmp, dir, seq) = frames_only("hallway", 10, 0.5);
    let frames = dir.join("frames");
    let blank = image::GrayImage::from_pixel(512, 512, image::Luma([128u8]));
    blank.save(frames.join("0004.png")).unwrap();
    // frame 6: the outdoor scene's first frame, the same size
    let out = scene("outdoor", 1, 2).unwrap();
    let s = synthesize(&out, &SynthOptions { frames: 1, ..SynthOptions::default() });
    s.images[0].save(frames.join("0006.png")).unwrap();
    let reps = frontend(&seq, &FrontendOptions::default(), &mut |_| {});
    let failed: Vec<usize> = reps.iter().filter(|r| r.failure.is_some()).map(|r| r.frame).collect();
    eprintln!("{:?}", reps.iter().map(|r| (r.frame, r.failure.clone())).collect::<Vec<_>>());
    assert_eq!(failed, vec![4, 6]);
    assert!(reps[4].failure.as_deref().unwrap().contains("blank"));
    let (good, bad) = score(&seq, &reps);
    assert!(good as f64 >= 0.95 * (good + bad) as f64, "{good} right, {bad} wrong");
}

/// `waymark features` writes the front end's observations in the sequence
/// format, and `waymark run` picks the front end when observations.csv is absent.
#[test]
fn features_command_and_run_auto_mode() {
    let (_tmp, dir, seq) = frames_only("hallway", 4, 0.5);
    waymark::io::sequence::write_sequence(&seq, &dir, true).unwrap();
    assert!(!dir.join("observations.csv").exists());
    let csv = dir.join("found.csv");
    let bin = env!("CARGO_BIN_EXE_waymark");
    let out = std::process::Command::new(bin)
        .args(["features", dir.to_str().unwrap(), "--out", csv.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    // the front end's features carry their own sigma (1.5 px over the sequence's 1)
    assert_eq!(text.lines().next(), Some("frame,kind,id,u,v,u2,v2,sigma"));
    assert!(text.lines().filter(|l| l.contains(",line,")).count() > 50);
    // the same rows as the sequence's own observations read back cleanly
    std::fs::copy(&csv, dir.join("observations.csv")).unwrap();
    let back = read_sequence(&dir).unwrap();
    assert!(back.observations.len() > 100);
    std::fs::remove_file(dir.join("observations.csv")).unwrap();
    let out = std::process::Command::new(bin).args(["run", dir.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("front end: 4/4 frames matched") && stdout.contains("med_r_and_t_mod"),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!stdout.contains("segments detected in"), "{stdout}");
    // the tracking mode says how many frames detected: on the hallway's 40
    // frames (0.55 ft apart) a few (3 measured; under a quarter asked)
    let (_tmp40, dir40, seq40) = frames_only("hallway", 40, 0.5);
    waymark::io::sequence::write_sequence(&seq40, &dir40, true).unwrap();
    let out = std::process::Command::new(bin)
        .args(["run", dir40.to_str().unwrap(), "--detect", "when-short", "--variants", "med_r_and_t_mod"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let detected: Option<usize> = stdout.lines().find_map(|l| {
        l.trim()
            .strip_prefix("segments detected in ")?
            .strip_suffix(" of 40 frames, followed in the others")?
            .parse()
            .ok()
    });
    eprintln!("tracking mode over the CLI: segments detected in {detected:?} of 40 frames");
    assert!(detected.is_some_and(|n| (1..=10).contains(&n)), "{stdout}");
}

/// The Model House with no observations, a model of 30 % of its points and
/// all its lines, and frame 0's reference pose as a prior (1 degree, 0.1):
/// all 10 frames are solved, those whose verdict is `ok` (at least 8)
/// within ROT_LIMIT_DEG of the reference pose, and model extension triangulates the
/// front end's tracks into new points, a hundred or more of them within 1 %
/// of a held-out reference point.
/// Measured: 0.43-1.08 degrees from the reference on the nine `ok`
/// frames (0.43 already at frame 0: our corners are not the reference's
/// Harris corners), 2.0 on the last, which is `suspect` (sigma0 1.30).
const ROT_LIMIT_DEG: f64 = 1.25;

/// The Model House imported with 30 % of its points and all its lines, its
/// observations removed, frame 0's reference pose as a prior (1 degree, 0.1).
fn house_frames_only(data: &std::path::Path) -> (tempfile::TempDir, Sequence) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("house");
    waymark::io::oxford::import_with(data, &dir, 0.3, 1.0, 1).unwrap();
    std::fs::remove_file(dir.join("observations.csv")).unwrap();
    let mut seq = read_sequence(&dir).unwrap();
    let gt = seq.ground_truth[&0];
    seq.priors.insert(0, PriorRecord { pose: gt, sigma_rot_deg: [1.0; 3], sigma_center: [0.1; 3] });
    (tmp, seq)
}

#[test]
fn model_house_frames_alone_are_solved_and_extended() {
    let Some(data) = common::dataset("vgg-model-house") else { return };
    let (_tmp, seq) = house_frames_only(&data);
    assert_eq!(seq.model.lines.len(), 30);
    let reps = frontend(&seq, &FrontendOptions::default(), &mut |_| {});
    assert!(reps.iter().all(|r| r.failure.is_none()), "{:?}", reps.iter().map(|r| &r.failure).collect::<Vec<_>>());
    let mut s = seq.clone();
    s.observations = reps.iter().flat_map(|r| r.observations.clone()).collect();
    let opts = RunOptions { variants: vec![Variant::MedRAndTMod], ..RunOptions::default() };
    let all = solve_sequence(&s, &opts, &mut |_, _| {});
    let poses: Vec<_> = all[0].iter().map(|r| r.result.as_ref().expect("solved").pose).collect();
    // against the reference poses absolutely (a frame-to-frame metric would
    // cancel an error common to every frame)
    let abs: Vec<f64> = poses.iter().enumerate().map(|(f, p)| p.angle_to(&seq.ground_truth[&f]).to_degrees()).collect();
    let statuses: Vec<String> = all[0].iter().map(|r| r.status()).collect();
    eprintln!("rotation errors against the reference: {abs:.3?}; {statuses:?}");
    let ok: Vec<usize> = (0..abs.len()).filter(|f| all[0][*f].class() == waymark::pipeline::VerdictClass::Ok).collect();
    assert!(ok.len() >= 8, "{statuses:?}");
    // every frame is within the limit or not ok: a wrong pose is never labelled right
    assert!(ok.iter().all(|f| abs[*f] < ROT_LIMIT_DEG), "{abs:?}");
    let ext = waymark::extension::extend_model(&s, &all[0], &waymark::extension::ExtendOptions::default());
    let new: Vec<_> = ext.model.points.iter().filter(|p| p.status == waymark::model::Status::New).collect();
    // a track is one of the held-out points when it lands within 1 % of the distance of one
    let c0 = seq.ground_truth[&0].center();
    let near = new
        .iter()
        .filter(|p| {
            let d = seq.ground_truth_points.values().map(|g| (g - p.xyz).norm()).fold(f64::INFINITY, f64::min);
            d < 0.01 * (p.xyz - c0).norm()
        })
        .count();
    eprintln!("{} new points, {near} within 1 % of a held-out reference point", new.len());
    // (measured: 449 new points, 214 of them within 1 %: our corners are not
    // the reference's Harris corners, so many tracks are other points)
    assert!(new.len() >= 200 && near >= 100, "{} new, {near} near", new.len());
}

/// The first frame's correspondences instead of a prior: with
/// `observations.csv` holding frame 0 only and `--frontend on`, the front
/// end solves frame 0 from them (no initial estimate) and finds the rest.
#[test]
fn first_frame_observations_start_the_front_end() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("hallway");
    let s = scene("hallway", 6, 1).unwrap();
    write(&synthesize(&s, &SynthOptions { frames: 6, ..SynthOptions::default() }), &dir).unwrap();
    let obs = std::fs::read_to_string(dir.join("observations.csv")).unwrap();
    let first: String =
        obs.lines().filter(|l| l.starts_with("frame,") || l.starts_with("0,")).map(|l| format!("{l}\n")).collect();
    std::fs::write(dir.join("observations.csv"), first).unwrap();
    let bin = env!("CARGO_BIN_EXE_waymark");
    let res = tmp.path().join("res");
    let out = std::process::Command::new(bin)
        .args(["run", dir.to_str().unwrap(), "--frontend", "on", "--variants", "med_r_and_t_mod"])
        .args(["--results", res.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("front end: 6/6 frames matched"), "{stdout}");
    // and the solver's poses: every frame ok, the centers within 0.5 % of
    // the depth (measured: at most 0.26 %, so twice that; a frame solved
    // from a wrong match set lands percents off)
    let seq = read_sequence(&dir).unwrap();
    let poses: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
    let mut worst = 0.0f64;
    for p in poses.as_array().unwrap() {
        assert_eq!(p["status"], "ok", "{p}");
        let f = p["frame"].as_u64().unwrap() as usize;
        let c: Vec<f64> = p["center"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let gt = seq.ground_truth[&f];
        let err = (waymark::geometry::Vec3::new(c[0], c[1], c[2]) - gt.center()).norm();
        worst = worst.max(err / mean_depth(&seq, f));
    }
    eprintln!("first-frame start: worst center error {:.4} % of the depth", 100.0 * worst);
    assert_eq!(poses.as_array().unwrap().len(), 6);
    assert!(worst < 0.005, "worst center error {:.3} % of the depth", 100.0 * worst);
    // without --frontend on, frames 1-5 have nothing to solve from
    let out = std::process::Command::new(bin).args(["run", dir.to_str().unwrap()]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("frame 1, r_and_t: failed"));
}

/// The forced-scalar switch: the whole front end with `WAYMARK_NO_SIMD=1`
/// finds the same observations as with the AVX2/FMA kernels (the filters
/// and corner response are equal to the bit; the LK differs by about 1e-5
/// px per solve, so positions are compared to 1e-3 px, and a threshold
/// decision may flip for a feature or two).
#[test]
fn the_front_end_is_the_same_without_simd() {
    let (_tmp, dir, seq) = frames_only("hallway", 5, 0.5);
    waymark::io::sequence::write_sequence(&seq, &dir, true).unwrap();
    let bin = env!("CARGO_BIN_EXE_waymark");
    let mut found = Vec::new();
    for scalar in [false, true] {
        let csv = dir.join(format!("found_{scalar}.csv"));
        let mut cmd = std::process::Command::new(bin);
        cmd.args(["features", dir.to_str().unwrap(), "--out", csv.to_str().unwrap()]);
        if scalar {
            cmd.env("WAYMARK_NO_SIMD", "1");
        } else {
            cmd.env_remove("WAYMARK_NO_SIMD");
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = std::fs::read_to_string(&csv).unwrap();
        let rows: Vec<Vec<String>> = text.lines().skip(1).map(|l| l.split(',').map(String::from).collect()).collect();
        found.push(rows);
    }
    // The two paths sum in different orders (eight lanes against one), so
    // a decision at a threshold (the forward-backward distance, a gate) may
    // flip for a feature or two; measured: 1 of 942 on this scene (and the
    // front end's own track ids, `c<n>` and `s<n>`, renumbered after it).
    // Each row of one path must have a row of the other in its frame, of its
    // kind, with every coordinate within 1e-3 px and the same id (or both a
    // track id); at most 1 % of either's rows may lack one.
    assert!(found[0].len() > 200);
    let track_id = |id: &str| {
        id.len() > 1 && (id.starts_with('c') || id.starts_with('s')) && id[1..].bytes().all(|b| b.is_ascii_digit())
    };
    let coords = |r: &Vec<String>| -> Vec<f64> { r[3..].iter().filter_map(|x| x.parse::<f64>().ok()).collect() };
    let unmatched = |from: &Vec<Vec<String>>, to: &Vec<Vec<String>>| {
        from.iter()
            .filter(|a| {
                let ca = coords(a);
                !to.iter().any(|b| {
                    a[..2] == b[..2]
                        && (a[2] == b[2] || (track_id(&a[2]) && track_id(&b[2])))
                        && coords(b).len() == ca.len()
                        && coords(b).iter().zip(&ca).all(|(x, y)| (x - y).abs() <= 1e-3)
                })
            })
            .count()
    };
    let own = unmatched(&found[0], &found[1]).max(unmatched(&found[1], &found[0]));
    eprintln!(
        "SIMD against scalar: {} and {} rows, {own} of one path's without a match within 1e-3 px",
        found[0].len(),
        found[1].len()
    );
    assert!(own * 100 <= found[0].len(), "{own} rows of one path only, of {}", found[0].len());
}

/// The front end's observations solved by its measure's default variant
/// (`med_r_and_t_mod` for features, `tuk_wts` for edges and hybrid), per frame:
/// whether it is `ok`, and its center error in model units (`None` where
/// it failed).
fn solve_judged(seq: &Sequence, reps: &[FrameReport], measure: Measure) -> Vec<Option<(bool, f64)>> {
    let mut s = seq.clone();
    s.observations = reps.iter().flat_map(|r| r.observations.clone()).collect();
    let variant = if measure == Measure::Features { Variant::MedRAndTMod } else { Variant::TukWts };
    let opts = RunOptions { variants: vec![variant], ..RunOptions::default() };
    let all = solve_sequence(&s, &opts, &mut |_, _| {});
    all[0]
        .iter()
        .map(|r| {
            let e = r.result.as_ref().ok()?;
            Some((e.verdict.is_ok(), (e.pose.center() - seq.ground_truth[&r.frame].center()).norm()))
        })
        .collect()
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Moving edges alone (`--measure edges`) on rendered frames, from frame
/// 0's prior: the hallway's 40 frames (0.55 ft a frame) and the box's 20.
/// Every frame is `ok`, and the centers are at most 1.2 times the features
/// front end's off (model units), median and worst (the bound), on
/// the same frames. Measured: hallway worst 0.072 ft against 0.089, median
/// 0.016 against 0.020; box worst 5.9 mm against 16.1, median 2.4 against
/// 5.9.
#[test]
fn edges_alone_track_the_rendered_hallway_and_box() {
    for (name, frames, center_sigma) in [("hallway", 40, 0.5), ("box", 20, 10.0)] {
        let reps = within_the_features_bound(name, frames, center_sigma, Measure::Edges);
        assert!(reps.iter().all(|r| r.sites.len() > 50), "{name}: sites {:?}", reps.iter().map(|r| r.sites.len()));
    }
}

/// The rendered `name` with its frames alone, measured by `measure`: no
/// frame fails, every frame's solve is `ok`, and its centers are at most
/// 1.2 times the features front end's off (model units), median and worst.
fn within_the_features_bound(name: &str, frames: usize, center_sigma: f64, measure: Measure) -> Vec<FrameReport> {
    let (_tmp, _dir, seq) = frames_only(name, frames, center_sigma);
    let features = solve_judged(&seq, &frontend(&seq, &FrontendOptions::default(), &mut |_| {}), Measure::Features);
    let reps = frontend(&seq, &FrontendOptions { measure, ..FrontendOptions::default() }, &mut |_| {});
    let failed: Vec<_> = reps.iter().filter_map(|r| r.failure.as_ref().map(|w| (r.frame, w))).collect();
    assert!(failed.is_empty(), "{name}, {measure}: {failed:?}");
    let judged = solve_judged(&seq, &reps, measure);
    assert!(judged.iter().all(|e| e.is_some_and(|(ok, _)| ok)), "{name}, {measure}: {judged:?}");
    let errs = |v: &[Option<(bool, f64)>]| v.iter().map(|e| e.map_or(f64::INFINITY, |(_, x)| x)).collect::<Vec<_>>();
    let (fe, me) = (errs(&features), errs(&judged));
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "{name}: {measure} median {:.5} worst {:.5}, features median {:.5} worst {:.5}",
        median(&me),
        worst(&me),
        median(&fe),
        worst(&fe)
    );
    assert!(worst(&me) <= 1.2 * worst(&fe), "{name}, {measure}: worst {} against {}", worst(&me), worst(&fe));
    assert!(median(&me) <= 1.2 * median(&fe), "{name}, {measure}: median {} against {}", median(&me), median(&fe));
    reps
}

/// Hybrid (`--measure hybrid`: moving edges with KLT points on the
/// model's faces, ViSP's hybrid) on the frames the features front end's own
/// tests use: the hallway's 10 (2.2 ft a frame, beyond the edges' range:
/// edges alone fail frames 1-9) and the box's 8. Every frame is `ok`, and
/// the centers are at most 1.2 times the features front end's off, median
/// and worst. Measured: hallway median 0.020 ft against 0.030, worst 0.049
/// against 0.067; box median 3.6 mm against 4.8, worst 8.2 against 7.2
/// (1.13x: the bound's nearest).
#[test]
fn hybrid_tracks_the_rendered_hallway_and_box_beyond_the_edges_range() {
    for (name, frames, center_sigma) in [("hallway", 10, 0.5), ("box", 8, 10.0)] {
        let reps = within_the_features_bound(name, frames, center_sigma, Measure::Hybrid);
        let points: Vec<usize> = reps.iter().map(|r| r.klt.len()).collect();
        assert!(points[1..].iter().all(|n| *n >= 10), "{name}: KLT points {points:?}");
    }
}

/// The hallway at 10 frames moves 2.2 ft a frame: its lines jump beyond
/// the edges' 8 px search range, and the sites lock onto other edges. No
/// frame may then be `ok` and wrong (more than 1 % of the depth off): the
/// frames whose samples mostly found nothing the fit kept fail (measured:
/// 19-46 % kept on frames 1-9, against 99 % on frame 0). The control, with
/// no coverage needed, lets a wrong pose through (measured: frame 5, `ok`
/// at 12 ft off: sites found near any pose's own lines fit it).
#[test]
fn edges_beyond_their_range_fail_rather_than_lie() {
    let (_tmp, _dir, seq) = frames_only("hallway", 10, 0.5);
    let wrong_oks = |min_coverage: f64| {
        let coverage_drop = if min_coverage > 0.0 { 2.0 / 3.0 } else { 0.0 };
        let edges = waymark::frontend::edges::EdgeOptions { min_coverage, coverage_drop, ..Default::default() };
        let eo = FrontendOptions { measure: Measure::Edges, edges, ..FrontendOptions::default() };
        let reps = frontend(&seq, &eo, &mut |_| {});
        let judged = solve_judged(&seq, &reps, Measure::Edges);
        let off = |f: usize, e: f64| e / mean_depth(&seq, f);
        assert!(judged[0].is_some_and(|(ok, e)| ok && off(0, e) < 0.005), "frame 0: {:?}", judged[0]);
        let wrong = judged.iter().enumerate().filter(|(f, j)| j.is_some_and(|(ok, e)| ok && off(*f, e) > 0.01));
        (reps, wrong.count())
    };
    let (reps, wrong) = wrong_oks(waymark::frontend::edges::EdgeOptions::default().min_coverage);
    assert_eq!(wrong, 0, "{:?}", reps.iter().map(|r| &r.failure).collect::<Vec<_>>());
    assert!(reps[1..].iter().any(|r| r.failure.as_deref().is_some_and(|w| w.contains("edge samples found and kept"))));
    let (_, control) = wrong_oks(0.0);
    assert!(control >= 1, "the control has no wrong ok frame");
}

/// Frames that break edge tracking, in the rendered hallway's 40: frame 10
/// blank, frame 20 shifted 50 px to the right, frame 30 blurred (a 9 px box
/// filter, twice), with edges alone and hybrid. None of them is `ok` and
/// wrong (over 1 % of the depth off); the blank one fails; the run goes on and the second frame after
/// each is `ok` and right again (within 0.5 % of the depth). Measured: all
/// three fail (blank; 25 % of the samples kept; no site over the blur),
/// and the frame after each is already `ok`, 0.01-0.03 % off.
#[test]
fn frames_that_break_edge_tracking_fail_and_tracking_recovers() {
    let (_tmp, dir, seq) = frames_only("hallway", 40, 0.5);
    let frames = dir.join("frames");
    let path = |f: usize| frames.join(format!("{f:04}.png"));
    let img = image::open(path(10)).unwrap().to_luma8();
    image::GrayImage::from_pixel(img.width(), img.height(), image::Luma([128u8])).save(path(10)).unwrap();
    let img = image::open(path(20)).unwrap().to_luma8();
    let shifted = image::GrayImage::from_fn(img.width(), img.height(), |x, y| *img.get_pixel(x.saturating_sub(50), y));
    shifted.save(path(20)).unwrap();
    let img = image::open(path(30)).unwrap().to_luma8();
    image::imageops::blur(&image::imageops::blur(&img, 4.0), 4.0).save(path(30)).unwrap();
    for measure in [Measure::Edges, Measure::Hybrid] {
        let eo = FrontendOptions { measure, ..FrontendOptions::default() };
        let reps = frontend(&seq, &eo, &mut |_| {});
        let judged = solve_judged(&seq, &reps, measure);
        let off = |f: usize| judged[f].map(|(ok, e)| (ok, e / mean_depth(&seq, f)));
        assert!(reps[10].failure.as_deref().is_some_and(|w| w.contains("blank")), "{:?}", reps[10].failure);
        for f in 0..40 {
            assert!(!off(f).is_some_and(|(ok, e)| ok && e > 0.01), "{measure}: frame {f}: ok and {:?} off", off(f));
        }
        for f in [12, 22, 32] {
            assert!(
                off(f).is_some_and(|(ok, e)| ok && e < 0.005),
                "{measure}: frame {f}: {:?}, {:?}",
                off(f),
                reps[f].failure
            );
        }
    }
}

/// The Model House with its frames only (30 % of its points, all its
/// lines, frame 0's reference pose as a prior): the camera moves 2-6 m a
/// frame, far beyond the edges' search range, and in a photograph's
/// texture a wrong pose near the last one still keeps over half its
/// samples. No frame may be `ok` and more than 1 % of the depth off: the
/// frames whose coverage falls under 2/3 of their track's fail (measured:
/// frame 0 keeps 96 %, frames 1-9 18-54 %). The control, with no coverage
/// needed, is `ok` and wrong (measured: frames 1, 3 and 5, 15-71 % off).
#[test]
fn model_house_edges_beyond_their_range_fail_rather_than_lie() {
    let Some(data) = common::dataset("vgg-model-house") else { return };
    let (_tmp, seq) = house_frames_only(&data);
    let wrong_oks = |min_coverage: f64, coverage_drop: f64| {
        let edges = waymark::frontend::edges::EdgeOptions { min_coverage, coverage_drop, ..Default::default() };
        let eo = FrontendOptions { measure: Measure::Edges, edges, ..FrontendOptions::default() };
        let judged = solve_judged(&seq, &frontend(&seq, &eo, &mut |_| {}), Measure::Edges);
        assert!(judged[0].is_some_and(|(ok, e)| ok && e / mean_depth(&seq, 0) < 0.01), "frame 0: {:?}", judged[0]);
        let off = |f: usize, e: f64| e / mean_depth(&seq, f);
        judged.iter().enumerate().filter(|(f, j)| j.is_some_and(|(ok, e)| ok && off(*f, e) > 0.01)).count()
    };
    let defaults = waymark::frontend::edges::EdgeOptions::default();
    assert_eq!(wrong_oks(defaults.min_coverage, defaults.coverage_drop), 0);
    assert!(wrong_oks(0.0, 0.0) >= 1, "the control has no wrong ok frame");
}

/// The rendered street (outdoor, 40 frames, seed 1) with no observations:
/// past frame 17 its features hold few landmarks (4-6 points, the lamp
/// posts alike), and the building's base lines run along the horizon's band
/// of parallel texture edges, which a pose some 10 ft aside and 3 degrees
/// turned fits as well as the truth. The first frame that goes over 1 % of
/// the depth off (frame 18) is not `ok`: it departs from the track (the
/// motion test), and every `ok` frame before it is within 1 %. Measured
/// on seeds 1-3 (`waymark run --variants msac_mod`, 120 frames): 28 frames
/// `ok` and wrong (over 1 % and center NEES over 21.1) of 83 `ok`, 51 of
/// 105 before the motion test, one candidate a landmark in the wide first
/// pass and the second hypothesis (what they each take off: 11, 17 and 10
/// with the other two in place); the rendered hallway and box lose none
/// of their 240 `ok` frames. The rest drift off a little a frame, under any
/// innovation test: a street this sparse needs the edges front end (none
/// wrong there) or a prior on the motion.
#[test]
fn the_street_frame_that_leaves_its_track_is_not_ok() {
    let (_tmp, _dir, seq) =
        frames_only_with("outdoor", &SynthOptions { frames: 40, seed: 1, ..SynthOptions::default() }, 0.1);
    let reps = frontend(&seq, &FrontendOptions::default(), &mut |_| {});
    let mut s = seq.clone();
    s.observations = reps.iter().flat_map(|r| r.observations.clone()).collect();
    let opts = RunOptions { variants: vec![Variant::MsacMod], ..RunOptions::default() };
    let results = &solve_sequence(&s, &opts, &mut |_, _| {})[0];
    let off = |f: usize| {
        let e = results[f].result.as_ref().ok()?;
        let gt = seq.ground_truth[&f];
        Some((e.pose.center() - gt.center()).norm() / mean_depth(&seq, f))
    };
    let first = (0..40).find(|f| off(*f).is_some_and(|x| x > 0.01)).expect("a frame off by 1 %");
    assert!(first >= 15, "frame {first} is off already: {:?}", off(first));
    if let Some(r) = results[..first].iter().find(|r| r.class() != waymark::pipeline::VerdictClass::Ok) {
        panic!("frame {}, before the first frame off, is not ok: {}", r.frame, r.status());
    }
    let e = results[first].result.as_ref().unwrap();
    assert!(
        e.verdict.suspicions.iter().any(|s| matches!(s, waymark::estimators::Suspicion::Motion { .. })),
        "frame {first}, {:.1} % off: {}",
        100.0 * off(first).unwrap(),
        e.verdict.status()
    );
}

/// Hybrid on the Model House frames only (30 % of its points, all its
/// lines, no faces, frame 0's reference pose as a prior): the camera turns
/// about 10 degrees a frame, far beyond the motion model's prediction and
/// the edges' search range. Without faces the KLT points are corners on a
/// model point's projection ([`KltOptions::attach_px`]), where they
/// contradict the prediction their own pose stands in for it, and a frame
/// the motion model predicted needs 12 of them kept: its lines alone lock
/// onto the photograph's other edges and still fit. Every frame is `ok`
/// and within POINTS_LIMIT_DEG of the reference (absolutely), or not `ok`;
/// frames 0-8 are `ok`. The control, with no points attached (`attach_px`
/// 0), fails frames 1-9, as hybrid did before. Measured: frames 0-8
/// 0.06-0.50 degrees (the features front end's 0.43-1.08, ROT_LIMIT_DEG),
/// frame 9 fails (8 points kept); the control 1/10 `ok`. The limit is the
/// worst measured with half as much again: under the features front end's
/// worst.
const POINTS_LIMIT_DEG: f64 = 0.75;

#[test]
fn model_house_hybrid_follows_its_model_points() {
    let Some(data) = common::dataset("vgg-model-house") else { return };
    let (_tmp, seq) = house_frames_only(&data);
    let judged = |attach_px: f64| {
        let klt = waymark::frontend::klt::KltOptions { attach_px, ..Default::default() };
        let eo = FrontendOptions { measure: Measure::Hybrid, klt, ..FrontendOptions::default() };
        let reps = frontend(&seq, &eo, &mut |_| {});
        let mut s = seq.clone();
        s.observations = reps.iter().flat_map(|r| r.observations.clone()).collect();
        let opts = RunOptions { variants: vec![Variant::TukWts], ..RunOptions::default() };
        let all = solve_sequence(&s, &opts, &mut |_, _| {});
        let out: Vec<Option<f64>> = all[0]
            .iter()
            .map(|r| {
                let e = r.result.as_ref().ok().filter(|e| e.verdict.is_ok())?;
                Some(e.pose.angle_to(&seq.ground_truth[&r.frame]).to_degrees())
            })
            .collect();
        let points: Vec<usize> = reps.iter().map(|r| r.matched.len()).collect();
        eprintln!("attach_px {attach_px}: ok frames' rotation errors {out:.3?}, model points followed {points:?}");
        out
    };
    let with = judged(waymark::frontend::klt::KltOptions::default().attach_px);
    assert!(with[..9].iter().all(|e| e.is_some()), "{with:?}");
    assert!(with.iter().flatten().all(|e| *e < POINTS_LIMIT_DEG), "{with:?}");
    let without = judged(0.0);
    assert!(without[1..].iter().all(|e| e.is_none()), "{without:?}");
}

/// The tracking mode (`--detect when-short`) on rendered frames alone: the
/// hallway's 40 frames and the box's 20, from frame 0's prior. Corners and
/// segments are followed and detected only where they run short (the
/// segments: once under 70 % of the model lines they carried after the
/// last detection). Every frame is `ok`, segments are detected in at most
/// a quarter of the frames, and the centers are no farther off than with
/// detection over every frame at the median, and at most 1.5 times at the
/// worst frame (one frame's robust fit of 20 or 40: held out, seeds 2-5 of
/// the three scenes, it ranged 0.47-1.38x). Measured: hallway 3 of 40
/// detected, median 0.0120 ft against 0.0201, worst 0.079 against 0.089;
/// box 2 of 20, median 1.35 mm against 5.94, worst 20.4 against 16.1.
/// Control: searched 3 px each way instead of 8 (the prediction from the
/// point flow is often 1-2 px off, and a thin line's far flank falls out of
/// reach), its hallway median is over the bound.
#[test]
fn the_tracking_mode_detects_only_when_short() {
    let run = |name: &str, frames: usize, center_sigma: f64, reach: f64| {
        let (_tmp, _dir, seq) = frames_only(name, frames, center_sigma);
        let every = solve_judged(&seq, &frontend(&seq, &FrontendOptions::default(), &mut |_| {}), Measure::Features);
        let mut o = FrontendOptions::default();
        o.tracker.detect_below = waymark::frontend::Detect::WhenShort.below();
        o.tracker.follow_reach_px = reach;
        let reps = frontend(&seq, &o, &mut |_| {});
        let detected = reps.iter().filter(|r| r.segments_detected).count();
        let judged = solve_judged(&seq, &reps, Measure::Features);
        let errs =
            |v: &[Option<(bool, f64)>]| v.iter().map(|e| e.map_or(f64::INFINITY, |(_, x)| x)).collect::<Vec<_>>();
        let (ee, te) = (errs(&every), errs(&judged));
        let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        let what = format!(
            "{name}, reach {reach}: segments detected in {detected} of {frames} frames; centers median {:.4} worst {:.4} against {:.4} {:.4}",
            median(&te),
            worst(&te),
            median(&ee),
            worst(&ee)
        );
        eprintln!("{what}");
        let all_ok = judged.iter().all(|e| e.is_some_and(|(ok, _)| ok));
        (all_ok, detected, median(&te) / median(&ee), worst(&te) / worst(&ee), what)
    };
    for (name, frames, center_sigma) in [("hallway", 40, 0.5), ("box", 20, 10.0)] {
        let (all_ok, detected, med, worst, what) = run(name, frames, center_sigma, 8.0);
        assert!(all_ok, "{what}");
        assert!(4 * detected <= frames, "{what}");
        assert!(med <= 1.0 && worst <= 1.5, "{what}");
    }
    let (_, _, med, _, what) = run("hallway", 40, 0.5, 3.0);
    assert!(med > 1.0, "control: {what}");
}
