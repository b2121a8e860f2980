//! `fluidmas generate` end to end: a generated plant runs under a controller, its files are the
//! same for the same arguments, a non-empty folder is refused; `fluidmas profile --network`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fluidmas(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

fn ok(out: &std::process::Output) {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A fresh folder for one test.
fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fluidmas-generate-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap()
}

#[test]
fn end_to_end_a_generated_building_runs_under_constant_pressure() {
    let root = scratch("building");
    let plant = root.join("plant");
    let plant_arg = plant.to_str().unwrap();
    let args = ["generate", "building", "--zones", "3", "--valves-per-zone", "4", "--duration", "120"];
    ok(&fluidmas(&[&args[..], &["--out", plant_arg]].concat()));
    let network = read(&plant, "network.toml");
    assert!(network.contains("id = \"zone3.pump\"") && network.contains("id = \"zone3.valve4\""), "{network}");
    let profile = read(&plant, "profile.csv");
    let header = profile.lines().find(|l| !l.starts_with('#')).unwrap();
    let columns: Vec<String> = (1..=3).flat_map(|z| (1..=4).map(move |v| format!("zone{z}.valve{v}"))).collect();
    assert_eq!(header, format!("time_s,{}", columns.join(",")));

    // The same arguments, the same files; a non-empty folder is refused without --force.
    let again = root.join("again");
    ok(&fluidmas(&[&args[..], &["--out", again.to_str().unwrap()]].concat()));
    for name in ["network.toml", "profile.csv"] {
        assert_eq!(read(&again, name), read(&plant, name), "{name}");
    }
    let refused = fluidmas(&[&args[..], &["--out", plant_arg]].concat());
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--force"));
    ok(&fluidmas(&[&args[..], &["--out", plant_arg, "--force"]].concat()));

    let run = root.join("run");
    let scenario = plant.join("scenario.toml");
    let out = fluidmas(&[
        "run",
        scenario.to_str().unwrap(),
        "--controller",
        "constant-pressure",
        "--out",
        run.to_str().unwrap(),
    ]);
    ok(&out);
    let summary: serde_json::Value = serde_json::from_str(&read(&run, "summary.json")).unwrap();
    let cost = summary["total_cost"].as_f64().expect("a total cost");
    assert!(cost.is_finite() && cost > 0.0, "{cost}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn parallel_pumps_and_districts_are_generated_and_bad_sizes_named() {
    let root = scratch("families");
    let set = root.join("set");
    ok(&fluidmas(&["generate", "building", "--zones", "2", "--parallel-pumps", "2", "--out", set.to_str().unwrap()]));
    let network = read(&set, "network.toml");
    assert!(network.contains("id = \"zone2.pump2\"") && !network.contains("id = \"zone2.pump\""));
    let district = root.join("district");
    ok(&fluidmas(&["generate", "district", "--buildings", "3", "--out", district.to_str().unwrap()]));
    let network = read(&district, "network.toml");
    assert!(network.contains("id = \"main.pipe3\"") && network.contains("id = \"b3.zone2.valve3\""));
    let scenario = read(&district, "scenario.toml");
    assert!(scenario.contains("network = \"network.toml\"") && scenario.contains("profile = \"profile.csv\""));

    let bad = fluidmas(&["generate", "district", "--buildings", "1", "--out", root.join("x").to_str().unwrap()]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("buildings") && err.contains("at least 2"), "{err}");
    assert!(!root.join("x").exists(), "no folder for a refused plant");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn the_day_profile_takes_any_network_and_stays_the_shipped_one_for_the_booster_station() {
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/profiles/day30min.csv");
    let out = fluidmas(&["profile", "day", "--seed", "2024"]);
    ok(&out);
    assert_eq!(String::from_utf8_lossy(&out.stdout), std::fs::read_to_string(shipped).unwrap());
    let net = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/booster_station.toml");
    let out = fluidmas(&["profile", "day", "--seed", "2024", "--network", net]);
    ok(&out);
    assert_eq!(String::from_utf8_lossy(&out.stdout), std::fs::read_to_string(shipped).unwrap());

    let root = scratch("profile");
    let plant = root.join("plant");
    ok(&fluidmas(&[
        "generate",
        "building",
        "--zones",
        "2",
        "--valves-per-zone",
        "2",
        "--out",
        plant.to_str().unwrap(),
    ]));
    let network = plant.join("network.toml");
    let out = fluidmas(&["profile", "day", "--network", network.to_str().unwrap(), "--peak", "0.3"]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("time_s,zone1.valve1,zone1.valve2,zone2.valve1,zone2.valve2\n"), "{text}");
    assert!(text.contains("peak=0.3"));
    let bad = fluidmas(&["profile", "day", "--peak=0"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--peak"));
    std::fs::remove_dir_all(&root).unwrap();
}
