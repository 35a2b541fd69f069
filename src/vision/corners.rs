//! FAST-9 corners on every pyramid level: score, 3×3 non-maximum suppression, sub-pixel offset.
//!
//! Score: with `d_i = I(ring_i) − I(p)` on the 16-pixel Bresenham ring of radius 3,
//! `raw(p) = max(0, max over the 16 arcs A of 9 contiguous ring pixels of
//! max(min_A d_i, min_A −d_i))`: the smallest brightness step by which a whole arc is brighter
//! (or darker) than the centre. `p` is a corner when `raw(p) > fast_threshold` (FAST's strict
//! test), and its score is `raw(p)` (0..255), i.e. one more than the largest threshold for which
//! it is still a corner. Both backends decide "corner" before paying for the score: the GPU by a
//! compass test (two adjacent of ring pixels 0, 4, 8, 12 beyond the threshold, which every 9-arc
//! contains), the CPU by vectorised ring bit masks; neither changes the result.
//!
//! Corners are only scored at least [`EDGE`] pixels from the level's border.
//! Suppression keeps `p` when every 8-neighbour `q` has a lower score, or an equal score and a
//! larger row-major index (ties go to the lowest index). Sub-pixel offset: a parabola through
//! the 1-2-1 weighted column (row) sums `a, c, b` of the raw scores of the 3×3 neighbourhood,
//! `offset = round(128 · (b − a) / (2c − a − b))` in 1/256 px (0 when the denominator is not
//! positive), clamped to ±128; both backends compute it for the selected keypoints only.

use crate::vision::pyramid::CpuPyramid;
pub use crate::vision::pyramid::EDGE;
use crate::vision::types::{FrontendConfig, PyramidLayout};

/// Ring offsets (dx, dy), clockwise from 12 o'clock.
pub const RING: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// The unthresholded score of pixel `(x, y)` of a level (`3 ≤ x < w − 3`, same for y).
pub fn raw_score(level: &[u8], width: usize, x: usize, y: usize) -> u32 {
    let centre = level[y * width + x] as i32;
    let d: [i32; 16] = std::array::from_fn(|i| {
        let (dx, dy) = RING[i];
        let idx = (y as isize + dy as isize) as usize * width + (x as isize + dx as isize) as usize;
        level[idx] as i32 - centre
    });
    arc_score(&d)
}

/// `max over arcs of max(min d, min −d)`, clamped at 0, from window minima built by doubling
/// (2, 4, 8, then 9 samples) instead of 16 × 9 comparisons.
fn arc_score(d: &[i32; 16]) -> u32 {
    // 16 lanes of i16 (|d| ≤ 255): windows of 2, 4, 8, 9 by rotating and taking lane-wise
    // minima (maxima), which the compiler turns into a few SIMD instructions.
    let d: [i16; 16] = std::array::from_fn(|k| d[k] as i16);
    let lo = windows_of_nine(&d, i16::min);
    let hi = windows_of_nine(&d, i16::max);
    let best: [i16; 16] = std::array::from_fn(|k| lo[k].max(-hi[k]));
    best.iter().fold(0i16, |a, &b| a.max(b)) as u32
}

/// Lane `k`: `f` folded over ring samples `k..k + 9` (circularly).
#[inline(always)]
fn windows_of_nine(d: &[i16; 16], f: impl Fn(i16, i16) -> i16 + Copy) -> [i16; 16] {
    let rotated = |a: &[i16; 16], s: usize| -> [i16; 16] {
        let mut twice = [0i16; 32];
        twice[..16].copy_from_slice(a);
        twice[16..].copy_from_slice(a);
        std::array::from_fn(|k| twice[k + s])
    };
    let lanes =
        |a: &[i16; 16], b: &[i16; 16]| -> [i16; 16] { std::array::from_fn(|k| f(a[k], b[k])) };
    let two = lanes(d, &rotated(d, 1));
    let four = lanes(&two, &rotated(&two, 2));
    let eight = lanes(&four, &rotated(&four, 4));
    lanes(&eight, &rotated(d, 8))
}

/// Non-zero when the 16-bit ring mask `m` has 9 contiguous set bits (circularly); 16-bit
/// rotations only, so it vectorises eight lanes wide.
#[inline(always)]
fn arc_of_nine16(m: u16) -> u16 {
    let two = m & m.rotate_right(1);
    let four = two & two.rotate_right(2);
    let eight = four & four.rotate_right(4);
    eight & m.rotate_right(8)
}

