//! Reading frames: files (any format the `image` crate decodes, colour converted to grey) and
//! raw buffers with a row stride, as a robot's camera driver hands them over.

use crate::{Error, Result};
use image::GrayImage;
use std::path::Path;

/// The most bytes an input file may have (images and correspondence files alike): enough for
/// any frame a robot's camera gives, small enough that a device path (`/dev/zero`) or a runaway
/// file fails with a message instead of filling memory.
pub const MAX_INPUT_BYTES: u64 = 256 << 20;

/// The widest and tallest image episervo decodes: a corrupt header that claims more fails at
/// once instead of allocating for it.
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// Reads a whole file of at most `max_bytes` bytes; a longer one (or a device that never ends)
/// is an error that names the file and the limit.
pub fn read_capped(path: &Path, max_bytes: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let too_large = || {
        Error::InvalidInput(format!(
            "{}: larger than {} MiB, the most episervo reads from one file",
            path.display(),
            max_bytes >> 20
        ))
    };
    let file = std::fs::File::open(path).map_err(io)?;
    // A plain file's size is known up front; a device or a pipe is read up to the cap.
    let known = file
        .metadata()
        .ok()
        .filter(|m| m.is_file())
        .map(|m| m.len());
    if known.is_some_and(|len| len > max_bytes) {
        return Err(too_large());
    }
    let mut bytes = Vec::with_capacity(known.unwrap_or(0) as usize);
    file.take(max_bytes + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large());
    }
    Ok(bytes)
}

/// Load an image file as 8-bit grey. Colour images are converted (Rec. 709 luma). Files over
/// [`MAX_INPUT_BYTES`] and truncated files are refused.
pub fn load_gray(path: &Path) -> Result<GrayImage> {
    let bytes = read_capped(path, MAX_INPUT_BYTES).map_err(|e| match e {
        Error::Io { path, source } => Error::Image {
            path,
            message: source.to_string(),
        },
        other => other,
    })?;
    decode_gray(&bytes, path)
}

/// Decode an encoded image (PNG, JPEG, GIF, guessed from its bytes) as 8-bit grey; `name` only
/// names it in errors. A JPEG must be whole: one cut short (no end-of-image marker after its
/// scan) is refused, where the decoder alone would return the missing part as grey.
pub fn decode_gray(bytes: &[u8], name: &Path) -> Result<GrayImage> {
    let error = |message: String| Error::Image {
        path: name.to_path_buf(),
        message,
    };
    let format = image::guess_format(bytes).map_err(|e| error(e.to_string()))?;
    if format == image::ImageFormat::Jpeg && !jpeg_is_whole(bytes) {
        return Err(error(
            "the JPEG data is truncated (no end-of-image marker after the scan)".into(),
        ));
    }
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    reader.limits(limits);
    let decoded = reader.decode().map_err(|e| error(e.to_string()))?;
    Ok(decoded.to_luma8())
}

/// True when a JPEG stream reaches its end-of-image marker (FF D9): the marker segments are
/// walked by their lengths (so an EXIF thumbnail's own markers are skipped) and each scan's
/// entropy-coded data up to the next marker (there a 0xFF byte is followed by 0x00 or a restart
/// marker only).
fn jpeg_is_whole(bytes: &[u8]) -> bool {
    let len = bytes.len();
    let mut i = 2; // after the start-of-image marker
    while i + 1 < len {
        if bytes[i] != 0xFF {
            i += 1; // stray byte between segments: the decoder skips it too
            continue;
        }
        let marker = bytes[i + 1];
        match marker {
            0xD9 => return true,
            0xFF => i += 1, // fill byte
            0x01 | 0xD0..=0xD7 => i += 2,
            _ => {
                if i + 3 >= len {
                    return false;
                }
                let segment = u16::from_be_bytes([bytes[i + 2], bytes[i + 3]]) as usize;
                if segment < 2 {
                    return false;
                }
                i += 2 + segment;
                if marker == 0xDA {
                    while i + 1 < len {
                        let next = bytes[i + 1];
                        if bytes[i] == 0xFF
                            && next != 0x00
                            && next != 0xFF
                            && !(0xD0..=0xD7).contains(&next)
                        {
                            break;
                        }
                        i += 1;
                    }
                }
            }
        }
    }
    false
}

