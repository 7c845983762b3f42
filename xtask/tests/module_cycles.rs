//! No crate of the workspace has an import circle through more than two of its files: a
//! module that imports another, which imports a third, which imports the first, is a
//! knot a reader cannot start from. Two files that import each other (a type and its
//! helper) are allowed.
//!
//! The graph is read from the sources: an edge from file A to file B for every
//! `crate::b::...` or `super::...` path in A's code (comments and test modules left out)
//! that names B's module.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Module path (`a::b`, empty for the crate root) of every `.rs` file under `src`.
fn modules(src: &Path) -> BTreeMap<String, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(src).unwrap().with_extension("");
                let mut parts: Vec<String> =
                    rel.components().map(|c| c.as_os_str().to_string_lossy().into()).collect();
                if parts.last().is_some_and(|p| p == "mod" || p == "lib" || p == "main") {
                    parts.pop();
                }
                out.insert(parts.join("::"), path);
            }
        }
    }
    out
}

/// The code of a file without comments and without its `#[cfg(test)]` tail.
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.split("#[cfg(test)]").next().unwrap_or_default();
    text.lines().map(|l| l.split("//").next().unwrap_or_default()).collect::<Vec<_>>().join("\n")
}

/// The modules `module` (at `path`) names through `crate::` or `super::` paths.
fn imports(module: &str, path: &Path, all: &BTreeMap<String, PathBuf>) -> BTreeSet<String> {
    let code = code(path);
    let own: Vec<&str> = if module.is_empty() { vec![] } else { module.split("::").collect() };
    // `super` is the module's parent, whether its file is `a/b.rs` or `a/b/mod.rs`.
    let parent: Vec<&str> = own[..own.len().saturating_sub(1)].to_vec();
    let mut out = BTreeSet::new();
    for (prefix, base) in [("crate::", Vec::new()), ("super::", parent)] {
        for (at, _) in code.match_indices(prefix) {
            let rest = &code[at + prefix.len()..];
            let segments: Vec<&str> = rest
                .split("::")
                .map_while(|s| {
                    let name: String =
                        s.chars().take_while(|c| c.is_ascii_lowercase() || *c == '_').collect();
                    (!name.is_empty() && s.starts_with(&name)).then_some(&s[..name.len()])
                })
                .collect();
            let mut parts: Vec<&str> = base.clone();
            parts.extend(segments);
            for k in (1..=parts.len()).rev() {
                let candidate = parts[..k].join("::");
                if candidate != module && all.contains_key(&candidate) {
                    out.insert(candidate);
                    break;
                }
            }
        }
    }
    out
}

/// Strongly connected components of the graph (Tarjan's algorithm).
fn components(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct State<'g> {
        graph: &'g BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'g str, usize>,
        low: BTreeMap<&'g str, usize>,
        stack: Vec<&'g str>,
        on_stack: BTreeSet<&'g str>,
        out: Vec<Vec<String>>,
    }
    fn visit<'g>(s: &mut State<'g>, v: &'g str) {
        let i = s.index.len();
        s.index.insert(v, i);
        s.low.insert(v, i);
        s.stack.push(v);
        s.on_stack.insert(v);
        for w in s.graph.get(v).into_iter().flatten() {
            let w = w.as_str();
            if !s.index.contains_key(w) {
                visit(s, w);
                let low = s.low[v].min(s.low[w]);
                s.low.insert(v, low);
            } else if s.on_stack.contains(w) {
                let low = s.low[v].min(s.index[w]);
                s.low.insert(v, low);
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                component.push(w.to_string());
                if w == v {
                    break;
                }
            }
            s.out.push(component);
        }
    }
    let mut state = State {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !state.index.contains_key(v.as_str()) {
            visit(&mut state, v);
        }
    }
    state.out
}

#[test]
fn no_crate_has_an_import_circle_through_more_than_two_files() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut sources: Vec<PathBuf> = std::fs::read_dir(root.join("crates"))
        .unwrap()
        .map(|e| e.unwrap().path().join("src"))
        .filter(|p| p.is_dir())
        .collect();
    sources.push(root.join("xtask/src"));
    let mut knots = Vec::new();
    for src in &sources {
        let all = modules(src);
        let graph: BTreeMap<String, BTreeSet<String>> =
            all.iter().map(|(m, p)| (m.clone(), imports(m, p, &all))).collect();
        for component in components(&graph).into_iter().filter(|c| c.len() > 2) {
            knots.push(format!("{}: {component:?}", src.display()));
        }
    }
    assert!(sources.len() > 10, "found only {sources:?}");
    assert!(knots.is_empty(), "import circles through more than two files:\n{}", knots.join("\n"));
}

#[test]
fn the_checker_finds_a_circle_of_three() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    std::fs::write(src.join("lib.rs"), "mod a;\nmod b;\nmod c;\n").unwrap();
    std::fs::write(src.join("a.rs"), "use crate::b::B;\n").unwrap();
    std::fs::write(src.join("b.rs"), "use crate::c::C; // crate::a in a comment\n").unwrap();
    std::fs::write(src.join("c.rs"), "use crate::a::A;\n#[cfg(test)]\nuse crate::b::B;\n").unwrap();
    let all = modules(src);
    let graph: BTreeMap<String, BTreeSet<String>> =
        all.iter().map(|(m, p)| (m.clone(), imports(m, p, &all))).collect();
    assert_eq!(graph["b"], BTreeSet::from(["c".to_string()]), "comments are not imports");
    assert_eq!(graph["c"], BTreeSet::from(["a".to_string()]), "test code is not an import");
    let knots: Vec<_> = components(&graph).into_iter().filter(|c| c.len() > 2).collect();
    assert_eq!(knots.len(), 1, "{knots:?}");
}
