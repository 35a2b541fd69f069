// Brute-force Hamming matching, semantics in src/vision/matching.rs.
//
// best_two: one thread per query holding its 8 words in registers; every thread scans the train
// descriptors in ascending index (strict < keeps the lowest index among equal distances), all
// threads at the same index, so the loads are uniform (no staging in workgroup memory: on
// lavapipe its barriers cost more than they save). Run twice: current →
// desired (best and second best) and desired → current (best only is used).
// finalize: ratio test in integers and the optional mutual check, one thread per query.
//
// The two entry points reuse binding numbers on distinct variables (each binds 0..4 by position).

const GROUP: u32 = 64u;
const NO_SECOND: u32 = 65536u;
const NONE: u32 = 0xffffffffu;

// --- best_two ---
// Descriptors as two vec4<u32> each (words 0..3, 4..7).
@group(0) @binding(0) var<storage, read> query_desc: array<vec4<u32>>;
@group(0) @binding(1) var<storage, read> query_count: array<u32>;
@group(0) @binding(2) var<storage, read> train_desc: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> train_count: array<u32>;
// Per query: (best train index, best distance, second distance, 0).
@group(0) @binding(4) var<storage, read_write> best_out: array<vec4<u32>>;
// Same-point group of every train descriptor: the second best is taken outside the best's group.
@group(0) @binding(5) var<storage, read> train_group: array<u32>;

var<workgroup> train_n: u32;

@compute @workgroup_size(64)
fn best_two(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let q = (wid.y * nwg.x + wid.x) * GROUP + lid;
    let n_query = min(min(query_count[0], arrayLength(&query_desc) / 2u), arrayLength(&best_out));
    if lid == 0u {
        train_n = min(train_count[0], arrayLength(&train_desc) / 2u);
    }
    let n_train = workgroupUniformLoad(&train_n);
    let live = q < n_query;
    var lo = vec4<u32>(0u);
    var hi = vec4<u32>(0u);
    if live {
        lo = query_desc[2u * q];
        hi = query_desc[2u * q + 1u];
    }
    var best = NO_SECOND;
    var second = NO_SECOND;
    var index = NONE;
    var best_group = NONE;
    if live {
        for (var j = 0u; j < n_train; j++) {
            let c = countOneBits(lo ^ train_desc[2u * j]) + countOneBits(hi ^ train_desc[2u * j + 1u]);
            let d = c.x + c.y + c.z + c.w;
            // Invariant: second = the smallest distance seen outside best_group's group.
            // Selects, not branches: lavapipe would run every branch for every lane.
            let g = select(j, train_group[j], j < arrayLength(&train_group));
            let better = d < best;
            let outside = g != best_group;
            second = select(second, select(min(second, d), best, better), outside);
            best = select(best, d, better);
            index = select(index, j, better);
            best_group = select(best_group, g, better);
        }
    }
    if live {
        best_out[q] = vec4<u32>(index, best, second, 0u);
    }
}

// --- finalize ---
struct Params {
    ratio_q10: u32,
    mutual: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<storage, read> forward: array<vec4<u32>>;
@group(0) @binding(1) var<storage, read> backward: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> current_count: array<u32>;
@group(0) @binding(3) var<uniform> params: Params;
// Per query: (desired index or NONE, best distance).
@group(0) @binding(4) var<storage, read_write> result: array<vec2<u32>>;
// Same-point group of every query: the mutual check accepts a backward best of the same group.
@group(0) @binding(5) var<storage, read> query_group: array<u32>;

@compute @workgroup_size(64)
fn finalize(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let q = (wid.y * nwg.x + wid.x) * 64u + lid;
    if q >= min(min(current_count[0], arrayLength(&forward)), arrayLength(&result)) {
        return;
    }
    let f = forward[q];
    var matched = f.x != NONE && f.y * 1024u < params.ratio_q10 * f.z;
    if matched && params.mutual != 0u {
        matched = false;
        if f.x < arrayLength(&backward) {
            let back = backward[f.x].x;
            matched = back == q
                || (back < arrayLength(&query_group) && q < arrayLength(&query_group)
                    && query_group[back] == query_group[q]);
        }
    }
    result[q] = vec2<u32>(select(NONE, f.x, matched), f.y);
}