/// Vertex of the parabola through (−1, a), (0, c), (1, b), in 1/256 px, rounded half away from 0.
pub fn parabola_offset(a: i32, c: i32, b: i32) -> i32 {
    let den = 2 * c - a - b;
    if den <= 0 {
        return 0;
    }
    let num = 128 * (b - a);
    let q = (2 * num.abs() + den) / (2 * den);
    (num.signum() * q).clamp(-128, 128)
}

/// Sub-pixel offset (1/256 px) of a corner at `(x, y)` from the raw scores around it.
pub fn subpixel_offset(level: &[u8], width: usize, x: usize, y: usize) -> (i32, i32) {
    let mut r = [[0i32; 3]; 3];
    for (j, row) in r.iter_mut().enumerate() {
        for (i, v) in row.iter_mut().enumerate() {
            *v = raw_score(level, width, x + i - 1, y + j - 1) as i32;
        }
    }
    let col = |i: usize| r[0][i] + 2 * r[1][i] + r[2][i];
    let row = |j: usize| r[j][0] + 2 * r[j][1] + r[j][2];
    (
        parabola_offset(col(0), col(1), col(2)),
        parabola_offset(row(0), row(1), row(2)),
    )
}

/// Thresholded FAST scores of one level (0 where not a corner or within [`EDGE`] of the border).
///
/// Row by row, the "brighter"/"darker" ring bit masks are built in branch-free loops the
/// compiler vectorises (u8 saturating arithmetic gives the same comparisons as exact integers);
/// a 9-arc test on the masks decides "corner" exactly, and only corners pay for the score.
pub fn level_scores(level: &[u8], width: usize, height: usize, threshold: u32, out: &mut Vec<u8>) {
    out.clear();
    out.resize(width * height, 0);
    let edge = EDGE as usize;
    if width < 2 * edge + 1 || height < 2 * edge + 1 || threshold >= 255 {
        return;
    }
    let t = threshold as u8;
    let n = width - 2 * edge;
    // Pixels biased by 128 into i8 keep their order and compare natively in SIMD.
    let biased: Vec<i8> = level.iter().map(|&v| (v ^ 0x80) as i8).collect();
    let bias = |v: u8| (v ^ 0x80) as i8;
    // Ring masks split in bytes (ring pixels 0..8, 8..16) so every pass runs 16 lanes wide.
    let mut bright = [vec![0u8; n], vec![0u8; n]];
    let mut dark = [vec![0u8; n], vec![0u8; n]];
    let (mut hi, mut lo) = (vec![0i8; n], vec![0i8; n]);
    let mut corner = vec![0u8; n];
    for y in edge..height - edge {
        let rows: [&[u8]; 7] = std::array::from_fn(|j| &level[(y + j - 3) * width..][..width]);
        let biased_rows: [&[i8]; 7] =
            std::array::from_fn(|j| &biased[(y + j - 3) * width..][..width]);
        let centre = &rows[3][edge..][..n];
        for ((h, l), &p) in hi.iter_mut().zip(lo.iter_mut()).zip(centre) {
            *h = bias(p.saturating_add(t));
            *l = bias(p.saturating_sub(t));
        }
        for half in 0..2 {
            let (b, d) = (&mut bright[half], &mut dark[half]);
            b.fill(0);
            d.fill(0);
            for bit in 0..8 {
                let (dx, dy) = RING[half * 8 + bit];
                let x0 = (edge as isize + dx as isize) as usize;
                let ring = &biased_rows[(3 + dy) as usize][x0..][..n];
                ring_bits(b, d, (&hi, &lo), ring, 1 << bit);
            }
        }
        for (i, c) in corner.iter_mut().enumerate() {
            let b = bright[0][i] as u16 | (bright[1][i] as u16) << 8;
            let d = dark[0][i] as u16 | (dark[1][i] as u16) << 8;
            *c = u8::from(arc_of_nine16(b) | arc_of_nine16(d) != 0);
        }
        let row_out = &mut out[y * width + edge..][..n];
        for_each_set(&corner, |i| {
            let x = edge + i;
            let p = centre[i] as i32;
            let diffs: [i32; 16] = std::array::from_fn(|k| {
                let (dx, dy) = RING[k];
                rows[(3 + dy) as usize][(x as isize + dx as isize) as usize] as i32 - p
            });
            row_out[i] = arc_score(&diffs) as u8;
        });
    }
}

