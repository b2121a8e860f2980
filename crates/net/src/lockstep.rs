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
//!    others sent it at the end of period k − 1; for each exchange round r it proposes and sends
//!    every other agent one `batch` (phase r + 1) with its messages of the round to that agent,
//!    empty if none, and receives once every other agent's batch of the round is in — the
//!    rounds are the agents' own, no barrier through the plant; then it decides, sends its
//!    messages to the others, and its command with how many it sent to each (in its rounds, and
//!    in its decision). The decision's counts make the barrier hold for those messages too,
//!    whatever way each one takes through the network: the plant's sensors of period k + 1 say
//!    how many of period k's messages each agent awaits.
//! 4. At the end the plant sends `stop`; an agent also stops after
//!    [`LockstepOptions::idle_timeout`] without a word from the plant.
//!
//! In real time ([`Clock::RealTime`]) the same messages flow, but each wait ends with the
//! period on the wall clock instead of when everything is in: the plant sends period k's
//! sensors at t_k = t₀ + k · T_c / X and takes the commands that came by t_{k+1}; an agent that
//! sent none keeps its last command, one that comes later is late and dropped
//! ([`crate::clock::Timeliness`]). The plant sends no sensors again, and every period's sensors
//! carry every agent's setting (a restarted agent starts from them). An agent waits at most
//! 0.9 · T_c / X from its sensors' arrival, each phase's messages up to that phase's share of
//! it (the last decisions' by 0.1, exchange round r of R by 0.1 + 0.8 · (r + 1) / R), says in its
//! command in how many phases some of them did not come (counted per agent as unheard; the
//! exchange rounds among them as rounds missed), waits in a round only for the agents whose batch
//! of the round before came (one silent, e.g. a killed process, costs one round's wait, until a
//! batch of its comes again), takes the newest sensors when it fell behind, drops
//! (and counts) the others' messages of a period already gone, says hello again when the plant
//! has been silent for [`REHELLO`] (a restarted plant), and starts its logic afresh when the
//! periods go back (a restarted plant starts a new run: [`LockstepError::NewRun`]).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use agents::bus::{decode_values, encode_values};
use agents::{Action, Message, Observation, Topology, Transport};
use control::central::{decode_action, encode_action};
use control::{Agency, AgentLogic, ControlInput, ControlOutput, Controller, Outgoing, Sensors};

use crate::clock::{Clock, EventKind, Timeliness, until};
use crate::keys::{AGENTS, PLANT};
use crate::link::{Link, LinkError};
use crate::transport::NetTransport;
use crate::wire::Envelope;

pub const HELLO: &str = "hello";
pub const SENSORS: &str = "sensors";
/// An agent's messages of one exchange round to the other agents, in one envelope to every
/// agent ([`AGENTS`]; none: an empty batch, which says it has none).
pub const BATCH: &str = "batch";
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
    /// Lockstep, or real time at a speed.
    pub clock: Clock,
}

