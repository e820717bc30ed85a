//! The sequence format's CSV files, read through the `csv` crate: a header,
//! comma-separated fields, quoting, CRLF line ends and a UTF-8 byte-order
//! mark as spreadsheets write them; blank lines and `#` lines are skipped.
//! Every error names the file, the line and the field.

use super::SeqError;
use std::io::{Read, Seek};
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

/// A CSV file read a record at a time (long files are never held whole):
/// the header checked on open, then the data rows, each checked for its
/// number of fields.
pub struct CsvLines {
    pub head: Head,
    reader: csv::Reader<std::fs::File>,
    /// The byte offset and line number where `reader` started (past a
    /// byte-order mark; a resumed reader counts from its offset).
    base_offset: u64,
    base_line: usize,
    record: csv::StringRecord,
}

/// UTF-8's byte-order mark, which Excel's "CSV UTF-8" writes first.
const BOM: &[u8] = b"\xEF\xBB\xBF";

fn reader(file: std::fs::File) -> csv::Reader<std::fs::File> {
    // fields are counted against the header here (to name the line), and
    // comments are recognised after leading blanks too
    csv::ReaderBuilder::new().has_headers(false).flexible(true).trim(csv::Trim::All).from_reader(file)
}

impl CsvLines {
    pub fn open(path: &Path, required: &[&str], optional: &[&str]) -> Result<CsvLines, SeqError> {
        let cannot = |e: std::io::Error| SeqError::file(path, format!("cannot read: {e}"));
        let mut file = std::fs::File::open(path).map_err(cannot)?;
        let mut first = [0u8; 3];
        let n = read_up_to(&mut file, &mut first).map_err(cannot)?;
        let skip = if first[..n] == *BOM { 3 } else { 0 };
        file.seek(std::io::SeekFrom::Start(skip)).map_err(cannot)?;
        let head = Head { path: path.to_path_buf(), header: Vec::new() };
        let mut r =
            CsvLines { head, reader: reader(file), base_offset: skip, base_line: 1, record: csv::StringRecord::new() };
        let (hl, header) = match r.next_record()? {
            Some((_, line, fields)) => (line, fields),
            None => return Err(SeqError::file(path, "empty file: a header line is required")),
        };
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
        let path = &head.path;
        let mut file = std::fs::File::open(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
        file.seek(std::io::SeekFrom::Start(offset)).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
        Ok(CsvLines {
            head: head.clone(),
            reader: reader(file),
            base_offset: offset,
            base_line: line,
            record: csv::StringRecord::new(),
        })
    }

    /// The next record that is not blank or a comment: (offset, line, fields).
    fn next_record(&mut self) -> Result<Option<(u64, usize, Vec<String>)>, SeqError> {
        loop {
            let more = self.reader.read_record(&mut self.record).map_err(|e| {
                let line = e.position().map_or(self.base_line, |p| self.base_line + p.line() as usize - 1);
                let why = match e.kind() {
                    csv::ErrorKind::Utf8 { .. } => "not UTF-8 text".to_string(),
                    _ => format!("cannot read: {e}"),
                };
                SeqError::line(&self.head.path, line, why)
            })?;
            if !more {
                return Ok(None);
            }
            let pos = self.record.position().expect("a record read from a file has a position");
            let (offset, line) = (self.base_offset + pos.byte(), self.base_line + pos.line() as usize - 1);
            let blank = self.record.iter().all(str::is_empty);
            let comment = self.record.get(0).is_some_and(|f| f.starts_with('#'));
            if !blank && !comment {
                return Ok(Some((offset, line, self.record.iter().map(String::from).collect())));
            }
        }
    }

    /// The next data row, checked for its number of fields.
    pub fn next_row(&mut self) -> Result<Option<RawRow>, SeqError> {
        let Some((offset, line, fields)) = self.next_record()? else { return Ok(None) };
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

/// Reads up to `buf.len()` bytes (fewer at the end of the file).
fn read_up_to(file: &mut std::fs::File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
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
