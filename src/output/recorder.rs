//! The Rerun recording of a run: the only module that talks to Rerun.
//!
//! Entity tree (timeline `frame`):
//! - `world/model/points`, `world/model/lines`: the model, colored by status;
//!   `world/model/faces`: its faces (a CAD model's) as a translucent mesh;
//! - `frame/image`: the frame's image, once whatever the number of variants
//!   (`--images` thins it); `frame/<variant>/...` that variant's overlays in
//!   its pixels: `observed`, `projected` (the model through that variant's
//!   pose), `residuals` (observation to prediction); each variant's 2D view
//!   shows the image with its own overlays;
//! - `world/<variant>/camera`: camera-to-world transform and pinhole (RDF);
//! - `world/<variant>/center_ellipsoid` (3 sigma), `world/<variant>/trajectory/<block>`
//!   (the path in blocks of 32 frames, see [`Trail`]);
//! - `world/ground_truth/camera`, `world/ground_truth/trajectory/<block>`;
//! - `world/frontend/camera` (with the image front end): the front end's
//!   pose; `frame/frontend/...` its `corners`, `segments`, `tracks` (recent
//!   paths), `matched` and `matched_lines` (labelled landmark <- feature),
//!   `unmatched` (model points in view left unmatched, at their projections);
//! - `metrics/<variant>/...`, `metrics/frontend/...`: per-frame scalars;
//!   `log`: warnings.

use crate::error::Invalid;
use crate::geometry::{Intrinsics, Mat3, Pose, Vec2, Vec3};
use crate::io::sequence::{Measurement, Sequence};
use crate::model::{Model, Status};
use crate::pipeline::FrameResult;
use crate::Error;
use rerun::blueprint::{
    Blueprint, BlueprintActivation, Horizontal, Spatial2DView, Spatial3DView, TimeSeriesView, Vertical,
};
use rerun::{RecordingStream, Rgba32};
use std::path::Path;

/// The entity paths of the recording, in one place (the tree in the
/// module's documentation; `scripts/check_recording.py` reads the same).
pub mod entity {
    pub const MODEL_POINTS: &str = "world/model/points";
    pub const MODEL_LINES: &str = "world/model/lines";
    pub const MODEL_ELLIPSOIDS: &str = "world/model/ellipsoids";
    pub const MODEL_FACES: &str = "world/model/faces";
    pub const RAYS: &str = "world/rays";
    pub const TRUTH_CAMERA: &str = "world/ground_truth/camera";
    pub const TRUTH_TRAJECTORY: &str = "world/ground_truth/trajectory";
    pub const FRONTEND_CAMERA: &str = "world/frontend/camera";
    pub const LOG: &str = "log";
    /// The frame's image, logged once for every view.
    pub const FRAME_IMAGE: &str = "frame/image";
    pub const FRAME: &str = "frame";

    /// `frame/<owner>`: a variant's (or the front end's) overlays in the frame's pixels.
    pub fn overlays(owner: &str) -> String {
        format!("frame/{owner}")
    }
    pub const EXTENSION_MEAN_ERR: &str = "metrics/extension/mean_point_err";

    /// `world/<variant>/camera`; its image and overlays are below it.
    pub fn camera(variant: &str) -> String {
        format!("world/{variant}/camera")
    }
    pub fn center_ellipsoid(variant: &str) -> String {
        format!("world/{variant}/center_ellipsoid")
    }
    pub fn trajectory(variant: &str) -> String {
        format!("world/{variant}/trajectory")
    }

    /// Block `k` of a trajectory (see [`super::Trail`]).
    pub fn trajectory_block(trajectory: &str, k: usize) -> String {
        format!("{trajectory}/{k}")
    }
    /// `metrics/<variant>/<name>`, `metrics/frontend/<name>`.
    pub fn metric(owner: &str, name: &str) -> String {
        format!("metrics/{owner}/{name}")
    }
    /// A child: `observed/points`, `projected/lines`, `residuals`, ...
    pub fn below(parent: &str, child: &str) -> String {
        format!("{parent}/{child}")
    }
}

/// Class ids of the annotation context.
pub mod class {
    pub const INLIER: u16 = 0;
    pub const OUTLIER: u16 = 1;
    pub const PROJECTED: u16 = 2;
    pub const RESIDUAL: u16 = 3;
    pub const UNMODELED: u16 = 4;
    pub const HIGH_LEVERAGE: u16 = 5;
    pub const MODEL: u16 = 10;
    pub const REFINED: u16 = 11;
    pub const NEW: u16 = 12;
    pub const GROUND_TRUTH: u16 = 20;
    pub const ELLIPSOID: u16 = 21;
    pub const CORNER: u16 = 30;
    pub const SEGMENT: u16 = 31;
    pub const TRACK: u16 = 32;
    pub const MATCHED: u16 = 33;
    pub const UNMATCHED: u16 = 34;
    /// A frame's verdict: its projected model, ellipsoid and camera take the color.
    pub const VERDICT_OK: u16 = 40;
    pub const VERDICT_SUSPECT: u16 = 41;
    pub const VERDICT_FAILED: u16 = 42;
}

/// The verdict colors (the annotation classes' and the camera frustum's).
const OK_COLOR: (u8, u8, u8) = (80, 200, 255);
// (yellow: apart from the residuals' orange and the outliers' red in the 2D views)
const SUSPECT_COLOR: (u8, u8, u8) = (255, 255, 0);
const FAILED_COLOR: (u8, u8, u8) = (240, 50, 50);

fn rgb(c: (u8, u8, u8)) -> Rgba32 {
    Rgba32::from_rgb(c.0, c.1, c.2)
}

/// The front end's scalars under `metrics/frontend/`.
pub const FRONTEND_METRICS: [&str; 6] = ["detections", "live_tracks", "segments", "matches", "rejected", "time_ms"];

/// The per-variant scalars under `metrics/<variant>/`, each given its own plot.
/// `verdict` is 0 (ok), 1 (suspect) or 2 (failed).
pub const METRICS: [&str; 10] = [
    "center_err",
    "rot_err_deg",
    "rms_px",
    "sigma0",
    "verdict",
    "center_sigma",
    "inliers",
    "outliers",
    "iterations",
    "time_ms",
];

pub struct Recorder {
    rec: RecordingStream,
    trajectories: Vec<Trail>,
    truth_trajectory: Trail,
    images: Images,
    /// The frame whose image was logged last (it is logged once).
    image_frame: Option<usize>,
    /// Image bytes logged since the last flush.
    unflushed: usize,
    /// What a pose sees of a model with faces (its holders found once):
    /// only that is drawn through the pose.
    sight: std::sync::Mutex<crate::model::visibility::Sight>,
}

