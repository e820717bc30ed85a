//! COLMAP models in and out (pycolmap's side is `scripts/colmap_roundtrip.py`):
//! a run exported and imported again gives back its poses and points, and
//! a damaged model is named, never a panic.

use std::path::{Path, PathBuf};
use std::process::Command;

fn waymark(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_waymark")).args(args).output().expect("runs")
}

fn ok(args: &[&str]) {
    let out = waymark(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

/// The shipped hallway solved by r_and_t_mod and exported: (tmp, export dir, results dir).
fn exported() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let hallway = Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway");
    let (res, exp) = (tmp.path().join("res"), tmp.path().join("colmap"));
    ok(&["run", hallway.to_str().unwrap(), "--variants", "r_and_t_mod", "--results", res.to_str().unwrap()]);
    ok(&[
        "export",
        "colmap",
        hallway.to_str().unwrap(),
        res.to_str().unwrap(),
        "--variant",
        "r_and_t_mod",
        "--out",
        exp.to_str().unwrap(),
    ]);
    (tmp, exp, res)
}

/// Exported and imported again: the imported ground truth is the run's
/// poses (to 1e-9), the model its points (to 1e-9), the observations its
/// point observations (the frames' pixels to 1e-9: the 0.5 px convention
/// shift is undone); and the import's own reading of the model agrees.
#[test]
fn an_exported_run_imports_back() {
    let (tmp, exp, res) = exported();
    let seq_dir = tmp.path().join("back");
    ok(&["import", "colmap", exp.to_str().unwrap(), "--out", seq_dir.to_str().unwrap()]);
    let back = waymark::io::sequence::read_sequence(&seq_dir).unwrap();
    let poses: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
    let mut n = 0;
    for p in poses.as_array().unwrap().iter().filter(|p| p["status"] == "ok") {
        let f = p["frame"].as_u64().unwrap() as usize;
        let q: Vec<f64> = p["q"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let c: Vec<f64> = p["center"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let g = back.ground_truth[&n];
        let gq = g.rotation.quaternion();
        let dq = (gq.w - q[0]).abs() + (gq.i - q[1]).abs() + (gq.j - q[2]).abs() + (gq.k - q[3]).abs();
        let dc = (g.center() - waymark::geometry::Vec3::new(c[0], c[1], c[2])).norm();
        assert!(dq < 1e-9 && dc < 1e-9, "frame {f}: {dq} {dc}");
        n += 1;
    }
    assert_eq!(n, back.n_frames);
    let hallway =
        waymark::io::sequence::read_sequence(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway")).unwrap();
    // every model point seen in an ok frame comes back where it was
    for p in &back.model.points {
        let id: usize = p.id[1..].parse().unwrap();
        let orig = &hallway.model.points[id - 1];
        assert!((orig.xyz - p.xyz).norm() < 1e-9, "{} against {}", p.id, orig.id);
    }
    let first = back.frame_observations(0);
    let orig: Vec<_> = hallway
        .frame_observations(0)
        .iter()
        .filter(|o| {
            matches!(o.measurement, waymark::io::sequence::Measurement::Point(_)) && hallway.model.find(&o.id).is_some()
        })
        .collect();
    assert_eq!(first.len(), orig.len());
    for (a, b) in first.iter().zip(&orig) {
        let (waymark::io::sequence::Measurement::Point(x), waymark::io::sequence::Measurement::Point(y)) =
            (&a.measurement, &b.measurement)
        else {
            panic!()
        };
        assert!((x - y).norm() < 1e-9, "{} {x} against {} {y}", a.id, b.id);
    }
    let rec = waymark::io::colmap::read(&exp).unwrap();
    assert_eq!(rec.images.len(), back.n_frames);
    assert_eq!(rec.points.len(), back.model.points.len());
}

/// Damaged models: each error names the file (and the line or byte) and the
/// defect; none panics.
#[test]
fn damaged_models_are_named() {
    let (tmp, exp, _) = exported();
    let copy = |name: &str| -> PathBuf {
        let d = tmp.path().join(name);
        std::fs::create_dir_all(&d).unwrap();
        for f in ["cameras.txt", "images.txt", "points3D.txt"] {
            std::fs::copy(exp.join(f), d.join(f)).unwrap();
        }
        d
    };
    let edit = |d: &Path, file: &str, f: &dyn Fn(String) -> String| {
        let t = std::fs::read_to_string(d.join(file)).unwrap();
        std::fs::write(d.join(file), f(t)).unwrap();
    };
    let mut cases: Vec<(PathBuf, Vec<&str>)> = Vec::new();
    let d = tmp.path().join("empty");
    std::fs::create_dir_all(&d).unwrap();
    cases.push((d, vec!["no COLMAP model"]));
    let d = copy("bad-number");
    edit(&d, "images.txt", &|t| t.replacen("\n1 ", "\n1 x", 1));
    cases.push((d, vec!["images.txt:4: field 'QW'", "is not a number"]));
    let d = copy("thin-prism");
    edit(&d, "cameras.txt", &|t| t.replace("PINHOLE", "THIN_PRISM_FISHEYE"));
    cases.push((d, vec!["cameras.txt:3", "camera 1", "THIN_PRISM_FISHEYE has no waymark lens"]));
    let d = copy("radial-short");
    edit(&d, "cameras.txt", &|t| t.replace("PINHOLE", "RADIAL"));
    cases.push((d, vec!["cameras.txt:3", "RADIAL with 4 parameters (it has 5)"]));
    let d = copy("folded-lens");
    edit(&d, "cameras.txt", &|t| {
        let l: Vec<&str> = t.lines().collect();
        let last = l.last().unwrap().split(' ').collect::<Vec<_>>();
        // PINHOLE fx fy cx cy -> SIMPLE_RADIAL f cx cy k with a k1 that folds the image over
        let line = format!("{} SIMPLE_RADIAL {} {} {} {} {} -5", last[0], last[2], last[3], last[4], last[6], last[7]);
        l[..l.len() - 1].join("\n") + "\n" + &line + "\n"
    });
    cases.push((d, vec!["cameras.txt:3", "not invertible"]));
    let d = copy("missing-points");
    std::fs::remove_file(d.join("points3D.txt")).unwrap();
    cases.push((d, vec!["points3D.txt"]));
    let d = copy("odd-track");
    edit(&d, "points3D.txt", &|t| t.trim_end().to_string() + " 7\n");
    cases.push((d, vec!["points3D.txt:", "field 'TRACK': must come in pairs"]));
    // binary garbage and a truncated binary file
    let d = tmp.path().join("garbage");
    std::fs::create_dir_all(&d).unwrap();
    let junk: Vec<u8> = (0..997u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        std::fs::write(d.join(f), &junk).unwrap();
    }
    cases.push((d, vec!["cameras.bin: byte"]));
    let d = tmp.path().join("truncated");
    std::fs::create_dir_all(&d).unwrap();
    let mut cams = 1u64.to_le_bytes().to_vec();
    cams.extend_from_slice(&1i32.to_le_bytes());
    cams.extend_from_slice(&1i32.to_le_bytes());
    cams.extend_from_slice(&640u64.to_le_bytes());
    cams.extend_from_slice(&480u64.to_le_bytes());
    std::fs::write(d.join("cameras.bin"), cams).unwrap();
    cases.push((d, vec!["cameras.bin: byte 32", "the file ends inside a camera parameter"]));
    // --images without the model's images: refused before anything is written
    let out = tmp.path().join("no-images-out");
    let empty = tmp.path().join("no-images");
    std::fs::create_dir_all(&empty).unwrap();
    let r = waymark(&[
        "import",
        "colmap",
        exp.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--images",
        empty.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&r.stderr).contains("is not there") && !out.exists());
    for (dir, want) in cases {
        let out =
            waymark(&["import", "colmap", dir.to_str().unwrap(), "--out", tmp.path().join("x").to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{}: {err}", dir.display());
        for w in want {
            assert!(err.contains(w), "{}: '{err}' lacks '{w}'", dir.display());
        }
    }
}

/// COLMAP lets a track hold one image twice (two keypoints of an image
/// merged into one 3D point); the sequence format allows one observation
/// of a landmark a frame. The import keeps the one nearer the point's
/// projection and says how many it dropped: here one image gains a second
/// keypoint 8 px from a point's first, appended after it (the first is
/// kept) or put in its place with the first moved to the end (the moved
/// one is kept): either way the imported observation is the original's,
/// the count is 1, and the sequence runs.
#[test]
fn a_track_holding_an_image_twice_keeps_the_nearer_observation() {
    let (tmp, exp, _) = exported();
    let images = std::fs::read_to_string(exp.join("images.txt")).unwrap();
    let points = std::fs::read_to_string(exp.join("points3D.txt")).unwrap();
    let lines: Vec<&str> = images.lines().collect();
    // the first image's two lines: its pose line, then its keypoints
    let at = lines.iter().position(|l| !l.starts_with('#')).unwrap();
    let image_id: u64 = lines[at].split(' ').next().unwrap().parse().unwrap();
    let kps: Vec<&str> = lines[at + 1].split(' ').collect();
    let (x, y, pid) = (kps[0].parse::<f64>().unwrap(), kps[1].parse::<f64>().unwrap(), kps[2]);
    let n_kps = kps.len() / 3;
    let far = format!("{} {} {pid}", x + 8.0, y);
    let original = format!("{} {} {pid}", kps[0], kps[1]);
    for (name, keypoints) in [
        ("appended", format!("{} {far}", lines[at + 1])),
        ("moved", format!("{far} {} {original}", kps[3..].join(" "))),
    ] {
        let d = tmp.path().join(name);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(exp.join("cameras.txt"), d.join("cameras.txt")).unwrap();
        let mut l2 = lines.clone();
        l2[at + 1] = &keypoints;
        std::fs::write(d.join("images.txt"), l2.join("\n") + "\n").unwrap();
        let p2: Vec<String> = points
            .lines()
            .map(|l| if l.split(' ').next() == Some(pid) { format!("{l} {image_id} {n_kps}") } else { l.to_string() })
            .collect();
        std::fs::write(d.join("points3D.txt"), p2.join("\n") + "\n").unwrap();
        let seq_dir = tmp.path().join(format!("{name}-seq"));
        let out = waymark(&["import", "colmap", d.to_str().unwrap(), "--out", seq_dir.to_str().unwrap()]);
        // (the import's report goes to stderr)
        let said = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{name}: {said}");
        assert!(said.contains("1 observations dropped"), "{name}: {said}");
        let seq = waymark::io::sequence::read_sequence(&seq_dir).unwrap();
        let id = format!("p{pid}");
        let mine: Vec<_> = seq.frame_observations(0).iter().filter(|o| o.id == id).cloned().collect();
        assert_eq!(mine.len(), 1, "{name}");
        let waymark::io::sequence::Measurement::Point(uv) = mine[0].measurement else { panic!() };
        // COLMAP's pixel centers are at +0.5: the import moves them by half a pixel
        assert!(
            (uv - waymark::geometry::Vec2::new(x - 0.5, y - 0.5)).norm() < 1e-9,
            "{name}: kept {uv}, not ({x}, {y})"
        );
        let res = tmp.path().join(format!("{name}-res"));
        let out =
            waymark(&["run", seq_dir.to_str().unwrap(), "--variants", "r_and_t", "--results", res.to_str().unwrap()]);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
    }
}

/// `import colmap --images --learn` learns the model's appearance at the
/// model's own poses: the shipped hallway solved, exported and imported
/// with its frames, every one of its 24 points carries descriptors (192
/// from 10 frames, measured). The imported sequence with no observations,
/// every frame solved from nothing (`--tracking off`): the first 6 frames
/// are found (measured; the later ones see too few of the 24 points: 8-11
/// inliers of the 12 pose from nothing needs, and fail), each within 0.5 %
/// of the mean distance to the model of the imported pose (measured: at
/// most 0.079 ft, about 0.3 %), and none is `ok` and off. The control,
/// imported without `--learn`: no descriptors, and no frame is found.
#[test]
fn a_colmap_import_with_its_images_learns_and_finds_frames_from_nothing() {
    let (tmp, exp, _) = exported();
    let frames = Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway/frames");
    let found = |learn: bool| -> (usize, Vec<usize>) {
        let seq_dir = tmp.path().join(format!("learned-{learn}"));
        let (e, s, f) = (exp.to_str().unwrap(), seq_dir.to_str().unwrap(), frames.to_str().unwrap());
        let mut args = vec!["import", "colmap", e, "--out", s, "--images", f];
        if learn {
            args.push("--learn");
        }
        ok(&args);
        let seq = waymark::io::sequence::read_sequence(&seq_dir).unwrap();
        let described =
            seq.model.points.iter().filter(|p| seq.model.appearance.get(&p.id).is_some_and(|d| !d.is_empty())).count();
        std::fs::remove_file(seq_dir.join("observations.csv")).unwrap();
        let res = tmp.path().join(format!("res-{learn}"));
        ok(&[
            "run",
            s,
            "--tracking",
            "off",
            "--variants",
            "msac_mod",
            "--images",
            "none",
            "--results",
            res.to_str().unwrap(),
        ]);
        let poses: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
        let mut ok_frames = Vec::new();
        for p in poses.as_array().unwrap().iter().filter(|p| p["status"] == "ok") {
            let f = p["frame"].as_u64().unwrap() as usize;
            let c: Vec<f64> = p["center"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            let truth = seq.ground_truth[&f].center();
            let depth =
                seq.model.points.iter().map(|m| (m.xyz - truth).norm()).sum::<f64>() / seq.model.points.len() as f64;
            let off = (waymark::geometry::Vec3::new(c[0], c[1], c[2]) - truth).norm() / depth;
            assert!(off < 0.005, "frame {f}: {:.2} % of the depth off", 100.0 * off);
            ok_frames.push(f);
        }
        (described, ok_frames)
    };
    let (described, frames_found) = found(true);
    assert_eq!(described, 24, "points with descriptors");
    assert!(frames_found.len() >= 6, "found from nothing: {frames_found:?}");
    let (none, control) = found(false);
    assert_eq!((none, control.len()), (0, 0), "without --learn: {none} described, {control:?} found");
}
