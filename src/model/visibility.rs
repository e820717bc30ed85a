//! What a camera sees of a model with faces (a CAD model's): a face is seen
//! when it faces the camera, with ViSP's appear / disappear angles as
//! hysteresis; a line or point is seen when a face holding it is seen (or no
//! face holds it) and some part of it lies in the image with no face nearer
//! the camera in front of it (ray casting against every face).
//!
//! ViSP's `vpMbGenericTracker` decides a face by the angle between its
//! normal and the line of sight to its center (appear under 70 degrees,
//! disappear over 80, `teabox.xml`'s `<face>`), and clips lines by a
//! scan-line depth test; this does the angle test the same way and the depth
//! test by casting rays to samples along each line.

use crate::geometry::{Intrinsics, Pose, Vec3};
use crate::model::{Model, ModelFace};

/// The angles (degrees, between a face's outward normal and the line from
/// its center to the camera) under which an unseen face appears and over
/// which a seen face disappears.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaceAngles {
    pub appear_deg: f64,
    pub disappear_deg: f64,
    /// A face turned past those angles, but not away (under 90 degrees),
    /// is still seen while its footprint in the image is at least this
    /// wide, pixels (twice its clipped area over its perimeter: a strip's
    /// width): a corridor's walls, long and seen along, fill much of the
    /// image though their centers are at 75-85 degrees, while a box's side
    /// seen edge-on is a sliver whose edges crowd together, which is what
    /// the angles are for. ViSP has no such rule (infinite: the angles
    /// alone). Default 40 px.
    pub min_width_px: f64,
}

impl Default for FaceAngles {
    /// ViSP's angles (`teabox.xml`), and walls seen along kept.
    fn default() -> Self {
        FaceAngles { appear_deg: 70.0, disappear_deg: 80.0, min_width_px: 40.0 }
    }
}

/// Samples cast along a line (its ends excluded by half a step): a line is
/// seen when one of them is.
const LINE_SAMPLES: usize = 16;

/// What one pose sees of the model, by index into its faces, lines and points.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Visibility {
    pub faces: Vec<bool>,
    pub lines: Vec<bool>,
    pub points: Vec<bool>,
}

impl Visibility {
    /// Seen or not by landmark id (points' and lines' ids share one namespace).
    pub fn by_id<'m>(&self, model: &'m Model) -> std::collections::HashMap<&'m str, bool> {
        let points = model.points.iter().map(|p| p.id.as_str()).zip(self.points.iter().copied());
        points.chain(model.lines.iter().map(|l| l.id.as_str()).zip(self.lines.iter().copied())).collect()
    }
}

/// Which faces hold each line and each point, and each face's plane and
/// bounding box for the ray tests (computed once per model).
#[derive(Clone, Debug, Default)]
pub struct Holders {
    pub lines: Vec<Vec<usize>>,
    pub points: Vec<Vec<usize>>,
    planes: Vec<Option<Plane>>,
}

/// A face's unit normal, its plane's offset `n . x`, and its bounding box.
#[derive(Clone, Copy, Debug)]
struct Plane {
    n: Vec3,
    offset: f64,
    lo: Vec3,
    hi: Vec3,
}

impl Plane {
    fn of(f: &ModelFace) -> Option<Plane> {
        let n = f.normal()?;
        let lo = f.vertices.iter().fold(Vec3::repeat(f64::INFINITY), |a, v| a.inf(v));
        let hi = f.vertices.iter().fold(Vec3::repeat(f64::NEG_INFINITY), |a, v| a.sup(v));
        Some(Plane { n, offset: n.dot(&f.vertices[0]), lo, hi })
    }

