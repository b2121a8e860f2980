//! Controllers by name: the catalogue `fluidmas controllers` prints and the factory
//! `fluidmas run --controller NAME` uses.

use std::path::Path;

use agents::{AgentKind, Agents};
use hydraulics::{LinkKind, Network};

use crate::Controller;
use crate::conventional::{PumpMode, conventional};
use crate::design::design_pressure_curves;

/// One parameter of a controller.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterInfo {
    pub name: &'static str,
    pub default: f64,
    pub description: &'static str,
}

/// A text-valued parameter of a controller (e.g. a file path).
#[derive(Debug, Clone, PartialEq)]
pub struct TextParameterInfo {
    pub name: &'static str,
    pub default: &'static str,
    pub description: &'static str,
}

/// One controller of the catalogue.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerInfo {
    pub name: &'static str,
    pub description: &'static str,
    pub parameters: Vec<ParameterInfo>,
    /// Parameters whose values are text, not numbers.
    pub text_parameters: Vec<TextParameterInfo>,
}

/// What a controller may be designed from: the plant model and the expected demands.
#[derive(Debug, Clone, Copy)]
pub struct DesignContext<'a> {
    pub network: &'a Network,
    pub agents: &'a Agents,
    /// Largest expected demand of each valve agent (m³/h), Q_max; 0 for pumps.
    pub max_demands: &'a [f64],
    /// Control period (s): how often the controller decides.
    pub control_period: f64,
    /// Physics step (s) of the simulated plant.
    pub dt: f64,
    /// The file the network was read from, if any: its surrogate is cached beside it
    /// ([`learning::cache`]); `None` for a built-in or generated network not on disk.
    pub network_path: Option<&'a Path>,
}

/// Default control period (s), the paper's (DESIGN.md §2).
pub const DEFAULT_CONTROL_PERIOD: f64 = 0.5;

impl<'a> DesignContext<'a> {
    /// The context for the default timing: control period [`DEFAULT_CONTROL_PERIOD`], physics
    /// step [`hydraulics::DEFAULT_DT`].
    pub fn new(network: &'a Network, agents: &'a Agents, max_demands: &'a [f64]) -> Self {
        DesignContext {
            network,
            agents,
            max_demands,
            control_period: DEFAULT_CONTROL_PERIOD,
            dt: hydraulics::DEFAULT_DT,
            network_path: None,
        }
    }

    /// This context for the network read from `path` (surrogates are cached beside it).
    pub fn read_from(self, path: &'a Path) -> Self {
        DesignContext { network_path: Some(path), ..self }
    }
}

/// Why a controller could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("unknown controller '{name}'; available: {available}")]
    UnknownController { name: String, available: String },
    #[error("controller '{name}' is planned but not implemented yet; available: {available}")]
    NotYetImplemented { name: String, available: String },
    #[error("controller '{controller}' has no parameter '{name}'; its parameters: {known}")]
    UnknownParameter { controller: String, name: String, known: String },
    #[error("parameter '{name}' of {controller} must be a number, got '{value}'")]
    NotANumber { controller: String, name: String, value: String },
    #[error("parameter '{name}' of {controller} is text ({description}), got the number {value}")]
    NotText { controller: String, name: String, value: f64, description: String },
    #[error("controller '{controller}', parameter '{name}': {rule}, got {value}")]
    BadParameter { controller: String, name: String, value: f64, rule: String },
    #[error("designing controller '{controller}': {error}")]
    Design { controller: String, error: Box<crate::design::DesignError> },
    #[error("controller '{controller}': {error}")]
    Model { controller: String, error: String },
    #[error("controller '{controller}', parameter '{name}' = '{value}': {message}")]
    BadText { controller: String, name: String, value: String, message: String },
    #[error(
        "controller '{controller}' does not apply to network '{network}': its consumers are not fed along a \
         tree, the links {} form a loop; the market's rules need one path from the source to each valve (who \
         is upstream, what a pump sells), and on a loop a valve can be left without any offer. Run \
         constant-pressure, proportional-pressure, mpc or dmpc on it instead",
        links.join(" → ")
    )]
    MeshedNetwork { controller: String, network: String, links: Vec<String> },
    #[error("controller '{controller}' does not apply to network '{network}': {reason}")]
    NotApplicable { controller: String, network: String, reason: String },
}

const SAFETY_FACTOR: ParameterInfo =
    ParameterInfo {
        name: "safety_factor", default: 1.0, description: "S in Q_design = S · Q_max, 1.0 … 1.5 typical"
    };

/// Names kept for controllers that are planned but not built: `build` answers
/// `ControlError::NotYetImplemented` for them (none at present).
const PLANNED: [&str; 0] = [];

