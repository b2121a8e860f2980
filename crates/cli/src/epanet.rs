//! The commands on EPANET networks: `convert` between fluidmas's TOML and EPANET's `.inp`, and
//! the extended-period run of an `.inp` file (`simulate NET.inp`).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use hydraulics::inp::{self, FlowUnits, InpModel};
use hydraulics::period::{self, PeriodRun, RunOptions, Schedule};
use hydraulics::{LinkStatus, Network, units::BAR_PER_METRE};

use crate::staging;

/// Read a network file as the `.inp` model: an `.inp` file with its schedule, a TOML network
/// with none. The `.inp` reader's warnings go to standard error.
pub fn read_model(path: &Path) -> Result<InpModel> {
    if inp::is_inp(path) {
        let model = inp::read_inp(path)?;
        for warning in &model.warnings {
            eprintln!("warning: {}: {warning}", path.display());
        }
        Ok(model)
    } else {
        Ok(InpModel::from_network(hydraulics::load_network(path)?))
    }
}

/// What of an extended-period schedule a TOML network cannot hold, if anything: patterns,
/// controls, a duration, head or speed patterns.
fn schedule_beyond_toml(schedule: &Schedule) -> Option<String> {
    let mut held = Vec::new();
    let count = |n: usize, what: &str| (n > 0).then(|| format!("{n} {what}{}", if n == 1 { "" } else { "s" }));
    held.extend(count(schedule.patterns.len(), "pattern"));
    held.extend(count(schedule.controls.len(), "control"));
    held.extend(count(schedule.head_patterns.len() + schedule.speed_patterns.len(), "head or speed pattern"));
    if schedule.times.duration > 0 {
        held.push(format!("a duration of {} s", schedule.times.duration));
    }
    (!held.is_empty()).then(|| held.join(", "))
}

/// `fluidmas convert IN OUT`: TOML ⇄ `.inp` by the extensions (`.inp` to `.inp` rewrites the file,
/// e.g. in other flow units).
pub fn convert(input: &Path, output: &Path, flow_units: Option<&str>, network_only: bool, force: bool) -> Result<()> {
    if output.exists() && !force {
        bail!("{} exists; pass --force to replace it", output.display());
    }
    let mut model = read_model(input)?;
    let text = if inp::is_inp(output) {
        if let Some(word) = flow_units {
            model.layout.options.flow_units = FlowUnits::from_keyword(word).with_context(|| {
                let all: Vec<&str> = FlowUnits::ALL.iter().map(|u| u.keyword()).collect();
                format!("--flow-units {word}: not an EPANET flow unit; use one of {}", all.join(", "))
            })?;
        }
        inp::write_inp(&model).with_context(|| format!("cannot write {} as .inp", input.display()))?
    } else {
        if flow_units.is_some() {
            bail!("--flow-units sets the units of an .inp output; a TOML network is always in m³/h");
        }
        if let Some(lost) = schedule_beyond_toml(&model.schedule).filter(|_| !network_only) {
            bail!(
                "{} holds an extended-period schedule ({lost}) that a TOML network cannot hold; \
                 write an .inp instead, or pass --network-only to write the network at the start of its period",
                input.display()
            );
        }
        hydraulics::write_network(&model.network, "")
    };
    staging::staged_file(output, |partial| {
        std::fs::write(partial, &text).with_context(|| format!("cannot write {}", partial.display()))
    })?;
    eprintln!("wrote {} ({} nodes, {} links)", output.display(), model.network.nodes.len(), model.network.links.len());
    Ok(())
}

/// `fluidmas simulate NET.inp`: the extended-period run as EPANET makes it, a CSV row per
/// hydraulic time. `duration` (s) replaces the file's `[TIMES] DURATION`.
pub fn simulate_period(path: &Path, duration: Option<f64>, out: Option<&PathBuf>) -> Result<()> {
    let mut model = read_model(path)?;
    if let Some(d) = duration {
        if !(d.is_finite() && d >= 0.0 && d.fract() == 0.0) {
            bail!("--duration {d}: an extended-period run lasts a whole number of seconds ≥ 0");
        }
        model.schedule.times.duration = d as u64;
    }
    let started = Instant::now();
    let run = period::run(&model.network, &model.schedule, RunOptions::default())
        .with_context(|| format!("extended-period run of {}", path.display()))?;
    let wall = started.elapsed().as_secs_f64();
    match out {
        Some(file) => staging::staged_file(file, |partial| {
            let writer = File::create(partial).with_context(|| format!("cannot create {}", partial.display()))?;
            write_period(&model.network, &run, BufWriter::new(writer))
        })?,
        None => write_period(&model.network, &run, BufWriter::new(std::io::stdout().lock()))?,
    }
    let iterations: usize = run.snapshots.iter().map(|s| s.iterations).sum();
    eprintln!(
        "{}: {} hydraulic times over {} s, {iterations} Newton trials, {:.3} s wall time",
        model.network.name,
        run.snapshots.len(),
        run.snapshots.last().map_or(0, |s| s.time),
        wall
    );
    Ok(())
}

/// The CSV of an extended-period run: `time_s`, then per node its head (m), pressure (bar) and
/// delivered demand (m³/h), per link its flow (m³/h) and status, per tank its level (m).
fn write_period(net: &Network, run: &PeriodRun, out: impl Write) -> Result<()> {
    let mut csv = csv::Writer::from_writer(out);
    let mut header = vec!["time_s".to_string()];
    for n in &net.nodes {
        header.extend([format!("{}.head_m", n.id), format!("{}.pressure_bar", n.id), format!("{}.demand_m3h", n.id)]);
    }
    for l in &net.links {
        header.extend([format!("{}.flow_m3h", l.id), format!("{}.status", l.id)]);
    }
    header.extend(run.tanks.iter().map(|&t| format!("{}.level_m", net.nodes[t].id)));
    csv.write_record(&header)?;
    for s in &run.snapshots {
        let mut row = vec![s.time.to_string()];
        for (k, n) in net.nodes.iter().enumerate() {
            let h = s.heads[k];
            row.extend([
                format!("{:.9}", h / BAR_PER_METRE),
                format!("{:.9}", n.pressure(h)),
                format!("{:.9}", s.demands[k]),
            ]);
        }
        for (q, status) in s.flows.iter().zip(&s.status) {
            let status = match status {
                LinkStatus::Open => "open",
                LinkStatus::Closed => "closed",
                LinkStatus::Active => "active",
            };
            row.extend([format!("{q:.9}"), status.to_string()]);
        }
        row.extend(s.tank_levels.iter().map(|l| format!("{l:.9}")));
        csv.write_record(&row)?;
    }
    csv.flush()?;
    Ok(())
}
