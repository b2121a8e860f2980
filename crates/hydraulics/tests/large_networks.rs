//! The solver on large generated plants: a 20-zone building (100 agents), a district of 10
//! buildings × 10 zones × 4 consumers (500 agents) and a district of 8 buildings with two pumps in
//! parallel per zone. Each steady state found must balance mass at every junction and energy on
//! every open link, pass no reverse flow through a one-way link, and leave no closed one-way link
//! that its head would open.

use hydraulics::generate::{BuildingSpec, building, district};
use hydraulics::{HydraulicState, LinkStatus, Network, Solver, mass_imbalance};

/// Energy residual |h_L(Q) − (H_a − H_b)| (bar) allowed on an open link: the solver's own
/// tolerance is 1e-9 bar.
const ENERGY_TOLERANCE: f64 = 1e-8;

/// Solve with every pump at `speed` and every valve at `opening`, from a cold start, and check
/// the state; returns it.
fn solve_and_check(net: &Network, speed: f64, opening: f64) -> HydraulicState {
    let mut settings = net.initial_settings();
    for (k, _) in net.pumps().collect::<Vec<_>>() {
        settings[k] = speed;
    }
    for (k, _) in net.valves().collect::<Vec<_>>() {
        settings[k] = opening;
    }
    let mut state = HydraulicState::cold(net);
    let stats = Solver::new(net)
        .solve_steady(net, &settings, &mut state)
        .unwrap_or_else(|e| panic!("{} at n = {speed}, v = {opening}: {e}", net.name));
    let imbalance = mass_imbalance(net, &state.flows);
    assert!(imbalance < 1e-9, "{}: mass imbalance {imbalance} m³/h", net.name);
    for (k, link) in net.links.iter().enumerate() {
        let (q, dh) = (state.flows[k], state.heads[link.from] - state.heads[link.to]);
        match (state.status[k], link.kind.law(settings[k], q)) {
            (LinkStatus::Open, Some(law)) => {
                let r = (law.head_loss - dh).abs();
                assert!(r <= ENERGY_TOLERANCE, "{}: {} off its law by {r} bar (Q = {q})", net.name, link.id);
            }
            _ => assert_eq!(q, 0.0, "{}: closed {} passes {q}", net.name, link.id),
        }
        if link.one_way {
            assert!(q >= 0.0, "{}: {} flows back ({q})", net.name, link.id);
            if let (LinkStatus::Closed, Some(push)) = (state.status[k], link.opening_head(settings[k])) {
                assert!(dh + push <= 1e-6, "{}: {} closed with {dh} + {push} bar to open it", net.name, link.id);
            }
        }
    }
    assert!(stats.residual <= 1e-9, "{}: residual {}", net.name, stats.residual);
    state
}

/// Flow into the network's consumers (m³/h): the flow through every valve.
fn delivered(net: &Network, state: &HydraulicState) -> f64 {
    net.valves().map(|(k, _)| state.flows[k]).sum()
}

#[test]
fn a_twenty_zone_building_solves_at_every_load() {
    let net = building(&BuildingSpec::new(20, 4, 1)).unwrap();
    assert_eq!(net.pumps().count() + net.valves().count(), 100);
    for opening in [0.0, 0.02, 0.1, 1.0] {
        let state = solve_and_check(&net, 1.0, opening);
        if opening > 0.0 {
            assert!(delivered(&net, &state) > 0.1, "v = {opening}: {}", delivered(&net, &state));
        }
    }
    // Slow pumps lift less than a stack of 20 zones: the upper zones go dry, the solve still ends.
    solve_and_check(&net, 0.5, 0.05);
}

#[test]
fn a_district_of_ten_ten_zone_buildings_solves() {
    let net = district(10, &BuildingSpec::new(10, 4, 1)).unwrap();
    assert_eq!(net.pumps().count() + net.valves().count(), 500);
    for opening in [0.0, 0.01, 0.05] {
        let state = solve_and_check(&net, 1.0, opening);
        if opening > 0.0 {
            let feed = state.flows[net.link("main.feed").unwrap()];
            assert!((feed - delivered(&net, &state)).abs() < 1e-8, "the feed brings what the consumers draw");
        }
    }
}

#[test]
fn a_district_with_parallel_pumps_shares_each_zone_between_its_pumps() {
    let net = district(8, &BuildingSpec::new(2, 3, 2)).unwrap();
    for opening in [0.0, 0.05, 0.2] {
        let state = solve_and_check(&net, 1.0, opening);
        for b in 1..=8 {
            for z in 1..=2 {
                let q = |k: usize| state.flows[net.link(&format!("b{b}.zone{z}.pump{k}")).unwrap()];
                assert!((q(1) - q(2)).abs() < 1e-8, "v = {opening}: b{b} zone {z}: {} vs {}", q(1), q(2));
            }
        }
    }
}