/// The parameters of central MPC (DMPC shares them), with these defaults.
fn mpc_parameters(d: crate::mpc::MpcParams) -> Vec<ParameterInfo> {
    vec![
        ParameterInfo {
            name: "horizon",
            default: d.horizon as f64,
            description: "prediction horizon L (control steps)",
        },
        ParameterInfo {
            name: "delta",
            default: d.delta,
            description: "rate limit δ per control step (speed, opening)",
        },
        ParameterInfo {
            name: "random_starts",
            default: d.random_starts as f64,
            description: "seeded random starts per pump pattern (besides the previous plan and hold)",
        },
        ParameterInfo {
            name: "offset_gain",
            default: d.offset_gain,
            description: "β of the model-offset filter (offset-free MPC); 0: the surrogate alone",
        },
        ParameterInfo {
            name: "solver",
            default: if d.solver == crate::nlp::NlpSolver::Panoc { 0.0 } else { 1.0 },
            description: "1: SLSQP (slsqp), 0: PANOC (optimization_engine); see docs/mpc.md",
        },
        ParameterInfo {
            name: "max_iterations",
            default: d.max_iterations as f64,
            description: "solver iterations per plan",
        },
        ParameterInfo { name: "seed", default: d.seed as f64, description: "seed of the random starts" },
        ParameterInfo {
            name: "release",
            default: if d.release { 1.0 } else { 0.0 },
            description: "1: stop a pump at n_min whose head its valves throttle away (docs/mpc.md)",
        },
    ]
}

/// A parameter that must be a whole number in lo … hi.
/// `dmpc`'s `neighbourhood` when not given: the plant decides
/// ([`crate::dmpc::Neighbourhood::for_plant`]).
const NEIGHBOURHOOD_FOR_PLANT: f64 = -1.0;

fn whole(controller: &str, key: &str, value: f64, lo: f64, hi: f64) -> Result<usize, ControlError> {
    if value.fract() == 0.0 && (lo..=hi).contains(&value) {
        Ok(value as usize)
    } else {
        Err(ControlError::BadParameter {
            controller: controller.to_string(),
            name: key.into(),
            value,
            rule: format!("must be a whole number in {lo} … {hi}"),
        })
    }
}

/// A parameter that must lie in the range `ok`, described by `rule`.
fn within(controller: &str, key: &str, value: f64, ok: impl Fn(f64) -> bool, rule: &str) -> Result<f64, ControlError> {
    if value.is_finite() && ok(value) {
        Ok(value)
    } else {
        Err(ControlError::BadParameter {
            controller: controller.to_string(),
            name: key.into(),
            value,
            rule: rule.into(),
        })
    }
}

/// MPC settings from the parameter values.
fn mpc_params(controller: &str, get: &dyn Fn(&str) -> f64) -> Result<crate::mpc::MpcParams, ControlError> {
    Ok(crate::mpc::MpcParams {
        horizon: whole(controller, "horizon", get("horizon"), 1.0, 50.0)?,
        delta: within(controller, "delta", get("delta"), |d| d > 0.0 && d <= 1.0, "must be in (0, 1]")?,
        random_starts: whole(controller, "random_starts", get("random_starts"), 0.0, 100.0)?,
        offset_gain: within(
            controller,
            "offset_gain",
            get("offset_gain"),
            |b| (0.0..=1.0).contains(&b),
            "must be in [0, 1]",
        )?,
        solver: crate::nlp::NlpSolver::from_code(get("solver")).ok_or_else(|| ControlError::BadParameter {
            controller: controller.to_string(),
            name: "solver".into(),
            value: get("solver"),
            rule: "must be 0 (PANOC) or 1 (SLSQP)".into(),
        })?,
        max_iterations: whole(controller, "max_iterations", get("max_iterations"), 1.0, 10_000.0)?,
        seed: whole(controller, "seed", get("seed"), 0.0, 9.0e15)? as u64,
        release: whole(controller, "release", get("release"), 0.0, 1.0)? == 1,
    })
}

/// The text parameter of the model-based controllers: a surrogate file, or the shipped one.
const SURROGATE: TextParameterInfo = TextParameterInfo {
    name: "surrogate",
    default: "",
    description: "surrogate file (fluidmas surrogate train); empty: the shipped one, else the one cached beside the network file (trained on first use)",
};

/// What [`surrogate_for`] does where no surrogate file is given and none is shipped or cached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum OnMiss {
    /// Train one and cache it beside the network file (MPC, DMPC).
    Train,
    /// Answer [`ControlError::NotApplicable`] (the optimal benchmark, which runs without).
    Refuse,
}

/// Where a surrogate comes from, for a plant without a `surrogate=FILE`.
#[derive(Debug, Clone, PartialEq)]
pub enum SurrogateSource {
    /// The one shipped for the network (the booster station).
    Shipped,
    /// The cache file beside the network file, already trained.
    Cached(std::path::PathBuf),
    /// Trained on first use into this cache file, in about `seconds` s.
    TrainedOnFirstUse { path: std::path::PathBuf, seconds: f64 },
}

