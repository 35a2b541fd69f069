//! What the renderer draws: textured quads in the world frame, and their procedural texture.
//!
//! World frame as in `sim`: x right, y down (vertical), z forward; the floor is a plane of
//! constant y. Yaw turns about the vertical y axis with the sign of `sim::PlanarPose`'s heading
//! (positive turns +z toward +x).

use crate::{Error, Result};

/// Most quads one scene may hold (the GPU kernel tests every quad per pixel).
pub const MAX_QUADS: usize = 4096;

/// Most texture cells along one edge. Keeps cell indices exact in f32 and the quotient
/// estimate of the cell lookup within ±1 of the answer (see `cpu::cell_index`).
pub const MAX_CELLS: u32 = 65536;

/// Largest |coordinate| (metres) a quad may have; keeps every derived f32 coefficient finite.
pub const MAX_COORDINATE_M: f64 = 1e6;

/// Darkest and brightest grey the texture produces (leave room for noise on either side).
pub const TEXTURE_GREY_MIN: u8 = 15;
/// See [`TEXTURE_GREY_MIN`].
pub const TEXTURE_GREY_MAX: u8 = 240;

/// The 32-bit finaliser "lowbias32" (C. Wellons): every input bit flips about half the
/// output bits, with wrapping integer ops only, so the WGSL copy agrees bit for bit.
#[inline]
pub(crate) fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Hash of one cell of one scale of one texture.
#[inline]
fn cell_hash(seed: u32, scale: u32, ku: u32, kv: u32) -> u32 {
    let h = mix32(seed ^ scale.wrapping_mul(0x9e37_79b9).wrapping_add(0x632b_e5ab));
    let h = mix32(h ^ ku);
    mix32(h.wrapping_add(kv.wrapping_mul(0x85eb_ca6b)))
}

/// Grey of fine cell (ku, kv) of the texture with `seed`.
///
/// A mix of three scales of hashed cells: fine cells (weight 4/16), 4×4 blocks (8/16) and
/// 16×16 blocks (4/16), so that corners exist whether a fine cell covers 1 px or ~1/4 px of a
/// pyramid level. The sum is stretched ×1.5 about its mean and clamped to 15..=240: strong
/// contrast between neighbours (FAST needs 20 grey levels), never a regular checkerboard.
/// The block scale dominates because the front end keeps the best few corners per grid
/// cell: a few strong corners per cell are re-selected from another viewpoint, a crowd of
/// equal fine ones is not (`tests/vision/render.rs`' box pair with 2–5 cm cells: 236–268
/// matches with 4:8:4, 188–241 with 8:5:3).
pub fn texture_grey(seed: u32, ku: u32, kv: u32) -> u8 {
    let fine = cell_hash(seed, 0, ku, kv) & 255;
    let mid = cell_hash(seed, 1, ku >> 2, kv >> 2) & 255;
    let coarse = cell_hash(seed, 2, ku >> 4, kv >> 4) & 255;
    // 0..=4080, mean 2040.
    let sum = (fine * 4 + mid * 8 + coarse * 4) as i32;
    // 128 + 1.5 · (113/2040) · (sum − 2040) in 1/4096 fixed point (the shift floors).
    let grey = 128 + (((sum - 2040) * 340) >> 12);
    grey.clamp(TEXTURE_GREY_MIN as i32, TEXTURE_GREY_MAX as i32) as u8
}

/// A derived seed, so the faces of one box (or the walls of one room) differ.
pub(crate) fn derive_seed(seed: u32, index: u32) -> u32 {
    mix32(seed ^ mix32(index.wrapping_add(1).wrapping_mul(0x9e37_79b9)))
}

/// A procedural texture: `cells_u × cells_v` fine cells over the quad, greys from
/// [`texture_grey`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Texture {
    /// Seed of the cell greys: the same seed gives the same texture.
    pub seed: u32,
    /// Fine cells along `edge_u` (1..=[`MAX_CELLS`]).
    pub cells_u: u32,
    /// Fine cells along `edge_v` (1..=[`MAX_CELLS`]).
    pub cells_v: u32,
}

