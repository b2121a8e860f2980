//! The `fluidmas` binary on inputs a new user gets wrong, and output folders a user can trust:
//! a folder appears only when complete, and a non-empty one is replaced only with `--force`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const NET: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/booster_station.toml");
const STARTUP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/startup30s.toml");

fn fluidmas(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A fresh, empty folder for one test.
fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fluidmas-inputs-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}

#[test]
fn a_non_empty_out_is_refused_without_force_and_replaced_with_it() {
    let dir = scratch("force");
    let out = dir.join("run");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("negotiation.csv"), "from another run").unwrap();
    let o = out.to_str().unwrap();

    let refused = fluidmas(&["run", STARTUP, "--out", o]);
    let err = stderr(&refused);
    assert!(!refused.status.success() && err.contains("--force") && err.contains(o), "{err}");
    assert_eq!(names(&out), ["negotiation.csv"], "a refused run touches nothing");
    assert_eq!(names(&dir), ["run"], "and leaves no staging folder");

    let replaced = fluidmas(&["run", STARTUP, "--out", o, "--force"]);
    assert!(replaced.status.success(), "{}", stderr(&replaced));
    assert_eq!(
        names(&out),
        ["summary.json", "timeseries.csv", "timeseries.png", "timeseries.svg"],
        "no old file survives beside the new ones"
    );
    assert_eq!(names(&dir), ["run"]);

    let sweep = fluidmas(&["sweep", "disruption", STARTUP, "--t-fail", "0.2", "--out", o]);
    assert!(!sweep.status.success() && stderr(&sweep).contains("--force"), "{}", stderr(&sweep));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_failing_run_leaves_no_out() {
    let dir = scratch("fail");
    let out = dir.join("run");
    let failed = fluidmas(&[
        "run",
        STARTUP,
        "--controller",
        "madrl-partial",
        "--param",
        "policy=no/such/policy.safetensors",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&failed);
    assert!(!failed.status.success() && err.contains("no/such/policy.safetensors"), "{err}");
    assert!(!out.exists(), "a failed run leaves no folder that looks complete");
    assert!(names(&dir).is_empty(), "nothing was written, so nothing is left: {:?}", names(&dir));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn repeated_sweep_points_are_refused() {
    let dir = scratch("twice");
    let out = dir.join("sweep");
    let o = out.to_str().unwrap();
    let twice = fluidmas(&["sweep", "disruption", STARTUP, "--t-fail=0.1,0.1", "--out", o]);
    let err = stderr(&twice);
    assert!(!twice.status.success() && err.contains("0.1") && err.contains("twice"), "{err}");
    let twice = fluidmas(&["sweep", "dmpc-rounds", STARTUP, "--rounds", "1,2,1", "--out", o]);
    let err = stderr(&twice);
    assert!(!twice.status.success() && err.contains("1 is given twice"), "{err}");
    assert!(names(&dir).is_empty(), "{:?}", names(&dir));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn simulate_refuses_a_step_that_does_not_divide_the_duration() {
    for (duration, dt, field) in [("1", "2", "--duration"), ("10", "0.3", "--duration"), ("10", "1e-12", "--dt")] {
        let out = fluidmas(&["simulate", NET, "--duration", duration, "--dt", dt]);
        let err = stderr(&out);
        assert!(!out.status.success() && err.contains(field) && err.contains(dt), "{duration} / {dt}: {err}");
        assert!(out.stdout.is_empty(), "no time series for {duration} / {dt}");
    }
    let ok = fluidmas(&["simulate", NET, "--duration", "1", "--dt", "0.25", "--interval", "0.25"]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    let rows = String::from_utf8_lossy(&ok.stdout).lines().count();
    assert_eq!(rows, 1 + 5, "header and t = 0, 0.25, …, 1 s");
}

#[test]
fn a_parameter_of_the_wrong_kind_is_named_with_its_kind() {
    let out = fluidmas(&["run", STARTUP, "--param", "safety_factor=abc", "--out", "/nonexistent/never"]);
    let err = stderr(&out);
    assert!(
        !out.status.success()
            && err.contains("parameter 'safety_factor' of constant-pressure must be a number, got 'abc'"),
        "{err}"
    );
}

#[test]
fn a_component_named_central_is_refused_with_the_file() {
    let dir = scratch("central");
    let net = dir.join("net.toml");
    let text = std::fs::read_to_string(NET).unwrap().replace("\"valve3\"", "\"central\"");
    std::fs::write(&net, text).unwrap();
    let out = fluidmas(&["solve", net.to_str().unwrap()]);
    let err = stderr(&out);
    assert!(!out.status.success() && err.contains("net.toml") && err.contains("'central'"), "{err}");
    assert!(err.contains("reserved"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
