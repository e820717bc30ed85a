//! The `waymark` command line: parses, builds the library's options, calls,
//! prints. Every computation and every default lives in the library.

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use waymark::estimators::Variant;
use waymark::io::problems;
use waymark::io::write_atomic;
use waymark::pipeline::{Observer, Observers, PipelineOptions};
use waymark::{Error, Result};

#[derive(Parser)]
#[command(name = "waymark", version, about = "Model-based camera pose and model extension from image sequences")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// (parsed once: the size of the largest variant does not matter)
#[allow(clippy::large_enum_variant)]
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
        /// Solve each problem this many times and report the least time
        /// (the results are the same each time; for timing beside peers
        /// timed the same way). Default 1.
        #[arg(long, default_value_t = 1)]
        repeat: usize,
    },
    /// Project 3D points with a camera and pose from a JSON file.
    Project { file: PathBuf },
    /// Triangulate one point from its views in a JSON file (section 4.3).
    Triangulate { file: PathBuf },
    /// Solve every frame of a sequence folder with every variant; write a
    /// Rerun recording and a results folder.
    Run {
        /// The sequence folder (format 1, see docs/sequence-format.md).
        seq: PathBuf,
        #[command(flatten)]
        pipeline: PipelineOptions,
        /// The Rerun recording to write.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Stream the recording to a running viewer (Rerun's gRPC proxy; the
        /// URL defaults to rerun+http://127.0.0.1:9876/proxy, where `rerun`
        /// listens), besides or instead of --out.
        #[arg(long, num_args = 0..=1, default_missing_value = waymark::output::recorder::DEFAULT_VIEWER)]
        connect: Option<String>,
        /// The frames' images the recording keeps: all, none, or every:N
        /// (each kept image is stored once, whatever the number of variants).
        #[arg(long, default_value = "all")]
        images: waymark::output::recorder::Images,
        /// The results folder (poses.json, model.json, trajectory_<variant>.tum).
        #[arg(long)]
        results: Option<PathBuf>,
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
        /// Live tracks to keep (corners detected to top up).
        #[arg(long, default_value_t = waymark::frontend::FrontendOptions::default().tracker.target_tracks)]
        corners: usize,
        /// Through a real lens: undistort the features' coordinates, or resample each frame.
        #[arg(long, value_enum, default_value_t)]
        undistort: waymark::frontend::Undistort,
        /// What the front end measures: features (corners and segments),
        /// edges (moving edges along the model's lines) or hybrid (edges and
        /// KLT points on the model's faces, or on its points without faces).
        #[arg(long, value_enum, default_value_t)]
        measure: waymark::frontend::Measure,
        /// When corners and segments are detected: every-frame, or
        /// when-short (the tracking mode: followed from frame to frame, and
        /// detected only where they run short: docs/methods.md).
        #[arg(long, value_enum, default_value_t)]
        detect: waymark::frontend::Detect,
    },
    /// Run many sequences, each with its results folder and recording under
    /// --out-dir, and write one summary row per sequence and variant
    /// (summary.csv; with --shard I/N, summary.shard-I-of-N.csv).
    Batch {
        /// Sequence folders (or --manifest).
        seqs: Vec<PathBuf>,
        /// A file listing sequence folders, one a line (# comments).
        #[arg(long)]
        manifest: Option<PathBuf>,
        /// Take every N-th sequence of the sorted list, from the I-th (I/N, 1-based).
        #[arg(long)]
        shard: Option<String>,
        #[arg(long)]
        out_dir: PathBuf,
        #[command(flatten)]
        pipeline: PipelineOptions,
        /// The frames' images the recordings keep: all, none, or every:N.
        #[arg(long, default_value = "all")]
        images: waymark::output::recorder::Images,
        /// Results folders and summary only, no recordings.
        #[arg(long)]
        no_recording: bool,
    },
    /// Merge the summaries of `waymark batch` output directories (or
    /// shards) into one table, a sequence a row, the variants side by side.
    Compare {
        dirs: Vec<PathBuf>,
        /// CSV instead of the markdown table.
        #[arg(long)]
        csv: bool,
        /// Also one Rerun recording with every run's trajectory and per-frame
        /// sigma0 and center error, side by side.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Re-solve a sequence with the principal point moved and with the focal
    /// length scaled (thesis ch. 5); print the change in each frame's camera
    /// location and rotation against the unchanged run.
    Sensitivity {
        seq: PathBuf,
        #[command(flatten)]
        options: waymark::research::sensitivity::SensitivityOptions,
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
        #[command(flatten)]
        options: waymark::research::synth::SynthOptions,
    },
    /// Convert another dataset layout into a sequence folder.
    Import {
        /// vgg (the Oxford multi-view sets), colmap (a sparse model, text or
        /// binary) or cad (a CAD model file: .cao, .obj or .ply, written as model.json).
        format: String,
        /// The dataset or model folder (cad: the CAD file).
        dir: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        options: waymark::io::ImportOptions,
    },
    /// Write a run's poses and model in another tool's format.
    Export {
        /// colmap (a text sparse model).
        format: String,
        /// The sequence folder the run solved.
        seq: PathBuf,
        /// The run's results folder.
        results: PathBuf,
        /// The variant whose `ok` poses are written.
        #[arg(long)]
        variant: Variant,
        #[arg(long)]
        out: PathBuf,
    },
}

