//! `fluidmas soak`: the soak test of [`experiments::soak`] on a network file, its summary and a
//! progress bar (on a terminal only).

use std::path::PathBuf;

use anyhow::{Result, bail};
use experiments::soak::{MASS_TOLERANCE_M3H, SoakOptions, SoakSummary};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(clap::Args)]
pub struct SoakArgs {
    /// Network file: TOML (e.g. data/networks/booster_station.toml, or a `fluidmas generate`
    /// plant's network.toml) or EPANET .inp.
    network: PathBuf,
    /// Control periods to run.
    #[arg(long, default_value_t = 100_000)]
    steps: u64,
    /// Seed of the random commands.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Time between commands (s); a whole number of physics steps.
    #[arg(long, default_value_t = control::DEFAULT_CONTROL_PERIOD)]
    control_period: f64,
    /// Physics step (s).
    #[arg(long, default_value_t = hydraulics::DEFAULT_DT)]
    dt: f64,
    /// Largest mass imbalance allowed at a junction (m³/h).
    #[arg(long, default_value_t = MASS_TOLERANCE_M3H)]
    mass_tolerance: f64,
    /// Commands alone: no random plant faults.
    #[arg(long)]
    no_faults: bool,
    /// Print the summary as JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn soak(args: &SoakArgs) -> Result<()> {
    let network = hydraulics::load_network(&args.network)?;
    let options = SoakOptions {
        periods: args.steps,
        seed: args.seed,
        control_period: args.control_period,
        dt: args.dt,
        mass_tolerance: args.mass_tolerance,
        faults: !args.no_faults,
    };
    // indicatif draws nothing when standard error is no terminal.
    let bar = ProgressBar::new(args.steps);
    if let Ok(style) = ProgressStyle::with_template("{bar:40} {pos}/{len} periods, {per_sec}, {eta} left") {
        bar.set_style(style);
    }
    let summary = experiments::soak::soak(network, &options, &mut |done| bar.set_position(done))?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", text(&summary));
    }
    let failures = summary.failure_count();
    if failures > 0 {
        bail!("the soak found {failures} failures in {} control periods", summary.periods);
    }
    Ok(())
}

/// The summary as lines of text.
fn text(s: &SoakSummary) -> String {
    let mut t = format!(
        "soak of '{}': {} control periods of {} s ({} physics steps of {} s), seed {}\n",
        s.network, s.periods, s.control_period_s, s.physics_steps, s.dt_s, s.seed
    );
    t += &format!(
        "  commands: {} valid, {} invalid rejected, {} invalid accepted\n",
        s.commands, s.invalid_commands_rejected, s.invalid_commands_accepted
    );
    let faults: Vec<String> = s.faults.iter().map(|(kind, n)| format!("{n} {kind}")).collect();
    let faults = if faults.is_empty() { "none".to_string() } else { faults.join(", ") };
    t += &format!("  plant faults injected: {faults}\n");
    t += &format!("  solver failures:         {}\n", s.solver_failures);
    t += &format!("  non-finite states:       {}\n", s.non_finite_states);
    t += &format!(
        "  mass-balance violations: {} (every junction, every period; largest imbalance {:.2e} m³/h, tolerance {:.0e})\n",
        s.mass_violations, s.largest_mass_imbalance_m3h, s.mass_tolerance_m3h
    );
    t += &format!("  most Newton iterations in one step: {}\n", s.most_iterations);
    t += &format!("  wall time {:.1} s, {:.0} control periods/s\n", s.wall_s, s.periods_per_second());
    for f in &s.failures {
        t += &format!("  failure at period {} (t = {} s): {:?}: {}\n", f.period, f.time_s, f.kind, f.detail);
    }
    t
}
