//! The TOML network reader (`hydraulics::parse_network`) on any text: typed errors, no panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|text: &str| {
    let _ = hydraulics::parse_network(text, std::path::Path::new("fuzz.toml"));
});
