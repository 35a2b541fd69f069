// 256-bit rotated binary descriptor: bit i is set when smoothed(p + a_i) < smoothed(p + b_i), with
// the test offsets (a_i, b_i) of the keypoint's angle bin looked up in a host-built table of
// rotated, rounded integer offsets (src/vision/pattern.rs). Bit i is bit i % 32 of word i / 32.
//
// 8 threads per keypoint, one per output word; a workgroup of 64 serves 8 keypoints. Reads,
// the level index and the angle bin are clamped exactly as in the CPU reference
// (src/vision/descriptor.rs).
// `Level`, `Keypoint`, `DetectLevel`: shaders/common.wgsl, prepended at load.

const WORDS: u32 = 8u;
const TESTS: u32 = 256u;

@group(0) @binding(0) var<storage, read> smoothed: array<u32>;
@group(0) @binding(1) var<storage, read> levels: array<Level>;
@group(0) @binding(2) var<storage, read> keypoints: array<Keypoint>;
@group(0) @binding(3) var<storage, read> count: array<u32>;
// Per bin, 256 tests packed as signed bytes (ax, ay, bx, by), ax lowest.
@group(0) @binding(4) var<storage, read> pattern: array<u32>;
@group(0) @binding(5) var<storage, read_write> descriptors: array<u32>;

fn byte_at(w: u32, shift: u32) -> i32 {
    return bitcast<i32>(w << (24u - shift)) >> 24u;
}

@compute @workgroup_size(64)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let thread = (wid.y * nwg.x + wid.x) * 64u + lid;
    let index = thread / WORDS;
    let word = thread % WORDS;
    let capacity = min(arrayLength(&keypoints), arrayLength(&descriptors) / WORDS);
    let n_levels = arrayLength(&levels);
    let bins = arrayLength(&pattern) / TESTS;
    if index >= min(count[0], capacity) || n_levels == 0u || bins == 0u {
        return;
    }
    let kp = keypoints[index];
    let level = levels[min(kp.level, n_levels - 1u)];
    let max_x = i32(level.width) - 1;
    let max_y = i32(level.height) - 1;
    let cx = i32(min(kp.x, level.width - 1u));
    let cy = i32(min(kp.y, level.height - 1u));
    let base = min(kp.angle_bin, bins - 1u) * TESTS + word * 32u;
    var bits = 0u;
    for (var i = 0u; i < 32u; i++) {
        let t = pattern[base + i];
        let ax = clamp(cx + byte_at(t, 0u), 0, max_x);
        let ay = clamp(cy + byte_at(t, 8u), 0, max_y);
        let bx = clamp(cx + byte_at(t, 16u), 0, max_x);
        let by = clamp(cy + byte_at(t, 24u), 0, max_y);
        let a = smoothed[level.offset + u32(ay) * level.width + u32(ax)];
        let b = smoothed[level.offset + u32(by) * level.width + u32(bx)];
        bits |= select(0u, 1u << i, a < b);
    }
    descriptors[index * WORDS + word] = bits;
}