/// Image bytes logged between two flushes of the recording. Rerun 0.36's
/// batcher and sink hold what was logged until the sink has written it, and
/// a run logs images faster than the sink drains them, whatever the
/// backpressure below says: a bare loop logging 3000 130 KB images to a
/// file peaks at 217 MB, flushed every 32 images at 46 MB, flat from 1500 on.
/// A blocking flush every 2 MiB (16 hallway frames) bounds that backlog and
/// costs no time (3000 frames: 5.0 s either way, 151 MB peak without it,
/// 39 MB with it).
const IMAGE_FLUSH_BYTES: usize = 2 << 20;

/// A trajectory logged as it grows, in blocks of [`Trail::BLOCK`] points:
/// each frame logs its block again (the viewer shows each entity's latest
/// strip, so the blocks so far draw the whole path). Logging the whole
/// path every frame would make the recording grow with the square of the
/// frames; this keeps it linear, and holds one block in memory.
#[derive(Clone, Debug, Default)]
pub struct Trail {
    block: usize,
    points: Vec<[f32; 3]>,
}

impl Trail {
    pub const BLOCK: usize = 32;

    /// Adds a point; returns the block it is in and the block's strip
    /// (which starts at the last point of the block before, so the path
    /// has no gaps).
    pub fn push(&mut self, p: [f32; 3]) -> (usize, Vec<[f32; 3]>) {
        if self.points.len() > Self::BLOCK {
            let last = *self.points.last().expect("a full block");
            self.points.clear();
            self.points.push(last);
            self.block += 1;
        }
        self.points.push(p);
        (self.block, self.points.clone())
    }
}

fn v3(v: &Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn v2(v: &Vec2) -> [f32; 2] {
    [v.x as f32, v.y as f32]
}

fn err(e: impl std::fmt::Display) -> Error {
    Error::Recording(e.to_string())
}

fn pinhole(k: &Intrinsics) -> rerun::Pinhole {
    // columns of K
    rerun::Pinhole::new([[k.fx as f32, 0.0, 0.0], [k.skew as f32, k.fy as f32, 0.0], [k.cx as f32, k.cy as f32, 1.0]])
        .with_resolution([k.width as f32, k.height as f32])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
}

/// Camera to world, as Rerun's parent-from-child transform.
fn camera_transform(p: &Pose) -> rerun::Transform3D {
    let q = p.rotation.inverse();
    let q = q.quaternion();
    rerun::Transform3D::from_translation_rotation(
        v3(&p.center()),
        rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
    )
}

/// The 3-sigma ellipsoid of a 3x3 covariance: half sizes and orientation.
pub fn ellipsoid(cov: &Mat3) -> ([f32; 3], rerun::Quaternion) {
    let eig = cov.symmetric_eigen();
    let mut axes = eig.eigenvectors;
    if axes.determinant() < 0.0 {
        axes.column_mut(2).neg_mut();
    }
    let q = nalgebra::UnitQuaternion::from_matrix(&axes);
    let half = eig.eigenvalues.map(|l| 3.0 * l.max(0.0).sqrt());
    let q = q.quaternion();
    (
        [half.x as f32, half.y as f32, half.z as f32],
        rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
    )
}

/// The image bytes to log: PNG and JPEG as they are, PGM converted to PNG.
pub fn encoded_image(path: &Path) -> Result<Vec<u8>, Error> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext == "pgm" {
        let img = image::load_from_memory(&bytes).map_err(|e| Error::io(path, e))?;
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).map_err(|e| Error::io(path, e))?;
        return Ok(out.into_inner());
    }
    Ok(bytes)
}

/// The classes the recording draws, with their names and colors.
fn annotation_context() -> rerun::AnnotationContext {
    rerun::AnnotationContext::new([
        (class::INLIER, "inlier", Rgba32::from_rgb(60, 220, 90)),
        (class::OUTLIER, "outlier", Rgba32::from_rgb(240, 50, 50)),
        (class::PROJECTED, "projected model", Rgba32::from_rgb(80, 200, 255)),
        (class::RESIDUAL, "residual", Rgba32::from_rgb(255, 170, 0)),
        (class::UNMODELED, "unmodeled track", Rgba32::from_rgb(150, 150, 150)),
        (class::HIGH_LEVERAGE, "high leverage", Rgba32::from_rgb(200, 90, 255)),
        (class::MODEL, "model", Rgba32::from_rgb(220, 220, 220)),
        (class::REFINED, "refined", Rgba32::from_rgb(90, 140, 255)),
        (class::NEW, "new", Rgba32::from_rgb(60, 220, 90)),
        (class::GROUND_TRUTH, "ground truth", Rgba32::from_rgb(255, 220, 0)),
        (class::ELLIPSOID, "center 3 sigma", Rgba32::from_rgb(255, 120, 200)),
        (class::CORNER, "corner", Rgba32::from_rgb(255, 230, 80)),
        (class::SEGMENT, "segment", Rgba32::from_rgb(80, 160, 255)),
        (class::TRACK, "track", Rgba32::from_rgb(200, 200, 120)),
        (class::MATCHED, "matched", Rgba32::from_rgb(60, 230, 90)),
        (class::UNMATCHED, "unmatched", Rgba32::from_rgb(255, 60, 60)),
        (class::VERDICT_OK, "verdict ok", rgb(OK_COLOR)),
        (class::VERDICT_SUSPECT, "verdict suspect", rgb(SUSPECT_COLOR)),
        (class::VERDICT_FAILED, "verdict failed", rgb(FAILED_COLOR)),
    ])
}

