//! Output files written whole or not at all: each is written to a temporary file beside its
//! destination and renamed over it, so an interrupted run never leaves a torn file and a
//! reader never sees half of one.

use std::io::Write;
use std::path::{Path, PathBuf};

use image::ImageEncoder;

use crate::{Error, Result};

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let temporary = temporary_path(path);
    let result = (|| {
        let mut file = std::fs::File::create(&temporary)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&temporary, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
    result.map_err(io)
}

/// Encodes an 8-bit RGB or grey image as PNG and writes it atomically.
pub fn save_png_atomic<P>(image: &image::ImageBuffer<P, Vec<u8>>, path: &Path) -> Result<()>
where
    P: image::Pixel<Subpixel = u8> + image::PixelWithColorType,
{
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(image.as_raw(), image.width(), image.height(), P::COLOR_TYPE)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            message: format!("cannot write: {e}"),
        })?;
    write_atomic(path, &bytes)
}

/// `DIR/.NAME.PID.tmp`: unique per process, in the destination's directory (same file system,
/// so the rename is atomic).
fn temporary_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}
