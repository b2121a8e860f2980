//! A regression state of the sealed-zone hold (`Solver::hold_sealed_zones`, docs/soak.md).
//!
//! `data/sealed_zone/` holds the generated 20-zone building (`fluidmas generate building
//! --zones 20 --valves-per-zone 4`, its faults of that moment applied) and its state before one
//! implicit step of `fluidmas soak out/b20x4/network.toml --seed 1` (faults on), found by that
//! soak with the hold switched off (`SEALED_HEAD_MARGIN` infinite): period 15,942, physics step 17.
//! The step's Newton trials drive zones behind nearly closed valves to heads of 10⁵–10⁶ bar, the
//! zones are then cut off (pumps and taps closed), and without the hold they keep those heads
//! (−4.4·10⁶ … 8.3·10⁵ bar), whose rounding leaves 6.7·10⁻⁶ m³/h of false flow at `zone11.j4`;
//! with it the step ends at 2·10⁻¹¹ m³/h, every head between the fixed heads.

use hydraulics::{HydraulicState, LinkStatus, Solver, SolverOptions, load_network};
use serde::Deserialize;
use std::path::Path;

/// The state before the step: statuses, heads (bar), the first guess of the flows and the
/// flows at the start of the step (m³/h), the actuators' positions, the step (s).
#[derive(Deserialize)]
struct StepStart {
    dt: f64,
    status: Vec<String>,
    heads: Vec<f64>,
    guess: Vec<f64>,
    previous_flows: Vec<f64>,
    settings: Vec<f64>,
}

#[test]
fn a_sealed_zone_cut_off_at_a_trials_head_is_brought_back_and_balances() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sealed_zone");
    let network = load_network(dir.join("network.toml")).unwrap();
    let text = std::fs::read_to_string(dir.join("state.toml")).unwrap();
    let start: StepStart = toml::from_str(&text).unwrap();
    let mut state = HydraulicState::cold(&network);
    state.heads = start.heads;
    state.flows = start.guess;
    state.status = start
        .status
        .iter()
        .map(|s| match s.as_str() {
            "open" => LinkStatus::Open,
            "closed" => LinkStatus::Closed,
            other => panic!("status {other}"),
        })
        .collect();
    let mut solver = Solver::with_options(&network, SolverOptions::for_network(&network));
    let stats = solver.solve_step(&network, &start.settings, start.dt, &start.previous_flows, &mut state).unwrap();
    let imbalance = state.mass_imbalance(&network);
    let (low, high) = network
        .nodes
        .iter()
        .zip(&state.heads)
        .filter(|(n, _)| n.fixed_head().is_some())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, &h)| (lo.min(h), hi.max(h)));
    let (lowest, highest) =
        state.heads.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &h| (lo.min(h), hi.max(h)));
    // Without the hold: 6.7e-6 m³/h, heads −4.4·10⁶ … 8.3·10⁵ bar; with it 2e-11 m³/h.
    assert!(imbalance < 1e-9, "{imbalance:.3e} m³/h out of balance ({stats:?})");
    assert!(
        lowest >= low - 1.0 && highest <= high + 1.0,
        "heads {lowest:.3e} … {highest:.3e} bar, fixed {low} … {high}"
    );
}
