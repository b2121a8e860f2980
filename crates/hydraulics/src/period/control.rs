//! Simple controls (EPANET's `[CONTROLS]`), with EPANET 2.2's semantics (`hydraul.c`:
//! `controls`, `controltimestep`; `hydsolver.c`: `pswitch`).
//!
//! `LINK id OPEN|CLOSED|value IF NODE id ABOVE|BELOW value`, `… AT TIME t`,
//! `… AT CLOCKTIME t`. A node condition compares a tank's **level** (m above the tank's
//! elevation), or a junction's **pressure** (bar). When and how each acts:
//! - a tank level or a time is checked at the start of every hydraulic time, before the solve;
//!   a tank counts as having reached its level when its volume is within one second of net
//!   inflow of the volume at that level; a time control acts at exactly its time, a clock-time
//!   control whenever the clock shows its time of day;
//! - a junction pressure is checked after each converged solve, with EPANET's head tolerance;
//!   when it changes a link, the solve is repeated with the new status;
//! - the time step is cut to the time at which a tank reaches a control level (at its present
//!   net inflow) or a time control falls due, where that control would change its link.
//!
//! A control's action on the link, as EPANET takes it: `OPEN`/`CLOSED` set the status (a pump's
//! speed to 1/0; a valve loses its setting, fixed open/closed); a value on a pump is its speed
//! (0 closes it), on a pipe it opens (> 0) or closes (0) it, on a valve it is the valve's setting
//! (PRV/PSV/PBV pressure in bar, FCV flow in m³/h, TCV loss coefficient) and makes it active.

use super::storage::{NO_FLOW, StoredTank};
use super::times::SECONDS_PER_DAY;
use crate::units::{BAR_PER_METRE, SECONDS_PER_HOUR};

/// What a control does to its link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlAction {
    Open,
    Closed,
    /// A pump's relative speed, a pipe's open (> 0) / closed (0), a valve's setting (in
    /// fluidmas's units: bar for PRV/PSV/PBV, m³/h for FCV, the loss coefficient for TCV).
    Setting(f64),
}

/// When a control acts.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlCondition {
    /// A tank's level (m above its elevation) or a junction's pressure (bar) at or above `value`.
    NodeAbove { node: String, value: f64 },
    /// … at or below `value`.
    NodeBelow { node: String, value: f64 },
    /// At `t` s after the start of the run.
    AtTime(u64),
    /// Whenever the clock shows `t` s after midnight (0 ≤ t < 86 400).
    AtClockTime(u64),
}

/// One simple control: `LINK link action IF/AT condition`.
#[derive(Debug, Clone, PartialEq)]
pub struct Control {
    /// Id of the controlled link (not a check valve: EPANET refuses those).
    pub link: String,
    pub action: ControlAction,
    pub condition: ControlCondition,
    /// EPANET's trailing `DISABLED` makes this false: the control is kept and never acts.
    pub enabled: bool,
}

/// A link's status as controls set it: EPANET's status apart from what the solver decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkMode {
    Open,
    Closed,
    /// A control valve working to its setting.
    Active,
}

/// A link's status and setting as patterns and controls leave them (EPANET's `LinkStatus` and
/// `LinkSetting`): `setting` is a pump's speed or a valve's setting, `None` for a pipe and for a
/// valve with a fixed status (EPANET's MISSING).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkCommand {
    pub mode: LinkMode,
    pub setting: Option<f64>,
}

/// What a control is applied to, which decides how its action reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ControlledKind {
    Pipe,
    Pump,
    Valve,
}

impl ControlledKind {
    /// The status and setting that `action` gives a link of this kind.
    pub(crate) fn command(self, action: ControlAction) -> LinkCommand {
        let (mode, setting) = match (self, action) {
            (ControlledKind::Pump, ControlAction::Open) => (LinkMode::Open, Some(1.0)),
            (ControlledKind::Pump, ControlAction::Closed) => (LinkMode::Closed, Some(0.0)),
            (_, ControlAction::Open) => (LinkMode::Open, None),
            (_, ControlAction::Closed) => (LinkMode::Closed, None),
            (ControlledKind::Pump, ControlAction::Setting(n)) => {
                (if n > 0.0 { LinkMode::Open } else { LinkMode::Closed }, Some(n))
            }
            (ControlledKind::Pipe, ControlAction::Setting(v)) => {
                (if v > 0.0 { LinkMode::Open } else { LinkMode::Closed }, None)
            }
            (ControlledKind::Valve, ControlAction::Setting(s)) => (LinkMode::Active, Some(s)),
        };
        LinkCommand { mode, setting }
    }
}

