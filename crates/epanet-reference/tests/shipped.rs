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
