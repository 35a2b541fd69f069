//! What a subcommand prints: collected while it runs and written to standard output once, at
//! the end, by `main`, which turns a failed write into a message and an exit status instead of
//! the panic `println!` gives (closed pipe, full disk).

use std::fmt::Display;
use std::io::Write;

/// The text a subcommand prints on standard output.
#[derive(Debug, Default)]
pub struct Output {
    text: String,
}

impl Output {
    /// Appends `line` and a newline.
    pub fn line(&mut self, line: impl Display) {
        use std::fmt::Write as _;
        // Writing into a String cannot fail.
        let _ = writeln!(self.text, "{line}");
    }

    /// Appends `text` as it is (it carries its own newlines).
    pub fn text(&mut self, text: &str) {
        self.text.push_str(text);
    }

    /// Writes everything to standard output and flushes it.
    pub fn write_to_stdout(&self) -> std::io::Result<()> {
        // std's `Stdout` takes EBADF (descriptor 1 open read-only) for success and drops the
        // text; a duplicate of the descriptor reports it like any other write error. (A
        // descriptor 1 closed at start is /dev/null: Rust's runtime opens it before `main`.)
        #[cfg(unix)]
        let mut stdout = {
            use std::os::fd::AsFd;
            std::fs::File::from(std::io::stdout().as_fd().try_clone_to_owned()?)
        };
        #[cfg(not(unix))]
        let mut stdout = std::io::stdout().lock();
        stdout.write_all(self.text.as_bytes())?;
        stdout.flush()
    }
}

/// Prints `episervo: MESSAGE` on standard error; a standard error that cannot be written is
/// ignored (there is nowhere left to say so).
pub fn report(message: impl Display) {
    let _ = writeln!(std::io::stderr(), "episervo: {message}");
}
