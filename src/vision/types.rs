//! Types shared by the front-end stages, on the host and (as `Pod` structs) on the GPU.

use bytemuck::{Pod, Zeroable};

/// Tuning of the feature front end. Defaults follow ORB (8 levels, factor 1.2, 2000 features).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
#[non_exhaustive]
pub struct FrontendConfig {
    /// Number of pyramid levels, level 0 being the input image.
    pub levels: u32,
    /// Linear down-scaling factor between consecutive levels (> 1).
    pub scale_factor: f64,
    /// FAST-9 intensity threshold (0..255).
    pub fast_threshold: u32,
    /// Upper bound on the features kept per image, over all levels.
    pub max_features: u32,
    /// Side of a selection grid cell, in pixels of the level it applies to.
    pub cell_size: u32,
    /// Best corners kept per grid cell before the global budget applies.
    pub per_cell: u32,
    /// Lowe's ratio: keep a match when best < ratio · second best.
    pub ratio: f64,
    /// Keep only matches that are each other's best in both directions.
    pub mutual: bool,
    /// Keypoints on adjacent levels whose level-0 centres lie within this many half pixels
    /// (of the coarser level) count as one corner in the ratio test and the mutual check
    /// (0: off). See [`crate::vision::select::same_point_groups`].
    pub duplicate_radius2: u32,
}

impl Default for FrontendConfig {
    fn default() -> Self {
        Self {
            levels: 8,
            scale_factor: 1.2,
            fast_threshold: 20,
            max_features: 2000,
            cell_size: 32,
            per_cell: 4,
            ratio: 0.8,
            mutual: true,
            duplicate_radius2: 3,
        }
    }
}

/// One pyramid level: its size, where its pixels start in the packed pyramid buffer, and
/// how many level-0 pixels one of its pixels spans.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelInfo {
    /// Level width (px).
    pub width: u32,
    /// Level height (px).
    pub height: u32,
    /// Offset of the level's first pixel in the packed buffer (pixels, row-major, no padding).
    pub offset: u32,
    /// Level-0 pixels per level pixel along x and y (≈ scale_factor^level).
    pub scale_x: f64,
    /// Level-0 pixels per level pixel along y.
    pub scale_y: f64,
}

/// The sizes and offsets of every level of a pyramid; computed on the host, identically for
/// both backends. Levels too small to hold a descriptor patch are left out.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct PyramidLayout {
    /// Levels from 0 (full size) down.
    pub levels: Vec<LevelInfo>,
    /// Total pixels over all levels.
    pub total_pixels: u32,
}

/// A detected corner, as the GPU stages write it (32 bytes, std430-compatible).
///
/// Coordinates are integer pixels of level `level`, plus a sub-pixel offset in 1/256 px.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Pod, Zeroable)]
pub struct Keypoint {
    /// Column of the level pixel (level px).
    pub x: u32,
    /// Row of the level pixel (level px).
    pub y: u32,
    /// Pyramid level (0 = full size).
    pub level: u32,
    /// FAST score (larger is stronger).
    pub score: u32,
    /// Sub-pixel offset along x, in 1/256 level pixels (0 if not refined).
    pub sub_x: i32,
    /// Sub-pixel offset along y, in 1/256 level pixels.
    pub sub_y: i32,
    /// Orientation as an index into the descriptor's rotation bins (set by the orientation stage).
    pub angle_bin: u32,
    /// Padding to 32 bytes; 0.
    pub _pad: u32,
}

impl Keypoint {
    /// Position in level-0 pixels (pixel centres at integers, as in OpenCV).
    pub fn position_level0(&self, layout: &PyramidLayout) -> [f64; 2] {
        let Some(level) = layout.levels.get(self.level as usize) else {
            return [f64::NAN, f64::NAN];
        };
        let x = self.x as f64 + self.sub_x as f64 / 256.0;
        let y = self.y as f64 + self.sub_y as f64 / 256.0;
        [
            (x + 0.5) * level.scale_x - 0.5,
            (y + 0.5) * level.scale_y - 0.5,
        ]
    }
}

/// Words in one 256-bit binary descriptor.
pub const DESCRIPTOR_WORDS: usize = 8;

/// A 256-bit binary descriptor.
pub type Descriptor = [u32; DESCRIPTOR_WORDS];

/// A correspondence between keypoint `current` of the current image and `desired` of the
/// desired image, with the Hamming distance of their descriptors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct MatchIndex {
    /// Index into the current image's keypoints.
    pub current: u32,
    /// Index into the desired image's keypoints.
    pub desired: u32,
    /// Hamming distance of their descriptors (0..=256).
    pub distance: u32,
}

/// One pyramid level as the GPU stages read it from a storage buffer (16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuLevel {
    /// Level width (px).
    pub width: u32,
    /// Level height (px).
    pub height: u32,
    /// Offset of the level's first pixel in the packed buffer (pixels).
    pub offset: u32,
    /// Padding to 16 bytes; 0.
    pub _pad: u32,
}

impl From<&LevelInfo> for GpuLevel {
    fn from(level: &LevelInfo) -> Self {
        Self {
            width: level.width,
            height: level.height,
            offset: level.offset,
            _pad: 0,
        }
    }
}
