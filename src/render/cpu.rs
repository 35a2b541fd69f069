//! The CPU reference renderer. Each step (visible surface, cell index, texture, noise, mean)
//! has a twin in shaders/render.wgsl; f32 products and sums are separate operations (Rust
//! never contracts them into fused multiply-adds), which the shader matches with its `exact`
//! products.
//!
//! The frame is worked in tiles of `TILE`×`TILE` pixels, a tile in sample rows (the S samples
//! of each of its pixels at one sample row y). What makes it fast changes no result:
//! - Per tile, a conservative f64 bound of each candidate's f32 plane functions over the
//!   tile's samples drops the quads that cannot win anywhere in it: those never hit there,
//!   and those whose q stays below the q of a quad hit at every sample of the tile (the
//!   visible surface is the hit of largest q, so such a quad never is). The others are tested
//!   as the kernel tests all, in increasing index order and with its per-pixel box test;
//!   where only the quad hit everywhere is left, its hits need no test (debug builds test
//!   them anyway and compare).
//! - The per-sample formulas are the kernel's, operation for operation, evaluated four
//!   samples at a time (SSE2 on x86-64: the same IEEE operations on each lane) and branch-free
//!   across a sample row; the products that do not depend on x (q1·y, ...) are taken once per
//!   sample row, which is the same rounded product.
//! - The texture cell is the unique k with fl(k·q) ≤ a < fl((k+1)·q); any estimate within ±1
//!   of it, corrected as `cell_index` does, lands on it, so the vector code estimates with one
//!   reciprocal per sample for both coordinates.
//! - Texture greys and noise take their seed-only hashes from per-frame tables, and a sample
//!   that sees the cell of the previous sample reuses its grey.

use image::GrayImage;
use rayon::prelude::*;

use super::camera::RenderCamera;
use super::prepare::{prepare, FrameParams, QuadRecord, MAX_INVERSE_DEPTH};
use super::scene::{mix32, texture_grey, RenderScene, TEXTURE_GREY_MAX, TEXTURE_GREY_MIN};
use super::RenderOptions;
use crate::Result;

/// Tile side in pixels.
const TILE: usize = 8;
/// Samples in one sample row of a tile: TILE pixels × at most 4 samples.
const LANES: usize = TILE * 4;
/// Quad index of "no hit".
const NO_HIT: u32 = u32::MAX;
/// Relative bound, generous, on the f32 evaluation error of one plane function (three
/// roundings of at most 2^-24 of the sum of the terms' magnitudes each).
const REL_ERROR: f64 = 1.0 / (1u64 << 20) as f64;
/// Absolute slack for underflow in the bounds.
const ABS_ERROR: f64 = 1e-30;
/// Bounds are trusted only while the terms of a plane function sum to at most this in
/// magnitude, far from f32 overflow (an infinite or NaN evaluation escapes any bound).
const BOUND_LIMIT: f64 = 1e30;

/// The cell k with fl(k·q) ≤ a < fl((k+1)·q), given 0 ≤ a < fl(cells·q). The quotient
/// estimate is within ±1 of k whatever the division's precision (cells ≤ 65 536), and the
/// correction uses only correctly rounded products and comparisons. Since fl(k·q) does not
/// decrease with k, that k is unique: any k that passes the test is the answer.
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

/// The seed-only first hash of `scene::cell_hash` for each of the three scales.
fn texture_prefix(seed: u32) -> [u32; 3] {
    [0u32, 1, 2]
        .map(|scale| mix32(seed ^ scale.wrapping_mul(0x9e37_79b9).wrapping_add(0x632b_e5ab)))
}

/// The index-free part of `noise_offset`'s hashes, per k.
fn noise_prefix(seed_lo: u32, seed_hi: u32) -> [u32; 6] {
    std::array::from_fn(|k| {
        mix32(mix32(seed_lo.wrapping_add((k as u32).wrapping_mul(0x9e37_79b9))) ^ seed_hi)
    })
}

/// Approximately N(0, σ²) noise in whole grey levels, a pure function of (seed, pixel index):
/// the sum of 12 hashed 16-bit uniforms minus its mean has σ ≈ 2^16, times σ in 1/256 levels,
/// rounded (half up) from 1/2^24 levels. |sum − mean| · σ_q < 393 211 · 4096 < 2^31. `prefix`
/// is `noise_prefix` of the seed.
#[inline]
fn noise_offset(prefix: &[u32; 6], index: u32, sigma_q: u32) -> i32 {
    let mut sum = 0u32;
    for &h0 in prefix {
        let h = mix32(h0 ^ index);
        sum += (h & 0xffff) + (h >> 16);
    }
    let centred = sum as i32 - 393_210;
    (centred * sigma_q as i32 + (1 << 23)) >> 24
}

/// Range of an affine function over a box, in f64: (lowest, highest, bound on the difference
/// between its f32 evaluation `(c0·x + c1·y) + c2` and its exact value in the box, whether
/// that bound holds: no f32 overflow).
#[derive(Clone, Copy)]
struct Range {
    lo: f64,
    hi: f64,
    err: f64,
    sound: bool,
}

/// The box of a tile's sample positions (f32 sample coordinates, as f64).
#[derive(Clone, Copy)]
struct SampleBox {
    x: [f64; 2],
    y: [f64; 2],
    /// Largest |x| and |y|.
    ax: f64,
    ay: f64,
}

