//! Releasing a pump whose head its consumers throw away — a rule of central MPC on
//! measurements, not on the surrogate, with its parameter `release` on (off by default: on the
//! booster station it leaves 3 of 100 settle cases of each set more than 5 % above the
//! optimum, docs/mpc.md).
//!
//! A pump running at n_min cannot go slower; if its measured rise Δp_pump (bar) is below the
//! least measured drop Δp_v (bar) across the valves it serves, every one of those valves throttles
//! away more head than the pump adds. Along each valve's path the pressure budget is
//! p_source + Σ Δp_pumps = Δz + Σ losses + Δp_v, so with the pump stopped (a stopped pump passes
//! flow; its loss is small) each valve can open by Δp_pump and keep its flow: the pump's power is
//! spent for nothing. The surrogate may not see that (on the district's ring main it predicts the
//! valves' flows with every pump stopped 25 % low, docs/families.md), so the rule stops such a
//! pump — it is *released* — and holds it off until a valve it serves needs head: open within δ
//! of fully open and passing less than its demand. Then the model decides again.
//!
//! DMPC's pump agents apply it to themselves with the same parameter (`crate::dmpc`): each
//! valve's plan message then carries its measured drop, flow and opening.

use agents::{AgentKind, Agents};
use hydraulics::Network;

/// What the rule sees of one valve a pump serves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Consumer {
    /// Measured pressure drop across the valve (bar).
    pub drop: f64,
    /// Opening in force (0 … 1).
    pub opening: f64,
    /// Measured flow (m³/h).
    pub flow: f64,
    /// Demand (m³/h).
    pub demand: f64,
}

/// Whether a running pump at `speed` (n_min = `speed_min`) with measured rise `rise` (bar) adds
/// only head its `consumers` throw away: at n_min, and Δp_pump < min_v Δp_v. A pump that serves
/// no valve, or with a measurement that is not a number, is never released.
pub fn throttled_away(speed: f64, speed_min: f64, rise: f64, consumers: &[Consumer]) -> bool {
    let least = consumers.iter().map(|c| c.drop).fold(f64::INFINITY, f64::min);
    speed <= speed_min + SPEED_TOLERANCE && least.is_finite() && rise < least
}

/// Whether a consumer needs more head than it gets: open within δ of fully open and passing less
/// than its demand.
pub fn needs_head(consumers: &[Consumer], delta: f64) -> bool {
    consumers.iter().any(|c| c.opening >= 1.0 - delta && c.flow < c.demand)
}

/// A speed this close to n_min counts as n_min (the plans clamp to it exactly).
const SPEED_TOLERANCE: f64 = 1e-6;

/// The valves each pump's water reaches and the pumps released, per agent index.
#[derive(Debug, Clone, PartialEq)]
pub struct PumpRelease {
    /// For each pump agent, the valve agents whose water passes it ([`supply_chains`]); empty
    /// for a valve.
    served: Vec<Vec<usize>>,
    released: Vec<bool>,
}

impl PumpRelease {
    pub fn new(network: &Network, agents: &Agents) -> Self {
        let chains = supply_chains(network, agents);
        let served =
            (0..agents.len()).map(|p| (0..agents.len()).filter(|&v| chains[v].contains(&p)).collect()).collect();
        PumpRelease { served, released: vec![false; agents.len()] }
    }

    /// The valves pump `p` serves.
    pub fn served(&self, p: usize) -> &[usize] {
        &self.served[p]
    }

    /// For every agent, whether it is a pump held off this step ([`PumpRelease::hold_off`]):
    /// `pump(p)` gives pump p's (running, (speed, n_min, rise)), `consumer(v)` what is known of
    /// valve v.
    pub fn held_off(
        &mut self,
        pumps: &[usize],
        pump: impl Fn(usize) -> (bool, (f64, f64, f64)),
        consumer: impl Fn(usize) -> Consumer,
        delta: f64,
    ) -> Vec<bool> {
        let mut held = vec![false; self.released.len()];
        for &p in pumps {
            let consumers: Vec<Consumer> = self.served[p].iter().map(|&v| consumer(v)).collect();
            let (running, state) = pump(p);
            held[p] = self.hold_off(p, running, state, &consumers, delta);
        }
        held
    }

    /// Update pump `p`'s release and say whether it is held off this step: a running pump
    /// (`running`, at `speed`) is released where [`throttled_away`]; a released pump stays
    /// released while stopped, until [`needs_head`]; a pump not released is free.
    pub fn hold_off(
        &mut self,
        p: usize,
        running: bool,
        (speed, speed_min, rise): (f64, f64, f64),
        consumers: &[Consumer],
        delta: f64,
    ) -> bool {
        self.released[p] = if running {
            throttled_away(speed, speed_min, rise, consumers)
        } else {
            self.released[p] && !needs_head(consumers, delta)
        };
        self.released[p]
    }
}

