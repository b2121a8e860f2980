//! The solver on EPANET's elements, against hand numbers: pipe formulas between reservoirs,
//! pump curves, emitters, pressure-driven demand, a looped network with a tank, and the status
//! logic of EPANET's valves. Every solve must balance mass at every junction.

use hydraulics::units::BAR_PER_METRE;
use hydraulics::{
    Conduit, ControlStatus, Curve, DemandModel, Efficiency, EpanetValve, EpanetValveKind, HydraulicOptions,
    HydraulicState, LinkDef, LinkKind, LinkStatus, Network, Node, NodeKind, Pipe, Pump, PumpHead, Roughness, Solver,
    Valve,
};

fn junction(id: &str, z: f64, demand: f64) -> Node {
    Node { id: id.into(), elevation: z, kind: NodeKind::Junction { demand, emitter: 0.0 } }
}

/// An EPANET reservoir of head `head` (m).
fn reservoir(id: &str, head: f64) -> Node {
    Node { id: id.into(), elevation: head, kind: NodeKind::Reservoir { pressure: 0.0 } }
}

fn link(id: &str, from: &str, to: &str, kind: LinkKind, setting: f64) -> LinkDef {
    LinkDef {
        id: id.into(),
        from: from.into(),
        to: to.into(),
        kind,
        initial_setting: setting,
        initial_status: ControlStatus::Active,
    }
}

fn pipe(id: &str, from: &str, to: &str, length: f64, diameter: f64, roughness: Roughness) -> LinkDef {
    let conduit = Conduit { length, diameter, roughness, minor_loss: 0.0 };
    link(id, from, to, LinkKind::Pipe(Pipe::conduit(conduit)), 1.0)
}

fn hw(id: &str, from: &str, to: &str, length: f64) -> LinkDef {
    pipe(id, from, to, length, 0.2, Roughness::HazenWilliams(100.0))
}

fn valve(id: &str, from: &str, to: &str, kind: EpanetValveKind, setting: f64) -> LinkDef {
    let v = Valve::epanet(EpanetValve { kind, diameter: 0.2, minor_loss: 0.0 });
    link(id, from, to, LinkKind::Valve(v), setting)
}

fn network(nodes: Vec<Node>, links: Vec<LinkDef>, options: HydraulicOptions) -> Network {
    Network::with_options("test", nodes, links, options).unwrap_or_else(|e| panic!("{e}"))
}

/// Solve from a cold start at the file's settings; the state must balance mass.
fn solve(net: &Network) -> HydraulicState {
    let mut state = HydraulicState::cold(net);
    Solver::new(net).solve_steady(net, &net.initial_settings(), &mut state).unwrap_or_else(|e| panic!("{e}"));
    assert_balanced(net, &state);
    state
}

/// Mass balanced at every junction to rounding: a link of little loss (a pipe at zero flow, an
/// open valve without minor loss) has a conductance of up to 1e8 m³/h per bar, and heads carry
/// 16 digits, so 1e-6 m³/h, or 1e-9 of the largest flow.
fn assert_balanced(net: &Network, state: &HydraulicState) {
    let largest = state.flows.iter().fold(0.0f64, |m, q| m.max(q.abs()));
    let imbalance = state.mass_imbalance(net);
    assert!(imbalance < 1e-6 + 1e-9 * largest, "mass imbalance {imbalance} m³/h, largest flow {largest}");
}

fn flow(net: &Network, state: &HydraulicState, id: &str) -> f64 {
    state.flows[net.link(id).unwrap()]
}

fn pressure(net: &Network, state: &HydraulicState, id: &str) -> f64 {
    let i = net.node(id).unwrap();
    net.nodes[i].pressure(state.heads[i])
}

