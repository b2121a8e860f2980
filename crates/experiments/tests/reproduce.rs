//! `fluidmas reproduce --quick` end to end, run once for all tests here (about half a minute in
//! release mode): every run of the study ran, every entry of the day table and every figure is
//! there; every number of the report and of `results.md` is the one in `results.json`, which is
//! the one in each run's `summary.json`, a few of which (and the start-up's settling times) are
//! recomputed from `timeseries.csv`; and the page shows every figure and table in headless
//! Chromium.
//!
//! The Chromium test needs Debian's `chromium` package. Without it the test says so and passes,
//! unless `FLUIDMAS_REQUIRE_CHROMIUM=1` (as `.ci/run` sets it), when it fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use experiments::reproduce::{Options, Reproduction};
use serde_json::Value;

/// The quick report, made once per test binary.
fn report() -> &'static Path {
    static OUT: OnceLock<PathBuf> = OnceLock::new();
    OUT.get_or_init(|| {
        let out = std::env::temp_dir().join(format!("fluidmas-reproduce-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let data = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data"));
        let options =
            Options { data, scenario: None, out: out.clone(), quick: true, retrain: false, models: Default::default() };
        let study = Reproduction::new(options).unwrap();
        study.run(&|_| {}, &|_| {}).unwrap();
        out
    })
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn results() -> Value {
    json(&report().join("results.json"))
}

const METRICS: [&str; 7] = [
    "total_cost",
    "energy_kwh",
    "flow_deviation_mean",
    "flow_deviation_std",
    "messages",
    "compute_ms_median",
    "compute_ms_p99",
];

/// Where a metric of `results.json` is in `summary.json`.
fn summary_field<'a>(summary: &'a Value, metric: &str) -> &'a Value {
    match metric {
        "compute_ms_median" | "compute_ms_p99" => &summary["timing"][metric],
        m => &summary[m],
    }
}

/// The day table of the quick study: every entry, in the report's order.
const DAY_TABLE: [&str; 20] = [
    "uncontrolled",
    "constant-pressure S=1.0",
    "constant-pressure S=1.1",
    "constant-pressure S=1.2",
    "constant-pressure S=1.3",
    "constant-pressure S=1.4",
    "constant-pressure S=1.5",
    "proportional-pressure S=1.0",
    "proportional-pressure S=1.1",
    "proportional-pressure S=1.2",
    "proportional-pressure S=1.3",
    "proportional-pressure S=1.4",
    "proportional-pressure S=1.5",
    "mpc",
    "dmpc",
    "madrl-central",
    "madrl-partial",
    "market",
    "optimal",
    "optimal levels=10",
];

/// The figures of the study, in the report's order.
const FIGURES: [&str; 8] = [
    "costs",
    "tradeoff",
    "startup-dmpc",
    "startup-madrl-partial",
    "startup-market",
    "dmpc-rounds",
    "disruption",
    "faults",
];

/// The controllers of the fault sweep, each at its day run's parameters.
const FAULTED: [&str; 9] = [
    "uncontrolled",
    "constant-pressure",
    "proportional-pressure",
    "optimal",
    "mpc",
    "dmpc",
    "madrl-central",
    "madrl-partial",
    "market",
];