/// Copy a strided 8-bit buffer (`stride` bytes between row starts) into a tight image.
pub fn gray_from_strided(data: &[u8], width: u32, height: u32, stride: usize) -> Result<GrayImage> {
    let (w, h) = (width as usize, height as usize);
    if stride < w {
        return Err(Error::InvalidInput(format!(
            "row stride {stride} is smaller than the width {width}"
        )));
    }
    let needed = if h == 0 { 0 } else { (h - 1) * stride + w };
    if data.len() < needed {
        return Err(Error::InvalidInput(format!(
            "a {width}×{height} image with stride {stride} needs {needed} bytes, got {}",
            data.len()
        )));
    }
    let mut tight = Vec::with_capacity(w * h);
    for row in 0..h {
        tight.extend_from_slice(&data[row * stride..row * stride + w]);
    }
    GrayImage::from_raw(width, height, tight)
        .ok_or_else(|| Error::InvalidInput("image buffer size mismatch".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_rows_are_packed() {
        let data = [1u8, 2, 0, 0, 3, 4, 0, 0];
        let img = gray_from_strided(&data, 2, 2, 4).unwrap();
        assert_eq!(img.as_raw(), &vec![1, 2, 3, 4]);
        assert!(gray_from_strided(&data, 3, 2, 2).is_err());
        assert!(gray_from_strided(&data[..5], 2, 2, 4).is_err());
        assert_eq!(gray_from_strided(&[], 0, 0, 0).unwrap().len(), 0);
    }

    /// A small textured frame, encoded as `format`.
    fn encoded(format: image::ImageFormat, colour: bool) -> Vec<u8> {
        let grey = GrayImage::from_fn(48, 32, |x, y| {
            image::Luma([((x * 7 + y * 13) ^ (x * y)) as u8])
        });
        let mut bytes = std::io::Cursor::new(Vec::new());
        if colour {
            image::DynamicImage::ImageLuma8(grey)
                .to_rgb8()
                .write_to(&mut bytes, format)
                .unwrap();
        } else {
            grey.write_to(&mut bytes, format).unwrap();
        }
        bytes.into_inner()
    }

    #[test]
    fn a_truncated_jpeg_is_refused_and_a_whole_one_decodes() {
        let name = Path::new("frame.jpg");
        let jpeg = encoded(image::ImageFormat::Jpeg, false);
        assert_eq!(decode_gray(&jpeg, name).unwrap().dimensions(), (48, 32));
        for keep in [
            jpeg.len() - 1,
            jpeg.len() - 2,
            jpeg.len() * 3 / 4,
            jpeg.len() / 2,
            300,
        ] {
            let err = decode_gray(&jpeg[..keep], name).unwrap_err();
            assert!(err.to_string().contains("frame.jpg"), "{err}");
        }
        let err = decode_gray(&jpeg[..jpeg.len() / 2], name).unwrap_err();
        assert!(err.to_string().contains("truncated"), "{err}");
        // PNG's decoder refuses a file cut inside its pixel data by itself (a cut in the
        // trailer after them loses nothing).
        let png = encoded(image::ImageFormat::Png, true);
        assert_eq!(decode_gray(&png, name).unwrap().dimensions(), (48, 32));
        for keep in [png.len() * 3 / 4, png.len() / 2, 40] {
            assert!(decode_gray(&png[..keep], name).is_err(), "{keep} bytes");
        }
        // Real camera JPEGs (the bundled pair) are whole.
        for file in ["books_left.jpg", "books_right.jpg"] {
            let path = crate::benchdata::bundled(file);
            load_gray(&path).unwrap();
            let bytes = std::fs::read(&path).unwrap();
            assert!(decode_gray(&bytes[..bytes.len() - 10], &path).is_err());
        }
    }

    #[test]
    fn reading_is_capped() {
        let err = read_capped(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        let message = err.to_string();
        assert!(
            message.contains("/dev/zero") && message.contains("1 MiB"),
            "{message}"
        );
        let big = std::env::temp_dir().join(format!("episervo-big-{}", std::process::id()));
        std::fs::File::create(&big)
            .unwrap()
            .set_len(3 << 20)
            .unwrap();
        let err = read_capped(&big, 2 << 20).unwrap_err();
        assert!(err.to_string().contains("2 MiB"), "{err}");
        assert_eq!(read_capped(&big, 3 << 20).unwrap().len(), 3 << 20);
        std::fs::remove_file(&big).unwrap();
        let err = load_gray(Path::new("/dev/null")).unwrap_err();
        assert!(err.to_string().contains("/dev/null"), "{err}");
    }

    /// Seeded mutations of PNG and JPEG files (bit flips, overwritten, inserted and deleted
    /// runs, truncation, spliced halves): decoding gives an image or an error, never a panic,
    /// and a truncated JPEG is always an error. 3000 cases on five seeds (four small encoded
    /// frames and a real camera JPEG), about a second in the test profile.
    #[test]
    fn mutated_images_decode_or_fail_cleanly() {
        let name = Path::new("fuzz");
        let seeds: Vec<(Vec<u8>, bool)> = [
            (image::ImageFormat::Png, false),
            (image::ImageFormat::Png, true),
            (image::ImageFormat::Jpeg, false),
            (image::ImageFormat::Jpeg, true),
        ]
        .into_iter()
        .map(|(f, colour)| (encoded(f, colour), f == image::ImageFormat::Jpeg))
        .chain(std::iter::once((
            // A real camera JPEG (EXIF, Huffman tables and all).
            std::fs::read(crate::benchdata::bundled("books_left.jpg")).unwrap(),
            true,
        )))
        .collect();
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move |below: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % below.max(1) as u64) as usize
        };
        let started = std::time::Instant::now();
        let (mut decoded, mut refused) = (0, 0);
        // Every seed must decode before it is mutated.
        for (bytes, _) in &seeds {
            decode_gray(bytes, name).unwrap();
        }
        for case in 0..3000 {
            let (original, is_jpeg) = &seeds[case % seeds.len()];
            let mut bytes = original.clone();
            let mut truncated = false;
            for _ in 0..1 + next(4) {
                let at = next(bytes.len());
                match next(6) {
                    0 => bytes[at] ^= 1 << next(8),
                    1 => {
                        let run = next(16).min(bytes.len() - at);
                        for b in &mut bytes[at..at + run] {
                            *b = next(256) as u8;
                        }
                    }
                    2 => {
                        let run: Vec<u8> = (0..1 + next(32)).map(|_| next(256) as u8).collect();
                        bytes.splice(at..at, run);
                    }
                    3 => {
                        let end = (at + 1 + next(64)).min(bytes.len());
                        bytes.drain(at..end);
                    }
                    4 => {
                        bytes.truncate(at.max(1));
                        truncated = true;
                    }
                    _ => {
                        let (other, _) = &seeds[next(seeds.len())];
                        let from = next(other.len());
                        bytes.truncate(at);
                        bytes.extend_from_slice(&other[from..]);
                    }
                }
                if bytes.is_empty() {
                    bytes.push(0);
                }
            }
            match decode_gray(&bytes, name) {
                Ok(img) => {
                    decoded += 1;
                    assert!(img.width() <= MAX_IMAGE_SIDE && img.height() <= MAX_IMAGE_SIDE);
                }
                Err(e) => {
                    refused += 1;
                    assert!(e.to_string().contains("fuzz"), "case {case}: {e}");
                }
            }
            if *is_jpeg && truncated && bytes.len() < original.len() && original.starts_with(&bytes)
            {
                assert!(
                    decode_gray(&bytes, name).is_err(),
                    "case {case}: truncated JPEG decoded"
                );
            }
        }
        assert!(
            decoded > 0 && refused > 0,
            "{decoded} decoded, {refused} refused"
        );
        let seconds = started.elapsed().as_secs_f64();
        assert!(seconds < 30.0, "3000 decodes took {seconds:.1} s");
    }

    #[test]
    fn unreadable_file_names_the_file() {
        let err = load_gray(Path::new("/nonexistent/frame.png")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/frame.png"), "{err}");
    }
}
