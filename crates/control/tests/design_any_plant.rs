//! The conventional strategies designed from the model on plants other than the booster station:
//! two pumps in parallel on one riser, and three pumps in series (a three-zone building). Each
//! closed loop runs the designed pressure curves through the local loops on the simulated plant
//! (the runner's order: control period 0.5 s, local period 0.1 s, physics 0.025 s) until it
//! settles, and its global cost is compared with the optimal benchmark's steady optimum.

#[allow(dead_code)] // the shared helpers, not all of them used here
mod common;

use agents::{AgentKind, Agents, CostWeights, LocalGains, LocalLoops, Observation};
use control::{ControlInput, Controller, DesignContext};
use hydraulics::{LinkDef, LinkKind, Network, Node, NodeKind, Quantity, Simulator};

/// A kind of component of the reference booster station.
fn part(id: &str) -> LinkKind {
    let reference = hydraulics::booster_station();
    reference.links[reference.link(id).expect("the reference station has it")].kind.clone()
}

/// Two of the booster station's pumps in parallel from the tank, each behind a check valve (the
/// reference riser's resistance), into one header feeding a riser with `valves` of the station's
/// valves and consumers, each segment `step_m` higher.
fn parallel_riser(valves: usize, step_m: f64) -> Network {
    let (pump, riser, valve, consumer) = (part("pump1"), part("riser1"), part("valve1"), part("consumer1"));
    let LinkKind::Pipe(pipe) = riser.clone() else { panic!("riser1 is a pipe") };
    let check = LinkKind::CheckValve(pipe);
    let junction =
        |id: &str, z: f64| Node { id: id.into(), elevation: z, kind: NodeKind::Junction { demand: 0.0, emitter: 0.0 } };
    let link = |id: &str, from: &str, to: &str, kind: &LinkKind| LinkDef {
        id: id.into(),
        from: from.into(),
        to: to.into(),
        kind: kind.clone(),
        initial_setting: 1.0,
        initial_status: hydraulics::ControlStatus::Active,
    };
    let mut nodes = vec![
        Node { id: "tank".into(), elevation: 0.0, kind: NodeKind::Reservoir { pressure: 0.0 } },
        junction("a_out", 0.0),
        junction("b_out", 0.0),
        junction("header", 0.0),
    ];
    let mut links = vec![
        link("pump_a", "tank", "a_out", &pump),
        link("pump_b", "tank", "b_out", &pump),
        link("check_a", "a_out", "header", &check),
        link("check_b", "b_out", "header", &check),
    ];
    let mut at = "header".to_string();
    for v in 0..valves {
        let z = step_m * (v + 1) as f64;
        let (j, tap, out) = (format!("j{v}"), format!("tap{v}"), format!("out{v}"));
        nodes.push(junction(&j, z));
        nodes.push(junction(&tap, z));
        nodes.push(Node { id: out.clone(), elevation: z, kind: NodeKind::Outlet });
        links.push(link(&format!("riser{v}"), &at, &j, &riser));
        links.push(link(&format!("valve{v}"), &j, &tap, &valve));
        links.push(link(&format!("consumer{v}"), &tap, &out, &consumer));
        at = j;
    }
    Network::new("parallel_riser", nodes, links).expect("a valid network")
}

fn build(name: &str, safety_factor: f64, net: &Network, agents: &Agents, max_demands: &[f64]) -> Box<dyn Controller> {
    let params = [("safety_factor".to_string(), safety_factor)];
    control::build(name, &params, &DesignContext::new(net, agents, max_demands)).expect("controller builds")
}

/// A closed loop settled on the simulated plant: the last observations and the global cost
/// summed over its last `tail_s` seconds on the 0.5 s grid.
struct Settled {
    observations: Vec<Observation>,
    tail_cost: f64,
}