#[test]
fn end_to_end_reproduce_the_fault_sweep_strikes_every_controller_and_is_reported() {
    let r = results();
    assert_eq!(r["study"]["faults"], serde_json::json!(["pump_trip", "sensor_dropout"]));
    assert_eq!(r["study"]["fault_onsets_min"], serde_json::json!([0.5]));
    let faults = r["faults"].as_object().unwrap();
    assert_eq!(faults.len(), FAULTED.len());
    let html = std::fs::read_to_string(report().join("report.html")).unwrap();
    let md = std::fs::read_to_string(report().join("results.md")).unwrap();
    let section = &html[html.find("<section id=\"faults\">").expect("no fault section")..];
    let section = &section[..section.find("</section>").unwrap()];
    assert!(md.contains("\n## Technical faults\n"));
    for name in FAULTED {
        let s = &faults[name];
        let base = s["undisturbed"]["total_cost"].as_f64().unwrap();
        assert_eq!(
            s["undisturbed"]["run"],
            r["runs"]
                .as_array()
                .unwrap()
                .iter()
                .find(|run| {
                    run["controller"] == name
                        && run["fault"].is_null()
                        && run["t_fail_min"].is_null()
                        && run["profile"] == "day"
                        && run["folder"].as_str().unwrap().starts_with("runs/day/")
                })
                .unwrap()["folder"]
        );
        let points = s["points"].as_array().unwrap();
        assert_eq!(points.len(), 2, "{name}");
        for (p, (fault, target)) in points.iter().zip([("pump_trip", "pump2"), ("sensor_dropout", "pump2")]) {
            assert_eq!((p["fault"].as_str().unwrap(), p["target"].as_str().unwrap()), (fault, target));
            let summary = json(&report().join(p["run"].as_str().unwrap()).join("summary.json"));
            let cost = summary["total_cost"].as_f64().unwrap();
            assert_eq!(p["total_cost"].as_f64().unwrap(), cost, "{name} {fault}");
            assert!((p["relative_to_undisturbed"].as_f64().unwrap() - cost / base).abs() < 1e-12);
            assert_eq!(p["unmet_demand_m3"], summary["unmet_demand_m3"]);
            // the run's own record of its fault: it began at the onset and did not end
            assert_eq!(summary["faults"][0]["began_s"], 30.0, "{name} {fault}");
            assert!(summary["faults"][0]["ended_s"].is_null());
            // the page shows the ratio
            let v = p["relative_to_undisturbed"].as_f64().unwrap();
            assert!(section.contains(&format!("data-field=\"relative_to_undisturbed\" data-value=\"{v}\"")), "{name}");
        }
        assert!(points.iter().all(|p| p["extra_unmet_m3"].as_f64().is_some_and(f64::is_finite)), "{name}");
        assert!(section.contains(&format!("<tr data-controller=\"{name}\">")), "{name}");
    }
}

#[test]
fn end_to_end_reproduce_results_equal_the_run_summaries() {
    let r = results();
    let order: Vec<&str> = r["controller_order"].as_array().unwrap().iter().map(|l| l.as_str().unwrap()).collect();
    assert_eq!(order, DAY_TABLE);
    let controllers = r["controllers"].as_object().unwrap();
    assert_eq!(controllers.len(), DAY_TABLE.len());
    for name in DAY_TABLE {
        let c = &r["controllers"][name];
        assert_eq!(c["available"], true, "{name} did not run: {}", c["reason"]);
        let summary = json(&report().join(c["run"].as_str().unwrap()).join("summary.json"));
        for m in METRICS {
            assert!(c[m].is_number(), "{name}: no number {m}");
            assert_eq!(&c[m], summary_field(&summary, m), "{name}.{m}");
        }
    }
    for claim in r["claims"].as_array().unwrap() {
        assert!(claim["claim"].is_string() && claim["evidence"].is_string(), "{claim}");
        assert!(claim["holds"].is_boolean() || claim["holds"].is_null(), "{claim}");
        if claim["holds"].is_null() {
            assert!(claim["evidence"].as_str().unwrap().starts_with("not tested"), "{claim}");
        }
    }
    assert_eq!(r["study"]["quick"], true);
    assert!(r["software_version"].as_str().unwrap().starts_with("fluidmas "));
    assert!(r["command"].as_str().unwrap().starts_with("fluidmas reproduce --quick "), "{}", r["command"]);
    assert!(r["scenarios"][0]["seed"].is_u64() && r["runs"][0]["seed"].is_u64());
}