    /// The segment from `c` to `c + d` misses the box (slabs, with a margin
    /// of 1e-9 of the box's size so that a face in an axis plane is kept).
    fn missed(&self, c: &Vec3, d: &Vec3) -> bool {
        let pad = 1e-9 * (self.hi - self.lo).norm().max(f64::MIN_POSITIVE);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for i in 0..3 {
            let (lo, hi) = (self.lo[i] - pad, self.hi[i] + pad);
            if d[i].abs() < 1e-300 {
                if c[i] < lo || c[i] > hi {
                    return true;
                }
                continue;
            }
            let (a, b) = ((lo - c[i]) / d[i], (hi - c[i]) / d[i]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
            if t0 > t1 {
                return true;
            }
        }
        false
    }
}

impl Holders {
    /// A line is held by the faces both its end points lie on, a point by
    /// those it lies on: on a side, or in the face's plane and inside it
    /// (a mark on a box's side, a door in a wall), to 1e-9 of the face's size.
    pub fn of(model: &Model) -> Holders {
        let on = |f: &ModelFace, p: &Vec3| {
            let tol = 1e-9 * f.extent().max(f64::MIN_POSITIVE);
            let n = f.vertices.len();
            let on_side = (0..n).any(|i| segment_distance(p, &f.vertices[i], &f.vertices[(i + 1) % n]) <= tol);
            on_side || f.normal().is_some_and(|nf| (p - f.vertices[0]).dot(&nf).abs() <= tol && inside(f, &nf, p))
        };
        let holders = |a: &[Vec3]| -> Vec<usize> {
            (0..model.faces.len()).filter(|&k| a.iter().all(|p| on(&model.faces[k], p))).collect()
        };
        Holders {
            lines: model.lines.iter().map(|l| holders(&[l.a, l.b])).collect(),
            points: model.points.iter().map(|p| holders(&[p.xyz])).collect(),
            planes: model.faces.iter().map(Plane::of).collect(),
        }
    }
}

/// Visibility carried from frame to frame, as ViSP's tracker carries it:
/// the model's face holders (found once per model) and the last solved
/// frame's visibility, whose seen faces stay seen to the disappear angle.
#[derive(Clone, Debug, Default)]
pub struct Sight {
    pub angles: FaceAngles,
    /// How far outside the image a line or point may be and still be seen,
    /// pixels: 0 clips to the image; the front end leaves clipping to its
    /// matching's gates (infinite), since a predicted pose is uncertain.
    pub margin_px: f64,
    holders: Option<(u64, Holders)>,
    last: Option<Visibility>,
}

impl Sight {
    pub fn new(angles: FaceAngles, margin_px: f64) -> Self {
        Sight { angles, margin_px, holders: None, last: None }
    }

    /// What the camera at `pose` sees, with the last settled frame's
    /// hysteresis; `None` for a model without faces (all of it is a
    /// candidate, as before faces).
    pub fn at(&mut self, model: &Model, k: &Intrinsics, pose: &Pose) -> Option<Visibility> {
        if model.faces.is_empty() {
            return None;
        }
        let key = fingerprint(model);
        if self.holders.as_ref().is_none_or(|(k0, _)| *k0 != key) {
            // a changed model (extension adds lines and points): the last
            // frame's visibility no longer indexes it
            self.holders = Some((key, Holders::of(model)));
            self.last = None;
        }
        let holders = &self.holders.as_ref()?.1;
        Some(visible(model, holders, k, pose, (self.angles, self.margin_px), self.last.as_ref()))
    }

    /// The frame's solved pose saw `v`: the next frame's hysteresis.
    pub fn settle(&mut self, v: Option<Visibility>) {
        self.last = v;
    }

    /// Forget the last frame (the track was lost): faces appear afresh.
    pub fn reset(&mut self) {
        self.last = None;
    }
}

/// Tells one model from another cheaply: its sizes and its coordinates' bits.
fn fingerprint(model: &Model) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (model.points.len(), model.lines.len(), model.faces.len()).hash(&mut h);
    let coords = model.points.iter().map(|p| p.xyz).chain(model.lines.iter().flat_map(|l| [l.a, l.b]));
    for x in coords.chain(model.faces.iter().flat_map(|f| f.vertices.iter().copied())) {
        for c in x.iter() {
            c.to_bits().hash(&mut h);
        }
    }
    h.finish()
}

