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

pub fn write_sequence(seq: &Sequence, dir: &Path, has_frames: bool) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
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
    write_atomic(&dir.join("sequence.toml"), t.as_bytes())?;

    let model = serde_json::to_string_pretty(&seq.model.to_input_json()).map_err(|e| e.to_string())?;
    write_atomic(&dir.join("model.json"), model.as_bytes())?;

    if !seq.observations.is_empty() {
        write_atomic(&dir.join("observations.csv"), observations_csv(&seq.observations).as_bytes())?;
    }
    if !seq.cameras.is_empty() {
        // lens columns when any frame's lens differs from the [camera] one:
        // every coefficient name, empty where the row's model lacks it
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
        write_atomic(&dir.join("cameras.csv"), s.as_bytes())?;
    }
    if !seq.priors.is_empty() {
        let mut s = String::from("frame,qw,qx,qy,qz,cx,cy,cz,sigma_rot_deg,sigma_cx,sigma_cy,sigma_cz\n");
        for (f, p) in &seq.priors {
            let q = p.pose.rotation.quaternion();
            let c = p.pose.center();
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
                // the format has one orientation sigma for all three axes:
                // the largest, so that the prior written is never tighter
                g(p.sigma_rot_deg.iter().copied().fold(0.0, f64::max)),
                g(p.sigma_center[0]),
                g(p.sigma_center[1]),
                g(p.sigma_center[2])
            );
        }
        write_atomic(&dir.join("priors.csv"), s.as_bytes())?;
    }
    if !seq.ground_truth.is_empty() {
        let mut s = String::from("frame,qw,qx,qy,qz,tx,ty,tz\n");
        for (f, p) in &seq.ground_truth {
            let q = p.rotation.quaternion();
            let t = p.translation;
            let _ = writeln!(s, "{f},{},{},{},{},{},{},{}", g(q.w), g(q.i), g(q.j), g(q.k), g(t.x), g(t.y), g(t.z));
        }
        write_atomic(&dir.join("ground_truth.csv"), s.as_bytes())?;
    }
    if !seq.ground_truth_points.is_empty() {
        let mut s = String::from("id,x,y,z\n");
        for (id, p) in &seq.ground_truth_points {
            let _ = writeln!(s, "{id},{},{},{}", g(p.x), g(p.y), g(p.z));
        }
        write_atomic(&dir.join("ground_truth_points.csv"), s.as_bytes())?;
    }
    if !seq.ground_truth_lines.is_empty() {
        let mut s = String::from("id,ax,ay,az,bx,by,bz\n");
        for (id, (a, b)) in &seq.ground_truth_lines {
            let _ = writeln!(s, "{id},{},{},{},{},{},{}", g(a.x), g(a.y), g(a.z), g(b.x), g(b.y), g(b.z));
        }
        write_atomic(&dir.join("ground_truth_lines.csv"), s.as_bytes())?;
    }
    Ok(())
}

/// Observations in the `observations.csv` format, header included.
pub fn observations_csv(observations: &[crate::sequence::Observation]) -> String {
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
