//! The market mechanism end to end: its rules hold, it serves every demand, pump 2 stays out
//! of the market until it is needed, bidding rounds barely matter, and a partition hurts it.

use std::path::PathBuf;

use experiments::scenario::DisruptionRecord;
use experiments::{RunResult, Scenario, run};

fn scenario(name: &str, params: &[(&str, f64)]) -> Scenario {
    let path = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/")).join(name);
    let params: Vec<(String, f64)> = params.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    Scenario::load(path).unwrap().with_controller("market", &params).unwrap()
}

/// The accepted purchases of the negotiation log: (time, buyer, seller, flow, price, budget).
fn purchases(r: &RunResult) -> Vec<(f64, String, String, f64, f64, f64)> {
    let log = &r.report.files.iter().find(|(n, _)| n == "negotiation.csv").expect("a negotiation log").1;
    let mut reader = csv::Reader::from_reader(log.as_bytes());
    let header = reader.headers().unwrap().clone();
    assert_eq!(
        &header,
        vec!["time_s", "round", "bidding_round", "buyer", "seller", "flow_m3h", "price", "budget", "accepted"]
    );
    reader
        .records()
        .map(Result::unwrap)
        .filter(|c| &c[8] == "1")
        .map(|c| {
            let f = |k: usize| c[k].parse::<f64>().unwrap();
            (f(0), c[3].to_string(), c[4].to_string(), f(5), f(6), f(7))
        })
        .collect()
}

#[test]
fn market_startup_rules_hold_and_every_demand_is_met() {
    let r = run(&scenario("startup30s.toml", &[]), &mut |_| {}).unwrap();
    assert_eq!(r.summary.messages_refused, 0, "the market never tries a non-neighbour link");
    assert!(r.summary.messages > 0);
    let bought = purchases(&r);
    assert!(!bought.is_empty());
    for (t, buyer, _, _, price, budget) in &bought {
        assert!(price <= budget, "{buyer} paid {price} > budget {budget} at {t}");
    }
    // pump 1 sells nothing to pump 2 until valve 5 demands (21 s)
    let first = bought.iter().find(|p| p.1 == "pump2").expect("pump 2 buys once valve 5 demands");
    assert!(first.0 >= 21.0 && first.2 == "pump1", "{first:?}");
    let p2 = r.agents.index("pump2").unwrap();
    for (k, &t) in r.record.time.iter().enumerate() {
        if (3.0..21.0).contains(&t) {
            assert!(r.record.setting[p2][k] < 0.05, "pump 2 idles at t = {t}");
        }
    }
    // every demand met within a few negotiation periods (within 5 %, the scarcity is 2 %)
    for (valve, start) in [("valve1", 1.0), ("valve3", 11.0), ("valve5", 21.0)] {
        let i = r.agents.index(valve).unwrap();
        for (k, &t) in r.record.time.iter().enumerate() {
            // (skipping the 3 s after any valve starts, when the others see a transient)
            let settling = [1.0, 11.0, 21.0].iter().any(|s| (*s..s + 3.0).contains(&t));
            if t >= start + 3.0 && !settling {
                assert!((r.record.flow[i][k] - 0.5).abs() <= 0.025, "{valve} at t = {t}: {}", r.record.flow[i][k]);
            }
        }
    }
}

#[test]
fn market_buying_order_downstream_first_is_the_one_that_works() {
    let down = run(&scenario("startup30s.toml", &[]), &mut |_| {}).unwrap();
    let up = run(&scenario("startup30s.toml", &[("downstream_first", 0.0)]), &mut |_| {}).unwrap();
    // upstream first, pump 2 buys before it has sold anything: the upper zone is short
    assert!(
        up.summary.total_cost > 2.0 * down.summary.total_cost,
        "{} vs {}",
        up.summary.total_cost,
        down.summary.total_cost
    );
}

#[test]
fn end_to_end_market_day_bidding_rounds_barely_matter_and_a_partition_hurts() {
    let costs: Vec<f64> = [1.0, 3.0, 5.0]
        .iter()
        .map(|&b| {
            let s = run(&scenario("day30min.toml", &[("bidding_rounds", b)]), &mut |_| {}).unwrap().summary;
            assert_eq!(s.messages_refused, 0, "{b} bidding rounds: the market talks to neighbours only");
            s.total_cost
        })
        .collect();
    for c in &costs {
        assert!((c - costs[0]).abs() < 0.02 * costs[0], "{costs:?}");
    }
    let mut cut = scenario("day30min.toml", &[]);
    cut.disruptions.push(DisruptionRecord::Partition { at: 300.0, heal: None, groups: None });
    let cut = run(&cut, &mut |_| {}).unwrap().summary;
    assert!(
        cut.total_cost > 2.0 * costs[0],
        "the upper zone loses pump 1's supply: {} vs {}",
        cut.total_cost,
        costs[0]
    );
    // the partition loses messages (dropped); the market still never breaks its topology
    assert!(cut.messages_dropped > 0);
    assert_eq!(cut.messages_refused, 0);
}
