//! The command line as a user meets it.

use std::process::Command;

fn waymark(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_waymark")).args(args).output().expect("runs")
}

#[test]
fn experiment_writes_its_csv_with_the_documented_header() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("sampling", "start,q0,q1,q2,q3,final,fitting_error_px,rot_err_deg,center_err", 13),
        ("covariance", "kind,points,img_sigma_px,model_sigma,t_x,t_y,t_z,rot_x_deg,rot_y_deg,rot_z_deg", 13),
        ("ls-lines", "algorithm,lines,noise_theta_deg,noise_rho_px,rot_x_deg,rot_y_deg,rot_z_deg,t_x,t_y,t_z", 29),
        ("fragmentation", "algorithm,prior,lines,along_pct,perp_px,rot_x_deg,rot_y_deg,rot_z_deg,t_x,t_y,t_z", 25),
        ("box", "noise_mm,rms_input_mm,rms_refined_mm,rms_new_mm", 9),
        ("box-sequence", "frame,rms_new_mm,rms_refined_mm", 5),
        ("consistency", "quantity,dof,trials,mean_nees,inside_3sigma", 3),
        ("center-offset", "offset_x,offset_y,predicted_pct,computed_pct", 6),
        ("focal", "focal_scale,t_x,t_y,t_z,angle_deg,axis_x,axis_y,axis_z,mean_depth", 6),
    ];
    for (name, header, lines) in cases {
        let csv = dir.path().join(format!("{name}.csv"));
        let out = waymark(&["experiment", name, "--trials", "20", "--csv", csv.to_str().unwrap()]);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        // (the consistency check has no table in the thesis to print)
        if name != "consistency" {
            assert!(String::from_utf8_lossy(&out.stdout).contains("thesis"), "{name} prints the thesis beside ours");
        }
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(text.lines().next(), Some(header));
        assert_eq!(text.lines().count(), lines, "{name}");
        assert!(!text.to_lowercase().contains("nan"));
    }
    // center-offset's second table goes beside the first, "-noise" before the extension
    let noise = std::fs::read_to_string(dir.path().join("center-offset-noise.csv")).unwrap();
    assert_eq!(noise.lines().next(), Some("noise_px,noise_only_pct,with_offset_pct"));
    assert_eq!(noise.lines().count(), 11);
}

