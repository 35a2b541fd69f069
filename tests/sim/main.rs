//! Integration tests of the simulator: both sensing modes, manipulators, outputs, plots.
//!
//! One test binary per layer (issue 12): each former `tests/<name>.rs` is a module here, so
//! its tests are `<name>::<test>` (`cargo test --test sim <name>::` runs one file's).
//! Built with the `sim` feature only (`required-features` in Cargo.toml).

#[path = "../common/mod.rs"]
mod common;

mod manip_binocular;
mod manip_outputs;
mod manip_search;
mod pixel_binocular;
mod pixel_landmark;
mod pixel_mobile;
mod pixel_search;
mod sim_plot;
mod sim_runner;
