//! `waymark import vgg` on every published Oxford layout, built here from
//! the Model House files (read in place from ../shared, never copied into
//! the repository): the same sequence from each, the world's handedness
//! read from the data, and each inconsistency named with its file and line.

mod common;

use std::path::{Path, PathBuf};
use waymark::estimators::Variant;
use waymark::pipeline::{solve_sequence, Features, RunOptions};

fn house() -> PathBuf {
    common::data_root().join("vgg-model-house")
}

/// Whether the Model House is there (else the test is skipped, and says so).
fn have_house() -> bool {
    common::dataset("vgg-model-house").is_some()
}

/// The sequence's text files (the frames aside), for comparing imports.
const TEXT_FILES: [&str; 5] = ["sequence.toml", "model.json", "observations.csv", "cameras.csv", "ground_truth.csv"];

fn import(dir: &Path, out: &Path) -> Result<String, String> {
    waymark::io::oxford::import(dir, out, 1.0, 1).map_err(|e| e.to_string())
}

fn same_sequence(a: &Path, b: &Path) {
    for f in TEXT_FILES {
        let (x, y) = (std::fs::read_to_string(a.join(f)).unwrap(), std::fs::read_to_string(b.join(f)).unwrap());
        // the name line holds the dataset folder's name
        let strip = |t: &str| t.lines().filter(|l| !l.starts_with("name = ")).collect::<Vec<_>>().join("\n");
        assert_eq!(strip(&x), strip(&y), "{f} differs between {} and {}", a.display(), b.display());
    }
}

/// Copies `from` to `to`, creating the folder.
fn put(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.parent().unwrap()).unwrap();
    std::fs::copy(from, to).unwrap();
}

/// The Model House in the `2D/NNN` layout of Merton College and friends:
/// `2D/001.P`, `2D/001.corners`, `2D/001.lines`, `2D/nview-*`, `3D/p3d`,
/// `3D/l3d`, `images/001.jpg` (converted from PGM here).
fn two_d_layout(root: &Path) -> PathBuf {
    let (src, dst) = (house(), root.join("merton-style"));
    for v in 0..10 {
        let n = format!("{:03}", v + 1);
        put(&src.join(format!("3D/house.{v:03}.P")), &dst.join(format!("2D/{n}.P")));
        put(&src.join(format!("correspondences/house.{v:03}.corners")), &dst.join(format!("2D/{n}.corners")));
        put(&src.join(format!("correspondences/house.{v:03}.lines")), &dst.join(format!("2D/{n}.lines")));
        let img = image::open(src.join(format!("images/house.{v:03}.pgm"))).unwrap();
        std::fs::create_dir_all(dst.join("images")).unwrap();
        img.to_rgb8().save(dst.join(format!("images/{n}.jpg"))).unwrap();
    }
    for (a, b) in [
        ("correspondences/house.nview-corners", "2D/nview-corners"),
        ("correspondences/house.nview-lines", "2D/nview-lines"),
        ("3D/house.p3d", "3D/p3d"),
        ("3D/house.l3d", "3D/l3d"),
    ] {
        put(&src.join(a), &dst.join(b));
    }
    dst
}

/// Every file of the Model House in one folder, names as published.
fn flat_layout(root: &Path) -> PathBuf {
    let dst = root.join("flat");
    for sub in ["3D", "correspondences", "images"] {
        for e in std::fs::read_dir(house().join(sub)).unwrap() {
            let p = e.unwrap().path();
            if !p.file_name().unwrap().to_string_lossy().starts_with("README") {
                put(&p, &dst.join(p.file_name().unwrap()));
            }
        }
    }
    dst
}

#[test]
fn every_layout_gives_the_same_sequence() {
    if !have_house() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let own = tmp.path().join("own");
    let report = import(&house(), &own).unwrap();
    assert!(report.contains("layout NAME.NNN") && report.contains("point-reflected"), "{report}");
    for (dir, layout) in [(two_d_layout(tmp.path()), "2D/NNN"), (flat_layout(tmp.path()), "flat")] {
        let out = tmp.path().join(format!("from-{layout}").replace('/', "-"));
        let report = import(&dir, &out).unwrap();
        assert!(report.contains(&format!("layout {layout}")), "{report}");
        same_sequence(&own, &out);
        let frames: Vec<_> = std::fs::read_dir(out.join("frames")).unwrap().collect();
        assert_eq!(frames.len(), 10);
    }
    // the JPEG frames are kept as they are
    assert!(tmp.path().join("from-2D-NNN/frames/0000.jpg").exists());
}

