//! The learned steady-state model ŷ = g(u) of a plant (paper section 2.3.1): commands u (pump
//! speeds, valve openings; one per agent, pumps first) → outputs y (pump powers in W, valve flows
//! in m³/h; one per agent). An [`Mlp`] on standardised inputs and outputs, trained on a sampled
//! [`Dataset`] (80 % training, 20 % validation), with the validation R² of every output stored
//! beside the weights.
//!
//! The flow of a valve with a linear characteristic is modelled as its opening times the MLP's
//! output, q̂_i = v_i · r̂_i(u) (m³/h): a closed valve passes nothing, exactly, and at small
//! openings the error shrinks with the flow. An ungated MLP predicts a closed valve's flow to no
//! better than 0.05 m³/h (docs/mpc.md).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use agents::{AgentKind, Agents};
use hydraulics::Network;
use serde::{Deserialize, Serialize};

use crate::dataset::{Dataset, Sampling};
use crate::error::LearningError;
use crate::inference::{Inference, InferenceWorkspace};
use crate::mlp::{Mlp, TrainOptions, train};

/// Share of the samples used for training; the rest validates.
pub const TRAINING_FRACTION: f64 = 0.8;

/// The shipped surrogate of the built-in booster station (made by `fluidmas surrogate train`,
/// see docs/mpc.md).
pub const BOOSTER_STATION_SURROGATE: &str = include_str!("../../../data/surrogate/booster_station.json");

/// The sample count, hidden width and epochs of a plant's surrogate, from its number of agents
/// n (pumps and valves):
///
/// - samples S = clamp(2,000 · n, 150,000, 300,000): the booster station's 150,000 up to 75
///   agents, then in proportion to the agents (300,000 from 150 agents on);
/// - two hidden layers of width h = max(64, 16 · (⌊n/16⌋ + 1)): at least 64, and wider than the
///   plant has outputs;
/// - epochs E = clamp(⌈4 · 150 · W₀ / W⌉, 10, 150), W = S · P the samples times the MLP's
///   parameter count P, W₀ that of the booster station (150,000 samples, 7 → 64 → 64 → 7): a
///   plant trains with at most the booster station's 150 epochs and up to 4 times its work
///   S · P · E (weight updates times weights), so a 20-zone building (80 agents: 160,000
///   samples, width 96, 117 epochs) trains in 213 s on 2 cores (docs/mpc.md); from about 250
///   agents on the floor of 10 epochs makes the work grow with the plant;
/// - the other settings are the defaults, with the training seeded by the sampling's seed (as
///   `fluidmas surrogate train` does).
///
/// For the booster station (7 agents) this is 150,000 samples, 64-64 and 150 epochs: its shipped
/// surrogate.
pub fn sizes_for_plant(agents: &Agents) -> (Sampling, TrainOptions) {
    let n = agents.len();
    let reference = TrainOptions::default();
    let sampling = Sampling { samples: (2_000 * n).clamp(150_000, 300_000), ..Sampling::default() };
    let width = (16 * (n / 16 + 1)).max(64);
    let work = |samples: usize, n: usize, width: usize| (samples * Mlp::parameter_count(&[n, width, width, n])) as u128;
    let w0 = work(Sampling::default().samples, BOOSTER_STATION_AGENTS, 64);
    let w = work(sampling.samples, n, width).max(1);
    let epochs =
        ((WORK_FACTOR * reference.epochs as u128 * w0).div_ceil(w) as usize).clamp(MIN_EPOCHS, reference.epochs);
    let options = TrainOptions { hidden: vec![width, width], epochs, seed: sampling.seed, ..reference };
    (sampling, options)
}

/// The training work [`sizes_for_plant`] allows a plant, in units of the booster station's.
const WORK_FACTOR: u128 = 4;

/// The fewest epochs [`sizes_for_plant`] gives a plant.
pub const MIN_EPOCHS: usize = 10;

/// The booster station's agents (2 pumps, 5 valves): the reference of [`sizes_for_plant`].
const BOOSTER_STATION_AGENTS: usize = 7;

/// About how long (s) [`Surrogate::fit`] takes for `network` with these sizes on `threads`
/// cores: sampling ≈ 3.6 µs per link and sample, training ≈ 2 ns per MLP parameter, training
/// sample and epoch (forward and backward pass), both core-seconds measured on the 2-core build
/// machine (docs/mpc.md).
pub fn estimated_fit_seconds(
    network: &Network,
    agents: &Agents,
    sampling: &Sampling,
    options: &TrainOptions,
    threads: usize,
) -> f64 {
    let n = agents.len();
    let sizes: Vec<usize> = std::iter::once(n).chain(options.hidden.iter().copied()).chain([n]).collect();
    let samples = sampling.samples as f64;
    let sampling_s = 3.6e-6 * network.links.len() as f64 * samples;
    let training_s = 2e-9 * (Mlp::parameter_count(&sizes) * options.epochs) as f64 * samples * TRAINING_FRACTION;
    (sampling_s + training_s) / threads.max(1) as f64
}

