//! A small CSV reader for the sequence format: a header, comma-separated
//! fields, no quoting. Every error names the file, the line and the field.

use super::SeqError;
use std::path::{Path, PathBuf};

/// A file's path and checked header: what a row needs to name its errors.
#[derive(Clone, Debug)]
pub struct Head {
    pub path: PathBuf,
    pub header: Vec<String>,
}

pub struct Csv {
    pub head: Head,
    /// (1-based line number, fields)
    pub rows: Vec<(usize, Vec<String>)>,
}

/// One row, for typed access by column name.
pub struct Row<'a> {
    head: &'a Head,
    pub line: usize,
    fields: &'a [String],
}

impl Head {
    pub fn has(&self, col: &str) -> bool {
        self.header.iter().any(|h| h == col)
    }

    pub fn row<'a>(&'a self, line: usize, fields: &'a [String]) -> Row<'a> {
        Row { head: self, line, fields }
    }
}

/// A data row as [`CsvLines`] reads it: where its line starts in the
/// file, its 1-based number, its fields.
pub struct RawRow {
    pub offset: u64,
    pub line: usize,
    pub fields: Vec<String>,
}

/// A CSV file read a line at a time (long files are never held whole):
/// the header checked on open, then the data rows, skipping blank and
/// `#` lines, each checked for its number of fields.
pub struct CsvLines {
    pub head: Head,
    reader: std::io::BufReader<std::fs::File>,
    /// The line number and byte offset of the next line.
    line: usize,
    offset: u64,
    buf: String,
}

impl CsvLines {
    pub fn open(path: &Path, required: &[&str], optional: &[&str]) -> Result<CsvLines, SeqError> {
        let file = std::fs::File::open(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
        let head = Head { path: path.to_path_buf(), header: Vec::new() };
        let mut r = CsvLines { head, reader: std::io::BufReader::new(file), line: 1, offset: 0, buf: String::new() };
        let (hl, header) = match r.next_line()? {
            Some((_, line, text)) => (line, text),
            None => return Err(SeqError::file(path, "empty file: a header line is required")),
        };
        let header: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        for (i, h) in header.iter().enumerate() {
            if !required.contains(&h.as_str()) && !optional.contains(&h.as_str()) {
                return Err(SeqError::at(path, hl, h, "unknown column"));
            }
            if header[..i].contains(h) {
                return Err(SeqError::at(path, hl, h, "column given twice"));
            }
        }
        for req in required {
            if !header.iter().any(|h| h == req) {
                return Err(SeqError::at(path, hl, req, "missing column in the header"));
            }
        }
        r.head.header = header;
        Ok(r)
    }

    /// The rows of an opened file from `offset` (the start of line `line`) on.
    pub fn resume(head: &Head, offset: u64, line: usize) -> Result<CsvLines, SeqError> {
        use std::io::Seek;
        let path = &head.path;
        let mut file = std::fs::File::open(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
        file.seek(std::io::SeekFrom::Start(offset)).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
        Ok(CsvLines { head: head.clone(), reader: std::io::BufReader::new(file), line, offset, buf: String::new() })
    }

    /// The next line that is not blank or a comment: (offset, number, text).
    fn next_line(&mut self) -> Result<Option<(u64, usize, String)>, SeqError> {
        use std::io::BufRead;
        loop {
            self.buf.clear();
            let n = self
                .reader
                .read_line(&mut self.buf)
                .map_err(|e| SeqError::line(&self.head.path, self.line, format!("cannot read: {e}")))?;
            if n == 0 {
                return Ok(None);
            }
            let (offset, line) = (self.offset, self.line);
            self.offset += n as u64;
            self.line += 1;
            let l = self.buf.trim_end_matches(['\n', '\r']);
            if !l.trim().is_empty() && !l.trim_start().starts_with('#') {
                return Ok(Some((offset, line, l.to_string())));
            }
        }
    }

    /// The next data row, checked for its number of fields.
    pub fn next_row(&mut self) -> Result<Option<RawRow>, SeqError> {
        let Some((offset, line, text)) = self.next_line()? else { return Ok(None) };
        let fields: Vec<String> = text.split(',').map(|s| s.trim().to_string()).collect();
        if fields.len() != self.head.header.len() {
            return Err(SeqError::line(
                &self.head.path,
                line,
                format!("{} fields, the header has {}", fields.len(), self.head.header.len()),
            ));
        }
        Ok(Some(RawRow { offset, line, fields }))
    }
}

impl Csv {
    pub fn read(path: &Path, required: &[&str], optional: &[&str]) -> Result<Csv, SeqError> {
        let mut lines = CsvLines::open(path, required, optional)?;
        let mut rows = Vec::new();
        while let Some(r) = lines.next_row()? {
            rows.push((r.line, r.fields));
        }
        Ok(Csv { head: lines.head, rows })
    }

    pub fn iter(&self) -> impl Iterator<Item = Row<'_>> {
        self.rows.iter().map(move |(line, fields)| self.head.row(*line, fields))
    }

    pub fn has(&self, col: &str) -> bool {
        self.head.has(col)
    }
}

impl Row<'_> {
    pub fn err(&self, field: &str, msg: impl Into<String>) -> SeqError {
        SeqError::at(&self.head.path, self.line, field, msg)
    }

    /// The raw text of a column ("" when the column is absent).
    pub fn str(&self, col: &str) -> &str {
        self.head.header.iter().position(|h| h == col).map(|i| self.fields[i].as_str()).unwrap_or("")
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
