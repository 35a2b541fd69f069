//! Integration tests of the GPU layers: front end, GPU scorer, renderer and shaders.
//!
//! One test binary per layer (issue 12): each former `tests/<name>.rs` is a module here, so
//! its tests are `<name>::<test>` (`cargo test --test vision <name>::` runs one file's).

#[path = "../common/mod.rs"]
mod common;

mod frontend;
mod frontend_desired;
mod render;
mod scorer_gpu;
mod shaders;
mod vision_describe;
mod vision_detect;