#[test]
fn hazen_williams_and_darcy_weisbach_pipes_between_two_reservoirs() {
    // 10 m of head over 1000 m of DN200 in two pipes: h = 10.667 L Q^1.852 / (C^1.852 d^4.871).
    let net = network(
        vec![reservoir("a", 100.0), junction("m", 50.0, 0.0), reservoir("b", 90.0)],
        vec![hw("p1", "a", "m", 400.0), hw("p2", "m", "b", 600.0)],
        HydraulicOptions::default(),
    );
    let s = solve(&net);
    let q = (10.0 * 100f64.powf(1.852) * 0.2f64.powf(4.871) / (10.667 * 1000.0)).powf(1.0 / 1.852) * 3600.0;
    assert!((flow(&net, &s, "p1") / q - 1.0).abs() < 2e-4, "{} vs {q}", flow(&net, &s, "p1"));
    // D-W, ε = 0.1 mm: v from h = f L/d v²/2g with Swamee–Jain f, by fixed point (g = 32.2 ft/s²).
    let dw = |id: &str, from: &str, to: &str, l: f64| pipe(id, from, to, l, 0.2, Roughness::DarcyWeisbach(0.1));
    let net = network(
        vec![reservoir("a", 100.0), junction("m", 50.0, 0.0), reservoir("b", 90.0)],
        vec![dw("p1", "a", "m", 400.0), dw("p2", "m", "b", 600.0)],
        HydraulicOptions::default(),
    );
    let s = solve(&net);
    let (g, nu, d) = (32.2 * 0.3048, 1.1e-5 * 0.3048 * 0.3048, 0.2);
    let mut v: f64 = 1.0;
    for _ in 0..100 {
        let re = v * d / nu;
        let f = 0.25 / (0.1e-3 / d / 3.7 + 5.74 / re.powf(0.9)).log10().powi(2);
        v = (2.0 * g * 10.0 * d / (f * 1000.0)).sqrt();
    }
    let q = v * std::f64::consts::PI * d * d / 4.0 * 3600.0;
    assert!((flow(&net, &s, "p1") / q - 1.0).abs() < 1e-9, "{} vs {q}", flow(&net, &s, "p1"));
}

#[test]
fn an_epanet_pump_runs_on_its_curve_and_its_affinity_laws() {
    // Three-point curve (0, 60 m), (100, 50 m), (200, 25 m) lifting 20 m through 2 km of DN200.
    let points = [(0.0, 60.0), (100.0, 50.0), (200.0, 25.0)].map(|(q, h)| (q, h * BAR_PER_METRE));
    let head = PumpHead::Curve(Curve { id: "c".into(), points: points.to_vec() });
    let pump = Pump::epanet(head, Efficiency::Constant(75.0), 10_000.0);
    let build = |speed: f64| {
        network(
            vec![reservoir("low", 10.0), junction("out", 10.0, 0.0), reservoir("high", 30.0)],
            vec![link("pump", "low", "out", LinkKind::Pump(pump.clone()), speed), hw("main", "out", "high", 2000.0)],
            HydraulicOptions::default(),
        )
    };
    for speed in [1.0, 0.8] {
        let net = build(speed);
        let s = solve(&net);
        let q = flow(&net, &s, "pump");
        let lift = s.heads[net.node("out").unwrap()] - 10.0 * BAR_PER_METRE;
        assert!(q > 10.0, "n = {speed}: Q = {q}");
        let LinkKind::Pump(p) = &net.links[0].kind else { panic!("a pump") };
        assert!((lift - p.pump_head(q, speed)).abs() < 1e-9, "on its curve at n = {speed}");
        assert_eq!(s.status[0], LinkStatus::Open);
    }
    // At speed 0 an EPANET pump is closed.
    let net = build(0.0);
    let s = solve(&net);
    assert_eq!((flow(&net, &s, "pump"), s.status[0]), (0.0, LinkStatus::Closed));
    // With EPANET's closed-link conductance (a network read from `.inp`) the closed pump leaks
    // Q = c ΔH backwards, 20 m across it: −6.69e-5 m³/h, which the solve keeps (not clamped to
    // 0 as a reverse flow of an open pump would be), and the main carries it.
    let c = hydraulics::coefficients::epanet_closed_conductance();
    let mut net = build(0.0);
    net.options.closed_link_conductance = c;
    let s = solve(&net);
    let leak = c * -20.0 * BAR_PER_METRE;
    assert!((leak + 6.69e-5).abs() < 1e-7, "{leak}");
    assert_eq!(s.status[0], LinkStatus::Closed);
    assert!((flow(&net, &s, "pump") / leak - 1.0).abs() < 1e-9, "{} vs {leak}", flow(&net, &s, "pump"));
    // The main at 6.7e-5 m³/h lies below the gradient floor (its slope ≈ 0): its flow is that of
    // the junction's mass balance, which holds to the solve's tolerance (2.9e-9 m³/h here).
    assert!((flow(&net, &s, "main") / leak - 1.0).abs() < 1e-4, "{} vs {leak}", flow(&net, &s, "main"));
}

