//! `fluidmas` — the command-line tool of the fluidmas testbed. A thin layer: it parses arguments,
//! calls the library crates and writes their results.

mod epanet;
mod output;
mod processes;
mod soak;
mod staging;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use clap::{Parser, Subcommand, ValueEnum};
use hydraulics::{DEFAULT_DT, HydraulicState, Network, Report, Simulator, Solver, load_network};

#[derive(Parser)]
#[command(name = "fluidmas", version, about = "Simulate and control pump-and-valve networks with software agents")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One steady state of a network for given pump speeds and valve openings.
    Solve {
        /// Network file: TOML (e.g. data/networks/booster_station.toml) or EPANET .inp (its
        /// state at the start of its period, e.g. data/networks/epanet/Net1.inp).
        network: PathBuf,
        /// A command ID.QUANTITY=VALUE: pump1.speed=0.8, valve3.opening=0.5 (repeatable).
        #[arg(long = "set", value_name = "ID.QUANTITY=VALUE")]
        set: Vec<String>,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
    },
    /// A dynamic run with fixed commands: starts in the steady state of the network file's own
    /// settings and applies the --set commands at t = 0 (a step response). For an EPANET .inp
    /// file: its extended-period run as EPANET makes it (patterns, tanks, simple controls,
    /// EPANET's hydraulic time step), a CSV row per hydraulic time.
    Simulate {
        /// Network file: TOML, or EPANET .inp.
        network: PathBuf,
        /// Simulated time (s): a whole number of physics steps (TOML; required), or of seconds
        /// (.inp; default: the file's [TIMES] DURATION).
        #[arg(long)]
        duration: Option<f64>,
        /// Physics step (s); must divide the duration.
        #[arg(long, default_value_t = DEFAULT_DT)]
        dt: f64,
        /// A command ID.QUANTITY=VALUE applied at t = 0 (repeatable).
        #[arg(long = "set", value_name = "ID.QUANTITY=VALUE")]
        set: Vec<String>,
        /// Time between output rows (s); rounded to whole physics steps.
        #[arg(long, default_value_t = 0.5)]
        interval: f64,
        /// CSV file for the time series (it appears when the run is complete); standard output
        /// if absent.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Convert a network between fluidmas's TOML and EPANET's .inp, by the files' extensions
    /// (docs/inp-format.md says what each direction keeps).
    Convert {
        /// Network file to read (.toml or .inp).
        input: PathBuf,
        /// File to write (.toml or .inp); it appears when complete.
        output: PathBuf,
        /// Flow units of an .inp output: CFS, GPM, MGD, IMGD, AFD, LPS, LPM, MLD, CMH, CMD, CMS
        /// (default: the input's; CMH for a TOML network).
        #[arg(long)]
        flow_units: Option<String>,
        /// From an .inp with patterns, controls or a duration: write the TOML network at the
        /// start of its period and drop the schedule (refused without this flag).
        #[arg(long)]
        network_only: bool,
        /// Replace an existing output file.
        #[arg(long)]
        force: bool,
    },
    /// Run a scenario with a controller: writes timeseries.csv, summary.json and
    /// timeseries.svg/.png into the output folder.
    Run {
        /// Scenario file (TOML), e.g. data/scenarios/day30min.toml.
        scenario: PathBuf,
        #[command(flatten)]
        controller: ControllerArgs,
        /// Output folder; it appears when all its files are written.
        #[arg(long)]
        out: PathBuf,
        /// Replace a non-empty output folder (everything in it is removed).
        #[arg(long)]
        force: bool,
    },
    /// The plant of a scenario as a process of its own: it simulates, sends each agent process
    /// its sensors and steps a control period once every agent's command of that period has
    /// come (lockstep over Zenoh; needs the cargo feature `zenoh`; docs/net.md).
    Plant {
        scenario: PathBuf,
        #[command(flatten)]
        controller: ControllerArgs,
        #[command(flatten)]
        net: processes::NetArgs,
        /// Output folder (the outputs of `fluidmas run`); it appears when all its files are written.
        #[arg(long, required_unless_present = "into")]
        out: Option<PathBuf>,
        /// Replace a non-empty output folder.
        #[arg(long)]
        force: bool,
        /// Write the outputs into this existing folder as they come (what `launch` uses).
        #[arg(long, hide = true, conflicts_with = "out")]
        into: Option<PathBuf>,
    },
    /// One agent of a scenario as a process of its own: its own logic of the controller, on the
    /// sensors the plant process sends it (needs the cargo feature `zenoh`; docs/net.md).
    Agent {
        scenario: PathBuf,
        /// The agent: its component id, e.g. pump1.
        #[arg(long)]
        id: String,
        #[command(flatten)]
        controller: ControllerArgs,
        #[command(flatten)]
        net: processes::NetArgs,
    },
    /// Start the plant and one process per agent on this machine, in lockstep over Zenoh on the
    /// loopback, and write the outputs of `fluidmas run` and the processes' logs (logs/) into
    /// the output folder, which appears when complete (needs the cargo feature `zenoh`).
    Launch {
        scenario: PathBuf,
        #[command(flatten)]
        controller: ControllerArgs,
        /// The processes' network: zenoh (the only one).
        #[arg(long, value_enum, default_value_t = NetTransportKind::Zenoh)]
        transport: NetTransportKind,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        force: bool,
        /// Seconds each process waits for the others (at the start and each period).
        #[arg(long, default_value_t = 60.0)]
        timeout: f64,
        /// Real time, X times faster than real time (periods follow the wall clock; late
        /// commands are dropped); lockstep without it.
        #[arg(long)]
        speed: Option<f64>,
    },
    /// Parameter sweeps, in parallel across cores.
    Sweep {
        #[command(subcommand)]
        sweep: Sweep,
    },
    /// The whole study of the paper's section 3 in one command, in parallel across cores: writes
    /// DIR/report.html (self-contained), DIR/results.json, DIR/results.md, DIR/figures/ and a
    /// folder per run in DIR/runs/.
    Reproduce {
        /// Output folder; it appears when the whole study is written.
        #[arg(long, default_value = "out/report")]
        out: PathBuf,
        /// Replace a non-empty output folder (everything in it is removed).
        #[arg(long)]
        force: bool,
        /// Shorter sweeps on the first 2 minutes of the day profile (for CI).
        #[arg(long)]
        quick: bool,
        /// Rebuild the MPC/DMPC surrogate and the MADRL policies into OUT/models first, and run on
        /// them (about 20 minutes more; with --quick, seconds and toy models).
        #[arg(long)]
        retrain: bool,
        /// Data folder with scenarios/day30min.toml and scenarios/startup30s.toml.
        #[arg(long, default_value = "data")]
        data: PathBuf,
        /// The study on another plant: its day scenario (TOML, e.g. from `fluidmas generate`) in
        /// place of the data folder's; the start-up is derived from it (docs/report.md).
        #[arg(long, conflicts_with = "data")]
        scenario: Option<PathBuf>,
        /// Surrogate file for mpc, dmpc and optimal (`fluidmas surrogate train`).
        #[arg(long, conflicts_with = "retrain")]
        surrogate: Option<PathBuf>,
        /// Policy file for madrl-central (`fluidmas train madrl --observation central`).
        #[arg(long, conflicts_with = "retrain")]
        policy_central: Option<PathBuf>,
        /// Policy file for madrl-partial (`fluidmas train madrl --observation partial`).
        #[arg(long, conflicts_with = "retrain")]
        policy_partial: Option<PathBuf>,
    },
    /// The learned steady-state surrogate g(u) that MPC and DMPC optimise on.
    Surrogate {
        #[command(subcommand)]
        action: SurrogateAction,
    },
    /// List the available controllers and their parameters; with --network, whether each applies
    /// to that network and, where it does not, why and how to make it apply.
    Controllers {
        /// Network file (TOML) to check every controller against.
        #[arg(long)]
        network: Option<PathBuf>,
        /// A file parameter KEY=VALUE for the check, given to every controller that takes it:
        /// surrogate=FILE (mpc, dmpc, optimal) or policy=FILE (madrl-*) (repeatable).
        #[arg(long = "param", value_name = "KEY=VALUE", requires = "network")]
        param: Vec<String>,
    },
    /// Train controllers.
    Train {
        #[command(subcommand)]
        train: Train,
    },
    /// Generate a plant: its network file, a day profile for every consumer and a scenario that
    /// runs it (DIR/network.toml, DIR/profile.csv, DIR/scenario.toml).
    Generate {
        #[command(subcommand)]
        plant: Plant,
    },
    /// Soak test: drive a network's dynamic simulator for many control periods with random
    /// commands (uniform, extremes, abrupt reversals, invalid ones that must be rejected); count
    /// solver failures, non-finite states and mass-balance violations; exit non-zero on any
    /// (docs/soak.md).
    Soak {
        #[command(flatten)]
        args: soak::SoakArgs,
    },
    /// Generate a demand profile as CSV (the shipped profiles are made with this).
    Profile {
        #[arg(value_enum)]
        kind: ProfileKind,
        /// Seed of the random parts.
        #[arg(long, default_value_t = 2024)]
        seed: u64,
        /// Number of episodes (training profiles).
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// Network file (TOML) whose valves get a column (day and training profiles); the
        /// built-in booster station if absent.
        #[arg(long)]
        network: Option<PathBuf>,
        /// Peak demand of an average consumer (m³/h), day profiles; the fluctuations and the
        /// upper bound scale with it.
        #[arg(long, default_value_t = 0.6)]
        peak: f64,
        /// CSV file; standard output if absent.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum Plant {
    /// A building: zones stacked above a break tank, one pump set per zone, the pumps in series.
    Building {
        #[command(flatten)]
        building: BuildingArgs,
        #[command(flatten)]
        output: GenerateArgs,
    },
    /// A district: buildings on a ring main fed from one source (a meshed network).
    District {
        /// Buildings on the ring main (at least 2).
        #[arg(long, default_value_t = 3)]
        buildings: usize,
        #[command(flatten)]
        building: BuildingArgs,
        #[command(flatten)]
        output: GenerateArgs,
    },
}

/// What each generated building is made of.
#[derive(clap::Args)]
struct BuildingArgs {
    /// Pressure zones per building, stacked.
    #[arg(long, default_value_t = 2)]
    zones: usize,
    /// Consumers (valves) per zone.
    #[arg(long, default_value_t = 3)]
    valves_per_zone: usize,
    /// Pumps in parallel per zone (a redundant booster set).
    #[arg(long, default_value_t = 1)]
    parallel_pumps: usize,
}

/// Where a generated plant goes, and its scenario's seed and length.
#[derive(clap::Args)]
struct GenerateArgs {
    /// Seed of the day profile (and of the scenario).
    #[arg(long, default_value_t = 2024)]
    seed: u64,
    /// Scenario duration (s); the whole 30-minute day profile if absent.
    #[arg(long)]
    duration: Option<f64>,
    /// Output folder for network.toml, scenario.toml and profile.csv; it appears when all are
    /// written.
    #[arg(long)]
    out: PathBuf,
    /// Replace a non-empty output folder (everything in it is removed).
    #[arg(long)]
    force: bool,
}

#[derive(Subcommand)]
enum Sweep {
    /// The communication disruption (paper Fig. 10): one run per failure time, partitioned from
    /// then on, and one undisrupted; writes DIR/sweep.csv and a result folder per run.
    Disruption {
        /// Scenario file (TOML).
        scenario: PathBuf,
        #[command(flatten)]
        controller: ControllerArgs,
        /// Failure times (minutes), comma separated, each once.
        #[arg(long = "t-fail", value_delimiter = ',', default_value = "1,2,3,5,7.5,10,12.5,15,20,25")]
        t_fail: Vec<f64>,
        /// Output folder; it appears when all its runs are written.
        #[arg(long)]
        out: PathBuf,
        /// Replace a non-empty output folder (everything in it is removed).
        #[arg(long)]
        force: bool,
    },
    /// Technical faults (docs/scenarios.md): one run per fault type and onset, the fault from its
    /// onset to the end, and one undisturbed; writes DIR/sweep.csv, DIR/sweep.json, the figure
    /// DIR/faults.svg/.png and a result folder per run.
    Faults {
        /// Scenario file (TOML).
        scenario: PathBuf,
        #[command(flatten)]
        controller: ControllerArgs,
        /// Fault types, comma separated, each once (see docs/scenarios.md, "Fault sweeps").
        #[arg(long, value_delimiter = ',', default_values_t = experiments::sweep::STANDARD_SWEEP_FAULTS.map(String::from))]
        faults: Vec<String>,
        /// Fault onsets (minutes), comma separated, each once.
        #[arg(long, value_delimiter = ',', default_value = "1,2,3,5,7.5,10,12.5,15,20,25")]
        onsets: Vec<f64>,
        /// Output folder; it appears when all its runs are written.
        #[arg(long)]
        out: PathBuf,
        /// Replace a non-empty output folder (everything in it is removed).
        #[arg(long)]
        force: bool,
    },
    /// DMPC's communication rounds (paper Fig. 9): one DMPC run per number of rounds beside
    /// central MPC and the optimal benchmark; writes DIR/sweep.csv and a result folder per run.
    DmpcRounds {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Rounds: a range A..B (inclusive) or a comma-separated list, each once.
        #[arg(long, default_value = "0..9")]
        rounds: String,
        /// A parameter KEY=VALUE for the controllers of the sweep, given to each of mpc, optimal
        /// and dmpc that takes it: surrogate=FILE, horizon=2, … (repeatable).
        #[arg(long = "param", value_name = "KEY=VALUE")]
        param: Vec<String>,
        /// Output folder; it appears when all its runs are written.
        #[arg(long)]
        out: PathBuf,
        /// Replace a non-empty output folder (everything in it is removed).
        #[arg(long)]
        force: bool,
    },
    /// The scaling study (docs/scale.md): every controller on the booster station and generated
    /// buildings of growing size, one short run each, one at a time; writes DIR/scale.csv,
    /// DIR/scale.json and the log-log figures DIR/scale_time, scale_time_p99 and scale_messages
    /// (.svg, .png).
    Scale {
        /// Output folder; it appears when the study is written.
        #[arg(long)]
        out: PathBuf,
        /// Replace a non-empty output folder (everything in it is removed).
        #[arg(long)]
        force: bool,
        /// Plants, comma separated: `booster` or ZONESxVALVES_PER_ZONE (a generated building).
        #[arg(long, value_delimiter = ',', default_value = "booster,1x4,2x4,4x4,10x4,20x4,50x4,100x4,200x4")]
        sizes: Vec<String>,
        /// Controllers, comma separated; every controller of `fluidmas controllers` if absent.
        #[arg(long, value_delimiter = ',')]
        controllers: Vec<String>,
        /// Simulated time per run (s).
        #[arg(long, default_value_t = experiments::scale::Options::default().duration)]
        duration: f64,
        /// Where in the 1800 s day profile each run starts (s).
        #[arg(long, default_value_t = experiments::scale::Options::default().start)]
        start: f64,
        /// Model-based and learned controllers (optimal, mpc, dmpc, madrl-*) run on plants of at
        /// most this many agents; the others on every plant.
        #[arg(long, default_value_t = experiments::scale::Options::default().max_agents)]
        max_agents: usize,
        /// The optimal benchmark runs on plants of at most this many pumps (its exact search costs
        /// seconds a step from six pumps on).
        #[arg(long, default_value_t = experiments::scale::Options::default().optimal_max_pumps)]
        optimal_max_pumps: usize,
        /// Steady-state samples per agent of the surrogate trained for MPC and DMPC on each plant
        /// without a shipped one; 0: none trained, MPC and DMPC not applicable there.
        #[arg(long, default_value_t = experiments::scale::Options::default().surrogate_samples_per_agent)]
        surrogate_samples_per_agent: usize,
        /// Training epochs of such a surrogate.
        #[arg(long, default_value_t = experiments::scale::Options::default().surrogate_epochs)]
        surrogate_epochs: usize,
        /// Seed of the day profile, the scenarios and the surrogates.
        #[arg(long, default_value_t = experiments::scale::Options::default().seed)]
        seed: u64,
    },
}

/// `0..9` (inclusive) or `0,2,4`.
fn parse_rounds(spec: &str) -> Result<Vec<usize>> {
    let number = |s: &str| -> Result<usize> {
        s.trim().parse().with_context(|| format!("--rounds {spec}: '{s}' is not a whole number"))
    };
    let rounds: Vec<usize> = match spec.split_once("..") {
        Some((a, b)) => {
            let (a, b) = (number(a)?, number(b.trim_start_matches('='))?);
            if a > b {
                bail!("--rounds {spec}: the range is empty");
            }
            (a..=b).collect()
        }
        None => spec.split(',').map(number).collect::<Result<_>>()?,
    };
    if rounds.is_empty() {
        bail!("--rounds {spec}: no rounds given");
    }
    Ok(rounds)
}

#[derive(Subcommand)]
enum SurrogateAction {
    /// Sample random commands, solve their steady states, train the sigmoid MLP on 80 % and
    /// write the weights with the R² of every output on the held-out 20 %. The sizes default to
    /// the plant's (docs/mpc.md: samples, width and epochs grow with the agents; for the booster
    /// station 150,000 samples, 64,64, 150 epochs). Without --out the surrogate goes into the
    /// cache beside the network file, where mpc and dmpc find it.
    Train {
        /// Network file (TOML); the built-in booster station if absent (then --out is needed).
        #[arg(value_name = "NET", conflicts_with = "network")]
        network_file: Option<PathBuf>,
        /// The network file, as a flag (the same as NET).
        #[arg(long)]
        network: Option<PathBuf>,
        /// Number of samples; the plant's if absent.
        #[arg(long)]
        samples: Option<usize>,
        /// Seed of the sampling and of the training.
        #[arg(long, default_value_t = learning::Sampling::default().seed)]
        seed: u64,
        /// Training epochs; the plant's if absent.
        #[arg(long)]
        epochs: Option<usize>,
        /// Hidden layer widths, comma separated; the plant's if absent.
        #[arg(long, value_delimiter = ',')]
        hidden: Option<Vec<usize>>,
        /// Also write the sampled data set as CSV here.
        #[arg(long)]
        dataset: Option<PathBuf>,
        /// Weights file (JSON); the cache beside the network file if absent.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The R² of every output of a surrogate on its held-out 20 % (sampled again, seeded).
    Evaluate {
        /// Surrogate file; the shipped one for the network if absent.
        #[arg(long)]
        surrogate: Option<PathBuf>,
        /// Network file (TOML); the built-in booster station if absent.
        #[arg(long)]
        network: Option<PathBuf>,
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
    },
}

#[derive(Subcommand)]
enum Train {
    /// MAAC agents on the training profile (4-s episodes, random demands held 0.5 s), evaluated
    /// on the 30-min day every 60 episodes; writes DIR/policy.safetensors (the best evaluated
    /// actors), last.safetensors, curve.csv, curve.svg/.png, checkpoint.safetensors, training.json.
    Madrl {
        /// Observation set: central (all agents' outputs) or partial (own outputs); both see
        /// every valve's demand.
        #[arg(long, value_parser = ["central", "partial"])]
        observation: String,
        /// Episodes in all, over the parallel environments.
        #[arg(long, default_value_t = 4000)]
        episodes: u64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Network file (TOML); the built-in booster station if absent.
        #[arg(long)]
        network: Option<PathBuf>,
        /// Output folder; a new training appears there when complete, and one interrupted is left
        /// in OUT.partial-PID (rename it to OUT and pass --resume to continue it).
        #[arg(long, default_value = "out/train-madrl")]
        out: PathBuf,
        /// Replace a non-empty output folder (everything in it is removed).
        #[arg(long, conflicts_with = "resume")]
        force: bool,
        /// Continue from DIR/checkpoint.safetensors (its hyperparameters), in place.
        #[arg(long, conflicts_with = "param")]
        resume: bool,
        /// A hyperparameter KEY=VALUE: levels (action levels M) or a MAAC setting such as
        /// batch, gamma, tau, reward_scale, pi_lr, q_lr, actor_hidden (repeatable; see
        /// docs/madrl.md).
        #[arg(long = "param", value_name = "KEY=VALUE")]
        param: Vec<String>,
        /// Scenario the actors are evaluated on during training; the best checkpoint by its
        /// total cost is the policy kept (default: data/scenarios/day30min.toml for the built-in
        /// booster station, none for --network).
        #[arg(long)]
        evaluate: Option<PathBuf>,
        /// Evaluate every this many episodes.
        #[arg(long, default_value_t = experiments::madrl::EVALUATE_EVERY)]
        evaluate_every: u64,
        /// Do not evaluate: keep the last actors.
        #[arg(long, conflicts_with = "evaluate")]
        no_evaluate: bool,
        /// A hyperparameter search of N trials within --episodes, each evaluated on --evaluate:
        /// --param KEY=a|b, KEY=LO..HI or KEY=log:LO..HI searches a key, KEY=VALUE fixes it;
        /// writes DIR/search.csv, search.svg/.png, policy.safetensors (the best trial's) and
        /// trials/K/ (docs/madrl.md).
        #[arg(long, value_name = "N", conflicts_with_all = ["resume", "no_evaluate"])]
        search: Option<usize>,
    },
}

/// Which controller a run uses, and how.
#[derive(clap::Args)]
struct ControllerArgs {
    /// Controller (see `fluidmas controllers`); the scenario's own if absent.
    #[arg(long)]
    controller: Option<String>,
    /// A controller parameter KEY=VALUE, e.g. safety_factor=1.2 (repeatable).
    #[arg(long = "param", value_name = "KEY=VALUE")]
    param: Vec<String>,
    /// Put the controller behind a central unit that talks to the agents over the bus.
    #[arg(long)]
    central: bool,
}

/// The network of `fluidmas launch`.
#[derive(Clone, Copy, ValueEnum)]
enum NetTransportKind {
    /// Zenoh, peer to peer, TCP on 127.0.0.1.
    Zenoh,
}

#[derive(Clone, Copy, ValueEnum)]
enum ProfileKind {
    /// The 30-minute, 5-valve day profile (KY4 diurnal curve, seeded zones and fluctuations).
    Day,
    /// The 30-second start-up: valves 1, 3, 5 start demanding 0.5 m³/h at 1, 11, 21 s.
    Startup,
    /// MADRL training episodes: 4 s each, random demands held 0.5 s.
    Training,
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
        Command::Solve { network, set, format } => solve(&network, &set, format),
        Command::Simulate { network, duration, dt, set, interval, out } => {
            if hydraulics::inp::is_inp(&network) {
                if !set.is_empty() {
                    bail!("--set applies to a dynamic run of a TOML network; an .inp run follows its own [CONTROLS]");
                }
                epanet::simulate_period(&network, duration, out.as_ref())
            } else {
                let duration = duration.context("--duration (s) is required for a TOML network")?;
                simulate(&network, duration, dt, &set, interval, out.as_ref())
            }
        }
        Command::Convert { input, output, flow_units, network_only, force } => {
            epanet::convert(&input, &output, flow_units.as_deref(), network_only, force)
        }
        Command::Run { scenario, controller, out, force } => run_scenario(&scenario, &controller, &out, force),
        Command::Plant { scenario, controller, net, out, force, into } => {
            let scenario = process_scenario(&scenario, &controller)?;
            match (out, into) {
                (_, Some(dir)) => processes::plant(&scenario, &net, &dir).map(drop),
                (Some(out), None) => {
                    staging::staged(&out, force, |dir| processes::plant(&scenario, &net, dir)).map(drop)
                }
                (None, None) => bail!("--out: name the output folder"),
            }
        }
        Command::Agent { scenario, id, controller, net } => {
            processes::agent(&process_scenario(&scenario, &controller)?, &id, &net)
        }
        Command::Launch {
            scenario: path,
            controller,
            transport: NetTransportKind::Zenoh,
            out,
            force,
            timeout,
            speed,
        } => {
            let scenario = process_scenario(&path, &controller)?;
            let mut controller_args = Vec::new();
            if let Some(name) = &controller.controller {
                controller_args.extend(["--controller".to_string(), name.clone()]);
            }
            for p in &controller.param {
                controller_args.extend(["--param".to_string(), p.clone()]);
            }
            let launch = processes::Launch { scenario_path: path, controller_args, out, force, timeout, speed };
            processes::launch(&launch, &scenario)
        }
        Command::Sweep { sweep: Sweep::Disruption { scenario, controller, t_fail, out, force } } => {
            let scenario = load_scenario(&scenario, &controller)?;
            experiments::sweep::check_failure_times(&scenario, &t_fail)?;
            let rows = staging::staged(&out, force, |dir| {
                Ok(experiments::sweep::disruption_sweep(&scenario, &t_fail, &wrapper(controller.central), dir)?)
            })?;
            println!("t_fail_min  total_cost  relative_cost");
            for r in rows {
                println!("{:>10}  {:>10.3}  {:>13.4}", r.t_fail_min, r.total_cost, r.relative_cost);
            }
            eprintln!("→ {}", out.join("sweep.csv").display());
            Ok(())
        }
        Command::Sweep { sweep: Sweep::Faults { scenario, controller, faults, onsets, out, force } } => {
            let scenario = load_scenario(&scenario, &controller)?;
            experiments::sweep::check_fault_sweep(&scenario, &faults, &onsets)?;
            let sweep = staging::staged(&out, force, |dir| {
                Ok(experiments::sweep::fault_sweep(&scenario, &faults, &onsets, &wrapper(controller.central), dir)?)
            })?;
            println!("fault               onset_min  relative_cost  extra_unmet_m3  recovery_s");
            for r in sweep.rows {
                let recovery = r.recovery_s.map_or("-".to_string(), |v| format!("{v:.1}"));
                println!(
                    "{:<18}  {:>9}  {:>13.4}  {:>14.4}  {:>10}",
                    r.fault, r.onset_min, r.relative_cost, r.extra_unmet_m3, recovery
                );
            }
            eprintln!("→ {}", out.join("sweep.csv").display());
            Ok(())
        }
        Command::Reproduce {
            out,
            force,
            quick,
            retrain,
            data,
            scenario,
            surrogate,
            policy_central,
            policy_partial,
        } => {
            let models = experiments::reproduce::Models::files(
                surrogate.as_deref(),
                policy_central.as_deref(),
                policy_partial.as_deref(),
            );
            let options = experiments::reproduce::Options { data, scenario, out, quick, retrain, models };
            reproduce(options, force)
        }
        Command::Surrogate { action } => surrogate(action),
        Command::Sweep { sweep: Sweep::DmpcRounds { scenario, rounds, param, out, force } } => {
            let scenario = experiments::Scenario::load(&scenario)?;
            let rounds = parse_rounds(&rounds)?;
            let parameters = sweep_parameters(&param)?;
            let rows = staging::staged(&out, force, |dir| {
                Ok(experiments::sweep::dmpc_rounds_sweep(&scenario, &rounds, &parameters, dir)?)
            })?;
            println!("rounds  total_cost  relative_to_mpc  relative_to_optimal");
            for r in rows {
                println!(
                    "{:>6}  {:>10.3}  {:>15.4}  {:>19.4}",
                    r.rounds, r.total_cost, r.relative_to_mpc, r.relative_to_optimal
                );
            }
            eprintln!("→ {}", out.join("sweep.csv").display());
            Ok(())
        }
        Command::Sweep {
            sweep:
                Sweep::Scale {
                    out,
                    force,
                    sizes,
                    controllers,
                    duration,
                    start,
                    max_agents,
                    optimal_max_pumps,
                    surrogate_samples_per_agent,
                    surrogate_epochs,
                    seed,
                },
        } => {
            use experiments::scale::{Options, Plant, Status, scale_sweep};
            let options = Options {
                plants: sizes.iter().map(|s| Plant::parse(s)).collect::<Result<_, _>>().context("--sizes")?,
                controllers: if controllers.is_empty() { Options::default().controllers } else { controllers },
                duration,
                start,
                seed,
                max_agents,
                optimal_max_pumps,
                surrogate_samples_per_agent,
                surrogate_epochs,
            };
            options.check()?;
            let results = staging::staged(&out, force, |dir| {
                let total = options.plants.len() * options.controllers.len();
                let bar = indicatif::ProgressBar::new(total as u64);
                bar.set_style(
                    indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} {msg}")
                        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                );
                let results = scale_sweep(&options, dir, &mut |p| {
                    bar.set_position(p.done as u64);
                    bar.set_message(p.next.clone());
                });
                bar.finish_and_clear();
                Ok(results?)
            })?;
            println!("plant   agents  controller              median ms  p99 ms  messages/step  relative cost");
            for r in &results.rows {
                let number =
                    |v: Option<f64>, width: usize| v.map_or(format!("{:>width$}", "-"), |v| format!("{v:>width$.3}"));
                match r.status {
                    Status::Ran => println!(
                        "{:<7} {:>6}  {:<22} {} {} {} {}",
                        r.plant,
                        r.agents,
                        r.controller,
                        number(r.step_ms_median, 10),
                        number(r.step_ms_p99, 7),
                        number(r.messages_per_step, 14),
                        number(r.relative_to_optimal, 14)
                    ),
                    _ => println!(
                        "{:<7} {:>6}  {:<22} {}: {}",
                        r.plant,
                        r.agents,
                        r.controller,
                        r.status.name(),
                        r.reason.as_deref().unwrap_or("")
                    ),
                }
            }
            eprintln!("→ {}", out.join("scale.csv").display());
            Ok(())
        }
        Command::Controllers { network, param } => {
            print!("{}", output::controllers(&control::catalogue()));
            if let Some(path) = network {
                print!("{}", applicability(&path, &param)?);
            }
            Ok(())
        }
        Command::Profile { kind, seed, episodes, network, peak, out } => {
            profile(kind, seed, episodes, network.as_ref(), peak, out.as_ref())
        }
        Command::Generate { plant } => generate(plant),
        Command::Soak { args } => soak::soak(&args),
        Command::Train {
            train:
                Train::Madrl {
                    observation,
                    episodes,
                    seed,
                    network,
                    out,
                    force,
                    resume,
                    param,
                    evaluate,
                    evaluate_every,
                    no_evaluate,
                    search,
                },
        } => {
            let evaluate = match (evaluate, &network, no_evaluate) {
                (_, _, true) | (None, Some(_), false) => None,
                (Some(path), _, false) => Some(path),
                (None, None, false) => Some(control::madrl::resolve(experiments::madrl::EVALUATION_DAY)),
            };
            let evaluation =
                evaluate.map(|scenario| experiments::madrl::Evaluation { scenario, every: evaluate_every });
            let options = TrainArgs { observation, episodes, seed, network, out, force, resume, param, evaluation };
            match search {
                Some(trials) => search_madrl(&options, trials),
                None => train_madrl(&options),
            }
        }
    }
}

