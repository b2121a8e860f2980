//! A DMPC agent's hydraulic neighbourhood: the agents whose costs its local objective counts and
//! with whom it exchanges proposals (docs/mpc.md, "Neighbourhood DMPC").
//!
//! The plant splits into *zones*, each pump with the valves it serves ([`Agents::subsystems`]:
//! the nearest pump upstream of each valve; valves no pump serves join the first zone). Two
//! zones are adjacent where an agent of one is a hydraulic neighbour of an agent of the other
//! ([`Agents::neighbours`]: their components joined by pipes alone) — in a building with pumps
//! in series, the zones below and above (a zone's pump sits between its valves and the zone
//! below's); in a redundant booster set, the twin pumps' zones. Agent i's neighbourhood N_h(i)
//! is every agent of a zone within h steps of its own in that zone graph (breadth-first), i
//! itself included, ascending; h = 0 is its own zone. It is symmetric (j ∈ N_h(i) ⇔
//! i ∈ N_h(j)) and depends on the network alone. On the generated buildings with pumps in
//! series, h = 1 bounds it by 3 zones whatever the height: 3 (V + 1) agents for V valves a
//! zone; on a district, the lowest zones of all buildings meet on the supply main, so there it
//! grows with the buildings.

use std::collections::VecDeque;

use agents::Agents;
use hydraulics::Network;

/// For every agent, the agents of the zones within `hops` of its own (itself included,
/// ascending).
pub fn zone_neighbourhoods(network: &Network, agents: &Agents, hops: usize) -> Vec<Vec<usize>> {
    let zones = agents.subsystems(network);
    let mut zone_of = vec![0; agents.len()];
    for (z, members) in zones.iter().enumerate() {
        for &i in members {
            zone_of[i] = z;
        }
    }
    let neighbours = agents.neighbours(network);
    let adjacent = |a: usize, b: usize| zones[a].iter().any(|&i| zones[b].iter().any(|&j| neighbours[i][j]));
    let within: Vec<Vec<usize>> = (0..zones.len())
        .map(|start| {
            let mut depth = vec![usize::MAX; zones.len()];
            depth[start] = 0;
            let mut queue = VecDeque::from([start]);
            while let Some(z) = queue.pop_front() {
                if depth[z] == hops {
                    continue;
                }
                for next in 0..zones.len() {
                    if depth[next] == usize::MAX && adjacent(z, next) {
                        depth[next] = depth[z] + 1;
                        queue.push_back(next);
                    }
                }
            }
            let mut members: Vec<usize> =
                (0..zones.len()).filter(|&z| depth[z] <= hops).flat_map(|z| zones[z].iter().copied()).collect();
            members.sort_unstable();
            members
        })
        .collect();
    zone_of.iter().map(|&z| within[z].clone()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids<'a>(agents: &'a Agents, group: &[usize]) -> Vec<&'a str> {
        group.iter().map(|&i| agents.list[i].id.as_str()).collect()
    }

    #[test]
    fn on_the_booster_station_one_zone_step_is_the_whole_plant_and_none_its_own_zone() {
        let (net, agents) = agents::booster_station();
        let one = zone_neighbourhoods(&net, &agents, 1);
        assert!(one.iter().all(|n| n.len() == agents.len()), "{one:?}");
        let own = zone_neighbourhoods(&net, &agents, 0);
        let at = |id: &str| agents.index(id).unwrap();
        assert_eq!(ids(&agents, &own[at("valve2")]), ["pump1", "valve1", "valve2", "valve3"]);
        assert_eq!(ids(&agents, &own[at("pump2")]), ["pump2", "valve4", "valve5"]);
    }

    #[test]
    fn in_a_building_a_zone_meets_the_zones_below_and_above_and_the_size_is_bounded() {
        // 6 zones of 4 valves, pumps in series: 30 agents, zones of 5.
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(6, 4, 1)).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let zones = agents.subsystems(&net);
        assert_eq!(zones.len(), 6);
        assert!(zones.iter().all(|z| z.len() == 5), "{zones:?}");
        let one = zone_neighbourhoods(&net, &agents, 1);
        let zone_sets = |i: usize| -> Vec<usize> {
            (0..zones.len()).filter(|&z| zones[z].iter().all(|a| one[i].contains(a))).collect()
        };
        for (z, members) in zones.iter().enumerate() {
            let expected: Vec<usize> = (z.saturating_sub(1)..=(z + 1).min(5)).collect();
            for &i in members {
                assert_eq!(zone_sets(i), expected, "agent {i} of zone {z}");
                assert_eq!(one[i].len(), 5 * expected.len());
            }
        }
        // Symmetric; two steps: five zones in the middle.
        for i in 0..agents.len() {
            for &j in &one[i] {
                assert!(one[j].contains(&i));
            }
        }
        let two = zone_neighbourhoods(&net, &agents, 2);
        assert_eq!(two[zones[3][0]].len(), 25);
        assert_eq!(two[zones[0][0]].len(), 15);
    }
}