/// `println!` that is quiet when stdout has gone away (`waymark ... | head`).
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// The exit status of `waymark run --strict` when a frame is not `ok`.
const NOT_ALL_OK: u8 = 2;

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("waymark: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Run { seq, mut pipeline, out, connect, images, results, strict } => {
            let target = waymark::output::recorder::Target { file: out, connect };
            pipeline.stop = stop_on_signal();
            let (all_ok, interrupted) = run_sequence(&seq, &pipeline, &target, images, results.as_deref())?;
            if interrupted {
                return Ok(ExitCode::from(INTERRUPTED));
            }
            if strict && !all_ok {
                eprintln!("waymark: --strict: not every frame is ok");
                return Ok(ExitCode::from(NOT_ALL_OK));
            }
        }
        Command::Experiment { name, trials, seed, csv } => experiment(&name, trials, seed, csv.as_deref())?,
        Command::Pose { file, variant, samples, repeat } => {
            let results = waymark::pipeline::single::solve_file(&file, variant, samples, repeat)?;
            out!("{}", serde_json::to_string_pretty(&results).map_err(|e| Error::io("standard output", e))?);
        }
        Command::Project { file } => out!("{}", problems::project(&file)?),
        Command::Triangulate { file } => out!("{}", waymark::pipeline::single::triangulate_file(&file)?),
        Command::Features { seq, out, rrd, corners, undistort, measure, detect } => {
            let mut fo = waymark::frontend::FrontendOptions { undistort, measure, ..Default::default() };
            fo.tracker.target_tracks = corners;
            fo.tracker.detect_below = detect.below();
            features(&seq, &out, rrd.as_deref(), &fo)?
        }
        Command::Batch { seqs, manifest, shard, out_dir, pipeline, images, no_recording } => {
            let ok = batch(seqs, manifest.as_deref(), shard.as_deref(), &out_dir, &pipeline, images, no_recording)?;
            if !ok {
                return Ok(ExitCode::from(1));
            }
        }
        Command::Compare { dirs, csv, out } => {
            let rows = waymark::output::batch::read_summaries(&dirs)?;
            print!("{}", waymark::output::batch::compare_table(&rows, csv));
            if let Some(path) = out {
                let traces = waymark::output::batch::read_traces(&dirs)?;
                waymark::output::recorder::record_comparison(&path, &traces)?;
                eprintln!("wrote {} ({} runs)", path.display(), traces.len());
            }
        }
        Command::Sensitivity { seq, options, csv, out } => sensitivity(&seq, &options, csv.as_deref(), out.as_deref())?,
        Command::Synth { scene, out, options } => {
            eprintln!("{}", waymark::research::synth::make(&scene, &out, &options)?)
        }
        Command::Import { format, dir, out, options } => {
            eprintln!("{}", options.import_as(&format, &dir, &out)?);
            if options.learn {
                eprintln!("{}", waymark::pipeline::learn_at_known_poses(&out)?.text().trim_end());
            }
        }
        Command::Export { format, seq, results, variant, out } => {
            eprintln!("{}", waymark::io::colmap::export_as(&format, &seq, &results, variant.name(), &out)?)
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn experiment(name: &str, trials: Option<usize>, seed: u64, csv: Option<&Path>) -> Result<()> {
    let report = waymark::research::experiments::run(name, trials, seed)?;
    {
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), "{}", report.table);
    }
    if let Some(path) = csv {
        write_atomic(path, report.csv.as_bytes())?;
        eprintln!("wrote {}", path.display());
        for (suffix, csv) in &report.extra {
            let p = waymark::research::experiments::suffixed(path, suffix);
            write_atomic(&p, csv.as_bytes())?;
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// The progress bar and, when there is one, the recording.
fn watchers<'a>(
    progress: &'a mut waymark::output::progress::Progress,
    recording: Option<&'a mut waymark::output::recorder::RecordingObserver>,
) -> Observers<'a> {
    let mut w: Vec<&mut dyn Observer> = vec![progress];
    if let Some(r) = recording {
        w.push(r);
    }
    Observers(w)
}

