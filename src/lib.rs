//! episervo: visual servoing driven by epipolar geometry.
//!
//! See `docs/architecture.md` for how the modules fit together.

// `!(x > 0.0)` is the idiom this crate uses to reject NaN together with out-of-range values;
// rewriting it with `partial_cmp` would hide that intent rather than show it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod benchdata;
pub mod control;
pub mod error;
pub mod geometry;
pub mod gpu;
pub mod groundtruth;
pub mod imageio;
pub mod overlay;
pub mod pipeline;
pub mod render;
pub mod sim;
pub mod vision;

pub use error::{Error, Result};
