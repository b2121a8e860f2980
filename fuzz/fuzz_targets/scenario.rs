//! The scenario reader (`Scenario::parse`) on any text, as if the file were in the repository's
//! `data/scenarios/` (so that `network = "../networks/booster_station.toml"` is found): typed
//! errors, no panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|text: &str| {
    let origin = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/scenarios/fuzz.toml");
    let _ = experiments::Scenario::parse(text, std::path::Path::new(origin));
});
