// Batched RANSAC hypothesis scoring: one workgroup per hypothesis, 256 invocations striding over
// the correspondences, integer partial sums reduced in workgroup memory (integer sums do not
// depend on the order, so the result is deterministic).
//
// Semantics are those of `geometry::scorer` (its module docs): centred f32 correspondences,
// models normalised and rounded to f32 on the host, quantised MSAC cost 0..=256 per point.
// With `blocks` > 0 it also counts the inliers of each block of `block_len` correspondences
// (the blocks of the early-rejection test, which the host applies) into
// `counts[h * blocks + b]`.

struct Params {
    count: u32,        // correspondences
    num_models: u32,   // hypotheses in this dispatch
    kind: u32,         // 0 = fundamental, 1 = homography
    t2: f32,           // threshold², px²
    zero: u32,         // always 0; see `exact`
    blocks: u32,       // blocks to count inliers in (0: none)
    block_len: u32,    // correspondences per block (`REJECTION_BLOCK` on the host)
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> models: array<f32>;
@group(0) @binding(2) var<storage, read_write> scores: array<vec2<u32>>;
@group(0) @binding(3) var<uniform> params: Params;
@group(0) @binding(4) var<storage, read_write> counts: array<atomic<u32>>;


const OUTLIER_COST: u32 = 256u;
const WG: u32 = 256u;

var<workgroup> cost_partial: array<u32, 256>;
var<workgroup> inlier_partial: array<u32, 256>;

// A product rounded to f32 before it is used. Drivers may contract `a * b + c` into a fused
// multiply-add (one rounding instead of two), which the CPU reference does not do; passing the
// product through an integer XOR with a value only known at run time (always 0) forbids that.
fn exact(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) ^ params.zero);
}

// Largest k in 0..=255 with (k/256)·tg ≤ e2, by an 8-step binary search.
fn quantised_inlier_cost(e2: f32, tg: f32) -> u32 {
    var k = 0u;
    var bit = 128u;
    while (bit > 0u) {
        let c = k + bit;
        if (c <= 255u && (f32(c) * 0.00390625) * tg <= e2) {
            k = c;
        }
        bit = bit >> 1u;
    }
    return k;
}

@compute @workgroup_size(256)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let h = wg.x;
    var m: array<f32, 9>;
    for (var i = 0u; i < 9u; i++) {
        m[i] = models[min(h, params.num_models - 1u) * 9u + i];
    }
    var cost = 0u;
    var inliers = 0u;
    for (var j = lid; j < params.count; j += WG) {
        let p = points[j];
        let xc = p.x;
        let yc = p.y;
        let xd = p.z;
        let yd = p.w;
        var e2: f32;
        var g: f32;
        var valid: bool;
        if (params.kind == 0u) {
            let l0 = (exact(m[0] * xc) + exact(m[1] * yc)) + m[2];
            let l1 = (exact(m[3] * xc) + exact(m[4] * yc)) + m[5];
            let l2 = (exact(m[6] * xc) + exact(m[7] * yc)) + m[8];
            let n0 = (exact(m[0] * xd) + exact(m[3] * yd)) + m[6];
            let n1 = (exact(m[1] * xd) + exact(m[4] * yd)) + m[7];
            let e = (exact(xd * l0) + exact(yd * l1)) + l2;
            e2 = e * e;
            g = ((exact(l0 * l0) + exact(l1 * l1)) + exact(n0 * n0)) + exact(n1 * n1);
            valid = g > 0.0;
        } else {
            let u = (exact(m[0] * xc) + exact(m[1] * yc)) + m[2];
            let v = (exact(m[3] * xc) + exact(m[4] * yc)) + m[5];
            let w = (exact(m[6] * xc) + exact(m[7] * yc)) + m[8];
            let du = u - exact(xd * w);
            let dv = v - exact(yd * w);
            e2 = exact(du * du) + exact(dv * dv);
            g = w * w;
            valid = w > 0.0;
        }
        let tg = params.t2 * g;
        if (valid && e2 <= tg) {
            cost += quantised_inlier_cost(e2, tg);
            inliers += 1u;
            let b = j / params.block_len;
            if (b < params.blocks && h < params.num_models) {
                atomicAdd(&counts[h * params.blocks + b], 1u);
            }
        } else {
            cost += OUTLIER_COST;
        }
    }
    cost_partial[lid] = cost;
    inlier_partial[lid] = inliers;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride = stride >> 1u) {
        if (lid < stride) {
            cost_partial[lid] += cost_partial[lid + stride];
            inlier_partial[lid] += inlier_partial[lid + stride];
        }
        workgroupBarrier();
    }
    if (lid == 0u && h < params.num_models) {
        scores[h] = vec2<u32>(cost_partial[0], inlier_partial[0]);
    }
}
