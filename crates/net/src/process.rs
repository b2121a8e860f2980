//! The plant and agent programs: the same scenario file, read by every process, gives each the
//! same network, profile and designed controller; the plant runs the simulation with the
//! agents' commands ([`run_plant`]), each agent runs its own logic ([`run_agent`]).

use std::sync::{Arc, Mutex};

use agents::Agents;
use control::{AgentLogic, Controller};
use experiments::{RunError, RunResult, Scenario};

use crate::keys::{self, PLANT};
use crate::link::Link;
use crate::lockstep::{AgentLog, LockstepError, LockstepOptions, PlantLog, RemoteAgents, Timed, serve};
use crate::transport::NetTransport;

/// Why a plant or agent program stopped.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    Lockstep(#[from] LockstepError),
    #[error(transparent)]
    Key(#[from] keys::KeyError),
    #[error("controller '{0}' is not made of agent logics: it cannot run as processes (docs/net.md)")]
    NotAgents(String),
    #[error("no agent '{id}' in the scenario's network (agents: {known})")]
    UnknownAgent { id: String, known: String },
    #[error(
        "component id '{0}' is an address of the protocol's own (the plant's, or every agent's): rename the component"
    )]
    Reserved(String),
    #[error("the run failed: {0}")]
    Failed(String),
}

/// The scenario's agents, their ids checked as key-expression chunks.
fn agents_of(scenario: &Scenario) -> Result<Agents, ProcessError> {
    let agents = Agents::from_network(&scenario.network, &scenario.weights);
    for a in &agents.list {
        keys::check_chunk("component id", &a.id)?;
        if a.id == PLANT || a.id == keys::AGENTS {
            return Err(ProcessError::Reserved(a.id.clone()));
        }
    }
    Ok(agents)
}

/// Run the plant of `scenario` with the commands of its agent processes on `transport` (the
/// plant's address), in lockstep or real time, taking the `timed` actions at their times; the
/// run's results as `fluidmas run` makes them, and the protocol's log.
pub fn run_plant<L: Link + 'static>(
    scenario: &Scenario,
    transport: NetTransport<L>,
    options: LockstepOptions,
    timed: Vec<Timed>,
    progress: &mut dyn FnMut(f64),
) -> Result<(RunResult, PlantLog), ProcessError> {
    agents_of(scenario)?;
    let log = Arc::new(Mutex::new(PlantLog::default()));
    let transport = Mutex::new(Some((transport, timed)));
    let shared = log.clone();
    let wrap = move |controller: Box<dyn Controller>, _: &Agents| -> Result<Box<dyn Controller>, RunError> {
        let name = controller.name().to_string();
        let refuse = |reason: String| RunError::Wrap { controller: name.clone(), reason };
        let agency = controller.into_agency().ok_or_else(|| refuse("it is not made of agent logics".into()))?;
        let (transport, timed) =
            transport.lock().ok().and_then(|mut t| t.take()).ok_or_else(|| refuse("a second run".into()))?;
        let ids = agency.addresses();
        let remote = RemoteAgents::connect(agency, ids, transport, options, shared.clone())
            .map_err(|e| refuse(e.to_string()))?
            .with_timed(timed);
        Ok(Box::new(remote))
    };
    let result = experiments::run_with(scenario, &wrap, progress)?;
    let log = log.lock().map(|l| l.clone()).unwrap_or_default();
    if let Some(failure) = &log.failure {
        return Err(ProcessError::Failed(failure.clone()));
    }
    Ok((result, log))
}

/// The addresses of `scenario`'s agent programs, one process each: its controller's agent
/// logics ([`control::Agency::addresses`]) — every pump and valve, and `central` for a
/// controller behind a central unit (MPC, the optimal benchmark).
pub fn addresses(scenario: &Scenario) -> Result<Vec<String>, ProcessError> {
    let agents = agents_of(scenario)?;
    let controller = experiments::runner::build_controller(scenario, &agents)?;
    let name = controller.name().to_string();
    Ok(controller.into_agency().ok_or(ProcessError::NotAgents(name))?.addresses())
}