/// A trained surrogate and how it was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Surrogate {
    /// Name of the network it models.
    pub network: String,
    /// Agent ids, in input and output order.
    pub agents: Vec<String>,
    pub input_mean: Vec<f64>,
    pub input_std: Vec<f64>,
    pub output_mean: Vec<f64>,
    pub output_std: Vec<f64>,
    pub mlp: Mlp,
    /// Validation R² per output, keyed `<agent>.power` or `<agent>.flow`.
    pub r2: BTreeMap<String, f64>,
    pub r2_min: f64,
    pub sampling: Sampling,
    pub training: TrainOptions,
    /// Outputs modelled as input j (a linear valve's opening) times the MLP's output j; the
    /// scalings of such an output are those of q/v. Absent or empty in a file: none.
    #[serde(default)]
    pub gated: Vec<bool>,
    /// [`Network::fingerprint`] of the plant it was trained on; absent in older files, which are
    /// checked by network name and agent ids alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub network_fingerprint: Option<String>,
    /// The network with the scalings folded in, laid out for [`Surrogate::predict`]; made from
    /// the fields above by [`Surrogate::fit`] and [`Surrogate::from_json`]. Shared by every
    /// clone (it is never changed after): DMPC's agents each hold a clone, which at 100 agents
    /// made 100 copies of its matrices (0.5 MB each) where one serves.
    #[serde(skip)]
    inference: Arc<Inference>,
    /// The agents whose outputs it predicts, in this order ([`Surrogate::with_outputs`]); `None`:
    /// every agent's, in agent order.
    #[serde(skip)]
    outputs: Option<Arc<[usize]>>,
}

/// Scratch space for [`Surrogate::predict`] and [`Surrogate::input_gradient`]: the network's,
/// the last commands, the network's outputs r̂, the gated outputs ŷ and ∂L/∂r̂ (empty by
/// default: [`Surrogate::workspace`] makes one to size).
#[derive(Debug, Clone, Default)]
pub struct SurrogateWorkspace {
    inference: InferenceWorkspace,
    u: Vec<f64>,
    r: Vec<f64>,
    y: Vec<f64>,
    dr: Vec<f64>,
}

/// Openings below this are left out of a gated output's scalings (q/v is 0/0 at a closed valve).
const GATE_SCALING_MIN: f64 = 0.05;

/// Which outputs are gated: those of valve agents on linear valves.
fn gated_outputs(network: &Network, agents: &Agents) -> Vec<bool> {
    agents
        .list
        .iter()
        .map(|a| {
            a.kind == AgentKind::Valve
                && matches!(&network.links[a.link].kind, hydraulics::LinkKind::Valve(v)
                    if v.characteristic == hydraulics::ValveCharacteristic::Linear)
        })
        .collect()
}

/// The MLP's training targets and per-entry loss weights for outputs `y` at inputs `x`: a gated
/// output j becomes r = q/v with weight v², so that the loss is the squared error of q = v·r;
/// the others stay, with weight 1.
fn gated_targets(x: &[f64], y: &[f64], gated: &[bool]) -> (Vec<f64>, Vec<f64>) {
    let n = gated.len();
    let mut targets = y.to_vec();
    let mut weights = vec![1.0; y.len()];
    for (k, (t, w)) in targets.iter_mut().zip(weights.iter_mut()).enumerate() {
        let j = k % n;
        if gated[j] {
            let v = x[k];
            *t = if v > 0.0 { *t / v } else { 0.0 };
            *w = v * v;
        }
    }
    (targets, weights)
}

/// The name of agent output j: `<id>.power` for a pump, `<id>.flow` for a valve.
pub fn output_names(agents: &Agents) -> Vec<String> {
    agents
        .list
        .iter()
        .map(|a| format!("{}.{}", a.id, if a.kind == AgentKind::Pump { "power" } else { "flow" }))
        .collect()
}

