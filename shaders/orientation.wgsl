// Orientation by intensity centroid: integer moments m10, m01 over the disk of radius 15 around
// each keypoint of the raw level image, then the angle bin whose integer direction vector has
// the largest dot product with (m10, m01), lowest bin on ties. Writes Keypoint.angle_bin in place.
//
// A workgroup of 64 serves 2 keypoints, 32 lanes each: lane r < 31 sums row dy = r - 15, the
// lanes meet in workgroup atomics (integer sums: order does not change the result).
// Reads are clamped to the level, so a bad keypoint cannot read out of it; the CPU reference
// clamps identically (src/vision/orientation.rs).
// `Level`, `Keypoint`, `DetectLevel`: shaders/common.wgsl, prepended at load.

const RADIUS: i32 = 15;
const LANES: u32 = 32u;
const PER_GROUP: u32 = 2u;

@group(0) @binding(0) var<storage, read> raw: array<u32>;
@group(0) @binding(1) var<storage, read> levels: array<Level>;
@group(0) @binding(2) var<storage, read_write> keypoints: array<Keypoint>;
@group(0) @binding(3) var<storage, read> count: array<u32>;
// Direction vector of each angle bin, scaled by 2^9 and rounded (built on the host).
@group(0) @binding(4) var<storage, read> directions: array<vec2<i32>>;

var<workgroup> m10: array<atomic<i32>, 2>;
var<workgroup> m01: array<atomic<i32>, 2>;

@compute @workgroup_size(64)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let group = wid.y * nwg.x + wid.x;
    let slot = lid / LANES;
    let lane = lid % LANES;
    let index = group * PER_GROUP + slot;
    let n = min(count[0], arrayLength(&keypoints));
    let n_levels = arrayLength(&levels);
    let live = index < n && n_levels > 0u;

    var kp: Keypoint;
    var level: Level;
    if live {
        kp = keypoints[index];
        level = levels[min(kp.level, n_levels - 1u)];
        if lane < 31u {
            let max_x = i32(level.width) - 1;
            let max_y = i32(level.height) - 1;
            let cx = i32(min(kp.x, level.width - 1u));
            let cy = i32(min(kp.y, level.height - 1u));
            let dy = i32(lane) - RADIUS;
            let y = clamp(cy + dy, 0, max_y);
            let row = level.offset + u32(y) * level.width;
            var sum_x = 0;
            var sum_y = 0;
            for (var dx = -RADIUS; dx <= RADIUS; dx++) {
                if dx * dx + dy * dy <= RADIUS * RADIUS {
                    let v = i32(raw[row + u32(clamp(cx + dx, 0, max_x))]);
                    sum_x += dx * v;
                    sum_y += dy * v;
                }
            }
            atomicAdd(&m10[slot], sum_x);
            atomicAdd(&m01[slot], sum_y);
        }
    }
    workgroupBarrier();
    if live && lane == 0u {
        let mx = atomicLoad(&m10[slot]);
        let my = atomicLoad(&m01[slot]);
        var best_bin = 0u;
        var best_dot = mx * directions[0].x + my * directions[0].y;
        let bins = arrayLength(&directions);
        for (var k = 1u; k < bins; k++) {
            let d = mx * directions[k].x + my * directions[k].y;
            if d > best_dot {
                best_dot = d;
                best_bin = k;
            }
        }
        keypoints[index].angle_bin = best_bin;
    }
}
