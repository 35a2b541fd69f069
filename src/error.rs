//! The crate's one error type: what users cause gets a variant with a message they can act on.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// No GPU adapter of any kind: not even the software fallback is installed.
    #[error("no GPU adapter found: {hint}")]
    NoAdapter { hint: &'static str },
    /// `WGPU_ADAPTER_NAME` (or `--adapter`) matched none of the adapters present.
    #[error("no adapter name contains {name:?}; available: {}", available.join(", "))]
    AdapterNotFound {
        name: String,
        available: Vec<String>,
    },
    /// A hardware adapter was required but only software ones exist.
    #[error("no hardware adapter; available: {}", available.join(", "))]
    NoHardwareAdapter { available: Vec<String> },
    /// The device rejected a shader, a buffer or a submission.
    #[error("GPU error: {0}")]
    Gpu(String),
    /// An image file that cannot be read or decoded.
    #[error("cannot read image {path}: {message}")]
    Image { path: PathBuf, message: String },
    /// A file that cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// An output (a file, or standard output) that cannot be written.
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
    /// A JSON file that does not parse or has the wrong shape.
    #[error("{path}: malformed JSON: {message}")]
    Json { path: PathBuf, message: String },
    /// Input that breaks a documented precondition (sizes, lengths, NaN, ranges).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A configuration value out of its documented range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// Too few correspondences for the model asked for.
    #[error("too few correspondences: {got}, the model needs at least {needed}")]
    TooFewCorrespondences { needed: usize, got: usize },
    /// A raw pixel the lens model cannot be inverted at (`geometry::distortion`).
    #[error("cannot undistort ({}, {}): {reason}", point[0], point[1])]
    Undistortion { point: [f64; 2], reason: String },
    /// A camera calibration file that does not parse or lacks a field (`geometry::calibration`).
    #[error("{path}: calibration field `{field}`: {message}")]
    Calibration {
        path: PathBuf,
        field: String,
        message: String,
    },
    /// Geometry from which the requested quantity is undefined.
    #[error("degenerate geometry: {0}")]
    Degenerate(String),
}