/// EPANET's head tolerance for junction-pressure controls, 0.0005 ft, in bar.
const PRESSURE_TOLERANCE: f64 = 0.0005 * 0.3048 * BAR_PER_METRE;

/// When a resolved control acts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Trigger {
    /// Tank `tank` (index into the run's tanks) at or past `volume` (m³), the volume at the
    /// control level `level` (m).
    Level {
        tank: usize,
        level: f64,
        volume: f64,
        above: bool,
    },
    /// Node `node`'s head at or past `head` (bar): the control pressure plus ρ g z.
    Pressure {
        node: usize,
        head: f64,
        above: bool,
    },
    Time(u64),
    ClockTime(u64),
}

/// A control resolved against a network: indices for ids, the action as a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rule {
    pub link: usize,
    pub kind: ControlledKind,
    pub target: LinkCommand,
    pub trigger: Trigger,
}

impl Rule {
    /// Whether a tank-level or time control falls due at time `now` (clock `clock_time`), before
    /// the solve (EPANET's `controls`).
    pub(crate) fn due(&self, now: u64, clock_time: u64, tanks: &[StoredTank]) -> bool {
        match self.trigger {
            Trigger::Level { tank, volume, above, .. } => {
                let t = &tanks[tank];
                let one_second = t.net_inflow.abs() / SECONDS_PER_HOUR;
                if above { t.volume >= volume - one_second } else { t.volume <= volume + one_second }
            }
            Trigger::Time(t) => t == now,
            Trigger::ClockTime(t) => t == clock_time,
            Trigger::Pressure { .. } => false,
        }
    }

    /// Apply a due control to `current` (the link closed by the last solve or not): true where
    /// it changes the link's status or setting (EPANET's `controls`).
    pub(crate) fn act(&self, current: &mut LinkCommand, closed_now: bool) -> bool {
        let before = if closed_now { LinkMode::Closed } else { LinkMode::Open };
        let setting = if self.kind == ControlledKind::Pipe { current.setting } else { self.target.setting };
        if before != self.target.mode || current.setting != setting {
            *current = LinkCommand { mode: self.target.mode, setting };
            true
        } else {
            false
        }
    }

    /// After a converged solve with node heads `heads` (bar): apply a junction-pressure control
    /// whose condition holds; true where it changes the link (EPANET's `pswitch`).
    pub(crate) fn switch_on_pressure(&self, heads: &[f64], current: &mut LinkCommand) -> bool {
        let Trigger::Pressure { node, head, above } = self.trigger else { return false };
        let holds =
            if above { heads[node] >= head - PRESSURE_TOLERANCE } else { heads[node] <= head + PRESSURE_TOLERANCE };
        let changes = match self.kind {
            ControlledKind::Pipe => current.mode != self.target.mode,
            ControlledKind::Pump => current.setting != self.target.setting,
            ControlledKind::Valve => {
                current.setting != self.target.setting
                    || (current.setting.is_none() && current.mode != self.target.mode)
            }
        };
        if holds && changes {
            current.mode = self.target.mode;
            if self.kind != ControlledKind::Pipe {
                current.setting = self.target.setting;
            }
        }
        holds && changes
    }

