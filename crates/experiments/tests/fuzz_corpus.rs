//! The cargo-fuzz corpora replayed on the stable toolchain: every file of `fuzz/corpus/TARGET/`
//! fed to the reader its fuzz target drives (`fuzz/fuzz_targets/TARGET.rs`), as the target feeds
//! it — text that is not UTF-8 is skipped, as libFuzzer's `&str` targets skip it. A reader that
//! panics on one fails the test, naming the file (docs/soak.md, "Fuzzing").

use std::path::{Path, PathBuf};

use experiments::{DemandProfile, Scenario};

const FUZZ: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fuzz");

/// Every file of `fuzz/corpus/<target>/` and its text (None where it is not UTF-8).
fn corpus(target: &str) -> Vec<(PathBuf, Option<String>)> {
    let dir = Path::new(FUZZ).join("corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{}: an empty corpus", dir.display());
    files
        .into_iter()
        .map(|path| {
            let bytes = std::fs::read(&path).unwrap();
            (path, String::from_utf8(bytes).ok())
        })
        .collect()
}

/// Feed every text of `target`'s corpus to `read`; a panic names the file.
fn replay(target: &str, read: impl Fn(&str)) -> usize {
    let files = corpus(target);
    for (path, text) in &files {
        if let Some(text) = text {
            let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| read(text)));
            assert!(caught.is_ok(), "{target}: the reader panicked on {}", path.display());
        }
    }
    files.len()
}

#[test]
fn the_network_toml_reader_never_panics_on_its_corpus() {
    replay("network_toml", |text| {
        let _ = hydraulics::parse_network(text, Path::new("fuzz.toml"));
    });
}

#[test]
fn the_inp_reader_never_panics_on_its_corpus() {
    replay("inp", |text| {
        let _ = hydraulics::inp::read_inp_text(text, Path::new("fuzz.inp"));
    });
}

#[test]
fn the_profile_reader_never_panics_on_its_corpus() {
    replay("profile", |text| {
        let _ = DemandProfile::parse_csv(text, Path::new("fuzz.csv"));
    });
}

#[test]
fn the_scenario_reader_never_panics_on_its_corpus() {
    let origin = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/scenarios/fuzz.toml");
    replay("scenario", |text| {
        let _ = Scenario::parse(text, &origin);
    });
}