/// Sets bit `bit` of `bright[i]` (`dark[i]`) where `ring[i] > hi[i]` (`< lo[i]`): one
/// vectorisable pass per ring pixel, on pixels biased to i8 so the comparison is one instruction.
fn ring_bits(bright: &mut [u8], dark: &mut [u8], bounds: (&[i8], &[i8]), ring: &[i8], bit: u8) {
    let (hi, lo) = bounds;
    let n = bright
        .len()
        .min(dark.len())
        .min(hi.len())
        .min(lo.len())
        .min(ring.len());
    let (bright, dark, hi, lo, ring) = (
        &mut bright[..n],
        &mut dark[..n],
        &hi[..n],
        &lo[..n],
        &ring[..n],
    );
    for i in 0..n {
        let v = ring[i];
        bright[i] |= u8::from(v > hi[i]).wrapping_neg() & bit;
        dark[i] |= u8::from(v < lo[i]).wrapping_neg() & bit;
    }
}

/// Calls `f(i)` for every non-zero byte of `flags` in order, eight bytes per word test.
fn for_each_set(flags: &[u8], mut f: impl FnMut(usize)) {
    let mut chunks = flags.chunks_exact(8);
    for (c, chunk) in chunks.by_ref().enumerate() {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(chunk);
        let mut word = u64::from_le_bytes(bytes);
        while word != 0 {
            let j = (word.trailing_zeros() / 8) as usize;
            f(c * 8 + j);
            word &= !(0xff << (8 * j));
        }
    }
    let base = flags.len() - chunks.remainder().len();
    for (j, &b) in chunks.remainder().iter().enumerate() {
        if b != 0 {
            f(base + j);
        }
    }
}

/// Calls `found(x, y, score)` for every suppression survivor of one level, in row-major order.
///
/// Per row, a branch-free pass (vectorised) compares each score with its 8 neighbours; only the
/// few survivors reach `found`.
pub fn for_each_survivor(
    scores: &[u8],
    width: usize,
    height: usize,
    mut found: impl FnMut(usize, usize, u32),
) {
    let edge = EDGE as usize;
    if width < 2 * edge + 1 || height < 2 * edge + 1 {
        return;
    }
    let n = width - 2 * edge;
    let mut keep = vec![0u8; n];
    for y in edge..height - edge {
        // Rows above, at and below, each seen at x − 1, x, x + 1 for x in the interior.
        let row = |dy: usize, dx: usize| &scores[(y + dy - 1) * width + edge + dx - 1..][..n];
        let (ul, u, ur) = (row(0, 0), row(0, 1), row(0, 2));
        let (l, c, r) = (row(1, 0), row(1, 1), row(1, 2));
        let (dl, d, dr) = (row(2, 0), row(2, 1), row(2, 2));
        for (i, k) in keep.iter_mut().enumerate() {
            let s = c[i];
            // Earlier neighbours must be strictly lower, later ones at most equal.
            let earlier = (ul[i] < s) & (u[i] < s) & (ur[i] < s) & (l[i] < s);
            let later = (r[i] <= s) & (dl[i] <= s) & (d[i] <= s) & (dr[i] <= s);
            *k = u8::from(earlier & later & (s > 0));
        }
        for_each_set(&keep, |i| found(edge + i, y, c[i] as u32));
    }
}

/// Corner maps over the packed pyramid, as the GPU computes them (one u32 per pixel).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CornerMaps {
    /// Thresholded FAST score before suppression.
    pub score: Vec<u32>,
    /// Score of each survivor of suppression; 0 elsewhere. Sub-pixel offsets are computed
    /// for the selected keypoints only ([`subpixel_offset`]).
    pub suppressed: Vec<u32>,
}

/// CPU reference of the score and suppression maps of every level (for tests; slower than
/// [`crate::vision::select::cpu_detect`], which refines only the corners it keeps).
pub fn cpu_corner_scores(
    pyramid: &CpuPyramid,
    layout: &PyramidLayout,
    config: &FrontendConfig,
) -> CornerMaps {
    let total = layout.total_pixels as usize;
    let mut maps = CornerMaps {
        score: vec![0; total],
        suppressed: vec![0; total],
    };
    if pyramid.raw.len() != total {
        return maps;
    }
    let mut scores = Vec::new();
    for level in &layout.levels {
        let (w, h, offset) = (
            level.width as usize,
            level.height as usize,
            level.offset as usize,
        );
        let pixels = &pyramid.raw[offset..offset + w * h];
        level_scores(pixels, w, h, config.fast_threshold, &mut scores);
        for (m, &s) in maps.score[offset..offset + w * h].iter_mut().zip(&scores) {
            *m = s as u32;
        }
        let suppressed = &mut maps.suppressed[offset..offset + w * h];
        for_each_survivor(&scores, w, h, |x, y, score| {
            suppressed[y * w + x] = score;
        });
    }
    maps
}