/// The viewer's layout: one 2D view per variant (the shared image with
/// that variant's overlays; the front end's first when it runs), the 3D
/// world, and one plot per quantity with the variants side by side.
fn blueprint(variants: &[&str], frontend: bool) -> Blueprint {
    // one 2D view per variant: the shared image with that variant's overlays
    let view = |name: &str, owner: &str| -> rerun::blueprint::ContainerLike {
        Spatial2DView::new(name)
            .with_origin(entity::FRAME)
            .with_contents([format!("+ /{}", entity::FRAME_IMAGE), format!("+ /{}/**", entity::overlays(owner))])
            .into()
    };
    let mut cams: Vec<rerun::blueprint::ContainerLike> = variants.iter().map(|v| view(v, v)).collect();
    if frontend {
        cams.insert(0, view("front end", "frontend"));
    }
    // one plot per quantity, the variants side by side in it
    let plots: Vec<rerun::blueprint::ContainerLike> = METRICS
        .iter()
        .map(|m| {
            let contents: Vec<String> = variants.iter().map(|v| format!("+ /metrics/{v}/{m}")).collect();
            TimeSeriesView::new(*m).with_origin("metrics").with_contents(contents).into()
        })
        .collect();
    let mut plots = plots;
    if frontend {
        let contents: Vec<String> = FRONTEND_METRICS.iter().map(|m| format!("+ /metrics/frontend/{m}")).collect();
        plots.push(TimeSeriesView::new("front end").with_origin("metrics").with_contents(contents).into());
    }
    Blueprint::new(Horizontal::new([
        Vertical::new(cams).into(),
        Vertical::new([
            Spatial3DView::new("world").with_origin("world").into(),
            rerun::blueprint::Tabs::new(plots).into(),
        ])
        .into(),
    ]))
}

impl Recorder {
    /// Opens the recording file and logs what does not change: the annotation
    /// context, the layout (blueprint) and the input model.
    pub fn create(path: &Path, seq: &Sequence, variants: &[&str]) -> Result<Recorder, Error> {
        Self::create_with(path, seq, variants, false)
    }

    /// As [`Recorder::create`], with the image front end's view and plots when `frontend`.
    pub fn create_with(path: &Path, seq: &Sequence, variants: &[&str], frontend: bool) -> Result<Recorder, Error> {
        Self::create_to(&Target { file: Some(path.to_path_buf()), connect: None }, seq, variants, frontend)
    }

    /// As [`Recorder::create_with`], to a file, a running viewer, or both.
    pub fn create_to(target: &Target, seq: &Sequence, variants: &[&str], frontend: bool) -> Result<Recorder, Error> {
        // Backpressure at 16 MiB in flight (Rerun's default is 100 MiB): a
        // run logs faster than the file is encoded, and the backlog would
        // otherwise grow with the frames. The flush tick stays Rerun's
        // choice for the sink (200 ms to a file, 8 ms to a viewer).
        let base = if target.connect.is_some() {
            rerun::log::ChunkBatcherConfig::LOW_LATENCY
        } else {
            rerun::log::ChunkBatcherConfig::DEFAULT
        };
        let b = rerun::RecordingStreamBuilder::new("waymark").batcher_config(
            rerun::log::ChunkBatcherConfig { max_bytes_in_flight: 16 << 20, ..base }.apply_env().unwrap_or(base),
        );
        // The file's footer (Rerun's index of every chunk, for fast random
        // access) is built in memory as the file is written, about 4 KB a
        // frame here: a long run leaves it out (`rerun rrd optimize FILE`
        // adds it afterwards), so that memory stays flat.
        let footer = seq.n_frames <= FOOTER_FRAMES;
        let file_sink = |p: &std::path::Path| {
            rerun::sink::FileSink::with_options(p, rerun::sink::FileSinkOptions { write_footer: footer })
        };
        let rec = match (&target.file, &target.connect) {
            (Some(p), None) => b.set_sinks((file_sink(p).map_err(err)?,)).map_err(err)?,
            (None, Some(url)) => b.connect_grpc_opts(url.clone()).map_err(err)?,
            (Some(p), Some(url)) => {
                let uri: rerun::external::re_uri::ProxyUri = url
                    .parse()
                    .map_err(|e| Error::Recording(format!("--connect {url}: not a Rerun proxy URL ({e})")))?;
                let file = file_sink(p).map_err(err)?;
                b.set_sinks((file, rerun::sink::GrpcSink::new(uri))).map_err(err)?
            }
            (None, None) => return Err(Error::Recording("a recording needs a file or a viewer to go to".into())),
        };
        rec.log_static("/", &annotation_context()).map_err(err)?;
        // World z up for the scenes that have it: the viewer's default up is
        // fine for the rest, so the view coordinates are left to the viewer.
        blueprint(variants, frontend).send(&rec, BlueprintActivation::default()).map_err(err)?;
        let mut r = Recorder {
            rec,
            trajectories: vec![Trail::default(); variants.len()],
            truth_trajectory: Trail::default(),
            images: Images::All,
            image_frame: None,
            unflushed: 0,
            sight: std::sync::Mutex::new(crate::model::visibility::Sight::default()),
        };
        r.rec.set_time_sequence("frame", 0);
        r.log_model(&seq.model)?;
        Ok(r)
    }

    /// The model under `world/model`, colored by status.
    pub fn log_model(&mut self, model: &Model) -> Result<(), Error> {
        let cls = |s: Status| match s {
            Status::Model => class::MODEL,
            Status::Refined => class::REFINED,
            Status::New => class::NEW,
        };
        let pts: Vec<[f32; 3]> = model.points.iter().map(|p| v3(&p.xyz)).collect();
        let ids: Vec<u16> = model.points.iter().map(|p| cls(p.status)).collect();
        let labels: Vec<String> = model.points.iter().map(|p| p.id.clone()).collect();
        self.rec
            .log(
                entity::MODEL_POINTS,
                &rerun::Points3D::new(pts).with_class_ids(ids).with_labels(labels).with_show_labels(false),
            )
            .map_err(err)?;
        let strips: Vec<Vec<[f32; 3]>> = model.lines.iter().map(|l| vec![v3(&l.a), v3(&l.b)]).collect();
        let ids: Vec<u16> = model.lines.iter().map(|l| cls(l.status)).collect();
        let labels: Vec<String> = model.lines.iter().map(|l| l.id.clone()).collect();
        self.rec
            .log(
                entity::MODEL_LINES,
                &rerun::LineStrips3D::new(strips).with_class_ids(ids).with_labels(labels).with_show_labels(false),
            )
            .map_err(err)?;
        if !model.faces.is_empty() {
            // every face's own vertices (faces share no normals across edges)
            let (mut pos, mut tris, mut normals) = (Vec::new(), Vec::new(), Vec::new());
            for f in &model.faces {
                let (Some(n), base) = (f.normal(), pos.len() as u32) else { continue };
                pos.extend(f.vertices.iter().map(v3));
                normals.extend(std::iter::repeat_n(v3(&n), f.vertices.len()));
                tris.extend(f.triangles().iter().map(|t| t.map(|i| base + i as u32)));
            }
            self.rec
                .log(
                    entity::MODEL_FACES,
                    &rerun::Mesh3D::new(pos)
                        .with_vertex_normals(normals)
                        .with_triangle_indices(tris)
                        .with_albedo_factor(Rgba32::from_unmultiplied_rgba(200, 200, 210, 90)),
                )
                .map_err(err)?;
        }
        Ok(())
    }

