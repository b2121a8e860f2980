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
    /// Seconds the plant waits for every agent (at the start, and for each period's commands)
    /// and an agent for the plant.
    #[arg(long, default_value_t = 60.0)]
    pub timeout: f64,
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
    use net::zenoh::{Endpoints, ZenohLink};
    use net::{LockstepOptions, NetTransport};

    use super::{Launch, NetArgs};

    fn options(args: &NetArgs) -> Result<LockstepOptions> {
        if !(args.timeout.is_finite() && args.timeout > 0.0) {
            bail!("--timeout {}: must be a positive number of seconds", args.timeout);
        }
        let timeout = Duration::from_secs_f64(args.timeout);
        Ok(LockstepOptions { period_timeout: timeout, idle_timeout: timeout * 2, ..LockstepOptions::default() })
    }

    fn link(args: &NetArgs, me: &str) -> Result<ZenohLink> {
        net::keys::check_chunk("run id", &args.run)?;
        let endpoints = Endpoints { listen: args.listen.clone(), connect: args.connect.clone() };
        Ok(ZenohLink::open(&args.run, me, &endpoints)?)
    }

    /// The plant: the run, its outputs written into `dir` (an existing folder).
    pub fn plant(scenario: &experiments::Scenario, args: &NetArgs, dir: &Path) -> Result<experiments::Summary> {
        let options = options(args)?;
        let transport = NetTransport::new(link(args, PLANT)?, &args.run, PLANT, scenario.control_period);
        let (result, log) = net::run_plant(scenario, transport, options, &mut |_| {})?;
        experiments::write_outputs(&result, dir)?;
        let mut trips: Vec<f64> = log.round_trips.iter().map(|s| s * 1e3).collect();
        trips.sort_by(f64::total_cmp);
        let rank = |p: f64| trips.get(((p * trips.len() as f64).ceil() as usize).saturating_sub(1)).copied();
        eprintln!(
            "lockstep: {} periods, round trip p50 {:.3} ms, p99 {:.3} ms, {} sensors sent again; {:.2} s of wall time \
             for {:.0} s simulated",
            trips.len(),
            rank(0.5).unwrap_or(f64::NAN),
            rank(0.99).unwrap_or(f64::NAN),
            log.resent,
            result.summary.timing.wall_s,
            result.summary.duration_s
        );
        Ok(result.summary)
    }

    /// One agent, until the plant stops.
    pub fn agent(scenario: &experiments::Scenario, id: &str, args: &NetArgs) -> Result<()> {
        let options = options(args)?;
        let mut transport = NetTransport::new(link(args, id)?, &args.run, id, scenario.control_period);
        let log = net::run_agent(scenario, id, &mut transport, options)?;
        eprintln!("agent {id}: {} periods ({} repeated)", log.periods, log.repeated);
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
        let spawn = |name: &str, args: Vec<String>| -> Result<(String, Child)> {
            let log = logs.join(format!("{name}.log"));
            let file = File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
            let child = Command::new(&exe)
                .args(&args)
                .arg(&launch.scenario_path)
                .args(&launch.controller_args)
                .args(["--run", &run, "--timeout", &timeout])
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
        eprintln!(
            "{} / {} as {} processes over Zenoh: total cost {:.3}, energy {:.5} kWh → {}",
            summary["scenario"].as_str().unwrap_or("?"),
            summary["controller"].as_str().unwrap_or("?"),
            processes,
            summary["total_cost"].as_f64().unwrap_or(f64::NAN),
            summary["energy_kwh"].as_f64().unwrap_or(f64::NAN),
            launch.out.display()
        );
        Ok(())
    }
}
