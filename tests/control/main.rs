//! Integration tests of the control laws, each closed through the simulator.
//!
//! One test binary per layer (issue 12): each former `tests/<name>.rs` is a module here, so
//! its tests are `<name>::<test>` (`cargo test --test control <name>::` runs one file's).
//! Built with the `sim` feature only (`required-features` in Cargo.toml).

#[path = "../common/mod.rs"]
mod common;

mod control_auto_epipolar;
mod control_landmark;
mod control_nonholonomic_epipole;
