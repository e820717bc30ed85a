//! The `waymark` command line: parses, calls the library, prints.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use waymark::estimators::{estimate_pose, estimate_pose_without_initial, SamplingOptions, SolveOptions, Variant};
use waymark::geometry::RotationGroup;
use waymark::pipeline::{Features, Motion, RunOptions};
use waymark::problem_io::{self, ResultJson};

#[derive(Parser)]
#[command(name = "waymark", version, about = "Model-based camera pose and model extension from image sequences")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce one of the thesis' synthetic tables by Monte-Carlo.
    Experiment {
        /// ls-lines, fragmentation, covariance, sampling, outliers, box,
        /// box-sequence, consistency, center-offset or focal.
        name: String,
        /// Trials per row (default: the thesis' count).
        #[arg(long)]
        trials: Option<usize>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write the rows as CSV here.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
    /// Solve the pose problems of a JSON file; prints one JSON result per problem.
    Pose {
        file: PathBuf,
        #[arg(long, default_value = "r_and_t")]
        variant: Variant,
        /// Starting rotations when a problem has no `initial`: 12, 24 or 60.
        #[arg(long, default_value_t = 12)]
        samples: usize,
    },
    /// Project 3D points with a camera and pose from a JSON file.
    Project { file: PathBuf },
    /// Triangulate one point from its views in a JSON file (section 4.3).
    Triangulate { file: PathBuf },
    /// Solve every frame of a sequence folder with every variant; write a
    /// Rerun recording and a results folder.
    Run {
        /// The sequence folder (format 1, see the README).
        seq: PathBuf,
        /// Comma-separated estimators (default r_and_t,r_and_t_mod; with the
        /// image front end med_r_and_t_mod,msac_mod).
        #[arg(long, value_delimiter = ',')]
        variants: Option<Vec<Variant>>,
        /// Which correspondences to use: points, lines or both.
        #[arg(long, default_value = "both")]
        features: Features,
        /// The Rerun recording to write.
        #[arg(long)]
        out: Option<PathBuf>,
        /// The results folder (poses.json, model.json, trajectory_<variant>.tum).
        #[arg(long)]
        results: Option<PathBuf>,
        /// How the last good poses predict the next frame: static or constant-velocity.
        #[arg(long, default_value = "constant-velocity")]
        motion: Motion,
        /// Prior sigma on the predicted orientation, degrees (default: the prediction is a start only).
        #[arg(long)]
        prior_sigma_deg: Option<f64>,
        /// Prior sigma on the predicted camera center, model units.
        #[arg(long)]
        prior_sigma_center: Option<f64>,
        #[command(flatten)]
        robust: RobustArgs,
        /// Extend and refine the model by induced stereo (section 4.3): batch, or sequential:N.
        #[arg(long)]
        extend: Option<waymark::extension::ExtendMode>,
        /// The variant whose poses extension uses (default: the first of --variants).
        #[arg(long)]
        extend_with: Option<Variant>,
        /// The image front end (corners, tracks, segments, model-guided
        /// matching): auto runs it when the sequence has frames but no
        /// observations.csv.
        #[arg(long, default_value = "auto")]
        frontend: FrontendMode,
        /// Exit with status 2 (after writing everything) when any frame of
        /// any variant is not `ok`, so that scripts can gate on the verdicts.
        #[arg(long)]
        strict: bool,
    },
    /// Run the image front end alone and write what it found as observations.csv.
    Features {
        seq: PathBuf,
        /// The observations file to write.
        #[arg(long)]
        out: PathBuf,
        /// A Rerun recording of the detections, tracks and matches.
        #[arg(long)]
        rrd: Option<PathBuf>,
        /// Live tracks to keep (corners detected to top up). Default 400.
        #[arg(long, default_value_t = 400)]
        corners: usize,
    },
    /// Re-solve a sequence with the principal point moved and with the focal
    /// length scaled (thesis ch. 5); print the change in each frame's camera
    /// location and rotation against the unchanged run.
    Sensitivity {
        seq: PathBuf,
        #[arg(long, default_value = "r_and_t_mod")]
        variant: Variant,
        #[arg(long, default_value = "both")]
        features: Features,
        /// Principal point offsets, pixels: "dx,dy;dx,dy;..."
        #[arg(long)]
        center_offsets: Option<String>,
        /// Focal length scales: "s1,s2,..."
        #[arg(long)]
        focal_scales: Option<String>,
        /// Two frames whose shared points are triangulated: the depths under each setting (Table 5.2).
        #[arg(long)]
        pair: Option<String>,
        /// Write frame,setting,center_shift,center_shift_rel,rot_change_deg here.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// A Rerun recording with the unchanged and every perturbed run as variants.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Write a synthetic sequence with ground truth and rendered frames.
    Synth {
        /// hallway, outdoor or box.
        scene: String,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 10)]
        frames: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Image noise, pixels.
        #[arg(long, default_value_t = 1.0)]
        pixel_sigma: f64,
        /// Line end-point noise along the line, percent of its length.
        #[arg(long, default_value_t = 0.0)]
        along_line_pct: f64,
        /// Fraction of the model observations given a wrong id.
        #[arg(long, default_value_t = 0.0)]
        outliers: f64,
        /// Gaussian noise on the model coordinates, model units.
        #[arg(long, default_value_t = 0.0)]
        model_noise: f64,
    },
    /// Convert another dataset layout into a sequence folder.
    Import {
        /// The layout: vgg (the Oxford multi-view data).
        format: String,
        /// The dataset folder.
        dir: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Fraction of the 3D points and lines that form the model; the rest are tracks.
        #[arg(long, default_value_t = 1.0)]
        model_fraction: f64,
        /// Fraction of the lines that form the model (default: --model-fraction).
        #[arg(long)]
        line_fraction: Option<f64>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum FrontendMode {
    Auto,
    On,
    Off,
}

/// `println!` that is quiet when stdout has gone away (`waymark ... | head`).
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// The robust estimators' settings, named as the fields of `RobustOptions`
/// (defaults documented there).
#[derive(clap::Args)]
struct RobustArgs {
    /// Tukey's a, in units of the scale.
    #[arg(long, default_value_t = 4.0)]
    tukey_a: f64,
    /// Huber's a.
    #[arg(long, default_value_t = 1.345)]
    huber_a: f64,
    /// A fixed scale in units of the observations' sigma (default: eq. 3.5 from the residuals).
    #[arg(long)]
    scale: Option<f64>,
    /// Subset size m of LMedS and MSAC.
    #[arg(long, default_value_t = 6)]
    subset_size: usize,
    /// Subsets k (MSAC may stop earlier).
    #[arg(long, default_value_t = 500)]
    subsets: usize,
    /// Expected outlier fraction: LMedS then draws k from eq. 3.15.
    #[arg(long)]
    outlier_fraction: Option<f64>,
    /// Probability that one subset is outlier-free.
    #[arg(long, default_value_t = 0.99)]
    confidence: f64,
    /// The order statistic LMedS minimizes.
    #[arg(long, default_value_t = 0.5)]
    quantile: f64,
    /// Outliers lie beyond this many times the scale.
    #[arg(long, default_value_t = 2.0)]
    threshold: f64,
}

impl RobustArgs {
    fn options(&self) -> waymark::estimators::RobustOptions {
        waymark::estimators::RobustOptions {
            tukey_a: self.tukey_a,
            huber_a: self.huber_a,
            scale: self.scale,
            subset_size: self.subset_size,
            subsets: self.subsets,
            outlier_fraction: self.outlier_fraction,
            confidence: self.confidence,
            quantile: self.quantile,
            threshold: self.threshold,
            ..Default::default()
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("waymark: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The exit status of `waymark run --strict` when a frame is not `ok`.
const NOT_ALL_OK: u8 = 2;

fn run(cli: Cli) -> Result<ExitCode, String> {
    match cli.command {
        Command::Run {
            seq,
            variants,
            features,
            out,
            results,
            motion,
            prior_sigma_deg,
            prior_sigma_center,
            robust,
            extend,
            extend_with,
            frontend,
            strict,
        } => {
            let opts = RunOptions {
                variants: variants.clone().unwrap_or_default(),
                features,
                motion,
                prior_sigma_deg,
                prior_sigma_center,
                robust: robust.options(),
                ..RunOptions::default()
            };
            if extend.is_none() && extend_with.is_some() {
                return Err("--extend-with needs --extend".into());
            }
            let given = RunChoices { variants_given: variants.is_some(), extend, extend_with, frontend };
            let all_ok = run_sequence(&seq, &opts, out.as_deref(), results.as_deref(), given)?;
            if strict && !all_ok {
                eprintln!("waymark: --strict: not every frame is ok");
                return Ok(ExitCode::from(NOT_ALL_OK));
            }
            Ok(ExitCode::SUCCESS)
        }
        other => run_other(other).map(|()| ExitCode::SUCCESS),
    }
}

fn run_other(command: Command) -> Result<(), String> {
    match command {
        Command::Experiment { name, trials, seed, csv } => {
            let report = waymark::experiments::run(&name, trials, seed)?;
            {
                use std::io::Write as _;
                let _ = write!(std::io::stdout(), "{}", report.table);
            }
            if let Some(path) = csv {
                problem_io::write_atomic(&path, report.csv.as_bytes())?;
                eprintln!("wrote {}", path.display());
                for (suffix, csv) in &report.extra {
                    let p = waymark::experiments::suffixed(&path, suffix);
                    problem_io::write_atomic(&p, csv.as_bytes())?;
                    eprintln!("wrote {}", p.display());
                }
            }
            Ok(())
        }
        Command::Pose { file, variant, samples } => {
            let group = RotationGroup::from_size(samples)
                .ok_or_else(|| format!("--samples must be 12, 24 or 60, not {samples}"))?;
            let opts = SolveOptions::default();
            let sampling = SamplingOptions { group, refine: variant, ..SamplingOptions::default() };
            let mut out = Vec::new();
            for loaded in problem_io::read_problems(&file)? {
                let t0 = Instant::now();
                let result = match &loaded.initial {
                    Some(start) => estimate_pose(&loaded.problem, variant, start, None, &opts),
                    None => estimate_pose_without_initial(&loaded.problem, &sampling, &opts).map(|r| r.best),
                };
                out.push(ResultJson::from_result(&result, t0.elapsed().as_secs_f64() * 1e3));
            }
            let text =
                serde_json::to_string_pretty(&serde_json::json!({ "results": out })).map_err(|e| e.to_string())?;
            out!("{text}");
            Ok(())
        }
        Command::Triangulate { file } => {
            let views = problem_io::read_views(&file)?;
            // the point asked for is reported however loosely it is fixed (its
            // cov says how loosely): model extension's uncertainty gate is off
            let opts =
                waymark::extension::TriangulationOptions { max_relative_sigma: f64::INFINITY, ..Default::default() };
            let t = waymark::extension::triangulate(&views, &opts).map_err(|e| format!("{}: {e}", file.display()))?;
            let cov: Vec<f64> = t.cov.transpose().iter().copied().collect();
            out!(
                "{}",
                serde_json::json!({"xyz": [t.xyz.x, t.xyz.y, t.xyz.z], "cov": cov, "angle_deg": t.angle_deg, "n_views": t.n_views})
            );
            Ok(())
        }
        Command::Sensitivity { seq, variant, features, center_offsets, focal_scales, pair, csv, out } => {
            let mut settings = Vec::new();
            if center_offsets.is_none() && focal_scales.is_none() {
                settings.extend(waymark::sensitivity::parse_offsets("10,0;10,10;20,20")?);
                settings.extend(waymark::sensitivity::parse_scales("0.928,1.045")?);
            }
            if let Some(s) = &center_offsets {
                settings.extend(waymark::sensitivity::parse_offsets(s)?);
            }
            if let Some(s) = &focal_scales {
                settings.extend(waymark::sensitivity::parse_scales(s)?);
            }
            if settings.is_empty() {
                return Err("no settings: --center-offsets and --focal-scales are empty".into());
            }
            let pair = pair.map(|p| parse_pair(&p)).transpose()?;
            sensitivity(&seq, variant, features, &settings, pair, csv.as_deref(), out.as_deref())
        }
        Command::Project { file } => {
            let uv = problem_io::project(&file)?;
            out!("{}", serde_json::json!({ "uv": uv }));
            Ok(())
        }
        Command::Run { .. } => unreachable!("handled by run"),
        Command::Features { seq, out, rrd, corners } => {
            let seq = waymark::sequence::read_sequence(&seq).map_err(|e| e.to_string())?;
            if seq.frames.is_empty() {
                return Err(format!("{}: the sequence has no frames for the front end", seq.root.display()));
            }
            let mut rec = match &rrd {
                Some(p) => Some(waymark::recorder::Recorder::create_with(p, &seq, &[], true)?),
                None => None,
            };
            let mut fo = waymark::frontend::FrontendOptions::default();
            fo.tracker.target_tracks = corners;
            let (reps, log_err) = run_frontend(&seq, &fo, rec.as_mut());
            if let Some(e) = log_err {
                return Err(e);
            }
            let obs: Vec<_> = reps.iter().flat_map(|r| r.observations.clone()).collect();
            problem_io::write_atomic(&out, waymark::sequence::write::observations_csv(&obs).as_bytes())?;
            if let Some(r) = rec {
                r.finish()?;
            }
            out!(
                "{:>6} {:>8} {:>8} {:>9} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}  status",
                "frame",
                "corners",
                "tracks",
                "segments",
                "points",
                "lines",
                "rejected",
                "ms",
                "corner_ms",
                "track_ms",
                "seg_ms"
            );
            for r in &reps {
                out!(
                    "{:>6} {:>8} {:>8} {:>9} {:>8} {:>8} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>9.1}  {}",
                    r.frame,
                    r.corners.len(),
                    r.live_tracks,
                    r.segments.len(),
                    r.matched.len(),
                    r.matched_lines.len(),
                    r.rejected,
                    r.time_ms,
                    r.corner_ms,
                    r.track_ms,
                    r.segment_ms,
                    r.failure.as_deref().map(|w| format!("failed: {w}")).unwrap_or("ok".into())
                );
            }
            eprintln!("wrote {} ({} observations)", out.display(), obs.len());
            Ok(())
        }
        Command::Synth { scene, out, frames, seed, pixel_sigma, along_line_pct, outliers, model_noise } => {
            let opts =
                waymark::synth::SynthOptions { frames, seed, pixel_sigma, along_line_pct, outliers, model_noise };
            opts.check()?;
            let s = waymark::synth::scene(&scene, frames, seed)?;
            let made = waymark::synth::synthesize(&s, &opts);
            waymark::synth::write(&made, &out)?;
            eprintln!(
                "wrote {}: {} frames, {} observations ({} mismatched), {} model points, {} model lines, {} tracks",
                out.display(),
                made.sequence.n_frames,
                made.sequence.observations.len(),
                made.outliers.len(),
                made.sequence.model.points.len(),
                made.sequence.model.lines.len(),
                s.tracks.len()
            );
            Ok(())
        }
        Command::Import { format, dir, out, model_fraction, line_fraction, seed } => {
            if format != "vgg" {
                return Err(format!("unknown import format '{format}' (expected: vgg)"));
            }
            let lf = line_fraction.unwrap_or(model_fraction);
            let report = waymark::import_vgg::import_with(&dir, &out, model_fraction, lf, seed)?;
            eprintln!("{report}");
            Ok(())
        }
    }
}

fn parse_pair(s: &str) -> Result<(usize, usize), String> {
    let v: Vec<Option<usize>> = s.split(',').map(|x| x.trim().parse().ok()).collect();
    match v.as_slice() {
        [Some(i), Some(j)] if i != j => Ok((*i, *j)),
        _ => Err(format!("--pair '{s}': expected two different frame numbers 'I,J'")),
    }
}

/// `waymark sensitivity`: solve unchanged and under each setting; print
/// Tables 5.1/5.4 per setting and, with a pair, Table 5.2.
fn sensitivity(
    seq_dir: &std::path::Path,
    variant: Variant,
    features: Features,
    settings: &[waymark::sensitivity::Setting],
    pair: Option<(usize, usize)>,
    csv: Option<&std::path::Path>,
    out: Option<&std::path::Path>,
) -> Result<(), String> {
    use waymark::sensitivity::Setting;
    let seq = waymark::sequence::read_sequence(seq_dir).map_err(|e| e.to_string())?;
    if let Some((i, j)) = pair {
        if i.max(j) >= seq.n_frames {
            return Err(format!("--pair {i},{j}: the sequence has frames 0 to {}", seq.n_frames.saturating_sub(1)));
        }
    }
    let opts = RunOptions { variants: vec![variant], features, ..RunOptions::default() };
    let bar = indicatif::ProgressBar::new(settings.len() as u64 + 1);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let run = waymark::sensitivity::run(&seq, &opts, settings, &mut || bar.inc(1));
    bar.finish_and_clear();
    for r in &run.base {
        if let Err(why) = &r.result {
            eprintln!("frame {}, {variant} (unchanged): failed: {why}", r.frame);
        }
    }
    for (s, _, rs) in &run.runs {
        for r in rs {
            if let Err(why) = &r.result {
                eprintln!("frame {}, {variant} ({s}): failed: {why}", r.frame);
            }
        }
    }
    let changes = run.changes();
    out!("{} frames of {} ({}), {variant}, {features:?}", seq.n_frames, seq.name, seq_dir.display());
    for (s, _, _) in &run.runs {
        out!("\n{s}: change against the unchanged run ({})", seq.units);
        out!(
            "{:>6} {:>11} {:>11} {:>11} {:>11} {:>10} {:>10} {:>22}",
            "frame",
            "dC_x",
            "dC_y",
            "dC_z",
            "|dC|",
            "rel",
            "rot_deg",
            "axis (camera)"
        );
        for c in changes.iter().filter(|c| c.setting == *s) {
            out!(
                "{:>6} {:>11.4} {:>11.4} {:>11.4} {:>11.4} {:>10.5} {:>10.4} {:>7.3},{:>6.3},{:>6.3}",
                c.frame,
                c.center_shift.x,
                c.center_shift.y,
                c.center_shift.z,
                c.center_shift.norm(),
                c.center_shift_rel,
                c.rot_change_deg,
                c.rot_axis.x,
                c.rot_axis.y,
                c.rot_axis.z
            );
        }
        let mut rel: Vec<f64> = changes.iter().filter(|c| c.setting == *s).map(|c| c.center_shift_rel).collect();
        let mut rot: Vec<f64> = changes.iter().filter(|c| c.setting == *s).map(|c| c.rot_change_deg).collect();
        if !rel.is_empty() {
            rel.sort_by(f64::total_cmp);
            rot.sort_by(f64::total_cmp);
            let predicted = match s {
                Setting::Center { dx, dy } => {
                    format!(
                        "; first order (section 5.2): no location change, rotation {:.4} deg",
                        (dx.hypot(*dy) / seq.camera.focal()).atan().to_degrees()
                    )
                }
                Setting::Focal(_) => String::from("; first order (section 5.4): T_z alone"),
            };
            out!(
                "  median rel shift {:.5}, median rotation {:.4} deg over {} frames{predicted}",
                rel[rel.len() / 2],
                rot[rot.len() / 2],
                rel.len()
            );
        }
        if let Some((i, j)) = pair {
            let sr = run.runs.iter().find(|x| x.0 == *s).expect("setting run");
            let d = waymark::sensitivity::pair_depths(&seq, &run.base, &sr.1, &sr.2, (i, j), *s);
            out!("  pair {i},{j}: {} points seen in both", d.len());
            if !d.is_empty() {
                out!("  {:>14} {:>12} {:>12} {:>12} {:>14}", "id", "depth", "depth_set", "computed_%", "predicted_%");
                const SHOWN: usize = 15;
                for p in d.iter().take(SHOWN) {
                    let pred = p.predicted_pct.map(|v| format!("{v:.4}")).unwrap_or("-".into());
                    out!(
                        "  {:>14} {:>12.4} {:>12.4} {:>12.4} {:>14}",
                        p.id,
                        p.depth,
                        p.depth_setting,
                        p.computed_pct,
                        pred
                    );
                }
                if d.len() > SHOWN {
                    out!("  ... and {} more", d.len() - SHOWN);
                }
                let n = d.len() as f64;
                let mc = d.iter().map(|p| p.computed_pct.abs()).sum::<f64>() / n;
                let mp: Option<f64> =
                    d.iter().map(|p| p.predicted_pct.map(f64::abs)).sum::<Option<f64>>().map(|v| v / n);
                out!(
                    "  mean |depth error| computed {mc:.4} %, predicted (eq. 5.29) {}",
                    mp.map(|v| format!("{v:.4} %")).unwrap_or("-".into())
                );
            }
        }
    }
    if let Some(path) = csv {
        let mut text = String::from("frame,setting,center_shift,center_shift_rel,rot_change_deg\n");
        for c in &changes {
            text += &format!(
                "{},\"{}\",{},{},{}\n",
                c.frame,
                c.setting,
                waymark::experiments::num(c.center_shift.norm()),
                waymark::experiments::num(c.center_shift_rel),
                waymark::experiments::num(c.rot_change_deg)
            );
        }
        problem_io::write_atomic(path, text.as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = out {
        let names: Vec<String> =
            std::iter::once(variant.name().to_string()).chain(run.runs.iter().map(|(s, _, _)| s.entity())).collect();
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let mut rec = waymark::recorder::Recorder::create(path, &seq, &refs)?;
        for f in 0..seq.n_frames {
            let mut entries: Vec<(&str, &waymark::sequence::Sequence, &waymark::pipeline::FrameResult)> = Vec::new();
            if let Some(r) = run.base.get(f) {
                entries.push((refs[0], &seq, r));
            }
            for (k, (_, s, rs)) in run.runs.iter().enumerate() {
                if let Some(r) = rs.get(f) {
                    entries.push((refs[k + 1], s, r));
                }
            }
            let image = seq.frames.get(f).map(|p| waymark::recorder::encoded_image(p)).transpose()?;
            rec.log_frame_as(f, &entries, image.as_deref())?;
        }
        rec.finish()?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// What `waymark run` was told beyond the run options.
struct RunChoices {
    variants_given: bool,
    extend: Option<waymark::extension::ExtendMode>,
    extend_with: Option<Variant>,
    frontend: FrontendMode,
}

/// Runs the image front end with a progress bar, failures on stderr, and
/// each frame into the recording when there is one.
fn run_frontend(
    seq: &waymark::sequence::Sequence,
    fo: &waymark::frontend::FrontendOptions,
    mut rec: Option<&mut waymark::recorder::Recorder>,
) -> (Vec<waymark::frontend::FrameReport>, Option<String>) {
    let bar = indicatif::ProgressBar::new(seq.n_frames as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames (front end) {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut log_err = None;
    let reps = waymark::frontend::run(seq, fo, &mut |r| {
        if let Some(why) = &r.failure {
            bar.suspend(|| eprintln!("frame {}, front end: failed: {why}", r.frame));
        }
        if let Some(rec) = rec.as_deref_mut() {
            let image = seq.frames.get(r.frame).map(|p| waymark::recorder::encoded_image(p)).transpose();
            if let Err(e) = image.and_then(|img| rec.log_frontend(&seq.camera_for(r.frame), r, img.as_deref())) {
                log_err.get_or_insert(e);
            }
        }
        bar.inc(1);
    });
    bar.finish_and_clear();
    (reps, log_err)
}

/// `waymark run`: read, solve, log, write; prints the per-variant summary
/// and how the time split between the stages.
fn run_sequence(
    seq_dir: &std::path::Path,
    opts: &RunOptions,
    out: Option<&std::path::Path>,
    results: Option<&std::path::Path>,
    given: RunChoices,
) -> Result<bool, String> {
    let t_read = Instant::now();
    let seq = waymark::sequence::read_sequence(seq_dir).map_err(|e| e.to_string())?;
    let read_ms = t_read.elapsed().as_secs_f64() * 1e3;
    let use_fe = match given.frontend {
        FrontendMode::On => true,
        FrontendMode::Off => false,
        FrontendMode::Auto => !seq.frames.is_empty() && seq.observations.is_empty(),
    };
    if use_fe && seq.frames.is_empty() {
        return Err(format!("{}: --frontend on needs frames (the sequence has none)", seq_dir.display()));
    }
    let mut opts = opts.clone();
    if !given.variants_given {
        opts.variants =
            if use_fe { vec![Variant::MedRAndTMod, Variant::MsacMod] } else { vec![Variant::RAndT, Variant::RAndTMod] };
    }
    opts.check()?;
    let extend = match given.extend {
        Some(mode) => {
            let v = given.extend_with.unwrap_or(opts.variants[0]);
            if !opts.variants.contains(&v) {
                return Err(format!("--extend-with {v} is not one of --variants"));
            }
            Some((mode, v))
        }
        None => None,
    };
    let opts = &opts;
    let names: Vec<&str> = opts.variants.iter().map(|v| v.name()).collect();
    let mut recorder = match out {
        Some(p) => Some(waymark::recorder::Recorder::create_with(p, &seq, &names, use_fe)?),
        None => None,
    };
    // the image front end: its observations replace (or, with --frontend
    // on, extend) the sequence's
    let t_fe = Instant::now();
    let (seq, fe_reports) = if use_fe {
        // the front end matches the features the run asked for
        let fo = waymark::frontend::FrontendOptions { features: opts.features, ..Default::default() };
        let (reps, log_err) = run_frontend(&seq, &fo, recorder.as_mut());
        if let Some(e) = log_err {
            return Err(e);
        }
        let mut s = seq.clone();
        s.observations = reps.iter().flat_map(|r| r.observations.clone()).collect();
        (s, Some(reps))
    } else {
        (seq, None)
    };
    let fe_ms = t_fe.elapsed().as_secs_f64() * 1e3;
    let bar = indicatif::ProgressBar::new(seq.n_frames as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let (mut log_ms, mut log_err) = (0.0, None);
    let all = waymark::pipeline::run(&seq, opts, &mut |frame, rs| {
        for r in rs {
            if r.class() != waymark::pipeline::VerdictClass::Ok {
                bar.suspend(|| eprintln!("frame {frame}, {}: {}", r.variant, r.status()));
            }
        }
        if let Some(rec) = recorder.as_mut() {
            let t = Instant::now();
            let image = seq.frames.get(frame).map(|p| waymark::recorder::encoded_image(p)).transpose();
            let logged = image.and_then(|img| rec.log_frame(&seq, frame, rs, img.as_deref()));
            if let Err(e) = logged {
                log_err.get_or_insert(e);
            }
            log_ms += t.elapsed().as_secs_f64() * 1e3;
        }
        bar.inc(1);
    });
    bar.finish_and_clear();
    if let Some(e) = log_err {
        return Err(e);
    }
    // model extension and refinement from one variant's poses
    let mut model = seq.model.clone();
    let mut ext_line = None;
    if let Some((mode, v)) = extend {
        let vi = opts.variants.iter().position(|x| *x == v).expect("checked: among the variants");
        let eo = waymark::extension::ExtendOptions { mode, ..Default::default() };
        // the extension as it grows, shown at up to 200 frames; the last is the result
        let mut ext = None;
        for f in waymark::extension::snapshot_frames(seq.n_frames, 200) {
            let e = waymark::extension::extend_model(&seq, &all[vi][..=f], &eo);
            if let Some(rec) = recorder.as_mut() {
                let rays = waymark::extension::frame_rays(&seq, &all[vi][f], &e.model);
                let mean = waymark::extension::mean_error(&seq, &e.model).map(|m| m.0);
                rec.log_extension(&e.model, f, mean, &rays)?;
            }
            ext = Some(e);
        }
        let Some(ext) = ext else { return Err("the sequence has no frames".into()) };
        let mean = waymark::extension::mean_error(&seq, &ext.model);
        let skipped = if ext.skipped_frames > 0 {
            format!("; {} views of {} frame(s) not ok left out", ext.skipped_views, ext.skipped_frames)
        } else {
            String::new()
        };
        ext_line = Some(format!(
            "model extension ({v}, {mode:?}): {} new points, {} refined, {} tracks left out{skipped}{}",
            ext.count(waymark::model::Status::New),
            ext.count(waymark::model::Status::Refined),
            ext.rejected.len(),
            mean.map(|(m, n)| format!("; mean error against ground_truth_points {m:.4} over {n}")).unwrap_or_default()
        ));
        model = ext.model;
    }
    let t_write = Instant::now();
    if let Some(rec) = recorder {
        rec.finish()?;
    }
    if let Some(dir) = results {
        waymark::results::write_results(dir, &model, &all)?;
    }
    let write_ms = t_write.elapsed().as_secs_f64() * 1e3;
    let solve_ms: f64 = all.iter().flatten().map(|r| r.time_ms).sum();
    out!("{} frames of {} ({})", seq.n_frames, seq.name, seq_dir.display());
    let summaries: Vec<_> = all.iter().map(|v| waymark::pipeline::summarize(&seq, v)).collect();
    print_summary(&summaries);
    if let Some(line) = ext_line {
        out!("{line}");
    }
    if let Some(reps) = &fe_reports {
        let ok = reps.iter().filter(|r| r.failure.is_none()).count();
        let n = reps.len().max(1) as f64;
        out!(
            "front end: {ok}/{} frames matched; per frame {:.1} corners detected, {:.1} live tracks, {:.1} segments, {:.1} point and {:.1} line matches, {:.1} rejected; {:.1} ms",
            reps.len(),
            reps.iter().map(|r| r.corners.len()).sum::<usize>() as f64 / n,
            reps.iter().map(|r| r.live_tracks).sum::<usize>() as f64 / n,
            reps.iter().map(|r| r.segments.len()).sum::<usize>() as f64 / n,
            reps.iter().map(|r| r.matched.len()).sum::<usize>() as f64 / n,
            reps.iter().map(|r| r.matched_lines.len()).sum::<usize>() as f64 / n,
            reps.iter().map(|r| r.rejected).sum::<usize>() as f64 / n,
            reps.iter().map(|r| r.time_ms).sum::<f64>() / n
        );
    }
    let fe = if fe_reports.is_some() { format!("front end {fe_ms:.1} ms, ") } else { String::new() };
    out!(
        "time: reading {read_ms:.1} ms, {fe}solving {solve_ms:.1} ms, logging {log_ms:.1} ms, writing {write_ms:.1} ms"
    );
    Ok(summaries.iter().all(|s| s.ok == s.frames))
}

/// The per-variant table: verdict counts, median sigma0, errors against
/// ground truth over the `ok` frames (the suspect frames' on a line of their own).
fn print_summary(summaries: &[waymark::pipeline::Summary]) {
    out!(
        "{:<16} {:>7} {:>7} {:>6} {:>7} {:>11} {:>11} {:>10} {:>10} {:>7} {:>8} {:>9}",
        "variant",
        "ok",
        "suspect",
        "failed",
        "sigma0",
        "rot_med_deg",
        "rot_max_deg",
        "ctr_med",
        "ctr_max",
        "inliers",
        "mean_ms",
        "total_ms"
    );
    let f = |v: Option<(f64, f64)>, i: usize| {
        v.map(|x| format!("{:.4}", if i == 0 { x.0 } else { x.1 })).unwrap_or("-".into())
    };
    for s in summaries {
        out!(
            "{:<16} {:>3}/{:<3} {:>7} {:>6} {:>7} {:>11} {:>11} {:>10} {:>10} {:>7.1} {:>8.3} {:>9.2}",
            s.variant.name(),
            s.ok,
            s.frames,
            s.suspect,
            s.failed,
            s.median_sigma0.map(|v| format!("{v:.3}")).unwrap_or("-".into()),
            f(s.rot_err_deg, 0),
            f(s.rot_err_deg, 1),
            f(s.center_err, 0),
            f(s.center_err, 1),
            s.mean_inliers,
            s.mean_time_ms,
            s.total_time_ms
        );
    }
    for s in summaries.iter().filter(|s| s.suspect_rot_err_deg.is_some()) {
        out!(
            "  {} suspect frames: rot med {} max {} deg, ctr med {} max {}",
            s.variant.name(),
            f(s.suspect_rot_err_deg, 0),
            f(s.suspect_rot_err_deg, 1),
            f(s.suspect_center_err, 0),
            f(s.suspect_center_err, 1)
        );
    }
    for s in summaries {
        if let Some(s0) = s.median_sigma0.filter(|v| *v < 0.2) {
            out!(
                "  {}: median sigma0 {s0:.3}: the residuals are {:.0}x smaller than the stated noise (pixel_sigma or the \
                 observations' sigma) says; the \
                 covariances are that much too wide (scale them by sigma0^2, see the README)",
                s.variant.name(),
                1.0 / s0
            );
        }
    }
}