    /// One frame: every variant's camera, image, overlays, ellipsoid and metrics.
    pub fn log_frame(
        &mut self,
        seq: &Sequence,
        frame: usize,
        results: &[FrameResult],
        image: Option<&[u8]>,
    ) -> Result<(), Error> {
        let names: Vec<&str> = results.iter().map(|r| r.variant.name()).collect();
        let entries: Vec<(&str, &Sequence, &FrameResult)> =
            names.iter().zip(results).map(|(n, r)| (*n, seq, r)).collect();
        self.log_frame_as(frame, &entries, image)
    }

    /// One frame of runs named as the recording was created (`names` of
    /// [`Recorder::create`], in order), each with the sequence it was solved
    /// on (e.g. with changed intrinsics, `waymark sensitivity`).
    pub fn log_frame_as(
        &mut self,
        frame: usize,
        entries: &[(&str, &Sequence, &FrameResult)],
        image: Option<&[u8]>,
    ) -> Result<(), Error> {
        let Some(&(_, seq, _)) = entries.first() else { return Ok(()) };
        self.rec.set_time_sequence("frame", frame as i64);
        self.log_image(frame, image)?;
        let rec = &self.rec;
        let truth = seq.ground_truth.get(&frame);
        let k = seq.camera_for(frame);
        if let Some(gt) = truth {
            rec.log(entity::TRUTH_CAMERA, &camera_transform(gt)).map_err(err)?;
            rec.log(entity::TRUTH_CAMERA, &pinhole(&k).with_image_plane_distance(0.5)).map_err(err)?;
            let (k, strip) = self.truth_trajectory.push(v3(&gt.center()));
            rec.log(
                entity::trajectory_block(entity::TRUTH_TRAJECTORY, k),
                &rerun::LineStrips3D::new([strip]).with_class_ids([class::GROUND_TRUTH]).with_show_labels(false),
            )
            .map_err(err)?;
        }
        for (vi, &(v, seq, r)) in entries.iter().enumerate() {
            let k = seq.camera_for(frame);
            let cam = entity::camera(v);
            let (verdict_class, color, code) = match r.class() {
                crate::pipeline::VerdictClass::Ok => (class::VERDICT_OK, OK_COLOR, 0.0),
                crate::pipeline::VerdictClass::Suspect => (class::VERDICT_SUSPECT, SUSPECT_COLOR, 1.0),
                crate::pipeline::VerdictClass::Failed => (class::VERDICT_FAILED, FAILED_COLOR, 2.0),
            };
            self.rec.log(cam.as_str(), &pinhole(&k).with_color(rgb(color))).map_err(err)?;
            let ov = entity::overlays(v);
            self.log_observed(seq, r, &ov)?;
            self.rec.log(entity::metric(v, "time_ms"), &rerun::Scalars::single(r.time_ms)).map_err(err)?;
            self.rec.log(entity::metric(v, "verdict"), &rerun::Scalars::single(code)).map_err(err)?;
            match &r.result {
                Ok(e) => {
                    self.rec.log(cam.as_str(), &camera_transform(&e.pose)).map_err(err)?;
                    if !e.verdict.is_ok() {
                        self.rec
                            .log(
                                entity::LOG,
                                &rerun::TextLog::new(format!("frame {frame}, {v}: {}", e.verdict.status()))
                                    .with_level(rerun::TextLogLevel::WARN),
                            )
                            .map_err(err)?;
                    }
                    let projected = if e.verdict.is_ok() { class::PROJECTED } else { verdict_class };
                    self.log_projection(seq, r, &e.pose, &ov, projected)?;
                    self.log_solved(vi, v, r, e, truth, verdict_class)?;
                }
                Err(why) => {
                    self.rec
                        .log(
                            entity::LOG,
                            &rerun::TextLog::new(format!("frame {frame}, {v}: failed: {why}"))
                                .with_level(rerun::TextLogLevel::WARN),
                        )
                        .map_err(err)?;
                    // clear the previous frame's overlays so they do not linger
                    for sub in ["projected/points", "projected/lines", "residuals"] {
                        self.rec.log(entity::below(&ov, sub), &rerun::Clear::flat()).map_err(err)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// A solved frame of variant `v` (index `vi`): its center's 3-sigma
    /// ellipsoid, its trajectory, and its scalars (errors against the truth
    /// when the frame has it).
    fn log_solved(
        &mut self,
        vi: usize,
        v: &str,
        r: &FrameResult,
        e: &crate::estimators::PoseEstimate,
        truth: Option<&crate::geometry::Pose>,
        verdict_class: u16,
    ) -> Result<(), Error> {
        let rec = &self.rec;
        let cc: Mat3 = e.covariance.fixed_view::<3, 3>(3, 3).into();
        let (half, q) = ellipsoid(&cc);
        rec.log(
            entity::center_ellipsoid(v),
            &rerun::Ellipsoids3D::from_centers_and_half_sizes([v3(&e.pose.center())], [half])
                .with_quaternions([q])
                .with_class_ids([if e.verdict.is_ok() { class::ELLIPSOID } else { verdict_class }])
                .with_show_labels(false),
        )
        .map_err(err)?;
        let (k, strip) = self.trajectories[vi].push(v3(&e.pose.center()));
        rec.log(entity::trajectory_block(&entity::trajectory(v), k), &rerun::LineStrips3D::new([strip]))
            .map_err(err)?;
        if let Some(s0) = e.sigma0 {
            rec.log(entity::metric(v, "sigma0"), &rerun::Scalars::single(s0)).map_err(err)?;
        }
        let scal = [
            ("rms_px", e.rms_px),
            ("inliers", e.n_inliers() as f64),
            ("outliers", (r.n_obs() - e.n_inliers()) as f64),
            ("iterations", e.iterations as f64),
            ("center_sigma", cc.trace().sqrt()),
        ];
        for (name, val) in scal {
            rec.log(entity::metric(v, name), &rerun::Scalars::single(val)).map_err(err)?;
        }
        if let Some(gt) = truth {
            rec.log(entity::metric(v, "rot_err_deg"), &rerun::Scalars::single(e.pose.angle_to(gt).to_degrees()))
                .map_err(err)?;
            rec.log(entity::metric(v, "center_err"), &rerun::Scalars::single((e.pose.center() - gt.center()).norm()))
                .map_err(err)?;
        }
        Ok(())
    }

    /// The frame's observations, classed as inlier, outlier, high-leverage
    /// or unmodeled; the label carries the id, and for a solved frame the
    /// residual (px) and the final weight.
    fn log_observed(&self, seq: &Sequence, r: &FrameResult, cam: &str) -> Result<(), Error> {
        let est = r.result.as_ref().ok();
        let mut report = std::collections::HashMap::new();
        for (pi, &si) in r.obs_index.iter().enumerate() {
            report.insert(si, pi);
        }
        let (mut pts, mut pc, mut pl) = (Vec::new(), Vec::new(), Vec::new());
        let (mut segs, mut sc, mut sl) = (Vec::new(), Vec::new(), Vec::new());
        for (k, o) in seq.frame_observations(r.frame).iter().enumerate() {
            let (cls, label) = match report.get(&k) {
                None => (class::UNMODELED, o.id.clone()),
                Some(&pi) => match est.map(|e| &e.observations[pi]) {
                    None => (class::INLIER, o.id.clone()),
                    Some(rep) => {
                        let cls = if !rep.inlier {
                            class::OUTLIER
                        } else if rep.high_leverage {
                            class::HIGH_LEVERAGE
                        } else {
                            class::INLIER
                        };
                        let res = if rep.residual_px.is_finite() {
                            format!("{:.2}", rep.residual_px)
                        } else {
                            "behind".into()
                        };
                        (cls, format!("{} r={res}px w={:.2} h={:.2}", o.id, rep.weight, rep.hat))
                    }
                },
            };
            match &o.measurement {
                Measurement::Point(uv) => {
                    pts.push(v2(uv));
                    pc.push(cls);
                    pl.push(label);
                }
                Measurement::Line(s) => {
                    segs.push(vec![v2(&s.a), v2(&s.b)]);
                    sc.push(cls);
                    sl.push(label);
                }
            }
        }
        self.rec
            .log(
                entity::below(cam, "observed/points"),
                &rerun::Points2D::new(pts)
                    .with_labels(pl)
                    .with_class_ids(pc)
                    .with_show_labels(false)
                    .with_draw_order(30.0),
            )
            .map_err(err)?;
        self.rec
            .log(
                entity::below(cam, "observed/lines"),
                &rerun::LineStrips2D::new(segs)
                    .with_labels(sl)
                    .with_class_ids(sc)
                    .with_show_labels(false)
                    .with_draw_order(30.0),
            )
            .map_err(err)?;
        Ok(())
    }

    /// The model through `pose` in class `cls` (the projected-model class
    /// for an `ok` frame, the verdict's otherwise), and the residuals.
    fn log_projection(&self, seq: &Sequence, r: &FrameResult, pose: &Pose, cam: &str, cls: u16) -> Result<(), Error> {
        let k = r.problem.camera;
        // drawn on the frame as it was taken: through its lens (the problem
        // is in the undistorted image; `raw` takes its pixels back)
        let lens = seq.lens_for(r.frame);
        let raw = |uv: &Vec2| if lens.is_pinhole() { *uv } else { k.distort_pixel(&lens, uv) };
        // the whole model through this pose (what lies in front of the camera)
        // (clipped to the image: the 2D view, which shows every variant over
        // the one shared image, frames what its entities span)
        let inside = |uv: &Vec2| uv.x >= 0.0 && uv.y >= 0.0 && uv.x <= k.width && uv.y <= k.height;
        // a model with faces: what this pose sees of it (no hysteresis: the
        // pose's own view), hidden edges and corners left out
        let seen = self.sight.lock().ok().and_then(|mut s| s.at(&seq.model, &k, pose));
        let shown = |v: Option<&Vec<bool>>, i: usize| v.is_none_or(|v| v.get(i).copied().unwrap_or(true));
        let pts: Vec<[f32; 2]> = seq
            .model
            .points
            .iter()
            .enumerate()
            .filter(|(i, _)| shown(seen.as_ref().map(|s| &s.points), *i))
            .filter_map(|(_, p)| k.project_through(&lens, &pose.transform(&p.xyz)))
            .filter(inside)
            .map(|uv| v2(&uv))
            .collect();
        let n = pts.len();
        self.rec
            .log(
                entity::below(cam, "projected/points"),
                &rerun::Points2D::new(pts).with_class_ids(vec![cls; n]).with_show_labels(false).with_draw_order(20.0),
            )
            .map_err(err)?;
        let lines: Vec<Vec<[f32; 2]>> = seq
            .model
            .lines
            .iter()
            .enumerate()
            .filter(|(i, _)| shown(seen.as_ref().map(|s| &s.lines), *i))
            .filter_map(|(_, l)| {
                if lens.is_pinhole() {
                    let s = k.visible_segment(pose, &l.a, &l.b, 0.0)?;
                    Some(vec![v2(&s.a), v2(&s.b)])
                } else {
                    // a straight line images as a curve: the part in the image
                    Some(k.visible_curve(&lens, pose, &l.a, &l.b, 0.0)?.iter().map(v2).collect())
                }
            })
            .collect();
        let n = lines.len();
        self.rec
            .log(
                entity::below(cam, "projected/lines"),
                &rerun::LineStrips2D::new(lines)
                    .with_class_ids(vec![cls; n])
                    .with_show_labels(false)
                    .with_draw_order(20.0),
            )
            .map_err(err)?;
        // residuals: point to its prediction; line end points to the projected model line
        let mut res = Vec::new();
        for p in &r.problem.points {
            if let Some(uv) = k.project(&pose.transform(&p.xyz)) {
                res.push(vec![v2(&raw(&p.uv)), v2(&raw(&uv))]);
            }
        }
        for l in &r.problem.lines {
            let m = k.k_inv().transpose() * pose.transform(&l.a).cross(&pose.transform(&l.b));
            if let Some(line) = crate::geometry::ImageLine::from_homogeneous(m) {
                for q in [l.segment.a, l.segment.b] {
                    res.push(vec![v2(&raw(&q)), v2(&raw(&line.closest_point(&q)))]);
                }
            }
        }
        let n = res.len();
        self.rec
            .log(
                entity::below(cam, "residuals"),
                &rerun::LineStrips2D::new(res)
                    .with_class_ids(vec![class::RESIDUAL; n])
                    .with_show_labels(false)
                    .with_draw_order(25.0),
            )
            .map_err(err)?;
        Ok(())
    }

    /// The image front end's frame: its image, detections, tracks and
    /// matches in `world/frontend/camera`, and its scalars.
    pub fn log_frontend(
        &mut self,
        k: &Intrinsics,
        rep: &crate::frontend::FrameReport,
        image: Option<&[u8]>,
    ) -> Result<(), Error> {
        let rec = &self.rec;
        rec.set_time_sequence("frame", rep.frame as i64);
        rec.log(entity::FRONTEND_CAMERA, &pinhole(k)).map_err(err)?;
        if let Some(e) = &rep.pose {
            rec.log(entity::FRONTEND_CAMERA, &camera_transform(&e.pose)).map_err(err)?;
        }
        self.log_image(rep.frame, image)?;
        let rec = &self.rec;
        let cam_owned = entity::overlays("frontend");
        let cam = cam_owned.as_str();
        let pts = |v: &[Vec2]| v.iter().map(v2).collect::<Vec<_>>();
        rec.log(
            entity::below(cam, "corners"),
            &rerun::Points2D::new(pts(&rep.corners))
                .with_class_ids([class::CORNER])
                .with_show_labels(false)
                .with_radii([rerun::Radius::new_ui_points(2.0)]),
        )
        .map_err(err)?;
        let segs: Vec<Vec<[f32; 2]>> = rep.segments.iter().map(|s| vec![v2(&s.segment.a), v2(&s.segment.b)]).collect();
        let seg_labels: Vec<String> = rep.segments.iter().map(|s| s.id.clone()).collect();
        rec.log(
            entity::below(cam, "segments"),
            &rerun::LineStrips2D::new(segs)
                .with_class_ids([class::SEGMENT])
                .with_labels(seg_labels)
                .with_show_labels(false),
        )
        .map_err(err)?;
        let paths: Vec<Vec<[f32; 2]>> = rep.paths.iter().filter(|p| p.1.len() >= 2).map(|p| pts(&p.1)).collect();
        rec.log(
            entity::below(cam, "tracks"),
            &rerun::LineStrips2D::new(paths).with_class_ids([class::TRACK]).with_show_labels(false),
        )
        .map_err(err)?;
        let (mp, ml): (Vec<[f32; 2]>, Vec<String>) =
            rep.matched.iter().map(|(lm, feat, uv)| (v2(uv), format!("{lm} <- {feat}"))).unzip();
        rec.log(
            entity::below(cam, "matched"),
            &rerun::Points2D::new(mp)
                .with_class_ids([class::MATCHED])
                .with_labels(ml)
                .with_show_labels(false)
                .with_radii([rerun::Radius::new_ui_points(4.0)]),
        )
        .map_err(err)?;
        let lines: Vec<Vec<[f32; 2]>> = rep.matched_lines.iter().map(|(_, s)| vec![v2(&s.a), v2(&s.b)]).collect();
        let labels: Vec<String> = rep.matched_lines.iter().map(|(lm, _)| lm.clone()).collect();
        rec.log(
            entity::below(cam, "matched_lines"),
            &rerun::LineStrips2D::new(lines)
                .with_class_ids([class::MATCHED])
                .with_labels(labels)
                .with_show_labels(false),
        )
        .map_err(err)?;
        self.log_edge_sites(cam, rep)?;
        self.log_relocalization(cam, rep)?;
        let rec = &self.rec;
        let (up, ul): (Vec<[f32; 2]>, Vec<String>) = rep.unmatched.iter().map(|(id, uv)| (v2(uv), id.clone())).unzip();
        rec.log(
            entity::below(cam, "unmatched"),
            &rerun::Points2D::new(up)
                .with_class_ids([class::UNMATCHED])
                .with_labels(ul)
                .with_show_labels(false)
                .with_radii([rerun::Radius::new_ui_points(4.0)]),
        )
        .map_err(err)?;
        let scal = [
            ("detections", rep.corners.len() as f64),
            ("live_tracks", rep.live_tracks as f64),
            ("segments", rep.segments.len() as f64),
            ("matches", rep.n_matches() as f64),
            ("rejected", rep.rejected as f64),
            ("time_ms", rep.time_ms),
        ];
        for (name, val) in scal {
            rec.log(entity::metric("frontend", name), &rerun::Scalars::single(val)).map_err(err)?;
        }
        if let Some(why) = &rep.failure {
            rec.log(
                entity::LOG,
                &rerun::TextLog::new(format!("frame {}, front end: failed: {why}", rep.frame))
                    .with_level(rerun::TextLogLevel::WARN),
            )
            .map_err(err)?;
        }
        Ok(())
    }

    /// A frame found from nothing ([`crate::frontend::relocalize`]): its
    /// keypoint matches to the learned appearance (green in the consensus,
    /// red out), a `relocalized` scalar of 1 and a line in the log; other
    /// frames clear the matches.
    fn log_relocalization(&self, cam: &str, rep: &crate::frontend::FrameReport) -> Result<(), Error> {
        let rec = &self.rec;
        let points: Vec<[f32; 2]> = rep.keypoint_matches.iter().map(|(_, uv, _)| v2(uv)).collect();
        let colors: Vec<rerun::Color> =
            rep.keypoint_matches.iter().map(|(_, _, inlier)| weight_color(if *inlier { 1.0 } else { 0.0 })).collect();
        let labels: Vec<String> = rep.keypoint_matches.iter().map(|(id, _, _)| id.clone()).collect();
        rec.log(
            entity::below(cam, "keypoint_matches"),
            &rerun::Points2D::new(points)
                .with_colors(colors)
                .with_labels(labels)
                .with_show_labels(false)
                .with_radii([rerun::Radius::new_ui_points(3.0)]),
        )
        .map_err(err)?;
        if !rep.relocalized {
            return Ok(());
        }
        rec.log(entity::metric("frontend", "relocalized"), &rerun::Scalars::single(1.0)).map_err(err)?;
        let inliers = rep.keypoint_matches.iter().filter(|m| m.2).count();
        let text = format!(
            "frame {}: relocalized (pose from nothing: {inliers} of {} keypoint matches in its consensus)",
            rep.frame,
            rep.keypoint_matches.len()
        );
        rec.log(entity::LOG, &rerun::TextLog::new(text).with_level(rerun::TextLogLevel::INFO)).map_err(err)
    }

    /// Moving edges ([`crate::frontend::Measure::Edges`]): each site colored
    /// by its robust weight (red 0 to green 1), its search line, and their
    /// count; with [`crate::frontend::Measure::Hybrid`] the KLT points too.
    fn log_edge_sites(&self, cam: &str, rep: &crate::frontend::FrameReport) -> Result<(), Error> {
        if rep.sites.is_empty() {
            return Ok(());
        }
        let rec = &self.rec;
        let points: Vec<[f32; 2]> = rep.sites.iter().map(|s| v2(&s.uv)).collect();
        let labels: Vec<String> = rep.sites.iter().map(|s| format!("{} w {:.2}", s.landmark, s.weight)).collect();
        let colors: Vec<rerun::Color> = rep.sites.iter().map(|s| weight_color(s.weight)).collect();
        rec.log(
            entity::below(cam, "edge_sites"),
            &rerun::Points2D::new(points)
                .with_colors(colors)
                .with_labels(labels)
                .with_show_labels(false)
                .with_radii([rerun::Radius::new_ui_points(2.5)]),
        )
        .map_err(err)?;
        let searches: Vec<Vec<[f32; 2]>> = rep.sites.iter().map(|s| vec![v2(&s.search.a), v2(&s.search.b)]).collect();
        rec.log(
            entity::below(cam, "edge_searches"),
            &rerun::LineStrips2D::new(searches)
                .with_colors([rerun::Color::from_unmultiplied_rgba(120, 160, 255, 110)])
                .with_radii([rerun::Radius::new_ui_points(0.5)]),
        )
        .map_err(err)?;
        rec.log(entity::metric("frontend", "edge_sites"), &rerun::Scalars::single(rep.sites.len() as f64))
            .map_err(err)?;
        if rep.klt.is_empty() {
            return Ok(());
        }
        let points: Vec<[f32; 2]> = rep.klt.iter().map(|(uv, _)| v2(uv)).collect();
        let colors: Vec<rerun::Color> = rep.klt.iter().map(|(_, w)| weight_color(*w)).collect();
        rec.log(
            entity::below(cam, "klt_points"),
            &rerun::Points2D::new(points).with_colors(colors).with_radii([rerun::Radius::new_ui_points(3.5)]),
        )
        .map_err(err)?;
        rec.log(entity::metric("frontend", "klt_points"), &rerun::Scalars::single(rep.klt.len() as f64)).map_err(err)
    }

    /// The extended model at `frame`: points colored by status, and the
    /// 3-sigma ellipsoids of the new and refined ones (oriented by the
    /// covariance's eigenvectors) under `world/model/ellipsoids`; the mean
    /// error against ground truth as a scalar when there is one; and the
    /// frame's rays to the points it sees under `world/rays` (their own
    /// entity, so they can be hidden).
    pub fn log_extension(
        &mut self,
        model: &Model,
        frame: usize,
        mean_err: Option<f64>,
        rays: &[(Vec3, Vec3)],
    ) -> Result<(), Error> {
        self.rec.set_time_sequence("frame", frame as i64);
        self.log_model(model)?;
        let (mut c, mut h, mut q, mut ids) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for p in model.points.iter().filter(|p| p.status != Status::Model) {
            if let Some(cov) = &p.cov {
                let (half, quat) = ellipsoid(cov);
                c.push(v3(&p.xyz));
                h.push(half);
                q.push(quat);
                ids.push(if p.status == Status::New { class::NEW } else { class::REFINED });
            }
        }
        // a new or refined line: the 3-sigma ellipsoids of its two end points
        // (flat along the line, which its extent, not its fit, bounds)
        for l in model.lines.iter().filter(|l| l.status != Status::Model) {
            if let Some(c6) = &l.cov6 {
                for (k, e) in [l.a, l.b].iter().enumerate() {
                    let (half, quat) = ellipsoid(&c6.fixed_view::<3, 3>(3 * k, 3 * k).into_owned());
                    c.push(v3(e));
                    h.push(half);
                    q.push(quat);
                    ids.push(if l.status == Status::New { class::NEW } else { class::REFINED });
                }
            }
        }
        self.rec
            .log(
                entity::MODEL_ELLIPSOIDS,
                &rerun::Ellipsoids3D::from_centers_and_half_sizes(c, h)
                    .with_quaternions(q)
                    .with_class_ids(ids)
                    .with_show_labels(false),
            )
            .map_err(err)?;
        let strips: Vec<[[f32; 3]; 2]> = rays.iter().map(|(a, b)| [v3(a), v3(b)]).collect();
        self.rec
            .log(
                entity::RAYS,
                &rerun::LineStrips3D::new(strips)
                    .with_colors([[255u8, 200, 60, 110]])
                    .with_radii([rerun::Radius::new_ui_points(0.75)]),
            )
            .map_err(err)?;
        if let Some(e) = mean_err {
            self.rec.log(entity::EXTENSION_MEAN_ERR, &rerun::Scalars::single(e)).map_err(err)?;
        }
        Ok(())
    }

    /// Which frames' images the recording keeps (default all).
    pub fn set_images(&mut self, images: Images) {
        self.images = images;
    }

    /// The frame's image at `frame/image`, once per frame (the front end's
    /// view and every variant's show it), as `images` says.
    fn log_image(&mut self, frame: usize, image: Option<&[u8]>) -> Result<(), Error> {
        let (Some(bytes), true) = (image, self.images.keeps(frame)) else { return Ok(()) };
        if self.image_frame == Some(frame) {
            return Ok(());
        }
        self.rec.log(entity::FRAME_IMAGE, &rerun::EncodedImage::from_file_contents(bytes.to_vec())).map_err(err)?;
        self.image_frame = Some(frame);
        self.unflushed += bytes.len();
        if self.unflushed >= IMAGE_FLUSH_BYTES {
            self.unflushed = 0;
            self.rec.flush_blocking().map_err(err)?;
        }
        Ok(())
    }

    /// Flushes the file.
    pub fn finish(self) -> Result<(), Error> {
        self.rec.flush_blocking().map_err(err)
    }
}

/// Where a recording goes: a file (`--out`), a running viewer (`--connect
/// URL`, Rerun's gRPC proxy as `rerun` serves it, by default
/// `rerun+http://127.0.0.1:9876/proxy`), or both.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Target {
    pub file: Option<std::path::PathBuf>,
    pub connect: Option<String>,
}

/// Frames up to which a recording file gets Rerun's footer (its chunk
/// index); longer runs leave it out to keep memory flat (the file is valid
/// without it; `rerun rrd optimize` adds one).
pub const FOOTER_FRAMES: usize = 2000;

/// The viewer `--connect` without a URL streams to.
pub const DEFAULT_VIEWER: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Which frames' images a recording keeps: `all`, `none`, or `every:N`
/// (frames 0, N, 2N, ...), for long runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Images {
    #[default]
    All,
    None,
    Every(usize),
}

impl Images {
    pub fn keeps(&self, frame: usize) -> bool {
        match *self {
            Images::All => true,
            Images::None => false,
            Images::Every(n) => frame % n.max(1) == 0,
        }
    }
}

impl std::str::FromStr for Images {
    type Err = Invalid;
    fn from_str(s: &str) -> Result<Self, Invalid> {
        match s {
            "all" => Ok(Images::All),
            "none" => Ok(Images::None),
            _ => match s.strip_prefix("every:").map(str::parse::<usize>) {
                Some(Ok(n)) if n >= 1 => Ok(Images::Every(n)),
                _ => Err(Invalid(format!("'{s}' is not all, none or every:N with N >= 1"))),
            },
        }
    }
}

/// The recording as an observer of a run: opened when the run starts (the
/// plan names the variants and whether the front end's view is wanted),
/// then every front-end frame, every solved frame with its image, and the
/// extension as it grows.
pub struct RecordingObserver {
    target: Target,
    rec: Option<Recorder>,
    images: Images,
    /// Time spent logging, milliseconds.
    pub log_ms: f64,
}

impl RecordingObserver {
    pub fn new(path: &Path) -> Self {
        Self::to(Target { file: Some(path.to_path_buf()), connect: None })
    }

    /// A recording to a file, a running viewer, or both.
    pub fn to(target: Target) -> Self {
        RecordingObserver { target, rec: None, images: Images::All, log_ms: 0.0 }
    }

    /// Keeps only the frames' images `images` says (`--images`).
    pub fn with_images(mut self, images: Images) -> Self {
        self.images = images;
        self
    }

    /// Closes the file (flushing what is buffered).
    pub fn finish(self) -> Result<(), Error> {
        self.rec.map_or(Ok(()), Recorder::finish)
    }

    fn recorder(&mut self) -> Result<&mut Recorder, Error> {
        self.rec.as_mut().ok_or_else(|| Error::Recording("the run has not started".into()))
    }
}

fn frame_image(seq: &Sequence, frame: usize) -> Result<Option<Vec<u8>>, Error> {
    seq.frames.get(frame).map(|p| encoded_image(p)).transpose()
}

impl crate::pipeline::Observer for RecordingObserver {
    fn start(&mut self, seq: &Sequence, plan: &crate::pipeline::Plan) -> Result<(), Error> {
        let names: Vec<&str> = plan.variants.iter().map(|v| v.name()).collect();
        let mut r = Recorder::create_to(&self.target, seq, &names, plan.frontend)?;
        r.set_images(self.images);
        self.rec = Some(r);
        Ok(())
    }

    fn frontend_frame(&mut self, seq: &Sequence, report: &crate::frontend::FrameReport) -> Result<(), Error> {
        let image = frame_image(seq, report.frame)?;
        self.recorder()?.log_frontend(&seq.camera_for(report.frame), report, image.as_deref())
    }

    fn frame(&mut self, seq: &Sequence, frame: usize, results: &[FrameResult]) -> Result<(), Error> {
        let t = std::time::Instant::now();
        let image = frame_image(seq, frame)?;
        let r = self.recorder()?.log_frame(seq, frame, results, image.as_deref());
        self.log_ms += t.elapsed().as_secs_f64() * 1e3;
        r
    }

    fn wants_extension_snapshots(&self) -> bool {
        true
    }

    fn extension(
        &mut self,
        frame: usize,
        ext: &crate::extension::Extension,
        rays: &[(Vec3, Vec3)],
        mean: Option<f64>,
    ) -> Result<(), Error> {
        self.recorder()?.log_extension(&ext.model, frame, mean, rays)
    }
}

/// `waymark compare --out`: several runs in one recording, for comparison:
/// each run's trajectory under `runs/<directory>/<sequence>/<variant>/<block>`,
/// and its `sigma0` and (with ground truth) `center_err` per frame under
/// `metrics/<directory>/<sequence>/<variant>/`.
pub fn record_comparison(path: &Path, traces: &[crate::output::batch::RunTrace]) -> Result<(), Error> {
    let rec = rerun::RecordingStreamBuilder::new("waymark-compare").save(path).map_err(err)?;
    let clean = |s: &str| s.replace(|c: char| !(c.is_ascii_alphanumeric() || "-_./".contains(c)), "_");
    for t in traces {
        let base = format!("{}/{}", clean(&t.label), clean(&t.variant));
        let mut trail = Trail::default();
        for (f, c, s0, center_err) in &t.frames {
            rec.set_time_sequence("frame", *f as i64);
            let (k, strip) = trail.push([c[0] as f32, c[1] as f32, c[2] as f32]);
            rec.log(entity::trajectory_block(&format!("runs/{base}"), k), &rerun::LineStrips3D::new([strip]))
                .map_err(err)?;
            if let Some(s) = s0 {
                rec.log(format!("metrics/{base}/sigma0"), &rerun::Scalars::single(*s)).map_err(err)?;
            }
            if let Some(e) = center_err {
                rec.log(format!("metrics/{base}/center_err"), &rerun::Scalars::single(*e)).map_err(err)?;
            }
        }
    }
    rec.flush_blocking().map_err(err)
}

/// `waymark sensitivity --out`: the unchanged run and every perturbed one
/// as variants of one recording, each on its own intrinsics.
pub fn record_sensitivity(
    path: &Path,
    seq: &Sequence,
    run: &crate::research::sensitivity::SensitivityRun,
    base_name: &str,
) -> Result<(), Error> {
    let names: Vec<String> =
        std::iter::once(base_name.to_string()).chain(run.runs.iter().map(|(s, _, _)| s.entity())).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut rec = Recorder::create(path, seq, &refs)?;
    for f in 0..seq.n_frames {
        let mut entries: Vec<(&str, &Sequence, &FrameResult)> = Vec::new();
        if let Some(r) = run.base.get(f) {
            entries.push((refs[0], seq, r));
        }
        for (k, (_, s, rs)) in run.runs.iter().enumerate() {
            if let Some(r) = rs.get(f) {
                entries.push((refs[k + 1], s, r));
            }
        }
        let image = frame_image(seq, f)?;
        rec.log_frame_as(f, &entries, image.as_deref())?;
    }
    rec.finish()
}

/// A robust weight as a colour: red at 0 to green at 1.
fn weight_color(w: f64) -> rerun::Color {
    let w = w.clamp(0.0, 1.0);
    rerun::Color::from_rgb((255.0 * (1.0 - w)) as u8, (200.0 * w) as u8, 40)
}