/// `--param KEY=VALUE` as a key and a value, trimmed.
fn key_value(p: &str) -> Result<(String, String)> {
    let (key, value) = p.split_once('=').with_context(|| format!("--param {p}: expected KEY=VALUE"))?;
    Ok((key.trim().to_string(), value.trim().to_string()))
}

/// The `--param`s of a sweep: a text parameter of a controller (a file) as written, any other
/// as a number.
fn sweep_parameters(param: &[String]) -> Result<experiments::sweep::Parameters> {
    let catalogue = control::catalogue();
    let mut parameters = experiments::sweep::Parameters::default();
    for p in param {
        let (key, value) = key_value(p)?;
        if catalogue.iter().any(|c| c.text_parameters.iter().any(|t| t.name == key)) {
            parameters.text.push((key, value));
        } else {
            let v = value.parse::<f64>().with_context(|| format!("--param {p}: '{value}' is not a number"))?;
            parameters.numbers.push((key, v));
        }
    }
    Ok(parameters)
}

/// For `fluidmas controllers --network NET`: one line per controller of the catalogue, whether
/// it applies to the network (with the file parameters `param`, KEY=VALUE) and, if not, why.
fn applicability(path: &PathBuf, param: &[String]) -> Result<String> {
    let net = load(path)?;
    let agents = agents::Agents::from_network(&net, &agents::CostWeights::default());
    let max_demands = vec![0.0; agents.len()];
    let ctx = control::DesignContext::new(&net, &agents, &max_demands).read_from(path);
    let mut text = Vec::new();
    for p in param {
        text.push(key_value(p)?);
    }
    let catalogue = control::catalogue();
    for (key, _) in &text {
        if !catalogue.iter().any(|c| c.text_parameters.iter().any(|t| t.name == key)) {
            bail!("--param {key}: no controller takes a file parameter of this name; use surrogate or policy");
        }
    }
    let mut out =
        format!("\napplies to network '{}' ({}, fingerprint {}):\n", net.name, path.display(), net.fingerprint());
    for c in &catalogue {
        let own: Vec<(String, String)> =
            text.iter().filter(|(k, _)| c.text_parameters.iter().any(|t| t.name == k)).cloned().collect();
        let verdict = match control::applicability(c.name, &own, &ctx) {
            Ok(None) => "yes".to_string(),
            Ok(Some(control::SurrogateSource::Shipped)) => "yes (shipped surrogate)".to_string(),
            Ok(Some(control::SurrogateSource::Cached(file))) => format!("yes (cached surrogate {})", file.display()),
            Ok(Some(control::SurrogateSource::TrainedOnFirstUse { path, seconds })) => {
                format!("yes (trains a surrogate on first use, about {} s, into {})", about(seconds), path.display())
            }
            Err(e) => format!("no: {e}"),
        };
        out.push_str(&format!("  {:<22} {verdict}\n", c.name));
    }
    Ok(out)
}

