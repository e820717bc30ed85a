//! Reading sequence folders: the damaged corpus in `tests/data/damaged`
//! (made by `scripts/make_damaged_corpus.py`) must each fail with a message
//! naming what is wrong; a valid folder reads back as written.

use std::path::Path;
use std::process::Command;

fn waymark(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_waymark")).args(args).output().expect("runs")
}

#[test]
fn every_damaged_sequence_fails_naming_the_damage() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/damaged");
    let mut n = 0;
    for entry in std::fs::read_dir(&root).expect("corpus") {
        let dir = entry.unwrap().path();
        let expect = std::fs::read_to_string(dir.join("expect.txt")).expect("expect.txt");
        let out = waymark(&["run", dir.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        // exit code 1 is a reported error; 101 would be a panic
        assert_eq!(out.status.code(), Some(1), "{}: {err}", dir.display());
        assert!(!err.contains("panicked"), "{}: {err}", dir.display());
        for want in expect.lines().filter(|l| !l.is_empty()) {
            assert!(err.contains(want), "{}: message lacks '{want}':\n{err}", dir.display());
        }
        n += 1;
    }
    assert!(n >= 15, "the corpus holds {n} damaged sequences, at least 15 are kept");
}

/// A valid folder reads as written, and writing it back and reading again
/// gives the same sequence in every field: the model (ids, positions,
/// sigmas and covariances), the observations, the camera and per-frame
/// cameras, the noise, priors, ground truth and ground-truth points (the
/// last three added here, since the tiny folder has none), and lenses.
#[test]
fn a_valid_sequence_reads_and_round_trips() {
    use waymark::geometry::{exp_so3, Pose, Vec3};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/valid_tiny");
    let mut seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    assert_eq!((seq.n_frames, seq.observations.len(), seq.model.points.len(), seq.model.lines.len()), (2, 10, 4, 1));
    assert_eq!(seq.pixel_sigma, 0.5);
    assert!(seq.model.points[2].cov.is_some() && seq.model.points[0].cov.is_none());
    let pose =
        |k: f64| Pose::from_center(exp_so3(&Vec3::new(0.01 * k, -0.02, 0.03 * k)), &Vec3::new(0.1 * k, -0.3, 0.7));
    seq.ground_truth.insert(0, pose(1.0));
    seq.ground_truth.insert(1, pose(2.0));
    seq.priors.insert(
        1,
        waymark::io::sequence::PriorRecord {
            pose: pose(2.5),
            sigma_rot_deg: [2.0, 3.0, 4.0],
            sigma_center: [0.1, 0.2, 0.3],
        },
    );
    let mut k1 = seq.camera;
    k1.fx *= 1.01;
    k1.skew = 0.5;
    seq.cameras.insert(1, k1);
    // a lens in [camera] and another in cameras.csv, with values that take
    // all 17 digits to write
    use waymark::geometry::{Lens, LensModel};
    let opencv = [("k1", -0.1 / 3.0), ("k2", 0.01), ("p1", 1e-3 / 7.0), ("p2", -5e-4)];
    seq.lens = Lens::new(LensModel::Opencv, &opencv).unwrap();
    seq.lenses.insert(1, Lens::new(LensModel::SimpleRadial, &[("k1", 0.02 / 3.0)]).unwrap());
    seq.ground_truth_points.insert("t7".into(), Vec3::new(0.25, -1.5, 4.125));
    let tmp = tempfile::tempdir().unwrap();
    waymark::io::sequence::write_sequence(&seq, tmp.path(), false).unwrap();
    let back = waymark::io::sequence::read_sequence(tmp.path()).unwrap();
    assert_eq!((&back.name, &back.units, back.pixel_sigma, back.n_frames), (&seq.name, &seq.units, seq.pixel_sigma, 2));
    assert_eq!(back.camera, seq.camera);
    assert_eq!(back.cameras, seq.cameras);
    assert_eq!((back.lens, back.lens_for(0), back.lens_for(1)), (seq.lens, seq.lens, seq.lens_for(1)));
    assert_eq!(back.model, seq.model);
    assert_eq!(back.observations, seq.observations);
    assert_eq!(back.ground_truth_points, seq.ground_truth_points);
    // poses go through text as quaternions and translations (or centers):
    // equal to 1e-12
    let same = |a: &Pose, b: &Pose| a.angle_to(b) < 1e-12 && (a.center() - b.center()).norm() < 1e-12;
    assert_eq!(back.ground_truth.len(), 2);
    for (f, p) in &seq.ground_truth {
        assert!(same(p, &back.ground_truth[f]), "ground truth of frame {f}");
    }
    assert_eq!(back.priors.len(), 1);
    // (priors.csv has one orientation sigma for the three axes: the largest is written)
    let (a, b) = (&seq.priors[&1], &back.priors[&1]);
    assert!(same(&a.pose, &b.pose) && b.sigma_rot_deg == [4.0; 3] && a.sigma_center == b.sigma_center, "{a:?} {b:?}");
}

/// Files named in sequence.toml are read from there.
#[test]
fn files_named_in_sequence_toml_are_used() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/valid_tiny");
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::copy(src.join("model.json"), d.join("landmarks.json")).unwrap();
    std::fs::copy(src.join("observations.csv"), d.join("tracks.csv")).unwrap();
    std::fs::write(
        d.join("odometry.csv"),
        "frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n1,1,0,0,0,0.1,0,0,5,1,1,1\n",
    )
    .unwrap();
    let toml = std::fs::read_to_string(src.join("sequence.toml")).unwrap().replace(
        "units = \"m\"",
        "units = \"m\"\nmodel = \"landmarks.json\"\nobservations = \"tracks.csv\"\npriors = \"odometry.csv\"",
    );
    std::fs::write(d.join("sequence.toml"), toml).unwrap();
    let seq = waymark::io::sequence::read_sequence(d).unwrap();
    assert_eq!((seq.observations.len(), seq.model.points.len(), seq.priors.len()), (10, 4, 1));
}

