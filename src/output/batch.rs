//! Many sequences: `waymark batch` runs each in turn (one process per
//! shard: sequences are independent, and a fleet of them goes to the
//! user's scheduler, Slurm array jobs, GNU parallel or Kubernetes Indexed
//! Jobs, one command per shard), each with its results folder and
//! recording under one directory and one summary row per sequence and
//! variant; `waymark compare` merges the summaries of several directories
//! (or shards) into one table, variants side by side.

use crate::error::{Invalid, SeqError};
use crate::pipeline::Summary;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The columns of `summary.csv`, in order.
pub const COLUMNS: [&str; 14] = [
    "sequence",
    "variant",
    "frames",
    "ok",
    "suspect",
    "failed",
    "sigma0_median",
    "rot_err_deg_median",
    "rot_err_deg_max",
    "center_err_median",
    "center_err_max",
    "mean_inliers",
    "mean_ms",
    "total_ms",
];

/// One row of a summary: a sequence solved by a variant.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub sequence: String,
    pub variant: String,
    /// The other columns as written (empty where there is no value).
    pub values: Vec<String>,
}

/// `I/N` (1-based): shard I of N.
pub fn parse_shard(s: &str) -> Result<(usize, usize), Invalid> {
    let bad = || Invalid(format!("--shard '{s}': expected I/N with 1 <= I <= N"));
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if i == 0 || n == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

/// The sequences of a manifest: one folder a line (relative to the
/// manifest's own folder), blank lines and `#` comments skipped.
pub fn read_manifest(path: &Path) -> Result<Vec<PathBuf>, SeqError> {
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, e.to_string()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    Ok(text
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .map(|l| if Path::new(l).is_absolute() { PathBuf::from(l) } else { base.join(l) })
        .collect())
}

/// The sequences shard `(i, n)` takes: every n-th of the sorted list,
/// starting at the i-th, so that the shards of one list are disjoint and
/// cover it whatever order the list was given in.
pub fn shard(mut seqs: Vec<PathBuf>, (i, n): (usize, usize)) -> Vec<PathBuf> {
    seqs.sort();
    seqs.dedup();
    seqs.into_iter().enumerate().filter(|(k, _)| k % n == i - 1).map(|(_, p)| p).collect()
}

/// A sequence's name under the output directory: its folder name, with
/// its parent's prepended when two sequences of the list share one.
pub fn names(seqs: &[PathBuf]) -> Vec<String> {
    let base = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or("sequence".into());
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    for s in seqs {
        *count.entry(base(s)).or_default() += 1;
    }
    seqs.iter()
        .map(|s| {
            let b = base(s);
            if count[&b] > 1 {
                let parent = s.parent().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned());
                format!("{}-{b}", parent.unwrap_or_default())
            } else {
                b
            }
        })
        .collect()
}

fn num(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.6}")).unwrap_or_default()
}

/// A run's rows, one per variant.
pub fn rows(sequence: &str, summaries: &[Summary]) -> Vec<Row> {
    summaries
        .iter()
        .map(|s| Row {
            sequence: sequence.to_string(),
            variant: s.variant.name().to_string(),
            values: vec![
                s.frames.to_string(),
                s.ok.to_string(),
                s.suspect.to_string(),
                s.failed.to_string(),
                num(s.median_sigma0),
                num(s.rot_err_deg.map(|r| r.0)),
                num(s.rot_err_deg.map(|r| r.1)),
                num(s.center_err.map(|r| r.0)),
                num(s.center_err.map(|r| r.1)),
                format!("{:.2}", s.mean_inliers),
                format!("{:.3}", s.mean_time_ms),
                format!("{:.1}", s.total_time_ms),
            ],
        })
        .collect()
}

/// The summary file of a shard: `summary.csv` unsharded, else
/// `summary.shard-I-of-N.csv`, so that the shards of one batch can share
/// an output directory.
pub fn summary_name(shard: Option<(usize, usize)>) -> String {
    match shard {
        Some((i, n)) if n > 1 => format!("summary.shard-{i}-of-{n}.csv"),
        _ => "summary.csv".into(),
    }
}

pub fn to_csv(rows: &[Row]) -> String {
    let mut s = COLUMNS.join(",") + "\n";
    for r in rows {
        s += &format!("{},{},{}\n", r.sequence, r.variant, r.values.join(","));
    }
    s
}

