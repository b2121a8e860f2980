//! The lockstep protocol between the plant process and the agent processes.
//!
//! 1. Each agent subscribes to its inbox, then says `hello` to the plant (every
//!    [`LockstepOptions::resend`] until the plant answers); the plant starts once every agent has.
//! 2. Each control period k the plant sends each agent its [`Sensors`] (`sensors`, period k)
//!    and waits for every agent's `command` of period k — the barrier: the plant advances a
//!    period only when every command of that period has arrived. Where an agent has not
//!    answered after [`LockstepOptions::resend`], it sends that agent its sensors again (an
//!    agent answers a period it has decided with the command it decided, without deciding
//!    again); after [`LockstepOptions::period_timeout`] the run fails.
//! 3. An agent, on its sensors of period k: its logic observes them with the messages the
//!    others sent it at the end of period k − 1; for each exchange round r it proposes, sends,
//!    and reports to the plant how many messages it sent to each agent (`sent`, round r + 1);
//!    the plant, once every agent has reported, tells each agent how many to expect (`round`),
//!    and the agent receives once they are all in; then it decides, sends its messages to the
//!    others, and its command with how many it sent to each. The counts make the barrier hold
//!    for the agents' own messages too, whatever way each one takes through the network: the
//!    plant's sensors of period k + 1 say how many of period k's messages each agent awaits.
//! 4. At the end the plant sends `stop`; an agent also stops after
//!    [`LockstepOptions::idle_timeout`] without a word from the plant.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use agents::bus::{decode_values, encode_values};
use agents::{Action, Message, Observation, Topology, Transport};
use control::central::{decode_action, encode_action};
use control::{Agency, AgentLogic, ControlInput, ControlOutput, Controller, Outgoing, Sensors};

use crate::keys::PLANT;
use crate::link::{Link, LinkError};
use crate::transport::NetTransport;
use crate::wire::Envelope;

pub const HELLO: &str = "hello";
pub const SENSORS: &str = "sensors";
pub const SENT: &str = "sent";
pub const ROUND: &str = "round";
pub const COMMAND: &str = "command";
pub const STOP: &str = "stop";

/// The protocol's waits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LockstepOptions {
    /// How often a `hello` or a period's sensors are sent again while unanswered.
    pub resend: Duration,
    /// How long the plant waits for every agent's hello, and each phase of a period for every
    /// agent; how long an agent waits for the messages it was told to expect.
    pub period_timeout: Duration,
    /// How long an agent waits for a word from the plant before it stops.
    pub idle_timeout: Duration,
}

impl Default for LockstepOptions {
    fn default() -> Self {
        LockstepOptions {
            resend: Duration::from_millis(200),
            period_timeout: Duration::from_secs(60),
            idle_timeout: Duration::from_secs(120),
        }
    }
}

/// Why the protocol stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LockstepError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("no hello from {missing:?} within {seconds} s")]
    NoHello { missing: Vec<String>, seconds: f64 },
    #[error("period {period}, phase {round}: no '{topic}' from {missing:?} within {seconds} s")]
    Silent { period: u64, round: u16, topic: &'static str, missing: Vec<String>, seconds: f64 },
    #[error(
        "period {period}, phase {round}: {got} of the {expected} messages of the other agents came within {seconds} s"
    )]
    Missing { period: u64, round: u16, got: usize, expected: usize, seconds: f64 },
    #[error("no word from the plant within {0} s")]
    PlantSilent(f64),
    #[error("period {period}: a '{topic}' message that does not read")]
    Malformed { period: u64, topic: &'static str },
    #[error("the plant stopped the run in period {0}, before the agent had decided it")]
    Stopped(u64),
    #[error("{0} exchange rounds: more than the format's {max}", max = u16::MAX - 1)]
    TooManyRounds(usize),
}

const SENSOR_VALUES: usize = 8;

/// Sensors as a payload: t, Q, Δp, P, n, Q_demand, has-header (0/1), Q̄, then the start's
/// settings (f64s).
pub fn encode_sensors(s: &Sensors) -> Vec<u8> {
    let o = s.observation;
    let (has, header) = s.header_flow.map_or((0.0, 0.0), |q| (1.0, q));
    let mut v = vec![s.time, o.flow, o.pressure_difference, o.power, o.setting, s.demand, has, header];
    v.extend(&s.start_settings);
    encode_values(&v)
}

