//! EPANET's `.inp` network format: read, write, and (see `docs/inp-format.md`) what of it
//! fluidmas applies.
//!
//! [`parse_inp`] reads the text into an [`InpFile`], a typed and lossless reading in the file's
//! own units: every section a hydraulic run needs is typed; the sections fluidmas does not model
//! (`[QUALITY] [REACTIONS] [SOURCES] [MIXING] [REPORT] [LABELS] [BACKDROP] [RULES] [LEAKAGE]
//! [ROUGHNESS]`) are kept verbatim and named by [`InpFile::warnings`]. [`write_inp_file`] gives
//! text that EPANET reads back, and that [`parse_inp`] reads to an equal [`InpFile`].
//!
//! ```
//! let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/epanet/Net1.inp"))?;
//! let file = hydraulics::inp::parse_inp(&text, std::path::Path::new("Net1.inp"))?;
//! assert_eq!(file.pipes.len(), 12);
//! let again = hydraulics::inp::parse_inp(&hydraulics::inp::write_inp_file(&file), std::path::Path::new("again.inp"))?;
//! assert_eq!(again, file);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod error;
mod from_model;
mod lex;
mod model;
mod parse;
mod records;
mod section;
mod to_model;
pub mod units;
mod write;

pub use error::InpError;
pub use from_model::{LUMPED_BORE, PUMP_TABLE_POINTS};
pub use model::{InpModel, is_inp, read_inp, read_inp_text, write_inp};
pub use parse::{parse_inp, read_inp_file};
pub use records::{
    ACCURACY_RANGE, Control, ControlCondition, Coordinate, Curve, CurveKind, Demand, DemandModel, Emitter, Energy,
    HeadlossFormula, InpFile, InpWarning, Junction, KeptSection, LinkAction, MIN_PDA_PRESSURE_DIFFERENCE, Options,
    Pattern, Pipe, PipeStatus, Pump, PumpCurve, PumpEnergy, Reservoir, Statistic, Status, Tag, TagObject, Tank, Times,
    Unbalanced, Valve, ValveKind, Vertex,
};
pub use section::Section;
pub use units::{FlowUnits, PressureUnits, UnitSystem};
pub use write::write_inp_file;

#[cfg(test)]
mod tests;
