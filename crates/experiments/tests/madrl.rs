//! The MADRL controllers with the shipped policies: they load, fit the booster station, run
//! through the runner (end to end, a few seconds), and a bad policy file is a typed error.

use std::path::PathBuf;

use experiments::{Scenario, run};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/")).join(rel)
}

fn scenario_on(file: &str, controller: &str, text: &[(&str, &str)]) -> Scenario {
    let text: Vec<(String, String)> = text.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    Scenario::load(data(file)).unwrap().with_controller(controller, &[]).unwrap().with_text_parameters(&text)
}

fn scenario(controller: &str, text: &[(&str, &str)]) -> Scenario {
    scenario_on("scenarios/startup30s.toml", controller, text)
}

#[test]
fn end_to_end_madrl_agents_on_pump_curves_are_below_proportional_pressure_on_cost_and_deviation_and_talk_over_the_bus()
{
    let day = "scenarios/day30min.toml";
    let none = run(&scenario_on(day, "uncontrolled", &[]), &mut |_| {}).unwrap().summary;
    let pp = run(&scenario_on(day, "proportional-pressure", &[]), &mut |_| {}).unwrap().summary;
    // Proportional pressure S = 1.0: 76.59, mean flow deviation 0.01147 m³/h.
    assert!((pp.total_cost - 76.59).abs() < 0.01 && (pp.flow_deviation_mean - 0.01147).abs() < 1e-5, "{pp:?}");
    // The shipped policies (docs/madrl.md), set points of the local loops with the pumps on
    // scaled proportional pressure curves, valve span 0.005: central 75.93 and
    // 0.01138 m³/h (pump span 0.0625), partial 75.67 and 0.01135 (pump span 0.125), the
    // best evaluated checkpoints of their runs; 2 % margin. Both are below proportional
    // pressure on total cost and on mean flow deviation (central by 0.9 % and 0.9 %, partial by
    // 1.2 % and 1.1 %), below the constant set points they replace (76.79 / 0.0180, 76.08 /
    // 0.0217) and within 140 % of MPC (56.31; 135 % and 134 %).
    for (name, per_step, cost, deviation, spans) in
        [("madrl-central", 42, 75.93, 0.01138, (0.005, 0.0625)), ("madrl-partial", 30, 75.67, 0.01135, (0.005, 0.125))]
    {
        let r = run(&scenario_on(day, name, &[]), &mut |_| {}).unwrap().summary;
        assert!((r.total_cost / cost - 1.0).abs() < 0.02, "{name}: {} vs {cost} shipped", r.total_cost);
        assert!((r.flow_deviation_mean / deviation - 1.0).abs() < 0.02, "{name}: {}", r.flow_deviation_mean);
        assert!(r.total_cost < 0.5 * 155.0 && r.flow_deviation_mean < 0.5 * 0.056, "{name}: not below the levels");
        assert!(r.total_cost < 76.08 && r.flow_deviation_mean < 0.0180, "{name}: not below the constant set points");
        assert!(r.total_cost < pp.total_cost, "{name}: {} vs proportional pressure {}", r.total_cost, pp.total_cost);
        assert!(
            r.flow_deviation_mean < pp.flow_deviation_mean,
            "{name}: flow deviation {} vs proportional pressure {}",
            r.flow_deviation_mean,
            pp.flow_deviation_mean
        );
        assert!(r.total_cost < 1.4 * 56.31, "{name}: {} above 140 % of MPC", r.total_cost);
        for pump in ["pump1", "pump2"] {
            let designed = pp.parameters.get(&format!("{pump}.l_prop_bar_per_m3h"));
            assert_eq!(r.parameters.get(&format!("{pump}.l_prop_bar_per_m3h")), designed, "{name}: the curve of PP");
        }
        assert!(r.total_cost < 0.07 * none.total_cost, "{name}: {} vs uncontrolled {}", r.total_cost, none.total_cost);
        assert_eq!(r.parameters.get("set_points"), Some(&1.0), "{name}");
        let grid = (r.parameters.get("valve_span").copied(), r.parameters.get("pump_span").copied());
        assert_eq!(grid, (Some(spans.0), Some(spans.1)), "{name}: the factor spans of its file");
        // every 0.5 s: central agents send their outputs (and demands) to all six others;
        // partial ones only the five valves their demand
        assert_eq!(r.messages, per_step * 3600, "{name}");
        assert_eq!(r.messages_refused, 0);
    }
}

#[test]
fn a_bad_policy_file_is_an_error_naming_the_file() {
    let dir = std::env::temp_dir().join(format!("fluidmas-madrl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.safetensors");
    std::fs::write(&bad, b"not a policy").unwrap();
    let path = bad.display().to_string();
    let err = run(&scenario("madrl-partial", &[("policy", &path)]), &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains(&path) && err.contains("policy"), "{err}");
    let err = run(&scenario("madrl-partial", &[("policy", "no/such/file")]), &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("no/such/file"), "{err}");
    // a central policy for the partial controller
    let central = data("policies/madrl-central.safetensors").display().to_string();
    let err = run(&scenario("madrl-partial", &[("policy", &central)]), &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("central"), "{err}");
    let err = run(&scenario("madrl-partial", &[("nonsense", "x")]), &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("nonsense"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
