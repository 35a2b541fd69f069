//! Output files written whole or not at all: each is written to a temporary file beside its
//! destination and renamed over it, so an interrupted run never leaves a torn file and a
//! reader never sees half of one.
//!
//! Two helpers for commands that compute for a while before they write:
//! - [`PendingFile`] reserves one output (an overlay picture) before the computation: it checks
//!   that the path is not one of the inputs and opens the temporary file, so an unwritable path
//!   fails at once rather than after the work; [`PendingFile::commit`] fills it and renames it.
//! - [`OutputDir`] stages a run's files (`simulate --out DIR`) in a private folder inside DIR,
//!   then moves them into DIR one rename each and removes the files that the previous run into
//!   DIR wrote and this one did not (listed in `DIR/.episervo-outputs`), so a reused folder never
//!   mixes plots of two scenarios and a failed run leaves DIR as it was. Files episervo did not
//!   write are never touched.

use std::io::Write;
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use image::ImageEncoder;

use crate::{Error, Result};

/// The list of files the last run wrote into an output folder, one relative path a line.
pub const MANIFEST_NAME: &str = ".episervo-outputs";

fn write_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    PendingFile::create(path)?.commit(bytes)
}

/// Encodes an 8-bit RGB or grey image as PNG and writes it atomically.
pub fn save_png_atomic<P>(image: &image::ImageBuffer<P, Vec<u8>>, path: &Path) -> Result<()>
where
    P: image::Pixel<Subpixel = u8> + image::PixelWithColorType,
{
    write_atomic(path, &encode_png(image, path)?)
}

/// Writes a packed RGB buffer (a plot drawn in memory) as a PNG, atomically.
pub fn save_rgb_png_atomic(path: &Path, width: u32, height: u32, rgb: Vec<u8>) -> Result<()> {
    let image = image::RgbImage::from_raw(width, height, rgb)
        .ok_or_else(|| write_error(path, "the picture buffer does not match its size"))?;
    save_png_atomic(&image, path)
}

/// PNG bytes of an 8-bit RGB or grey image; `path` only names the file in an error.
pub fn encode_png<P>(image: &image::ImageBuffer<P, Vec<u8>>, path: &Path) -> Result<Vec<u8>>
where
    P: image::Pixel<Subpixel = u8> + image::PixelWithColorType,
{
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(image.as_raw(), image.width(), image.height(), P::COLOR_TYPE)
        .map_err(|e| write_error(path, e))?;
    Ok(bytes)
}

/// `DIR/.NAME.PID.N.tmp`: unique per process and call, in the destination's directory (same
/// file system, so the rename is atomic).
fn temporary_path(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.{}.{n}.tmp", std::process::id()))
}

/// True when `a` and `b` name the same existing file (hard and symbolic links included).
pub fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(a), std::fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        match (a.canonicalize(), b.canonicalize()) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        }
    }
}

/// An output file reserved before the work that fills it: its temporary file already exists
/// beside the destination. Dropped without [`commit`](Self::commit), it removes the temporary
/// file and leaves the destination as it was.
#[derive(Debug)]
pub struct PendingFile {
    path: PathBuf,
    temporary: PathBuf,
    file: Option<std::fs::File>,
}

impl PendingFile {
    /// Opens the temporary file for `path`; fails ("cannot write PATH: ...") when the folder
    /// is missing or not writable, or when `path` is a folder.
    pub fn create(path: &Path) -> Result<Self> {
        if path.is_dir() {
            return Err(write_error(path, "it is a directory"));
        }
        let temporary = temporary_path(path);
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temporary)
            .map_err(|e| write_error(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            temporary,
            file: Some(file),
        })
    }

    /// [`create`](Self::create), refusing a `path` that is one of `inputs` (which the write
    /// would destroy).
    pub fn create_unless_input(path: &Path, inputs: &[&Path]) -> Result<Self> {
        if let Some(input) = inputs.iter().find(|input| same_file(path, input)) {
            return Err(Error::InvalidInput(format!(
                "output {} is the input {}; choose another path",
                path.display(),
                input.display()
            )));
        }
        Self::create(path)
    }

    /// The destination.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `bytes`, flushes them to disk and renames the temporary file over the destination.
    pub fn commit(mut self, bytes: &[u8]) -> Result<()> {
        let Some(mut file) = self.file.take() else {
            return Err(write_error(&self.path, "already written"));
        };
        let result = file
            .write_all(bytes)
            .and_then(|()| file.sync_all())
            .and_then(|()| {
                drop(file);
                std::fs::rename(&self.temporary, &self.path)
            });
        result.map_err(|e| write_error(&self.path, e))
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        // After a successful commit the temporary name no longer exists; removing it then is a
        // harmless NotFound.
        let _ = std::fs::remove_file(&self.temporary);
    }
}