/// For each agent: for a valve, the pumps its water passes — its serving pump and, in turn, the
/// pumps upstream of that one; for a pump, none.
pub fn supply_chains(network: &Network, agents: &Agents) -> Vec<Vec<usize>> {
    let (serving, upstream) = (agents.serving_pumps(network), agents.upstream_pumps(network));
    (0..agents.len())
        .map(|i| {
            let mut chain = Vec::new();
            if agents.list[i].kind == AgentKind::Valve {
                let mut next: Vec<usize> = serving[i].into_iter().collect();
                while let Some(p) = next.pop() {
                    if !chain.contains(&p) {
                        chain.push(p);
                        next.extend(&upstream[p]);
                    }
                }
            }
            chain
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn consumer(drop: f64, opening: f64, flow: f64, demand: f64) -> Consumer {
        Consumer { drop, opening, flow, demand }
    }

    #[test]
    fn a_pump_at_n_min_below_every_valves_drop_is_released_until_a_valve_needs_head() {
        let throttled = [consumer(0.155, 0.25, 0.29, 0.29), consumer(0.205, 0.18, 0.245, 0.25)];
        // The district's pumps under MPC: 0.134 bar at n_min = 0.4, every valve dropping more.
        assert!(throttled_away(0.4, 0.4, 0.134, &throttled));
        assert!(!throttled_away(0.45, 0.4, 0.134, &throttled), "it can still slow down");
        assert!(!throttled_away(0.4, 0.4, 0.16, &throttled), "the first valve needs some of its head");
        assert!(!throttled_away(0.4, 0.4, f64::NAN, &throttled));
        assert!(!throttled_away(0.4, 0.4, 0.1, &[]), "a pump that serves no valve");
        // Needs head: open within δ of fully open and short of its demand.
        assert!(!needs_head(&throttled, 0.1));
        assert!(!needs_head(&[consumer(0.01, 0.95, 0.30, 0.30)], 0.1));
        assert!(needs_head(&[consumer(0.01, 0.95, 0.28, 0.30)], 0.1));
        assert!(!needs_head(&[consumer(0.01, 0.85, 0.28, 0.30)], 0.1));

        let (net, agents) = agents::booster_station();
        let mut release = PumpRelease::new(&net, &agents);
        assert_eq!(release.served(0).len(), 5, "pump 1 serves every valve");
        assert_eq!(release.served(1).len(), 2, "pump 2 the upper subsystem");
        let at_min = (0.4, 0.4, 0.134);
        assert!(release.hold_off(0, true, at_min, &throttled, 0.1));
        // Stopped: held off while no valve needs head, free once one does, and then not again
        // while stopped.
        assert!(release.hold_off(0, false, (0.0, 0.4, 0.0), &throttled, 0.1));
        let short = [consumer(0.01, 1.0, 0.2, 0.3)];
        assert!(!release.hold_off(0, false, (0.0, 0.4, 0.0), &short, 0.1));
        assert!(!release.hold_off(0, false, (0.0, 0.4, 0.0), &throttled, 0.1));
        // A pump never released is free whatever its valves.
        assert!(!release.hold_off(1, false, (0.0, 0.4, 0.0), &throttled, 0.1));
    }

    #[test]
    fn each_pump_of_the_district_serves_the_valves_of_its_building() {
        let spec = hydraulics::generate::BuildingSpec::new(1, 3, 1);
        let net = hydraulics::generate::district(3, &spec).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let release = PumpRelease::new(&net, &agents);
        let building = |i: usize| agents.list[i].id.split('.').next().unwrap_or_default().to_string();
        for p in agents.pumps() {
            let own: Vec<usize> = agents.valves().filter(|&v| building(v) == building(p)).collect();
            assert_eq!(own.len(), 3);
            // Its own building's valves; on the ring main a pump whose inlet lies nearer the
            // source counts as upstream of the others (`Agents::upstream_pumps`), so the first
            // building's pump serves more: its release asks every one of them to throttle.
            assert!(
                own.iter().all(|v| release.served(p).contains(v)),
                "{}: {:?}",
                agents.list[p].id,
                release.served(p)
            );
        }
        assert!(agents.valves().all(|v| agents.pumps().any(|p| release.served(p).contains(&v))));
    }

    #[test]
    fn valves_of_the_upper_subsystem_depend_on_both_pumps() {
        let (net, agents) = agents::booster_station();
        let chains = supply_chains(&net, &agents);
        let pumps: Vec<usize> = agents.pumps().collect();
        for (i, chain) in chains.iter().enumerate() {
            if agents.list[i].kind == AgentKind::Pump {
                assert!(chain.is_empty());
            } else {
                // pump 1 feeds every valve; pump 2 only the upper subsystem (after pump 1)
                assert!(chain.contains(&pumps[0]), "{}: {chain:?}", agents.list[i].id);
            }
        }
        assert_eq!(chains.iter().filter(|c| c.len() == 2).count(), 2, "{chains:?}");
    }
}
