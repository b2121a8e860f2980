//! The reference's one error type.

use std::path::PathBuf;

/// What can go wrong finding, loading or running EPANET.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    /// No toolkit library where this crate looks.
    #[error(
        "EPANET's toolkit library was not found{}: `pip install owa-epanet`, or set EPANET_LIB to the path of libepanet2",
        looked_in(looked)
    )]
    NotFound { looked: Vec<PathBuf> },
    /// The library file exists but does not load.
    #[error("EPANET's toolkit library {} does not load: {source} (set EPANET_LIB to a working libepanet2)", path.display())]
    Load { path: PathBuf, source: libloading::Error },
    /// The library lacks a toolkit function (too old an EPANET: 2.2 or newer is needed).
    #[error("{} has no `{name}`: EPANET 2.2 or newer is needed (`pip install --upgrade owa-epanet`): {source}", path.display())]
    Symbol { path: PathBuf, name: String, source: libloading::Error },
    /// A path EPANET cannot be handed (it holds a NUL byte).
    #[error("{} cannot be passed to EPANET (it contains a NUL byte)", path.display())]
    Path { path: PathBuf },
    /// EPANET answered a call with an error code (100 and above).
    #[error("EPANET error {code} in {call} on {}: {message}{}", file.display(), on_new_line(report))]
    Toolkit { file: PathBuf, call: &'static str, code: i32, message: String, report: String },
    /// fluidmas could not read or run the file (the other side of a comparison).
    #[error("fluidmas on {}: {stage}: {message}", file.display())]
    Fluidmas { file: PathBuf, stage: &'static str, message: String },
    /// EPANET returned a flow-units code this crate does not know.
    #[error("{}: EPANET reports flow units code {code}, not one of 0 (CFS) … 10 (CMS)", file.display())]
    FlowUnits { file: PathBuf, code: i32 },
}

fn looked_in(looked: &[PathBuf]) -> String {
    if looked.is_empty() {
        " (EPANET_LIB is not set and python3 has no `epanet` package)".to_string()
    } else {
        let paths: Vec<String> = looked.iter().map(|path| path.display().to_string()).collect();
        format!(" at {}", paths.join(", "))
    }
}

fn on_new_line(report: &str) -> String {
    if report.is_empty() { String::new() } else { format!("\n{report}") }
}
