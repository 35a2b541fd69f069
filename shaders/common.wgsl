// Structs shared by the front-end stages, prepended to each stage's source at load
// (`vision::wgsl_with_common!`) and in tests/vision/shaders.rs, so that their layout lives in one
// place. Each mirrors a #[repr(C)] Rust struct: `Level` the per-level entry of the packed
// pyramid (src/vision/pyramid.rs), `Keypoint` vision::types::Keypoint, `DetectLevel` the
// per-level detection entry and `DetectParams` the uniforms of the FAST, selection and
// same-point kernels (both src/vision/select.rs).

struct Level {
    width: u32,
    height: u32,
    offset: u32,
    pad: u32,
}

struct Keypoint {
    x: u32,
    y: u32,
    level: u32,
    score: u32,
    sub_x: i32,
    sub_y: i32,
    angle_bin: u32,
    pad: u32,
}

struct DetectLevel {
    width: u32,
    height: u32,
    offset: u32,
    slot_base: u32,
    cells_x: u32,
    cells_y: u32,
    budget: u32,
    pad: u32,
}

struct DetectParams {
    n_levels: u32,
    threshold: u32,
    cell_size: u32,
    per_cell: u32,
    max_features: u32,
    total_slots: u32,
    duplicate_radius2: u32,
    pad: u32,
}
