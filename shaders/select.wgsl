// Spatially spread, deterministic selection of suppressed FAST corners (semantics in
// src/vision/select.rs). No atomic append: `cell_select` fills fixed per-cell slots with the
// best `per_cell` corners (a workgroup per cell, atomicMax over unique keys), `level_rank` ranks
// each slot among its level's slots by (score desc, y, x) and counts, `plan` (one invocation)
// turns counts and histograms into per-level quotas and output bases, `emit` writes each kept
// slot at base + rank. Atomics only add or take maxima, so the result does not depend on order.
// `Level`, `Keypoint`, `DetectLevel`, `DetectParams`: shaders/common.wgsl, prepended at load.

const EMPTY: u32 = 0xffffffffu;
const GROUP: u32 = 64u;

@group(0) @binding(0) var<storage, read> suppressed: array<u32>;
@group(0) @binding(1) var<storage, read> dlevels: array<DetectLevel>;
@group(0) @binding(2) var<uniform> params: DetectParams;
@group(0) @binding(3) var<storage, read_write> slot_score: array<u32>;
@group(0) @binding(4) var<storage, read_write> slot_pos: array<u32>;
@group(0) @binding(5) var<storage, read_write> ranks: array<u32>;
// [0, n_levels): valid slots per level; then 256 bins per level: leftover slots per score.
@group(0) @binding(6) var<storage, read_write> tallies: array<atomic<u32>>;
// [0, n_levels): slots kept per level; [n_levels, 2 n_levels): output base per level.
@group(0) @binding(7) var<storage, read_write> plan_out: array<u32>;
@group(0) @binding(8) var<storage, read_write> keypoints: array<Keypoint>;
@group(0) @binding(9) var<storage, read_write> count: array<u32>;

var<workgroup> best_key: atomic<u32>;
var<workgroup> chosen: u32;

// The best four keys below `below` among this invocation's pixels of the cell (lid, lid +
// GROUP, ...), best first, 0 where there are fewer; `more` when there were more than four.
struct Top4 {
    keys: vec4<u32>,
    more: bool,
}

fn scan_top4(level: DetectLevel, cell: vec2<u32>, lid: u32, below: u32) -> Top4 {
    let cs = params.cell_size;
    var m = vec4<u32>(0u);
    var n = 0u;
    for (var i = lid; i < cs * cs; i += GROUP) {
        let x = cell.x * cs + i % cs;
        let y = cell.y * cs + i / cs;
        if x < level.width && y < level.height {
            let s = suppressed[level.offset + y * level.width + x] & 255u;
            // Key: score in the top 8 bits, then the inverted in-cell index (lower index wins).
            let key = select(0u, (s << 24u) | (0xffffffu - i), s > 0u && ((s << 24u) | (0xffffffu - i)) < below);
            // Insertion into the sorted four by selects (keys are unique).
            m.w = select(m.w, select(key, m.z, key > m.z), key > m.w);
            m.z = select(m.z, select(key, m.y, key > m.y), key > m.z);
            m.y = select(m.y, select(key, m.x, key > m.x), key > m.y);
            m.x = select(m.x, key, key > m.x);
            n += u32(key > 0u);
        }
    }
    return Top4(m, n > 4u);
}