#[test]
fn an_emitter_discharges_c_p_to_the_gamma() {
    let mut nodes = vec![reservoir("r", 40.0), junction("j", 0.0, 5.0)];
    nodes[1].kind = NodeKind::Junction { demand: 5.0, emitter: 20.0 };
    let net = network(nodes, vec![hw("p", "r", "j", 1000.0)], HydraulicOptions::default());
    let s = solve(&net);
    let j = net.node("j").unwrap();
    let p = pressure(&net, &s, "j");
    assert!((s.emitter_flows[j] - 20.0 * p.sqrt()).abs() < 1e-8, "q = {} at p = {p}", s.emitter_flows[j]);
    assert!((flow(&net, &s, "p") - 5.0 - s.emitter_flows[j]).abs() < 1e-8);
    // γ = 1 makes it linear.
    let mut nodes = net.nodes.clone();
    nodes[1].kind = NodeKind::Junction { demand: 0.0, emitter: 20.0 };
    let options = HydraulicOptions { emitter_exponent: 1.0, ..HydraulicOptions::default() };
    let net = network(nodes, net.link_defs(), options);
    let s = solve(&net);
    assert!((s.emitter_flows[j] - 20.0 * pressure(&net, &s, "j")).abs() < 1e-8);
}

#[test]
fn pressure_driven_demand_below_between_and_above() {
    let (p_min, p_req) = (1.0, 3.0);
    let options = HydraulicOptions {
        demand_model: DemandModel::PressureDriven { minimum_pressure: p_min, required_pressure: p_req, exponent: 0.5 },
        ..HydraulicOptions::default()
    };
    for (head, case) in [(8.0, "below p_min"), (25.0, "between"), (60.0, "above p_req")] {
        let net =
            network(vec![reservoir("r", head), junction("j", 0.0, 40.0)], vec![hw("p", "r", "j", 500.0)], options);
        let s = solve(&net);
        let j = net.node("j").unwrap();
        let p = pressure(&net, &s, "j");
        let expected = 40.0 * ((p - p_min) / (p_req - p_min)).clamp(0.0, 1.0).sqrt();
        assert!((s.demands[j] - expected).abs() < 1e-6, "{case}: d = {} at p = {p}, expected {expected}", s.demands[j]);
        match case {
            "below p_min" => assert!(s.demands[j].abs() < 1e-6 && p < p_min),
            "between" => assert!(p > p_min && p < p_req && s.demands[j] > 1.0 && s.demands[j] < 39.0),
            _ => assert!(p > p_req && (s.demands[j] - 40.0).abs() < 1e-6),
        }
        assert!((flow(&net, &s, "p") - s.demands[j]).abs() < 1e-8);
    }
}

#[test]
fn a_looped_network_with_a_tank_emitters_pda_and_valves_balances_mass() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/epanet_elements.toml");
    let net = hydraulics::load_network(path).unwrap();
    let s = solve(&net);
    assert_eq!(flow(&net, &s, "p5"), 0.0, "closed pipe");
    assert_eq!(flow(&net, &s, "pump2"), 0.0, "closed pump");
    assert!(flow(&net, &s, "pump1") > 0.0);
    // The tank is a fixed head at elevation + level; move its level and solve again, warm.
    let tank = net.node("tank").unwrap();
    assert!((s.heads[tank] - 43.0 * BAR_PER_METRE).abs() < 1e-12);
    let mut warm = s.clone();
    warm.heads[tank] = 45.0 * BAR_PER_METRE;
    Solver::new(&net).solve_steady(&net, &net.initial_settings(), &mut warm).unwrap();
    assert_balanced(&net, &warm);
    assert_eq!(warm.heads[tank], 45.0 * BAR_PER_METRE);
    let inflow = |st: &HydraulicState| st.net_inflows(&net)[tank];
    assert!(inflow(&warm) < inflow(&s), "a fuller tank takes less");
}

