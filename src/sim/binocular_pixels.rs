//! `binocular-eye-to-hand` in pixel mode: the law's measurements come only from rendered
//! images of the two fixed cameras.
//!
//! The workcell is textured geometry seen by both cameras with their true poses and K
//! (scaled to the image size, same field of view): a floor, a back wall, boxes around the
//! table, and the table, whose top carries eight flat markers (its four corners and four edge
//! midpoints); the end effector carries one flat marker centred on its position. Frames are
//! rendered on the CPU for both backends. In each view the markers are found by their grey,
//! with sub-pixel coverage-weighted centroids; the target is the image of the table centre,
//! where the lines through opposite table markers meet (perspective keeps the lines and their
//! common point); the fundamental matrix of the pair, for the law's epipolar guard, comes from
//! the front end's matches between the two cameras' first frames (on the chosen backend)
//! through the geometry module's estimator. A marker outside a view, at its border, or not on
//! its flat surround (partly hidden) is not detected; the true position scores the run only.
//!
//! Layout (world frame of the rig: z up, metres; h the height of a marker's point):
//!
//! ```text
//!  z = h          marker square (`WorkcellDesign::marker_side_m`), one flat grey
//!  z = h − 0.1 mm end effector: its plate, a flat grey (the marker's known surround)
//!  z = h − 2 mm   table markers: their pads, one flat grey each (which names the marker)
//!  z = −3 mm      table top (textured); the table markers' h is 0, the target's height
//!  z = −0.75 m    floor; back wall at y = BACK_WALL_Y_M; boxes (all textured)
//! ```
//!
//! Detection is robust because nothing else comes near the markers' greys: every textured
//! quad has at most 16×16 cells (one coarse block of `texture_grey`) and a seed chosen so that
//! all of its cells lie in `TEXTURE_BAND`, while the end-effector marker has the brightest
//! grey the texture makes (240) and the table markers the darkest (15); a marker also needs a
//! flat surround of its kind's grey. All markers have one shape and orientation (horizontal
//! squares centred on their points), so at the target the perspective bias of a centroid
//! (about 0.05 px: a slanted square's centroid is not the image of its centre) is the same
//! for the end effector as for the table centre and cancels to first order. What remains is
//! the sampling of edges (`WorkcellDesign::supersample`): about 0.02 px per marker, which at
//! 320×240 is 0.05–0.15 mm at the target.
//!
//! Only the end effector moves and nothing lies between it and a camera, so each frame is
//! the fixed scene's view (rendered once) with the end effector's screen box re-rendered and
//! the renderer's noise for the frame added: the very frame `render_cpu` gives for the whole
//! scene (`tests::composite_frame_is_the_full_render`), at a fraction of the cost.

use std::time::Instant;

use image::GrayImage;
use nalgebra::{Point3, Vector3, Vector4};

use super::binocular_run::{
    draw_start, inject_camera_events, summarise, BinocularRun, BinocularScenario, BinocularStep,
};
use super::cartesian::CartesianRobot;
use super::manip_pictures::{BinocularKept, BinocularPictures};
use super::pixel_loop::{frame_noise_seed, StageMeans};
use super::pixel_scenarios::{pixel_frontend_config, scaled_camera, PixelOptions};
use super::stereo_rig::{default_rig, Table};
use crate::control::binocular::{
    epipolar_distance_px, BinocularGains, BinocularServo, PosedCamera, StereoModel,
};
use crate::geometry::rng::{mix64, CounterRng};
use crate::geometry::{estimate_fundamental, Degeneracy, RansacConfig};
use crate::render::scene::texture_grey;
use crate::render::{render_cpu, RenderCamera, RenderOptions, RenderScene, Texture, TexturedQuad};
use crate::vision::frontend::Frontend;
use crate::{Error, Result};

/// Layers below the table's markers: their pads lie two layers below, the table top three.
pub const LAYER_M: f64 = 0.001;
/// The end effector's plate lies this little below its marker, so that the end effector
/// skimming the table (0.1 mm above its markers or more) still shows its plate whole.
pub const PLATE_GAP_M: f64 = 0.0001;
/// Height of the floor (the table's legs end there).
pub const FLOOR_Z_M: f64 = -0.75;
/// The back wall's plane.
pub const BACK_WALL_Y_M: f64 = 1.2;
/// Greys of every textured cell of the workcell (inclusive).
pub const TEXTURE_BAND: (u8, u8) = (40, 215);
/// Marker greys: the end effector's (bright) and the table's (dark), the two ends of what
/// `texture_grey` makes.
pub const END_EFFECTOR_GREY: u8 = 240;
/// See [`END_EFFECTOR_GREY`].
pub const TABLE_MARKER_GREY: u8 = 15;
/// The end effector's plate (a flat surround inside the texture band).
pub const END_EFFECTOR_PLATE_GREY: u8 = 70;
/// The pads under the table's eight markers, in order around the table from corner 0:
/// corner, edge midpoint, corner, ... Each marker is known by its pad.
pub const PAD_GREYS: [u8; 8] = [100, 116, 132, 148, 164, 180, 196, 212];
/// Boxes standing on the floor around the table: x range, y range, top height (metres).
const WORKCELL_BOXES: [([f64; 2], [f64; 2], f64); 7] = [
    ([-0.45, -0.15], [0.6, 0.85], 0.25),
    ([0.2, 0.5], [0.7, 0.95], 0.1),
    ([-0.1, 0.15], [0.95, 1.1], 0.45),
    ([0.55, 0.8], [0.45, 0.7], -0.05),
    ([-0.8, -0.55], [0.4, 0.65], 0.0),
    ([-0.75, -0.45], [-0.3, 0.0], -0.25),
    ([0.5, 0.8], [-0.25, 0.05], -0.2),
];
/// Texture cells of the boxes.
const BOX_CELL_M: f64 = 0.05;
/// What the renderer shows where no quad is hit.
const BACKGROUND_GREY: u8 = 128;
/// Most cells per edge of a textured quad: one coarse block of `texture_grey`, so that a seed
/// can keep the whole quad inside the band.
const TILE_CELLS: u32 = 16;
/// Pixels added around a marker's core for its coverage window: the smallest pad from this
/// range whose outer ring is flat (the marker's partly covered pixels lie inside).
const WINDOW_PAD_PX: std::ops::RangeInclusive<i64> = 2..=8;
/// How far (grey levels) the measured surround may be from the kind's: a marker whose
/// surround is partly something else (another marker's plate in front) is not detected.
const SURROUND_TOLERANCE: f64 = 6.0;
/// Largest noise (grey levels, σ) a flat ring may show: markers are found up to about this
/// image noise.
const MAX_RING_NOISE: f64 = 4.0;
/// Fewest core pixels of a marker.
const MIN_CORE_PX: usize = 3;

