//! `fluidmas soak` end to end: the CI soak of 10⁵ control periods of the booster station (random
//! commands and faults), its JSON summary, and a failing soak's exit status.

use std::process::Command;

const BOOSTER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/booster_station.toml");

fn fluidmas(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

#[test]
fn soak_runs_a_hundred_thousand_periods_of_the_booster_station() {
    let out = fluidmas(&["soak", BOOSTER, "--steps", "100000", "--seed", "21", "--json"]);
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["periods"], 100_000);
    assert_eq!(summary["physics_steps"], 2_000_000);
    for count in ["solver_failures", "non_finite_states", "mass_violations", "invalid_commands_accepted"] {
        assert_eq!(summary[count], 0, "{count}");
    }
    // 7 agents × 10⁵ periods, 15 % invalid: about 105,000 rejected.
    let rejected = summary["invalid_commands_rejected"].as_f64().unwrap();
    assert!((rejected / 7e5 - 0.15).abs() < 0.005, "{rejected}");
    // 1,000 fault windows, 1.5 faults each on average, every plant kind among them.
    let faults = summary["faults"].as_object().unwrap();
    assert_eq!(faults.len(), 6, "{faults:?}");
    let total: f64 = faults.values().map(|n| n.as_f64().unwrap()).sum();
    assert!((1300.0..=1700.0).contains(&total), "{total}");
}

#[test]
fn a_soak_that_finds_failures_exits_non_zero() {
    // A tolerance below rounding (1e-10 m³/h here): the periods that carry flow are violations.
    let out = fluidmas(&["soak", BOOSTER, "--steps", "100", "--mass-tolerance", "1e-300"]);
    assert!(!out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!stdout.contains("mass-balance violations: 0 "), "{stdout}");
    assert!(stdout.contains("failure at period") && stdout.contains("m³/h at '"), "{stdout}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("failures in 100 control periods"), "{stderr}");
}