/// The same scene published with det M > 0 (P' = P diag(-1,-1,-1,1) and
/// X' = -X, written here): imported without reflection, it is the same
/// sequence, and r_and_t on the points finds every frame within 0.001
/// degree of its reference pose, absolutely (measured 0.0003 at worst).
#[test]
fn a_right_handed_world_is_imported_as_published() {
    if !have_house() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = flat_layout(tmp.path());
    let negate_rows = |path: &Path, cols: &[usize]| {
        let text = std::fs::read_to_string(path).unwrap();
        let out: Vec<String> = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
                v.iter()
                    .enumerate()
                    .map(|(i, x)| if cols.contains(&i) { -x } else { *x })
                    .map(|x| format!("{x:e}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect();
        std::fs::write(path, out.join("\n") + "\n").unwrap();
    };
    for v in 0..10 {
        negate_rows(&dir.join(format!("house.{v:03}.P")), &[0, 1, 2]);
    }
    negate_rows(&dir.join("house.p3d"), &[0, 1, 2]);
    negate_rows(&dir.join("house.l3d"), &[0, 1, 2, 3, 4, 5]);
    let (own, out) = (tmp.path().join("own"), tmp.path().join("right-handed"));
    import(&house(), &own).unwrap();
    let report = import(&dir, &out).unwrap();
    assert!(report.contains("world as published"), "{report}");
    let seq = waymark::io::sequence::read_sequence(&out).unwrap();
    let opts = RunOptions { variants: vec![Variant::RAndT], features: Features::Points, ..RunOptions::default() };
    let all = solve_sequence(&seq, &opts, &mut |_, _| {});
    let worst = all[0]
        .iter()
        .map(|r| r.ok_estimate().expect("ok").pose.angle_to(&seq.ground_truth[&r.frame]).to_degrees())
        .fold(0.0, f64::max);
    assert!(worst < 0.001, "worst rotation error {worst} deg");
    // the same scene: the model and the poses agree with the reflected import's
    let own_seq = waymark::io::sequence::read_sequence(&own).unwrap();
    for (f, p) in &own_seq.ground_truth {
        assert!(p.angle_to(&seq.ground_truth[f]) < 1e-9 && (p.center() - seq.ground_truth[f].center()).norm() < 1e-9);
    }
    let d = seq.model.points.iter().zip(&own_seq.model.points).map(|(a, b)| (a.xyz - b.xyz).norm()).fold(0.0, f64::max);
    assert!(d < 1e-9, "model points differ by {d}");
}

/// A change to a dataset folder that makes it inconsistent.
type Damage = Box<dyn Fn(&Path)>;

/// Files that are there but do not agree: each error names the file (and
/// the line where there is one) and what is wrong; nothing panics.
#[test]
fn inconsistent_datasets_are_named() {
    if !have_house() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Damage, Vec<&str>)> = vec![
        (
            "a view short of corners",
            Box::new(|d: &Path| std::fs::remove_file(d.join("house.009.corners")).unwrap()),
            vec!["9 *.corners files for 10 views", "layout flat"],
        ),
        (
            "an nview row with a column too few",
            Box::new(|d: &Path| {
                let p = d.join("house.nview-corners");
                let t = std::fs::read_to_string(&p).unwrap();
                let mut lines: Vec<String> = t.lines().map(String::from).collect();
                lines[2] = lines[2].split_whitespace().take(9).collect::<Vec<_>>().join(" ");
                std::fs::write(&p, lines.join("\n")).unwrap();
            }),
            vec!["house.nview-corners:3: 9 columns for 10 views"],
        ),
        (
            "an index past the end of a corners file",
            Box::new(|d: &Path| {
                let p = d.join("house.nview-corners");
                let t = std::fs::read_to_string(&p).unwrap();
                let mut lines: Vec<String> = t.lines().map(String::from).collect();
                let mut row: Vec<String> = lines[4].split_whitespace().map(String::from).collect();
                row[0] = "99999".into();
                lines[4] = row.join(" ");
                std::fs::write(&p, lines.join("\n")).unwrap();
            }),
            vec!["house.nview-corners:5: corner 99999 of view 0 is not in", "house.000.corners"],
        ),
        ("no 3D points", Box::new(|d: &Path| std::fs::remove_file(d.join("house.p3d")).unwrap()), vec!["no *p3d file"]),
        (
            "an image missing",
            Box::new(|d: &Path| std::fs::remove_file(d.join("house.004.pgm")).unwrap()),
            vec!["10 camera matrices (*.P) but 9 images"],
        ),
        (
            "a camera matrix that is not 3x4",
            Box::new(|d: &Path| std::fs::write(d.join("house.003.P"), "1 0 0 0\n0 1 0 0\n").unwrap()),
            vec!["house.003.P: a 3x4 matrix is expected"],
        ),
        (
            "nothing of the layouts",
            Box::new(|d: &Path| {
                for e in std::fs::read_dir(d).unwrap() {
                    let p = e.unwrap().path();
                    if p.extension().is_some_and(|x| x == "P") {
                        std::fs::remove_file(p).unwrap();
                    }
                }
            }),
            vec!["no Oxford multi-view layout found", "3D/", "2D/", "flat"],
        ),
    ];
    for (i, (what, damage, want)) in cases.iter().enumerate() {
        let root = tmp.path().join(format!("case{i}"));
        let dir = flat_layout(&root);
        damage(&dir);
        let err = import(&dir, &root.join("out")).expect_err(what);
        for w in want {
            assert!(err.contains(w), "{what}: '{err}' lacks '{w}'");
        }
    }
}