/// A run's output folder, staged: write into [`path`](Self::path), then [`commit`](Self::commit).
/// Dropped without a commit, the staged files are removed and DIR keeps what it had.
#[derive(Debug)]
pub struct OutputDir {
    dir: PathBuf,
    staging: PathBuf,
    committed: bool,
}

impl OutputDir {
    /// Creates DIR (and its parents) and a private staging folder in it; fails with "cannot
    /// write DIR" before any work when DIR cannot be created or written.
    pub fn prepare(dir: &Path) -> Result<Self> {
        if dir.exists() && !dir.is_dir() {
            return Err(write_error(dir, "it exists and is not a directory"));
        }
        std::fs::create_dir_all(dir).map_err(|e| write_error(dir, e))?;
        let staging = temporary_path(&dir.join("staging"));
        std::fs::create_dir(&staging).map_err(|e| write_error(dir, e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            staging,
            committed: false,
        })
    }

    /// Where the run writes its files (the same relative names they get in DIR).
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Moves every staged file into DIR (one atomic rename each), removes the files of the
    /// previous run's manifest that this run did not write, and writes the new manifest.
    /// Returns the relative paths written.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        // Runs committing into one DIR at once take turns (a lock on DIR), so that DIR ends with
        // one run's files and its manifest, never the files of one and the manifest of another.
        let _turn = lock_dir(&self.dir)?;
        let mut written = Vec::new();
        collect_files(&self.staging, Path::new(""), &mut written)
            .map_err(|e| write_error(&self.dir, e))?;
        written.sort();
        for rel in &written {
            let to = self.dir.join(rel);
            if let Some(parent) = to.parent() {
                std::fs::create_dir_all(parent).map_err(|e| write_error(parent, e))?;
            }
            std::fs::rename(self.staging.join(rel), &to).map_err(|e| write_error(&to, e))?;
        }
        for stale in read_manifest(&self.dir) {
            if written.contains(&stale) {
                continue;
            }
            let path = self.dir.join(&stale);
            if path.is_file() {
                std::fs::remove_file(&path).map_err(|e| write_error(&path, e))?;
                // An emptied subfolder (frames/) goes too; a folder with other files stays.
                if let Some(parent) = path.parent().filter(|p| *p != self.dir) {
                    let _ = std::fs::remove_dir(parent);
                }
            }
        }
        let mut manifest = String::new();
        for rel in &written {
            manifest.push_str(&rel.to_string_lossy());
            manifest.push('\n');
        }
        write_atomic(&self.dir.join(MANIFEST_NAME), manifest.as_bytes())?;
        self.committed = true;
        let _ = std::fs::remove_dir_all(&self.staging);
        Ok(written)
    }
}

/// An exclusive lock on a folder, held until the returned handle is dropped.
#[cfg(unix)]
fn lock_dir(dir: &Path) -> Result<std::fs::File> {
    let handle = std::fs::File::open(dir).map_err(|e| write_error(dir, e))?;
    handle.lock().map_err(|e| write_error(dir, e))?;
    Ok(handle)
}

