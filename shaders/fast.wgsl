// FAST-9 corners on every pyramid level (semantics documented in src/vision/corners.rs):
// `fast_score` writes the thresholded score map (0 within EDGE of a border), `suppress` keeps
// the score of 3x3 maxima (ties to the lowest row-major index), 0 elsewhere, and after
// selection `refine_keypoints` sets each keypoint's sub-pixel offset from a parabola through
// 1-2-1 weighted raw scores.
//
// lavapipe runs invocations 8 to a SIMD batch and executes both sides of a branch under a
// mask, so code behind a rarely true condition costs as if always true: keep per-pixel kernels
// short and straight, and run rare work where every lane has some.
// `Level`, `Keypoint`, `DetectLevel`, `DetectParams`: shaders/common.wgsl, prepended at load.

const EDGE: u32 = 19u;

@group(0) @binding(0) var<storage, read> raw: array<u32>;
@group(0) @binding(1) var<storage, read> levels: array<Level>;
@group(0) @binding(2) var<uniform> params: DetectParams;
@group(0) @binding(3) var<storage, read_write> scores: array<u32>;
@group(0) @binding(4) var<storage, read_write> suppressed: array<u32>;
@group(0) @binding(5) var<storage, read_write> keypoints: array<Keypoint>;
@group(0) @binding(6) var<storage, read> count: array<u32>;
// [level, ty << 16 | tx] per workgroup of the per-pixel kernels (src/vision/pyramid.rs).
@group(0) @binding(7) var<storage, read> tiles: array<vec2<u32>>;

// The pixel (x, y, level) of invocation lid of workgroup t, which covers tiles[t].
fn tile_pixel(t: u32, lid: vec3<u32>) -> vec3<u32> {
    let tile = tiles[t];
    return vec3<u32>((tile.y & 0xffffu) * 16u + lid.x, (tile.y >> 16u) * 16u + lid.y, tile.x);
}

fn px(i: i32) -> i32 {
    return i32(raw[u32(i)]);
}

// Ring differences d_i = I(ring_i) - I(p) for the pixel at flat index i of a level of width w.
fn ring(i: i32, w: i32) -> array<i32, 16> {
    let p = px(i);
    var d: array<i32, 16>;
    d[0] = px(i - 3 * w) - p;
    d[1] = px(i - 3 * w + 1) - p;
    d[2] = px(i - 2 * w + 2) - p;
    d[3] = px(i - w + 3) - p;
    d[4] = px(i + 3) - p;
    d[5] = px(i + w + 3) - p;
    d[6] = px(i + 2 * w + 2) - p;
    d[7] = px(i + 3 * w + 1) - p;
    d[8] = px(i + 3 * w) - p;
    d[9] = px(i + 3 * w - 1) - p;
    d[10] = px(i + 2 * w - 2) - p;
    d[11] = px(i + w - 3) - p;
    d[12] = px(i - 3) - p;
    d[13] = px(i - w - 3) - p;
    d[14] = px(i - 2 * w - 2) - p;
    d[15] = px(i - 3 * w - 1) - p;
    return d;
}

// Lanes 1..4 of a, then lane 0 of b: the ring rotated by one sample (two by two, four by b).
fn next1(a: vec4<i32>, b: vec4<i32>) -> vec4<i32> {
    return vec4<i32>(a.y, a.z, a.w, b.x);
}

fn next2(a: vec4<i32>, b: vec4<i32>) -> vec4<i32> {
    return vec4<i32>(a.z, a.w, b.x, b.y);
}

