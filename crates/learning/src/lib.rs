//! Neural networks for fluidmas.
//!
//! - [`cache`]: a plant's surrogate trained on first use and kept beside its network file,
//!   named by the network's fingerprint.
//! - [`dataset`]: random commands u within the actuator ranges and their exact steady states
//!   y = g(u) (valve flows, pump powers), sampled in parallel and seeded.
//! - [`mlp`]: a hand-written sigmoid multi-layer perceptron with Adam training.
//! - [`inference`]: a trained network laid out for the MPC's inner loop — an allocation-free,
//!   vectorised forward pass and vector–Jacobian product.
//! - [`surrogate`]: the learned steady-state model g(u) of a plant that central and distributed
//!   MPC optimise on — scaling, validation R² per output, weights files, the shipped model of the
//!   booster station.
//! - [`env`]: the multi-agent environment of MADRL (paper §2.3.2) over the simulator — discrete
//!   actions, centralised or partially observable observations exchanged over the message bus,
//!   global reward r = −c_global, the 4-s training episodes.
//! - [`maac`]: MAAC (actor-attention-critic, Iqbal & Sha 2019) on candle: per-agent actors, the
//!   attention critic, soft targets, replay, parallel rollouts, checkpoints, policy files; it
//!   trains on any [`env::Task`], the environment API that [`env`] defines.
//! - [`error`]: [`LearningError`], why a model could not be read, written or trained.
//!
//! This is the only crate of the workspace with a deep-learning dependency (DESIGN.md §8).

pub mod cache;
pub mod dataset;
pub mod env;
pub mod error;
pub mod inference;
mod kernels;
pub mod maac;
pub mod mlp;
pub mod surrogate;

pub use dataset::{Dataset, Sampling};
pub use error::LearningError;
pub use mlp::{Mlp, TrainOptions};
pub use surrogate::{Surrogate, SurrogateWorkspace};

#[cfg(test)]
mod tests {
    use std::collections::{BTreeMap, BTreeSet};
    use std::path::Path;

    /// Every source file under `dir` by its module path: `crate` (lib.rs), `env` (env/mod.rs),
    /// `env::actions`, …
    fn source_files(dir: &Path, module: &str, out: &mut BTreeMap<String, String>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_stem().unwrap().to_string_lossy().to_string();
            let child = if module == "crate" { name.clone() } else { format!("{module}::{name}") };
            if path.is_dir() {
                source_files(&path, &child, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let m = match name.as_str() {
                    "lib" | "mod" => module.to_string(),
                    _ => child,
                };
                out.insert(m, std::fs::read_to_string(&path).unwrap());
            }
        }
    }

    fn parent(module: &str) -> String {
        module.rsplit_once("::").map_or("crate".to_string(), |(p, _)| p.to_string())
    }

    /// The identifiers of a path after `crate::` or `super::` at the start of `rest`, up to the
    /// first that is not a module segment; for a brace group, the first segment of each member.
    fn paths(rest: &str) -> Vec<Vec<String>> {
        let ident = |s: &str| s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>();
        if let Some(group) = rest.strip_prefix('{') {
            let inner = &group[..group.find('}').unwrap_or(group.len())];
            return inner.split(',').map(|m| vec![ident(m.trim())]).filter(|p| !p[0].is_empty()).collect();
        }
        let mut segments = Vec::new();
        let mut s = rest;
        loop {
            let id = ident(s);
            if id.is_empty() {
                break;
            }
            s = &s[id.len()..];
            segments.push(id);
            match s.strip_prefix("::") {
                Some(next) => s = next,
                None => break,
            }
        }
        vec![segments]
    }

    /// `line` with the text of its string literals left out.
    fn without_strings(line: &str) -> String {
        let (mut out, mut inside, mut escaped) = (String::new(), false, false);
        for c in line.chars() {
            if inside {
                (inside, escaped) = (escaped || c != '"', !escaped && c == '\\');
            } else {
                inside = c == '"';
                out.push(c);
            }
        }
        out
    }

