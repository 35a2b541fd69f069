// Image pyramid: unpack the u8 input, resample level l from level l-1 (bilinear, 1/256 taps
// precomputed on the host), then a 7x7 binomial smoothing of every level (clamped borders,
// separable with exact row sums, one rounding). Integer arithmetic only, so the CPU reference in src/vision/pyramid.rs agrees
// bit for bit. One u32 (0..255) per pixel; levels packed at Level.offset.
// `Level`, `Keypoint`, `DetectLevel`: shaders/common.wgsl, prepended at load.

struct Step {
    level: u32,
    col_base: u32,
    row_base: u32,
    pad: u32,
}

@group(0) @binding(0) var<storage, read_write> raw: array<u32>;
@group(0) @binding(1) var<storage, read> levels: array<Level>;
@group(0) @binding(2) var<storage, read> input_words: array<u32>;
@group(0) @binding(3) var<uniform> step: Step;
@group(0) @binding(4) var<storage, read> taps: array<u32>;
@group(0) @binding(5) var<storage, read_write> smooth_out: array<u32>;
// [level, ty << 16 | tx] per workgroup of the per-pixel kernels (src/vision/pyramid.rs).
@group(0) @binding(6) var<storage, read> tiles: array<vec2<u32>>;
@group(0) @binding(7) var<storage, read_write> smooth_rows_out: array<u32>;

@compute @workgroup_size(16, 16)
fn unpack(@builtin(global_invocation_id) gid: vec3<u32>) {
    let l0 = levels[0];
    if gid.x >= l0.width || gid.y >= l0.height {
        return;
    }
    let i = gid.y * l0.width + gid.x;
    raw[l0.offset + i] = (input_words[i >> 2u] >> ((i & 3u) * 8u)) & 255u;
}

@compute @workgroup_size(16, 16)
fn resample(@builtin(global_invocation_id) gid: vec3<u32>) {
    let dst = levels[step.level];
    let src = levels[step.level - 1u];
    if gid.x >= dst.width || gid.y >= dst.height {
        return;
    }
    let col = taps[step.col_base + gid.x];
    let row = taps[step.row_base + gid.y];
    let x0 = col >> 8u;
    let x1 = min(x0 + 1u, src.width - 1u);
    let wx = col & 255u;
    let y0 = row >> 8u;
    let y1 = min(y0 + 1u, src.height - 1u);
    let wy = row & 255u;
    let r0 = src.offset + y0 * src.width;
    let r1 = src.offset + y1 * src.width;
    let top = (256u - wx) * raw[r0 + x0] + wx * raw[r0 + x1];
    let bottom = (256u - wx) * raw[r1 + x0] + wx * raw[r1 + x1];
    raw[dst.offset + gid.y * dst.width + gid.x] = ((256u - wy) * top + wy * bottom + 32768u) >> 16u;
}

// The pixel (x, y, level) of invocation lid of workgroup t, which covers tiles[t].
fn tile_pixel(t: u32, lid: vec3<u32>) -> vec3<u32> {
    let tile = tiles[t];
    return vec3<u32>((tile.y & 0xffffu) * 16u + lid.x, (tile.y >> 16u) * 16u + lid.y, tile.x);
}

// 1 6 15 20 15 6 1 over seven samples, straight-line (lavapipe runs every branch of a loop body).
fn binomial7(v0: u32, v1: u32, v2: u32, v3: u32, v4: u32, v5: u32, v6: u32) -> u32 {
    return (v0 + v6) + 6u * (v1 + v5) + 15u * (v2 + v4) + 20u * v3;
}

// Separable smoothing, pass 1: exact horizontal sums (clamped borders) of every level.
@compute @workgroup_size(16, 16)
fn smooth_rows(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let t = wg.y * nwg.x + wg.x;
    if t >= arrayLength(&tiles) {
        return;
    }
    let p = tile_pixel(t, lid);
    let level = levels[p.z];
    if p.x >= level.width || p.y >= level.height {
        return;
    }
    let row = level.offset + p.y * level.width;
    let x = i32(p.x);
    let last = i32(level.width) - 1;
    let v = array<u32, 7>(
        raw[row + u32(clamp(x - 3, 0, last))],
        raw[row + u32(clamp(x - 2, 0, last))],
        raw[row + u32(clamp(x - 1, 0, last))],
        raw[row + p.x],
        raw[row + u32(clamp(x + 1, 0, last))],
        raw[row + u32(clamp(x + 2, 0, last))],
        raw[row + u32(clamp(x + 3, 0, last))],
    );
    smooth_rows_out[row + p.x] = binomial7(v[0], v[1], v[2], v[3], v[4], v[5], v[6]);
}

// Pass 2: vertical sums of the row sums and the single rounding, equal to the 2-D filter.
@compute @workgroup_size(16, 16)
fn smooth_columns(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let t = wg.y * nwg.x + wg.x;
    if t >= arrayLength(&tiles) {
        return;
    }
    let p = tile_pixel(t, lid);
    let level = levels[p.z];
    if p.x >= level.width || p.y >= level.height {
        return;
    }
    let w = level.width;
    let col = level.offset + p.x;
    let y = i32(p.y);
    let last = i32(level.height) - 1;
    let v = array<u32, 7>(
        smooth_rows_out[col + u32(clamp(y - 3, 0, last)) * w],
        smooth_rows_out[col + u32(clamp(y - 2, 0, last)) * w],
        smooth_rows_out[col + u32(clamp(y - 1, 0, last)) * w],
        smooth_rows_out[col + p.y * w],
        smooth_rows_out[col + u32(clamp(y + 1, 0, last)) * w],
        smooth_rows_out[col + u32(clamp(y + 2, 0, last)) * w],
        smooth_rows_out[col + u32(clamp(y + 3, 0, last)) * w],
    );
    let sum = binomial7(v[0], v[1], v[2], v[3], v[4], v[5], v[6]);
    smooth_out[col + p.y * w] = (sum + 2048u) >> 12u;
}
