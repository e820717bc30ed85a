//! Writing a sequence folder (for `waymark synth` and `waymark import`).
//! Frames are written by the caller into `frames/`; everything else here,
//! each file whole (temporary file, then rename).

use super::{Measurement, Sequence};
use crate::io::write_atomic;
use std::fmt::Write as _;
use std::path::Path;

fn g(v: f64) -> String {
    // shortest text that reads back to the same f64
    format!("{v}")
}

/// A sequence folder: `sequence.toml`, `model.json`, and each CSV file the
/// sequence has rows for; every file written whole (temporary, then renamed).
pub fn write_sequence(seq: &Sequence, dir: &Path, has_frames: bool) -> crate::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))?;
    write_atomic(&dir.join("sequence.toml"), sequence_toml(seq, has_frames).as_bytes())?;
    let model = serde_json::to_string_pretty(&seq.model.to_input_json()).map_err(|e| crate::Error::io(dir, e))?;
    write_atomic(&dir.join("model.json"), model.as_bytes())?;
    let files = [
        ("observations.csv", (!seq.observations.is_empty()).then(|| observations_csv(&seq.observations))),
        ("cameras.csv", (!seq.cameras.is_empty()).then(|| cameras_csv(seq))),
        ("priors.csv", (!seq.priors.is_empty()).then(|| priors_csv(seq))),
        ("ground_truth.csv", (!seq.ground_truth.is_empty()).then(|| ground_truth_csv(seq))),
        ("ground_truth_points.csv", (!seq.ground_truth_points.is_empty()).then(|| ground_truth_points_csv(seq))),
        ("ground_truth_lines.csv", (!seq.ground_truth_lines.is_empty()).then(|| ground_truth_lines_csv(seq))),
    ];
    for (name, text) in files {
        if let Some(text) = text {
            write_atomic(&dir.join(name), text.as_bytes())?;
        }
    }
    Ok(())
}

fn sequence_toml(seq: &Sequence, has_frames: bool) -> String {
    let k = &seq.camera;
    let mut t = String::new();
    let _ = writeln!(t, "format = \"{}\"", super::read::FORMAT);
    let _ = writeln!(t, "name = \"{}\"", seq.name);
    let _ = writeln!(t, "units = \"{}\"", seq.units);
    if has_frames {
        let _ = writeln!(t, "frames = \"frames\"");
    }
    let _ = writeln!(t, "\n[camera]\nwidth = {}\nheight = {}", k.width, k.height);
    let _ = writeln!(t, "fx = {}\nfy = {}\ncx = {}\ncy = {}\nskew = {}", g(k.fx), g(k.fy), g(k.cx), g(k.cy), g(k.skew));
    if !seq.lens.is_pinhole() {
        let _ = writeln!(t, "model = \"{}\"", seq.lens.model.name());
        for (n, v) in seq.lens.model.coefficients().iter().zip(seq.lens.values()) {
            let _ = writeln!(t, "{n} = {}", g(*v));
        }
    }
    let _ = writeln!(t, "\n[noise]\npixel_sigma = {}", g(seq.pixel_sigma));
    t
}

/// Per-frame intrinsics; lens columns when any frame's lens differs from
/// the [camera] one: every coefficient name, empty where the row's model lacks it.
fn cameras_csv(seq: &Sequence) -> String {
    let lensed = seq.cameras.keys().any(|f| seq.lens_for(*f) != seq.lens);
    const ALL: [&str; 8] = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"];
    let mut s = String::from("frame,fx,fy,cx,cy,skew");
    if lensed {
        s += ",model";
        for c in ALL {
            s += &format!(",{c}");
        }
    }
    s += "\n";
    for (f, k) in &seq.cameras {
        let _ = write!(s, "{f},{},{},{},{},{}", g(k.fx), g(k.fy), g(k.cx), g(k.cy), g(k.skew));
        if lensed {
            let l = seq.lens_for(*f);
            let _ = write!(s, ",{}", l.model.name());
            for c in ALL {
                let i = l.model.coefficients().iter().position(|n| *n == c);
                let _ = write!(s, ",{}", i.map(|i| g(l.values()[i])).unwrap_or_default());
            }
        }
        s += "\n";
    }
    s
}

fn priors_csv(seq: &Sequence) -> String {
    let mut s = String::from("frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n");
    for (f, p) in &seq.priors {
        let q = p.pose.rotation.quaternion();
        let c = p.pose.center();
        // the format has one orientation sigma for all three axes: the
        // largest, so that the prior written is never tighter
        let rot = p.sigma_rot_deg.iter().copied().fold(0.0, f64::max);
        let sc = p.sigma_center;
        let _ = writeln!(
            s,
            "{f},{},{},{},{},{},{},{},{},{},{},{}",
            g(q.w),
            g(q.i),
            g(q.j),
            g(q.k),
            g(c.x),
            g(c.y),
            g(c.z),
            g(rot),
            g(sc[0]),
            g(sc[1]),
            g(sc[2])
        );
    }
    s
}

fn ground_truth_csv(seq: &Sequence) -> String {
    let mut s = String::from("frame,qw,qx,qy,qz,tx,ty,tz\n");
    for (f, p) in &seq.ground_truth {
        let q = p.rotation.quaternion();
        let t = p.translation;
        let _ = writeln!(s, "{f},{},{},{},{},{},{},{}", g(q.w), g(q.i), g(q.j), g(q.k), g(t.x), g(t.y), g(t.z));
    }
    s
}

fn ground_truth_points_csv(seq: &Sequence) -> String {
    let mut s = String::from("id,x,y,z\n");
    for (id, p) in &seq.ground_truth_points {
        let _ = writeln!(s, "{id},{},{},{}", g(p.x), g(p.y), g(p.z));
    }
    s
}

fn ground_truth_lines_csv(seq: &Sequence) -> String {
    let mut s = String::from("id,ax,ay,az,bx,by,bz\n");
    for (id, (a, b)) in &seq.ground_truth_lines {
        let _ = writeln!(s, "{id},{},{},{},{},{},{}", g(a.x), g(a.y), g(a.z), g(b.x), g(b.y), g(b.z));
    }
    s
}

/// Observations in the `observations.csv` format, header included.
pub fn observations_csv(observations: &[crate::io::sequence::Observation]) -> String {
    let with_sigma = observations.iter().any(|o| o.sigma.is_some());
    let mut s = String::from(if with_sigma { "frame,kind,id,u,v,u2,v2,sigma\n" } else { "frame,kind,id,u,v,u2,v2\n" });
    for o in observations {
        let sig = if with_sigma { format!(",{}", o.sigma.map(g).unwrap_or_default()) } else { String::new() };
        match &o.measurement {
            Measurement::Point(p) => {
                let _ = writeln!(s, "{},point,{},{},{},,{sig}", o.frame, o.id, g(p.x), g(p.y));
            }
            Measurement::Line(l) => {
                let _ =
                    writeln!(s, "{},line,{},{},{},{},{}{sig}", o.frame, o.id, g(l.a.x), g(l.a.y), g(l.b.x), g(l.b.y));
            }
        }
    }
    s
}