impl Texture {
    /// A texture from its seed and cell counts; `Error::InvalidInput` unless both counts are in
    /// 1..=[`MAX_CELLS`].
    pub fn new(seed: u32, cells_u: u32, cells_v: u32) -> Result<Self> {
        let t = Self {
            seed,
            cells_u,
            cells_v,
        };
        t.validate()?;
        Ok(t)
    }

    /// The cell counts that give cells of about `cell_size_m` on edges of the given lengths.
    pub fn with_cell_size(seed: u32, len_u_m: f64, len_v_m: f64, cell_size_m: f64) -> Result<Self> {
        if !(cell_size_m.is_finite() && cell_size_m > 0.0) {
            return Err(Error::InvalidInput(format!(
                "texture cell size must be finite and positive, got {cell_size_m}"
            )));
        }
        let cells = |len: f64| -> Result<u32> {
            let n = (len / cell_size_m).round().max(1.0);
            if !(n <= MAX_CELLS as f64) {
                return Err(Error::InvalidInput(format!(
                    "an edge of {len} m with cells of {cell_size_m} m needs {n} cells \
                     (at most {MAX_CELLS})"
                )));
            }
            Ok(n as u32)
        };
        Self::new(seed, cells(len_u_m)?, cells(len_v_m)?)
    }

    /// Grey of cell (ku, kv).
    pub fn grey(&self, ku: u32, kv: u32) -> u8 {
        texture_grey(self.seed, ku, kv)
    }

    /// Checks both cell counts are in 1..=[`MAX_CELLS`]; `Error::InvalidInput` otherwise.
    pub fn validate(&self) -> Result<()> {
        for (name, n) in [("cells_u", self.cells_u), ("cells_v", self.cells_v)] {
            if !(1..=MAX_CELLS).contains(&n) {
                return Err(Error::InvalidInput(format!(
                    "texture {name} must be in 1..={MAX_CELLS}, got {n}"
                )));
            }
        }
        Ok(())
    }
}

/// A parallelogram `origin + a·edge_u + b·edge_v`, a, b ∈ [0, 1), in world metres; visible
/// from both sides. Texture cell (ku, kv) covers a ∈ [ku, ku+1)/cells_u, likewise b.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexturedQuad {
    /// Corner at a = b = 0 (world, m).
    pub origin: [f64; 3],
    /// First edge vector (world, m); texture cells `ku` run along it.
    pub edge_u: [f64; 3],
    /// Second edge vector (world, m); texture cells `kv` run along it.
    pub edge_v: [f64; 3],
    /// The quad's texture.
    pub texture: Texture,
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

impl TexturedQuad {
    /// A quad whose texture has cells of about `cell_size_m` along both edges.
    pub fn new(
        origin: [f64; 3],
        edge_u: [f64; 3],
        edge_v: [f64; 3],
        seed: u32,
        cell_size_m: f64,
    ) -> Result<Self> {
        let texture = Texture::with_cell_size(seed, norm(edge_u), norm(edge_v), cell_size_m)?;
        let q = Self {
            origin,
            edge_u,
            edge_v,
            texture,
        };
        q.validate()?;
        Ok(q)
    }

    /// Finite coordinates within ±[`MAX_COORDINATE_M`], edges not degenerate (not tiny,
    /// not parallel), a valid texture.
    pub fn validate(&self) -> Result<()> {
        let all = self.origin.iter().chain(&self.edge_u).chain(&self.edge_v);
        if !all.clone().all(|c| c.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "quad coordinates must be finite: {self:?}"
            )));
        }
        if !all.clone().all(|c| c.abs() <= MAX_COORDINATE_M) {
            return Err(Error::InvalidInput(format!(
                "quad coordinates must be within ±{MAX_COORDINATE_M} m: {self:?}"
            )));
        }
        let (lu, lv) = (norm(self.edge_u), norm(self.edge_v));
        let area = norm(cross(self.edge_u, self.edge_v));
        if !(lu > 1e-6 && lv > 1e-6 && area > 1e-6 * lu * lv) {
            return Err(Error::InvalidInput(format!(
                "quad edges are degenerate (|u| = {lu}, |v| = {lv}, |u×v| = {area})"
            )));
        }
        self.texture.validate()
    }

    /// The four corners: origin, +u, +u+v, +v.
    pub fn corners(&self) -> [[f64; 3]; 4] {
        let ou = add(self.origin, self.edge_u);
        [
            self.origin,
            ou,
            add(ou, self.edge_v),
            add(self.origin, self.edge_v),
        ]
    }
}

