//! [`InpFile`] → `.inp` text that EPANET reads back.
//!
//! Sections come in EPANET's own order (nodes before the links that join them, links before
//! what refers to them), the sections fluidmas keeps verbatim after them in the order they were
//! read, then `[END]`. Numbers are written with Rust's shortest round-trip formatting (`{}`),
//! times as `h:mm:ss`, so that reading the text gives back an equal [`InpFile`]. Options are
//! written where they differ from EPANET's defaults (units and head-loss formula always), so
//! that EPANET versions that do not know a newer option still read the file.

use std::fmt::Write;

use super::lex::clock;
use super::records::*;
use super::section::Section;

/// The `.inp` text of `file`.
pub fn write_inp_file(file: &InpFile) -> String {
    let mut out = Out::default();
    out.section(Section::Title);
    for line in &file.title {
        out.raw(line);
    }
    write_nodes(&mut out, file);
    write_links(&mut out, file);
    write_loads(&mut out, file);
    write_patterns_and_curves(&mut out, file);
    write_controls_and_energy(&mut out, file);
    write_times(&mut out, &file.times);
    write_options(&mut out, &file.options);
    write_drawing(&mut out, file);
    for kept in &file.kept {
        out.section(kept.section);
        for line in &kept.lines {
            out.raw(line);
        }
    }
    out.section(Section::End);
    out.text
}

#[derive(Default)]
struct Out {
    text: String,
}

impl Out {
    fn section(&mut self, section: Section) {
        if !self.text.is_empty() {
            self.text.push('\n');
        }
        self.text.push_str(section.header());
        self.text.push('\n');
    }

    fn raw(&mut self, line: &str) {
        self.text.push_str(line);
        self.text.push('\n');
    }

    /// A data line: fields separated by tabs, after one space.
    fn line(&mut self, fields: &[String]) {
        self.text.push(' ');
        self.text.push_str(&fields.join("\t"));
        self.text.push('\n');
    }

    /// A data line with a trailing comment.
    fn line_with_comment(&mut self, fields: &[String], comment: &str) {
        let _ = writeln!(self.text, " {}\t;{comment}", fields.join("\t"));
    }
}

/// A token as the reader reads it back: quoted when empty or holding blanks.
fn tok(text: &str) -> String {
    if text.is_empty() || text.contains([' ', '\t']) { format!("\"{text}\"") } else { text.to_string() }
}

/// A number at full precision.
fn num(x: f64) -> String {
    format!("{x}")
}

fn write_nodes(out: &mut Out, file: &InpFile) {
    out.section(Section::Junctions);
    out.raw(";ID\tElevation\tDemand\tPattern");
    for j in &file.junctions {
        let mut fields = vec![tok(&j.id), num(j.elevation), num(j.base_demand)];
        fields.extend(j.pattern.as_deref().map(tok));
        out.line(&fields);
    }
    out.section(Section::Reservoirs);
    out.raw(";ID\tHead\tPattern");
    for r in &file.reservoirs {
        let mut fields = vec![tok(&r.id), num(r.head)];
        fields.extend(r.pattern.as_deref().map(tok));
        out.line(&fields);
    }
    out.section(Section::Tanks);
    out.raw(";ID\tElevation\tInitLevel\tMinLevel\tMaxLevel\tDiameter\tMinVol\tVolCurve\tOverflow");
    for t in &file.tanks {
        let mut fields = vec![
            tok(&t.id),
            num(t.elevation),
            num(t.initial_level),
            num(t.minimum_level),
            num(t.maximum_level),
            num(t.diameter),
            num(t.minimum_volume),
        ];
        match (&t.volume_curve, t.overflow) {
            (Some(curve), _) => fields.push(tok(curve)),
            (None, true) => fields.push("*".to_string()),
            (None, false) => {}
        }
        if t.overflow {
            fields.push("YES".to_string());
        }
        out.line(&fields);
    }
}

