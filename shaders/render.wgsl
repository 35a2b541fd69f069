// Offscreen rendering of textured quads: one invocation per packed output word (4 pixels,
// little-endian, row-major, no row padding), so no two invocations write the same word.
//
// Semantics are those of `render::cpu` (the CPU reference), line for line: per-quad affine
// plane functions in f32 built on the host, every product rounded on its own (`exact`), the
// texture cell found by comparisons of correctly rounded products (never by trusting the
// division), integer texture, integer mean and integer noise. See src/render/mod.rs.

struct RenderQuad {
    q: vec4<f32>,    // q = (q.x·x + q.y·y) + q.z; q.w = cells_u as f32
    u: vec4<f32>,    // A_u likewise; u.w = cells_v as f32
    v: vec4<f32>,    // A_v likewise
    tex: vec4<u32>,  // cells_u, cells_v, seed, unused
    bbox: vec4<u32>, // inclusive pixel box x0, y0, x1, y1
}

struct RenderParams {
    width: u32,
    height: u32,
    quad_count: u32,
    samples: u32,      // S: S×S samples per pixel
    zero: u32,         // always 0; see `exact`
    background: u32,
    sigma_q: u32,      // noise sigma in 1/256 grey levels (0: none)
    noise_lo: u32,
    noise_hi: u32,
    words: u32,        // ceil(width·height/4)
    pad0: u32,
    pad1: u32,
    offsets: vec4<f32>, // sample offsets (i + 0.5)/S − 0.5
}

@group(0) @binding(0) var<storage, read> quads: array<RenderQuad>;
@group(0) @binding(1) var<uniform> rp: RenderParams;
@group(0) @binding(2) var<storage, read_write> frame: array<u32>;

const MAX_INVERSE_DEPTH: f32 = 20.0; // 1 / (near = 0.05 m)

// A product rounded to f32 before it is used. Drivers may contract `a * b + c` into a fused
// multiply-add (one rounding instead of two), which the CPU reference does not do; passing the
// product through an integer XOR with a value only known at run time (always 0) forbids that.
fn exact(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) ^ rp.zero);
}

// lowbias32, as `render::scene::mix32`.
fn mix32(x0: u32) -> u32 {
    var x = x0;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

fn cell_hash(seed: u32, scale: u32, ku: u32, kv: u32) -> u32 {
    let h0 = mix32(seed ^ (scale * 0x9e3779b9u + 0x632be5abu));
    let h1 = mix32(h0 ^ ku);
    return mix32(h1 + kv * 0x85ebca6bu);
}

// As `render::scene::texture_grey`.
fn texture_grey(seed: u32, ku: u32, kv: u32) -> u32 {
    let fine = cell_hash(seed, 0u, ku, kv) & 255u;
    let mid = cell_hash(seed, 1u, ku >> 2u, kv >> 2u) & 255u;
    let coarse = cell_hash(seed, 2u, ku >> 4u, kv >> 4u) & 255u;
    let sum = i32(fine * 4u + mid * 8u + coarse * 4u);
    let grey = 128 + (((sum - 2040) * 340) >> 12u);
    return u32(clamp(grey, 15, 240));
}

// The k with fl(k·q) ≤ a < fl((k+1)·q), given 0 ≤ a < fl(cells·q): the estimate is within ±1.
fn cell_index(a: f32, q: f32, cells: u32) -> u32 {
    let k = u32(clamp(floor(a / q), 0.0, f32(cells - 1u)));
    if (a < exact(f32(k) * q)) {
        return k - 1u;
    }
    if (a >= exact(f32(k + 1u) * q)) {
        return k + 1u;
    }
    return k;
}

// Grey of one sample at (x, y) of pixel (px, py): the hit with the largest q, ties to the
// lowest quad index; the background without one.
fn sample_grey(px: u32, py: u32, x: f32, y: f32) -> u32 {
    var best = rp.quad_count;
    var best_q = 0.0;
    var best_u = 0.0;
    var best_v = 0.0;
    for (var i = 0u; i < rp.quad_count; i++) {
        let b = quads[i].bbox;
        if (px < b.x || py < b.y || px > b.z || py > b.w) {
            continue;
        }
        let r = quads[i];
        let q = (exact(r.q.x * x) + exact(r.q.y * y)) + r.q.z;
        // best_q ≥ 0, so this also asks q > 0 (in front); a q not above best_q cannot win.
        if (!(q > best_q && q <= MAX_INVERSE_DEPTH)) {
            continue;
        }
        let au = (exact(r.u.x * x) + exact(r.u.y * y)) + r.u.z;
        let av = (exact(r.v.x * x) + exact(r.v.y * y)) + r.v.z;
        if (au >= 0.0 && au < exact(r.q.w * q) && av >= 0.0 && av < exact(r.u.w * q)) {
            best = i;
            best_q = q;
            best_u = au;
            best_v = av;
        }
    }
    if (best == rp.quad_count) {
        return rp.background;
    }
    let t = quads[best].tex;
    let ku = cell_index(best_u, best_q, t.x);
    let kv = cell_index(best_v, best_q, t.y);
    return texture_grey(t.z, ku, kv);
}

// As `render::cpu::noise_offset`: 12 hashed 16-bit uniforms, centred, times sigma, rounded.
fn noise_offset(index: u32) -> i32 {
    var sum = 0u;
    for (var k = 0u; k < 6u; k++) {
        let h0 = mix32(rp.noise_lo + k * 0x9e3779b9u);
        let h = mix32(mix32(h0 ^ rp.noise_hi) ^ index);
        sum += (h & 0xffffu) + (h >> 16u);
    }
    let centred = i32(sum) - 393210;
    return (centred * i32(rp.sigma_q) + (1 << 23u)) >> 24u;
}

fn shade(px: u32, py: u32) -> u32 {
    let s = rp.samples;
    var sum = 0u;
    for (var j = 0u; j < s; j++) {
        let y = f32(py) + rp.offsets[j];
        for (var i = 0u; i < s; i++) {
            let x = f32(px) + rp.offsets[i];
            sum += sample_grey(px, py, x, y);
        }
    }
    let n = s * s;
    let mean = (sum + n / 2u) / n;
    if (rp.sigma_q == 0u) {
        return mean;
    }
    let index = py * rp.width + px;
    return u32(clamp(i32(mean) + noise_offset(index), 0, 255));
}

@compute @workgroup_size(64)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let word = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (word >= rp.words) {
        return;
    }
    let n = rp.width * rp.height;
    var packed = 0u;
    for (var j = 0u; j < 4u; j++) {
        let index = word * 4u + j;
        if (index < n) {
            let px = index % rp.width;
            let py = index / rp.width;
            packed |= shade(px, py) << (8u * j);
        }
    }
    frame[word] = packed;
}