/// The sensors of a payload made by [`encode_sensors`].
pub fn decode_sensors(payload: &[u8]) -> Option<Sensors> {
    let v = decode_values(payload).filter(|v| v.len() >= SENSOR_VALUES)?;
    Some(Sensors {
        time: v[0],
        observation: Observation { flow: v[1], pressure_difference: v[2], power: v[3], setting: v[4] },
        demand: v[5],
        header_flow: (v[6] != 0.0).then_some(v[7]),
        start_settings: v[SENSOR_VALUES..].to_vec(),
    })
}

/// A count as the first 8 bytes of a payload, and the rest.
fn with_count(count: usize, rest: &[u8]) -> Vec<u8> {
    let mut v = encode_values(&[count as f64]);
    v.extend_from_slice(rest);
    v
}

fn split_count(payload: &[u8]) -> Option<(usize, &[u8])> {
    let (head, rest) = payload.split_at_checked(8)?;
    let n = decode_values(head)?[0];
    (n >= 0.0 && n.fract() == 0.0).then_some((n as usize, rest))
}

/// What an agent sent one agent in one phase: messages, and bytes as the bus counts them
/// (topic and payload).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Count {
    pub messages: usize,
    pub bytes: usize,
}

/// What an agent sent each agent (agent order), as a payload (messages, bytes per agent);
/// then `rest`.
fn encode_counts(counts: &[Count], rest: &[u8]) -> Vec<u8> {
    let v: Vec<f64> = counts.iter().flat_map(|c| [c.messages as f64, c.bytes as f64]).collect();
    let mut v = encode_values(&v);
    v.extend_from_slice(rest);
    v
}

fn decode_counts(payload: &[u8], n: usize) -> Option<(Vec<Count>, &[u8])> {
    let (head, rest) = payload.split_at_checked(16 * n)?;
    let v = decode_values(head)?;
    if !v.iter().all(|c| *c >= 0.0 && c.fract() == 0.0) {
        return None;
    }
    Some((v.chunks_exact(2).map(|c| Count { messages: c[0] as usize, bytes: c[1] as usize }).collect(), rest))
}

/// What the plant learned of the protocol: a failure, if any, and each period's round trip
/// (s) from its first sensors sent to its last command in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlantLog {
    pub failure: Option<String>,
    pub round_trips: Vec<f64>,
    /// Sensors sent again because an agent was late.
    pub resent: u64,
}

/// The plant's side: a [`Controller`] whose decisions are the agent processes' commands. It
/// has the agency's name, parameters, rounds and sensors; the agency's logics run elsewhere.
pub struct RemoteAgents<L: Link> {
    agency: Agency,
    ids: Vec<String>,
    rounds: u16,
    transport: NetTransport<L>,
    options: LockstepOptions,
    log: Arc<Mutex<PlantLog>>,
    period: u64,
    /// How many messages of the last period's decisions each agent awaits.
    awaited: Vec<usize>,
    failed: bool,
}

impl<L: Link> RemoteAgents<L> {
    /// Wait for the hello of every agent `ids` on `transport` (the plant's address), then the
    /// plant may step; `log` is shared with the caller, who reads it after the run.
    pub fn connect(
        agency: Agency,
        ids: Vec<String>,
        mut transport: NetTransport<L>,
        options: LockstepOptions,
        log: Arc<Mutex<PlantLog>>,
    ) -> Result<Self, LockstepError> {
        let rounds = agency.logics().iter().map(|l| l.rounds()).max().unwrap_or(0);
        let rounds =
            u16::try_from(rounds).ok().filter(|&r| r < u16::MAX).ok_or(LockstepError::TooManyRounds(rounds))?;
        let started = Instant::now();
        let mut missing = ids.clone();
        while !missing.is_empty() {
            let left = options.period_timeout.saturating_sub(started.elapsed());
            if left.is_zero() {
                return Err(LockstepError::NoHello { missing, seconds: options.period_timeout.as_secs_f64() });
            }
            if let Some(e) = transport.wait(left)?
                && e.topic == HELLO
            {
                missing.retain(|id| *id != e.from);
            }
        }
        let awaited = vec![0; ids.len()];
        Ok(RemoteAgents { agency, ids, rounds, transport, options, log, period: 0, awaited, failed: false })
    }

    fn fail(&mut self, error: LockstepError) {
        self.failed = true;
        if let Ok(mut log) = self.log.lock() {
            log.failure.get_or_insert(error.to_string());
        }
    }

