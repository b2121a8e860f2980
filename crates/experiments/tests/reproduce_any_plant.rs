//! `fluidmas reproduce --quick --scenario FILE` on a plant that is not the booster station: a
//! generated building of 2 zones × 2 consumers (its own network, day profile and scenario files),
//! with a surrogate trained here on few samples and passed as the model file. Every run of the
//! study is there (run or skipped, with why), MADRL is not applicable for want of a policy for
//! the building, the start-up is derived from the building's consumers, and the report names the
//! building's pumps, never the booster station's.

use std::path::{Path, PathBuf};

use experiments::Scenario;
use experiments::profile::{DayProfileParams, day_profile, scaled_peak};
use experiments::reproduce::{Models, Options, Reproduction};
use hydraulics::generate::{BuildingSpec, building};
use serde_json::Value;

/// The building's files and a surrogate of it in `dir`: the scenario file and the surrogate file.
fn building_files(dir: &Path) -> (PathBuf, PathBuf) {
    std::fs::create_dir_all(dir).unwrap();
    let spec = BuildingSpec::new(2, 2, 1);
    let net = building(&spec).unwrap();
    let profile = day_profile(&DayProfileParams::for_network(&net, scaled_peak(spec.consumers_per_pump()), 5));
    let (network_file, profile_file) = (Path::new("network.toml"), Path::new("profile.csv"));
    let scenario = Scenario::for_plant(
        &net.name,
        "2 zones of 2 consumers",
        dir.join("scenario.toml"),
        dir.join(network_file),
        dir.join(profile_file),
        net.clone(),
        profile,
        None,
        5,
    )
    .unwrap();
    std::fs::write(dir.join(network_file), hydraulics::write_network(&net, "test building")).unwrap();
    std::fs::write(dir.join(profile_file), scenario.profile.to_csv()).unwrap();
    std::fs::write(dir.join("scenario.toml"), scenario.to_toml(network_file, profile_file)).unwrap();
    let agents = agents::Agents::from_network(&net, &agents::CostWeights::default());
    let sampling = learning::Sampling { samples: 3_000, ..learning::Sampling::default() };
    let training = learning::TrainOptions { hidden: vec![24, 24], epochs: 30, ..learning::TrainOptions::default() };
    let surrogate = learning::Surrogate::fit(&net, &agents, &sampling, &training, &mut |_, _| {}).unwrap();
    let surrogate_file = dir.join("surrogate.json");
    surrogate.save(&surrogate_file).unwrap();
    (dir.join("scenario.toml"), surrogate_file)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn end_to_end_reproduce_on_a_generated_building_names_its_pumps_and_skips_what_does_not_apply() {
    let root = std::env::temp_dir().join(format!("fluidmas-reproduce-building-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (scenario, surrogate) = building_files(&root.join("plant"));
    let out = root.join("report");
    let options = Options {
        data: PathBuf::from("no-such-data-folder"),
        scenario: Some(scenario),
        out: out.clone(),
        quick: true,
        retrain: false,
        models: Models::files(Some(&surrogate), None, None),
    };
    let study = Reproduction::new(options).unwrap();
    study.run(&|_| {}, &|_| {}).unwrap();
    let r = json(&out.join("results.json"));

    assert_eq!(r["plant"]["name"], "building_2x2");
    assert_eq!(r["plant"]["booster_station"], false);
    assert!(
        r["command"].as_str().unwrap().contains("--scenario ")
            && r["command"].as_str().unwrap().contains("--surrogate ")
    );
    // Every run of the study is listed; MADRL's are skipped as not applicable, all others ran.
    let runs = r["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 35 + 18, "the quick study's runs: 35, and 9 controllers with 2 faults");
    for run in runs {
        let controller = run["controller"].as_str().unwrap();
        let folder = out.join(run["folder"].as_str().unwrap());
        if controller.starts_with("madrl-") {
            assert_eq!(run["available"], false, "{run}");
            let why = run["reason"].as_str().unwrap();
            assert!(why.starts_with("not applicable: ") && why.contains("fluidmas train madrl"), "{why}");
            assert!(!folder.exists(), "{}", folder.display());
        } else {
            assert_eq!(run["available"], true, "{run}");
            let summary = json(&folder.join("summary.json"));
            assert!(summary["total_cost"].as_f64().unwrap().is_finite(), "{run}");
        }
    }
    // MPC, DMPC and the optimum ran on the surrogate given.
    let mpc_summary = json(&out.join(r["controllers"]["mpc"]["run"].as_str().unwrap()).join("summary.json"));
    assert_eq!(mpc_summary["text_parameters"]["surrogate"], surrogate.display().to_string());
    assert_eq!(r["normalisation"]["reference"], "mpc");

    // The start-up is the building's: zone 1's first consumer at 1 s, zone 2's at 21 s.
    let dmpc = &r["startup"]["dmpc"];
    assert_eq!(dmpc["available"], true);
    assert_eq!(dmpc["valves"]["zone1.valve1"]["demand_from_s"], 1.0);
    assert_eq!(dmpc["valves"]["zone2.valve1"]["demand_from_s"], 21.0);
    let pumps: Vec<&String> = dmpc["pumps"].as_object().unwrap().keys().collect();
    assert_eq!(pumps, ["zone1.pump", "zone2.pump"]);
    assert_eq!(r["startup"]["madrl-partial"]["available"], false);
    assert!(r["scenarios"][1]["name"].as_str().unwrap().starts_with("building_2x2"));
    let figures = r["figures"].as_array().unwrap();
    let figure = |id: &str| figures.iter().find(|f| f["id"] == id).unwrap();
    assert_eq!(figure("startup-madrl-partial")["available"], false);
    assert!(figure("startup-madrl-partial")["reason"].as_str().unwrap().starts_with("madrl-partial: not applicable: "));
    for id in ["costs", "tradeoff", "startup-dmpc", "startup-market", "dmpc-rounds", "disruption", "faults"] {
        assert_eq!(figure(id)["available"], true, "{id}");
    }

    // The fault sweep strikes the top zone's pump; MADRL's rows are not applicable.
    for (name, available) in [("mpc", true), ("dmpc", true), ("optimal", true), ("madrl-central", false)] {
        let s = &r["faults"][name];
        assert_eq!(s["undisturbed"]["available"], available, "{name}");
        for p in s["points"].as_array().unwrap() {
            assert_eq!(p["target"], "zone2.pump", "{name}: {p}");
            assert_eq!(p["total_cost"].is_number(), available, "{name}: {p}");
        }
    }

    // The claims that need MADRL, and those about the booster station's pumps, are not tested.
    for claim in r["claims"].as_array().unwrap() {
        let (id, evidence) = (claim["id"].as_str().unwrap(), claim["evidence"].as_str().unwrap());
        let needs_madrl = claim["needs"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().starts_with("madrl-"));
        if needs_madrl {
            assert!(
                claim["holds"].is_null() && evidence.contains("not applicable to plant 'building_2x2'"),
                "{id}: {evidence}"
            );
        }
        if id.starts_with("startup-idle-pump-") {
            assert!(claim["holds"].is_null(), "{id}");
            assert!(evidence.contains("plant is 'building_2x2' (pumps: zone1.pump, zone2.pump)"), "{evidence}");
        }
    }

    // The report and results.md name the building and its pumps, never the booster station's
    // (a policy's reason for not applying quotes the agents it was trained for).
    let strip = |text: String| text.replace("trained for agents pump1,pump2", "");
    let html = strip(std::fs::read_to_string(out.join("report.html")).unwrap());
    let md = strip(std::fs::read_to_string(out.join("results.md")).unwrap());
    let h1 = html.lines().find(|l| l.starts_with("<h1>")).unwrap();
    assert!(h1.contains("building_2x2") && !h1.contains("booster station"), "{h1}");
    for text in [&html, &md] {
        assert!(text.contains("zone1.pump") && text.contains("zone2.pump"));
        assert!(!text.contains("pump1") && !text.contains("pump2"), "the booster station's pump names");
        assert!(text.contains("not applicable: controller 'madrl-central'"));
    }
    assert!(html.contains("id=\"not-applicable-note\""));
    std::fs::remove_dir_all(&root).ok();
}