impl SampleBox {
    fn range(&self, c: [f64; 3]) -> Range {
        let (x0, x1) = (c[0] * self.x[0], c[0] * self.x[1]);
        let (y0, y1) = (c[1] * self.y[0], c[1] * self.y[1]);
        let terms = c[0].abs() * self.ax + c[1].abs() * self.ay + c[2].abs();
        Range {
            lo: c[2] + x0.min(x1) + y0.min(y1),
            hi: c[2] + x0.max(x1) + y0.max(y1),
            err: REL_ERROR * terms + ABS_ERROR,
            sound: terms <= BOUND_LIMIT,
        }
    }
}

/// One quad as the tiles use it: the record's coefficients and box, and f64 copies for the
/// bounds.
#[derive(Clone, Copy)]
struct Quad {
    q: [f32; 4],
    u: [f32; 4],
    v: [f32; 3],
    /// Box as i32 (columns) and u32 (rows).
    bx: [i32; 2],
    by: [u32; 2],
    /// Quad index.
    index: u32,
    q64: [f64; 3],
    u64: [f64; 3],
    v64: [f64; 3],
    /// cells_u·q − A_u and cells_v·q − A_v, positive inside.
    gu64: [f64; 3],
    gv64: [f64; 3],
    /// cells_u, cells_v as f64.
    cells64: [f64; 2],
    /// cells_u, cells_v.
    tex_cells: [u32; 2],
}

impl Quad {
    fn new(index: usize, r: &QuadRecord) -> Self {
        let f = |c: &[f32]| [c[0] as f64, c[1] as f64, c[2] as f64];
        let (q64, u64, v64) = (f(&r.q), f(&r.u), f(&r.v));
        let cells64 = [r.q[3] as f64, r.u[3] as f64];
        // cells·q_k is exact in f64 (16 × 24 bits).
        let g = |a: [f64; 3], cells: f64| std::array::from_fn(|k| cells * q64[k] - a[k]);
        Self {
            q: r.q,
            u: r.u,
            v: [r.v[0], r.v[1], r.v[2]],
            bx: [r.bbox[0] as i32, r.bbox[2] as i32],
            by: [r.bbox[1], r.bbox[3]],
            index: index as u32,
            q64,
            u64,
            v64,
            gu64: g(u64, cells64[0]),
            gv64: g(v64, cells64[1]),
            cells64,
            tex_cells: [r.tex[0], r.tex[1]],
        }
    }
}

/// What a tile's bounds say of one quad.
enum Cover {
    /// Not hit at any sample of the tile.
    Never,
    /// Maybe hit; q below `hi` everywhere.
    Some { hi: f64 },
    /// Hit at every sample of the tile (tested there: its box holds the tile), with q above
    /// `lo` and below `hi`.
    All { lo: f64, hi: f64 },
}

/// The bounds of `quad` over the samples `b`; `box_holds_tile`: its pixel box holds every
/// pixel of the tile. The kernel's f32 q, A_u, A_v are within `err` of the exact affine values
/// (`REL_ERROR`), and fl(cells·q) − A_u within the errors of A_u and of cells·q plus the
/// product's rounding of cells·q − A_u: so `Never` and `All` are certain.
fn cover(quad: &Quad, b: &SampleBox, box_holds_tile: bool) -> Cover {
    let q = b.range(quad.q64);
    let u = b.range(quad.u64);
    let v = b.range(quad.v64);
    if !(q.sound && u.sound && v.sound) {
        return Cover::Some { hi: f64::INFINITY };
    }
    let q_abs = q.lo.abs().max(q.hi.abs()) + q.err;
    let g_err = |a: &Range, cells: f64| a.err + cells * (q.err + REL_ERROR * q_abs);
    let gu = b.range(quad.gu64);
    let gv = b.range(quad.gv64);
    let (gu_err, gv_err) = (g_err(&u, quad.cells64[0]), g_err(&v, quad.cells64[1]));
    let (q_lo, q_hi) = (q.lo - q.err, q.hi + q.err);
    // A hit needs 0 < q ≤ MAX, 0 ≤ A_u < fl(cells_u·q), 0 ≤ A_v < fl(cells_v·q).
    let max = MAX_INVERSE_DEPTH as f64;
    if q_hi <= 0.0
        || q_lo > max
        || u.hi + u.err < 0.0
        || v.hi + v.err < 0.0
        || gu.hi + gu_err <= 0.0
        || gv.hi + gv_err <= 0.0
    {
        return Cover::Never;
    }
    let all = box_holds_tile
        && q_lo > 0.0
        && q_hi <= max
        && u.lo - u.err >= 0.0
        && v.lo - v.err >= 0.0
        && gu.lo - gu_err > 0.0
        && gv.lo - gv_err > 0.0;
    if all {
        Cover::All { lo: q_lo, hi: q_hi }
    } else {
        Cover::Some { hi: q_hi }
    }
}

/// What one sample row of a tile sees, per lane (sample): the visible quad (`NO_HIT`: none),
/// its cell (when asked for) as `cell_key`, and its q (and A_u, A_v in debug builds).
struct Hits {
    i: [u32; LANES],
    cell: [u64; LANES],
    q: [f32; LANES],
    u: [f32; LANES],
    v: [f32; LANES],
}

/// Quad index i and texture cell (ku, kv) in one word: i·2^32 + ku·2^16 + kv (cells ≤ 65 536,
/// so ku, kv < 2^16). Lanes without a hit have cell (0, 0).
#[inline]
fn cell_key(i: u32, ku: u32, kv: u32) -> u64 {
    ((i as u64) << 32) | ((ku as u64) << 16) | kv as u64
}

