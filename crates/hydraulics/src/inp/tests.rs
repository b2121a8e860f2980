//! Tests of the `.inp` reader and writer on EPANET's examples and on a file with every element.

use std::path::Path;

use proptest::prelude::*;

use super::*;
use crate::network::{LinkKind, Network, NodeKind};

fn example(name: &str) -> String {
    let path = format!("{}/../../data/networks/epanet/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn parse(text: &str) -> Result<InpFile, InpError> {
    parse_inp(text, Path::new("test.inp"))
}

fn round_trip(file: &InpFile) -> InpFile {
    let text = write_inp_file(file);
    parse(&text).unwrap_or_else(|e| panic!("the written text does not read back: {e}\n{text}"))
}

#[test]
fn net1_counts_and_values() {
    let net = parse(&example("Net1.inp")).unwrap();
    assert_eq!(net.title[0], "EPANET Example Network 1");
    assert_eq!(net.title.len(), 3);
    assert_eq!((net.junctions.len(), net.reservoirs.len(), net.tanks.len()), (9, 1, 1));
    assert_eq!((net.pipes.len(), net.pumps.len(), net.valves.len()), (12, 1, 0));
    assert_eq!((net.patterns.len(), net.curves.len(), net.controls.len()), (1, 1, 2));
    assert_eq!(net.coordinates.len(), 11);
    let j23 = net.junctions.iter().find(|j| j.id == "23").unwrap();
    assert_eq!((j23.elevation, j23.base_demand, j23.pattern.as_deref()), (690.0, 150.0, None));
    assert_eq!(net.reservoirs[0].head, 800.0);
    let tank = &net.tanks[0];
    assert_eq!(
        (tank.elevation, tank.initial_level, tank.minimum_level, tank.maximum_level, tank.diameter),
        (850.0, 120.0, 100.0, 150.0, 50.5)
    );
    let p10 = &net.pipes[0];
    assert_eq!((p10.id.as_str(), p10.node1.as_str(), p10.node2.as_str()), ("10", "10", "11"));
    assert_eq!((p10.length, p10.diameter, p10.roughness, p10.minor_loss), (10530.0, 18.0, 100.0, 0.0));
    assert_eq!(p10.status, PipeStatus::Open);
    assert_eq!(net.pumps[0].curve, PumpCurve::Head("1".into()));
    assert_eq!(net.pumps[0].speed, 1.0);
    assert_eq!(net.patterns[0].multipliers, [1.0, 1.2, 1.4, 1.6, 1.4, 1.2, 1.0, 0.8, 0.6, 0.4, 0.6, 0.8]);
    assert_eq!(net.curves[0].points, [(1500.0, 250.0)]);
    assert_eq!(
        net.controls[0],
        Control {
            link: "9".into(),
            action: LinkAction::Open,
            condition: ControlCondition::NodeBelow { node: "2".into(), value: 110.0 },
            enabled: true
        }
    );
    assert_eq!(net.controls[1].action, LinkAction::Closed);
    assert_eq!(net.energy.global_efficiency, 75.0);
    let o = &net.options;
    assert_eq!(
        (o.flow_units, o.headloss, o.pressure()),
        (FlowUnits::Gpm, HeadlossFormula::HazenWilliams, PressureUnits::Psi)
    );
    assert_eq!((o.trials, o.accuracy, o.unbalanced), (40, 0.001, Unbalanced::Continue(10)));
    assert_eq!(o.default_pattern.as_deref(), Some("1"));
    assert_eq!(o.kept, ["Quality            \tChlorine mg/L", "Diffusivity        \t1.0", "Tolerance          \t0.01"]);
    let t = &net.times;
    assert_eq!((t.duration, t.hydraulic_step, t.quality_step, t.pattern_step), (86_400, 3600, 300, 7200));
    assert_eq!((t.report_step, t.start_clocktime, t.statistic), (3600, 0, Statistic::None));
    let kept: Vec<Section> = net.kept.iter().map(|k| k.section).collect();
    use Section::*;
    assert_eq!(kept, [Rules, Quality, Sources, Reactions, Reactions, Mixing, Report, Labels, Backdrop]);
    let warnings: Vec<String> = net.warnings().iter().map(ToString::to_string).collect();
    assert_eq!(
        warnings,
        [
            "[QUALITY]: water quality is not simulated; kept for writing back",
            "[REACTIONS]: water quality is not simulated; kept for writing back",
            "[REPORT]: no effect on the hydraulics; kept for writing back",
            "[LABELS]: no effect on the hydraulics; kept for writing back",
            "[BACKDROP]: no effect on the hydraulics; kept for writing back",
        ]
    );
}

#[test]
fn net2_and_net3_read() {
    let net2 = parse(&example("Net2.inp")).unwrap();
    assert_eq!((net2.junctions.len(), net2.tanks.len(), net2.pipes.len()), (35, 1, 40));
    assert_eq!(net2.options.flow_units, FlowUnits::Gpm);
    let net3 = parse(&example("Net3.inp")).unwrap();
    assert_eq!((net3.junctions.len(), net3.reservoirs.len(), net3.tanks.len()), (92, 2, 3));
    assert_eq!((net3.pipes.len(), net3.pumps.len()), (117, 2));
    assert_eq!(net3.controls.len(), 6);
    assert!(net3.controls.iter().any(|c| matches!(c.condition, ControlCondition::AtTime(_))));
}

#[test]
fn examples_round_trip() {
    for name in ["Net1.inp", "Net2.inp", "Net3.inp"] {
        let file = parse(&example(name)).unwrap();
        assert_eq!(round_trip(&file), file, "{name}");
    }
}

/// A file with every element type, option and form the reader knows, in SI units.
const EVERYTHING: &str = r#"
[TITLE]
Every element type

[OPTIONS]
 units lps
 Pressure kPa
 Headloss D-W
 Viscosity 1.2e-6
 Specific Gravity 1.01
 Trials 55
 Accuracy 0.0001
 Unbalanced Stop
 Pattern day
 Demand Multiplier 1.1
 Emitter Exponent 0.6
 Demand Model PDA
 Minimum Pressure 5
 Required Pressure 25
 Pressure Exponent 0.7
 Backflow Allowed No
 CHECKFREQ 3
 MAXCHECK 12
 DAMPLIMIT 0.01
 HEADERROR 0.02
 FLOWCHANGE 0.03
 Quality Age

[JUNCTIONS]
 J1 10.5 2.5 day
 J2 9
 "J 3" 8 1
 J4 7 0.5
 J5 6 0

[RESERVOIRS]
 R1 50 level

[TANKS]
 T1 30 3 1 6 12.5
 T2 31 2 0.5 5 10 7 vol YES
 T3 32 2 0.5 5 10 0 * yes

[PIPES]
 P1 R1 J1 1000 300 0.26 0.5 Open
 P2 J1 J2 500 200
 P3 J2 "J 3" 400 150 0.1 CV
 P4 J2 T1 300 150 0.1 2 Closed
 P5 "J 3" T2
 P6 J4 T3 200 100 0.1 Closed

[PUMPS]
 PU1 J2 J4 HEAD pump SPEED 0.9 PATTERN speed
 PU2 J5 T3 POWER 7.5

[VALVES]
 V1 J1 J5 150 PRV 300 0.2
 V2 J4 J5 150 PSV 200
 V3 J1 J4 100 PBV 50
 V4 J2 J5 100 FCV 12.5
 V5 "J 3" J5 100 TCV 4 1
 V6 J4 "J 3" 100 GPV loss
 V7 J5 J2 100 PCV 120 0 valve
 V8 J5 J1 100 TCV

[DEMANDS]
 J1 2.5 day ;homes
 J1 1 ;industry
 J2 3 night

[EMITTERS]
 J4 0.8

[STATUS]
 PU2 CLOSED
 V4 OPEN
 PU1 0.8
 V1 320
 P2 closed

[PATTERNS]
;a comment between lines
 day 1 1.1 1.2
 day 0.9
 night 0.5 0.6
 level 1
 speed 1 0.9
 prices 1 2

[CURVES]
 pump 0 60
 pump 20 50
 pump 40 30
 vol 0 0 VOLUME
 vol 5 400
 loss 0 0 HEADLOSS
 loss 10 3
 valve 0 1 VALVE
 valve 100 0
 eff 10 60 EFFIC
 eff 20 80

[CONTROLS]
 LINK PU1 OPEN IF NODE T1 BELOW 2
 LINK PU1 CLOSED IF NODE T1 ABOVE 5.5
 LINK V1 280 AT TIME 6
 LINK P2 OPEN AT TIME 90 MIN
 LINK PU2 1.0 AT CLOCKTIME 6 PM
 LINK V4 CLOSED AT CLOCKTIME 7:30
 LINK PU1 0 AT TIME 2:30:15 DISABLED

[ENERGY]
 Global Efficiency 70
 Global Price 0.1
 Global Pattern prices
 Demand Charge 2
 Pump PU1 Efficiency eff
 Pump PU1 Price 0.2
 Pump PU2 Pattern prices

[TIMES]
 Duration 48 hours
 Hydraulic Timestep 0:15
 Quality Timestep 5 min
 Rule Timestep 30 sec
 Pattern Timestep 2
 Pattern Start 1:00
 Report Timestep 1:00
 Report Start 0
 Start ClockTime 6 am
 Statistic Average

[COORDINATES]
 J1 1 2
 "J 3" -1.5 2e3

[VERTICES]
 P1 0.5 0.5
 P1 0.75 0.25

[TAGS]
 NODE J1 main
 LINK P1 "trunk line"

[RULES]
RULE 1
IF TANK T1 LEVEL BELOW 1
THEN PUMP PU2 STATUS IS OPEN

[LEAKAGE]
 P1 0.1 0.2

[END]
 anything after END is ignored
"#;

#[test]
fn every_element_type_reads() {
    let f = parse(EVERYTHING).unwrap();
    assert_eq!(
        (f.options.flow_units, f.options.pressure(), f.options.headloss),
        (FlowUnits::Lps, PressureUnits::Kpa, HeadlossFormula::DarcyWeisbach)
    );
    assert_eq!(
        (f.options.minimum_pressure, f.options.required_pressure, f.options.pressure_exponent),
        (5.0, 25.0, 0.7)
    );
    assert_eq!((f.options.demand_model, f.options.emitter_backflow, f.options.trials), (DemandModel::Pda, false, 55));
    assert_eq!(f.junctions[2].id, "J 3");
    assert_eq!(f.junctions[1].base_demand, 0.0);
    assert_eq!(f.reservoirs[0].pattern.as_deref(), Some("level"));
    assert_eq!(
        (f.tanks[0].minimum_volume, f.tanks[0].volume_curve.as_deref(), f.tanks[0].overflow),
        (0.0, None, false)
    );
    assert_eq!(
        (f.tanks[1].minimum_volume, f.tanks[1].volume_curve.as_deref(), f.tanks[1].overflow),
        (7.0, Some("vol"), true)
    );
    assert_eq!((f.tanks[2].volume_curve.as_deref(), f.tanks[2].overflow), (None, true));
    // SI defaults for a pipe with only its ends, D-W roughness default.
    let p5 = &f.pipes[4];
    assert_eq!(
        (p5.length, p5.diameter, p5.roughness, p5.minor_loss, p5.status),
        (100.0, 254.0, 0.0005, 0.0, PipeStatus::Open)
    );
    assert_eq!((f.pipes[2].roughness, f.pipes[2].minor_loss, f.pipes[2].status), (0.1, 0.0, PipeStatus::CheckValve));
    assert_eq!((f.pipes[3].minor_loss, f.pipes[3].status), (2.0, PipeStatus::Closed));
    assert_eq!((f.pipes[5].minor_loss, f.pipes[5].status), (0.0, PipeStatus::Closed));
    assert_eq!(
        f.pumps[0],
        Pump {
            id: "PU1".into(),
            node1: "J2".into(),
            node2: "J4".into(),
            curve: PumpCurve::Head("pump".into()),
            speed: 0.9,
            pattern: Some("speed".into())
        }
    );
    assert_eq!(f.pumps[1].curve, PumpCurve::Power(7.5));
    let kinds: Vec<ValveKind> = f.valves.iter().map(|v| v.kind).collect();
    assert_eq!(
        kinds,
        [
            ValveKind::Prv,
            ValveKind::Psv,
            ValveKind::Pbv,
            ValveKind::Fcv,
            ValveKind::Tcv,
            ValveKind::Gpv,
            ValveKind::Pcv,
            ValveKind::Tcv
        ]
    );
    assert_eq!((f.valves[5].setting, f.valves[5].curve.as_deref()), (0.0, Some("loss")));
    assert_eq!((f.valves[6].setting, f.valves[6].curve.as_deref()), (100.0, Some("valve")));
    assert_eq!((f.valves[7].setting, f.valves[7].minor_loss), (0.0, 0.0));
    assert_eq!(f.demands[0].category.as_deref(), Some("homes"));
    assert_eq!((f.demands[1].pattern.as_deref(), f.demands[2].pattern.as_deref()), (None, Some("night")));
    assert_eq!(f.patterns[0].multipliers, [1.0, 1.1, 1.2, 0.9]);
    assert_eq!(f.curves[1].kind, Some(CurveKind::Volume));
    assert_eq!(f.statuses[2].action, LinkAction::Setting(0.8));
    assert_eq!(f.statuses[4].action, LinkAction::Closed);
    use ControlCondition::*;
    let conditions: Vec<&ControlCondition> = f.controls.iter().map(|c| &c.condition).collect();
    assert_eq!(
        conditions[2..],
        [&AtTime(21_600), &AtTime(5400), &AtClockTime(64_800), &AtClockTime(27_000), &AtTime(9015)]
    );
    assert!(!f.controls[6].enabled);
    assert_eq!(f.energy.pumps.len(), 2);
    assert_eq!(f.energy.pumps[0].efficiency_curve.as_deref(), Some("eff"));
    let t = &f.times;
    assert_eq!((t.duration, t.hydraulic_step, t.quality_step, t.rule_step), (172_800, 900, 300, 30));
    assert_eq!(
        (t.pattern_step, t.pattern_start, t.start_clocktime, t.statistic),
        (7200, 3600, 21_600, Statistic::Average)
    );
    assert_eq!(f.coordinates[1].y, 2000.0);
    assert_eq!(f.tags[1].tag, "trunk line");
    let warned: Vec<Section> = f.warnings().iter().map(|w| w.section).collect();
    assert_eq!(warned, [Section::Rules, Section::Leakage, Section::Energy]);
}

#[test]
fn every_element_type_round_trips() {
    let file = parse(EVERYTHING).unwrap();
    assert_eq!(round_trip(&file), file);
}

#[test]
fn every_flow_unit_round_trips_and_sets_its_defaults() {
    for units in FlowUnits::ALL {
        let text = format!("[JUNCTIONS]\nA 1\nB 2\n[PIPES]\nP A B\n[OPTIONS]\nUNITS {}\n", units.keyword());
        let file = parse(&text).unwrap();
        assert_eq!(file.options.flow_units, units);
        let expected = match units.system() {
            UnitSystem::Us => (330.0, 10.0),
            UnitSystem::Si => (100.0, 254.0),
        };
        assert_eq!((file.pipes[0].length, file.pipes[0].diameter), expected, "{units:?}");
        assert_eq!(round_trip(&file), file);
    }
}

#[test]
fn awkward_numbers_keep_every_digit() {
    let text = "[JUNCTIONS]\nA 0.1 1e-300\nB 123456789.123456789 -0.000123\n[PATTERNS]\np 0.30000000000000004 1e300\n";
    let file = parse(text).unwrap();
    assert_eq!(file.junctions[0].base_demand, 1e-300);
    assert_eq!(round_trip(&file), file);
}

/// The error a bad line gives: (line, section, field, text).
fn error_of(text: &str) -> (usize, Option<Section>, String, String) {
    match parse(text) {
        Err(InpError::Line { line, section, field, text, .. }) => (line, section, field, text),
        other => panic!("expected a line error, got {other:?}"),
    }
}

#[test]
fn a_malformed_line_names_line_section_and_field() {
    let base = "[JUNCTIONS]\nA 1\nB 2\n[RESERVOIRS]\nR 10\n[PATTERNS]\np 1\n[CURVES]\nc 1 2\n[PIPES]\nP A B\n";
    use Section::*;
    let cases: &[(&str, Section, &str, &str)] = &[
        ("[JUNCTIONS]\nC high", Junctions, "elevation", "high"),
        ("[JUNCTIONS]\nC 1 2 nopattern", Junctions, "pattern", "nopattern"),
        ("[JUNCTIONS]\nA 1", Junctions, "id", "A"),
        ("[RESERVOIRS]\nR2 x", Reservoirs, "head", "x"),
        ("[TANKS]\nT 1 2 3", Tanks, "maximum level", ""),
        ("[TANKS]\nT 1 2 3 4 -5", Tanks, "diameter", "-5"),
        ("[TANKS]\nT 1 2 3 4 5 0 nocurve", Tanks, "volume curve", "nocurve"),
        ("[TANKS]\nT 1 2 3 4 5 0 * maybe", Tanks, "overflow", "maybe"),
        ("[PIPES]\nP2 A Z", Pipes, "node 2", "Z"),
        ("[PIPES]\nP2 A A", Pipes, "node 2", "A"),
        ("[PIPES]\nP2 A B 0", Pipes, "length", "0"),
        ("[PIPES]\nP2 A B 10 x", Pipes, "diameter", "x"),
        ("[PIPES]\nP2 A B 10 100 130 0 SHUT", Pipes, "status", "SHUT"),
        ("[PIPES]\nP A B", Pipes, "id", "P"),
        ("[PUMPS]\nU A B", Pumps, "HEAD", ""),
        ("[PUMPS]\nU A B HEAD nocurve", Pumps, "head curve", "nocurve"),
        ("[PUMPS]\nU A B POWER -1", Pumps, "power", "-1"),
        ("[PUMPS]\nU A B POWER 1 SPEED", Pumps, "SPEED", ""),
        ("[PUMPS]\nU A B TORQUE 1", Pumps, "keyword", "TORQUE"),
        ("[VALVES]\nV A B 100 XYZ 1", Valves, "type", "XYZ"),
        ("[VALVES]\nV A R 100 PRV 1", Valves, "node 2", "R"),
        ("[VALVES]\nV A B 0 TCV 1", Valves, "diameter", "0"),
        ("[VALVES]\nV A B 100 GPV nocurve", Valves, "head-loss curve", "nocurve"),
        // Found by the garbled-input proptest: a GPV without its curve once read as setting 0.
        ("[VALVES]\nV A B 100 GPV", Valves, "head-loss curve", ""),
        ("[DEMANDS]\nA lots", Demands, "demand", "lots"),
        ("[DEMANDS]\nR 1", Demands, "junction", "R"),
        ("[EMITTERS]\nA -1", Emitters, "coefficient", "-1"),
        ("[STATUS]\nP ajar", Status, "setting", "ajar"),
        ("[STATUS]\nQ OPEN", Status, "link", "Q"),
        ("[STATUS]\nP A OPEN", Status, "link", "A"),
        ("[CONTROLS]\nLINK P OPEN IF NODE", Controls, "value", ""),
        ("[CONTROLS]\nLINK P OPEN IF NODE A NEAR 3", Controls, "BELOW/ABOVE", "NEAR"),
        ("[CONTROLS]\nLINK P OPEN AT TIME soon", Controls, "time", "soon"),
        ("[CONTROLS]\nLINK P -1 AT TIME 1", Controls, "setting", "-1"),
        ("[PATTERNS]\np 1 x", Patterns, "multiplier", "x"),
        ("[PATTERNS]\nq", Patterns, "multiplier", ""),
        ("[CURVES]\nc 1", Curves, "y", ""),
        ("[ENERGY]\nGlobal Efficiency 0", Energy, "efficiency", "0"),
        ("[ENERGY]\nPump P Efficiency c", Energy, "pump", "P"),
        ("[ENERGY]\nLocal Price 1", Energy, "keyword", "Local"),
        ("[OPTIONS]\nUnits furlongs", Options, "units", "furlongs"),
        ("[OPTIONS]\nHeadloss X-Y", Options, "headloss", "X-Y"),
        ("[OPTIONS]\nTrials many", Options, "trials", "many"),
        ("[OPTIONS]\nRequired Pressure 0.05", Options, "required pressure", "0.05"),
        ("[OPTIONS]\nWarp 9", Options, "option", "Warp"),
        ("[TIMES]\nDuration forever", Times, "time", "forever"),
        ("[TIMES]\nPattern Beginning 1", Times, "time option", "Beginning"),
        ("[TIMES]\nStatistic Median", Times, "statistic", "Median"),
        ("[COORDINATES]\nA 1 north", Coordinates, "y", "north"),
        ("[VERTICES]\nQ 1 2", Vertices, "link", "Q"),
        ("[TAGS]\nTHING A x", Tags, "NODE/LINK", "THING"),
    ];
    let base_lines = base.lines().count();
    for (tail, section, field, text) in cases {
        let (line, s, f, t) = error_of(&format!("{base}{tail}"));
        let expected_line = base_lines + tail.lines().count();
        assert_eq!((line, s, f.as_str(), t.as_str()), (expected_line, Some(*section), *field, *text), "{tail}");
    }
}

#[test]
fn file_level_errors() {
    let (line, section, field, text) = error_of("[TITLE]\nx\n[JUNCTIONS]\nA 1\n[PIPEZ]\n");
    assert_eq!(
        (line, section, field.as_str(), text.as_str()),
        (5, Some(Section::Junctions), "section header", "[PIPEZ]")
    );
    let (line, section, ..) = error_of("; comment\nA 1\n");
    assert_eq!((line, section), (2, None));
    let message = parse("[JUNCTIONS]\nA 1 x\n").unwrap_err().to_string();
    assert_eq!(
        message,
        "test.inp, line 2, section [JUNCTIONS], field 'demand': 'x' is not a number; write a decimal number such as 12.5"
    );
    let long_pattern = format!("[PATTERNS]\np{}\n", " 1".repeat(40));
    let (line, section, field, text) = error_of(&long_pattern);
    assert_eq!((line, section, field.as_str(), text.as_str()), (2, Some(Section::Patterns), "field 41", "1"));
    let missing = read_inp_file(Path::new("/nonexistent/net.inp")).unwrap_err();
    assert!(missing.to_string().starts_with("/nonexistent/net.inp: cannot read the file"), "{missing}");
}

/// One mutation of a line of text.
#[derive(Debug, Clone)]
enum Mutation {
    DropToken(usize, usize),
    SwapTokens(usize, usize, usize),
    ReplaceToken(usize, usize, String),
    Junk(usize, Vec<u8>),
    DropLine(usize),
    DuplicateLine(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let word = prop_oneof![
        Just("-1".to_string()),
        Just("0".to_string()),
        Just("1e309".to_string()),
        Just("nan".to_string()),
        Just("[".to_string()),
        Just("[END]".to_string()),
        Just("\"".to_string()),
        Just(";".to_string()),
        Just("CV".to_string()),
        Just("99999999999999999999".to_string()),
        "[A-Za-z0-9:.;\\[\\]\"-]{0,12}",
    ];
    prop_oneof![
        (any::<usize>(), any::<usize>()).prop_map(|(l, t)| Mutation::DropToken(l, t)),
        (any::<usize>(), any::<usize>(), any::<usize>()).prop_map(|(l, a, b)| Mutation::SwapTokens(l, a, b)),
        (any::<usize>(), any::<usize>(), word).prop_map(|(l, t, w)| Mutation::ReplaceToken(l, t, w)),
        (any::<usize>(), proptest::collection::vec(any::<u8>(), 0..40)).prop_map(|(l, b)| Mutation::Junk(l, b)),
        any::<usize>().prop_map(Mutation::DropLine),
        any::<usize>().prop_map(Mutation::DuplicateLine),
    ]
}

fn apply(lines: &mut Vec<String>, m: &Mutation) {
    if lines.is_empty() {
        return;
    }
    let n = lines.len();
    let edit_tokens = |line: &mut String, f: &dyn Fn(&mut Vec<String>)| {
        let mut tokens: Vec<String> = line.split_whitespace().map(str::to_string).collect();
        if !tokens.is_empty() {
            f(&mut tokens);
        }
        *line = tokens.join(" ");
    };
    match m {
        Mutation::DropToken(l, t) => edit_tokens(&mut lines[l % n], &|tokens| {
            let i = t % tokens.len();
            tokens.remove(i);
        }),
        Mutation::SwapTokens(l, a, b) => edit_tokens(&mut lines[l % n], &|tokens| {
            let len = tokens.len();
            tokens.swap(a % len, b % len);
        }),
        Mutation::ReplaceToken(l, t, w) => edit_tokens(&mut lines[l % n], &|tokens| {
            let i = t % tokens.len();
            tokens[i] = w.clone();
        }),
        Mutation::Junk(l, bytes) => lines[l % n].push_str(&String::from_utf8_lossy(bytes)),
        Mutation::DropLine(l) => {
            lines.remove(l % n);
        }
        Mutation::DuplicateLine(l) => {
            let line = lines[l % n].clone();
            lines.insert(l % n, line);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 400,
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261217),
        ..ProptestConfig::default()
    })]

    /// Garbled Net1 and EVERYTHING never panic; what reads, writes and reads back equal.
    #[test]
    fn garbled_text_never_panics(
        which in 0..3usize,
        mutations in proptest::collection::vec(mutation(), 1..6),
    ) {
        let source = match which {
            0 => example("Net1.inp"),
            1 => EVERYTHING.to_string(),
            _ => everything_for_the_model(),
        };
        let mut lines: Vec<String> = source.lines().map(str::to_string).collect();
        for m in &mutations {
            apply(&mut lines, m);
        }
        let text = lines.join("\n");
        if let Ok(file) = parse(&text) {
            let _ = file.warnings();
            prop_assert_eq!(round_trip(&file), file);
        }
        // Through the model too: an error or a model that writes and reads back.
        if let Ok(m) = read_inp_text(&text, Path::new("garbled.inp")) {
            let written = write_inp(&m);
            if let Ok(written) = written {
                prop_assert!(read_inp_text(&written, Path::new("written.inp")).is_ok(), "{}", written);
            }
        }
    }

    /// Random bytes never panic.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = parse(&String::from_utf8_lossy(&bytes));
        let mut text = "[JUNCTIONS]\n".to_string();
        text.push_str(&String::from_utf8_lossy(&bytes));
        let _ = parse(&text);
    }
}

