//! EPANET's lexical rules for `.inp` lines (EPANET 2.2 `input2.c`): a `;` starts a comment to the
//! end of the line; tokens are separated by spaces, tabs and line ends; a token that begins with
//! `"` runs to the next `"`; keywords match when the token *starts with* the keyword, in any case
//! (`Headloss` matches `HEADL`); times are decimal hours, `h:mm(:ss)`, or a number with a unit.

use super::error::Fault;

/// One non-blank line of a section: its 1-based number in the file, its tokens, the comment
/// after `;` (if any) and the raw text (kept verbatim for the sections fluidmas does not model).
#[derive(Debug, Clone)]
pub(crate) struct Line {
    pub number: usize,
    pub tokens: Vec<String>,
    pub comment: Option<String>,
    pub raw: String,
}

impl Line {
    pub fn new(number: usize, raw: &str) -> Line {
        let (tokens, comment) = tokenize(raw);
        Line { number, tokens, comment, raw: raw.trim_end().to_string() }
    }

    /// Token `index`, named `field` in the error when it is missing.
    pub fn token(&self, index: usize, field: &str) -> Result<&str, Fault> {
        self.tokens.get(index).map(String::as_str).ok_or_else(|| Fault::missing(field))
    }

    /// Token `index` if the line has it.
    pub fn optional(&self, index: usize) -> Option<&str> {
        self.tokens.get(index).map(String::as_str)
    }

    /// Token `index` as a finite number.
    pub fn number(&self, index: usize, field: &str) -> Result<f64, Fault> {
        number(self.token(index, field)?, field)
    }

    /// Token `index` as a finite number, `default` when the line is shorter.
    pub fn number_or(&self, index: usize, field: &str, default: f64) -> Result<f64, Fault> {
        match self.optional(index) {
            Some(text) => number(text, field),
            None => Ok(default),
        }
    }
}

/// Split a line into tokens and its comment, as EPANET's `gettokens`.
pub(crate) fn tokenize(raw: &str) -> (Vec<String>, Option<String>) {
    let (data, comment) = match raw.split_once(';') {
        Some((data, comment)) => {
            let comment = comment.trim_end_matches(['\n', '\r']);
            (data, (!comment.is_empty()).then(|| comment.to_string()))
        }
        None => (raw, None),
    };
    let separator = |c: char| matches!(c, ' ' | '\t' | '\n' | '\r');
    let mut tokens = Vec::new();
    let mut rest = data;
    loop {
        rest = rest.trim_start_matches(separator);
        if rest.is_empty() {
            break;
        }
        if let Some(quoted) = rest.strip_prefix('"') {
            let end = quoted.find(['"', '\n', '\r']).unwrap_or(quoted.len());
            tokens.push(quoted[..end].to_string());
            rest = quoted.get(end + 1..).unwrap_or("");
        } else {
            let end = rest.find(separator).unwrap_or(rest.len());
            tokens.push(rest[..end].to_string());
            rest = &rest[end..];
        }
    }
    (tokens, comment)
}

/// Does `token` start with `keyword` (ASCII, any case)? EPANET's `match`.
pub(crate) fn is_keyword(token: &str, keyword: &str) -> bool {
    let (t, k) = (token.as_bytes(), keyword.as_bytes());
    !k.is_empty() && t.len() >= k.len() && t[..k.len()].eq_ignore_ascii_case(k)
}

/// A finite number (EPANET's `strtod`, less hexadecimal, infinities and NaN).
pub(crate) fn parse_number(text: &str) -> Option<f64> {
    text.parse::<f64>().ok().filter(|x| x.is_finite())
}

/// A finite number, or a fault naming `field`.
pub(crate) fn number(text: &str, field: &str) -> Result<f64, Fault> {
    parse_number(text).ok_or_else(|| Fault::new(field, text, "is not a number; write a decimal number such as 12.5"))
}