/// Quads and the grey of whatever no quad covers.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderScene {
    /// The quads; each sample sees the nearest one it hits (ties: the lowest index).
    pub quads: Vec<TexturedQuad>,
    /// Grey (0..=255) of pixels that no quad covers.
    pub background: u8,
}

impl Default for RenderScene {
    fn default() -> Self {
        Self::new(128)
    }
}

/// Yaw about the vertical y axis applied to a box-local vector (x, y, z).
fn yawed(v: [f64; 3], yaw_rad: f64) -> [f64; 3] {
    let (s, c) = yaw_rad.sin_cos();
    [c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]]
}

fn check_finite(what: &str, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::InvalidInput(format!(
            "{what} must be finite, got {values:?}"
        )))
    }
}

impl RenderScene {
    /// An empty scene of uniform `background` grey.
    pub fn new(background: u8) -> Self {
        Self {
            quads: Vec::new(),
            background,
        }
    }

    /// Append a quad after validating it; at most [`MAX_QUADS`].
    pub fn add_quad(&mut self, quad: TexturedQuad) -> Result<&mut Self> {
        quad.validate()?;
        if self.quads.len() >= MAX_QUADS {
            return Err(Error::InvalidInput(format!(
                "a scene holds at most {MAX_QUADS} quads"
            )));
        }
        self.quads.push(quad);
        Ok(self)
    }

    /// A textured parallelogram with cells of about `cell_size_m`.
    pub fn add_rect(
        &mut self,
        origin: [f64; 3],
        edge_u: [f64; 3],
        edge_v: [f64; 3],
        seed: u32,
        cell_size_m: f64,
    ) -> Result<&mut Self> {
        self.add_quad(TexturedQuad::new(
            origin,
            edge_u,
            edge_v,
            seed,
            cell_size_m,
        )?)
    }

    /// A vertical wall from floor point `from_xz` to `to_xz` (x, z), spanning `y_top..y_bottom`
    /// (y points down, so `y_top < y_bottom`). Texture u runs along the wall, v downward.
    pub fn add_wall(
        &mut self,
        from_xz: [f64; 2],
        to_xz: [f64; 2],
        y_top: f64,
        y_bottom: f64,
        seed: u32,
        cell_size_m: f64,
    ) -> Result<&mut Self> {
        check_finite(
            "wall coordinates",
            &[from_xz[0], from_xz[1], to_xz[0], to_xz[1]],
        )?;
        check_finite("wall heights", &[y_top, y_bottom])?;
        let origin = [from_xz[0], y_top, from_xz[1]];
        let edge_u = [to_xz[0] - from_xz[0], 0.0, to_xz[1] - from_xz[1]];
        self.add_rect(
            origin,
            edge_u,
            [0.0, y_bottom - y_top, 0.0],
            seed,
            cell_size_m,
        )
    }

    /// A horizontal rectangle (floor or ceiling) at height `y` over `x_range × z_range`.
    pub fn add_floor(
        &mut self,
        x_range: [f64; 2],
        z_range: [f64; 2],
        y: f64,
        seed: u32,
        cell_size_m: f64,
    ) -> Result<&mut Self> {
        check_finite(
            "floor coordinates",
            &[x_range[0], x_range[1], z_range[0], z_range[1], y],
        )?;
        self.add_rect(
            [x_range[0], y, z_range[0]],
            [x_range[1] - x_range[0], 0.0, 0.0],
            [0.0, 0.0, z_range[1] - z_range[0]],
            seed,
            cell_size_m,
        )
    }

