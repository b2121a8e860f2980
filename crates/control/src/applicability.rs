//! Which controllers apply to a plant, and why not, before a run: `fluidmas controllers
//! --network NET` prints [`applicability`] for every controller of the catalogue, and
//! [`build`](crate::build) refuses with the same errors.
//!
//! - every controller needs a pump agent and a valve agent: the cost it minimises is pump power
//!   against unmet valve demand;
//! - the market needs consumers fed along a tree ([`crate::market::supply_loop`]);
//! - MPC and DMPC need a surrogate of the plant: `surrogate=FILE`, else the one shipped for the
//!   booster station, else the one cached beside the network file — trained there on first use
//!   ([`learning::cache`]); a network not read from a file (built in, generated in memory) needs
//!   `surrogate=FILE`. The optimal benchmark uses a surrogate to guide its search where one is
//!   given, shipped or cached, and runs without: it never trains one;
//! - `madrl-*` need a policy trained for the plant (`fluidmas train madrl --network NET`).

use agents::AgentKind;

use crate::registry::{
    ControlError, DesignContext, OnMiss, SurrogateSource, controller_info, policy_for, surrogate_for, surrogate_source,
};

/// Whether controller `name`, with text parameters `text` (e.g. `surrogate`, `policy`; the
/// others at their defaults), applies to the plant of `ctx`: `Ok` where it does — with where
/// its surrogate comes from for a model-based controller without `surrogate=FILE` (for the
/// optimal benchmark, `None` where it runs unguided) — else the error
/// [`build`](crate::build) would give, saying why and how to make it apply. Loads the
/// surrogate or policy files it names; trains nothing.
pub fn applicability(
    name: &str,
    text: &[(String, String)],
    ctx: &DesignContext,
) -> Result<Option<SurrogateSource>, ControlError> {
    let info = controller_info(name)?;
    let text_value = |key: &str| {
        text.iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.clone())
            .or_else(|| info.text_parameters.iter().find(|p| p.name == key).map(|p| p.default.to_string()))
            .unwrap_or_default()
    };
    pumps_and_valves(name, ctx)?;
    let surrogate = text_value("surrogate");
    match name {
        "market" => tree_fed(name, ctx).map(|_| None),
        "mpc" | "dmpc" | "optimal" if !surrogate.is_empty() => {
            surrogate_for(name, &surrogate, ctx, OnMiss::Refuse).map(|_| None)
        }
        "mpc" | "dmpc" => surrogate_source(name, ctx, OnMiss::Train).map(Some),
        "optimal" => Ok(surrogate_source(name, ctx, OnMiss::Refuse).ok()),
        "madrl-central" | "madrl-partial" => policy_for(name, &text_value("policy"), ctx).map(|_| None),
        _ => Ok(None),
    }
}

/// The plant has at least one pump agent and one valve agent.
pub(crate) fn pumps_and_valves(name: &str, ctx: &DesignContext) -> Result<(), ControlError> {
    let has = |kind: AgentKind| ctx.agents.list.iter().any(|a| a.kind == kind);
    let missing = match (has(AgentKind::Pump), has(AgentKind::Valve)) {
        (true, true) => return Ok(()),
        (false, true) => "no pumps",
        (true, false) => "no consumer valves",
        (false, false) => "no pumps and no consumer valves",
    };
    Err(ControlError::NotApplicable {
        controller: name.to_string(),
        network: ctx.network.name.clone(),
        reason: format!(
            "the network has {missing}; every controller sets pump speeds against consumer valves' demands"
        ),
    })
}

