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
/// for the first one's surrogate instead of each training their own. The training runs
/// [`apart`], so a waiting run never holds up the one that trains.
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
    let surrogate = apart(|| train(network, agents, &sizes.0, &sizes.1, progress))?;
    let not_written = surrogate.save(&path).err().map(|e| {
        let reason = e.to_string();
        eprintln!("warning: the trained surrogate could not be cached: {reason}");
        reason
    });
    Ok(Cached { surrogate, path, outcome, not_written })
}

/// Run `work` on a thread of its own, in a rayon pool of its own, and wait for it. The caller
/// may be a worker of rayon's global pool (one run of a parallel study) while other workers wait
/// on [`TRAINING`]: waiting here in rayon, the caller could pick up another run that waits for
/// this very training, and the global pool's workers may all be waiting.
fn apart<T: Send>(work: impl FnOnce() -> T + Send) -> T {
    std::thread::scope(|scope| {
        let worker = scope.spawn(|| match rayon::ThreadPoolBuilder::new().build() {
            Ok(pool) => pool.install(work),
            Err(_) => work(),
        });
        worker.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    })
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

#[cfg(test)]
mod tests {
    use super::*;
    use agents::CostWeights;
    use hydraulics::{LinkKind, generate};

    /// Small sizes: these tests check the cache, not the fit.
    fn small() -> (Sampling, TrainOptions) {
        (
            Sampling { samples: 300, ..Sampling::default() },
            TrainOptions { hidden: vec![6, 6], epochs: 2, ..TrainOptions::default() },
        )
    }

    /// A fresh folder with a generated 1-zone, 2-valve building written as `plant.toml`.
    fn plant(tag: &str) -> (PathBuf, PathBuf, Network) {
        let dir = std::env::temp_dir().join(format!("fluidmas-cache-{tag}-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        std::fs::create_dir_all(&dir).unwrap();
        let net = generate::building(&generate::BuildingSpec::new(1, 2, 1)).unwrap();
        let file = dir.join("plant.toml");
        std::fs::write(&file, hydraulics::write_network(&net, "")).unwrap();
        (dir, file.clone(), hydraulics::load_network(&file).unwrap())
    }

    fn surrogate_files(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .filter(|n| n.contains(".surrogate-"))
            .collect();
        names.sort();
        names
    }

    #[test]
    fn the_cache_file_is_named_by_the_network_file_and_its_fingerprint() {
        let net = hydraulics::booster_station();
        let path = cache_path(Path::new("/plants/station.toml"), &net);
        let digits = net.fingerprint().trim_start_matches("fnv1a64:").to_string();
        assert_eq!(path, Path::new(&format!("/plants/station.surrogate-{digits}.json")));
        assert_eq!(digits, "9756d06b35b312a2");
    }

    #[test]
    fn a_second_use_loads_the_cached_surrogate_without_training() {
        let (dir, file, net) = plant("hit");
        let agents = Agents::from_network(&net, &CostWeights::default());
        assert!(load(&file, &net, &agents).unwrap().is_none(), "nothing cached yet");
        let first = load_or_train(&file, &net, &agents, &small(), Progress::Hidden).unwrap();
        assert_eq!((first.outcome.clone(), first.not_written.clone()), (Outcome::Trained, None));
        assert_eq!(first.path, cache_path(&file, &net));
        let written = std::fs::metadata(&first.path).unwrap().modified().unwrap();
        // Other sizes would train another surrogate: a load returns the cached one instead.
        let other = (Sampling { samples: 400, ..small().0 }, small().1);
        let second = load_or_train(&file, &net, &agents, &other, Progress::Hidden).unwrap();
        assert_eq!(second.outcome, Outcome::Loaded);
        assert_eq!(second.surrogate, first.surrogate);
        assert_eq!(second.surrogate.sampling.samples, 300);
        assert_eq!(std::fs::metadata(&first.path).unwrap().modified().unwrap(), written, "not rewritten");
        assert_eq!(surrogate_files(&dir).len(), 1, "{:?}", surrogate_files(&dir));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn runs_started_together_in_rayon_share_one_training() {
        use rayon::prelude::*;
        let (dir, file, net) = plant("together");
        let agents = Agents::from_network(&net, &CostWeights::default());
        let outcomes: Vec<Outcome> = (0..6)
            .into_par_iter()
            .map(|_| load_or_train(&file, &net, &agents, &small(), Progress::Hidden).unwrap().outcome)
            .collect();
        assert_eq!(outcomes.iter().filter(|o| **o == Outcome::Trained).count(), 1, "{outcomes:?}");
        assert_eq!(outcomes.iter().filter(|o| **o == Outcome::Loaded).count(), 5, "{outcomes:?}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn changing_one_pipe_of_the_network_trains_a_new_surrogate() {
        let (dir, file, net) = plant("changed");
        let agents = Agents::from_network(&net, &CostWeights::default());
        let first = load_or_train(&file, &net, &agents, &small(), Progress::Hidden).unwrap();
        // One riser pipe 10 % longer: its loss coefficient 10 % higher.
        let mut defs = net.link_defs();
        let riser = defs.iter_mut().find(|d| d.id == "zone1.riser1").expect("a riser");
        let LinkKind::Pipe(p) = &mut riser.kind else { panic!("a pipe") };
        p.resistance *= 1.1;
        let edited = Network::new(net.name.clone(), net.nodes.clone(), defs).unwrap();
        std::fs::write(&file, hydraulics::write_network(&edited, "")).unwrap();
        let changed = hydraulics::load_network(&file).unwrap();
        assert_ne!(changed.fingerprint(), net.fingerprint());
        assert!(load(&file, &changed, &agents).unwrap().is_none(), "the old file is not served");
        let second = load_or_train(&file, &changed, &agents, &small(), Progress::Hidden).unwrap();
        assert_eq!(second.outcome, Outcome::Trained);
        assert_ne!(second.path, first.path);
        assert_eq!(second.surrogate.network_fingerprint, Some(changed.fingerprint()));
        assert!(second.surrogate.check(&changed, &agents, "new").is_ok());
        assert!(first.surrogate.check(&changed, &agents, "old").is_err());
        assert_eq!(surrogate_files(&dir).len(), 2, "both files stay: {:?}", surrogate_files(&dir));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_corrupted_cache_file_is_trained_again_with_a_warning() {
        let (dir, file, net) = plant("corrupt");
        let agents = Agents::from_network(&net, &CostWeights::default());
        let path = cache_path(&file, &net);
        std::fs::write(&path, "{\"network\": \"cut off").unwrap();
        let e = load(&file, &net, &agents).unwrap_err().to_string();
        assert!(e.contains(&path.display().to_string()) && e.contains("not a valid surrogate file"), "{e}");
        let cached = load_or_train(&file, &net, &agents, &small(), Progress::Hidden).unwrap();
        let Outcome::Retrained { reason } = &cached.outcome else { panic!("{:?}", cached.outcome) };
        assert_eq!(reason, &e);
        assert_eq!(load(&file, &net, &agents).unwrap(), Some(cached.surrogate.clone()), "the file is sound again");
        // A readable file of another plant under this name is trained again too.
        Surrogate::shipped("booster_station").unwrap().unwrap().save(&path).unwrap();
        let again = load_or_train(&file, &net, &agents, &small(), Progress::Hidden).unwrap();
        assert!(matches!(&again.outcome, Outcome::Retrained { reason } if reason.contains("booster_station")));
        assert!(!surrogate_files(&dir).iter().any(|n| n.ends_with(".tmp")), "no temporary file left");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_cache_folder_that_cannot_be_written_leaves_the_surrogate_usable() {
        let net = generate::building(&generate::BuildingSpec::new(1, 2, 1)).unwrap();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let file = Path::new("/nonexistent/fluidmas/plant.toml");
        let cached = load_or_train(file, &net, &agents, &small(), Progress::Hidden).unwrap();
        assert_eq!(cached.outcome, Outcome::Trained);
        assert!(cached.not_written.as_deref().is_some_and(|w| w.contains("/nonexistent/fluidmas")), "{cached:?}");
    }
}
