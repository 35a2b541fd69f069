//! `--backend`: the command line's names for `vision::Backend`. The library's enum derives no
//! clap trait (the `cli` feature alone brings clap in), so the mapping lives here.

use episervo::vision::frontend::Backend;

/// The values `--backend` takes, with the help text `--help` shows for each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum BackendArg {
    /// A hardware GPU when there is one, else the CPU backend (faster than a software GPU).
    Auto,
    /// The CPU references (multi-threaded).
    Cpu,
    /// The WGSL kernels on whatever adapter is chosen, the software fallback included.
    Gpu,
}

impl From<BackendArg> for Backend {
    fn from(arg: BackendArg) -> Self {
        match arg {
            BackendArg::Auto => Backend::Auto,
            BackendArg::Cpu => Backend::Cpu,
            BackendArg::Gpu => Backend::Gpu,
        }
    }
}

/// The parser of a `backend: Backend` argument: `#[arg(long, value_parser = parser(),
/// default_value = "auto")]`.
pub fn parser() -> impl clap::builder::TypedValueParser<Value = Backend> {
    use clap::builder::TypedValueParser;
    clap::builder::EnumValueParser::<BackendArg>::new().map(Backend::from)
}