// ---- the model ----

fn model(text: &str, name: &str) -> InpModel {
    read_inp_text(text, Path::new(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// EVERYTHING less its PCV, which the model refuses.
fn everything_for_the_model() -> String {
    EVERYTHING.replace(" V7 J5 J2 100 PCV 120 0 valve\n", "")
}

/// Two `.inp` texts hold the same numbers: token by token, numbers within 1e-12 relative.
fn assert_same_numbers(a: &str, b: &str, what: &str) {
    let (ta, tb): (Vec<&str>, Vec<&str>) = (a.split_whitespace().collect(), b.split_whitespace().collect());
    assert_eq!(ta.len(), tb.len(), "{what}: the texts differ in length\n{a}\n----\n{b}");
    for (x, y) in ta.iter().zip(&tb) {
        match (x.parse::<f64>(), y.parse::<f64>()) {
            (Ok(x), Ok(y)) => assert!((x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1e-300), "{what}: {x} vs {y}"),
            _ => assert_eq!(x, y, "{what}"),
        }
    }
}

const SHARED_IDS: &str = "the model requires ids unique over nodes and links (Network::new); EPANET's \
                          Net1-3 give a node and a pipe the same id";

#[test]
fn net1_in_model_units() {
    let m = model(&example("Net1.inp"), "Net1.inp");
    let net = &m.network;
    assert_eq!((net.name.as_str(), net.nodes.len(), net.links.len()), ("Net1", 11, 13));
    let node = |id: &str| net.nodes.iter().find(|n| n.id == id).unwrap();
    let link = |id: &str| net.links.iter().find(|l| l.id == id).unwrap();
    let gpm = 0.3048f64.powi(3) * 3600.0 / 448.831;
    // Junction 11: 150 gpm at pattern 1's first multiplier 1.0.
    assert!((node("11").demand() - 150.0 * gpm).abs() < 1e-12);
    assert!((node("11").elevation - 710.0 * 0.3048).abs() < 1e-12);
    assert!((node("9").elevation - 243.84).abs() < 1e-12, "reservoir head 800 ft");
    let NodeKind::Tank(tank) = &node("2").kind else { panic!("node 2 is a tank") };
    assert!((tank.initial_level - 36.576).abs() < 1e-12 && (tank.diameter - 15.3924).abs() < 1e-12);
    let LinkKind::Pipe(p10) = &link("10").kind else { panic!("pipe 10") };
    let c = p10.conduit.as_ref().unwrap();
    assert!((c.length - 3209.544).abs() < 1e-9 && (c.diameter - 0.4572).abs() < 1e-12);
    assert_eq!(c.roughness, crate::Roughness::HazenWilliams(100.0));
    let LinkKind::Pump(pump) = &link("9").kind else { panic!("pump 9") };
    let crate::PumpHead::Curve(curve) = &pump.head else { panic!("a head curve") };
    assert!((curve.points[0].0 - 1500.0 * gpm).abs() < 1e-9);
    assert!((curve.points[0].1 - 76.2 * crate::units::BAR_PER_METRE).abs() < 1e-12);
    assert_eq!(pump.efficiency, crate::Efficiency::Constant(75.0));
    let s = &m.schedule;
    assert_eq!((s.times.duration, s.times.hydraulic_step, s.times.pattern_step), (86_400, 3600, 7200));
    assert_eq!((s.demands.len(), s.patterns.len(), s.controls.len(), s.default_pattern.as_str()), (9, 1, 2, "1"));
    assert_eq!(
        s.controls[0].condition,
        crate::period::ControlCondition::NodeBelow { node: "2".into(), value: 110.0 * 0.3048 }
    );
    assert!(m.warnings.iter().any(|w| w.section == Section::Quality));
    assert_eq!(m.layout.coordinates.len(), 11);
}

#[test]
fn everything_in_model_units() {
    let m = model(&everything_for_the_model(), "everything.inp");
    let net = &m.network;
    let node = |id: &str| net.nodes.iter().find(|n| n.id == id).unwrap();
    let link = |id: &str| net.links.iter().find(|l| l.id == id).unwrap();
    let lps = 0.3048f64.powi(3) * 3600.0 / 28.317;
    let kpa = 1.0 / (6.895 * 0.4333 * 1.01) * 0.3048 * crate::units::BAR_PER_METRE;
    // J1: [DEMANDS] 2.5 (pattern day, first multiplier 1) + 1 (default pattern day) at × 1.1.
    assert!((node("J1").demand() - (2.5 + 1.0) * lps * 1.1).abs() < 1e-12);
    // J4's emitter 0.8 lps/m^0.6 → m³/h per bar^0.6.
    let bar_per_m = crate::units::BAR_PER_METRE;
    assert!((node("J4").emitter() - 0.8 * lps / bar_per_m.powf(0.6)).abs() < 1e-12);
    let v1 = link("V1");
    assert!((v1.initial_setting - 320.0 * kpa).abs() < 1e-12, "[STATUS] V1 320 kPa");
    assert!((link("V4").initial_setting - 12.5 * lps).abs() < 1e-12);
    assert_eq!(link("V4").initial_status, crate::ControlStatus::Open);
    assert_eq!((link("PU1").initial_setting, link("PU2").initial_status), (0.8, crate::ControlStatus::Closed));
    assert_eq!(link("P2").initial_status, crate::ControlStatus::Closed);
    let LinkKind::Pipe(p1) = &link("P1").kind else { panic!("P1") };
    assert_eq!(p1.conduit.as_ref().unwrap().roughness, crate::Roughness::DarcyWeisbach(0.26));
    assert!((net.options.viscosity - 1.2e-6).abs() < 1e-18);
    let crate::DemandModel::PressureDriven { minimum_pressure, required_pressure, exponent } = net.options.demand_model
    else {
        panic!("PDA")
    };
    assert!((minimum_pressure - 5.0 * kpa).abs() < 1e-12 && (required_pressure - 25.0 * kpa).abs() < 1e-12);
    assert_eq!(exponent, 0.7);
    let s = &m.schedule;
    assert_eq!((s.head_patterns.len(), s.speed_patterns.len(), s.demand_multiplier), (1, 1, 1.1));
    let crate::period::ControlAction::Setting(v1_at_6h) = s.controls[2].action else { panic!("a setting") };
    assert!((v1_at_6h - 280.0 * kpa).abs() < 1e-12);
    assert_eq!(s.controls[0].condition, crate::period::ControlCondition::NodeBelow { node: "T1".into(), value: 2.0 });
}

#[test]
fn a_pcv_is_refused_by_the_model() {
    let e = read_inp_text(EVERYTHING, Path::new("e.inp")).unwrap_err().to_string();
    assert!(e.contains("'V7', field 'type': PCV"), "{e}");
}

/// .inp → model → .inp → model → .inp: the two written texts hold the same numbers, in every
/// flow unit.
#[test]
fn model_round_trips_keep_every_number() {
    let mut cases: Vec<(String, String)> = vec![];
    for units in FlowUnits::ALL {
        let text = everything_for_the_model().replace(" units lps", &format!(" units {}", units.keyword()));
        cases.push((format!("everything in {}", units.keyword()), text));
    }
    for (name, text) in cases {
        let first = write_inp(&model(&text, &name)).unwrap();
        let second = write_inp(&model(&first, &name)).unwrap();
        assert_same_numbers(&first, &second, &name);
        // And the first model's text keeps the file's own numbers.
        let original = parse(&text).unwrap();
        let written = parse(&first).unwrap();
        assert_eq!(written.options.flow_units, original.options.flow_units, "{name}");
        assert_eq!(written.junctions.len(), original.junctions.len(), "{name}");
        for (a, b) in original.pipes.iter().zip(&written.pipes) {
            assert!((a.length - b.length).abs() <= 1e-12 * a.length, "{name}: pipe {}", a.id);
            assert!((a.diameter - b.diameter).abs() <= 1e-12 * a.diameter, "{name}: pipe {}", a.id);
        }
    }
}

/// EPANET's examples through the model, once the model lets a node and a link share an id.
#[test]
fn examples_through_the_model_keep_every_number() {
    for name in ["Net1.inp", "Net2.inp", "Net3.inp"] {
        let text = example(name);
        let first = write_inp(&model(&text, name)).expect(SHARED_IDS);
        let second = write_inp(&model(&first, name)).unwrap();
        assert_same_numbers(&first, &second, name);
    }
}

/// The booster station written as `.inp` and read back solves to the same flows. The pump
/// head tables are piecewise linear: the figure printed is the largest flow difference.
#[test]
fn booster_station_as_inp_solves_to_the_same_flows() {
    let booster = crate::booster_station();
    let text = write_inp(&InpModel::from_network(booster.clone())).unwrap();
    let back = model(&text, "booster_station.inp").network;
    // Both pumps at speed n, everything else as in the file.
    let solve = |net: &Network, n: f64| {
        let mut settings = net.initial_settings();
        for (k, link) in net.links.iter().enumerate() {
            if matches!(link.kind, LinkKind::Pump(_)) {
                settings[k] = n;
            }
        }
        let mut solver = crate::Solver::new(net);
        let mut state = crate::HydraulicState::cold(net);
        solver.solve_steady(net, &settings, &mut state).unwrap();
        state
    };
    for n in [1.0, 0.8] {
        let (a, b) = (solve(&booster, n), solve(&back, n));
        let mut worst: f64 = 0.0;
        for (k, link) in booster.links.iter().enumerate() {
            let j = back.links.iter().position(|l| l.id == link.id).unwrap();
            worst = worst.max((a.flows[k] - b.flows[j]).abs());
        }
        eprintln!("booster station via .inp, pumps at n = {n}: largest flow difference {worst:.3e} m³/h");
        assert!(worst < 1e-6, "n = {n}: {worst}");
    }
}

/// `file` with every link id that is also a node id renamed `<id>~link` wherever it is named,
/// for the model's one id name space (see `SHARED_IDS`).
fn with_distinct_link_ids(mut file: InpFile) -> InpFile {
    let nodes: std::collections::HashSet<String> = file
        .junctions
        .iter()
        .map(|j| j.id.clone())
        .chain(file.reservoirs.iter().map(|r| r.id.clone()))
        .chain(file.tanks.iter().map(|t| t.id.clone()))
        .collect();
    let rename = |id: &mut String| {
        if nodes.contains(id.as_str()) {
            id.push_str("~link");
        }
    };
    file.pipes.iter_mut().for_each(|p| rename(&mut p.id));
    file.pumps.iter_mut().for_each(|p| rename(&mut p.id));
    file.valves.iter_mut().for_each(|v| rename(&mut v.id));
    file.statuses.iter_mut().for_each(|s| rename(&mut s.link));
    file.controls.iter_mut().for_each(|c| rename(&mut c.link));
    file.energy.pumps.iter_mut().for_each(|e| rename(&mut e.pump));
    file.vertices.iter_mut().for_each(|v| rename(&mut v.link));
    file.tags.iter_mut().filter(|t| t.object == TagObject::Link).for_each(|t| rename(&mut t.id));
    file
}

/// EPANET's examples (their shared ids made distinct) through the model and back keep every
/// number, and Net1 runs its 24 hours.
#[test]
fn examples_with_distinct_ids_through_the_model() {
    for name in ["Net1.inp", "Net2.inp", "Net3.inp"] {
        let text = write_inp_file(&with_distinct_link_ids(parse(&example(name)).unwrap()));
        let first = write_inp(&model(&text, name)).unwrap();
        let second = write_inp(&model(&first, name)).unwrap();
        assert_same_numbers(&first, &second, name);
    }
    let text = write_inp_file(&with_distinct_link_ids(parse(&example("Net1.inp")).unwrap()));
    let m = model(&text, "Net1.inp");
    let run = crate::period::run(&m.network, &m.schedule, crate::period::RunOptions::default()).unwrap();
    let times: Vec<u64> = run.times().collect();
    assert_eq!((times.first(), times.last()), (Some(&0), Some(&86_400)));
    let tank = m.network.nodes.iter().position(|n| n.id == "2").unwrap();
    let pump = m.network.links.iter().position(|l| l.id == "9~link").unwrap();
    let mut pump_states = std::collections::BTreeSet::new();
    for s in &run.snapshots {
        // Tank 2 stays between its levels, 100 and 150 ft; its controls switch pump 9.
        let level_ft = s.tank_levels[0] / 0.3048;
        assert!((100.0 - 1e-6..=150.0 + 1e-6).contains(&level_ft), "t = {}: {level_ft} ft", s.time);
        pump_states.insert(s.status[pump] == crate::LinkStatus::Closed);
    }
    assert_eq!(run.tanks, [tank]);
    assert_eq!(pump_states.len(), 2, "pump 9 both runs and stops over the day");
}

/// A grid of `n` × `n` junctions fed from one reservoir, with a demand pattern, coordinates and
/// a second demand category on every tenth junction: a large file in EPANET's layout.
fn grid_inp(n: usize) -> String {
    let mut t = String::from("[TITLE]\ngrid\n[JUNCTIONS]\n");
    let id = |r: usize, c: usize| format!("J{r}-{c}");
    for r in 0..n {
        for c in 0..n {
            t.push_str(&format!(
                " {} {} {} day\n",
                id(r, c),
                100.0 - (r + c) as f64 * 0.01,
                0.5 + (r * c % 7) as f64 * 0.1
            ));
        }
    }
    t.push_str("[RESERVOIRS]\n R 150\n[PIPES]\n");
    t.push_str(&format!(" feed R {} 100 600 120\n", id(0, 0)));
    for r in 0..n {
        for c in 0..n {
            if c + 1 < n {
                t.push_str(&format!(" h{r}-{c} {} {} 100 {} 110\n", id(r, c), id(r, c + 1), 300 - 2 * (c % 50)));
            }
            if r + 1 < n {
                t.push_str(&format!(" v{r}-{c} {} {} 100 {} 110\n", id(r, c), id(r + 1, c), 300 - 2 * (r % 50)));
            }
        }
    }
    t.push_str("[DEMANDS]\n");
    for r in (0..n).step_by(10) {
        for c in 0..n {
            t.push_str(&format!(" {} 0.5 day\n {} 0.25 ;fire\n", id(r, c), id(r, c)));
        }
    }
    t.push_str(
        "[PATTERNS]\n day 0.5 0.7 1.0 1.3 1.2 0.8\n[OPTIONS]\n UNITS LPS\n[TIMES]\n DURATION 24:00\n[COORDINATES]\n",
    );
    for r in 0..n {
        for c in 0..n {
            t.push_str(&format!(" {} {} {}\n", id(r, c), c * 10, r * 10));
        }
    }
    t
}

#[test]
fn a_large_file_reads_and_writes_back() {
    let n = 100;
    let text = grid_inp(n);
    let start = std::time::Instant::now();
    let file = parse(&text).unwrap();
    let parsed = start.elapsed();
    let m = model(&text, "grid.inp");
    let modelled = start.elapsed();
    let written = write_inp(&m).unwrap();
    let total = start.elapsed();
    eprintln!(
        "grid of {} junctions, {} pipes ({} kB): parse {:.1} ms, + model {:.1} ms, + write {:.1} ms",
        file.junctions.len(),
        file.pipes.len(),
        text.len() / 1000,
        parsed.as_secs_f64() * 1e3,
        (modelled - parsed).as_secs_f64() * 1e3,
        (total - modelled).as_secs_f64() * 1e3
    );
    assert_eq!((file.junctions.len(), file.pipes.len()), (n * n, 2 * n * (n - 1) + 1));
    assert_eq!(m.schedule.demands.len(), n * n + n * n / 10);
    assert_same_numbers(&written, &write_inp(&model(&written, "grid.inp")).unwrap(), "grid");
}

/// A `.toml` network of EPANET's elements (tank, PDA, emitters, a CV and a closed pipe, a
/// 3-point-curve and a constant-power pump, PRV, GPV) written as `.inp` and read back solves to
/// the same flows and heads (its closed pipe shut tight in both), both solved to the ACCURACY the
/// file is written with (the tightest EPANET takes, 1e-5: see `from_model`). Its pipes of three
/// formulas cannot share one `.inp` file; with its D-W and C-M pipes made H-W they can.
#[test]
fn toml_epanet_elements_as_inp_solve_to_the_same_flows() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/epanet_elements.toml");
    let mixed = crate::load_network(path).unwrap();
    let e = write_inp(&InpModel::from_network(mixed)).unwrap_err().to_string();
    assert!(e.contains("'p2', field 'formula'"), "{e}");
    let toml = std::fs::read_to_string(path)
        .unwrap()
        .replace("formula = \"darcy-weisbach\"\nroughness = 0.26", "formula = \"hazen-williams\"\nroughness = 120.0")
        .replace("formula = \"chezy-manning\"\nroughness = 0.012", "formula = \"hazen-williams\"\nroughness = 130.0");
    let mut net = crate::parse_network(&toml, Path::new("epanet_elements.toml")).unwrap();
    let text = write_inp(&InpModel::from_network(net.clone())).unwrap();
    let mut back = model(&text, "epanet_elements.inp").network;
    // Read from `.inp`, the closed pipe leaks as in EPANET; shut tight, as the `.toml` has it.
    assert_eq!(back.options.closed_link_conductance, crate::coefficients::epanet_closed_conductance());
    back.options.closed_link_conductance = 0.0;
    assert_eq!(back.options.accuracy, Some(ACCURACY_RANGE.0));
    net.options.accuracy = back.options.accuracy;
    let solve = |net: &Network| {
        let mut solver = crate::Solver::new(net);
        let mut state = crate::HydraulicState::cold(net);
        solver.solve_steady(net, &net.initial_settings(), &mut state).unwrap();
        state
    };
    let (a, b) = (solve(&net), solve(&back));
    let mut worst: f64 = 0.0;
    for (k, link) in net.links.iter().enumerate() {
        let j = back.links.iter().position(|l| l.id == link.id).unwrap();
        worst = worst.max((a.flows[k] - b.flows[j]).abs());
    }
    for (i, node) in net.nodes.iter().enumerate() {
        let j = back.nodes.iter().position(|n| n.id == node.id).unwrap();
        assert!((a.heads[i] - b.heads[j]).abs() < 1e-9, "{}: {} vs {}", node.id, a.heads[i], b.heads[j]);
    }
    eprintln!("epanet_elements.toml via .inp: largest flow difference {worst:.3e} m³/h");
    assert!(worst < 1e-9, "{worst}");
}