#[cfg(not(unix))]
fn lock_dir(_dir: &Path) -> Result<()> {
    Ok(())
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Relative paths of the plain files under `root/rel` (temporary files left by a failed write
/// excluded).
fn collect_files(root: &Path, rel: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(root.join(rel))? {
        let entry = entry?;
        let name = PathBuf::from(entry.file_name());
        let kind = entry.file_type()?;
        if kind.is_dir() {
            collect_files(root, &rel.join(&name), out)?;
        } else if kind.is_file() && !name.to_string_lossy().ends_with(".tmp") {
            out.push(rel.join(name));
        }
    }
    Ok(())
}

/// The previous run's files: only plain relative paths that stay inside DIR are believed.
fn read_manifest(dir: &Path) -> Vec<PathBuf> {
    let Ok(text) = std::fs::read_to_string(dir.join(MANIFEST_NAME)) else {
        return Vec::new();
    };
    text.lines()
        .map(PathBuf::from)
        .filter(|p| {
            !p.as_os_str().is_empty() && p.components().all(|c| matches!(c, Component::Normal(_)))
        })
        .filter(|p| p.as_os_str() != MANIFEST_NAME)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("episervo-outputs-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_reused_folder_keeps_only_this_runs_files_and_foreign_ones() {
        let dir = scratch("reuse");
        let first = OutputDir::prepare(&dir).unwrap();
        std::fs::write(first.path().join("summary.json"), "1").unwrap();
        std::fs::write(first.path().join("posterior.png"), "p").unwrap();
        std::fs::create_dir(first.path().join("frames")).unwrap();
        std::fs::write(first.path().join("frames/step_0001.png"), "f").unwrap();
        first.commit().unwrap();
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();

        let second = OutputDir::prepare(&dir).unwrap();
        std::fs::write(second.path().join("summary.json"), "2").unwrap();
        std::fs::write(second.path().join("signals.png"), "s").unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join("summary.json")).unwrap(),
            "1"
        );
        let written = second.commit().unwrap();
        assert_eq!(written.len(), 2);
        assert_eq!(
            std::fs::read_to_string(dir.join("summary.json")).unwrap(),
            "2"
        );
        assert!(dir.join("signals.png").exists());
        assert!(
            !dir.join("posterior.png").exists(),
            "stale plot of the first run"
        );
        assert!(!dir.join("frames").exists(), "emptied frames/ folder");
        assert_eq!(
            std::fs::read_to_string(dir.join("notes.txt")).unwrap(),
            "mine"
        );
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 4, "summary, signals, notes, manifest: {left:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_run_that_fails_leaves_the_folder_as_it_was() {
        let dir = scratch("fail");
        let first = OutputDir::prepare(&dir).unwrap();
        std::fs::write(first.path().join("summary.json"), "old").unwrap();
        first.commit().unwrap();
        let failed = OutputDir::prepare(&dir).unwrap();
        std::fs::write(failed.path().join("summary.json"), "partial").unwrap();
        drop(failed);
        assert_eq!(
            std::fs::read_to_string(dir.join("summary.json")).unwrap(),
            "old"
        );
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            2,
            "no staging left"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_manifest_cannot_reach_outside_its_folder() {
        let dir = scratch("escape");
        std::fs::create_dir_all(&dir).unwrap();
        let outside = dir.with_extension("victim");
        std::fs::write(&outside, "keep").unwrap();
        let escape = format!(
            "../{}\n/etc/passwd\n",
            outside.file_name().unwrap().to_string_lossy()
        );
        std::fs::write(dir.join(MANIFEST_NAME), escape).unwrap();
        OutputDir::prepare(&dir).unwrap().commit().unwrap();
        assert!(outside.exists());
        std::fs::remove_file(&outside).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn pending_file_is_checked_before_and_written_whole() {
        let dir = scratch("pending");
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("input.png");
        std::fs::write(&input, "pixels").unwrap();
        let link = dir.join("link.png");
        std::fs::hard_link(&input, &link).unwrap();
        let err = PendingFile::create_unless_input(&link, &[&input]).unwrap_err();
        assert!(err.to_string().contains("is the input"), "{err}");
        let err = PendingFile::create(&dir.join("no/such/dir/out.png")).unwrap_err();
        assert!(err.to_string().starts_with("cannot write"), "{err}");
        let out = dir.join("out.png");
        std::fs::write(&out, "previous").unwrap();
        let pending = PendingFile::create_unless_input(&out, &[&input]).unwrap();
        drop(pending);
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "previous");
        let pending = PendingFile::create(&out).unwrap();
        pending.commit(b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "new");
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            3,
            "no temporary left"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