    /// The time (s) until this control falls due, where it would change `current` (EPANET's
    /// `controltimestep`): a tank at its present net inflow reaching the control level, or the
    /// control's time coming. `None` where it does not act within reach.
    pub(crate) fn time_to_act(
        &self,
        now: u64,
        clock_time: u64,
        tanks: &[StoredTank],
        current: &LinkCommand,
    ) -> Option<u64> {
        let t = match self.trigger {
            Trigger::Level { tank, level, volume, above } => {
                let t = &tanks[tank];
                let q = t.net_inflow;
                let y = t.level();
                let heading = (above && y < level && q > NO_FLOW) || (!above && y > level && q < -NO_FLOW);
                heading.then(|| ((volume - t.volume) / (q / SECONDS_PER_HOUR)).round() as u64)?
            }
            Trigger::Time(t) => t.checked_sub(now).filter(|&d| d > 0)?,
            Trigger::ClockTime(t) => {
                if t >= clock_time {
                    t - clock_time
                } else {
                    SECONDS_PER_DAY - clock_time + t
                }
            }
            Trigger::Pressure { .. } => return None,
        };
        let changes = (self.kind != ControlledKind::Pipe && current.setting != self.target.setting)
            || current.mode != self.target.mode;
        changes.then_some(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::period::storage::tests::{AREA, stored};

    /// The test tank of `tank` (A = 78.54 m², levels 1 … 6 m) at `level` with `net_inflow`.
    fn tank(level: f64, net_inflow: f64) -> StoredTank {
        stored(level, net_inflow)
    }

    fn close_above_5() -> Rule {
        Rule {
            link: 0,
            kind: ControlledKind::Pipe,
            target: ControlledKind::Pipe.command(ControlAction::Closed),
            trigger: Trigger::Level { tank: 0, level: 5.0, volume: 5.0 * AREA, above: true },
        }
    }

    const OPEN: LinkCommand = LinkCommand { mode: LinkMode::Open, setting: None };

    #[test]
    fn actions_read_as_epanet_reads_them() {
        let c = ControlledKind::Pump.command(ControlAction::Setting(0.0));
        assert_eq!(c, LinkCommand { mode: LinkMode::Closed, setting: Some(0.0) });
        assert_eq!(ControlledKind::Pump.command(ControlAction::Open).setting, Some(1.0));
        let v = ControlledKind::Valve.command(ControlAction::Setting(2.5));
        assert_eq!(v, LinkCommand { mode: LinkMode::Active, setting: Some(2.5) });
        assert_eq!(ControlledKind::Valve.command(ControlAction::Closed).setting, None);
        assert_eq!(ControlledKind::Pipe.command(ControlAction::Setting(1.0)).mode, LinkMode::Open);
    }

    #[test]
    fn level_control_steps_to_the_crossing() {
        // 78.54 m² at level 4 m, filling at 360 m³/h = 0.1 m³/s: 78.54 m³ to go → 785 s.
        let tanks = [tank(4.0, 360.0)];
        assert_eq!(close_above_5().time_to_act(0, 0, &tanks, &OPEN), Some(785));
        // Draining, or already closed: nothing to wait for.
        assert_eq!(close_above_5().time_to_act(0, 0, &[tank(4.0, -360.0)], &OPEN), None);
        let closed = LinkCommand { mode: LinkMode::Closed, setting: None };
        assert_eq!(close_above_5().time_to_act(0, 0, &tanks, &closed), None);
    }

    #[test]
    fn level_control_is_due_within_one_second_of_inflow() {
        let rule = close_above_5();
        assert!(!rule.due(0, 0, &[tank(4.99, 360.0)])); // 0.79 m³ short, 0.1 m³ per second
        assert!(rule.due(0, 0, &[tank(4.9995, 360.0)])); // 0.04 m³ short
        assert!(rule.due(0, 0, &[tank(5.2, 0.0)]));
        let mut link = OPEN;
        assert!(rule.act(&mut link, false));
        assert_eq!(link.mode, LinkMode::Closed);
        assert!(!rule.act(&mut link, true));
    }

    #[test]
    fn time_and_clock_time_controls() {
        let at = |trigger| Rule { trigger, ..close_above_5() };
        assert_eq!(at(Trigger::Time(7200)).time_to_act(3600, 0, &[], &OPEN), Some(3600));
        assert_eq!(at(Trigger::Time(3600)).time_to_act(3600, 0, &[], &OPEN), None);
        assert!(at(Trigger::Time(3600)).due(3600, 0, &[]));
        // 06:00 at a clock of 22:00 → 8 h.
        assert_eq!(at(Trigger::ClockTime(6 * 3600)).time_to_act(0, 22 * 3600, &[], &OPEN), Some(8 * 3600));
        assert!(at(Trigger::ClockTime(6 * 3600)).due(123, 6 * 3600, &[]));
    }

    #[test]
    fn pressure_control_switches_after_a_solve() {
        let rule = Rule {
            link: 0,
            kind: ControlledKind::Pump,
            target: ControlledKind::Pump.command(ControlAction::Closed),
            trigger: Trigger::Pressure { node: 1, head: 5.0, above: true },
        };
        let mut pump = LinkCommand { mode: LinkMode::Open, setting: Some(1.0) };
        assert!(!rule.switch_on_pressure(&[0.0, 4.9], &mut pump));
        assert!(rule.switch_on_pressure(&[0.0, 5.0 - 1e-6], &mut pump));
        assert_eq!(pump, LinkCommand { mode: LinkMode::Closed, setting: Some(0.0) });
        assert!(!rule.switch_on_pressure(&[0.0, 6.0], &mut pump));
    }
}