/// What pixel mode adds to the binocular summary (flattened into it): first the keys every
/// pixel-mode summary carries, then this scenario's own.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BinocularPixelFigures {
    /// "cpu" or "gpu": where the front end ran (the frames are rendered on the CPU).
    pub backend: String,
    /// Width and height of both cameras' frames (px).
    pub image_size: [u32; 2],
    /// Control steps per wall-clock second over the whole loop (the workcell's set-up, the
    /// fixed views and the pair's F included).
    pub steps_per_second: f64,
    /// The law's matches: markers detected per step, both cameras together (at most 18: the
    /// end effector's and the table's eight in each).
    pub mean_matches: f64,
    /// The law's inliers: inliers of the pair's fundamental matrix (estimated once, from the
    /// front end's matches between the two cameras' first frames), on which the epipolar
    /// guard rests.
    pub mean_inliers: f64,
    /// Frames rendered, both cameras together (two per step).
    pub frames_rendered: usize,
    /// Mean wall-clock milliseconds per step: `render` both frames, `frontend` the marker
    /// detection, `estimate` the image-space target (the table centre's image), `control` the
    /// law's command.
    pub stage_ms: StageMeans,
    /// σ of the Gaussian noise added to every rendered frame (grey levels).
    pub image_noise_grey: f64,
    /// σ of the relative actuation error of the commanded velocity (0 = none).
    pub actuation_noise: f64,
    /// Front-end matches between the two cameras' first frames (the pair's F's input).
    pub pair_matches: usize,
    /// RMS and largest epipolar distance (px) of the true projections of workspace points
    /// under the estimated F (scoring only).
    pub fundamental_check_px: f64,
    /// The largest of those distances (px).
    pub fundamental_check_max_px: f64,
    /// The epipolar guard's tolerance the law used ([`pixel_gains`]).
    pub epipolar_tolerance_px: f64,
    /// Share of the steps in which each camera detected the end-effector marker.
    pub end_effector_detected: [f64; 2],
    /// Share of the steps in which both cameras measured the target (two lines through
    /// opposite table markers in each); the other steps keep the last target.
    pub target_measured: f64,
    /// Wall-clock milliseconds of rendering the fixed scene's two views (once).
    pub fixed_render_ms: f64,
    /// Wall-clock milliseconds of the front end's pair matching (once).
    pub pair_frontend_ms: f64,
}

/// The true rig at another image size: K scaled as the pixel scenarios scale it (same field
/// of view), same poses.
pub fn pixel_rig(width: u32, height: u32) -> Result<StereoModel> {
    let native = default_rig()?;
    let mut cameras = native.cameras;
    for c in &mut cameras {
        c.intrinsics = scaled_camera(&c.intrinsics, width, height)?;
    }
    StereoModel::new(cameras)
}

/// The renderer's camera for a posed camera (same K, same pose).
pub fn render_camera(camera: &PosedCamera) -> Result<RenderCamera> {
    let r = camera
        .camera_from_world
        .rotation
        .to_rotation_matrix()
        .into_inner();
    // Columns of R (camera_from_world) transposed: the camera axes in the world.
    let world_from_camera = [
        [r[(0, 0)], r[(1, 0)], r[(2, 0)]],
        [r[(0, 1)], r[(1, 1)], r[(2, 1)]],
        [r[(0, 2)], r[(1, 2)], r[(2, 2)]],
    ];
    let c = camera.centre_world();
    RenderCamera::new(camera.intrinsics, world_from_camera, [c.x, c.y, c.z])
}

/// A seed whose 1×1-cell texture has exactly `grey`.
pub fn flat_seed(grey: u8) -> Result<u32> {
    for attempt in 0..10_000_000u64 {
        let seed = (mix64(0x666c_6174 ^ attempt.wrapping_mul(0x9E37_79B9_7F4A_7C15)) >> 32) as u32;
        if texture_grey(seed, 0, 0) == grey {
            return Ok(seed);
        }
    }
    Err(Error::InvalidConfig(format!(
        "no texture seed gives the flat grey {grey}"
    )))
}

/// A seed, derived from `base`, whose `cells_u × cells_v` texture keeps every cell in
/// [`TEXTURE_BAND`].
pub fn band_seed(base: u64, cells_u: u32, cells_v: u32) -> Result<u32> {
    let (lo, hi) = TEXTURE_BAND;
    for attempt in 0..10_000_000u64 {
        let seed = (mix64(base ^ attempt.wrapping_mul(0x9E37_79B9_7F4A_7C15)) >> 32) as u32;
        let in_band = (0..cells_v)
            .all(|kv| (0..cells_u).all(|ku| (lo..=hi).contains(&texture_grey(seed, ku, kv))));
        if in_band {
            return Ok(seed);
        }
    }
    Err(Error::InvalidConfig(format!(
        "no texture seed keeps {cells_u}×{cells_v} cells within greys {lo}..={hi}"
    )))
}

fn at(origin: [f64; 3], u: [f64; 3], v: [f64; 3], a: f64, b: f64) -> [f64; 3] {
    [
        origin[0] + a * u[0] + b * v[0],
        origin[1] + a * u[1] + b * v[1],
        origin[2] + a * u[2] + b * v[2],
    ]
}

/// A textured parallelogram with cells of about `cell_m`, split into tiles of at most
/// 16×16 cells, each with its own in-band seed.
fn add_textured(
    scene: &mut RenderScene,
    origin: [f64; 3],
    u: [f64; 3],
    v: [f64; 3],
    cell_m: f64,
    base: u64,
) -> Result<()> {
    let len = |e: [f64; 3]| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    let n_u = ((len(u) / cell_m).round() as u32).max(1);
    let n_v = ((len(v) / cell_m).round() as u32).max(1);
    let (t_u, t_v) = (n_u.div_ceil(TILE_CELLS), n_v.div_ceil(TILE_CELLS));
    let split = |n: u32, t: u32, i: u32| (i * n / t, (i + 1) * n / t);
    for j in 0..t_v {
        let (v0, v1) = split(n_v, t_v, j);
        for i in 0..t_u {
            let (u0, u1) = split(n_u, t_u, i);
            let (a0, a1) = (u0 as f64 / n_u as f64, u1 as f64 / n_u as f64);
            let (b0, b1) = (v0 as f64 / n_v as f64, v1 as f64 / n_v as f64);
            let tile = (j * t_u + i) as u64;
            let tile_base = mix64(base ^ tile.wrapping_mul(0xA24B_AED4_963E_E407));
            let seed = band_seed(tile_base, u1 - u0, v1 - v0)?;
            scene.add_quad(TexturedQuad {
                origin: at(origin, u, v, a0, b0),
                edge_u: at([0.0; 3], u, v, a1 - a0, 0.0),
                edge_v: at([0.0; 3], u, v, 0.0, b1 - b0),
                texture: Texture::new(seed, u1 - u0, v1 - v0)?,
            })?;
        }
    }
    Ok(())
}