#[test]
fn end_to_end_reproduce_every_run_ran_and_wrote_its_summary() {
    let r = results();
    let runs = r["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 35 + 18, "the quick study's runs: 35, and 9 controllers with 2 faults");
    for run in runs {
        let folder = run["folder"].as_str().unwrap();
        assert_eq!(run["available"], true, "{folder} did not run");
        assert!(run["wall_s"].is_number(), "{folder}");
        let summary = json(&report().join(folder).join("summary.json"));
        assert_eq!(summary["timing"]["wall_s"], run["wall_s"], "{folder}");
        assert_eq!(summary["parameters"], run["parameters"], "{folder}");
    }
    for (sweep, rounds) in [("dmpc_rounds", [0, 4]), ("bidding_rounds", [1, 5])] {
        let points = r[sweep].as_array().unwrap();
        assert_eq!(points.iter().map(|p| p["rounds"].as_u64().unwrap()).collect::<Vec<_>>(), rounds, "{sweep}");
        assert!(points.iter().all(|p| p["total_cost"].is_number()), "{sweep}");
    }
    for name in ["mpc", "dmpc", "madrl-central", "madrl-partial", "market"] {
        let points = r["disruption"]["controllers"][name]["points"].as_array().unwrap();
        let times: Vec<f64> = points.iter().map(|p| p["t_fail_min"].as_f64().unwrap()).collect();
        assert_eq!(times, [0.5, 1.0], "{name}");
        assert!(points.iter().all(|p| p["relative_to_undisrupted"].is_number()), "{name}");
    }
}

#[test]
fn end_to_end_reproduce_draws_every_figure() {
    let r = results();
    let figures = r["figures"].as_array().unwrap();
    assert_eq!(figures.iter().map(|f| f["id"].as_str().unwrap()).collect::<Vec<_>>(), FIGURES);
    for f in figures {
        assert_eq!(f["available"], true, "{f}");
        for kind in ["svg", "png"] {
            let file = report().join(f[kind].as_str().unwrap());
            assert!(std::fs::metadata(&file).is_ok_and(|m| m.len() > 0), "{}", file.display());
        }
    }
}

#[test]
fn end_to_end_reproduce_runs_the_small_scaling_sweep_and_shows_it() {
    let r = results();
    let rows = r["scale"]["rows"].as_array().expect("results.json holds the scaling sweep");
    // Quick: the booster station and buildings 1x4, 2x4, each under three controllers.
    assert_eq!(rows.len(), 3 * 3);
    for row in rows {
        assert_eq!(row["status"], "ran", "{row}");
        assert!(row["step_ms_p99"].as_f64().unwrap() >= row["step_ms_median"].as_f64().unwrap(), "{row}");
    }
    let html = std::fs::read_to_string(report().join("report.html")).unwrap();
    let section = &html[html.find("<section id=\"scaling\">").expect("a Scaling section")..];
    assert_eq!(section[..section.find("</section>").unwrap()].matches("<tr data-controller=").count(), rows.len());
    for f in ["scale.csv", "scale_time.png", "scale_time_p99.svg", "scale_messages.png"] {
        assert!(report().join("scale").join(f).is_file(), "{f}");
    }
}

/// When the flow of `valve` comes within 10 % of its demand to stay there, from `timeseries.csv`.
fn settling_from_csv(csv: &str, valve: &str) -> (f64, Option<f64>) {
    let time = column(csv, "time_s");
    let demand = column(csv, &format!("{valve}.demand_m3h"));
    let flow = column(csv, &format!("{valve}.flow_m3h"));
    let start = demand.iter().position(|&d| d > 0.0).unwrap();
    let within = |k: usize| demand[k] > 0.0 && (flow[k] - demand[k]).abs() <= 0.1 * demand[k];
    let last_out = (start..time.len()).rev().find(|&k| !within(k));
    let settled = match last_out {
        None => Some(time[start]),
        Some(k) => time.get(k + 1).copied(),
    };
    (time[start], settled.map(|t| t - time[start]))
}

#[test]
fn end_to_end_reproduce_settling_times_follow_from_the_time_series() {
    let r = results();
    for name in ["dmpc", "madrl-partial", "market"] {
        let s = &r["startup"][name];
        assert_eq!(s["available"], true, "{name}");
        let csv = std::fs::read_to_string(report().join(s["run"].as_str().unwrap()).join("timeseries.csv")).unwrap();
        let valves = s["valves"].as_object().unwrap();
        assert_eq!(valves.keys().collect::<Vec<_>>(), ["valve1", "valve3", "valve5"], "{name}");
        for (valve, v) in valves {
            let (from, settle) = settling_from_csv(&csv, valve);
            assert_eq!(v["demand_from_s"].as_f64(), Some(from), "{name} {valve}");
            assert_eq!(v["settle_s"].as_f64(), settle, "{name} {valve}");
        }
    }
}

#[test]
fn end_to_end_reproduce_results_md_shows_the_whole_study() {
    let r = results();
    let md = std::fs::read_to_string(report().join("results.md")).unwrap();
    assert!(md.starts_with("<!-- Generated by `fluidmas reproduce`"), "{}", &md[..100]);
    assert!(md.contains(&format!("- Command: `{}`", r["command"].as_str().unwrap())));
    assert!(md.contains("- Mode: **quick**"));
    for name in DAY_TABLE {
        let row = md.lines().find(|l| l.starts_with(&format!("| `{name}` |"))).unwrap_or_else(|| panic!("no {name}"));
        let cost = r["controllers"][name]["total_cost"].as_f64().unwrap();
        assert!(row.starts_with(&format!("| `{name}` | {cost:.2} |")), "{row}");
    }
    for claim in r["claims"].as_array().unwrap() {
        let id = claim["id"].as_str().unwrap();
        assert!(md.lines().any(|l| l.starts_with(&format!("| `{id}` |"))), "no claim {id}");
    }
    for f in FIGURES {
        assert!(md.contains(&format!("`figures/{f}.svg`")), "no figure {f}");
    }
}

/// A column of a run's `timeseries.csv`, by its header.
fn column(csv: &str, header: &str) -> Vec<f64> {
    let mut reader = csv::Reader::from_reader(csv.as_bytes());
    let k = reader.headers().unwrap().iter().position(|h| h == header).unwrap_or_else(|| panic!("no {header}"));
    reader.records().map(|r| r.unwrap()[k].parse().unwrap()).collect()
}

#[test]
fn end_to_end_reproduce_summaries_follow_from_the_time_series() {
    let r = results();
    for name in ["market", "constant-pressure S=1.0", "optimal"] {
        let c = &r["controllers"][name];
        let csv = std::fs::read_to_string(report().join(c["run"].as_str().unwrap()).join("timeseries.csv")).unwrap();
        let total: f64 = column(&csv, "global_cost").iter().sum();
        let rows = column(&csv, "global_cost").len() as f64;
        let cost = c["total_cost"].as_f64().unwrap();
        assert!((total - cost).abs() <= 1e-9 * rows + 1e-9 * cost, "{name}: {total} vs {cost}");
        let messages: f64 = column(&csv, "messages").iter().sum();
        assert_eq!(messages, c["messages"].as_f64().unwrap(), "{name}");
        let valves: Vec<String> =
            r["plant"]["valves"].as_array().unwrap().iter().map(|v| v["id"].as_str().unwrap().to_string()).collect();
        let deviations: Vec<f64> = valves
            .iter()
            .flat_map(|v| {
                let (d, q) = (column(&csv, &format!("{v}.demand_m3h")), column(&csv, &format!("{v}.flow_m3h")));
                d.into_iter().zip(q).map(|(d, q)| (d - q).abs()).collect::<Vec<_>>()
            })
            .collect();
        let mean = deviations.iter().sum::<f64>() / deviations.len() as f64;
        let expected = c["flow_deviation_mean"].as_f64().unwrap();
        assert!((mean - expected).abs() < 1e-8, "{name}: {mean} vs {expected}");
    }
}

/// The `data-value`s of each `data-field` in the row that starts with `marker` in `html`.
fn row_values(html: &str, marker: &str) -> Vec<(String, f64)> {
    let start = html.find(marker).unwrap_or_else(|| panic!("no row {marker}"));
    let row = &html[start..start + html[start..].find("</tr>").unwrap()];
    row.split("data-field=\"")
        .skip(1)
        .filter_map(|part| {
            let field = &part[..part.find('"')?];
            let value = part.split("data-value=\"").nth(1)?;
            let value = &value[..value.find('"')?];
            (!part[..part.find('>')?].contains("class=\"na\"")).then(|| (field.to_string(), value.parse().unwrap()))
        })
        .collect()
}

#[test]
fn end_to_end_reproduce_report_shows_the_numbers_of_results_json() {
    let r = results();
    let html = std::fs::read_to_string(report().join("report.html")).unwrap();
    let table = &html[html.find("id=\"controllers-table\"").unwrap()..];
    let table = &table[..table.find("</table>").unwrap()];
    let shown = [METRICS.as_slice(), &["cost_relative_to_mpc", "cost_relative_to_optimal"]].concat();
    for name in DAY_TABLE {
        let c = &r["controllers"][name];
        let values = row_values(table, &format!("<tr data-controller=\"{name}\">"));
        assert_eq!(values.len(), shown.len(), "{name}: {values:?}");
        for (field, v) in values {
            assert_eq!(Some(v), c[&field].as_f64(), "{name}.{field}");
        }
    }
    for claim in r["claims"].as_array().unwrap() {
        let holds = match &claim["holds"] {
            Value::Bool(b) => b.to_string(),
            _ => "null".to_string(),
        };
        let marker = format!("data-claim=\"{}\" data-holds=\"{holds}\"", claim["id"].as_str().unwrap());
        assert!(html.contains(&marker), "{marker}");
    }
    for id in FIGURES {
        let at = html.find(&format!("<figure id=\"fig-{id}\">")).unwrap_or_else(|| panic!("no figure {id}"));
        let figure = &html[at..at + html[at..].find("</figure>").unwrap()];
        assert!(figure.contains("<img class=\"plot\"") && figure.contains("src=\"data:image/png;base64,"), "{id}");
    }
}

/// The Chromium binary on PATH, if any.
fn chromium() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).flat_map(|d| ["chromium", "chromium-browser"].map(|n| d.join(n))).find(|p| p.is_file())
}

