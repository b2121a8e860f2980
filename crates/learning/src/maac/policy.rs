//! Trained policies as files, and tensor files in general.
//!
//! A policy file is a safetensors file holding every agent's actor (`actor.*`, f32, stacked
//! over agents) and, in its metadata, what it was trained for: `format` =
//! `fluidmas-maac-policy`, `version`, `observation` (`central` | `partial`), `levels` (M),
//! `agents` (ids in agent order as one CSV record: an id holding a comma or a double quote is
//! quoted), `obs_dim`, `actor_hidden`, `note` (how it was made) and `network_fingerprint`
//! ([`hydraulics::Network::fingerprint`] of the plant trained on; absent in older files), and
//! the action space where it is not the levels: `delta` (Δ-actions) or `actions` = `setpoint`
//! (set points of the local loops; absent in older files, which are levels). Checkpoints use the same container with more tensors.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::Dtype;

use super::actor::ActorNet;
use super::nets::{Actors, Params, Shape, greedy};
use crate::env::ObservationSet;

pub const POLICY_FORMAT: &str = "fluidmas-maac-policy";
pub const POLICY_VERSION: &str = "1";
/// Metadata `actions` of a policy whose actions are set points of the local loops.
pub const SET_POINT_ACTIONS: &str = "setpoint";
/// Metadata `actions` of a policy whose actions are set points with proportional pump curves
/// (recorded in metadata `pump_curves`: `Δp_0,l_prop` per pump in agent order, `;`-separated).
pub const CURVE_ACTIONS: &str = "curves";

/// A file that cannot be used: names the file, the field and the value.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("{path}: field '{field}' = '{value}': {rule}")]
    Field { path: PathBuf, field: String, value: String, rule: String },
    #[error("{path}: neural network: {error}")]
    Net { path: PathBuf, error: candle_core::Error },
}

/// Named f32 tensors and string metadata, as read from a file. Both are kept sorted by name,
/// and [`TensorFile::write`] writes them in that order, so that the same content gives the same
/// bytes (a retrained policy is byte-identical).
#[derive(Debug, Clone, Default)]
pub struct TensorFile {
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    pub metadata: BTreeMap<String, String>,
}

impl TensorFile {
    pub fn insert(&mut self, name: &str, t: &Tensor) -> candle_core::Result<()> {
        let data: Vec<f32> = t.flatten_all()?.to_vec1()?;
        self.tensors.insert(name.to_string(), (t.dims().to_vec(), data));
        Ok(())
    }

    pub fn insert_params(&mut self, prefix: &str, p: &Params) -> candle_core::Result<()> {
        for (name, v) in &p.vars {
            self.insert(&format!("{prefix}{name}"), v.as_tensor())?;
        }
        Ok(())
    }

    pub fn meta(&mut self, key: &str, value: impl ToString) {
        self.metadata.insert(key.to_string(), value.to_string());
    }

    /// Writes the safetensors file: an 8-byte little-endian header length N, N bytes of JSON
    /// header (`__metadata__` first, then the tensors, every key in sorted order, padded with
    /// spaces to a multiple of 8), then the tensors' f32 data in the header's order. (The
    /// safetensors crate writes its metadata from a `HashMap`, in an order that changes from
    /// one process to the next.)
    pub fn write(&self, path: &Path) -> Result<(), PolicyError> {
        let io = |message: String| PolicyError::Io { path: path.to_path_buf(), message };
        let mut header = serde_json::Map::new();
        if !self.metadata.is_empty() {
            let meta: serde_json::Map<String, serde_json::Value> =
                self.metadata.iter().map(|(k, v)| (k.clone(), serde_json::Value::from(v.as_str()))).collect();
            header.insert("__metadata__".into(), serde_json::Value::Object(meta));
        }
        let mut offset = 0usize;
        for (name, (shape, data)) in &self.tensors {
            if shape.iter().product::<usize>() != data.len() {
                return Err(io(format!("cannot encode tensor '{name}': shape {shape:?} ≠ {} values", data.len())));
            }
            let end = offset + 4 * data.len();
            header.insert(
                name.clone(),
                serde_json::json!({ "dtype": "F32", "shape": shape, "data_offsets": [offset, end] }),
            );
            offset = end;
        }
        let mut head = serde_json::to_vec(&serde_json::Value::Object(header))
            .map_err(|e| io(format!("cannot encode the header: {e}")))?;
        head.resize(head.len().next_multiple_of(8), b' ');
        let mut bytes = Vec::with_capacity(8 + head.len() + offset);
        bytes.extend_from_slice(&(head.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&head);
        for (_, data) in self.tensors.values() {
            bytes.extend(data.iter().flat_map(|x| x.to_le_bytes()));
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| io(format!("cannot create the folder: {e}")))?;
        }
        let tmp = path.with_extension("partial");
        std::fs::write(&tmp, &bytes).map_err(|e| io(format!("cannot write: {e}")))?;
        std::fs::rename(&tmp, path).map_err(|e| io(format!("cannot write: {e}")))
    }

