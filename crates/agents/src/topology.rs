//! Where the agents sit in the hydraulic graph: which pump serves which valve (the subsystems of
//! the paper's disruption, §2.5) and which agents are hydraulic neighbours (the market's
//! communication rule).

use hydraulics::{LinkKind, Network, NodeKind};

use crate::agent::{AgentKind, Agents};

/// Breadth-first tree from the reservoirs over links in either direction: each node's parent
/// link and its depth (links from a reservoir).
pub fn shortest_path_tree(network: &Network) -> (Vec<Option<usize>>, Vec<usize>) {
    let n = network.nodes.len();
    let mut parent = vec![None; n];
    let mut depth = vec![usize::MAX; n];
    let mut queue = std::collections::VecDeque::new();
    for (i, node) in network.nodes.iter().enumerate() {
        if matches!(node.kind, NodeKind::Reservoir { .. }) {
            depth[i] = 0;
            queue.push_back(i);
        }
    }
    while let Some(u) = queue.pop_front() {
        for (k, l) in network.links.iter().enumerate() {
            let v = if l.from == u {
                l.to
            } else if l.to == u {
                l.from
            } else {
                continue;
            };
            if depth[v] == usize::MAX {
                depth[v] = depth[u] + 1;
                parent[v] = Some(k);
                queue.push_back(v);
            }
        }
    }
    (parent, depth)
}

impl Agents {
    /// For each agent: the pump agent that serves it — for a valve the nearest pump upstream (on
    /// the shortest path from a reservoir), for a pump itself. `None` for a valve fed by no pump.
    pub fn serving_pumps(&self, network: &Network) -> Vec<Option<usize>> {
        let (parent, _) = shortest_path_tree(network);
        self.list
            .iter()
            .enumerate()
            .map(|(i, a)| {
                if a.kind == AgentKind::Pump {
                    return Some(i);
                }
                let mut node = network.links[a.link].from;
                while let Some(link) = parent[node] {
                    if matches!(network.links[link].kind, LinkKind::Pump(_)) {
                        return self.list.iter().position(|b| b.link == link);
                    }
                    let l = &network.links[link];
                    node = if l.to == node { l.from } else { l.to };
                }
                None
            })
            .collect()
    }

    /// The subsystems: each pump with the valves it serves, pumps in agent order (the paper's
    /// lower subsystem — pump 1, valves 1–3 — and upper — pump 2, valves 4–5). Valves no pump
    /// serves join the first subsystem.
    pub fn subsystems(&self, network: &Network) -> Vec<Vec<usize>> {
        let serving = self.serving_pumps(network);
        let pumps: Vec<usize> = self.pumps().collect();
        let mut groups: Vec<Vec<usize>> = pumps.iter().map(|&p| vec![p]).collect();
        if groups.is_empty() {
            groups.push(Vec::new());
        }
        for i in self.valves() {
            let g = serving[i].and_then(|p| pumps.iter().position(|&q| q == p)).unwrap_or(0);
            groups[g].push(i);
        }
        groups
    }

    /// Depth of each agent in the network: links from a reservoir to its component's inlet.
    pub fn depths(&self, network: &Network) -> Vec<usize> {
        let (_, depth) = shortest_path_tree(network);
        self.list.iter().map(|a| depth[network.links[a.link].from]).collect()
    }

    /// For each agent, its upstream neighbours: the pump agents among its hydraulic neighbours
    /// whose inlet lies nearer a reservoir than its own (for the booster station: pump 1 for
    /// valves 1–3 and pump 2, pump 2 for valves 4–5, none for pump 1).
    pub fn upstream_pumps(&self, network: &Network) -> Vec<Vec<usize>> {
        let (depth, neighbours) = (self.depths(network), self.neighbours(network));
        (0..self.len())
            .map(|i| {
                (0..self.len())
                    .filter(|&j| neighbours[i][j] && self.list[j].kind == AgentKind::Pump && depth[j] < depth[i])
                    .collect()
            })
            .collect()
    }

    /// Hydraulic neighbours: two agents whose links are joined through passive links (pipes,
    /// check valves) only, without passing another agent's component.
    pub fn neighbours(&self, network: &Network) -> Vec<Vec<bool>> {
        let n = self.len();
        let agent_of_link: Vec<Option<usize>> =
            (0..network.links.len()).map(|k| self.list.iter().position(|a| a.link == k)).collect();
        let mut result = vec![vec![false; n]; n];
        for (i, a) in self.list.iter().enumerate() {
            // Flood from both ends of the agent's link over passive links.
            let link = &network.links[a.link];
            let mut seen = vec![false; network.nodes.len()];
            let mut stack = vec![link.from, link.to];
            while let Some(u) = stack.pop() {
                if std::mem::replace(&mut seen[u], true) {
                    continue;
                }
                for (k, l) in network.links.iter().enumerate() {
                    if k == a.link || (l.from != u && l.to != u) {
                        continue;
                    }
                    match agent_of_link[k] {
                        Some(j) => result[i][j] = true,
                        None => stack.push(if l.from == u { l.to } else { l.from }),
                    }
                }
            }
        }
        result
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_booster_station_splits_into_the_papers_two_subsystems() {
        let (net, agents) = crate::booster_station();
        let ids = |g: &Vec<usize>| g.iter().map(|&i| agents.list[i].id.as_str()).collect::<Vec<_>>();
        let groups = agents.subsystems(&net);
        assert_eq!(ids(&groups[0]), ["pump1", "valve1", "valve2", "valve3"]);
        assert_eq!(ids(&groups[1]), ["pump2", "valve4", "valve5"]);
    }

    #[test]
    fn upstream_neighbours_are_the_feeding_pumps() {
        let (net, agents) = crate::booster_station();
        let up = agents.upstream_pumps(&net);
        let ids = |i: usize| up[i].iter().map(|&j| agents.list[j].id.as_str()).collect::<Vec<_>>();
        let at = |id: &str| agents.index(id).unwrap();
        assert!(ids(at("pump1")).is_empty());
        assert_eq!(ids(at("pump2")), ["pump1"]);
        assert_eq!(ids(at("valve3")), ["pump1"]);
        assert_eq!(ids(at("valve5")), ["pump2"]);
    }

    #[test]
    fn neighbours_meet_through_pipes_only() {
        let (net, agents) = crate::booster_station();
        let nb = agents.neighbours(&net);
        let at = |a: &str, b: &str| nb[agents.index(a).unwrap()][agents.index(b).unwrap()];
        assert!(at("pump1", "valve1") && at("valve1", "valve3") && at("pump1", "pump2") && at("pump2", "valve5"));
        assert!(!at("pump1", "valve4"), "pump 2 stands between them");
        assert!(!at("valve3", "valve4"));
        for (i, row) in nb.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                assert_eq!(x, nb[j][i], "symmetric");
            }
        }
    }
}
