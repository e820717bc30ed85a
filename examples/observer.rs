//! Runs the pipeline on a sequence folder with an observer of your own:
//! one line per frame and variant (frame, variant, status, camera center).
//!
//!     cargo build --release --examples
//!     target/release/examples/observer sequences/hallway

use waymark::io::sequence::{read_sequence, Sequence};
use waymark::pipeline::{run_sequence, FrameResult, Observer, PipelineOptions};

/// Prints every solved frame as it comes.
struct PrintFrames;

impl Observer for PrintFrames {
    fn frame(&mut self, _seq: &Sequence, frame: usize, results: &[FrameResult]) -> waymark::Result<()> {
        for r in results {
            let center = match &r.result {
                Ok(e) => {
                    let c = e.pose.center();
                    format!("{:.4} {:.4} {:.4}", c.x, c.y, c.z)
                }
                Err(_) => "-".into(),
            };
            // (quiet when the reader has gone away: `observer SEQ | head`)
            use std::io::Write as _;
            let _ = writeln!(std::io::stdout(), "{frame} {} {} {center}", r.variant, r.status());
        }
        Ok(())
    }
}

fn main() -> waymark::Result<()> {
    let usage = || waymark::Error::Options("usage: observer SEQUENCE_FOLDER".into());
    let dir = std::env::args().nth(1).ok_or_else(usage)?;
    let mut seq = read_sequence(std::path::Path::new(&dir))?;
    let report = run_sequence(&mut seq, &PipelineOptions::default(), &mut PrintFrames)?;
    let ok: usize = report.summaries.iter().map(|s| s.ok).sum();
    let all: usize = report.summaries.iter().map(|s| s.frames).sum();
    eprintln!("{ok} of {all} frame results ok");
    Ok(())
}
