//! Progress on a terminal: an [`Observer`] that shows one bar per stage
//! (frames per second and time to go; hidden when stderr is not a
//! terminal) and, above it, the frames that are not `ok` (the first
//! [`SHOWN`] of them; then a count: `poses.json` has every status).

use crate::io::sequence::Sequence;
use crate::pipeline::{FrameResult, Observer, Stage, VerdictClass};

/// Lines shown for frames that are not `ok` before they are only counted
/// (a long run of a poor variant would otherwise print thousands).
pub const SHOWN: usize = 25;

/// A progress bar per stage on a terminal (hidden in pipes) and, above it,
/// the frames that are not `ok`.
pub struct Progress(indicatif::ProgressBar, String, usize);

impl Default for Progress {
    fn default() -> Self {
        Self::new()
    }
}

impl Progress {
    pub fn new() -> Self {
        Progress(indicatif::ProgressBar::hidden(), String::new(), 0)
    }

    /// Bars that name what they are for (`waymark batch`: the sequence).
    pub fn named(name: &str) -> Self {
        Progress(indicatif::ProgressBar::hidden(), format!("{name} "), 0)
    }

    /// Clears the bar from the terminal, and says how many lines were not shown.
    pub fn finish(&self) {
        self.0.finish_and_clear();
        if self.2 > SHOWN {
            eprintln!(
                "{}... and {} more frames not ok (not shown; poses.json has every status)",
                self.1,
                self.2 - SHOWN
            );
        }
    }

    fn not_ok(&mut self, line: impl FnOnce() -> String) {
        self.2 += 1;
        if self.2 <= SHOWN {
            let l = line();
            self.0.suspend(|| eprintln!("{l}"));
        }
    }
}

impl Observer for Progress {
    fn stage(&mut self, stage: Stage, steps: usize) {
        self.0.finish_and_clear();
        let what = match stage {
            Stage::FrontEnd => "frames (front end)",
            Stage::Pose => "frames",
        };
        self.0 = indicatif::ProgressBar::new(steps as u64);
        self.0.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "{}{{bar:40}} {{pos}}/{{len}} {what} {{per_sec}} {{eta}}",
                self.1.replace('{', "{{").replace('}', "}}")
            ))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
    }
    fn frontend_frame(&mut self, _seq: &Sequence, r: &crate::frontend::FrameReport) -> crate::Result<()> {
        if let Some(why) = &r.failure {
            self.not_ok(|| format!("frame {}, front end: failed: {why}", r.frame));
        }
        self.0.inc(1);
        Ok(())
    }
    fn frame(&mut self, _seq: &Sequence, frame: usize, results: &[FrameResult]) -> crate::Result<()> {
        for r in results.iter().filter(|r| r.class() != VerdictClass::Ok) {
            self.not_ok(|| format!("frame {frame}, {}: {}", r.variant, r.status()));
        }
        self.0.inc(1);
        Ok(())
    }
}
