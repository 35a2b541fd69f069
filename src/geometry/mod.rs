//! Two-view geometry on the CPU in f64: solvers, RANSAC, epipoles, bitangents. No GPU types.
//!
//! Convention everywhere: `x_desiredᵀ · F · x_current = 0`, `x_desired ∝ H · x_current`,
//! pixels with (0, 0) at the centre of the top-left pixel.

pub mod bitangent;
pub mod calibration;
pub mod camera;
pub mod degeneracy;
pub mod distances;
pub mod distortion;
pub mod epipole;
pub mod essential;
pub mod five_point;
pub mod fundamental;
pub mod gold_standard;
pub mod homography;
pub mod linalg;
pub mod normalize;
pub mod ransac;
pub mod refine;
pub mod report;
pub mod rng;
pub mod scorer;
pub mod synthetic;
pub mod two_view;
pub mod validate;

pub use camera::PinholeCamera;
pub use distortion::{CalibratedCamera, Distortion};
pub use essential::{estimate_essential, recover_pose, EssentialFit, RelativePose};
pub use ransac::{
    estimate, estimate_fundamental, estimate_homography, Degeneracy, RansacConfig, Timings, TwoView,
};
pub use scorer::{
    CpuScorer, HypothesisScore, HypothesisScorer, ModelKind, PreparedCorrespondences,
};