/// Run agent `id` of `scenario` on `transport` (its address, one of [`addresses`]) until the
/// plant stops; in real time, a new run of a restarted plant with its logic afresh.
pub fn run_agent<L: Link>(
    scenario: &Scenario,
    id: &str,
    transport: &mut NetTransport<L>,
    options: LockstepOptions,
) -> Result<AgentLog, ProcessError> {
    let agents = agents_of(scenario)?;
    let (logic, ids) = agent_logic(scenario, &agents, id)?;
    let mut renew = || agent_logic(scenario, &agents, id).ok().map(|(logic, _)| logic);
    Ok(serve(logic, &mut renew, transport, &ids, options)?)
}

/// Agent `id`'s own logic of the scenario's controller, and the addresses of all its programs.
fn agent_logic(
    scenario: &Scenario,
    agents: &Agents,
    id: &str,
) -> Result<(Box<dyn AgentLogic>, Vec<String>), ProcessError> {
    let controller = experiments::runner::build_controller(scenario, agents)?;
    let name = controller.name().to_string();
    let agency = controller.into_agency().ok_or(ProcessError::NotAgents(name))?;
    let ids = agency.addresses();
    let logic = agency
        .take_logic(id)
        .ok_or_else(|| ProcessError::UnknownAgent { id: id.to_string(), known: ids.join(", ") })?;
    Ok((logic, ids))
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;
    use crate::link::MemoryNetwork;

    fn data(path: &str) -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/")).join(path)
    }

    /// `scenario` run in-process and as one thread per agent and one for the plant over an
    /// in-memory network: the same figures, bit for bit.
    fn same_as_in_process(scenario: &Scenario) {
        let alone = experiments::run(scenario, &mut |_| {}).unwrap();
        let network = MemoryNetwork::default();
        let run = "test";
        let options = LockstepOptions::default();
        let ids = addresses(scenario).unwrap();
        let (result, log) = std::thread::scope(|s| {
            for id in &ids {
                let link = network.link(run, id);
                s.spawn(move || {
                    let mut transport = NetTransport::new(link, run, id, scenario.control_period);
                    run_agent(scenario, id, &mut transport, options).unwrap()
                });
            }
            let transport = NetTransport::new(network.link(run, PLANT), run, PLANT, scenario.control_period);
            run_plant(scenario, transport, options, Vec::new(), &mut |_| {}).unwrap()
        });
        let (a, b) = (&alone.summary, &result.summary);
        assert_eq!(a.controller, b.controller);
        assert_eq!(a.parameters, b.parameters);
        assert_eq!(a.total_cost.to_bits(), b.total_cost.to_bits(), "{} vs {}", a.total_cost, b.total_cost);
        assert_eq!(a.energy_kwh.to_bits(), b.energy_kwh.to_bits());
        assert_eq!(a.flow_deviation_mean.to_bits(), b.flow_deviation_mean.to_bits());
        assert_eq!(a.agent_costs, b.agent_costs);
        assert_eq!(alone.record.command, result.record.command);
        let periods = (scenario.duration / scenario.control_period).round() as usize;
        assert_eq!(log.round_trips.len(), periods);
        assert_eq!((a.messages, a.bytes), (b.messages, b.bytes), "the agents' messages, as the bus counts them");
        assert_eq!(a.agent_messages, b.agent_messages);
        assert_eq!(alone.record.messages, result.record.messages);
    }

    #[test]
    fn constant_pressure_as_threads_over_memory_equals_the_in_process_run_on_the_booster_station() {
        let mut scenario = Scenario::load(data("scenarios/day30min.toml")).unwrap();
        scenario.duration = 120.0;
        same_as_in_process(&scenario.with_controller("constant-pressure", &[]).unwrap());
    }

    #[test]
    fn proportional_pressure_as_threads_over_memory_equals_the_in_process_run_on_a_generated_building() {
        // Two zones, the first with a parallel pair: its pumps read their header's flow.
        let spec = hydraulics::generate::BuildingSpec::new(2, 2, 2);
        let network = hydraulics::generate::building(&spec).unwrap();
        let profile = experiments::profile::plant_day_profile(&network, 4.0, 7);
        let scenario = Scenario::for_plant(
            "building",
            "",
            PathBuf::from("scenario.toml"),
            PathBuf::from("network.toml"),
            PathBuf::from("profile.csv"),
            network,
            profile,
            Some(60.0),
            7,
        )
        .unwrap();
        same_as_in_process(&scenario.with_controller("proportional-pressure", &[]).unwrap());
    }

    #[test]
    fn dmpc_with_a_round_as_threads_over_memory_equals_the_in_process_run_on_the_booster_station() {
        // Its proposals and plans cross the in-memory network, each round behind its barrier.
        let mut scenario = Scenario::load(data("scenarios/day30min.toml")).unwrap();
        scenario.duration = 10.0;
        same_as_in_process(&scenario.with_controller("dmpc", &[("rounds".into(), 1.0)]).unwrap());
    }

    #[test]
    fn mpc_behind_its_central_agent_as_threads_over_memory_equals_the_in_process_run_on_the_booster_station() {
        // `central` is a thread of its own: the agents' observations reach it and its commands
        // reach them over the in-memory network.
        let mut scenario = Scenario::load(data("scenarios/day30min.toml")).unwrap();
        scenario.duration = 10.0;
        let mpc = scenario.with_controller("mpc", &[]).unwrap();
        let ids = addresses(&mpc).unwrap();
        assert_eq!(ids.last().map(String::as_str), Some(agents::CENTRAL), "{ids:?}");
        same_as_in_process(&mpc);
    }

    #[test]
    fn mpc_behind_its_central_agent_as_threads_over_memory_equals_the_in_process_run_on_a_generated_building() {
        let spec = hydraulics::generate::BuildingSpec::new(2, 2, 1);
        let network = hydraulics::generate::building(&spec).unwrap();
        let agents = Agents::from_network(&network, &agents::CostWeights::default());
        // A tiny surrogate of the building (seeded; enough to plan with).
        let sampling = learning::Sampling { samples: 300, seed: 3, ..learning::Sampling::default() };
        let options = learning::TrainOptions { hidden: vec![8], epochs: 3, seed: 3, ..Default::default() };
        let surrogate = learning::Surrogate::fit(&network, &agents, &sampling, &options, &mut |_, _| {}).unwrap();
        let file = std::env::temp_dir().join(format!("fluidmas-process-mpc-{}.safetensors", std::process::id()));
        surrogate.save(&file).unwrap();
        let profile = experiments::profile::plant_day_profile(&network, 4.0, 7);
        let path = PathBuf::from("scenario.toml");
        let mut scenario =
            Scenario::for_plant("building", "", path.clone(), path.clone(), path, network, profile, Some(10.0), 7)
                .unwrap()
                .with_controller("mpc", &[])
                .unwrap();
        scenario.text_parameters.push(("surrogate".into(), file.to_string_lossy().to_string()));
        same_as_in_process(&scenario);
        std::fs::remove_file(&file).ok();
    }

    #[test]
    fn madrl_agents_as_threads_over_memory_equal_the_in_process_run_on_the_booster_station() {
        // Each agent's own actor on its own view; the observations cross the in-memory network.
        let mut scenario = Scenario::load(data("scenarios/day30min.toml")).unwrap();
        scenario.duration = 20.0;
        for name in ["madrl-central", "madrl-partial"] {
            same_as_in_process(&scenario.clone().with_controller(name, &[]).unwrap());
        }
    }

    #[test]
    fn madrl_agents_as_threads_over_memory_equal_the_in_process_run_on_a_generated_building() {
        // An untrained policy of the building (seeded actors): its actions vary, so each agent's
        // actor must be the same as in-process for the runs to agree.
        use learning::env::{Exchange, ObservationSet};
        use learning::maac::nets::{Actors, Shape};
        use learning::maac::policy::{Policy, PolicyMeta};
        use rand::SeedableRng;
        let spec = hydraulics::generate::BuildingSpec::new(2, 2, 2);
        let network = hydraulics::generate::building(&spec).unwrap();
        let agents = Agents::from_network(&network, &agents::CostWeights::default());
        let profile = experiments::profile::plant_day_profile(&network, 4.0, 7);
        let path = PathBuf::from("scenario.toml");
        let plant = Scenario::for_plant(
            "building",
            "",
            path.clone(),
            path.clone(),
            path,
            network.clone(),
            profile,
            Some(20.0),
            7,
        )
        .unwrap();
        for (name, set) in [("madrl-central", ObservationSet::Central), ("madrl-partial", ObservationSet::Partial)] {
            let obs_dim = Exchange::new(&agents, set).dim();
            let shape = Shape { agents: agents.len(), obs_dim, actions: 5 };
            let actors = Actors::new(shape, 16, &mut rand_chacha::ChaCha8Rng::seed_from_u64(5)).unwrap();
            let meta = PolicyMeta {
                observation: set,
                levels: 5,
                agents: agents.list.iter().map(|a| a.id.clone()).collect(),
                obs_dim,
                actor_hidden: 16,
                note: String::new(),
                network_fingerprint: Some(network.fingerprint()),
            };
            let file = std::env::temp_dir().join(format!("fluidmas-process-{name}-{}.safetensors", std::process::id()));
            Policy::new(meta, actors).save(&file).unwrap();
            let mut scenario = plant.clone().with_controller(name, &[]).unwrap();
            scenario.text_parameters.push(("policy".into(), file.to_string_lossy().to_string()));
            same_as_in_process(&scenario);
            std::fs::remove_file(&file).ok();
        }
    }

    #[test]
    fn market_agents_as_threads_over_memory_equal_the_in_process_run_on_the_booster_station() {
        // Each request, offer and acceptance a message of its own round, across the network.
        let mut scenario = Scenario::load(data("scenarios/day30min.toml")).unwrap();
        scenario.duration = 10.0;
        same_as_in_process(&scenario.with_controller("market", &[("bidding_rounds".into(), 2.0)]).unwrap());
    }

    #[test]
    fn market_agents_as_threads_over_memory_equal_the_in_process_run_on_a_generated_building() {
        // Four zones, pumps in series: the middle pumps hold offer curves and hear when they go
        // stale (the `stale` rounds).
        let spec = hydraulics::generate::BuildingSpec::new(4, 2, 1);
        let network = hydraulics::generate::building(&spec).unwrap();
        let profile = experiments::profile::plant_day_profile(&network, 4.0, 7);
        let path = PathBuf::from("scenario.toml");
        let scenario =
            Scenario::for_plant("building", "", path.clone(), path.clone(), path, network, profile, Some(10.0), 7)
                .unwrap()
                .with_controller("market", &[])
                .unwrap();
        same_as_in_process(&scenario);
    }

    #[test]
    fn an_agent_that_is_not_in_the_network_or_a_controller_without_agent_logics_is_refused() {
        let scenario = Scenario::load(data("scenarios/day30min.toml")).unwrap();
        let network = MemoryNetwork::default();
        let mut transport = NetTransport::new(network.link("r", "pump9"), "r", "pump9", 0.5);
        let err = run_agent(&scenario, "pump9", &mut transport, LockstepOptions::default()).unwrap_err();
        assert!(err.to_string().contains("no agent 'pump9'") && err.to_string().contains("valve1"), "{err}");
        // The optimal benchmark without a central unit decides for all agents at once.
        let optimal = scenario.with_controller("optimal", &[]).unwrap();
        let mut transport = NetTransport::new(network.link("r", "pump1"), "r", "pump1", 0.5);
        let err = run_agent(&optimal, "pump1", &mut transport, LockstepOptions::default()).unwrap_err();
        assert!(matches!(err, ProcessError::NotAgents(_)), "{err}");
    }
}
