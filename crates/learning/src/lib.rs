//! Neural networks for fluidmas.
//!
//! - [`surrogate`]: the learned steady-state model g(u) of a plant (commands → valve flows and pump
//!   powers) that central and distributed MPC optimise on, with its training data set, a
//!   hand-written sigmoid MLP and an allocation-free forward pass with the gradient w.r.t. u.
//! - [`env`]: the multi-agent environment of MADRL (paper §2.3.2) over the simulator — discrete
//!   actions, centralised or partially observable observations exchanged over the message bus,
//!   global reward r = −c_global, the 4-s training episodes.
//! - [`maac`]: MAAC (actor-attention-critic, Iqbal & Sha 2019) on candle: per-agent actors, the
//!   attention critic, soft targets, replay, parallel rollouts, checkpoints, policy files.
//!
//! This is the only crate of the workspace with a deep-learning dependency (DESIGN.md §8).

pub mod env;
pub mod maac;
pub mod surrogate;