/// A flat (one-grey) horizontal rectangle `[x0, x1] × [y0, y1]` at height `z`.
fn add_flat_rect(
    scene: &mut RenderScene,
    x: [f64; 2],
    y: [f64; 2],
    z: f64,
    seed: u32,
) -> Result<()> {
    scene.add_quad(TexturedQuad {
        origin: [x[0], y[0], z],
        edge_u: [x[1] - x[0], 0.0, 0.0],
        edge_v: [0.0, y[1] - y[0], 0.0],
        texture: Texture::new(seed, 1, 1)?,
    })?;
    Ok(())
}

/// A flat horizontal square of `side` centred at `centre`.
fn add_flat_square(scene: &mut RenderScene, c: [f64; 3], side: f64, seed: u32) -> Result<()> {
    let h = 0.5 * side;
    add_flat_rect(
        scene,
        [c[0] - h, c[0] + h],
        [c[1] - h, c[1] + h],
        c[2],
        seed,
    )
}

/// The flat seeds of the marker and surround greys.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MarkerSeeds {
    /// Seed of the end-effector marker ([`END_EFFECTOR_GREY`]).
    pub end_effector: u32,
    /// Seed of the end effector's plate ([`END_EFFECTOR_PLATE_GREY`]).
    pub end_effector_plate: u32,
    /// Seed of the table's markers ([`TABLE_MARKER_GREY`]).
    pub table_marker: u32,
    /// Seeds of the eight pads ([`PAD_GREYS`]).
    pub pads: [u32; 8],
}

impl MarkerSeeds {
    /// Finds a flat seed for every grey ([`flat_seed`]); an error if one has none.
    pub fn find() -> Result<Self> {
        Ok(Self {
            end_effector: flat_seed(END_EFFECTOR_GREY)?,
            end_effector_plate: flat_seed(END_EFFECTOR_PLATE_GREY)?,
            table_marker: flat_seed(TABLE_MARKER_GREY)?,
            pads: {
                let mut pads = [0; 8];
                for (p, g) in pads.iter_mut().zip(PAD_GREYS) {
                    *p = flat_seed(g)?;
                }
                pads
            },
        })
    }
}

/// Sizes of the markers and how finely frames are sampled.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WorkcellDesign {
    /// Side of every marker square (the end effector's and the table's), metres. One size for
    /// all: at the target the end-effector marker's centroid bias equals the table centre's.
    pub marker_side_m: f64,
    /// Side of the flat plate under the end effector's marker: wide enough for a flat ring
    /// of pixels around the marker seen at a slant (the marker is detected only then).
    pub plate_side_m: f64,
    /// Side of the flat pad under each of the table's markers.
    pub pad_side_m: f64,
    /// How far the table top reaches beyond its corners (the corners' pads lie on it).
    pub margin_m: f64,
    /// S×S samples per pixel of every frame: the sampling of the markers' edges is what
    /// limits the final error (4, the renderer's most: about 0.06 mm median, 0.16 mm worst
    /// over 48 table placements at 320×240; 2: 0.3 mm median).
    pub supersample: u32,
}

impl Default for WorkcellDesign {
    fn default() -> Self {
        Self {
            marker_side_m: 0.05,
            plate_side_m: 0.15,
            pad_side_m: 0.15,
            margin_m: 0.08,
            supersample: 4,
        }
    }
}

/// The rendered workcell: the fixed scene (table and its markers, boxes, wall, floor) and
/// what the end effector adds.
#[derive(Clone, Debug)]
pub struct Workcell {
    /// Marker sizes and sampling.
    pub design: WorkcellDesign,
    /// The flat seeds the markers and their surrounds use.
    pub seeds: MarkerSeeds,
    /// Everything but the end effector.
    pub fixed: RenderScene,
}

impl Workcell {
    /// The workcell of `table`; `seed` picks the textures. The table is a textured box with
    /// its eight markers on their pads; boxes behind and beside it give the views depth (the
    /// pair's F needs matches off the wall's plane), the back wall and floor texture.
    pub fn new(table: &Table, design: WorkcellDesign, seed: u64) -> Result<Self> {
        let seeds = MarkerSeeds::find()?;
        let mut scene = RenderScene::new(BACKGROUND_GREY);
        // The table's markers: its corners and edge midpoints, in order around it, each on
        // its own flat pad (which tells them apart).
        for (i, p) in table_marker_points(table).iter().enumerate() {
            add_flat_square(&mut scene, *p, design.marker_side_m, seeds.table_marker)?;
            let pad = [p[0], p[1], p[2] - 2.0 * LAYER_M];
            add_flat_square(&mut scene, pad, design.pad_side_m, seeds.pads[i])?;
        }
        let base = mix64(seed ^ 0x7461_626c_6573);
        let xs = table.corners.map(|c| c.x);
        let ys = table.corners.map(|c| c.y);
        let min = |v: [f64; 4]| v.iter().cloned().fold(f64::INFINITY, f64::min);
        let max = |v: [f64; 4]| v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let (x0, x1, y0, y1) = (min(xs), max(xs), min(ys), max(ys));
        let z = table.centre().z;
        let r = design.margin_m;
        let (ox0, ox1, oy0, oy1) = (x0 - r, x1 + r, y0 - r, y1 + r);
        let top = z - 3.0 * LAYER_M;
        add_textured(
            &mut scene,
            [ox0, oy0, top],
            [ox1 - ox0, 0.0, 0.0],
            [0.0, oy1 - oy0, 0.0],
            0.035,
            base ^ 0x10,
        )?;
        // The table's sides the cameras see (front, left, right), down to the floor.
        let down = [0.0, 0.0, FLOOR_Z_M - top];
        let (w, d) = (ox1 - ox0, oy1 - oy0);
        add_textured(
            &mut scene,
            [ox0, oy0, top],
            [w, 0.0, 0.0],
            down,
            0.05,
            base ^ 0x11,
        )?;
        add_textured(
            &mut scene,
            [ox0, oy0, top],
            [0.0, d, 0.0],
            down,
            0.05,
            base ^ 0x12,
        )?;
        add_textured(
            &mut scene,
            [ox1, oy0, top],
            [0.0, d, 0.0],
            down,
            0.05,
            base ^ 0x13,
        )?;
        // Boxes around the table (behind it, seen above it; beside it on the floor), for
        // depth: the faces the cameras see.
        for (k, (bx, by, bz)) in WORKCELL_BOXES.into_iter().enumerate() {
            let b = base ^ (0x20 + 0x10 * k as u64);
            let (w, d) = (bx[1] - bx[0], by[1] - by[0]);
            let down = [0.0, 0.0, FLOOR_Z_M - bz];
            let o = [bx[0], by[0], bz];
            add_textured(&mut scene, o, [w, 0.0, 0.0], down, BOX_CELL_M, b ^ 1)?;
            add_textured(
                &mut scene,
                o,
                [w, 0.0, 0.0],
                [0.0, d, 0.0],
                BOX_CELL_M,
                b ^ 2,
            )?;
            add_textured(&mut scene, o, [0.0, d, 0.0], down, BOX_CELL_M, b ^ 3)?;
            let o = [bx[1], by[0], bz];
            add_textured(&mut scene, o, [0.0, d, 0.0], down, BOX_CELL_M, b ^ 4)?;
        }
        // Floor and back wall.
        let (fx0, fx1, fy0) = (-2.0, 2.0, -1.2);
        add_textured(
            &mut scene,
            [fx0, fy0, FLOOR_Z_M],
            [fx1 - fx0, 0.0, 0.0],
            [0.0, BACK_WALL_Y_M - fy0, 0.0],
            0.25,
            base ^ 0x40,
        )?;
        add_textured(
            &mut scene,
            [fx0, BACK_WALL_Y_M, FLOOR_Z_M],
            [fx1 - fx0, 0.0, 0.0],
            [0.0, 0.0, 2.0],
            0.085,
            base ^ 0x50,
        )?;
        Ok(Self {
            design,
            seeds,
            fixed: scene,
        })
    }