/// `waymark sensitivity` on the shipped hallway (24 degree field of view):
/// a 20,20 px principal point error turns every camera by about its first-
/// order rotation atan(28.3 px / f) (within 10 %) and moves it by under
/// 0.5 % of its distance to the landmarks (section 5.2); a focal length 7.2 %
/// short moves the camera by about 7.2 % of that distance (within 25 %),
/// mostly along its axis (section 5.4).
#[test]
fn sensitivity_on_the_hallway_follows_chapter_5() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("s.csv");
    let rrd = dir.path().join("s.rrd");
    let seq = concat!(env!("CARGO_MANIFEST_DIR"), "/sequences/hallway");
    let out = waymark(&[
        "sensitivity",
        seq,
        "--center-offsets",
        "20,20",
        "--focal-scales",
        "0.928",
        "--pair",
        "0,9",
        "--csv",
        csv.to_str().unwrap(),
        "--out",
        rrd.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("pair 0,9") && stdout.contains("predicted (eq. 5.29)"), "{stdout}");
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().next(), Some("frame,setting,center_shift,center_shift_rel,rot_change_deg"));
    let seqr = waymark::io::sequence::read_sequence(std::path::Path::new(seq)).unwrap();
    let first_order = (20f64.hypot(20.0) / seqr.camera.focal()).atan().to_degrees();
    let (mut center, mut focal) = (0, 0);
    for line in text.lines().skip(1) {
        // frame,"setting",shift,rel,rot
        let (frame_setting, rest) = line.rsplit_once("\",").expect("quoted setting");
        let v: Vec<f64> = rest.split(',').map(|x| x.parse().unwrap()).collect();
        if frame_setting.ends_with("cx+20,cy+20") {
            center += 1;
            assert!(v[1] < 0.005, "{line}");
            assert!((v[2] - first_order).abs() < 0.1 * first_order, "{line}: first order {first_order}");
        } else {
            assert!(frame_setting.ends_with("f*0.928"), "{line}");
            focal += 1;
            assert!((v[1] - 0.072).abs() < 0.25 * 0.072, "{line}");
        }
    }
    assert_eq!((center, focal), (10, 10));
    let bad = waymark(&["sensitivity", seq, "--center-offsets", "20"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("expected 'dx,dy'"));
    let bad = waymark(&["sensitivity", seq, "--pair", "0,99"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("frames 0 to 9"));
}

#[test]
fn unknown_experiment_and_bad_problem_files_fail_clearly() {
    let out = waymark(&["experiment", "nope"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown experiment 'nope'"));

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"camera\": {\"width\": 640, \"height\": 480,\n \"fx\": \"wide\"}}").unwrap();
    let out = waymark(&["pose", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.json") && err.contains("line 2"), "{err}");
}

#[test]
fn pose_command_solves_a_json_problem() {
    // four corners of a square 5 units ahead, camera at the origin
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("p.json");
    let (fx, c) = (500.0, 320.0);
    let mut pts = Vec::new();
    for (x, y, z) in [(-1.0, -1.0, 5.0), (1.0, -1.0, 5.0), (1.0, 1.0, 6.0), (-1.0, 1.0, 7.0), (0.0, 0.3, 4.0)] {
        pts.push(format!("{{\"xyz\": [{x}, {y}, {z}], \"uv\": [{}, {}]}}", fx * x / z + c, fx * y / z + c));
    }
    let json = format!(
        "{{\"camera\": {{\"width\": 640, \"height\": 640, \"fx\": {fx}, \"fy\": {fx}, \"cx\": {c}, \"cy\": {c}}}, \"points\": [{}]}}",
        pts.join(",")
    );
    std::fs::write(&f, json).unwrap();
    let out = waymark(&["pose", f.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = &v["results"][0];
    assert_eq!(r["status"], "ok");
    let center: Vec<f64> = r["center"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!(center.iter().all(|x| x.abs() < 1e-6), "found without an initial estimate: {center:?}");
    assert_eq!(r["cov"].as_array().unwrap().len(), 36);
}

#[test]
fn robust_options_reach_the_cli_and_are_checked() {
    let seq = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/valid_tiny");
    let out = waymark(&["run", seq, "--variants", "msac_mod", "--subsets", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least one subset"));
    let out = waymark(&[
        "run",
        seq,
        "--variants",
        "med_r_and_t_mod",
        "--subset-size",
        "3",
        "--subsets",
        "50",
        "--threshold",
        "3",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // both frames get a pose; with 5 exact observations each, a consensus
    // is too small to be `ok` (fewer than twice the minimal set)
    let stdout = String::from_utf8_lossy(&out.stdout);
    let row = stdout.lines().find(|l| l.starts_with("med_r_and_t_mod ")).expect("summary row");
    let cols: Vec<&str> = row.split_whitespace().collect();
    assert_eq!((cols[1], cols[2], cols[3]), ("0/2", "2", "0"), "{stdout}");
}

/// `--threshold` and `--subset-size` change what the robust variants do:
/// on a hallway with 30 % mismatches, a threshold of 1 (in units of the
/// inlier scale) keeps fewer inliers than 4 does, and LMedS with subsets
/// of 3 and of 8 ends on different poses (each subset's least squares
/// differs). The same run twice is identical (the control: the draws are
/// seeded, so a difference is the option's).
#[test]
fn robust_options_change_the_result() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("mm");
    let s = waymark::research::synth::scene("hallway", 6, 5).unwrap();
    let opts = waymark::research::synth::SynthOptions { frames: 6, seed: 5, outliers: 0.3, ..Default::default() };
    waymark::research::synth::write(&waymark::research::synth::synthesize(&s, &opts), &dir).unwrap();
    let run = |variant: &str, extra: &[&str], tag: &str| -> Vec<serde_json::Value> {
        let res = tmp.path().join(tag);
        let mut args = vec!["run", dir.to_str().unwrap(), "--variants", variant, "--results", res.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = waymark(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
        v.as_array().unwrap().clone()
    };
    let inliers = |poses: &[serde_json::Value]| poses.iter().map(|p| p["n_inliers"].as_u64().unwrap()).sum::<u64>();
    let tight = run("msac_mod", &["--threshold", "1"], "t1");
    let wide = run("msac_mod", &["--threshold", "4"], "t4");
    assert!(inliers(&tight) < inliers(&wide), "threshold 1: {} inliers, 4: {}", inliers(&tight), inliers(&wide));
    let qs = |poses: &[serde_json::Value]| poses.iter().map(|p| p["q"].clone()).collect::<Vec<_>>();
    let m3 = run("med_r_and_t_mod", &["--subset-size", "3"], "m3");
    let m8 = run("med_r_and_t_mod", &["--subset-size", "8"], "m8");
    let again = run("med_r_and_t_mod", &["--subset-size", "8"], "m8b");
    assert_eq!(qs(&m8), qs(&again), "the same options twice");
    assert_ne!(qs(&m3), qs(&m8), "--subset-size changed nothing");
}

/// `waymark run --connect URL --out FILE`: the recording streams to a
/// running Rerun server (started here as `rerun --test-receive`, which
/// exits 0 once it has received a stream and the client has gone) and is
/// written to the file as well. The `rerun` binary comes from
/// `WAYMARK_RERUN`, or the Python venv (`WAYMARK_VENV`, `target/venv`);
/// without one the test says so and passes (CI runs it after making the venv).
#[test]
fn connect_streams_to_a_running_viewer() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let candidates = [
        std::env::var_os("WAYMARK_RERUN").map(std::path::PathBuf::from),
        std::env::var_os("WAYMARK_VENV").map(|v| std::path::PathBuf::from(v).join("bin/rerun")),
        Some(root.join("target/venv/bin/rerun")),
    ];
    let Some(rerun) = candidates.into_iter().flatten().find(|p| p.is_file()) else {
        eprintln!("skipped: no rerun binary (set WAYMARK_RERUN or make the venv of the README)");
        return;
    };
    // a free port
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("rerun.log");
    let mut server = Command::new(&rerun)
        .args(["--test-receive", "--port", &port.to_string()])
        .stdout(std::fs::File::create(&log).unwrap())
        .stderr(std::fs::File::create(tmp.path().join("rerun.err")).unwrap())
        .spawn()
        .unwrap();
    // wait until it listens
    let t0 = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(t0.elapsed().as_secs() < 30, "rerun did not start listening on {port}");
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    let rrd = tmp.path().join("both.rrd");
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let hallway = root.join("sequences/hallway");
    let out = Command::new(env!("CARGO_BIN_EXE_waymark"))
        .args(["run", hallway.to_str().unwrap(), "--connect", &url, "--out", rrd.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::metadata(&rrd).unwrap().len() > 100_000, "the file is written too");
    // the server ingests the stream and quits when the client has gone
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = server.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed().as_secs() > 60 {
            let _ = server.kill();
            panic!("rerun --test-receive did not finish");
        }
        std::thread::sleep(std::time::Duration::from_millis(250));
    };
    let text = std::fs::read_to_string(&log).unwrap_or_default()
        + &std::fs::read_to_string(tmp.path().join("rerun.err")).unwrap_or_default();
    assert!(status.success(), "rerun: {status}\n{text}");
    assert!(text.contains("Received first message"), "{text}");
}

/// Files whose name marks a temporary (`.NAME.tmpPID`) under `dir`.
fn temporaries(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect::<Vec<_>>())
        .unwrap_or_default()
        .into_iter()
        .filter(|n| n.contains(".tmp"))
        .collect()
}

/// SIGINT 0.6 s into a 3000-frame run: the frame in hand is finished and
/// the run ends with exit code 130, its results whole for the frames done
/// (`poses.json` parses, every variant has each of those frames and the
/// last record says `interrupted: N of 3000 frames done`, the TUM files
/// and `model.json` are there), the recording closed, and no temporary
/// file left. Two signals in a row end it at once, still without litter.
#[test]
fn an_interrupted_run_keeps_what_it_did() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("long");
    let out = waymark(&["synth", "hallway", "--frames", "3000", "--no-frames", "--out", seq.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bin = env!("CARGO_BIN_EXE_waymark");
    let signal = |pid: u32| {
        let st = Command::new("kill").args(["-INT", &pid.to_string()]).status().expect("kill runs");
        assert!(st.success());
    };
    let (res, rrd) = (tmp.path().join("res"), tmp.path().join("long.rrd"));
    let child = Command::new(bin)
        .args(["run", seq.to_str().unwrap(), "--variants", "r_and_t_mod,msac_mod", "--extend", "sequential:10"])
        .args(["--results", res.to_str().unwrap(), "--out", rrd.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(600));
    signal(child.id());
    let out = child.wait_with_output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.status.code(), Some(130), "{stdout}\n{stderr}");
    assert!(stderr.contains("interrupted: finishing the frame in hand"), "{stderr}");
    let poses: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).expect("poses.json parses");
    let last = poses.last().unwrap();
    let done = last["frame"].as_u64().unwrap() as usize;
    assert!(done > 0 && done < 3000, "{done} frames done");
    assert_eq!(last["status"].as_str().unwrap(), format!("interrupted: {done} of 3000 frames done"));
    assert!(last["variant"].is_null() && last["q"].is_null());
    assert_eq!(poses.len(), 2 * done + 1, "every variant's record of each frame done");
    for (i, p) in poses[..2 * done].iter().enumerate() {
        assert_eq!(p["frame"].as_u64(), Some((i / 2) as u64));
    }
    assert!(stdout.contains(&format!("interrupted: {done} of 3000 frames done")), "{stdout}");
    for f in ["trajectory_r_and_t_mod.tum", "trajectory_msac_mod.tum", "model.json"] {
        assert!(res.join(f).is_file(), "{f} not written");
    }
    let tum = std::fs::read_to_string(res.join("trajectory_msac_mod.tum")).unwrap();
    assert!(tum.lines().filter(|l| !l.starts_with('#')).count() <= done);
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
    assert_eq!(temporaries(&res), Vec::<String>::new());
    assert_eq!(temporaries(tmp.path()), Vec::<String>::new());
    // twice: at once, and still no temporary left
    let res2 = tmp.path().join("res2");
    let child = Command::new(bin)
        .args(["run", seq.to_str().unwrap(), "--variants", "r_and_t_mod,msac_mod"])
        .args(["--results", res2.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(600));
    signal(child.id());
    signal(child.id());
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130));
    assert_eq!(temporaries(&res2), Vec::<String>::new());
}
