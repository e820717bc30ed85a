//! waymark: model-based camera pose and model extension from image
//! sequences, after R. Kumar, "Model Dependent Inference of 3D Information
//! from a Sequence of 2D Images" (UMass, 1992).
//!
//! The library computes; the `waymark` binary parses arguments and prints.
//!
//! ```
//! use waymark::estimators::{estimate_pose, PointCorrespondence, PoseProblem, SolveOptions, Variant};
//! use waymark::geometry::{exp_so3, Intrinsics, Pose, Vec3, Vec6};
//!
//! // A camera and four model points seen exactly.
//! let camera = Intrinsics::new(640.0, 480.0, 600.0, 600.0, 320.0, 240.0);
//! let truth = Pose::from_center(exp_so3(&Vec3::new(0.0, 0.1, 0.0)), &Vec3::new(0.5, 0.0, -1.0));
//! let mut problem = PoseProblem::new(camera);
//! for (i, p) in [[0.0, 0.0, 5.0], [1.0, 0.0, 6.0], [0.0, 1.0, 7.0], [1.0, 1.0, 5.5]].iter().enumerate() {
//!     let xyz = Vec3::from(*p);
//!     let uv = camera.project(&truth.transform(&xyz)).unwrap();
//!     problem.points.push(PointCorrespondence { id: format!("p{i}"), xyz, uv, sigma: 1.0, model_cov: None, cov: None });
//! }
//! // Start 3 degrees and 0.2 units off; r_and_t (eq. 2.34) finds the pose.
//! let start = truth.perturbed(&Vec6::new(0.05, 0.0, 0.0, 0.2, 0.0, 0.0));
//! let est = estimate_pose(&problem, Variant::RAndT, &start, None, &SolveOptions::default()).unwrap();
//! assert!(est.pose.angle_to(&truth) < 1e-9);
//! // Its covariance is over (rotation about world axes, camera center).
//! assert!(est.covariance[(5, 5)] > 0.0);
//! ```
//!
//! A whole sequence runs through [`pipeline::run_sequence`], which owns the
//! stage order (the image front end when it runs, every frame with every
//! variant, model extension); whatever watches the run is an
//! [`pipeline::Observer`] (the recording and the progress bar are two), and
//! the result is a [`pipeline::RunReport`]. `examples/observer.rs` does this
//! on a folder given on its command line:
//!
//! ```
//! use waymark::pipeline::{run_sequence, FrameResult, Observer, PipelineOptions};
//! use waymark::io::sequence::Sequence;
//!
//! struct PrintFrames(usize);
//! impl Observer for PrintFrames {
//!     fn frame(&mut self, _: &Sequence, frame: usize, results: &[FrameResult]) -> waymark::Result<()> {
//!         for r in results {
//!             let center = r.result.as_ref().map(|e| e.pose.center());
//!             println!("{frame} {} {} {center:?}", r.variant, r.status());
//!             self.0 += 1;
//!         }
//!         Ok(())
//!     }
//! }
//!
//! let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sequences/hallway");
//! let mut seq = waymark::io::sequence::read_sequence(&dir).unwrap();
//! let mut printer = PrintFrames(0);
//! let report = run_sequence(&mut seq, &PipelineOptions::default(), &mut printer).unwrap();
//! // 10 frames, two variants (r_and_t, r_and_t_mod), each seen by the observer
//! assert_eq!(printer.0, 20);
//! assert_eq!(report.summaries[1].ok, 10, "r_and_t_mod is ok on every frame of the shipped hallway");
//! ```

// By role: the estimators of chapters 2-3 and the geometry under them; the
// model and what a pose sees of it; a frame's vocabulary (its problem, its
// prediction, its result); the image front end; model extension (chapter
// 4); the pipeline that runs them over a sequence; reading and writing
// files (`io`); what watches a run (`output`: the recording, progress,
// batches); and the research code behind the thesis' tables.
pub mod error;
pub mod estimators;
pub mod extension;
pub mod frame;
pub mod frontend;
pub mod geometry;
pub mod io;
pub mod model;
pub mod numeric;
pub mod output;
pub mod pipeline;
pub mod research;

pub use error::{Error, Result};
