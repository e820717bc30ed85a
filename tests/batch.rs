//! `waymark batch` and `waymark compare`: many sequences, sharded or not,
//! give one table.

use std::path::Path;
use std::process::Command;

fn waymark(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_waymark")).args(args).output().expect("runs");
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// Three sequences (two hallways, one with 20 % mismatches, and the box):
/// `batch` unsharded, and `--shard 1/2` and `--shard 2/2` into one
/// directory, then `compare`: the same table (the time columns are not in
/// it), every sequence with its results folder, the unsharded one with its
/// recordings; and a sequence that cannot be read is reported while the
/// others run (exit status 1).
#[test]
fn shards_compare_to_the_unsharded_batch() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    waymark(&["synth", "hallway", "--out", &s(&d.join("hall1")), "--frames", "4"]);
    waymark(&["synth", "hallway", "--out", &s(&d.join("hall2")), "--frames", "4", "--seed", "2", "--outliers", "0.2"]);
    waymark(&["synth", "box", "--out", &s(&d.join("box")), "--frames", "4"]);
    // a manifest for one of them, relative to its own folder
    std::fs::write(d.join("list.txt"), "# the box\nbox\n").unwrap();
    let seqs = [s(&d.join("hall2")), s(&d.join("hall1"))];
    let run = |out: &str, extra: &[&str]| {
        let mut args = vec!["batch", &seqs[0], &seqs[1], "--manifest"];
        let m = s(&d.join("list.txt"));
        args.push(&m);
        let o = s(&d.join(out));
        args.extend(["--out-dir", &o, "--variants", "r_and_t_mod,msac_mod", "--images", "none"]);
        args.extend(extra);
        waymark(&args);
    };
    run("all", &[]);
    run("sharded", &["--shard", "1/2", "--no-recording"]);
    run("sharded", &["--shard", "2/2", "--no-recording"]);
    for name in ["box", "hall1", "hall2"] {
        assert!(d.join("all").join(name).join("poses.json").is_file(), "{name}");
        assert!(d.join("all").join(format!("{name}.rrd")).is_file(), "{name}");
        assert!(d.join("sharded").join(name).join("poses.json").is_file(), "{name}");
    }
    let table = |dir: &str| String::from_utf8(waymark(&["compare", &s(&d.join(dir)), "--csv"]).stdout).unwrap();
    let (all, sharded) = (table("all"), table("sharded"));
    assert_eq!(all, sharded);
    assert_eq!(all.lines().count(), 4, "{all}");
    assert!(all.lines().any(|l| l.starts_with("hall2,4,4/4")), "msac_mod solves the mismatched hallway:\n{all}");
    // and one recording of all the runs, the shards' included
    let rrd = d.join("compare.rrd");
    let out = waymark(&["compare", &s(&d.join("all")), &s(&d.join("sharded")), "--out", &s(&rrd)]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("(12 runs)"), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::metadata(&rrd).unwrap().len() > 1000);
    // a damaged sequence is reported, the others run
    let out = Command::new(env!("CARGO_BIN_EXE_waymark"))
        .args(["batch", &seqs[1], &s(&d.join("missing")), "--out-dir", &s(&d.join("partial")), "--no-recording"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing"));
    assert!(d.join("partial").join("hall1").join("poses.json").is_file());
}
