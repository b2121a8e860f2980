//! The message bus in whole runs: a perfect bus changes nothing, a partition cuts a central unit
//! off half the plant, and conventional control (no communication) does not notice it.

use std::path::PathBuf;

use experiments::scenario::DisruptionRecord;
use experiments::{RunError, RunResult, Scenario, run, run_with};

fn startup() -> Scenario {
    let path = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/startup30s.toml"));
    Scenario::load(path).unwrap()
}

fn central(c: Box<dyn control::Controller>, agents: &agents::Agents) -> Result<Box<dyn control::Controller>, RunError> {
    Ok(Box::new(control::CentralUnit::new(c, agents.list.iter().map(|a| a.id.clone()).collect())))
}

fn partitioned(mut s: Scenario, at: f64) -> Scenario {
    s.disruptions.push(DisruptionRecord::Partition { at, heal: None, groups: None });
    s
}

fn same_physics(a: &RunResult, b: &RunResult) {
    assert_eq!(a.record.flow, b.record.flow);
    assert_eq!(a.record.setting, b.record.setting);
    assert_eq!(a.summary.total_cost, b.summary.total_cost);
    assert_eq!(a.summary.energy_kwh, b.summary.energy_kwh);
}

#[test]
fn a_perfect_bus_gives_the_bus_free_result_and_counts_every_message() {
    let s = startup();
    let direct = run(&s, &mut |_| {}).unwrap();
    let via_bus = run_with(&s, &central, &mut |_| {}).unwrap();
    same_physics(&direct, &via_bus);
    assert_eq!(direct.summary.messages, 0, "conventional control does not communicate");
    // 60 control periods: 7 observations up and 7 actions down each
    assert_eq!(via_bus.summary.messages, 60 * 14);
    assert_eq!(via_bus.summary.agent_messages["central"].messages, 60 * 7);
    assert_eq!(via_bus.summary.agent_messages["valve3"].messages, 60);
    assert_eq!(via_bus.record.messages.iter().sum::<u64>(), via_bus.summary.messages);
    assert_eq!(via_bus.record.agent_messages[0].iter().sum::<u64>(), 60);
    assert!(via_bus.summary.bytes > via_bus.summary.messages * 16);
    assert_eq!(via_bus.summary.messages_dropped, 0);
    assert_eq!(via_bus.summary.messages_refused, 0, "the unit keeps its central topology");
}

#[test]
fn conventional_control_does_not_notice_a_partition() {
    let s = startup();
    let calm = run(&s, &mut |_| {}).unwrap();
    let cut = run(&partitioned(s, 5.0), &mut |_| {}).unwrap();
    same_physics(&calm, &cut);
}

#[test]
fn a_central_unit_cut_off_the_upper_subsystem_leaves_it_at_its_last_command() {
    // Valve 5 starts demanding at 21 s; cut at 15 s, the unit's "flow 0" stays in force there.
    let s = startup();
    let calm = run_with(&s, &central, &mut |_| {}).unwrap();
    let cut = run_with(&partitioned(s, 15.0), &central, &mut |_| {}).unwrap();
    let v5 = cut.agents.index("valve5").unwrap();
    let last = cut.record.flow[v5].last().copied().unwrap();
    assert!(last.abs() < 1e-6, "valve 5 never hears of its demand: {last}");
    assert!((calm.record.flow[v5].last().unwrap() - 0.5).abs() < 0.025);
    assert!(cut.summary.total_cost > calm.summary.total_cost);
    // what the partition cuts is lost (dropped), not refused: the topology allows it
    assert!(cut.summary.messages_dropped > 0);
    assert_eq!((calm.summary.messages_refused, cut.summary.messages_refused), (0, 0));
    // the lower subsystem, still with the unit, is served as before
    let v3 = cut.agents.index("valve3").unwrap();
    assert!((cut.record.flow[v3].last().unwrap() - 0.5).abs() < 0.025);
}

/// Every summary.json under `dir`, read.
fn summaries_under(dir: &std::path::Path) -> Vec<(PathBuf, serde_json::Value)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            found.extend(summaries_under(&path));
        } else if path.file_name().is_some_and(|n| n == "summary.json") {
            found.push((path.clone(), serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()));
        }
    }
    found
}

#[test]
fn the_disruption_sweep_writes_its_table() {
    let dir = std::env::temp_dir().join(format!("fluidmas-sweep-{}", std::process::id()));
    let conventional = |c, _: &agents::Agents| -> Result<Box<dyn control::Controller>, RunError> { Ok(c) };
    let rows = experiments::sweep::disruption_sweep(&startup(), &[0.1, 0.3], &conventional, &dir).unwrap();
    assert_eq!(rows.len(), 2);
    assert!(rows.iter().all(|r| r.relative_cost == 1.0), "flat for conventional control: {rows:?}");
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert!(csv.starts_with("t_fail_min,total_cost,energy_kwh,flow_deviation_mean,relative_cost\n0.1,"), "{csv}");
    for d in ["undisrupted", "t_fail_0.1min", "t_fail_0.3min"] {
        assert!(dir.join(d).join("summary.json").exists(), "{d}");
    }
    let rows = experiments::sweep::disruption_sweep(&startup(), &[0.3], &central, &dir).unwrap();
    assert!(rows[0].relative_cost > 1.0, "{rows:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Paper Fig. 10 on the 30-minute day: the partition (from 5 min on) cuts the MPC, a central
/// unit that talks to the agents over the bus itself, off the upper subsystem, while the DMPC
/// agents of each subsystem go on optimising among themselves, so MPC's cost rises by more
/// (the study's point at 5 min, `fluidmas reproduce`: 3.76× against 1.86×; at 1 min 6.73×
/// against 1.90×, at 25 min 1.46× against 1.03×; docs/mpc.md). About 40 s.
#[test]
fn slow_end_to_end_a_partition_of_the_day_raises_the_cost_of_central_mpc_more_than_of_dmpc() {
    let day = Scenario::load(PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml")))
        .unwrap();
    let dir = std::env::temp_dir().join(format!("fluidmas-partition-{}", std::process::id()));
    let direct = |c, _: &agents::Agents| -> Result<Box<dyn control::Controller>, RunError> { Ok(c) };
    let sweep = |name: &str, wrap: &experiments::runner::Wrap| {
        let s = day.clone().with_controller(name, &[]).unwrap();
        experiments::sweep::disruption_sweep(&s, &[5.0], wrap, &dir.join(name)).unwrap()[0].relative_cost
    };
    // MPC as `--central` and the study run it: it talks as a central unit already, so it is not
    // put behind a second one (behind which the partition would not reach it: 1.000).
    let (mpc, dmpc) = (sweep("mpc", &experiments::runner::behind_central_unit), sweep("dmpc", &direct));
    eprintln!("cost under the partition from 5 min, relative to undisrupted: mpc {mpc:.3}, dmpc {dmpc:.3}");
    assert!(mpc > 1.5 * dmpc && dmpc > 1.0, "mpc {mpc} vs dmpc {dmpc}");
    // Each run of the sweeps (undisrupted and partitioned, both controllers): no send refused;
    // the partitioned ones lose messages.
    let summaries = summaries_under(&dir);
    assert_eq!(summaries.len(), 4, "{summaries:?}");
    for (path, s) in &summaries {
        assert_eq!(s["messages_refused"].as_u64(), Some(0), "{}", path.display());
        let dropped = s["messages_dropped"].as_u64().unwrap();
        assert_eq!(dropped > 0, !path.to_string_lossy().contains("undisrupted"), "{}: {dropped}", path.display());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