    /// A box of `half_extents` (x, y, z) about `centre`, turned by `yaw_rad` about the vertical:
    /// six faces, each with its own seed derived from `seed`.
    pub fn add_box(
        &mut self,
        centre: [f64; 3],
        half_extents: [f64; 3],
        yaw_rad: f64,
        seed: u32,
        cell_size_m: f64,
    ) -> Result<&mut Self> {
        check_finite("box centre", &centre)?;
        check_finite("box yaw", &[yaw_rad])?;
        if !half_extents.iter().all(|h| h.is_finite() && *h > 0.0) {
            return Err(Error::InvalidInput(format!(
                "box half extents must be finite and positive, got {half_extents:?}"
            )));
        }
        if self.quads.len() + 6 > MAX_QUADS {
            return Err(Error::InvalidInput(format!(
                "a scene holds at most {MAX_QUADS} quads"
            )));
        }
        let [hx, hy, hz] = half_extents;
        // (local origin, local edge u, local edge v) per face: ±x, ±z sides with u horizontal
        // and v downward, then top (−y) and bottom (+y) with u along x, v along z.
        let faces: [([f64; 3], [f64; 3], [f64; 3]); 6] = [
            ([hx, -hy, -hz], [0.0, 0.0, 2.0 * hz], [0.0, 2.0 * hy, 0.0]),
            ([-hx, -hy, hz], [0.0, 0.0, -2.0 * hz], [0.0, 2.0 * hy, 0.0]),
            ([-hx, -hy, -hz], [2.0 * hx, 0.0, 0.0], [0.0, 2.0 * hy, 0.0]),
            ([hx, -hy, hz], [-2.0 * hx, 0.0, 0.0], [0.0, 2.0 * hy, 0.0]),
            ([-hx, -hy, -hz], [2.0 * hx, 0.0, 0.0], [0.0, 0.0, 2.0 * hz]),
            ([-hx, hy, -hz], [2.0 * hx, 0.0, 0.0], [0.0, 0.0, 2.0 * hz]),
        ];
        let mut quads = Vec::with_capacity(6);
        for (i, (o, u, v)) in faces.into_iter().enumerate() {
            quads.push(TexturedQuad::new(
                add(centre, yawed(o, yaw_rad)),
                yawed(u, yaw_rad),
                yawed(v, yaw_rad),
                derive_seed(seed, i as u32),
                cell_size_m,
            )?);
        }
        self.quads.extend(quads);
        Ok(self)
    }

    /// A closed axis-aligned room over `min..max` (world metres): floor (y = max\[1\]),
    /// ceiling (y = min\[1\]) and four walls, all textured, so a camera inside sees texture in
    /// every direction.
    pub fn room(min: [f64; 3], max: [f64; 3], seed: u32, cell_size_m: f64) -> Result<Self> {
        check_finite(
            "room corners",
            &[min[0], min[1], min[2], max[0], max[1], max[2]],
        )?;
        if !(0..3).all(|i| max[i] > min[i]) {
            return Err(Error::InvalidInput(format!(
                "room max must exceed min on every axis, got {min:?}..{max:?}"
            )));
        }
        let mut scene = Self::new(128);
        let centre = scale(add(min, max), 0.5);
        let half = scale(sub(max, min), 0.5);
        scene.add_box(centre, half, 0.0, seed, cell_size_m)?;
        Ok(scene)
    }

    /// Every quad valid, at most [`MAX_QUADS`].
    pub fn validate(&self) -> Result<()> {
        if self.quads.len() > MAX_QUADS {
            return Err(Error::InvalidInput(format!(
                "a scene holds at most {MAX_QUADS} quads, got {}",
                self.quads.len()
            )));
        }
        for (i, q) in self.quads.iter().enumerate() {
            q.validate()
                .map_err(|e| Error::InvalidInput(format!("quad {i}: {e}")))?;
        }
        Ok(())
    }
}