/// Progress bars of training on first use: shown, except in this crate's tests.
const PROGRESS: learning::cache::Progress =
    if cfg!(test) { learning::cache::Progress::Hidden } else { learning::cache::Progress::Bar };

fn model_error(controller: &str) -> impl Fn(learning::LearningError) -> ControlError + '_ {
    move |error| ControlError::Model { controller: controller.to_string(), error: error.to_string() }
}

/// The shipped surrogate of the network of `ctx`, if one is shipped for it and models this
/// very plant (same fingerprint).
fn shipped_for(controller: &str, ctx: &DesignContext) -> Result<Option<learning::Surrogate>, ControlError> {
    let shipped = learning::Surrogate::shipped(&ctx.network.name).map_err(model_error(controller))?;
    Ok(shipped.filter(|s| s.check(ctx.network, ctx.agents, "shipped").is_ok()))
}

/// Why a plant without a file to cache beside, nor a shipped surrogate, has no surrogate.
fn no_surrogate(controller: &str, ctx: &DesignContext) -> ControlError {
    ControlError::NotApplicable {
        controller: controller.to_string(),
        network: ctx.network.name.clone(),
        reason: "it needs a surrogate for this network, and one is shipped only for the booster station as \
                 it is; run it on a network file (its surrogate is then trained on first use and cached beside it), \
                 or train one with `fluidmas surrogate train --network NET --out FILE` and pass it as \
                 `--param surrogate=FILE`"
            .into(),
    }
}

/// Where the surrogate of `ctx`'s plant comes from when no `surrogate=FILE` is given: shipped,
/// cached beside the network file, or trained there on first use (with `on_miss` =
/// [`OnMiss::Train`]); [`ControlError::NotApplicable`] where none can be had. Trains nothing.
pub(crate) fn surrogate_source(
    controller: &str,
    ctx: &DesignContext,
    on_miss: OnMiss,
) -> Result<SurrogateSource, ControlError> {
    if shipped_for(controller, ctx)?.is_some() {
        return Ok(SurrogateSource::Shipped);
    }
    let Some(file) = ctx.network_path else { return Err(no_surrogate(controller, ctx)) };
    let path = learning::cache::cache_path(file, ctx.network);
    match learning::cache::load(file, ctx.network, ctx.agents) {
        Ok(Some(_)) => Ok(SurrogateSource::Cached(path)),
        _ if on_miss == OnMiss::Refuse => Err(no_surrogate(controller, ctx)),
        _ => {
            let (sampling, options) = learning::surrogate::sizes_for_plant(ctx.agents);
            let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
            let seconds =
                learning::surrogate::estimated_fit_seconds(ctx.network, ctx.agents, &sampling, &options, threads);
            Ok(SurrogateSource::TrainedOnFirstUse { path, seconds })
        }
    }
}

/// The surrogate file `path`; where it is empty, the shipped surrogate for the plant of `ctx`,
/// else the one cached beside its network file, trained there first where there is none (with
/// `on_miss` = [`OnMiss::Train`]). A file is checked against the agents and, where it records
/// it, the plant's fingerprint.
pub(crate) fn surrogate_for(
    controller: &str,
    path: &str,
    ctx: &DesignContext,
    on_miss: OnMiss,
) -> Result<learning::Surrogate, ControlError> {
    let model = model_error(controller);
    if !path.is_empty() {
        let s = learning::Surrogate::load(Path::new(path)).map_err(&model)?;
        s.check(ctx.network, ctx.agents, path).map_err(model)?;
        return Ok(s);
    }
    if let Some(s) = shipped_for(controller, ctx)? {
        return Ok(s);
    }
    let Some(file) = ctx.network_path else { return Err(no_surrogate(controller, ctx)) };
    match on_miss {
        OnMiss::Refuse => learning::cache::load(file, ctx.network, ctx.agents)
            .ok()
            .flatten()
            .ok_or_else(|| no_surrogate(controller, ctx)),
        OnMiss::Train => {
            let sizes = learning::surrogate::sizes_for_plant(ctx.agents);
            Ok(learning::cache::load_or_train(file, ctx.network, ctx.agents, &sizes, PROGRESS)
                .map_err(model)?
                .surrogate)
        }
    }
}

