//! `.inp` text → [`InpFile`], with EPANET 2.2/2.3's rules (`input2.c`, `input3.c`): sections in
//! any order and repeated, keywords by prefix in any case, optional fields with EPANET's
//! defaults, patterns and curves continued over lines with the same id.
//!
//! The text is first split into its sections; then `[OPTIONS]` is read (the flow unit and the
//! head-loss formula fix the defaults of pipes), patterns and curves, nodes, links, and the
//! sections that refer to them — so every reference is checked against what the file defines,
//! wherever in the file it is.

use std::collections::HashMap;
use std::path::Path;

use super::error::{Fault, InpError};
use super::lex::{Line, hours_to_seconds, is_keyword, number, parse_hours, parse_number};
use super::records::*;
use super::section::Section;
use super::units::{FlowUnits, PressureUnits, UnitSystem};

/// EPANET's longest id (MAXID).
const MAX_ID_LENGTH: usize = 31;
/// The most fields EPANET reads from a line (MAXTOKS); it drops the rest without a word.
const MAX_FIELDS: usize = 40;

/// Read `.inp` text; `origin` names the file in errors.
pub fn parse_inp(text: &str, origin: &Path) -> Result<InpFile, InpError> {
    let mut reader = Reader::split(text, origin)?;
    reader.read_all()?;
    Ok(reader.file)
}

