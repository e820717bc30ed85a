//! `waymark synth`: synthetic sequences with ground truth and rendered
//! frames, for the scenes of the thesis' experiments.
//!
//! - `hallway`: the indoor hallway of section 2.6.2 (ft), the robot driving
//!   20 ft toward the door with small turns;
//! - `outdoor`: the walkway of section 2.6.1 (ft), lines 50-300 ft away, the
//!   camera moving 5 ft a frame;
//! - `box`: section 4.4.1's box (mm) turning 3.6 degrees a frame in front of
//!   a fixed camera, 30 marked points of which 15 are the model.
//!
//! Each scene also has points that are not in the model (tracks, ids `t*`),
//! whose true positions go to `ground_truth_points.csv`. Outliers are
//! mismatches: an observation given another landmark's id, listed in
//! `ground_truth_outliers.csv` (`frame,kind,id,true_id`).

use crate::error::Invalid;
use crate::geometry::{exp_so3, Intrinsics, Lens, Pose, Segment, Vec2, Vec3};
use crate::io::sequence::{Measurement, Observation, Sequence};
use crate::model::{Model, ModelFace, ModelLine, ModelPoint};
use crate::research::scenes;
use image::GrayImage;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::collections::BTreeMap;

/// Settings of `waymark synth`, with its defaults (written once, in `Default`).
#[derive(Clone, Debug, clap::Args)]
pub struct SynthOptions {
    /// Frames to render. Default 10.
    #[arg(long, default_value_t = SynthOptions::default().frames)]
    pub frames: usize,
    /// Seed of the noise and the mismatches. Default 1.
    #[arg(long, default_value_t = SynthOptions::default().seed)]
    pub seed: u64,
    /// Image noise of every observation, pixels (across lines). Default 1.
    #[arg(long, default_value_t = SynthOptions::default().pixel_sigma)]
    pub pixel_sigma: f64,
    /// Noise of line end points along the line, percent of its length. Default 0.
    #[arg(long, default_value_t = SynthOptions::default().along_line_pct)]
    pub along_line_pct: f64,
    /// Fraction of each frame's model observations given a wrong id. Default 0.
    #[arg(long, default_value_t = SynthOptions::default().outliers)]
    pub outliers: f64,
    /// Gaussian noise on the model's coordinates (model units). Default 0.
    #[arg(long, default_value_t = SynthOptions::default().model_noise)]
    pub model_noise: f64,
    /// A lens: the frames are rendered and the observations measured
    /// through it, e.g. "k1=-0.25,k2=0.08,p1=0.001,p2=-0.0005" (OpenCV's
    /// names; the model is --camera-model's). Default: none (pinhole).
    #[arg(long)]
    pub distortion: Option<String>,
    /// The lens model of --distortion (spec: "Camera models"). Default opencv.
    #[arg(long, default_value = "opencv")]
    pub camera_model: String,
    /// Fraction of the scene's lines left out of the model (still observed
    /// under their ids; their truth in `ground_truth_lines.csv`), for line
    /// extension. Default 0.
    #[arg(long, default_value_t = 0.0)]
    pub hold_out_lines: f64,
    /// Write no frames, observations only (long sequences that exercise
    /// the estimators alone; `render` false in the library).
    #[arg(long = "no-frames", action = clap::ArgAction::SetFalse)]
    pub render: bool,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            frames: 10,
            seed: 1,
            pixel_sigma: 1.0,
            along_line_pct: 0.0,
            outliers: 0.0,
            model_noise: 0.0,
            distortion: None,
            camera_model: "opencv".into(),
            hold_out_lines: 0.0,
            render: true,
        }
    }
}

/// `"k1=-0.25,k2=0.08"` as a lens of `model`: every name the model's, every
/// value a finite number.
pub fn parse_lens(model: &str, coefficients: &str) -> Result<crate::geometry::Lens, Invalid> {
    let model: crate::geometry::LensModel = model.parse().map_err(|e: Invalid| e.context("--camera-model"))?;
    let mut named = Vec::new();
    for part in coefficients.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (n, v) =
            part.split_once('=').ok_or_else(|| Invalid(format!("--distortion: '{part}' is not name=value")))?;
        let name = model.coefficients().iter().find(|c| **c == n.trim()).ok_or_else(|| {
            Invalid(format!(
                "--distortion: lens model {} has no coefficient {} (it has: {})",
                model.name(),
                n.trim(),
                model.coefficients().join(", ")
            ))
        })?;
        let v: f64 =
            v.trim().parse().map_err(|_| Invalid(format!("--distortion: {name} = '{}' is not a number", v.trim())))?;
        named.push((*name, v));
    }
    crate::geometry::Lens::new(model, &named).map_err(|e| e.context("--distortion"))
}

impl SynthOptions {
    pub fn check(&self) -> Result<(), Invalid> {
        if self.frames == 0 {
            return Err(Invalid::new("--frames must be at least 1"));
        }
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(self.pixel_sigma) || !ok(self.along_line_pct) || !ok(self.model_noise) {
            return Err(Invalid::new(
                "--pixel-sigma, --along-line-pct and --model-noise must be finite and not negative",
            ));
        }
        if !(0.0..=1.0).contains(&self.outliers) {
            return Err(Invalid::new("--outliers is a fraction between 0 and 1"));
        }
        if !(0.0..=1.0).contains(&self.hold_out_lines) {
            return Err(Invalid::new("--hold-out-lines is a fraction between 0 and 1"));
        }
        self.lens()?;
        Ok(())
    }