// Minima (or, on negated input, minus the maxima) of the 16 circular windows of 9 samples,
// by doubling (2, 4, 8, then 9): straight-line code with constant indices, so the ring stays
// in registers instead of a per-invocation array indexed at run time.
fn windows_of_nine(r: array<vec4<i32>, 4>) -> array<vec4<i32>, 4> {
    let a = r;
    let two = array<vec4<i32>, 4>(
        min(a[0], next1(a[0], a[1])),
        min(a[1], next1(a[1], a[2])),
        min(a[2], next1(a[2], a[3])),
        min(a[3], next1(a[3], a[0])),
    );
    let four = array<vec4<i32>, 4>(
        min(two[0], next2(two[0], two[1])),
        min(two[1], next2(two[1], two[2])),
        min(two[2], next2(two[2], two[3])),
        min(two[3], next2(two[3], two[0])),
    );
    return array<vec4<i32>, 4>(
        min(min(four[0], four[1]), a[2]),
        min(min(four[1], four[2]), a[3]),
        min(min(four[2], four[3]), a[0]),
        min(min(four[3], four[0]), a[1]),
    );
}

fn arc_score(d: array<i32, 16>) -> u32 {
    let pos = array<vec4<i32>, 4>(
        vec4<i32>(d[0], d[1], d[2], d[3]),
        vec4<i32>(d[4], d[5], d[6], d[7]),
        vec4<i32>(d[8], d[9], d[10], d[11]),
        vec4<i32>(d[12], d[13], d[14], d[15]),
    );
    let neg = array<vec4<i32>, 4>(-pos[0], -pos[1], -pos[2], -pos[3]);
    let lo = windows_of_nine(pos);
    let hi = windows_of_nine(neg);
    let best = max(max(max(lo[0], hi[0]), max(lo[1], hi[1])), max(max(lo[2], hi[2]), max(lo[3], hi[3])));
    return u32(max(max(max(best.x, best.y), max(best.z, best.w)), 0));
}

fn raw_score(i: i32, w: i32) -> i32 {
    return i32(arc_score(ring(i, w)));
}

// The tile's pixels and a 3-pixel apron, staged once per workgroup (two loads per invocation)
// so the 17 ring reads per pixel come from workgroup memory.
const PATCH: u32 = 22u;
var<workgroup> apron: array<i32, 484>;

// Ring differences around patch index k (stride PATCH), as `ring` does on the level.
fn patch_ring(k: i32) -> array<i32, 16> {
    let w = i32(PATCH);
    let p = apron[k];
    var d: array<i32, 16>;
    d[0] = apron[k - 3 * w] - p;
    d[1] = apron[k - 3 * w + 1] - p;
    d[2] = apron[k - 2 * w + 2] - p;
    d[3] = apron[k - w + 3] - p;
    d[4] = apron[k + 3] - p;
    d[5] = apron[k + w + 3] - p;
    d[6] = apron[k + 2 * w + 2] - p;
    d[7] = apron[k + 3 * w + 1] - p;
    d[8] = apron[k + 3 * w] - p;
    d[9] = apron[k + 3 * w - 1] - p;
    d[10] = apron[k + 2 * w - 2] - p;
    d[11] = apron[k + w - 3] - p;
    d[12] = apron[k - 3] - p;
    d[13] = apron[k - w - 3] - p;
    d[14] = apron[k - 2 * w - 2] - p;
    d[15] = apron[k - 3 * w - 1] - p;
    return d;
}

