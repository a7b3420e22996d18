//! The layout's one rule a compiler does not check: no import circles
//! between the crate's stages, its top-level modules (`docs/architecture.md`),
//! nor between the modules inside a stage. Each module's `crate::NAME`
//! references outside comments and test modules are its dependencies (inside
//! a stage `crate::STAGE::NAME` and `super::NAME`); a circle among them fails
//! with its members named.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            // the fuzzer binary is a client of the library, not part of it
            if p.file_name().is_some_and(|n| n != "bin") {
                sources(&p, out);
            }
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level module a source file belongs to (`src/cpu/ledger.rs` → `cpu`).
fn top_module(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel.components().next().unwrap();
    let name = first.as_os_str().to_string_lossy();
    name.trim_end_matches(".rs").to_string()
}

/// `crate::NAME` references in code: comment lines and everything from the
/// first `#[cfg(test)]` on are left out.
fn references(text: &str) -> BTreeSet<String> {
    references_after(text, "crate::")
}

/// The names after `prefix` (`crate::`, `crate::replay::`, `super::`) in
/// code, as [`references`].
fn references_after(text: &str, prefix: &str) -> BTreeSet<String> {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    let mut deps = BTreeSet::new();
    for line in code.lines() {
        let line = line.trim_start();
        if line.starts_with("//") {
            continue;
        }
        let mut rest = line;
        while let Some(at) = rest.find(prefix) {
            // `crate::x` is not a `super::`/`crate::replay::` of a longer path
            let before = rest[..at].chars().next_back();
            rest = &rest[at + prefix.len()..];
            if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_')
                .collect();
            if !name.is_empty() {
                deps.insert(name);
            }
        }
    }
    deps
}

/// The modules on a circle through `from`, if any (depth-first search).
fn circle(graph: &BTreeMap<String, BTreeSet<String>>, from: &str) -> Option<Vec<String>> {
    fn walk(
        graph: &BTreeMap<String, BTreeSet<String>>,
        target: &str,
        at: &str,
        path: &mut Vec<String>,
        seen: &mut BTreeSet<String>,
    ) -> bool {
        for next in graph.get(at).into_iter().flatten() {
            if next == target {
                return true;
            }
            if seen.insert(next.clone()) {
                path.push(next.clone());
                if walk(graph, target, next, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![from.to_string()];
    let mut seen = BTreeSet::new();
    walk(graph, from, from, &mut path, &mut seen).then_some(path)
}

#[test]
fn no_import_circles_between_top_level_modules() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        let top = top_module(&src, f);
        let deps = references(&std::fs::read_to_string(f).unwrap());
        let entry = graph.entry(top.clone()).or_default();
        entry.extend(deps.into_iter().filter(|d| *d != top));
    }
    assert!(graph.len() > 15, "{} modules found", graph.len());
    let circles: Vec<String> = graph
        .keys()
        .filter_map(|m| circle(&graph, m))
        .map(|c| c.join(" -> "))
        .collect();
    assert!(circles.is_empty(), "import circles: {circles:#?}");
}

/// The modules of the stage directory `dir` (`src/replay/`): its files and
/// subdirectories but `mod.rs`, each with the files it is made of.
fn stage_modules(dir: &Path) -> BTreeMap<String, Vec<PathBuf>> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_stem().unwrap().to_string_lossy().to_string();
        let mut files = Vec::new();
        if p.is_dir() {
            sources(&p, &mut files);
        } else if p.extension().is_some_and(|x| x == "rs") && name != "mod" {
            files.push(p);
        } else {
            continue;
        }
        out.insert(name, files);
    }
    out
}

#[test]
fn no_import_circles_inside_a_stage() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut checked = 0;
    let mut circles = Vec::new();
    for e in std::fs::read_dir(&src).unwrap() {
        let dir = e.unwrap().path();
        let stage = dir.file_name().unwrap().to_string_lossy().to_string();
        if !dir.is_dir() || stage == "bin" {
            continue;
        }
        let modules = stage_modules(&dir);
        let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (name, files) in &modules {
            let entry = graph.entry(name.clone()).or_default();
            for f in files {
                let text = std::fs::read_to_string(f).unwrap();
                let mut deps = references_after(&text, &format!("crate::{stage}::"));
                // `super::` of a file directly in the stage is the stage
                if f.parent() == Some(dir.as_path()) {
                    deps.extend(references_after(&text, "super::"));
                }
                entry.extend(
                    deps.into_iter()
                        .filter(|d| d != name && modules.contains_key(d)),
                );
            }
        }
        checked += graph.len();
        circles.extend(
            graph
                .keys()
                .filter_map(|m| circle(&graph, m))
                .map(|c| format!("{stage}: {}", c.join(" -> "))),
        );
    }
    assert!(checked > 40, "{checked} modules in stages found");
    assert!(
        circles.is_empty(),
        "import circles inside stages: {circles:#?}"
    );
}

#[test]
fn a_circle_is_found_when_there_is_one() {
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let text = "use crate::b::X;\n// crate::c in a comment\n";
    graph.insert("a".into(), references(text));
    graph.insert("b".into(), references("fn f() { crate::a::g() }"));
    assert_eq!(
        circle(&graph, "a"),
        Some(vec!["a".to_string(), "b".to_string()])
    );
    graph.insert("b".into(), BTreeSet::new());
    assert_eq!(circle(&graph, "a"), None);
    // inside a stage: `crate::replay::drive` and `super::drive`, not the
    // `super::` of a longer path
    let text = "use crate::replay::drive::Drive;\nuse super::drive_stream;\nx::super::no";
    assert_eq!(
        references_after(text, "crate::replay::"),
        BTreeSet::from(["drive".to_string()])
    );
    assert_eq!(
        references_after(text, "super::"),
        BTreeSet::from(["drive_stream".to_string()])
    );
}
