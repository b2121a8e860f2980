//! EPANET and fluidmas side by side, in one process: a steady solve of Net3 and of the
//! 100 × 100 grid (cold, from the initial flows, and warm, from the last solution) and a 24-hour
//! extended-period run of Net3 at its 1-hour step. Prints each time, both sides and the ratio.
//!
//! ```sh
//! cargo bench -p epanet-reference --bench epanet_vs_fluidmas
//! ```
//!
//! Without EPANET's library it prints why and exits 0 (with `FLUIDMAS_REQUIRE_EPANET=1` it fails).

use std::path::Path;
use std::time::Duration;

use epanet_reference::{Reference, Start, Timing, network, reference_or_skip};

/// One line of the table: the work, EPANET's time and fluidmas's, if it has one yet.
fn report(work: &str, epanet: &Timing, fluidmas: Option<&Timing>) {
    let micros = |d: Duration| d.as_secs_f64() * 1e6;
    match fluidmas {
        Some(fluidmas) => println!(
            "{work:<34} EPANET {:>12.1} µs   fluidmas {:>12.1} µs   fluidmas/EPANET {:>6.3}   (medians of {} and {})",
            micros(epanet.median),
            micros(fluidmas.median),
            fluidmas.median.as_secs_f64() / epanet.median.as_secs_f64(),
            epanet.repeats,
            fluidmas.repeats
        ),
        None => println!(
            "{work:<34} EPANET {:>12.1} µs   fluidmas   (not wired)   (median of {}, best {:.1} µs)",
            micros(epanet.median),
            epanet.repeats,
            micros(epanet.best)
        ),
    }
}

fn steady(epanet: &Reference, file: &Path, repeats: usize) {
    let name = file.file_name().map_or_else(String::new, |name| name.to_string_lossy().into_owned());
    for (start, label) in [(Start::Cold, "cold"), (Start::Warm, "warm")] {
        match epanet.steady_solve_time(file, repeats, start) {
            Ok(timing) => report(&format!("steady {name} ({label})"), &timing, None),
            Err(error) => println!("steady {name} ({label}): {error}"),
        }
    }
}

fn main() {
    let Some(epanet) = reference_or_skip("bench epanet_vs_fluidmas") else { return };
    println!("EPANET toolkit {} in process; fluidmas in the same process, same files", epanet.version());
    steady(&epanet, &network("Net3.inp"), 2000);
    steady(&epanet, &network("grid-100x100.inp"), 20);
    match epanet.period_run_time(network("Net3.inp"), 200) {
        Ok(timing) => report("24-h period Net3.inp", &timing, None),
        Err(error) => println!("24-h period Net3.inp: {error}"),
    }
}
