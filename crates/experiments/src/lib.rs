//! # experiments
//!
//! Scenarios as data, demand profiles, the runner and its metrics, and the outputs of a run:
//! `timeseries.csv`, `summary.json` and `timeseries.svg`/`.png`.
//!
//! Pipeline: [`Scenario::load`] → [`run`] → [`write_outputs`]; [`sweep`] runs many in parallel;
//! [`madrl`] trains the MADRL agents. The study is a pipeline: [`study`] defines it,
//! [`reproduce`] runs it and gathers [`results`] (`results.json`), and the views of those —
//! [`claims`], [`figures`], [`report`] (`report.html`) and [`markdown`] (`results.md`) — read
//! nothing else (docs/architecture.md, "The modules of `experiments`").

pub mod claims;
pub mod faults;
pub mod figures;
pub mod madrl;
pub mod madrl_search;
pub mod markdown;
pub mod output;
pub mod plot;
pub mod profile;
pub mod report;
pub mod reproduce;
pub mod results;
pub mod runner;
pub mod scale;
pub mod scenario;
pub mod soak;
pub mod study;
pub mod sweep;

pub use faults::{Fault, FaultKind, FaultModel, Sensor};
pub use output::write_outputs;
pub use profile::DemandProfile;
pub use runner::{Record, RunError, RunResult, Summary, Traffic, run, run_with};
pub use scenario::{Scenario, ScenarioError};
