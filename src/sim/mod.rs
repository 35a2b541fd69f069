//! Simulation: robots, cameras and scenes that close the loop, and recorded runs.
//!
//! Frames: everything is expressed in the goal camera's frame, x right, y down, z forward (the
//! scene lies at z > 0). A planar base moves in the x–z plane; heading 0 means the optical axis
//! is parallel to the goal's, and a positive heading turns the optical axis toward +x.

pub mod holonomic;
pub mod landmark_leds;
pub mod landmark_pixels;
pub mod landmark_run;
/// Moved to the crate root (the overlay pictures write through it without the simulator).
pub use crate::outputs;
pub mod pixel_loop;
pub mod pixel_pictures;
pub mod pixel_scenarios;
pub mod plot;
pub mod pose;
pub mod projection;
pub mod recorder;
pub mod rng;
pub mod runner;
pub mod scenario;
pub mod scene;
pub mod unicycle;
// Manipulator scenarios (issue 5).
pub mod binocular_pixels;
pub mod binocular_run;
pub mod cartesian;
pub mod clutter;
pub mod free_camera;
pub mod manip_pictures;
pub mod manip_scenarios;
pub mod pair_fundamental;
pub mod posterior_plot;
pub mod search_pixels;
pub mod search_run;
pub mod stereo_rig;
