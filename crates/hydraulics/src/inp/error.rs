//! Typed errors of the `.inp` reader: every one names the file, the line, the section, the field
//! and the offending text, and says what to do.

use std::path::PathBuf;

use super::section::Section;

/// An `.inp` file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum InpError {
    #[error("{path}: cannot read the file: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    /// A line that cannot be read. `section` is `None` before the first section header;
    /// `text` is the offending token (empty when the field is missing).
    #[error("{path}, line {line}, {}, field '{field}': {}", section_name(.section), describe(.text, .message))]
    Line { path: PathBuf, line: usize, section: Option<Section>, field: String, text: String, message: String },
    /// A component the model rejects, or one the `.inp` format cannot describe.
    #[error("{path}: component '{component}', field '{field}': {message}")]
    Component { path: PathBuf, component: String, field: String, message: String },
}

impl InpError {
    /// A component error of the file `path`.
    pub fn component(path: &std::path::Path, component: &str, field: &str, message: impl Into<String>) -> InpError {
        InpError::Component {
            path: path.to_path_buf(),
            component: component.to_string(),
            field: field.to_string(),
            message: message.into(),
        }
    }
}

fn section_name(section: &Option<Section>) -> String {
    match section {
        Some(s) => format!("section {}", s.header()),
        None => "before any section".to_string(),
    }
}

fn describe(text: &str, message: &str) -> String {
    if text.is_empty() { message.to_string() } else { format!("'{text}' {message}") }
}

/// What is wrong with one field of a line; the section reader adds file, line and section.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Fault {
    pub field: String,
    pub text: String,
    pub message: String,
}

impl Fault {
    pub fn new(field: &str, text: &str, message: impl Into<String>) -> Fault {
        Fault { field: field.to_string(), text: text.to_string(), message: message.into() }
    }

    /// A field the line does not have.
    pub fn missing(field: &str) -> Fault {
        Fault::new(field, "", format!("is missing; add the {field} to the line"))
    }

    /// The error for this fault on `line` of `section` in the file `path`.
    pub fn at(self, path: &std::path::Path, line: usize, section: Option<Section>) -> InpError {
        InpError::Line {
            path: path.to_path_buf(),
            line,
            section,
            field: self.field,
            text: self.text,
            message: self.message,
        }
    }
}
