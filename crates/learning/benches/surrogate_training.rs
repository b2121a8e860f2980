//! Training the surrogate of a generated building at the sizes of
//! [`learning::surrogate::sizes_for_plant`] [target: a 20-zone × 3-valve building, 80 agents,
//! in ≤ 5 min on 2 cores], with the validation R² the sizes reach.
//!
//! Run: `cargo bench -p learning --bench surrogate_training` (the 20-zone building); other
//! zone counts as arguments: `cargo bench -p learning --bench surrogate_training -- 2 5 10 20`.

use std::time::Instant;

use agents::{Agents, CostWeights};
use hydraulics::generate::{BuildingSpec, building};
use learning::Surrogate;
use learning::surrogate::{estimated_fit_seconds, sizes_for_plant};

fn main() {
    let zones: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let zones = if zones.is_empty() { vec![20] } else { zones };
    let threads = rayon::current_num_threads();
    println!("surrogate training at the plant's sizes, {threads} threads");
    println!("zones  agents  samples  hidden  epochs  estimate_s  fit_s  r2_min  r2_median");
    for z in zones {
        let Ok(net) = building(&BuildingSpec::new(z, 3, 1)) else {
            eprintln!("no building of {z} zones");
            continue;
        };
        let agents = Agents::from_network(&net, &CostWeights::default());
        let (sampling, options) = sizes_for_plant(&agents);
        let estimate = estimated_fit_seconds(&net, &agents, &sampling, &options, threads);
        let started = Instant::now();
        let s = match Surrogate::fit(&net, &agents, &sampling, &options, &mut |_, _| {}) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{z} zones: {e}");
                continue;
            }
        };
        let fit_s = started.elapsed().as_secs_f64();
        let mut r2: Vec<f64> = s.r2.values().copied().collect();
        r2.sort_by(f64::total_cmp);
        println!(
            "{z:>5}  {:>6}  {:>7}  {:>6}  {:>6}  {estimate:>10.0}  {fit_s:>5.0}  {:>6.4}  {:>9.4}",
            agents.len(),
            sampling.samples,
            options.hidden.iter().map(usize::to_string).collect::<Vec<_>>().join(","),
            options.epochs,
            s.r2_min,
            r2[r2.len() / 2],
        );
        let worst: Vec<String> =
            s.r2.iter().filter(|(_, r)| **r < 0.99).map(|(name, r)| format!("{name} {r:.3}")).collect();
        if !worst.is_empty() {
            println!("       below 0.99: {}", worst.join(", "));
        }
    }
}
