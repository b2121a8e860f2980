//! Slow end-to-end tests: whole scenarios through the runner (about a second in release mode).
//! They check the paper's qualitative results for the conventional strategies and the contract
//! of the outputs.

use std::path::PathBuf;

use experiments::{RunResult, Scenario, run, write_outputs};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/")).join(rel)
}

fn run_with(scenario: &str, controller: &str, params: &[(&str, f64)]) -> RunResult {
    let params: Vec<(String, f64)> = params.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    let s = Scenario::load(data(scenario)).unwrap().with_controller(controller, &params).unwrap();
    run(&s, &mut |_| {}).unwrap()
}

#[test]
fn end_to_end_conventional_strategies_rank_as_in_the_paper() {
    let day = "scenarios/day30min.toml";
    let unc = run_with(day, "uncontrolled", &[]).summary;
    let cp = run_with(day, "constant-pressure", &[]).summary;
    let pp = run_with(day, "proportional-pressure", &[]).summary;
    for s in [&unc, &cp, &pp] {
        assert_eq!((s.messages, s.messages_refused), (0, 0), "{}: local control sends nothing", s.controller);
    }
    // uncontrolled: most energy, least deviation
    assert!(unc.energy_kwh > cp.energy_kwh && unc.energy_kwh > pp.energy_kwh, "{unc:?}");
    assert!(unc.flow_deviation_mean < cp.flow_deviation_mean && unc.flow_deviation_mean < pp.flow_deviation_mean);
    // constant pressure uses more energy than proportional pressure
    assert!(cp.energy_kwh > pp.energy_kwh, "{} vs {}", cp.energy_kwh, pp.energy_kwh);
    // raising the safety factor lowers deviation and raises energy (Fig. 7's conventional curve)
    let sweep: Vec<_> =
        [1.0, 1.25, 1.5].iter().map(|&s| run_with(day, "constant-pressure", &[("safety_factor", s)]).summary).collect();
    for w in sweep.windows(2) {
        assert!(w[1].energy_kwh > w[0].energy_kwh, "energy {} → {}", w[0].energy_kwh, w[1].energy_kwh);
        assert!(
            w[1].flow_deviation_mean < w[0].flow_deviation_mean,
            "deviation {} → {}",
            w[0].flow_deviation_mean,
            w[1].flow_deviation_mean
        );
    }
}

#[test]
fn end_to_end_startup_every_valve_reaches_its_demand_within_two_seconds() {
    let r = run_with("scenarios/startup30s.toml", "constant-pressure", &[("safety_factor", 1.2)]);
    for (valve, start) in [("valve1", 1.0), ("valve3", 11.0), ("valve5", 21.0)] {
        let i = r.agents.index(valve).unwrap();
        for (k, &t) in r.record.time.iter().enumerate() {
            let (q, d) = (r.record.flow[i][k], r.record.demand[i][k]);
            if t >= start + 2.0 {
                assert!((q - 0.5).abs() <= 0.05 * 0.5, "{valve} at t = {t}: {q}");
            } else if t < start {
                assert_eq!(d, 0.0);
                assert!(q.abs() < 1e-6, "{valve} flows before its demand: {q} at {t}");
            }
        }
    }
}