/// Column means and standard deviations of row-major `data` with `width` columns (a constant
/// column gets σ = 1).
fn standardisation(data: &[f64], width: usize) -> (Vec<f64>, Vec<f64>) {
    let rows = (data.len() / width).max(1) as f64;
    let mean: Vec<f64> = (0..width).map(|j| data.iter().skip(j).step_by(width).sum::<f64>() / rows).collect();
    let std = (0..width)
        .map(|j| {
            let var = data.iter().skip(j).step_by(width).map(|x| (x - mean[j]).powi(2)).sum::<f64>() / rows;
            if var > 1e-24 { var.sqrt() } else { 1.0 }
        })
        .collect();
    (mean, std)
}

fn standardise(data: &[f64], mean: &[f64], std: &[f64]) -> Vec<f64> {
    let w = mean.len();
    data.iter().enumerate().map(|(i, x)| (x - mean[i % w]) / std[i % w]).collect()
}

impl Surrogate {
    /// Sample a data set for `network`, train on 80 % of it and validate on the rest.
    /// `on_epoch(epoch, training MSE of the standardised outputs)` reports progress; a loss that
    /// is not finite stops training with [`LearningError::NotFinite`].
    pub fn fit(
        network: &Network,
        agents: &Agents,
        sampling: &Sampling,
        options: &TrainOptions,
        on_epoch: &mut dyn FnMut(usize, f64),
    ) -> Result<Self, LearningError> {
        let data = Dataset::sample(network, agents, sampling);
        let (training, validation) = data.split(TRAINING_FRACTION);
        let n = agents.len();
        let gated = gated_outputs(network, agents);
        let (input_mean, input_std) = standardisation(&training.x, n);
        let (targets, weights) = gated_targets(&training.x, &training.y, &gated);
        let (mut output_mean, mut output_std) = standardisation(&targets, n);
        // A gated output's scalings: those of q/v where the valve is open enough to define it.
        for j in (0..n).filter(|&j| gated[j]) {
            let open: Vec<f64> = (0..training.len())
                .filter(|&k| training.x[k * n + j] >= GATE_SCALING_MIN)
                .map(|k| targets[k * n + j])
                .collect();
            let (mean, std) = standardisation(&open, 1);
            (output_mean[j], output_std[j]) = (mean[0], std[0]);
        }
        let x = standardise(&training.x, &input_mean, &input_std);
        let y = standardise(&targets, &output_mean, &output_std);
        let mlp = train(&x, &y, Some(&weights), n, n, options, on_epoch)?;
        let mut surrogate = Surrogate {
            network: network.name.clone(),
            agents: agents.list.iter().map(|a| a.id.clone()).collect(),
            input_mean,
            input_std,
            output_mean,
            output_std,
            mlp,
            r2: BTreeMap::new(),
            r2_min: f64::NAN,
            sampling: *sampling,
            training: options.clone(),
            gated,
            network_fingerprint: Some(network.fingerprint()),
            inference: Arc::default(),
            outputs: None,
        }
        .compiled();
        let r2 = surrogate.r2(&validation);
        surrogate.r2_min = r2.iter().copied().fold(f64::INFINITY, f64::min);
        surrogate.r2 = output_names(agents).into_iter().zip(r2).collect();
        Ok(surrogate)
    }

    /// The held-out 20 % of the data set the surrogate was trained from (sampled again: the
    /// sampling is deterministic).
    pub fn validation_set(&self, network: &Network, agents: &Agents) -> Dataset {
        Dataset::sample(network, agents, &self.sampling).split(TRAINING_FRACTION).1
    }

    /// R² = 1 − Σ (y − ŷ)² / Σ (y − ȳ)² of every output on `data`.
    pub fn r2(&self, data: &Dataset) -> Vec<f64> {
        let n = self.agents.len();
        let mut ws = self.workspace();
        let (mut sse, mut sum, mut sum2) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for k in 0..data.len() {
            let y = self.predict(&data.x[k * n..(k + 1) * n], &mut ws);
            for j in 0..n {
                let t = data.y[k * n + j];
                sse[j] += (t - y[j]).powi(2);
                sum[j] += t;
                sum2[j] += t * t;
            }
        }
        let rows = data.len().max(1) as f64;
        (0..n)
            .map(|j| {
                let sst = sum2[j] - sum[j] * sum[j] / rows;
                if sst > 0.0 { 1.0 - sse[j] / sst } else { f64::NAN }
            })
            .collect()
    }

    /// Lay out the network for evaluation (after its fields were set or read).
    fn compiled(mut self) -> Self {
        self.inference = Arc::new(Inference::new(
            &self.mlp,
            (&self.input_mean, &self.input_std),
            (&self.output_mean, &self.output_std),
        ));
        self
    }

