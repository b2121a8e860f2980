//! The demand-profile reader (`DemandProfile::parse_csv`) on any text: typed errors, no panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|text: &str| {
    let _ = experiments::DemandProfile::parse_csv(text, std::path::Path::new("fuzz.csv"));
});