fn segment_distance(p: &Vec3, a: &Vec3, b: &Vec3) -> f64 {
    let d = b - a;
    let t = ((p - a).dot(&d) / d.norm_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
    (p - (a + d * t)).norm()
}

/// What the camera at `pose` sees, `look` its faces' angles and how far
/// outside the image (pixels) a feature still counts; `previous` (the last
/// frame's) gives the faces' hysteresis. A model without faces is seen
/// whole where it is in front of the camera and in the image.
pub fn visible(
    model: &Model,
    holders: &Holders,
    k: &Intrinsics,
    pose: &Pose,
    look: (FaceAngles, f64),
    previous: Option<&Visibility>,
) -> Visibility {
    let (angles, margin) = look;
    let c = pose.center();
    let faces: Vec<bool> = model
        .faces
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let Some(n) = f.normal() else { return false };
            let m = f.vertices.iter().sum::<Vec3>() / f.vertices.len() as f64;
            let to_camera = c - m;
            let cos = n.dot(&to_camera) / to_camera.norm().max(f64::MIN_POSITIVE);
            let was = previous.and_then(|p| p.faces.get(i)).copied().unwrap_or(false);
            let limit = if was { angles.disappear_deg } else { angles.appear_deg };
            let in_front = f.vertices.iter().any(|v| pose.transform(v).z > 0.0);
            in_front
                && (cos > limit.to_radians().cos()
                    || (cos > 0.0
                        && angles.min_width_px.is_finite()
                        && footprint_width(f, k, pose) >= angles.min_width_px))
        })
        .collect();
    let held_seen = |hs: &[usize]| hs.is_empty() || hs.iter().any(|&f| faces[f]);
    let lines = model
        .lines
        .iter()
        .zip(&holders.lines)
        .map(|(l, hs)| {
            held_seen(hs)
                && (0..LINE_SAMPLES).any(|s| {
                    let t = (s as f64 + 0.5) / LINE_SAMPLES as f64;
                    unoccluded(model, holders, hs, (k, pose, margin), &(l.a + (l.b - l.a) * t))
                })
        })
        .collect();
    let points = model
        .points
        .iter()
        .zip(&holders.points)
        .map(|(p, hs)| held_seen(hs) && unoccluded(model, holders, hs, (k, pose, margin), &p.xyz))
        .collect();
    Visibility { faces, lines, points }
}

/// A face's footprint in the image: the polygon clipped to the front of
/// the camera, projected and clipped to the image; twice its area over its
/// perimeter, pixels (0 when nothing is left).
pub fn footprint_width(f: &ModelFace, k: &Intrinsics, pose: &Pose) -> f64 {
    let near = 1e-6 * f.extent();
    let cam: Vec<Vec3> = f.vertices.iter().map(|v| pose.transform(v)).collect();
    let front = clip(&cam, |p| p.z - near, |a, b, t| a + (b - a) * t);
    let mut poly: Vec<crate::geometry::Vec2> = front.iter().filter_map(|p| k.project(p)).collect();
    type Side = fn(&crate::geometry::Vec2, f64, f64) -> f64;
    let sides: [Side; 4] = [|p, _, _| p.x, |p, w, _| w - p.x, |p, _, _| p.y, |p, _, h| h - p.y];
    for side in sides {
        poly = clip(&poly, |p| side(p, k.width, k.height), |a, b, t| a + (b - a) * t);
    }
    let n = poly.len();
    if n < 3 {
        return 0.0;
    }
    let (mut area2, mut perimeter) = (0.0, 0.0);
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        area2 += a.x * b.y - b.x * a.y;
        perimeter += (b - a).norm();
    }
    if perimeter > 0.0 {
        area2.abs() / perimeter
    } else {
        0.0
    }
}