    /// The lens of `--distortion` (pinhole without it).
    pub fn lens(&self) -> Result<crate::geometry::Lens, Invalid> {
        match &self.distortion {
            Some(d) => parse_lens(&self.camera_model, d),
            None => Ok(crate::geometry::Lens::default()),
        }
    }
}

/// Named 3D points and named 3D segments.
pub type NamedPoints = Vec<(String, Vec3)>;
pub type NamedLines = Vec<(String, Vec3, Vec3)>;

/// A scene: model, tracks and the camera's path.
pub struct Scene {
    pub name: &'static str,
    pub units: &'static str,
    pub camera: Intrinsics,
    pub points: NamedPoints,
    pub lines: NamedLines,
    pub tracks: NamedPoints,
    pub poses: Vec<Pose>,
    /// Outward normals of box faces a point or line lies on (empty: always visible).
    pub normals: BTreeMap<String, Vec<Vec3>>,
    /// Textured surfaces: the texture is fixed to the scene, so that it
    /// moves with it from frame to frame as real texture does.
    pub surfaces: Vec<Surface>,
    /// The model's faces (its mesh: the hallway's walls and door, the
    /// box's sides), counter-clockwise seen from the side a camera sees.
    pub faces: Vec<ModelFace>,
}

/// A face from its corners, counter-clockwise seen from the side its
/// normal points to.
fn face(id: &str, corners: &[[f64; 3]]) -> ModelFace {
    ModelFace { id: id.into(), vertices: corners.iter().map(|c| Vec3::from(*c)).collect() }
}

/// A textured rectangle of the scene: `origin + a u + b v` for a in
/// [a0, a1], b in [b0, b1] (u, v orthonormal), with value noise of this
/// cell size (scene units).
#[derive(Clone, Debug)]
pub struct Surface {
    pub origin: Vec3,
    pub u: Vec3,
    pub v: Vec3,
    pub extent: [f64; 4],
    pub cell: f64,
}

impl Surface {
    fn new(origin: [f64; 3], u: [f64; 3], v: [f64; 3], extent: [f64; 4], cell: f64) -> Self {
        Surface { origin: Vec3::from(origin), u: Vec3::from(u), v: Vec3::from(v), extent, cell }
    }
}

pub const SCENES: [&str; 3] = ["hallway", "outdoor", "box"];

pub fn scene(name: &str, frames: usize, seed: u64) -> Result<Scene, Invalid> {
    match name {
        "hallway" => Ok(hallway(frames, seed)),
        "outdoor" => Ok(outdoor(frames, seed)),
        "box" => Ok(box_scene(frames, seed)),
        _ => Err(Invalid(format!("unknown scene '{name}' (expected one of: {})", SCENES.join(", ")))),
    }
}

fn rect(id: &str, x0: f64, x1: f64, y: f64, z0: f64, z1: f64) -> (NamedPoints, NamedLines) {
    let c = [Vec3::new(x0, y, z0), Vec3::new(x1, y, z0), Vec3::new(x1, y, z1), Vec3::new(x0, y, z1)];
    let pts = (0..4).map(|i| (format!("{id}_c{i}"), c[i])).collect();
    let lines = (0..4).map(|i| (format!("{id}_e{i}"), c[i], c[(i + 1) % 4])).collect();
    (pts, lines)
}

