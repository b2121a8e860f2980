//! Writing results for people (tables, progress) and for programs (CSV).

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use hydraulics::{LinkKind, Network, Report, Simulator};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A steady state as aligned text tables.
pub fn table(net: &Network, r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: converged in {} iterations (largest energy residual {:.1e} bar)\n",
        net.name, r.iterations, r.residual
    );
    let _ = writeln!(s, "{:<12} {:>7} {:>11} {:>9} {:>9}", "pump", "speed", "flow m³/h", "head bar", "power W");
    for (id, p) in &r.pumps {
        let _ = writeln!(s, "{id:<12} {:>7.3} {:>11.4} {:>9.4} {:>9.2}", p.speed, p.flow, p.head, p.power);
    }
    let _ = writeln!(s, "\n{:<12} {:>7} {:>11} {:>9}", "valve", "opening", "flow m³/h", "Δp bar");
    for (id, v) in &r.valves {
        let _ = writeln!(s, "{id:<12} {:>7.3} {:>11.4} {:>9.4}", v.opening, v.flow, v.pressure_drop);
    }
    let _ = writeln!(s, "\n{:<12} {:>9} {:>12}", "node", "head m", "pressure bar");
    for n in &net.nodes {
        let nr = &r.nodes[&n.id];
        let _ = writeln!(s, "{:<12} {:>9.4} {:>12.4}", n.id, nr.head, nr.pressure);
    }
    s
}

/// The controller catalogue as text.
pub fn controllers(catalogue: &[control::ControllerInfo]) -> String {
    let mut s = String::new();
    for c in catalogue {
        let _ = writeln!(s, "{:<24} {}", c.name, c.description);
        for p in &c.parameters {
            let _ = writeln!(s, "    --param {}=VALUE   (default {}) {}", p.name, p.default, p.description);
        }
        for p in &c.text_parameters {
            let _ = writeln!(s, "    --param {}=TEXT   (default {}) {}", p.name, p.default, p.description);
        }
    }
    s
}

/// A surrogate's validation R² per output, and the smallest.
pub fn r2_table(s: &learning::Surrogate) -> String {
    let mut out = format!("surrogate of '{}', MLP {:?}, R² on the held-out 20 %:\n", s.network, s.mlp.sizes);
    for (name, r2) in &s.r2 {
        let _ = writeln!(out, "  {name:<24} {r2:.5}");
    }
    let _ = writeln!(out, "  {:<24} {:.5}", "minimum", s.r2_min);
    out
}

/// A progress bar for a long run (a scenario, a simulation) that appears once the run has taken a
/// second (runs that end sooner print nothing); hidden when stderr is no terminal.
pub struct RunProgress {
    bar: ProgressBar,
    started: Instant,
    shown: bool,
}

impl RunProgress {
    pub fn new() -> Self {
        let bar = ProgressBar::hidden();
        bar.set_length(1000);
        if let Ok(style) = ProgressStyle::with_template("{bar:40} {percent}% of the run, {eta} left") {
            bar.set_style(style);
        }
        RunProgress { bar, started: Instant::now(), shown: false }
    }

    /// The run is `fraction` done.
    pub fn update(&mut self, fraction: f64) {
        if !self.shown && self.started.elapsed().as_secs_f64() > 1.0 {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
            self.shown = true;
        }
        self.bar.set_position((fraction * 1000.0) as u64);
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// The progress bar of `fluidmas reproduce`: simulated seconds of all runs together, and the
/// runs finished; hidden when stderr is no terminal.
pub struct StudyProgress {
    bar: ProgressBar,
}

impl StudyProgress {
    /// A bar for `simulated_s` seconds of simulation in `runs` runs.
    pub fn new(simulated_s: f64, runs: usize) -> Self {
        let bar = ProgressBar::new((simulated_s * 1e3) as u64);
        if let Ok(style) =
            ProgressStyle::with_template("{bar:40} {percent}% simulated, {msg}, {elapsed} elapsed, {eta} left")
        {
            bar.set_style(style);
        }
        bar.set_message(format!("0 of {runs} runs"));
        StudyProgress { bar }
    }

    pub fn update(&self, p: experiments::reproduce::Progress) {
        self.bar.inc((p.simulated_s * 1e3) as u64);
        if p.runs_done > 0 {
            self.bar.set_message(format!("{} of {} runs", p.runs_done, p.runs));
        }
    }

    /// A line above the bar (printed whether or not the bar is shown).
    pub fn note(&self, text: &str) {
        self.bar.suspend(|| eprintln!("{text}"));
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// The CSV time series of a dynamic run: time, then every node pressure, link flow, pump
/// speed and power, valve opening; an id holding a comma or a double quote is quoted.
pub struct TimeSeries {
    out: csv::Writer<Box<dyn Write>>,
    fields: Vec<String>,
}

impl TimeSeries {
    pub fn create(path: Option<&PathBuf>, net: &Network) -> Result<Self> {
        let out: Box<dyn Write> = match path {
            Some(p) => {
                Box::new(BufWriter::new(File::create(p).with_context(|| format!("cannot create {}", p.display()))?))
            }
            None => Box::new(BufWriter::new(std::io::stdout().lock())),
        };
        let mut header = vec!["time_s".to_string()];
        header.extend(net.nodes.iter().map(|n| format!("{}.pressure_bar", n.id)));
        header.extend(net.links.iter().map(|l| format!("{}.flow_m3h", l.id)));
        for l in &net.links {
            match l.kind {
                LinkKind::Pump(_) => header.extend([format!("{}.speed", l.id), format!("{}.power_w", l.id)]),
                LinkKind::Valve(_) => header.push(format!("{}.opening", l.id)),
                _ => {}
            }
        }
        let mut out = csv::Writer::from_writer(out);
        out.write_record(&header)?;
        Ok(TimeSeries { out, fields: Vec::with_capacity(header.len()) })
    }

    pub fn row(&mut self, sim: &Simulator) -> Result<()> {
        let (net, state, actual) = (sim.network(), sim.state(), sim.actual_settings());
        let fields = &mut self.fields;
        fields.clear();
        fields.push(format!("{:.6}", sim.time()));
        fields.extend(net.nodes.iter().zip(&state.heads).map(|(n, &h)| format!("{:.9}", n.pressure(h))));
        fields.extend(state.flows.iter().map(|q| format!("{q:.9}")));
        for (k, l) in net.links.iter().enumerate() {
            match &l.kind {
                LinkKind::Pump(p) => {
                    fields.push(format!("{:.9}", actual[k]));
                    fields.push(format!("{:.6}", p.pump_power(state.flows[k], actual[k])));
                }
                LinkKind::Valve(_) => fields.push(format!("{:.9}", actual[k])),
                _ => {}
            }
        }
        self.out.write_record(&*fields)?;
        Ok(())
    }

    pub fn finish(mut self) -> Result<()> {
        self.out.flush()?;
        Ok(())
    }
}