    pub fn read(path: &Path) -> Result<Self, PolicyError> {
        let io = |message: String| PolicyError::Io { path: path.to_path_buf(), message };
        let bytes = std::fs::read(path).map_err(|e| io(format!("cannot read the file: {e}")))?;
        let (_, header) =
            safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| io(format!("not a safetensors file: {e}")))?;
        let st =
            safetensors::SafeTensors::deserialize(&bytes).map_err(|e| io(format!("not a safetensors file: {e}")))?;
        let metadata = header.metadata().clone().unwrap_or_default().into_iter().collect();
        let mut out = TensorFile { metadata, ..Default::default() };
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(PolicyError::Field {
                    path: path.to_path_buf(),
                    field: name,
                    value: format!("{:?}", view.dtype()),
                    rule: "tensors must be F32".into(),
                });
            }
            let data = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            out.tensors.insert(name, (view.shape().to_vec(), data));
        }
        Ok(out)
    }

    /// Metadata field `key`, parsed.
    pub fn field<T: std::str::FromStr>(&self, path: &Path, key: &str) -> Result<T, PolicyError> {
        let value = self.metadata.get(key).cloned().unwrap_or_default();
        value.parse().map_err(|_| PolicyError::Field {
            path: path.to_path_buf(),
            field: key.into(),
            value,
            rule: "missing or not of the right kind".into(),
        })
    }

    /// Set every tensor of `p` from the tensors named `prefix + name`.
    pub fn load_params(&self, path: &Path, prefix: &str, p: &Params) -> Result<(), PolicyError> {
        for (name, v) in &p.vars {
            let key = format!("{prefix}{name}");
            let field = |value: String, rule: String| PolicyError::Field {
                path: path.to_path_buf(),
                field: key.clone(),
                value,
                rule,
            };
            let Some((shape, data)) = self.tensors.get(&key) else {
                return Err(field("absent".into(), "the file lacks this tensor".into()));
            };
            if shape.as_slice() != v.dims() {
                return Err(field(format!("{shape:?}"), format!("expected shape {:?}", v.dims())));
            }
            let t = Tensor::from_slice(data, shape.as_slice(), &Device::Cpu)
                .map_err(|error| PolicyError::Net { path: path.to_path_buf(), error })?;
            v.set(&t).map_err(|error| PolicyError::Net { path: path.to_path_buf(), error })?;
        }
        Ok(())
    }
}

/// What a policy was trained for.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyMeta {
    pub observation: ObservationSet,
    pub levels: usize,
    pub agents: Vec<String>,
    pub obs_dim: usize,
    pub actor_hidden: usize,
    pub note: String,
    /// [`hydraulics::Network::fingerprint`] of the plant it was trained on; `None` in older
    /// files, which are checked by agent ids alone.
    pub network_fingerprint: Option<String>,
}