fn hallway(frames: usize, seed: u64) -> Scene {
    let mut lines: Vec<(String, Vec3, Vec3)> = scenes::hallway_lines().into_iter().map(|l| (l.id, l.a, l.b)).collect();
    let mut points: Vec<(String, Vec3)> = Vec::new();
    for (i, p) in [
        [-1.5, 40.0, 0.0],
        [1.5, 40.0, 0.0],
        [-1.5, 40.0, 7.0],
        [1.5, 40.0, 7.0],
        [-4.0, 40.0, 10.0],
        [4.0, 40.0, 10.0],
        [-4.0, 40.0, 0.0],
        [4.0, 40.0, 0.0],
    ]
    .iter()
    .enumerate()
    {
        points.push((format!("door_c{i}"), Vec3::from(*p)));
    }
    // a window and a poster on the far wall, a sign hanging from the
    // ceiling and a cabinet by the door: features that stay in the 24 degree
    // view as the robot nears the door, off the far wall's plane
    for (id, x0, x1, y, z0, z1) in [
        ("window", -3.5, -2.2, 40.0, 4.0, 7.0),
        ("poster", 2.2, 3.5, 40.0, 3.0, 6.0),
        ("sign", -0.8, 0.8, 34.0, 6.4, 7.2),
        ("cabinet", 1.6, 2.8, 36.0, 0.0, 3.5),
    ] {
        let (p, l) = rect(id, x0, x1, y, z0, z1);
        points.extend(p);
        lines.extend(l);
    }
    let mut rng = StdRng::seed_from_u64(seed ^ 0x4a11);
    let tracks = (0..12)
        .map(|i| {
            (format!("t{i}"), Vec3::new(rng.gen_range(-3.2..3.2), rng.gen_range(33.0..40.0), rng.gen_range(2.5..7.5)))
        })
        .collect();
    let poses = (0..frames)
        .map(|k| {
            let s = if frames > 1 { k as f64 / (frames - 1) as f64 } else { 0.0 };
            let c = Vec3::new(0.3 * (2.0 * s * 3.0).sin(), 20.0 * s, 5.0 + 0.05 * (5.0 * s).sin());
            let yaw = 2f64.to_radians() * (7.0 * s).sin();
            let target = c + Vec3::new(yaw.sin(), yaw.cos(), -0.01);
            Pose::look_at(&c, &target, &Vec3::z())
        })
        .collect();
    Scene {
        name: "hallway",
        units: "ft",
        camera: scenes::outdoor_camera(),
        points,
        lines,
        tracks,
        poses,
        normals: BTreeMap::new(),
        surfaces: vec![
            // floor, ceiling, side walls and the far wall, 1.5 ft texture cells
            Surface::new([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-4.0, 4.0, -5.0, 40.0], 1.5),
            Surface::new([0.0, 0.0, 10.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-4.0, 4.0, -5.0, 40.0], 1.5),
            Surface::new([-4.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-5.0, 40.0, 0.0, 10.0], 1.5),
            Surface::new([4.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-5.0, 40.0, 0.0, 10.0], 1.5),
            Surface::new([0.0, 40.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-4.0, 4.0, 0.0, 10.0], 1.5),
        ],
        // the walls seen from inside (the window, poster, sign and cabinet
        // are outlines, not surfaces, in the frames too)
        faces: vec![
            face("floor", &[[-4.0, -5.0, 0.0], [4.0, -5.0, 0.0], [4.0, 40.0, 0.0], [-4.0, 40.0, 0.0]]),
            face("ceiling", &[[-4.0, -5.0, 10.0], [-4.0, 40.0, 10.0], [4.0, 40.0, 10.0], [4.0, -5.0, 10.0]]),
            face("wall_left", &[[-4.0, -5.0, 0.0], [-4.0, 40.0, 0.0], [-4.0, 40.0, 10.0], [-4.0, -5.0, 10.0]]),
            face("wall_right", &[[4.0, -5.0, 0.0], [4.0, -5.0, 10.0], [4.0, 40.0, 10.0], [4.0, 40.0, 0.0]]),
            face("wall_far", &[[-4.0, 40.0, 0.0], [4.0, 40.0, 0.0], [4.0, 40.0, 10.0], [-4.0, 40.0, 10.0]]),
            face("door", &[[-1.5, 40.0, 0.0], [1.5, 40.0, 0.0], [1.5, 40.0, 7.0], [-1.5, 40.0, 7.0]]),
        ],
    }
}

fn outdoor(frames: usize, seed: u64) -> Scene {
    let mut lines: Vec<(String, Vec3, Vec3)> =
        scenes::outdoor_lines(14).into_iter().map(|l| (l.id, l.a, l.b)).collect();
    // the sidewalk edge starts 60 ft out, ahead of the last camera
    for l in lines.iter_mut().filter(|l| l.0 == "sidewalk") {
        l.1.y = 60.0;
    }
    let mut points = Vec::new();
    for (id, p) in [
        ("v_roof", [0.0, 300.0, 40.0]),
        ("v_roof_left", [-45.0, 340.0, 40.0]),
        ("v_roof_right", [48.0, 332.0, 40.0]),
        ("v_base", [0.0, 300.0, 0.0]),
        ("v_pole_top", [-8.0, 50.0, 14.0]),
    ] {
        points.push((id.to_string(), Vec3::from(p)));
    }
    for (i, (x, y)) in scenes::LAMPPOSTS.iter().enumerate() {
        points.push((format!("lamp{i}_top"), Vec3::new(*x, *y, 15.0)));
    }
    let mut rng = StdRng::seed_from_u64(seed ^ 0x0d0d);
    let tracks = (0..10)
        .map(|i| {
            (
                format!("t{i}"),
                Vec3::new(rng.gen_range(-30.0..30.0), rng.gen_range(150.0..320.0), rng.gen_range(2.0..35.0)),
            )
        })
        .collect();
    let poses = (0..frames)
        .map(|k| {
            let c = Vec3::new(0.5 * (k as f64 * 0.6).sin(), 5.0 * k as f64, 5.0);
            Pose::look_at(&c, &Vec3::new(0.0, 300.0, 12.0), &Vec3::z())
        })
        .collect();
    Scene {
        name: "outdoor",
        units: "ft",
        camera: scenes::outdoor_camera(),
        points,
        lines,
        tracks,
        poses,
        normals: BTreeMap::new(),
        surfaces: vec![
            // the ground and a far backdrop, 8 ft cells
            Surface::new([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-300.0, 300.0, -20.0, 500.0], 8.0),
            Surface::new([0.0, 500.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-600.0, 600.0, 0.0, 300.0], 8.0),
        ],
        faces: Vec::new(),
    }
}

