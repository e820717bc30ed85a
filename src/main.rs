//! The `waymark` command line: parses, calls the library, prints.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use waymark::estimators::{
    estimate_pose, estimate_pose_without_initial, SamplingOptions, SolveOptions, Variant,
};
use waymark::geometry::RotationGroup;
use waymark::problem_io::{self, ResultJson};

#[derive(Parser)]
#[command(
    name = "waymark",
    version,
    about = "Model-based camera pose and model extension from image sequences"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce one of the thesis' synthetic tables by Monte-Carlo.
    Experiment {
        /// ls-lines, fragmentation, covariance or sampling.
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
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("waymark: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Experiment {
            name,
            trials,
            seed,
            csv,
        } => {
            let report = waymark::experiments::run(&name, trials, seed)?;
            print!("{}", report.table);
            if let Some(path) = csv {
                problem_io::write_atomic(&path, report.csv.as_bytes())?;
                eprintln!("wrote {}", path.display());
            }
            Ok(())
        }
        Command::Pose {
            file,
            variant,
            samples,
        } => {
            let group = RotationGroup::from_size(samples)
                .ok_or_else(|| format!("--samples must be 12, 24 or 60, not {samples}"))?;
            let opts = SolveOptions::default();
            let sampling = SamplingOptions {
                group,
                refine: variant,
                ..SamplingOptions::default()
            };
            let mut out = Vec::new();
            for loaded in problem_io::read_problems(&file)? {
                let t0 = Instant::now();
                let result = match &loaded.initial {
                    Some(start) => estimate_pose(&loaded.problem, variant, start, None, &opts),
                    None => estimate_pose_without_initial(&loaded.problem, &sampling, &opts)
                        .map(|r| r.best),
                };
                out.push(ResultJson::from_result(
                    &result,
                    t0.elapsed().as_secs_f64() * 1e3,
                ));
            }
            let text = serde_json::to_string_pretty(&serde_json::json!({ "results": out }))
                .map_err(|e| e.to_string())?;
            println!("{text}");
            Ok(())
        }
        Command::Project { file } => {
            let uv = problem_io::project(&file)?;
            println!("{}", serde_json::json!({ "uv": uv }));
            Ok(())
        }
    }
}