/// Trained actors, for acting greedily.
#[derive(Debug, Clone)]
pub struct Policy {
    pub meta: PolicyMeta,
    actors: Actors,
    /// The step δ of Δ-actions ([`crate::env::ActionLevels::delta`]); 0: the actions are levels
    /// (metadata `delta`, absent for levels).
    pub delta: f64,
    /// The actions are set points of the agents' local loops
    /// ([`crate::env::ActionLevels::set_points`]; metadata `actions` = `setpoint`).
    pub set_points: bool,
    /// With `set_points`: the pumps' designed pressure curves (Δp_0 bar, l_prop bar per m³/h)
    /// that their actions scale ([`crate::env::ActionLevels::pressure_curves`]; metadata
    /// `actions` = `curves`, `pump_curves`); empty for constant set points.
    pub pump_curves: Vec<(f64, f64)>,
    /// With `set_points`: the spans of the valves' factors and the pumps' gains
    /// ([`crate::env::FactorSpans`]; metadata `valve_span`, `pump_span`, written where not the
    /// default ½, which a file without them holds).
    pub spans: crate::env::FactorSpans,
}

impl Policy {
    /// Actors whose actions are levels.
    pub fn new(meta: PolicyMeta, actors: Actors) -> Self {
        Policy { meta, actors, delta: 0.0, set_points: false, pump_curves: Vec::new(), spans: Default::default() }
    }

    /// The same actors, their actions Δ-actions of smallest step `delta` (0: levels).
    pub fn with_delta(self, delta: f64) -> Self {
        Policy { delta, ..self }
    }

    /// The same actors, their actions set points of the local loops (`true`) or not.
    pub fn with_set_points(self, set_points: bool) -> Self {
        Policy { set_points, ..self }
    }

    /// The same actors, their actions set points with the pumps on the pressure curves `curves`
    /// (empty: constant set points).
    pub fn with_pump_curves(self, curves: Vec<(f64, f64)>) -> Self {
        Policy { pump_curves: curves, ..self }
    }

    /// The same actors, their set points' factors of spans `spans`.
    pub fn with_spans(self, spans: crate::env::FactorSpans) -> Self {
        Policy { spans, ..self }
    }