/// The shipped hallway's CSV files as a spreadsheet saves them: with
/// Excel's UTF-8 byte-order mark, with every field quoted, and with CRLF
/// line ends (each alone, then all three at once): `waymark run` gives
/// the same poses.json as from the originals (timings aside), and a quoted
/// id stays that landmark's (before, `"door_c0"` was read as another,
/// unmodeled track).
#[test]
fn spreadsheet_saved_csv_files_read_as_the_originals() {
    let hallway = Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway");
    let tmp = tempfile::tempdir().unwrap();
    let poses = |seq: &Path, name: &str| -> Vec<serde_json::Value> {
        let res = tmp.path().join(format!("res-{name}"));
        let out = waymark(&[
            "run",
            seq.to_str().unwrap(),
            "--variants",
            "r_and_t_mod,msac_mod",
            "--results",
            res.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        let mut v: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
        for r in &mut v {
            r.as_object_mut().unwrap().remove("time_ms");
        }
        v
    };
    let want = poses(&hallway, "original");
    let bom = |t: &str| format!("\u{feff}{t}");
    let quoted = |t: &str| {
        t.lines()
            .map(|l| l.split(',').map(|f| format!("\"{f}\"")).collect::<Vec<_>>().join(",") + "\n")
            .collect::<String>()
    };
    let crlf = |t: &str| t.replace('\n', "\r\n");
    let all = |t: &str| bom(&crlf(&quoted(t)));
    type Save<'a> = &'a dyn Fn(&str) -> String;
    let saves: [(&str, Save); 4] = [("bom", &bom), ("quoted", &quoted), ("crlf", &crlf), ("all", &all)];
    for (name, save) in saves {
        let dir = tmp.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let mut csvs = 0;
        for e in std::fs::read_dir(&hallway).unwrap() {
            let p = e.unwrap().path();
            let to = dir.join(p.file_name().unwrap());
            if p.is_dir() {
                std::fs::create_dir_all(&to).unwrap();
                for f in std::fs::read_dir(&p).unwrap() {
                    let f = f.unwrap().path();
                    std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
                }
                continue;
            }
            if p.extension().is_some_and(|x| x == "csv") {
                std::fs::write(&to, save(&std::fs::read_to_string(&p).unwrap())).unwrap();
                csvs += 1;
            } else {
                std::fs::copy(&p, &to).unwrap();
            }
        }
        assert!(csvs >= 3, "{csvs} CSV files in the hallway");
        let text = std::fs::read_to_string(dir.join("observations.csv")).unwrap();
        assert!(
            text != std::fs::read_to_string(hallway.join("observations.csv")).unwrap(),
            "{name}: not saved another way"
        );
        assert!(poses(&dir, name) == want, "{name}: poses.json differs from the original's");
    }
}