    /// The same surrogate predicting only the outputs of the agents `agents` (agent indices, in
    /// that order; inputs still every agent's command): ŷ′_k = ŷ_{outputs[k]}, to the bit, its
    /// last layer k rows instead of n ([`Inference::with_outputs`]). A DMPC agent's objective
    /// over its neighbourhood (docs/mpc.md) needs no other output. Indices
    /// past the agents are left out. Its clones share one compiled network.
    pub fn with_outputs(&self, agents: &[usize]) -> Surrogate {
        let (positions, kept): (Vec<usize>, Vec<usize>) =
            agents.iter().filter_map(|&a| self.output_of_agent(a).map(|k| (k, a))).unzip();
        Surrogate {
            inference: Arc::new(self.inference.with_outputs(&positions)),
            outputs: Some(kept.into()),
            ..self.clone()
        }
    }

    /// The agents whose outputs [`Surrogate::predict`] gives, in its order.
    pub fn output_agents(&self) -> Vec<usize> {
        (0..self.output_count()).map(|k| self.agent_of_output(k)).collect()
    }

    fn output_count(&self) -> usize {
        self.outputs.as_ref().map_or(self.agents.len(), |o| o.len())
    }

    /// The agent of output k.
    fn agent_of_output(&self, k: usize) -> usize {
        self.outputs.as_ref().map_or(k, |o| o.get(k).copied().unwrap_or(usize::MAX))
    }

    /// The output that is agent i's, if it predicts it.
    pub fn output_of_agent(&self, i: usize) -> Option<usize> {
        match &self.outputs {
            None => (i < self.agents.len()).then_some(i),
            Some(o) => o.iter().position(|&a| a == i),
        }
    }

    pub fn workspace(&self) -> SurrogateWorkspace {
        let (n, m) = (self.agents.len(), self.output_count());
        SurrogateWorkspace {
            inference: self.inference.workspace(),
            // (No input yet: NaN equals nothing.)
            u: vec![f64::NAN; n],
            r: vec![0.0; m],
            y: vec![0.0; m],
            dr: vec![0.0; m],
        }
    }

    /// Whether output k is gated (its agent's command times the network's output).
    fn is_gated(&self, k: usize) -> bool {
        self.gated.get(self.agent_of_output(k)).copied().unwrap_or(false)
    }

