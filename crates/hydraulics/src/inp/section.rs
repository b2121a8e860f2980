//! The sections of an `.inp` file and what fluidmas does with each.

/// An `.inp` section, as EPANET 2.3 knows them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Section {
    Title,
    Junctions,
    Reservoirs,
    Tanks,
    Pipes,
    Pumps,
    Valves,
    Controls,
    Rules,
    Demands,
    Sources,
    Emitters,
    Patterns,
    Curves,
    Quality,
    Status,
    Roughness,
    Energy,
    Reactions,
    Mixing,
    Report,
    Times,
    Options,
    Coordinates,
    Vertices,
    Labels,
    Backdrop,
    Tags,
    Leakage,
    End,
}

impl Section {
    /// Every section, in EPANET's order of its section table.
    pub const ALL: [Section; 30] = [
        Section::Title,
        Section::Junctions,
        Section::Reservoirs,
        Section::Tanks,
        Section::Pipes,
        Section::Pumps,
        Section::Valves,
        Section::Controls,
        Section::Rules,
        Section::Demands,
        Section::Sources,
        Section::Emitters,
        Section::Patterns,
        Section::Curves,
        Section::Quality,
        Section::Status,
        Section::Roughness,
        Section::Energy,
        Section::Reactions,
        Section::Mixing,
        Section::Report,
        Section::Times,
        Section::Options,
        Section::Coordinates,
        Section::Vertices,
        Section::Labels,
        Section::Backdrop,
        Section::Tags,
        Section::Leakage,
        Section::End,
    ];

    /// The header line, e.g. `[PIPES]`.
    pub fn header(self) -> &'static str {
        match self {
            Section::Title => "[TITLE]",
            Section::Junctions => "[JUNCTIONS]",
            Section::Reservoirs => "[RESERVOIRS]",
            Section::Tanks => "[TANKS]",
            Section::Pipes => "[PIPES]",
            Section::Pumps => "[PUMPS]",
            Section::Valves => "[VALVES]",
            Section::Controls => "[CONTROLS]",
            Section::Rules => "[RULES]",
            Section::Demands => "[DEMANDS]",
            Section::Sources => "[SOURCES]",
            Section::Emitters => "[EMITTERS]",
            Section::Patterns => "[PATTERNS]",
            Section::Curves => "[CURVES]",
            Section::Quality => "[QUALITY]",
            Section::Status => "[STATUS]",
            Section::Roughness => "[ROUGHNESS]",
            Section::Energy => "[ENERGY]",
            Section::Reactions => "[REACTIONS]",
            Section::Mixing => "[MIXING]",
            Section::Report => "[REPORT]",
            Section::Times => "[TIMES]",
            Section::Options => "[OPTIONS]",
            Section::Coordinates => "[COORDINATES]",
            Section::Vertices => "[VERTICES]",
            Section::Labels => "[LABELS]",
            Section::Backdrop => "[BACKDROP]",
            Section::Tags => "[TAGS]",
            Section::Leakage => "[LEAKAGE]",
            Section::End => "[END]",
        }
    }

    /// The section a header token names (it starts with the header, any case, as in EPANET).
    pub fn from_header(token: &str) -> Option<Section> {
        Section::ALL.into_iter().find(|s| super::lex::is_keyword(token, s.header()))
    }

    /// Why fluidmas keeps a section verbatim instead of reading it, or `None` for the sections
    /// it reads. The reason is the text of the warning a non-empty kept section raises.
    pub fn kept_because(self) -> Option<&'static str> {
        Some(match self {
            Section::Rules => {
                "rule-based controls are not applied (only simple [CONTROLS] are); the hydraulics may differ from EPANET's"
            }
            Section::Leakage => "pipe leakage is not modelled; the hydraulics may differ from EPANET's",
            Section::Roughness => "ignored, as EPANET ignores it",
            Section::Quality | Section::Sources | Section::Reactions | Section::Mixing => {
                "water quality is not simulated; kept for writing back"
            }
            Section::Report | Section::Labels | Section::Backdrop => {
                "no effect on the hydraulics; kept for writing back"
            }
            _ => return None,
        })
    }
}

impl std::fmt::Display for Section {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.header())
    }
}