/// Run `controller` for `seconds` on `net` (valves closed, pumps at full speed at the start)
/// with constant `demands`, as the runner does.
fn closed_loop(
    controller: &mut dyn Controller,
    net: &Network,
    agents: &Agents,
    demands: &[f64],
    seconds: f64,
    tail_s: f64,
) -> Settled {
    let dt = hydraulics::DEFAULT_DT;
    let gains = LocalGains::default();
    let mut initial = net.initial_settings();
    for a in &agents.list {
        if a.kind == AgentKind::Valve {
            initial[a.link] = 0.0;
        }
    }
    let mut sim = Simulator::with_settings(net.clone(), &initial, dt).expect("starts");
    let mut loops = LocalLoops::new(net, agents, gains, &initial);
    let quantities: Vec<Quantity> = agents.list.iter().map(|a| net.links[a.link].kind.settable().unwrap()).collect();
    let every = |period: f64| ((period / dt).round() as u64).max(1);
    let (control_every, local_every, metric_every) = (every(0.5), every(gains.period), every(0.5));
    let steps = (seconds / dt).round() as u64;
    let tail_from = ((seconds - tail_s) / dt).round() as u64;
    let (mut obs, mut costs, mut tail_cost) = (Vec::new(), Vec::new(), 0.0);
    for k in 0..steps {
        if k % control_every == 0 || k % local_every == 0 {
            agents.observe(&sim, &mut obs);
        }
        if k % control_every == 0 {
            let input = ControlInput { time: k as f64 * dt, observations: &obs, demands };
            loops.set_actions(&controller.control(&input, &mut agents::NoTransport).actions);
        }
        if k % local_every == 0 {
            let commands = loops.step(agents, &obs).to_vec();
            for ((a, &q), c) in agents.list.iter().zip(&quantities).zip(commands) {
                sim.set_command(a.link, q, c).expect("a command in range");
            }
        }
        sim.step().expect("the plant solves");
        if (k + 1) % metric_every == 0 && k >= tail_from {
            agents.observe(&sim, &mut obs);
            agents.costs(&obs, demands, &mut costs);
            tail_cost += costs.iter().sum::<f64>();
        }
    }
    agents.observe(&sim, &mut obs);
    Settled { observations: obs, tail_cost }
}

/// One demand per agent: `q` m³/h at every valve, 0 for pumps.
fn at_every_valve(agents: &Agents, q: f64) -> Vec<f64> {
    agents.list.iter().map(|a| if a.kind == AgentKind::Valve { q } else { 0.0 }).collect()
}

#[test]
fn parallel_pumps_share_the_design_flow_and_run_at_matching_speeds() {
    let net = parallel_riser(5, 0.5);
    let agents = Agents::from_network(&net, &CostWeights::default());
    let (a, b) = (agents.index("pump_a").unwrap(), agents.index("pump_b").unwrap());
    let max_demands = at_every_valve(&agents, 0.8);
    let mut controller = build("constant-pressure", 1.0, &net, &agents, &max_demands);
    // The design: both pumps at one speed and one pressure set point, each with half the flow.
    let p: std::collections::HashMap<String, f64> = controller.parameters().into_iter().collect();
    let (dp_a, dp_b) = (p["pump_a.dp_const_bar"], p["pump_b.dp_const_bar"]);
    assert!((dp_a - dp_b).abs() < 1e-9 && dp_a > 0.1, "set points {dp_a} and {dp_b}");
    assert!((p["pump_a.design_speed"] - p["pump_b.design_speed"]).abs() < 1e-9);
    for pump in ["pump_a", "pump_b"] {
        let q = p[&format!("{pump}.design_flow_m3h")];
        assert!((q - 2.0).abs() < 1e-6, "{pump} carries half of 5 × 0.8 m³/h, got {q}");
    }
    let demands = at_every_valve(&agents, 0.5);
    let settled = closed_loop(controller.as_mut(), &net, &agents, &demands, 120.0, 10.0);
    let obs = &settled.observations;
    let (na, nb) = (obs[a].setting, obs[b].setting);
    assert!(na > 0.3 && (na - nb).abs() < 0.02, "pump speeds {na:.4} and {nb:.4}");
    assert!((obs[a].flow - obs[b].flow).abs() < 0.05 * (obs[a].flow + obs[b].flow), "flows {obs:?}");
    for i in agents.valves() {
        assert!((obs[i].flow - 0.5).abs() < 0.01, "{}: {:.4} m³/h", agents.list[i].id, obs[i].flow);
    }
    let cost = common::global_cost(&agents, obs, &demands);
    let (_, optimum) = common::benchmark(&net, &agents, None, &demands);
    eprintln!("parallel pumps: constant pressure {cost:.5} (n = {na:.4}, {nb:.4}), optimum {optimum:.5}");
    // Constant pressure holds the head for 0.8 m³/h at every valve while 0.5 flow: measured
    // 3.07 × the optimum (a design that gives every valve to one pump: about 20 ×).
    assert!(cost < 3.5 * optimum, "constant pressure {cost} against the optimum {optimum}");
}

