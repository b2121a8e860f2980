//! The reference booster station against the sanity figures of DESIGN.md §3.

use hydraulics::{HydraulicState, Network, Report, Solver, mass_imbalance};

fn booster() -> Network {
    hydraulics::booster_station()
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

/// Head loss of a link from its parameters, written out again here (not the solver's code):
/// pumps −(α1 Q² + α2 Q n + α3 n²), pipes l Q|Q|, linear valves Q|Q| / (Kvs v)².
fn independent_head_loss(net: &Network, k: usize, setting: f64, q: f64) -> Option<f64> {
    use hydraulics::LinkKind::*;
    match &net.links[k].kind {
        Pump(p) => Some(-(p.alpha[0] * q * q + p.alpha[1] * q * setting + p.alpha[2] * setting * setting)),
        Pipe(p) | CheckValve(p) => Some(p.resistance * q * q.abs()),
        Valve(v) => (setting > 0.0).then(|| q * q.abs() / (v.kvs * setting).powi(2)),
    }
}

/// Links (with direction sign) on the path from the tank to each outlet; the station is a tree.
fn paths_to_outlets(net: &Network) -> Vec<(usize, Vec<(usize, f64)>)> {
    let tank = net.node("tank").unwrap();
    let mut parent: Vec<Option<(usize, usize, f64)>> = vec![None; net.nodes.len()];
    let mut stack = vec![tank];
    let mut seen = vec![false; net.nodes.len()];
    seen[tank] = true;
    while let Some(n) = stack.pop() {
        for (k, l) in net.links.iter().enumerate() {
            let (other, sign) = if l.from == n {
                (l.to, 1.0)
            } else if l.to == n {
                (l.from, -1.0)
            } else {
                continue;
            };
            if !seen[other] {
                seen[other] = true;
                parent[other] = Some((n, k, sign));
                stack.push(other);
            }
        }
    }
    net.nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| matches!(n.kind, hydraulics::NodeKind::Outlet))
        .map(|(i, _)| {
            let mut path = Vec::new();
            let mut at = i;
            while let Some((p, k, sign)) = parent[at] {
                path.push((k, sign));
                at = p;
            }
            (i, path)
        })
        .collect()
}

/// Energy balance on every tank → outlet path that carries flow: Σ h_L = H_tank − H_outlet.
fn assert_energy_balance(net: &Network, settings: &[f64], state: &HydraulicState, tol: f64) {
    let tank = net.node("tank").unwrap();
    for (outlet, path) in paths_to_outlets(net) {
        if path.iter().any(|&(k, _)| state.status[k] == hydraulics::LinkStatus::Closed || state.flows[k] == 0.0) {
            continue; // a closed link: no equality along this path
        }
        let Some(sum) = path
            .iter()
            .map(|&(k, sign)| independent_head_loss(net, k, settings[k], state.flows[k]).map(|h| sign * h))
            .sum::<Option<f64>>()
        else {
            continue;
        };
        let expected = state.heads[tank] - state.heads[outlet];
        assert!((sum - expected).abs() < tol, "path to {}: Σ h_L = {sum}, ΔH = {expected}", net.nodes[outlet].id);
    }
}

#[test]
fn energy_balance_on_every_path_at_the_sanity_points() {
    let net = booster();
    for (speeds, openings) in [([1.0, 1.0], [1.0; 5]), ([1.0, 0.0], [1.0; 5]), ([0.7, 0.5], [0.3, 1.0, 0.6, 0.2, 0.9])]
    {
        let mut settings = net.initial_settings();
        settings[net.link("pump1").unwrap()] = speeds[0];
        settings[net.link("pump2").unwrap()] = speeds[1];
        for (k, v) in openings.iter().enumerate() {
            settings[net.link(&format!("valve{}", k + 1)).unwrap()] = *v;
        }
        let mut state = HydraulicState::cold(&net);
        Solver::new(&net).solve_steady(&net, &settings, &mut state).unwrap();
        assert_energy_balance(&net, &settings, &state, 1e-8);
    }
}

mod random_commands {
    use super::*;
    use proptest::prelude::*;

    fn speed() -> impl Strategy<Value = f64> {
        prop_oneof![1 => Just(0.0), 4 => 0.4..=1.0f64]
    }

    fn opening() -> impl Strategy<Value = f64> {
        prop_oneof![1 => Just(0.0), 1 => Just(1.0), 6 => 0.0..=1.0f64]
    }

    proptest! {
        // A fixed seed: the same 10,000 commands on every run (the project is deterministic).
        #![proptest_config(ProptestConfig {
            cases: 10_000,
            rng_seed: proptest::test_runner::RngSeed::Fixed(20261213),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// Any command within the actuator ranges: no error, no NaN, no negative pump flow, mass
        /// balance at every junction and energy balance on every path (cold start each time).
        #[test]
        fn any_command_gives_a_physical_state(n1 in speed(), n2 in speed(), v in proptest::array::uniform5(opening())) {
            let net = booster();
            let mut settings = net.initial_settings();
            settings[net.link("pump1").unwrap()] = n1;
            settings[net.link("pump2").unwrap()] = n2;
            for (k, x) in v.iter().enumerate() {
                settings[net.link(&format!("valve{}", k + 1)).unwrap()] = *x;
            }
            let mut state = HydraulicState::cold(&net);
            let stats = Solver::new(&net).solve_steady(&net, &settings, &mut state);
            prop_assert!(stats.is_ok(), "{:?} at {settings:?}", stats);
            prop_assert!(state.flows.iter().chain(&state.heads).all(|x| x.is_finite()));
            for (k, _) in net.pumps() {
                prop_assert!(state.flows[k] >= 0.0, "pump flow {}", state.flows[k]);
            }
            prop_assert!(mass_imbalance(&net, &state.flows) < 1e-9);
            assert_energy_balance(&net, &settings, &state, 1e-8);
        }
    }
}
