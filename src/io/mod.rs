//! Files in and out: the sequence folder ([`sequence`]), the importers
//! (the Oxford multi-view sets, [`oxford`]; COLMAP models, [`colmap`]; CAD
//! models, [`cad`]) and single pose problems as JSON ([`problems`]). The
//! results folder a run writes is the pipeline's ([`crate::pipeline::results`]).
//!
//! Every file waymark writes goes through [`write_atomic`] (or
//! [`AtomicFile`], for one written in pieces), so a reader never sees half
//! a file.

pub mod cad;
pub mod colmap;
pub mod oxford;
pub mod problems;
pub mod sequence;

use std::path::{Path, PathBuf};

/// Settings of `waymark import` (each format takes the ones it has).
#[derive(Clone, Debug, clap::Args)]
pub struct ImportOptions {
    /// Fraction of the 3D points (and, unless --line-fraction, lines) that
    /// form the model; the rest are tracks with their truth held out.
    #[arg(long, default_value_t = 1.0)]
    pub model_fraction: f64,
    /// Fraction of the lines that form the model (default: --model-fraction).
    #[arg(long)]
    pub line_fraction: Option<f64>,
    /// Seed of the split.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// colmap: the folder of the model's images (copied into frames/ by name).
    #[arg(long)]
    pub images: Option<PathBuf>,
    /// vgg, colmap (with --images): learn the model's appearance from
    /// every frame at its known pose (the reconstruction's), as `waymark
    /// run --learn` does at solved ones: descriptors on the points each
    /// frame observes, written into the sequence's model.json.
    #[arg(long)]
    pub learn: bool,
}

impl ImportOptions {
    /// `waymark import FORMAT`: `vgg` (an Oxford multi-view set),
    /// `colmap` or `cad`; returns the one-line report.
    pub fn import_as(&self, format: &str, dir: &Path, out: &Path) -> crate::Result<String> {
        match format {
            "vgg" => {
                let lf = self.line_fraction.unwrap_or(self.model_fraction);
                oxford::import_with(dir, out, self.model_fraction, lf, self.seed)
            }
            "colmap" => colmap::import(dir, out, self.images.as_deref(), self.model_fraction, self.seed),
            "cad" => cad::import(dir, out),
            _ => Err(crate::Error::Options(format!("unknown import format '{format}' (expected: vgg, colmap or cad)"))),
        }
    }
}

/// Writes a file whole: to a temporary file beside it, then renamed over it.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), crate::Error> {
    let mut f = AtomicFile::create(path)?;
    f.write(bytes)?;
    f.commit()
}

/// A file written a piece at a time and still whole to its readers: the
/// pieces go to a temporary file beside it, renamed over it by
/// [`AtomicFile::commit`]; dropped uncommitted, the temporary is removed
/// and the old file (if any) stays.
pub struct AtomicFile {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    out: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    pub fn create(path: &Path) -> Result<AtomicFile, crate::Error> {
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let name = path.file_name().ok_or_else(|| crate::Error::io(path, "not a file name"))?;
        let tmp = dir.join(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id()));
        // created and listed under the list's lock, so a signal's
        // `remove_temporaries` sees every temporary that exists
        let f = live(|l| {
            if l.closed {
                return Err(crate::Error::io(path, "the process is ending (interrupted)"));
            }
            let f = std::fs::File::create(&tmp).map_err(|e| crate::Error::io(&tmp, e))?;
            l.files.push(tmp.clone());
            Ok(f)
        })?;
        Ok(AtomicFile { path: path.to_path_buf(), tmp, out: Some(std::io::BufWriter::new(f)) })
    }

    pub fn write(&mut self, bytes: &[u8]) -> Result<(), crate::Error> {
        use std::io::Write;
        let out = self.out.as_mut().expect("AtomicFile: written after commit");
        out.write_all(bytes).map_err(|e| crate::Error::io(&self.tmp, e))
    }

    /// Flushes the pieces and renames the file into place.
    pub fn commit(mut self) -> Result<(), crate::Error> {
        use std::io::Write;
        let mut out = self.out.take().expect("AtomicFile: committed once");
        out.flush().map_err(|e| crate::Error::io(&self.tmp, e))?;
        drop(out);
        // renamed and unlisted under the lock: a signal arriving between the
        // two would otherwise leave the temporary behind
        live(|l| {
            l.files.retain(|t| *t != self.tmp);
            std::fs::rename(&self.tmp, &self.path).map_err(|e| {
                let _ = std::fs::remove_file(&self.tmp);
                crate::Error::io(&self.path, e)
            })
        })
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            live(|l| {
                l.files.retain(|t| *t != self.tmp);
                let _ = std::fs::remove_file(&self.tmp);
            });
        }
    }
}

/// The temporary files of the [`AtomicFile`]s not yet committed or dropped,
/// and whether the process is ending (no new temporary may be made).
struct Live {
    files: Vec<std::path::PathBuf>,
    closed: bool,
}

fn live<R>(f: impl FnOnce(&mut Live) -> R) -> R {
    static LIVE: std::sync::Mutex<Live> = std::sync::Mutex::new(Live { files: Vec::new(), closed: false });
    f(&mut LIVE.lock().unwrap_or_else(|e| e.into_inner()))
}

/// Removes every temporary file still being written (their final files
/// keep what they had), for a process about to end at once, as on a second
/// interrupt, where no destructor will run; from then on no temporary is
/// made ([`AtomicFile::create`] fails), so none appears before the process
/// ends. Returns how many it removed.
pub fn remove_temporaries() -> usize {
    live(|l| {
        let n = l.files.iter().filter(|t| std::fs::remove_file(t).is_ok()).count();
        l.files.clear();
        l.closed = true;
        n
    })
}
