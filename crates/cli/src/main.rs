//! `fluidmas` — the command-line tool of the fluidmas testbed. A thin layer: it parses arguments,
//! calls the library crates and writes their results.

mod output;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use hydraulics::{DEFAULT_DT, HydraulicState, Network, Report, Simulator, Solver, load_network};

#[derive(Parser)]
#[command(
    name = "fluidmas",
    version,
    about = "Simulate and control pump-and-valve networks with software agents"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One steady state of a network for given pump speeds and valve openings.
    Solve {
        /// Network file (TOML), e.g. data/networks/booster_station.toml.
        network: PathBuf,
        /// A command ID.QUANTITY=VALUE: pump1.speed=0.8, valve3.opening=0.5 (repeatable).
        #[arg(long = "set", value_name = "ID.QUANTITY=VALUE")]
        set: Vec<String>,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
    },
    /// A dynamic run with fixed commands: starts in the steady state of the network file's own
    /// settings and applies the --set commands at t = 0 (a step response).
    Simulate {
        /// Network file (TOML).
        network: PathBuf,
        /// Simulated time (s).
        #[arg(long)]
        duration: f64,
        /// Physics step (s).
        #[arg(long, default_value_t = DEFAULT_DT)]
        dt: f64,
        /// A command ID.QUANTITY=VALUE applied at t = 0 (repeatable).
        #[arg(long = "set", value_name = "ID.QUANTITY=VALUE")]
        set: Vec<String>,
        /// Time between output rows (s); rounded to whole physics steps.
        #[arg(long, default_value_t = 0.5)]
        interval: f64,
        /// CSV file for the time series; standard output if absent.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Json,
    Table,
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Solve {
            network,
            set,
            format,
        } => solve(&network, &set, format),
        Command::Simulate {
            network,
            duration,
            dt,
            set,
            interval,
            out,
        } => simulate(&network, duration, dt, &set, interval, out.as_ref()),
    }
}

fn load(path: &PathBuf) -> Result<Network> {
    Ok(load_network(path)?)
}

fn solve(path: &PathBuf, set: &[String], format: Format) -> Result<()> {
    let net = load(path)?;
    let mut commands = net.initial_settings();
    for spec in set {
        net.apply_setting(&mut commands, spec)
            .with_context(|| format!("--set {spec}"))?;
    }
    let settings = net.steady_settings(&commands);
    let mut state = HydraulicState::cold(&net);
    let stats = Solver::new(&net).solve_steady(&net, &settings, &mut state)?;
    let report = Report::new(&net, &settings, &state, stats);
    match format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&report)?),
        Format::Table => print!("{}", output::table(&net, &report)),
    }
    Ok(())
}

fn simulate(
    path: &PathBuf,
    duration: f64,
    dt: f64,
    set: &[String],
    interval: f64,
    out: Option<&PathBuf>,
) -> Result<()> {
    if !(duration.is_finite() && duration >= 0.0) {
        bail!("--duration must be a non-negative number of seconds, got {duration}");
    }
    if !(interval.is_finite() && interval > 0.0) {
        bail!("--interval must be a positive number of seconds, got {interval}");
    }
    let net = load(path)?;
    let mut sim = Simulator::new(net, dt)?;
    for spec in set {
        sim.apply_setting(spec)
            .with_context(|| format!("--set {spec}"))?;
    }
    let steps = (duration / dt).round() as u64;
    let every = ((interval / dt).round() as u64).max(1);
    let mut writer = output::TimeSeries::create(out, sim.network())?;
    writer.row(&sim)?;
    let progress = output::progress(steps);
    let started = Instant::now();
    for step in 1..=steps {
        sim.step()
            .with_context(|| format!("at t = {:.3} s", sim.time()))?;
        if step % every == 0 || step == steps {
            writer.row(&sim)?;
        }
        if step % 4096 == 0 {
            progress.set_position(step);
        }
    }
    progress.finish_and_clear();
    writer.finish()?;
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "simulated {:.1} s in {} steps of {} s: {:.3} s wall time, {:.0}× real time",
        sim.time(),
        steps,
        dt,
        wall,
        sim.time() / wall.max(1e-9)
    );
    Ok(())
}
