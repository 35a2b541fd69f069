//! Integration tests of the two-view geometry layer: solvers, RANSAC, degeneracy, uncertainty.
//!
//! One test binary per layer (issue 12): each former `tests/<name>.rs` is a module here, so
//! its tests are `<name>::<test>` (`cargo test --test geometry <name>::` runs one file's).

#[path = "../common/mod.rs"]
mod common;

mod geometry_bad_input;
mod geometry_bitangent;
mod geometry_calibrated;
mod geometry_degeneracy;
#[cfg(feature = "gpu")]
mod geometry_motorcycle;
mod geometry_ransac;
mod geometry_solvers;
mod geometry_uncertainty;
mod layers;
