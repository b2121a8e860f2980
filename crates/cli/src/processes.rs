//! `fluidmas plant`, `fluidmas agent` and `fluidmas launch`: the plant and each agent as a
//! process of its own, in lockstep over Zenoh (crate `net`, docs/net.md). Built only with the
//! cargo feature `zenoh`; without it the commands say how to get it.

#[cfg(not(feature = "zenoh"))]
use std::path::Path;
use std::path::PathBuf;

#[cfg(not(feature = "zenoh"))]
use anyhow::Result;

/// Where a process of a run is on the network.
#[derive(clap::Args, Clone)]
pub struct NetArgs {
    /// The run's id: the key expressions' second chunk, so that runs never mix.
    #[arg(long)]
    pub run: String,
    /// A Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// A Zenoh endpoint to connect to (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// An agent: a Zenoh endpoint its session for the other agents listens on (repeatable),
    /// which makes that session a router of the agents' own network (docs/net.md, "Topology").
    /// Without `--peer-listen` or `--peer-connect` the agents' messages go through the plant's
    /// router.
    #[arg(long)]
    pub peer_listen: Vec<String>,
    /// An agent: a Zenoh endpoint of the agents' own network to connect to (repeatable).
    #[arg(long)]
    pub peer_connect: Vec<String>,
    /// The plant: "S PROGRAM ARGS…" runs PROGRAM with ARGS (split at spaces, no shell) at
    /// simulated time S, between two periods of the plant's clock (before it sends the sensors
    /// of the first period starting at or after S), and fails the run if it fails; e.g. a cut of
    /// the agents' network at t_fail by `ip link set … down` (repeatable).
    #[arg(long, value_name = "S PROGRAM ARGS")]
    pub at: Vec<String>,
    /// Seconds the plant waits for every agent (at the start, and for each period's commands)
    /// and an agent for the plant.
    #[arg(long, default_value_t = 60.0)]
    pub timeout: f64,
    /// Real time, X times faster than real time: period k starts at t₀ + k·T_c/X on the wall
    /// clock, a command after its period is late and dropped (lockstep without it).
    #[arg(long)]
    pub speed: Option<f64>,
}

#[cfg(not(feature = "zenoh"))]
fn without_zenoh() -> anyhow::Error {
    anyhow::anyhow!(
        "this fluidmas was built without the cargo feature `zenoh`, which the plant and agent processes need: \
         cargo build --release -p fluidmas --features zenoh"
    )
}

#[cfg(not(feature = "zenoh"))]
pub fn plant(_: &experiments::Scenario, _: &NetArgs, _: &Path) -> Result<experiments::Summary> {
    Err(without_zenoh())
}

#[cfg(not(feature = "zenoh"))]
pub fn agent(_: &experiments::Scenario, _: &str, _: &NetArgs) -> Result<()> {
    Err(without_zenoh())
}

#[cfg(not(feature = "zenoh"))]
pub fn launch(_: &Launch, _: &experiments::Scenario) -> Result<()> {
    Err(without_zenoh())
}

/// What `fluidmas launch` starts.
#[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
pub struct Launch {
    pub scenario_path: PathBuf,
    /// The controller arguments, passed on to every process as given.
    pub controller_args: Vec<String>,
    pub out: PathBuf,
    pub force: bool,
    pub timeout: f64,
    /// Real time at this speed (passed on to every process); lockstep without it.
    pub speed: Option<f64>,
}

#[cfg(feature = "zenoh")]
pub use with_zenoh::{agent, launch, plant};

#[cfg(feature = "zenoh")]
mod with_zenoh {
    use std::fs::File;
    use std::path::Path;
    use std::process::{Child, Command, Stdio};
    use std::time::{Duration, Instant};

    use anyhow::{Context, Result, anyhow, bail};
    use net::keys::PLANT;
    use net::zenoh::{Endpoints, Networks, ZenohLink};
    use net::{Clock, LockstepOptions, NetTransport, Timed, Timeliness};

    use super::{Launch, NetArgs};

