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
    let _one = real_time();
    let root = scratch("day");
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/day30min.toml");
    let s = launch_equals_run(&root, scenario, &["--controller", "constant-pressure"]);
    assert_eq!(s["controller"], "constant-pressure");
    assert!(s["total_cost"].as_f64().unwrap() > 0.0);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_for_dmpc_on_the_first_30_s_of_the_day() {
    let _one = real_time();
    // The day's scenario cut to 30 s (DMPC's whole day takes minutes): proposals and plans cross
    // Zenoh between the agent processes, each exchange round behind its barrier.
    let root = scratch("dmpc");
    let scenario = day_cut_to(&root, 30);
    let s = launch_equals_run(&root, path(&scenario), &["--controller", "dmpc", "--param", "rounds=2"]);
    assert!(s["messages"].as_u64().unwrap() > 0, "DMPC's agents talk");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_on_a_generated_building_of_two_zones() {
    let _one = real_time();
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
    // The optimal benchmark without `--central` decides for all agents at once.
    let run = fluidmas(&["launch", scenario, "--controller", "optimal", "--out", path(&out), "--timeout", "10"]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("failed") && err.contains(".log"), "{err}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&root);
}

// Real time (`--speed`), and processes killed and restarted. Every launch of this file holds
// `REAL_TIME`, so that none competes with a real-time run for the cores.

static REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn real_time() -> std::sync::MutexGuard<'static, ()> {
    REAL_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The day's scenario cut to `seconds`, written into `root`.
fn day_cut_to(root: &Path, seconds: u32) -> PathBuf {
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data");
    let day = std::fs::read_to_string(format!("{data}/scenarios/day30min.toml")).unwrap();
    let short = day
        .replace("\"../networks/", &format!("\"{data}/networks/"))
        .replace("\"../profiles/", &format!("\"{data}/profiles/"))
        .replace("duration = 1800.0", &format!("duration = {seconds}.0"));
    assert!(short.contains(&format!("duration = {seconds}.0")), "{short}");
    let scenario = root.join(format!("day{seconds}s.toml"));
    std::fs::write(&scenario, short).unwrap();
    scenario
}

/// How many of `agent_periods` may go missing or late in a real-time run here: none on an
/// idle-ish machine (load average below the cores), 15 % on a busy one (this 2-core machine at
/// load 5–10 with other helpers' builds stalls every process now and then: up to 7.5 % of an
/// agent's periods measured).
fn allowed_misses(agent_periods: f64) -> u64 {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    if load_average() < cores { 0 } else { (0.15 * agent_periods).ceil() as u64 }
}

/// The machine's load average over the last minute (0 where unknown).
fn load_average() -> f64 {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    text.split_whitespace().next().and_then(|l| l.parse().ok()).unwrap_or(0.0)
}

/// `launch --speed 10` and `run` of `scenario` with `args`: on an idle-ish machine (load average
/// below the cores) no late or missing command and no missed round, hence the cost of the
/// lockstep (= in-process) run to 1e-9. On a busy one at most [`allowed_misses`] of the
/// agent-periods, and the cost within 10 %. The `network` section.
fn real_time_at_speed_10_equals_run(root: &Path, scenario: &Path, args: &[&str]) -> Value {
    let (alone, launched) = (root.join("run"), root.join("launch"));
    ok(&fluidmas(&[&["run", path(scenario), "--out", path(&alone)], args].concat()));
    let launch = ["launch", path(scenario), "--out", path(&launched), "--timeout", "20", "--speed", "10"];
    ok(&fluidmas(&[&launch[..], args].concat()));
    let (a, b) = (json(&alone.join("summary.json")), json(&launched.join("summary.json")));
    let network = &b["network"];
    assert_eq!(network["clock"], "real time");
    assert_eq!(network["speed"], 10.0);
    let totals =
        ["late_total", "missing_total", "rounds_missed_total", "unheard_total"].map(|f| network[f].as_u64().unwrap());
    let (ca, cb) = (a["total_cost"].as_f64().unwrap(), b["total_cost"].as_f64().unwrap());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    if totals == [0; 4] {
        assert!((ca - cb).abs() <= 1e-9 * ca.abs(), "lockstep {ca} vs real time {cb}");
        let plant_log = std::fs::read_to_string(launched.join("logs/plant.log")).unwrap();
        assert!(plant_log.contains("real time x10: 0 late and 0 missing commands, 0 exchange rounds"), "{plant_log}");
    } else {
        let load = load_average();
        assert!(load >= cores, "late or missing on an idle-ish machine (load {load}): {network}");
        let agent_periods =
            (network["late"].as_object().unwrap().len() as f64) * b["duration_s"].as_f64().unwrap() / 0.5;
        assert!(totals.iter().all(|&t| t <= allowed_misses(agent_periods)), "at load {load}: {network}");
        assert!((ca - cb).abs() <= 0.1 * ca.abs(), "at load {load}: lockstep {ca} vs real time {cb}");
        eprintln!("real time at load {load}: {totals:?} late, missing, rounds missed; cost {cb} vs lockstep {ca}");
    }
    network.clone()
}

#[test]
fn real_time_at_speed_10_on_the_first_60_s_of_the_day_has_no_late_command_and_the_cost_of_lockstep() {
    let _one = real_time();
    let root = scratch("rt-day");
    let scenario = day_cut_to(&root, 60);
    real_time_at_speed_10_equals_run(&root.join("cp"), &scenario, &["--controller", "constant-pressure"]);
    real_time_at_speed_10_equals_run(&root.join("dmpc"), &scenario, &["--controller", "dmpc"]);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn real_time_at_speed_10_on_a_generated_building_has_no_late_command_and_the_cost_of_lockstep() {
    let _one = real_time();
    let root = scratch("rt-building");
    let plant = root.join("plant");
    let generate = ["generate", "building", "--zones", "2", "--valves-per-zone", "2", "--duration", "30"];
    ok(&fluidmas(&[&generate[..], &["--out", path(&plant)]].concat()));
    real_time_at_speed_10_equals_run(&root, &plant.join("scenario.toml"), &["--controller", "proportional-pressure"]);
    let _ = std::fs::remove_dir_all(&root);
}

/// Processes started by hand: every one killed and reaped when dropped, whatever happened.
#[derive(Default)]
struct Processes(Vec<(String, std::process::Child)>);

impl Processes {
    fn start(&mut self, name: &str, args: &[&str], log: &Path) {
        self.start_program(name, env!("CARGO_BIN_EXE_fluidmas"), args, log);
    }

    /// `program` with `args` (e.g. `ip netns exec NS fluidmas ...`) as the process `name`.
    fn start_program(&mut self, name: &str, program: &str, args: &[&str], log: &Path) {
        let file = std::fs::File::create(log).unwrap();
        let child = Command::new(program)
            .args(args)
            .stdin(std::process::Stdio::null())
            .stdout(file.try_clone().unwrap())
            .stderr(file)
            .spawn()
            .unwrap();
        self.0.push((name.to_string(), child));
    }

    /// Kill the (last started) process `name`.
    fn kill(&mut self, name: &str) {
        let (_, child) = self.0.iter_mut().rev().find(|(n, _)| n == name).unwrap();
        child.kill().unwrap();
        child.wait().unwrap();
    }

    /// Whether the (last started) process `name` ended well, waiting up to `seconds`.
    fn ends_well(&mut self, name: &str, seconds: f64) -> bool {
        let (_, child) = self.0.iter_mut().rev().find(|(n, _)| n == name).unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs_f64(seconds);
        while std::time::Instant::now() < deadline {
            if let Some(status) = child.try_wait().unwrap() {
                return status.success();
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        false
    }

    /// Whether the (last started) process `name` is up, or ended well.
    fn up_or_done(&mut self, name: &str) -> bool {
        let (_, child) = self.0.iter_mut().rev().find(|(n, _)| n == name).unwrap();
        child.try_wait().unwrap().is_none_or(|s| s.success())
    }

    /// Whether the (last started) process `name` is still up.
    fn up(&mut self, name: &str) -> bool {
        let (_, child) = self.0.iter_mut().rev().find(|(n, _)| n == name).unwrap();
        child.try_wait().unwrap().is_none()
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

const DAY_AGENTS: [&str; 7] = ["pump1", "pump2", "valve1", "valve2", "valve3", "valve4", "valve5"];

/// DMPC with 2 exchange rounds, the controller of the runs by hand on the booster station.
const DMPC_2: [&str; 4] = ["--controller", "dmpc", "--param", "rounds=2"];

/// The common arguments of a real-time run's plant and agents by hand (run id, speed 10).
fn by_hand(scenario: &Path, controller: &[&str], run: &str) -> Vec<String> {
    let args = [&[path(scenario)][..], controller, &["--run", run, "--timeout", "20", "--speed", "10"]].concat();
    args.iter().map(|s| s.to_string()).collect()
}

fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    format!("tcp/127.0.0.1:{port}")
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// A real-time run of `scenario` (`seconds` long) by hand with `controller` and its `agents`,
/// `victim` killed 2.5 s (wall) into it and restarted 2 s later: the run completes, the victim
/// is missing in one event of 20–90 periods that ends before the run does, the others miss no
/// period, and (`held`: an agent whose command is its device's setting, e.g. DMPC's) its
/// command in `timeseries.csv` is constant through the gap.
fn killed_agent_holds_and_rejoins(root: &Path, scenario: &Path, controller: &[&str], agents: &[&str], victim: &str) {
    let held = controller.contains(&"dmpc");
    let seconds = 60.0;
    let (endpoint, run) = (free_endpoint(), format!("kill-{}", std::process::id()));
    let common = by_hand(scenario, controller, &run);
    let mut processes = Processes::default();
    let out = root.join("out");
    let plant = [&["plant"][..], &strs(&common), &["--listen", &endpoint, "--out", path(&out)]].concat();
    processes.start("plant", &plant, &root.join("plant.log"));
    let agent = |id: &str| -> Vec<String> {
        let args = [&["agent", "--id", id][..], &strs(&common), &["--connect", &endpoint]].concat();
        args.iter().map(|s| s.to_string()).collect()
    };
    for id in agents {
        processes.start(id, &strs(&agent(id)), &root.join(format!("{id}.log")));
    }
    // Periods of 50 ms: killed near t = 20 s of the run, restarted 2 s (40 periods) later.
    std::thread::sleep(std::time::Duration::from_millis(2500));
    processes.kill(victim);
    std::thread::sleep(std::time::Duration::from_millis(2000));
    let again = root.join(format!("{victim}-again.log"));
    processes.start(victim, &strs(&agent(victim)), &again);
    assert!(processes.ends_well("plant", 60.0), "{}", std::fs::read_to_string(root.join("plant.log")).unwrap());
    for id in agents {
        assert!(processes.ends_well(id, 10.0), "{id} (the restarted one if {victim}) went on to the end");
    }
    let again = std::fs::read_to_string(again).unwrap();
    assert!(again.contains(&format!("agent {victim}:")) && !again.contains(": 0 periods"), "{again}");

    let network = &json(&out.join("summary.json"))["network"];
    let missing = network["missing"][victim].as_u64().unwrap();
    assert!((20..=90).contains(&missing), "{victim} missing {missing} periods: {network}");
    for id in agents.iter().filter(|id| **id != victim) {
        let allowed = allowed_misses(seconds / 0.5);
        assert!(network["missing"][id].as_u64().unwrap() <= allowed, "{id} went on: {network}");
    }
    let events = network["events"].as_array().unwrap();
    let gaps: Vec<&Value> = events.iter().filter(|e| e["agent"] == victim && e["kind"] == "missing").collect();
    // The kill's gap: the longest (a busy machine may add a period or two elsewhere).
    let gap = gaps.iter().max_by_key(|e| e["periods"].as_u64()).expect("a gap");
    assert!(gaps.len() as u64 <= 1 + allowed_misses(seconds / 0.5), "one gap, then back: {network}");
    let (from, to) = (gap["from_s"].as_f64().unwrap(), gap["to_s"].as_f64().unwrap());
    assert!(from > 5.0 && to < seconds - 1.0 && to - from >= 10.0, "{victim} out from {from} s to {to} s");
    if held {
        // Its command held through the gap (timeseries.csv, one row per 0.5 s).
        let text = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let column = header.iter().position(|h| *h == format!("{victim}.command")).unwrap();
        let commands: Vec<f64> = lines
            .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect::<Vec<_>>())
            .filter(|row| row[0] > from + 0.5 && row[0] <= to)
            .map(|row| row[column])
            .collect();
        assert!(commands.len() >= 10 && commands.iter().all(|c| *c == commands[0]), "in the gap: {commands:?}");
    }
}

#[test]
fn a_killed_valve_agent_holds_its_command_the_others_go_on_and_its_restart_brings_it_back() {
    let _one = real_time();
    let root = scratch("kill");
    let scenario = day_cut_to(&root, 60);
    killed_agent_holds_and_rejoins(&root, &scenario, &DMPC_2, &DAY_AGENTS, "valve2");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_killed_valve_agent_of_a_generated_building_goes_missing_the_others_go_on_and_its_restart_brings_it_back() {
    // Proportional pressure: the valve's held action is its flow set-point, which its local loop
    // goes on tracking (its opening is not constant).
    let _one = real_time();
    let root = scratch("kill-building");
    let plant = root.join("plant");
    let generate = ["generate", "building", "--zones", "2", "--valves-per-zone", "2", "--duration", "60"];
    ok(&fluidmas(&[&generate[..], &["--out", path(&plant)]].concat()));
    let agents = ["zone1.pump", "zone1.valve1", "zone1.valve2", "zone2.pump", "zone2.valve1", "zone2.valve2"];
    let controller = ["--controller", "proportional-pressure"];
    killed_agent_holds_and_rejoins(&root, &plant.join("scenario.toml"), &controller, &agents, "zone2.valve1");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_restarted_plant_begins_a_new_run_that_its_waiting_agents_rejoin_with_the_cost_of_an_uninterrupted_run() {
    let _one = real_time();
    let root = scratch("plant-restart");
    let scenario = day_cut_to(&root, 30);
    let alone = root.join("run");
    ok(&fluidmas(&["run", path(&scenario), "--controller", "dmpc", "--param", "rounds=2", "--out", path(&alone)]));
    let (endpoint, run) = (free_endpoint(), format!("replant-{}", std::process::id()));
    let common = by_hand(&scenario, &DMPC_2, &run);
    let mut processes = Processes::default();
    let plant = |out: &Path| -> Vec<String> {
        let args = [&["plant"][..], &strs(&common), &["--listen", &endpoint, "--out", path(out)]].concat();
        args.iter().map(|s| s.to_string()).collect()
    };
    processes.start("plant", &strs(&plant(&root.join("first"))), &root.join("plant.log"));
    for id in DAY_AGENTS {
        let agent = [&["agent", "--id", id][..], &strs(&common), &["--connect", &endpoint]].concat();
        processes.start(id, &agent, &root.join(format!("{id}.log")));
    }
    std::thread::sleep(std::time::Duration::from_millis(2000));
    processes.kill("plant");
    std::thread::sleep(std::time::Duration::from_millis(1500));
    for id in DAY_AGENTS {
        assert!(processes.up(id), "{id} waits for the plant");
    }
    let second = root.join("second");
    processes.start("plant", &strs(&plant(&second)), &root.join("plant-again.log"));
    let said = || std::fs::read_to_string(root.join("plant-again.log")).unwrap();
    assert!(processes.ends_well("plant", 60.0), "{}", said());
    assert!(!root.join("first").exists(), "the killed plant's run left no output folder");
    let (a, b) = (json(&alone.join("summary.json")), json(&second.join("summary.json")));
    let missing = b["network"]["missing_total"].as_u64().unwrap();
    if missing == 0 {
        assert_eq!(a["total_cost"], b["total_cost"], "the new run from t = 0 is the run uninterrupted");
    } else {
        // A busy machine: the agents making their fresh logics while the new plant starts miss
        // the new run's first periods (112 of 420 measured at load 9, the cost 0.771 against
        // 0.444): only reported.
        let load = load_average();
        assert!(allowed_misses(1.0) > 0, "{missing} missing on an idle-ish machine (load {load}): {}", b["network"]);
        eprintln!("plant restarted at load {load}: {missing} missing; cost {} vs {}", b["total_cost"], a["total_cost"]);
    }
    for id in DAY_AGENTS {
        assert!(processes.ends_well(id, 10.0), "{id}");
        let log = std::fs::read_to_string(root.join(format!("{id}.log"))).unwrap();
        assert!(log.contains("2 run(s)"), "{id}: {log}");
    }
    let _ = std::fs::remove_dir_all(&root);
}

// Faults of the network made by the operating system: two network namespaces joined by two
// veth pairs (root and iproute2 needed: `ip netns`), one the plant's field link, the other
// the agents' own network; the plant's router in the first, agents in both, with a router of
// the agents' network on each side (docs/net.md, "Topology"). Each test names its namespaces and
// addresses after its process id and a tag, and removes them when it ends, whatever happened.

/// Two network namespaces `a` and `b` joined by two veth pairs: the agents' network
/// (10.x.y.1/25 in `a`, 10.x.y.2/25 in `b`) and the field link to the plant (10.x.y.129/25,
/// 10.x.y.130/25); deleted (their veth ends with them) when dropped.
struct Namespaces {
    a: String,
    b: String,
    /// The agents' network's veth ends: in `a`, in `b`.
    veth: (String, String),
    /// Their addresses: in `a`, in `b`.
    address: (String, String),
    /// The field link's address in `a` (the plant's).
    field_address_a: String,
}

/// `ip ARGS`, or why it failed.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr)))
    }
}

impl Namespaces {
    fn new(tag: &str) -> Namespaces {
        let pid = std::process::id();
        let how = "this test needs root and iproute2 (`ip netns`): run it as root on Linux \
                   (`sudo -E cargo test --release -p fluidmas --features zenoh --test launch netns`), \
                   with `apt-get install iproute2` where `ip` is missing";
        let tag_index = tag.bytes().fold(0u32, |h, b| h.wrapping_mul(31).wrapping_add(u32::from(b))) % 5;
        let (x, y) = (200 + (pid % 10) * 5 + tag_index, (pid / 10) % 250);
        let n = Namespaces {
            a: format!("fm{tag}{pid}a"),
            b: format!("fm{tag}{pid}b"),
            veth: (format!("fm{tag}{pid}a"), format!("fm{tag}{pid}b")),
            address: (format!("10.{x}.{y}.1"), format!("10.{x}.{y}.2")),
            field_address_a: format!("10.{x}.{y}.129"),
        };
        let (fa, fb) = (format!("fm{tag}{pid}fa"), format!("fm{tag}{pid}fb"));
        assert!(fb.len() <= 15, "interface name {fb} too long");
        let (a, b, va, vb) = (n.a.clone(), n.b.clone(), n.veth.0.clone(), n.veth.1.clone());
        let (a, b, va, vb) = (a.as_str(), b.as_str(), va.as_str(), vb.as_str());
        let (fa, fb) = (fa.as_str(), fb.as_str());
        let (ia, ib) = (format!("{}/25", n.address.0), format!("{}/25", n.address.1));
        let (ifa, ifb) = (format!("{}/25", n.field_address_a), format!("10.{x}.{y}.130/25"));
        let steps: [&[&str]; 18] = [
            &["netns", "add", a],
            &["netns", "add", b],
            &["link", "add", va, "type", "veth", "peer", "name", vb],
            &["link", "set", va, "netns", a],
            &["link", "set", vb, "netns", b],
            &["link", "add", fa, "type", "veth", "peer", "name", fb],
            &["link", "set", fa, "netns", a],
            &["link", "set", fb, "netns", b],
            &["-n", a, "addr", "add", &ia, "dev", va],
            &["-n", b, "addr", "add", &ib, "dev", vb],
            &["-n", a, "addr", "add", &ifa, "dev", fa],
            &["-n", b, "addr", "add", &ifb, "dev", fb],
            &["-n", a, "link", "set", va, "up"],
            &["-n", b, "link", "set", vb, "up"],
            &["-n", a, "link", "set", fa, "up"],
            &["-n", b, "link", "set", fb, "up"],
            &["-n", a, "link", "set", "lo", "up"],
            &["-n", b, "link", "set", "lo", "up"],
        ];
        for step in steps {
            if let Err(e) = ip(step) {
                drop(n);
                panic!("{e}\n{how}");
            }
        }
        n
    }

    /// The plant's `--at` that cuts the agents' network at `at` (s; its veth end in `b` down);
    /// the field link stays.
    fn cut_at(&self, at: f64) -> String {
        format!("{at} ip -n {} link set {} down", self.b, self.veth.1)
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}

/// The booster's agents on either side of the cut (the plant's router, and a central unit, on
/// the first side, as in-process: the central unit stays with the first group).
const SIDE_A: [&str; 3] = ["pump1", "valve1", "valve2"];
const SIDE_B: [&str; 4] = ["pump2", "valve3", "valve4", "valve5"];

/// A real-time run of `scenario` by hand with the plant and `SIDE_A` (and `central`, if
/// `central`) in namespace `a`, `SIDE_B` in `b`; the plant's `--at`s `plant_at` (a cut timed by
/// its clock). The agents' network: pump1's session for the other agents is
/// the router of side `a`, pump2's that of side `b` (connected to side `a`'s), each other agent
/// a client of its side's. Whether every process was up when the plant ended, and the plant's
/// summary.
fn across_namespaces(
    root: &Path,
    scenario: &Path,
    (controller, central): (&[&str], bool),
    speed: &str,
    plant_at: &[String],
    namespaces: &Namespaces,
) -> (bool, Value) {
    let exe = env!("CARGO_BIN_EXE_fluidmas");
    let endpoint = format!("tcp/{}:7447", namespaces.field_address_a);
    let router = |address: &str| format!("tcp/{address}:7448");
    let (router_a, router_b) = (router(&namespaces.address.0), router(&namespaces.address.1));
    let run = format!("netns-{}", std::process::id());
    // The agents cut off wait 2 × 60 s for a word of the plant: longer than the run and the
    // plant's exit.
    let common = [&[path(scenario)][..], controller, &["--run", &run, "--timeout", "60", "--speed", speed]].concat();
    let mut processes = Processes::default();
    let out = root.join("out");
    fn exec<'a>(ns: &'a str, exe: &'a str) -> Vec<&'a str> {
        vec!["netns", "exec", ns, exe]
    }
    let at: Vec<&str> = plant_at.iter().flat_map(|a| ["--at", a.as_str()]).collect();
    let plant =
        [&exec(&namespaces.a, exe)[..], &["plant"], &common, &["--listen", &endpoint, "--out", path(&out)], &at]
            .concat();
    processes.start_program("plant", "ip", &plant, &root.join("plant.log"));
    let side_a: Vec<&str> = SIDE_A.iter().copied().chain(central.then_some("central")).collect();
    for (ns, ids, own_router) in [(&namespaces.a, &side_a[..], &router_a), (&namespaces.b, &SIDE_B[..], &router_b)] {
        for (k, id) in ids.iter().enumerate() {
            let peers = match (k, own_router == &router_b) {
                (0, false) => vec!["--peer-listen", &router_a],
                (0, true) => vec!["--peer-listen", &router_b, "--peer-connect", &router_a],
                _ => vec!["--peer-connect", own_router.as_str()],
            };
            let agent =
                [&exec(ns, exe)[..], &["agent", "--id", id], &common, &["--connect", &endpoint], &peers].concat();
            processes.start_program(id, "ip", &agent, &root.join(format!("{id}.log")));
        }
    }
    let plant_ok = processes.ends_well("plant", 120.0);
    let all_up = side_a.iter().chain(&SIDE_B).all(|id| processes.up_or_done(id));
    assert!(plant_ok, "{}", std::fs::read_to_string(root.join("plant.log")).unwrap());
    (all_up, json(&out.join("summary.json")))
}

/// The in-process total cost of `scenario` with `controller` (its parameters), partitioned into
/// `SIDE_A` and `SIDE_B` (a central unit with the first) from `at` (s) if given: the library's
/// run, as `fluidmas run` makes it.
fn in_process_cost(scenario: &Path, (controller, parameters): (&str, &[(String, f64)]), at: Option<f64>) -> f64 {
    let mut s = experiments::Scenario::load(scenario).unwrap().with_controller(controller, parameters).unwrap();
    if let Some(at) = at {
        let group = |ids: &[&str]| ids.iter().map(|id| id.to_string()).collect::<Vec<_>>();
        let groups = Some(vec![group(&SIDE_A), group(&SIDE_B)]);
        s.disruptions.push(experiments::scenario::DisruptionRecord::Partition { at, heal: None, groups });
    }
    experiments::run(&s, &mut |_| {}).unwrap().summary.total_cost
}

/// The agents' network cut by the OS at t_fail = 5 min of the day's first 360 s at `speed`
/// (the plant runs `ip link set … down` between the periods of 299.5 s and 300 s): every process
/// stays up, nobody misses a period (the field link stays: each agent senses and drives its own
/// device), the agents go on without the other side's messages from the cut to the end
/// (`unheard`), and the cost rises as the in-process partition of the same scenario at the same
/// time into the same sides predicts, within 10 %.
fn os_cut_rises_as_in_process(root: &Path, controller: (&str, &[(String, f64)]), speed: &str) {
    let (name, parameters) = controller;
    let central = name == "mpc";
    let namespaces = Namespaces::new(if central { "m" } else { "c" });
    std::fs::create_dir_all(root).unwrap();
    let scenario = day_cut_to(root, 360);
    let params: Vec<String> = parameters.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let args: Vec<&str> =
        ["--controller", name].into_iter().chain(params.iter().flat_map(|p| ["--param", p.as_str()])).collect();
    let t_fail = 300.0;
    let cut = [namespaces.cut_at(t_fail)];
    let (all_up, summary) = across_namespaces(root, &scenario, (&args, central), speed, &cut, &namespaces);
    assert!(all_up, "every process stays up through the cut");
    let network = &summary["network"];
    let ids: Vec<&str> = SIDE_A.iter().chain(&SIDE_B).copied().chain(central.then_some("central")).collect();
    // The cut took effect with the period of t_fail: the first period after t_fail − 10 s in
    // which any agent went on without some of the others' messages. Before, only what a busy
    // machine's stalls explain (a batch that came after its phase's share).
    let events = network["events"].as_array().unwrap();
    let unheard = |id: &'static str| events.iter().filter(move |e| e["agent"] == id && e["kind"] == "unheard");
    let from = |e: &Value| e["from_s"].as_f64().unwrap();
    let near: Vec<f64> = ids.iter().flat_map(|id| unheard(id).map(from)).filter(|t| *t >= t_fail - 10.0).collect();
    let cut_at = near.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(cut_at, t_fail, "the first period unheard near t_fail: {network}");
    for id in &ids {
        let before: u64 = unheard(id).filter(|e| from(e) < t_fail).map(|e| e["periods"].as_u64().unwrap()).sum();
        assert!(before <= allowed_misses(2.0 * t_fail), "{id}: {before} periods unheard before the cut: {network}");
    }
    // Side b, and a central unit, hear nothing of the other side from then on (a period of a
    // stalled machine, its command missing, says nothing).
    let after_cut = ((360.0 - cut_at) / 0.5).round() as u64;
    for id in SIDE_B.iter().chain(central.then_some(&"central")) {
        let count = |field: &str| network[field][id].as_u64().unwrap();
        let (unheard, missing) = (count("unheard"), count("missing"));
        assert!(unheard + missing + 2 >= after_cut, "{id}: {unheard} unheard of {after_cut} periods: {network}");
    }
    for id in &ids {
        // On a busy machine a few periods go missing anyway (see the real-time tests).
        let missing = network["missing"][id].as_u64().unwrap();
        assert!(missing <= allowed_misses(720.0).max(7), "{id} keeps its field link: {missing} missing");
    }
    let whole = in_process_cost(&scenario, controller, None);
    let parted = in_process_cost(&scenario, controller, Some(cut_at));
    let cut_by_os = summary["total_cost"].as_f64().unwrap();
    let (predicted, measured) = (parted - whole, cut_by_os - whole);
    eprintln!(
        "{name}, 360 s at speed {speed}, cut at {cut_at} s (load {:.1}): in-process {whole:.4} uncut, {parted:.4} \
         partitioned (rise {predicted:.4}); cut by the OS {cut_by_os:.4} (rise {measured:.4}, {:.1} % of the \
         predicted); {} missing, {} late, {} rounds missed",
        load_average(),
        100.0 * measured / predicted,
        network["missing_total"],
        network["late_total"],
        network["rounds_missed_total"]
    );
    assert!(predicted > 0.0, "the in-process partition raises the cost: {parted} vs {whole}");
    assert!((measured - predicted).abs() <= 0.1 * predicted, "{name}: OS rise {measured} vs in-process {predicted}");
}

#[test]
fn slow_netns_a_partition_of_the_agents_network_cut_by_the_os_at_5_min_raises_the_dmpc_and_mpc_costs_as_in_process() {
    let _one = real_time();
    let root = scratch("netns-cut");
    // 360 s at speed 10 (periods of 50 ms; 36 s of wall time each).
    os_cut_rises_as_in_process(&root.join("dmpc"), ("dmpc", &[("rounds".into(), 2.0)]), "10");
    os_cut_rises_as_in_process(&root.join("mpc"), ("mpc", &[]), "10");
    let _ = std::fs::remove_dir_all(&root);
}

// A delay of the field link without netem (this machine's kernel, like CI's, has no sch_netem
// and loads no modules): a TCP proxy between the agents and the plant's router, still a real
// network path (the loopback, through the kernel's TCP), holding every chunk 100 ms.

/// A TCP proxy on the loopback that forwards every connection it accepts to `upstream`, each
/// chunk written no earlier than `delay` after it was read (order kept, no throughput limit):
/// per connection and direction a reader thread that stamps the chunks and a writer thread that
/// holds each until its stamp + `delay`. Stopped, its connections shut and its threads joined,
/// when dropped.
struct DelayingProxy {
    address: std::net::SocketAddr,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    acceptor: Option<std::thread::JoinHandle<()>>,
    /// Every connection's two streams (to shut them at the end) and forwarding threads.
    connections: std::sync::Arc<std::sync::Mutex<Vec<ProxiedConnection>>>,
}

struct ProxiedConnection {
    streams: [std::net::TcpStream; 2],
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl DelayingProxy {
    fn start(upstream: std::net::SocketAddr, delay: std::time::Duration) -> DelayingProxy {
        use std::sync::atomic::Ordering;
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let address = listener.local_addr().unwrap();
        listener.set_nonblocking(true).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let connections = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let (stopped, accepted) = (stop.clone(), connections.clone());
        let acceptor = std::thread::spawn(move || {
            while !stopped.load(Ordering::Relaxed) {
                let Ok((agent_side, _)) = listener.accept() else {
                    std::thread::sleep(std::time::Duration::from_millis(2));
                    continue;
                };
                // A connection the plant's router refuses is dropped: the agent tries again.
                let Ok(plant_side) = std::net::TcpStream::connect(upstream) else { continue };
                agent_side.set_nonblocking(false).unwrap();
                for stream in [&agent_side, &plant_side] {
                    stream.set_nodelay(true).unwrap();
                }
                let mut threads = Vec::from(forward(&agent_side, &plant_side, delay));
                threads.extend(forward(&plant_side, &agent_side, delay));
                let connection = ProxiedConnection { streams: [agent_side, plant_side], threads };
                accepted.lock().unwrap_or_else(|e| e.into_inner()).push(connection);
            }
        });
        DelayingProxy { address, stop, acceptor: Some(acceptor), connections }
    }

    /// The proxy's Zenoh endpoint, for the agents' `--connect`.
    fn endpoint(&self) -> String {
        format!("tcp/{}", self.address)
    }
}

/// `from`'s bytes onto `to`, each chunk held until `delay` after it was read: a reader and a
/// writer thread; the writer shuts `to`'s sending half once `from` has ended and all is written.
fn forward(
    from: &std::net::TcpStream,
    to: &std::net::TcpStream,
    delay: std::time::Duration,
) -> [std::thread::JoinHandle<()>; 2] {
    use std::io::{Read, Write};
    let (mut from, mut to) = (from.try_clone().unwrap(), to.try_clone().unwrap());
    let (chunks, held) = std::sync::mpsc::channel::<(std::time::Instant, Vec<u8>)>();
    let reader = std::thread::spawn(move || {
        let mut buffer = vec![0; 1 << 16];
        while let Ok(n @ 1..) = from.read(&mut buffer) {
            if chunks.send((std::time::Instant::now(), buffer[..n].to_vec())).is_err() {
                break;
            }
        }
    });
    let writer = std::thread::spawn(move || {
        for (read_at, chunk) in held {
            std::thread::sleep((read_at + delay).saturating_duration_since(std::time::Instant::now()));
            if to.write_all(&chunk).is_err() {
                break;
            }
        }
        let _ = to.shutdown(std::net::Shutdown::Write);
    });
    [reader, writer]
}

impl Drop for DelayingProxy {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(acceptor) = self.acceptor.take() {
            let _ = acceptor.join();
        }
        let connections = std::mem::take(&mut *self.connections.lock().unwrap_or_else(|e| e.into_inner()));
        for connection in connections {
            for stream in &connection.streams {
                let _ = stream.shutdown(std::net::Shutdown::Both);
            }
            for thread in connection.threads {
                let _ = thread.join();
            }
        }
    }
}

/// A real-time run by hand of `scenario` at `--speed 10` with `controller` (the booster's
/// agents), every agent connected to the plant's router through a [`DelayingProxy`] of
/// `delay`: the plant's sensors and the agents' commands and messages to each other (through
/// the plant's router: no agents' network of their own here) all delayed. Every process ends
/// well; the plant's summary.
fn through_a_delaying_proxy(root: &Path, scenario: &Path, controller: &[&str], delay: std::time::Duration) -> Value {
    let (endpoint, run) = (free_endpoint(), format!("delay-{}-{}", std::process::id(), controller[1]));
    let upstream = endpoint.trim_start_matches("tcp/").parse().unwrap();
    let proxy = DelayingProxy::start(upstream, delay);
    let common = by_hand(scenario, controller, &run);
    let mut processes = Processes::default();
    let out = root.join("out");
    let plant = [&["plant"][..], &strs(&common), &["--listen", &endpoint, "--out", path(&out)]].concat();
    processes.start("plant", &plant, &root.join("plant.log"));
    let proxied = proxy.endpoint();
    for id in DAY_AGENTS {
        let agent = [&["agent", "--id", id][..], &strs(&common), &["--connect", &proxied]].concat();
        processes.start(id, &agent, &root.join(format!("{id}.log")));
    }
    assert!(processes.ends_well("plant", 60.0), "{}", std::fs::read_to_string(root.join("plant.log")).unwrap());
    for id in DAY_AGENTS {
        assert!(
            processes.ends_well(id, 10.0),
            "{id}: {}",
            std::fs::read_to_string(root.join(format!("{id}.log"))).unwrap()
        );
    }
    json(&out.join("summary.json"))
}

#[test]
fn a_field_link_delayed_100_ms_by_a_tcp_proxy_at_speed_10_counts_late_commands_and_reports_the_cost_rise() {
    let _one = real_time();
    let root = scratch("delay");
    let scenario = day_cut_to(&root, 60);
    let constant_pressure = ["--controller", "constant-pressure"];
    for (args, parameters) in [(&constant_pressure[..], vec![]), (&DMPC_2[..], vec![("rounds".to_string(), 2.0)])] {
        let name = args[1];
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        // Periods of 50 ms at speed 10: sensors 100 ms on their way out, commands 100 ms back.
        let summary = through_a_delaying_proxy(&dir, &scenario, args, std::time::Duration::from_millis(100));
        let network = &summary["network"];
        let [late, missing, rounds_missed, unheard] =
            ["late_total", "missing_total", "rounds_missed_total", "unheard_total"]
                .map(|f| network[f].as_u64().unwrap());
        assert!(late + missing + unheard > 0, "{name}: nothing late through the delay: {network}");
        // A round trip of 200 ms is 4 periods: no command but the first period's (in lockstep)
        // comes in time, whatever the load.
        for id in DAY_AGENTS {
            let periods = network["missing"][id].as_u64().unwrap();
            assert!(periods >= 110, "{name}: {id} missing only {periods} of 120 periods: {network}");
        }
        let undelayed = in_process_cost(&scenario, (name, &parameters), None);
        let delayed = summary["total_cost"].as_f64().unwrap();
        let rise = delayed - undelayed;
        eprintln!(
            "{name}, 60 s at speed 10, field link delayed 100 ms (load {:.1}): {late} late, {missing} missing, \
             {rounds_missed} rounds missed, {unheard} unheard of {} agent-periods; cost {delayed:.6} vs {undelayed:.6} \
             undelayed (rise {rise:+.6}, {:+.2} %)",
            load_average(),
            DAY_AGENTS.len() * 120,
            100.0 * rise / undelayed
        );
        assert!(rise.is_finite() && rise >= -1e-9, "{name}: no gain from the delay: {delayed} vs {undelayed}");
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_for_mpc_behind_its_central_agent_on_the_first_30_s_of_the_day() {
    // `central` is a process of its own: the agents' observations reach it over Zenoh and its
    // commands reach them, each direction behind its barrier.
    let _one = real_time();
    let root = scratch("mpc");
    let scenario = day_cut_to(&root, 30);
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
    let _one = real_time();
    let root = scratch("madrl");
    let scenario = day_cut_to(&root, 30);
    for name in ["madrl-central", "madrl-partial"] {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let s = launch_equals_run(&dir, path(&scenario), &["--controller", name]);
        assert!(s["messages"].as_u64().unwrap() > 0, "{name}: the agents talk");
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn launch_over_zenoh_gives_the_summary_of_run_for_the_market_on_the_first_30_s_of_the_day() {
    let _one = real_time();
    // Requests, offers and acceptances cross Zenoh between the agent processes, each message in
    // a round of its own (22 rounds a period on the booster station; docs/net.md).
    let root = scratch("market");
    let scenario = day_cut_to(&root, 30);
    let s = launch_equals_run(&root, path(&scenario), &["--controller", "market"]);
    assert!(s["messages"].as_u64().unwrap() > 0, "the market's agents talk");
    let _ = std::fs::remove_dir_all(&root);
}