impl Default for Hits {
    fn default() -> Self {
        Self {
            i: [NO_HIT; LANES],
            cell: [cell_key(NO_HIT, 0, 0); LANES],
            q: [0.0; LANES],
            u: [0.0; LANES],
            v: [0.0; LANES],
        }
    }
}

/// Sample positions of a tile's lanes: lane l is sample l % S of pixel column x0 + l / S.
struct Lanes {
    x: [f32; LANES],
    px: [i32; LANES],
}

/// The per-sample formulas over a sample row's lanes, four at a time with SSE2 (every x86-64
/// CPU has it, so calling it is sound): lane by lane the IEEE operations of the scalar code
/// below, with the same results; a candidate's test is a mask instead of a branch.
#[cfg(target_arch = "x86_64")]
mod lanes {
    use std::arch::x86_64::*;

    use super::{Hits, Lanes, Quad, LANES, MAX_INVERSE_DEPTH};

    const V: usize = LANES / 4;

    /// One candidate at one sample row, broadcast: x coefficient, rounded y product and
    /// constant of q, A_u, A_v; cells_u and cells_v as f32; box columns; index.
    pub(super) struct RowQuad {
        q: [__m128; 3],
        u: [__m128; 3],
        v: [__m128; 3],
        cells: [__m128; 2],
        bx: [__m128i; 2],
        index: __m128i,
    }

    pub(super) fn row_quad(c: &Quad, y: f32) -> RowQuad {
        // SAFETY: every x86-64 target has SSE2.
        unsafe { row_quad_sse2(c, y) }
    }

    #[target_feature(enable = "sse2")]
    fn row_quad_sse2(c: &Quad, y: f32) -> RowQuad {
        let f = |a: &[f32]| [_mm_set1_ps(a[0]), _mm_set1_ps(a[1] * y), _mm_set1_ps(a[2])];
        RowQuad {
            q: f(&c.q),
            u: f(&c.u),
            v: f(&c.v),
            cells: [_mm_set1_ps(c.q[3]), _mm_set1_ps(c.u[3])],
            bx: [_mm_set1_epi32(c.bx[0]), _mm_set1_epi32(c.bx[1])],
            index: _mm_set1_epi32(c.index as i32),
        }
    }

    /// (a·x + a_y) + a_0, the products rounded on their own.
    #[inline]
    #[target_feature(enable = "sse2")]
    fn affine(a: &[__m128; 3], x: __m128) -> __m128 {
        _mm_add_ps(_mm_add_ps(_mm_mul_ps(a[0], x), a[1]), a[2])
    }

    #[inline]
    #[target_feature(enable = "sse2")]
    fn select(m: __m128, a: __m128, b: __m128) -> __m128 {
        _mm_or_ps(_mm_and_ps(m, a), _mm_andnot_ps(m, b))
    }

    /// The cells of A_u and A_v at q: `cell_index`'s correction of a quotient estimate, but
    /// estimated as ⌊a·fl(1/q)⌋ (one division for both) and unclamped. That estimate is
    /// within ±1 of the unique k with fl(k·q) ≤ a < fl((k+1)·q) too (two roundings of 2^-24
    /// instead of one; a ≥ 0, so truncation is the floor), and the correction lands on that
    /// k, as from `cell_index`'s estimate.
    #[inline]
    #[target_feature(enable = "sse2")]
    fn cell_pair(au: __m128, av: __m128, q: __m128) -> (__m128i, __m128i) {
        let r = _mm_div_ps(_mm_set1_ps(1.0), q);
        let cell = |a: __m128| {
            let k = _mm_cvttps_epi32(_mm_mul_ps(a, r));
            let kf = _mm_cvtepi32_ps(k);
            let below = _mm_castps_si128(_mm_cmplt_ps(a, _mm_mul_ps(kf, q)));
            let next = _mm_add_ps(kf, _mm_set1_ps(1.0));
            let above = _mm_castps_si128(_mm_cmpge_ps(a, _mm_mul_ps(next, q)));
            _mm_sub_epi32(_mm_add_epi32(k, below), above)
        };
        (cell(au), cell(av))
    }

    /// q, A_u, A_v and index of the visible quads of four lanes.
    type Best = (__m128, __m128, __m128, __m128i);

    /// The hits of the lanes at x (pixel columns px) among `cands` (in index order), from
    /// `best`, as the kernel finds them.
    #[inline]
    #[target_feature(enable = "sse2")]
    fn visible(cands: &[RowQuad], x: __m128, px: __m128i, best: Best) -> Best {
        let (mut bq, mut bu, mut bv, mut bi) = best;
        let zero = _mm_setzero_ps();
        let max = _mm_set1_ps(MAX_INVERSE_DEPTH);
        for c in cands {
            let q = affine(&c.q, x);
            let au = affine(&c.u, x);
            let av = affine(&c.v, x);
            let mut m = _mm_and_ps(_mm_cmpgt_ps(q, bq), _mm_cmple_ps(q, max));
            m = _mm_and_ps(m, _mm_cmpge_ps(au, zero));
            m = _mm_and_ps(m, _mm_cmplt_ps(au, _mm_mul_ps(c.cells[0], q)));
            m = _mm_and_ps(m, _mm_cmpge_ps(av, zero));
            m = _mm_and_ps(m, _mm_cmplt_ps(av, _mm_mul_ps(c.cells[1], q)));
            let outside = _mm_or_si128(_mm_cmpgt_epi32(c.bx[0], px), _mm_cmpgt_epi32(px, c.bx[1]));
            let m = _mm_andnot_ps(_mm_castsi128_ps(outside), m);
            bq = select(m, q, bq);
            bu = select(m, au, bu);
            bv = select(m, av, bv);
            let mi = _mm_castps_si128(m);
            bi = _mm_or_si128(_mm_and_si128(mi, c.index), _mm_andnot_si128(mi, bi));
        }
        (bq, bu, bv, bi)
    }

