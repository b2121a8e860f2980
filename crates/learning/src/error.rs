//! The errors of reading, writing, training and using a learned model.

use std::path::{Path, PathBuf};

/// Why a learned model could not be read, written, trained or used.
#[derive(Debug, thiserror::Error)]
pub enum LearningError {
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{origin}: not a valid {what} file: {message}")]
    Format { origin: String, what: &'static str, message: String },
    #[error("{origin}: {message}")]
    Mismatch { origin: String, message: String },
    /// Training met a loss or a weight that is not finite (a NaN or ∞ in the data, or a
    /// diverging step); training stops there instead of carrying it on into the weights.
    #[error("training stopped at epoch {epoch}, batch {batch}: the {what} is {value}")]
    NotFinite { epoch: usize, batch: usize, what: &'static str, value: f64 },
}

impl LearningError {
    pub(crate) fn io(path: &Path, error: std::io::Error) -> Self {
        LearningError::Io { path: path.to_path_buf(), error }
    }
}
