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
fn end_to_end_madrl_agents_meet_the_demands_far_better_than_doing_nothing_and_talk_over_the_bus() {
    let day = "scenarios/day30min.toml";
    let none = run(&scenario_on(day, "uncontrolled", &[]), &mut |_| {}).unwrap().summary;
    // The shipped policies (docs/madrl.md): central 154.99, partial 169.68 (the best evaluated
    // checkpoints of their runs), mean flow deviation 0.056 m³/h each, against 1631 uncontrolled
    // and proportional pressure S = 1.0's 76.6 and 0.012, which they do not reach; 2 % margin.
    for (name, per_step, cost) in [("madrl-central", 42, 154.99), ("madrl-partial", 30, 169.68)] {
        let r = run(&scenario_on(day, name, &[]), &mut |_| {}).unwrap().summary;
        assert!(r.total_cost < 1.02 * cost, "{name}: {} vs {cost} shipped", r.total_cost);
        assert!(r.flow_deviation_mean < 1.02 * 0.056, "{name}: {}", r.flow_deviation_mean);
        assert!(r.total_cost < 0.11 * none.total_cost, "{name}: {} vs uncontrolled {}", r.total_cost, none.total_cost);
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