    fn send_sensors(&mut self, j: usize, sensors: &Sensors) -> Result<(), LinkError> {
        let payload = with_count(self.awaited[j], &encode_sensors(sensors));
        self.transport.post(&self.ids[j], SENSORS, self.period, 0, payload)
    }

    /// Every agent's `topic` of this period and phase `round` (payloads, agent order); the
    /// sensors sent again to an agent not heard from this period.
    fn gather(
        &mut self,
        topic: &'static str,
        round: u16,
        sensors: &[Sensors],
        heard: &mut [bool],
    ) -> Result<Vec<Vec<u8>>, LockstepError> {
        let (k, started) = (self.period, Instant::now());
        let mut got: Vec<Option<Vec<u8>>> = vec![None; self.ids.len()];
        let mut last_send = Instant::now();
        while got.iter().any(Option::is_none) {
            if started.elapsed() >= self.options.period_timeout {
                let missing =
                    self.ids.iter().zip(&got).filter(|(_, g)| g.is_none()).map(|(id, _)| id.clone()).collect();
                let seconds = self.options.period_timeout.as_secs_f64();
                return Err(LockstepError::Silent { period: k, round, topic, missing, seconds });
            }
            let wait = self.options.resend.saturating_sub(last_send.elapsed());
            match self.transport.wait(wait)? {
                Some(e) if e.period == k => {
                    let Some(i) = self.ids.iter().position(|id| *id == e.from) else { continue };
                    heard[i] = true;
                    if e.topic == topic && e.round == round {
                        got[i] = Some(e.payload);
                    }
                }
                Some(_) => {}
                None => {
                    for j in (0..self.ids.len()).filter(|&j| !heard[j]) {
                        self.send_sensors(j, &sensors[j])?;
                        if let Ok(mut log) = self.log.lock() {
                            log.resent += 1;
                        }
                    }
                    last_send = Instant::now();
                }
            }
        }
        Ok(got.into_iter().flatten().collect())
    }

    /// How many messages each agent awaits (Σ over senders), from the senders' counts, and
    /// the rest of each payload. The agents' messages are counted on the run's `bus` as they
    /// would be in-process (per sender, in messages and bytes), so that the run's message
    /// figures are those of an in-process run.
    fn tally(
        &self,
        payloads: &[Vec<u8>],
        topic: &'static str,
        bus: &mut dyn Transport,
    ) -> Result<(Vec<usize>, Vec<Vec<u8>>), LockstepError> {
        let n = self.ids.len();
        let mut awaited = vec![0; n];
        let mut rests = Vec::with_capacity(n);
        for (from, p) in self.ids.iter().zip(payloads) {
            let (counts, rest) = decode_counts(p, n).ok_or(LockstepError::Malformed { period: self.period, topic })?;
            for ((a, c), to) in awaited.iter_mut().zip(counts).zip(&self.ids) {
                *a += c.messages;
                // One message of all the bytes, the others empty: the same counts per sender.
                for m in 0..c.messages {
                    let _ = bus.send(from, to, "", vec![0; if m == 0 { c.bytes } else { 0 }]);
                }
            }
            rests.push(rest.to_vec());
        }
        Ok((awaited, rests))
    }

    /// One period: sensors out, every exchange round's counts through, every command in.
    fn exchange(&mut self, sensors: &[Sensors], bus: &mut dyn Transport) -> Result<Vec<Action>, LockstepError> {
        let (k, started) = (self.period, Instant::now());
        for (j, s) in sensors.iter().enumerate() {
            self.send_sensors(j, s)?;
        }
        let mut heard = vec![false; self.ids.len()];
        for round in 1..=self.rounds {
            let sent = self.gather(SENT, round, sensors, &mut heard)?;
            let (awaited, _) = self.tally(&sent, SENT, bus)?;
            for (id, a) in self.ids.clone().iter().zip(awaited) {
                self.transport.post(id, ROUND, k, round, with_count(a, &[]))?;
            }
        }
        let commands = self.gather(COMMAND, 0, sensors, &mut heard)?;
        let (awaited, actions) = self.tally(&commands, COMMAND, bus)?;
        let actions = actions
            .iter()
            .map(|a| decode_action(a).ok_or(LockstepError::Malformed { period: k, topic: COMMAND }))
            .collect::<Result<Vec<_>, _>>()?;
        if let Ok(mut log) = self.log.lock() {
            log.round_trips.push(started.elapsed().as_secs_f64());
        }
        // The bus only counted them: nobody reads them there.
        for id in &self.ids {
            bus.receive(id);
        }
        self.awaited = awaited;
        Ok(actions)
    }
}

