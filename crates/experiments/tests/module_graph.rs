//! The module graph of `experiments`, read from its sources: which crate modules each module's
//! code (comments and `#[cfg(test)]` code left out) names with a `crate::` path. It has no
//! circles, the study is a pipeline (definition → running → results → views), and the listing in
//! docs/architecture.md is this graph.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

type Graph = BTreeMap<String, BTreeSet<String>>;

/// The crate modules that `code` names: `crate::a::…` and `crate::{a, b::…}`.
fn uses(code: &str) -> BTreeSet<String> {
    let ident = |s: &str| s.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect::<String>();
    let mut found = BTreeSet::new();
    for part in code.split("crate::").skip(1) {
        if let Some(group) = part.strip_prefix('{') {
            let group = &group[..group.find('}').unwrap_or(group.len())];
            found.extend(group.split(',').map(|item| ident(item.trim())).filter(|m| !m.is_empty()));
        } else {
            found.insert(ident(part));
        }
    }
    found.retain(|m| !m.is_empty() && m != "self");
    found
}

/// Each module of `src` (lib.rs aside) and the modules it uses.
fn graph(src: &Path) -> Graph {
    let mut g = Graph::new();
    for entry in std::fs::read_dir(src).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_stem().unwrap().to_str().unwrap().to_string();
        if path.extension().is_none_or(|e| e != "rs") || name == "lib" {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let code = &text[..text.find("#[cfg(test)]").unwrap_or(text.len())];
        let code: String = code.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join("\n");
        let mut used = uses(&code);
        used.remove(&name);
        g.insert(name, used);
    }
    g
}

/// The graph as docs/architecture.md lists it: `module → a, b` (`—` for none).
fn listing(g: &Graph) -> String {
    let width = g.keys().map(String::len).max().unwrap_or(0);
    g.iter()
        .map(|(m, used)| {
            let used =
                if used.is_empty() { "—".to_string() } else { used.iter().cloned().collect::<Vec<_>>().join(", ") };
            format!("{m:width$} → {used}\n")
        })
        .collect()
}

/// A circle through `m`, if any, as the path that closes it.
fn circle(g: &Graph, m: &str, path: &mut Vec<String>, done: &mut BTreeSet<String>) -> Option<Vec<String>> {
    if let Some(k) = path.iter().position(|p| p == m) {
        return Some(path[k..].iter().cloned().chain([m.to_string()]).collect());
    }
    if !done.insert(m.to_string()) {
        return None;
    }
    path.push(m.to_string());
    for next in g.get(m).into_iter().flatten() {
        if let Some(c) = circle(g, next, path, done) {
            return Some(c);
        }
    }
    path.pop();
    None
}

fn experiments() -> Graph {
    graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"))
}

#[test]
fn the_modules_of_experiments_import_one_another_in_no_circle() {
    let g = experiments();
    // `done` is shared: a module reached once without a circle has none through it.
    let mut done = BTreeSet::new();
    for m in g.keys() {
        let c = circle(&g, m, &mut Vec::new(), &mut done);
        assert!(c.is_none(), "a circle: {}", c.unwrap_or_default().join(" → "));
    }
}

#[test]
fn the_study_is_a_pipeline_and_its_views_read_only_the_results() {
    let g = experiments();
    let allowed = |m: &str, may: &[&str]| {
        let used = &g[m];
        let extra: Vec<&String> = used.iter().filter(|u| !may.contains(&u.as_str())).collect();
        assert!(extra.is_empty(), "{m} uses {extra:?}; it may use only {may:?}");
    };
    for view in ["claims", "report", "markdown"] {
        allowed(view, &["results", "study"]);
    }
    allowed("figures", &["results", "study", "plot"]);
    // the definition uses nothing that runs it or reads its results; the results nothing that
    // runs the study or shows them
    let views = ["claims", "figures", "report", "markdown"];
    let uses_any = |m: &str, of: &[&str]| g[m].iter().any(|u| of.contains(&u.as_str()));
    assert!(!uses_any("study", &[&["reproduce", "results"][..], &views].concat()), "study uses {:?}", g["study"]);
    assert!(!uses_any("results", &[&["reproduce"][..], &views].concat()), "results uses {:?}", g["results"]);
}

#[test]
fn the_architecture_doc_lists_the_module_graph_of_the_code() {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/architecture.md")).unwrap();
    let section = doc.split("## The modules of `experiments`").nth(1).expect("no section on the modules");
    let block = section.split("```text\n").nth(1).and_then(|b| b.split("```").next()).expect("no listing");
    let expected = listing(&experiments());
    assert_eq!(block, expected, "docs/architecture.md should list:\n{expected}");
}

#[test]
fn uses_reads_paths_and_groups() {
    let code = "use crate::a::B;\nuse crate::{c, d::E, self};\nlet x = crate::f::g();";
    assert_eq!(uses(code), ["a", "c", "d", "f"].map(String::from).into_iter().collect());
}

#[test]
fn a_circle_is_found_and_a_listing_is_aligned() {
    let g: Graph = [("a", vec!["b"]), ("b", vec!["c"]), ("c", vec!["a"]), ("d", vec![])]
        .into_iter()
        .map(|(m, u)| (m.to_string(), u.into_iter().map(String::from).collect()))
        .collect();
    assert_eq!(circle(&g, "a", &mut Vec::new(), &mut BTreeSet::new()).unwrap(), ["a", "b", "c", "a"]);
    assert_eq!(circle(&g, "d", &mut Vec::new(), &mut BTreeSet::new()), None);
    assert_eq!(listing(&g), "a → b\nb → c\nc → a\nd → —\n");
}