/// The exit code of a run stopped by SIGINT or SIGTERM (128 + SIGINT, as a shell reports one).
const INTERRUPTED: u8 = 130;

/// The first SIGINT or SIGTERM sets the flag returned: the run finishes the
/// frame in hand and writes complete results for the frames done. A second
/// ends the process at once, its temporary files removed first.
fn stop_on_signal() -> Option<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use std::sync::atomic::Ordering;
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let seen = flag.clone();
    let first = std::sync::OnceLock::new();
    ctrlc::set_handler(move || {
        // `timeout` (without --foreground) sends its signal twice, to the
        // child and to its process group, microseconds apart: a second
        // signal counts only well after the first (no hand presses twice
        // within 0.2 s)
        let since = *first.get_or_init(Instant::now);
        if seen.swap(true, Ordering::SeqCst) {
            if since.elapsed() < std::time::Duration::from_millis(200) {
                return;
            }
            waymark::io::remove_temporaries();
            std::process::exit(i32::from(INTERRUPTED));
        }
        eprintln!("waymark: interrupted: finishing the frame in hand and writing the results (again to stop at once)");
    })
    .ok()?;
    Some(flag)
}

/// `waymark run`: read, run the pipeline with the recording and the
/// progress bar watching, write, print. Returns whether every frame is
/// `ok`, and whether a signal stopped the run early.
fn run_sequence(
    seq_dir: &Path,
    opts: &PipelineOptions,
    target: &waymark::output::recorder::Target,
    images: waymark::output::recorder::Images,
    results: Option<&Path>,
) -> Result<(bool, bool)> {
    let t_read = Instant::now();
    // (checked whole, observations read a window of frames at a time: memory
    // does not grow with the frames)
    let mut seq = waymark::io::sequence::open_sequence(seq_dir)?;
    let read_ms = t_read.elapsed().as_secs_f64() * 1e3;
    let mut progress = waymark::output::progress::Progress::new();
    let recorded = target.file.is_some() || target.connect.is_some();
    let mut recording =
        recorded.then(|| waymark::output::recorder::RecordingObserver::to(target.clone()).with_images(images));
    let keep = waymark::pipeline::Keep::Stream { results: results.map(Path::to_path_buf) };
    let opts = PipelineOptions { keep, ..opts.clone() };
    let report = waymark::pipeline::run_sequence(&mut seq, &opts, &mut watchers(&mut progress, recording.as_mut()))?;
    progress.finish();
    let t_write = Instant::now();
    let log_ms = recording.as_ref().map_or(0.0, |r| r.log_ms);
    if let Some(r) = recording {
        r.finish()?;
    }
    if let (Some(f), true) = (&target.file, seq.n_frames > waymark::output::recorder::FOOTER_FRAMES) {
        eprintln!(
            "{}: {} frames, written without Rerun's footer (its chunk index, kept in memory while writing); \
             `rerun rrd optimize {} > indexed.rrd` adds one",
            f.display(),
            seq.n_frames,
            f.display()
        );
    }
    let write_ms = t_write.elapsed().as_secs_f64() * 1e3;
    out!("{} frames of {} ({})", seq.n_frames, seq.name, seq_dir.display());
    print!("{}", report.summary_text());
    let t = &report.times;
    let fe =
        if report.frontend_totals.is_some() { format!("front end {:.1} ms, ", t.frontend_ms) } else { String::new() };
    out!(
        "time: reading {read_ms:.1} ms, {fe}solving {:.1} ms, logging {log_ms:.1} ms, writing {write_ms:.1} ms",
        t.solve_ms
    );
    Ok((report.all_ok(), report.interrupted.is_some()))
}