    /// The action space the actors were trained on, for `network` and `agents`.
    pub fn action_levels(
        &self,
        network: &hydraulics::Network,
        agents: &agents::Agents,
    ) -> Result<crate::env::ActionLevels, crate::env::EnvError> {
        if self.set_points && !self.pump_curves.is_empty() {
            crate::env::ActionLevels::pressure_curves(network, agents, self.meta.levels, &self.pump_curves, self.spans)
        } else if self.set_points {
            crate::env::ActionLevels::set_points(network, agents, self.meta.levels, self.spans)
        } else if self.delta > 0.0 {
            crate::env::ActionLevels::delta(network, agents, self.meta.levels, self.delta)
        } else {
            crate::env::ActionLevels::new(network, agents, self.meta.levels)
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        let net = |error| PolicyError::Net { path: path.to_path_buf(), error };
        let mut f = TensorFile::default();
        f.insert_params("", &self.actors.params).map_err(net)?;
        f.meta("format", POLICY_FORMAT);
        f.meta("version", POLICY_VERSION);
        f.meta("observation", self.meta.observation.name());
        f.meta("levels", self.meta.levels);
        let agents = agents_record(&self.meta.agents)
            .map_err(|e| PolicyError::Io { path: path.to_path_buf(), message: e.to_string() })?;
        f.meta("agents", agents);
        f.meta("obs_dim", self.meta.obs_dim);
        f.meta("actor_hidden", self.meta.actor_hidden);
        f.meta("note", &self.meta.note);
        if let Some(print) = &self.meta.network_fingerprint {
            f.meta("network_fingerprint", print);
        }
        if self.delta > 0.0 {
            f.meta("delta", self.delta);
        }
        if self.set_points && !self.pump_curves.is_empty() {
            f.meta("actions", CURVE_ACTIONS);
            f.meta("pump_curves", curves_text(&self.pump_curves));
        } else if self.set_points {
            f.meta("actions", SET_POINT_ACTIONS);
        }
        let default = crate::env::FactorSpans::default();
        if self.set_points && self.spans.valve != default.valve {
            f.meta("valve_span", self.spans.valve);
        }
        if self.set_points && self.spans.pump != default.pump {
            f.meta("pump_span", self.spans.pump);
        }
        f.write(path)
    }

    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let f = TensorFile::read(path)?;
        let bad = |field: &str, value: &str, rule: &str| PolicyError::Field {
            path: path.to_path_buf(),
            field: field.into(),
            value: value.into(),
            rule: rule.into(),
        };
        let format: String = f.field(path, "format")?;
        if format != POLICY_FORMAT {
            return Err(bad("format", &format, &format!("must be {POLICY_FORMAT}")));
        }
        let version: String = f.field(path, "version")?;
        if version != POLICY_VERSION {
            return Err(bad("version", &version, &format!("this build reads version {POLICY_VERSION}")));
        }
        let observation: String = f.field(path, "observation")?;
        let observation = ObservationSet::parse(&observation)
            .ok_or_else(|| bad("observation", &observation, "must be central or partial"))?;
        let agents: String = f.field(path, "agents")?;
        let agents = parse_agents_record(&agents)
            .ok_or_else(|| bad("agents", &agents, "must be the agent ids, one CSV record"))?;
        let meta = PolicyMeta {
            observation,
            levels: f.field(path, "levels")?,
            obs_dim: f.field(path, "obs_dim")?,
            actor_hidden: f.field(path, "actor_hidden")?,
            note: f.metadata.get("note").cloned().unwrap_or_default(),
            network_fingerprint: f.metadata.get("network_fingerprint").cloned(),
            agents,
        };
        for (field, v) in [("levels", meta.levels), ("obs_dim", meta.obs_dim), ("actor_hidden", meta.actor_hidden)] {
            if v == 0 || v > 100_000 {
                return Err(bad(field, &v.to_string(), "must be a size in 1 … 100000"));
            }
        }
        let shape = Shape { agents: meta.agents.len(), obs_dim: meta.obs_dim, actions: meta.levels };
        let actors = Actors::new(shape, meta.actor_hidden, &mut ChaCha8Rng::seed_from_u64(0))
            .map_err(|error| PolicyError::Net { path: path.to_path_buf(), error })?;
        f.load_params(path, "", &actors.params)?;
        let delta = match f.metadata.get("delta") {
            None => 0.0,
            Some(text) => text
                .parse::<f64>()
                .ok()
                .filter(|d| d.is_finite() && *d > 0.0 && *d <= 1.0)
                .ok_or_else(|| bad("delta", text, "must be a step in (0, 1]"))?,
        };
        let (set_points, curves) = match f.metadata.get("actions").map(String::as_str) {
            None | Some("levels") => (false, false),
            Some(SET_POINT_ACTIONS) if delta == 0.0 => (true, false),
            Some(CURVE_ACTIONS) if delta == 0.0 => (true, true),
            Some(text) => {
                return Err(bad("actions", text, "must be levels, setpoint or curves (set points take no delta)"));
            }
        };
        let pump_curves = if curves {
            let text: String = f.field(path, "pump_curves")?;
            parse_curves(&text).ok_or_else(|| {
                bad(
                    "pump_curves",
                    &text,
                    "must be Δp_0,l_prop (bar, bar per m³/h; finite, ≥ 0) per pump, ';'-separated",
                )
            })?
        } else {
            Vec::new()
        };
        let mut spans = crate::env::FactorSpans::default();
        for (field, slot) in [("valve_span", &mut spans.valve), ("pump_span", &mut spans.pump)] {
            if let Some(text) = f.metadata.get(field) {
                *slot = text
                    .parse::<f64>()
                    .ok()
                    .filter(|s| s.is_finite() && *s > 0.0 && *s < 1.0)
                    .ok_or_else(|| bad(field, text, "must be a span in (0, 1)"))?;
            }
        }
        Ok(Policy { meta, actors, delta, set_points, pump_curves, spans })
    }

    /// Check that the policy was trained for `network` with exactly these agents, in this order,
    /// and — where the file records one — for the plant of the same fingerprint; the error says
    /// how to train one for it.
    pub fn check(&self, network: &hydraulics::Network, agents: &agents::Agents) -> Result<(), String> {
        let train = "train one for it with `fluidmas train madrl --network NET --out DIR`";
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        if self.meta.agents != ids {
            return Err(format!(
                "the policy was trained for agents {}, network '{}' has {}: it belongs to another plant; {train}",
                id_list(&self.meta.agents),
                network.name,
                id_list(&ids)
            ));
        }
        if let Some(trained) = self.meta.network_fingerprint.as_deref() {
            let now = network.fingerprint();
            if trained != now {
                return Err(format!(
                    "the policy was trained on a network of fingerprint {trained}, but the parameters of \
                     network '{}' give fingerprint {now}: it belongs to another plant; retrain: {train}",
                    network.name
                ));
            }
        }
        Ok(())
    }

