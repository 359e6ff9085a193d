//! The module graph of `src/` has no cycles: at the level of the top-level modules
//! (`scene`, `model`, `backend`, ...) and at the level of their direct submodules
//! (`backend::cpu`, `output::writer`, ...; deeper files count as their level-2 ancestor).
//!
//! Edges are the paths a file names: `crate::a::b…`, `super::…` and, in a `mod.rs`
//! or `lib.rs`, `use child::…` / `pub use child::…`. Comments, doc comments and string
//! literals are ignored, and so is everything from a file's `#[cfg(test)]` module on
//! (unit tests may reach anywhere). A path is attributed to the deepest module (up to
//! the level being checked) that exists as a file.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Module path (`["backend", "gpu", "solver"]`) of a source file.
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).expect("file under src");
    let mut parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().expect("file name");
    match last.as_str() {
        "mod.rs" | "lib.rs" | "main.rs" => {}
        other => parts.push(other.trim_end_matches(".rs").to_string()),
    }
    parts
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("read src") {
        let path = entry.expect("dir entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The code of a file without comments, string literals, and its test module.
fn code_only(text: &str) -> String {
    let text = match text.find("#[cfg(test)]\nmod ") {
        Some(i) => &text[..i],
        None => text,
    };
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
            i += 2;
            while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                i += 1;
            }
            i += 2;
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'\'' && b.get(i + 2) == Some(&b'\'') {
            // a char literal such as '"' or '{'
            i += 3;
        } else {
            out.push(b[i] as char);
            i += 1;
        }
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Every path the code names that starts with `start` (`crate`, `super`, or a child
/// module's name), with brace groups expanded one level: `crate::a::{b::c, d}` gives
/// `a::b::c` and `a::d`.
fn paths_from(code: &str, start: &str) -> Vec<Vec<String>> {
    let mut found = Vec::new();
    let pat = format!("{start}::");
    let mut from = 0;
    while let Some(k) = code[from..].find(&pat) {
        let at = from + k;
        from = at + pat.len();
        if at > 0
            && code[..at]
                .chars()
                .next_back()
                .is_some_and(|c| is_ident(c) || c == ':')
        {
            continue;
        }
        let rest = &code[at + pat.len()..];
        let mut segs = Vec::new();
        let mut tail = rest;
        loop {
            let n = tail.find(|c: char| !is_ident(c)).unwrap_or(tail.len());
            if n == 0 {
                break;
            }
            segs.push(tail[..n].to_string());
            tail = &tail[n..];
            if let Some(t) = tail.strip_prefix("::") {
                tail = t;
            } else {
                break;
            }
        }
        if let Some(group) = tail.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let item: Vec<String> = item
                    .trim()
                    .split("::")
                    .map(|s| s.trim().to_string())
                    .filter(|s| !s.is_empty() && s.chars().all(is_ident))
                    .collect();
                let mut p = segs.clone();
                p.extend(item);
                found.push(p);
            }
        } else {
            found.push(segs);
        }
    }
    found
}

struct Graph {
    /// Module (joined with `::`) -> modules it names.
    edges: BTreeMap<String, BTreeSet<String>>,
}

fn build(src: &Path, depth: usize) -> Graph {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let modules: BTreeSet<Vec<String>> = files.iter().map(|f| module_of(src, f)).collect();
    let node = |m: &[String]| -> Option<String> {
        // deepest existing module that is a prefix of m, cut at `depth`
        let m = &m[..m.len().min(depth)];
        (0..=m.len())
            .rev()
            .map(|k| &m[..k])
            .find(|p| modules.contains(*p))
            .map(|p| p.join("::"))
    };
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        let me = module_of(src, f);
        let Some(from) = node(&me) else { continue };
        let code = code_only(&std::fs::read_to_string(f).expect("read source"));
        let is_mod_root = f
            .file_name()
            .is_some_and(|n| n == "mod.rs" || n == "lib.rs");
        let mut targets: Vec<Vec<String>> = paths_from(&code, "crate");
        // `super::` is the parent of the file's module (for `a/x.rs` and `a/x/mod.rs`
        // alike: module `a::x`, parent `a`).
        let parent: Vec<String> = me[..me.len().saturating_sub(1)].to_vec();
        for p in paths_from(&code, "super") {
            let mut full = parent.clone();
            full.extend(p);
            targets.push(full);
        }
        if is_mod_root {
            for child in modules
                .iter()
                .filter(|m| m.len() == me.len() + 1 && m.starts_with(&me))
            {
                let name = child.last().expect("child name");
                for p in paths_from(&code, name) {
                    let mut full = me.clone();
                    full.push(name.clone());
                    full.extend(p);
                    targets.push(full);
                }
            }
        }
        for t in targets {
            if let Some(to) = node(&t)
                && to != from
                && !to.is_empty()
            {
                edges.entry(from.clone()).or_default().insert(to);
            }
        }
    }
    Graph { edges }
}

