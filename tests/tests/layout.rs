//! The host crates' shape, checked on their sources: no module imports one
//! that imports it back (directly or round a longer loop), parent and child
//! aside (a crate root and the modules it declares share its types), and no
//! source file outside tests grows past 800 lines. Cargo itself forbids a
//! cycle between crates.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const HOST_CRATES: [&str; 8] = ["sim", "policy", "nn", "rl", "session", "experiment", "drive", "cli"];

/// Longest source file a reader is asked to hold, outside tests.
const MAX_LINES: usize = 800;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.expect("dir entry").path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// `a/b.rs` and `a/b/mod.rs` → `a::b`; `lib.rs` and `main.rs` → the root "".
fn module_of(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).expect("under src");
    let mut parts: Vec<String> = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
    let last = parts.pop().expect("a file name");
    let stem = last.trim_end_matches(".rs");
    if !matches!(stem, "mod" | "lib" | "main") {
        parts.push(stem.to_string());
    }
    if parts.first().is_some_and(|p| p == "bin") {
        parts.clear();
    }
    parts.join("::")
}

fn is_test_file(file: &Path) -> bool {
    file.file_name().is_some_and(|n| n == "tests.rs")
}

fn parent(m: &str) -> String {
    m.rsplit_once("::").map_or(String::new(), |(p, _)| p.to_string())
}

fn related(a: &str, b: &str) -> bool {
    let under = |x: &str, y: &str| y.is_empty() || x == y || x.starts_with(&format!("{y}::"));
    under(a, b) || under(b, a)
}

/// The modules of `known` that the code (tests cut off) names.
fn imports(module: &str, code: &str, known: &BTreeSet<String>) -> BTreeSet<String> {
    let code = code.split("#[cfg(test)]").next().unwrap_or(code);
    // Comments (doc links among them) import nothing.
    let code: String = code.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n");
    let code = code.as_str();
    let resolve = |path: Vec<String>| -> Option<String> {
        (1..=path.len()).rev().map(|n| path[..n].join("::")).find(|p| known.contains(p))
    };
    let mut out = BTreeSet::new();
    let idents = |s: &str| -> Vec<String> {
        s.split("::").map(|p| p.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect()).collect()
    };
    for (i, _) in code.match_indices("crate::") {
        let rest = &code[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            for item in group.split('}').next().unwrap_or("").split(',') {
                out.extend(resolve(idents(item.trim())));
            }
        } else {
            out.extend(resolve(idents(rest)));
        }
    }
    for (i, _) in code.match_indices("super::") {
        if code[..i].ends_with("::") {
            continue;
        }
        let mut base = parent(module);
        let mut rest = &code[i + "super::".len()..];
        while let Some(r) = rest.strip_prefix("super::") {
            base = parent(&base);
            rest = r;
        }
        let full = |tail: Vec<String>| {
            let mut v: Vec<String> =
                if base.is_empty() { Vec::new() } else { base.split("::").map(String::from).collect() };
            v.extend(tail);
            v
        };
        if let Some(group) = rest.strip_prefix('{') {
            for item in group.split('}').next().unwrap_or("").split(',') {
                out.extend(resolve(full(idents(item.trim()))));
            }
        } else {
            out.extend(resolve(full(idents(rest))));
        }
    }
    out.retain(|m| m != module);
    out
}

#[test]
fn no_module_imports_one_that_imports_it_back() {
    let mut loops = Vec::new();
    for krate in HOST_CRATES {
        let src = root().join(krate).join("src");
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        let files: Vec<PathBuf> = files.into_iter().filter(|f| !is_test_file(f)).collect();
        let known: BTreeSet<String> = files.iter().map(|f| module_of(&src, f)).collect();
        let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for f in &files {
            let m = module_of(&src, f);
            let code = std::fs::read_to_string(f).expect("readable source");
            let to: BTreeSet<String> = imports(&m, &code, &known).into_iter().filter(|n| !related(&m, n)).collect();
            graph.entry(m).or_default().extend(to);
        }
        // A loop: a module reachable from one of the modules it imports.
        for (m, to) in &graph {
            for n in to {
                let mut seen = BTreeSet::new();
                let mut stack = vec![n.clone()];
                while let Some(x) = stack.pop() {
                    if &x == m {
                        loops.push(format!("{krate}: {m} → {n} → … → {m}"));
                        break;
                    }
                    if seen.insert(x.clone()) {
                        stack.extend(graph.get(&x).into_iter().flatten().cloned());
                    }
                }
            }
        }
    }
    assert!(loops.is_empty(), "modules that import each other:\n{}", loops.join("\n"));
}

#[test]
fn the_import_scan_sees_a_loop() {
    let known: BTreeSet<String> = ["", "a", "b", "b::c"].iter().map(|s| s.to_string()).collect();
    assert_eq!(imports("a", "use crate::b::c::X;\nfn f() {}", &known), ["b::c".to_string()].into());
    assert_eq!(imports("b::c", "use super::super::a;", &known), ["a".to_string()].into(), "super::super is the root");
    assert!(imports("a", "/// See [`crate::b`].\nfn f() {}", &known).is_empty(), "a doc link is no import");
    assert_eq!(imports("a", "use crate::{b, b::c::Y};", &known), ["b".to_string(), "b::c".to_string()].into());
    assert_eq!(imports("a", "use crate::b::X;\n#[cfg(test)]\nuse crate::b::c::Y;", &known), ["b".to_string()].into());
    assert!(related("b::c", "b") && related("a", "") && !related("a", "b"));
}

#[test]
fn no_source_file_outside_tests_is_longer_than_800_lines() {
    let mut long = Vec::new();
    for krate in HOST_CRATES.iter().chain(&["firmware-core", "can-log", "can-bridge", "tests"]) {
        let mut files = Vec::new();
        rust_files(&root().join(krate).join("src"), &mut files);
        for f in files.into_iter().filter(|f| !is_test_file(f)) {
            let n = std::fs::read_to_string(&f).expect("readable source").lines().count();
            if n > MAX_LINES {
                long.push(format!("{} ({n} lines)", f.display()));
            }
        }
    }
    assert!(long.is_empty(), "files over {MAX_LINES} lines:\n{}", long.join("\n"));
}
