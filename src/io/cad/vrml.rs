//! VRML 2.0 (`.wrl`) as ViSP writes and reads its models: every
//! `IndexedFaceSet`'s `coord Coordinate { point [...] }` and `coordIndex
//! [...]` (faces ended by -1), under any `Group` or `Transform` (its
//! `translation`, `rotation` and `scale` applied; `center` and
//! `scaleOrientation` refused by name; a mirroring scale turns the faces
//! round so that they still face out), `ccw FALSE` faces turned round.
//! Other nodes and fields are read past; `USE` of a node is refused by
//! name. A hand parser, as no kept crate reads VRML 2.0: it is a token
//! stream of words, strings and brackets, `#` to the end of a line a
//! comment and commas white space.

use super::Mesh;
use crate::error::SeqError;
use crate::geometry::{exp_so3, Mat3, Vec3};
use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Open(char),
    Close(char),
    Word(String),
    Str,
}

struct Tokens<'a> {
    path: &'a Path,
    toks: Vec<(usize, Tok)>,
    at: usize,
}

fn tokenize(text: &str) -> Vec<(usize, Tok)> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut chars = line.chars().peekable();
        let mut word = String::new();
        let flush = |w: &mut String, out: &mut Vec<(usize, Tok)>| {
            if !w.is_empty() {
                out.push((n + 1, Tok::Word(std::mem::take(w))));
            }
        };
        while let Some(c) = chars.next() {
            match c {
                '#' => break,
                '"' => {
                    flush(&mut word, &mut out);
                    // a string (skipped): to its closing quote on this line
                    let mut escaped = false;
                    for d in chars.by_ref() {
                        if d == '"' && !escaped {
                            break;
                        }
                        escaped = d == '\\' && !escaped;
                    }
                    out.push((n + 1, Tok::Str));
                }
                '{' | '[' => {
                    flush(&mut word, &mut out);
                    out.push((n + 1, Tok::Open(c)));
                }
                '}' | ']' => {
                    flush(&mut word, &mut out);
                    out.push((n + 1, Tok::Close(c)));
                }
                c if c.is_whitespace() || c == ',' => flush(&mut word, &mut out),
                c => word.push(c),
            }
        }
        flush(&mut word, &mut out);
    }
    out
}

impl Tokens<'_> {
    fn line(&self) -> usize {
        self.toks.get(self.at).or(self.toks.last()).map_or(1, |t| t.0)
    }

    fn err(&self, field: &str, msg: impl Into<String>) -> SeqError {
        SeqError::at(self.path, self.line(), field, msg.into())
    }

    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.at).map(|t| &t.1)
    }

    fn next(&mut self, field: &str) -> Result<Tok, SeqError> {
        let t = self.toks.get(self.at).map(|t| t.1.clone()).ok_or_else(|| self.err(field, "the file ends here"))?;
        self.at += 1;
        Ok(t)
    }

    fn expect(&mut self, want: Tok, field: &str) -> Result<(), SeqError> {
        let at = self.at;
        match self.next(field)? {
            t if t == want => Ok(()),
            t => {
                self.at = at;
                Err(self.err(field, format!("expected {want:?}, found {t:?}")))
            }
        }
    }

    fn number(&mut self, field: &str) -> Result<f64, SeqError> {
        let at = self.at;
        match self.next(field)? {
            Tok::Word(w) => w.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                self.at = at;
                self.err(field, format!("'{w}' is not a finite number"))
            }),
            t => {
                self.at = at;
                Err(self.err(field, format!("expected a number, found {t:?}")))
            }
        }
    }

    /// A bracketed list of numbers.
    fn numbers(&mut self, field: &str) -> Result<Vec<f64>, SeqError> {
        self.expect(Tok::Open('['), field)?;
        let mut v = Vec::new();
        while self.peek() != Some(&Tok::Close(']')) {
            v.push(self.number(field)?);
        }
        self.at += 1;
        Ok(v)
    }

    /// Reads past a balanced `{...}` or `[...]` whose opening is next.
    fn skip_block(&mut self, field: &str) -> Result<(), SeqError> {
        let mut depth = 0usize;
        loop {
            match self.next(field)? {
                Tok::Open(_) => depth += 1,
                Tok::Close(_) => {
                    depth -= 1;
                    if depth == 0 {
                        return Ok(());
                    }
                }
                _ => {}
            }
        }
    }

    /// Reads past a field's value: a node, a list, a string, TRUE / FALSE
    /// or a run of numbers.
    fn skip_value(&mut self, field: &str) -> Result<(), SeqError> {
        match self.peek() {
            Some(Tok::Open(_)) => self.skip_block(field),
            Some(Tok::Str) => {
                self.at += 1;
                Ok(())
            }
            Some(Tok::Word(w)) if w == "USE" => Err(self.err(field, "USE of a node is not supported")),
            Some(Tok::Word(w)) if w.parse::<f64>().is_ok() => {
                while matches!(self.peek(), Some(Tok::Word(w)) if w.parse::<f64>().is_ok()) {
                    self.at += 1;
                }
                Ok(())
            }
            Some(Tok::Word(_)) => {
                let w = self.next(field)?;
                if matches!(&w, Tok::Word(w) if w == "DEF") {
                    self.next(field)?;
                    return self.skip_value(field);
                }
                // a node (a type name and its block) or a keyword (TRUE, NULL)
                if self.peek() == Some(&Tok::Open('{')) {
                    self.skip_block(field)?;
                }
                Ok(())
            }
            _ => Err(self.err(field, "expected a value")),
        }
    }
}