    /// The visible hits of the first `n` lanes (a multiple of 4) among `cands` (in index
    /// order), with their cells when `cells`. `covered`: `cands` is one quad hit at every
    /// lane, whose hits need no test.
    #[inline]
    pub(super) fn hits(
        cands: &[RowQuad],
        lanes: &Lanes,
        n: usize,
        cells: bool,
        covered: bool,
        out: &mut Hits,
    ) {
        // SAFETY: every x86-64 target has SSE2.
        unsafe { hits_sse2(cands, lanes, n, cells, covered, out) }
    }

    #[inline]
    #[target_feature(enable = "sse2")]
    fn hits_sse2(
        cands: &[RowQuad],
        lanes: &Lanes,
        n: usize,
        cells: bool,
        covered: bool,
        out: &mut Hits,
    ) {
        let xs: [__m128; V] = bytemuck::cast(lanes.x);
        let pxs: [__m128i; V] = bytemuck::cast(lanes.px);
        let zero = _mm_setzero_ps();
        let nv = (n / 4).min(V);
        let mut best_q = [zero; V];
        let mut best_u = [zero; V];
        let mut best_v = [zero; V];
        let mut best_i = [_mm_set1_epi32(-1); V];
        for k in 0..nv {
            let (x, px) = (xs[k], pxs[k]);
            let start = (best_q[k], best_u[k], best_v[k], best_i[k]);
            let best = if covered {
                let c = &cands[0];
                let best = (affine(&c.q, x), affine(&c.u, x), affine(&c.v, x), c.index);
                if cfg!(debug_assertions) {
                    let full = visible(cands, x, px, start);
                    let bits = |(q, u, v, i): Best| {
                        let f = |a: __m128| bytemuck::cast::<__m128, [u32; 4]>(a);
                        (f(q), f(u), f(v), bytemuck::cast::<__m128i, [u32; 4]>(i))
                    };
                    assert_eq!(bits(best), bits(full), "a covered tile");
                }
                best
            } else {
                visible(cands, x, px, start)
            };
            (best_q[k], best_u[k], best_v[k], best_i[k]) = best;
        }
        let f = |v: &[__m128; V]| bytemuck::cast::<[__m128; V], [f32; LANES]>(*v);
        let i = |v: &[__m128i; V]| bytemuck::cast::<[__m128i; V], [u32; LANES]>(*v);
        (out.q, out.i) = (f(&best_q), i(&best_i));
        if cfg!(debug_assertions) {
            (out.u, out.v) = (f(&best_u), f(&best_v));
        }
        if cells {
            // Separate from the loop above, so that the divisions of all vectors overlap.
            let mut keys = [_mm_setzero_si128(); 2 * V];
            for k in 0..nv {
                let (ku, kv) = cell_pair(best_u[k], best_v[k], best_q[k]);
                let cell = _mm_or_si128(_mm_slli_epi32(ku, 16), kv);
                // Lanes without a hit get cell 0 (not the garbage of a division by 0).
                let miss = _mm_cmpeq_epi32(best_i[k], _mm_set1_epi32(-1));
                let cell = _mm_andnot_si128(miss, cell);
                keys[2 * k] = _mm_unpacklo_epi32(cell, best_i[k]);
                keys[2 * k + 1] = _mm_unpackhi_epi32(cell, best_i[k]);
            }
            out.cell = bytemuck::cast::<[__m128i; 2 * V], [u64; LANES]>(keys);
        }
    }
}

/// The per-sample formulas over a sample row's lanes, one lane at a time: the kernel's.
#[cfg(not(target_arch = "x86_64"))]
mod lanes {
    use super::{cell_index, cell_key, Hits, Lanes, Quad, MAX_INVERSE_DEPTH, NO_HIT};

    /// `cell_index`, trying `hint` first.
    #[inline(always)]
    fn cell_index_from(hint: u32, a: f32, q: f32, cells: u32) -> u32 {
        if hint < cells && hint as f32 * q <= a && a < (hint + 1) as f32 * q {
            hint
        } else {
            cell_index(a, q, cells)
        }
    }

    /// One candidate at one sample row: the quad and its rounded y products.
    pub(super) struct RowQuad {
        c: Quad,
        y: [f32; 3],
    }

    pub(super) fn row_quad(c: &Quad, y: f32) -> RowQuad {
        RowQuad {
            c: *c,
            y: [c.q[1] * y, c.u[1] * y, c.v[1] * y],
        }
    }

