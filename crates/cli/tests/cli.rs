//! The `fluidmas` binary end to end: its JSON interface, its CSV, its errors.

use std::process::Command;

const NET: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/booster_station.toml");

fn fluidmas(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

#[test]
fn solve_json_keeps_its_interface() {
    let out = fluidmas(&["solve", NET, "--set", "pump2.speed=0", "--format", "json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["converged"], true);
    assert!(v["iterations"].as_u64().unwrap() > 0);
    assert!(v["nodes"]["j1"]["head"].is_f64() && v["nodes"]["j1"]["pressure"].is_f64());
    assert!(v["links"]["riser1"]["flow"].is_f64());
    let pump = &v["pumps"]["pump2"];
    assert_eq!(pump["speed"], 0.0);
    assert!((pump["power"].as_f64().unwrap() - 6.0431).abs() < 1e-9);
    assert!(pump["flow"].is_f64() && pump["head"].is_f64());
    let v4 = v["valves"]["valve4"]["flow"].as_f64().unwrap();
    assert!((v4 - 1.000).abs() < 0.005, "DESIGN §3: ≈ 1.000 m³/h through the stopped pump, got {v4}");
    assert_eq!(v["valves"]["valve4"]["opening"], 1.0);
}

#[test]
fn solve_table_and_errors() {
    let out = fluidmas(&["solve", NET]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("pump1") && text.contains("valve5") && text.contains("converged"));
    let bad = fluidmas(&["solve", NET, "--set", "valve1.opening=1.5"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("valve1") && err.contains("opening") && err.contains("1.5"), "{err}");
    let missing = fluidmas(&["solve", "no/such/net.toml"]);
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no/such/net.toml"));
}

#[test]
fn simulate_writes_a_time_series() {
    let dir = std::env::temp_dir().join(format!("fluidmas-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("run.csv");
    let out = fluidmas(&[
        "simulate",
        NET,
        "--duration",
        "10",
        "--set",
        "pump1.speed=0.7",
        "--set",
        "valve2.opening=0.2",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut reader = csv::Reader::from_path(&csv).unwrap();
    let header: Vec<String> = reader.headers().unwrap().iter().map(str::to_string).collect();
    for col in ["time_s", "j1.pressure_bar", "valve2.flow_m3h", "pump1.speed", "pump1.power_w", "valve2.opening"] {
        assert!(header.iter().any(|h| h == col), "no column {col}");
    }
    let rows: Vec<Vec<f64>> =
        reader.records().map(|r| r.unwrap().iter().map(|x| x.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 21, "t = 0, 0.5, …, 10 s");
    let speed = header.iter().position(|c| *c == "pump1.speed").unwrap();
    let opening = header.iter().position(|c| *c == "valve2.opening").unwrap();
    assert_eq!(rows[0][speed], 1.0, "starts at the file's settings");
    let last = rows.last().unwrap();
    assert!((last[0] - 10.0).abs() < 1e-9);
    assert!((last[speed] - 0.7).abs() < 1e-6 && (last[opening] - 0.2).abs() < 1e-6, "actuators arrived");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn run_writes_its_outputs_and_controllers_lists_them() {
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/startup30s.toml");
    let dir = std::env::temp_dir().join(format!("fluidmas-run-{}", std::process::id()));
    let out = fluidmas(&[
        "run",
        scenario,
        "--controller",
        "proportional-pressure",
        "--param",
        "safety_factor=1.3",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["controller"], "proportional-pressure");
    assert_eq!(summary["parameters"]["safety_factor"], 1.3);
    for f in ["timeseries.csv", "timeseries.svg", "timeseries.png"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    std::fs::remove_dir_all(&dir).unwrap();

    let list = fluidmas(&["controllers"]);
    let text = String::from_utf8_lossy(&list.stdout);
    for name in [
        "uncontrolled",
        "constant-pressure",
        "proportional-pressure",
        "safety_factor",
        "market",
        "scarcity",
        "mpc",
        "dmpc",
        "rounds",
    ] {
        assert!(text.contains(name), "{name} missing from:\n{text}");
    }
    let bad = fluidmas(&["run", scenario, "--controller", "mpc", "--param", "delta=3", "--out", "/tmp/never"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("mpc") && err.contains("delta") && err.contains('3'), "{err}");
    let bad = fluidmas(&["run", scenario, "--param", "gain=2", "--out", "/tmp/never"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("gain") && err.contains("safety_factor"), "{err}");
}

#[test]
fn sweep_disruption_writes_sweep_csv() {
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/startup30s.toml");
    let dir = std::env::temp_dir().join(format!("fluidmas-sweep-cli-{}", std::process::id()));
    let out = fluidmas(&[
        "sweep",
        "disruption",
        scenario,
        "--central",
        "--t-fail",
        "0.2,0.4",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    let bad = fluidmas(&["sweep", "disruption", scenario, "--t-fail", "99", "--out", dir.to_str().unwrap()]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("99"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sweep_faults_writes_a_row_per_fault_and_onset_on_a_generated_building() {
    let dir = std::env::temp_dir().join(format!("fluidmas-sweep-faults-cli-{}", std::process::id()));
    let plant = dir.join("plant");
    let made =
        fluidmas(&["generate", "building", "--zones", "2", "--duration", "60", "--out", plant.to_str().unwrap()]);
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let scenario = plant.join("scenario.toml");
    let out = dir.join("sweep");
    let (scenario, out) = (scenario.to_str().unwrap(), out.to_str().unwrap());
    let args = ["sweep", "faults", scenario, "--faults", "pump_trip,leak", "--onsets", "0.2,0.5", "--out", out];
    let run = fluidmas(&args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let csv = std::fs::read_to_string(dir.join("sweep/sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(csv.contains("pump_trip,zone2.pump,0.2") && csv.contains("leak,zone2.header,0.5"), "{csv}");
    assert!(dir.join("sweep/faults.png").exists() && dir.join("sweep/leak_0.5min/faults.csv").exists());
    let bad = fluidmas(&["sweep", "faults", scenario, "--faults", "meteor", "--out", out, "--force"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("meteor"));
    let late = fluidmas(&["sweep", "faults", scenario, "--onsets", "0.5,2", "--out", out, "--force"]);
    assert!(
        String::from_utf8_lossy(&late.stderr).contains("--onsets 2 min"),
        "{}",
        String::from_utf8_lossy(&late.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn reproduce_errors_name_what_is_missing() {
    let out = std::env::temp_dir().join(format!("fluidmas-cli-reproduce-{}", std::process::id()));
    let out = out.to_str().unwrap();
    let missing = fluidmas(&["reproduce", "--quick", "--data", "no/such/data", "--out", out]);
    assert!(!missing.status.success());
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(err.contains("no/such/data/scenarios/day30min.toml") && err.contains("--data"), "{err}");
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn surrogate_evaluate_json_reports_r2_per_output() {
    let out = fluidmas(&["surrogate", "evaluate", "--format", "json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r2 = v["r2"].as_object().expect("r2 is an object");
    assert_eq!(r2.len(), 7);
    let min = v["r2_min"].as_f64().unwrap();
    assert!(min >= 0.995, "R² min {min}");
    assert!(r2.values().all(|r| r.as_f64().unwrap() >= min));
    assert!(r2.contains_key("pump1.power") && r2.contains_key("valve5.flow"));
    let bad = fluidmas(&["surrogate", "evaluate", "--surrogate", "no/such/weights.json"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("no/such/weights.json"));
}

#[test]
fn surrogate_train_writes_weights_that_evaluate_reads() {
    let path = std::env::temp_dir().join(format!("fluidmas-surrogate-{}.json", std::process::id()));
    let p = path.to_str().unwrap();
    let out = fluidmas(&["surrogate", "train", "--samples", "2000", "--epochs", "3", "--hidden", "8", "--out", p]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("valve3.flow"));
    let eval = fluidmas(&["surrogate", "evaluate", "--surrogate", p, "--format", "json"]);
    assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
    let v: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    let stored: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let stored = stored["r2"].as_object().unwrap();
    for (name, r2) in v["r2"].as_object().unwrap() {
        let (a, b) = (r2.as_f64().unwrap(), stored[name].as_f64().unwrap());
        assert!((a - b).abs() < 1e-9, "{name}: evaluate {a} vs stored {b}");
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn sweep_dmpc_rounds_writes_sweep_csv() {
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/scenarios/startup30s.toml");
    let dir = std::env::temp_dir().join(format!("fluidmas-rounds-cli-{}", std::process::id()));
    let out = fluidmas(&["sweep", "dmpc-rounds", scenario, "--rounds", "0..1", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut csv = csv::Reader::from_path(dir.join("sweep.csv")).unwrap();
    let header =
        ["rounds", "total_cost", "energy_kwh", "flow_deviation_mean", "relative_to_mpc", "relative_to_optimal"];
    assert_eq!(csv.headers().unwrap(), header.as_slice());
    let rows: Vec<Vec<f64>> = csv.records().map(|r| r.unwrap().iter().map(|x| x.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 2, "{rows:?}");
    for v in &rows {
        assert!(v[1] > 0.0 && v[4] > 0.0 && v[5] > 0.0, "{v:?}");
    }
    assert!(dir.join("mpc/summary.json").exists() && dir.join("dmpc_rounds_1/summary.json").exists());
    let bad = fluidmas(&["sweep", "dmpc-rounds", scenario, "--rounds", "5..2", "--out", dir.to_str().unwrap()]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("5..2"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn train_madrl_takes_hyperparameters_and_resumes_with_them() {
    let dir = std::env::temp_dir().join(format!("fluidmas-cli-train-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let base = ["train", "madrl", "--observation", "partial", "--seed", "1", "--network", NET, "--out", d];
    let first = fluidmas(&[&base[..], &["--episodes", "24", "--param", "levels=5", "--param", "batch=32"]].concat());
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    assert_eq!(std::fs::read_to_string(dir.join("params.txt")).unwrap(), "levels=5\nbatch=32\n");
    // The checkpoint's networks have 5 actions: resuming must take the levels from params.txt.
    let resumed = fluidmas(&[&base[..], &["--episodes", "36", "--resume"]].concat());
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("training.json")).unwrap()).unwrap();
    assert_eq!((summary["levels"].as_u64(), summary["episodes"].as_u64()), (Some(5), Some(36)));
    assert_eq!(summary["maac"]["batch"].as_u64(), Some(32));
    let bad = fluidmas(&[&base[..], &["--episodes", "12", "--param", "bogus=1"]].concat());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("bogus") && err.contains("reward_scale"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
