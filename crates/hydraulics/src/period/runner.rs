//! The extended-period run: one steady solve per hydraulic time, tanks moved between them, as
//! EPANET 2.2's `runhyd`/`nexthyd` loop does it.
//!
//! At each hydraulic time t:
//! 1. demands from their patterns (× the demand multiplier), reservoir heads from theirs, pump
//!    speeds from theirs; each tank's head from its level (a fixed head, set in
//!    `HydraulicState::heads`);
//! 2. tank-level and time controls that fall due act on their links;
//! 3. a steady solve, warm-started from the last one (the solver itself keeps water out of a full
//!    tank and in an empty one, EPANET's `tankstatus`, from the tank heads). After it,
//!    junction-pressure controls act (EPANET's `pswitch`); while one changes a link, the solve is
//!    repeated;
//! 4. the result is recorded, and the next step found by the clock ([`super::times`]), cut to
//!    the time a tank fills or empties and the time a control acts; the tanks' volumes move by
//!    their net inflow over that step.

use super::control::{ControlledKind, LinkCommand, LinkMode, Rule, Trigger};
use super::error::PeriodError;
use super::pattern::Pattern;
use super::storage::StoredTank;
use super::times::{Clock, SECONDS_PER_DAY, shorten};
use super::{ControlCondition, Schedule};
use crate::network::{Link, LinkKind, Network, NodeKind};
use crate::solver::{Conditions, HydraulicState, LinkStatus, Solver, SolverOptions};
use crate::units::BAR_PER_METRE;
use crate::valves::{ControlStatus, EpanetValveKind};

/// Options of an extended-period run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    pub solver: SolverOptions,
    /// Most repeated solves at one hydraulic time for junction-pressure controls.
    pub status_rounds: usize,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { solver: SolverOptions::default(), status_rounds: 10 }
    }
}

/// The state at one hydraulic time.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Hydraulic time (s from the start).
    pub time: u64,
    /// Piezometric head per node (bar).
    pub heads: Vec<f64>,
    /// Flow per link (m³/h), positive from → to.
    pub flows: Vec<f64>,
    /// Status per link as solved (a link closed by a control, a full or empty tank, or the
    /// solver's own status logic is `Closed`).
    pub status: Vec<LinkStatus>,
    /// Demand delivered per node at this time (m³/h; less than asked under pressure-driven
    /// demand where the pressure is short; 0 for fixed-head nodes).
    pub demands: Vec<f64>,
    /// Level per tank (m above the tank's elevation), in the order of [`PeriodRun::tanks`].
    pub tank_levels: Vec<f64>,
    /// Net inflow per tank (m³/h), in the order of [`PeriodRun::tanks`].
    pub tank_inflows: Vec<f64>,
    /// Newton trials of this time's solves, all repeats together.
    pub iterations: usize,
}

/// The result of an extended-period run: one [`Snapshot`] per hydraulic time.
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodRun {
    /// Node index of each tank, in the network's order.
    pub tanks: Vec<usize>,
    pub snapshots: Vec<Snapshot>,
}

impl PeriodRun {
    /// The hydraulic times (s).
    pub fn times(&self) -> impl Iterator<Item = u64> + '_ {
        self.snapshots.iter().map(|s| s.time)
    }
}

impl Schedule {
    /// Check the schedule against `network` without running it: every id known and of the right
    /// kind, every value usable — the errors [`run`] would give before its first solve.
    pub fn check(&self, network: &Network) -> Result<(), PeriodError> {
        Plan::resolve(network, self).map(|_| ())
    }
}

/// Run `network` over the extended period of `schedule` (see the module docs).
pub fn run(network: &Network, schedule: &Schedule, options: RunOptions) -> Result<PeriodRun, PeriodError> {
    run_with(&mut Solver::with_options(network, options.solver), network, schedule, options)
}

/// [`run`] with a `solver` built for `network` beforehand, its analysis done once (as EPANET's
/// `EN_openH`) for any number of runs; each run starts cold all the same, and gives what
/// [`run`] gives with the solver's options (`options.solver` is not read).
pub fn run_with(
    solver: &mut Solver,
    network: &Network,
    schedule: &Schedule,
    options: RunOptions,
) -> Result<PeriodRun, PeriodError> {
    let plan = Plan::resolve(network, schedule)?;
    let mut demands = network.base_demands();
    let mut state = HydraulicState::cold(network);
    let mut tanks: Vec<StoredTank> =
        network.tanks().map(|(node, tank)| StoredTank::new(node, network.nodes[node].elevation, tank)).collect();
    let mut commands: Vec<LinkCommand> = network.links.iter().map(initial_command).collect();
    let (mut settings, mut statuses) = (network.initial_settings(), network.initial_statuses());
    let mut clock = Clock::new(schedule.times);
    let mut snapshots = Vec::new();
    loop {
        let now = clock.now();
        let period = clock.pattern_period();
        plan.set_demands(&mut demands, period);
        plan.set_reservoir_heads(&mut state, period);
        for t in &tanks {
            state.heads[t.node] = t.head();
        }
        plan.set_pump_speeds(&mut commands, period);
        for rule in &plan.rules {
            if rule.due(now, clock.clock_time(), &tanks) {
                let closed = state.status[rule.link] == LinkStatus::Closed;
                rule.act(&mut commands[rule.link], closed);
            }
        }
        let mut iterations = 0;
        for round in 0..=options.status_rounds {
            solve_inputs(network, &commands, &mut settings, &mut statuses);
            let conditions = Conditions { settings: &settings, statuses: Some(&statuses), demands: Some(&demands) };
            iterations += solver
                .solve_steady_with(network, &conditions, &mut state)
                .map_err(|error| PeriodError::Solve { time: now, error })?
                .iterations;
            if round == options.status_rounds {
                break;
            }
            let mut pressure_changed = false;
            for rule in &plan.rules {
                pressure_changed |= rule.switch_on_pressure(&state.heads, &mut commands[rule.link]);
            }
            if !pressure_changed {
                break;
            }
        }
        let inflows = state.open_link_inflows(network);
        for t in &mut tanks {
            t.net_inflow = inflows[t.node];
        }
        snapshots.push(Snapshot {
            time: now,
            heads: state.heads.clone(),
            flows: state.flows.clone(),
            status: state.status.clone(),
            demands: state.demands.clone(),
            tank_levels: tanks.iter().map(StoredTank::level).collect(),
            tank_inflows: tanks.iter().map(|t| t.net_inflow).collect(),
            iterations,
        });
        if clock.at_end() {
            break;
        }
        let mut step = clock.regular_step();
        for t in &tanks {
            let to_limit = t.time_to_limit(step);
            shorten(&mut step, to_limit);
        }
        for rule in &plan.rules {
            shorten(&mut step, rule.time_to_act(now, clock.clock_time(), &tanks, &commands[rule.link]));
        }
        for t in &mut tanks {
            t.advance(step);
        }
        clock.advance(step);
    }
    Ok(PeriodRun { tanks: tanks.iter().map(|t| t.node).collect(), snapshots })
}