/// Every `summary*.csv` of the directories, merged and sorted by sequence
/// and variant; a row a directory repeats (the same sequence and variant
/// twice, e.g. one shard run twice) is an error naming both files. With
/// several directories (two days' runs of one dataset, say) each variant
/// is named `<directory>/<variant>`, so that the runs stand side by side.
pub fn read_summaries(dirs: &[PathBuf]) -> Result<Vec<Row>, SeqError> {
    let mut rows: BTreeMap<(String, String), (Row, PathBuf)> = BTreeMap::new();
    for d in dirs {
        let prefix = if dirs.len() > 1 {
            format!("{}/", d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default())
        } else {
            String::new()
        };
        let mut files: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| SeqError::file(d, e.to_string()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let n = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                n.starts_with("summary") && n.ends_with(".csv")
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(SeqError::file(d, "no summary.csv (is it a `waymark batch` output directory?)"));
        }
        for f in files {
            let text = std::fs::read_to_string(&f).map_err(|e| SeqError::file(&f, e.to_string()))?;
            let mut lines = text.lines();
            let header = lines.next().unwrap_or("");
            if header != COLUMNS.join(",") {
                return Err(SeqError::line(
                    &f,
                    1,
                    format!("not a waymark summary (expected the header {})", COLUMNS.join(",")),
                ));
            }
            for (k, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                let cells: Vec<&str> = line.split(',').collect();
                if cells.len() != COLUMNS.len() {
                    return Err(SeqError::line(
                        &f,
                        k + 2,
                        format!("{} fields, expected {}", cells.len(), COLUMNS.len()),
                    ));
                }
                let row = Row {
                    sequence: cells[0].to_string(),
                    variant: format!("{prefix}{}", cells[1]),
                    values: cells[2..].iter().map(|c| c.to_string()).collect(),
                };
                let key = (row.sequence.clone(), row.variant.clone());
                if let Some((_, other)) = rows.get(&key) {
                    let msg = format!("{} / {} is also in {}", key.0, key.1, other.display());
                    return Err(SeqError::line(&f, k + 2, msg));
                }
                rows.insert(key, (row, f.clone()));
            }
        }
    }
    Ok(rows.into_values().map(|(r, _)| r).collect())
}

/// The merged rows as one table a sequence a row, the variants side by
/// side (ok of frames, median center and rotation errors, median sigma0):
/// markdown, or CSV with the same columns.
pub fn compare_table(rows: &[Row], csv: bool) -> String {
    let variants: Vec<String> = {
        let mut v: Vec<String> = Vec::new();
        for r in rows {
            if !v.contains(&r.variant) {
                v.push(r.variant.clone());
            }
        }
        v
    };
    let col = |name: &str| COLUMNS.iter().position(|c| *c == name).expect("known column") - 2;
    let mut header = vec!["sequence".to_string(), "frames".to_string()];
    for v in &variants {
        for q in ["ok", "center_err_median", "rot_err_deg_median", "sigma0_median"] {
            header.push(format!("{v} {q}"));
        }
    }
    let mut by_seq: BTreeMap<&str, BTreeMap<&str, &Row>> = BTreeMap::new();
    for r in rows {
        by_seq.entry(&r.sequence).or_default().insert(&r.variant, r);
    }
    let mut body = Vec::new();
    for (seq, vs) in &by_seq {
        let frames = vs.values().next().map(|r| r.values[col("frames")].clone()).unwrap_or_default();
        let mut line = vec![seq.to_string(), frames];
        for v in &variants {
            match vs.get(v.as_str()) {
                Some(r) => {
                    line.push(format!("{}/{}", r.values[col("ok")], r.values[col("frames")]));
                    for q in ["center_err_median", "rot_err_deg_median", "sigma0_median"] {
                        line.push(r.values[col(q)].clone());
                    }
                }
                None => line.extend(std::iter::repeat_n(String::new(), 4)),
            }
        }
        body.push(line);
    }
    if csv {
        let mut s = header.iter().map(|h| h.replace(' ', ":")).collect::<Vec<_>>().join(",") + "\n";
        for l in body {
            s += &(l.join(",") + "\n");
        }
        s
    } else {
        let mut s = format!("| {} |\n", header.join(" | "));
        s += &format!("|{}\n", " --- |".repeat(header.len()));
        for l in body {
            s += &format!("| {} |\n", l.join(" | "));
        }
        s
    }
}

