//! The CPU reference renderer. Each step (visible surface, cell index, texture, noise, mean)
//! has a twin in shaders/render.wgsl; f32 products and sums are separate operations (Rust
//! never contracts them into fused multiply-adds), which the shader matches with its `exact`
//! products.

use image::GrayImage;
use rayon::prelude::*;

use super::camera::RenderCamera;
use super::prepare::{prepare, FrameParams, QuadRecord, MAX_INVERSE_DEPTH};
use super::scene::{mix32, texture_grey, RenderScene};
use super::RenderOptions;
use crate::Result;

/// The surface a sample sees: quad index, inverse depth, A_u, A_v.
type Hit = (usize, f32, f32, f32);

/// The visible hit of the sample at (x, y) among `candidates` (indices into `quads`, in
/// increasing order: the quads whose box holds the sample's pixel): the largest q, ties to the
/// lowest index.
#[inline]
fn visible(quads: &[QuadRecord], candidates: &[u32], x: f32, y: f32) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let mut best_q = 0.0f32;
    for &i in candidates {
        let r = &quads[i as usize];
        let q = (r.q[0] * x + r.q[1] * y) + r.q[2];
        // best_q ≥ 0, so this also asks q > 0 (in front); a q not above best_q cannot win.
        if !(q > best_q && q <= MAX_INVERSE_DEPTH) {
            continue;
        }
        let au = (r.u[0] * x + r.u[1] * y) + r.u[2];
        let av = (r.v[0] * x + r.v[1] * y) + r.v[2];
        if au >= 0.0 && au < r.q[3] * q && av >= 0.0 && av < r.u[3] * q {
            best = Some((i as usize, q, au, av));
            best_q = q;
        }
    }
    best
}

/// Indices of the quads whose box spans row `py`. The kernel tests each quad's box per sample;
/// the reference narrows the list once per row and once per pixel, which tests the same quads
/// in the same order, only faster.
fn row_candidates(quads: &[QuadRecord], py: u32, out: &mut Vec<u32>) {
    out.clear();
    out.extend((0..quads.len() as u32).filter(|&i| {
        let b = quads[i as usize].bbox;
        b[1] <= py && py <= b[3]
    }));
}

/// Those of `row` whose box holds column `px`.
fn pixel_candidates(quads: &[QuadRecord], row: &[u32], px: u32, out: &mut Vec<u32>) {
    out.clear();
    out.extend(row.iter().copied().filter(|&i| {
        let b = quads[i as usize].bbox;
        b[0] <= px && px <= b[2]
    }));
}

/// The cell k with fl(k·q) ≤ a < fl((k+1)·q), given 0 ≤ a < fl(cells·q). The quotient
/// estimate is within ±1 of k whatever the division's precision (cells ≤ 65 536), and the
/// correction uses only correctly rounded products and comparisons.
#[inline]
fn cell_index(a: f32, q: f32, cells: u32) -> u32 {
    let k = (a / q).floor().clamp(0.0, (cells - 1) as f32) as u32;
    if a < k as f32 * q {
        k - 1
    } else if a >= (k + 1) as f32 * q {
        k + 1
    } else {
        k
    }
}

#[inline]
fn sample_grey(quads: &[QuadRecord], candidates: &[u32], background: u32, x: f32, y: f32) -> u32 {
    match visible(quads, candidates, x, y) {
        None => background,
        Some((i, q, au, av)) => {
            let r = &quads[i];
            let ku = cell_index(au, q, r.tex[0]);
            let kv = cell_index(av, q, r.tex[1]);
            texture_grey(r.tex[2], ku, kv) as u32
        }
    }
}

/// Approximately N(0, σ²) noise in whole grey levels, a pure function of (seed, pixel index):
/// the sum of 12 hashed 16-bit uniforms minus its mean has σ ≈ 2^16, times σ in 1/256 levels,
/// rounded (half up) from 1/2^24 levels. |sum − mean| · σ_q < 393 211 · 4096 < 2^31.
#[inline]
fn noise_offset(seed_lo: u32, seed_hi: u32, index: u32, sigma_q: u32) -> i32 {
    let mut sum = 0u32;
    for k in 0..6u32 {
        let h = mix32(seed_lo.wrapping_add(k.wrapping_mul(0x9e37_79b9)));
        let h = mix32(mix32(h ^ seed_hi) ^ index);
        sum += (h & 0xffff) + (h >> 16);
    }
    let centred = sum as i32 - 393_210;
    (centred * sigma_q as i32 + (1 << 23)) >> 24
}

/// Final grey of pixel (px, py), whose box-holding quads are `candidates`: rounded mean of
/// the S×S samples, plus noise, clamped.
#[inline]
fn shade(quads: &[QuadRecord], candidates: &[u32], p: &FrameParams, px: u32, py: u32) -> u8 {
    let s = p.samples;
    let mut sum = 0u32;
    for j in 0..s as usize {
        let y = py as f32 + p.offsets[j];
        for i in 0..s as usize {
            let x = px as f32 + p.offsets[i];
            sum += sample_grey(quads, candidates, p.background, x, y);
        }
    }
    let n = s * s;
    let mean = (sum + n / 2) / n;
    if p.sigma_q == 0 {
        return mean as u8;
    }
    let index = py * p.width + px;
    let noisy = mean as i32 + noise_offset(p.noise_lo, p.noise_hi, index, p.sigma_q);
    noisy.clamp(0, 255) as u8
}

/// Render `scene` seen by `camera` on the CPU (rows in parallel). Bit for bit what
/// [`super::GpuRenderer`] produces.
pub fn render_cpu(
    scene: &RenderScene,
    camera: &RenderCamera,
    options: &RenderOptions,
) -> Result<GrayImage> {
    let prep = prepare(scene, camera, options)?;
    let p = prep.params;
    let mut pixels = vec![0u8; p.width as usize * p.height as usize];
    pixels
        .par_chunks_mut(p.width as usize)
        .enumerate()
        .for_each_init(
            || (Vec::new(), Vec::new()),
            |(row_quads, pixel_quads), (py, row)| {
                row_candidates(&prep.quads, py as u32, row_quads);
                for (px, out) in row.iter_mut().enumerate() {
                    pixel_candidates(&prep.quads, row_quads, px as u32, pixel_quads);
                    *out = shade(&prep.quads, pixel_quads, &p, px as u32, py as u32);
                }
            },
        );
    Ok(GrayImage::from_raw(p.width, p.height, pixels).expect("buffer matches the image size"))
}

/// Per pixel (row-major) the depth along the optical axis of the surface seen at the pixel
/// centre, 1/q in f32, or `f32::INFINITY` where only background is seen: ground truth for
/// correspondence checks (see [`RenderCamera::unproject`]).
pub fn render_cpu_depth(scene: &RenderScene, camera: &RenderCamera) -> Result<Vec<f32>> {
    let prep = prepare(scene, camera, &RenderOptions::default())?;
    let (w, h) = (prep.params.width as usize, prep.params.height as usize);
    let mut depth = vec![f32::INFINITY; w * h];
    depth.par_chunks_mut(w).enumerate().for_each_init(
        || (Vec::new(), Vec::new()),
        |(row_quads, pixel_quads), (py, row)| {
            let py = py as u32;
            row_candidates(&prep.quads, py, row_quads);
            for (px, out) in row.iter_mut().enumerate() {
                let px = px as u32;
                pixel_candidates(&prep.quads, row_quads, px, pixel_quads);
                if let Some((_, q, _, _)) = visible(&prep.quads, pixel_quads, px as f32, py as f32)
                {
                    *out = 1.0 / q;
                }
            }
        },
    );
    Ok(depth)
}