/// A link's status and setting at the start of a run, from the network (EPANET's `inithyd`):
/// a pump runs at its speed unless closed or at speed 0; an EPANET valve with a fixed status
/// has no setting, one without works to its setting; a pipe is open unless closed.
fn initial_command(link: &Link) -> LinkCommand {
    let fixed = match link.initial_status {
        ControlStatus::Closed => Some(LinkMode::Closed),
        ControlStatus::Open => Some(LinkMode::Open),
        ControlStatus::Active => None,
    };
    let s = link.initial_setting;
    match &link.kind {
        LinkKind::Pump(_) => {
            let closed = fixed == Some(LinkMode::Closed) || s == 0.0;
            LinkCommand { mode: if closed { LinkMode::Closed } else { LinkMode::Open }, setting: Some(s) }
        }
        LinkKind::Valve(_) => match fixed {
            Some(mode) => LinkCommand { mode, setting: None },
            None => LinkCommand { mode: LinkMode::Active, setting: Some(s) },
        },
        LinkKind::Pipe(_) | LinkKind::CheckValve(_) => {
            LinkCommand { mode: fixed.unwrap_or(LinkMode::Open), setting: None }
        }
    }
}

/// What the solver takes for the links, written into `settings` and `statuses`: a pump's speed
/// or a valve's setting (the network's own where a command has none); closed where a command
/// closes the link, a valve fixed open (but a GPV, which follows its
/// curve whenever open, as in EPANET), the rest free to follow their laws.
fn solve_inputs(network: &Network, commands: &[LinkCommand], settings: &mut [f64], statuses: &mut [ControlStatus]) {
    for (k, (link, c)) in network.links.iter().zip(commands).enumerate() {
        let fixed_open = match link.kind.epanet_valve() {
            Some(v) => !matches!(v.kind, EpanetValveKind::GeneralPurpose(_)),
            None => matches!(link.kind, LinkKind::Valve(_)),
        };
        statuses[k] = match c.mode {
            LinkMode::Closed => ControlStatus::Closed,
            LinkMode::Open if fixed_open => ControlStatus::Open,
            LinkMode::Open | LinkMode::Active => ControlStatus::Active,
        };
        settings[k] = c.setting.unwrap_or(link.initial_setting);
    }
}

/// The schedule resolved against a network: indices for ids.
struct Plan<'a> {
    patterns: &'a [Pattern],
    multiplier: f64,
    /// Per node: its demand categories (base m³/h, pattern index; `None` = multiplier 1).
    demands: Vec<Vec<(f64, Option<usize>)>>,
    /// (reservoir node, base head in bar, pattern index).
    heads: Vec<(usize, f64, usize)>,
    /// (pump link, pattern index).
    speeds: Vec<(usize, usize)>,
    rules: Vec<Rule>,
}

impl<'a> Plan<'a> {
    fn resolve(network: &Network, schedule: &'a Schedule) -> Result<Self, PeriodError> {
        let pattern = |item: &str, id: &str| {
            schedule
                .patterns
                .iter()
                .position(|p| p.id == id)
                .ok_or_else(|| PeriodError::invalid(item, "pattern", format!("no pattern '{id}'")))
        };
        let node = |item: &str, id: &str| {
            network.node(id).ok_or_else(|| PeriodError::invalid(item, "node", format!("no node '{id}'")))
        };
        let link = |item: &str, id: &str| {
            network.link(id).ok_or_else(|| PeriodError::invalid(item, "link", format!("no link '{id}'")))
        };
        if !schedule.demand_multiplier.is_finite() {
            return Err(PeriodError::invalid(
                "options",
                "demand_multiplier",
                format!("must be a number, got {}", schedule.demand_multiplier),
            ));
        }
        let default = schedule.patterns.iter().position(|p| p.id == schedule.default_pattern);
        let mut demands: Vec<Vec<(f64, Option<usize>)>> = network
            .nodes
            .iter()
            .map(|n| match n.kind {
                NodeKind::Junction { .. } => vec![(n.demand(), default)],
                _ => Vec::new(),
            })
            .collect();
        let mut listed = vec![false; network.nodes.len()];
        for (k, d) in schedule.demands.iter().enumerate() {
            let item = format!("demands[{k}] (junction '{}')", d.junction);
            let i = node(&item, &d.junction)?;
            if !matches!(network.nodes[i].kind, NodeKind::Junction { .. }) {
                return Err(PeriodError::invalid(item, "junction", "demands are drawn at junctions only"));
            }
            if !d.base.is_finite() {
                return Err(PeriodError::invalid(item, "base", format!("must be a number (m³/h), got {}", d.base)));
            }
            let p = match &d.pattern {
                Some(id) => Some(pattern(&item, id)?),
                None => default,
            };
            if !std::mem::replace(&mut listed[i], true) {
                demands[i].clear();
            }
            demands[i].push((d.base, p));
        }
        let mut heads = Vec::new();
        for h in &schedule.head_patterns {
            let item = format!("reservoir '{}'", h.reservoir);
            let i = node(&item, &h.reservoir)?;
            let NodeKind::Reservoir { .. } = network.nodes[i].kind else {
                return Err(PeriodError::invalid(item, "pattern", "a head pattern needs a reservoir"));
            };
            let base = network.nodes[i].fixed_head().unwrap_or_default();
            heads.push((i, base, pattern(&item, &h.pattern)?));
        }
        let mut speeds = Vec::new();
        for s in &schedule.speed_patterns {
            let item = format!("pump '{}'", s.pump);
            let k = link(&item, &s.pump)?;
            if !matches!(network.links[k].kind, LinkKind::Pump(_)) {
                return Err(PeriodError::invalid(item, "pattern", "a speed pattern needs a pump"));
            }
            let p = pattern(&item, &s.pattern)?;
            if let Some(n) = schedule.patterns[p].multipliers().iter().find(|&&n| n < 0.0) {
                return Err(PeriodError::invalid(
                    item,
                    "pattern",
                    format!("a speed pattern holds relative speeds ≥ 0; '{}' holds {n}", s.pattern),
                ));
            }
            speeds.push((k, p));
        }
        let tanks: Vec<usize> = network.tanks().map(|(i, _)| i).collect();
        let mut rules = Vec::new();
        for (c, control) in schedule.controls.iter().enumerate().filter(|(_, c)| c.enabled) {
            let item = format!("controls[{c}] (link '{}')", control.link);
            let k = link(&item, &control.link)?;
            let kind = match network.links[k].kind {
                LinkKind::Pipe(_) => ControlledKind::Pipe,
                LinkKind::Pump(_) => ControlledKind::Pump,
                LinkKind::Valve(_) => ControlledKind::Valve,
                LinkKind::CheckValve(_) => {
                    return Err(PeriodError::invalid(
                        item,
                        "link",
                        "a check valve cannot be controlled (as in EPANET)",
                    ));
                }
            };
            if let super::ControlAction::Setting(v) = control.action
                && !(v.is_finite() && (kind == ControlledKind::Valve || v >= 0.0))
            {
                return Err(PeriodError::invalid(item, "setting", format!("must be a number ≥ 0, got {v}")));
            }
            let trigger = match &control.condition {
                ControlCondition::NodeAbove { node: id, value } | ControlCondition::NodeBelow { node: id, value } => {
                    let above = matches!(control.condition, ControlCondition::NodeAbove { .. });
                    let i = node(&item, id)?;
                    if !value.is_finite() {
                        return Err(PeriodError::invalid(item, "value", format!("must be a number, got {value}")));
                    }
                    let n = &network.nodes[i];
                    match &n.kind {
                        NodeKind::Junction { .. } => {
                            Trigger::Pressure { node: i, head: value + n.elevation * BAR_PER_METRE, above }
                        }
                        NodeKind::Tank(t) => Trigger::Level {
                            tank: tanks.iter().position(|&j| j == i).unwrap_or_default(),
                            level: *value,
                            volume: t.volume(*value),
                            above,
                        },
                        _ => {
                            return Err(PeriodError::invalid(
                                item,
                                "node",
                                format!(
                                    "'{id}' is neither a tank nor a junction: controls watch a tank's level or a junction's pressure"
                                ),
                            ));
                        }
                    }
                }
                ControlCondition::AtTime(t) => Trigger::Time(*t),
                ControlCondition::AtClockTime(t) if *t < SECONDS_PER_DAY => Trigger::ClockTime(*t),
                ControlCondition::AtClockTime(t) => {
                    return Err(PeriodError::invalid(
                        item,
                        "clocktime",
                        format!("must be within a day (< 86400 s), got {t}"),
                    ));
                }
            };
            rules.push(Rule { link: k, kind, target: kind.command(control.action), trigger });
        }
        Ok(Plan { patterns: &schedule.patterns, multiplier: schedule.demand_multiplier, demands, heads, speeds, rules })
    }