/// Reservoir `r` at `head` (m) → pipe → `j1` → valve → `j2` → pipe → reservoir `out` at
/// `outlet` (m); junctions at z = 0, `j2` drawing `demand`.
fn valve_line(head: f64, kind: EpanetValveKind, setting: f64, outlet: f64, demand: f64) -> Network {
    network(
        vec![reservoir("r", head), junction("j1", 0.0, 0.0), junction("j2", 0.0, demand), reservoir("out", outlet)],
        vec![hw("in", "r", "j1", 500.0), valve("v", "j1", "j2", kind, setting), hw("on", "j2", "out", 500.0)],
        HydraulicOptions::default(),
    )
}

#[test]
fn a_prv_holds_its_downstream_pressure() {
    let net = valve_line(60.0, EpanetValveKind::PressureReducing, 2.0, 5.0, 20.0);
    let s = solve(&net);
    assert_eq!(s.status[1], LinkStatus::Active);
    assert!((pressure(&net, &s, "j2") - 2.0).abs() < 1e-6, "p = {}", pressure(&net, &s, "j2"));
    assert!(pressure(&net, &s, "j1") > 2.0);
    assert!((flow(&net, &s, "v") - flow(&net, &s, "in")).abs() < 1e-8);
}

#[test]
fn a_prv_opens_fully_when_upstream_is_too_low_and_closes_against_reverse_flow() {
    // 15 m upstream is below the 2 bar (20.4 m) setting: the valve opens fully.
    let net = valve_line(15.0, EpanetValveKind::PressureReducing, 2.0, 5.0, 10.0);
    let s = solve(&net);
    assert_eq!(s.status[1], LinkStatus::Open);
    assert!(pressure(&net, &s, "j2") < 2.0 && flow(&net, &s, "v") > 0.0);
    // The downstream reservoir is higher than the upstream one: the valve closes.
    let net = valve_line(30.0, EpanetValveKind::PressureReducing, 2.0, 50.0, 0.0);
    let s = solve(&net);
    assert_eq!((s.status[1], flow(&net, &s, "v")), (LinkStatus::Closed, 0.0));
    assert!(flow(&net, &s, "on").abs() < 1e-6, "nothing drawn between the high reservoir and the valve");
    assert!(pressure(&net, &s, "j2") > pressure(&net, &s, "j1"), "the valve holds the high side back");
}

#[test]
fn a_psv_holds_its_upstream_pressure() {
    let net = valve_line(60.0, EpanetValveKind::PressureSustaining, 4.0, 0.0, 0.0);
    let s = solve(&net);
    assert_eq!(s.status[1], LinkStatus::Active);
    assert!((pressure(&net, &s, "j1") - 4.0).abs() < 1e-6, "p = {}", pressure(&net, &s, "j1"));
    assert!(flow(&net, &s, "v") > 0.0);
    // Upstream below the setting: the valve cannot hold it and passes nothing.
    let net = valve_line(30.0, EpanetValveKind::PressureSustaining, 4.0, 0.0, 0.0);
    let s = solve(&net);
    assert_eq!((s.status[1], flow(&net, &s, "v")), (LinkStatus::Closed, 0.0));
}

#[test]
fn an_fcv_limits_the_flow_and_opens_fully_when_it_cannot_reach_it() {
    let net = valve_line(60.0, EpanetValveKind::FlowControl, 30.0, 0.0, 0.0);
    let s = solve(&net);
    assert_eq!(s.status[1], LinkStatus::Active);
    assert!((flow(&net, &s, "v") - 30.0).abs() < 1e-6, "Q = {}", flow(&net, &s, "v"));
    let net = valve_line(60.0, EpanetValveKind::FlowControl, 5000.0, 0.0, 0.0);
    let s = solve(&net);
    assert_eq!(s.status[1], LinkStatus::Open);
    assert!(flow(&net, &s, "v") < 5000.0);
}