impl Default for LockstepOptions {
    fn default() -> Self {
        LockstepOptions {
            resend: Duration::from_millis(200),
            period_timeout: Duration::from_secs(60),
            idle_timeout: Duration::from_secs(120),
            clock: Clock::Lockstep,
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
    #[error("the plant's periods went back to {0}: a new run (a restarted plant)")]
    NewRun(u64),
    #[error("the action at {at} s: {reason}")]
    Timed { at: f64, reason: String },
    #[error("the other agents were not all reached on the agents' network within {seconds} s")]
    Unreached { seconds: f64 },
}

/// How long a real-time agent waits without a word from the plant before it says hello again
/// (the plant may have restarted).
pub const REHELLO: Duration = Duration::from_secs(1);

/// The share of a real-time period an agent may wait in all.
const AGENT_SHARE: f64 = 0.9;
/// The share of a real-time period by whose end an agent takes the messages of the others'
/// last decisions as in (sent before their commands of the last period, so in by now unless
/// lost); its exchange rounds share the rest of [`AGENT_SHARE`] equally.
const INBOX_SHARE: f64 = 0.1;

/// By what share of a real-time period (from its sensors' arrival) an agent with `rounds`
/// exchange rounds ends its wait for the others' messages of `phase` (0 the last decisions',
/// r + 1 exchange round r): a phase whose messages do not all come (lost to a cut) costs its
/// own share, not the rest of the period, so that the agent still decides in time.
fn phase_share(phase: u16, rounds: u16) -> f64 {
    if rounds == 0 {
        return AGENT_SHARE;
    }
    INBOX_SHARE + (AGENT_SHARE - INBOX_SHARE) * f64::from(phase) / f64::from(rounds)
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

/// An exchange round's messages as a payload: their number (u32), then each one's recipient and
/// topic (u16 length + UTF-8 each) and payload (u32 length + bytes), little-endian.
fn encode_batch(messages: &[Outgoing]) -> Vec<u8> {
    let mut v = (messages.len() as u32).to_le_bytes().to_vec();
    for Outgoing { to, topic, payload } in messages {
        v.extend((to.len() as u16).to_le_bytes());
        v.extend(to.as_bytes());
        v.extend((topic.len() as u16).to_le_bytes());
        v.extend(topic.as_bytes());
        v.extend((payload.len() as u32).to_le_bytes());
        v.extend(payload);
    }
    v
}

/// The messages of a payload made by [`encode_batch`]; `None` if it does not read.
fn decode_batch(payload: &[u8]) -> Option<Vec<Outgoing>> {
    fn take<'a>(rest: &mut &'a [u8], n: usize) -> Option<&'a [u8]> {
        let (head, tail) = rest.split_at_checked(n)?;
        *rest = tail;
        Some(head)
    }
    let mut rest = payload;
    let count = u32::from_le_bytes(take(&mut rest, 4)?.try_into().ok()?);
    let mut messages = Vec::new();
    let text = |rest: &mut &[u8]| -> Option<String> {
        let length = u16::from_le_bytes(take(rest, 2)?.try_into().ok()?);
        String::from_utf8(take(rest, usize::from(length))?.to_vec()).ok()
    };
    for _ in 0..count {
        let (to, topic) = (text(&mut rest)?, text(&mut rest)?);
        let length = u32::from_le_bytes(take(&mut rest, 4)?.try_into().ok()?);
        messages.push(Outgoing { to, topic, payload: take(&mut rest, length as usize)?.to_vec() });
    }
    rest.is_empty().then_some(messages)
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

/// An agent's payload of a phase; `None` where it did not come (real time).
type Payload = Option<Vec<u8>>;

/// What the plant learned of the protocol: a failure, if any, and each period's round trip
/// (s) from its first sensors sent to its last command in (in real time: to the last command
/// that came in time).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlantLog {
    pub failure: Option<String>,
    pub round_trips: Vec<f64>,
    /// Sensors sent again because an agent was late (lockstep).
    pub resent: u64,
    /// Late and missing commands, per agent and when (real time; empty in lockstep).
    pub timeliness: Timeliness,
    /// Periods the plant itself began after their start on the wall clock had passed by more
    /// than a period (real time: the plant's simulation slower than the clock).
    pub behind: u64,
}

/// An action the plant takes at a simulated time `at` (s): once the commands of the last period
/// before it are in, before the plant sends the sensors of the first period that starts at or
/// after it (in real time, before it waits for that period's start on the wall clock), so that
/// it falls between two periods of the plant's clock, e.g. a cut of
/// the agents' network by the operating system at t_fail. It says why it failed, if it did.
pub struct Timed {
    pub at: f64,
    pub action: Box<dyn FnMut() -> Result<(), String> + Send>,
}

/// The plant's side: a [`Controller`] whose decisions are the agent processes' commands. It
/// has the agency's name, parameters, rounds and sensors; the agency's logics run elsewhere.
pub struct RemoteAgents<L: Link> {
    agency: Agency,
    ids: Vec<String>,
    transport: NetTransport<L>,
    options: LockstepOptions,
    log: Arc<Mutex<PlantLog>>,
    period: u64,
    /// How many messages of the last period's decisions each agent awaits.
    awaited: Vec<usize>,
    failed: bool,
    /// The length of a control period (s), and in real time its wall-clock length and the
    /// first period's start.
    control_period: f64,
    period_wall: Option<Duration>,
    started: Option<Instant>,
    /// The (agent, period) whose command was missing: a command of one that comes later is
    /// late (any other of an earlier period is a copy of one that came).
    missed: std::collections::HashSet<(usize, u64)>,
    /// The actions still to take, in no order.
    timed: Vec<Timed>,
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
        if u16::try_from(rounds).ok().is_none_or(|r| r == u16::MAX) {
            return Err(LockstepError::TooManyRounds(rounds));
        }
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
        if let Ok(mut log) = log.lock() {
            log.timeliness = Timeliness::new(&ids);
        }
        let control_period = transport.control_period();
        let period_wall = options.clock.period_wall(control_period);
        Ok(RemoteAgents {
            agency,
            ids,
            transport,
            options,
            log,
            period: 0,
            awaited,
            failed: false,
            control_period,
            period_wall,
            started: None,
            missed: Default::default(),
            timed: Vec::new(),
        })
    }

