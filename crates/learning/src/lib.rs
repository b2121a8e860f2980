//! Neural networks for fluidmas.
//!
//! - [`dataset`]: random commands u within the actuator ranges and their exact steady states
//!   y = g(u) (valve flows, pump powers), sampled in parallel and seeded.
//! - [`mlp`]: a hand-written sigmoid multi-layer perceptron with Adam training.
//! - [`inference`]: a trained network laid out for the MPC's inner loop — an allocation-free,
//!   vectorised forward pass and vector–Jacobian product.
//! - [`surrogate`]: the learned steady-state model g(u) of a plant that central and distributed
//!   MPC optimise on — scaling, validation R² per output, weights files, the shipped model of the
//!   booster station.
//! - [`env`]: the multi-agent environment of MADRL (paper §2.3.2) over the simulator — discrete
//!   actions, centralised or partially observable observations exchanged over the message bus,
//!   global reward r = −c_global, the 4-s training episodes.
//! - [`maac`]: MAAC (actor-attention-critic, Iqbal & Sha 2019) on candle: per-agent actors, the
//!   attention critic, soft targets, replay, parallel rollouts, checkpoints, policy files.
//!
//! This is the only crate of the workspace with a deep-learning dependency (DESIGN.md §8).

use std::path::{Path, PathBuf};

pub mod dataset;
pub mod env;
pub mod inference;
mod kernels;
pub mod maac;
pub mod mlp;
pub mod surrogate;

pub use dataset::{Dataset, Sampling};
pub use mlp::{Mlp, TrainOptions};
pub use surrogate::{Surrogate, SurrogateWorkspace};

/// Why a learned model could not be read, written or used.
#[derive(Debug, thiserror::Error)]
pub enum LearningError {
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{origin}: not a valid {what} file: {message}")]
    Format { origin: String, what: &'static str, message: String },
    #[error("{origin}: {message}")]
    Mismatch { origin: String, message: String },
}

impl LearningError {
    pub(crate) fn io(path: &Path, error: std::io::Error) -> Self {
        LearningError::Io { path: path.to_path_buf(), error }
    }
}
