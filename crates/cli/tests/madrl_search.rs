//! `fluidmas train madrl --search N` end to end on a generated building: the search folder's
//! files, the trial kept is the cheapest, its policy runs on the plant at that cost, the same
//! seed gives the same trials, and a search without an evaluation scenario is refused before
//! anything is trained.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fluidmas(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

fn ok(out: &Output) {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The rows of `search.csv` as text fields, the wall time (the last column) left out (no field
/// of this search is quoted: numbers and plain words).
fn search_rows(dir: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("search.csv")).unwrap();
    let mut lines = text.lines().map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
    let header = lines.next().unwrap_or_default();
    let rows = lines.map(|mut r| {
        r.pop();
        r
    });
    (header, rows.collect())
}

#[test]
fn train_madrl_search_keeps_the_cheapest_trial_whose_policy_runs_at_its_cost() {
    let root: PathBuf = std::env::temp_dir().join(format!("fluidmas-cli-search-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let plant = root.join("plant");
    let generate = ["generate", "building", "--zones", "1", "--valves-per-zone", "2", "--duration", "10"];
    ok(&fluidmas(&[&generate[..], &["--out", path(&plant)]].concat()));
    let (network, scenario) = (plant.join("network.toml"), plant.join("scenario.toml"));
    let search = |out: &Path| {
        let args = ["train", "madrl", "--search", "2", "--episodes", "48", "--seed", "3", "--observation", "central"];
        let space = ["--param", "pi_lr=log:1e-4..1e-2", "--param", "actions=setpoint", "--param", "levels=6"];
        let evaluate = ["--evaluate", path(&scenario), "--evaluate-every", "12", "--network", path(&network)];
        ok(&fluidmas(&[&args[..], &space, &evaluate, &["--out", path(out)]].concat()));
    };
    let first = root.join("search");
    search(&first);
    for name in ["search.svg", "search.png", "policy.safetensors", "trials/0/training.json", "trials/1/curve.csv"] {
        assert!(first.join(name).is_file(), "{name} missing");
    }
    let (header, rows) = search_rows(&first);
    let column = |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("{name}: {header:?}"));
    assert_eq!(rows.len(), 2, "{rows:?}");
    assert_eq!(rows.iter().map(|r| r[column("seed")].as_str()).collect::<Vec<_>>(), ["3", "4"]);
    assert!(rows.iter().all(|r| r[column("actions")] == "setpoint" && r[column("levels")] == "6"), "{rows:?}");
    let rates: Vec<f64> = rows.iter().map(|r| r[column("pi_lr")].parse().unwrap()).collect();
    assert!(rates.iter().all(|r| (1e-4..1e-2).contains(r)) && rates[0] != rates[1], "{rates:?}");
    let costs: Vec<f64> = rows.iter().map(|r| r[column("best_day_cost")].parse().unwrap()).collect();
    let best = costs.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(best.is_finite() && best > 0.0, "{costs:?}");

    // The kept policy is the cheapest trial's: a run of it on the plant costs what the trial's
    // evaluation measured.
    let out = root.join("run");
    let policy = format!("policy={}", path(&first.join("policy.safetensors")));
    ok(&fluidmas(&["run", path(&scenario), "--controller", "madrl-central", "--param", &policy, "--out", path(&out)]));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let cost = summary["total_cost"].as_f64().unwrap();
    assert!((cost - best).abs() <= 1e-4 * best, "run {cost} vs best trial {best} of {costs:?}");

    // The same seed: the same trials, and the same policy.
    let again = root.join("again");
    search(&again);
    assert_eq!(search_rows(&again), (header, rows));
    let bytes = |dir: &Path| std::fs::read(dir.join("policy.safetensors")).unwrap();
    assert!(bytes(&again) == bytes(&first), "the same seed gave another policy file");

    // Without an evaluation scenario there is nothing to rank the trials by: refused, nothing written.
    let refused = root.join("refused");
    let bare = ["train", "madrl", "--observation", "central", "--search", "2", "--episodes", "48"];
    let bare = [&bare[..], &["--network", path(&network)]].concat();
    let out = fluidmas(&[&bare[..], &["--out", path(&refused)]].concat());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--evaluate"), "{err}");
    assert!(!refused.exists(), "a refused search left {}", refused.display());
    std::fs::remove_dir_all(&root).unwrap();
}
