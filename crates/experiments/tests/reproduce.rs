//! `fluidmas reproduce --quick` end to end, run once for all tests here (about half a minute in
//! release mode): every number of the report is the one in `results.json`, which is the one in
//! each run's `summary.json`, a few of which are recomputed from `timeseries.csv`; and the page
//! shows every figure and table in headless Chromium.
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
        let study = Reproduction::new(Options { data, out: out.clone(), quick: true, retrain: false }).unwrap();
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

#[test]
fn end_to_end_reproduce_results_equal_the_run_summaries() {
    let r = results();
    let controllers = r["controllers"].as_object().unwrap();
    assert_eq!(controllers.len(), r["controller_order"].as_array().unwrap().len());
    let mut ran = 0;
    for (name, c) in controllers {
        for m in METRICS {
            assert!(c.get(m).is_some(), "{name}: no field {m}");
        }
        if c["available"] == true {
            ran += 1;
            let summary = json(&report().join(c["run"].as_str().unwrap()).join("summary.json"));
            for m in METRICS {
                assert_eq!(&c[m], summary_field(&summary, m), "{name}.{m}");
            }
        } else {
            assert!(c["reason"].as_str().is_some_and(|s| s.contains("not implemented")), "{name}: {}", c["reason"]);
            assert!(METRICS.iter().all(|m| c[m].is_null()), "{name}: numbers without a run");
        }
    }
    assert!(ran >= 15, "the conventional strategies, the market and the optimum run today: {ran}");
    for claim in r["claims"].as_array().unwrap() {
        assert!(claim["claim"].is_string() && claim["evidence"].is_string(), "{claim}");
        assert!(claim["holds"].is_boolean() || claim["holds"].is_null(), "{claim}");
        if claim["holds"].is_null() {
            assert!(claim["evidence"].as_str().unwrap().starts_with("not tested"), "{claim}");
        }
    }
    assert_eq!(r["study"]["quick"], true);
    assert!(r["software_version"].as_str().unwrap().starts_with("fluidmas "));
    assert!(r["scenarios"][0]["seed"].is_u64() && r["runs"][0]["seed"].is_u64());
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
    for name in r["controller_order"].as_array().unwrap() {
        let name = name.as_str().unwrap();
        let c = &r["controllers"][name];
        let values = row_values(table, &format!("<tr data-controller=\"{name}\">"));
        if c["available"] == true {
            let numbers = c.as_object().unwrap().iter().filter(|(k, v)| v.is_number() && shown.contains(&k.as_str()));
            assert_eq!(values.len(), numbers.count(), "{name}: {values:?}");
            for (field, v) in values {
                assert_eq!(Some(v), c[&field].as_f64(), "{name}.{field}");
            }
        } else {
            assert!(values.is_empty(), "{name}: numbers without a run");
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
    for f in r["figures"].as_array().unwrap() {
        let at = html.find(&format!("<figure id=\"fig-{}\">", f["id"].as_str().unwrap())).unwrap();
        let figure = &html[at..at + html[at..].find("</figure>").unwrap()];
        if f["available"] == true {
            assert!(figure.contains("<img class=\"plot\"") && figure.contains("src=\"data:image/png;base64,"), "{f}");
            assert!(report().join(f["svg"].as_str().unwrap()).is_file());
        } else {
            assert!(figure.contains("Not drawn"), "{f}");
        }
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
    assert!(drawn >= 4, "costs, trade-off, the market's start-up and the disruption are drawn today");
    assert_eq!(attr("data-figures"), drawn, "{check}");
    assert_eq!(attr("data-figures-ok"), drawn, "a figure did not render: {check}");
    let html = std::fs::read_to_string(&page).unwrap();
    assert_eq!(attr("data-tables"), html.matches("<table").count(), "{check}");
    for id in ["controllers-table", "claims-table", "disruption-table", "startup-table", "pumps-table", "runs-table"] {
        assert!(dom.contains(&format!("id=\"{id}\"")), "no table {id} in the rendered page");
    }
}