    /// The crate modules each module uses: paths through `crate::`, `super::` and its own child
    /// modules, in code (comments left out; in a file's test module `super` is the file's).
    fn module_graph() -> BTreeMap<String, BTreeSet<String>> {
        let mut files = BTreeMap::new();
        source_files(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"), "crate", &mut files);
        let known: BTreeSet<String> = files.keys().cloned().collect();
        let join = |base: &str, seg: &str| if base == "crate" { seg.to_string() } else { format!("{base}::{seg}") };
        let resolve = |base: &str, segments: &[String]| {
            let mut module = base.to_string();
            for s in segments {
                let next = join(&module, s);
                if !known.contains(&next) {
                    break;
                }
                module = next;
            }
            module
        };
        let mut graph = BTreeMap::new();
        for (module, text) in &files {
            let children: Vec<String> = text
                .lines()
                .filter_map(|l| l.trim().trim_start_matches("pub ").strip_prefix("mod ")?.strip_suffix(';'))
                .map(|c| c.trim().to_string())
                .collect();
            let mut used = BTreeSet::new();
            let mut in_tests = false;
            for line in text.lines() {
                let code = without_strings(line.split("//").next().unwrap_or(""));
                let code = code.as_str();
                in_tests |= code.trim() == "#[cfg(test)]";
                let own_parent = if in_tests { module.clone() } else { parent(module) };
                let bytes = code.as_bytes();
                for (k, _) in code.char_indices() {
                    let boundary = k == 0
                        || !(bytes[k - 1].is_ascii_alphanumeric() || bytes[k - 1] == b'_' || bytes[k - 1] == b':');
                    if !boundary {
                        continue;
                    }
                    let rest = &code[k..];
                    let (base, tail) = if let Some(tail) = rest.strip_prefix("crate::") {
                        ("crate".to_string(), tail)
                    } else if let Some(tail) = rest.strip_prefix("super::") {
                        (own_parent.clone(), tail)
                    } else if children.iter().any(|c| rest.starts_with(&format!("{c}::"))) {
                        (module.clone(), rest)
                    } else {
                        continue;
                    };
                    for segments in paths(tail) {
                        let target = resolve(&base, &segments);
                        if target != *module {
                            used.insert(target);
                        }
                    }
                }
            }
            graph.insert(module.clone(), used);
        }
        graph
    }

    /// The module graph of `learning`, written out by `cargo test -p learning module_graph --
    /// --nocapture`: no module uses one that uses it, directly or through others.
    #[test]
    fn the_module_graph_has_no_cycle_and_env_does_not_use_maac() {
        let graph = module_graph();
        let listing: String = graph
            .iter()
            .map(|(m, used)| format!("{m} → {}\n", used.iter().cloned().collect::<Vec<_>>().join(", ")))
            .collect();
        eprintln!("{listing}");
        for (m, used) in &graph {
            for u in used {
                assert!(!graph[u].contains(m), "{m} and {u} use each other:\n{listing}");
            }
        }
        // depth-first search for a cycle: 0 unseen, 1 on the current path, 2 done
        fn visit(
            m: &str,
            graph: &BTreeMap<String, BTreeSet<String>>,
            state: &mut BTreeMap<String, u8>,
        ) -> Option<String> {
            match state.get(m) {
                Some(1) => return Some(m.to_string()),
                Some(2) => return None,
                _ => {}
            }
            state.insert(m.to_string(), 1);
            for u in &graph[m] {
                if let Some(c) = visit(u, graph, state) {
                    return Some(format!("{m} → {c}"));
                }
            }
            state.insert(m.to_string(), 2);
            None
        }
        let mut state = BTreeMap::new();
        for m in graph.keys() {
            assert_eq!(visit(m, &graph, &mut state), None, "a cycle:\n{listing}");
        }
        for (m, used) in graph.iter().filter(|(m, _)| m.starts_with("env")) {
            assert!(!used.iter().any(|u| u.starts_with("maac")), "{m} uses maac:\n{listing}");
        }
        assert!(graph["maac::train"].contains("env") && graph["crate"].contains("surrogate"), "{listing}");
    }
}
