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
    let m = waymark::io::cad::read(&cao).unwrap();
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
    let report = waymark::io::cad::import(&cao, &out).unwrap();
    assert!(report.contains("8 points, 12 lines, 6 faces"), "{report}");
    // a sequence naming either file reads the same model
    for model in ["teabox.cao", "teabox.json"] {
        let seq = tiny_sequence(tmp.path(), model);
        if model.ends_with(".cao") {
            std::fs::copy(&cao, seq.join("teabox.cao")).unwrap();
        } else {
            std::fs::copy(&out, seq.join("teabox.json")).unwrap();
        }
        let read = waymark::io::sequence::read_sequence(&seq).unwrap();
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
    waymark::io::cad::import(&seq.join("box.cao"), &json_seq.join("box.json")).unwrap();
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

/// The teabox video, frames only, its model read from `teabox.cao` and the
/// prior of `initial_pose.txt`: every frame `ok`, and no edge or corner the
/// solved pose cannot see matched in any frame. Hidden is judged
/// independently of the visibility code's 70 / 80 degree angles: on a
/// convex box an edge is hidden exactly when both its faces turn away from
/// the camera (past 90 degrees), a corner when all three do. At least 6
/// edges and 4 corners are matched a frame on average (9.6 and 5.2 seen in
/// the session that wrote this; the box shows 2-3 faces, 7-9 edges).
#[test]
fn the_teabox_matches_only_what_it_sees() {
    use waymark::estimators::Variant;
    use waymark::pipeline::{run_frontend, solve_sequence, NoObserver, RunOptions};
    let Some(data) = common::dataset("visp-teabox") else { return };
    let tmp = tempfile::tempdir().unwrap();
    let dir = common::teabox_sequence(tmp.path(), &data, "teabox.cao", None);
    std::fs::copy(data.join("teabox.cao"), dir.join("teabox.cao")).unwrap();
    let seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    assert_eq!(seq.n_frames, 39);
    let reps = run_frontend(&seq, &waymark::frontend::FrontendOptions::default(), &mut NoObserver).unwrap();
    let mut s = seq.clone();
    s.observations = reps.iter().flat_map(|r| r.observations.clone()).collect();
    let all = solve_sequence(
        &s,
        &RunOptions { variants: vec![Variant::MedRAndTMod], ..RunOptions::default() },
        &mut |_, _| {},
    );
    let faces_of = |x: &[Vec3]| -> Vec<usize> {
        (0..seq.model.faces.len())
            .filter(|&k| x.iter().all(|p| seq.model.faces[k].vertices.iter().any(|v| (v - p).norm() < 1e-12)))
            .collect()
    };
    let (mut lines, mut points) = (0, 0);
    for (r, rep) in all[0].iter().zip(&reps) {
        let e = r.result.as_ref().unwrap_or_else(|e| panic!("frame {}: {e}", r.frame));
        assert!(e.verdict.is_ok(), "frame {}: {}", r.frame, e.verdict.status());
        let c = e.pose.center();
        let turned_away = |fs: &[usize]| {
            fs.iter().all(|&k| {
                let f = &seq.model.faces[k];
                let m = f.vertices.iter().sum::<Vec3>() / f.vertices.len() as f64;
                f.normal().unwrap().dot(&(c - m)) < 0.0
            })
        };
        for (id, _) in &rep.matched_lines {
            let l = seq.model.lines.iter().find(|l| &l.id == id).unwrap();
            assert!(!turned_away(&faces_of(&[l.a, l.b])), "frame {}: hidden edge {id} matched", r.frame);
            lines += 1;
        }
        for (id, _, _) in &rep.matched {
            let p = seq.model.points.iter().find(|p| &p.id == id).unwrap();
            assert!(!turned_away(&faces_of(&[p.xyz])), "frame {}: hidden corner {id} matched", r.frame);
            points += 1;
        }
    }
    let n = all[0].len() as f64;
    eprintln!("teabox: {:.1} edges and {:.1} corners matched a frame", lines as f64 / n, points as f64 / n);
    assert!(lines as f64 >= 6.0 * n && points as f64 >= 4.0 * n, "{lines} edges, {points} corners in {n} frames");
}

/// The teabox's VRML file (`teabox.wrl`, as ViSP ships it) is the box its
/// `.cao` is: the same 8 corners, 12 edges and 6 faces with the same
/// outward normals; and the `.cao` scaled to millimetres, read with
/// `model_units = "mm"` into a sequence in metres, is the `.cao` again.
#[test]
fn the_teabox_vrml_and_a_model_in_mm_are_its_cao() {
    let Some(data) = common::dataset("visp-teabox") else { return };
    let cao = waymark::io::cad::read(&data.join("teabox.cao")).unwrap();
    let wrl = waymark::io::cad::read(&data.join("teabox.wrl")).unwrap();
    assert_eq!((wrl.points.len(), wrl.lines.len(), wrl.faces.len()), (8, 12, 6));
    let near = |a: &Vec3, b: &Vec3| (a - b).norm() < 1e-12;
    for p in &cao.points {
        assert!(wrl.points.iter().any(|q| near(&p.xyz, &q.xyz)), "corner {:?} not in the .wrl", p.xyz);
    }
    for l in &cao.lines {
        let same = |m: &waymark::model::ModelLine| {
            (near(&l.a, &m.a) && near(&l.b, &m.b)) || (near(&l.a, &m.b) && near(&l.b, &m.a))
        };
        assert!(wrl.lines.iter().any(same), "edge {} not in the .wrl", l.id);
    }
    let center = |f: &waymark::model::ModelFace| f.vertices.iter().sum::<Vec3>() / f.vertices.len() as f64;
    for f in &cao.faces {
        let g = wrl.faces.iter().find(|g| near(&center(f), &center(g))).unwrap_or_else(|| panic!("face {}", f.id));
        assert!(near(&f.normal().unwrap(), &g.normal().unwrap()), "face {}: normals differ", f.id);
    }
    // the .cao in mm
    let text = std::fs::read_to_string(data.join("teabox.cao")).unwrap();
    let mm: String = text
        .lines()
        .map(|l| {
            let w: Vec<&str> = l.split('#').next().unwrap_or_default().split_whitespace().collect();
            match w.iter().map(|x| x.parse::<f64>()).collect::<Result<Vec<_>, _>>() {
                Ok(v) if v.len() == 3 && l.contains('.') => format!("{} {} {}\n", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3),
                _ => format!("{l}\n"),
            }
        })
        .collect();
    let tmp = tempfile::tempdir().unwrap();
    let dir = common::teabox_sequence(tmp.path(), &data, "teabox_mm.cao", Some("mm"));
    std::fs::write(dir.join("teabox_mm.cao"), &mm).unwrap();
    let read = waymark::io::sequence::read_sequence(&dir).unwrap();
    assert!((read.model.points[1].xyz - cao.points[1].xyz).norm() < 1e-12, "{:?}", read.model.points[1]);
    let extent = |m: &waymark::model::Model| m.faces.iter().map(|f| f.extent()).fold(0.0, f64::max);
    assert!((extent(&read.model) - extent(&cao)).abs() < 1e-12);
    // an unknown unit is named
    std::fs::write(
        dir.join("sequence.toml"),
        std::fs::read_to_string(dir.join("sequence.toml")).unwrap().replace("\"mm\"", "\"furlong\""),
    )
    .unwrap();
    let e = waymark::io::sequence::read_sequence(&dir).unwrap_err().to_string();
    assert!(e.contains("sequence.toml") && e.contains("model_units") && e.contains("furlong"), "{e}");
}

/// Units that disagree show at the first known pose: a cube of 1 (its
/// file in mm, 0..1000) around a camera at (2, 0.5, 0.5) in m puts the
/// camera inside it, every face turned away, named with `units`; with
/// `model_units = "mm"` it is a 1 m cube 1 m in front of the camera and
/// reads. The same cube in m, read into a sequence in mm with the camera
/// 2000 mm away, would image 0.3 px across: named too.
#[test]
fn units_that_disagree_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let cube = |s: f64| {
        let mut cao = String::from("V1\n8\n");
        for (x, y, z) in [
            (0., 0., 0.),
            (1., 0., 0.),
            (1., 1., 0.),
            (0., 1., 0.),
            (0., 0., 1.),
            (1., 0., 1.),
            (1., 1., 1.),
            (0., 1., 1.),
        ] {
            cao += &format!("{} {} {}\n", x * s, y * s, z * s);
        }
        cao + "0\n0\n6\n4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7\n0\n0\n"
    };
    // the camera at `c` looking along -x at the cube's center
    let prior = |c: [f64; 3]| {
        let pose = waymark::geometry::Pose::look_at(&Vec3::from(c), &Vec3::new(-10.0, c[1], c[2]), &Vec3::z());
        let q = pose.rotation.quaternion();
        format!(
            "frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n0,{},{},{},{},{},{},{},1,0.01,0.01,0.01\n",
            q.w, q.i, q.j, q.k, c[0], c[1], c[2]
        )
    };
    let seq = tiny_sequence(tmp.path(), "cube.cao");
    std::fs::write(seq.join("cube.cao"), cube(1000.0)).unwrap();
    std::fs::write(seq.join("priors.csv"), prior([2.0, 0.5, 0.5])).unwrap();
    let e = waymark::io::sequence::read_sequence(&seq).unwrap_err().to_string();
    assert!(e.contains("sequence.toml") && e.contains("'units'") && e.contains("inside the model"), "{e}");
    let toml = std::fs::read_to_string(seq.join("sequence.toml")).unwrap();
    std::fs::write(
        seq.join("sequence.toml"),
        toml.replace("model = \"cube.cao\"", "model = \"cube.cao\"\nmodel_units = \"mm\""),
    )
    .unwrap();
    let read = waymark::io::sequence::read_sequence(&seq).unwrap();
    assert!((read.model.points[6].xyz - Vec3::new(1.0, 1.0, 1.0)).norm() < 1e-12);
    // the cube in m, the sequence in mm
    std::fs::write(seq.join("sequence.toml"), toml.replace("units = \"m\"", "units = \"mm\"")).unwrap();
    std::fs::write(seq.join("cube.cao"), cube(1.0)).unwrap();
    std::fs::write(seq.join("priors.csv"), prior([2000.0, 0.5, 0.5])).unwrap();
    let e = waymark::io::sequence::read_sequence(&seq).unwrap_err().to_string();
    assert!(e.contains("'units'") && e.contains("px across"), "{e}");
}
