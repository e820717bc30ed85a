//! Outputs held fixed across refactors: `waymark run` on the shipped
//! hallway (least squares with batch extension; robust variants), the
//! image front end on the hallway's rendered frames, and every
//! experiment's CSV at 10 trials and seed 3, compared with the files in
//! `tests/data/golden`. Numbers must agree to 1e-9 (relative, or absolute
//! below 1): a refactor may reorder a sum, not change a result. `time_ms`
//! is a measurement, not an output, and is skipped.
//!
//! Re-blessing (`WAYMARK_BLESS=1 cargo test --release --test golden`, and
//! only with the value 1) rewrites the files from the current code and
//! then compares them as any run does. It is for a change that is meant
//! to change a result, and only these:
//! - rounding: a reordered or fused sum that moves numbers by more than
//!   1e-9 but no more than 1e-6 relative (say the largest move);
//! - a deliberate change of behaviour that an issue asks for (an
//!   estimator, a verdict, a format), named in its commit with what moved
//!   (which frames, which fields, by how much) and why that is right.
//!
//! A refactor is never re-blessed: if it moves a golden number, it changed
//! behaviour. Every re-bless is listed in the session's closing note.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn golden() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden")
}

/// Blessing is asked for with `WAYMARK_BLESS=1` alone: any other value
/// (`0`, empty) is an ordinary comparison, so a stray variable cannot turn
/// the check off.
fn bless() -> bool {
    std::env::var("WAYMARK_BLESS").as_deref() == Ok("1")
}

fn waymark(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_waymark")).args(args).output().expect("runs");
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

fn same_json(a: &Value, b: &Value, at: &str) -> Result<(), String> {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if close(x, y) {
                Ok(())
            } else {
                Err(format!("{at}: {x} against {y}"))
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Err(format!("{at}: {} items against {}", x.len(), y.len()));
            }
            x.iter().zip(y).enumerate().try_for_each(|(i, (p, q))| same_json(p, q, &format!("{at}[{i}]")))
        }
        (Value::Object(x), Value::Object(y)) => {
            let keys = |m: &serde_json::Map<String, Value>| -> Vec<String> {
                m.keys().filter(|k| *k != "time_ms").cloned().collect()
            };
            if keys(x) != keys(y) {
                return Err(format!("{at}: keys {:?} against {:?}", keys(x), keys(y)));
            }
            keys(x).iter().try_for_each(|k| same_json(&x[k], &y[k], &format!("{at}.{k}")))
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{at}: {a} against {b}")),
    }
}

fn same_text(a: &str, b: &str, name: &str) -> Result<(), String> {
    let (la, lb): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
    if la.len() != lb.len() {
        return Err(format!("{name}: {} lines against {}", la.len(), lb.len()));
    }
    for (n, (x, y)) in la.iter().zip(&lb).enumerate() {
        let split = |l: &str| -> Vec<String> { l.split([',', ' ']).map(String::from).collect() };
        let (fx, fy) = (split(x), split(y));
        let same = fx.len() == fy.len()
            && fx.iter().zip(&fy).all(|(p, q)| match (p.parse::<f64>(), q.parse::<f64>()) {
                (Ok(p), Ok(q)) => close(p, q),
                _ => p == q,
            });
        if !same {
            return Err(format!("{name}:{}: '{x}' against '{y}'", n + 1));
        }
    }
    Ok(())
}

/// Compares every file of `dir` with `golden/name`, both ways: a golden
/// file the run did not write and a file the run wrote that has no golden
/// are differences too. Blessing first copies the run's files over the
/// golden ones, then compares all the same (a blessed run still proves
/// that what it wrote parses and reads back equal).
fn check_dir(dir: &Path, name: &str) {
    let want = golden().join(name);
    let listing = |d: &Path| -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
        v.sort();
        v
    };
    if bless() {
        std::fs::create_dir_all(&want).unwrap();
        for file in listing(&want) {
            std::fs::remove_file(want.join(file)).unwrap();
        }
        for file in listing(dir) {
            std::fs::copy(dir.join(&file), want.join(&file)).unwrap();
        }
        eprintln!("blessed {}: {} files", want.display(), listing(&want).len());
    }
    let mut problems = Vec::new();
    let (wrote, golden_files) = (listing(dir), listing(&want));
    for file in wrote.iter().filter(|f| !golden_files.contains(f)) {
        problems.push(format!("{file}: written, but there is no golden file"));
    }
    for file in golden_files {
        let w = want.join(&file);
        let Ok(a) = std::fs::read_to_string(dir.join(&file)) else {
            problems.push(format!("{file}: not written"));
            continue;
        };
        let b = std::fs::read_to_string(&w).unwrap();
        let r = if file.ends_with(".json") {
            match (serde_json::from_str::<Value>(&a), serde_json::from_str::<Value>(&b)) {
                (Ok(x), Ok(y)) => same_json(&x, &y, &file),
                _ => Err(format!("{file}: not JSON")),
            }
        } else {
            same_text(&a, &b, &file)
        };
        if let Err(e) = r {
            problems.push(e);
        }
    }
    assert!(problems.is_empty(), "{name} differs from the golden outputs:\n{}", problems.join("\n"));
}

