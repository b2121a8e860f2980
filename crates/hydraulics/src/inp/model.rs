//! [`InpModel`]: an `.inp` file as the one network model, the extended-period schedule, and the
//! rest of the file; [`read_inp`] and [`write_inp`] convert between them and the file's units.

use std::path::Path;

use super::error::InpError;
use super::records::{InpFile, InpWarning, Options};
use super::units::{PressureUnits, UnitSystem};
use crate::network::Network;
use crate::period::Schedule;
use crate::units::BAR_PER_METRE;

/// An `.inp` network in fluidmas's units (Q m³/h, p and heads bar, z and lengths m, P W, t s).
#[derive(Debug, Clone)]
pub struct InpModel {
    /// Nodes, links and hydraulic options. A junction's demand is its demand at the start of
    /// the run (base × pattern at the pattern start × demand multiplier, over its categories).
    pub network: Network,
    /// Patterns, demand categories (base demands in m³/h), head and speed patterns, simple
    /// controls and times, for [`crate::period::run`].
    pub schedule: Schedule,
    /// What the model does not hold and the writer gives back: title, `[OPTIONS]` (the flow,
    /// pressure and head-loss units the file is written in, the solver options fluidmas does not
    /// apply), `[TIMES]`, `[ENERGY]` prices, coordinates, vertices, tags and the kept sections.
    /// Its element lists (junctions, pipes, …) are empty.
    pub layout: InpFile,
    /// What the file holds that fluidmas reads but does not apply.
    pub warnings: Vec<InpWarning>,
}

impl InpModel {
    /// A network of fluidmas's own (e.g. a `.toml` plant) with no schedule, to be written in
    /// CMH, metres and the head-loss formula of its pipes.
    pub fn from_network(network: Network) -> InpModel {
        let mut layout = InpFile::default();
        layout.title.push(network.name.clone());
        layout.options = Options { flow_units: super::units::FlowUnits::Cmh, ..Options::default() };
        InpModel { network, schedule: Schedule::default(), layout, warnings: vec![] }
    }
}

/// Read an `.inp` file into the model.
pub fn read_inp(path: &Path) -> Result<InpModel, InpError> {
    let file = super::parse::read_inp_file(path)?;
    super::to_model::to_model(&file, path)
}

/// Read `.inp` text into the model; `origin` names the source in errors and the network.
pub fn read_inp_text(text: &str, origin: &Path) -> Result<InpModel, InpError> {
    let file = super::parse::parse_inp(text, origin)?;
    super::to_model::to_model(&file, origin)
}

/// The `.inp` text of a model, in the flow unit of `model.layout.options`. An error names a
/// component EPANET cannot describe (see `docs/inp-format.md`).
pub fn write_inp(model: &InpModel) -> Result<String, InpError> {
    let file = super::from_model::from_model(model)?;
    Ok(super::write::write_inp_file(&file))
}

/// The factors from a file's units to fluidmas's: a value in the file times the factor is the
/// value in the model.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Scale {
    pub system: UnitSystem,
    /// m per ft or m (lengths, elevations, levels, tank diameters).
    pub length: f64,
    /// bar per ft or m of head.
    pub head: f64,
    /// m per in or mm (pipe and valve diameters).
    pub diameter: f64,
    /// mm per millifoot or mm (Darcy–Weisbach roughness).
    pub roughness_mm: f64,
    /// m³/h per flow unit.
    pub flow: f64,
    /// bar per pressure unit (PRV/PSV/PBV settings, pressure controls, PDA pressures).
    pub pressure: f64,
    /// bar per psi (US) or m (SI): the pressure of an emitter coefficient, whatever
    /// `[OPTIONS] PRESSURE` says (EPANET's `convertunits`).
    pub emitter_pressure: f64,
    /// W per hp or kW.
    pub power: f64,
}

impl Scale {
    pub fn of(options: &Options) -> Scale {
        let system = options.system();
        let sg = options.specific_gravity;
        let emitter_units = match system {
            UnitSystem::Us => PressureUnits::Psi,
            UnitSystem::Si => PressureUnits::Meters,
        };
        Scale {
            system,
            length: system.length_to_m(),
            head: system.length_to_m() * BAR_PER_METRE,
            diameter: system.diameter_to_m(),
            roughness_mm: system.roughness_to_m() * 1e3,
            flow: options.flow_units.to_m3_per_h(),
            pressure: options.pressure().to_bar(sg),
            emitter_pressure: emitter_units.to_bar(sg),
            power: system.power_to_w(),
        }
    }

    /// m³ per ft³ or m³.
    pub fn volume(&self) -> f64 {
        self.length.powi(3)
    }
}