/// The policy file `path` for MADRL controller `name` (`madrl-central` | `madrl-partial`):
/// loaded, of the observation set the controller needs, and trained for the plant of `ctx`
/// ([`learning::maac::policy::Policy::check`]).
pub(crate) fn policy_for(
    name: &str,
    path: &str,
    ctx: &DesignContext,
) -> Result<learning::maac::policy::Policy, ControlError> {
    let bad = |message: String| ControlError::BadText {
        controller: name.to_string(),
        name: "policy".into(),
        value: path.to_string(),
        message,
    };
    let policy = learning::maac::policy::Policy::load(&crate::madrl::resolve(path)).map_err(|e| bad(e.to_string()))?;
    let wanted = if name == "madrl-central" { "central" } else { "partial" };
    if policy.meta.observation.name() != wanted {
        return Err(bad(format!(
            "the policy was trained with {} observations, this controller needs {wanted}",
            policy.meta.observation.name()
        )));
    }
    policy.check(ctx.network, ctx.agents).map_err(|reason| ControlError::NotApplicable {
        controller: name.to_string(),
        network: ctx.network.name.clone(),
        reason: format!("policy {path}: {reason}"),
    })?;
    Ok(policy)
}

/// Every available controller with its parameters and defaults.
pub fn catalogue() -> Vec<ControllerInfo> {
    vec![
        ControllerInfo {
            name: "uncontrolled",
            description: "pumps at full speed, valves under local PI flow control",
            parameters: vec![],
            text_parameters: vec![],
        },
        ControllerInfo {
            name: "constant-pressure",
            description: "pumps hold Δp = const designed at Q_design = S·Q_max, valves under local PI flow control",
            parameters: vec![SAFETY_FACTOR],
            text_parameters: vec![],
        },
        ControllerInfo {
            name: "optimal",
            description: "benchmark: the optimum of the global cost on the exact model, over the pump on/off patterns (all of them up to 6 pumps, by descent beyond), among the settings the actuators reach by the next sample",
            parameters: vec![ParameterInfo {
                name: "levels",
                default: 0.0,
                description: "0: continuous commands; M ≥ 2: the best on the MADRL agents' grid of M levels",
            }],
            text_parameters: vec![TextParameterInfo {
                description: "surrogate file whose optimum guides the starts; empty: the shipped or cached one (none: no guide; it trains none)",
                ..SURROGATE
            }],
        },
        ControllerInfo {
            name: "mpc",
            description: "central MPC on the learned surrogate: horizon L, rate limit δ, pump on/off patterns (all up to 4 pumps, the present one and the best one-switch neighbours beyond), multi-start",
            parameters: mpc_parameters(crate::mpc::MpcParams::default()),
            text_parameters: vec![SURROGATE],
        },
        ControllerInfo {
            name: "dmpc",
            description: "cooperative distributed MPC: each agent optimises its own plan on the surrogate, proposals exchanged over the bus",
            parameters: std::iter::once(ParameterInfo {
                name: "rounds",
                default: 4.0,
                description: "communication rounds per control step, 0 … 9 typical",
            })
            .chain(std::iter::once(ParameterInfo {
                name: "neighbourhood",
                default: NEIGHBOURHOOD_FOR_PLANT,
                description: "-1: 0 on plants of up to 4 pump zones, 1 on larger ones; 0: every agent on the plant-wide cost, all-to-all; h ≥ 1: each agent on the cost of the zones within h steps of its own, exchanging with them only (docs/mpc.md)",
            }))
            .chain(
                mpc_parameters(crate::dmpc::default_params())
                    .into_iter()
                    .filter(|p| !matches!(p.name, "random_starts" | "seed")),
            )
            .collect(),
            text_parameters: vec![SURROGATE],
        },
        ControllerInfo {
            name: "market",
            description: "agents buy and sell flow guarantees from hydraulic neighbours; PI flow control, artificial scarcity",
            parameters: vec![
                ParameterInfo {
                    name: "bidding_rounds",
                    default: 1.0,
                    description: "bidding rounds per negotiation, 1 … 5",
                },
                ParameterInfo {
                    name: "scarcity",
                    default: 0.02,
                    description: "pumps deliver this fraction less than sold",
                },
                ParameterInfo { name: "n_offers", default: 20.0, description: "flow levels per pump offer" },
                ParameterInfo {
                    name: "negotiation_period",
                    default: 0.5,
                    description: "time between negotiations (s)",
                },
                ParameterInfo {
                    name: "d_power",
                    default: 1e-4,
                    description: "price of a watt of estimated pump power",
                },
                ParameterInfo {
                    name: "downstream_first",
                    default: 1.0,
                    description: "1: buy from downstream to upstream (rule 5), 0: upstream first (Algorithm 1's comment)",
                },
                ParameterInfo {
                    name: "log_every",
                    default: crate::market::LogSampling::DEFAULT.every as f64,
                    description: "negotiation.csv keeps every N-th round (0: no log)",
                },
                ParameterInfo {
                    name: "log_max_rows",
                    default: crate::market::LogSampling::DEFAULT.max_rows as f64,
                    description: "rows of negotiation.csv at most: past them it keeps every other round it kept",
                },
            ],
            text_parameters: vec![],
        },
        ControllerInfo {
            name: "madrl-central",
            description: "MAAC agents (trained actors), each sees every agent's outputs and every valve's demand over the bus",
            parameters: vec![],
            text_parameters: vec![TextParameterInfo {
                name: "policy",
                default: crate::madrl::CENTRAL_POLICY,
                description: "policy file (fluidmas train madrl --observation central)",
            }],
        },
        ControllerInfo {
            name: "madrl-partial",
            description: "MAAC agents (trained actors), each sees its own outputs and every valve's demand over the bus",
            parameters: vec![],
            text_parameters: vec![TextParameterInfo {
                name: "policy",
                default: crate::madrl::PARTIAL_POLICY,
                description: "policy file (fluidmas train madrl --observation partial)",
            }],
        },
        ControllerInfo {
            name: "proportional-pressure",
            description: "pumps hold Δp = l_prop·Q + const designed at Q_design = S·Q_max, valves under local PI flow control",
            parameters: vec![SAFETY_FACTOR],
            text_parameters: vec![],
        },
    ]
}

