//! The module graph of `src/` has no cycles, at every depth: at the level of the
//! top-level modules (`scene`, `model`, `backend`, ...), at the level of their direct
//! submodules (`backend::cpu`, `output::writer`, ...; deeper files count as their
//! level-2 ancestor), and so on down to the deepest file (`backend::gpu::kernels::hash`,
//! ...), where every file is its own node. A `mod.rs` is the node of its folder's own
//! code: its children must not name what it defines while it names them.
//!
//! Edges are the paths a file names: `crate::a::b…`, `super::…` and, in a file that
//! declares child modules (`mod.rs`, `lib.rs`, `x.rs` beside `x/`), `child::…`. Comments, doc comments and string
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

/// The code of a file without comments, string literals, its test module (`mod` after
/// `#[cfg(test)]`, with any visibility) and visibility paths (`pub(in crate::a)` names a
/// module without importing from it).
fn code_only(text: &str) -> String {
    let test_module = text.match_indices("#[cfg(test)]\n").find(|(i, m)| {
        let next = text[i + m.len()..].trim_start();
        let next = match next.strip_prefix("pub(") {
            Some(rest) => rest.split_once(')').map_or(rest, |(_, r)| r).trim_start(),
            None => next.strip_prefix("pub ").unwrap_or(next),
        };
        next.starts_with("mod ")
    });
    let text = match test_module {
        Some((i, _)) => &text[..i],
        None => text,
    };
    let without_in: String;
    let text = if text.contains("pub(in ") {
        let mut out = String::with_capacity(text.len());
        let mut rest = text;
        while let Some(k) = rest.find("pub(in ") {
            out.push_str(&rest[..k]);
            out.push_str("pub(crate)");
            rest = rest[k..].split_once(')').map_or("", |(_, r)| r);
        }
        out.push_str(rest);
        without_in = out;
        &without_in
    } else {
        text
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
        // A file that declares child modules: `mod.rs`, `lib.rs`, or `x.rs` beside an
        // `x/` folder.
        let is_mod_root = modules
            .iter()
            .any(|m| m.len() == me.len() + 1 && m.starts_with(&me));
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

/// The deepest module path of `src/` (`backend::gpu::solver::readback` is 4).
fn max_depth() -> usize {
    let src = src_dir();
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files
        .iter()
        .map(|f| module_of(&src, f).len())
        .max()
        .unwrap_or(0)
}

/// The strongly connected components of more than one module (every module on a
/// cycle is in exactly one), each sorted, in sorted order.
fn cycles(g: &Graph) -> Vec<Vec<String>> {
    // Kosaraju: finish order on the graph, then components on the reversed graph.
    let nodes: BTreeSet<&str> = g
        .edges
        .iter()
        .flat_map(|(a, bs)| std::iter::once(a.as_str()).chain(bs.iter().map(String::as_str)))
        .collect();
    fn finish<'a>(g: &'a Graph, n: &'a str, seen: &mut BTreeSet<&'a str>, out: &mut Vec<&'a str>) {
        if !seen.insert(n) {
            return;
        }
        for m in g.edges.get(n).into_iter().flatten() {
            finish(g, m, seen, out);
        }
        out.push(n);
    }
    let (mut seen, mut order) = (BTreeSet::new(), Vec::new());
    for &n in &nodes {
        finish(g, n, &mut seen, &mut order);
    }
    let mut reverse: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (a, bs) in &g.edges {
        for b in bs {
            reverse.entry(b.as_str()).or_default().push(a.as_str());
        }
    }
    let mut done = BTreeSet::new();
    let mut out = Vec::new();
    for &n in order.iter().rev() {
        if done.contains(n) {
            continue;
        }
        let (mut comp, mut stack) = (Vec::new(), vec![n]);
        done.insert(n);
        while let Some(x) = stack.pop() {
            comp.push(x.to_string());
            for &y in reverse.get(x).into_iter().flatten() {
                if done.insert(y) {
                    stack.push(y);
                }
            }
        }
        if comp.len() > 1 {
            comp.sort();
            out.push(comp);
        }
    }
    out.sort();
    out
}

/// Every level below the submodules, down to single files (where a `mod.rs` is the
/// node of its folder's own code, and an `x.rs` beside an `x/` folder is that
/// folder's): no cycle at any depth.
#[test]
fn every_deeper_level_has_no_cycle() {
    let deepest = max_depth();
    assert!(deepest >= 3, "the crate is only {deepest} modules deep");
    for depth in 3..=deepest {
        let g = build(&src_dir(), depth);
        let found = cycles(&g);
        assert!(
            found.is_empty(),
            "import cycles among modules (depth {depth}): {}",
            found
                .iter()
                .map(|c| c.join(", "))
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
}

/// The GPU backend's folder, the one this test was extended for, has no cycle at all
/// at any depth (its layers: `src/backend/gpu/mod.rs`).
#[test]
fn the_gpu_backend_has_no_cycle_at_any_depth() {
    for depth in 3..=max_depth() {
        let g = build(&src_dir(), depth);
        for c in cycles(&g) {
            assert!(
                !c.iter().any(|m| m.starts_with("backend::gpu")),
                "import cycle in the GPU backend (depth {depth}): {}",
                c.join(", ")
            );
        }
    }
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
    assert_eq!(
        cycles(&build(&src, 2)),
        vec![vec!["a::x".to_string(), "b".to_string()]]
    );
    // A file beside its folder (`b.rs` + `b/`) declares children: a parent and its
    // child naming each other are a cycle at depth 2.
    std::fs::create_dir_all(src.join("b")).expect("mkdir");
    std::fs::write(src.join("b.rs"), "mod y;\npub fn f() { y::g() }\n").expect("write");
    std::fs::write(src.join("b/y.rs"), "pub fn g() { super::f() }\n").expect("write");
    std::fs::write(
        src.join("b.rs"),
        "mod y;\npub fn f() { y::g() }\n#[cfg(test)]\npub(crate) mod tests { use crate::a::x::X; }\n",
    )
    .expect("write");
    std::fs::write(
        src.join("a/x.rs"),
        "pub struct X;\npub(in crate::a) fn g() {}\n",
    )
    .expect("write");
    let g = build(&src, 2);
    assert!(
        g.edges.get("a::x").is_none_or(|e| !e.contains("a")),
        "a visibility path: {:?}",
        g.edges
    );
    assert!(
        !g.edges["b"].contains("a::x"),
        "a test module: {:?}",
        g.edges
    );
    let c = cycles(&build(&src, 2));
    assert!(
        c.contains(&vec!["b".to_string(), "b::y".to_string()]),
        "{c:?}"
    );
}
