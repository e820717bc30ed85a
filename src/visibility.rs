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
}

impl Default for FaceAngles {
    /// ViSP's defaults (`teabox.xml`).
    fn default() -> Self {
        FaceAngles { appear_deg: 70.0, disappear_deg: 80.0 }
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

/// Which faces hold each line and each point (computed once per model).
#[derive(Clone, Debug, Default)]
pub struct Holders {
    pub lines: Vec<Vec<usize>>,
    pub points: Vec<Vec<usize>>,
}

impl Holders {
    /// A line is held by the faces on whose boundary both its end points
    /// lie, a point by those on whose boundary it lies (to 1e-9 of the face's size).
    pub fn of(model: &Model) -> Holders {
        let on = |f: &ModelFace, p: &Vec3| {
            let tol = 1e-9 * f.extent().max(f64::MIN_POSITIVE);
            let n = f.vertices.len();
            (0..n).any(|i| segment_distance(p, &f.vertices[i], &f.vertices[(i + 1) % n]) <= tol)
        };
        let holders = |a: &[Vec3]| -> Vec<usize> {
            (0..model.faces.len()).filter(|&k| a.iter().all(|p| on(&model.faces[k], p))).collect()
        };
        Holders {
            lines: model.lines.iter().map(|l| holders(&[l.a, l.b])).collect(),
            points: model.points.iter().map(|p| holders(&[p.xyz])).collect(),
        }
    }
}

fn segment_distance(p: &Vec3, a: &Vec3, b: &Vec3) -> f64 {
    let d = b - a;
    let t = ((p - a).dot(&d) / d.norm_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
    (p - (a + d * t)).norm()
}

/// What the camera at `pose` sees; `previous` (the last frame's) gives the
/// faces' hysteresis. A model without faces is seen whole where it is in
/// front of the camera and in the image.
pub fn visible(
    model: &Model,
    holders: &Holders,
    k: &Intrinsics,
    pose: &Pose,
    angles: FaceAngles,
    previous: Option<&Visibility>,
) -> Visibility {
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
            cos > limit.to_radians().cos() && f.vertices.iter().any(|v| pose.transform(v).z > 0.0)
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
                    unoccluded(model, hs, k, pose, &(l.a + (l.b - l.a) * t))
                })
        })
        .collect();
    let points = model
        .points
        .iter()
        .zip(&holders.points)
        .map(|(p, hs)| held_seen(hs) && unoccluded(model, hs, k, pose, &p.xyz))
        .collect();
    Visibility { faces, lines, points }
}

/// `x` is in front of the camera, in the image, and no face but its own
/// (`own`) meets the ray from the camera to it nearer than it.
fn unoccluded(model: &Model, own: &[usize], k: &Intrinsics, pose: &Pose, x: &Vec3) -> bool {
    let Some(uv) = k.project(&pose.transform(x)) else { return false };
    if !(0.0..=k.width).contains(&uv.x) || !(0.0..=k.height).contains(&uv.y) {
        return false;
    }
    let c = pose.center();
    let d = x - c;
    model.faces.iter().enumerate().all(|(i, f)| own.contains(&i) || !hits(f, &c, &d))
}

/// The ray `c + s d` meets the face at some 0 < s < 1 - 1e-9 (before the
/// point `c + d`).
fn hits(f: &ModelFace, c: &Vec3, d: &Vec3) -> bool {
    let Some(n) = f.normal() else { return false };
    let denom = n.dot(d);
    if denom.abs() < 1e-15 {
        return false;
    }
    let s = n.dot(&(f.vertices[0] - c)) / denom;
    if !(s > 1e-9 && s < 1.0 - 1e-9) {
        return false;
    }
    inside(f, &n, &(c + d * s))
}

/// `p` (on the face's plane) is inside the polygon: crossings of a ray in
/// the plane, on the two axes the normal leaves most of.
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
        crate::cad::read(&p).unwrap()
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
        let flat = FaceAngles { appear_deg: 90.0, disappear_deg: 90.0 };
        let k = Intrinsics::new(4000.0, 4000.0, 300.0, 300.0, 2000.0, 2000.0);
        for _ in 0..1000 {
            let dir = Vec3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
            if dir.norm() < 0.1 {
                continue;
            }
            let c = center + dir.normalize() * rng.gen_range(3.0..8.0);
            let up = if dir.normalize().z.abs() > 0.9 { Vec3::x() } else { Vec3::z() };
            let pose = Pose::look_at(&c, &center, &up);
            let v = visible(&m, &h, &k, &pose, flat, None);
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
        let v = visible(&m, &h, &camera(), &pose, FaceAngles::default(), None);
        // the near box: its face x = 0 (f5... its -x face) is seen, and its 4 edges
        let seen_near = (0..12).filter(|&i| v.lines[i]).count();
        let seen_far = (12..24).filter(|&i| v.lines[i]).count();
        assert_eq!(seen_near, 4, "the near box's front face's four edges");
        assert_eq!(seen_far, 0, "the far box is hidden");
        assert_eq!((8..16).filter(|&i| v.points[i]).count(), 0, "the far box's corners are hidden");
        // from the side (y = -6), both boxes show their -y faces' edges
        let side = Pose::look_at(&Vec3::new(2.0, -6.0, 0.5), &Vec3::new(2.0, 0.5, 0.5), &Vec3::z());
        let v = visible(&m, &h, &camera(), &side, FaceAngles::default(), None);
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
        let fresh = |deg| visible(&m, &h, &k, &at(deg), FaceAngles::default(), None).faces[f];
        assert!(fresh(60.0) && !fresh(75.0));
        let seen = visible(&m, &h, &k, &at(60.0), FaceAngles::default(), None);
        let kept = visible(&m, &h, &k, &at(75.0), FaceAngles::default(), Some(&seen));
        assert!(kept.faces[f], "seen at 60 degrees, kept at 75");
        assert!(!visible(&m, &h, &k, &at(85.0), FaceAngles::default(), Some(&kept)).faces[f], "gone at 85");
    }
}