fn write_links(out: &mut Out, file: &InpFile) {
    out.section(Section::Pipes);
    out.raw(";ID\tNode1\tNode2\tLength\tDiameter\tRoughness\tMinorLoss\tStatus");
    for p in &file.pipes {
        let status = match p.status {
            PipeStatus::Open => "Open",
            PipeStatus::Closed => "Closed",
            PipeStatus::CheckValve => "CV",
        };
        out.line(&[
            tok(&p.id),
            tok(&p.node1),
            tok(&p.node2),
            num(p.length),
            num(p.diameter),
            num(p.roughness),
            num(p.minor_loss),
            status.to_string(),
        ]);
    }
    out.section(Section::Pumps);
    out.raw(";ID\tNode1\tNode2\tParameters");
    for p in &file.pumps {
        let mut fields = vec![tok(&p.id), tok(&p.node1), tok(&p.node2)];
        match &p.curve {
            PumpCurve::Head(curve) => fields.extend(["HEAD".to_string(), tok(curve)]),
            PumpCurve::Power(power) => fields.extend(["POWER".to_string(), num(*power)]),
        }
        fields.extend(["SPEED".to_string(), num(p.speed)]);
        if let Some(pattern) = &p.pattern {
            fields.extend(["PATTERN".to_string(), tok(pattern)]);
        }
        out.line(&fields);
    }
    out.section(Section::Valves);
    out.raw(";ID\tNode1\tNode2\tDiameter\tType\tSetting\tMinorLoss");
    for v in &file.valves {
        let setting = match (v.kind, &v.curve) {
            (ValveKind::Gpv, Some(curve)) => tok(curve),
            _ => num(v.setting),
        };
        let mut fields =
            vec![tok(&v.id), tok(&v.node1), tok(&v.node2), num(v.diameter), v.kind.keyword().to_string(), setting];
        fields.push(num(v.minor_loss));
        if let (ValveKind::Pcv, Some(curve)) = (v.kind, &v.curve) {
            fields.push(tok(curve));
        }
        out.line(&fields);
    }
}

fn write_loads(out: &mut Out, file: &InpFile) {
    out.section(Section::Demands);
    out.raw(";Junction\tDemand\tPattern\tCategory");
    for d in &file.demands {
        let mut fields = vec![tok(&d.junction), num(d.base_demand)];
        fields.extend(d.pattern.as_deref().map(tok));
        match &d.category {
            Some(category) => out.line_with_comment(&fields, category),
            None => out.line(&fields),
        }
    }
    out.section(Section::Emitters);
    out.raw(";Junction\tCoefficient");
    for e in &file.emitters {
        out.line(&[tok(&e.junction), num(e.coefficient)]);
    }
    out.section(Section::Status);
    out.raw(";ID\tStatus/Setting");
    for s in &file.statuses {
        out.line(&[tok(&s.link), action(&s.action)]);
    }
}

fn action(action: &LinkAction) -> String {
    match action {
        LinkAction::Open => "OPEN".to_string(),
        LinkAction::Closed => "CLOSED".to_string(),
        LinkAction::Setting(y) => num(*y),
    }
}

/// Multipliers a `[PATTERNS]` line carries (EPANET reads at most 40 tokens a line).
const MULTIPLIERS_PER_LINE: usize = 8;

fn write_patterns_and_curves(out: &mut Out, file: &InpFile) {
    out.section(Section::Patterns);
    out.raw(";ID\tMultipliers");
    for p in &file.patterns {
        for chunk in p.multipliers.chunks(MULTIPLIERS_PER_LINE) {
            let mut fields = vec![tok(&p.id)];
            fields.extend(chunk.iter().map(|m| num(*m)));
            out.line(&fields);
        }
    }
    out.section(Section::Curves);
    out.raw(";ID\tX-Value\tY-Value\tType");
    for c in &file.curves {
        for (k, (x, y)) in c.points.iter().enumerate() {
            let mut fields = vec![tok(&c.id), num(*x), num(*y)];
            if let (0, Some(kind)) = (k, c.kind) {
                fields.push(kind.keyword().to_string());
            }
            out.line(&fields);
        }
    }
}

fn write_controls_and_energy(out: &mut Out, file: &InpFile) {
    out.section(Section::Controls);
    for c in &file.controls {
        let mut fields = vec!["LINK".to_string(), tok(&c.link), action(&c.action)];
        match &c.condition {
            ControlCondition::NodeBelow { node, value } => {
                fields.extend(["IF".into(), "NODE".into(), tok(node), "BELOW".into(), num(*value)])
            }
            ControlCondition::NodeAbove { node, value } => {
                fields.extend(["IF".into(), "NODE".into(), tok(node), "ABOVE".into(), num(*value)])
            }
            ControlCondition::AtTime(t) => fields.extend(["AT".into(), "TIME".into(), clock(*t)]),
            ControlCondition::AtClockTime(t) => fields.extend(["AT".into(), "CLOCKTIME".into(), clock(*t)]),
        }
        if !c.enabled {
            fields.push("DISABLED".to_string());
        }
        out.line(&fields);
    }
    let e = &file.energy;
    out.section(Section::Energy);
    out.line(&["GLOBAL".into(), "EFFICIENCY".into(), num(e.global_efficiency)]);
    out.line(&["GLOBAL".into(), "PRICE".into(), num(e.global_price)]);
    if let Some(pattern) = &e.global_price_pattern {
        out.line(&["GLOBAL".into(), "PATTERN".into(), tok(pattern)]);
    }
    out.line(&["DEMAND".into(), "CHARGE".into(), num(e.demand_charge)]);
    for p in &e.pumps {
        let pump = |keyword: &str, value: String| vec!["PUMP".to_string(), tok(&p.pump), keyword.to_string(), value];
        if let Some(curve) = &p.efficiency_curve {
            out.line(&pump("EFFIC", tok(curve)));
        }
        if let Some(price) = p.price {
            out.line(&pump("PRICE", num(price)));
        }
        if let Some(pattern) = &p.price_pattern {
            out.line(&pump("PATTERN", tok(pattern)));
        }
    }
}

