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

#[test]
fn a_valid_sequence_reads_and_round_trips() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/valid_tiny");
    let seq = waymark::sequence::read_sequence(&dir).unwrap();
    assert_eq!((seq.n_frames, seq.observations.len(), seq.model.points.len(), seq.model.lines.len()), (2, 10, 4, 1));
    assert_eq!(seq.pixel_sigma, 0.5);
    assert!(seq.model.points[2].cov.is_some() && seq.model.points[0].cov.is_none());
    let tmp = tempfile::tempdir().unwrap();
    waymark::sequence::write_sequence(&seq, tmp.path(), false).unwrap();
    let back = waymark::sequence::read_sequence(tmp.path()).unwrap();
    assert_eq!(back.observations, seq.observations);
    assert_eq!(back.model.points.len(), 4);
    assert_eq!(back.camera, seq.camera);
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
    let seq = waymark::sequence::read_sequence(d).unwrap();
    assert_eq!((seq.observations.len(), seq.model.points.len(), seq.priors.len()), (10, 4, 1));
}