    /// The end effector's marker and plate at `position`.
    fn end_effector(&self, position: &Point3<f64>) -> Result<RenderScene> {
        let mut scene = RenderScene::new(self.fixed.background);
        let p = [position.x, position.y, position.z];
        let d = &self.design;
        add_flat_square(&mut scene, p, d.marker_side_m, self.seeds.end_effector)?;
        let plate = [p[0], p[1], p[2] - PLATE_GAP_M];
        add_flat_square(
            &mut scene,
            plate,
            d.plate_side_m,
            self.seeds.end_effector_plate,
        )?;
        Ok(scene)
    }

    /// The whole scene with the end effector at `position` (its quads first).
    pub fn scene_with_end_effector(&self, position: &Point3<f64>) -> Result<RenderScene> {
        let mut scene = self.end_effector(position)?;
        scene.quads.extend_from_slice(&self.fixed.quads);
        Ok(scene)
    }

    /// The frame options of frame `k` (camera `n`) of a run seeded `seed`.
    pub fn options(&self, noise_sigma: f64, seed: u64, k: u64, n: u64) -> RenderOptions {
        RenderOptions {
            supersample: self.design.supersample,
            noise_sigma,
            noise_seed: frame_noise_seed(seed, 2 * k + n),
        }
    }

    /// The two cameras with what each sees of the fixed scene (rendered once, no noise).
    pub fn views(&self, cameras: [RenderCamera; 2]) -> Result<WorkcellViews> {
        let options = self.options(0.0, 0, 0, 0);
        let (a, b) = rayon::join(
            || render_cpu(&self.fixed, &cameras[0], &options),
            || render_cpu(&self.fixed, &cameras[1], &options),
        );
        Ok(WorkcellViews {
            cameras,
            fixed: [a?, b?],
        })
    }

    /// What camera `n` sees with the end effector at `position`, frame `k` of a run seeded
    /// `seed` (its image noise): the frame `render_cpu` gives for the whole scene, made
    /// faster. Nothing in the workcell lies between a camera and the end effector, and the
    /// renderer shades each pixel from its own samples only, so the end effector changes
    /// only the pixels of its screen box: the frame is the fixed scene's view with that box
    /// re-rendered (the same camera, principal point shifted to the box), plus the
    /// renderer's own noise for the frame's seed (read off a render of an empty scene, whose
    /// pixels are the background grey plus that noise).
    pub fn render_view(
        &self,
        views: &WorkcellViews,
        n: usize,
        position: &Point3<f64>,
        noise_sigma: f64,
        seed: u64,
        k: u64,
    ) -> Result<GrayImage> {
        let camera = &views.cameras[n];
        let mut frame = views.fixed[n].clone();
        let options = self.options(noise_sigma, seed, k, n as u64);
        let ee = self.end_effector(position)?;
        let k_full = camera.intrinsics;
        let (w, h) = (k_full.width as i64, k_full.height as i64);
        // The end effector's screen box, grown by the renderer's sample spread and a margin.
        let mut corners = Vec::new();
        for q in &ee.quads {
            for c in q.corners() {
                corners.push(camera.project(c));
            }
        }
        let window = if corners.iter().all(|c| c.is_some()) {
            let xs = corners.iter().flatten().map(|c| c[0]);
            let ys = corners.iter().flatten().map(|c| c[1]);
            let x0 = (xs.clone().fold(f64::INFINITY, f64::min) - 3.0)
                .floor()
                .max(0.0) as i64;
            let x1 = (xs.fold(f64::NEG_INFINITY, f64::max) + 3.0)
                .ceil()
                .min((w - 1) as f64) as i64;
            let y0 = (ys.clone().fold(f64::INFINITY, f64::min) - 3.0)
                .floor()
                .max(0.0) as i64;
            let y1 = (ys.fold(f64::NEG_INFINITY, f64::max) + 3.0)
                .ceil()
                .min((h - 1) as f64) as i64;
            (x0 <= x1 && y0 <= y1).then_some((x0, y0, x1, y1))
        } else {
            // Behind a camera (not in this rig): render the whole frame.
            Some((0, 0, w - 1, h - 1))
        };
        if let Some((x0, y0, x1, y1)) = window {
            let intrinsics = crate::geometry::PinholeCamera::new(
                k_full.fx,
                k_full.fy,
                k_full.cx - x0 as f64,
                k_full.cy - y0 as f64,
                (x1 - x0 + 1) as u32,
                (y1 - y0 + 1) as u32,
            )?;
            let window_camera = RenderCamera {
                intrinsics,
                ..*camera
            };
            let mut scene = ee;
            scene.quads.extend_from_slice(&self.fixed.quads);
            let clean = RenderOptions {
                noise_sigma: 0.0,
                ..options
            };
            let patch = render_cpu(&scene, &window_camera, &clean)?;
            image::imageops::replace(&mut frame, &patch, x0, y0);
        }
        if noise_sigma > 0.0 {
            let noise = render_cpu(
                &RenderScene::new(NOISE_BASE_GREY),
                camera,
                &RenderOptions {
                    supersample: 1,
                    ..options
                },
            )?;
            for (p, q) in frame.as_mut().iter_mut().zip(noise.as_raw()) {
                let noisy = *p as i32 + (*q as i32 - NOISE_BASE_GREY as i32);
                *p = noisy.clamp(0, 255) as u8;
            }
        }
        Ok(frame)
    }

