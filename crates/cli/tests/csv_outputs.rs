//! Ids holding commas and double quotes: every CSV file the `fluidmas` binary writes reads back
//! with a CSV reader, its header names the ids as the network file spells them, and every row
//! has one number per column.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The booster station's valve 1, pump 2 and junction j1, renamed.
const VALVE1: &str = r#"valve "1", upper"#;
const PUMP2: &str = r#"pump "2", upper"#;
const J1: &str = r#"j,1 "lower""#;

const PUMPS: [&str; 2] = ["pump1", PUMP2];
const VALVES: [&str; 5] = [VALVE1, "valve2", "valve3", "valve4", "valve5"];

fn data(path: &str) -> String {
    std::fs::read_to_string(format!("{}/../../data/{path}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn fluidmas(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs");
    assert!(out.status.success(), "fluidmas {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// A fresh folder holding `net.toml` (the booster station with the renamed ids), `prof.csv` (the
/// start-up profile, valve 1's column under its new id) and `startup.toml` (the start-up
/// scenario on those two).
fn setup(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fluidmas-csv-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let net = data("networks/booster_station.toml")
        .replace(r#"id = "valve1""#, &format!("id = '{VALVE1}'"))
        .replace(r#"id = "pump2""#, &format!("id = '{PUMP2}'"))
        .replace(r#""j1""#, &format!("'{J1}'"));
    assert_eq!(net.matches(J1).count(), 4, "j1: its node and three links");
    std::fs::write(dir.join("net.toml"), net).unwrap();
    let profile = data("profiles/startup30s.csv").replace("time_s,valve1,", r#"time_s,"valve ""1"", upper","#);
    assert!(profile.contains(r#""valve ""1"", upper""#));
    std::fs::write(dir.join("prof.csv"), profile).unwrap();
    let scenario = data("scenarios/startup30s.toml")
        .replace("../networks/booster_station.toml", "net.toml")
        .replace("../profiles/startup30s.csv", "prof.csv");
    std::fs::write(dir.join("startup.toml"), scenario).unwrap();
    dir
}

fn arg(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// Header and records of a CSV file; every record has as many fields as the header.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut reader = csv::ReaderBuilder::new().flexible(true).from_path(path).unwrap();
    let header: Vec<String> = reader.headers().unwrap().iter().map(str::to_string).collect();
    let rows: Vec<Vec<String>> = reader.records().map(|r| r.unwrap().iter().map(str::to_string).collect()).collect();
    assert!(!rows.is_empty(), "{}: no rows", path.display());
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), header.len(), "{}, row {}: {row:?}", path.display(), k + 1);
    }
    (header, rows)
}

/// The records of a CSV file with exactly the header `expected`, every field a finite number.
fn read_numbers(path: &Path, expected: &[String]) -> Vec<Vec<f64>> {
    let (header, rows) = read_csv(path);
    assert_eq!(header, expected, "{}", path.display());
    rows.iter()
        .map(|row| {
            row.iter()
                .map(|x| {
                    let v: f64 = x.parse().unwrap_or_else(|_| panic!("{}: '{x}' is not a number", path.display()));
                    assert!(v.is_finite(), "{}: {x}", path.display());
                    v
                })
                .collect()
        })
        .collect()
}

fn owned(names: &[&str]) -> Vec<String> {
    names.iter().map(|n| n.to_string()).collect()
}

/// `timeseries.csv`'s columns for the renamed station (docs/scenarios.md, outputs of a run).
fn timeseries_header() -> Vec<String> {
    let mut header = owned(&["time_s"]);
    for id in PUMPS {
        for c in ["flow_m3h", "command", "setting", "pressure_bar", "power_w", "cost", "messages", "bytes"] {
            header.push(format!("{id}.{c}"));
        }
    }
    for id in VALVES {
        for c in ["demand_m3h", "flow_m3h", "command", "setting", "pressure_bar", "cost", "messages", "bytes"] {
            header.push(format!("{id}.{c}"));
        }
    }
    header.extend(owned(&["global_cost", "messages", "bytes", "compute_time_s"]));
    header
}

/// A run's `timeseries.csv`: the expected columns, numbers, and valve 1's demand read from its
/// quoted profile column (0 before 1 s, 0.5 m³/h from then on).
fn check_timeseries(path: &Path) {
    let rows = read_numbers(path, &timeseries_header());
    assert_eq!(rows.len(), 60, "{}", path.display());
    let demand = timeseries_header().iter().position(|h| *h == format!("{VALVE1}.demand_m3h")).unwrap();
    for row in &rows {
        let expected = if row[0] >= 1.0 { 0.5 } else { 0.0 };
        assert_eq!(row[demand], expected, "{}: t = {}", path.display(), row[0]);
    }
}

#[test]
fn end_to_end_run_writes_parseable_time_series_and_negotiation_log() {
    let dir = setup("run");
    let scenario = dir.join("startup.toml");
    fluidmas(&["run", arg(&scenario), "--out", arg(&dir.join("cp"))]);
    check_timeseries(&dir.join("cp/timeseries.csv"));

    fluidmas(&["run", arg(&scenario), "--controller", "market", "--out", arg(&dir.join("market"))]);
    check_timeseries(&dir.join("market/timeseries.csv"));
    let (header, rows) = read_csv(&dir.join("market/negotiation.csv"));
    let columns = ["time_s", "round", "bidding_round", "buyer", "seller", "flow_m3h", "price", "budget", "accepted"];
    assert_eq!(header, owned(&columns));
    let agents: Vec<&str> = PUMPS.iter().chain(&VALVES).copied().collect();
    for row in &rows {
        assert!(agents.contains(&row[3].as_str()) && agents.contains(&row[4].as_str()), "{row:?}");
        for (k, x) in row.iter().enumerate().filter(|&(k, _)| k != 3 && k != 4) {
            let offer_seen = k == 2 && x.is_empty();
            let pump_budget = k == 7 && PUMPS.contains(&row[3].as_str()) && x == "inf";
            assert!(offer_seen || pump_budget || x.parse::<f64>().is_ok_and(f64::is_finite), "{row:?}");
        }
    }
    assert!(rows.iter().any(|r| r[3] == VALVE1), "valve 1 buys");
    assert!(rows.iter().any(|r| r[3] == PUMP2 && r[8] == "1"), "pump 2 buys once valve 5 demands");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn end_to_end_sweep_writes_parseable_tables() {
    let dir = setup("sweep");
    let out = dir.join("disruption");
    fluidmas(&[
        "sweep",
        "disruption",
        arg(&dir.join("startup.toml")),
        "--central",
        "--t-fail",
        "0.2",
        "--out",
        arg(&out),
    ]);
    let columns = ["t_fail_min", "total_cost", "energy_kwh", "flow_deviation_mean", "relative_cost"];
    let rows = read_numbers(&out.join("sweep.csv"), &owned(&columns));
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0][0], 0.2);
    check_timeseries(&out.join("undisrupted/timeseries.csv"));
    check_timeseries(&out.join("t_fail_0.2min/timeseries.csv"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn end_to_end_simulate_writes_a_parseable_time_series() {
    let dir = setup("simulate");
    let csv = dir.join("run.csv");
    let set_valve = format!("{VALVE1}.opening=0.3");
    let set_pump = format!("{PUMP2}.speed=0.8");
    let net = dir.join("net.toml");
    fluidmas(&["simulate", arg(&net), "--duration", "10", "--set", &set_valve, "--set", &set_pump, "--out", arg(&csv)]);
    let nodes = ["tank", "j0", J1, "j2", "j3", "j3b", "j4", "j5"]
        .into_iter()
        .map(String::from)
        .chain((1..=5).flat_map(|k| [format!("tap{k}"), format!("out{k}")]));
    let links = ["pump1", "riser1", "riser2", "riser3", PUMP2, "riser4", "riser5"]
        .into_iter()
        .map(String::from)
        .chain(VALVES.iter().enumerate().flat_map(|(k, v)| [v.to_string(), format!("consumer{}", k + 1)]));
    let links: Vec<String> = links.collect();
    let mut header = owned(&["time_s"]);
    header.extend(nodes.map(|n| format!("{n}.pressure_bar")));
    header.extend(links.iter().map(|l| format!("{l}.flow_m3h")));
    for l in &links {
        if PUMPS.contains(&l.as_str()) {
            header.extend([format!("{l}.speed"), format!("{l}.power_w")]);
        } else if VALVES.contains(&l.as_str()) {
            header.push(format!("{l}.opening"));
        }
    }
    let rows = read_numbers(&csv, &header);
    assert_eq!(rows.len(), 21, "t = 0, 0.5, …, 10 s");
    let last = rows.last().unwrap();
    let at = |column: String| last[header.iter().position(|h| *h == column).unwrap()];
    assert!((at(format!("{VALVE1}.opening")) - 0.3).abs() < 1e-6, "valve 1 arrived at 0.3");
    assert!((at(format!("{PUMP2}.speed")) - 0.8).abs() < 1e-6, "pump 2 arrived at 0.8");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn end_to_end_training_writes_parseable_data_and_its_policy_runs() {
    let dir = setup("train");
    let (net, dataset) = (dir.join("net.toml"), dir.join("dataset.csv"));
    let surrogate = dir.join("surrogate.json");
    let args = ["--samples", "200", "--epochs", "1", "--hidden", "8"];
    let mut train = vec!["surrogate", "train", "--network", arg(&net), "--dataset", arg(&dataset)];
    train.extend(args.iter().chain(&["--out", arg(&surrogate)]));
    fluidmas(&train);
    let agents: Vec<&str> = PUMPS.iter().chain(&VALVES).copied().collect();
    let header: Vec<String> =
        agents.iter().map(|a| format!("u_{a}")).chain(agents.iter().map(|a| format!("y_{a}"))).collect();
    assert_eq!(read_numbers(&dataset, &header).len(), 200);

    let madrl = dir.join("madrl");
    let scenario = dir.join("startup.toml");
    // one round, evaluated on the start-up: every field of the curve is a number
    let train = ["train", "madrl", "--observation", "partial", "--episodes", "12", "--seed", "1"];
    let evaluate = ["--evaluate", arg(&scenario), "--evaluate-every", "12"];
    fluidmas(&[&train[..], &evaluate, &["--network", arg(&net), "--out", arg(&madrl)]].concat());
    let columns = [
        "episode",
        "reward",
        "env_steps",
        "updates",
        "wall_s",
        "critic_loss",
        "policy_loss",
        "day_cost",
        "day_flow_deviation",
        "target_day_cost",
    ];
    assert!(!read_numbers(&madrl.join("curve.csv"), &owned(&columns)).is_empty());
    // The policy file keeps the ids: the controller accepts it for the renamed station.
    let policy = format!("policy={}", arg(&madrl.join("policy.safetensors")));
    let out = dir.join("run");
    fluidmas(&["run", arg(&scenario), "--controller", "madrl-partial", "--param", &policy, "--out", arg(&out)]);
    check_timeseries(&out.join("timeseries.csv"));
    std::fs::remove_dir_all(&dir).unwrap();
}