fn box_scene(frames: usize, seed: u64) -> Scene {
    // a 200 x 150 x 120 mm box on a turntable (z up through its center)
    let (hx, hy, h) = (100.0, 75.0, 120.0);
    let corners: Vec<Vec3> = [
        [-hx, -hy, 0.0],
        [hx, -hy, 0.0],
        [hx, hy, 0.0],
        [-hx, hy, 0.0],
        [-hx, -hy, h],
        [hx, -hy, h],
        [hx, hy, h],
        [-hx, hy, h],
    ]
    .iter()
    .map(|c| Vec3::from(*c))
    .collect();
    let (nx, ny, nz) = (Vec3::x(), Vec3::y(), Vec3::z());
    let corner_normals = |c: &Vec3| -> Vec<Vec3> {
        let mut v = vec![nx * c.x.signum(), ny * c.y.signum()];
        if c.z > 0.0 {
            v.push(nz);
        }
        v
    };
    let mut normals = BTreeMap::new();
    let mut all: Vec<(String, Vec3)> = Vec::new();
    for (i, c) in corners.iter().enumerate().filter(|(_, c)| c.z > 0.0) {
        all.push((format!("k{i}"), *c));
    }
    // 26 marks on the top and the four sides, so that 30 points in all
    let mut rng = StdRng::seed_from_u64(seed ^ 0xb0c5);
    // most marks on the three faces the camera sees (top, front, right), as in Fig. 4.2
    let faces = [(nz, 8), (-ny, 8), (nx, 6), (ny, 2), (-nx, 2)];
    for (n, count) in faces {
        for _ in 0..count {
            let (u, v) = (rng.gen_range(-0.8..0.8), rng.gen_range(0.15..0.85));
            let p = if n == nz {
                Vec3::new(u * hx, v * 2.0 * hy - hy, h)
            } else if n.x != 0.0 {
                Vec3::new(n.x * hx, u * hy, v * h)
            } else {
                Vec3::new(u * hx, n.y * hy, v * h)
            };
            all.push((format!("m{}", all.len()), p));
            normals.insert(all.last().unwrap().0.clone(), vec![n]);
        }
    }
    for (i, c) in corners.iter().enumerate().filter(|(_, c)| c.z > 0.0) {
        normals.insert(format!("k{i}"), corner_normals(c));
    }
    // every other mark is the model ("crosses"), the rest are tracks ("circles")
    let (mut points, mut tracks) = (Vec::new(), Vec::new());
    for (i, p) in all.into_iter().enumerate() {
        if i % 2 == 0 {
            points.push(p);
        } else {
            tracks.push((format!("t{}", tracks.len()), p.1));
            normals.insert(format!("t{}", tracks.len() - 1), normals.get(&p.0).cloned().unwrap_or_default());
        }
    }
    let mut lines = Vec::new();
    for (i, (a, b)) in [(4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7), (0, 1), (1, 2), (2, 3), (3, 0)]
        .iter()
        .enumerate()
    {
        let id = format!("edge{i}");
        let (ca, cb) = (corners[*a], corners[*b]);
        // the faces an edge lies on: normals shared by both corners
        let na = corner_normals(&ca);
        let mut nb = corner_normals(&cb);
        if ca.z == 0.0 && cb.z == 0.0 {
            nb.push(-nz);
        }
        let shared: Vec<Vec3> = na.iter().filter(|n| nb.iter().any(|m| (*m - **n).norm() < 1e-9)).copied().collect();
        normals.insert(id.clone(), shared);
        lines.push((id, ca, cb));
    }
    let poses = box_path(frames, 3.6);
    let camera = box_camera();
    // the box's faces and the turntable, 25 mm cells
    let surfaces = vec![
        Surface::new([0.0, 0.0, h], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-hx, hx, -hy, hy], 25.0),
        Surface::new([0.0, -hy, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-hx, hx, 0.0, h], 25.0),
        Surface::new([0.0, hy, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-hx, hx, 0.0, h], 25.0),
        Surface::new([-hx, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-hy, hy, 0.0, h], 25.0),
        Surface::new([hx, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-hy, hy, 0.0, h], 25.0),
        Surface::new([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-400.0, 400.0, -400.0, 400.0], 25.0),
    ];
    // its six sides, counter-clockwise from outside
    let c = |i: usize| [corners[i].x, corners[i].y, corners[i].z];
    let faces = [("bottom", [0, 3, 2, 1]), ("top", [4, 5, 6, 7]), ("front", [0, 1, 5, 4])]
        .into_iter()
        .chain([("right", [1, 2, 6, 5]), ("back", [2, 3, 7, 6]), ("left", [3, 0, 4, 7])])
        .map(|(id, q)| face(id, &q.map(c)))
        .collect();
    Scene { name: "box", units: "mm", camera, points, lines, tracks, poses, normals, surfaces, faces }
}

/// Section 4.4.1's camera: 256 x 242 pixels, a field of view of 23 degrees.
pub fn box_camera() -> Intrinsics {
    Intrinsics::from_fov(256.0, 242.0, 23.0, 23.0)
}

