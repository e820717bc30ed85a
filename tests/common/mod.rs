//! What the integration tests share: where the external datasets are.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The folder of the datasets the tests may read (never copied into the
/// repository): `WAYMARK_DATA`, or `../shared/datasets` beside the
/// repository.
pub fn data_root() -> PathBuf {
    std::env::var_os("WAYMARK_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets"))
}

/// The dataset `name` under [`data_root`], or `None` after printing
/// `skipped: <name> not found at <path>` (to the terminal, past the test
/// harness' capture, so a passing run shows what it left out). With
/// `WAYMARK_REQUIRE_DATA=1` (as CI runs) a missing dataset fails the test.
pub fn dataset(name: &str) -> Option<PathBuf> {
    let p = data_root().join(name);
    if p.is_dir() {
        return Some(p);
    }
    assert!(
        std::env::var("WAYMARK_REQUIRE_DATA").as_deref() != Ok("1"),
        "{name} not found at {} (WAYMARK_REQUIRE_DATA=1; set WAYMARK_DATA to the datasets' folder)",
        p.display()
    );
    let _ = writeln!(std::io::stderr(), "skipped: {name} not found at {}", p.display());
    None
}

/// ViSP's teabox as a frames-only sequence: the model `model` (copied from
/// the dataset, `model_units` if given), the camera of `teabox.xml` (no
/// distortion), and frame 0's prior from `initial_pose.txt` (2 degrees, 1
/// cm: the pose was found by eye, 1-2 px).
#[allow(dead_code)] // (not every test binary uses it)
pub fn teabox_sequence(root: &Path, data: &Path, model: &str, model_units: Option<&str>) -> PathBuf {
    let seq = root.join(format!("teabox_{}", model.replace('.', "_")));
    std::fs::create_dir_all(&seq).unwrap();
    // (copied: a sequence's files stay inside its folder, links included)
    std::fs::create_dir_all(seq.join("frames")).unwrap();
    for e in std::fs::read_dir(data.join("frames")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), seq.join("frames").join(e.file_name())).unwrap();
    }
    let units = model_units.map(|u| format!("model_units = \"{u}\"\n")).unwrap_or_default();
    let toml = format!(
        "format = \"waymark-sequence/1\"\nname = \"teabox\"\nunits = \"m\"\nmodel = \"{model}\"\n{units}frames = \"frames\"\n\n\
         [camera]\nwidth = 640\nheight = 480\nfx = 839.21470\nfy = 839.44555\ncx = 325.66776\ncy = 243.69727\n\n\
         [noise]\npixel_sigma = 1.0\n"
    );
    std::fs::write(seq.join("sequence.toml"), toml).unwrap();
    let text = std::fs::read_to_string(data.join("initial_pose.txt")).unwrap();
    let nums = |key: &str| -> Vec<f64> {
        let l = text.lines().find(|l| l.starts_with(key)).unwrap();
        l.split('=').nth(1).unwrap().split_whitespace().map(|x| x.parse().unwrap()).collect()
    };
    let (q, t) = (nums("qw qx qy qz"), nums("tx ty tz"));
    let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
    let c = -(r.inverse() * waymark::geometry::Vec3::new(t[0], t[1], t[2]));
    std::fs::write(
        seq.join("priors.csv"),
        format!(
            "frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n0,{},{},{},{},{},{},{},2,0.01,0.01,0.01\n",
            q[0], q[1], q[2], q[3], c.x, c.y, c.z
        ),
    )
    .unwrap();
    seq
}
