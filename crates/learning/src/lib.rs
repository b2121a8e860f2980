//! Neural networks for fluidmas.
//!
//! - [`surrogate`]: the learned steady-state model g(u) of a plant (commands → valve flows and pump
//!   powers) that central and distributed MPC optimise on, with its training data set, a
//!   hand-written sigmoid MLP and an allocation-free forward pass with the gradient w.r.t. u.
//!
//! This is the only crate of the workspace with a deep-learning dependency (DESIGN.md §8).

pub mod surrogate;