/// The plant's consumers are fed along a tree, as the market's rules assume; else
/// [`ControlError::MeshedNetwork`] with the links of a loop.
pub(crate) fn tree_fed(name: &str, ctx: &DesignContext) -> Result<(), ControlError> {
    match crate::market::supply_loop(ctx.network) {
        None => Ok(()),
        Some(ring) => Err(ControlError::MeshedNetwork {
            controller: name.to_string(),
            network: ctx.network.name.clone(),
            links: ring.into_iter().map(|k| ctx.network.links[k].id.clone()).collect(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::{Agents, CostWeights};
    use hydraulics::{LinkDef, LinkKind, Network, Node, NodeKind};

    /// A ring main from the booster station's components: a tank, pump 1 into j0, a ring of four
    /// riser pipes j0 → r1 → r2 → r3 → j0, and a valve behind a consumer resistance into an
    /// outlet hanging off each of r1, r2, r3.
    fn ring_main() -> Network {
        let reference = hydraulics::booster_station();
        let part = |id: &str| reference.links[reference.link(id).expect("in the reference")].kind.clone();
        let junction =
            |id: &str| Node { id: id.into(), elevation: 0.0, kind: NodeKind::Junction { demand: 0.0, emitter: 0.0 } };
        let mut nodes = vec![
            Node { id: "tank".into(), elevation: 0.0, kind: NodeKind::Reservoir { pressure: 0.0 } },
            junction("j0"),
        ];
        let link = |id: &str, from: &str, to: &str, kind: LinkKind| LinkDef {
            id: id.into(),
            from: from.into(),
            to: to.into(),
            kind,
            initial_setting: 1.0,
            initial_status: hydraulics::ControlStatus::Active,
        };
        let mut links = vec![link("pump1", "tank", "j0", part("pump1"))];
        let ring = ["j0", "r1", "r2", "r3", "j0"];
        for k in 1..=3 {
            nodes.push(junction(&format!("r{k}")));
            nodes.push(junction(&format!("tap{k}")));
            nodes.push(Node { id: format!("out{k}"), elevation: 0.0, kind: NodeKind::Outlet });
        }
        for k in 0..4 {
            links.push(link(&format!("main{k}"), ring[k], ring[k + 1], part("riser1")));
        }
        for k in 1..=3 {
            let (r, tap, out) = (format!("r{k}"), format!("tap{k}"), format!("out{k}"));
            links.push(link(&format!("valve{k}"), &r, &tap, part("valve1")));
            links.push(link(&format!("consumer{k}"), &tap, &out, part("consumer1")));
        }
        Network::new("ring_main", nodes, links).expect("a valid ring main")
    }

    fn context_for(net: &Network, agents: &Agents, run: &dyn Fn(&DesignContext)) {
        let max = vec![0.8; agents.len()];
        run(&DesignContext::new(net, agents, &max));
    }

    #[test]
    fn every_controller_applies_to_the_booster_station() {
        let (net, agents) = agents::booster_station();
        context_for(&net, &agents, &|ctx| {
            for c in crate::catalogue() {
                assert!(applicability(c.name, &[], ctx).is_ok(), "{}", c.name);
            }
        });
        assert_eq!(crate::market::supply_loop(&net), None, "fed along a tree");
    }

    #[test]
    fn the_market_is_refused_on_a_ring_main_with_the_links_of_the_ring() {
        let net = ring_main();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let ring = crate::market::supply_loop(&net).expect("a loop");
        let mut ids: Vec<&str> = ring.iter().map(|&k| net.links[k].id.as_str()).collect();
        ids.sort_unstable();
        assert_eq!(ids, ["main0", "main1", "main2", "main3"]);
        context_for(&net, &agents, &|ctx| {
            let err = applicability("market", &[], ctx).unwrap_err();
            let ControlError::MeshedNetwork { links, network, .. } = &err else { panic!("{err}") };
            assert_eq!((links.len(), network.as_str()), (4, "ring_main"));
            let text = err.to_string();
            assert!(text.contains("not fed along a tree") && text.contains("main2"), "{text}");
            let built = crate::build("market", &[], ctx).err().expect("the market is refused at build time");
            assert_eq!(built, err);
            // The conventional strategies do not care.
            assert_eq!(applicability("constant-pressure", &[], ctx), Ok(None));
            assert!(crate::build("constant-pressure", &[], ctx).is_ok());
        });
    }

    #[test]
    fn pumps_in_parallel_make_no_loop_a_second_source_does() {
        let reference = hydraulics::booster_station();
        let defs = |extra: Option<LinkDef>| {
            let mut d = reference.link_defs();
            d.extend(extra);
            d
        };
        let pump = |id: &str, from: &str, to: &str| LinkDef {
            id: id.into(),
            from: from.into(),
            to: to.into(),
            kind: reference.links[0].kind.clone(),
            initial_setting: 1.0,
            initial_status: hydraulics::ControlStatus::Active,
        };
        let parallel =
            Network::new("parallel", reference.nodes.clone(), defs(Some(pump("pump1b", "tank", "j0")))).unwrap();
        assert_eq!(crate::market::supply_loop(&parallel), None);
        let mut nodes = reference.nodes.clone();
        nodes.push(Node { id: "tank2".into(), elevation: 3.0, kind: NodeKind::Reservoir { pressure: 0.0 } });
        let two_tanks = Network::new("two_tanks", nodes, defs(Some(pump("feed2", "tank2", "j5")))).unwrap();
        let ring = crate::market::supply_loop(&two_tanks).expect("a loop through both tanks");
        assert!(ring.contains(&two_tanks.link("feed2").unwrap()) && ring.contains(&0), "{ring:?}");
    }

    #[test]
    fn a_generated_chain_says_how_to_make_its_surrogate_and_policy() {
        let net = hydraulics::generate::booster_chain(3, 4, 0.05);
        let agents = Agents::from_network(&net, &CostWeights::default());
        context_for(&net, &agents, &|ctx| {
            for name in ["uncontrolled", "constant-pressure", "proportional-pressure", "market", "optimal"] {
                assert_eq!(applicability(name, &[], ctx), Ok(None), "{name}");
            }
            for name in ["mpc", "dmpc"] {
                let err = applicability(name, &[], ctx).unwrap_err().to_string();
                assert!(err.contains("fluidmas surrogate train --network NET --out FILE"), "{err}");
                assert!(err.contains("--param surrogate=FILE") && err.contains("booster_chain_3x4"), "{err}");
            }
            for name in ["madrl-central", "madrl-partial"] {
                let err = applicability(name, &[], ctx).unwrap_err().to_string();
                assert!(err.contains("fluidmas train madrl --network NET"), "{err}");
            }
        });
    }

    #[test]
    fn a_network_without_pumps_takes_no_controller() {
        let net = Network::new(
            "gravity",
            vec![
                Node { id: "tank".into(), elevation: 5.0, kind: NodeKind::Reservoir { pressure: 0.0 } },
                Node { id: "tap".into(), elevation: 0.0, kind: NodeKind::Junction { demand: 0.0, emitter: 0.0 } },
                Node { id: "out".into(), elevation: 0.0, kind: NodeKind::Outlet },
            ],
            vec![
                LinkDef {
                    id: "valve1".into(),
                    from: "tank".into(),
                    to: "tap".into(),
                    kind: hydraulics::booster_station().links[hydraulics::booster_station().link("valve1").unwrap()]
                        .kind
                        .clone(),
                    initial_setting: 1.0,
                    initial_status: hydraulics::ControlStatus::Active,
                },
                LinkDef {
                    id: "consumer1".into(),
                    from: "tap".into(),
                    to: "out".into(),
                    kind: LinkKind::Pipe(hydraulics::Pipe::lumped(0.05, 2.0, 0.0)),
                    initial_setting: 1.0,
                    initial_status: hydraulics::ControlStatus::Active,
                },
            ],
        )
        .unwrap();
        let agents = Agents::from_network(&net, &CostWeights::default());
        context_for(&net, &agents, &|ctx| {
            for c in crate::catalogue() {
                let err = applicability(c.name, &[], ctx).unwrap_err().to_string();
                assert!(err.contains("no pumps"), "{}: {err}", c.name);
            }
        });
    }
}
