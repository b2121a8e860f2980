//! The `fluidmas` binary on EPANET networks: `solve`, `simulate` and `convert` on `.inp` files.

use std::path::PathBuf;
use std::process::{Command, Output};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks");

fn fluidmas(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

fn ok(out: &Output) -> String {
    assert!(out.status.success(), "failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fluidmas-epanet-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The link flows (m³/h) of `fluidmas solve NET --format json`, by link id.
fn flows(network: &str) -> Vec<(String, f64)> {
    let report: serde_json::Value =
        serde_json::from_str(&ok(&fluidmas(&["solve", network, "--format", "json"]))).unwrap();
    let mut flows: Vec<(String, f64)> = report["links"]
        .as_object()
        .expect("links by id")
        .iter()
        .map(|(id, l)| (id.clone(), l["flow"].as_f64().expect("a flow")))
        .collect();
    flows.sort_by(|a, b| a.0.cmp(&b.0));
    flows
}

#[test]
fn net1_solves_and_runs_its_day_with_its_controls() {
    let net1 = format!("{DATA}/epanet/Net1.inp");
    let table = ok(&fluidmas(&["solve", &net1]));
    assert!(table.contains("Net1") && table.contains("converged"), "{table}");
    let dir = scratch("net1");
    let csv = dir.join("net1.csv");
    ok(&fluidmas(&["simulate", &net1, "--out", csv.to_str().unwrap()]));
    let mut reader = csv::Reader::from_path(&csv).unwrap();
    let header = reader.headers().unwrap().clone();
    let column = |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (time, level, pump) = (column("time_s"), column("2.level_m"), column("9.status"));
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.first().unwrap()[time].parse::<u64>().unwrap(), 0);
    assert_eq!(rows.last().unwrap()[time].parse::<u64>().unwrap(), 86_400, "Net1 runs 24 h");
    let levels: Vec<f64> = rows.iter().map(|r| r[level].parse().unwrap()).collect();
    // Tank 2 holds 100 to 150 ft of water; Net1's controls start pump 9 below 110 ft and stop it
    // above 140 ft.
    let within = |l: &f64| (100.0 * 0.3048 - 1e-9..=150.0 * 0.3048 + 1e-9).contains(l);
    assert!(levels.iter().all(within), "tank 2 within its levels (m): {levels:?}");
    let statuses: Vec<&str> = rows.iter().map(|r| &r[pump]).collect();
    assert!(
        statuses.contains(&"closed") && statuses.contains(&"open"),
        "pump 9 switched by its controls: {statuses:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_booster_station_converted_to_inp_and_back_solves_to_the_same_flows() {
    let dir = scratch("convert");
    let toml = format!("{DATA}/booster_station.toml");
    let inp = dir.join("booster.inp");
    let back = dir.join("booster.toml");
    ok(&fluidmas(&["convert", &toml, inp.to_str().unwrap()]));
    ok(&fluidmas(&["convert", inp.to_str().unwrap(), back.to_str().unwrap()]));
    let again = fluidmas(&["convert", &toml, inp.to_str().unwrap()]);
    assert!(!again.status.success() && String::from_utf8_lossy(&again.stderr).contains("--force"));
    let original = flows(&toml);
    for file in [&inp, &back] {
        let converted = flows(file.to_str().unwrap());
        for (id, q) in &original {
            let (_, q2) = converted.iter().find(|(i, _)| i == id).unwrap_or_else(|| panic!("{id} kept in {file:?}"));
            assert!((q - q2).abs() <= 1e-5, "{id}: {q} vs {q2} in {}", file.display());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_inp_with_a_schedule_is_not_silently_cut_to_a_toml_network() {
    let dir = scratch("schedule");
    let net1 = format!("{DATA}/epanet/Net1.inp");
    let toml = dir.join("net1.toml");
    let refused = fluidmas(&["convert", &net1, toml.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && err.contains("2 controls") && err.contains("--network-only"), "{err}");
    assert!(!toml.exists());
    ok(&fluidmas(&["convert", &net1, toml.to_str().unwrap(), "--network-only"]));
    let lps = dir.join("net1-lps.inp");
    ok(&fluidmas(&["convert", &net1, lps.to_str().unwrap(), "--flow-units", "LPS"]));
    assert!(std::fs::read_to_string(&lps).unwrap().lines().any(|l| l.split_whitespace().eq(["UNITS", "LPS"])));
    let (a, b) = (flows(&net1), flows(lps.to_str().unwrap()));
    for ((id, q), (_, q2)) in a.iter().zip(&b) {
        assert!((q - q2).abs() <= 1e-6 * q.abs().max(1.0), "{id}: {q} m³/h from GPM, {q2} from LPS");
    }
    let bad = fluidmas(&["convert", &net1, lps.to_str().unwrap(), "--force", "--flow-units", "furlongs"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not an EPANET flow unit"));
    let _ = std::fs::remove_dir_all(&dir);
}
