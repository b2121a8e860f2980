//! `fluidmas launch`: the plant and one process per agent in lockstep over Zenoh on the
//! loopback give the summary of `fluidmas run`, on the booster station's 30-minute day and on a
//! generated building of two zones (cargo feature `zenoh`; docs/net.md). Each launch picks its
//! own free port and run id, so the tests may run in parallel; `launch` kills every process it
//! started when it ends, whatever happened, and gives up after its own deadline.
#![cfg(feature = "zenoh")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn fluidmas(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

fn ok(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{stderr}");
    stderr
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fluidmas-launch-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `run` and `launch` of `scenario` with `args`: the same figures of summary.json (only the
/// wall-clock timing may differ), and a log per process.
fn launch_equals_run(root: &Path, scenario: &str, args: &[&str]) -> Value {
    let (alone, launched) = (root.join("run"), root.join("launch"));
    ok(&fluidmas(&[&["run", scenario, "--out", path(&alone)], args].concat()));
    let said = ok(&fluidmas(&[&["launch", scenario, "--out", path(&launched), "--timeout", "30"], args].concat()));
    assert!(said.contains("processes over Zenoh"), "{said}");
    let (mut a, mut b) = (json(&alone.join("summary.json")), json(&launched.join("summary.json")));
    for s in [&mut a, &mut b] {
        s.as_object_mut().unwrap().remove("timing");
    }
    assert_eq!(a, b, "summary.json of run and launch");
    // timeseries.csv: every column but the last, the controller's compute time.
    let columns = |dir: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
        text.lines().map(|l| l.rsplit_once(',').map_or(l, |(head, _)| head).to_string()).collect()
    };
    assert!(columns(&alone) == columns(&launched), "timeseries.csv differs");
    let plant_log = std::fs::read_to_string(launched.join("logs/plant.log")).unwrap();
    assert!(plant_log.contains("lockstep:") && plant_log.contains("round trip p50"), "{plant_log}");
    for id in a["agent_costs"].as_object().unwrap().keys() {
        let log = std::fs::read_to_string(launched.join(format!("logs/{id}.log"))).unwrap();
        assert!(log.contains(&format!("agent {id}:")), "{id}: {log}");
    }
    assert!(!root.read_dir().unwrap().any(|e| e.unwrap().file_name().to_string_lossy().contains(".partial-")));
    a
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_for_constant_pressure_on_the_30_minute_day() {
    let root = scratch("day");
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml");
    let s = launch_equals_run(&root, scenario, &["--controller", "constant-pressure"]);
    assert_eq!(s["controller"], "constant-pressure");
    assert!(s["total_cost"].as_f64().unwrap() > 0.0);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_for_dmpc_on_the_first_30_s_of_the_day() {
    // The day's scenario cut to 30 s (DMPC's whole day takes minutes): proposals and plans cross
    // Zenoh between the agent processes, each exchange round behind its barrier.
    let root = scratch("dmpc");
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data");
    let day = std::fs::read_to_string(format!("{data}/scenarios/day30min.toml")).unwrap();
    let short = day
        .replace("\"../networks/", &format!("\"{data}/networks/"))
        .replace("\"../profiles/", &format!("\"{data}/profiles/"))
        .replace("duration = 1800.0", "duration = 30.0");
    assert!(short.contains("duration = 30.0"), "{short}");
    let scenario = root.join("day30s.toml");
    std::fs::write(&scenario, short).unwrap();
    let s = launch_equals_run(&root, path(&scenario), &["--controller", "dmpc", "--param", "rounds=2"]);
    assert!(s["messages"].as_u64().unwrap() > 0, "DMPC's agents talk");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_on_a_generated_building_of_two_zones() {
    let root = scratch("building");
    let plant = root.join("plant");
    let generate = ["generate", "building", "--zones", "2", "--valves-per-zone", "2", "--duration", "60"];
    ok(&fluidmas(&[&generate[..], &["--out", path(&plant)]].concat()));
    let scenario = plant.join("scenario.toml");
    launch_equals_run(&root, path(&scenario), &["--controller", "constant-pressure"]);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn launch_refuses_a_controller_without_agent_logics_and_leaves_no_folder() {
    let root = scratch("refused");
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml");
    let out = root.join("out");
    let run = fluidmas(&["launch", scenario, "--controller", "market", "--out", path(&out), "--timeout", "10"]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("failed") && err.contains(".log"), "{err}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&root);
}

/// The day's scenario cut to `seconds`, written into `root` (its data files by absolute path).
fn day_cut_to(root: &Path, seconds: f64) -> PathBuf {
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data");
    let day = std::fs::read_to_string(format!("{data}/scenarios/day30min.toml")).unwrap();
    let short = day
        .replace("\"../networks/", &format!("\"{data}/networks/"))
        .replace("\"../profiles/", &format!("\"{data}/profiles/"))
        .replace("duration = 1800.0", &format!("duration = {seconds:.1}"));
    assert!(short.contains(&format!("duration = {seconds:.1}")), "{short}");
    let scenario = root.join("day-cut.toml");
    std::fs::write(&scenario, short).unwrap();
    scenario
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_for_mpc_behind_its_central_agent_on_the_first_30_s_of_the_day() {
    // `central` is a process of its own: the agents' observations reach it over Zenoh and its
    // commands reach them, each direction behind its barrier.
    let root = scratch("mpc");
    let scenario = day_cut_to(&root, 30.0);
    let s = launch_equals_run(&root, path(&scenario), &["--controller", "mpc"]);
    assert_eq!(s["controller"], "central(mpc)");
    assert!(s["agent_messages"]["central"]["messages"].as_u64().unwrap() > 0, "the unit commands");
    let logs = root.join("launch/logs").read_dir().unwrap().count();
    assert_eq!(logs, 9, "the plant, 7 agents and central, a log each");
    assert!(root.join("launch/logs/central.log").exists());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_for_madrl_on_the_first_30_s_of_the_day() {
    let root = scratch("madrl");
    let scenario = day_cut_to(&root, 30.0);
    for name in ["madrl-central", "madrl-partial"] {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let s = launch_equals_run(&dir, path(&scenario), &["--controller", name]);
        assert!(s["messages"].as_u64().unwrap() > 0, "{name}: the agents talk");
    }
    let _ = std::fs::remove_dir_all(&root);
}