    /// Both cameras' frames ([`Workcell::render_view`]).
    pub fn render_pair(
        &self,
        views: &WorkcellViews,
        position: &Point3<f64>,
        noise_sigma: f64,
        seed: u64,
        k: u64,
    ) -> Result<[GrayImage; 2]> {
        let (a, b) = rayon::join(
            || self.render_view(views, 0, position, noise_sigma, seed, k),
            || self.render_view(views, 1, position, noise_sigma, seed, k),
        );
        Ok([a?, b?])
    }
}

/// The grey of the empty scene whose render gives the image noise alone: mid-range, so no
/// noise value (at most ±96 levels at σ = 16) is clamped.
const NOISE_BASE_GREY: u8 = 128;

/// The two fixed cameras as the renderer sees them, and their views of the fixed scene.
#[derive(Clone, Debug)]
pub struct WorkcellViews {
    /// The two fixed cameras (camera 1, camera 2).
    pub cameras: [RenderCamera; 2],
    /// Each camera's rendered view of the fixed scene (no end effector).
    pub fixed: [GrayImage; 2],
}

/// One detected marker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Marker {
    /// Coverage-weighted centroid (pixels, (0, 0) the centre of the top-left pixel).
    pub centre: [f64; 2],
    /// Pixels of the thresholded core.
    pub core_px: usize,
    /// The surround grey measured around it.
    pub surround_grey: f64,
}

/// What a detector looks for: a marker grey and the grey of its flat surround.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerKind {
    /// Grey of the marker itself.
    pub marker_grey: u8,
    /// Grey of the flat ring around it (plate or pad).
    pub surround_grey: u8,
}

impl MarkerKind {
    /// The end effector's marker on its plate.
    pub const END_EFFECTOR: Self = Self {
        marker_grey: END_EFFECTOR_GREY,
        surround_grey: END_EFFECTOR_PLATE_GREY,
    };
    /// The table's marker at `slot` (0..8, [`PAD_GREYS`]' order).
    pub fn table(slot: usize) -> Self {
        Self {
            marker_grey: TABLE_MARKER_GREY,
            surround_grey: PAD_GREYS[slot],
        }
    }
}

