//! Per-agent logic (DESIGN.md §8.1): each agent's decisions as a program of its own, which owns
//! only its agent's state and learns of the others only through messages, and [`Agency`], the
//! controller that composes a set of them over the bus.
//!
//! Each control period an agent logic
//! 1. **observes** its own [`Sensors`] (its observation, its demand, its header) and the
//!    messages that reached it since the last period;
//! 2. for each of its exchange **rounds**, proposes messages to the others, then receives what
//!    reached it in that round;
//! 3. **decides** its [`Action`] and the messages it leaves for the next period.
//!
//! In-process, [`Agency`] runs the logics in agent order over the emulated bus, all of one phase
//! before any of the next; as processes (crate `net`), the same logics run one per program over
//! a network, with the plant's lockstep barrier between periods. The composition is the same
//! either way, so a strategy written as agent logics gives the same numbers in both.

use agents::{Action, Message, Observation, Topology, Transport};

use crate::{ControlInput, ControlOutput, Controller};

/// What one agent's own sensors read at the start of a control period.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensors {
    /// Time (s).
    pub time: f64,
    pub observation: Observation,
    /// The valve's flow demand (m³/h); 0 for a pump.
    pub demand: f64,
    /// For a pump of a parallel set of K > 1 pumps: the set's mean delivered flow
    /// Q̄ = Σ max(Q_k, 0) / K (m³/h), what a flow meter on the set's common header reads
    /// divided by K; `None` for any other agent.
    pub header_flow: Option<f64>,
    /// At the first period only: every agent's setting (relative, agent order) as observed at
    /// the start — the plant's initial state, common to all agents as the scenario is; empty
    /// afterwards. DMPC's first views start from it.
    pub start_settings: Vec<f64>,
}

impl Sensors {
    /// The sensors of a logic without a pump or valve of its own (a central unit): the time
    /// (s) and nothing measured.
    pub fn clock(time: f64) -> Sensors {
        Sensors {
            time,
            observation: Observation::default(),
            demand: 0.0,
            header_flow: None,
            start_settings: Vec::new(),
        }
    }
}

/// A message an agent logic sends.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub to: String,
    pub topic: String,
    pub payload: Vec<u8>,
}

/// What an agent logic decides at the end of a period.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub action: Action,
    /// Messages for the others, read at the start of the next period.
    pub outgoing: Vec<Outgoing>,
}

/// One agent's decision logic.
pub trait AgentLogic: Send {
    /// Its agent's component id (its bus address).
    fn id(&self) -> &str;
    /// How many exchange rounds it makes each period before deciding (0: none).
    fn rounds(&self) -> usize {
        0
    }
    /// The start of a period: its own sensors, and the messages that reached it since the last
    /// period, in order of arrival.
    fn observe(&mut self, sensors: &Sensors, inbox: &[Message]);
    /// Round `round`'s messages to the others.
    fn propose(&mut self, _round: usize) -> Vec<Outgoing> {
        Vec::new()
    }
    /// What reached it in round `round`.
    fn receive(&mut self, _round: usize, _inbox: &[Message]) {}
    /// Its action of this period, and what it tells the others for the next.
    fn decide(&mut self) -> Decision;
}

/// Each agent's [`Sensors`] from the plant's observations and demands: `headers[i]` lists the
/// pumps of agent i's parallel set (agent order; empty for a valve or a pump of its own);
/// `first`: the first period, whose sensors carry the start's settings.
pub fn sensors(input: &ControlInput, headers: &[Vec<usize>], first: bool) -> Vec<Sensors> {
    let start: Vec<f64> = if first { input.observations.iter().map(|o| o.setting).collect() } else { Vec::new() };
    input
        .observations
        .iter()
        .zip(input.demands)
        .zip(headers)
        .map(|((&observation, &demand), members)| Sensors {
            time: input.time,
            observation,
            demand,
            header_flow: (members.len() > 1).then(|| {
                members.iter().map(|&k| input.observations[k].flow.max(0.0)).sum::<f64>() / members.len() as f64
            }),
            start_settings: start.clone(),
        })
        .collect()
}

/// A controller made of one [`AgentLogic`] per agent (agent order), composed over the bus: of
/// logics of any kind (`Box<dyn AgentLogic>`), or all of one kind `L` (DMPC's agents).
///
/// Logics past the plant's agents have no pump or valve of their own: a central unit
/// ([`crate::central`]), which commands the agents through the bus. Their sensors read the time
/// only ([`Sensors::clock`]) and their decided action is no agent's.
pub struct Agency<L = Box<dyn AgentLogic>> {
    name: String,
    parameters: Vec<(String, f64)>,
    topology: Topology,
    logics: Vec<L>,
    headers: Vec<Vec<usize>>,
    started: bool,
}

impl<L: AgentLogic> Agency<L> {
    /// `logics`: one per agent, in the order of [`agents::Agents::list`]; `headers` as for
    /// [`sensors`].
    pub fn compose(
        name: &str,
        parameters: Vec<(String, f64)>,
        topology: Topology,
        logics: Vec<L>,
        headers: Vec<Vec<usize>>,
    ) -> Self {
        Agency { name: name.to_string(), parameters, topology, logics, headers, started: false }
    }

