//! The clock of an extended-period run, as EPANET 2.2 keeps it (`hydraul.c`: `inithyd`,
//! `timestep`, `nexthyd`; `input1.c`: `adjustdata`).
//!
//! Times are whole seconds, as in EPANET. From t = 0 the run solves at one hydraulic time after
//! another until it has solved at a time t ≥ duration. The step from t is the least of
//! - the hydraulic time step Δt_h,
//! - the time to the next pattern period, (⌊(t + t_ps)/Δt_p⌋ + 1) Δt_p − t (EPANET's formula:
//!   it counts the pattern start t_ps in the period but not in the subtraction, so with a
//!   pattern start that is not a multiple of Δt_p the step does not stop where the period turns;
//!   kept, to give EPANET's times),
//! - the time to the next reporting time (reporting times are Δt_r, 2 Δt_r, … from the start,
//!   whatever the report start),
//! - the time until a tank fills or empties ([`super::storage`]),
//! - the time until a simple control acts ([`super::control`]).
//!
//! The step is not cut at the duration: with a duration that is no multiple of the step, the last
//! time lies past it, as in EPANET.

/// Seconds in a day, for clock times.
pub const SECONDS_PER_DAY: u64 = 86_400;

/// The time options of a run (EPANET's `[TIMES]`), all in seconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Times {
    /// Duration of the run; 0 is a single steady solve.
    pub duration: u64,
    /// Hydraulic time step Δt_h.
    pub hydraulic_step: u64,
    /// Pattern time step Δt_p.
    pub pattern_step: u64,
    /// Pattern start t_ps: the run begins this far into every pattern.
    pub pattern_start: u64,
    /// Reporting time step Δt_r.
    pub report_step: u64,
    /// Reporting start (kept for the writer; it does not move the hydraulic times).
    pub report_start: u64,
    /// Clock time of day at t = 0 (s after midnight), for `AT CLOCKTIME` controls.
    pub start_clock_time: u64,
}

impl Default for Times {
    /// EPANET's defaults: duration 0, every step 1 h, starts at 0.
    fn default() -> Self {
        Times {
            duration: 0,
            hydraulic_step: 3600,
            pattern_step: 3600,
            pattern_start: 0,
            report_step: 3600,
            report_start: 0,
            start_clock_time: 0,
        }
    }
}

impl Times {
    /// The times EPANET runs with after `adjustdata`: a pattern step of 0 becomes 1 h, a report
    /// step of 0 the pattern step, a hydraulic step of 0 one hour, and the hydraulic step is at
    /// most the pattern and the report step; a report start past the duration becomes 0; the
    /// start clock time is taken within the day.
    pub fn adjusted(self) -> Times {
        let pattern_step = if self.pattern_step == 0 { 3600 } else { self.pattern_step };
        let report_step = if self.report_step == 0 { pattern_step } else { self.report_step };
        let hydraulic_step = if self.hydraulic_step == 0 { 3600 } else { self.hydraulic_step };
        Times {
            pattern_step,
            report_step,
            hydraulic_step: hydraulic_step.min(pattern_step).min(report_step),
            report_start: if self.report_start > self.duration { 0 } else { self.report_start },
            start_clock_time: self.start_clock_time % SECONDS_PER_DAY,
            ..self
        }
    }
}

/// Where a run stands in time: the present hydraulic time and the next reporting time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Clock {
    times: Times,
    now: u64,
    next_report: u64,
}

impl Clock {
    /// A clock at t = 0 for `times`, which it takes [`Times::adjusted`].
    pub fn new(times: Times) -> Self {
        let times = times.adjusted();
        Clock { times, now: 0, next_report: times.report_step }
    }

    pub fn times(&self) -> &Times {
        &self.times
    }

    /// The present hydraulic time t (s from the start).
    pub fn now(&self) -> u64 {
        self.now
    }

    /// Whether the run has reached its duration: no step follows the solve at this time.
    pub fn at_end(&self) -> bool {
        self.now >= self.times.duration
    }

    /// The pattern period p = ⌊(t + t_ps) / Δt_p⌋ at the present time.
    pub fn pattern_period(&self) -> u64 {
        self.now.saturating_add(self.times.pattern_start) / self.times.pattern_step
    }

    /// The clock time of day (s after midnight) at the present time.
    pub fn clock_time(&self) -> u64 {
        (self.now % SECONDS_PER_DAY + self.times.start_clock_time) % SECONDS_PER_DAY
    }

