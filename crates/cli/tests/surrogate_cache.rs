//! The surrogate cache end to end: `fluidmas surrogate train NET` writes the surrogate beside the
//! network file, `fluidmas controllers --network NET` says whether mpc trains one on first use or
//! finds it cached, and `fluidmas run` with mpc uses the cached one or trains it.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fluidmas(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

fn ok(out: &std::process::Output) {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A generated building of `zones` × 2 valves in a fresh folder, its scenario `duration` s long.
fn building(tag: &str, zones: usize, duration: f64) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fluidmas-surrogate-cache-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let (zones, duration) = (zones.to_string(), duration.to_string());
    let args = ["generate", "building", "--zones", &zones, "--valves-per-zone", "3", "--duration", &duration];
    ok(&fluidmas(&[&args[..], &["--out", dir.to_str().unwrap()]].concat()));
    dir
}

/// The verdict of controller `name` in `fluidmas controllers --network NET`.
fn verdict(net: &Path, name: &str) -> String {
    let out = fluidmas(&["controllers", "--network", net.to_str().unwrap()]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let section = text.split("applies to network").nth(1).expect("an applicability section").to_string();
    section
        .lines()
        .find_map(|l| {
            l.trim_start().strip_prefix(name).filter(|rest| rest.starts_with(' ')).map(|r| r.trim().to_string())
        })
        .unwrap_or_else(|| panic!("no line for {name} in {section}"))
}

/// The cache files beside the network file.
fn cached(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("network.surrogate-"))
        .collect();
    files.sort();
    files
}

fn total_cost(run: &Path) -> f64 {
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    summary["total_cost"].as_f64().expect("a total cost")
}

#[test]
fn surrogate_train_net_fills_the_cache_that_controllers_and_run_find() {
    let dir = building("train", 1, 5.0);
    let net = dir.join("network.toml");
    let mpc = verdict(&net, "mpc");
    assert!(mpc.starts_with("yes (trains a surrogate on first use, about "), "{mpc}");
    assert!(mpc.contains(&dir.join("network.surrogate-").display().to_string()), "{mpc}");
    let small = ["--samples", "500", "--epochs", "2", "--hidden", "6,6"];
    ok(&fluidmas(&[&["surrogate", "train", net.to_str().unwrap()][..], &small[..]].concat()));
    let files = cached(&dir);
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(mpc.contains(&files[0].display().to_string()), "{mpc} names another file than {files:?}");
    assert_eq!(verdict(&net, "mpc"), format!("yes (cached surrogate {})", files[0].display()));
    assert_eq!(verdict(&net, "optimal"), format!("yes (cached surrogate {})", files[0].display()));
    let written = std::fs::metadata(&files[0]).unwrap().modified().unwrap();
    let run = dir.join("run");
    let scenario = dir.join("scenario.toml");
    ok(&fluidmas(&["run", scenario.to_str().unwrap(), "--controller", "mpc", "--out", run.to_str().unwrap()]));
    assert!(total_cost(&run).is_finite());
    assert_eq!(std::fs::metadata(&files[0]).unwrap().modified().unwrap(), written, "the run trained again");
    // `--network NET` names the network as well; without any network there is nothing to cache beside.
    let out = dir.join("explicit.json");
    ok(&fluidmas(
        &[
            &["surrogate", "train", "--network", net.to_str().unwrap()][..],
            &small[..],
            &["--out", out.to_str().unwrap()],
        ]
        .concat(),
    ));
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&files[0]).unwrap(), "same sizes and seed, same file");
    let refused = fluidmas(&[&["surrogate", "train"][..], &small[..]].concat());
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("--out"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The surrogate of a 2-zone building at the plant's sizes, trained on first use by the run
/// itself, is good enough for MPC to beat constant pressure over the first minute of the day.
#[test]
fn slow_mpc_trains_its_surrogate_on_first_use_and_beats_constant_pressure_on_a_2_zone_building() {
    let dir = building("mpc", 2, 60.0);
    let scenario = dir.join("scenario.toml");
    let run = |controller: &str| {
        let out = dir.join(controller);
        ok(&fluidmas(&["run", scenario.to_str().unwrap(), "--controller", controller, "--out", out.to_str().unwrap()]));
        total_cost(&out)
    };
    let constant = run("constant-pressure");
    assert!(cached(&dir).is_empty());
    let mpc = run("mpc");
    assert_eq!(cached(&dir).len(), 1, "the surrogate is cached beside the network");
    eprintln!("2-zone building, 60 s: mpc {mpc:.4}, constant pressure {constant:.4}");
    assert!(mpc < constant, "mpc {mpc} vs constant pressure {constant}");
    std::fs::remove_dir_all(&dir).ok();
}