    fn options(args: &NetArgs) -> Result<LockstepOptions> {
        if !(args.timeout.is_finite() && args.timeout > 0.0) {
            bail!("--timeout {}: must be a positive number of seconds", args.timeout);
        }
        let clock = match args.speed {
            None => Clock::Lockstep,
            Some(speed) if speed.is_finite() && speed > 0.0 => Clock::RealTime { speed },
            Some(speed) => bail!("--speed {speed}: must be a positive number (times faster than real time)"),
        };
        let timeout = Duration::from_secs_f64(args.timeout);
        Ok(LockstepOptions { period_timeout: timeout, idle_timeout: timeout * 2, clock, ..LockstepOptions::default() })
    }

    /// The plant's `--at "S PROGRAM ARGS"`: PROGRAM run with ARGS at simulated time S.
    fn timed(args: &NetArgs) -> Result<Vec<Timed>> {
        let mut timed = Vec::new();
        for given in &args.at {
            let mut words = given.split_whitespace().map(str::to_string);
            let at = words.next().and_then(|w| w.parse::<f64>().ok()).filter(|t| t.is_finite() && *t >= 0.0);
            let (Some(at), Some(program)) = (at, words.next()) else {
                bail!(
                    "--at {given:?}: must be a time (s, ≥ 0) and a program to run, e.g. \"300 ip link set veth0 down\""
                );
            };
            let rest: Vec<String> = words.collect();
            let action = move || {
                eprintln!("at {at} s: {program} {}", rest.join(" "));
                let status = Command::new(&program).args(&rest).status().map_err(|e| format!("{program}: {e}"))?;
                if status.success() { Ok(()) } else { Err(format!("{program} {}: {status}", rest.join(" "))) }
            };
            timed.push(Timed { at, action: Box::new(action) });
        }
        Ok(timed)
    }

    /// The `network` section a real-time run adds to summary.json: the clock, and each agent's
    /// late and missing commands and when (`events`: consecutive periods of one kind).
    fn network_section(speed: f64, log: &net::lockstep::PlantLog) -> serde_json::Value {
        let t: &Timeliness = &log.timeliness;
        let per_agent = |v: &[u64]| -> serde_json::Map<String, serde_json::Value> {
            t.agents.iter().zip(v).map(|(id, n)| (id.clone(), (*n).into())).collect()
        };
        serde_json::json!({
            "clock": "real time",
            "speed": speed,
            "late": per_agent(&t.late),
            "missing": per_agent(&t.missing),
            "rounds_missed": per_agent(&t.rounds_missed),
            "rounds_missed_total": t.rounds_missed.iter().sum::<u64>(),
            "unheard": per_agent(&t.unheard),
            "unheard_total": t.unheard.iter().sum::<u64>(),
            "late_total": t.late.iter().sum::<u64>(),
            "missing_total": t.missing.iter().sum::<u64>(),
            "plant_behind_periods": log.behind,
            "events": t.events,
        })
    }