/// A `.wrl` file's faces, every `IndexedFaceSet` placed by the transforms above it.
pub(super) fn read(path: &Path) -> Result<Mesh, SeqError> {
    let text = std::fs::read_to_string(path).map_err(|e| SeqError::file(path, format!("cannot read: {e}")))?;
    if !text.starts_with("#VRML V2.0") {
        return Err(SeqError::line(path, 1, "not a VRML 2.0 file (it should begin '#VRML V2.0 utf8')"));
    }
    let mut t = Tokens { path, toks: tokenize(&text), at: 0 };
    let mut mesh = Mesh::default();
    while t.peek().is_some() {
        node(&mut t, &(Mat3::identity(), Vec3::zeros()), 0, &mut mesh)?;
    }
    if mesh.faces.is_empty() {
        return Err(SeqError::file(path, "no IndexedFaceSet with faces"));
    }
    Ok(mesh)
}

/// A placement: `x -> m x + t`.
type Place = (Mat3, Vec3);

/// Nodes nested deeper than this are refused (a file is not a stack).
const MAX_NESTING: usize = 64;

/// One node (`[DEF name] Type { fields }`) under `place`, `depth` nodes down.
fn node(t: &mut Tokens, place: &Place, depth: usize, mesh: &mut Mesh) -> Result<(), SeqError> {
    if depth > MAX_NESTING {
        return Err(t.err("node", format!("nodes nested deeper than {MAX_NESTING}")));
    }
    let mut kind = match t.next("node")? {
        Tok::Word(w) => w,
        other => return Err(t.err("node", format!("expected a node, found {other:?}"))),
    };
    if kind == "DEF" {
        t.next("DEF")?;
        kind = match t.next("node")? {
            Tok::Word(w) => w,
            other => return Err(t.err("node", format!("expected a node after DEF name, found {other:?}"))),
        };
    }
    if kind == "USE" {
        return Err(t.err("USE", "USE of a node is not supported"));
    }
    t.expect(Tok::Open('{'), &kind)?;
    let mut here = *place;
    let (mut coords, mut index, mut ccw) = (None::<Vec<f64>>, None::<(usize, Vec<f64>)>, true);
    let (mut translation, mut rotation, mut scale) = (Vec3::zeros(), Mat3::identity(), Vec3::repeat(1.0));
    let mut nested = Vec::new();
    while t.peek() != Some(&Tok::Close('}')) {
        let field = match t.next(&kind)? {
            Tok::Word(w) => w,
            other => return Err(t.err(&kind, format!("expected a field name, found {other:?}"))),
        };
        match (kind.as_str(), field.as_str()) {
            ("Transform", "translation") => {
                translation = Vec3::new(t.number(&field)?, t.number(&field)?, t.number(&field)?);
            }
            ("Transform", "rotation") => {
                let axis = Vec3::new(t.number(&field)?, t.number(&field)?, t.number(&field)?);
                let angle = t.number(&field)?;
                rotation = if axis.norm() > 0.0 {
                    exp_so3(&(axis.normalize() * angle)).to_rotation_matrix().into_inner()
                } else {
                    Mat3::identity()
                };
            }
            ("Transform", "scale") => scale = Vec3::new(t.number(&field)?, t.number(&field)?, t.number(&field)?),
            ("Transform", "center" | "scaleOrientation") => {
                return Err(t.err(&field, "a Transform's center and scaleOrientation are not supported"));
            }
            // read once the node's own fields are (they may follow)
            (_, "children") | ("Shape", "geometry") => {
                nested.push(t.at);
                t.skip_value(&field)?;
            }
            ("IndexedFaceSet", "coord") => coords = Some(coordinate(t)?),
            ("IndexedFaceSet", "coordIndex") => index = Some((t.line(), t.numbers(&field)?)),
            ("IndexedFaceSet", "ccw") => ccw = !matches!(t.next(&field)?, Tok::Word(w) if w == "FALSE"),
            _ => t.skip_value(&field)?,
        }
    }
    t.at += 1;
    let end = t.at;
    // a transform applies to its children: T R S x
    if kind == "Transform" {
        let m = rotation * Mat3::from_diagonal(&scale);
        here = (place.0 * m, place.0 * translation + place.1);
    }
    for at in nested {
        t.at = at;
        if t.peek() == Some(&Tok::Open('[')) {
            t.at += 1;
            while t.peek() != Some(&Tok::Close(']')) {
                node(t, &here, depth + 1, mesh)?;
            }
        } else {
            node(t, &here, depth + 1, mesh)?;
        }
    }
    t.at = end;
    if kind == "IndexedFaceSet" {
        let coords = coords.ok_or_else(|| t.err("coord", "an IndexedFaceSet without coord"))?;
        let (line, index) = index.ok_or_else(|| t.err("coordIndex", "an IndexedFaceSet without coordIndex"))?;
        faces(t.path, line, &coords, &index, ccw, &here, mesh)?;
    }
    Ok(())
}