/// The box's poses (world = the box, on a turntable with z up through its
/// center): a fixed camera 650 mm from the top front corner, looking down at
/// the box, which turns `step_deg` about z each frame.
pub fn box_path(frames: usize, step_deg: f64) -> Vec<Pose> {
    let c0 = Vec3::new(194.0, -642.0, 424.0);
    let base = Pose::look_at(&c0, &Vec3::new(0.0, 0.0, 50.0), &Vec3::z());
    (0..frames)
        .map(|k| {
            let r = exp_so3(&(Vec3::z() * (step_deg.to_radians() * k as f64)));
            Pose::new(base.rotation * r, base.translation)
        })
        .collect()
}

/// Whether a feature faces the camera (box faces), or has no faces at all.
fn faces_camera(normals: &BTreeMap<String, Vec<Vec3>>, id: &str, at: &Vec3, pose: &Pose) -> bool {
    match normals.get(id) {
        None => true,
        Some(ns) if ns.is_empty() => true,
        Some(ns) => ns.iter().any(|n| n.dot(&(pose.center() - at)) > 0.0),
    }
}

/// What `synthesize` makes.
pub struct Synthetic {
    pub sequence: Sequence,
    pub images: Vec<GrayImage>,
    /// (frame, kind, given id, true id) of every mismatched observation.
    pub outliers: Vec<(usize, &'static str, String, String)>,
}

/// `waymark synth SCENE --out DIR`: the scene made, rendered and written; the one-line report.
pub fn make(scene_name: &str, out: &std::path::Path, opts: &SynthOptions) -> crate::Result<String> {
    opts.check()?;
    let s = scene(scene_name, opts.frames, opts.seed)?;
    s.camera.check_lens(&opts.lens()?).map_err(|e| e.context(format!("--distortion on the {scene_name} camera")))?;
    let made = synthesize(&s, opts);
    write(&made, out)?;
    Ok(format!("wrote {}: {}", out.display(), made.describe(s.tracks.len())))
}

impl Synthetic {
    /// `10 frames, 579 observations (0 mismatched), 24 model points, ...`
    pub fn describe(&self, tracks: usize) -> String {
        let q = &self.sequence;
        format!(
            "{} frames, {} observations ({} mismatched), {} model points, {} model lines, {} tracks",
            q.n_frames,
            q.observations.len(),
            self.outliers.len(),
            q.model.points.len(),
            q.model.lines.len(),
            tracks
        )
    }
}

/// The scene measured and rendered (through `opts.lens()`, which
/// [`SynthOptions::check`] and [`make`] check first; an unreadable lens is
/// taken as none).
/// Gaussian noise of any sigma, drawn as the pixel noise scaled (one
/// generator for every draw, so that a seed gives one sequence).
struct Noise {
    px: Normal<f64>,
    pixel_sigma: f64,
}

impl Noise {
    fn new(pixel_sigma: f64) -> Self {
        Noise { px: Normal::new(0.0, pixel_sigma.max(1e-300)).expect("sigma"), pixel_sigma }
    }
    fn draw(&self, rng: &mut StdRng, s: f64) -> f64 {
        if s > 0.0 {
            self.px.sample(rng) * s / self.pixel_sigma.max(1e-300)
        } else {
            0.0
        }
    }
    fn vec3(&self, rng: &mut StdRng, s: f64) -> Vec3 {
        Vec3::new(self.draw(rng, s), self.draw(rng, s), self.draw(rng, s))
    }
}

/// The model as given (with `--model-noise`, each point and line end
/// moved by it, with that covariance), the truth of what is held out or
/// moved, and the lines `--hold-out-lines` takes out of the model.
fn model_of(
    scene: &Scene,
    opts: &SynthOptions,
    rng: &mut StdRng,
    noise: &Noise,
) -> (Model, NamedPointMap, NamedLineMap) {
    // the scene's lines are its edges, end to end
    // (a noisy model's points and lines leave its mesh: the mesh is written
    // with the exact model only, where it holds them)
    let faces = if opts.model_noise > 0.0 { Vec::new() } else { scene.faces.clone() };
    // rendered as a line drawing: each visible line a dark stroke
    let mut model = Model { exact_line_ends: true, drawn_edges: true, faces, ..Model::default() };
    let mut truth_points = BTreeMap::new();
    let mn = opts.model_noise;
    let cov = (mn > 0.0).then(|| crate::geometry::Mat3::identity() * (mn * mn));
    for (id, p) in &scene.points {
        let noisy = p + noise.vec3(rng, mn);
        model.points.push(ModelPoint { cov, ..ModelPoint::exact(id.clone(), noisy) });
        if mn > 0.0 {
            truth_points.insert(id.clone(), *p);
        }
    }
    for (id, a, b) in &scene.lines {
        let na = a + noise.vec3(rng, mn);
        let nb = b + noise.vec3(rng, mn);
        model.lines.push(ModelLine { cov, ..ModelLine::exact(id.clone(), na, nb) });
    }
    for (id, p) in &scene.tracks {
        truth_points.insert(id.clone(), *p);
    }
    // held-out lines: chosen by their own generator, so that the noise
    // drawn for everything else is the same with and without them
    let mut truth_lines = BTreeMap::new();
    if mn > 0.0 {
        // a noisy model's lines are known truly too (as its points are)
        for (id, a, b) in &scene.lines {
            truth_lines.insert(id.clone(), (*a, *b));
        }
    }
    if opts.hold_out_lines > 0.0 {
        let mut pick = StdRng::seed_from_u64(opts.seed ^ 0x11e5);
        let mut idx: Vec<usize> = (0..scene.lines.len()).collect();
        for i in 0..idx.len() {
            let j = pick.gen_range(i..idx.len());
            idx.swap(i, j);
        }
        let n_out = (opts.hold_out_lines * idx.len() as f64).round() as usize;
        let out: std::collections::BTreeSet<usize> = idx.into_iter().take(n_out).collect();
        for &i in &out {
            let (id, a, b) = &scene.lines[i];
            truth_lines.insert(id.clone(), (*a, *b));
        }
        let keep: Vec<bool> = (0..scene.lines.len()).map(|i| !out.contains(&i)).collect();
        let mut k = keep.iter();
        model.lines.retain(|_| *k.next().unwrap_or(&true));
    }
    (model, truth_points, truth_lines)
}

/// Truth by id.
type NamedPointMap = BTreeMap<String, Vec3>;
type NamedLineMap = BTreeMap<String, (Vec3, Vec3)>;

/// One frame's observations (each with whether it is of a model landmark)
/// and what its image draws: the points and the projected line curves.
struct FrameDraw {
    obs: Vec<(Observation, bool)>,
    points: Vec<Vec2>,
    curves: Vec<Vec<Vec2>>,
}

/// What frame `f` at `pose` sees of the scene, measured with noise.
fn observe_frame(
    scene: &Scene,
    f: usize,
    pose: &Pose,
    lens: &Lens,
    opts: &SynthOptions,
    rng: &mut StdRng,
    noise: &Noise,
) -> FrameDraw {
    let (k, margin, ps) = (scene.camera, 2.0, opts.pixel_sigma);
    let mut d = FrameDraw { obs: Vec::new(), points: Vec::new(), curves: Vec::new() };
    for (is_model, (id, p)) in scene.points.iter().map(|x| (true, x)).chain(scene.tracks.iter().map(|x| (false, x))) {
        if !faces_camera(&scene.normals, id, p, pose) {
            continue;
        }
        let Some(uv) = k.project_through(lens, &pose.transform(p)) else {
            continue;
        };
        if uv.x < margin || uv.y < margin || uv.x > k.width - margin || uv.y > k.height - margin {
            continue;
        }
        d.points.push(uv);
        let obs = uv + Vec2::new(noise.draw(rng, ps), noise.draw(rng, ps));
        let measurement = Measurement::Point(obs);
        d.obs.push((Observation { frame: f, id: id.clone(), measurement, sigma: None }, is_model));
    }
    for (id, a, b) in &scene.lines {
        let mid = (a + b) / 2.0;
        if !faces_camera(&scene.normals, id, &mid, pose) {
            continue;
        }
        let Some(curve) = k.visible_curve(lens, pose, a, b, 15.0) else {
            continue;
        };
        let seg = Segment::new(curve[0], curve[curve.len() - 1]);
        // the noise across and along the curve at each end (for a
        // pinhole, the segment's own direction at both)
        let tangent = |p: Vec2, q: Vec2| (q - p) / (q - p).norm().max(1e-12);
        let (da, db) = (tangent(curve[0], curve[1]), tangent(curve[curve.len() - 2], curve[curve.len() - 1]));
        d.curves.push(curve);
        let along = opts.along_line_pct / 100.0 * seg.length();
        let end = |q: Vec2, dir: Vec2, rng: &mut StdRng| {
            let n = Vec2::new(-dir.y, dir.x);
            q + n * noise.draw(rng, ps) + dir * noise.draw(rng, along)
        };
        let ea = end(seg.a, da, rng);
        let eb = end(seg.b, db, rng);
        if (eb - ea).norm() < 2.0 {
            continue;
        }
        let measurement = Measurement::Line(Segment::new(ea, eb));
        d.obs.push((Observation { frame: f, id: id.clone(), measurement, sigma: None }, true));
    }
    d
}

/// Mismatches: a fraction of frame `f`'s model observations of each kind
/// take another id of their kind, recorded in `outliers` as (frame, kind,
/// id given, true id).
fn mismatch(
    scene: &Scene,
    f: usize,
    frame_obs: &mut [(Observation, bool)],
    opts: &SynthOptions,
    rng: &mut StdRng,
    outliers: &mut Vec<(usize, &'static str, String, String)>,
) {
    for kind in ["point", "line"] {
        let idx: Vec<usize> = (0..frame_obs.len())
            .filter(|&i| {
                frame_obs[i].1
                    && matches!(
                        (&frame_obs[i].0.measurement, kind),
                        (Measurement::Point(_), "point") | (Measurement::Line(_), "line")
                    )
            })
            .collect();
        let n_out = (opts.outliers * idx.len() as f64).round() as usize;
        let mut chosen = idx.clone();
        for i in 0..chosen.len() {
            let j = rng.gen_range(i..chosen.len());
            chosen.swap(i, j);
        }
        let pool: Vec<String> = if kind == "point" {
            scene.points.iter().map(|p| p.0.clone()).collect()
        } else {
            scene.lines.iter().map(|l| l.0.clone()).collect()
        };
        let seen: std::collections::HashSet<String> = idx.iter().map(|&i| frame_obs[i].0.id.clone()).collect();
        let chosen: Vec<usize> = chosen.into_iter().take(n_out).collect();
        let true_ids: Vec<String> = chosen.iter().map(|&i| frame_obs[i].0.id.clone()).collect();
        if chosen.len() >= 2 {
            // a cyclic shift of the chosen ids: every one is wrong and
            // no id is used twice in the frame (a point is seen once)
            for (j, &i) in chosen.iter().enumerate() {
                let wrong = true_ids[(j + 1) % chosen.len()].clone();
                outliers.push((f, kind, wrong.clone(), true_ids[j].clone()));
                frame_obs[i].0.id = wrong;
            }
        } else if let Some(&i) = chosen.first() {
            let candidates: Vec<&String> =
                pool.iter().filter(|c| **c != true_ids[0] && (kind == "line" || !seen.contains(*c))).collect();
            if !candidates.is_empty() {
                let wrong = candidates[rng.gen_range(0..candidates.len())].clone();
                outliers.push((f, kind, wrong.clone(), true_ids[0].clone()));
                frame_obs[i].0.id = wrong;
            }
        }
    }
}

pub fn synthesize(scene: &Scene, opts: &SynthOptions) -> Synthetic {
    let mut rng = StdRng::seed_from_u64(opts.seed);
    let k = scene.camera;
    let lens = opts.lens().unwrap_or_default();
    let noise = Noise::new(opts.pixel_sigma);
    let (model, truth_points, truth_lines) = model_of(scene, opts, &mut rng, &noise);
    let mut observations = Vec::new();
    let mut outliers = Vec::new();
    let mut images = Vec::new();
    let mut ground_truth = BTreeMap::new();
    for (f, pose) in scene.poses.iter().enumerate() {
        ground_truth.insert(f, *pose);
        let mut d = observe_frame(scene, f, pose, &lens, opts, &mut rng, &noise);
        if opts.outliers > 0.0 {
            mismatch(scene, f, &mut d.obs, opts, &mut rng, &mut outliers);
        }
        observations.extend(d.obs.into_iter().map(|(o, _)| o));
        let texture = Texture { surfaces: &scene.surfaces, pose, seed: opts.seed };
        if opts.render {
            images.push(render(&k, &lens, &d.curves, &d.points, &texture, opts.seed.wrapping_add(f as u64)));
        }
    }
    let sequence = Sequence {
        observations,
        lens,
        ground_truth,
        ground_truth_points: truth_points,
        ground_truth_lines: truth_lines,
        ..Sequence::new(scene.name, scene.units, k, opts.pixel_sigma.max(0.1), model, scene.poses.len())
    };
    Synthetic { sequence, images, outliers }
}

/// The scene's texture as one frame sees it.
pub struct Texture<'a> {
    pub surfaces: &'a [Surface],
    pub pose: &'a Pose,
    pub seed: u64,
}

/// Value noise in [-1, 1] on an integer lattice hashed from (i, j, salt).
fn lattice(i: i64, j: i64, salt: u64) -> f32 {
    let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ salt.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    ((h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32
}

fn value_noise(x: f64, y: f64, salt: u64) -> f32 {
    let (ix, iy) = (x.floor(), y.floor());
    let (tx, ty) = ((x - ix) as f32, (y - iy) as f32);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (i, j) = (ix as i64, iy as i64);
    let a = lattice(i, j, salt) * (1.0 - sx) + lattice(i + 1, j, salt) * sx;
    let b = lattice(i, j + 1, salt) * (1.0 - sx) + lattice(i + 1, j + 1, salt) * sx;
    a * (1.0 - sy) + b * sy
}

impl Texture<'_> {
    /// The texture's offset from mid-grey where the pixel's ray first meets a surface.
    fn at(&self, k: &Intrinsics, lens: &Lens, x: f64, y: f64) -> f32 {
        let c = self.pose.center();
        let px = Vec2::new(x, y);
        let px = if lens.is_pinhole() { px } else { k.undistort_pixel(lens, &px).map_or(px, |(u, _)| u) };
        let d = self.pose.rotation.inverse() * k.ray(&px);
        let mut best: Option<(f64, usize, f64, f64)> = None;
        for (si, s) in self.surfaces.iter().enumerate() {
            let n = s.u.cross(&s.v);
            let den = n.dot(&d);
            if den.abs() < 1e-12 {
                continue;
            }
            let t = n.dot(&(s.origin - c)) / den;
            if t <= 0.0 || best.is_some_and(|b| t >= b.0) {
                continue;
            }
            let hit = c + d * t - s.origin;
            let (a, b) = (hit.dot(&s.u), hit.dot(&s.v));
            if a < s.extent[0] || a > s.extent[1] || b < s.extent[2] || b > s.extent[3] {
                continue;
            }
            best = Some((t, si, a / s.cell, b / s.cell));
        }
        match best {
            Some((_, si, a, b)) => {
                let salt = self.seed.wrapping_mul(31).wrapping_add(si as u64);
                28.0 * value_noise(a, b, salt) + 12.0 * value_noise(4.0 * a, 4.0 * b, salt ^ 0xabcd)
            }
            None => 0.0,
        }
    }
}

/// A grey frame: the scene's surfaces textured with value noise fixed to
/// them (so it moves with the scene), the visible lines dark and anti-
/// aliased (coverage from the distance to the polyline: a straight segment,
/// or through a lens the curve a line images as), the points as checker
/// markers, and sensor noise of 2 grey levels (`seed`). Pixel centers are
/// at integer coordinates.
pub fn render(
    k: &Intrinsics,
    lens: &Lens,
    curves: &[Vec<Vec2>],
    pts: &[Vec2],
    texture: &Texture,
    seed: u64,
) -> GrayImage {
    let (w, h) = (k.width as u32, k.height as u32);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut buf = vec![120.0f32; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            buf[(y * w + x) as usize] += texture.at(k, lens, x as f64, y as f64);
        }
    }
    let mut paint = |cx: f64, cy: f64, r: f64, value: f32, cover: &dyn Fn(f64, f64) -> f64| {
        let (x0, x1) = ((cx - r).floor().max(0.0) as u32, ((cx + r).ceil() as u32).min(w - 1));
        let (y0, y1) = ((cy - r).floor().max(0.0) as u32, ((cy + r).ceil() as u32).min(h - 1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                // pixel centers at integer coordinates, as OpenCV (and the front end) take them
                let c = cover(x as f64, y as f64).clamp(0.0, 1.0) as f32;
                if c > 0.0 {
                    let p = &mut buf[(y * w + x) as usize];
                    *p = *p * (1.0 - c) + value * c;
                }
            }
        }
    };
    let half_width = 0.9;
    let distance = |p: Vec2, a: Vec2, b: Vec2| {
        let d = b - a;
        let t = ((p - a).dot(&d) / d.norm_squared().max(1e-12)).clamp(0.0, 1.0);
        (p - (a + d * t)).norm()
    };
    for c in curves {
        if let [a, b] = c[..] {
            let mid = (a + b) / 2.0;
            let r = (b - a).norm() / 2.0 + 2.0;
            paint(mid.x, mid.y, r, 25.0, &|x, y| half_width + 0.5 - distance(Vec2::new(x, y), a, b));
        } else {
            // each pixel once, at its distance from the nearest piece
            let (lo, hi) = c.iter().fold((c[0], c[0]), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
            let mid = (lo + hi) / 2.0;
            let r = (hi - lo).max() / 2.0 + 2.0;
            paint(mid.x, mid.y, r, 25.0, &|x, y| {
                let p = Vec2::new(x, y);
                let dist = c.windows(2).map(|w| distance(p, w[0], w[1])).fold(f64::INFINITY, f64::min);
                half_width + 0.5 - dist
            });
        }
    }
    // the points as checker markers (a saddle point, as calibration targets
    // have): bright and dark quadrants within 3 px, 4 x 4 supersampled
    for p in pts {
        let c = *p;
        for (value, sign) in [(235.0f32, 1.0f64), (25.0, -1.0)] {
            paint(c.x, c.y, 4.0, value, &|x, y| {
                let mut n = 0;
                for i in 0..4 {
                    for j in 0..4 {
                        let (sx, sy) = (x - 0.375 + 0.25 * i as f64 - c.x, y - 0.375 + 0.25 * j as f64 - c.y);
                        if sx * sx + sy * sy <= 9.0 && sign * sx * sy > 0.0 {
                            n += 1;
                        }
                    }
                }
                n as f64 / 16.0
            });
        }
    }
    let noise = Normal::new(0.0f32, 2.0).expect("sigma");
    let data: Vec<u8> = buf.iter().map(|v| (v + noise.sample(&mut rng)).round().clamp(0.0, 255.0) as u8).collect();
    GrayImage::from_raw(w, h, data).expect("buffer size")
}

/// Writes a synthetic sequence folder: the sequence files, `frames/` and
/// `ground_truth_outliers.csv`.
pub fn write(s: &Synthetic, dir: &std::path::Path) -> crate::Result<()> {
    crate::io::sequence::write_sequence(&s.sequence, dir, !s.images.is_empty())?;
    if s.images.is_empty() {
        return write_outliers(s, dir);
    }
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).map_err(|e| crate::Error::io(&frames, e))?;
    for (i, img) in s.images.iter().enumerate() {
        let path = frames.join(format!("{i:04}.png"));
        let mut bytes = std::io::Cursor::new(Vec::new());
        img.write_to(&mut bytes, image::ImageFormat::Png).map_err(|e| crate::Error::io(&path, e))?;
        crate::io::write_atomic(&path, &bytes.into_inner())?;
    }
    write_outliers(s, dir)
}

fn write_outliers(s: &Synthetic, dir: &std::path::Path) -> crate::Result<()> {
    let mut csv = String::from("frame,kind,id,true_id\n");
    for (f, kind, id, true_id) in &s.outliers {
        csv += &format!("{f},{kind},{id},{true_id}\n");
    }
    crate::io::write_atomic(&dir.join("ground_truth_outliers.csv"), csv.as_bytes())
}
