//! The EPANET `.inp` reader (`hydraulics::inp::read_inp_text`, to the network model) on any
//! text: typed errors, no panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|text: &str| {
    let _ = hydraulics::inp::read_inp_text(text, std::path::Path::new("fuzz.inp"));
});
