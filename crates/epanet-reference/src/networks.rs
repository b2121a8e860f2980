//! The shipped `.inp` networks (`data/networks/epanet/`) and the test switch for the library.

use std::io::Write;
use std::path::PathBuf;

use crate::reference::Reference;

/// The environment variable that makes a missing EPANET library a test failure (CI sets it).
pub const REQUIRE_VARIABLE: &str = "FLUIDMAS_REQUIRE_EPANET";

/// The folder of the shipped EPANET networks.
pub fn network_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/networks/epanet")
}

/// A shipped network by file name, e.g. `network("Net3.inp")`.
pub fn network(name: &str) -> PathBuf {
    network_dir().join(name)
}

/// Every shipped `.inp` file, sorted by name (empty if the folder cannot be read).
pub fn shipped_networks() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(network_dir())
        .map(|entries| entries.filter_map(|entry| entry.ok().map(|entry| entry.path())).collect())
        .unwrap_or_default();
    files.retain(|path| path.extension().is_some_and(|ext| ext == "inp"));
    files.sort();
    files
}

/// The reference for a test or benchmark: `Some` when the library loads; `None` with a printed
/// notice when it does not — unless `FLUIDMAS_REQUIRE_EPANET=1`.
///
/// # Panics
/// When the library does not load and `FLUIDMAS_REQUIRE_EPANET=1`: the test must fail then.
pub fn reference_or_skip(what: &str) -> Option<Reference> {
    match Reference::load() {
        Ok(reference) => Some(reference),
        Err(error) if std::env::var(REQUIRE_VARIABLE).is_ok_and(|value| value == "1") => {
            panic!("{what}: {REQUIRE_VARIABLE}=1 but {error}")
        }
        Err(error) => {
            // Written to the process's stderr itself, past the test harness's capture, so that
            // a skip shows in every test run.
            let _ = writeln!(std::io::stderr(), "skipped {what}: {error}");
            None
        }
    }
}
