//! Every shipped network runs in EPANET without an error or a warning, and the flow-unit family
//! gives the same heads and flows in every unit (which checks this crate's conversions).

use epanet_reference::{FlowUnits, LinkState, Tolerance, compare, network, reference_or_skip, shipped_networks};

#[test]
fn every_shipped_network_runs_in_epanet_without_warnings() {
    let Some(epanet) = reference_or_skip("every_shipped_network_runs_in_epanet_without_warnings") else { return };
    let networks = shipped_networks();
    assert!(networks.len() >= 29, "{} networks shipped", networks.len());
    let mut failures = Vec::new();
    for path in &networks {
        match epanet.run(path) {
            Ok(run) if run.warnings.is_empty() => {
                let t = &run.trajectory;
                println!(
                    "{}: {} times, {} nodes, {} links",
                    path.display(),
                    t.times_s.len(),
                    t.node_ids.len(),
                    t.link_ids.len()
                );
                assert_eq!(t.heads_m.len(), t.times_s.len());
                assert!(t.heads_m.iter().flatten().chain(t.flows_m3h.iter().flatten()).all(|v| v.is_finite()));
            }
            Ok(run) => failures.push(format!("{}: warnings {:?}", path.display(), run.warnings)),
            Err(error) => failures.push(error.to_string()),
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn the_flow_unit_family_agrees_across_all_eleven_units() {
    let Some(epanet) = reference_or_skip("the_flow_unit_family_agrees_across_all_eleven_units") else { return };
    let lps = epanet.run(network("units-lps.inp")).expect("units-lps.inp runs");
    assert_eq!(lps.flow_units, FlowUnits::Lps);
    // J2's base demand 8 L/s, pattern 0.6 at t = 0: 4.8 L/s = 17.28 m³/h.
    let j2 = lps.node_index("J2").expect("J2");
    assert!((lps.demands_m3h[0][j2] - 17.28).abs() < 1e-3, "{}", lps.demands_m3h[0][j2]);
    let v1 = lps.link_index("V1").expect("V1");
    assert!(lps.statuses.iter().all(|s| s[v1] == LinkState::Active), "the PRV controls throughout");
    for unit in FlowUnits::ALL {
        let file = network(&format!("units-{}.inp", unit.keyword().to_lowercase()));
        let run = epanet.run(&file).expect("each unit's file runs");
        assert_eq!(run.flow_units, unit);
        let comparison = compare(&lps.trajectory, &run.trajectory, Tolerance::ISSUE_18);
        println!("{}: {comparison}", unit.keyword());
        assert!(comparison.passed(), "{}: {comparison}", unit.keyword());
        // EPANET's 5-digit table is the only difference left between the units.
        assert!(comparison.worst_flow.as_ref().is_some_and(|w| w.excess() < 0.2), "{}: {comparison}", unit.keyword());
    }
}

#[test]
fn a_missing_library_is_a_typed_error_that_says_what_to_do() {
    let error = epanet_reference::ReferenceError::NotFound { looked: Vec::new() }.to_string();
    assert!(error.contains("pip install owa-epanet") && error.contains("EPANET_LIB"), "{error}");
}

#[test]
fn an_input_error_names_epanets_code_and_the_file() {
    let Some(epanet) = reference_or_skip("an_input_error_names_epanets_code_and_the_file") else { return };
    let file = std::env::temp_dir().join(format!("epanet-reference-bad-{}.inp", std::process::id()));
    std::fs::write(&file, "[JUNCTIONS]\n J1 10 0\n[PIPES]\n P1 J1 NOWHERE 100 200 120\n[END]\n").expect("temp file");
    let error = epanet.run(&file).expect_err("a pipe to an unknown node").to_string();
    let _ = std::fs::remove_file(&file);
    assert!(error.contains("EN_open") && error.contains("epanet-reference-bad"), "{error}");
    assert!(error.contains("200"), "EPANET's input error code: {error}");
}

#[test]
fn each_valve_is_active_then_open_then_closed_then_active_again() {
    let Some(epanet) = reference_or_skip("each_valve_is_active_then_open_then_closed_then_active_again") else {
        return;
    };
    for kind in ["prv", "psv", "pbv", "fcv", "tcv"] {
        let run = epanet.run(network(&format!("valve-{kind}.inp"))).expect("valve network runs");
        let v1 = run.link_index("V1").expect("V1");
        let states: Vec<LinkState> = run.statuses.iter().map(|s| s[v1]).collect();
        let expected = [LinkState::Active, LinkState::Open, LinkState::Closed, LinkState::Active];
        assert_eq!(states, expected, "{kind}");
        assert_eq!(run.trajectory.times_s, [0.0, 3600.0, 7200.0, 10800.0], "{kind}");
        assert!(run.trajectory.flows_m3h[2][v1].abs() < 1e-6, "{kind}: no flow through the closed valve");
    }
    let prv = epanet.run(network("valve-prv.inp")).expect("valve-prv.inp runs");
    let j2 = prv.node_index("J2").expect("J2");
    assert!((prv.pressure_head_m(0, j2).expect("J2 at t = 0") - 42.0).abs() < 1e-3, "the PRV holds 42 m");
    let fcv = epanet.run(network("valve-fcv.inp")).expect("valve-fcv.inp runs");
    let v1 = fcv.link_index("V1").expect("V1");
    assert!((fcv.trajectory.flows_m3h[0][v1] - 18.0 * 3.6).abs() < 1e-2, "the FCV passes 18 L/s");
}

#[test]
fn a_tank_level_moves_by_its_net_inflow() {
    let Some(epanet) = reference_or_skip("a_tank_level_moves_by_its_net_inflow") else { return };
    let run = epanet.run(network("tank-fill-drain.inp")).expect("tank-fill-drain.inp runs");
    let t1 = run.node_index("T1").expect("T1");
    let area = std::f64::consts::PI * 8.0 * 8.0 / 4.0;
    let times = &run.trajectory.times_s;
    for k in 0..times.len() - 1 {
        // EPANET's EN_DEMAND of a tank is its net inflow; the level follows q Δt / A.
        let dt_h = (times[k + 1] - times[k]) / 3600.0;
        let expected = run.tank_level_m(k, t1).expect("a tank") + run.demands_m3h[k][t1] * dt_h / area;
        let level = run.tank_level_m(k + 1, t1).expect("a tank");
        assert!(
            (level - expected).abs() < 1e-3 * level.abs().max(1.0),
            "t = {}: {level} against {expected}",
            times[k + 1]
        );
    }
    let levels: Vec<f64> = (0..times.len()).filter_map(|k| run.tank_level_m(k, t1)).collect();
    let (low, high) = levels.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &l| (lo.min(l), hi.max(l)));
    assert!((high - 5.5).abs() < 1e-3 && (low - 1.5).abs() < 1e-3, "fills to 5.5 m, drains to 1.5 m: {low} … {high}");
    assert_eq!(run.tank_level_m(0, run.node_index("J1").expect("J1")), None);
}

#[test]
fn timing_helpers_time_the_asked_number_of_runs() {
    let Some(epanet) = reference_or_skip("timing_helpers_time_the_asked_number_of_runs") else { return };
    let net1 = network("Net1.inp");
    for start in [epanet_reference::Start::Cold, epanet_reference::Start::Warm] {
        let timing = epanet.steady_solve_time(&net1, 5, start).expect("Net1 solves");
        assert_eq!(timing.repeats, 5);
        assert!(timing.best <= timing.median && timing.best > std::time::Duration::ZERO);
    }
    assert_eq!(epanet.period_run_time(&net1, 2).expect("Net1 runs").repeats, 2);
    assert_eq!(epanet.duration_s(&net1).expect("Net1 opens"), 86400.0);
}