#[test]
fn pbv_tcv_and_gpv_losses() {
    let net = valve_line(60.0, EpanetValveKind::PressureBreaker, 1.5, 0.0, 0.0);
    let s = solve(&net);
    let dh = |s: &HydraulicState| s.heads[net.node("j1").unwrap()] - s.heads[net.node("j2").unwrap()];
    assert!((dh(&s) - 1.5).abs() < 1e-6, "PBV loses its setting: {}", dh(&s));
    let tcv = valve_line(60.0, EpanetValveKind::Throttle, 50.0, 0.0, 0.0);
    let s = solve(&tcv);
    let q = flow(&tcv, &s, "v");
    let k = hydraulics::friction::minor_loss_coefficient(50.0, 0.2);
    let dh_tcv = s.heads[tcv.node("j1").unwrap()] - s.heads[tcv.node("j2").unwrap()];
    assert!((dh_tcv - k * q * q).abs() < 1e-9, "TCV: K v²/2g");
    let curve = Curve { id: "g".into(), points: vec![(0.0, 0.0), (100.0, 0.5), (400.0, 3.0)] };
    let gpv = valve_line(60.0, EpanetValveKind::GeneralPurpose(curve.clone()), 0.0, 0.0, 0.0);
    let s = solve(&gpv);
    let q = flow(&gpv, &s, "v");
    let dh_gpv = s.heads[gpv.node("j1").unwrap()] - s.heads[gpv.node("j2").unwrap()];
    assert!((dh_gpv - curve.interpolate(q)).abs() < 1e-9, "GPV on its curve at Q = {q}");
}

#[test]
fn a_fixed_status_closes_or_opens_a_link_for_one_solve() {
    let net = valve_line(60.0, EpanetValveKind::PressureReducing, 2.0, 5.0, 0.0);
    let mut solver = Solver::new(&net);
    let mut s = HydraulicState::cold(&net);
    let settings = net.initial_settings();
    let mut statuses = net.initial_statuses();
    statuses[1] = ControlStatus::Open;
    let c = hydraulics::solver::Conditions { settings: &settings, statuses: Some(&statuses), demands: None };
    solver.solve_steady_with(&net, &c, &mut s).unwrap();
    assert_eq!(s.status[1], LinkStatus::Open);
    assert!(pressure(&net, &s, "j2") > 2.0, "fixed open, it does not regulate");
    statuses[0] = ControlStatus::Closed;
    let c = hydraulics::solver::Conditions { settings: &settings, statuses: Some(&statuses), demands: None };
    solver.solve_steady_with(&net, &c, &mut s).unwrap();
    assert_eq!(flow(&net, &s, "in"), 0.0);
    // Back to the file's statuses, and a demand set for this solve only.
    let mut demands = net.base_demands();
    demands[net.node("j2").unwrap()] = 12.0;
    let c = hydraulics::solver::Conditions { settings: &settings, statuses: None, demands: Some(&demands) };
    solver.solve_steady_with(&net, &c, &mut s).unwrap();
    assert_eq!(s.status[1], LinkStatus::Active);
    assert!((pressure(&net, &s, "j2") - 2.0).abs() < 1e-6);
    assert_balanced(&net, &s);
    assert!((s.demands[net.node("j2").unwrap()] - 12.0).abs() < 1e-12);
}