/// Read an `.inp` file from disk.
pub fn read_inp_file(path: &Path) -> Result<InpFile, InpError> {
    let bytes = std::fs::read(path).map_err(|error| InpError::Io { path: path.to_path_buf(), error })?;
    parse_inp(&String::from_utf8_lossy(&bytes), path)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NodeType {
    Junction,
    Reservoir,
    Tank,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LinkType {
    Pipe,
    CheckValve,
    Pump,
    Valve(ValveKind),
}

struct Reader<'a> {
    origin: &'a Path,
    lines: HashMap<Section, Vec<Line>>,
    file: InpFile,
    nodes: HashMap<String, NodeType>,
    links: HashMap<String, LinkType>,
    patterns: HashMap<String, usize>,
    curves: HashMap<String, usize>,
}

impl<'a> Reader<'a> {
    /// Split the text into its sections; title and kept sections are stored at once.
    fn split(text: &str, origin: &'a Path) -> Result<Reader<'a>, InpError> {
        let mut reader = Reader {
            origin,
            lines: HashMap::new(),
            file: InpFile::default(),
            nodes: HashMap::new(),
            links: HashMap::new(),
            patterns: HashMap::new(),
            curves: HashMap::new(),
        };
        let mut current: Option<Section> = None;
        for (index, raw) in text.lines().enumerate() {
            let line = Line::new(index + 1, raw);
            let Some(first) = line.tokens.first() else {
                if let (Some(s), false) = (current, line.raw.trim().is_empty())
                    && let Some(kept) = reader.file.kept.last_mut().filter(|k| k.section == s)
                {
                    kept.lines.push(line.raw);
                }
                continue;
            };
            if first.starts_with('[') {
                let Some(section) = Section::from_header(first) else {
                    let fault = Fault::new(
                        "section header",
                        first,
                        "is not an EPANET section; the sections are [TITLE] [JUNCTIONS] [RESERVOIRS] [TANKS] \
                         [PIPES] [PUMPS] [VALVES] [DEMANDS] [PATTERNS] [CURVES] [EMITTERS] [STATUS] [CONTROLS] \
                         [RULES] [ENERGY] [OPTIONS] [TIMES] [REPORT] [QUALITY] [REACTIONS] [SOURCES] [MIXING] \
                         [LEAKAGE] [ROUGHNESS] [COORDINATES] [VERTICES] [LABELS] [BACKDROP] [TAGS] [END]",
                    );
                    return Err(fault.at(origin, line.number, current));
                };
                if section == Section::End {
                    break;
                }
                current = Some(section);
                if section.kept_because().is_some() {
                    reader.file.kept.push(KeptSection { section, lines: vec![] });
                }
                continue;
            }
            match current {
                None => {
                    let fault = Fault::new(
                        "line",
                        first,
                        "comes before the first section header; start the file with [TITLE] or another section",
                    );
                    return Err(fault.at(origin, line.number, None));
                }
                Some(Section::Title) => reader.file.title.push(raw.trim().to_string()),
                Some(s) if s.kept_because().is_some() => {
                    if let Some(kept) = reader.file.kept.last_mut() {
                        kept.lines.push(line.raw);
                    }
                }
                Some(s) => {
                    if let Some(extra) = line.tokens.get(MAX_FIELDS) {
                        let fault = Fault::new(
                            "field 41",
                            extra,
                            "is past the 40 fields EPANET reads from a line (it would drop it); split the line",
                        );
                        return Err(fault.at(origin, line.number, current));
                    }
                    reader.lines.entry(s).or_default().push(line)
                }
            }
        }
        Ok(reader)
    }

    /// Read every typed section, in the order their references need.
    fn read_all(&mut self) -> Result<(), InpError> {
        self.each(Section::Options, Reader::option)?;
        self.each(Section::Times, Reader::time)?;
        self.each(Section::Patterns, Reader::pattern)?;
        self.each(Section::Curves, Reader::curve)?;
        self.each(Section::Junctions, Reader::junction)?;
        self.each(Section::Reservoirs, Reader::storage)?;
        self.each(Section::Tanks, Reader::storage)?;
        self.each(Section::Pipes, Reader::pipe)?;
        self.each(Section::Pumps, Reader::pump)?;
        self.each(Section::Valves, Reader::valve)?;
        self.each(Section::Demands, Reader::demand)?;
        self.each(Section::Emitters, Reader::emitter)?;
        self.each(Section::Status, Reader::status)?;
        self.each(Section::Controls, Reader::control)?;
        self.each(Section::Energy, Reader::energy)?;
        self.each(Section::Coordinates, Reader::coordinate)?;
        self.each(Section::Vertices, Reader::vertex)?;
        self.each(Section::Tags, Reader::tag)?;
        Ok(())
    }

    fn each(&mut self, section: Section, read: fn(&mut Self, &Line) -> Result<(), Fault>) -> Result<(), InpError> {
        let lines = self.lines.remove(&section).unwrap_or_default();
        for line in &lines {
            read(self, line).map_err(|fault| fault.at(self.origin, line.number, Some(section)))?;
        }
        Ok(())
    }

    fn system(&self) -> UnitSystem {
        self.file.options.system()
    }

    // ---- ids and references ----

    fn valid_id(text: &str, field: &str) -> Result<String, Fault> {
        if text.is_empty() {
            return Err(Fault::new(field, text, "is empty; an id needs at least one character"));
        }
        if text.chars().count() > MAX_ID_LENGTH {
            return Err(Fault::new(
                field,
                text,
                format!("is longer than {MAX_ID_LENGTH} characters, EPANET's limit for an id"),
            ));
        }
        Ok(text.to_string())
    }

    fn new_node(&mut self, line: &Line, kind: NodeType) -> Result<String, Fault> {
        let id = Self::valid_id(line.token(0, "id")?, "id")?;
        if self.nodes.insert(id.clone(), kind).is_some() {
            return Err(Fault::new("id", &id, "is already the id of another node; node ids must be unique"));
        }
        Ok(id)
    }

    fn new_link(&mut self, id: &str, kind: LinkType) -> Result<String, Fault> {
        let id = Self::valid_id(id, "id")?;
        if self.links.insert(id.clone(), kind).is_some() {
            return Err(Fault::new("id", &id, "is already the id of another link; link ids must be unique"));
        }
        Ok(id)
    }

    fn node(&self, line: &Line, index: usize, field: &str) -> Result<(String, NodeType), Fault> {
        let text = line.token(index, field)?;
        match self.nodes.get(text) {
            Some(kind) => Ok((text.to_string(), *kind)),
            None => Err(Fault::new(field, text, "is not a node of [JUNCTIONS], [RESERVOIRS] or [TANKS]")),
        }
    }

    fn junction_ref(&self, line: &Line, index: usize, field: &str) -> Result<String, Fault> {
        let (id, kind) = self.node(line, index, field)?;
        if kind != NodeType::Junction {
            return Err(Fault::new(
                field,
                &id,
                "is a reservoir or tank; only junctions take this (EPANET ignores the line)",
            ));
        }
        Ok(id)
    }

    fn link(&self, line: &Line, index: usize, field: &str) -> Result<(String, LinkType), Fault> {
        let text = line.token(index, field)?;
        match self.links.get(text) {
            Some(kind) => Ok((text.to_string(), *kind)),
            None => Err(Fault::new(field, text, "is not a link of [PIPES], [PUMPS] or [VALVES]")),
        }
    }

    fn pattern_ref(&self, text: &str, field: &str) -> Result<String, Fault> {
        match self.patterns.contains_key(text) {
            true => Ok(text.to_string()),
            false => Err(Fault::new(field, text, "is not a pattern of [PATTERNS]; define it there")),
        }
    }

    fn curve_ref(&self, text: &str, field: &str) -> Result<String, Fault> {
        match self.curves.contains_key(text) {
            true => Ok(text.to_string()),
            false => Err(Fault::new(field, text, "is not a curve of [CURVES]; define it there")),
        }
    }

    fn optional_pattern(&self, line: &Line, index: usize, field: &str) -> Result<Option<String>, Fault> {
        line.optional(index).map(|text| self.pattern_ref(text, field)).transpose()
    }

    /// The two end nodes of a link, which must differ.
    fn ends(&self, line: &Line) -> Result<(String, String), Fault> {
        let (node1, _) = self.node(line, 1, "node 1")?;
        let (node2, _) = self.node(line, 2, "node 2")?;
        if node1 == node2 {
            return Err(Fault::new("node 2", &node2, "is also node 1; a link joins two different nodes"));
        }
        Ok((node1, node2))
    }

    // ---- [OPTIONS] ----

    fn option(&mut self, line: &Line) -> Result<(), Fault> {
        let t = &line.tokens;
        let keyword = line.token(0, "option")?;
        let word = |i: usize| t.get(i).map(String::as_str).unwrap_or("");
        let o = &mut self.file.options;
        let choice = |field: &str, text: &str, what: &str| Fault::new(field, text, format!("is not {what}"));
        if is_keyword(keyword, "UNIT") {
            if t.len() > 1 {
                o.flow_units = FlowUnits::from_keyword(word(1)).ok_or_else(|| {
                    choice(
                        "units",
                        word(1),
                        "a flow unit; use CFS, GPM, MGD, IMGD, AFD, LPS, LPM, MLD, CMH, CMD or CMS",
                    )
                })?;
            }
            return Ok(());
        }
        if is_keyword(keyword, "PRESSURE") && !(t.len() > 1 && is_keyword(word(1), "EXP")) {
            if t.len() > 1 {
                o.pressure_units = Some(PressureUnits::from_keyword(word(1)).ok_or_else(|| {
                    choice("pressure", word(1), "a pressure unit; use PSI, KPA, METERS, BAR or FEET")
                })?);
            }
            return Ok(());
        }
        if is_keyword(keyword, "HEADL") {
            if t.len() > 1 {
                o.headloss = HeadlossFormula::ALL
                    .into_iter()
                    .find(|f| is_keyword(word(1), f.keyword()))
                    .ok_or_else(|| choice("headloss", word(1), "a head-loss formula; use H-W, D-W or C-M"))?;
            }
            return Ok(());
        }
        let not_hydraulic = ["HYDR", "QUAL", "MAP", "VERI", "SEGM", "TOLER", "DIFF"];
        if not_hydraulic.iter().any(|k| is_keyword(keyword, k)) {
            o.kept.push(line.raw.trim().to_string());
            return Ok(());
        }
        if is_keyword(keyword, "UNBA") {
            if t.len() > 1 {
                o.unbalanced = if is_keyword(word(1), "STOP") {
                    Unbalanced::Stop
                } else if is_keyword(word(1), "CONT") {
                    let extra = match t.get(2) {
                        Some(text) => text.parse::<i32>().map_err(|_| {
                            Fault::new("unbalanced trials", text, "is not a whole number of extra trials")
                        })?,
                        None => 0,
                    };
                    Unbalanced::Continue(extra)
                } else {
                    return Err(choice("unbalanced", word(1), "STOP or CONTINUE"));
                };
            }
            return Ok(());
        }
        if is_keyword(keyword, "PATT") {
            if let Some(id) = t.get(1) {
                o.default_pattern = Some(id.clone());
            }
            return Ok(());
        }
        if is_keyword(keyword, "DEMAND") && t.len() > 2 && is_keyword(word(1), "MODEL") {
            o.demand_model = if is_keyword(word(2), "DDA") {
                DemandModel::Dda
            } else if is_keyword(word(2), "PDA") {
                DemandModel::Pda
            } else {
                return Err(choice("demand model", word(2), "a demand model; use DDA or PDA"));
            };
            return Ok(());
        }
        if is_keyword(keyword, "BACK") {
            if t.len() > 2 && is_keyword(word(1), "ALLOW") {
                o.emitter_backflow = if is_keyword(word(2), "YES") {
                    true
                } else if is_keyword(word(2), "NO") {
                    false
                } else {
                    return Err(choice("backflow allowed", word(2), "YES or NO"));
                };
            }
            return Ok(());
        }
        // A numerical option: the value follows the keyword, or a two-word keyword.
        let two_words = ["SPEC", "EMIT", "DEMAND", "MINI", "REQ", "PRESSURE"];
        let at = if two_words.iter().any(|k| is_keyword(keyword, k)) { 2 } else { 1 };
        let Some(text) = t.get(at) else {
            return Ok(());
        };
        let field = t[..at].join(" ").to_lowercase();
        let y = number(text, &field)?;
        let at_least = |min: f64, strict: bool| -> Result<f64, Fault> {
            let ok = if strict { y > min } else { y >= min };
            match ok {
                true => Ok(y),
                false => Err(Fault::new(&field, text, format!("must be {} {min}", if strict { ">" } else { "≥" }))),
            }
        };
        if is_keyword(keyword, "DAMPLIMIT") {
            o.damp_limit = y;
        } else if is_keyword(keyword, "FLOWCHANGE") {
            o.flow_change = at_least(0.0, false)?;
        } else if is_keyword(keyword, "HEADERROR") {
            o.head_error = at_least(0.0, false)?;
        } else if is_keyword(keyword, "MINI") {
            let y = at_least(0.0, false)?;
            if o.required_pressure == MIN_PDA_PRESSURE_DIFFERENCE {
                o.required_pressure = y + MIN_PDA_PRESSURE_DIFFERENCE;
            } else if o.required_pressure - y < MIN_PDA_PRESSURE_DIFFERENCE {
                return Err(Fault::new(&field, text, "must be at least 0.1 below the REQUIRED PRESSURE"));
            }
            o.minimum_pressure = y;
        } else if is_keyword(keyword, "REQ") {
            let y = at_least(0.0, false)?;
            if y - o.minimum_pressure < MIN_PDA_PRESSURE_DIFFERENCE {
                return Err(Fault::new(&field, text, "must be at least 0.1 above the MINIMUM PRESSURE"));
            }
            o.required_pressure = y;
        } else if is_keyword(keyword, "PRESSURE") {
            o.pressure_exponent = at_least(0.0, false)?;
        } else if is_keyword(keyword, "VISC") {
            o.viscosity = at_least(0.0, true)?;
        } else if is_keyword(keyword, "SPEC") {
            o.specific_gravity = at_least(0.0, true)?;
        } else if is_keyword(keyword, "TRIAL") {
            o.trials = whole(at_least(0.0, true)?, &field, text)?;
        } else if is_keyword(keyword, "ACCU") {
            o.accuracy = at_least(0.0, true)?.clamp(ACCURACY_RANGE.0, ACCURACY_RANGE.1);
        } else if is_keyword(keyword, "HTOL") {
            o.head_tolerance = at_least(0.0, true)?;
        } else if is_keyword(keyword, "QTOL") {
            o.flow_tolerance = at_least(0.0, true)?;
        } else if is_keyword(keyword, "RQTOL") {
            let y = at_least(0.0, true)?;
            if y >= 1.0 {
                return Err(Fault::new(&field, text, "must be < 1"));
            }
            o.resistance_tolerance = y;
        } else if is_keyword(keyword, "CHECKFREQ") {
            o.check_frequency = whole(at_least(0.0, true)?, &field, text)?;
        } else if is_keyword(keyword, "MAXCHECK") {
            o.maximum_check = whole(at_least(0.0, true)?, &field, text)?;
        } else if is_keyword(keyword, "EMIT") {
            o.emitter_exponent = at_least(0.0, true)?;
        } else if is_keyword(keyword, "DEMAND") {
            o.demand_multiplier = at_least(0.0, true)?;
        } else {
            return Err(Fault::new(
                "option",
                keyword,
                "is not an EPANET option; see docs/inp-format.md for the options fluidmas reads",
            ));
        }
        Ok(())
    }

    // ---- [TIMES] ----

    fn time(&mut self, line: &Line) -> Result<(), Fault> {
        let t = &line.tokens;
        let keyword = line.token(0, "time option")?;
        let last = t.len() - 1;
        if last < 1 {
            return Err(Fault::missing("time"));
        }
        let times = &mut self.file.times;
        if is_keyword(keyword, "STAT") {
            let word = &t[last];
            times.statistic = if is_keyword(word, "NO") {
                Statistic::None
            } else {
                Statistic::ALL
                    .into_iter()
                    .find(|s| is_keyword(word, s.keyword()))
                    .ok_or_else(|| Fault::new("statistic", word, "is not NONE, AVERAGE, MINIMUM, MAXIMUM or RANGE"))?
            };
            return Ok(());
        }
        let hours = parse_number(&t[last])
            .or_else(|| parse_hours(&t[last], ""))
            .or_else(|| (last >= 2).then(|| parse_hours(&t[last - 1], &t[last])).flatten());
        let bad_time = || {
            Fault::new(
                "time",
                &t[last],
                "is not a time; write hours (1.5), h:mm (1:30) or a number and a unit (90 MIN)",
            )
        };
        let seconds = hours.and_then(hours_to_seconds).ok_or_else(bad_time)?;
        let second_word = t.get(1).map(String::as_str).unwrap_or("");
        let time_or_start = |time: &mut i64, start: &mut i64| -> Result<(), Fault> {
            if is_keyword(second_word, "TIME") {
                *time = seconds;
            } else if is_keyword(second_word, "START") {
                *start = seconds;
            } else {
                return Err(Fault::new("time option", second_word, "is not TIMESTEP or START"));
            }
            Ok(())
        };
        if is_keyword(keyword, "DURA") {
            times.duration = seconds;
        } else if is_keyword(keyword, "HYDR") {
            times.hydraulic_step = seconds;
        } else if is_keyword(keyword, "QUAL") {
            times.quality_step = seconds;
        } else if is_keyword(keyword, "RULE") {
            times.rule_step = seconds;
        } else if is_keyword(keyword, "MINI") {
            // MINIMUM TRAVELTIME: no longer used by EPANET.
        } else if is_keyword(keyword, "PATT") {
            time_or_start(&mut times.pattern_step, &mut times.pattern_start)?;
        } else if is_keyword(keyword, "REPO") {
            time_or_start(&mut times.report_step, &mut times.report_start)?;
        } else if is_keyword(keyword, "STAR") {
            times.start_clocktime = seconds % 86_400;
        } else {
            return Err(Fault::new("time option", keyword, "is not a [TIMES] option; see docs/inp-format.md"));
        }
        Ok(())
    }

    // ---- [PATTERNS] and [CURVES] ----

    fn pattern(&mut self, line: &Line) -> Result<(), Fault> {
        let id = Self::valid_id(line.token(0, "id")?, "id")?;
        line.token(1, "multiplier")?;
        let multipliers: Vec<f64> =
            line.tokens[1..].iter().map(|text| number(text, "multiplier")).collect::<Result<_, _>>()?;
        let patterns = &mut self.file.patterns;
        let index = *self.patterns.entry(id.clone()).or_insert_with(|| {
            patterns.push(Pattern { id, multipliers: vec![] });
            patterns.len() - 1
        });
        patterns[index].multipliers.extend(multipliers);
        Ok(())
    }

    fn curve(&mut self, line: &Line) -> Result<(), Fault> {
        let id = Self::valid_id(line.token(0, "id")?, "id")?;
        let point = (line.number(1, "x")?, line.number(2, "y")?);
        let kind = line.optional(3).and_then(|word| CurveKind::ALL.into_iter().find(|k| is_keyword(word, k.keyword())));
        let curves = &mut self.file.curves;
        let index = *self.curves.entry(id.clone()).or_insert_with(|| {
            curves.push(Curve { id, kind: None, points: vec![] });
            curves.len() - 1
        });
        curves[index].points.push(point);
        if kind.is_some() {
            curves[index].kind = kind;
        }
        Ok(())
    }

    // ---- nodes ----

    fn junction(&mut self, line: &Line) -> Result<(), Fault> {
        let id = self.new_node(line, NodeType::Junction)?;
        let elevation = line.number_or(1, "elevation", 0.0)?;
        let base_demand = line.number_or(2, "demand", 0.0)?;
        let pattern = self.optional_pattern(line, 3, "pattern")?;
        self.file.junctions.push(Junction { id, elevation, base_demand, pattern });
        Ok(())
    }

    /// A reservoir (up to three fields) or a tank (six or more), in either section, as EPANET.
    fn storage(&mut self, line: &Line) -> Result<(), Fault> {
        if line.tokens.len() <= 3 {
            let id = self.new_node(line, NodeType::Reservoir)?;
            let head = line.number(1, "head")?;
            let pattern = self.optional_pattern(line, 2, "pattern")?;
            self.file.reservoirs.push(Reservoir { id, head, pattern });
            return Ok(());
        }
        let id = self.new_node(line, NodeType::Tank)?;
        let elevation = line.number(1, "elevation")?;
        let non_negative = |index: usize, field: &str| -> Result<f64, Fault> {
            let y = line.number(index, field)?;
            match y >= 0.0 {
                true => Ok(y),
                false => Err(Fault::new(field, &line.tokens[index], "must be ≥ 0")),
            }
        };
        let initial_level = non_negative(2, "initial level")?;
        let minimum_level = non_negative(3, "minimum level")?;
        let maximum_level = non_negative(4, "maximum level")?;
        let diameter = non_negative(5, "diameter")?;
        if diameter == 0.0 {
            return Err(Fault::new(
                "diameter",
                &line.tokens[5],
                "is 0; EPANET would make this tank a reservoir: give a diameter or move it to [RESERVOIRS]",
            ));
        }
        let minimum_volume = match line.optional(6) {
            Some(_) => non_negative(6, "minimum volume")?,
            None => 0.0,
        };
        let volume_curve = match line.optional(7) {
            Some(text) if !text.is_empty() && !text.starts_with('*') => Some(self.curve_ref(text, "volume curve")?),
            _ => None,
        };
        let overflow = match line.optional(8) {
            None => false,
            Some(word) if is_keyword(word, "YES") => true,
            Some(word) if is_keyword(word, "NO") => false,
            Some(word) => return Err(Fault::new("overflow", word, "is not YES or NO")),
        };
        self.file.tanks.push(Tank {
            id,
            elevation,
            initial_level,
            minimum_level,
            maximum_level,
            diameter,
            minimum_volume,
            volume_curve,
            overflow,
        });
        Ok(())
    }

    // ---- links ----

    fn pipe(&mut self, line: &Line) -> Result<(), Fault> {
        let (node1, node2) = self.ends(line)?;
        let status_word = |word: &str| {
            if is_keyword(word, "CV") {
                Some(PipeStatus::CheckValve)
            } else if is_keyword(word, "CLOSED") {
                Some(PipeStatus::Closed)
            } else if is_keyword(word, "OPEN") {
                Some(PipeStatus::Open)
            } else {
                None
            }
        };
        let positive = |index: usize, field: &str, default: f64| -> Result<f64, Fault> {
            let y = line.number_or(index, field, default)?;
            match y > 0.0 {
                true => Ok(y),
                false => Err(Fault::new(field, &line.tokens[index], "must be > 0")),
            }
        };
        let (length, diameter) = match self.system() {
            UnitSystem::Us => (330.0, 10.0),
            UnitSystem::Si => (100.0, 254.0),
        };
        let length = positive(3, "length", length)?;
        let diameter = positive(4, "diameter", diameter)?;
        let roughness = positive(5, "roughness", self.file.options.headloss.default_roughness())?;
        let minor_loss_at = |index: usize| -> Result<f64, Fault> {
            let y = line.number(index, "minor loss")?;
            match y >= 0.0 {
                true => Ok(y),
                false => Err(Fault::new("minor loss", &line.tokens[index], "must be ≥ 0")),
            }
        };
        let (minor_loss, status) = match (line.optional(6), line.optional(7)) {
            (None, _) => (0.0, PipeStatus::Open),
            (Some(word), None) => match status_word(word) {
                Some(status) => (0.0, status),
                None => (minor_loss_at(6)?, PipeStatus::Open),
            },
            (Some(_), Some(word)) => {
                let status =
                    status_word(word).ok_or_else(|| Fault::new("status", word, "is not OPEN, CLOSED or CV"))?;
                (minor_loss_at(6)?, status)
            }
        };
        let kind = if status == PipeStatus::CheckValve { LinkType::CheckValve } else { LinkType::Pipe };
        let id = self.new_link(line.token(0, "id")?, kind)?;
        self.file.pipes.push(Pipe { id, node1, node2, length, diameter, roughness, minor_loss, status });
        Ok(())
    }

    fn pump(&mut self, line: &Line) -> Result<(), Fault> {
        let (node1, node2) = self.ends(line)?;
        let mut curve = None;
        let mut speed = 1.0;
        let mut pattern = None;
        let mut index = 3;
        while let Some(keyword) = line.optional(index) {
            let value = line.token(index + 1, keyword)?;
            if is_keyword(keyword, "POWER") {
                let power = number(value, "power")?;
                if power <= 0.0 {
                    return Err(Fault::new("power", value, "must be > 0"));
                }
                curve = Some(PumpCurve::Power(power));
            } else if is_keyword(keyword, "HEAD") {
                curve = Some(PumpCurve::Head(self.curve_ref(value, "head curve")?));
            } else if is_keyword(keyword, "PATT") {
                pattern = Some(self.pattern_ref(value, "pattern")?);
            } else if is_keyword(keyword, "SPEE") {
                speed = number(value, "speed")?;
                if speed < 0.0 {
                    return Err(Fault::new("speed", value, "must be ≥ 0"));
                }
            } else {
                return Err(Fault::new("keyword", keyword, "is not HEAD, POWER, SPEED or PATTERN"));
            }
            index += 2;
        }
        let curve = curve.ok_or_else(|| {
            Fault::new("HEAD", "", "is missing: a pump needs HEAD curve_id or POWER value (EPANET error 226)")
        })?;
        let id = self.new_link(line.token(0, "id")?, LinkType::Pump)?;
        self.file.pumps.push(Pump { id, node1, node2, curve, speed, pattern });
        Ok(())
    }

    fn valve(&mut self, line: &Line) -> Result<(), Fault> {
        let (node1, node2) = self.ends(line)?;
        let word = line.token(4, "type")?;
        let kind = ValveKind::ALL
            .into_iter()
            .find(|k| is_keyword(word, k.keyword()))
            .ok_or_else(|| Fault::new("type", word, "is not a valve type; use PRV, PSV, PBV, FCV, TCV, GPV or PCV"))?;
        if matches!(kind, ValveKind::Prv | ValveKind::Psv | ValveKind::Fcv) {
            for (field, node) in [("node 1", &node1), ("node 2", &node2)] {
                if self.nodes.get(node) != Some(&NodeType::Junction) {
                    return Err(Fault::new(
                        field,
                        node,
                        "is a reservoir or tank; a PRV, PSV or FCV cannot join a fixed-head node (EPANET error 219)",
                    ));
                }
            }
        }
        let diameter = line.number(3, "diameter")?;
        if diameter <= 0.0 {
            return Err(Fault::new("diameter", &line.tokens[3], "must be > 0"));
        }
        let (mut setting, mut curve) = (0.0, None);
        if kind == ValveKind::Gpv {
            // A GPV has no setting but its head-loss curve, which it cannot do without.
            curve = Some(self.curve_ref(line.token(5, "head-loss curve")?, "head-loss curve")?);
        } else if let Some(text) = line.optional(5) {
            setting = number(text, "setting")?;
        }
        let minor_loss = line.number_or(6, "minor loss", 0.0)?;
        if minor_loss < 0.0 {
            return Err(Fault::new("minor loss", &line.tokens[6], "must be ≥ 0"));
        }
        if let (ValveKind::Pcv, Some(text)) = (kind, line.optional(7)) {
            curve = Some(self.curve_ref(text, "valve curve")?);
            setting = setting.min(100.0);
        }
        let id = self.new_link(line.token(0, "id")?, LinkType::Valve(kind))?;
        self.file.valves.push(Valve { id, node1, node2, diameter, kind, setting, minor_loss, curve });
        Ok(())
    }

    // ---- what refers to nodes and links ----

    fn demand(&mut self, line: &Line) -> Result<(), Fault> {
        let base_demand = line.number(1, "demand")?;
        let junction = self.junction_ref(line, 0, "junction")?;
        let pattern = self.optional_pattern(line, 2, "pattern")?;
        let category = line.comment.as_ref().map(|c| c.trim().to_string()).filter(|c| !c.is_empty());
        self.file.demands.push(Demand { junction, base_demand, pattern, category });
        Ok(())
    }

    fn emitter(&mut self, line: &Line) -> Result<(), Fault> {
        let junction = self.junction_ref(line, 0, "junction")?;
        let coefficient = line.number(1, "coefficient")?;
        if coefficient < 0.0 {
            return Err(Fault::new("coefficient", &line.tokens[1], "must be ≥ 0"));
        }
        self.file.emitters.push(Emitter { junction, coefficient });
        Ok(())
    }

    /// OPEN, CLOSED or a non-negative number, for a link of `kind`.
    fn action(line: &Line, index: usize, kind: LinkType) -> Result<LinkAction, Fault> {
        let word = line.token(index, "setting")?;
        if is_keyword(word, "OPEN") {
            return Ok(LinkAction::Open);
        }
        if is_keyword(word, "CLOSED") {
            return Ok(LinkAction::Closed);
        }
        if kind == LinkType::Valve(ValveKind::Gpv) {
            return Err(Fault::new("setting", word, "cannot be a number for a GPV; use OPEN or CLOSED"));
        }
        let y = number(word, "setting")?;
        if y < 0.0 && matches!(kind, LinkType::Pump | LinkType::Pipe) {
            return Err(Fault::new("setting", word, "must be ≥ 0"));
        }
        Ok(LinkAction::Setting(y))
    }

    fn status(&mut self, line: &Line) -> Result<(), Fault> {
        if line.tokens.len() > 2 {
            return Err(Fault::new(
                "link",
                &line.tokens[1],
                "starts a range of links, which fluidmas does not read; write one line per link",
            ));
        }
        let (link, kind) = self.link(line, 0, "link")?;
        if kind == LinkType::CheckValve {
            return Err(Fault::new("link", &link, "is a check valve, whose status cannot be set"));
        }
        let action = Self::action(line, 1, kind)?;
        if let LinkAction::Setting(y) = action
            && y < 0.0
        {
            return Err(Fault::new("setting", &line.tokens[1], "must be ≥ 0"));
        }
        self.file.statuses.push(Status { link, action });
        Ok(())
    }

    fn control(&mut self, line: &Line) -> Result<(), Fault> {
        let mut n = line.tokens.len();
        if n < 6 {
            return Err(Fault::missing(["LINK", "link", "setting", "IF/AT", "NODE/TIME", "value"][n]));
        }
        let enabled = !is_keyword(&line.tokens[n - 1], "DISABLED");
        if !enabled {
            n -= 1;
        }
        let (link, kind) = self.link(line, 1, "link")?;
        if kind == LinkType::CheckValve {
            return Err(Fault::new("link", &link, "is a check valve, which cannot be controlled"));
        }
        let action = Self::action(line, 2, kind)?;
        let kind_word = &line.tokens[4];
        let time = |clock: bool| -> Result<i64, Fault> {
            let value = &line.tokens[5];
            let units = if n >= 7 { line.tokens[6].as_str() } else { "" };
            let seconds = parse_hours(value, units)
                .and_then(hours_to_seconds)
                .ok_or_else(|| Fault::new("time", value, "is not a time; write hours (6), h:mm (6:30) or 6 AM"))?;
            Ok(if clock { seconds % 86_400 } else { seconds })
        };
        let condition = if is_keyword(kind_word, "TIME") {
            ControlCondition::AtTime(time(false)?)
        } else if is_keyword(kind_word, "CLOCKTIME") {
            ControlCondition::AtClockTime(time(true)?)
        } else {
            if n < 8 {
                return Err(Fault::missing(if n < 7 { "BELOW/ABOVE" } else { "value" }));
            }
            let (node, _) = self.node(line, 5, "node")?;
            let value = line.number(7, "value")?;
            let side = &line.tokens[6];
            if is_keyword(side, "BELOW") {
                ControlCondition::NodeBelow { node, value }
            } else if is_keyword(side, "ABOVE") {
                ControlCondition::NodeAbove { node, value }
            } else {
                return Err(Fault::new("BELOW/ABOVE", side, "is not BELOW or ABOVE"));
            }
        };
        self.file.controls.push(Control { link, action, condition, enabled });
        Ok(())
    }

    fn energy(&mut self, line: &Line) -> Result<(), Fault> {
        let t = &line.tokens;
        let n = t.len();
        if n < 3 {
            return Err(Fault::missing("value"));
        }
        let first = &t[0];
        let (keyword, value) = (&t[n - 2], &t[n - 1]);
        if is_keyword(first, "DEMAN") {
            let y = number(&t[2], "demand charge")?;
            if y < 0.0 {
                return Err(Fault::new("demand charge", &t[2], "must be ≥ 0"));
            }
            self.file.energy.demand_charge = y;
            return Ok(());
        }
        let pump = if is_keyword(first, "GLOB") {
            None
        } else if is_keyword(first, "PUMP") {
            if n < 4 {
                return Err(Fault::missing("value"));
            }
            let (id, kind) = self.link(line, 1, "pump")?;
            if kind != LinkType::Pump {
                return Err(Fault::new("pump", &id, "is not a pump of [PUMPS]"));
            }
            Some(id)
        } else {
            return Err(Fault::new("keyword", first, "is not GLOBAL, PUMP or DEMAND CHARGE"));
        };
        let price = || -> Result<f64, Fault> {
            let y = number(value, "price")?;
            if y < 0.0 { Err(Fault::new("price", value, "must be ≥ 0")) } else { Ok(y) }
        };
        enum Item {
            Price(f64),
            Pattern(String),
            Efficiency(f64),
            EfficiencyCurve(String),
        }
        let item = if is_keyword(keyword, "PRICE") {
            Item::Price(price()?)
        } else if is_keyword(keyword, "PATT") {
            Item::Pattern(self.pattern_ref(value, "pattern")?)
        } else if !is_keyword(keyword, "EFFI") {
            return Err(Fault::new("keyword", keyword, "is not PRICE, PATTERN or EFFICIENCY"));
        } else if pump.is_some() {
            Item::EfficiencyCurve(self.curve_ref(value, "efficiency curve")?)
        } else {
            let y = number(value, "efficiency")?;
            if y <= 0.0 {
                return Err(Fault::new("efficiency", value, "must be > 0 (%)"));
            }
            Item::Efficiency(y)
        };
        let energy = &mut self.file.energy;
        let Some(id) = pump else {
            match item {
                Item::Price(y) => energy.global_price = y,
                Item::Pattern(p) => energy.global_price_pattern = Some(p),
                Item::Efficiency(y) => energy.global_efficiency = y,
                Item::EfficiencyCurve(_) => {}
            }
            return Ok(());
        };
        let entry = match energy.pumps.iter().position(|p| p.pump == id) {
            Some(i) => &mut energy.pumps[i],
            None => {
                energy.pumps.push(PumpEnergy { pump: id, ..PumpEnergy::default() });
                let last = energy.pumps.len() - 1;
                &mut energy.pumps[last]
            }
        };
        match item {
            Item::Price(y) => entry.price = Some(y),
            Item::Pattern(p) => entry.price_pattern = Some(p),
            Item::EfficiencyCurve(c) => entry.efficiency_curve = Some(c),
            Item::Efficiency(_) => {}
        }
        Ok(())
    }

    fn coordinate(&mut self, line: &Line) -> Result<(), Fault> {
        let (node, _) = self.node(line, 0, "node")?;
        let (x, y) = (line.number(1, "x")?, line.number(2, "y")?);
        self.file.coordinates.push(Coordinate { node, x, y });
        Ok(())
    }

    fn vertex(&mut self, line: &Line) -> Result<(), Fault> {
        let (link, _) = self.link(line, 0, "link")?;
        let (x, y) = (line.number(1, "x")?, line.number(2, "y")?);
        self.file.vertices.push(Vertex { link, x, y });
        Ok(())
    }

    fn tag(&mut self, line: &Line) -> Result<(), Fault> {
        let word = line.token(0, "NODE/LINK")?;
        let tag = line.token(2, "tag")?.to_string();
        let (object, id) = if is_keyword(word, "NODE") {
            (TagObject::Node, self.node(line, 1, "node")?.0)
        } else if is_keyword(word, "LINK") {
            (TagObject::Link, self.link(line, 1, "link")?.0)
        } else {
            return Err(Fault::new("NODE/LINK", word, "is not NODE or LINK"));
        };
        self.file.tags.push(Tag { object, id, tag });
        Ok(())
    }
}

/// A count option (TRIALS, CHECKFREQ, MAXCHECK): EPANET truncates to an integer.
fn whole(y: f64, field: &str, text: &str) -> Result<i32, Fault> {
    match y < i32::MAX as f64 {
        true => Ok(y as i32),
        false => Err(Fault::new(field, text, "is too large")),
    }
}
