//! Technical faults inside the environment: the hooks through which a fault model (the
//! scenario's `[[faults]]`, `experiments::faults`) acts on an episode the way the runner applies
//! it to a run — on the demands, on what the sensors read, and on the plant before each physics
//! step. The environment calls them with the time into the episode (s); the fault model itself
//! lives with the scenarios, this crate only says where it acts.
//!
//! What the agents observe is what the faulted sensors read; the reward (−Σ_i c_i) and the
//! environment's [`super::MultiAgentEnv::observed`] keep the plant's true values, as the runner's
//! record and costs do.

use agents::Observation;
use hydraulics::{ModelError, Simulator};

/// A fault model acting in every episode of a [`super::MultiAgentEnv`], at times into the
/// episode (s).
pub trait EnvFaults: Send + Sync + std::fmt::Debug {
    /// A new episode drawn from `seed`: every held value (a stuck sensor's or valve's, the last
    /// good readings) forgotten, the plant's coefficients those of the intact network (the
    /// simulator is built anew from it), the noise seeded from `seed`.
    fn reset(&mut self, seed: u64);
    /// Scale the demands in force at `t` (one per agent, m³/h, 0 for pumps).
    fn demands(&mut self, t: f64, demands: &mut [f64]);
    /// Turn the plant's true readings at `t` (one per agent) into what the sensors read; no
    /// reading may come out missing (NaN).
    fn sense(&mut self, t: f64, observations: &mut [Observation]);
    /// Act on the plant at `t`, after the commands of the step are set and before each
    /// [`Simulator::step`].
    fn plant(&mut self, t: f64, sim: &mut Simulator) -> Result<(), ModelError>;
    /// A copy of the model in its present state (environments are cloned, e.g. one per worker).
    fn boxed_clone(&self) -> Box<dyn EnvFaults>;
}

impl Clone for Box<dyn EnvFaults> {
    fn clone(&self) -> Self {
        self.boxed_clone()
    }
}