    fn factor(&self, pattern: Option<usize>, period: u64) -> f64 {
        pattern.map_or(1.0, |p| self.patterns[p].multiplier(period))
    }

    /// Every junction's demand (m³/h) at pattern period `period`, into `demands` (per node).
    fn set_demands(&self, demands: &mut [f64], period: u64) {
        for (demand, categories) in demands.iter_mut().zip(&self.demands) {
            if !categories.is_empty() {
                *demand = categories.iter().map(|&(base, p)| base * self.factor(p, period) * self.multiplier).sum();
            }
        }
    }

    /// Reservoir heads that follow patterns, at `period`.
    fn set_reservoir_heads(&self, state: &mut HydraulicState, period: u64) {
        for &(node, base, p) in &self.heads {
            state.heads[node] = base * self.patterns[p].multiplier(period);
        }
    }

    /// Pump speeds that follow patterns, at `period` (EPANET's `setlinksetting`: a speed > 0
    /// opens a closed pump, 0 closes it).
    fn set_pump_speeds(&self, commands: &mut [LinkCommand], period: u64) {
        for &(link, p) in &self.speeds {
            let speed = self.patterns[p].multiplier(period);
            let c = &mut commands[link];
            c.setting = Some(speed);
            if speed > 0.0 && c.mode == LinkMode::Closed {
                c.mode = LinkMode::Open;
            } else if speed == 0.0 && c.mode != LinkMode::Closed {
                c.mode = LinkMode::Closed;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::Pipe;
    use crate::components::Pump;
    use crate::curve::Curve;
    use crate::friction::{Conduit, Roughness};
    use crate::network::{LinkDef, Node};
    use crate::period::{Control, ControlAction, DemandCategory, HeadPattern, Pattern, SpeedPattern, Times};
    use crate::pump_curve::{Efficiency, PumpHead};
    use crate::tank::Tank;
    use proptest::prelude::*;

    /// A tank of cross-section `area` (m²) at elevation 0, levels 0 … 10 m, starting at `level`.
    fn tank(id: &str, area: f64, level: f64) -> Node {
        let diameter = (4.0 * area / std::f64::consts::PI).sqrt();
        let tank = Tank {
            initial_level: level,
            min_level: 0.0,
            max_level: 10.0,
            diameter,
            min_volume: 0.0,
            volume_curve: None,
            overflow: false,
        };
        Node { id: id.into(), elevation: 0.0, kind: NodeKind::Tank(tank) }
    }

    fn junction(id: &str, demand: f64) -> Node {
        Node { id: id.into(), elevation: 0.0, kind: NodeKind::Junction { demand, emitter: 0.0 } }
    }

    /// A reservoir of head `head` (m).
    fn reservoir(id: &str, head: f64) -> Node {
        Node { id: id.into(), elevation: head, kind: NodeKind::Reservoir { pressure: 0.0 } }
    }

    /// A quadratic resistance l Q|Q| with l = `resistance` (bar/(m³/h)²).
    fn pipe(id: &str, from: &str, to: &str, resistance: f64) -> LinkDef {
        LinkDef {
            id: id.into(),
            from: from.into(),
            to: to.into(),
            kind: LinkKind::Pipe(Pipe::lumped(resistance, 2.0, 0.0)),
            initial_setting: 1.0,
            initial_status: ControlStatus::Active,
        }
    }

    fn hours(duration: u64, step: u64) -> Times {
        Times { duration: duration * 3600, hydraulic_step: step, ..Times::default() }
    }

    #[test]
    fn a_constant_inflow_raises_a_tank_by_q_dt_over_a() {
        // 36 m³/h enter at J (a negative demand) and can only go into T (A = 30 m²).
        let net =
            Network::new("fill", vec![junction("J", -36.0), tank("T", 30.0, 2.0)], vec![pipe("p", "J", "T", 1e-3)])
                .unwrap();
        let schedule = Schedule { times: hours(4, 3600), ..Schedule::default() };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        assert_eq!(out.times().collect::<Vec<_>>(), vec![0, 3600, 7200, 10_800, 14_400]);
        for (k, s) in out.snapshots.iter().enumerate() {
            assert!((s.tank_levels[0] - (2.0 + 36.0 * k as f64 / 30.0)).abs() < 1e-9, "{k}: {}", s.tank_levels[0]);
            assert!((s.tank_inflows[0] - 36.0).abs() < 1e-9);
            let head = s.heads[net.node("T").unwrap()] / BAR_PER_METRE;
            assert!((head - s.tank_levels[0]).abs() < 1e-9);
        }
    }

    #[test]
    fn a_closed_links_leak_neither_fills_nor_drains_a_tank() {
        // R (50 m) → open p1 → J → closed p2 → T (at 2 m). With EPANET's closed-link conductance
        // p2 leaks c ΔH (48 m: 1.6e-4 m³/h) into T; EPANET does not count it in T's inflow.
        let mut closed = pipe("p2", "J", "T", 1e-3);
        closed.initial_status = ControlStatus::Closed;
        let mut net = Network::new(
            "leak",
            vec![reservoir("R", 50.0), junction("J", 0.0), tank("T", 30.0, 2.0)],
            vec![pipe("p1", "R", "J", 1e-3), closed],
        )
        .unwrap();
        net.options.closed_link_conductance = crate::coefficients::epanet_closed_conductance();
        let out = run(&net, &Schedule { times: hours(2, 3600), ..Schedule::default() }, RunOptions::default()).unwrap();
        for s in &out.snapshots {
            let leak = s.flows[net.link("p2").unwrap()];
            assert!((leak - 1.6e-4).abs() < 1e-5, "{leak}");
            assert_eq!((s.tank_inflows[0], s.tank_levels[0]), (0.0, 2.0));
        }
    }

    #[test]
    fn a_tank_with_a_volume_curve_rises_along_its_curve() {
        // 100 m³/h into a tank of 50 m² up to 2 m and 100 m² above (V = 0, 100, 900 m³ at
        // 0, 2, 10 m), from 1 m: after 1 h V = 150 m³, the level 2 + 50/100 = 2.5 m.
        let mut t = tank("T", 1.0, 1.0);
        if let NodeKind::Tank(tank) = &mut t.kind {
            tank.volume_curve = Some(Curve { id: "v".into(), points: vec![(0.0, 0.0), (2.0, 100.0), (10.0, 900.0)] });
        }
        let net = Network::new("curve", vec![junction("J", -100.0), t], vec![pipe("p", "J", "T", 1e-3)]).unwrap();
        let out = run(&net, &Schedule { times: hours(1, 3600), ..Schedule::default() }, RunOptions::default()).unwrap();
        assert!((out.snapshots[1].tank_levels[0] - 2.5).abs() < 1e-9, "{}", out.snapshots[1].tank_levels[0]);
    }

    #[test]
    fn a_tank_that_may_overflow_spills_when_full() {
        let mut nodes = filling_tank().nodes;
        if let NodeKind::Tank(tank) = &mut nodes[2].kind {
            tank.overflow = true;
        }
        let net = Network::new("overflow", nodes, filling_tank().link_defs()).unwrap();
        let out =
            run(&net, &Schedule { times: hours(24, 3600), ..Schedule::default() }, RunOptions::default()).unwrap();
        let last = out.snapshots.last().unwrap();
        // Full, and still taking the inflow, which spills.
        assert_eq!(last.tank_levels[0], 10.0);
        assert!(last.flows[net.link("p").unwrap()] > 40.0, "{}", last.flows[1]);
    }

    #[test]
    fn a_pattern_switches_a_demand_at_exactly_one_hour() {
        let net =
            Network::new("pattern", vec![reservoir("R", 50.0), junction("J", 10.0)], vec![pipe("p", "R", "J", 1e-3)])
                .unwrap();
        let schedule = Schedule {
            // A 40-min hydraulic step: the clock must stop at 1 h for the pattern.
            times: Times { duration: 7200, hydraulic_step: 2400, ..Times::default() },
            patterns: vec![Pattern::new("1", vec![1.0, 2.0]).unwrap()],
            ..Schedule::default()
        };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let times: Vec<u64> = out.times().collect();
        assert_eq!(times, vec![0, 2400, 3600, 6000, 7200]);
        let flows: Vec<f64> = out.snapshots.iter().map(|s| s.flows[0]).collect();
        for (t, q) in times.iter().zip(&flows) {
            let expected = if (t / 3600) % 2 == 0 { 10.0 } else { 20.0 };
            assert!((q - expected).abs() < 1e-6, "t = {t}: {q}");
        }
    }

    #[test]
    fn demand_categories_patterns_and_the_multiplier_combine() {
        let net = Network::new(
            "categories",
            vec![reservoir("R", 50.0), junction("J", 99.0)],
            vec![pipe("p", "R", "J", 1e-3)],
        )
        .unwrap();
        let schedule = Schedule {
            times: hours(1, 3600),
            patterns: vec![Pattern::new("day", vec![0.5, 1.5]).unwrap(), Pattern::new("1", vec![2.0, 3.0]).unwrap()],
            demand_multiplier: 1.1,
            demands: vec![
                DemandCategory { junction: "J".into(), base: 4.0, pattern: Some("day".into()) },
                DemandCategory { junction: "J".into(), base: 1.0, pattern: None },
            ],
            ..Schedule::default()
        };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let j = net.node("J").unwrap();
        // The categories replace the network's 99 m³/h; no pattern → the default, "1".
        assert!((out.snapshots[0].demands[j] - 1.1 * (4.0 * 0.5 + 2.0)).abs() < 1e-12);
        assert!((out.snapshots[1].demands[j] - 1.1 * (4.0 * 1.5 + 3.0)).abs() < 1e-12);
    }

    /// R (60 m) → a → J → p → T (A = 50 m², from 2 m): the tank fills through p.
    fn filling_tank() -> Network {
        Network::new(
            "control",
            vec![reservoir("R", 60.0), junction("J", 0.0), tank("T", 50.0, 2.0)],
            vec![pipe("a", "R", "J", 1e-3), pipe("p", "J", "T", 1e-3)],
        )
        .unwrap()
    }

    #[test]
    fn a_level_control_acts_when_the_level_crosses_and_shortens_the_step() {
        let net = filling_tank();
        let control = Control {
            link: "p".into(),
            action: ControlAction::Closed,
            condition: ControlCondition::NodeAbove { node: "T".into(), value: 5.0 },
            enabled: true,
        };
        let schedule = Schedule { times: hours(12, 3600), controls: vec![control], ..Schedule::default() };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let p = net.link("p").unwrap();
        let closing = out.snapshots.iter().position(|s| s.status[p] == LinkStatus::Closed).expect("p closes");
        let (before, at) = (&out.snapshots[closing - 1], &out.snapshots[closing]);
        // The step before the crossing is cut to the time the present inflow takes to 5 m:
        // round((V(5) − V) / q).
        let expected = ((5.0 - before.tank_levels[0]) * 50.0 / (before.tank_inflows[0] / 3600.0)).round() as u64;
        assert_eq!(at.time - before.time, expected);
        assert_ne!(at.time % 3600, 0);
        let one_second = before.tank_inflows[0] / 3600.0 / 50.0;
        assert!((at.tank_levels[0] - 5.0).abs() <= one_second, "{}", at.tank_levels[0]);
        // Closed, the tank stays where it is.
        assert_eq!(at.flows[p], 0.0);
        let last = out.snapshots.last().unwrap();
        assert_eq!(last.tank_levels[0], at.tank_levels[0]);
        assert_eq!(last.time, 12 * 3600);
    }

    #[test]
    fn a_full_tank_takes_no_more_inflow() {
        let net = filling_tank();
        let out =
            run(&net, &Schedule { times: hours(24, 3600), ..Schedule::default() }, RunOptions::default()).unwrap();
        let p = net.link("p").unwrap();
        let full = out.snapshots.iter().position(|s| s.tank_levels[0] >= 10.0).expect("the tank fills");
        // The step is cut to the time it fills; from then on the solver keeps p closed.
        assert_ne!(out.snapshots[full].time % 3600, 0);
        for s in &out.snapshots[full..] {
            assert_eq!(s.tank_levels[0], 10.0);
            assert_eq!(s.status[p], LinkStatus::Closed);
            assert_eq!(s.flows[p], 0.0);
        }
    }

    #[test]
    fn tank_volume_over_a_day_balances_its_net_inflow() {
        // The tank fills at night and drains by day through the demand at J.
        let area = 800.0;
        let net = Network::new(
            "day",
            vec![reservoir("R", 12.0), junction("J", 20.0), tank("T", area, 5.0)],
            vec![pipe("a", "R", "J", 2e-3), pipe("p", "J", "T", 1e-3)],
        )
        .unwrap();
        let day = [0.2, 0.2, 0.3, 0.5, 0.8, 1.2, 1.6, 1.8, 1.6, 1.4, 1.3, 1.2];
        let schedule = Schedule {
            times: Times { duration: 86_400, hydraulic_step: 1800, pattern_step: 7200, ..Times::default() },
            patterns: vec![Pattern::new("1", day.to_vec()).unwrap()],
            ..Schedule::default()
        };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let t = net.node("T").unwrap();
        let mut integral = 0.0;
        let mut throughput = 0.0;
        for w in out.snapshots.windows(2) {
            // The net inflow from the recorded flows, held over the step.
            let q: f64 = net
                .links
                .iter()
                .zip(&w[0].flows)
                .map(|(l, &f)| {
                    if l.to == t {
                        f
                    } else if l.from == t {
                        -f
                    } else {
                        0.0
                    }
                })
                .sum();
            let dt = (w[1].time - w[0].time) as f64 / 3600.0;
            integral += q * dt;
            throughput += q.abs() * dt;
        }
        let first = out.snapshots.first().unwrap().tank_levels[0];
        let last = out.snapshots.last().unwrap().tank_levels[0];
        let change = (last - first) * area;
        assert!(throughput > 100.0, "the tank moves: {throughput} m³");
        assert!(out.snapshots.iter().all(|s| s.tank_levels[0] > 0.0 && s.tank_levels[0] < 10.0));
        assert!((change - integral).abs() <= 1e-9 * throughput, "ΔV = {change}, ∫q dt = {integral}");
    }

    #[test]
    fn time_controls_act_at_their_time() {
        let net = filling_tank();
        let close = |condition| Control { link: "a".into(), action: ControlAction::Closed, condition, enabled: true };
        let open = Control {
            action: ControlAction::Open,
            condition: ControlCondition::AtClockTime(9 * 3600),
            ..close(ControlCondition::AtTime(0))
        };
        let schedule = Schedule {
            times: Times { duration: 6 * 3600, start_clock_time: 6 * 3600, ..Times::default() },
            controls: vec![close(ControlCondition::AtTime(5400)), open],
            ..Schedule::default()
        };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let a = net.link("a").unwrap();
        let times: Vec<u64> = out.times().collect();
        assert_eq!(times, vec![0, 3600, 5400, 7200, 10_800, 14_400, 18_000, 21_600]);
        let closed: Vec<bool> = out.snapshots.iter().map(|s| s.status[a] == LinkStatus::Closed).collect();
        // Closed at 1.5 h, open again at 09:00 (3 h in).
        assert_eq!(closed, vec![false, false, true, true, false, false, false, false]);
    }

    #[test]
    fn a_pressure_control_switches_a_pipe_within_the_solve() {
        let net = filling_tank();
        // p closes once J's pressure exceeds 2.5 bar: with p open J sits halfway between R
        // (60 m) and T (2 m), at 31 m = 3.03 bar.
        let control = Control {
            link: "p".into(),
            action: ControlAction::Closed,
            condition: ControlCondition::NodeAbove { node: "J".into(), value: 2.5 },
            enabled: true,
        };
        let schedule = Schedule { controls: vec![control], ..Schedule::default() };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let s = &out.snapshots[0];
        assert_eq!(s.status[net.link("p").unwrap()], LinkStatus::Closed);
        assert!((s.heads[net.node("J").unwrap()] - 60.0 * BAR_PER_METRE).abs() < 1e-6);
    }

    /// Pump "pump" from R to J on a 1-point curve (`flow` m³/h at `head_m` m), 75 % efficient.
    fn one_point_pump(curve: &str, flow: f64, head_m: f64) -> LinkDef {
        let head = PumpHead::Curve(Curve { id: curve.into(), points: vec![(flow, head_m * BAR_PER_METRE)] });
        let rated = head.rated_power(&Efficiency::Constant(75.0));
        LinkDef {
            id: "pump".into(),
            from: "R".into(),
            to: "J".into(),
            kind: LinkKind::Pump(Pump::epanet(head, Efficiency::Constant(75.0), rated)),
            initial_setting: 1.0,
            initial_status: ControlStatus::Active,
        }
    }

    /// R (0 m) → pump (1-point curve 50 m³/h at 40 m) → J (demand 30 m³/h × pattern) → T
    /// (A = 40 m², 0 … 10 m, from 4 m, at elevation 20 m).
    fn pumped_tank() -> Network {
        let pump = one_point_pump("c", 50.0, 40.0);
        let mut t = tank("T", 40.0, 4.0);
        t.elevation = 20.0;
        Network::new("pumped", vec![reservoir("R", 0.0), junction("J", 30.0), t], vec![pump, pipe("p", "J", "T", 1e-3)])
            .unwrap()
    }

    #[test]
    fn level_controls_cycle_a_pump_between_two_levels() {
        let net = pumped_tank();
        let at = |action, condition| Control { link: "pump".into(), action, condition, enabled: true };
        let schedule = Schedule {
            times: hours(48, 3600),
            controls: vec![
                at(ControlAction::Open, ControlCondition::NodeBelow { node: "T".into(), value: 3.0 }),
                at(ControlAction::Closed, ControlCondition::NodeAbove { node: "T".into(), value: 8.0 }),
            ],
            ..Schedule::default()
        };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let pump = net.link("pump").unwrap();
        let running: Vec<bool> = out.snapshots.iter().map(|s| s.status[pump] != LinkStatus::Closed).collect();
        let switches = running.windows(2).filter(|w| w[0] != w[1]).count();
        assert!(switches >= 4, "the pump cycles: {running:?}");
        for (s, w) in out.snapshots.iter().zip(running.windows(2)) {
            // One second of the tank's fastest flow is well below 1 mm here.
            assert!((2.999..=8.001).contains(&s.tank_levels[0]), "{} s: {}", s.time, s.tank_levels[0]);
            if w[0] != w[1] {
                // A switch happens only at a control level, never in between.
                let next = &out.snapshots[out.snapshots.iter().position(|x| x.time == s.time).unwrap() + 1];
                let y = next.tank_levels[0];
                assert!((y - 3.0).abs() < 1e-3 || (y - 8.0).abs() < 1e-3, "switch at {} s, level {y}", next.time);
            }
        }
    }

    #[test]
    fn reservoir_heads_and_pump_speeds_follow_their_patterns() {
        let net = pumped_tank();
        let schedule = Schedule {
            times: hours(2, 3600),
            patterns: vec![Pattern::new("speed", vec![1.0, 0.0, 0.8]).unwrap()],
            speed_patterns: vec![SpeedPattern { pump: "pump".into(), pattern: "speed".into() }],
            ..Schedule::default()
        };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let pump = net.link("pump").unwrap();
        let q: Vec<f64> = out.snapshots.iter().map(|s| s.flows[pump]).collect();
        assert!(q[0] > 0.0 && q[2] > 0.0 && q[2] < q[0], "{q:?}");
        assert_eq!(out.snapshots[1].status[pump], LinkStatus::Closed);
        assert_eq!(q[1], 0.0);

        let net = filling_tank();
        let schedule = Schedule {
            times: hours(1, 3600),
            patterns: vec![Pattern::new("level", vec![1.0, 0.5]).unwrap()],
            head_patterns: vec![HeadPattern { reservoir: "R".into(), pattern: "level".into() }],
            ..Schedule::default()
        };
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let r = net.node("R").unwrap();
        assert!((out.snapshots[1].heads[r] - 30.0 * BAR_PER_METRE).abs() < 1e-12);
    }

    /// EPANET 2.3.5 (`owa-epanet`, `EN_runH`/`EN_nextH`) on this network, written as an `.inp`
    /// in CMH and H-W units (R 50 m; pump R→J, 1-point curve 60 m³/h at 45 m; J at 50 m,
    /// 30 m³/h × pattern P = 0.5 1.0 1.5 1.2 0.8 0.3 per 2 h; pipe J→T 1000 m, 200 mm, C = 100;
    /// tank T at 80 m, 5 m in 1 … 9 m, D = 8 m; `LINK pump CLOSED IF NODE T ABOVE 8`,
    /// `LINK pump OPEN IF NODE T BELOW 2`; 24 h, 1-h hydraulic step): each hydraulic time,
    /// the tank level (m), J's head (m) and the pump's flow (m³/h).
    const EPANET_SMALL: [(u64, f64, f64, f64); 28] = [
        (0, 5.000000000, 87.588353075, 73.340191974),
        (3600, 6.160648616, 88.611557173, 71.646463344),
        (7200, 7.287601358, 88.668219588, 71.551494841),
        (10302, 7.999894642, 87.244658045, 0.0),
        (10800, 7.917332148, 87.162095564, 0.0),
        (14400, 7.320494846, 85.720189582, 0.0),
        (18000, 6.425240226, 84.824935159, 0.0),
        (21600, 5.529985666, 84.471400191, 0.0),
        (25200, 4.813781578, 83.755196234, 0.0),
        (28800, 4.097577537, 83.597996312, 0.0),
        (32400, 3.620107438, 83.120526275, 0.0),
        (36000, 3.142637371, 83.061407057, 0.0),
        (39600, 2.963584723, 82.882354419, 0.0),
        (43200, 2.784532086, 82.575324236, 0.0),
        (46800, 2.486112505, 82.276904680, 0.0),
        (50400, 2.187692942, 81.432457252, 0.0),
        (51532, 2.000020889, 83.885555802, 79.167245866),
        (54000, 2.670602192, 84.491091181, 78.243995800),
        (57600, 3.630392091, 84.539984557, 78.168973882),
        (61200, 4.290272053, 85.152410343, 77.223097929),
        (64800, 4.931334291, 86.193559880, 75.587908516),
        (68400, 5.718915711, 86.913936790, 74.435490814),
        (72000, 6.483570364, 88.298781390, 72.168421859),
        (75600, 7.441856758, 89.157675070, 70.725864884),
        (77762, 8.000125666, 87.500543938, 0.0),
        (79200, 7.809402784, 87.728172210, 0.0),
        (82800, 7.630349826, 87.549119261, 0.0),
        (86400, 7.451296878, 87.242088625, 0.0),
    ];

    /// EPANET 2.3.5 on [`EPANET_SMALL`]'s network with `PATTERN START 0:30`, `START CLOCKTIME
    /// 11 PM`, and two more controls, `LINK p CLOSED AT CLOCKTIME 1:15 AM` and `LINK p OPEN AT
    /// TIME 5.5`: (time, tank level m, J's demand m³/h, pump flow m³/h, p open). The pattern
    /// period turns at 1:30, 3:30, …, where EPANET's step does not stop (see `times`).
    const EPANET_SMALL_CLOCK: [(u64, f64, f64, f64, bool); 30] = [
        (0, 5.000000000, 15.0, 73.340191974, true),
        (3600, 6.160648616, 15.0, 71.646463344, true),
        (7200, 7.287601358, 30.0, 71.551494841, true),
        (8100, 7.494262853, 30.0, 30.000062729, false),
        (10800, 7.494262853, 30.0, 30.000062729, false),
        (14400, 7.494262853, 45.0, 45.000047051, false),
        (18000, 7.494262853, 45.0, 45.000047051, false),
        (19800, 7.494262853, 36.0, 71.765987300, true),
        (21600, 7.850035968, 36.0, 71.218284776, true),
        (22371, 8.000091835, 36.0, 0.0, true),
        (25200, 7.437274660, 36.0, 0.0, true),
        (28800, 6.721070445, 24.0, 0.0, true),
        (32400, 6.243600172, 24.0, 0.0, true),
        (36000, 5.766129930, 9.0, 0.0, true),
        (39600, 5.587077107, 9.0, 0.0, true),
        (43200, 5.408024296, 15.0, 0.0, true),
        (46800, 5.109604540, 15.0, 0.0, true),
        (50400, 4.811184803, 30.0, 0.0, true),
        (54000, 4.214347708, 30.0, 0.0, true),
        (57600, 3.617510653, 45.0, 0.0, true),
        (61200, 2.722256280, 45.0, 0.0, true),
        (64104, 2.000084466, 36.0, 79.723436671, true),
        (64800, 2.168256561, 36.0, 79.492279247, true),
        (68400, 3.033513462, 36.0, 78.291631445, true),
        (72000, 3.874884083, 24.0, 75.952995876, true),
        (75600, 4.908462663, 24.0, 74.477153317, true),
        (79200, 5.912680102, 9.0, 71.273769084, true),
        (82800, 7.151585245, 9.0, 69.430266230, true),
        (85341, 8.000158962, 15.0, 0.0, true),
        (86400, 7.912373766, 15.0, 0.0, true),
    ];

    /// The network and schedule of [`EPANET_SMALL`].
    fn epanet_small() -> (Network, Schedule) {
        let pump = one_point_pump("c1", 60.0, 45.0);
        let conduit =
            Conduit { length: 1000.0, diameter: 0.2, roughness: Roughness::HazenWilliams(100.0), minor_loss: 0.0 };
        let p = LinkDef { kind: LinkKind::Pipe(Pipe::conduit(conduit)), ..pipe("p", "J", "T", 1.0) };
        let t = Tank {
            initial_level: 5.0,
            min_level: 1.0,
            max_level: 9.0,
            diameter: 8.0,
            min_volume: 0.0,
            volume_curve: None,
            overflow: false,
        };
        let nodes = vec![
            Node { id: "J".into(), elevation: 50.0, kind: NodeKind::Junction { demand: 30.0, emitter: 0.0 } },
            reservoir("R", 50.0),
            Node { id: "T".into(), elevation: 80.0, kind: NodeKind::Tank(t) },
        ];
        let net = Network::new("small", nodes, vec![p, pump]).unwrap();
        let at = |action, condition| Control { link: "pump".into(), action, condition, enabled: true };
        let schedule = Schedule {
            times: Times { duration: 86_400, pattern_step: 7200, ..Times::default() },
            patterns: vec![Pattern::new("P", vec![0.5, 1.0, 1.5, 1.2, 0.8, 0.3]).unwrap()],
            demands: vec![DemandCategory { junction: "J".into(), base: 30.0, pattern: Some("P".into()) }],
            controls: vec![
                at(ControlAction::Closed, ControlCondition::NodeAbove { node: "T".into(), value: 8.0 }),
                at(ControlAction::Open, ControlCondition::NodeBelow { node: "T".into(), value: 2.0 }),
            ],
            ..Schedule::default()
        };
        (net, schedule)
    }

    /// Whether `ours` is within 1e-3 of `theirs`, relative, or of `floor` where |theirs| is
    /// smaller (the agreement).
    fn agrees(ours: f64, theirs: f64, floor: f64) -> bool {
        (ours - theirs).abs() <= 1e-3 * theirs.abs().max(floor)
    }

    #[test]
    fn agrees_with_epanet_on_a_pumped_tank_with_level_controls() {
        let (net, schedule) = epanet_small();
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        // The same hydraulic times, but for a crossing: EPANET rounds the time to a control level
        // to the second, and its flows are converged to its ACCURACY (1e-3) only, so a time
        // that falls near half a second may round the other way (10 303 s here against
        // EPANET's 10 302 s).
        assert_eq!(out.snapshots.len(), EPANET_SMALL.len());
        let (j, pump) = (net.node("J").unwrap(), net.link("pump").unwrap());
        for (s, &(time, level, head, flow)) in out.snapshots.iter().zip(&EPANET_SMALL) {
            assert!(s.time.abs_diff(time) <= 3, "{} s against EPANET's {time} s", s.time);
            assert!(agrees(s.tank_levels[0], level, 1.0), "{time} s: level {} vs EPANET {level}", s.tank_levels[0]);
            let h = s.heads[j] / BAR_PER_METRE;
            assert!(agrees(h, head, 1.0), "{time} s: head {h} vs EPANET {head}");
            assert!(agrees(s.flows[pump], flow, 80.0), "{time} s: pump flow {} vs EPANET {flow}", s.flows[pump]);
        }
    }

    #[test]
    fn agrees_with_epanet_on_pattern_start_clock_time_and_time_controls() {
        let (net, mut schedule) = epanet_small();
        schedule.times.pattern_start = 1800;
        schedule.times.start_clock_time = 23 * 3600;
        let at = |action, condition| Control { link: "p".into(), action, condition, enabled: true };
        schedule.controls.push(at(ControlAction::Closed, ControlCondition::AtClockTime(3600 + 900)));
        schedule.controls.push(at(ControlAction::Open, ControlCondition::AtTime(19_800)));
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        assert_eq!(out.snapshots.len(), EPANET_SMALL_CLOCK.len());
        let (j, pump, p) = (net.node("J").unwrap(), net.link("pump").unwrap(), net.link("p").unwrap());
        for (s, &(time, level, demand, flow, open)) in out.snapshots.iter().zip(&EPANET_SMALL_CLOCK) {
            assert!(s.time.abs_diff(time) <= 3, "{} s against EPANET's {time} s", s.time);
            assert!(agrees(s.tank_levels[0], level, 1.0), "{time} s: level {} vs EPANET {level}", s.tank_levels[0]);
            assert!(agrees(s.demands[j], demand, 1.0), "{time} s: demand {} vs EPANET {demand}", s.demands[j]);
            assert!(agrees(s.flows[pump], flow, 80.0), "{time} s: pump flow {} vs EPANET {flow}", s.flows[pump]);
            assert_eq!(s.status[p] != LinkStatus::Closed, open, "{time} s");
        }
    }

    /// EPANET 2.3.5 (ACCURACY 1e-5) on [`EPANET_SMALL`]'s network with junction-pressure
    /// controls instead of the level ones, `LINK pump CLOSED IF NODE J ABOVE 38.3` and
    /// `LINK pump OPEN IF NODE J BELOW 33.5` (m): (time, tank level m, J's pressure m, pump
    /// flow m³/h). Pressure controls act within the solve at each hydraulic time and do not cut
    /// the step.
    const EPANET_SMALL_PRESSURE: [(u64, f64, f64, f64); 25] = [
        (0, 5.000000000, 37.588353100, 73.340187137),
        (3600, 6.160648520, 35.951440378, 0.0),
        (7200, 5.862228714, 35.106992450, 0.0),
        (10800, 5.265391549, 34.510155379, 0.0),
        (14400, 4.668554424, 35.503741230, 76.675209314),
        (18000, 5.298716695, 36.089431246, 75.753037446),
        (21600, 5.910532823, 37.089295730, 74.152250494),
        (25200, 6.669552553, 37.784286883, 73.018895986),
        (28800, 7.406024768, 36.906443116, 0.0),
        (32400, 6.928554449, 36.428972859, 0.0),
        (36000, 6.451084162, 36.369853663, 0.0),
        (39600, 6.272031293, 36.190800804, 0.0),
        (43200, 6.092978437, 35.883770301, 0.0),
        (46800, 5.794558635, 35.585350524, 0.0),
        (50400, 5.496138853, 34.740902646, 0.0),
        (54000, 4.899301712, 34.144065599, 0.0),
        (57600, 4.302464611, 35.163731318, 77.205503639),
        (61200, 4.943176820, 35.758916425, 76.274805258),
        (64800, 5.565373255, 36.773448575, 74.661631562),
        (68400, 6.334526863, 37.477448475, 73.521425661),
        (72000, 7.080996652, 36.581415042, 0.0),
        (75600, 6.603526355, 36.103944807, 0.0),
        (79200, 6.126056090, 36.044825609, 0.0),
        (82800, 5.947003243, 35.865772772, 0.0),
        (86400, 5.767950408, 35.558742300, 0.0),
    ];

    #[test]
    fn agrees_with_epanet_on_junction_pressure_controls() {
        let (net, mut schedule) = epanet_small();
        let at = |action, condition| Control { link: "pump".into(), action, condition, enabled: true };
        // Pressures in bar: m of water × ρ g.
        schedule.controls = vec![
            at(ControlAction::Closed, ControlCondition::NodeAbove { node: "J".into(), value: 38.3 * BAR_PER_METRE }),
            at(ControlAction::Open, ControlCondition::NodeBelow { node: "J".into(), value: 33.5 * BAR_PER_METRE }),
        ];
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        let times: Vec<u64> = out.times().collect();
        assert_eq!(times, EPANET_SMALL_PRESSURE.iter().map(|r| r.0).collect::<Vec<_>>());
        let (j, pump) = (net.node("J").unwrap(), net.link("pump").unwrap());
        for (s, &(time, level, pressure, flow)) in out.snapshots.iter().zip(&EPANET_SMALL_PRESSURE) {
            let p = net.nodes[j].pressure(s.heads[j]) / BAR_PER_METRE;
            assert!(agrees(s.tank_levels[0], level, 1.0), "{time} s: level {} vs EPANET {level}", s.tank_levels[0]);
            assert!(agrees(p, pressure, 1.0), "{time} s: pressure {p} vs EPANET {pressure}");
            assert!(agrees(s.flows[pump], flow, 80.0), "{time} s: pump flow {} vs EPANET {flow}", s.flows[pump]);
        }
    }

    /// EPANET 2.3.5 (ACCURACY 1e-5) on [`EPANET_SMALL`]'s network with a reservoir head
    /// pattern RP = 1.0 1.04 0.96, a pump speed pattern SP = 1.0 0.9 0 1.1 0.95 (per 2 h) and a
    /// tank volume curve VC = (0 m, 0 m³), (4, 150), (10, 600): (time, tank level m, pump flow
    /// m³/h). Each pattern period reopens the pump (EPANET's `setlinksetting`) until the level
    /// control closes it again.
    const EPANET_SMALL_PATTERNS: [(u64, f64, f64); N_PATTERNS] = [
        (0, 5.000000000, 73.340187137),
        (3600, 5.777874104, 72.209470277),
        (7200, 6.540671888, 56.807361828),
        (10800, 6.898105650, 56.109770239),
        (14400, 7.246238132, 0.000000000),
        (18000, 6.646232641, 0.000000000),
        (21600, 6.046227177, 90.675307366),
        (25200, 6.775235907, 89.796116316),
        (28800, 7.492522016, 64.510809263),
        (32182, 7.999960636, 0.000000000),
        (32400, 7.980582639, 63.688976597),
        (32532, 7.999986262, 0.000000000),
        (36000, 7.691716112, 65.488865979),
        (37473, 7.999896216, 0.000000000),
        (39600, 7.928994714, 65.108532892),
        (39942, 8.000065974, 0.000000000),
        (43200, 7.891463673, 48.458353615),
        (44076, 8.000018132, 0.000000000),
        (46800, 7.848682562, 48.552286892),
        (48018, 8.000041618, 0.000000000),
        (50400, 7.867706329, 0.000000000),
        (54000, 7.467702222, 0.000000000),
        (57600, 7.067698132, 87.741631245),
        (61200, 7.637590170, 87.020943009),
        (63529, 8.000062015, 0.000000000),
        (64800, 7.788226731, 61.578488841),
        (67035, 7.999961123, 0.000000000),
        (68400, 7.817959341, 61.524780935),
        (70326, 8.000037269, 0.000000000),
        (72000, 7.776835085, 73.213582384),
        (73224, 7.999938076, 0.000000000),
        (75600, 7.788735689, 73.196110088),
        (76759, 7.999915889, 0.000000000),
        (79200, 7.782935659, 43.389968542),
        (80904, 7.999975950, 0.000000000),
        (82800, 7.936774611, 43.016723950),
        (83302, 8.000020922, 0.000000000),
        (86400, 7.896752067, 0.000000000),
    ];
    const N_PATTERNS: usize = 38;

    #[test]
    fn agrees_with_epanet_on_head_and_speed_patterns_and_a_volume_curve() {
        let (small, mut schedule) = epanet_small();
        let mut nodes = small.nodes.clone();
        if let NodeKind::Tank(tank) = &mut nodes[small.node("T").unwrap()].kind {
            tank.volume_curve = Some(Curve { id: "VC".into(), points: vec![(0.0, 0.0), (4.0, 150.0), (10.0, 600.0)] });
        }
        let net = Network::new("patterns", nodes, small.link_defs()).unwrap();
        schedule.patterns.push(Pattern::new("RP", vec![1.0, 1.04, 0.96]).unwrap());
        schedule.patterns.push(Pattern::new("SP", vec![1.0, 0.9, 0.0, 1.1, 0.95]).unwrap());
        schedule.head_patterns = vec![HeadPattern { reservoir: "R".into(), pattern: "RP".into() }];
        schedule.speed_patterns = vec![SpeedPattern { pump: "pump".into(), pattern: "SP".into() }];
        let out = run(&net, &schedule, RunOptions::default()).unwrap();
        assert_eq!(out.snapshots.len(), EPANET_SMALL_PATTERNS.len());
        let pump = net.link("pump").unwrap();
        for (s, &(time, level, flow)) in out.snapshots.iter().zip(&EPANET_SMALL_PATTERNS) {
            assert!(s.time.abs_diff(time) <= 3, "{} s against EPANET's {time} s", s.time);
            assert!(agrees(s.tank_levels[0], level, 1.0), "{time} s: level {} vs EPANET {level}", s.tank_levels[0]);
            assert!(agrees(s.flows[pump], flow, 80.0), "{time} s: pump flow {} vs EPANET {flow}", s.flows[pump]);
        }
    }

    fn any_control() -> impl Strategy<Value = Control> {
        let link = prop::sample::select(vec!["a", "p", "pump"]);
        let node = prop::sample::select(vec!["T", "T", "J", "R"]);
        let action = prop_oneof![
            Just(ControlAction::Open),
            Just(ControlAction::Closed),
            (-1.0..2.0f64).prop_map(ControlAction::Setting)
        ];
        let condition = prop_oneof![
            (node.clone(), -5.0..15.0f64).prop_map(|(n, value)| ControlCondition::NodeAbove { node: n.into(), value }),
            (node, -5.0..15.0f64).prop_map(|(n, value)| ControlCondition::NodeBelow { node: n.into(), value }),
            (0..200_000u64).prop_map(ControlCondition::AtTime),
            (0..100_000u64).prop_map(ControlCondition::AtClockTime),
        ];
        (link, action, condition, any::<bool>()).prop_map(|(link, action, condition, enabled)| Control {
            link: link.into(),
            action,
            condition,
            enabled,
        })
    }

    fn any_schedule() -> impl Strategy<Value = Schedule> {
        let times = (0..200_000u64, 60..7200u64, 0..7200u64, 0..100_000u64, 0..7200u64, 0..200_000u64).prop_map(
            |(duration, hydraulic_step, pattern_step, pattern_start, report_step, start_clock_time)| Times {
                duration,
                hydraulic_step,
                pattern_step,
                pattern_start,
                report_step,
                report_start: 0,
                start_clock_time,
            },
        );
        let patterns = prop::collection::vec(prop::collection::vec(-2.0..3.0f64, 1..6), 1..3);
        let speeds = prop::collection::vec(0.0..1.5f64, 1..6);
        let demands = prop::collection::vec((-40.0..40.0f64, any::<bool>()), 0..3);
        (times, patterns, speeds, demands, prop::collection::vec(any_control(), 0..4), any::<bool>()).prop_map(
            |(times, patterns, speeds, demands, controls, speed)| {
                let ids = ["1", "a", "b"];
                let mut patterns: Vec<Pattern> =
                    patterns.into_iter().zip(ids).map(|(m, id)| Pattern::new(id, m).unwrap()).collect();
                patterns.push(Pattern::new("speed", speeds).unwrap());
                Schedule {
                    times,
                    patterns,
                    demands: demands
                        .into_iter()
                        .map(|(base, named)| DemandCategory {
                            junction: "J".into(),
                            base,
                            pattern: named.then(|| "1".to_string()),
                        })
                        .collect(),
                    speed_patterns: if speed {
                        vec![SpeedPattern { pump: "pump".into(), pattern: "speed".into() }]
                    } else {
                        Vec::new()
                    },
                    controls,
                    ..Schedule::default()
                }
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 48,
            rng_seed: proptest::test_runner::RngSeed::Fixed(20261217),
            ..ProptestConfig::default()
        })]

        /// Any schedule, however odd, gives a run or a typed error, never a panic; a run visits
        /// rising times from 0 to just past the duration and keeps the tank within its levels (to a
        /// second of flow).
        #[test]
        fn any_schedule_runs_or_fails_cleanly(schedule in any_schedule()) {
            // The pumped tank with a bypass "a" beside the pump: every link a control may name.
            let mut defs = pumped_tank().link_defs();
            defs.push(pipe("a", "R", "J", 0.5));
            let net = Network::new("any", pumped_tank().nodes, defs).unwrap();
            if let Ok(out) = run(&net, &schedule, RunOptions::default()) {
                let times: Vec<u64> = out.times().collect();
                let step = schedule.times.adjusted().hydraulic_step;
                prop_assert_eq!(times[0], 0);
                prop_assert!(times.windows(2).all(|w| w[0] < w[1]));
                let last = *times.last().unwrap();
                prop_assert!(last >= schedule.times.duration && last < schedule.times.duration + step.max(1));
                // EPANET's tanklevels lets a tank end up to one second of flow past a limit.
                let fastest = out.snapshots.iter().map(|s| s.tank_inflows[0].abs()).fold(0.0, f64::max);
                let slack = fastest / 3600.0 / 40.0 + 1e-9;
                for s in &out.snapshots {
                    let y = s.tank_levels[0];
                    prop_assert!((-slack..=10.0 + slack).contains(&y), "{} s: {y}", s.time);
                }
            }
        }
    }

    #[test]
    fn bad_schedules_name_the_item_and_field() {
        let net = filling_tank();
        let with = |s: Schedule| run(&net, &s, RunOptions::default()).unwrap_err().to_string();
        let e = with(Schedule {
            demands: vec![DemandCategory { junction: "J".into(), base: 1.0, pattern: Some("nope".into()) }],
            ..Schedule::default()
        });
        assert!(e.contains("junction 'J'") && e.contains("pattern") && e.contains("nope"), "{e}");
        let e = with(Schedule {
            controls: vec![Control {
                link: "p".into(),
                action: ControlAction::Open,
                condition: ControlCondition::NodeBelow { node: "R".into(), value: 1.0 },
                enabled: true,
            }],
            ..Schedule::default()
        });
        assert!(e.contains("controls[0]") && e.contains("neither a tank nor a junction"), "{e}");
        let bad = Schedule {
            demands: vec![DemandCategory { junction: "T".into(), base: 1.0, pattern: None }],
            ..Schedule::default()
        };
        assert_eq!(bad.check(&net).unwrap_err().to_string(), with(bad.clone()));
        assert!(with(bad).contains("junctions only"));
        assert!(Schedule::default().check(&net).is_ok());
    }
}