/// A cycle, if there is one, as the list of modules around it.
fn find_cycle(g: &Graph) -> Option<Vec<String>> {
    fn visit(
        g: &Graph,
        n: &str,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for m in g.edges.get(n).into_iter().flatten() {
            match state.get(m.as_str()).copied().unwrap_or(0) {
                1 => {
                    let k = stack.iter().position(|s| s == m).expect("on stack");
                    let mut cyc = stack[k..].to_vec();
                    cyc.push(m.clone());
                    return Some(cyc);
                }
                0 => {
                    if let Some(c) = visit(g, m, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in g.edges.keys() {
        if state.get(n.as_str()).copied().unwrap_or(0) == 0 {
            let mut stack = Vec::new();
            if let Some(c) = visit(g, n, &mut state, &mut stack) {
                return Some(c);
            }
        }
    }
    None
}

fn src_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn assert_acyclic(depth: usize) {
    let g = build(&src_dir(), depth);
    assert!(
        !g.edges.is_empty(),
        "no module edges found: the parser is broken"
    );
    // `SOFTSUB_PRINT_MODULES=1 cargo test --test integration module_graph:: -- --nocapture`
    // prints the graph.
    if std::env::var_os("SOFTSUB_PRINT_MODULES").is_some() {
        for (from, to) in &g.edges {
            let to: Vec<&str> = to.iter().map(String::as_str).collect();
            eprintln!("depth {depth}: {from} -> {}", to.join(", "));
        }
    }
    if let Some(c) = find_cycle(&g) {
        let detail: Vec<String> = c
            .windows(2)
            .map(|w| format!("{} -> {}", w[0], w[1]))
            .collect();
        panic!(
            "import cycle between modules (depth {depth}): {}\nedges: {}",
            c.join(" -> "),
            detail.join(", ")
        );
    }
}

#[test]
fn top_level_modules_have_no_cycle() {
    assert_acyclic(1);
}

#[test]
fn submodules_have_no_cycle() {
    assert_acyclic(2);
}

/// The checker itself finds a cycle where there is one (and none where there is none).
#[test]
fn checker_detects_a_cycle() {
    let dir = tempfile::tempdir().expect("temp dir");
    let src = dir.path().join("src");
    std::fs::create_dir_all(src.join("a")).expect("mkdir");
    std::fs::write(src.join("lib.rs"), "pub mod a;\npub mod b;\n").expect("write");
    std::fs::write(src.join("a/mod.rs"), "pub mod x;\npub use x::X;\n").expect("write");
    std::fs::write(
        src.join("a/x.rs"),
        "// crate::b is only a comment here\npub struct X;\n",
    )
    .expect("write");
    std::fs::write(
        src.join("b.rs"),
        "use crate::a::{x::X};\npub fn f(_: X) {}\n",
    )
    .expect("write");
    let g = build(&src, 2);
    assert!(find_cycle(&g).is_none(), "false cycle: {:?}", g.edges);
    assert!(g.edges["b"].contains("a::x"), "edges: {:?}", g.edges);
    std::fs::write(
        src.join("a/x.rs"),
        "pub struct X;\nfn g() { crate::b::f(X) }\n",
    )
    .expect("write");
    let g = build(&src, 2);
    let c = find_cycle(&g).expect("the cycle a::x -> b -> a::x");
    assert!(
        c.contains(&"b".to_string()) && c.contains(&"a::x".to_string()),
        "{c:?}"
    );
    assert!(find_cycle(&build(&src, 1)).is_some(), "top level: a <-> b");
}