fn available() -> String {
    catalogue().iter().map(|c| c.name).collect::<Vec<_>>().join(", ")
}

/// The catalogue entry of controller `name`.
pub(crate) fn controller_info(name: &str) -> Result<ControllerInfo, ControlError> {
    catalogue().into_iter().find(|c| c.name == name).ok_or_else(|| {
        if PLANNED.contains(&name) {
            ControlError::NotYetImplemented { name: name.to_string(), available: available() }
        } else {
            ControlError::UnknownController { name: name.to_string(), available: available() }
        }
    })
}

/// Check `parameters` (numbers) and `text` (text-valued) against the catalogue entry of
/// controller `name`: each names one of its parameters, of the right kind.
pub fn check_controller_parameters(
    name: &str,
    parameters: &[(String, f64)],
    text: &[(String, String)],
) -> Result<(), ControlError> {
    check_parameters(&controller_info(name)?, parameters, text)
}

fn check_parameters(
    info: &ControllerInfo,
    parameters: &[(String, f64)],
    text: &[(String, String)],
) -> Result<(), ControlError> {
    let controller = info.name.to_string();
    let number = |key: &str| info.parameters.iter().any(|p| p.name == key);
    let text_parameter = |key: &str| info.text_parameters.iter().find(|p| p.name == key);
    let unknown = |key: &str| {
        let known: Vec<&str> =
            info.parameters.iter().map(|p| p.name).chain(info.text_parameters.iter().map(|p| p.name)).collect();
        ControlError::UnknownParameter {
            controller: controller.clone(),
            name: key.to_string(),
            known: if known.is_empty() { "none".to_string() } else { known.join(", ") },
        }
    };
    for (key, value) in parameters {
        if let Some(p) = text_parameter(key) {
            return Err(ControlError::NotText {
                controller,
                name: key.clone(),
                value: *value,
                description: p.description.to_string(),
            });
        }
        if !number(key) {
            return Err(unknown(key));
        }
    }
    for (key, value) in text {
        if number(key) {
            return Err(ControlError::NotANumber { controller, name: key.clone(), value: value.clone() });
        }
        if text_parameter(key).is_none() {
            return Err(unknown(key));
        }
    }
    Ok(())
}

/// Make the controller `name` with `parameters` (others at their defaults), designed for `ctx`.
pub fn build(
    name: &str,
    parameters: &[(String, f64)],
    ctx: &DesignContext,
) -> Result<Box<dyn Controller>, ControlError> {
    build_with(name, parameters, &[], ctx)
}

