//! `cargo bench --bench relocalize`: one pose from nothing at 640x480 (the
//! issue's goal: under 30 ms on this machine's 2 cores), and its parts:
//! keypoints and descriptors, matching to the learned appearance, the
//! consensus. ViSP's teabox (`WAYMARK_DATA`, default `../shared/datasets`;
//! skipped without it): its appearance learned on frame 0 at
//! `initial_pose.txt`'s pose, then frame 20 found from nothing.

use criterion::{black_box, Criterion};
use std::path::PathBuf;
use waymark::frontend::image::Gray;
use waymark::frontend::orb::{detect_and_describe, match_descriptors};
use waymark::frontend::relocalize::{learned_descriptors, pose_from_nothing, AppearanceOptions, Learner};
use waymark::geometry::{Intrinsics, Pose, Vec3};

fn teabox() -> Option<PathBuf> {
    let base = std::env::var_os("WAYMARK_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets"));
    let p = base.join("visp-teabox");
    p.is_dir().then_some(p)
}

fn main() {
    let Some(data) = teabox() else {
        println!("skipped: visp-teabox not found");
        return;
    };
    let mut c = Criterion::default().configure_from_args().sample_size(20);
    // a sequence of the teabox's frames 0 and 20 with its model, learned
    // on frame 0 at the pose the edge tracker solves from initial_pose.txt
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    for (i, f) in [0, 20].iter().enumerate() {
        std::fs::copy(data.join(format!("frames/{f:04}.png")), dir.join(format!("frames/{i:04}.png"))).unwrap();
    }
    std::fs::copy(data.join("teabox.cao"), dir.join("teabox.cao")).unwrap();
    // teabox.xml's camera, and initial_pose.txt's pose
    let xml = std::fs::read_to_string(data.join("teabox.xml")).unwrap();
    let tag = |t: &str| -> f64 {
        let open = format!("<{t}>");
        xml.split(&open).nth(1).unwrap().split("</").next().unwrap().trim().parse().unwrap()
    };
    let (fx, fy, cx, cy) = (tag("px"), tag("py"), tag("u0"), tag("v0"));
    let k = Intrinsics::new(640.0, 480.0, fx, fy, cx, cy);
    std::fs::write(
        dir.join("sequence.toml"),
        format!(
            "format = \"waymark-sequence/1\"\nname = \"teabox\"\nunits = \"m\"\nmodel = \"teabox.cao\"\nframes = \"frames\"\n\n\
             [camera]\nwidth = 640\nheight = 480\nfx = {fx}\nfy = {fy}\ncx = {cx}\ncy = {cy}\n\n[noise]\npixel_sigma = 1.5\n"
        ),
    )
    .unwrap();
    let seq = waymark::io::sequence::read_sequence(dir).unwrap();
    let text = std::fs::read_to_string(data.join("initial_pose.txt")).unwrap();
    let val = |key: &str| -> Vec<f64> {
        let line = text.lines().find(|l| l.starts_with(key)).unwrap();
        line.split('=').nth(1).unwrap().split_whitespace().map(|x| x.parse().unwrap()).collect()
    };
    let (t, tu) = (val("tx ty tz"), val("theta_u"));
    let r = waymark::geometry::exp_so3(&Vec3::new(tu[0], tu[1], tu[2]));
    let pose = Pose { rotation: r, translation: Vec3::new(t[0], t[1], t[2]) };
    let o = AppearanceOptions::default();
    let mut learner = Learner::new(o.clone(), Default::default(), Default::default());
    learner.add(&seq, 0, &pose, &waymark::geometry::Mat6::zeros(), &[]).unwrap();
    let mut model = seq.model.clone();
    learner.apply(&mut model);
    let learned = learned_descriptors(&model);
    let img = Gray::from_image(&image::open(dir.join("frames/0001.png")).unwrap());
    let robust = waymark::estimators::RobustOptions::default();
    let solve = waymark::estimators::SolveOptions::default();
    let (_, descs) = detect_and_describe(&img, &o.orb);
    println!(
        "{} learned descriptors on {} keypoints; {} in the frame",
        learned.len(),
        model.keypoints.len(),
        descs.len()
    );
    c.bench_function("keypoints and descriptors, 640x480", |b| b.iter(|| detect_and_describe(black_box(&img), &o.orb)));
    c.bench_function("matching to the learned appearance", |b| {
        b.iter(|| match_descriptors(black_box(&descs), &learned, &o.rule))
    });
    let pinhole = |uv: &waymark::geometry::Vec2| Some(*uv);
    c.bench_function("pose from nothing, 640x480", |b| {
        b.iter(|| pose_from_nothing(black_box(&img), &model, &learned, k, &pinhole, (&robust, &solve), &o).is_ok())
    });
    c.final_summary();
}