#[test]
fn a_valve_closed_then_set_active_regulates_again() {
    // Closed, the valve passes nothing and the solution at rest is already converged; set active
    // again (EPANET's setting control after CLOSED) it must regulate, not stay at rest: PRV
    // downstream 2 bar, PSV upstream 4 bar, FCV 30 m³/h.
    let cases = [
        (EpanetValveKind::PressureReducing, 2.0, 5.0, 20.0),
        (EpanetValveKind::PressureSustaining, 4.0, 0.0, 0.0),
        (EpanetValveKind::FlowControl, 30.0, 0.0, 0.0),
    ];
    for (kind, setting, outlet, demand) in cases {
        let net = valve_line(60.0, kind.clone(), setting, outlet, demand);
        let (mut solver, mut s) = (Solver::new(&net), HydraulicState::cold(&net));
        let settings = net.initial_settings();
        let mut statuses = net.initial_statuses();
        for fixed in [ControlStatus::Closed, ControlStatus::Closed, ControlStatus::Active] {
            statuses[1] = fixed;
            let c = hydraulics::solver::Conditions { settings: &settings, statuses: Some(&statuses), demands: None };
            solver.solve_steady_with(&net, &c, &mut s).unwrap_or_else(|e| panic!("{}: {e}", kind.code()));
        }
        assert_eq!(s.status[1], LinkStatus::Active, "{}", kind.code());
        assert_holds(&net, &s, &kind, setting);
    }
}

/// The valve of a [`valve_line`] holds `setting`: a PRV the downstream pressure, a PSV the
/// upstream one, an FCV the flow; mass balances.
fn assert_holds(net: &Network, s: &HydraulicState, kind: &EpanetValveKind, setting: f64) {
    let held = match kind {
        EpanetValveKind::PressureReducing => pressure(net, s, "j2"),
        EpanetValveKind::PressureSustaining => pressure(net, s, "j1"),
        _ => flow(net, s, "v"),
    };
    assert!((held - setting).abs() < 1e-6, "{}: holds {held}, setting {setting}", kind.code());
    assert_balanced(net, s);
}

#[test]
fn an_active_valve_given_a_new_setting_regulates_to_it() {
    // Warm from a solve where it regulated, a valve whose setting changes must hold the new one:
    // its held head or flow shows in no residual of the first trial, which is otherwise already
    // converged (a line of flows that all halve stays mass-balanced). PRV 2 → 1.5 → 2.5 bar
    // downstream, PSV 4 → 3 → 5 bar upstream, FCV 30 → 15 → 40 m³/h.
    let cases = [
        (EpanetValveKind::PressureReducing, [2.0, 1.5, 2.5], 5.0, 20.0),
        (EpanetValveKind::PressureSustaining, [4.0, 3.0, 5.0], 0.0, 0.0),
        (EpanetValveKind::FlowControl, [30.0, 15.0, 40.0], 0.0, 0.0),
    ];
    for (kind, settings_in_turn, outlet, demand) in cases {
        let net = valve_line(60.0, kind.clone(), settings_in_turn[0], outlet, demand);
        let (mut solver, mut s) = (Solver::new(&net), HydraulicState::cold(&net));
        let mut settings = net.initial_settings();
        for setting in settings_in_turn {
            settings[1] = setting;
            solver.solve_steady(&net, &settings, &mut s).unwrap_or_else(|e| panic!("{}: {e}", kind.code()));
            assert_eq!(s.status[1], LinkStatus::Active, "{} at {setting}", kind.code());
            assert_holds(&net, &s, &kind, setting);
        }
    }
}

fn tank(id: &str, z: f64, level: f64) -> Node {
    let t = hydraulics::Tank {
        initial_level: level,
        min_level: 1.0,
        max_level: 5.0,
        diameter: 10.0,
        min_volume: 0.0,
        volume_curve: None,
        overflow: false,
    };
    Node { id: id.into(), elevation: z, kind: NodeKind::Tank(t) }
}

