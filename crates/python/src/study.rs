//! Scenarios and runs from Python: `fluidmas.run`, `fluidmas.controllers`,
//! `fluidmas.generate_building`.

use std::path::{Path, PathBuf};

use agents::AgentKind;
use experiments::{RunResult, Scenario};
use numpy::{PyArray1, ToPyArray};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::error::{fail, guarded};

/// The catalogue of controllers (`fluidmas controllers`): per controller its name, description
/// and parameters with their defaults.
#[pyfunction]
pub fn controllers(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    guarded(|| {
        let list = PyList::empty(py);
        for c in control::catalogue() {
            let entry = PyDict::new(py);
            entry.set_item("name", c.name)?;
            entry.set_item("description", c.description)?;
            let parameters = PyDict::new(py);
            for p in &c.parameters {
                parameters.set_item(p.name, (p.default, p.description))?;
            }
            for p in &c.text_parameters {
                parameters.set_item(p.name, (p.default, p.description))?;
            }
            entry.set_item("parameters", parameters)?;
            list.append(entry)?;
        }
        Ok(list)
    })
}

/// The scenario in `path` with controller `controller` (the file's if `None`) and its
/// parameters `numbers` and `texts` overriding the file's, as `fluidmas run --controller
/// --param` makes it.
fn scenario_with(
    path: &Path,
    controller: Option<&str>,
    numbers: &[(String, f64)],
    texts: &[(String, String)],
) -> PyResult<Scenario> {
    let scenario = Scenario::load(path).map_err(fail)?;
    if controller.is_none() && numbers.is_empty() && texts.is_empty() {
        return Ok(scenario);
    }
    let name = controller.map_or_else(|| scenario.controller.clone(), str::to_string);
    let scenario = scenario.with_controller(&name, numbers).map_err(fail)?.with_text_parameters(texts);
    control::check_controller_parameters(&name, &scenario.parameters, &scenario.text_parameters)
        .map_err(|e| fail(format!("params: {e}")))?;
    Ok(scenario)
}

/// The time series of a run, a column per `timeseries.csv` column, in its order and with its
/// names (docs/scenarios.md), at full precision.
fn columns(result: &RunResult) -> Vec<(String, Vec<f64>)> {
    let (agents, r) = (&result.agents, &result.record);
    let counts = |c: &[u64]| c.iter().map(|&m| m as f64).collect::<Vec<f64>>();
    let mut out = vec![("time_s".to_string(), r.time.clone())];
    for (i, a) in agents.list.iter().enumerate() {
        let own: [(&str, &Vec<f64>); 6] = match a.kind {
            AgentKind::Valve => [
                ("demand_m3h", &r.demand[i]),
                ("flow_m3h", &r.flow[i]),
                ("command", &r.command[i]),
                ("setting", &r.setting[i]),
                ("pressure_bar", &r.pressure[i]),
                ("cost", &r.cost[i]),
            ],
            AgentKind::Pump => [
                ("flow_m3h", &r.flow[i]),
                ("command", &r.command[i]),
                ("setting", &r.setting[i]),
                ("pressure_bar", &r.pressure[i]),
                ("power_w", &r.power[i]),
                ("cost", &r.cost[i]),
            ],
        };
        out.extend(own.into_iter().map(|(name, v)| (format!("{}.{name}", a.id), v.clone())));
        out.push((format!("{}.messages", a.id), counts(&r.agent_messages[i])));
        out.push((format!("{}.bytes", a.id), counts(&r.agent_bytes[i])));
    }
    out.push(("global_cost".into(), r.global_cost.clone()));
    out.push(("messages".into(), counts(&r.messages)));
    out.push(("bytes".into(), counts(&r.bytes)));
    out.push(("compute_time_s".into(), r.compute_time.clone()));
    out
}

/// A summary as JSON (`summary.json`) and the columns of the time series.
type RunOutput<'py> = (String, Vec<(String, Bound<'py, PyArray1<f64>>)>);

/// Run the scenario in `path` as `fluidmas run` does (behind a central unit if `central`),
/// writing the CLI's files into `out` if given; the GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (path, controller = None, numbers = Vec::new(), texts = Vec::new(), central = false, out = None))]
pub fn run_scenario<'py>(
    py: Python<'py>,
    path: PathBuf,
    controller: Option<String>,
    numbers: Vec<(String, f64)>,
    texts: Vec<(String, String)>,
    central: bool,
    out: Option<PathBuf>,
) -> PyResult<RunOutput<'py>> {
    guarded(|| {
        let scenario = scenario_with(&path, controller.as_deref(), &numbers, &texts)?;
        let result = py.detach(|| {
            let wrap = move |c: Box<dyn control::Controller>, agents: &agents::Agents| {
                if central { experiments::runner::behind_central_unit(c, agents) } else { Ok(c) }
            };
            let result = experiments::run_with(&scenario, &wrap, &mut |_| {}).map_err(|e| e.to_string())?;
            if let Some(dir) = &out {
                experiments::write_outputs(&result, dir).map_err(|e| e.to_string())?;
            }
            Ok::<_, String>(result)
        });
        let result = result.map_err(fail)?;
        let summary = serde_json::to_string(&result.summary).map_err(fail)?;
        let columns = columns(&result).into_iter().map(|(name, v)| (name, v.to_pyarray(py))).collect();
        Ok((summary, columns))
    })
}

/// `fluidmas generate building`: a building of `zones` × `valves_per_zone` consumers with
/// `parallel_pumps` pumps per zone, its day profile of seed `seed` and a scenario of
/// `duration` s (the whole day if `None`), written as `out`/network.toml, profile.csv and
/// scenario.toml; returns the scenario's path.
#[pyfunction]
#[pyo3(signature = (out, zones, valves_per_zone, parallel_pumps = 1, seed = 1, duration = None))]
pub fn generate_building(
    out: PathBuf,
    zones: usize,
    valves_per_zone: usize,
    parallel_pumps: usize,
    seed: u64,
    duration: Option<f64>,
) -> PyResult<PathBuf> {
    guarded(|| {
        let spec = hydraulics::generate::BuildingSpec::new(zones, valves_per_zone, parallel_pumps);
        let net = hydraulics::generate::building(&spec).map_err(fail)?;
        let description = format!(
            "Generated building: {zones} zones of {valves_per_zone} consumers, {parallel_pumps} pump(s) per zone, pumps in series"
        );
        let (profile, _) = experiments::profile::servable_plant_day_profile(&net, spec.consumers_per_pump(), seed);
        let (network_file, profile_file, scenario_file) =
            (Path::new("network.toml"), Path::new("profile.csv"), out.join("scenario.toml"));
        let scenario = Scenario::for_plant(
            &net.name.clone(),
            &description,
            scenario_file.clone(),
            out.join(network_file),
            out.join(profile_file),
            net,
            profile,
            duration,
            seed,
        )
        .map_err(fail)?;
        let write = |path: &Path, text: String| {
            std::fs::write(path, text).map_err(|e| fail(format!("cannot write {}: {e}", path.display())))
        };
        std::fs::create_dir_all(&out).map_err(|e| fail(format!("cannot create {}: {e}", out.display())))?;
        write(&out.join(network_file), hydraulics::write_network(&scenario.network, &description))?;
        write(&out.join(profile_file), scenario.profile.to_csv())?;
        write(&scenario_file, scenario.to_toml(network_file, profile_file))?;
        Ok(scenario_file)
    })
}
