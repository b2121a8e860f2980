//! EPANET and fluidmas side by side, in one process: a steady solve of Net3 and of the
//! 100 × 100 grid (cold, from the initial flows, and warm, from the last solution) and a 24-hour
//! extended-period run of Net3 at its 1-hour step. Prints each time, both sides and the ratio,
//! and each side's Newton trials (EPANET's `EN_getstatistic(EN_ITERATIONS)`; of the 24-hour
//! run, all its times together).
//!
//! ```sh
//! cargo bench -p epanet-reference --bench epanet_vs_fluidmas
//! ```
//!
//! Without EPANET's library it prints why and exits 0 (with `FLUIDMAS_REQUIRE_EPANET=1` it fails).

use std::path::Path;
use std::time::Duration;

use epanet_reference::{
    Reference, ReferenceError, Start, Timing, fluidmas_period_run_time, fluidmas_steady_solve_time, network,
    reference_or_skip,
};

/// One line of the table: the work, EPANET's median and fluidmas's, their ratio and trials.
fn report(work: &str, epanet: Result<Timing, ReferenceError>, fluidmas: Result<Timing, ReferenceError>) {
    let micros = |d: Duration| d.as_secs_f64() * 1e6;
    match (epanet, fluidmas) {
        (Ok(epanet), Ok(fluidmas)) => println!(
            "{work:<30} EPANET {:>11.1} µs   fluidmas {:>11.1} µs   fluidmas/EPANET {:>6.3}   trials {:>3} / {:>3}   (medians of {} runs)",
            micros(epanet.median),
            micros(fluidmas.median),
            fluidmas.median.as_secs_f64() / epanet.median.as_secs_f64(),
            epanet.trials,
            fluidmas.trials,
            epanet.repeats,
        ),
        (Ok(epanet), Err(error)) => {
            println!("{work:<30} EPANET {:>11.1} µs   fluidmas: {error}", micros(epanet.median))
        }
        (Err(error), _) => println!("{work:<30} EPANET: {error}"),
    }
}

fn steady(epanet: &Reference, name: &str, file: &Path, repeats: usize) {
    for (start, label) in [(Start::Cold, "cold"), (Start::Warm, "warm")] {
        report(
            &format!("steady {name} ({label})"),
            epanet.steady_solve_time(file, repeats, start),
            fluidmas_steady_solve_time(file, repeats, start),
        );
    }
}

fn main() {
    let Some(epanet) = reference_or_skip("bench epanet_vs_fluidmas") else { return };
    println!("EPANET toolkit {} and fluidmas in one process, on the same files", epanet.version());
    let net3 = network("Net3.inp");
    steady(&epanet, "Net3.inp", &net3, 2000);
    steady(&epanet, "grid-100x100.inp", &network("grid-100x100.inp"), 20);
    report("24-h period Net3.inp", epanet.period_run_time(&net3, 200), fluidmas_period_run_time(&net3, 200));
}
