//! Generated networks, for scale tests and benchmarks: any number of pumps and valves in the
//! booster station's pattern.

use crate::components::{Actuator, Pipe, Pump, Valve, ValveCharacteristic};
use crate::network::{LinkDef, LinkKind, Network, Node, NodeKind};
use crate::units::BAR_PER_METRE;

/// A chain of `pumps` GF80 pumps in series from a break tank, each feeding a riser with
/// `valves_per_pump` valves (each behind a consumer resistance into an outlet); every riser
/// segment lifts `step_m` metres. The booster station is `booster_chain(2, …)`'s shape.
pub fn booster_chain(pumps: usize, valves_per_pump: usize, step_m: f64) -> Network {
    let mut nodes = vec![Node { id: "tank".into(), elevation: 0.0, kind: NodeKind::Reservoir { pressure: 0.0 } }];
    let mut links = Vec::new();
    let junction = |id: String, z: f64| Node { id, elevation: z, kind: NodeKind::Junction { demand: 0.0 } };
    let pipe = |l: f64| LinkKind::Pipe(Pipe { resistance: l, exponent: 2.0, inertance: 0.0 });
    let mut upstream = "tank".to_string();
    let mut z = 0.0;
    for p in 0..pumps {
        let outlet = format!("p{p}_out");
        nodes.push(junction(outlet.clone(), z));
        let pump = LinkKind::Pump(Pump {
            alpha: [-0.065158, 0.34196, 8.1602].map(|a| a * BAR_PER_METRE),
            beta: [-0.14637, 1.1881, 23.0824, 53.0304, 6.0431],
            speed_min: 0.4,
            speed_max: 1.0,
            power_min: 6.0431,
            power_max: 250.0,
            actuator: Actuator { time_constant: 0.5, rate_limit: 1.0 },
        });
        links.push(LinkDef {
            id: format!("pump{p}"),
            from: upstream.clone(),
            to: outlet.clone(),
            kind: pump,
            initial_setting: 1.0,
        });
        let mut at = outlet;
        for v in 0..valves_per_pump {
            z += step_m;
            let (j, tap, out) = (format!("z{p}_j{v}"), format!("z{p}_tap{v}"), format!("z{p}_out{v}"));
            nodes.push(junction(j.clone(), z));
            nodes.push(junction(tap.clone(), z));
            nodes.push(Node { id: out.clone(), elevation: z, kind: NodeKind::Outlet });
            links.push(LinkDef {
                id: format!("z{p}_riser{v}"),
                from: at,
                to: j.clone(),
                kind: pipe(0.001),
                initial_setting: 1.0,
            });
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
                id: format!("z{p}_consumer{v}"),
                from: tap,
                to: out,
                kind: pipe(0.05),
                initial_setting: 1.0,
            });
            at = j;
        }
        upstream = at;
    }
    Network::new(format!("booster_chain_{pumps}x{valves_per_pump}"), nodes, links).expect("a generated chain is valid")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{HydraulicState, Solver, mass_imbalance};

    #[test]
    fn a_large_chain_solves_with_every_pump_running() {
        let net = booster_chain(10, 10, 0.05);
        assert_eq!(net.pumps().count(), 10);
        assert_eq!(net.valves().count(), 100);
        let mut settings = net.initial_settings();
        for (k, _) in net.valves().collect::<Vec<_>>() {
            settings[k] = 0.02; // about 0.04 m³/h each: 4 m³/h in all, within one GF80
        }
        let mut state = HydraulicState::cold(&net);
        Solver::new(&net).solve_steady(&net, &settings, &mut state).unwrap();
        assert!(mass_imbalance(&net, &state.flows) < 1e-9);
        assert!(net.valves().all(|(k, _)| state.flows[k] > 0.005), "every valve is served");
    }
}
