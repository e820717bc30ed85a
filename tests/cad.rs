//! CAD models in: ViSP's teabox `.cao` (read in place from the datasets'
//! folder) imported as corners, edges and faces; a sequence whose
//! `sequence.toml` names a `.cao` file as its model runs as with the
//! `model.json` that `waymark import cad` writes from it.

mod common;

use std::path::Path;
use waymark::geometry::Vec3;

/// The teabox: 8 corners, 12 edges (each side of two faces once), 6 faces
/// whose normals point out of the box; the written model.json reads back as
/// the same model.
#[test]
fn teabox_imports_as_its_corners_edges_and_faces() {
    let Some(dir) = common::dataset("visp-teabox") else { return };
    let cao = dir.join("teabox.cao");
    let m = waymark::cad::read(&cao).unwrap();
    assert_eq!((m.points.len(), m.lines.len(), m.faces.len()), (8, 12, 6));
    let center = m.points.iter().map(|p| p.xyz).sum::<Vec3>() / 8.0;
    for f in &m.faces {
        let c = f.vertices.iter().sum::<Vec3>() / f.vertices.len() as f64;
        let n = f.normal().unwrap();
        assert!(n.dot(&(c - center).normalize()) > 0.999, "face {}: normal {n:?} does not point out", f.id);
    }
    // every edge is a side of exactly two faces (a closed box)
    for l in &m.lines {
        let sides = m
            .faces
            .iter()
            .filter(|f| {
                let k = f.vertices.len();
                (0..k).any(|i| {
                    let (a, b) = (f.vertices[i], f.vertices[(i + 1) % k]);
                    (a == l.a && b == l.b) || (a == l.b && b == l.a)
                })
            })
            .count();
        assert_eq!(sides, 2, "edge {} is a side of {sides} faces", l.id);
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("teabox.json");
    let report = waymark::cad::import(&cao, &out).unwrap();
    assert!(report.contains("8 points, 12 lines, 6 faces"), "{report}");
    // a sequence naming either file reads the same model
    for model in ["teabox.cao", "teabox.json"] {
        let seq = tiny_sequence(tmp.path(), model);
        if model.ends_with(".cao") {
            std::fs::copy(&cao, seq.join("teabox.cao")).unwrap();
        } else {
            std::fs::copy(&out, seq.join("teabox.json")).unwrap();
        }
        let read = waymark::sequence::read_sequence(&seq).unwrap();
        assert_eq!(read.model, m, "{model}");
    }
}

/// A sequence folder with no observations yet, its model the file `model`.
fn tiny_sequence(root: &Path, model: &str) -> std::path::PathBuf {
    let seq = root.join(model.replace('.', "_"));
    std::fs::create_dir_all(&seq).unwrap();
    let toml = format!(
        "format = \"waymark-sequence/1\"\nname = \"teabox\"\nunits = \"m\"\nmodel = \"{model}\"\n\n\
         [camera]\nwidth = 640\nheight = 480\nfx = 600.0\nfy = 600.0\ncx = 320.0\ncy = 240.0\n\n[noise]\npixel_sigma = 1.0\n"
    );
    std::fs::write(seq.join("sequence.toml"), toml).unwrap();
    std::fs::write(seq.join("observations.csv"), "frame,kind,id,u,v,u2,v2\n").unwrap();
    seq
}

/// A box of `.cao` corners observed in two frames: `waymark run` on the
/// sequence naming the `.cao` gives the poses the `model.json` written from
/// it gives (the same numbers), every frame `ok`.
#[test]
fn a_sequence_runs_on_a_cao_model() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    // a 2 x 1 x 1 box 6 units ahead, corners counter-clockwise from outside
    let pts = [
        [-1.0, -0.5, 5.5],
        [1.0, -0.5, 5.5],
        [1.0, 0.5, 5.5],
        [-1.0, 0.5, 5.5],
        [-1.0, -0.5, 6.5],
        [1.0, -0.5, 6.5],
        [1.0, 0.5, 6.5],
        [-1.0, 0.5, 6.5],
    ];
    let mut cao = String::from("V1\n8\n");
    for p in &pts {
        cao += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    cao += "0\n0\n6\n4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7\n0\n0\n";
    let seq = tiny_sequence(root, "box.cao");
    std::fs::write(seq.join("box.cao"), &cao).unwrap();
    // each corner seen from two camera centers, 0.3 px off in a fixed pattern
    let mut obs = String::from("frame,kind,id,u,v,u2,v2\n");
    for f in 0..2 {
        let c = Vec3::new(0.2 * f as f64, 0.1, 0.0);
        for (i, p) in pts.iter().enumerate() {
            let x = Vec3::new(p[0], p[1], p[2]) - c;
            let (du, dv) = (0.3 * ((i + f) % 3) as f64 - 0.3, 0.3 * ((i * 2 + f) % 3) as f64 - 0.3);
            obs += &format!("{f},point,p{i},{},{},,\n", 600.0 * x.x / x.z + 320.0 + du, 600.0 * x.y / x.z + 240.0 + dv);
        }
    }
    std::fs::write(seq.join("observations.csv"), &obs).unwrap();
    let json_seq = tiny_sequence(root, "box.json");
    waymark::cad::import(&seq.join("box.cao"), &json_seq.join("box.json")).unwrap();
    std::fs::write(json_seq.join("observations.csv"), &obs).unwrap();
    let bin = env!("CARGO_BIN_EXE_waymark");
    let mut poses = Vec::new();
    for s in [&seq, &json_seq] {
        let res = s.join("res");
        let out = std::process::Command::new(bin)
            .args(["run", s.to_str().unwrap(), "--variants", "r_and_t_mod", "--results", res.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let p: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(res.join("poses.json")).unwrap()).unwrap();
        assert_eq!(p.len(), 2);
        for r in &p {
            assert_eq!(r["status"], "ok", "{r}");
            // the center within 1 % of the depth (6 units) of the truth
            let c = Vec3::new(
                r["center"][0].as_f64().unwrap(),
                r["center"][1].as_f64().unwrap(),
                r["center"][2].as_f64().unwrap(),
            );
            let truth = Vec3::new(0.2 * r["frame"].as_f64().unwrap(), 0.1, 0.0);
            assert!((c - truth).norm() < 0.06, "frame {}: center {c:?}", r["frame"]);
        }
        poses.push(p.iter().map(|r| r["center"].clone()).collect::<Vec<_>>());
    }
    assert_eq!(poses[0], poses[1], "the .cao and its model.json give other poses");
}
