//! Scaling benchmark [issue targets: 100 agents ≤ 5 s, 1,000 agents ≤ 60 s]: a 30-minute day
//! scenario under constant pressure on generated plants — a 20-zone building of 4 consumers a
//! zone (20 pumps, 80 valves), a 200-zone one (200 pumps, 800 valves) and a district of 25
//! buildings × 8 zones × 4 consumers on a ring main (200 pumps, 800 valves) — each generated as `fluidmas generate` does (day profile with
//! the peak scaled to the plant, seed 2024), then designed and simulated (72,000 physics steps).
//! Prints the wall time of the design and run per plant; no files are written.
//!
//! Run: `cargo bench -p experiments --bench scale_constant_pressure` (add `-- building`,
//! `-- tall-building` or `-- district` for one of them).

use std::time::Instant;

use experiments::profile::plant_day_profile;
use experiments::{Scenario, run};
use hydraulics::Network;
use hydraulics::generate::{BuildingSpec, building, district};

/// The scenario `fluidmas generate` writes for `net`, with `consumers` drawing through one pump
/// or feed main at most.
fn scenario(net: Network, consumers: f64) -> Scenario {
    let seed = 2024;
    let profile = plant_day_profile(&net, consumers, seed);
    let dir = std::env::temp_dir();
    let name = net.name.clone();
    Scenario::for_plant(
        &name,
        "generated plant (benchmark)",
        dir.join("scenario.toml"),
        dir.join("network.toml"),
        dir.join("profile.csv"),
        net,
        profile,
        None,
        seed,
    )
    .expect("a generated scenario is valid")
}

fn main() {
    let only: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let wanted = |name: &str| only.is_empty() || only.iter().any(|o| o == name);
    let mut plants = Vec::new();
    if wanted("building") {
        let spec = BuildingSpec::new(20, 4, 1);
        plants.push((building(&spec).expect("valid"), spec.consumers_per_pump()));
    }
    if wanted("tall-building") {
        let spec = BuildingSpec::new(200, 4, 1);
        plants.push((building(&spec).expect("valid"), spec.consumers_per_pump()));
    }
    if wanted("district") {
        let net = district(25, &BuildingSpec::new(8, 4, 1)).expect("valid");
        plants.push((net, (25 * 8 * 4) as f64));
    }
    let mut failed = false;
    for (net, consumers) in plants {
        let agents = net.pumps().count() + net.valves().count();
        let name = net.name.clone();
        let scenario = scenario(net, consumers);
        let start = Instant::now();
        match run(&scenario, &mut |_| {}) {
            Ok(result) => println!(
                "scale_constant_pressure/{name} ({agents} agents, {:.0} s simulated): {:.2} s wall, total cost {:.3}",
                scenario.duration,
                start.elapsed().as_secs_f64(),
                result.summary.total_cost
            ),
            Err(e) => {
                println!(
                    "scale_constant_pressure/{name} ({agents} agents): failed after {:.2} s: {e}",
                    start.elapsed().as_secs_f64()
                );
                failed = true;
            }
        }
    }
    if failed {
        std::process::exit(1);
    }
}