fn write_times(out: &mut Out, t: &Times) {
    out.section(Section::Times);
    let lines = [
        ("DURATION", t.duration),
        ("HYDRAULIC TIMESTEP", t.hydraulic_step),
        ("QUALITY TIMESTEP", t.quality_step),
        ("RULE TIMESTEP", t.rule_step),
        ("PATTERN TIMESTEP", t.pattern_step),
        ("PATTERN START", t.pattern_start),
        ("REPORT TIMESTEP", t.report_step),
        ("REPORT START", t.report_start),
        ("START CLOCKTIME", t.start_clocktime),
    ];
    for (keyword, seconds) in lines {
        out.line(&[keyword.to_string(), clock(seconds)]);
    }
    out.line(&["STATISTIC".to_string(), t.statistic.keyword().to_string()]);
}

fn write_options(out: &mut Out, o: &Options) {
    out.section(Section::Options);
    let d = Options::default();
    out.line(&["UNITS".into(), o.flow_units.keyword().into()]);
    if let Some(pressure) = o.pressure_units {
        out.line(&["PRESSURE".into(), pressure.keyword().into()]);
    }
    out.line(&["HEADLOSS".into(), o.headloss.keyword().into()]);
    option_value(out, "SPECIFIC GRAVITY", o.specific_gravity, d.specific_gravity);
    option_value(out, "VISCOSITY", o.viscosity, d.viscosity);
    option_value(out, "TRIALS", o.trials.into(), d.trials.into());
    option_value(out, "ACCURACY", o.accuracy, d.accuracy);
    option_value(out, "DEMAND MULTIPLIER", o.demand_multiplier, d.demand_multiplier);
    option_value(out, "EMITTER EXPONENT", o.emitter_exponent, d.emitter_exponent);
    // Read back, MINIMUM PRESSURE m sets the required pressure to m + 0.1 (EPANET's rule); a
    // REQUIRED PRESSURE of exactly that is left out, since m + 0.1 − m may fall short of 0.1.
    option_value(out, "MINIMUM PRESSURE", o.minimum_pressure, d.minimum_pressure);
    option_value(out, "REQUIRED PRESSURE", o.required_pressure, o.minimum_pressure + MIN_PDA_PRESSURE_DIFFERENCE);
    option_value(out, "PRESSURE EXPONENT", o.pressure_exponent, d.pressure_exponent);
    option_value(out, "CHECKFREQ", o.check_frequency.into(), d.check_frequency.into());
    option_value(out, "MAXCHECK", o.maximum_check.into(), d.maximum_check.into());
    option_value(out, "DAMPLIMIT", o.damp_limit, d.damp_limit);
    option_value(out, "HEADERROR", o.head_error, d.head_error);
    option_value(out, "FLOWCHANGE", o.flow_change, d.flow_change);
    option_value(out, "HTOL", o.head_tolerance, d.head_tolerance);
    option_value(out, "QTOL", o.flow_tolerance, d.flow_tolerance);
    option_value(out, "RQTOL", o.resistance_tolerance, d.resistance_tolerance);
    match o.unbalanced {
        Unbalanced::Stop => {}
        Unbalanced::Continue(n) => out.line(&["UNBALANCED".into(), "CONTINUE".into(), n.to_string()]),
    }
    if let Some(pattern) = &o.default_pattern {
        out.line(&["PATTERN".into(), tok(pattern)]);
    }
    if o.demand_model == DemandModel::Pda {
        out.line(&["DEMAND MODEL".into(), "PDA".into()]);
    }
    if !o.emitter_backflow {
        out.line(&["BACKFLOW ALLOWED".into(), "NO".into()]);
    }
    for line in &o.kept {
        out.raw(line);
    }
}

/// An option line where the value differs from EPANET's default.
fn option_value(out: &mut Out, keyword: &str, x: f64, default: f64) {
    if x != default {
        out.line(&[keyword.to_string(), num(x)]);
    }
}

fn write_drawing(out: &mut Out, file: &InpFile) {
    out.section(Section::Coordinates);
    out.raw(";Node\tX-Coord\tY-Coord");
    for c in &file.coordinates {
        out.line(&[tok(&c.node), num(c.x), num(c.y)]);
    }
    out.section(Section::Vertices);
    out.raw(";Link\tX-Coord\tY-Coord");
    for v in &file.vertices {
        out.line(&[tok(&v.link), num(v.x), num(v.y)]);
    }
    out.section(Section::Tags);
    for t in &file.tags {
        let object = match t.object {
            TagObject::Node => "NODE",
            TagObject::Link => "LINK",
        };
        out.line(&[object.to_string(), tok(&t.id), tok(&t.tag)]);
    }
}