    /// Each logic's sensors this period: the agents' (see [`sensors`]), then the time alone for
    /// each logic past them; the first call is the first period.
    pub fn sensors(&mut self, input: &ControlInput) -> Vec<Sensors> {
        let first = !self.started;
        self.started = true;
        let mut all = sensors(input, &self.headers, first);
        all.resize(self.logics.len().max(all.len()), Sensors::clock(input.time));
        all
    }

    /// The address of each logic, in order: the agents', then any past them (`central`).
    pub fn addresses(&self) -> Vec<String> {
        self.logics.iter().map(|l| l.id().to_string()).collect()
    }

    /// The logics, in agent order.
    pub fn logics(&self) -> &[L] {
        &self.logics
    }

    pub fn logics_mut(&mut self) -> &mut [L] {
        &mut self.logics
    }

    /// The logic of agent `id`, taken out of the agency (for a process that runs that agent
    /// alone); `None` if no logic has that id.
    pub fn take_logic(self, id: &str) -> Option<L> {
        self.logics.into_iter().find(|l| l.id() == id)
    }

    /// One control period, in which exchange round r concerns only the logics `roster(r)`
    /// names (`None`: every logic with that round, each proposing and receiving): only its
    /// senders propose in it, and of its receivers only those that something was sent to since
    /// they last received are called to receive; what reaches another logic waits on the bus
    /// for its next receive. For a strategy whose rounds each concern a few agents (the
    /// market's schedule), so that a round costs what its own agents do, and an empty round
    /// next to nothing. The processes run every logic every round, which comes to the same for
    /// a logic that sends nothing in a round it is not a sender of and does nothing with an
    /// empty inbox: within a period the in-process bus's clock stands still, so that only what
    /// is sent in the period (without delay) can reach a logic before the next.
    pub fn control_with<'r>(
        &mut self,
        input: &ControlInput,
        bus: &mut dyn Transport,
        roster: &dyn Fn(usize) -> Option<Roster<'r>>,
    ) -> ControlOutput {
        let sensors = self.sensors(input);
        for (logic, s) in self.logics.iter_mut().zip(&sensors) {
            let inbox = bus.receive(logic.id());
            logic.observe(s, &inbox);
        }
        let rounds = self.logics.iter().map(|l| l.rounds()).max().unwrap_or(0);
        let every: Vec<usize> = (0..self.logics.len()).collect();
        // Whether something was sent to logic i since it last received.
        let mut pending = vec![false; self.logics.len()];
        for round in 0..rounds {
            let (members, all) = match roster(round) {
                Some(r) => (r, false),
                None => (Roster { senders: &every, receivers: &every }, true),
            };
            // Each proposes in agent order, its messages sent before the next proposes; nobody
            // receives before all have sent.
            for &i in members.senders {
                if round < self.logics[i].rounds() {
                    let outgoing = self.logics[i].propose(round);
                    for m in outgoing.iter().filter(|_| !all) {
                        if let Some(to) = self.index_of(&m.to, members.receivers) {
                            pending[to] = true;
                        }
                    }
                    send_all(bus, self.logics[i].id(), outgoing);
                }
            }
            for &i in members.receivers {
                let logic = &mut self.logics[i];
                if round < logic.rounds() && (all || pending[i]) {
                    pending[i] = false;
                    let inbox = bus.receive(logic.id());
                    logic.receive(round, &inbox);
                }
            }
        }
        let decisions: Vec<Decision> = self.logics.iter_mut().map(|l| l.decide()).collect();
        let mut actions = Vec::with_capacity(decisions.len());
        for (logic, d) in self.logics.iter().zip(decisions) {
            send_all(bus, logic.id(), d.outgoing);
            actions.push(d.action);
        }
        // A central unit's own decision is no agent's.
        actions.truncate(input.observations.len());
        ControlOutput { actions }
    }

    /// The index of the logic at address `to`, looked for first among `likely` (indices).
    fn index_of(&self, to: &str, likely: &[usize]) -> Option<usize> {
        let at = |&i: &usize| self.logics[i].id() == to;
        likely.iter().copied().find(|i| at(i)).or_else(|| (0..self.logics.len()).find(at))
    }
}

/// The logics that take part in one exchange round (indices in agent order): those that may
/// send in it, and those that may receive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roster<'r> {
    pub senders: &'r [usize],
    pub receivers: &'r [usize],
}

impl AgentLogic for Box<dyn AgentLogic> {
    fn id(&self) -> &str {
        (**self).id()
    }
    fn rounds(&self) -> usize {
        (**self).rounds()
    }
    fn observe(&mut self, sensors: &Sensors, inbox: &[Message]) {
        (**self).observe(sensors, inbox)
    }
    fn propose(&mut self, round: usize) -> Vec<Outgoing> {
        (**self).propose(round)
    }
    fn receive(&mut self, round: usize, inbox: &[Message]) {
        (**self).receive(round, inbox)
    }
    fn decide(&mut self) -> Decision {
        (**self).decide()
    }
}