    /// ŷ = g(u): pump powers (W) and valve flows (m³/h) for commands `u`, one per agent; a gated
    /// output is u_j · r̂_j(u). Where `u` is the workspace's last input, its last result (and
    /// its activations, for [`Surrogate::input_gradient`]) stand: PANOC asks for the gradient at
    /// the point whose cost it has just evaluated, nearly always.
    pub fn predict<'w>(&self, u: &[f64], ws: &'w mut SurrogateWorkspace) -> &'w [f64] {
        if ws.u == u {
            return &ws.y;
        }
        ws.r.copy_from_slice(self.inference.forward(u, &mut ws.inference));
        ws.u.copy_from_slice(u);
        self.gate(ws);
        &ws.y
    }

    /// ŷ from the network's outputs r̂ at the commands u of `ws`: u_j r̂_j for a gated output.
    fn gate(&self, ws: &mut SurrogateWorkspace) {
        for (k, (y, &r)) in ws.y.iter_mut().zip(&ws.r).enumerate() {
            *y = if self.is_gated(k) { ws.u[self.agent_of_output(k)] * r } else { r };
        }
    }

    /// ∂L/∂r̂ into `ws.dr` from ∂L/∂ŷ = `dy`: u_j dy_j for a gated output.
    fn ungate(&self, ws: &mut SurrogateWorkspace, dy: &[f64]) {
        for (k, (d, &g)) in ws.dr.iter_mut().zip(dy).enumerate() {
            *d = if self.is_gated(k) { ws.u[self.agent_of_output(k)] * g } else { g };
        }
    }

    /// du = (∂g/∂u)ᵀ dy at the point of the last [`Surrogate::predict`]: the gradient w.r.t. the
    /// commands of any scalar L(ŷ) whose ∂L/∂ŷ is `dy`. For a gated output, ∂(u_j r̂_j)/∂u =
    /// u_j ∂r̂_j/∂u + r̂_j e_j.
    pub fn input_gradient(&self, ws: &mut SurrogateWorkspace, dy: &[f64], du: &mut [f64]) {
        self.ungate(ws, dy);
        self.inference.input_gradient(&mut ws.inference, &ws.dr, du);
        for (k, &g) in dy.iter().enumerate() {
            if self.is_gated(k) {
                du[self.agent_of_output(k)] += g * ws.r[k];
            }
        }
    }

    /// Hold every command at `u` but command i, for [`Surrogate::predict_along`]: a search that
    /// moves only agent i's command (a DMPC agent's local solve) then pays a few rows of the
    /// first layer per prediction, not the whole layer ([`Inference::hold`]).
    pub fn hold(&self, u: &[f64], i: usize, ws: &mut SurrogateWorkspace) {
        self.inference.hold(u, i, &mut ws.inference);
        ws.u.copy_from_slice(u);
        // (No prediction along i yet: NaN equals nothing.)
        ws.u[i] = f64::NAN;
    }

    /// ŷ = g(u⁰ + (t − u⁰_i) e_i), the commands u⁰ held by [`Surrogate::hold`] with command i
    /// set to `t`: [`Surrogate::predict`] at that point, to the bit. Its last result stands
    /// while `t` does not change.
    pub fn predict_along<'w>(&self, i: usize, t: f64, ws: &'w mut SurrogateWorkspace) -> &'w [f64] {
        if ws.u[i] == t {
            return &ws.y;
        }
        ws.r.copy_from_slice(self.inference.forward_along(i, t, &mut ws.inference));
        ws.u[i] = t;
        self.gate(ws);
        &ws.y
    }

    /// ∂L/∂u_i at the point of the last [`Surrogate::predict_along`] for ∂L/∂ŷ = `dy`: entry i of
    /// [`Surrogate::input_gradient`]'s du, to the bit.
    pub fn input_gradient_along(&self, ws: &mut SurrogateWorkspace, dy: &[f64], i: usize) -> f64 {
        self.ungate(ws, dy);
        let along = self.inference.input_gradient_along(&mut ws.inference, &ws.dr, i);
        match self.output_of_agent(i) {
            Some(k) if self.is_gated(k) => along + dy[k] * ws.r[k],
            _ => along,
        }
    }

    /// Parse a surrogate file's text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, LearningError> {
        let s: Surrogate = serde_json::from_str(text).map_err(|e| LearningError::Format {
            origin: origin.to_string(),
            what: "surrogate",
            message: e.to_string(),
        })?;
        let n = s.agents.len();
        let sizes_ok = s.mlp.sizes.len() >= 2 && s.mlp.inputs() == n && s.mlp.outputs() == n;
        let lengths_ok = [&s.input_mean, &s.input_std, &s.output_mean, &s.output_std].iter().all(|v| v.len() == n)
            && (s.gated.is_empty() || s.gated.len() == n);
        let finite = s.mlp.params.iter().chain(&s.input_mean).chain(&s.output_mean).all(|x| x.is_finite())
            && s.input_std.iter().chain(&s.output_std).all(|x| x.is_finite() && *x > 0.0);
        if !sizes_ok || !lengths_ok || s.mlp.params.len() != Mlp::parameter_count(&s.mlp.sizes) || !finite {
            return Err(LearningError::Format {
                origin: origin.to_string(),
                what: "surrogate",
                message: format!(
                    "layer sizes {:?}, {} parameters and scalings do not fit {} agents (or are not finite)",
                    s.mlp.sizes,
                    s.mlp.params.len(),
                    n
                ),
            });
        }
        Ok(s.compiled())
    }

    pub fn load(path: &Path) -> Result<Self, LearningError> {
        let text = std::fs::read_to_string(path).map_err(|e| LearningError::io(path, e))?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// Write the surrogate to `path` atomically: into a temporary file beside it, then renamed
    /// over it, so a reader never sees half a file (not even where two processes write at once).
    pub fn save(&self, path: &Path) -> Result<(), LearningError> {
        let text = serde_json::to_string(self).map_err(|e| LearningError::Format {
            origin: path.display().to_string(),
            what: "surrogate",
            message: e.to_string(),
        })?;
        let name = path.file_name().map_or_else(|| "surrogate".into(), |n| n.to_string_lossy().to_string());
        static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let write = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let temporary = path.with_file_name(format!(".{name}.{}-{write}.tmp", std::process::id()));
        std::fs::write(&temporary, text).map_err(|e| LearningError::io(&temporary, e))?;
        std::fs::rename(&temporary, path).map_err(|e| {
            std::fs::remove_file(&temporary).ok();
            LearningError::io(path, e)
        })
    }

    /// The shipped surrogate for a network of this name: `Ok(None)` where none is shipped for
    /// it; an error where the compiled-in file does not parse.
    pub fn shipped(network: &str) -> Result<Option<Self>, LearningError> {
        match network {
            "booster_station" => {
                Self::from_json(BOOSTER_STATION_SURROGATE, "data/surrogate/booster_station.json").map(Some)
            }
            _ => Ok(None),
        }
    }

    /// Check that the surrogate models `network` with exactly these agents, in this order, and —
    /// where the file records one — the plant of the same [`Network::fingerprint`].
    pub fn check(&self, network: &Network, agents: &Agents, origin: &str) -> Result<(), LearningError> {
        let ids: Vec<&str> = agents.list.iter().map(|a| a.id.as_str()).collect();
        if self.network != network.name || self.agents != ids {
            return Err(LearningError::Mismatch {
                origin: origin.to_string(),
                message: format!(
                    "the surrogate models network '{}' with agents {:?}, not network '{}' with agents {:?}; \
                     train one for it with `fluidmas surrogate train --network NET --out FILE`",
                    self.network, self.agents, network.name, ids
                ),
            });
        }
        if let Some(trained) = self.network_fingerprint.as_deref() {
            let now = network.fingerprint();
            if trained != now {
                return Err(LearningError::Mismatch {
                    origin: origin.to_string(),
                    message: format!(
                        "the surrogate was trained on network '{}' of fingerprint {trained}, but this network's \
                         parameters give fingerprint {now}: it models another plant; retrain it with \
                         `fluidmas surrogate train --network NET --out FILE`",
                        network.name
                    ),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::CostWeights;

    #[test]
    fn input_gradient_of_the_scaled_model_matches_finite_differences() {
        let (net, agents) = agents::booster_station();
        let s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let mut ws = s.workspace();
        // Valve 2 shut: the gate's own term r̂ e_j is all its gradient has there.
        let u = [0.8, 0.6, 0.5, 0.0, 0.9, 0.7, 0.2];
        let dy = [1.0, -0.5, 0.3, 0.2, -0.7, 0.4, 0.9];
        let f = |u: &[f64], ws: &mut SurrogateWorkspace| -> f64 {
            s.predict(u, ws).iter().zip(&dy).map(|(a, b)| a * b).sum()
        };
        f(&u, &mut ws);
        let mut du = [0.0; 7];
        s.input_gradient(&mut ws, &dy, &mut du);
        for i in 0..7 {
            let (mut up, mut down) = (u, u);
            up[i] += 1e-6;
            down[i] -= 1e-6;
            let fd = (f(&up, &mut ws) - f(&down, &mut ws)) / 2e-6;
            assert!((fd - du[i]).abs() < 1e-5 * (1.0 + fd.abs()), "input {i}: {fd} vs {}", du[i]);
        }
        assert!(s.check(&net, &agents, "shipped").is_ok());
        assert_eq!(output_names(&agents)[0], "pump1.power");
    }

    #[test]
    fn clones_share_one_compiled_network_and_predict_alike() {
        let (net, _) = agents::booster_station();
        let s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let copy = s.clone();
        assert!(Arc::ptr_eq(&s.inference, &copy.inference), "a clone shares the compiled network");
        let u = [0.8, 0.6, 0.5, 0.1, 0.9, 0.7, 0.2];
        let (mut a, mut b) = (s.workspace(), copy.workspace());
        assert_eq!(s.predict(&u, &mut a), copy.predict(&u, &mut b));
        assert_eq!(s, copy);
    }

    #[test]
    fn a_surrogate_of_some_outputs_predicts_those_and_their_gradients_to_the_bit() {
        let (net, _) = agents::booster_station();
        let s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        // pump2 and valves 4, 5 (gated), in that order; agent 9 does not exist: left out.
        let some = s.with_outputs(&[1, 5, 6, 9]);
        assert_eq!(some.output_agents(), vec![1, 5, 6]);
        assert_eq!((some.output_of_agent(5), some.output_of_agent(0)), (Some(1), None));
        let u = [0.8, 0.6, 0.5, 0.1, 0.9, 0.7, 0.2];
        let (mut a, mut b) = (s.workspace(), some.workspace());
        let y = s.predict(&u, &mut a).to_vec();
        assert_eq!(some.predict(&u, &mut b), &[y[1], y[5], y[6]]);
        let dy = [0.0, 0.3, 0.0, 0.0, 0.0, -1.2, 0.7];
        let (mut du, mut du_some) = ([0.0; 7], [0.0; 7]);
        s.input_gradient(&mut a, &dy, &mut du);
        some.input_gradient(&mut b, &[0.3, -1.2, 0.7], &mut du_some);
        assert_eq!(du, du_some);
        // Along one command: the same as in full.
        some.hold(&u, 5, &mut b);
        assert_eq!(some.predict_along(5, 0.4, &mut b)[1], {
            let mut v = u;
            v[5] = 0.4;
            s.predict(&v, &mut a)[5]
        });
        assert_eq!(some.input_gradient_along(&mut b, &[0.3, -1.2, 0.7], 5), {
            s.input_gradient(&mut a, &dy, &mut du);
            du[5]
        });
    }

    #[test]
    fn a_workspace_gives_the_same_result_and_gradient_for_its_last_input() {
        let (net, _) = agents::booster_station();
        let s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let (a, b) = ([0.8, 0.6, 0.5, 0.0, 0.9, 0.7, 0.2], [0.5, 0.0, 0.1, 0.2, 0.3, 0.4, 1.0]);
        let dy = [1.0, -0.5, 0.3, 0.2, -0.7, 0.4, 0.9];
        let (mut fresh, mut reused) = (s.workspace(), s.workspace());
        let expect = s.predict(&a, &mut fresh).to_vec();
        let mut g_fresh = [0.0; 7];
        s.input_gradient(&mut fresh, &dy, &mut g_fresh);
        for u in [&a, &b, &a, &a] {
            s.predict(u, &mut reused);
        }
        assert_eq!(s.predict(&a, &mut reused), &expect[..]);
        let mut g = [0.0; 7];
        s.input_gradient(&mut reused, &dy, &mut g);
        assert_eq!(g, g_fresh);
    }

    #[test]
    fn a_closed_valve_passes_nothing_exactly() {
        let (net, agents) = agents::booster_station();
        let s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        assert_eq!(s.gated, [false, false, true, true, true, true, true]);
        let mut ws = s.workspace();
        for u in [[0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.3, 0.0, 1.0, 0.0]] {
            let y = s.predict(&u, &mut ws).to_vec();
            for j in 2..7 {
                assert!(u[j] > 0.0 || y[j] == 0.0, "valve {} shut passes {}", j - 1, y[j]);
            }
            let exact = agents.observe_steady(&net, &u).unwrap();
            // (All valves shut is a corner of the data: a few watts off.)
            assert!(
                (y[0] - exact[0].power).abs() < 0.03 * exact[0].power,
                "pump 1: {} W, exact {} W",
                y[0],
                exact[0].power
            );
        }
        // A file without `gated` models every output as the network's own.
        let mut old: serde_json::Value = serde_json::from_str(BOOSTER_STATION_SURROGATE).unwrap();
        old.as_object_mut().unwrap().remove("gated");
        let old = Surrogate::from_json(&old.to_string(), "old.json").unwrap();
        assert!(old.gated.is_empty());
        assert!(old.predict(&[0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0], &mut old.workspace())[2] != 0.0);
    }

    #[test]
    fn shipped_surrogate_has_r2_of_at_least_0_995_on_every_held_out_output() {
        let (net, agents) = agents::booster_station();
        let s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        let validation = s.validation_set(&net, &agents);
        assert_eq!(validation.len(), s.sampling.samples / 5);
        let r2 = s.r2(&validation);
        for (name, r) in output_names(&agents).iter().zip(&r2) {
            assert!(*r >= 0.995, "{name}: R² = {r}");
            assert!((s.r2[name] - r).abs() < 1e-12, "{name}: stored {} vs recomputed {r}", s.r2[name]);
        }
    }

    #[test]
    fn bad_files_are_typed_errors() {
        let (net, _) = agents::booster_station();
        let e = Surrogate::from_json("{\"network\": 3}", "x.json").unwrap_err();
        assert!(e.to_string().starts_with("x.json: not a valid surrogate file"), "{e}");
        let mut s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        s.mlp.params.pop();
        let text = serde_json::to_string(&s).expect("serialises");
        let e = Surrogate::from_json(&text, "y.json").unwrap_err();
        assert!(e.to_string().contains("do not fit 7 agents"), "{e}");
        let chain = hydraulics::generate::booster_chain(3, 2, 1.0);
        let agents = Agents::from_network(&chain, &CostWeights::default());
        let e = Surrogate::shipped(&net.name).unwrap().expect("shipped").check(&chain, &agents, "shipped").unwrap_err();
        assert!(e.to_string().contains("fluidmas surrogate train"), "{e}");
        assert!(Surrogate::load(Path::new("/nonexistent/s.json")).is_err());
    }

    /// The booster station with the resistance of every pipe scaled by `factor`.
    fn booster_with_pipe_resistance_scaled(factor: f64) -> Network {
        let net = hydraulics::booster_station();
        let mut defs = net.link_defs();
        for d in &mut defs {
            if let hydraulics::LinkKind::Pipe(p) = &mut d.kind {
                p.resistance *= factor;
            }
        }
        Network::new(net.name.clone(), net.nodes.clone(), defs).unwrap()
    }

    #[test]
    fn a_surrogate_with_a_fingerprint_is_refused_for_a_plant_whose_parameters_changed() {
        let (net, agents) = agents::booster_station();
        let mut s = Surrogate::shipped(&net.name).unwrap().expect("shipped surrogate");
        assert_eq!(s.network_fingerprint, Some(net.fingerprint()), "the shipped file records the station's");
        let changed = booster_with_pipe_resistance_scaled(1.5);
        assert!(s.check(&changed, &agents, "shipped").is_err(), "the shipped surrogate is refused for a changed plant");
        let text = serde_json::to_string(&s).unwrap();
        s.network_fingerprint = None;
        assert!(s.check(&changed, &agents, "old").is_ok(), "without a fingerprint: name and ids only");
        assert!(
            text.ends_with(&format!(",\"network_fingerprint\":\"{}\"}}", net.fingerprint())),
            "{}",
            &text[text.len() - 80..]
        );
        let s = Surrogate::from_json(&text, "trained.json").unwrap();
        assert!(s.check(&net, &agents, "trained.json").is_ok());
        let e = s.check(&changed, &agents, "trained.json").unwrap_err().to_string();
        for part in [
            "trained.json",
            &net.fingerprint(),
            &changed.fingerprint(),
            "fluidmas surrogate train --network NET --out FILE",
        ] {
            assert!(e.contains(part), "{part} not in: {e}");
        }
        assert_ne!(net.fingerprint(), changed.fingerprint());
    }

    #[test]
    fn the_shipped_surrogate_file_is_what_serialising_it_writes() {
        let s = Surrogate::shipped("booster_station").unwrap().expect("shipped");
        assert_eq!(serde_json::to_string(&s).unwrap(), BOOSTER_STATION_SURROGATE.trim_end());
    }

    #[test]
    fn the_shipped_surrogate_parses_and_other_networks_have_none() {
        let s = Surrogate::shipped("booster_station").unwrap().expect("shipped for the booster station");
        assert_eq!(s.network, "booster_station");
        assert!(Surrogate::shipped("booster_chain").unwrap().is_none());
        assert!(Surrogate::shipped("").unwrap().is_none());
    }

    #[test]
    fn the_sizes_of_a_plant_grow_with_its_agents_and_are_the_shipped_ones_for_the_booster_station() {
        let (net, agents) = agents::booster_station();
        let shipped = Surrogate::shipped(&net.name).unwrap().expect("shipped");
        let (sampling, options) = sizes_for_plant(&agents);
        assert_eq!((sampling, options.clone()), (shipped.sampling, shipped.training));
        assert_eq!((sampling.samples, options.hidden.as_slice(), options.epochs), (150_000, &[64, 64][..], 150));
        let sizes = |zones: usize| {
            let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(zones, 3, 1)).unwrap();
            let agents = Agents::from_network(&net, &CostWeights::default());
            let (s, o) = sizes_for_plant(&agents);
            (agents.len(), s.samples, o.hidden, o.epochs)
        };
        assert_eq!(sizes(2), (8, 150_000, vec![64, 64], 150));
        assert_eq!(sizes(10), (40, 150_000, vec![64, 64], 150));
        assert_eq!(sizes(20), (80, 160_000, vec![96, 96], 117));
        assert_eq!(sizes(50), (200, 300_000, vec![208, 208], 13));
        assert_eq!(sizes(100).3, MIN_EPOCHS);
        // The work W = S · P · E is WORK_FACTOR times the booster station's, rounded up to whole
        // epochs, or less where the epochs are capped at the booster station's.
        let work = |(n, s, h, e): (usize, usize, Vec<usize>, usize)| {
            (s * Mlp::parameter_count(&[n, h[0], h[1], n]) * e) as f64
        };
        let budget = WORK_FACTOR as f64 * work((7, 150_000, vec![64, 64], 150));
        for zones in [2, 5, 10, 20, 30] {
            let (n, s, h, e) = sizes(zones);
            let w = work((n, s, h.clone(), e));
            if e == 150 {
                assert!(w <= budget, "{zones}: {w} vs {budget}");
            } else {
                assert!(w >= budget && w - w / (e as f64) < budget, "{zones}: {w} vs {budget}");
            }
        }
    }

    #[test]
    fn a_small_fit_reaches_a_useful_r2() {
        let (net, agents) = agents::booster_station();
        let sampling = Sampling { samples: 4000, seed: 3, pump_off_probability: 0.2, ..Sampling::default() };
        let options = TrainOptions { hidden: vec![24, 24], epochs: 40, batch: 64, ..TrainOptions::default() };
        let s = Surrogate::fit(&net, &agents, &sampling, &options, &mut |_, _| {}).unwrap();
        assert!(s.r2_min > 0.9, "{:?}", s.r2);
    }
}