#[test]
fn slow_end_to_end_report_in_chromium() {
    let Some(browser) = chromium() else {
        let required = std::env::var("FLUIDMAS_REQUIRE_CHROMIUM").is_ok_and(|v| v == "1");
        assert!(!required, "FLUIDMAS_REQUIRE_CHROMIUM=1 but no chromium on PATH: apt-get install -y chromium");
        eprintln!(
            "skipped: no chromium on PATH (apt-get install -y chromium; FLUIDMAS_REQUIRE_CHROMIUM=1 makes this fatal)"
        );
        return;
    };
    let r = results();
    let page = report().join("report.html");
    let profile = report().join("chromium-profile");
    let mut child = Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--virtual-time-budget=10000",
            "--window-size=1280,1024",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--dump-dom")
        .arg(format!("file://{}", page.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Read the DOM while Chromium writes it (it is larger than a pipe's buffer).
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || std::io::read_to_string(stdout));
    let deadline = Instant::now() + Duration::from_secs(120);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("chromium did not finish within 120 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let dom = reader.join().unwrap().unwrap();
    let check = dom.find("id=\"page-check\"").map(|k| &dom[k..k + dom[k..].find('>').unwrap()]).expect("no page check");
    let attr = |name: &str| -> usize {
        let v = check
            .split(&format!("{name}=\""))
            .nth(1)
            .unwrap_or_else(|| panic!("the page's script did not run: {check}"));
        v[..v.find('"').unwrap()].parse().unwrap()
    };
    let drawn = r["figures"].as_array().unwrap().iter().filter(|f| f["available"] == true).count();
    assert_eq!(drawn, FIGURES.len(), "every figure is drawn");
    assert_eq!(attr("data-figures"), drawn, "{check}");
    assert_eq!(attr("data-figures-ok"), drawn, "a figure did not render: {check}");
    let html = std::fs::read_to_string(&page).unwrap();
    assert_eq!(attr("data-tables"), html.matches("<table").count(), "{check}");
    for id in [
        "controllers-table",
        "claims-table",
        "disruption-table",
        "faults-table",
        "startup-table",
        "pumps-table",
        "runs-table",
    ] {
        assert!(dom.contains(&format!("id=\"{id}\"")), "no table {id} in the rendered page");
    }
}