    /// The visible hits of the first `n` lanes among `cands` (in index order), with their
    /// cells when `cells`. (`covered`, that `cands` is one quad hit at every lane, is not
    /// needed here.)
    #[inline(always)]
    pub(super) fn hits(
        cands: &[RowQuad],
        lanes: &Lanes,
        n: usize,
        cells: bool,
        _covered: bool,
        out: &mut Hits,
    ) {
        let (mut hint_u, mut hint_v) = (0, 0);
        for l in 0..n {
            let (x, px) = (lanes.x[l], lanes.px[l]);
            let (mut bq, mut bu, mut bv) = (0.0f32, 0.0f32, 0.0f32);
            let mut best: Option<&Quad> = None;
            for RowQuad { c, y } in cands {
                if px < c.bx[0] || px > c.bx[1] {
                    continue;
                }
                let q = (c.q[0] * x + y[0]) + c.q[2];
                if !(q > bq && q <= MAX_INVERSE_DEPTH) {
                    continue;
                }
                let au = (c.u[0] * x + y[1]) + c.u[2];
                let av = (c.v[0] * x + y[2]) + c.v[2];
                if au >= 0.0 && au < c.q[3] * q && av >= 0.0 && av < c.u[3] * q {
                    (bq, bu, bv, best) = (q, au, av, Some(c));
                }
            }
            out.i[l] = best.map_or(NO_HIT, |c| c.index);
            (out.q[l], out.u[l], out.v[l]) = (bq, bu, bv);
            if cells {
                out.cell[l] = cell_key(NO_HIT, 0, 0);
                if let Some(c) = best {
                    hint_u = cell_index_from(hint_u, bu, bq, c.tex_cells[0]);
                    hint_v = cell_index_from(hint_v, bv, bq, c.tex_cells[1]);
                    out.cell[l] = cell_key(c.index, hint_u, hint_v);
                }
            }
        }
    }
}

/// Per-thread scratch.
#[derive(Default)]
struct Scratch {
    /// Quads whose box spans some row of the tile row, in index order.
    row: Vec<u32>,
    /// Of those, the ones the tile keeps, with their bound.
    tile: Vec<(u32, f64)>,
    kept: Vec<u32>,
    /// `kept` is one quad hit at every sample of the tile.
    covered: bool,
    /// The kept quads whose box spans the sample row, at that row.
    sample_row: Vec<lanes::RowQuad>,
    hits: Hits,
}

/// The grey of the last cell a sample saw (no hit counts as a cell of quad `NO_HIT`), and
/// the last 4×4 and 16×16 block hashes, for reuse by the next samples: texture greys are a
/// pure function of (quad, cell). Keys are `cell_key`s.
struct TexelCache {
    key: u64,
    grey: u32,
    mid: (u64, u32),
    coarse: (u64, u32),
}

impl TexelCache {
    fn new(background: u32) -> Self {
        let none = cell_key(NO_HIT, 0, 0);
        Self {
            key: none,
            grey: background,
            mid: (none, 0),
            coarse: (none, 0),
        }
    }

    /// The grey of lane l of `h`.
    #[inline(always)]
    fn grey(&mut self, frame: &Frame, h: &Hits, l: usize) -> u32 {
        if h.cell[l] != self.key {
            self.refresh(frame, h, l);
        }
        self.grey
    }

    #[inline(never)]
    fn refresh(&mut self, frame: &Frame, h: &Hits, l: usize) {
        let key = h.cell[l];
        let (i, ku, kv) = (
            (key >> 32) as u32,
            (key >> 16) as u32 & 0xffff,
            key as u32 & 0xffff,
        );
        self.key = key;
        if i == NO_HIT {
            self.grey = frame.params.background;
            return;
        }
        let prefix = &frame.texture[i as usize];
        // As `scene::cell_hash` from its seed-only first hash.
        let hash = |h0: u32, ku: u32, kv: u32| {
            mix32(mix32(h0 ^ ku).wrapping_add(kv.wrapping_mul(0x85eb_ca6b)))
        };
        let fine = hash(prefix[0], ku, kv) & 255;
        let mid_key = cell_key(i, ku >> 2, kv >> 2);
        if self.mid.0 != mid_key {
            self.mid = (mid_key, hash(prefix[1], ku >> 2, kv >> 2) & 255);
        }
        let coarse_key = cell_key(i, ku >> 4, kv >> 4);
        if self.coarse.0 != coarse_key {
            self.coarse = (coarse_key, hash(prefix[2], ku >> 4, kv >> 4) & 255);
        }
        // As `scene::texture_grey`.
        let sum = (fine * 4 + self.mid.1 * 8 + self.coarse.1 * 4) as i32;
        let grey = 128 + (((sum - 2040) * 340) >> 12);
        self.grey = grey.clamp(TEXTURE_GREY_MIN as i32, TEXTURE_GREY_MAX as i32) as u32;
        // The shortcuts against their definitions.
        if cfg!(debug_assertions) {
            let [cu, cv] = frame.quads[i as usize].tex_cells;
            assert_eq!(i, h.i[l]);
            assert_eq!(ku, cell_index(h.u[l], h.q[l], cu));
            assert_eq!(kv, cell_index(h.v[l], h.q[l], cv));
            let seed = frame.seeds[i as usize];
            assert_eq!(self.grey, texture_grey(seed, ku, kv) as u32);
        }
    }
}

/// A frame's shared state.
struct Frame {
    quads: Vec<Quad>,
    params: FrameParams,
    /// Per quad: `texture_prefix` of its seed.
    texture: Vec<[u32; 3]>,
    /// Per quad: its texture seed (for the debug checks of `TexelCache`).
    seeds: Vec<u32>,
    noise: [u32; 6],
}

