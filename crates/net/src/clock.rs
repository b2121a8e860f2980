//! The plant's clock: lockstep, or real time at a speed (docs/net.md), and what the real-time
//! clock records of the agents' timeliness.
//!
//! In real time, period k of length T_c (s) starts on the wall clock at
//!
//! t_k = t₀ + k · T_c / X
//!
//! (X the speed: X times faster than real time; t₀ the first period's start). An agent's command
//! of period k counts when it reaches the plant before t_{k+1}; one that comes after is *late*
//! and dropped, and a period without its agent's command in time is *missing* for that agent,
//! which keeps its last command ([`agents::Action::Hold`]).

use std::time::{Duration, Instant};

use serde::Serialize;

/// How the plant's control periods follow time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Clock {
    /// A period ends when every command of it has arrived (deterministic; for studies).
    #[default]
    Lockstep,
    /// Periods follow the wall clock, `speed` times faster than real time.
    RealTime { speed: f64 },
}

impl Clock {
    /// The wall-clock length of a control period of `control_period` seconds; `None` in
    /// lockstep.
    pub fn period_wall(&self, control_period: f64) -> Option<Duration> {
        match *self {
            Clock::Lockstep => None,
            Clock::RealTime { speed } => Some(Duration::from_secs_f64(control_period / speed)),
        }
    }
}

/// What happened to an agent over a run of consecutive periods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// Its command of the periods did not reach the plant in time: it kept its last command.
    Missing,
    /// Its commands of the periods came after their period had ended (dropped).
    Late,
    /// Its report of an exchange round did not reach the plant by the round's end: the others
    /// did not wait for its proposals of the round.
    RoundMissed,
    /// The agent went on without some of the others' messages it awaited in the period: they
    /// did not reach it by the end of their phase (a cut of the agents' network, a delay).
    Unheard,
}

/// An agent's consecutive periods of one [`EventKind`]: from the start of the first period
/// (s, simulated time) to the end of the last.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NetEvent {
    pub agent: String,
    pub kind: EventKind,
    pub from_s: f64,
    pub to_s: f64,
    pub periods: u64,
    #[serde(skip)]
    last_period: u64,
}

/// The timeliness of every agent's commands over a run (real time): counts per agent (agent
/// order) and the events, in the order they began.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Timeliness {
    pub agents: Vec<String>,
    /// Commands that came after their period (dropped), per agent.
    pub late: Vec<u64>,
    /// Periods without the agent's command in time, per agent.
    pub missing: Vec<u64>,
    /// Periods with an exchange round the agent missed, per agent.
    pub rounds_missed: Vec<u64>,
    /// Periods in which the agent went on without some of the others' messages, per agent.
    pub unheard: Vec<u64>,
    pub events: Vec<NetEvent>,
}

impl Timeliness {
    pub fn new(agents: &[String]) -> Self {
        let n = agents.len();
        Timeliness {
            agents: agents.to_vec(),
            late: vec![0; n],
            missing: vec![0; n],
            rounds_missed: vec![0; n],
            unheard: vec![0; n],
            events: Vec::new(),
        }
    }

    /// Agent `i`'s `kind` in period `period` (periods of `control_period` s): counted, and
    /// joined to its event of the period before, if any.
    pub fn note(&mut self, i: usize, kind: EventKind, period: u64, control_period: f64) {
        let Some(agent) = self.agents.get(i) else { return };
        match kind {
            EventKind::Late => self.late[i] += 1,
            EventKind::Missing => self.missing[i] += 1,
            EventKind::RoundMissed => self.rounds_missed[i] += 1,
            EventKind::Unheard => self.unheard[i] += 1,
        }
        let to_s = (period + 1) as f64 * control_period;
        let open = self
            .events
            .iter_mut()
            .rev()
            .find(|e| e.agent == *agent && e.kind == kind)
            .filter(|e| e.last_period + 1 == period);
        match open {
            Some(e) => {
                (e.last_period, e.to_s) = (period, to_s);
                e.periods += 1;
            }
            None => self.events.push(NetEvent {
                agent: agent.clone(),
                kind,
                from_s: period as f64 * control_period,
                to_s,
                periods: 1,
                last_period: period,
            }),
        }
    }

    /// Whether any command was late or missing.
    pub fn is_clean(&self) -> bool {
        self.events.is_empty()
    }
}

/// How long until `deadline` (zero once past).
pub fn until(deadline: Instant) -> Duration {
    deadline.saturating_duration_since(Instant::now())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consecutive_periods_make_one_event_and_a_gap_another() {
        let mut t = Timeliness::new(&["pump1".into(), "valve1".into()]);
        for k in [4, 5, 6, 9] {
            t.note(1, EventKind::Missing, k, 0.5);
        }
        t.note(1, EventKind::Late, 5, 0.5);
        t.note(0, EventKind::Missing, 5, 0.5);
        assert_eq!((t.missing.clone(), t.late.clone()), (vec![1, 4], vec![0, 1]));
        let spans: Vec<_> = t.events.iter().map(|e| (e.agent.as_str(), e.kind, e.from_s, e.to_s, e.periods)).collect();
        assert_eq!(
            spans,
            [
                ("valve1", EventKind::Missing, 2.0, 3.5, 3),
                ("valve1", EventKind::Missing, 4.5, 5.0, 1),
                ("valve1", EventKind::Late, 2.5, 3.0, 1),
                ("pump1", EventKind::Missing, 2.5, 3.0, 1),
            ]
        );
        assert!(!t.is_clean());
        assert_eq!(Clock::RealTime { speed: 10.0 }.period_wall(0.5), Some(Duration::from_millis(50)));
        assert_eq!(Clock::Lockstep.period_wall(0.5), None);
    }
}