impl<L: Link> Controller for RemoteAgents<L> {
    fn name(&self) -> &str {
        self.agency.name()
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        self.agency.parameters()
    }

    fn topology(&self) -> Topology {
        self.agency.topology()
    }

    fn control(&mut self, input: &ControlInput, bus: &mut dyn Transport) -> ControlOutput {
        let hold = || ControlOutput { actions: vec![Action::Hold; input.observations.len()] };
        if self.failed {
            return hold();
        }
        let sensors = self.agency.sensors(input);
        let out = match self.exchange(&sensors, bus) {
            Ok(actions) => ControlOutput { actions },
            Err(e) => {
                self.fail(e);
                hold()
            }
        };
        self.period += 1;
        out
    }
}

impl<L: Link> Drop for RemoteAgents<L> {
    fn drop(&mut self) {
        for id in self.ids.clone() {
            let _ = self.transport.post(&id, STOP, self.period, 0, Vec::new());
        }
    }
}

/// What an agent did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AgentLog {
    pub periods: u64,
    /// Sensors of a period it had decided already (the plant sent them again).
    pub repeated: u64,
    /// Messages it sent the other agents.
    pub messages: u64,
}

/// An agent process's side of the protocol.
struct AgentSide<'a, L: Link> {
    transport: &'a mut NetTransport<L>,
    ids: &'a [String],
    options: LockstepOptions,
    /// Messages of the other agents not yet handed to the logic.
    held: Vec<Envelope>,
    /// The last period decided, and its command's payload.
    decided: Option<(u64, Vec<u8>)>,
    heard_plant: Instant,
    greeted: bool,
    log: AgentLog,
}

impl<L: Link> AgentSide<'_, L> {
    /// The plant's next message of `topic` (or `stop`); the others' messages are held, a
    /// repeated period answered.
    fn await_plant(&mut self, topic: &str, period: Option<u64>) -> Result<Envelope, LockstepError> {
        loop {
            if !self.greeted {
                self.transport.post(PLANT, HELLO, 0, 0, Vec::new())?;
            }
            let Some(e) = self.transport.wait(self.options.resend)? else {
                if self.heard_plant.elapsed() >= self.options.idle_timeout {
                    return Err(LockstepError::PlantSilent(self.options.idle_timeout.as_secs_f64()));
                }
                continue;
            };
            if e.from != PLANT {
                self.held.push(e);
                continue;
            }
            (self.greeted, self.heard_plant) = (true, Instant::now());
            if e.topic == STOP || (e.topic == topic && period.is_none_or(|k| e.period == k)) {
                return Ok(e);
            }
            if e.topic == SENSORS {
                self.repeat(e.period)?;
            }
        }
    }

    /// The plant's sensors of `period` again: if it decided that period, its command again (the
    /// plant did not get it), not decided again; whether it had.
    fn repeat(&mut self, period: u64) -> Result<bool, LockstepError> {
        let Some((k, command)) = self.decided.as_ref().filter(|(k, _)| *k >= period) else { return Ok(false) };
        if *k == period {
            let command = command.clone();
            self.log.repeated += 1;
            self.transport.post(PLANT, COMMAND, period, 0, command)?;
        }
        Ok(true)
    }

    /// The `expected` messages of the others of period `period`, phase `round`, once all in.
    fn collect(&mut self, period: u64, round: u16, expected: usize) -> Result<Vec<Message>, LockstepError> {
        let started = Instant::now();
        let of = |e: &Envelope| e.period == period && e.round == round;
        while self.held.iter().filter(|e| of(e)).count() < expected {
            if started.elapsed() >= self.options.period_timeout {
                let got = self.held.iter().filter(|e| of(e)).count();
                let seconds = self.options.period_timeout.as_secs_f64();
                return Err(LockstepError::Missing { period, round, got, expected, seconds });
            }
            match self.transport.wait(self.options.resend)? {
                Some(e) if e.from != PLANT => self.held.push(e),
                Some(e) if e.topic == STOP => return Err(LockstepError::Stopped(period)),
                _ => {}
            }
        }
        let (mine, rest): (Vec<Envelope>, Vec<Envelope>) = std::mem::take(&mut self.held).into_iter().partition(of);
        self.held = rest;
        Ok(mine.into_iter().map(|e| self.transport.message(e)).collect())
    }

    /// Send `outgoing` as phase `round` of period `period`; what went to each agent.
    fn send(&mut self, outgoing: Vec<Outgoing>, period: u64, round: u16) -> Vec<Count> {
        self.transport.set_phase(period, round);
        let me = self.transport.address().to_string();
        let mut counts = vec![Count::default(); self.ids.len()];
        for m in outgoing {
            // Only to the other agents: anything else would never be awaited.
            let Some(j) = self.ids.iter().position(|id| *id == m.to && *id != me) else { continue };
            let bytes = m.topic.len() + m.payload.len();
            if self.transport.send(&me, &m.to, &m.topic, m.payload).is_ok() {
                counts[j].messages += 1;
                counts[j].bytes += bytes;
                self.log.messages += 1;
            }
        }
        counts
    }
}

