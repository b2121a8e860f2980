//! The floor of the set-point action space on the 30-min day (`docs/madrl.md`): the valves at
//! Q_set = d (f = 1) and, each control period, the pair of pump actions that minimises the
//! period's cost, found by trying every pair on a copy of the environment (M² trials per
//! period, myopic); and the trivial policies — both pumps at one pair of actions all day, the
//! best pair. Costs are Σ c_global at the end of each 0.5-s period (the runner's samples).
//! With `curves`, the pumps' set points are proportional pressure curves g·(Δp_0 + l_prop·Q)
//! on the curves that `proportional-pressure` designs for the scenario (`--param
//! actions=curves`): the pair of g = 1 is proportional pressure at S = 1.0.
//!
//! The factors' spans (`--param valve_span`, `pump_span`) are the 4th and 5th arguments (default
//! 0.5); `trivial` as the 6th skips the per-period search.
//!
//! `cargo run --release -p experiments --example setpoint_floor -- [M] [scenario] [constant|curves]
//! [valve span] [pump span] [trivial]`

use learning::env::{EnvConfig, MultiAgentEnv, ObservationSet, Task};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let m: usize = args.get(1).map_or(Ok(10), |a| a.parse())?;
    let path = args.get(2).cloned().unwrap_or_else(|| "data/scenarios/day30min.toml".into());
    let curves = match args.get(3).map(String::as_str) {
        None | Some("constant") => false,
        Some("curves") => true,
        Some(other) => return Err(format!("mode '{other}': constant or curves").into()),
    };
    let span = |k: usize| args.get(k).map_or(Ok(0.5), |a| a.parse::<f64>());
    let spans = learning::env::FactorSpans { valve: span(4)?, pump: span(5)? };
    let search = args.get(6).map(String::as_str) != Some("trivial");
    let scenario = experiments::scenario::Scenario::load(&path)?;
    let config = EnvConfig {
        observation: ObservationSet::Partial,
        levels: m,
        episode: scenario.duration,
        hold: scenario.profile.step,
        control_period: scenario.control_period,
        dt: scenario.dt,
        set_points: true,
        pump_curves: curves,
        spans,
        local: scenario.local,
        weights: scenario.weights,
        ..EnvConfig::default()
    };
    let mut start = if curves {
        let agents = agents::Agents::from_network(&scenario.network, &scenario.weights);
        let peaks = experiments::runner::peak_demands(&scenario, &agents);
        let designed = experiments::madrl::design_pump_curves(&scenario.network, &agents, &peaks)?;
        println!("pump curves (Δp_0 bar, l_prop bar per m³/h): {designed:?}");
        MultiAgentEnv::with_pump_curves(scenario.network.clone(), config, &designed)?
    } else {
        MultiAgentEnv::new(scenario.network.clone(), config)?
    };
    start.reset(0)?;
    // the profile's columns in the agents' valve order
    let agents = start.agents().clone();
    let columns: Vec<usize> = agents
        .valves()
        .map(|v| scenario.profile.valves.iter().position(|id| *id == agents.list[v].id).ok_or("valve not in profile"))
        .collect::<Result<_, _>>()?;
    let rows = scenario.profile.rows.iter().map(|r| columns.iter().map(|&j| r[j]).collect()).collect();
    start.set_demand_rows(rows)?;
    let pumps: Vec<usize> = agents.pumps().collect();
    let periods = (scenario.duration / scenario.control_period).round() as usize;
    let one = m / 2; // f = 1
    let actions_of = |pair: &[usize]| {
        let mut a = vec![one; agents.len()];
        for (&p, &l) in pumps.iter().zip(pair) {
            a[p] = l;
        }
        a
    };
    let pairs: Vec<Vec<usize>> = match pumps.len() {
        1 => (0..m).map(|a| vec![a]).collect(),
        2 => (0..m).flat_map(|a| (0..m).map(move |b| vec![a, b])).collect(),
        n => return Err(format!("{n} pumps: this search takes one or two").into()),
    };
    let deviation = |e: &MultiAgentEnv| -> f64 {
        e.agents().valves().map(|v| (e.demands()[v] - e.observed()[v].flow).abs()).sum::<f64>()
            / e.agents().valves().count() as f64
    };
    let clock = std::time::Instant::now();
    // every pair held all day: (total cost, mean |ΔQ|, pair)
    let mut trivial = Vec::with_capacity(pairs.len());
    for pair in &pairs {
        let mut e = start.clone();
        let (mut cost, mut dev) = (0.0, 0.0);
        for _ in 0..periods {
            cost -= e.step(&actions_of(pair))?.reward;
            dev += deviation(&e);
        }
        trivial.push((cost, dev / periods as f64, pair.clone()));
    }
    if let Some((cost, dev, _)) = trivial.iter().find(|t| t.2.iter().all(|&a| a == one)) {
        println!("every pump at action {one} all day: cost {cost:.2}, mean |ΔQ| {dev:.4} m³/h");
    }
    trivial.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (cost, dev, pair) = &trivial[0];
    println!("trivial (f = 1, pumps at {pair:?} all day): cost {cost:.2}, mean |ΔQ| {dev:.4} m³/h");
    // the pairs no other pair beats on both cost and flow deviation, cheapest first
    let mut least_deviation = f64::MAX;
    for (cost, dev, pair) in &trivial {
        if *dev < least_deviation {
            least_deviation = *dev;
            println!("  Pareto front of the trivial policies: {pair:?} cost {cost:.2}, mean |ΔQ| {dev:.4} m³/h");
        }
    }
    if !search {
        return Ok(());
    }
    let mut e = start.clone();
    let (mut cost, mut dev) = (0.0, 0.0);
    let mut used = vec![0usize; m * m];
    for _ in 0..periods {
        let mut best = (f64::MAX, 0);
        for (k, pair) in pairs.iter().enumerate() {
            let mut trial = e.clone();
            let c = -trial.step(&actions_of(pair))?.reward;
            if c < best.0 {
                best = (c, k);
            }
        }
        used[best.1] += 1;
        cost -= e.step(&actions_of(&pairs[best.1]))?.reward;
        dev += deviation(&e);
    }
    println!(
        "floor (f = 1, best pump pair each period, M = {m}): cost {cost:.2}, mean |ΔQ| {:.4} m³/h; {:.0} s",
        dev / periods as f64,
        clock.elapsed().as_secs_f64()
    );
    let mut counts: Vec<(usize, usize)> = used.iter().copied().enumerate().filter(|&(_, n)| n > 0).collect();
    counts.sort_by_key(|&(_, n)| std::cmp::Reverse(n));
    let top: Vec<String> = counts.iter().take(8).map(|&(k, n)| format!("{:?}×{n}", pairs[k])).collect();
    println!("pump pairs used most: {}", top.join(", "));
    Ok(())
}