    /// The plant with `timed` actions to take at their times.
    pub fn with_timed(mut self, timed: Vec<Timed>) -> Self {
        self.timed = timed;
        self
    }

    /// Take the actions due by the period that starts at `t` (s).
    fn take_timed(&mut self, t: f64) -> Result<(), LockstepError> {
        let (due, later): (Vec<Timed>, Vec<Timed>) =
            std::mem::take(&mut self.timed).into_iter().partition(|a| a.at <= t + 1e-9 * self.control_period);
        self.timed = later;
        for mut a in due {
            (a.action)().map_err(|reason| LockstepError::Timed { at: a.at, reason })?;
        }
        Ok(())
    }

    fn note(&self, i: usize, kind: EventKind, period: u64) {
        if let Ok(mut log) = self.log.lock() {
            log.timeliness.note(i, kind, period, self.control_period);
        }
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

    /// Every agent's command of this period (payloads, agent order). In lockstep all of them,
    /// the sensors sent again to an agent not heard from this period; in real time those that
    /// came by `deadline`, the late commands of earlier periods noted.
    fn gather(&mut self, sensors: &[Sensors], deadline: Option<Instant>) -> Result<Vec<Payload>, LockstepError> {
        let (k, started, round, topic) = (self.period, Instant::now(), 0, COMMAND);
        let mut got: Vec<Payload> = vec![None; self.ids.len()];
        let mut heard = vec![false; self.ids.len()];
        let mut last_send = Instant::now();
        while got.iter().any(Option::is_none) {
            let wait = match deadline {
                Some(deadline) if Instant::now() >= deadline => break,
                Some(deadline) => until(deadline),
                None if started.elapsed() >= self.options.period_timeout => {
                    let missing =
                        self.ids.iter().zip(&got).filter(|(_, g)| g.is_none()).map(|(id, _)| id.clone()).collect();
                    let seconds = self.options.period_timeout.as_secs_f64();
                    return Err(LockstepError::Silent { period: k, round, topic, missing, seconds });
                }
                None => self.options.resend.saturating_sub(last_send.elapsed()),
            };
            match self.transport.wait(wait)? {
                Some(e) if e.period == k => {
                    let Some(i) = self.ids.iter().position(|id| *id == e.from) else { continue };
                    heard[i] = true;
                    if e.topic == topic && e.round == round {
                        got[i] = Some(e.payload);
                    }
                }
                Some(e) if e.topic == COMMAND && e.period < k => {
                    if let Some(i) = self.ids.iter().position(|id| *id == e.from)
                        && self.missed.remove(&(i, e.period))
                    {
                        self.note(i, EventKind::Late, e.period);
                    }
                }
                Some(_) => {}
                None if deadline.is_some() => {}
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
        Ok(got)
    }

    /// How many messages each agent awaits (Σ over senders), from the senders' counts, and
    /// the rest of each payload. The agents' messages are counted on the run's `bus` as they
    /// would be in-process (per sender, in messages and bytes), so that the run's message
    /// figures are those of an in-process run.
    /// An agent whose payload did not come (real time) sent nothing as far as the others know:
    /// its rest is `None`.
    fn tally(
        &self,
        payloads: &[Payload],
        topic: &'static str,
        bus: &mut dyn Transport,
    ) -> Result<(Vec<usize>, Vec<Payload>), LockstepError> {
        let n = self.ids.len();
        let mut awaited = vec![0; n];
        let mut rests = Vec::with_capacity(n);
        for (from, p) in self.ids.iter().zip(payloads) {
            let Some(p) = p else {
                rests.push(None);
                continue;
            };
            let (counts, rest) = decode_counts(p, n).ok_or(LockstepError::Malformed { period: self.period, topic })?;
            for ((a, c), to) in awaited.iter_mut().zip(counts).zip(&self.ids) {
                *a += c.messages;
                // One message of all the bytes, the others empty: the same counts per sender.
                for m in 0..c.messages {
                    let _ = bus.send(from, to, "", vec![0; if m == 0 { c.bytes } else { 0 }]);
                }
            }
            rests.push(Some(rest.to_vec()));
        }
        Ok((awaited, rests))
    }

    /// One period: sensors out, every command in (the agents make their exchange rounds among
    /// themselves).
    fn exchange(&mut self, sensors: &[Sensors], bus: &mut dyn Transport) -> Result<Vec<Action>, LockstepError> {
        let k = self.period;
        let t = sensors.first().map_or(0.0, |s| s.time);
        // Before the wait for the period's start: an action's time off the period's.
        self.take_timed(t)?;
        let start = self.period_start(t);
        let started = Instant::now();
        for (j, s) in sensors.iter().enumerate() {
            self.send_sensors(j, s)?;
        }
        let n = self.ids.len();
        let deadline = start.zip(self.period_wall).map(|(t, p)| t + p);
        let commands = self.gather(sensors, deadline)?;
        // Each command says first in how many phases, and how many exchange rounds, its agent
        // went on without some of the others' messages (real time); then what it sent each
        // agent in its rounds, counted on the bus before its decision's.
        let malformed = LockstepError::Malformed { period: k, topic: COMMAND };
        let (mut rounds_sent, mut decided) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for (i, c) in commands.iter().enumerate() {
            let Some(p) = c else {
                rounds_sent.push(None);
                decided.push(None);
                continue;
            };
            let (unheard, rest) = split_count(p).ok_or(malformed.clone())?;
            let (short_rounds, rest) = split_count(rest).ok_or(malformed.clone())?;
            let (_, decision) = decode_counts(rest, n).ok_or(malformed.clone())?;
            if unheard > 0 {
                self.note(i, EventKind::Unheard, k);
            }
            if short_rounds > 0 {
                self.note(i, EventKind::RoundMissed, k);
            }
            rounds_sent.push(Some(rest[..16 * n].to_vec()));
            decided.push(Some(decision.to_vec()));
        }
        self.tally(&rounds_sent, COMMAND, bus)?;
        let (awaited, actions) = self.tally(&decided, COMMAND, bus)?;
        let mut decoded = Vec::with_capacity(actions.len());
        for (i, a) in actions.iter().enumerate() {
            decoded.push(match a {
                Some(a) => decode_action(a).ok_or(LockstepError::Malformed { period: k, topic: COMMAND })?,
                None => {
                    self.note(i, EventKind::Missing, k);
                    self.missed.insert((i, k));
                    Action::Hold
                }
            });
        }
        let actions = decoded;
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

    /// In real time, the start on the wall clock of the period at simulated time `t` (s), once
    /// it has come (the plant waits for it); `None` in lockstep and for the first period, which
    /// is in lockstep so that every agent has answered once (its connections made, its logic
    /// warm) before the clock starts.
    fn period_start(&mut self, t: f64) -> Option<Instant> {
        let wall = self.period_wall?;
        if self.period == 0 {
            return None;
        }
        // The clock starts at the first period's end: the second period starts now.
        let t0 = *self.started.get_or_insert_with(|| {
            let now = Instant::now();
            now.checked_sub(wall.mul_f64(t / self.control_period)).unwrap_or(now)
        });
        let start = t0 + wall.mul_f64(t / self.control_period);
        let now = Instant::now();
        if now < start {
            std::thread::sleep(start - now);
        } else if now > start + wall
            && let Ok(mut log) = self.log.lock()
        {
            log.behind += 1;
        }
        Some(start)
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
        let mut sensors = self.agency.sensors(input);
        if self.period_wall.is_some() {
            // A restarted agent starts from the settings now: every period says them.
            let settings: Vec<f64> = input.observations.iter().map(|o| o.setting).collect();
            for s in &mut sensors {
                s.start_settings.clone_from(&settings);
            }
        }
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
    /// Real time: the others' messages that came after the phase they belonged to (dropped).
    pub late: u64,
    /// Real time: periods whose sensors it skipped, having fallen behind.
    pub skipped: u64,
    /// Runs it took part in (more than one: the plant restarted and began anew).
    pub runs: u64,
    /// Real time: periods in which it went on without some of the messages it awaited of the
    /// others (they did not come by the end of their phase).
    pub unheard: u64,
}

/// A message's place in the order of a period's phases: the exchange rounds 1..=R, then the
/// decision (round 0).
fn phase_order(period: u64, round: u16) -> (u64, u32) {
    (period, if round == 0 { u32::from(u16::MAX) + 1 } else { u32::from(round) })
}

/// An agent process's side of the protocol.
struct AgentSide<'a, L: Link> {
    transport: &'a mut NetTransport<L>,
    ids: &'a [String],
    options: LockstepOptions,
    /// Real time: a period's length on the wall clock.
    period_wall: Option<Duration>,
    /// Messages of the other agents not yet handed to the logic.
    held: Vec<Envelope>,
    /// The last period decided, and its command's payload.
    decided: Option<(u64, Vec<u8>)>,
    heard_plant: Instant,
    greeted: bool,
    log: AgentLog,
    /// Phases of the period under way whose awaited messages did not all come in time.
    short_phases: usize,
    /// Whose batch of an exchange round to wait for (agent order): every other agent, less, in
    /// real time, those whose batch of the last round did not come in time (a killed process,
    /// the other side of a cut), until one of theirs comes again.
    expected: Vec<bool>,
}

impl<L: Link> AgentSide<'_, L> {
    /// How long to wait next: the resend interval, or less to `deadline`; `None` once it is past.
    fn wait_until(&self, deadline: Option<Instant>) -> Option<Duration> {
        match deadline {
            Some(d) if Instant::now() >= d => None,
            Some(d) => Some(until(d).min(self.options.resend)),
            None => Some(self.options.resend),
        }
    }

    /// Wait (up to `deadline`, in steps of the resend interval) for the next message while
    /// collecting phase messages of `period`: another agent's is held, the plant's stop ends the
    /// run; in real time the plant's sensors of another period than `deciding` mean it has moved
    /// on. Whether to go on waiting (false: the deadline passed or the plant moved on).
    fn hold_next(&mut self, deadline: Option<Instant>, period: u64, deciding: u64) -> Result<bool, LockstepError> {
        let Some(wait) = self.wait_until(deadline) else { return Ok(false) };
        match self.transport.wait(wait)? {
            Some(e) if e.from != PLANT => self.held.push(e),
            Some(e) if e.topic == STOP => return Err(LockstepError::Stopped(period)),
            Some(e) if self.period_wall.is_some() && e.topic == SENSORS && e.period != deciding => {
                // The plant has moved on: what came is all there is.
                self.transport.unread(e);
                return Ok(false);
            }
            _ => {}
        }
        Ok(true)
    }

    /// The plant's next message of `topic` (or `stop`); the others' messages are held, a
    /// repeated period answered (lockstep). In real time `None` once `deadline` has passed or
    /// the plant has moved on to other sensors (left to be read next).
    fn await_plant(
        &mut self,
        topic: &str,
        period: Option<u64>,
        deadline: Option<Instant>,
    ) -> Result<Option<Envelope>, LockstepError> {
        loop {
            if self.period_wall.is_some() && self.heard_plant.elapsed() >= REHELLO {
                self.greeted = false;
            }
            if !self.greeted {
                self.transport.post(PLANT, HELLO, 0, 0, Vec::new())?;
            }
            let Some(wait) = self.wait_until(deadline) else { return Ok(None) };
            let Some(e) = self.transport.wait(wait)? else {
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
                return Ok(Some(e));
            }
            if e.topic == SENSORS {
                // Real time: sensors of another period than this one's (a resend of this one's
                // is answered by its command, once decided): the plant has moved on.
                if self.period_wall.is_some() && period.is_some_and(|k| e.period != k) {
                    self.transport.unread(e);
                    return Ok(None);
                }
                self.repeat(e.period)?;
            }
        }
    }

    /// Real time: the newest of the plant's sensors that have come (or its `stop`), those it
    /// passes over counted as skipped.
    fn newest(&mut self, mut latest: Envelope) -> Result<Envelope, LockstepError> {
        while let Some(e) = self.transport.wait(Duration::ZERO)? {
            if e.from != PLANT {
                self.held.push(e);
                continue;
            }
            self.heard_plant = Instant::now();
            if e.topic == STOP {
                return Ok(e);
            }
            if e.topic == SENSORS {
                self.log.skipped += 1;
                latest = e;
            }
        }
        Ok(latest)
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

    /// The `expected` messages of the others of period `period`, phase `round`, once all in; in
    /// real time those in by `deadline`, the held messages of earlier phases dropped as late.
    fn collect(
        &mut self,
        period: u64,
        round: u16,
        expected: usize,
        deadline: Option<Instant>,
    ) -> Result<Vec<Message>, LockstepError> {
        let started = Instant::now();
        // The period being decided: the inbox (phase 0) is the last period's.
        let deciding = if round == 0 { period + 1 } else { period };
        let of = |e: &Envelope| e.period == period && e.round == round;
        self.drop_late(period, round);
        while self.held.iter().filter(|e| of(e)).count() < expected {
            if deadline.is_none() && started.elapsed() >= self.options.period_timeout {
                let got = self.held.iter().filter(|e| of(e)).count();
                let seconds = self.options.period_timeout.as_secs_f64();
                return Err(LockstepError::Missing { period, round, got, expected, seconds });
            }
            if !self.hold_next(deadline, period, deciding)? {
                break;
            }
        }
        let (mine, rest): (Vec<Envelope>, Vec<Envelope>) = std::mem::take(&mut self.held).into_iter().partition(of);
        self.held = rest;
        if mine.len() < expected {
            self.short_phases += 1;
        }
        Ok(mine.into_iter().map(|e| self.transport.message(e)).collect())
    }

    /// Real time: drop (and count) the held messages of the phases before `round` of `period`;
    /// an agent whose batch came late is up and is waited for again (a slow one, not gone).
    fn drop_late(&mut self, period: u64, round: u16) {
        if self.period_wall.is_none() {
            return;
        }
        let now = phase_order(period, round);
        let (late, kept): (Vec<Envelope>, Vec<Envelope>) =
            std::mem::take(&mut self.held).into_iter().partition(|e| phase_order(e.period, e.round) < now);
        self.held = kept;
        self.log.late += late.len() as u64;
        for e in late.iter().filter(|e| e.topic == BATCH) {
            if let Some(i) = self.ids.iter().position(|id| *id == e.from) {
                self.expected[i] = true;
            }
        }
    }

    /// Every other agent's batch of exchange round `round` (phase) of period `period`, their
    /// messages in agent order of their senders; in real time those in by `deadline`, waiting
    /// only for the agents [`AgentSide::expected`]. Whether every other agent's came.
    fn collect_batches(
        &mut self,
        period: u64,
        round: u16,
        deadline: Option<Instant>,
    ) -> Result<(Vec<Message>, bool), LockstepError> {
        let started = Instant::now();
        let me = self.transport.address().to_string();
        let of = |e: &Envelope| e.topic == BATCH && e.period == period && e.round == round;
        self.drop_late(period, round);
        let index = |ids: &[String], e: &Envelope| ids.iter().position(|id| *id == e.from);
        loop {
            let mut got = vec![false; self.ids.len()];
            for e in self.held.iter().filter(|e| of(e)) {
                if let Some(i) = index(self.ids, e) {
                    (got[i], self.expected[i]) = (true, true);
                }
            }
            let waiting = (0..self.ids.len()).filter(|&i| self.ids[i] != me && self.expected[i] && !got[i]).count();
            if waiting == 0 {
                break;
            }
            if deadline.is_none() && started.elapsed() >= self.options.period_timeout {
                let (got, expected) = (got.iter().filter(|g| **g).count(), self.ids.len() - 1);
                let seconds = self.options.period_timeout.as_secs_f64();
                return Err(LockstepError::Missing { period, round, got, expected, seconds });
            }
            if !self.hold_next(deadline, period, period)? {
                break;
            }
        }
        let (mut mine, rest): (Vec<Envelope>, Vec<Envelope>) = std::mem::take(&mut self.held).into_iter().partition(of);
        self.held = rest;
        mine.sort_by_key(|e| index(self.ids, e));
        mine.dedup_by(|a, b| a.from == b.from);
        let mut heard = vec![false; self.ids.len()];
        let mut messages = Vec::new();
        for e in mine {
            let Some(i) = index(self.ids, &e) else { continue };
            let batch = decode_batch(&e.payload).ok_or(LockstepError::Malformed { period, topic: BATCH })?;
            heard[i] = true;
            for m in batch.into_iter().filter(|m| m.to == me) {
                let (to, topic, payload) = (me.clone(), m.topic, m.payload);
                messages.push(self.transport.message(Envelope { to, topic, payload, ..e.clone() }));
            }
        }
        for (i, id) in self.ids.iter().enumerate() {
            self.expected[i] = *id != me && heard[i];
        }
        let complete = self.ids.iter().zip(&heard).all(|(id, h)| *h || *id == me);
        if !complete {
            self.short_phases += 1;
        }
        Ok((messages, complete))
    }

    /// Send `outgoing` of exchange round `round` (phase) of period `period` as one batch to
    /// every agent (empty if it has nothing for anyone); what went to each agent.
    fn send_batches(&mut self, outgoing: Vec<Outgoing>, period: u64, round: u16) -> Vec<Count> {
        let me = self.transport.address().to_string();
        let mut batch = Vec::with_capacity(outgoing.len());
        let mut counts = vec![Count::default(); self.ids.len()];
        for m in outgoing {
            // Only to the other agents: anything else would never be awaited.
            let Some(j) = self.ids.iter().position(|id| *id == m.to && *id != me) else { continue };
            counts[j].messages += 1;
            counts[j].bytes += m.topic.len() + m.payload.len();
            batch.push(m);
        }
        if self.transport.post(AGENTS, BATCH, period, round, encode_batch(&batch)).is_err() {
            return vec![Count::default(); self.ids.len()];
        }
        self.log.messages += batch.len() as u64;
        counts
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

/// A logic afresh, for a new run of a restarted plant (real time); `None` if it cannot be made.
pub type Renew<'a> = dyn FnMut() -> Option<Box<dyn AgentLogic>> + 'a;

/// The agent's side: run `logic` on `transport` (its own address) until the plant says stop;
/// `ids` are every agent's, in agent order. In real time a new run of the plant (its periods
/// gone back) starts with a logic from `renew`.
pub fn serve<L: Link>(
    mut logic: Box<dyn AgentLogic>,
    renew: &mut Renew,
    transport: &mut NetTransport<L>,
    ids: &[String],
    options: LockstepOptions,
) -> Result<AgentLog, LockstepError> {
    let rounds = u16::try_from(logic.rounds())
        .ok()
        .filter(|&r| r < u16::MAX)
        .ok_or(LockstepError::TooManyRounds(logic.rounds()))?;
    let period_wall = options.clock.period_wall(transport.control_period());
    // On an agents' network of its own, its routes to the others first: a message sent before
    // them would be lost, and the first period waits for every one.
    let me = transport.address().to_string();
    let others: Vec<String> = ids.iter().filter(|id| **id != me).cloned().collect();
    if !transport.reach(&others, options.period_timeout)? {
        return Err(LockstepError::Unreached { seconds: options.period_timeout.as_secs_f64() });
    }
    let mut side = AgentSide {
        transport,
        ids,
        options,
        period_wall,
        held: Vec::new(),
        decided: None,
        heard_plant: Instant::now(),
        greeted: false,
        log: AgentLog { runs: 1, ..AgentLog::default() },
        short_phases: 0,
        expected: vec![true; ids.len()],
    };
    // Real time: a logic made afresh while the plant is silent, ready for a new run of it.
    let (mut spare, mut prepared) = (None, false);
    loop {
        let deadline = (period_wall.is_some() && !prepared).then(|| side.heard_plant + REHELLO);
        let Some(mut e) = side.await_plant(SENSORS, None, deadline)? else {
            if !prepared && side.heard_plant.elapsed() >= REHELLO {
                (spare, prepared) = (renew(), true);
            }
            continue;
        };
        if period_wall.is_some() && e.topic != STOP {
            e = side.newest(e)?;
        }
        if e.topic == STOP {
            return Ok(side.log);
        }
        let k = e.period;
        prepared = false;
        // Real time: periods gone back are a new run (a restarted plant); the same period again is
        // a resend, answered as in lockstep.
        if period_wall.is_some() && side.decided.as_ref().is_some_and(|(d, _)| k < *d) {
            logic = spare.take().or_else(&mut *renew).ok_or(LockstepError::NewRun(k))?;
            // What is held of the old run is of later periods; the new run's first messages
            // (of agents quicker to start it) stay.
            side.decided = None;
            side.expected = vec![true; ids.len()];
            side.held.retain(|e| e.period <= k);
            side.log.runs += 1;
        } else if side.repeat(k)? {
            continue;
        }
        let malformed = LockstepError::Malformed { period: k, topic: SENSORS };
        let (awaited, rest) = split_count(&e.payload).ok_or(malformed.clone())?;
        let sensors = decode_sensors(rest).ok_or(malformed)?;
        // The first period is in lockstep (the plant's clock starts at its end); in real time
        // each phase's wait ends at its share of the period.
        let arrived = Instant::now();
        let deadline =
            |phase: u16| period_wall.filter(|_| k > 0).map(|p| arrived + p.mul_f64(phase_share(phase, rounds)));
        // A logic that joins a real-time run late was not there for the last period's messages.
        let awaited = if period_wall.is_some() && side.decided.is_none() { 0 } else { awaited };
        side.short_phases = 0;
        let inbox = match k.checked_sub(1) {
            Some(last) => side.collect(last, 0, awaited, deadline(0))?,
            None => Vec::new(),
        };
        side.transport.set_phase(k, 0);
        logic.observe(&sensors, &inbox);
        // The exchange rounds among the agents: each round's batch from every other agent (no
        // barrier through the plant); what was sent counted for the plant's bus.
        let mut sent = vec![Count::default(); ids.len()];
        let mut short_rounds = 0;
        for r in 0..rounds {
            let outgoing = logic.propose(usize::from(r));
            for (total, c) in sent.iter_mut().zip(side.send_batches(outgoing, k, r + 1)) {
                (total.messages, total.bytes) = (total.messages + c.messages, total.bytes + c.bytes);
            }
            let (inbox, complete) = side.collect_batches(k, r + 1, deadline(r + 1))?;
            short_rounds += usize::from(!complete);
            logic.receive(usize::from(r), &inbox);
        }
        let decision = logic.decide();
        let counts = side.send(decision.outgoing, k, 0);
        let counted = encode_counts(&sent, &encode_counts(&counts, &encode_action(decision.action)));
        let command = with_count(side.short_phases, &with_count(short_rounds, &counted));
        if side.short_phases > 0 {
            side.log.unheard += 1;
        }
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
        let message =
            |to: &str, topic: &str, payload: Vec<u8>| Outgoing { to: to.into(), topic: topic.into(), payload };
        let batch = vec![message("valve1", "plan", vec![1, 2, 3]), message("pump2", "proposal", Vec::new())];
        assert_eq!(decode_batch(&encode_batch(&batch)), Some(batch.clone()));
        assert_eq!(decode_batch(&encode_batch(&[])), Some(Vec::new()));
        let bytes = encode_batch(&batch);
        assert_eq!(decode_batch(&bytes[..bytes.len() - 1]), None, "short");
    }
}