/// A time as EPANET's `hour()` reads it, in hours: `value` is decimal hours or `h:mm(:ss)`;
/// `units` (may be empty) is SEC, MIN, HOURS or DAYS after a decimal value, AM or PM after a
/// clock time. `None` when it cannot be read.
pub(crate) fn parse_hours(value: &str, units: &str) -> Option<f64> {
    let parts: Vec<&str> = value.split(':').collect();
    if parts.len() > 3 || parts.iter().any(|p| p.is_empty()) {
        return None;
    }
    let numbers: Option<Vec<f64>> = parts.iter().map(|p| parse_number(p)).collect();
    let numbers = numbers?;
    if numbers.iter().any(|x| *x < 0.0) {
        return None;
    }
    let hours = numbers.first().copied().unwrap_or(0.0)
        + numbers.get(1).copied().unwrap_or(0.0) / 60.0
        + numbers.get(2).copied().unwrap_or(0.0) / 3600.0;
    if units.is_empty() {
        return Some(hours);
    }
    if numbers.len() == 1 {
        for (keyword, factor) in [("SEC", 1.0 / 3600.0), ("MIN", 1.0 / 60.0), ("HOU", 1.0), ("DAY", 24.0)] {
            if is_keyword(units, keyword) {
                return Some(hours * factor);
            }
        }
    }
    // A clock time: 12 am is midnight, 12 pm is noon.
    let am = is_keyword(units, "AM");
    if !(am || is_keyword(units, "PM")) || hours >= 13.0 {
        return None;
    }
    Some(match (am, hours >= 12.0) {
        (true, true) => hours - 12.0,
        (true, false) | (false, true) => hours,
        (false, false) => hours + 12.0,
    })
}

/// The largest time fluidmas accepts, in seconds (about 31,700 years): keeps i64 arithmetic safe.
const MAX_SECONDS: f64 = 1e12;

/// Hours → whole seconds, rounded (EPANET's `[TIMES]` rounds; its controls truncate, which can
/// lose a second to rounding of `h:mm:ss` — fluidmas rounds both).
pub(crate) fn hours_to_seconds(hours: f64) -> Option<i64> {
    let seconds = (3600.0 * hours).round();
    (seconds.is_finite() && (0.0..=MAX_SECONDS).contains(&seconds)).then_some(seconds as i64)
}

/// Seconds written as `h:mm:ss`, which [`parse_hours`] reads back to the same second.
pub(crate) fn clock(seconds: i64) -> String {
    format!("{}:{:02}:{:02}", seconds / 3600, (seconds / 60) % 60, seconds % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_comments_and_quotes() {
        let (t, c) = tokenize(" 10  \t710  0 \t;a comment\r\n");
        assert_eq!(t, ["10", "710", "0"]);
        assert_eq!(c.as_deref(), Some("a comment"));
        let (t, c) = tokenize("LINK \"pump one\" OPEN");
        assert_eq!(t, ["LINK", "pump one", "OPEN"]);
        assert_eq!(c, None);
        let (t, _) = tokenize("\"open");
        assert_eq!(t, ["open"]);
        let (t, c) = tokenize(";only a comment");
        assert!(t.is_empty());
        assert_eq!(c.as_deref(), Some("only a comment"));
        assert!(tokenize("  \t ").0.is_empty());
    }

    #[test]
    fn keywords_match_by_prefix_in_any_case() {
        assert!(is_keyword("Headloss", "HEADL"));
        assert!(is_keyword("h-w", "H-W"));
        assert!(!is_keyword("HEA", "HEADL"));
        assert!(!is_keyword("anything", ""));
    }

    #[test]
    fn numbers_are_finite() {
        assert_eq!(parse_number("1e3"), Some(1000.0));
        assert_eq!(parse_number(".5"), Some(0.5));
        assert_eq!(parse_number("-7."), Some(-7.0));
        assert_eq!(parse_number("nan"), None);
        assert_eq!(parse_number("inf"), None);
        assert_eq!(parse_number("12a"), None);
        assert!(number("x", "length").is_err());
    }

    #[test]
    fn times_as_epanet_reads_them() {
        assert_eq!(parse_hours("24:00", ""), Some(24.0));
        assert_eq!(parse_hours("1:30:36", ""), Some(1.0 + 30.0 / 60.0 + 36.0 / 3600.0));
        assert_eq!(parse_hours("5", "MINUTES"), Some(5.0 / 60.0));
        assert_eq!(parse_hours("90", "sec"), Some(0.025));
        assert_eq!(parse_hours("2", "days"), Some(48.0));
        assert_eq!(parse_hours("12", "am"), Some(0.0));
        assert_eq!(parse_hours("12", "PM"), Some(12.0));
        assert_eq!(parse_hours("1:50", "pm"), Some(13.0 + 50.0 / 60.0));
        assert_eq!(parse_hours("13", "pm"), None);
        assert_eq!(parse_hours("1::0", ""), None);
        assert_eq!(parse_hours("-1", ""), None);
        assert_eq!(parse_hours("5", "fortnights"), None);
        assert_eq!(hours_to_seconds(1.0 + 30.0 / 60.0 + 36.0 / 3600.0), Some(5436));
        assert_eq!(hours_to_seconds(1e300), None);
        for s in [0, 1, 59, 3599, 3600, 86_399, 90_061, 1_000_000] {
            let text = clock(s);
            assert_eq!(parse_hours(&text, "").and_then(hours_to_seconds), Some(s), "{text}");
        }
    }
}
