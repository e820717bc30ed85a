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
    ];
    for (name, header, lines) in cases {
        let csv = dir.path().join(format!("{name}.csv"));
        let out = waymark(&["experiment", name, "--trials", "20", "--csv", csv.to_str().unwrap()]);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stdout).contains("thesis"), "{name} prints the thesis beside ours");
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(text.lines().next(), Some(header));
        assert_eq!(text.lines().count(), lines, "{name}");
        assert!(!text.to_lowercase().contains("nan"));
    }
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
    assert!(String::from_utf8_lossy(&out.stdout).contains("2/2"), "{}", String::from_utf8_lossy(&out.stdout));
}
