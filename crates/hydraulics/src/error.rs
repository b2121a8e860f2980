//! Typed errors: every message names the component and field, and says what to do.

use std::path::PathBuf;

/// A value or a piece of topology the model rejects.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("component '{component}', field '{field}': {message}")]
pub struct ModelError {
    pub component: String,
    pub field: String,
    pub message: String,
}

impl ModelError {
    pub fn new(component: &str, field: &str, message: impl Into<String>) -> Self {
        ModelError { component: component.to_string(), field: field.to_string(), message: message.into() }
    }
}

/// A network file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum NetworkFileError {
    #[error("{path}: cannot read the file: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// A `[[nodes]]` or `[[links]]` table that cannot be read: `component` is its id, or its
    /// place (`links[3]`) where it has none; `line` is the line of the table.
    #[error("{path}, line {line}: component '{component}', field '{field}': {message}")]
    Component { path: PathBuf, line: usize, component: String, field: String, message: String },
    #[error("{path}: {error}")]
    Invalid { path: PathBuf, error: ModelError },
    /// An EPANET `.inp` file that cannot be used (it names file, line, section and field).
    #[error(transparent)]
    Inp(Box<crate::inp::InpError>),
}

/// The solver could not find a state.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error(
        "the hydraulic solver did not converge in {iterations} iterations (largest energy-balance residual {residual:.3e} bar); \
         check for a network that cannot carry its demands, or raise max_iterations"
    )]
    NotConverged { iterations: usize, residual: f64 },
    #[error("the head equations became singular at node '{node}': is it cut off from every fixed-head node?")]
    Singular { node: String },
    #[error("setting of link '{link}' is not a finite number ({value})")]
    BadSetting { link: String, value: f64 },
}
