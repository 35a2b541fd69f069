//! episervo: visual servoing driven by epipolar geometry.
//!
//! See `docs/architecture.md` for how the modules fit together.
//!
//! Cargo features (all on by default): `gpu` (wgpu: the GPU front end, the GPU hypothesis
//! scorer, the GPU renderer, adapter selection), `sim` (the simulator and its plots; needs
//! `gpu`) and `cli` (the `episervo` binary). Without them the crate builds the geometry, the
//! control laws, the pipeline and the CPU front end and renderer.

// `!(x > 0.0)` is the idiom this crate uses to reject NaN together with out-of-range values;
// rewriting it with `partial_cmp` would hide that intent rather than show it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![warn(missing_docs)]

pub mod benchdata;
pub mod control;
pub mod error;
pub mod geometry;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod groundtruth;
pub mod imageio;
pub mod outputs;
pub mod overlay;
pub mod pipeline;
pub mod render;
#[cfg(feature = "sim")]
pub mod sim;
pub mod vision;

#[cfg(all(test, feature = "gpu"))]
mod shader_tests;

pub use error::{Error, Result};

/// The README's code blocks, compiled as doctests so that the library snippets stay true.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
