//! Offscreen rendering of textured quads, for closed-loop simulation with real images.
//!
//! A scene is a list of parallelograms with a procedural, seeded grey texture
//! ([`scene::texture_grey`]); a [`RenderCamera`] is a posed pinhole camera. Two renderers give
//! the same frame bit for bit: [`render_cpu`] (the reference) and `GpuRenderer` (feature `gpu`)
//! (shaders/render.wgsl, one invocation per packed 4-pixel word, no atomics).
//!
//! Semantics, shared by both:
//! - The host derives per quad, in f64, three functions affine in the sample position (x, y):
//!   the inverse depth q, and A_u = cells_u·a·q, A_v = cells_v·b·q with (a, b) the quad
//!   coordinates of the ray's hit (`prepare` has the derivation), and rounds them to f32 once.
//! - Per sample, in f32 with a fixed order and no fused multiply-add: q = (q0·x + q1·y) + q2
//!   (likewise A_u, A_v). A hit needs 0 < q ≤ 1/near (near = 0.05 m), 0 ≤ A_u < cells_u·q and
//!   0 ≤ A_v < cells_v·q. The visible surface is the hit with the largest q, ties to the lowest
//!   quad index; no hit shows the background.
//! - The texture cell is the k with fl(k·q) ≤ A_u < fl((k+1)·q): a quotient estimate corrected
//!   by comparisons of correctly rounded products, so the division's precision (2.5 ulp on
//!   Vulkan) cannot change it.
//! - S×S samples per pixel at x + (i + 0.5)/S − 0.5 (offsets rounded to f32 on the host); the
//!   pixel is the rounded integer mean. Optional noise is integer-only and a pure function of
//!   (noise seed, pixel index).
//! - Per-quad screen boxes (host, f64, conservative) let both skip quads per pixel; a quad
//!   crossing the near plane gets the box of its clipped polygon.

mod camera;
mod cpu;
#[cfg(feature = "gpu")]
pub(crate) mod gpu;
pub(crate) mod prepare;
pub mod scene;

pub use camera::{RenderCamera, MAX_IMAGE_SIDE};
pub use cpu::{render_cpu, render_cpu_depth};
#[cfg(feature = "gpu")]
pub use gpu::{output_words, unpack_words, GpuRenderer};
pub use prepare::NEAR_M;
pub use scene::{RenderScene, Texture, TexturedQuad, MAX_CELLS, MAX_QUADS};

use crate::{Error, Result};

/// Largest noise sigma, in grey levels.
pub const MAX_NOISE_SIGMA: f64 = 16.0;

/// How a frame is sampled and degraded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// S: S×S samples per pixel, 1..=4.
    pub supersample: u32,
    /// Standard deviation of the added noise in grey levels, 0..=16 (0: none). Applied in
    /// 1/256 steps.
    pub noise_sigma: f64,
    /// Noise seed: the same seed gives the same noise.
    pub noise_seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            supersample: 2,
            noise_sigma: 0.0,
            noise_seed: 0,
        }
    }
}

impl RenderOptions {
    /// Checks `supersample` (1..=4) and `noise_sigma` (0..=[`MAX_NOISE_SIGMA`]);
    /// `Error::InvalidInput` otherwise.
    pub fn validate(&self) -> Result<()> {
        if !(1..=4).contains(&self.supersample) {
            return Err(Error::InvalidInput(format!(
                "supersample must be in 1..=4, got {}",
                self.supersample
            )));
        }
        if !(self.noise_sigma >= 0.0 && self.noise_sigma <= MAX_NOISE_SIGMA) {
            return Err(Error::InvalidInput(format!(
                "noise sigma must be in 0..={MAX_NOISE_SIGMA} grey levels, got {}",
                self.noise_sigma
            )));
        }
        Ok(())
    }
}
