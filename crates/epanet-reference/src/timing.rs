//! Wall-clock timing of repeated runs, the same for EPANET and for fluidmas in one benchmark.

use std::time::{Duration, Instant};

/// How a repeated steady solve starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// From the solver's initial flows every time (EPANET: `EN_initH` with `EN_INITFLOW`).
    Cold,
    /// From the previous solution (EPANET: `EN_initH` with `EN_NOSAVE`, which keeps the flows).
    Warm,
}

/// The times of `repeats` runs of one piece of work, and the Newton trials it took.
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// How many runs were timed.
    pub repeats: usize,
    /// The fastest run.
    pub best: Duration,
    /// The median run.
    pub median: Duration,
    /// The mean over all runs.
    pub mean: Duration,
    /// Newton trials (linear solves) of the last run: of its one solve, or of all the solves of
    /// an extended-period run together.
    pub trials: usize,
}

impl Timing {
    /// Times `repeats` (at least one) calls of `work`, each returning its Newton trials,
    /// stopping at its first error.
    pub fn measure<E>(repeats: usize, mut work: impl FnMut() -> Result<usize, E>) -> Result<Timing, E> {
        let repeats = repeats.max(1);
        let mut samples = Vec::with_capacity(repeats);
        let mut trials = 0;
        for _ in 0..repeats {
            let start = Instant::now();
            trials = work()?;
            samples.push(start.elapsed());
        }
        Ok(Timing { trials, ..Timing::from_samples(samples) })
    }

    /// The statistics of measured durations (an empty list gives zeros), no trials counted.
    pub fn from_samples(mut samples: Vec<Duration>) -> Timing {
        samples.sort_unstable();
        let repeats = samples.len();
        let total: Duration = samples.iter().sum();
        Timing {
            repeats,
            best: samples.first().copied().unwrap_or_default(),
            median: samples.get(repeats / 2).copied().unwrap_or_default(),
            mean: if repeats == 0 { Duration::ZERO } else { total / repeats as u32 },
            trials: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_of_samples() {
        let ms = |n| Duration::from_millis(n);
        let timing = Timing::from_samples(vec![ms(5), ms(1), ms(3)]);
        assert_eq!((timing.repeats, timing.best, timing.median, timing.mean), (3, ms(1), ms(3), ms(3)));
        assert_eq!(Timing::from_samples(Vec::new()).mean, Duration::ZERO);
    }

    #[test]
    fn measure_counts_runs_and_stops_at_an_error() {
        let mut runs = 0;
        let timing = Timing::measure(0, || {
            runs += 1;
            Ok::<usize, ()>(7)
        });
        assert_eq!((timing.map(|t| (t.repeats, t.trials)), runs), (Ok((1, 7)), 1));
        let mut runs = 0;
        let failed = Timing::measure(5, || {
            runs += 1;
            if runs == 2 { Err("second") } else { Ok(runs) }
        });
        assert_eq!((failed, runs), (Err("second"), 2));
    }
}