/// The comparison itself: equal within 1e-9, a number moved past it, a
/// field renamed, a line lost; so that a comparison that always passed
/// (a bless left on, a filter too wide) fails here.
#[test]
fn the_comparison_sees_a_difference() {
    let a: Value = serde_json::json!({"frame": 3, "q": [1.0, 0.0], "status": "ok", "time_ms": 1.0});
    assert!(same_json(
        &a,
        &serde_json::json!({"frame": 3, "q": [1.0 + 1e-12, 0.0], "status": "ok", "time_ms": 9.0}),
        "p"
    )
    .is_ok());
    assert!(same_json(
        &a,
        &serde_json::json!({"frame": 3, "q": [1.0 + 1e-8, 0.0], "status": "ok", "time_ms": 1.0}),
        "p"
    )
    .is_err());
    assert!(same_json(&a, &serde_json::json!({"frame": 3, "q": [1.0, 0.0], "status": "suspect", "time_ms": 1.0}), "p")
        .is_err());
    assert!(same_json(&a, &serde_json::json!({"frame": 3, "quat": [1.0, 0.0], "status": "ok", "time_ms": 1.0}), "p")
        .is_err());
    assert!(same_json(&a, &serde_json::json!({"frame": 3, "q": [1.0], "status": "ok", "time_ms": 1.0}), "p").is_err());
    assert!(same_text("a,1.0\nb,2", "a,1.0000000000001\nb,2", "t").is_ok());
    assert!(same_text("a,1.0\nb,2", "a,1.0001\nb,2", "t").is_err());
    assert!(same_text("a,1.0\nb,2", "a,1.0", "t").is_err());
}

#[test]
fn shipped_hallway_outputs_are_unchanged() {
    let tmp = tempfile::tempdir().unwrap();
    let hallway = Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway");
    let res = tmp.path().join("ls");
    waymark(&["run", hallway.to_str().unwrap(), "--extend", "batch", "--results", res.to_str().unwrap()]);
    check_dir(&res, "hallway");
    let res = tmp.path().join("robust");
    let variants = "med_r_and_t_mod,msac_mod,tuk_wts";
    waymark(&["run", hallway.to_str().unwrap(), "--variants", variants, "--results", res.to_str().unwrap()]);
    check_dir(&res, "hallway-robust");
}

#[test]
fn front_end_outputs_are_unchanged() {
    use waymark::research::synth::{scene, synthesize, write, SynthOptions};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("frames-only");
    write(&synthesize(&scene("hallway", 10, 1).unwrap(), &SynthOptions::default()), &dir).unwrap();
    std::fs::remove_file(dir.join("observations.csv")).unwrap();
    let mut seq = waymark::io::sequence::read_sequence(&dir).unwrap();
    let gt = seq.ground_truth[&0];
    seq.priors
        .insert(0, waymark::io::sequence::PriorRecord { pose: gt, sigma_rot_deg: [1.0; 3], sigma_center: [0.5; 3] });
    waymark::io::sequence::write_sequence(&seq, &dir, true).unwrap();
    let res = tmp.path().join("res");
    waymark(&["run", dir.to_str().unwrap(), "--extend", "batch", "--results", res.to_str().unwrap()]);
    check_dir(&res, "frames-only");
}

#[test]
fn experiment_csvs_are_unchanged() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    std::fs::create_dir_all(&out).unwrap();
    for e in [
        "ls-lines",
        "fragmentation",
        "covariance",
        "sampling",
        "outliers",
        "box",
        "box-sequence",
        "consistency",
        "center-offset",
        "focal",
    ] {
        let csv = out.join(format!("{e}.csv"));
        waymark(&["experiment", e, "--trials", "10", "--seed", "3", "--csv", csv.to_str().unwrap()]);
    }
    check_dir(&out, "experiments");
}