#[test]
fn a_full_tank_takes_no_inflow_and_an_empty_one_gives_no_outflow() {
    // Reservoir at 60 m → j → tank at 20 m + level: full (5 m), its inlet closes (EPANET's
    // tankstatus); below full it fills.
    let build = |level: f64| {
        network(
            vec![reservoir("r", 60.0), junction("j", 0.0, 10.0), tank("t", 20.0, level)],
            vec![hw("feed", "r", "j", 500.0), hw("inlet", "j", "t", 500.0)],
            HydraulicOptions::default(),
        )
    };
    let s = solve(&build(5.0));
    let net = build(5.0);
    assert_eq!((flow(&net, &s, "inlet"), s.status[1]), (0.0, LinkStatus::Closed));
    let net = build(4.0);
    let s = solve(&net);
    assert!(flow(&net, &s, "inlet") > 1.0, "it fills below full");
    // An empty tank at 1 m feeding a demand that a low reservoir can meet: the tank gives none.
    let net = network(
        vec![tank("t", 20.0, 1.0), junction("j", 0.0, 10.0), reservoir("r", 15.0)],
        vec![hw("outlet", "t", "j", 500.0), hw("feed", "r", "j", 500.0)],
        HydraulicOptions::default(),
    );
    let s = solve(&net);
    assert_eq!(flow(&net, &s, "outlet"), 0.0);
    assert!((flow(&net, &s, "feed") - 10.0).abs() < 1e-8);
    // The same tank half full gives.
    let mut warm = s.clone();
    warm.heads[net.node("t").unwrap()] = 23.0 * BAR_PER_METRE;
    Solver::new(&net).solve_steady(&net, &net.initial_settings(), &mut warm).unwrap();
    assert!(warm.flows[0] > 1.0);
    assert_balanced(&net, &warm);
}

#[test]
fn the_looped_network_solves_warm_across_settings_levels_and_statuses() {
    // A sweep as an extended-period run would make it: tank levels, pump speeds, PRV settings,
    // the closed pump and pipe switched, each solve warm from the last.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/epanet_elements.toml");
    let net = hydraulics::load_network(path).unwrap();
    let mut solver = Solver::new(&net);
    let mut state = HydraulicState::cold(&net);
    let (tank, pump1, prv) = (net.node("tank").unwrap(), net.link("pump1").unwrap(), net.link("prv1").unwrap());
    let mut trials = 0;
    for step in 0..60 {
        let x = step as f64;
        let mut settings = net.initial_settings();
        settings[pump1] = 0.7 + 0.3 * (x * 0.37).sin().abs();
        settings[prv] = 0.5 + 3.0 * (x * 0.61).cos().abs();
        let mut statuses = net.initial_statuses();
        if step % 3 == 0 {
            statuses[net.link("pump2").unwrap()] = ControlStatus::Active;
            statuses[net.link("p5").unwrap()] = ControlStatus::Active;
        }
        let mut demands = net.base_demands();
        for d in &mut demands {
            *d *= 0.5 + (x * 0.23).sin().abs();
        }
        state.heads[tank] = (40.0 + 0.5 + 5.5 * (x * 0.13).sin().abs()) * BAR_PER_METRE;
        let c =
            hydraulics::solver::Conditions { settings: &settings, statuses: Some(&statuses), demands: Some(&demands) };
        let stats = solver.solve_steady_with(&net, &c, &mut state).unwrap_or_else(|e| panic!("step {step}: {e}"));
        trials += stats.iterations;
        assert_balanced(&net, &state);
        for (k, link) in net.links.iter().enumerate() {
            if link.one_way {
                assert!(state.flows[k] >= 0.0, "step {step}: {} flows back", link.id);
            }
        }
    }
    assert!(trials < 60 * 30, "{trials} trials for 60 warm solves");
}

#[test]
fn an_extended_period_run_on_a_solver_built_once_is_the_run_on_a_fresh_one() {
    // Net3: pumps, tanks, controls; the solver's state after one run must not leak into the next.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/epanet/Net3.inp");
    let model = hydraulics::inp::read_inp(std::path::Path::new(path)).unwrap();
    let options = hydraulics::period::RunOptions::default();
    let fresh = hydraulics::period::run(&model.network, &model.schedule, options).unwrap();
    let mut solver = Solver::with_options(&model.network, options.solver);
    for repeat in 0..2 {
        let again = hydraulics::period::run_with(&mut solver, &model.network, &model.schedule, options).unwrap();
        assert!(again == fresh, "run {repeat} on the same solver differs");
    }
}