/// `seconds` to two significant digits (whole seconds from 10 s on).
fn about(seconds: f64) -> String {
    let magnitude = 10f64.powi(seconds.max(1.0).log10().floor() as i32 - 1);
    let rounded = (seconds / magnitude).round() * magnitude;
    if magnitude < 1.0 { format!("{rounded:.1}") } else { format!("{rounded:.0}") }
}

fn load(path: &PathBuf) -> Result<Network> {
    Ok(load_network(path)?)
}

fn solve(path: &PathBuf, set: &[String], format: Format) -> Result<()> {
    let net = load(path)?;
    let mut commands = net.initial_settings();
    for spec in set {
        net.apply_setting(&mut commands, spec).with_context(|| format!("--set {spec}"))?;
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
    let steps = experiments::scenario::physics_steps(duration, dt)
        .map_err(|(field, message)| anyhow!("--{field}: {message}"))?;
    if !(interval.is_finite() && interval > 0.0) {
        bail!("--interval must be a positive number of seconds, got {interval}");
    }
    let net = load(path)?;
    let mut sim = Simulator::new(net, dt)?;
    for spec in set {
        sim.apply_setting(spec).with_context(|| format!("--set {spec}"))?;
    }
    match out {
        Some(path) => staging::staged_file(path, |partial| write_simulation(&mut sim, steps, interval, Some(partial))),
        None => write_simulation(&mut sim, steps, interval, None),
    }
}

/// Step `sim` `steps` times and write its time series (a row every `interval` s, rounded to
/// whole steps) to `out`, or to standard output.
fn write_simulation(sim: &mut Simulator, steps: u64, interval: f64, out: Option<&Path>) -> Result<()> {
    let dt = sim.dt();
    let every = ((interval / dt).round() as u64).max(1);
    let out = out.map(Path::to_path_buf);
    let mut writer = output::TimeSeries::create(out.as_ref(), sim.network())?;
    writer.row(sim)?;
    let mut progress = output::RunProgress::new();
    let started = Instant::now();
    for step in 1..=steps {
        sim.step().with_context(|| format!("at t = {:.3} s", sim.time()))?;
        if step % every == 0 || step == steps {
            writer.row(sim)?;
        }
        if step % 4096 == 0 {
            progress.update(step as f64 / steps as f64);
        }
    }
    progress.finish();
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

/// A scenario with the controller and parameters of the command line.
fn load_scenario(path: &Path, args: &ControllerArgs) -> Result<experiments::Scenario> {
    let mut scenario = experiments::Scenario::load(path)?;
    let name = args.controller.clone().unwrap_or_else(|| scenario.controller.clone());
    let text_parameters: Vec<&str> = control::catalogue()
        .into_iter()
        .find(|c| c.name == name)
        .map(|c| c.text_parameters.iter().map(|p| p.name).collect())
        .unwrap_or_default();
    let (mut parsed, mut text) = (Vec::new(), Vec::new());
    for p in &args.param {
        let (key, value) = key_value(p)?;
        // A text parameter of the controller (a path) takes the value as written; any other is
        // a number if it reads as one (the controller refuses text for a numeric parameter).
        match value.parse::<f64>() {
            Ok(v) if !text_parameters.contains(&key.as_str()) => parsed.push((key, v)),
            _ => text.push((key, value)),
        }
    }
    if args.controller.is_some() || !parsed.is_empty() || !text.is_empty() {
        scenario = scenario.with_controller(&name, &parsed)?.with_text_parameters(&text);
        control::check_controller_parameters(&name, &scenario.parameters, &scenario.text_parameters)
            .context("--param")?;
    }
    Ok(scenario)
}

/// A scenario for the plant and agent processes (no central unit: that is a controller's own
/// agent there).
fn process_scenario(path: &Path, args: &ControllerArgs) -> Result<experiments::Scenario> {
    if args.central {
        bail!("--central: the processes run the controller's own agents; a central unit is not one of them yet");
    }
    load_scenario(path, args)
}

type Wrapped = Result<Box<dyn control::Controller>, experiments::RunError>;

/// The controller as built, or behind a central unit (`--central`).
fn wrapper(central: bool) -> impl Fn(Box<dyn control::Controller>, &agents::Agents) -> Wrapped + Sync {
    move |c, agents| if central { experiments::runner::behind_central_unit(c, agents) } else { Ok(c) }
}

fn run_scenario(path: &Path, controller: &ControllerArgs, out: &Path, force: bool) -> Result<()> {
    let scenario = load_scenario(path, controller)?;
    let result = staging::staged(out, force, |dir| {
        let mut bar = output::RunProgress::new();
        let result = experiments::run_with(&scenario, &wrapper(controller.central), &mut |f| bar.update(f));
        bar.finish();
        let result = result?;
        experiments::write_outputs(&result, dir)?;
        Ok(result)
    })?;
    let s = &result.summary;
    eprintln!(
        "{} / {}: total cost {:.3}, energy {:.5} kWh, flow deviation {:.4} ± {:.4} m³/h ({:.2} s) → {}",
        s.scenario,
        s.controller,
        s.total_cost,
        s.energy_kwh,
        s.flow_deviation_mean,
        s.flow_deviation_std,
        s.timing.wall_s,
        out.display()
    );
    if let Some(low) = s.lowest_pressure.as_ref().filter(|_| s.negative_pressure_samples > 0) {
        eprintln!(
            "warning: a junction's pressure fell below 0 bar in {} of {} samples; lowest {:.3} bar at {} \
             (t = {:.1} s): the water there would vaporise (a pump's suction or a high zone running dry)",
            s.negative_pressure_samples,
            result.record.time.len(),
            low.pressure_bar,
            low.junction,
            low.time_s
        );
    }
    Ok(())
}

fn reproduce(options: experiments::reproduce::Options, force: bool) -> Result<()> {
    let started = Instant::now();
    let out = options.out.clone();
    let study = experiments::reproduce::Reproduction::new(options)?;
    let results = staging::staged(&out, force, |dir| {
        let bar = output::StudyProgress::new(study.simulated_s(), study.plan.runs.len());
        let results = study.run_into(dir, &|p| bar.update(p), &|note| bar.note(&format!("--retrain: {note} …")));
        bar.finish();
        Ok(results?)
    })?;
    let count = |v: Option<bool>| results.claims.iter().filter(|c| c.holds == v).count();
    let ran = results.runs.iter().filter(|r| r.available).count();
    eprintln!(
        "{ran} of {} runs in {:.1} s; claims: {} hold, {} do not hold, {} not tested → {}",
        results.runs.len(),
        started.elapsed().as_secs_f64(),
        count(Some(true)),
        count(Some(false)),
        count(None),
        out.join("report.html").display()
    );
    Ok(())
}

/// The network of `--network`, or the built-in booster station.
fn network_or_booster(path: Option<&PathBuf>) -> Result<Network> {
    path.map_or_else(|| Ok(hydraulics::booster_station()), load)
}

fn surrogate(action: SurrogateAction) -> Result<()> {
    let weights = agents::CostWeights::default();
    match action {
        SurrogateAction::Train { network_file, network, samples, seed, epochs, hidden, dataset, out } => {
            let file = network_file.or(network);
            let net = network_or_booster(file.as_ref())?;
            let agents = agents::Agents::from_network(&net, &weights);
            let out = match (out, &file) {
                (Some(out), _) => out,
                (None, Some(file)) => learning::cache::cache_path(file, &net),
                (None, None) => {
                    bail!("the built-in booster station has no network file to cache beside: give --out FILE")
                }
            };
            let (plant_sampling, plant_options) = learning::surrogate::sizes_for_plant(&agents);
            let sampling =
                learning::Sampling { samples: samples.unwrap_or(plant_sampling.samples), seed, ..plant_sampling };
            if let Some(path) = &dataset {
                learning::Dataset::sample(&net, &agents, &sampling).write_csv(path)?;
            }
            let options = learning::TrainOptions {
                hidden: hidden.unwrap_or(plant_options.hidden),
                epochs: epochs.unwrap_or(plant_options.epochs),
                seed,
                ..plant_options
            };
            let started = Instant::now();
            let s = learning::cache::train(&net, &agents, &sampling, &options, learning::cache::Progress::Bar)?;
            s.save(&out)?;
            print!("{}", output::r2_table(&s));
            eprintln!("trained in {:.1} s → {}", started.elapsed().as_secs_f64(), out.display());
        }
        SurrogateAction::Evaluate { surrogate, network, format } => {
            let net = network_or_booster(network.as_ref())?;
            let agents = agents::Agents::from_network(&net, &weights);
            let (s, origin) = match &surrogate {
                Some(path) => (learning::Surrogate::load(path)?, path.display().to_string()),
                None => (
                    learning::Surrogate::shipped(&net.name)?.with_context(|| {
                        format!("no shipped surrogate for network '{}'; pass --surrogate", net.name)
                    })?,
                    "shipped".to_string(),
                ),
            };
            s.check(&net, &agents, &origin)?;
            let r2 = s.r2(&s.validation_set(&net, &agents));
            let names = learning::surrogate::output_names(&agents);
            let mut evaluated = s;
            evaluated.r2 = names.into_iter().zip(r2.iter().copied()).collect();
            evaluated.r2_min = r2.iter().copied().fold(f64::INFINITY, f64::min);
            match format {
                Format::Json => println!(
                    "{}",
                    serde_json::to_string_pretty(&serde_json::json!({"r2": evaluated.r2, "r2_min": evaluated.r2_min}))?
                ),
                Format::Table => print!("{}", output::r2_table(&evaluated)),
            }
        }
    }
    Ok(())
}

fn profile(
    kind: ProfileKind,
    seed: u64,
    episodes: usize,
    network: Option<&PathBuf>,
    peak: f64,
    out: Option<&PathBuf>,
) -> Result<()> {
    use experiments::profile::{DayProfileParams, MAX_DEMAND_M3H, day_profile, startup_profile, training_profile};
    if !(peak > 0.0 && peak <= MAX_DEMAND_M3H) {
        bail!("--peak must be a demand in (0, {MAX_DEMAND_M3H:e}] m³/h, got {peak}");
    }
    let net = network_or_booster(network)?;
    let valves: Vec<String> = net.valves().map(|(k, _)| net.links[k].id.clone()).collect();
    if valves.is_empty() {
        bail!("network '{}' has no valves to make a profile for", net.name);
    }
    let p = match kind {
        ProfileKind::Day => day_profile(&DayProfileParams::for_network(&net, peak, seed)),
        ProfileKind::Startup if network.is_some() => {
            bail!(
                "the start-up profile is the booster station's (valves 1, 3, 5); --network applies to day and training"
            )
        }
        ProfileKind::Startup => startup_profile(0.5),
        ProfileKind::Training => training_profile(&valves, episodes, 4.0, 0.5, 0.8, seed),
    };
    match out {
        Some(path) => std::fs::write(path, p.to_csv()).with_context(|| format!("cannot write {}", path.display()))?,
        None => print!("{}", p.to_csv()),
    }
    Ok(())
}

/// `fluidmas generate`: the plant's network, its day profile (every consumer, the peak scaled so
/// that no pump or feed main carries more at the peak than the booster station's pump 1, and
/// lowered further where constant pressure's design finds it more than the pumps deliver:
/// [`experiments::profile::servable_plant_day_profile`]) and a scenario.
fn generate(plant: Plant) -> Result<()> {
    use hydraulics::generate::{BuildingSpec, building, district};
    let spec = |b: &BuildingArgs| BuildingSpec::new(b.zones, b.valves_per_zone, b.parallel_pumps);
    // The consumers whose peak demand one pipe or pump carries at most: a zone-1 pump of a
    // building; a district's whole feed main.
    let (net, consumers, description, output) = match plant {
        Plant::Building { building: b, output } => {
            let spec = spec(&b);
            let text = format!(
                "Generated building: {} zones of {} consumers, {} pump(s) per zone, pumps in series",
                b.zones, b.valves_per_zone, b.parallel_pumps
            );
            (building(&spec)?, spec.consumers_per_pump(), text, output)
        }
        Plant::District { buildings, building: b, output } => {
            let spec = spec(&b);
            let text = format!(
                "Generated district: {buildings} buildings of {} zones of {} consumers, {} pump(s) per zone, on a ring main",
                b.zones, b.valves_per_zone, b.parallel_pumps
            );
            (district(buildings, &spec)?, buildings as f64 * (b.zones * b.valves_per_zone) as f64, text, output)
        }
    };
    let (profile, lowered) = experiments::profile::servable_plant_day_profile(&net, consumers, output.seed);
    if let Some(l) = &lowered {
        eprintln!(
            "note: consumer peak lowered from {:.4} to {:.4} m³/h, so that constant pressure's design at S = 1.0 \
             serves every consumer; at {:.4}, {}",
            l.from, l.to, l.from, l.reason
        );
    }
    let peak = lowered.as_ref().map_or(experiments::profile::scaled_peak(consumers), |l| l.to);
    let (network_file, profile_file) = (Path::new("network.toml"), Path::new("profile.csv"));
    let scenario = experiments::Scenario::for_plant(
        &net.name.clone(),
        &description,
        output.out.join("scenario.toml"),
        output.out.join(network_file),
        output.out.join(profile_file),
        net,
        profile,
        output.duration,
        output.seed,
    )?;
    staging::staged(&output.out, output.force, |dir| {
        let write = |name: &Path, text: String| {
            let path = dir.join(name);
            std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
        };
        write(network_file, hydraulics::write_network(&scenario.network, &description))?;
        write(profile_file, scenario.profile.to_csv())?;
        write(Path::new("scenario.toml"), scenario.to_toml(network_file, profile_file))
    })?;
    eprintln!(
        "{}: {} pumps, {} valves, consumer peak {:.3} m³/h → {}",
        scenario.network.name,
        scenario.network.pumps().count(),
        scenario.network.valves().count(),
        peak,
        output.out.join("scenario.toml").display()
    );
    Ok(())
}

/// The arguments of `fluidmas train madrl`.
struct TrainArgs {
    observation: String,
    episodes: u64,
    seed: u64,
    network: Option<PathBuf>,
    out: PathBuf,
    force: bool,
    resume: bool,
    param: Vec<String>,
    evaluation: Option<experiments::madrl::Evaluation>,
}

impl TrainArgs {
    /// The training options these arguments give, writing into `out`.
    fn options(&self, out: &Path) -> Result<experiments::madrl::TrainOptions> {
        use learning::env::ObservationSet;
        let observation =
            ObservationSet::parse(&self.observation).context("--observation must be central or partial")?;
        Ok(experiments::madrl::TrainOptions {
            observation,
            episodes: self.episodes,
            seed: self.seed,
            out: out.to_path_buf(),
            resume: self.resume,
            checkpoint_every: 25,
            env: learning::env::EnvConfig::default(),
            maac: experiments::madrl::default_maac(self.seed),
            params: self.param.clone(),
            evaluation: self.evaluation.clone(),
        })
    }
}

/// Train MADRL: a new training into a staged `--out`, or `--resume` in place.
fn train_madrl(args: &TrainArgs) -> Result<()> {
    use learning::env::EnvConfig;
    let net = network_or_booster(args.network.as_ref())?;
    let options = |out: &Path| args.options(out);
    let train = |out: &Path| -> Result<experiments::madrl::TrainSummary> {
        let options = options(out)?;
        let bar = indicatif::ProgressBar::new(args.episodes);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} episodes, {elapsed} (eta {eta}) {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let summary = experiments::madrl::train(&net, &options, &mut |p, _| {
            bar.set_position(p.episode);
            let day = p.day_cost.map_or_else(String::new, |c| format!(", day cost {c:.1}"));
            bar.set_message(format!("reward {:.3}{day}", p.reward));
        });
        bar.finish();
        Ok(summary?)
    };
    let s = if args.resume {
        train(&args.out)?
    } else {
        // The hyperparameters are checked before anything is written.
        let (mut env, mut maac) = (EnvConfig::default(), experiments::madrl::default_maac(args.seed));
        experiments::madrl::apply_params(&mut env, &mut maac, &args.param)?;
        staging::staged(&args.out, args.force, |dir| train(dir))?
    };
    let mut best = match (s.best_day_cost, s.best_episode) {
        (Some(cost), Some(episode)) => format!(", best day cost {cost:.2} at episode {episode}"),
        _ => String::new(),
    };
    if let (Some(cost), Some(deviation), Some(below), Some(by_margin)) =
        (s.reference_day_cost, s.reference_day_flow_deviation, s.best_below_reference, s.best_below_reference_by_margin)
    {
        let relation = match (below, by_margin) {
            (_, true) => format!("below by {:.0} %", 100.0 * experiments::madrl::REFERENCE_MARGIN),
            (true, false) => "below".to_string(),
            (false, false) => "not below".to_string(),
        };
        best += &format!(" ({relation} proportional pressure's {cost:.2} and {deviation:.4} m³/h on both)");
    }
    eprintln!(
        "trained {} MADRL: {} episodes, {} updates, {:.0} s wall ({:.0} s training, {:.0} s evaluating), final episode reward {:.4}{best} → {}",
        s.observation,
        s.episodes,
        s.updates,
        s.wall_s + s.evaluation_s,
        s.wall_s,
        s.evaluation_s,
        s.final_reward,
        args.out.join("policy.safetensors").display()
    );
    Ok(())
}

/// A hyperparameter search of `trials` trials (`fluidmas train madrl --search N`) into a staged
/// `--out`: every trial's settings are drawn and checked before anything is trained.
fn search_madrl(args: &TrainArgs, trials: usize) -> Result<()> {
    use experiments::madrl_search::{SearchPlan, search};
    let net = network_or_booster(args.network.as_ref())?;
    if args.evaluation.is_none() {
        bail!("--search ranks its trials on an evaluation scenario: give --evaluate SCENARIO with --network");
    }
    let plan = SearchPlan::new(&args.options(&args.out)?, trials)?;
    let s = staging::staged(&args.out, args.force, |dir| {
        let options = args.options(dir)?;
        let bar = indicatif::ProgressBar::new(plan.episodes_per_trial * trials as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} episodes, {elapsed} (eta {eta}) {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let summary = search(&net, &options, &plan, &mut |p| {
            bar.set_position(p.trial as u64 * plan.episodes_per_trial + p.point.episode);
            let best = p.best_day_cost.map_or_else(String::new, |c| format!(", best day cost {c:.1}"));
            bar.set_message(format!("trial {}/{trials}{best}", p.trial + 1));
        });
        bar.finish();
        Ok(summary?)
    })?;
    let best = &s.trials[s.best];
    let settings: Vec<String> = s.keys.iter().zip(&best.values).map(|(k, v)| format!("--param {k}={v}")).collect();
    eprintln!(
        "searched {trials} trials of {} episodes: best trial {} (day cost {:.2}, seed {}, {}) → {}",
        plan.episodes_per_trial,
        best.trial,
        best.best_day_cost,
        best.seed,
        settings.join(" "),
        args.out.join("policy.safetensors").display()
    );
    Ok(())
}