    /// Amend the summary.json in `dir` with `amend`.
    fn amend_summary(dir: &Path, amend: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>)) -> Result<()> {
        let path = dir.join("summary.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let mut summary: serde_json::Value = serde_json::from_str(&text)?;
        let object = summary.as_object_mut().ok_or_else(|| anyhow!("{}: not a JSON object", path.display()))?;
        amend(object);
        std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(())
    }

    fn link(args: &NetArgs, me: &str) -> Result<ZenohLink> {
        net::keys::check_chunk("run id", &args.run)?;
        let networks = Networks {
            field: Endpoints { listen: args.listen.clone(), connect: args.connect.clone() },
            peers: Endpoints { listen: args.peer_listen.clone(), connect: args.peer_connect.clone() },
        };
        Ok(ZenohLink::open_on(&args.run, me, &networks)?)
    }

    /// The plant: the run, its outputs written into `dir` (an existing folder).
    pub fn plant(scenario: &experiments::Scenario, args: &NetArgs, dir: &Path) -> Result<experiments::Summary> {
        if !(args.peer_listen.is_empty() && args.peer_connect.is_empty()) {
            bail!(
                "--peer-listen and --peer-connect are an agent's (the agents' own network): the plant has only its field link"
            );
        }
        let (options, timed) = (options(args)?, timed(args)?);
        let transport = NetTransport::new(link(args, PLANT)?, &args.run, PLANT, scenario.control_period);
        let (result, log) = net::run_plant(scenario, transport, options, timed, &mut |_| {})?;
        experiments::write_outputs(&result, dir)?;
        let mut trips: Vec<f64> = log.round_trips.iter().map(|s| s * 1e3).collect();
        trips.sort_by(f64::total_cmp);
        let rank = |p: f64| trips.get(((p * trips.len() as f64).ceil() as usize).saturating_sub(1)).copied();
        let (p50, p99) = (rank(0.5).unwrap_or(f64::NAN), rank(0.99).unwrap_or(f64::NAN));
        amend_summary(dir, |summary| {
            if let Some(timing) = summary.get_mut("timing").and_then(|t| t.as_object_mut()) {
                timing.insert("round_trip_ms_p50".into(), p50.into());
                timing.insert("round_trip_ms_p99".into(), p99.into());
            }
            if let Some(speed) = args.speed {
                summary.insert("network".into(), network_section(speed, &log));
            }
        })?;
        if args.speed.is_some() {
            let t = &log.timeliness;
            eprintln!(
                "real time x{}: {} late and {} missing commands, {} exchange rounds missed, the plant behind in {} \
                 periods, {} agent-periods without all of the others' messages",
                args.speed.unwrap_or(f64::NAN),
                t.late.iter().sum::<u64>(),
                t.missing.iter().sum::<u64>(),
                t.rounds_missed.iter().sum::<u64>(),
                log.behind,
                t.unheard.iter().sum::<u64>()
            );
            for e in &t.events {
                eprintln!("  {} {:?} from {} s to {} s ({} periods)", e.agent, e.kind, e.from_s, e.to_s, e.periods);
            }
        }
        eprintln!(
            "lockstep: {} periods, round trip p50 {:.3} ms, p99 {:.3} ms, {} sensors sent again; {:.2} s of wall time \
             for {:.0} s simulated",
            trips.len(),
            p50,
            p99,
            log.resent,
            result.summary.timing.wall_s,
            result.summary.duration_s
        );
        Ok(result.summary)
    }

    /// One agent, until the plant stops.
    pub fn agent(scenario: &experiments::Scenario, id: &str, args: &NetArgs) -> Result<()> {
        if !args.at.is_empty() {
            bail!("--at is the plant's (an action timed by its clock), not an agent's");
        }
        let options = options(args)?;
        let mut transport = NetTransport::new(link(args, id)?, &args.run, id, scenario.control_period);
        let log = net::run_agent(scenario, id, &mut transport, options)?;
        eprintln!(
            "agent {id}: {} periods ({} repeated), {} late messages of the others dropped, {} periods skipped, {} run(s), \
             {} periods without all of the others' messages",
            log.periods, log.repeated, log.late, log.skipped, log.runs, log.unheard
        );
        Ok(())
    }

    /// The children of a launch: killed (and reaped) when dropped, whatever happened.
    struct Children(Vec<(String, Child)>);

    impl Drop for Children {
        fn drop(&mut self) {
            for (_, child) in &mut self.0 {
                if matches!(child.try_wait(), Ok(None)) {
                    let _ = child.kill();
                }
                let _ = child.wait();
            }
        }
    }

    /// A free TCP port on the loopback, as the OS picks one.
    fn free_port() -> Result<u16> {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").context("no free port on 127.0.0.1")?;
        Ok(listener.local_addr()?.port())
    }

    /// The plant and one process per agent, on this machine; outputs and logs into `dir`; how
    /// many processes ran.
    fn start_and_wait(launch: &Launch, scenario: &experiments::Scenario, dir: &Path) -> Result<usize> {
        let exe = std::env::current_exe().context("cannot find the fluidmas executable")?;
        let logs = dir.join("logs");
        std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
        let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
        let run = format!("launch-{}-{}", std::process::id(), endpoint.rsplit(':').next().unwrap_or("0"));
        let timeout = launch.timeout.to_string();
        let speed: Vec<String> = launch.speed.iter().flat_map(|x| ["--speed".to_string(), x.to_string()]).collect();
        let spawn = |name: &str, args: Vec<String>| -> Result<(String, Child)> {
            let log = logs.join(format!("{name}.log"));
            let file = File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
            let child = Command::new(&exe)
                .args(&args)
                .arg(&launch.scenario_path)
                .args(&launch.controller_args)
                .args(["--run", &run, "--timeout", &timeout])
                .args(&speed)
                .stdin(Stdio::null())
                .stdout(file.try_clone()?)
                .stderr(file)
                .spawn()
                .with_context(|| format!("cannot start the {name} process"))?;
            Ok((name.to_string(), child))
        };
        let mut children = Children(Vec::new());
        let into = dir.to_string_lossy().to_string();
        children
            .0
            .push(spawn("plant", vec!["plant".into(), "--listen".into(), endpoint.clone(), "--into".into(), into])?);
        // One process per agent logic: every pump and valve, and `central` behind a central
        // unit; a controller without agent logics starts its agents, which say so and fail.
        let ids = net::process::addresses(scenario).unwrap_or_else(|_| {
            agents::Agents::from_network(&scenario.network, &scenario.weights).list.into_iter().map(|a| a.id).collect()
        });
        for id in &ids {
            let args = vec!["agent".into(), "--id".into(), id.clone(), "--connect".into(), endpoint.clone()];
            children.0.push(spawn(id, args)?);
        }
        // The plant ends the run; an agent that fails before it ends it too. The whole run has
        // the plant's start, one timeout per period at worst, and its outputs: a deadline of
        // the timeout plus one wait per simulated period would be too long to be of use, so
        // the deadline is the timeout plus 20 × the simulated time.
        let deadline = Instant::now() + Duration::from_secs_f64(launch.timeout + 20.0 * scenario.duration);
        let failed =
            |name: &str| anyhow!("the {name} process failed: see {}", logs.join(format!("{name}.log")).display());
        loop {
            if let Some(status) = children.0[0].1.try_wait()? {
                if !status.success() {
                    return Err(failed("plant"));
                }
                break;
            }
            for (name, child) in children.0.iter_mut().skip(1) {
                if child.try_wait()?.is_some_and(|s| !s.success()) {
                    return Err(failed(name));
                }
            }
            if Instant::now() >= deadline {
                bail!(
                    "the run did not end within {:.0} s: every process was stopped",
                    launch.timeout + 20.0 * scenario.duration
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // The agents stop on the plant's word; those that do not within the timeout are killed.
        let stop_by = Instant::now() + Duration::from_secs_f64(launch.timeout.min(10.0));
        for (name, child) in children.0.iter_mut().skip(1) {
            while child.try_wait()?.is_none() && Instant::now() < stop_by {
                std::thread::sleep(Duration::from_millis(20));
            }
            if child.try_wait()?.is_some_and(|s| !s.success()) {
                return Err(failed(name));
            }
        }
        Ok(children.0.len())
    }

    /// `fluidmas launch`: the outputs of `fluidmas run` and the processes' logs (`logs/`), in
    /// a folder that appears when complete.
    pub fn launch(launch: &Launch, scenario: &experiments::Scenario) -> Result<()> {
        let processes = crate::staging::staged(&launch.out, launch.force, |dir| start_and_wait(launch, scenario, dir))?;
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(launch.out.join("summary.json"))?)?;
        let number = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
        let (wall, simulated) = (number(&summary["timing"]["wall_s"]), number(&summary["duration_s"]));
        let clock = match launch.speed {
            None => "lockstep".to_string(),
            Some(speed) => format!(
                "real time x{speed}: {} late and {} missing commands, {} exchange rounds missed",
                summary["network"]["late_total"],
                summary["network"]["missing_total"],
                summary["network"]["rounds_missed_total"]
            ),
        };
        eprintln!(
            "{} / {} as {} processes over Zenoh ({clock}): total cost {:.3}, energy {:.5} kWh; {wall:.2} s of wall \
             time for {simulated:.0} s simulated ({:.1}x real time), round trip p50 {:.3} ms, p99 {:.3} ms → {}",
            summary["scenario"].as_str().unwrap_or("?"),
            summary["controller"].as_str().unwrap_or("?"),
            processes,
            number(&summary["total_cost"]),
            number(&summary["energy_kwh"]),
            simulated / wall,
            number(&summary["timing"]["round_trip_ms_p50"]),
            number(&summary["timing"]["round_trip_ms_p99"]),
            launch.out.display()
        );
        Ok(())
    }
}
