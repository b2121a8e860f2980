//! One negotiation round of the market [targets: booster station ≤ 50 µs; a generated tree of
//! 100 valves and 10 pumps ≤ 5 ms], messages over the in-process bus included.
//!
//! Run: `cargo bench -p control --bench market`.

use std::hint::black_box;

use agents::{Agents, Bus, CostWeights, Observation};
use control::market::{LogSampling, Market, MarketParams};
use control::{ControlInput, Controller};
use criterion::{Criterion, criterion_group, criterion_main};
use hydraulics::Network;

fn round(c: &mut Criterion, name: &str, net: &Network) {
    let agents = Agents::from_network(net, &CostWeights::default());
    let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
    let obs: Vec<Observation> = agents
        .list
        .iter()
        .map(|a| match a.kind {
            agents::AgentKind::Pump => Observation { flow: 2.0, pressure_difference: 0.3, power: 40.0, setting: 0.6 },
            agents::AgentKind::Valve => Observation { flow: 0.3, pressure_difference: 0.1, power: 0.0, setting: 0.4 },
        })
        .collect();
    let demands: Vec<f64> =
        agents.list.iter().map(|a| if a.kind == agents::AgentKind::Valve { 0.3 } else { 0.0 }).collect();
    let params = MarketParams { negotiation_period: 1e-9, log: LogSampling::OFF, ..MarketParams::default() };
    let mut market = Market::new(net, &agents, params);
    let mut bus = Bus::new(&ids, market.topology(), &[], 0).expect("no disruptions");
    let mut t = 0.0;
    c.bench_function(name, |b| {
        b.iter(|| {
            t += 1.0;
            bus.set_time(t);
            let out = market.control(&ControlInput { time: t, observations: &obs, demands: &demands }, &mut bus);
            black_box(out.actions.len())
        })
    });
}

fn benches(c: &mut Criterion) {
    let booster = hydraulics::booster_station();
    round(c, "market/round/booster_station", &booster);
    round(c, "market/round/tree_10_pumps_100_valves", &hydraulics::generate::booster_chain(10, 10, 0.05));
}

criterion_group!(market, benches);
criterion_main!(market);
