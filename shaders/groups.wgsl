// Same-point group labels of selected keypoints (semantics in src/vision/select.rs,
// `same_point_groups`): one thread per keypoint; keypoints are ordered by level, so the
// candidates on the next finer level sit just before the keypoint's own level.
// `Level`, `Keypoint`, `DetectLevel`, `DetectParams`: shaders/common.wgsl, prepended at load.

@group(0) @binding(0) var<storage, read> keypoints: array<Keypoint>;
@group(0) @binding(1) var<storage, read> dlevels: array<DetectLevel>;
@group(0) @binding(2) var<uniform> params: DetectParams;
@group(0) @binding(3) var<storage, read> count: array<u32>;
@group(0) @binding(4) var<storage, read_write> groups: array<u32>;

// |(2p + 1)·n_m − (2q + 1)·n| ≤ r2 · max(n, n_m): level-0 centres within r2/2 coarser pixels.
fn near(p: u32, q: u32, n: u32, n_m: u32) -> bool {
    let a = (2u * p + 1u) * n_m;
    let b = (2u * q + 1u) * n;
    return max(a, b) - min(a, b) <= params.duplicate_radius2 * max(n, n_m);
}

@compute @workgroup_size(64)
fn same_point_groups(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = gid.y * nwg.x * 64u + gid.x;
    let n = min(min(count[0], arrayLength(&keypoints)), arrayLength(&groups));
    if j >= n {
        return;
    }
    let kp = keypoints[j];
    var label = j;
    if kp.level > 0u && params.duplicate_radius2 > 0u {
        let level = dlevels[kp.level];
        let finer = dlevels[kp.level - 1u];
        // Walk back over the own level, then the finer level; the last hit is the lowest index.
        var i = j;
        loop {
            if i == 0u {
                break;
            }
            i -= 1u;
            let q = keypoints[i];
            if q.level + 1u < kp.level {
                break;
            }
            if q.level + 1u == kp.level
                && near(kp.x, q.x, level.width, finer.width)
                && near(kp.y, q.y, level.height, finer.height) {
                label = i;
            }
        }
    }
    groups[j] = label;
}