impl Frame {
    fn new(quads: &[QuadRecord], params: FrameParams) -> Self {
        Self {
            quads: quads
                .iter()
                .enumerate()
                .map(|(i, r)| Quad::new(i, r))
                .collect(),
            params,
            texture: quads.iter().map(|r| texture_prefix(r.tex[2])).collect(),
            seeds: quads.iter().map(|r| r.tex[2]).collect(),
            noise: noise_prefix(params.noise_lo, params.noise_hi),
        }
    }

    /// The quads whose box spans one of rows y0..y0 + rows into `s.row`, in index order.
    fn row_quads(&self, s: &mut Scratch, y0: u32, rows: u32) {
        let y1 = y0 + rows - 1;
        s.row.clear();
        s.row.extend(
            self.quads
                .iter()
                .filter(|q| q.by[0] <= y1 && y0 <= q.by[1])
                .map(|q| q.index),
        );
    }

    /// The candidates of the tile at columns x0..x0 + tw, rows y0..y0 + th into `s.kept`, in
    /// increasing index order (`s.row` must hold the tile row's), and the tile's lanes.
    fn tile<const S: usize>(&self, s: &mut Scratch, x0: u32, tw: u32, y0: u32, th: u32) -> Lanes {
        let off = &self.params.offsets;
        let (x1, y1) = (x0 + tw - 1, y0 + th - 1);
        let xs = [x0 as f32 + off[0], x1 as f32 + off[S - 1]];
        let ys = [y0 as f32 + off[0], y1 as f32 + off[S - 1]];
        let b = SampleBox {
            x: [xs[0] as f64, xs[1] as f64],
            y: [ys[0] as f64, ys[1] as f64],
            ax: xs[0].abs().max(xs[1].abs()) as f64,
            ay: ys[0].abs().max(ys[1].abs()) as f64,
        };
        s.tile.clear();
        let mut floor = f64::NEG_INFINITY;
        for &i in &s.row {
            let quad = &self.quads[i as usize];
            if (quad.bx[1] as u32) < x0 || quad.bx[0] as u32 > x1 {
                continue;
            }
            let holds = quad.bx[0] as u32 <= x0 && x1 <= quad.bx[1] as u32;
            let holds = holds && quad.by[0] <= y0 && y1 <= quad.by[1];
            match cover(quad, &b, holds) {
                Cover::Never => {}
                Cover::Some { hi } => s.tile.push((i, hi)),
                Cover::All { lo, hi } => {
                    floor = floor.max(lo);
                    s.tile.push((i, hi));
                }
            }
        }
        s.kept.clear();
        // A quad whose q stays below that of one hit everywhere in the tile never wins there.
        s.kept.extend(
            s.tile
                .iter()
                .filter(|(_, hi)| !(*hi < floor))
                .map(|(q, _)| *q),
        );
        // A quad hit everywhere with the largest lower bound is kept; if it is the only one,
        // the tile is covered (unless it has lanes past the image's edge, outside every box).
        s.covered = floor > f64::NEG_INFINITY && s.kept.len() == 1 && tw == TILE as u32;
        let mut lanes = Lanes {
            x: [0.0; LANES],
            px: [0; LANES],
        };
        for l in 0..TILE * S {
            // Lanes past the image's right edge get positions too; their hits are not read.
            let x = x0 + (l / S) as u32;
            lanes.x[l] = x as f32 + off[l % S];
            lanes.px[l] = x as i32;
        }
        lanes
    }

    /// The hits of sample row y of pixel row py over the tile's `n` lanes into `s.hits`.
    #[inline(always)]
    fn sample_row(&self, s: &mut Scratch, lanes: &Lanes, n: usize, py: u32, y: f32, cells: bool) {
        s.sample_row.clear();
        s.sample_row.extend(
            s.kept
                .iter()
                .map(|&i| &self.quads[i as usize])
                .filter(|c| c.by[0] <= py && py <= c.by[1])
                .map(|c| lanes::row_quad(c, y)),
        );
        lanes::hits(&s.sample_row, lanes, n, cells, s.covered, &mut s.hits);
    }

    /// Shade the tile row of pixel rows y0.. into `out` (those rows).
    fn shade_rows<const S: usize>(&self, s: &mut Scratch, y0: u32, out: &mut [u8]) {
        let p = &self.params;
        let w = p.width;
        let rows = (out.len() / w as usize) as u32;
        self.row_quads(s, y0, rows);
        let n_samples = (S * S) as u32;
        let mut texels = TexelCache::new(p.background);
        for x0 in (0..w).step_by(TILE) {
            let tw = (w - x0).min(TILE as u32) as usize;
            let lanes = self.tile::<S>(s, x0, tw as u32, y0, rows);
            for dy in 0..rows {
                let py = y0 + dy;
                let mut sums = [0u32; TILE];
                if s.kept.is_empty() {
                    sums = [p.background * n_samples; TILE];
                } else {
                    for j in 0..S {
                        let y = py as f32 + p.offsets[j];
                        self.sample_row(s, &lanes, TILE * S, py, y, true);
                        let h = &s.hits;
                        for (k, sum) in sums.iter_mut().enumerate().take(tw) {
                            let mut acc = 0;
                            for l in k * S..k * S + S {
                                acc += texels.grey(self, h, l);
                            }
                            *sum += acc;
                        }
                    }
                }
                let row = &mut out[(dy * w + x0) as usize..][..tw];
                for (k, o) in row.iter_mut().enumerate() {
                    let mean = (sums[k] + n_samples / 2) / n_samples;
                    *o = if p.sigma_q == 0 {
                        mean as u8
                    } else {
                        let index = py * w + x0 + k as u32;
                        let noisy = mean as i32 + noise_offset(&self.noise, index, p.sigma_q);
                        noisy.clamp(0, 255) as u8
                    };
                }
            }
        }
    }

