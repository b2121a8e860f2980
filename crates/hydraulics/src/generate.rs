//! Generated networks, for scale tests and benchmarks: any number of pumps and valves in the
//! booster station's pattern, built from the reference station's own components (its pump,
//! riser, valve and consumer resistance), so no parameter is written twice.

use crate::file::booster_station;
use crate::network::{LinkDef, LinkKind, Network, Node, NodeKind};

/// A chain of `pumps` pumps in series from a break tank, each feeding a riser with
/// `valves_per_pump` valves (each behind a consumer resistance into an outlet); every riser
/// segment lifts `step_m` metres. Components as in the reference booster station.
pub fn booster_chain(pumps: usize, valves_per_pump: usize, step_m: f64) -> Network {
    let reference = booster_station();
    let part = |id: &str| -> LinkKind {
        let k = reference.link(id).expect("the reference station has it");
        reference.links[k].kind.clone()
    };
    let (pump, riser, valve, consumer) = (part("pump1"), part("riser1"), part("valve1"), part("consumer1"));
    let mut nodes = vec![Node { id: "tank".into(), elevation: 0.0, kind: NodeKind::Reservoir { pressure: 0.0 } }];
    let mut links = Vec::new();
    let junction = |id: String, z: f64| Node { id, elevation: z, kind: NodeKind::Junction { demand: 0.0 } };
    let link = |id: String, from: &str, to: &str, kind: &LinkKind| LinkDef {
        id,
        from: from.to_string(),
        to: to.to_string(),
        kind: kind.clone(),
        initial_setting: 1.0,
    };
    let mut upstream = "tank".to_string();
    let mut z = 0.0;
    for p in 0..pumps {
        let outlet = format!("p{p}_out");
        nodes.push(junction(outlet.clone(), z));
        links.push(link(format!("pump{p}"), &upstream, &outlet, &pump));
        let mut at = outlet;
        for v in 0..valves_per_pump {
            z += step_m;
            let (j, tap, out) = (format!("z{p}_j{v}"), format!("z{p}_tap{v}"), format!("z{p}_out{v}"));
            nodes.push(junction(j.clone(), z));
            nodes.push(junction(tap.clone(), z));
            nodes.push(Node { id: out.clone(), elevation: z, kind: NodeKind::Outlet });
            links.push(link(format!("z{p}_riser{v}"), &at, &j, &riser));
            links.push(link(format!("z{p}_valve{v}"), &j, &tap, &valve));
            links.push(link(format!("z{p}_consumer{v}"), &tap, &out, &consumer));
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
        // The reference riser loses 0.1 bar per segment at these flows, more than a pump adds
        // over ten segments: each zone's first valves are served, its last may be dry (no
        // pressure left), and nothing flows back in from an outlet.
        for p in 0..10 {
            let first = net.link(&format!("z{p}_valve0")).unwrap();
            assert!(state.flows[first] > 0.01, "zone {p}'s first valve is served");
        }
        for (k, l) in net.links.iter().enumerate() {
            if matches!(net.nodes[l.to].kind, NodeKind::Outlet) {
                assert!(state.flows[k] >= 0.0, "{} flows back", l.id);
            }
        }
        assert!(net.pumps().all(|(k, _)| state.flows[k] > 0.5), "every pump delivers");
    }
}