/// `waymark batch`: every sequence of the shard in turn (a sequence that
/// cannot be read or run is reported and the batch goes on); returns
/// whether all of them ran.
fn batch(
    mut seqs: Vec<PathBuf>,
    manifest: Option<&Path>,
    shard: Option<&str>,
    out_dir: &Path,
    opts: &PipelineOptions,
    images: waymark::output::recorder::Images,
    no_recording: bool,
) -> Result<bool> {
    if let Some(m) = manifest {
        seqs.extend(waymark::output::batch::read_manifest(m)?);
    }
    if seqs.is_empty() {
        return Err(Error::Options("batch: no sequences (give folders or --manifest)".into()));
    }
    let sh = shard.map(waymark::output::batch::parse_shard).transpose()?;
    let mine = waymark::output::batch::shard(seqs, sh.unwrap_or((1, 1)));
    let names = waymark::output::batch::names(&mine);
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    let (mut rows, mut all_ran) = (Vec::new(), true);
    for (seq_dir, name) in mine.iter().zip(&names) {
        let one = || -> Result<Vec<waymark::output::batch::Row>> {
            let mut seq = waymark::io::sequence::open_sequence(seq_dir)?;
            let mut progress = waymark::output::progress::Progress::named(name);
            let rrd = out_dir.join(format!("{name}.rrd"));
            let mut recording =
                (!no_recording).then(|| waymark::output::recorder::RecordingObserver::new(&rrd).with_images(images));
            let keep = waymark::pipeline::Keep::Stream { results: Some(out_dir.join(name)) };
            let opts = PipelineOptions { keep, ..opts.clone() };
            let report =
                waymark::pipeline::run_sequence(&mut seq, &opts, &mut watchers(&mut progress, recording.as_mut()))?;
            progress.finish();
            if let Some(r) = recording {
                r.finish()?;
            }
            Ok(waymark::output::batch::rows(name, &report.summaries))
        };
        match one() {
            Ok(r) => {
                let ok: usize = report_ok(&r);
                eprintln!("{name}: {} variant(s), {ok} ok frames in all", r.len());
                rows.extend(r);
            }
            Err(e) => {
                eprintln!("waymark: {}: {e}", seq_dir.display());
                all_ran = false;
            }
        }
    }
    let path = out_dir.join(waymark::output::batch::summary_name(sh));
    write_atomic(&path, waymark::output::batch::to_csv(&rows).as_bytes())?;
    eprintln!("wrote {} ({} sequences, {} rows)", path.display(), mine.len(), rows.len());
    Ok(all_ran)
}

fn report_ok(rows: &[waymark::output::batch::Row]) -> usize {
    rows.iter().filter_map(|r| r.values.get(1).and_then(|v| v.parse::<usize>().ok())).sum()
}

/// `waymark features`: the front end alone, its observations written as observations.csv.
fn features(seq_dir: &Path, out: &Path, rrd: Option<&Path>, fo: &waymark::frontend::FrontendOptions) -> Result<()> {
    let seq = waymark::io::sequence::read_sequence(seq_dir)?;
    if seq.frames.is_empty() {
        return Err(waymark::error::SeqError::file(&seq.root, "the sequence has no frames for the front end").into());
    }
    let mut progress = waymark::output::progress::Progress::new();
    let mut recording = rrd.map(waymark::output::recorder::RecordingObserver::new);
    let reps = waymark::pipeline::run_frontend(&seq, fo, &mut watchers(&mut progress, recording.as_mut()));
    progress.finish();
    let reps = reps?;
    let obs: Vec<_> = reps.iter().flat_map(|r| r.observations.clone()).collect();
    write_atomic(out, waymark::io::sequence::write::observations_csv(&obs).as_bytes())?;
    if let Some(r) = recording {
        r.finish()?;
    }
    print!("{}", waymark::frontend::report_table(&reps));
    eprintln!("wrote {} ({} observations)", out.display(), obs.len());
    Ok(())
}

/// `waymark sensitivity`: solve unchanged and under each setting; print
/// Tables 5.1/5.4 per setting and, with a pair, Table 5.2.
fn sensitivity(
    seq_dir: &Path,
    o: &waymark::research::sensitivity::SensitivityOptions,
    csv: Option<&Path>,
    out: Option<&Path>,
) -> Result<()> {
    let seq = waymark::io::sequence::read_sequence(seq_dir)?;
    let settings = o.settings()?;
    for s in &settings {
        waymark::research::sensitivity::check_setting(&seq, s)?;
    }
    let pair = o.pair(seq.n_frames)?;
    let opts = waymark::pipeline::RunOptions { variants: vec![o.variant], features: o.features, ..Default::default() };
    let bar = indicatif::ProgressBar::new(settings.len() as u64 + 1);
    let run = waymark::research::sensitivity::run(&seq, &opts, &settings, &mut || bar.inc(1));
    bar.finish_and_clear();
    for line in run.failures() {
        eprintln!("{line}");
    }
    print!("{}", waymark::research::sensitivity::report_table(&seq, &run, o.variant, o.features, pair));
    if let Some(path) = csv {
        write_atomic(path, waymark::research::sensitivity::report_csv(&run).as_bytes())?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = out {
        waymark::output::recorder::record_sensitivity(path, &seq, &run, o.variant.name())?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