/// The agent's side: run `logic` on `transport` (its own address) until the plant says stop;
/// `ids` are every agent's, in agent order.
pub fn serve<L: Link>(
    logic: &mut dyn AgentLogic,
    transport: &mut NetTransport<L>,
    ids: &[String],
    options: LockstepOptions,
) -> Result<AgentLog, LockstepError> {
    let rounds = u16::try_from(logic.rounds())
        .ok()
        .filter(|&r| r < u16::MAX)
        .ok_or(LockstepError::TooManyRounds(logic.rounds()))?;
    let mut side = AgentSide {
        transport,
        ids,
        options,
        held: Vec::new(),
        decided: None,
        heard_plant: Instant::now(),
        greeted: false,
        log: AgentLog::default(),
    };
    loop {
        let e = side.await_plant(SENSORS, None)?;
        if e.topic == STOP {
            return Ok(side.log);
        }
        let k = e.period;
        if side.repeat(k)? {
            continue;
        }
        let malformed = LockstepError::Malformed { period: k, topic: SENSORS };
        let (awaited, rest) = split_count(&e.payload).ok_or(malformed.clone())?;
        let sensors = decode_sensors(rest).ok_or(malformed)?;
        let inbox = match k.checked_sub(1) {
            Some(last) => side.collect(last, 0, awaited)?,
            None => Vec::new(),
        };
        side.transport.set_phase(k, 0);
        logic.observe(&sensors, &inbox);
        for r in 0..rounds {
            let outgoing = logic.propose(usize::from(r));
            let counts = side.send(outgoing, k, r + 1);
            side.transport.post(PLANT, SENT, k, r + 1, encode_counts(&counts, &[]))?;
            let e = side.await_plant(ROUND, Some(k))?;
            if e.topic == STOP {
                return Err(LockstepError::Stopped(k));
            }
            let (expected, _) = split_count(&e.payload).ok_or(LockstepError::Malformed { period: k, topic: ROUND })?;
            let inbox = side.collect(k, r + 1, expected)?;
            logic.receive(usize::from(r), &inbox);
        }
        let decision = logic.decide();
        let counts = side.send(decision.outgoing, k, 0);
        let command = encode_counts(&counts, &encode_action(decision.action));
        side.transport.post(PLANT, COMMAND, k, 0, command.clone())?;
        side.decided = Some((k, command));
        side.log.periods += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensors_survive_the_wire() {
        let s = Sensors {
            time: 12.5,
            observation: Observation { flow: 1.25, pressure_difference: 0.3, power: 120.0, setting: 0.8 },
            demand: 0.4,
            header_flow: Some(0.7),
            start_settings: vec![0.8, 0.0, 1.0],
        };
        assert_eq!(decode_sensors(&encode_sensors(&s)), Some(s.clone()));
        let none = Sensors { header_flow: None, start_settings: Vec::new(), ..s };
        assert_eq!(decode_sensors(&encode_sensors(&none)), Some(none));
        assert_eq!(decode_sensors(&[0; 8]), None);
        let counts = [Count { messages: 2, bytes: 90 }, Count::default(), Count { messages: 5, bytes: 7 }];
        let counted = encode_counts(&counts, &encode_action(Action::Flow(0.25)));
        let (back, rest) = decode_counts(&counted, 3).unwrap();
        assert_eq!((back, decode_action(rest)), (counts.to_vec(), Some(Action::Flow(0.25))));
        assert_eq!(split_count(&with_count(7, &[1, 2])), Some((7, &[1u8, 2][..])));
    }
}
