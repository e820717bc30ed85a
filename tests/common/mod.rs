//! What the integration tests share: where the external datasets are.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The folder of the datasets the tests may read (never copied into the
/// repository): `WAYMARK_DATA`, or `../shared/datasets` beside the
/// repository.
pub fn data_root() -> PathBuf {
    std::env::var_os("WAYMARK_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets"))
}

/// The dataset `name` under [`data_root`], or `None` after printing
/// `skipped: <name> not found at <path>` (to the terminal, past the test
/// harness' capture, so a passing run shows what it left out). With
/// `WAYMARK_REQUIRE_DATA=1` (as CI runs) a missing dataset fails the test.
pub fn dataset(name: &str) -> Option<PathBuf> {
    let p = data_root().join(name);
    if p.is_dir() {
        return Some(p);
    }
    assert!(
        std::env::var("WAYMARK_REQUIRE_DATA").as_deref() != Ok("1"),
        "{name} not found at {} (WAYMARK_REQUIRE_DATA=1; set WAYMARK_DATA to the datasets' folder)",
        p.display()
    );
    let _ = writeln!(std::io::stderr(), "skipped: {name} not found at {}", p.display());
    None
}