/// Sutherland-Hodgman: the part of a convex or concave polygon where
/// `d >= 0`, `lerp` placing the crossings.
fn clip<T: Copy>(poly: &[T], d: impl Fn(&T) -> f64, lerp: impl Fn(&T, &T, f64) -> T) -> Vec<T> {
    let n = poly.len();
    let mut out = Vec::with_capacity(n + 2);
    for i in 0..n {
        let (a, b) = (&poly[i], &poly[(i + 1) % n]);
        let (da, db) = (d(a), d(b));
        if da >= 0.0 {
            out.push(*a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            out.push(lerp(a, b, da / (da - db)));
        }
    }
    out
}

/// `x` is in front of the camera, in the image grown by `margin` pixels,
/// and no face but its own (`own`) meets the ray from the camera to it
/// nearer than it.
fn unoccluded(model: &Model, h: &Holders, own: &[usize], view: (&Intrinsics, &Pose, f64), x: &Vec3) -> bool {
    let (k, pose, margin) = view;
    let Some(uv) = k.project(&pose.transform(x)) else { return false };
    if !(-margin..=k.width + margin).contains(&uv.x) || !(-margin..=k.height + margin).contains(&uv.y) {
        return false;
    }
    let c = pose.center();
    let d = x - c;
    model
        .faces
        .iter()
        .zip(&h.planes)
        .enumerate()
        .all(|(i, (f, p))| own.contains(&i) || p.as_ref().is_none_or(|p| p.missed(&c, &d) || !hits(f, p, &c, &d)))
}

/// The ray `c + s d` meets the face at some 0 < s < 1 - 1e-9 (before the
/// point `c + d`).
fn hits(f: &ModelFace, p: &Plane, c: &Vec3, d: &Vec3) -> bool {
    let denom = p.n.dot(d);
    if denom.abs() < 1e-15 {
        return false;
    }
    let s = (p.offset - p.n.dot(c)) / denom;
    if !(s > 1e-9 && s < 1.0 - 1e-9) {
        return false;
    }
    inside(f, &p.n, &(c + d * s))
}

/// `p` (on the face's plane) is inside the polygon: crossings of a ray in
/// the plane, on the two axes the normal leaves most of.
/// Whether `p`, on the plane of face `f` (unit normal `n`), lies inside its outline.
pub fn inside_face(f: &ModelFace, n: &Vec3, p: &Vec3) -> bool {
    inside(f, n, p)
}

fn inside(f: &ModelFace, n: &Vec3, p: &Vec3) -> bool {
    let drop = n.iamax();
    let (u, v) = match drop {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    let m = f.vertices.len();
    let mut odd = false;
    for i in 0..m {
        let (a, b) = (&f.vertices[i], &f.vertices[(i + 1) % m]);
        if (a[v] > p[v]) != (b[v] > p[v]) {
            let x = a[u] + (p[v] - a[v]) / (b[v] - a[v]) * (b[u] - a[u]);
            if x > p[u] {
                odd = !odd;
            }
        }
    }
    odd
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec3;
    use rand::{Rng, SeedableRng};

    fn model(cao: &str) -> Model {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.cao");
        std::fs::write(&p, cao).unwrap();
        crate::io::cad::read(&p).unwrap()
    }

    /// A box `[x0, x0 + w] x [0, 1] x [0, 1]` as `.cao` points and faces.
    fn boxes(x0s: &[f64], w: f64) -> String {
        let mut pts = String::new();
        let mut faces = String::new();
        for (b, x0) in x0s.iter().enumerate() {
            for (x, y, z) in [
                (0., 0., 0.),
                (1., 0., 0.),
                (1., 1., 0.),
                (0., 1., 0.),
                (0., 0., 1.),
                (1., 0., 1.),
                (1., 1., 1.),
                (0., 1., 1.),
            ] {
                pts += &format!("{} {y} {z}\n", x0 + w * x);
            }
            let o = 8 * b;
            for q in [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]] {
                faces += &format!("4 {} {} {} {}\n", q[0] + o, q[1] + o, q[2] + o, q[3] + o);
            }
        }
        format!("V1\n{}\n{pts}0\n0\n{}\n{faces}0\n0\n", 8 * x0s.len(), 6 * x0s.len())
    }

    fn camera() -> Intrinsics {
        Intrinsics::new(640.0, 480.0, 300.0, 300.0, 320.0, 240.0)
    }

    /// A convex box seen from 1000 random poses around it, the faces' angles
    /// at 90 degrees (no hysteresis): a face is seen exactly when it faces
    /// the camera, and an edge exactly when one of its two faces is (nothing
    /// else of a convex object can hide it), wherever it is in the image.
    #[test]
    fn a_convex_box_shows_the_edges_of_its_front_faces() {
        let m = model(&boxes(&[0.0], 1.5));
        let h = Holders::of(&m);
        assert!(h.lines.iter().all(|hs| hs.len() == 2), "every edge has two faces");
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let center = Vec3::new(0.75, 0.5, 0.5);
        let flat = FaceAngles { appear_deg: 90.0, disappear_deg: 90.0, min_width_px: f64::INFINITY };
        let k = Intrinsics::new(4000.0, 4000.0, 300.0, 300.0, 2000.0, 2000.0);
        for _ in 0..1000 {
            let dir = Vec3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
            if dir.norm() < 0.1 {
                continue;
            }
            let c = center + dir.normalize() * rng.gen_range(3.0..8.0);
            let up = if dir.normalize().z.abs() > 0.9 { Vec3::x() } else { Vec3::z() };
            let pose = Pose::look_at(&c, &center, &up);
            let v = visible(&m, &h, &k, &pose, (flat, 0.0), None);
            for (i, f) in m.faces.iter().enumerate() {
                let fc = f.vertices.iter().sum::<Vec3>() / 4.0;
                assert_eq!(v.faces[i], f.normal().unwrap().dot(&(c - fc)) > 0.0, "face {i} from {c:?}");
            }
            for (i, hs) in h.lines.iter().enumerate() {
                assert_eq!(v.lines[i], hs.iter().any(|&f| v.faces[f]), "edge {i} from {c:?}");
            }
        }
    }

    /// Two boxes in a row seen along the row: the far box's faces that face
    /// the camera are seen, but its edges and corners behind the near box are
    /// not, and those beside it are.
    #[test]
    fn a_near_box_hides_the_far_one() {
        let m = model(&boxes(&[0.0, 3.0], 1.0));
        let h = Holders::of(&m);
        // from x = -6 on the boxes' axis: the far box (x 3-4) is wholly behind
        // the near one (x 0-1) and smaller in the image
        let pose = Pose::look_at(&Vec3::new(-6.0, 0.5, 0.5), &Vec3::new(3.5, 0.5, 0.5), &Vec3::z());
        let v = visible(&m, &h, &camera(), &pose, (FaceAngles::default(), 0.0), None);
        // the near box: its face x = 0 (f5... its -x face) is seen, and its 4 edges
        let seen_near = (0..12).filter(|&i| v.lines[i]).count();
        let seen_far = (12..24).filter(|&i| v.lines[i]).count();
        assert_eq!(seen_near, 4, "the near box's front face's four edges");
        assert_eq!(seen_far, 0, "the far box is hidden");
        assert_eq!((8..16).filter(|&i| v.points[i]).count(), 0, "the far box's corners are hidden");
        // from the side (y = -6), both boxes show their -y faces' edges
        let side = Pose::look_at(&Vec3::new(2.0, -6.0, 0.5), &Vec3::new(2.0, 0.5, 0.5), &Vec3::z());
        let v = visible(&m, &h, &camera(), &side, (FaceAngles::default(), 0.0), None);
        assert_eq!((0..12).filter(|&i| v.lines[i]).count(), 4);
        assert_eq!((12..24).filter(|&i| v.lines[i]).count(), 4);
    }

    /// A face turning away stays seen to 80 degrees once seen, and appears
    /// only under 70 (ViSP's hysteresis).
    #[test]
    fn faces_appear_and_disappear_with_hysteresis() {
        let m = model(&boxes(&[0.0], 1.0));
        let h = Holders::of(&m);
        // the -y face (points 0, 1, 5, 4: y = 0), center (0.5, 0, 0.5)
        let f = m.faces.iter().position(|f| f.vertices.iter().all(|v| v.y == 0.0)).unwrap();
        let at = |deg: f64| {
            let a = deg.to_radians();
            let c = Vec3::new(0.5 + 5.0 * a.sin(), -5.0 * a.cos(), 0.5);
            Pose::look_at(&c, &Vec3::new(0.5, 0.0, 0.5), &Vec3::z())
        };
        let k = camera();
        let fresh = |deg| visible(&m, &h, &k, &at(deg), (FaceAngles::default(), 0.0), None).faces[f];
        assert!(fresh(60.0) && !fresh(75.0));
        let seen = visible(&m, &h, &k, &at(60.0), (FaceAngles::default(), 0.0), None);
        let kept = visible(&m, &h, &k, &at(75.0), (FaceAngles::default(), 0.0), Some(&seen));
        assert!(kept.faces[f], "seen at 60 degrees, kept at 75");
        assert!(!visible(&m, &h, &k, &at(85.0), (FaceAngles::default(), 0.0), Some(&kept)).faces[f], "gone at 85");
    }

    /// Brute force, written apart from the code under test: the faces that
    /// hold `x` (in its plane within 1e-9 of the face's size and inside one
    /// of its ear-clipped triangles, barycentric), and whether a face hides
    /// `x` from `c` (the ray meets a triangle of a face that does not hold
    /// it before `x`); `None` when that is within 1e-6 of the scene's size
    /// of a face's boundary (grazing: rounding decides).
    fn brute_holders(m: &Model, x: &Vec3) -> Vec<usize> {
        (0..m.faces.len())
            .filter(|&k| {
                let f = &m.faces[k];
                let n = f.normal().unwrap();
                let tol = 1e-9 * f.extent();
                (x - f.vertices[0]).dot(&n).abs() <= tol
                    && f.triangles().iter().any(|t| bary(&f.vertices, t, &n, x).iter().all(|b| *b >= -1e-9))
            })
            .collect()
    }

    fn bary(v: &[Vec3], t: &[usize; 3], n: &Vec3, p: &Vec3) -> [f64; 3] {
        let (a, b, c) = (v[t[0]], v[t[1]], v[t[2]]);
        let area = (b - a).cross(&(c - a)).dot(n);
        [
            (b - p).cross(&(c - p)).dot(n) / area,
            (c - p).cross(&(a - p)).dot(n) / area,
            (a - p).cross(&(b - p)).dot(n) / area,
        ]
    }

    fn brute_hidden(m: &Model, own: &[usize], c: &Vec3, x: &Vec3, size: f64) -> Option<bool> {
        let d = x - c;
        let mut hidden = false;
        for (k, f) in m.faces.iter().enumerate() {
            if own.contains(&k) {
                continue;
            }
            let n = f.normal().unwrap();
            let denom = n.dot(&d);
            if denom.abs() < 1e-15 {
                continue;
            }
            let s = n.dot(&(f.vertices[0] - c)) / denom;
            if s <= 0.0 || s >= 1.0 {
                continue;
            }
            let p = c + d * s;
            let k_n = f.vertices.len();
            let edge = (0..k_n)
                .map(|i| segment_distance(&p, &f.vertices[i], &f.vertices[(i + 1) % k_n]))
                .fold(f64::INFINITY, f64::min);
            if edge < 1e-6 * size || (1.0 - s) * d.norm() < 1e-6 * size {
                return None;
            }
            hidden |= f.triangles().iter().any(|t| bary(&f.vertices, t, &n, &p).iter().all(|b| *b >= 0.0));
        }
        Some(hidden)
    }

    /// Visibility against brute force on the synthetic scenes' meshes (the
    /// hallway's walls and door, from inside and outside it; the box's
    /// sides), at 1000 random poses each: no disagreement away from grazing.
    /// Grazing is a face within 0.5 degree of its appear angle, a ray within
    /// 1e-6 of the scene's size of a face's boundary, a point within 0.5 px
    /// of the image's border, or a line seen along less than 1/8 of its
    /// length (brute force samples it 512 times; the code, 16): there
    /// rounding or sampling decides, as in any depth test. The cases must
    /// include occlusion: a line whose faces are seen hidden by another face.
    #[test]
    fn visibility_agrees_with_brute_force_on_the_synthetic_scenes() {
        for (name, inside_lo, inside_hi, around) in [
            ("hallway", Vec3::new(-3.8, -4.5, 0.2), Vec3::new(3.8, 39.5, 9.8), 40.0),
            ("box", Vec3::new(-100.0, -75.0, 0.0), Vec3::new(100.0, 75.0, 120.0), 900.0),
        ] {
            let scene = crate::research::synth::scene(name, 1, 1).unwrap();
            use crate::model::{ModelLine, ModelPoint, Status};
            let mut m = Model { faces: scene.faces.clone(), ..Model::default() };
            m.points = (scene.points.iter())
                .map(|(id, x)| ModelPoint {
                    id: id.clone(),
                    xyz: *x,
                    cov: None,
                    status: Status::Model,
                    n_views: 0,
                    angle_deg: None,
                })
                .collect();
            m.lines = (scene.lines.iter())
                .map(|(id, a, b)| ModelLine {
                    id: id.clone(),
                    a: *a,
                    b: *b,
                    cov: None,
                    cov6: None,
                    status: Status::Model,
                    n_views: 0,
                })
                .collect();
            let k = scene.camera;
            let h = Holders::of(&m);
            let size = (inside_hi - inside_lo).norm();
            let mut rng = rand::rngs::StdRng::seed_from_u64(27);
            let (mut checked, mut grazing, mut occluded, mut seen_lines) = (0, 0, 0, 0);
            for i in 0..1000 {
                let u = |rng: &mut rand::rngs::StdRng, lo: f64, hi: f64| rng.gen_range(lo..hi);
                let mid = (inside_lo + inside_hi) / 2.0;
                // half the cameras inside the hallway (or near the box), half around it
                let c = if i % 2 == 0 && name == "hallway" {
                    Vec3::new(
                        u(&mut rng, inside_lo.x, inside_hi.x),
                        u(&mut rng, inside_lo.y, inside_hi.y),
                        u(&mut rng, inside_lo.z, inside_hi.z),
                    )
                } else {
                    let dir = Vec3::new(u(&mut rng, -1.0, 1.0), u(&mut rng, -1.0, 1.0), u(&mut rng, -1.0, 1.0));
                    mid + dir.normalize() * u(&mut rng, 0.4, 1.0) * around
                };
                let target = Vec3::new(
                    u(&mut rng, inside_lo.x, inside_hi.x),
                    u(&mut rng, inside_lo.y, inside_hi.y),
                    u(&mut rng, inside_lo.z, inside_hi.z),
                );
                if (target - c).norm() < 1e-3 * size {
                    continue;
                }
                let up = if (target - c).normalize().z.abs() > 0.9 { Vec3::x() } else { Vec3::z() };
                let pose = Pose::look_at(&c, &target, &up);
                let visp = FaceAngles { min_width_px: f64::INFINITY, ..FaceAngles::default() };
                let v = visible(&m, &h, &k, &pose, (visp, 0.0), None);
                // faces: the appear angle and a vertex in front
                let mut face_grazing = vec![false; m.faces.len()];
                let face_seen: Vec<bool> = m
                    .faces
                    .iter()
                    .enumerate()
                    .map(|(j, f)| {
                        let fc = f.vertices.iter().sum::<Vec3>() / f.vertices.len() as f64;
                        let ang = f.normal().unwrap().angle(&(c - fc)).to_degrees();
                        face_grazing[j] = (ang - 70.0).abs() < 0.5;
                        ang < 70.0 && f.vertices.iter().any(|x| pose.transform(x).z > 0.0)
                    })
                    .collect();
                for j in 0..m.faces.len() {
                    if !face_grazing[j] {
                        assert_eq!(v.faces[j], face_seen[j], "{name} pose {i}: face {}", m.faces[j].id);
                    }
                }
                let in_image = |x: &Vec3| -> Option<bool> {
                    let uv = k.project(&pose.transform(x))?;
                    let d = [uv.x, k.width - uv.x, uv.y, k.height - uv.y].into_iter().fold(f64::INFINITY, f64::min);
                    if d.abs() < 0.5 {
                        return None;
                    }
                    Some(d > 0.0)
                };
                let judge = |x: &Vec3, own: &[usize]| -> Option<bool> {
                    let front = pose.transform(x).z > 0.0;
                    if !front {
                        return Some(false);
                    }
                    Some(in_image(x)? && !brute_hidden(&m, own, &c, x, size)?)
                };
                let held = |own: &[usize]| -> Option<bool> {
                    if own.iter().any(|&j| face_grazing[j]) {
                        return None;
                    }
                    Some(own.is_empty() || own.iter().any(|&j| face_seen[j]))
                };
                for (j, p) in m.points.iter().enumerate() {
                    let own = brute_holders(&m, &p.xyz);
                    let (Some(hs), Some(un)) = (held(&own), judge(&p.xyz, &own)) else {
                        grazing += 1;
                        continue;
                    };
                    checked += 1;
                    assert_eq!(v.points[j], hs && un, "{name} pose {i} ({c:?} to {target:?}): point {}", p.id);
                }
                for (j, l) in m.lines.iter().enumerate() {
                    let own: Vec<usize> =
                        brute_holders(&m, &l.a).into_iter().filter(|f| brute_holders(&m, &l.b).contains(f)).collect();
                    let Some(hs) = held(&own) else {
                        grazing += 1;
                        continue;
                    };
                    let samples: Vec<Option<bool>> =
                        (0..512).map(|s| judge(&(l.a + (l.b - l.a) * ((s as f64 + 0.5) / 512.0)), &own)).collect();
                    let seen = samples.iter().filter(|s| **s == Some(true)).count();
                    let unsure = samples.iter().filter(|s| s.is_none()).count();
                    if hs && ((1..64).contains(&seen) || (seen == 0 && unsure > 0)) {
                        grazing += 1;
                        continue;
                    }
                    checked += 1;
                    let brute = hs && seen > 0;
                    assert_eq!(
                        v.lines[j], brute,
                        "{name} pose {i} ({c:?} to {target:?}): line {} ({seen} of 512 seen)",
                        l.id
                    );
                    if hs
                        && seen == 0
                        && samples.iter().zip(0..).any(|(s, t)| {
                            *s == Some(false)
                                && judge(
                                    &(l.a + (l.b - l.a) * ((t as f64 + 0.5) / 512.0)),
                                    &(0..m.faces.len()).collect::<Vec<_>>(),
                                ) == Some(true)
                        })
                    {
                        occluded += 1;
                    }
                    seen_lines += usize::from(brute);
                }
            }
            eprintln!(
                "{name}: {checked} checked, {grazing} grazing, {seen_lines} lines seen, {occluded} hidden by a face"
            );
            assert!(grazing * 20 < checked, "{name}: {grazing} grazing of {checked}");
            assert!(seen_lines > 1000, "{name}: {seen_lines} lines seen");
            if name == "hallway" {
                assert!(occluded > 100, "{name}: {occluded} lines hidden by a nearer face");
            }
        }
    }

    /// The hallway's first camera looks down the corridor: its side walls,
    /// floor and ceiling are at 74-76 degrees to it (past ViSP's 70), yet
    /// each fills a strip of the image over 40 px wide, so they and the
    /// baseboards and ceiling lines on them are seen; with the angles
    /// alone (ViSP's rule) those four lines are not. A box side at 85
    /// degrees stays hidden (its footprint is a 5 px sliver).
    #[test]
    fn walls_seen_along_a_corridor_are_seen() {
        let scene = crate::research::synth::scene("hallway", 10, 1).unwrap();
        let syn = crate::research::synth::synthesize(
            &scene,
            &crate::research::synth::SynthOptions { frames: 10, render: false, ..Default::default() },
        );
        let m = &syn.sequence.model;
        let h = Holders::of(m);
        let pose = scene.poses[0];
        let walls = ["floor", "ceiling", "wall_left", "wall_right"];
        let side_lines = ["baseboard_left", "baseboard_right", "ceiling_left", "ceiling_right"];
        let idx = |ids: &[&str], names: Vec<&String>| -> Vec<usize> {
            ids.iter().map(|id| names.iter().position(|n| n == id).unwrap()).collect()
        };
        let wi = idx(&walls, m.faces.iter().map(|f| &f.id).collect());
        let li = idx(&side_lines, m.lines.iter().map(|l| &l.id).collect());
        for &w in &wi {
            let width = footprint_width(&m.faces[w], &scene.camera, &pose);
            assert!(width > 40.0, "{}: {width:.1} px", m.faces[w].id);
        }
        let v = visible(m, &h, &scene.camera, &pose, (FaceAngles::default(), 0.0), None);
        assert!(wi.iter().all(|&w| v.faces[w]) && li.iter().all(|&l| v.lines[l]));
        let visp = FaceAngles { min_width_px: f64::INFINITY, ..FaceAngles::default() };
        let v = visible(m, &h, &scene.camera, &pose, (visp, 0.0), None);
        assert!(wi.iter().all(|&w| !v.faces[w]) && li.iter().all(|&l| !v.lines[l]));
    }
}