#[test]
fn end_to_end_outputs_are_consistent_and_deterministic() {
    let dir = std::env::temp_dir().join(format!("fluidmas-e2e-{}", std::process::id()));
    let summaries: Vec<serde_json::Value> = (0..2)
        .map(|k| {
            let r = run_with("scenarios/startup30s.toml", "proportional-pressure", &[]);
            let out = dir.join(k.to_string());
            write_outputs(&r, &out).unwrap();
            for f in ["timeseries.csv", "summary.json", "timeseries.svg", "timeseries.png"] {
                assert!(std::fs::metadata(out.join(f)).unwrap().len() > 100, "{f}");
            }
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
            // total_cost = Σ over rows of every agent's cost column in timeseries.csv
            let mut csv = csv::Reader::from_path(out.join("timeseries.csv")).unwrap();
            let header = csv.headers().unwrap().clone();
            let cost_cols: Vec<usize> = (0..header.len()).filter(|&j| header[j].ends_with(".cost")).collect();
            assert_eq!(cost_cols.len(), 7);
            let total: f64 = csv
                .records()
                .map(|cells| {
                    let cells = cells.unwrap();
                    cost_cols.iter().map(|&j| cells[j].parse::<f64>().unwrap()).sum::<f64>()
                })
                .sum();
            let reported = v["total_cost"].as_f64().unwrap();
            assert!((total - reported).abs() < 1e-6 * reported.max(1.0), "{total} vs {reported}");
            let per_agent: f64 = v["agent_costs"].as_object().unwrap().values().map(|x| x.as_f64().unwrap()).sum();
            assert!((per_agent - reported).abs() < 1e-9 * reported.max(1.0));
            assert_eq!(v["messages_refused"].as_u64(), Some(0), "summary.json counts refused sends");
            for key in
                ["energy_kwh", "flow_deviation_mean", "flow_deviation_std", "controller", "seed", "software_version"]
            {
                assert!(!v[key].is_null(), "summary lacks {key}");
            }
            v.as_object_mut().unwrap().remove("timing");
            v
        })
        .collect();
    assert_eq!(summaries[0], summaries[1], "same seed, same summary (timing aside)");
    let a = std::fs::read(dir.join("0/timeseries.csv")).unwrap();
    let b = std::fs::read(dir.join("1/timeseries.csv")).unwrap();
    let strip = |x: &[u8]| -> Vec<String> {
        String::from_utf8_lossy(x).lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect()
    };
    assert_eq!(strip(&a), strip(&b), "time series identical apart from compute time");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The day profile under each controller, two at a time.
fn day_runs(controllers: &[(&str, &[(&str, f64)])]) -> Vec<RunResult> {
    let chunks: Vec<Vec<RunResult>> = std::thread::scope(|scope| {
        let handles: Vec<_> = controllers
            .chunks(controllers.len().div_ceil(2))
            .map(|chunk| {
                scope.spawn(move || {
                    chunk.iter().map(|(c, p)| run_with("scenarios/day30min.toml", c, p)).collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("run")).collect()
    });
    chunks.into_iter().flatten().collect()
}

/// Over a whole run: the largest move of a command between control periods (a running pump's
/// speed, a valve's opening; switching a pump on or off is not a move), and the largest
/// excursion of a command out of its actuator range (a pump: 0 or [n_min, n_max]).
fn rate_and_range(r: &RunResult) -> (f64, f64) {
    let network = Scenario::load(data("scenarios/day30min.toml")).unwrap().network;
    let ranges = learning::dataset::command_ranges(&network, &r.agents);
    let (mut largest_move, mut outside) = (0.0f64, 0.0f64);
    for (i, agent) in r.agents.list.iter().enumerate() {
        let commands = &r.record.command[i];
        // The first command counts for its range only (from itself: no move).
        for (k, &u) in commands.iter().enumerate() {
            let previous = if k > 0 { commands[k - 1] } else { u };
            let (moved, out) = control::prediction::command_violation(agent.kind, ranges[i], previous, u);
            largest_move = largest_move.max(moved);
            outside = outside.max(out);
        }
    }
    (largest_move, outside)
}

#[test]
fn slow_end_to_end_model_based_controllers_rank_as_in_the_paper_on_the_day_profile() {
    let names: [(&str, &[(&str, f64)]); 7] = [
        ("optimal", &[]),
        ("mpc", &[]),
        ("dmpc", &[("rounds", 0.0)]),
        ("uncontrolled", &[]),
        ("constant-pressure", &[]),
        ("proportional-pressure", &[]),
        ("market", &[]),
    ];
    let runs = day_runs(&names);
    // Every controller keeps its own topology: the bus refuses none of its sends.
    for (r, (name, _)) in runs.iter().zip(&names) {
        assert_eq!(r.summary.messages_refused, 0, "{name}: sends refused by its own topology");
        assert_eq!(r.summary.messages_dropped, 0, "{name}: a perfect bus loses nothing");
    }
    // MPC and DMPC keep the rate limit δ = 0.1 per control step and the actuator ranges over
    // the whole day (the optimum is a benchmark without that rate limit: only the actuators'
    // own lags and rate limits bound it).
    for (r, (name, _)) in runs[1..3].iter().zip(&names[1..3]) {
        let (largest_move, outside) = rate_and_range(r);
        assert!(largest_move <= 0.1 + 1e-9, "{name}: a command moved {largest_move} in one control period");
        assert!(outside <= 1e-12, "{name}: a command left its range by {outside}");
    }
    let s: Vec<&experiments::Summary> = runs.iter().map(|r| &r.summary).collect();
    let (optimal, mpc, dmpc0) = (s[0], s[1], s[2]);
    eprintln!("optimal {} mpc {} dmpc(0) {}", optimal.total_cost, mpc.total_cost, dmpc0.total_cost);
    for (other, (name, _)) in s[3..].iter().zip(&names[3..]) {
        assert!(mpc.total_cost < other.total_cost, "mpc {} vs {name} {}", mpc.total_cost, other.total_cost);
        assert!(optimal.total_cost < other.total_cost, "optimal {} vs {name} {}", optimal.total_cost, other.total_cost);
        assert!(
            optimal.energy_kwh < other.energy_kwh,
            "optimal {} kWh vs {name} {}",
            optimal.energy_kwh,
            other.energy_kwh
        );
    }
    // The benchmark is the optimum among the settings the actuators reach by each sample
    // (docs/mpc.md); jumping to each steady optimum instead is dearer than MPC (the first
    // seconds of the day alone cost 2.1). Measured: optimal 55.68, MPC 56.31.
    assert!(optimal.total_cost <= mpc.total_cost, "optimal {} vs mpc {}", optimal.total_cost, mpc.total_cost);
    assert!(mpc.total_cost <= dmpc0.total_cost, "mpc {} vs dmpc(0) {}", mpc.total_cost, dmpc0.total_cost);
}