    /// The step before tanks and controls are looked at: the hydraulic step, cut at the next
    /// pattern period and the next reporting time (see the module docs).
    pub fn regular_step(&self) -> u64 {
        let mut step = self.times.hydraulic_step;
        let next_period = self.pattern_period().saturating_add(1).saturating_mul(self.times.pattern_step);
        let to_pattern = next_period.saturating_sub(self.now);
        let to_report = self.next_report.saturating_sub(self.now);
        for t in [to_pattern, to_report] {
            if t > 0 && t < step {
                step = t;
            }
        }
        step
    }

    /// Move on by `step` seconds (and the reporting time with it, once reached).
    pub fn advance(&mut self, step: u64) {
        self.now = self.now.saturating_add(step);
        if self.now >= self.next_report {
            self.next_report = self.next_report.saturating_add(self.times.report_step);
        }
    }
}

/// Cut `step` to `t` where `t` is a shorter positive time (EPANET's "0 < t < step").
pub(crate) fn shorten(step: &mut u64, t: Option<u64>) {
    if let Some(t) = t.filter(|&t| t > 0 && t < *step) {
        *step = t;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn times(duration: u64, hydraulic: u64, pattern: u64, report: u64) -> Times {
        Times { duration, hydraulic_step: hydraulic, pattern_step: pattern, report_step: report, ..Times::default() }
    }

    /// The hydraulic times a run with no tanks and no controls visits.
    fn visited(t: Times) -> Vec<u64> {
        let mut clock = Clock::new(t);
        let mut out = vec![clock.now()];
        while !clock.at_end() {
            let step = clock.regular_step();
            clock.advance(step);
            out.push(clock.now());
        }
        out
    }

    #[test]
    fn adjusted_applies_epanet_rules() {
        let t = Times {
            hydraulic_step: 7200,
            pattern_step: 0,
            report_step: 0,
            report_start: 99,
            duration: 50,
            start_clock_time: 90_000,
            ..Times::default()
        }
        .adjusted();
        assert_eq!((t.pattern_step, t.report_step, t.hydraulic_step, t.report_start), (3600, 3600, 3600, 0));
        assert_eq!(t.start_clock_time, 3600);
        let t = times(86_400, 3600, 1800, 900).adjusted();
        assert_eq!(t.hydraulic_step, 900);
    }

    #[test]
    fn steps_stop_at_pattern_periods_and_report_times() {
        // Δt_h = 1 h but a 45-min pattern step: hydraulic times at each pattern change too.
        assert_eq!(visited(times(7200, 3600, 2700, 3600)), vec![0, 2700, 3600, 5400, 7200]);
        // Report every 40 min, pattern every 1 h, hydraulic step 30 min: a stop at 40 min.
        assert_eq!(visited(times(3600, 1800, 3600, 2400)), vec![0, 1800, 2400, 3600]);
    }

    #[test]
    fn the_last_step_is_not_cut_at_the_duration() {
        assert_eq!(visited(times(5400, 3600, 3600, 3600)), vec![0, 3600, 7200]);
        assert_eq!(visited(times(0, 3600, 3600, 3600)), vec![0]);
    }

    #[test]
    fn pattern_start_shifts_the_period_as_epanet_does() {
        let mut clock = Clock::new(Times { duration: 7200, pattern_start: 1800, ..Times::default() });
        assert_eq!(clock.pattern_period(), 0);
        // EPANET's step formula ignores the start in the subtraction: a full hour.
        assert_eq!(clock.regular_step(), 3600);
        clock.advance(3600);
        assert_eq!(clock.pattern_period(), 1);
        let clock = Clock::new(Times { pattern_start: 3600, ..Times::default() });
        assert_eq!(clock.pattern_period(), 1);
    }

    #[test]
    fn clock_time_wraps_at_midnight() {
        let mut clock = Clock::new(Times { duration: 86_400, start_clock_time: 23 * 3600, ..Times::default() });
        clock.advance(3600);
        assert_eq!(clock.clock_time(), 0);
        clock.advance(1800);
        assert_eq!(clock.clock_time(), 1800);
    }

    #[test]
    fn shorten_takes_only_shorter_positive_times() {
        let mut step = 3600;
        shorten(&mut step, Some(0));
        shorten(&mut step, None);
        shorten(&mut step, Some(4000));
        assert_eq!(step, 3600);
        shorten(&mut step, Some(1234));
        assert_eq!(step, 1234);
    }
}
