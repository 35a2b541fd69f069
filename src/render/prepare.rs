//! Host-side set-up shared by both renderers: per-quad f32 plane functions and screen boxes,
//! and the frame's parameters. Both sides read the very same records, so any rounding here is
//! shared and cannot break their agreement.
//!
//! Derivation. With R, C the camera pose and K the intrinsics, a pixel (x, y) has the ray
//! d(x, y) = (x − cx)/fx, (y − cy)/fy, 1), affine in (x, y); its points are t·d at depth t. In
//! the camera frame the quad is O + a·U + b·V with unit normal n. The ray meets the plane at
//! t = (n·O)/(n·d), so the inverse depth q = (n·d)/(n·O) is affine in (x, y). The hit
//! w = t·d − O lies in the plane; a = ((V × n)·w)/|U × V| and b = ((n × U)·w)/|U × V|, so
//! a·q = m_u·(d − q·O) with m_u = (V × n)/|U × V| (likewise b·q with m_v = (n × U)/|U × V|),
//! again affine in (x, y) because d and q are. The kernel then needs no division per quad:
//! the hit test compares A_u = cells_u·a·q with cells_u·q.

use super::camera::RenderCamera;
use super::scene::{add, cross, dot, norm, scale, RenderScene, TexturedQuad};
use super::RenderOptions;
use crate::Result;

/// Nearest visible depth (metres): a hit needs q ≤ 1/NEAR_M.
pub const NEAR_M: f64 = 0.05;
/// 1/NEAR_M, exactly representable.
pub(crate) const MAX_INVERSE_DEPTH: f32 = 20.0;
/// Pixels added around each projected quad (covers the half-pixel sample spread and the f32
/// evaluation of the plane functions).
const BOX_MARGIN_PX: f64 = 2.0;
/// Quads are clipped at this depth for their screen box, a little nearer than `NEAR_M`, so
/// that f32 rounding of q near the near plane cannot produce a hit outside the box.
const BOX_CLIP_DEPTH_M: f64 = 0.9 * NEAR_M;
/// Planes within this distance (metres) of the camera centre are seen edge-on: skipped.
const EDGE_ON_M: f64 = 1e-7;

/// One quad as both renderers read it (mirrors `RenderQuad` in shaders/render.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct QuadRecord {
    /// q = (q0·x + q1·y) + q2; q3 = cells_u as f32.
    pub q: [f32; 4],
    /// A_u = (u0·x + u1·y) + u2; u3 = cells_v as f32.
    pub u: [f32; 4],
    /// A_v = (v0·x + v1·y) + v2; v3 unused.
    pub v: [f32; 4],
    /// cells_u, cells_v, texture seed, unused.
    pub tex: [u32; 4],
    /// Inclusive pixel box x0, y0, x1, y1 outside which the quad is not tested.
    pub bbox: [u32; 4],
}

/// The frame's uniforms (mirrors `RenderParams` in shaders/render.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct FrameParams {
    pub width: u32,
    pub height: u32,
    pub quad_count: u32,
    /// S: S×S samples per pixel.
    pub samples: u32,
    /// Always 0; see `exact` in the shader.
    pub zero: u32,
    pub background: u32,
    /// Noise sigma in 1/256 grey levels (0: no noise).
    pub sigma_q: u32,
    pub noise_lo: u32,
    pub noise_hi: u32,
    /// ceil(width·height/4), the packed output words.
    pub words: u32,
    pub pad: [u32; 2],
    /// Sample offsets (i + 0.5)/S − 0.5 for i < S, rounded to f32 here once.
    pub offsets: [f32; 4],
}

/// Everything one frame needs.
#[derive(Clone, Debug)]
pub(crate) struct Prepared {
    pub quads: Vec<QuadRecord>,
    pub params: FrameParams,
}

/// f64 → f32 with values too small to matter flushed to zero, so no product or sum in the
/// kernel can be subnormal (which GPUs may flush and CPUs do not).
fn to_f32(v: f64) -> f32 {
    let f = v as f32;
    if f.abs() < 1e-20 {
        0.0
    } else {
        f
    }
}

/// Validate the inputs and build the frame.
pub(crate) fn prepare(
    scene: &RenderScene,
    camera: &RenderCamera,
    options: &RenderOptions,
) -> Result<Prepared> {
    scene.validate()?;
    camera.validate()?;
    options.validate()?;
    let k = &camera.intrinsics;
    let quads: Vec<QuadRecord> = scene
        .quads
        .iter()
        .filter_map(|q| quad_record(q, camera))
        .collect();
    let s = options.supersample;
    let mut offsets = [0.0f32; 4];
    for (i, o) in offsets.iter_mut().enumerate().take(s as usize) {
        *o = ((i as f64 + 0.5) / s as f64 - 0.5) as f32;
    }
    let seed = options.noise_seed;
    let params = FrameParams {
        width: k.width,
        height: k.height,
        quad_count: quads.len() as u32,
        samples: s,
        zero: 0,
        background: scene.background as u32,
        sigma_q: (options.noise_sigma * 256.0).round() as u32,
        noise_lo: seed as u32,
        noise_hi: (seed >> 32) as u32,
        words: (k.width as u64 * k.height as u64).div_ceil(4) as u32,
        pad: [0; 2],
        offsets,
    };
    Ok(Prepared { quads, params })
}

