//! Why the environment cannot be made or stepped.

use hydraulics::{ModelError, SimulationError, SolveError};

/// Why the environment cannot be made or stepped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    #[error("environment setting '{field}' = {value}: {rule}")]
    Config { field: &'static str, value: String, rule: &'static str },
    #[error("cannot start the simulation: {0}")]
    Start(#[from] SimulationError),
    #[error("at t = {time:.3} s of the episode: {error}")]
    Solve { time: f64, error: SolveError },
    #[error("command rejected: {0}")]
    Command(#[from] ModelError),
    #[error("expected one action per agent ({expected}), got {got}")]
    Actions { expected: usize, got: usize },
    #[error("communication {0}")]
    Disruption(#[from] agents::bus::DisruptionError),
}