    /// Agent `i`'s own actor (index in [`PolicyMeta::agents`]), for its own program.
    pub fn actor(&self, i: usize) -> candle_core::Result<AgentActor> {
        Ok(AgentActor { actor: ActorNet::of_agent(&self.actors.params, i)? })
    }

    /// Each agent's most probable action for observations `agents × obs_dim`.
    pub fn act(&self, observations: &[f32]) -> candle_core::Result<Vec<usize>> {
        let n = self.meta.agents.len();
        let obs = Tensor::from_slice(observations, (n, 1, self.meta.obs_dim), &Device::Cpu)?;
        Ok(greedy(&self.actors.logits(&obs)?)?.into_iter().map(|a| a as usize).collect())
    }
}

/// One agent's actor of a [`Policy`] ([`Policy::actor`]): its weights copied out of the
/// policy's tensors once, its forward pass hand-written ([`ActorNet`], on the caller's thread).
pub struct AgentActor {
    actor: ActorNet,
}

impl AgentActor {
    /// Its most probable action for its observation (`obs_dim` numbers).
    pub fn act(&self, observation: &[f32]) -> candle_core::Result<usize> {
        self.actor.act(observation)
    }
}

/// Agent ids for a message: all of them up to 8, else the first 4, `…` and the last 2 with the
/// count (a 1,000-agent plant's ids do not fit an error line).
/// Pump curves as metadata text: `Δp_0,l_prop` per pump, `;`-separated (shortest round-trip
/// decimals, so that they read back bit for bit).
fn curves_text(curves: &[(f64, f64)]) -> String {
    curves.iter().map(|(c, s)| format!("{c},{s}")).collect::<Vec<_>>().join(";")
}

/// The pump curves of [`curves_text`]; `None` where one is not two finite numbers ≥ 0.
fn parse_curves(text: &str) -> Option<Vec<(f64, f64)>> {
    text.split(';')
        .map(|pair| {
            let (c, s) = pair.split_once(',')?;
            let (c, s): (f64, f64) = (c.trim().parse().ok()?, s.trim().parse().ok()?);
            (c.is_finite() && s.is_finite() && c >= 0.0 && s >= 0.0).then_some((c, s))
        })
        .collect()
}

fn id_list(ids: &[String]) -> String {
    if ids.len() <= 8 {
        ids.join(",")
    } else {
        format!("{},…,{} ({} agents)", ids[..4].join(","), ids[ids.len() - 2..].join(","), ids.len())
    }
}

/// The agent ids as one CSV record, without its line end.
fn agents_record(ids: &[String]) -> Result<String, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(ids)?;
    let bytes = w.into_inner().map_err(|e| csv::Error::from(e.into_error()))?;
    Ok(String::from_utf8_lossy(&bytes).trim_end_matches('\n').to_string())
}

