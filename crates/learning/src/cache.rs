//! The surrogate cache: a plant's surrogate is trained on first use and kept beside its network
//! file, under a name made from the network's content. For the network file `DIR/NAME.toml`
//! (any extension) the cached surrogate is
//!
//! ```text
//! DIR/NAME.surrogate-<16 hex digits of Network::fingerprint>.json
//! ```
//!
//! so a network whose parameters change is looked up under another name, misses, and is
//! trained again: a stale model is never served. The sizes are the caller's
//! ([`sizes_for_plant`](crate::surrogate::sizes_for_plant) for a plant's); the file is written
//! atomically ([`Surrogate::save`]); a cached file that does not read, or does not model this
//! plant, is trained again with a warning on stderr. Training shows a progress
//! bar on stderr where stderr is a terminal. Old files of a changed network stay beside it
//! until removed by hand.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use agents::Agents;
use hydraulics::Network;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::dataset::Sampling;
use crate::error::LearningError;
use crate::mlp::TrainOptions;
use crate::surrogate::Surrogate;

/// Where the cached surrogate of `network`, read from `network_file`, lives.
pub fn cache_path(network_file: &Path, network: &Network) -> PathBuf {
    let stem = network_file.file_stem().map_or_else(|| network.name.clone(), |s| s.to_string_lossy().to_string());
    let fingerprint = network.fingerprint();
    let digits = fingerprint.rsplit(':').next().unwrap_or(&fingerprint);
    network_file.with_file_name(format!("{stem}.surrogate-{digits}.json"))
}

/// Whether a progress bar is drawn while training.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// On stderr, where it is a terminal.
    Bar,
    Hidden,
}

/// What [`load_or_train`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Read from the cache.
    Loaded,
    /// Trained: there was no cached file.
    Trained,
    /// Trained again: the cached file could not be used, for this reason (also printed as a
    /// warning).
    Retrained { reason: String },
}

/// A cached or freshly trained surrogate.
#[derive(Debug, Clone)]
pub struct Cached {
    pub surrogate: Surrogate,
    /// The cache file ([`cache_path`]).
    pub path: PathBuf,
    pub outcome: Outcome,
    /// Why the trained surrogate could not be written to the cache (it is used all the same).
    pub not_written: Option<String>,
}

/// The cached surrogate of `network` if its file exists: `Ok(None)` where it does not, an
/// error where it does not read or does not model this plant.
pub fn load(network_file: &Path, network: &Network, agents: &Agents) -> Result<Option<Surrogate>, LearningError> {
    let path = cache_path(network_file, network);
    if !path.exists() {
        return Ok(None);
    }
    let s = Surrogate::load(&path)?;
    s.check(network, agents, &path.display().to_string())?;
    Ok(Some(s))
}

/// One plant is trained at a time in a process: runs started together on the same plant wait
/// for the first one's surrogate instead of each training their own.
static TRAINING: Mutex<()> = Mutex::new(());

/// The cached surrogate of `network` (read from `network_file`), or one trained now with
/// `sizes` (sampling and training; [`sizes_for_plant`](crate::surrogate::sizes_for_plant)
/// gives the plant's) and written to the cache. The cache holds one surrogate per network content, whatever sizes it was trained with.
pub fn load_or_train(
    network_file: &Path,
    network: &Network,
    agents: &Agents,
    sizes: &(Sampling, TrainOptions),
    progress: Progress,
) -> Result<Cached, LearningError> {
    let path = cache_path(network_file, network);
    let cached = |surrogate| Cached { surrogate, path: path.clone(), outcome: Outcome::Loaded, not_written: None };
    if let Ok(Some(s)) = load(network_file, network, agents) {
        return Ok(cached(s));
    }
    let _training = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let outcome = match load(network_file, network, agents) {
        Ok(Some(s)) => return Ok(cached(s)),
        Ok(None) => Outcome::Trained,
        Err(e) => {
            let reason = e.to_string();
            eprintln!("warning: the cached surrogate cannot be used, training it again: {reason}");
            Outcome::Retrained { reason }
        }
    };
    let surrogate = train(network, agents, &sizes.0, &sizes.1, progress)?;
    let not_written = surrogate.save(&path).err().map(|e| {
        let reason = e.to_string();
        eprintln!("warning: the trained surrogate could not be cached: {reason}");
        reason
    });
    Ok(Cached { surrogate, path, outcome, not_written })
}

/// [`Surrogate::fit`] with a bar of the epochs.
pub fn train(
    network: &Network,
    agents: &Agents,
    sampling: &Sampling,
    options: &TrainOptions,
    progress: Progress,
) -> Result<Surrogate, LearningError> {
    let bar = match progress {
        Progress::Bar => ProgressBar::with_draw_target(Some(options.epochs as u64), ProgressDrawTarget::stderr()),
        Progress::Hidden => ProgressBar::hidden(),
    };
    if let Ok(style) = ProgressStyle::with_template(
        "training the surrogate of {msg}: {bar:30} epoch {pos}/{len}, {elapsed} elapsed, {eta} left",
    ) {
        bar.set_style(style);
    }
    bar.set_message(format!(
        "'{}' ({} agents, {} samples, hidden {:?})",
        network.name,
        agents.len(),
        sampling.samples,
        options.hidden
    ));
    let result = Surrogate::fit(network, agents, sampling, options, &mut |epoch, _| bar.set_position(epoch as u64 + 1));
    bar.finish_and_clear();
    result
}