/// Send `outgoing` from `from`; a send the bus refuses (a logic breaking its topology) is
/// counted by the bus as refused and otherwise skipped.
fn send_all(bus: &mut dyn Transport, from: &str, outgoing: Vec<Outgoing>) {
    for m in outgoing {
        let _ = bus.send(from, &m.to, &m.topic, m.payload);
    }
}

impl<L: AgentLogic + 'static> Controller for Agency<L> {
    fn name(&self) -> &str {
        &self.name
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        self.parameters.clone()
    }

    fn topology(&self) -> Topology {
        self.topology.clone()
    }

    fn control(&mut self, input: &ControlInput, bus: &mut dyn Transport) -> ControlOutput {
        self.control_with(input, bus, &|_| None)
    }

    fn into_agency(self: Box<Self>) -> Option<Agency> {
        let Agency { name, parameters, topology, logics, headers, started } = *self;
        let logics = logics.into_iter().map(|l| Box::new(l) as Box<dyn AgentLogic>).collect();
        Some(Agency { name, parameters, topology, logics, headers, started })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A logic that tells every other agent its flow each round and decides the sum of what it
    /// heard: it sees the others only through messages.
    struct Gossip {
        id: String,
        others: Vec<String>,
        flow: f64,
        heard: f64,
    }

    impl AgentLogic for Gossip {
        fn id(&self) -> &str {
            &self.id
        }
        fn rounds(&self) -> usize {
            1
        }
        fn observe(&mut self, sensors: &Sensors, _inbox: &[Message]) {
            self.flow = sensors.observation.flow;
            self.heard = 0.0;
        }
        fn propose(&mut self, _round: usize) -> Vec<Outgoing> {
            let payload = agents::bus::encode_values(&[self.flow]);
            self.others
                .iter()
                .map(|to| Outgoing { to: to.clone(), topic: "flow".into(), payload: payload.clone() })
                .collect()
        }
        fn receive(&mut self, _round: usize, inbox: &[Message]) {
            self.heard += inbox.iter().filter_map(|m| agents::bus::decode_values(&m.payload)).flatten().sum::<f64>();
        }
        fn decide(&mut self) -> Decision {
            Decision { action: Action::Direct(self.heard), outgoing: Vec::new() }
        }
    }

    #[test]
    fn an_agency_carries_every_exchange_over_the_bus_and_a_partition_cuts_it() {
        let (_, agents) = agents::booster_station();
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let logics: Vec<Box<dyn AgentLogic>> = ids
            .iter()
            .map(|id| {
                let others = ids.iter().filter(|o| *o != id).cloned().collect();
                Box::new(Gossip { id: id.clone(), others, flow: 0.0, heard: 0.0 }) as Box<dyn AgentLogic>
            })
            .collect();
        let mut agency = Agency::compose("gossip", Vec::new(), Topology::AllToAll, logics, vec![Vec::new(); ids.len()]);
        let observations: Vec<Observation> =
            (0..ids.len()).map(|i| Observation { flow: i as f64, ..Observation::default() }).collect();
        let demands = vec![0.0; ids.len()];
        let groups = vec![vec![ids[0].clone()], ids[1..].to_vec()];
        let cut = agents::Disruption { from: 1.0, until: None, kind: agents::DisruptionKind::Partition { groups } };
        let mut bus = agents::Bus::new(&ids, Topology::AllToAll, &[cut], 0).unwrap();
        let mut step = |t: f64| {
            bus.set_time(t);
            let input = ControlInput { time: t, observations: &observations, demands: &demands };
            (agency.control(&input, &mut bus).actions, bus.stats().messages())
        };
        let total: f64 = (0..ids.len()).map(|i| i as f64).sum();
        let (before, sent) = step(0.0);
        for (i, a) in before.iter().enumerate() {
            assert_eq!(*a, Action::Direct(total - i as f64), "agent {i} hears all the others");
        }
        let n = ids.len() as u64;
        assert_eq!(sent, n * (n - 1));
        let (after, _) = step(1.0);
        assert_eq!(after[0], Action::Direct(0.0), "cut off, agent 0 hears nobody");
        assert_eq!(after[1], Action::Direct(total - 1.0), "agent 1 hears all but agent 0");
    }

    #[test]
    fn the_header_flow_is_the_mean_of_the_sets_delivered_flows() {
        let observations = [
            Observation { flow: 3.0, ..Observation::default() },
            Observation { flow: -1.0, ..Observation::default() },
            Observation { flow: 2.0, ..Observation::default() },
        ];
        let input = ControlInput { time: 0.0, observations: &observations, demands: &[0.0; 3] };
        let s = sensors(&input, &[vec![0, 1], vec![0, 1], vec![]], true);
        assert_eq!(s[0].header_flow, Some(1.5), "max(Q, 0) of each member, over K = 2");
        assert_eq!(s[1].header_flow, Some(1.5));
        assert_eq!(s[2].header_flow, None);
        assert_eq!(s[2].start_settings.len(), 3, "the first period carries the start");
        assert!(sensors(&input, &[vec![0, 1], vec![0, 1], vec![]], false)[0].start_settings.is_empty());
    }
}