@compute @workgroup_size(16, 16)
fn fast_score(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) lindex: u32,
) {
    let tile = wg.y * nwg.x + wg.x;
    if tile >= arrayLength(&tiles) {
        return;
    }
    let origin = tile_pixel(tile, vec3<u32>(0u));
    let level = levels[origin.z];
    // Apron pixels outside the level are clamped in; they only reach pixels within EDGE of
    // the border, whose score is 0.
    for (var k = lindex; k < PATCH * PATCH; k += 256u) {
        let x = clamp(i32(origin.x + k % PATCH) - 3, 0, i32(level.width) - 1);
        let y = clamp(i32(origin.y + k / PATCH) - 3, 0, i32(level.height) - 1);
        apron[k] = i32(raw[level.offset + u32(y) * level.width + u32(x)]);
    }
    workgroupBarrier();
    let gid = origin + lid;
    if gid.x >= level.width || gid.y >= level.height {
        return;
    }
    let out = level.offset + gid.y * level.width + gid.x;
    if gid.x < EDGE || gid.y < EDGE || gid.x + EDGE >= level.width || gid.y + EDGE >= level.height {
        scores[out] = 0u;
        return;
    }
    let w = i32(PATCH);
    let i = i32((lid.y + 3u) * PATCH + lid.x + 3u);
    let p = apron[i];
    let t = i32(min(params.threshold, 255u));
    let n = apron[i - 3 * w];
    let e = apron[i + 3];
    let s = apron[i + 3 * w];
    let west = apron[i - 3];
    let bn = n > p + t;
    let be = e > p + t;
    let bs = s > p + t;
    let bw = west > p + t;
    let dn = n < p - t;
    let de = e < p - t;
    let ds = s < p - t;
    let dw = west < p - t;
    let candidate = (bn && be) || (be && bs) || (bs && bw) || (bw && bn)
        || (dn && de) || (de && ds) || (ds && dw) || (dw && dn);
    var score = 0u;
    if candidate {
        score = arc_score(patch_ring(i));
        if score <= params.threshold {
            score = 0u;
        }
    }
    scores[out] = score;
}

fn parabola_offset(a: i32, c: i32, b: i32) -> i32 {
    let den = 2 * c - a - b;
    if den <= 0 {
        return 0;
    }
    let num = 128 * (b - a);
    let q = (2 * abs(num) + den) / (2 * den);
    return clamp(sign(num) * q, -128, 128);
}

@compute @workgroup_size(16, 16)
fn suppress(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let tile = wg.y * nwg.x + wg.x;
    if tile >= arrayLength(&tiles) {
        return;
    }
    let gid = tile_pixel(tile, lid);
    let level = levels[gid.z];
    if gid.x >= level.width || gid.y >= level.height {
        return;
    }
    let out = level.offset + gid.y * level.width + gid.x;
    let s = scores[out];
    // Scores are 0 within EDGE of the border, so the neighbours below stay inside the level.
    if s == 0u {
        suppressed[out] = 0u;
        return;
    }
    let w = level.width;
    let keep = scores[out - w - 1u] < s && scores[out - w] < s && scores[out - w + 1u] < s
        && scores[out - 1u] < s && scores[out + 1u] <= s && scores[out + w - 1u] <= s
        && scores[out + w] <= s && scores[out + w + 1u] <= s;
    suppressed[out] = select(0u, s, keep);
}

// Sub-pixel offsets of the selected keypoints only: 9 ring scores per corner is the costliest
// step of detection, and most survivors of suppression are not selected.
@compute @workgroup_size(64)
fn refine_keypoints(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = gid.y * nwg.x * 64u + gid.x;
    if j >= min(count[0], arrayLength(&keypoints)) {
        return;
    }
    let kp = keypoints[j];
    let level = levels[kp.level];
    let iw = i32(level.width);
    let i = i32(level.offset + kp.y * level.width + kp.x);
    // Named values, no per-invocation array: lavapipe keeps them in registers.
    let r0 = raw_score(i - iw - 1, iw);
    let r1 = raw_score(i - iw, iw);
    let r2 = raw_score(i - iw + 1, iw);
    let r3 = raw_score(i - 1, iw);
    let r4 = raw_score(i, iw);
    let r5 = raw_score(i + 1, iw);
    let r6 = raw_score(i + iw - 1, iw);
    let r7 = raw_score(i + iw, iw);
    let r8 = raw_score(i + iw + 1, iw);
    keypoints[j].sub_x = parabola_offset(r0 + 2 * r3 + r6, r1 + 2 * r4 + r7, r2 + 2 * r5 + r8);
    keypoints[j].sub_y = parabola_offset(r0 + 2 * r1 + r2, r3 + 2 * r4 + r5, r6 + 2 * r7 + r8);
}
