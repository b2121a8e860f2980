//! Typed errors of the extended-period data and run: each names the item, the field and the value.

use crate::error::SolveError;

/// Extended-period data that cannot be used, or a run that cannot go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PeriodError {
    /// A value of a pattern, demand, control or time that the run cannot use.
    #[error("{item}, field '{field}': {message}")]
    Invalid { item: String, field: String, message: String },
    /// A steady solve of the run failed.
    #[error("extended-period run at t = {time} s: {error}")]
    Solve { time: u64, error: SolveError },
}

impl PeriodError {
    pub fn invalid(item: impl Into<String>, field: &str, message: impl Into<String>) -> Self {
        PeriodError::Invalid { item: item.into(), field: field.to_string(), message: message.into() }
    }
}
