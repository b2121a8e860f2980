//! One negotiation round of the market [targets: booster station ≤ 50 µs; a generated tree of
//! 100 valves and 10 pumps ≤ 5 ms], messages over the in-process bus included.
//!
//! Run: `cargo bench -p control --bench market`.

use std::hint::black_box;

use agents::{Agents, Bus, CostWeights, Observation};
use control::market::{Market, MarketParams};
use control::{ControlInput, Controller};
use criterion::{Criterion, criterion_group, criterion_main};
use hydraulics::{Actuator, LinkDef, LinkKind, Network, Node, NodeKind, Pipe, Pump, Valve, ValveCharacteristic};

/// A booster chain of `pumps` pumps in series, each feeding a riser with `valves` valves.
fn tree(pumps: usize, valves: usize) -> Network {
    let mut nodes = vec![Node { id: "tank".into(), elevation: 0.0, kind: NodeKind::Reservoir { pressure: 0.0 } }];
    let mut links = Vec::new();
    let junction = |id: String, z: f64| Node { id, elevation: z, kind: NodeKind::Junction { demand: 0.0 } };
    let pipe = |l: f64| LinkKind::Pipe(Pipe { resistance: l, exponent: 2.0, inertance: 0.0 });
    let gf80 = || {
        LinkKind::Pump(Pump {
            alpha: [-0.065158, 0.34196, 8.1602].map(|a| a * hydraulics::units::BAR_PER_METRE),
            beta: [-0.14637, 1.1881, 23.0824, 53.0304, 6.0431],
            speed_min: 0.4,
            speed_max: 1.0,
            power_min: 6.0431,
            power_max: 250.0,
            actuator: Actuator { time_constant: 0.5, rate_limit: 1.0 },
        })
    };
    let mut upstream = "tank".to_string();
    for p in 0..pumps {
        let outlet = format!("p{p}_out");
        nodes.push(junction(outlet.clone(), 0.0));
        links.push(LinkDef {
            id: format!("pump{p}"),
            from: upstream.clone(),
            to: outlet.clone(),
            kind: gf80(),
            initial_setting: 1.0,
        });
        let mut at = outlet;
        for v in 0..valves {
            let j = format!("z{p}_j{v}");
            nodes.push(junction(j.clone(), 0.0));
            links.push(LinkDef {
                id: format!("z{p}_r{v}"),
                from: at.clone(),
                to: j.clone(),
                kind: pipe(0.001),
                initial_setting: 1.0,
            });
            let (tap, out) = (format!("z{p}_tap{v}"), format!("z{p}_out{v}"));
            nodes.push(junction(tap.clone(), 0.0));
            nodes.push(Node { id: out.clone(), elevation: 0.0, kind: NodeKind::Outlet });
            let valve = LinkKind::Valve(Valve {
                kvs: 3.0,
                characteristic: ValveCharacteristic::Linear,
                actuator: Actuator { time_constant: 0.2, rate_limit: 2.0 },
            });
            links.push(LinkDef {
                id: format!("z{p}_valve{v}"),
                from: j.clone(),
                to: tap.clone(),
                kind: valve,
                initial_setting: 1.0,
            });
            links.push(LinkDef {
                id: format!("z{p}_c{v}"),
                from: tap,
                to: out,
                kind: pipe(0.05),
                initial_setting: 1.0,
            });
            at = j;
        }
        upstream = at;
    }
    Network::new("tree", nodes, links).expect("a valid tree")
}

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
    let params = MarketParams { negotiation_period: 1e-9, log: false, ..MarketParams::default() };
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
    round(c, "market/round/tree_10_pumps_100_valves", &tree(10, 10));
}

criterion_group!(market, benches);
criterion_main!(market);