/// `[DEF name] Coordinate { point [ x y z, ... ] }`.
fn coordinate(t: &mut Tokens) -> Result<Vec<f64>, SeqError> {
    if t.peek() == Some(&Tok::Word("DEF".into())) {
        t.at += 2;
    }
    match t.next("coord")? {
        Tok::Word(w) if w == "Coordinate" => {}
        Tok::Word(w) if w == "USE" => return Err(t.err("coord", "USE of a node is not supported")),
        other => return Err(t.err("coord", format!("expected Coordinate, found {other:?}"))),
    }
    t.expect(Tok::Open('{'), "Coordinate")?;
    let mut point = None;
    while t.peek() != Some(&Tok::Close('}')) {
        match t.next("Coordinate")? {
            Tok::Word(w) if w == "point" => point = Some(t.numbers("point")?),
            Tok::Word(w) => t.skip_value(&w)?,
            other => return Err(t.err("Coordinate", format!("expected a field name, found {other:?}"))),
        }
    }
    t.at += 1;
    let p = point.ok_or_else(|| t.err("point", "a Coordinate without point"))?;
    if p.len() % 3 != 0 {
        return Err(t.err("point", format!("{} numbers: not x y z triples", p.len())));
    }
    Ok(p)
}

/// One face set's faces, placed, appended to the mesh.
fn faces(
    path: &Path,
    line: usize,
    coords: &[f64],
    index: &[f64],
    ccw: bool,
    place: &Place,
    mesh: &mut Mesh,
) -> Result<(), SeqError> {
    let off = mesh.vertices.len();
    let n = coords.len() / 3;
    mesh.vertices
        .extend((0..n).map(|i| place.0 * Vec3::new(coords[3 * i], coords[3 * i + 1], coords[3 * i + 2]) + place.1));
    // a mirroring transform (a negative scale) turns the faces round too
    let turned = !ccw ^ (place.0.determinant() < 0.0);
    let mut face = Vec::new();
    for (k, &i) in index.iter().chain([-1.0].iter()).enumerate() {
        if i == -1.0 {
            if !face.is_empty() {
                if turned {
                    face.reverse();
                }
                mesh.faces.push(std::mem::take(&mut face));
            }
        } else if i.fract() == 0.0 && i >= 0.0 && (i as usize) < n {
            face.push(off + i as usize);
        } else {
            return Err(SeqError::at(path, line, "coordIndex", format!("entry {k}: {i} is not a point of the {n}")));
        }
    }
    Ok(())
}
