//! Moving-edge tracking over a sequence's frames, as a library user would
//! build it from `waymark::frontend::edges` (issue 28's prototype, not yet
//! a mode of the front end): frame 0 from its prior, each later frame
//! predicted at the last solved pose; the visible model lines searched,
//! solved robustly (`tuk_wts`, ViSP's Tukey weights), searched again from
//! that pose and solved again; each frame's verdict, its center error
//! against the ground truth when there is one, and the time per frame.
//!
//! ```sh
//! cargo build --release --examples
//! target/release/examples/edge_tracking SEQ [POSES.csv]
//! ```
//!
//! With a second argument, each solved frame's pose goes to that file as
//! `frame,qw,qx,qy,qz,tx,ty,tz` (world to camera, as `poses.json`'s `q`
//! and `t`), written whole at the end.
//!
//! It holds where the motion between frames stays within the search range
//! (8 px): the teabox video, synth sequences rendered with 40 frames or
//! more. Where it does not (synth hallway at 10 frames, 2.2 ft a frame),
//! sites lock on the wrong edges and a wrong pose can fit them: why this
//! is not yet a mode of `waymark run` (see issue 28).

use std::io::Write as _;
use std::time::Instant;

/// A line to stdout; a closed pipe (`| head`) ends the output, not the run.
macro_rules! out {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}
use waymark::estimators::{estimate, LineCorrespondence, PoseProblem, Prior, RobustOptions, SolveOptions, Variant};
use waymark::frontend::edges::{self, EdgeOptions, LineSites};
use waymark::frontend::image::Gray;
use waymark::model::visibility::{FaceAngles, Sight};

fn main() {
    let poses_out = std::env::args().nth(2);
    let mut poses = String::from("frame,qw,qx,qy,qz,tx,ty,tz\n");
    let Some(dir) = std::env::args().nth(1) else {
        eprintln!("usage: edge_tracking SEQUENCE_DIR [POSES.csv]");
        std::process::exit(2);
    };
    let seq = match waymark::io::sequence::read_sequence(std::path::Path::new(&dir)) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let Some(p0) = seq.priors.get(&0) else {
        eprintln!("{dir}: frame 0 needs a prior (priors.csv)");
        std::process::exit(1);
    };
    let prior0 = Prior::from_sigmas(p0.pose, p0.sigma_rot_deg, p0.sigma_center);
    let (o, solve) = (EdgeOptions::default(), SolveOptions::default());
    let mut sight = Sight::new(FaceAngles::default(), f64::INFINITY);
    let (mut pose, mut last) = (p0.pose, Vec::<LineSites>::new());
    let t_all = Instant::now();
    let (mut ok, mut errors) = (0, Vec::new());
    for f in 0..seq.n_frames {
        let t0 = Instant::now();
        let img = match image::open(&seq.frames[f]) {
            Ok(i) => Gray::from_image(&i),
            Err(e) => {
                out!("{f}: failed: {e}");
                continue;
            }
        };
        let k = seq.camera_for(f);
        let prior = (f == 0).then_some(&prior0);
        let mut result = Err("no search".to_string());
        let mut sites = Vec::new();
        for _ in 0..2 {
            let seen = sight.at(&seq.model, &k, &pose);
            sites = edges::track(&img, &seq.model, &k, &pose, seen.as_ref(), &last, &o);
            let mut problem = PoseProblem::new(k);
            problem.exact_line_ends = seq.model.exact_line_ends;
            for ls in &sites {
                let ml = &seq.model.lines[ls.line];
                for segment in edges::segments(ls) {
                    let (id, a, b, sigma) = (ml.id.clone(), ml.a, ml.b, seq.pixel_sigma);
                    problem.lines.push(LineCorrespondence {
                        id,
                        a,
                        b,
                        segment,
                        sigma,
                        model_cov: ml.cov,
                        end_sigma: None,
                    });
                }
            }
            result = estimate(&problem, Variant::TukWts, &pose, prior, &solve, &RobustOptions::default())
                .map_err(|e| e.to_string());
            match &result {
                Ok(e) => pose = e.pose,
                Err(_) => break,
            }
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        match result {
            Ok(e) => {
                let seen = sight.at(&seq.model, &k, &e.pose);
                sight.settle(seen);
                last = sites;
                let err = seq.ground_truth.get(&f).map(|g| (e.pose.center() - g.center()).norm());
                ok += usize::from(e.verdict.is_ok());
                errors.extend(err);
                let (q, t) = (e.pose.rotation.quaternion(), e.pose.translation);
                poses += &format!("{f},{},{},{},{},{},{},{}\n", q.w, q.i, q.j, q.k, t.x, t.y, t.z);
                let n: usize = last.iter().map(|l| l.sites.len()).sum();
                let err = err.map_or(String::new(), |x| format!(", center {x:.4} off"));
                out!("{f}: {} ({n} sites{err}) {ms:.1} ms", e.verdict.status());
            }
            Err(why) => {
                last.clear();
                sight.reset();
                out!("{f}: failed: {why} {ms:.1} ms");
            }
        }
    }
    if let Some(p) = poses_out {
        if let Err(e) = waymark::io::write_atomic(std::path::Path::new(&p), poses.as_bytes()) {
            eprintln!("{p}: {e}");
            std::process::exit(1);
        }
    }
    errors.sort_by(f64::total_cmp);
    let med = errors.get(errors.len() / 2).map_or(String::from("-"), |x| format!("{x:.4}"));
    let max = errors.last().map_or(String::from("-"), |x| format!("{x:.4}"));
    let per = t_all.elapsed().as_secs_f64() * 1e3 / seq.n_frames.max(1) as f64;
    out!("{ok}/{} ok; center error median {med}, max {max}; {per:.1} ms a frame", seq.n_frames);
}