    /// Depth 1/q at the pixel centres of the tile row of pixel rows y0.. into `out` (those
    /// rows). The frame has S = 1, whose one sample offset is 0.
    fn depth_rows(&self, s: &mut Scratch, y0: u32, out: &mut [f32]) {
        let w = self.params.width;
        let rows = (out.len() / w as usize) as u32;
        self.row_quads(s, y0, rows);
        for x0 in (0..w).step_by(TILE) {
            let tw = (w - x0).min(TILE as u32);
            let lanes = self.tile::<1>(s, x0, tw, y0, rows);
            for dy in 0..rows {
                let py = y0 + dy;
                self.sample_row(s, &lanes, TILE, py, py as f32, false);
                let row = &mut out[(dy * w + x0) as usize..][..tw as usize];
                for (l, o) in row.iter_mut().enumerate() {
                    if s.hits.i[l] != NO_HIT {
                        *o = 1.0 / s.hits.q[l];
                    }
                }
            }
        }
    }
}

/// Run `work` on each chunk of `TILE` rows of `data` (rows of `width`), in parallel when
/// rayon has more than one thread.
fn by_tile_rows<T: Send>(
    data: &mut [T],
    width: usize,
    work: impl Fn(&mut Scratch, u32, &mut [T]) + Sync,
) {
    let chunk = width * TILE;
    if rayon::current_num_threads() > 1 {
        data.par_chunks_mut(chunk)
            .enumerate()
            .for_each_init(Scratch::default, |s, (k, rows)| {
                work(s, (k * TILE) as u32, rows)
            });
    } else {
        let mut s = Scratch::default();
        for (k, rows) in data.chunks_mut(chunk).enumerate() {
            work(&mut s, (k * TILE) as u32, rows);
        }
    }
}

/// Render `scene` seen by `camera` on the CPU (tile rows in parallel). Bit for bit what
/// `GpuRenderer` produces.
pub fn render_cpu(
    scene: &RenderScene,
    camera: &RenderCamera,
    options: &RenderOptions,
) -> Result<GrayImage> {
    let prep = prepare(scene, camera, options)?;
    let p = prep.params;
    let frame = Frame::new(&prep.quads, p);
    let mut pixels = vec![0u8; p.width as usize * p.height as usize];
    by_tile_rows(&mut pixels, p.width as usize, |s, y0, rows| {
        match p.samples {
            1 => frame.shade_rows::<1>(s, y0, rows),
            2 => frame.shade_rows::<2>(s, y0, rows),
            3 => frame.shade_rows::<3>(s, y0, rows),
            _ => frame.shade_rows::<4>(s, y0, rows),
        }
    });
    Ok(GrayImage::from_raw(p.width, p.height, pixels).expect("buffer matches the image size"))
}

