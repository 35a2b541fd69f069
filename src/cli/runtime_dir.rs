//! Mesa's Vulkan drivers (lavapipe included) print "error: XDG_RUNTIME_DIR is invalid or not set
//! in the environment." on every device they open when the session has no runtime directory
//! (headless machines, containers, `sudo`, cron). episervo never opens a window, but the message
//! reaches the user before episervo's own output, so before any thread starts the binary gives
//! the process a private one, as a login session would: `$TMPDIR/episervo-runtime-UID`, a
//! directory owned by this user with mode 0700. A directory at that name that is anything else
//! (another user's, a link, open to others) is left alone and the variable stays unset.

/// Sets `XDG_RUNTIME_DIR` to a private directory when it is unset or names no directory.
/// Call first thing in `main`, while the process has one thread.
pub fn ensure() {
    let valid = std::env::var_os("XDG_RUNTIME_DIR")
        .map(std::path::PathBuf::from)
        .is_some_and(|p| p.is_absolute() && p.is_dir());
    if valid {
        return;
    }
    if let Some(dir) = private_dir() {
        std::env::set_var("XDG_RUNTIME_DIR", dir);
    }
}

#[cfg(target_os = "linux")]
fn private_dir() -> Option<std::path::PathBuf> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    let uid = std::fs::metadata("/proc/self").ok()?.uid();
    let dir = std::env::temp_dir().join(format!("episervo-runtime-{uid}"));
    // Fails harmlessly when it exists; what is there is checked below either way.
    let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
    let meta = std::fs::symlink_metadata(&dir).ok()?;
    let private = meta.is_dir() && meta.uid() == uid && meta.mode() & 0o077 == 0;
    private.then_some(dir)
}

#[cfg(not(target_os = "linux"))]
fn private_dir() -> Option<std::path::PathBuf> {
    None
}
