//! The study's commands on plants other than the booster station: `sweep dmpc-rounds --param`
//! on a generated building with a surrogate trained for it, `train madrl --network` for a
//! generated building and its policy run there (refused on another plant, saying how to train
//! one), and `run`'s warning for a junction pulled below 0 bar.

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

fn failed(out: &Output) -> String {
    assert!(!out.status.success(), "succeeded: {}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).to_string()
}

/// A fresh folder for one test.
fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fluidmas-any-plant-{tag}-{}", std::process::id()));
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

#[test]
fn the_dmpc_rounds_sweep_runs_on_a_generated_building_with_the_parameters_given() {
    let root = scratch("rounds");
    let plant = root.join("plant");
    let generate = ["generate", "building", "--zones", "2", "--valves-per-zone", "2", "--duration", "10"];
    ok(&fluidmas(&[&generate[..], &["--out", path(&plant)]].concat()));
    let network = plant.join("network.toml");
    let surrogate = root.join("surrogate.json");
    let train = ["surrogate", "train", "--network", path(&network), "--samples", "2000", "--epochs", "20"];
    ok(&fluidmas(&[&train[..], &["--hidden", "16,16", "--out", path(&surrogate)]].concat()));
    let scenario = plant.join("scenario.toml");
    let sweep = |out: &Path, params: &[&str]| {
        let args = ["sweep", "dmpc-rounds", path(&scenario), "--rounds", "0,2", "--out", path(out)];
        fluidmas(&[&args[..], params].concat())
    };

    // A parameter none of the sweep's controllers takes is refused before any run.
    let err = failed(&sweep(&root.join("bad"), &["--param", "safety_factor=1.2"]));
    assert!(err.contains("--param safety_factor") && err.contains("none of mpc, optimal and dmpc"), "{err}");
    assert!(!root.join("bad").exists());

    let out = root.join("sweep");
    let given = format!("surrogate={}", path(&surrogate));
    ok(&sweep(&out, &["--param", &given, "--param", "horizon=2"]));
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().filter(|l| !l.starts_with('#')).skip(1).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    for (folder, horizon) in
        [("dmpc_rounds_0", Some(2.0)), ("dmpc_rounds_2", Some(2.0)), ("mpc", Some(2.0)), ("optimal", None)]
    {
        let s = json(&out.join(folder).join("summary.json"));
        assert_eq!(s["text_parameters"]["surrogate"], path(&surrogate), "{folder}");
        assert_eq!(s["parameters"]["horizon"].as_f64(), horizon, "{folder}");
        assert!(s["total_cost"].as_f64().unwrap().is_finite(), "{folder}");
    }
    assert_eq!(json(&out.join("dmpc_rounds_2/summary.json"))["parameters"]["rounds"], 2.0);
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn a_run_warns_when_a_pump_pulls_a_junction_below_zero() {
    // The booster station with pump 1 held at n_min: it lifts 1.3 m, short of pump 2's suction
    // at 1.4 m, so pump 2 at full speed pulls its suction below 0 bar.
    let root = scratch("suction");
    let data = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data"));
    let network = std::fs::read_to_string(data.join("networks/booster_station.toml")).unwrap();
    let pump1 = network.find("id = \"pump1\"").unwrap();
    let end = pump1 + network[pump1..].find("[[links]]").unwrap();
    let held = network[pump1..end].replace("n_max = 1.0", "n_max = 0.4").replace("speed = 1.0", "speed = 0.4");
    let starved = format!("{}{held}{}", &network[..pump1], &network[end..]);
    std::fs::write(root.join("starved.toml"), starved).unwrap();
    let scenario = |network: &Path| {
        format!(
            "name = \"suction\"\nnetwork = \"{}\"\nprofile = \"{}\"\nduration = 120.0\n\n[controller]\nname = \
             \"uncontrolled\"\n\n[initial]\npump_speed = 0.4\n",
            network.display(),
            data.join("profiles/day30min.csv").display()
        )
    };
    std::fs::write(root.join("starved-scenario.toml"), scenario(&root.join("starved.toml"))).unwrap();
    std::fs::write(root.join("as-built.toml"), scenario(&data.join("networks/booster_station.toml"))).unwrap();

    let out = root.join("starved");
    let stderr = ok(&fluidmas(&["run", path(&root.join("starved-scenario.toml")), "--out", path(&out)]));
    assert!(stderr.contains("warning: a junction's pressure fell below 0 bar in "), "{stderr}");
    let s = json(&out.join("summary.json"));
    let samples = s["negative_pressure_samples"].as_u64().unwrap();
    assert!(samples > 100, "{samples} of 240 samples");
    assert!(stderr.contains(&format!("in {samples} of ")), "{stderr}");
    let low = &s["lowest_pressure"];
    assert!(low["pressure_bar"].as_f64().unwrap() < -0.01, "{low}");
    assert!(stderr.contains(low["junction"].as_str().unwrap()), "{stderr}");

    // As built, every junction stays at or above 0 bar: no warning, a count of 0.
    let out = root.join("as-built");
    let stderr = ok(&fluidmas(&["run", path(&root.join("as-built.toml")), "--out", path(&out)]));
    assert!(!stderr.contains("warning"), "{stderr}");
    assert_eq!(json(&out.join("summary.json"))["negative_pressure_samples"], 0);
    std::fs::remove_dir_all(&root).ok();
}

/// Train a central MADRL policy with `settings` for a generated building (1 zone, 2 valves),
/// evaluated on its own scenario every 2 rounds, and run it there: the training record, the
/// run's summary (whose cost is the best evaluated one, checked here) and the policy parameter.
fn train_and_run_on_a_building(root: &Path, settings: &[&str]) -> (serde_json::Value, serde_json::Value, String) {
    let plant = root.join("plant");
    let generate = ["generate", "building", "--zones", "1", "--valves-per-zone", "2", "--duration", "10"];
    ok(&fluidmas(&[&generate[..], &["--out", path(&plant)]].concat()));
    let (network, scenario) = (plant.join("network.toml"), plant.join("scenario.toml"));
    let madrl = root.join("madrl");
    let train = ["train", "madrl", "--observation", "central", "--episodes", "48", "--seed", "1"];
    let evaluate = ["--evaluate", path(&scenario), "--evaluate-every", "24"];
    ok(&fluidmas(&[&train[..], settings, &evaluate, &["--network", path(&network), "--out", path(&madrl)]].concat()));
    let training = json(&madrl.join("training.json"));
    assert!(training["updates"].as_u64().is_some_and(|u| u > 0), "no update: {training}");
    let best = training["best_day_cost"].as_f64().unwrap();
    let curve = std::fs::read_to_string(madrl.join("curve.csv")).unwrap();
    let evaluated: Vec<f64> =
        curve.lines().skip(1).filter_map(|l| l.split(',').nth(7).and_then(|x| x.parse().ok())).collect();
    assert_eq!(evaluated.len(), 2, "episodes 24 and 48: {curve}");
    // the best of the actors (column 7) and the target actors (column 9)
    let targets = curve.lines().skip(1).filter_map(|l| l.split(',').nth(9).and_then(|x| x.parse::<f64>().ok()));
    let lowest = evaluated.iter().copied().chain(targets).fold(f64::INFINITY, f64::min);
    // a checkpoint below proportional pressure (run on the same scenario) on both measures is
    // preferred; else the lowest cost
    let reference = training["reference_day_cost"].as_f64().unwrap();
    match training["best_below_reference"].as_bool() {
        Some(false) => assert!((best - lowest).abs() < 1e-5, "{best} {curve}"),
        Some(true) => assert!(best < reference, "{best} vs {reference}"),
        None => panic!("no reference: {training}"),
    }
    let policy = format!("policy={}", path(&madrl.join("policy.safetensors")));

    // On its own plant: it runs, and the policy kept is the best evaluated, cost for cost.
    let out = root.join("run");
    let run = ["run", path(&scenario), "--controller", "madrl-central", "--param", &policy, "--out", path(&out)];
    ok(&fluidmas(&run));
    let summary = json(&out.join("summary.json"));
    assert!((summary["total_cost"].as_f64().unwrap() - best).abs() <= 1e-4 * best.abs(), "{summary} vs {best}");
    (training, summary, policy)
}

#[test]
fn madrl_trains_for_a_generated_building_runs_there_and_is_refused_on_another_plant() {
    let root = scratch("madrl");
    // Δ-actions on day-like demands.
    let settings = ["--param", "levels=5", "--param", "delta=0.05", "--param", "walk=0.02"];
    let (training, summary, policy) = train_and_run_on_a_building(&root, &settings);
    assert_eq!((training["delta"].as_f64(), training["walk"].as_f64()), (Some(0.05), Some(0.02)));
    assert_eq!(summary["parameters"]["delta"].as_f64(), Some(0.05), "{summary}");

    // A policy of another plant: refused, saying how to train one.
    let other = root.join("other");
    let generate = ["generate", "building", "--zones", "2", "--valves-per-zone", "2", "--duration", "10"];
    ok(&fluidmas(&[&generate[..], &["--out", path(&other)]].concat()));
    let (other_scenario, refused) = (other.join("scenario.toml"), root.join("refused"));
    let run = ["run", path(&other_scenario), "--controller", "madrl-central", "--param", &policy];
    let err = failed(&fluidmas(&[&run[..], &["--out", path(&refused)]].concat()));
    assert!(err.contains("train madrl") && err.contains("--network"), "{err}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn madrl_on_set_points_trains_for_a_generated_building_and_runs_its_local_loops_there() {
    let root = scratch("madrl-set-points");
    let (training, summary, _) =
        train_and_run_on_a_building(&root, &["--param", "levels=6", "--param", "actions=setpoint"]);
    assert_eq!(training["set_points"].as_bool(), Some(true), "{training}");
    assert_eq!(summary["parameters"]["set_points"].as_f64(), Some(1.0), "{summary}");
    assert!(summary["parameters"].get("delta").is_none(), "{summary}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn madrl_on_pump_curves_trains_for_a_generated_building_on_the_curves_proportional_pressure_designs_there() {
    let root = scratch("madrl-curves");
    let settings = ["levels=6", "actions=curves", "valve_span=0.1", "pump_span=0.25"].map(|p| ["--param", p]);
    let (training, summary, _) = train_and_run_on_a_building(&root, settings.as_flattened());
    assert_eq!(training["set_points"].as_bool(), Some(true), "{training}");
    assert_eq!((training["valve_span"].as_f64(), training["pump_span"].as_f64()), (Some(0.1), Some(0.25)));
    assert_eq!(summary["parameters"]["valve_span"].as_f64(), Some(0.1), "the run acts on the spans trained with");
    // the curves recorded are proportional pressure's on the evaluation scenario, S = 1.0
    let scenario = root.join("plant").join("scenario.toml");
    let out = root.join("pp");
    ok(&fluidmas(&["run", path(&scenario), "--controller", "proportional-pressure", "--out", path(&out)]));
    let pp = json(&out.join("summary.json"));
    let curves = training["pump_curves"].as_array().unwrap();
    let pumps: Vec<&String> =
        pp["parameters"].as_object().unwrap().keys().filter(|k| k.ends_with(".dp_const_bar")).collect();
    assert!(!curves.is_empty() && curves.len() == pumps.len(), "{training} {pp}");
    // the reference of the checkpoint rule is that run
    assert_eq!(training["reference_day_cost"], pp["total_cost"], "{training} {pp}");
    assert_eq!(training["reference_day_flow_deviation"], pp["flow_deviation_mean"], "{training} {pp}");
    for key in pumps {
        let slope = key.replace(".dp_const_bar", ".l_prop_bar_per_m3h");
        for k in [key.as_str(), slope.as_str()] {
            assert_eq!(summary["parameters"][k], pp["parameters"][k], "{k}: {summary} {pp}");
        }
    }
    std::fs::remove_dir_all(&root).unwrap();
}
