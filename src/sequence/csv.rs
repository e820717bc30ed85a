//! A small CSV reader for the sequence format: a header, comma-separated
//! fields, no quoting. Every error names the file, the line and the field.

use super::SeqError;
use std::path::{Path, PathBuf};

pub struct Csv {
    pub path: PathBuf,
    pub header: Vec<String>,
    /// (1-based line number, fields)
    pub rows: Vec<(usize, Vec<String>)>,
}

/// One row, for typed access by column name.
pub struct Row<'a> {
    csv: &'a Csv,
    pub line: usize,
    fields: &'a [String],
}

impl Csv {
    pub fn read(path: &Path, required: &[&str], optional: &[&str]) -> Result<Csv, SeqError> {
        let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
        let mut lines =
            text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
        let (hl, header) = lines.next().ok_or_else(|| SeqError::file(path, "empty file: a header line is required"))?;
        let header: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        for (i, h) in header.iter().enumerate() {
            if !required.contains(&h.as_str()) && !optional.contains(&h.as_str()) {
                return Err(SeqError::at(path, hl + 1, h, "unknown column"));
            }
            if header[..i].contains(h) {
                return Err(SeqError::at(path, hl + 1, h, "column given twice"));
            }
        }
        for r in required {
            if !header.iter().any(|h| h == r) {
                return Err(SeqError::at(path, hl + 1, r, "missing column in the header"));
            }
        }
        let mut rows = Vec::new();
        for (i, l) in lines {
            let fields: Vec<String> = l.split(',').map(|s| s.trim().to_string()).collect();
            if fields.len() != header.len() {
                return Err(SeqError::line(
                    path,
                    i + 1,
                    format!("{} fields, the header has {}", fields.len(), header.len()),
                ));
            }
            rows.push((i + 1, fields));
        }
        Ok(Csv { path: path.to_path_buf(), header, rows })
    }

    pub fn iter(&self) -> impl Iterator<Item = Row<'_>> {
        self.rows.iter().map(move |(line, fields)| Row { csv: self, line: *line, fields })
    }

    pub fn has(&self, col: &str) -> bool {
        self.header.iter().any(|h| h == col)
    }
}

impl Row<'_> {
    pub fn err(&self, field: &str, msg: impl Into<String>) -> SeqError {
        SeqError::at(&self.csv.path, self.line, field, msg)
    }

    /// The raw text of a column ("" when the column is absent).
    pub fn str(&self, col: &str) -> &str {
        self.csv.header.iter().position(|h| h == col).map(|i| self.fields[i].as_str()).unwrap_or("")
    }

    pub fn f64(&self, col: &str) -> Result<f64, SeqError> {
        let s = self.str(col);
        if s.is_empty() {
            return Err(self.err(col, "missing value"));
        }
        let v: f64 = s.parse().map_err(|_| self.err(col, format!("'{s}' is not a number")))?;
        if !v.is_finite() {
            return Err(self.err(col, format!("'{s}' is not finite")));
        }
        Ok(v)
    }

    pub fn opt_f64(&self, col: &str) -> Result<Option<f64>, SeqError> {
        if self.str(col).is_empty() {
            Ok(None)
        } else {
            self.f64(col).map(Some)
        }
    }

    pub fn positive(&self, col: &str) -> Result<f64, SeqError> {
        let v = self.f64(col)?;
        if v <= 0.0 {
            return Err(self.err(col, format!("{v} must be positive")));
        }
        Ok(v)
    }

    pub fn index(&self, col: &str) -> Result<usize, SeqError> {
        let s = self.str(col);
        s.parse::<usize>().map_err(|_| self.err(col, format!("'{s}' is not a frame index (0, 1, 2, ...)")))
    }

    pub fn text(&self, col: &str) -> Result<&str, SeqError> {
        let s = self.str(col);
        if s.is_empty() {
            return Err(self.err(col, "missing value"));
        }
        Ok(s)
    }
}