/// One run of a sequence by a variant, as its results folder holds it.
#[derive(Clone, Debug, Default)]
pub struct RunTrace {
    /// `<directory>/<sequence>`.
    pub label: String,
    pub variant: String,
    /// Per frame with a pose: (frame, camera center, sigma0, center error
    /// against `trajectory_ground_truth.tum` when there is one).
    pub frames: Vec<TraceFrame>,
}

/// (frame, camera center, sigma0, center error against the ground truth).
pub type TraceFrame = (usize, [f64; 3], Option<f64>, Option<f64>);

/// Every run of every results folder under the batch directories (the
/// folders `summary*.csv` names), for one recording that compares them.
pub fn read_traces(dirs: &[PathBuf]) -> Result<Vec<RunTrace>, SeqError> {
    let rows = read_summaries(dirs)?;
    let mut out = Vec::new();
    for d in dirs {
        let dname = d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let seqs: std::collections::BTreeSet<&str> = rows.iter().map(|r| r.sequence.as_str()).collect();
        for seq in seqs {
            let folder = d.join(seq);
            let poses = folder.join("poses.json");
            let Ok(text) = std::fs::read_to_string(&poses) else { continue };
            let records: Vec<serde_json::Value> =
                serde_json::from_str(&text).map_err(|e| SeqError::file(&poses, e.to_string()))?;
            let truth = read_tum_centers(&folder.join("trajectory_ground_truth.tum"));
            let mut by_variant: BTreeMap<String, RunTrace> = BTreeMap::new();
            for r in &records {
                let (Some(v), Some(f)) = (r["variant"].as_str(), r["frame"].as_u64()) else { continue };
                let c: Vec<f64> = r["center"].as_array().into_iter().flatten().filter_map(|x| x.as_f64()).collect();
                let t = by_variant.entry(v.to_string()).or_insert_with(|| RunTrace {
                    label: format!("{dname}/{seq}"),
                    variant: v.to_string(),
                    frames: Vec::new(),
                });
                if let [x, y, z] = c[..] {
                    let err = truth
                        .get(&(f as usize))
                        .map(|g| ((x - g[0]).powi(2) + (y - g[1]).powi(2) + (z - g[2]).powi(2)).sqrt());
                    t.frames.push((f as usize, [x, y, z], r["sigma0"].as_f64(), err));
                }
            }
            out.extend(by_variant.into_values());
        }
    }
    Ok(out)
}

/// Camera centers of a TUM file (`frame tx ty tz ...`); empty when absent.
fn read_tum_centers(path: &Path) -> BTreeMap<usize, [f64; 3]> {
    let Ok(text) = std::fs::read_to_string(path) else { return BTreeMap::new() };
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            let v: Vec<&str> = l.split_whitespace().collect();
            let f = v.first()?.parse().ok()?;
            let c = [v.get(1)?.parse().ok()?, v.get(2)?.parse().ok()?, v.get(3)?.parse().ok()?];
            Some((f, c))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Shards of a list are disjoint and cover it, whatever its order.
    #[test]
    fn shards_partition_the_sorted_list() {
        let list: Vec<PathBuf> = ["c", "a", "e", "b", "d"].iter().map(PathBuf::from).collect();
        let mut all: Vec<PathBuf> = (1..=2).flat_map(|i| shard(list.clone(), (i, 2))).collect();
        assert_eq!(shard(list.clone(), (1, 2)), ["a", "c", "e"].iter().map(PathBuf::from).collect::<Vec<_>>());
        all.sort();
        assert_eq!(all, shard(list, (1, 1)));
        assert_eq!(parse_shard("2/3").unwrap(), (2, 3));
        assert!(parse_shard("0/3").is_err() && parse_shard("4/3").is_err() && parse_shard("x").is_err());
        let n = names(&[PathBuf::from("a/house"), PathBuf::from("b/house"), PathBuf::from("b/box")]);
        assert_eq!(n, ["a-house", "b-house", "box"]);
    }
}