/// The agent ids of one CSV record; `None` unless `text` is exactly one record.
fn parse_agents_record(text: &str) -> Option<Vec<String>> {
    let mut reader = csv::ReaderBuilder::new().has_headers(false).from_reader(text.as_bytes());
    let mut records = reader.records();
    let ids = records.next()?.ok()?;
    records.next().is_none().then(|| ids.iter().map(str::to_string).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{EnvConfig, MultiAgentEnv, Task};
    use rand::RngExt;

    #[test]
    fn two_writes_of_the_same_content_give_the_same_bytes_and_read_back() {
        let dir = std::env::temp_dir().join(format!("fluidmas-tensorfile-{}", std::process::id()));
        let (a, b) = (dir.join("a.safetensors"), dir.join("b.safetensors"));
        let fill = |keys: &[&str]| {
            let mut f = TensorFile::default();
            for (k, key) in keys.iter().enumerate() {
                f.tensors.insert(format!("t.{key}"), (vec![2, 3], (0..6).map(|x| (x + k) as f32 * 0.5).collect()));
                f.meta(key, format!("value {k}"));
            }
            f
        };
        // the same content inserted in two orders
        fill(&["zeta", "alpha", "mid", "beta", "omega"]).write(&a).unwrap();
        let mut g = fill(&["zeta", "alpha", "mid", "beta", "omega"]);
        g.metadata = g.metadata.into_iter().rev().collect();
        g.write(&b).unwrap();
        let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert_eq!(x, y, "same content, same bytes");
        let back = TensorFile::read(&a).unwrap();
        assert_eq!(back.tensors, g.tensors);
        assert_eq!(back.metadata, g.metadata);
        assert_eq!(back.tensors["t.mid"].1, vec![1.0, 1.5, 2.0, 2.5, 3.0, 3.5]);
        // the safetensors crate reads it
        let st = safetensors::SafeTensors::deserialize(&x).unwrap();
        assert_eq!(st.tensor("t.beta").unwrap().shape(), &[2, 3]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_long_agent_list_is_shortened_in_messages() {
        let ids = |n: usize| (1..=n).map(|k| format!("a{k}")).collect::<Vec<_>>();
        assert_eq!(id_list(&ids(3)), "a1,a2,a3");
        assert_eq!(id_list(&ids(8)), "a1,a2,a3,a4,a5,a6,a7,a8");
        assert_eq!(id_list(&ids(100)), "a1,a2,a3,a4,…,a99,a100 (100 agents)");
    }

    #[test]
    fn each_agents_own_actor_chooses_as_the_policy_does_for_it() {
        let (agents, obs_dim) = (5, 7);
        let shape = Shape { agents, obs_dim, actions: 9 };
        let actors = Actors::new(shape, 16, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
        let meta = PolicyMeta {
            observation: ObservationSet::Partial,
            levels: 9,
            agents: (0..agents).map(|i| format!("a{i}")).collect(),
            obs_dim,
            actor_hidden: 16,
            note: String::new(),
            network_fingerprint: None,
        };
        let policy = Policy::new(meta, actors);
        let own: Vec<AgentActor> = (0..agents).map(|i| policy.actor(i).unwrap()).collect();
        for k in 0..20 {
            let obs: Vec<f32> = (0..agents * obs_dim).map(|j| ((j * 7 + k * 13) % 17) as f32 / 8.0 - 1.0).collect();
            let all = policy.act(&obs).unwrap();
            for (i, actor) in own.iter().enumerate() {
                assert_eq!(actor.act(&obs[i * obs_dim..][..obs_dim]).unwrap(), all[i], "agent {i}, case {k}");
            }
        }
    }

    #[test]
    fn agent_ids_with_commas_and_quotes_survive_the_policy_file() {
        let plain: Vec<String> = ["pump1", "pump2", "valve1"].map(String::from).to_vec();
        assert_eq!(agents_record(&plain).unwrap(), "pump1,pump2,valve1", "plain ids: the shipped files' format");
        let ids: Vec<String> = ["pump1", "pump \"2\", upper", "valve,1"].map(String::from).to_vec();
        assert_eq!(agents_record(&ids).unwrap(), r#"pump1,"pump ""2"", upper","valve,1""#);
        let shape = Shape { agents: ids.len(), obs_dim: 4, actions: 3 };
        let actors = Actors::new(shape, 8, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let meta = PolicyMeta {
            observation: ObservationSet::Partial,
            levels: 3,
            agents: ids.clone(),
            obs_dim: 4,
            actor_hidden: 8,
            note: String::new(),
            network_fingerprint: None,
        };
        let path = std::env::temp_dir().join(format!("fluidmas-policy-ids-{}.safetensors", std::process::id()));
        Policy::new(meta, actors).save(&path).unwrap();
        let loaded = Policy::load(&path);
        std::fs::remove_file(&path).unwrap();
        assert_eq!(loaded.unwrap().meta.agents, ids);
        assert_eq!(parse_agents_record("a,b\nc"), None, "two records");
    }

    #[test]
    fn a_policy_is_refused_for_another_plant_or_one_whose_parameters_changed() {
        let (net, agents) = agents::booster_station();
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let shape = Shape { agents: ids.len(), obs_dim: 4, actions: 3 };
        let actors = Actors::new(shape, 8, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let meta = PolicyMeta {
            observation: ObservationSet::Partial,
            levels: 3,
            agents: ids,
            obs_dim: 4,
            actor_hidden: 8,
            note: String::new(),
            network_fingerprint: Some(net.fingerprint()),
        };
        let path = std::env::temp_dir().join(format!("fluidmas-policy-print-{}.safetensors", std::process::id()));
        Policy::new(meta, actors).save(&path).unwrap();
        let policy = Policy::load(&path);
        std::fs::remove_file(&path).unwrap();
        let policy = policy.unwrap();
        assert_eq!(policy.meta.network_fingerprint, Some(net.fingerprint()), "read back");
        assert_eq!(policy.delta, 0.0, "actions are levels unless the file says delta");
        policy.clone().with_delta(0.05).save(&path).unwrap();
        let delta = Policy::load(&path).map(|p| p.delta);
        std::fs::remove_file(&path).unwrap();
        assert_eq!(delta.unwrap(), 0.05, "Δ-actions read back");
        assert!(!policy.set_points, "an older file (no `actions`) is levels");
        policy.clone().with_set_points(true).save(&path).unwrap();
        let loaded = Policy::load(&path);
        std::fs::remove_file(&path).unwrap();
        let loaded = loaded.unwrap();
        assert!(loaded.set_points && loaded.delta == 0.0, "set points read back");
        assert!(loaded.action_levels(&net, &agents).unwrap().is_set_points());
        // pump curves read back bit for bit and give the same action space
        let curves = vec![(0.137_065_32, 0.058_174_509_570_621_626), (0.156_646_08, 7.915e-4)];
        policy.clone().with_set_points(true).with_pump_curves(curves.clone()).save(&path).unwrap();
        let loaded = Policy::load(&path);
        let text = TensorFile::read(&path).unwrap().metadata;
        std::fs::remove_file(&path).unwrap();
        let loaded = loaded.unwrap();
        assert_eq!((text["actions"].as_str(), loaded.pump_curves.clone()), (CURVE_ACTIONS, curves.clone()));
        assert_eq!(
            loaded.action_levels(&net, &agents).unwrap(),
            crate::env::ActionLevels::pressure_curves(&net, &agents, 3, &curves, Default::default()).unwrap()
        );
        assert!(!text.contains_key("valve_span") && !text.contains_key("pump_span"), "default spans: no field");
        // spans read back and give the same action space
        let spans = crate::env::FactorSpans { valve: 0.1, pump: 0.25 };
        policy.clone().with_set_points(true).with_pump_curves(curves.clone()).with_spans(spans).save(&path).unwrap();
        let loaded = Policy::load(&path);
        std::fs::remove_file(&path).unwrap();
        let loaded = loaded.unwrap();
        assert_eq!(loaded.spans, spans);
        assert_eq!(
            loaded.action_levels(&net, &agents).unwrap(),
            crate::env::ActionLevels::pressure_curves(&net, &agents, 3, &curves, spans).unwrap()
        );
        assert_eq!(parse_curves("0.1,0.05;-1,0"), None, "a negative Δp_0");
        assert_eq!(parse_curves("0.1"), None, "one number");
        let mut f = TensorFile::default();
        f.insert_params("", &policy.actors.params).unwrap();
        for (k, v) in [("format", POLICY_FORMAT), ("version", POLICY_VERSION), ("observation", "partial")] {
            f.meta(k, v);
        }
        for (k, v) in [("levels", "3"), ("obs_dim", "4"), ("actor_hidden", "8"), ("actions", "bogus")] {
            f.meta(k, v);
        }
        f.meta("agents", agents_record(&policy.meta.agents).unwrap());
        f.write(&path).unwrap();
        let e = Policy::load(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(e.contains("actions") && e.contains("bogus"), "{e}");
        f.meta("actions", SET_POINT_ACTIONS);
        f.meta("valve_span", "1.5");
        f.write(&path).unwrap();
        let e = Policy::load(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(e.contains("valve_span") && e.contains("1.5"), "{e}");
        f.metadata.remove("valve_span");
        // curves without their `pump_curves` field: an error naming it
        f.meta("actions", CURVE_ACTIONS);
        f.write(&path).unwrap();
        let e = Policy::load(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(e.contains("pump_curves"), "{e}");
        assert!(policy.check(&net, &agents).is_ok());
        // One pipe resistance changed.
        let mut defs = net.link_defs();
        let pipe = defs.iter().position(|d| matches!(d.kind, hydraulics::LinkKind::Pipe(_))).unwrap();
        if let hydraulics::LinkKind::Pipe(p) = &mut defs[pipe].kind {
            p.resistance *= 2.0;
        }
        let changed = hydraulics::Network::new(net.name.clone(), net.nodes.clone(), defs).unwrap();
        let e = policy.check(&changed, &agents).unwrap_err();
        for part in [net.fingerprint(), changed.fingerprint(), "fluidmas train madrl --network NET".into()] {
            assert!(e.contains(&part), "{part} not in: {e}");
        }
        // Without a fingerprint (an older file): agent ids alone.
        let old = Policy { meta: PolicyMeta { network_fingerprint: None, ..policy.meta.clone() }, ..policy.clone() };
        assert!(old.check(&changed, &agents).is_ok());
        // Another plant's agents.
        let chain = hydraulics::generate::booster_chain(3, 2, 1.0);
        let chain_agents = agents::Agents::from_network(&chain, &agents::CostWeights::default());
        let e = old.check(&chain, &chain_agents).unwrap_err();
        assert!(e.contains("another plant") && e.contains("fluidmas train madrl --network NET"), "{e}");
    }

    /// On both shipped policies: observations of the booster station under the policy itself
    /// (each agent's own, 240 control periods = 2 min) and seeded perturbations of them.
    #[test]
    fn the_hand_written_actor_gives_the_candle_actors_logits_and_actions_on_the_shipped_policies() {
        for set in ["partial", "central"] {
            let file = format!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/policies/madrl-{}.safetensors"), set);
            let policy = Policy::load(std::path::Path::new(&file)).unwrap();
            let n = policy.meta.agents.len();
            let d = policy.meta.obs_dim;
            let own: Vec<ActorNet> = (0..n).map(|i| ActorNet::of_agent(&policy.actors.params, i).unwrap()).collect();
            let config = EnvConfig { observation: policy.meta.observation, ..EnvConfig::default() };
            let mut env = MultiAgentEnv::new(hydraulics::booster_station(), config).unwrap();
            env.reset(3).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let (mut compared, mut worst, mut ties) = (0, 0.0f32, 0);
            for period in 0..240 {
                let seen = env.observations().to_vec();
                for case in 0..4 {
                    let obs: Vec<f32> = if case == 0 {
                        seen.clone()
                    } else {
                        seen.iter().map(|o| o + 0.2 * (2.0 * rng.random::<f32>() - 1.0)).collect()
                    };
                    let tensor = Tensor::from_slice(&obs, (n, 1, d), &Device::Cpu).unwrap();
                    let candle: Vec<f32> =
                        policy.actors.logits(&tensor).unwrap().flatten_all().unwrap().to_vec1().unwrap();
                    let chosen = policy.act(&obs).unwrap();
                    for i in 0..n {
                        let z = own[i].logits(&obs[i * d..][..d]).unwrap();
                        let reference = &candle[i * z.len()..][..z.len()];
                        for (a, b) in z.iter().zip(reference) {
                            worst = worst.max((a - b).abs() / b.abs().max(1.0));
                        }
                        let mine = own[i].act(&obs[i * d..][..d]).unwrap();
                        if mine != chosen[i] {
                            // Only where the two best logits are within rounding.
                            let gap = (reference[mine] - reference[chosen[i]]).abs();
                            assert!(
                                gap < 1e-5,
                                "{set}, period {period}, agent {i}: {mine} ≠ {} (gap {gap})",
                                chosen[i]
                            );
                            ties += 1;
                        }
                        compared += 1;
                    }
                }
                let done = env.step(&policy.act(&seen).unwrap()).unwrap().done;
                if done {
                    env.reset(period as u64).unwrap();
                }
            }
            assert!(worst < 1e-5, "{set}: logits differ by {worst} (relative to max(1, |z|))");
            assert_eq!(ties, 0, "{set}: {ties} of {compared} argmax ties flipped");
        }
    }
}