/// The record of one quad, or `None` when it cannot be visible (edge-on, wholly nearer than
/// the near plane, or off screen).
fn quad_record(quad: &TexturedQuad, camera: &RenderCamera) -> Option<QuadRecord> {
    let k = &camera.intrinsics;
    let r = &camera.rotation_camera_from_world;
    let rot = |v: [f64; 3]| [dot(r[0], v), dot(r[1], v), dot(r[2], v)];
    let o = camera.camera_from_world(quad.origin);
    let u = rot(quad.edge_u);
    let v = rot(quad.edge_v);
    let uv = cross(u, v);
    let area = norm(uv);
    let n = scale(uv, 1.0 / area);
    let plane_distance = dot(n, o);
    if !(plane_distance.abs() > EDGE_ON_M) {
        return None;
    }
    let bbox = screen_box(camera, [o, add(o, u), add(add(o, u), v), add(o, v)])?;
    // d(x, y) = dx·x + dy·y + d0.
    let dx = [1.0 / k.fx, 0.0, 0.0];
    let dy = [0.0, 1.0 / k.fy, 0.0];
    let d0 = [-k.cx / k.fx, -k.cy / k.fy, 1.0];
    let qa = dot(n, dx) / plane_distance;
    let qb = dot(n, dy) / plane_distance;
    let qc = dot(n, d0) / plane_distance;
    let m_u = scale(cross(v, n), 1.0 / area);
    let m_v = scale(cross(n, u), 1.0 / area);
    let (cu, cv) = (quad.texture.cells_u as f64, quad.texture.cells_v as f64);
    let affine = |m: [f64; 3], cells: f64| {
        let mo = dot(m, o);
        [
            to_f32(cells * (dot(m, dx) - qa * mo)),
            to_f32(cells * (dot(m, dy) - qb * mo)),
            to_f32(cells * (dot(m, d0) - qc * mo)),
        ]
    };
    let [u0, u1, u2] = affine(m_u, cu);
    let [v0, v1, v2] = affine(m_v, cv);
    let record = QuadRecord {
        q: [to_f32(qa), to_f32(qb), to_f32(qc), cu as f32],
        u: [u0, u1, u2, cv as f32],
        v: [v0, v1, v2, 0.0],
        tex: [
            quad.texture.cells_u,
            quad.texture.cells_v,
            quad.texture.seed,
            0,
        ],
        bbox,
    };
    let finite = record.q.iter().chain(&record.u).chain(&record.v);
    finite.clone().all(|c| c.is_finite()).then_some(record)
}

/// Inclusive pixel box of the quad's corners (camera frame) clipped at `BOX_CLIP_DEPTH_M`,
/// grown by `BOX_MARGIN_PX` and cut to the image; `None` when nothing is left.
fn screen_box(camera: &RenderCamera, corners: [[f64; 3]; 4]) -> Option<[u32; 4]> {
    let k = &camera.intrinsics;
    // Sutherland–Hodgman against z ≥ BOX_CLIP_DEPTH_M: the quad is convex, so the projection
    // of the clipped polygon's vertices bounds everything the renderer can hit.
    let mut clipped: Vec<[f64; 3]> = Vec::with_capacity(8);
    for i in 0..4 {
        let a = corners[i];
        let b = corners[(i + 1) % 4];
        let (ina, inb) = (a[2] >= BOX_CLIP_DEPTH_M, b[2] >= BOX_CLIP_DEPTH_M);
        if ina {
            clipped.push(a);
        }
        if ina != inb {
            let t = (BOX_CLIP_DEPTH_M - a[2]) / (b[2] - a[2]);
            clipped.push([
                a[0] + t * (b[0] - a[0]),
                a[1] + t * (b[1] - a[1]),
                BOX_CLIP_DEPTH_M,
            ]);
        }
    }
    if clipped.is_empty() {
        return None;
    }
    let (mut x_min, mut x_max) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut y_min, mut y_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in &clipped {
        let x = k.fx * p[0] / p[2] + k.cx;
        let y = k.fy * p[1] / p[2] + k.cy;
        x_min = x_min.min(x);
        x_max = x_max.max(x);
        y_min = y_min.min(y);
        y_max = y_max.max(y);
    }
    let (w, h) = (k.width as f64, k.height as f64);
    let x0 = (x_min - BOX_MARGIN_PX).floor().max(0.0);
    let y0 = (y_min - BOX_MARGIN_PX).floor().max(0.0);
    let x1 = (x_max + BOX_MARGIN_PX).ceil().min(w - 1.0);
    let y1 = (y_max + BOX_MARGIN_PX).ceil().min(h - 1.0);
    // NaN (from a degenerate clip) fails these comparisons too.
    if !(x0 <= x1 && y0 <= y1) {
        return None;
    }
    Some([x0 as u32, y0 as u32, x1 as u32, y1 as u32])
}