// A cell's best per_cell corners, best first: each invocation scans its pixels once for its
// best four, and per round the workgroup takes the maximum of the invocations' heads (an
// invocation that runs out of its four rescans below its last taken key).
@compute @workgroup_size(64)
fn cell_select(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let level = dlevels[wg.z];
    if wg.x >= level.cells_x || wg.y >= level.cells_y {
        return;
    }
    let cs = params.cell_size;
    let slot0 = level.slot_base + (wg.y * level.cells_x + wg.x) * params.per_cell;
    var top = scan_top4(level, wg.xy, lid, EMPTY);
    for (var k = 0u; k < params.per_cell; k++) {
        if lid == 0u {
            atomicStore(&best_key, 0u);
        }
        workgroupBarrier();
        atomicMax(&best_key, top.keys.x);
        workgroupBarrier();
        if lid == 0u {
            let key = atomicLoad(&best_key);
            chosen = key;
            if key == 0u {
                slot_score[slot0 + k] = 0u;
                slot_pos[slot0 + k] = EMPTY;
            } else {
                let i = 0xffffffu - (key & 0xffffffu);
                let x = wg.x * cs + i % cs;
                let y = wg.y * cs + i / cs;
                slot_score[slot0 + k] = key >> 24u;
                slot_pos[slot0 + k] = y * level.width + x;
            }
        }
        workgroupBarrier();
        let taken = chosen;
        if taken != 0u && top.keys.x == taken {
            top.keys = vec4<u32>(top.keys.yzw, 0u);
            if top.keys.x == 0u && top.more {
                top = scan_top4(level, wg.xy, lid, taken);
            }
        }
    }
}

fn flat_id(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.y * groups.x * GROUP + gid.x;
}

fn level_of(slot: u32) -> u32 {
    var l = 0u;
    for (var j = 1u; j < params.n_levels; j++) {
        if slot >= dlevels[j].slot_base {
            l = j;
        }
    }
    return l;
}

fn level_slots(l: u32) -> u32 {
    let level = dlevels[l];
    return level.cells_x * level.cells_y * params.per_cell;
}

@compute @workgroup_size(64)
fn level_rank(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let slot = flat_id(gid, groups);
    if slot >= params.total_slots {
        return;
    }
    let s = slot_score[slot];
    if s == 0u {
        ranks[slot] = EMPTY;
        return;
    }
    let pos = slot_pos[slot];
    let l = level_of(slot);
    let level = dlevels[l];
    let end = level.slot_base + level_slots(l);
    var rank = 0u;
    for (var t = level.slot_base; t < end; t++) {
        let st = slot_score[t];
        if st > s || (st == s && slot_pos[t] < pos) {
            rank += 1u;
        }
    }
    ranks[slot] = rank;
    atomicAdd(&tallies[l], 1u);
    if rank >= level.budget {
        atomicAdd(&tallies[params.n_levels + l * 256u + s], 1u);
    }
}

@compute @workgroup_size(1)
fn plan() {
    let n = params.n_levels;
    var spare = params.max_features;
    for (var l = 0u; l < n; l++) {
        let kept = min(dlevels[l].budget, atomicLoad(&tallies[l]));
        plan_out[l] = kept;
        spare -= min(kept, spare);
    }
    // Unused budget goes to the best leftovers of any level: score desc, then level, then
    // (y, x), which within a level is its rank order, so each level keeps a prefix of its ranks.
    for (var s = 255u; s > 0u; s--) {
        for (var l = 0u; l < n; l++) {
            let take = min(atomicLoad(&tallies[n + l * 256u + s]), spare);
            plan_out[l] += take;
            spare -= take;
        }
    }
    var base = 0u;
    for (var l = 0u; l < n; l++) {
        plan_out[n + l] = base;
        base += plan_out[l];
    }
    count[0] = base;
}

@compute @workgroup_size(64)
fn emit(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let slot = flat_id(gid, groups);
    if slot >= params.total_slots {
        return;
    }
    let rank = ranks[slot];
    if rank == EMPTY {
        return;
    }
    let l = level_of(slot);
    if rank >= plan_out[l] {
        return;
    }
    let level = dlevels[l];
    let pos = slot_pos[slot];
    var kp: Keypoint;
    kp.x = pos % level.width;
    kp.y = pos / level.width;
    kp.level = l;
    kp.score = slot_score[slot];
    // Set by refine_keypoints (fast.wgsl).
    kp.sub_x = 0;
    kp.sub_y = 0;
    kp.angle_bin = 0u;
    kp.pad = 0u;
    keypoints[plan_out[params.n_levels + l] + rank] = kp;
}