/// Core pixels of a marker of grey `marker`: beyond the midpoint between it and the nearest
/// edge of the texture band (no textured cell, no plate or pad comes that far).
fn in_core(marker: u8, g: u8) -> bool {
    let (lo, hi) = TEXTURE_BAND;
    if marker > 128 {
        2 * g as u32 >= marker as u32 + hi as u32
    } else {
        2 * g as u32 <= marker as u32 + lo as u32
    }
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(|a, b| a.total_cmp(b));
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// The surround grey of a ring when the ring is flat (every pixel near its median, allowing
/// for the image noise that the ring itself shows).
fn flat_surround(ring: &[f64]) -> Option<f64> {
    if ring.is_empty() {
        return None;
    }
    let surround = median(&mut ring.to_vec());
    let mut deviations: Vec<f64> = ring.iter().map(|g| (g - surround).abs()).collect();
    // The ring's own spread estimates the image noise; a textured ring spreads far more.
    let sigma = 1.4826 * median(&mut deviations);
    let tolerance = 10.0 + 5.0 * sigma;
    (sigma <= MAX_RING_NOISE && ring.iter().all(|g| (g - surround).abs() <= tolerance))
        .then_some(surround)
}

/// Every marker of `kind` in `image` (its surround grey within `SURROUND_TOLERANCE` of the
/// kind's), in scan order.
pub fn detect_markers(image: &GrayImage, kind: MarkerKind) -> Vec<Marker> {
    detect_markers_any(image, kind.marker_grey)
        .into_iter()
        .filter(|m| (m.surround_grey - kind.surround_grey as f64).abs() <= SURROUND_TOLERANCE)
        .collect()
}

/// Every marker of grey `marker_grey` in `image`, whatever its (flat) surround, in scan
/// order of their first core pixel.
///
/// Core pixels (8-connected components of the marker's grey class) are grown layer by layer
/// (Chebyshev distance to the core); the window is the core and its layers up to the first
/// flat layer of at least `WINDOW_PAD_PX.start()`: every pixel the marker partly covers is
/// connected to the core, so it lies inside that layer. The window must lie inside the image
/// (a marker at or over the border is not detected), and the flat layer's median (the
/// surround grey S) must be near the kind's. The centre is the centroid of the coverage
/// weights w = (g − S)/(M − S) over the window, linear in each pixel's marker coverage
/// (unclamped, so image noise on the surround averages out).
pub fn detect_markers_any(image: &GrayImage, marker_grey: u8) -> Vec<Marker> {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let px = image.as_raw();
    let mut seen = vec![false; px.len()];
    // Layer of each pixel in the current marker's window (u8::MAX: not in it).
    let mut layer = vec![u8::MAX; px.len()];
    let mut markers = Vec::new();
    let mut stack = Vec::new();
    let neighbours = |i: usize| {
        let (x, y) = (i as i64 % w, i as i64 / w);
        (-1..=1i64).flat_map(move |dy| {
            (-1..=1i64).filter_map(move |dx| {
                let (nx, ny) = (x + dx, y + dy);
                ((dx, dy) != (0, 0) && nx >= 0 && ny >= 0 && nx < w && ny < h)
                    .then_some((ny * w + nx) as usize)
            })
        })
    };
    for start in 0..px.len() {
        if seen[start] || !in_core(marker_grey, px[start]) {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut core = Vec::new();
        while let Some(i) = stack.pop() {
            core.push(i);
            for j in neighbours(i) {
                if !seen[j] && in_core(marker_grey, px[j]) {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        if core.len() < MIN_CORE_PX {
            continue;
        }
        let on_border = |i: usize| {
            let (x, y) = (i as i64 % w, i as i64 / w);
            x == 0 || y == 0 || x == w - 1 || y == h - 1
        };
        for &i in &core {
            layer[i] = 0;
        }
        let mut window = core.clone();
        let mut frontier = core.clone();
        let mut surround = None;
        let mut at_border = core.iter().any(|&i| on_border(i));
        for d in 1..=*WINDOW_PAD_PX.end() {
            if at_border {
                break;
            }
            let mut next = Vec::new();
            for &i in &frontier {
                for j in neighbours(i) {
                    if layer[j] == u8::MAX {
                        layer[j] = d as u8;
                        next.push(j);
                    }
                }
            }
            window.extend_from_slice(&next);
            at_border = next.iter().any(|&j| on_border(j));
            if d >= *WINDOW_PAD_PX.start() && !at_border {
                let ring: Vec<f64> = next.iter().map(|&j| px[j] as f64).collect();
                if let Some(s) = flat_surround(&ring) {
                    surround = Some(s);
                    break;
                }
            }
            frontier = next;
        }
        for &i in &window {
            layer[i] = u8::MAX;
        }
        let Some(surround) = surround else {
            continue;
        };
        let contrast = marker_grey as f64 - surround;
        if contrast.abs() < 40.0 {
            continue;
        }
        let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for &i in &window {
            let wgt = (px[i] as f64 - surround) / contrast;
            sw += wgt;
            sx += wgt * (i as i64 % w) as f64;
            sy += wgt * (i as i64 / w) as f64;
        }
        if !(sw >= 0.5 * core.len() as f64) {
            continue;
        }
        markers.push(Marker {
            centre: [sx / sw, sy / sw],
            core_px: core.len(),
            surround_grey: surround,
        });
    }
    markers
}

/// The end effector's image: the one end-effector marker; None when there is none or more
/// than one (ambiguous).
pub fn detect_end_effector(image: &GrayImage) -> Option<[f64; 2]> {
    match detect_markers(image, MarkerKind::END_EFFECTOR).as_slice() {
        [one] => Some(one.centre),
        _ => None,
    }
}

/// The table's eight marker points: its corners and edge midpoints, in order around it
/// (corner 0, midpoint of edge 0–1, corner 1, ...). The lines joining opposite ones (two
/// diagonals, two midlines) all pass through the centre.
pub fn table_marker_points(table: &Table) -> [[f64; 3]; 8] {
    let mut points = [[0.0; 3]; 8];
    for i in 0..4 {
        let (a, b) = (table.corners[i], table.corners[(i + 1) % 4]);
        points[2 * i] = [a.x, a.y, a.z];
        points[2 * i + 1] = [0.5 * (a.x + b.x), 0.5 * (a.y + b.y), 0.5 * (a.z + b.z)];
    }
    points
}

/// The table's eight markers in one view, by slot ([`table_marker_points`]' order): each is
/// known by its pad's grey; a slot two detections claim is left empty.
pub fn detect_table(image: &GrayImage) -> [Option<[f64; 2]>; 8] {
    let mut slots = [None; 8];
    let mut claims = [0usize; 8];
    for m in detect_markers_any(image, TABLE_MARKER_GREY) {
        let slot =
            (0..8).find(|&i| (m.surround_grey - PAD_GREYS[i] as f64).abs() <= SURROUND_TOLERANCE);
        if let Some(i) = slot {
            claims[i] += 1;
            slots[i] = Some(m.centre);
        }
    }
    for i in 0..8 {
        if claims[i] > 1 {
            slots[i] = None;
        }
    }
    slots
}

/// The image-space target of one view: the image of the table's centre, the least-squares
/// intersection of the lines through opposite markers (both diagonals and both midlines,
/// those whose two markers are detected; at least two). Perspective maps the 3-D lines,
/// which all pass through the centre, to lines through its image.
pub fn detect_target(image: &GrayImage) -> Option<[f64; 2]> {
    target_from_table(&detect_table(image))
}

/// [`detect_target`] from the table's markers already found.
pub fn target_from_table(slots: &[Option<[f64; 2]>; 8]) -> Option<[f64; 2]> {
    // Normal equations of Σ (n·x − c)² over unit normals n.
    let (mut a, mut b) = (nalgebra::Matrix2::zeros(), nalgebra::Vector2::zeros());
    let mut lines = 0;
    for i in 0..4 {
        let (Some(p), Some(q)) = (slots[i], slots[i + 4]) else {
            continue;
        };
        let d = nalgebra::Vector2::new(q[0] - p[0], q[1] - p[1]);
        let Some(d) = d.try_normalize(1e-9) else {
            continue;
        };
        let normal = nalgebra::Vector2::new(-d.y, d.x);
        let c = normal.dot(&nalgebra::Vector2::new(p[0], p[1]));
        a += normal * normal.transpose();
        b += normal * c;
        lines += 1;
    }
    if lines < 2 {
        return None;
    }
    // Two nearly parallel lines do not fix a point.
    let (eig_min, eig_max) = {
        let e = a.symmetric_eigenvalues();
        (e.min(), e.max())
    };
    if !(eig_min > 1e-3 * eig_max) {
        return None;
    }
    let x = a.try_inverse()? * b;
    Some([x.x, x.y])
}

/// The pair's fundamental matrix as pixel mode estimates it.
#[derive(Clone, Debug)]
pub struct PairFundamental {
    /// F, `x₂ᵀ F x₁ = 0` (camera 1 = current, camera 2 = desired).
    pub matrix: nalgebra::Matrix3<f64>,
    /// Inliers of the chosen estimate.
    pub inliers: usize,
    /// Front-end matches it was estimated from.
    pub matches: usize,
    /// "cpu" or "gpu".
    pub backend: &'static str,
    /// Wall-clock milliseconds of the front end's matching.
    pub frontend_ms: f64,
}

/// Seeded RANSAC runs of the pair's F, and their confidence.
const PAIR_RANSAC_RUNS: u64 = 4;
const PAIR_RANSAC_CONFIDENCE: f64 = 0.99999;

/// F of the pair from the front end's matches between the two cameras' views (on
/// `pixel.backend`), through the geometry module's estimator: the estimate with the most
/// inliers of `PAIR_RANSAC_RUNS` seeded runs whose verdict is not degenerate.
pub fn pair_fundamental(
    pixel: &PixelOptions,
    frames: &[GrayImage; 2],
    seed: u64,
) -> Result<PairFundamental> {
    let started = Instant::now();
    let mut frontend = Frontend::new(pixel_frontend_config(), pixel.backend)?.profile_stages(false);
    let pair = frontend.match_pair(&frames[0], &frames[1])?;
    let frontend_ms = started.elapsed().as_secs_f64() * 1e3;
    let first: Vec<[f64; 2]> = pair.matches.iter().map(|m| m.current).collect();
    let second: Vec<[f64; 2]> = pair.matches.iter().map(|m| m.desired).collect();
    let failed = |why: String| {
        Error::Degenerate(format!(
            "the two cameras' first frames ({}×{}) gave {} front-end matches, which do not \
             determine the pair's fundamental matrix ({why}); a larger image size gives more",
            pixel.width,
            pixel.height,
            first.len()
        ))
    };
    // The best of a few seeded estimates (most inliers, ties to the first): one RANSAC run
    // can settle on a wrong F that explains most matches but not the workspace.
    let mut best: Option<crate::geometry::TwoView> = None;
    for k in 0..PAIR_RANSAC_RUNS {
        let config = RansacConfig {
            seed: if k == 0 { seed } else { mix64(seed ^ k) },
            confidence: PAIR_RANSAC_CONFIDENCE,
            ..RansacConfig::default()
        };
        let Ok(fit) = estimate_fundamental(&first, &second, &config) else {
            continue;
        };
        if fit.degeneracy == Degeneracy::None
            && best
                .as_ref()
                .is_none_or(|b| fit.num_inliers > b.num_inliers)
        {
            best = Some(fit);
        }
    }
    let Some(best) = best else {
        return Err(failed(
            "no estimate without a degenerate verdict: too few matches, a plane, or no baseline"
                .into(),
        ));
    };
    let (matrix, inliers) = (best.matrix, best.num_inliers);
    Ok(PairFundamental {
        matrix,
        inliers,
        matches: first.len(),
        backend: frontend.backend_name(),
        frontend_ms,
    })
}

/// RMS and largest epipolar distance (px) under `f` of the true projections of a 5×5×5 grid
/// over the workspace (scoring only).
fn fundamental_check(truth: &StereoModel, f: &nalgebra::Matrix3<f64>) -> (f64, f64) {
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
    for i in 0..5 {
        for j in 0..5 {
            for k in 0..5 {
                let u = [i as f64 / 4.0, j as f64 / 4.0, k as f64 / 4.0];
                let p = super::binocular_run::WORKSPACE.lerp(u);
                let (Some(a), Some(b)) =
                    (truth.cameras[0].observe(&p), truth.cameras[1].observe(&p))
                else {
                    continue;
                };
                let d = epipolar_distance_px(f, a, b);
                sum += d * d;
                max = max.max(d);
                n += 1;
            }
        }
    }
    ((sum / n.max(1) as f64).sqrt(), max)
}

/// The epipolar guard's tolerance in pixel mode: the pair's F comes from rendered matches
/// across a 38° baseline (their residual under the true F is about 0.5 px RMS at 320×240), so
/// it is good to 1–3 px over most of the workspace and to about 7 px at its worst corners, not
/// to the 0.1 px of points mode. A wrong detection (another blob) is still tens of pixels off
/// its epipolar line.
pub const PIXEL_EPIPOLAR_TOLERANCE_PX: f64 = 8.0;

/// The law's gains in pixel mode: the scenario's, with the epipolar tolerance at least
/// [`PIXEL_EPIPOLAR_TOLERANCE_PX`].
pub fn pixel_gains(gains: &BinocularGains) -> BinocularGains {
    let mut g = *gains;
    g.epipolar_tolerance_px = g.epipolar_tolerance_px.max(PIXEL_EPIPOLAR_TOLERANCE_PX);
    g
}

/// Runs the loop in pixel mode (`s.pixels` gives the options).
pub fn run(s: &BinocularScenario, pixel: &PixelOptions) -> Result<BinocularRun> {
    run_with_design(s, pixel, &WorkcellDesign::default())
}

/// [`run`] with another marker design or sampling.
pub fn run_with_design(
    s: &BinocularScenario,
    pixel: &PixelOptions,
    design: &WorkcellDesign,
) -> Result<BinocularRun> {
    pixel.validate()?;
    if !(s.dt_s > 0.0 && s.duration_s > 0.0) {
        return Err(Error::InvalidConfig(format!(
            "dt and duration must be positive: dt {} s, duration {} s",
            s.dt_s, s.duration_s
        )));
    }
    let loop_start = Instant::now();
    let truth = pixel_rig(pixel.width, pixel.height)?;
    let model = s.model_error.apply(&truth, s.seed)?;
    let table = Table::centred_at(Point3::from(s.table_centre));
    let target_world = table.centre();
    let start = s
        .start
        .map(Point3::from)
        .unwrap_or_else(|| draw_start(s.seed, &target_world));
    let workcell = Workcell::new(&table, *design, s.seed)?;
    let noise = pixel.image_noise_grey;
    let mut robot = CartesianRobot::new(start);
    let t = Instant::now();
    let views = workcell.views([
        render_camera(&truth.cameras[0])?,
        render_camera(&truth.cameras[1])?,
    ])?;
    let fixed_render_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let mut frames = workcell.render_pair(&views, &robot.position, noise, s.seed, 0)?;
    let mut render_ms = t.elapsed().as_secs_f64() * 1e3;
    let pair = pair_fundamental(pixel, &frames, s.seed)?;
    let gains = pixel_gains(&s.gains);
    let servo = BinocularServo::new(model, pair.matrix, gains)?;
    let mut actuation = CounterRng::new(s.seed, 0x0061_6374_7561_7465);
    let sigma = pixel.actuation.relative_sigma;
    let n_steps = (s.duration_s / s.dt_s).round() as usize;
    let mut steps = Vec::with_capacity(n_steps);
    let mut target: Option<Vector4<f64>> = None;
    let (mut detections, mut ee_seen, mut target_seen) = (0usize, [0usize; 2], 0usize);
    let mut sums = StageMeans::default();
    let mut kept = Vec::new();
    for k in 0..n_steps {
        let t_s = k as f64 * s.dt_s;
        if k > 0 {
            let t = Instant::now();
            frames = workcell.render_pair(&views, &robot.position, noise, s.seed, k as u64)?;
            render_ms += t.elapsed().as_secs_f64() * 1e3;
        }
        let t = Instant::now();
        let tables = [detect_table(&frames[0]), detect_table(&frames[1])];
        let mut ee = [
            detect_end_effector(&frames[0]),
            detect_end_effector(&frames[1]),
        ];
        sums.frontend += t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let targets = [target_from_table(&tables[0]), target_from_table(&tables[1])];
        sums.estimate += t.elapsed().as_secs_f64() * 1e3;
        detections += ee.iter().flatten().count();
        detections += tables
            .iter()
            .map(|t| t.iter().filter(|m| m.is_some()).count())
            .sum::<usize>();
        for (n, d) in ee.iter().enumerate() {
            ee_seen[n] += d.is_some() as usize;
        }
        // The target: the table centre in both views; a step whose frames do not show it
        // keeps the last measured target (the table does not move).
        if let [Some(a), Some(b)] = targets {
            target_seen += 1;
            target = Some(Vector4::new(a[0], a[1], b[0], b[1]));
        }
        let Some(target) = target else {
            return Err(Error::InvalidInput(format!(
                "target features (the table's markers) are not visible in both cameras at \
                 the start (the table centre is located in camera 1: {}, camera 2: {}): the \
                 target cannot be located in image space",
                targets[0].is_some(),
                targets[1].is_some()
            )));
        };
        inject_camera_events(s, t_s, &mut ee);
        if pixel
            .keep_every
            .is_some_and(|every| k.is_multiple_of(every.max(1)) || k + 1 == n_steps)
        {
            kept.push(BinocularKept {
                step: k,
                frames: frames.clone(),
                end_effector: ee,
                table_markers: tables,
                target: [target[0], target[1], target[2], target[3]],
            });
        }
        let t = Instant::now();
        let cmd = servo.command(ee, &target);
        sums.control += t.elapsed().as_secs_f64() * 1e3;
        let u: Vector3<f64> = cmd.velocity_m_s;
        steps.push(BinocularStep {
            t_s,
            position_m: [robot.position.x, robot.position.y, robot.position.z],
            velocity_m_s: [u.x, u.y, u.z],
            speed_m_s: u.norm(),
            position_error_m: (robot.position - target_world).norm(),
            image_error_px: cmd.image_error_px,
            epipolar_distance_px: cmd.epipolar_distance_px,
            saturation: cmd.saturation,
            status: cmd.status,
        });
        // The executed velocity: each axis off by a relative Gaussian error.
        let executed = if sigma > 0.0 {
            Vector3::new(
                u.x * (1.0 + sigma * actuation.normal()),
                u.y * (1.0 + sigma * actuation.normal()),
                u.z * (1.0 + sigma * actuation.normal()),
            )
        } else {
            u
        };
        robot.step(&executed, s.dt_s);
    }
    let final_error = (robot.position - target_world).norm();
    let (check_rms, check_max) = fundamental_check(&truth, &pair.matrix);
    let mut summary = summarise(s, &steps, start, target_world, final_error, pair.inliers);
    let n = steps.len().max(1) as f64;
    let seconds = loop_start.elapsed().as_secs_f64();
    summary.sensing = "pixels";
    summary.noise_px = 0.0;
    // Pixel mode reports the pair F's inliers as `mean_inliers`.
    summary.fundamental_points = None;
    summary.pixels = Some(BinocularPixelFigures {
        backend: pair.backend.to_string(),
        image_size: [pixel.width, pixel.height],
        steps_per_second: if seconds > 0.0 {
            steps.len() as f64 / seconds
        } else {
            f64::NAN
        },
        mean_matches: detections as f64 / n,
        mean_inliers: pair.inliers as f64,
        frames_rendered: 2 * steps.len(),
        stage_ms: StageMeans {
            render: render_ms / n,
            frontend: sums.frontend / n,
            estimate: sums.estimate / n,
            control: sums.control / n,
        },
        image_noise_grey: pixel.image_noise_grey,
        actuation_noise: sigma,
        pair_matches: pair.matches,
        fundamental_check_px: check_rms,
        fundamental_check_max_px: check_max,
        epipolar_tolerance_px: gains.epipolar_tolerance_px,
        end_effector_detected: ee_seen.map(|c| c as f64 / n),
        target_measured: target_seen as f64 / n,
        fixed_render_ms,
        pair_frontend_ms: pair.frontend_ms,
    });
    let pictures = pixel.keep_every.map(|_| BinocularPictures {
        fundamental: pair.matrix,
        kept,
    });
    Ok(BinocularRun {
        steps,
        summary,
        pictures,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_give_the_greys_and_the_band() {
        let seeds = MarkerSeeds::find().unwrap();
        assert_eq!(texture_grey(seeds.end_effector, 0, 0), END_EFFECTOR_GREY);
        assert_eq!(texture_grey(seeds.table_marker, 0, 0), TABLE_MARKER_GREY);
        let s = band_seed(7, 16, 16).unwrap();
        for kv in 0..16 {
            for ku in 0..16 {
                let g = texture_grey(s, ku, kv);
                assert!((TEXTURE_BAND.0..=TEXTURE_BAND.1).contains(&g));
            }
        }
    }

    #[test]
    fn render_camera_projects_like_the_rig() {
        let rig = pixel_rig(320, 240).unwrap();
        let p = Point3::new(0.1, -0.05, 0.2);
        for cam in &rig.cameras {
            let rc = render_camera(cam).unwrap();
            let a = cam.project(&p).unwrap();
            let b = rc.project([p.x, p.y, p.z]).unwrap();
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
        }
    }

    /// The frame made from the fixed view and a re-rendered window is the frame the renderer
    /// gives for the whole scene, noise included.
    #[test]
    fn composite_frame_is_the_full_render() {
        let rig = pixel_rig(160, 120).unwrap();
        let table = Table::centred_at(Point3::new(0.03, 0.02, 0.0));
        let design = WorkcellDesign {
            supersample: 2,
            ..WorkcellDesign::default()
        };
        let workcell = Workcell::new(&table, design, 5).unwrap();
        let cameras = [
            render_camera(&rig.cameras[0]).unwrap(),
            render_camera(&rig.cameras[1]).unwrap(),
        ];
        let views = workcell.views(cameras).unwrap();
        for (k, r) in [
            (0u64, [-0.1, 0.05, 0.15]),
            (7, [0.3, -0.3, 0.4]),
            (9, [0.03, 0.02, 0.0]),
        ] {
            let r = Point3::from(r);
            for sigma in [0.0, 3.0] {
                for (n, camera) in cameras.iter().enumerate() {
                    let fast = workcell.render_view(&views, n, &r, sigma, 11, k).unwrap();
                    let scene = workcell.scene_with_end_effector(&r).unwrap();
                    let options = workcell.options(sigma, 11, k, n as u64);
                    let full = render_cpu(&scene, camera, &options).unwrap();
                    assert!(fast == full, "position {r:?}, noise {sigma}, camera {n}");
                }
            }
        }
    }

    /// Each marker is found once, on its own pad; textures make none.
    #[test]
    fn every_marker_is_found_once() {
        let rig = pixel_rig(320, 240).unwrap();
        let table = Table::centred_at(Point3::new(0.03, 0.02, 0.0));
        let workcell = Workcell::new(&table, WorkcellDesign::default(), 2).unwrap();
        // At the target, the end effector hides none of the table's markers.
        let scene = workcell.scene_with_end_effector(&table.centre()).unwrap();
        for cam in &rig.cameras {
            let image = render_cpu(
                &scene,
                &render_camera(cam).unwrap(),
                &RenderOptions::default(),
            )
            .unwrap();
            assert_eq!(detect_markers_any(&image, END_EFFECTOR_GREY).len(), 1);
            assert_eq!(detect_markers_any(&image, TABLE_MARKER_GREY).len(), 8);
            assert!(detect_table(&image).iter().all(|m| m.is_some()));
        }
    }
}