/// [`build`] with text-valued parameters too (`text`: name, value).
pub fn build_with(
    name: &str,
    parameters: &[(String, f64)],
    text: &[(String, String)],
    ctx: &DesignContext,
) -> Result<Box<dyn Controller>, ControlError> {
    let info = controller_info(name)?;
    check_parameters(&info, parameters, text)?;
    crate::applicability::pumps_and_valves(name, ctx)?;
    let mut values: Vec<(String, f64)> = info.parameters.iter().map(|p| (p.name.to_string(), p.default)).collect();
    let mut texts: Vec<(String, String)> =
        info.text_parameters.iter().map(|p| (p.name.to_string(), p.default.to_string())).collect();
    for (key, value) in parameters {
        if let Some(slot) = values.iter_mut().find(|(k, _)| k == key) {
            slot.1 = *value;
        }
    }
    for (key, value) in text {
        if let Some(slot) = texts.iter_mut().find(|(k, _)| k == key) {
            slot.1 = value.clone();
        }
    }
    let get = |key: &str| values.iter().find(|(k, _)| k == key).map(|(_, v)| *v);
    let get_text = |key: &str| texts.iter().find(|(k, _)| k == key).map(|(_, v)| v.clone()).unwrap_or_default();
    match name {
        "uncontrolled" => {
            let speed = ctx
                .agents
                .pumps()
                .map(|i| match &ctx.network.links[ctx.agents.list[i].link].kind {
                    LinkKind::Pump(p) => p.speed_max,
                    _ => 1.0,
                })
                .collect();
            Ok(Box::new(conventional("uncontrolled", ctx.agents, PumpMode::Uncontrolled { speed }, values)))
        }
        "constant-pressure" | "proportional-pressure" => {
            let s = get("safety_factor").unwrap_or(1.0);
            if !(s.is_finite() && s > 0.0) {
                return Err(ControlError::BadParameter {
                    controller: name.to_string(),
                    name: "safety_factor".into(),
                    value: s,
                    rule: "must be a positive number".into(),
                });
            }
            let design_flows: Vec<f64> = ctx
                .agents
                .list
                .iter()
                .zip(ctx.max_demands)
                .map(|(a, &q)| if a.kind == AgentKind::Valve { s * q } else { 0.0 })
                .collect();
            let proportional = name == "proportional-pressure";
            let designed = design_pressure_curves(ctx.network, ctx.agents, &design_flows, proportional)
                .map_err(|error| ControlError::Design { controller: name.to_string(), error: Box::new(error) })?;
            let mut params = values;
            for (curve, d) in &designed {
                params.push((format!("{}.dp_const_bar", d.pump), curve.constant));
                params.push((format!("{}.l_prop_bar_per_m3h", d.pump), curve.slope));
                params.push((format!("{}.design_flow_m3h", d.pump), d.flow));
                params.push((format!("{}.design_speed", d.pump), d.speed));
            }
            let name: &'static str = if proportional { "proportional-pressure" } else { "constant-pressure" };
            let sets = designed.iter().map(|(_, d)| d.set).collect();
            let curves = designed.into_iter().map(|(c, _)| c).collect();
            Ok(Box::new(conventional(name, ctx.agents, PumpMode::Pressure { curves, sets }, params)))
        }
        "optimal" => {
            // Without a surrogate the benchmark still runs, from its own starts only.
            let path = get_text("surrogate");
            // It does not train one (it is exact without): shipped or cached only.
            let guide = match surrogate_for(name, &path, ctx, OnMiss::Refuse) {
                Ok(s) => Some(s),
                Err(e) if !path.is_empty() => return Err(e),
                Err(_) => None,
            };
            let optimal =
                crate::optimal::Optimal::new(ctx.network, ctx.agents, guide).reaching(ctx.control_period, ctx.dt);
            Ok(Box::new(match whole(name, "levels", get("levels").unwrap_or(0.0), 0.0, 1000.0)? {
                0 => optimal,
                1 => {
                    return Err(ControlError::BadParameter {
                        controller: name.to_string(),
                        name: "levels".into(),
                        value: 1.0,
                        rule: "must be 0 (continuous) or at least 2".into(),
                    });
                }
                m => optimal.with_levels(
                    learning::env::actions::ActionLevels::new(ctx.network, ctx.agents, m)
                        .map_err(|e| ControlError::Model { controller: name.to_string(), error: e.to_string() })?,
                ),
            }))
        }
        "mpc" => {
            let params = mpc_params(name, &|k| get(k).unwrap_or(f64::NAN))?;
            let mpc = crate::mpc::Mpc::new(
                ctx.network,
                ctx.agents,
                surrogate_for(name, &get_text("surrogate"), ctx, OnMiss::Train)?,
                params,
            );
            let ids = ctx.agents.list.iter().map(|a| a.id.clone()).collect();
            Ok(Box::new(crate::central::CentralUnit::new(Box::new(mpc), ids)))
        }
        "dmpc" => {
            let defaults = crate::dmpc::default_params();
            let value = |k: &str| match k {
                "random_starts" => defaults.random_starts as f64,
                "seed" => defaults.seed as f64,
                _ => get(k).unwrap_or(f64::NAN),
            };
            let params = mpc_params(name, &value)?;
            let rounds = whole(name, "rounds", value("rounds"), 0.0, 100.0)?;
            let neighbourhood = match value("neighbourhood") {
                v if v == NEIGHBOURHOOD_FOR_PLANT => crate::dmpc::Neighbourhood::for_plant(ctx.network, ctx.agents),
                v => match whole(name, "neighbourhood", v, 0.0, 1000.0)? {
                    0 => crate::dmpc::Neighbourhood::Plant,
                    hops => crate::dmpc::Neighbourhood::Zones { hops },
                },
            };
            Ok(Box::new(crate::dmpc::Dmpc::with_neighbourhood(
                ctx.network,
                ctx.agents,
                surrogate_for(name, &get_text("surrogate"), ctx, OnMiss::Train)?,
                params,
                rounds,
                neighbourhood,
            )))
        }
        "market" => {
            let p = |k: &str| get(k).unwrap_or(0.0);
            let bad = |key: &str, rule: &str| ControlError::BadParameter {
                controller: name.to_string(),
                name: key.into(),
                value: p(key),
                rule: rule.into(),
            };
            let whole = |key: &str, lo: f64, hi: f64| whole(name, key, p(key), lo, hi);
            let params = crate::market::MarketParams {
                bidding_rounds: whole("bidding_rounds", 1.0, 20.0)?,
                n_offers: whole("n_offers", 1.0, 1000.0)?,
                scarcity: Some(p("scarcity"))
                    .filter(|s| (0.0..0.5).contains(s))
                    .ok_or_else(|| bad("scarcity", "must be in [0, 0.5)"))?,
                negotiation_period: Some(p("negotiation_period"))
                    .filter(|t| t.is_finite() && *t > 0.0)
                    .ok_or_else(|| bad("negotiation_period", "must be a positive time (s)"))?,
                d_power: Some(p("d_power"))
                    .filter(|d| d.is_finite() && *d > 0.0)
                    .ok_or_else(|| bad("d_power", "must be > 0"))?,
                downstream_first: whole("downstream_first", 0.0, 1.0)? == 1,
                log: crate::market::LogSampling {
                    every: whole("log_every", 0.0, 1e9)? as u64,
                    max_rows: whole("log_max_rows", 1.0, 1e12)?,
                },
            };
            crate::applicability::tree_fed(name, ctx)?;
            Ok(Box::new(crate::market::Market::new(ctx.network, ctx.agents, params)))
        }
        "madrl-central" | "madrl-partial" => {
            let name: &'static str = if name == "madrl-central" { "madrl-central" } else { "madrl-partial" };
            let path = get_text("policy");
            let policy = policy_for(name, &path, ctx)?;
            let c = crate::madrl::Madrl::new(name, ctx.network, ctx.agents, policy).map_err(|message| {
                ControlError::BadText { controller: name.to_string(), name: "policy".into(), value: path, message }
            })?;
            Ok(Box::new(c))
        }
        _ => unreachable!("every catalogue entry is built above"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The booster station, its agents and their largest demands.
    fn booster() -> (hydraulics::Network, Agents, Vec<f64>) {
        let (net, agents) = agents::booster_station();
        let max = vec![0.8; agents.len()];
        (net, agents, max)
    }

    #[test]
    fn a_surrogate_file_is_loaded_checked_and_named_in_errors() {
        let (net, agents, max) = booster();
        let ctx = DesignContext::new(&net, &agents, &max);
        let dir = std::env::temp_dir().join(format!("fluidmas-registry-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("surrogate.json");
        std::fs::write(&good, learning::surrogate::BOOSTER_STATION_SURROGATE).unwrap();
        let bad = dir.join("bad.json");
        std::fs::write(&bad, "{\"network\": 3}").unwrap();
        let with = |path: &std::path::Path| vec![("surrogate".to_string(), path.display().to_string())];
        for name in ["mpc", "dmpc", "optimal"] {
            assert!(build_with(name, &[], &with(&good), &ctx).is_ok(), "{name}");
            let err = build_with(name, &[], &with(&bad), &ctx).err().expect("a bad file").to_string();
            assert!(err.contains("bad.json") && err.contains(name), "{err}");
            let err = build_with(name, &[], &with(&dir.join("none.json")), &ctx).err().expect("no file").to_string();
            assert!(err.contains("none.json"), "{err}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A generated 1-zone, 2-valve building written to a fresh folder: the folder, the network
    /// file, and the network read from it.
    fn building_on_disk(tag: &str) -> (std::path::PathBuf, std::path::PathBuf, hydraulics::Network) {
        let dir = std::env::temp_dir().join(format!("fluidmas-registry-{tag}-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        std::fs::create_dir_all(&dir).unwrap();
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(1, 2, 1)).unwrap();
        let file = dir.join("plant.toml");
        std::fs::write(&file, hydraulics::write_network(&net, "")).unwrap();
        (dir, file.clone(), hydraulics::load_network(&file).unwrap())
    }

    /// A small surrogate of `net` trained into its cache beside `file`.
    fn cache_small_surrogate(file: &Path, net: &hydraulics::Network, agents: &Agents) -> std::path::PathBuf {
        let sizes = (
            learning::Sampling { samples: 300, ..learning::Sampling::default() },
            learning::TrainOptions { hidden: vec![6, 6], epochs: 2, ..learning::TrainOptions::default() },
        );
        learning::cache::load_or_train(file, net, agents, &sizes, learning::cache::Progress::Hidden).unwrap().path
    }

    #[test]
    fn mpc_and_dmpc_use_the_cached_surrogate_beside_the_network_file() {
        let (dir, file, net) = building_on_disk("cached");
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let max = vec![0.5; agents.len()];
        let ctx = DesignContext::new(&net, &agents, &max).read_from(&file);
        let cached = cache_small_surrogate(&file, &net, &agents);
        let written = std::fs::metadata(&cached).unwrap().modified().unwrap();
        assert_eq!(surrogate_source("mpc", &ctx, OnMiss::Train), Ok(SurrogateSource::Cached(cached.clone())));
        for name in ["mpc", "dmpc", "optimal"] {
            assert!(build(name, &[], &ctx).is_ok(), "{name}");
        }
        assert_eq!(std::fs::metadata(&cached).unwrap().modified().unwrap(), written, "loaded, not trained again");
        // Without the network's file there is nothing to cache beside: a surrogate file is needed.
        let bare = DesignContext::new(&net, &agents, &max);
        let err = build("mpc", &[], &bare).err().expect("no surrogate").to_string();
        assert!(err.contains("does not apply") && err.contains("--param surrogate=FILE"), "{err}");
        assert!(build("optimal", &[], &bare).is_ok(), "the benchmark runs unguided");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_optimal_benchmark_trains_no_surrogate_and_mpc_says_it_will() {
        let (dir, file, net) = building_on_disk("first-use");
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let max = vec![0.5; agents.len()];
        let ctx = DesignContext::new(&net, &agents, &max).read_from(&file);
        assert!(build("optimal", &[], &ctx).is_ok());
        let path = learning::cache::cache_path(&file, &net);
        assert!(!path.exists(), "the benchmark trained a surrogate");
        let Ok(SurrogateSource::TrainedOnFirstUse { path: into, seconds }) =
            surrogate_source("mpc", &ctx, OnMiss::Train)
        else {
            panic!("mpc would not train")
        };
        assert_eq!(into, path);
        assert!(seconds > 1.0 && seconds < 600.0, "{seconds} s");
        assert!(surrogate_source("optimal", &ctx, OnMiss::Refuse).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_booster_station_with_a_changed_parameter_is_not_served_the_shipped_surrogate() {
        let dir = std::env::temp_dir().join(format!("fluidmas-registry-edited-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let reference = hydraulics::booster_station();
        let mut defs = reference.link_defs();
        let LinkKind::Pipe(p) = &mut defs.iter_mut().find(|d| d.id == "riser1").unwrap().kind else { panic!() };
        p.resistance *= 1.2;
        let edited = hydraulics::Network::new(reference.name.clone(), reference.nodes.clone(), defs).unwrap();
        let file = dir.join("station.toml");
        std::fs::write(&file, hydraulics::write_network(&edited, "")).unwrap();
        let net = hydraulics::load_network(&file).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let max = vec![0.8; agents.len()];
        let ctx = DesignContext::new(&net, &agents, &max);
        assert!(build("mpc", &[], &ctx).is_err(), "the shipped surrogate models another plant");
        let ctx = ctx.read_from(&file);
        assert!(matches!(surrogate_source("mpc", &ctx, OnMiss::Train), Ok(SurrogateSource::TrainedOnFirstUse { .. })));
        let cached = cache_small_surrogate(&file, &net, &agents);
        let s = surrogate_for("mpc", "", &ctx, OnMiss::Train).unwrap();
        assert_eq!(s.network_fingerprint, Some(net.fingerprint()));
        assert!(cached.exists());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_parameter_of_the_wrong_kind_says_which_kind_it_needs() {
        let (net, agents, max) = booster();
        let ctx = DesignContext::new(&net, &agents, &max);
        let text = |k: &str, v: &str| vec![(k.to_string(), v.to_string())];
        let err = build_with("constant-pressure", &[], &text("safety_factor", "abc"), &ctx).err().expect("rejected");
        assert_eq!(err.to_string(), "parameter 'safety_factor' of constant-pressure must be a number, got 'abc'");
        let err = build_with("madrl-partial", &[("policy".into(), 3.0)], &[], &ctx).err().expect("rejected");
        assert!(matches!(err, ControlError::NotText { .. }), "{err}");
        assert!(err.to_string().contains("policy") && err.to_string().contains('3'), "{err}");
        let err = build_with("constant-pressure", &[], &text("gain", "2"), &ctx).err().expect("rejected");
        assert!(matches!(err, ControlError::UnknownParameter { .. }), "{err}");
        assert!(err.to_string().contains("safety_factor"), "{err}");
        assert!(check_controller_parameters("mpc", &[("horizon".into(), 5.0)], &text("surrogate", "")).is_ok());
    }

    #[test]
    fn the_optimal_benchmark_takes_a_grid_of_levels() {
        let (net, agents, max) = booster();
        let ctx = DesignContext::new(&net, &agents, &max);
        let levels = |m: f64| build_with("optimal", &[("levels".to_string(), m)], &[], &ctx);
        let c = levels(10.0).expect("10 levels");
        assert_eq!(c.parameters(), vec![("levels".to_string(), 10.0)]);
        for bad in [1.0, 2.5, -3.0] {
            let err = levels(bad).err().expect("rejected").to_string();
            assert!(err.contains("levels"), "{err}");
        }
    }
}