/// The three-zone building: three of the station's pumps in series, three valves per zone,
/// 0.5 m per riser segment; 0.45 m³/h the largest demand of every valve, so that the lowest pump
/// can serve all nine design flows up to S = 1.5.
#[test]
fn proportional_pressure_on_three_zones_starts_below_shut_off_and_costs_more_with_the_safety_factor() {
    let net = hydraulics::generate::booster_chain(3, 3, 0.5);
    let agents = Agents::from_network(&net, &CostWeights::default());
    let max_demands = at_every_valve(&agents, 0.45);
    let demands = at_every_valve(&agents, 0.3);
    let shut_off: f64 = net.pumps().map(|(_, p)| p.shutoff_head(p.speed_max)).fold(f64::INFINITY, f64::min);
    // Each zone lifts 1.5 m (0.147 bar) above the one below.
    let lift = 1.5 * hydraulics::units::BAR_PER_METRE;
    let mut costs = Vec::new();
    for s in [1.0, 1.1, 1.2, 1.3, 1.4, 1.5] {
        let mut c = build("proportional-pressure", s, &net, &agents, &max_demands);
        let p: std::collections::HashMap<String, f64> = c.parameters().into_iter().collect();
        for pump in net.pumps().map(|(k, _)| net.links[k].id.as_str()) {
            let (dp0, slope) = (p[&format!("{pump}.dp_const_bar")], p[&format!("{pump}.l_prop_bar_per_m3h")]);
            assert!(dp0 < 0.5 * shut_off, "S = {s}: {pump} starts at {dp0} bar, its shut-off head {shut_off}");
            assert!((dp0 - lift).abs() < 0.01, "S = {s}: {pump} starts at {dp0} bar, not at its zone's lift {lift}");
            assert!(slope > 1e-3, "S = {s}: {pump}'s slope {slope}");
            assert!(p[&format!("{pump}.design_speed")] < 1.0, "S = {s}: {pump} can serve its design flows");
        }
        costs.push(closed_loop(c.as_mut(), &net, &agents, &demands, 60.0, 10.0).tail_cost);
    }
    eprintln!("three zones, proportional pressure, cost of the last 10 s against S = 1.0 … 1.5: {costs:.4?}");
    for w in costs.windows(2) {
        assert!(w[1] > w[0], "cost falls with S: {costs:?}");
    }
}

/// Proportional pressure on two pumps in parallel: each pump's set point follows its own flow,
/// Δp = l_prop Q + Δp_0, and the two share one header, so they hold it only at equal flows; the
/// design gives both the same curve, so the closed loop settles with the flow shared and the
/// speeds matched (not one pump at full speed and the other idling).
#[test]
fn parallel_pumps_share_the_flow_under_proportional_pressure() {
    let net = parallel_riser(5, 0.5);
    let agents = Agents::from_network(&net, &CostWeights::default());
    let (a, b) = (agents.index("pump_a").unwrap(), agents.index("pump_b").unwrap());
    let mut controller = build("proportional-pressure", 1.0, &net, &agents, &at_every_valve(&agents, 0.8));
    let p: std::collections::HashMap<String, f64> = controller.parameters().into_iter().collect();
    for key in ["dp_const_bar", "l_prop_bar_per_m3h", "design_flow_m3h"] {
        let (va, vb) = (p[&format!("pump_a.{key}")], p[&format!("pump_b.{key}")]);
        assert!((va - vb).abs() < 1e-9 && va > 0.0, "{key}: {va} and {vb}");
    }
    assert!((p["pump_a.design_flow_m3h"] - 2.0).abs() < 1e-6, "half of 5 × 0.8 m³/h each");
    let demands = at_every_valve(&agents, 0.5);
    let settled = closed_loop(controller.as_mut(), &net, &agents, &demands, 120.0, 10.0);
    let obs = &settled.observations;
    let (na, nb) = (obs[a].setting, obs[b].setting);
    eprintln!(
        "parallel pumps, proportional pressure: n = {na:.4}, {nb:.4}; Q = {:.4}, {:.4}",
        obs[a].flow, obs[b].flow
    );
    assert!(na > 0.3 && (na - nb).abs() < 0.02, "pump speeds {na:.4} and {nb:.4}");
    assert!((obs[a].flow - obs[b].flow).abs() < 0.05 * (obs[a].flow + obs[b].flow), "flows {obs:?}");
    for i in agents.valves() {
        assert!((obs[i].flow - 0.5).abs() < 0.01, "{}: {:.4} m³/h", agents.list[i].id, obs[i].flow);
    }
}
