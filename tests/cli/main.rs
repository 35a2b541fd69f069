//! Integration tests of the `episervo` binary, run as a user runs it.
//!
//! One test binary per layer (issue 12): each former `tests/<name>.rs` is a module here, so
//! its tests are `<name>::<test>` (`cargo test --test cli <name>::` runs one file's).
//! Built with the `cli` feature only (`required-features` in Cargo.toml).

#[path = "../common/mod.rs"]
mod common;

mod cli_frontend;
mod geometry_cli;
mod hostile;
