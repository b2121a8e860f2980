//! The reference booster station against the sanity figures of DESIGN.md §3.

use hydraulics::{HydraulicState, Network, Report, Solver, load_network, mass_imbalance};

fn booster() -> Network {
    load_network(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/booster_station.toml")).expect("ships valid")
}

fn solve(net: &Network, speeds: [f64; 2], openings: [f64; 5]) -> Report {
    let mut settings = net.initial_settings();
    for (k, n) in speeds.iter().enumerate() {
        settings[net.link(&format!("pump{}", k + 1)).unwrap()] = *n;
    }
    for (k, v) in openings.iter().enumerate() {
        settings[net.link(&format!("valve{}", k + 1)).unwrap()] = *v;
    }
    let mut state = HydraulicState::cold(net);
    let stats = Solver::new(net).solve_steady(net, &settings, &mut state).expect("converges");
    assert!(mass_imbalance(net, &state.flows) < 1e-9);
    Report::new(net, &settings, &state, stats)
}

fn outflows(r: &Report) -> Vec<f64> {
    (1..=5).map(|k| r.valves[&format!("valve{k}")].flow).collect()
}

fn assert_within(actual: &[f64], expected: &[f64], rel: f64, what: &str) {
    for (a, e) in actual.iter().zip(expected) {
        assert!((a - e).abs() <= rel * e.abs(), "{what}: got {actual:?}, expected {expected:?} within {rel}");
    }
}

#[test]
fn all_open_both_pumps_full_speed() {
    let net = booster();
    let r = solve(&net, [1.0, 1.0], [1.0; 5]);
    eprintln!("{:?} {:?}", outflows(&r), r.pumps);
    assert_within(&outflows(&r), &[1.585, 1.100, 0.511, 2.101, 1.952], 0.005, "outflows");
    assert_within(&[r.pumps["pump1"].flow, r.pumps["pump2"].flow], &[7.249, 4.053], 0.005, "pump flows");
    assert_within(&[r.pumps["pump1"].power, r.pumps["pump2"].power], &[233.1, 162.4], 0.005, "powers");
}

#[test]
fn half_open_valves_can_all_get_their_demand() {
    let net = booster();
    let r = solve(&net, [1.0, 1.0], [0.5; 5]);
    eprintln!("{:?}", outflows(&r));
    assert_within(&outflows(&r), &[1.088, 0.934, 0.800, 1.450, 1.388], 0.005, "outflows");
}

#[test]
fn water_reaches_the_upper_zone_through_a_stopped_pump() {
    let net = booster();
    let r = solve(&net, [1.0, 0.0], [1.0; 5]);
    eprintln!("{:?} {:?}", outflows(&r), r.pumps);
    assert_within(&outflows(&r), &[1.793, 1.509, 1.301, 1.000, 0.707], 0.005, "outflows");
    assert_within(&[r.pumps["pump1"].power, r.pumps["pump2"].power], &[215.3, 6.0431], 0.005, "powers");
}

#[test]
fn all_valves_closed_no_flow_and_shutoff_power() {
    let net = booster();
    let r = solve(&net, [1.0, 1.0], [0.0; 5]);
    eprintln!("{:?} {:?}", outflows(&r), r.pumps);
    for (id, link) in &r.links {
        assert!(link.flow.abs() < 1e-9, "{id} carries {}", link.flow);
    }
    for p in r.pumps.values() {
        assert!((p.power - 59.07).abs() < 0.01, "{p:?}");
    }
}