/// Per pixel (row-major) the depth along the optical axis of the surface seen at the pixel
/// centre, 1/q in f32, or `f32::INFINITY` where only background is seen: ground truth for
/// correspondence checks (see [`RenderCamera::unproject`]).
pub fn render_cpu_depth(scene: &RenderScene, camera: &RenderCamera) -> Result<Vec<f32>> {
    // One sample per pixel, at offset 0: the pixel centre.
    let options = RenderOptions {
        supersample: 1,
        ..RenderOptions::default()
    };
    let prep = prepare(scene, camera, &options)?;
    let frame = Frame::new(&prep.quads, prep.params);
    let (w, h) = (prep.params.width as usize, prep.params.height as usize);
    let mut depth = vec![f32::INFINITY; w * h];
    by_tile_rows(&mut depth, w, |s, y0, rows| frame.depth_rows(s, y0, rows));
    Ok(depth)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::PinholeCamera;
    use crate::render::scene::TexturedQuad;

    /// The kernel transcribed sample by sample: every quad's box tested per pixel, then the
    /// plane functions in index order, `cell_index`, `texture_grey`, the integer mean and the
    /// noise hashed from the seed.
    fn kernel(scene: &RenderScene, camera: &RenderCamera, options: &RenderOptions) -> Vec<u8> {
        let prep = prepare(scene, camera, options).unwrap();
        let p = prep.params;
        let mut out = Vec::new();
        for py in 0..p.height {
            for px in 0..p.width {
                let mut sum = 0;
                for j in 0..p.samples as usize {
                    let y = py as f32 + p.offsets[j];
                    for i in 0..p.samples as usize {
                        let x = px as f32 + p.offsets[i];
                        sum += match visible(&prep.quads, px, py, x, y) {
                            None => p.background,
                            Some((r, q, au, av)) => {
                                let ku = cell_index(au, q, r.tex[0]);
                                let kv = cell_index(av, q, r.tex[1]);
                                texture_grey(r.tex[2], ku, kv) as u32
                            }
                        };
                    }
                }
                let n = p.samples * p.samples;
                let mean = (sum + n / 2) / n;
                out.push(if p.sigma_q == 0 {
                    mean as u8
                } else {
                    let mut noise = 0u32;
                    for k in 0..6u32 {
                        let h = mix32(p.noise_lo.wrapping_add(k.wrapping_mul(0x9e37_79b9)));
                        let h = mix32(mix32(h ^ p.noise_hi) ^ (py * p.width + px));
                        noise += (h & 0xffff) + (h >> 16);
                    }
                    let offset = ((noise as i32 - 393_210) * p.sigma_q as i32 + (1 << 23)) >> 24;
                    (mean as i32 + offset).clamp(0, 255) as u8
                });
            }
        }
        out
    }

    fn visible(
        quads: &[QuadRecord],
        px: u32,
        py: u32,
        x: f32,
        y: f32,
    ) -> Option<(&QuadRecord, f32, f32, f32)> {
        let mut best = None;
        let mut best_q = 0.0f32;
        for r in quads {
            let b = r.bbox;
            if px < b[0] || py < b[1] || px > b[2] || py > b[3] {
                continue;
            }
            let q = (r.q[0] * x + r.q[1] * y) + r.q[2];
            if !(q > best_q && q <= MAX_INVERSE_DEPTH) {
                continue;
            }
            let au = (r.u[0] * x + r.u[1] * y) + r.u[2];
            let av = (r.v[0] * x + r.v[1] * y) + r.v[2];
            if au >= 0.0 && au < r.q[3] * q && av >= 0.0 && av < r.u[3] * q {
                best = Some((r, q, au, av));
                best_q = q;
            }
        }
        best
    }

    /// A hall with boxes (one standing on its floor), a quad crossing the near plane, a grazing
    /// floor, two coplanar copies of one quad (ties go to the lower index), cells far below
    /// and far above a sample, and a box behind a wall that hides it.
    fn scene() -> RenderScene {
        let mut scene = RenderScene::room([-6.0, -3.0, -6.0], [6.0, 1.0, 12.0], 3, 0.3).unwrap();
        for i in 0..6 {
            let x = -2.5 + i as f64;
            let centre = [x, 0.4 - 0.1 * i as f64, 2.0 + 0.7 * i as f64];
            let cell = [0.001, 0.03, 0.2, 2.0, 0.05, 0.01][i];
            scene
                .add_box(centre, [0.3, 0.5, 0.3], 0.4 * i as f64, 10 + i as u32, cell)
                .unwrap();
        }
        let (origin, u, v) = ([-0.3, -1.0, 2.5], [0.6, 0.05, 0.0], [0.0, 0.3, 0.1]);
        let rect = TexturedQuad::new(origin, u, v, 40, 0.02).unwrap();
        let copy = TexturedQuad::new(rect.origin, rect.edge_u, rect.edge_v, 41, 0.02).unwrap();
        scene.add_quad(rect).unwrap().add_quad(copy).unwrap();
        scene
            .add_rect(
                [-1.3, -1.0, -1.0],
                [0.4, 0.0, 0.0],
                [0.0, 2.0, 4.0],
                42,
                0.02,
            )
            .unwrap();
        scene
            .add_floor([1.5, 4.0], [0.2, 11.0], 0.05, 43, 0.02)
            .unwrap();
        scene
            .add_wall([-0.3, 8.0], [0.4, 8.2], -1.0, 0.5, 44, 0.1)
            .unwrap();
        scene
            .add_box([0.05, -0.2, 8.6], [0.1, 0.1, 0.1], 0.0, 45, 0.02)
            .unwrap();
        // On the floor: q of box and floor meet along its bottom edges.
        scene
            .add_box([0.8, 0.7, 3.2], [0.3, 0.3, 0.3], 0.3, 46, 0.04)
            .unwrap();
        scene
    }

    #[test]
    fn tiles_give_the_kernel_frame() {
        let scene = scene();
        let mut frames = 0;
        for (w, h) in [(37u32, 29u32), (64, 48), (8, 8), (1, 1)] {
            let k = PinholeCamera::from_hfov(70f64.to_radians(), w, h).unwrap();
            for (centre, heading) in [([0.0, 0.0, 0.0], 0.0), ([0.4, -0.3, -2.0], 17.0)] {
                let camera = RenderCamera::from_heading(k, centre, f64::to_radians(heading));
                let camera = camera.unwrap();
                for s in 1..=4 {
                    for (sigma, seed) in [(0.0, 0), (3.5, 0x00c0_ffee_u64 + s as u64)] {
                        let options = RenderOptions {
                            supersample: s,
                            noise_sigma: sigma,
                            noise_seed: seed,
                        };
                        let frame = render_cpu(&scene, &camera, &options).unwrap();
                        let expected = kernel(&scene, &camera, &options);
                        let first = frame
                            .as_raw()
                            .iter()
                            .zip(&expected)
                            .position(|(a, b)| a != b);
                        assert_eq!(first, None, "{w}x{h} from {centre:?} S={s} sigma={sigma}");
                        frames += 1;
                    }
                }
            }
        }
        assert_eq!(frames, 64);
    }

    #[test]
    fn tiles_give_the_kernel_depth() {
        let scene = scene();
        let k = PinholeCamera::from_hfov(70f64.to_radians(), 45, 31).unwrap();
        let camera = RenderCamera::from_heading(k, [0.2, 0.1, -1.0], 0.2).unwrap();
        let depth = render_cpu_depth(&scene, &camera).unwrap();
        let prep = prepare(&scene, &camera, &RenderOptions::default()).unwrap();
        for (n, d) in depth.iter().enumerate() {
            let (px, py) = (n as u32 % 45, n as u32 / 45);
            let hit = visible(&prep.quads, px, py, px as f32, py as f32);
            let expected = hit.map_or(f32::INFINITY, |(_, q, _, _)| 1.0 / q);
            assert_eq!(d.to_bits(), expected.to_bits(), "pixel ({px}, {py})");
        }
    }
}
