//! Mutation fuzzing of the parser and `check`'s stages over the shipped scenes
//! (proptest's runner, stable toolchain): every mutated scene either loads and builds a
//! world, a memory estimate, a stability report and an output layout, or is refused
//! with a located error — no panic, no hang, no non-finite value accepted.
//!
//! Bounded for CI: stops after `SOFTSUB_FUZZ_SECONDS` (default 60) or
//! `SOFTSUB_FUZZ_CASES` inputs (default 1 000 000), whichever comes first, and prints how
//! many inputs it ran. The long local run of the README:
//! `SOFTSUB_FUZZ_SECONDS=100000 SOFTSUB_FUZZ_CASES=1000000 nice -n 19 cargo test --release --test integration fuzz_scenes:: -- --nocapture`.

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use softsub::backend::solver::SolverOptions;
use softsub::output::{OutputFormats, OutputLayout};
use softsub::scene::parse_scene_str;
use softsub::world::{World, WorldOptions};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Text a mutation inserts or puts in place of a number or a quoted value.
const TOKENS: &[&str] = &[
    "<",
    ">",
    "\"",
    "'",
    "&",
    "&amp;",
    "&#0;",
    "&lt;",
    "<!--",
    "-->",
    "<![CDATA[",
    "]]>",
    "<Fluid>",
    "</Fluid>",
    "<Scene>",
    "</Scene>",
    "<Box/>",
    "<Object/>",
    "<Particles>",
    "\u{feff}",
    "\0",
    "\n",
    " ",
    "=",
    "Name=\"x\"",
    "Name=\".\"",
    "..",
    "/",
    "\\",
    "é",
    "0",
    "-0",
    "1",
    "-1",
    "2",
    "0.5",
    "100",
    "1e6",
    "1e39",
    "-1e39",
    "3.4e38",
    "1e-300",
    "1e308",
    "NaN",
    "inf",
    "-inf",
    "1,5",
    "4294967295",
    "4294967296",
    "18446744073709551616",
    "abc",
    "",
    "true",
    "LennardJones",
    "Sphere",
    "/dev/zero",
];

#[derive(Debug, Clone)]
enum Mutation {
    /// Remove `len` bytes at `at` (a fraction of the length, in 1/65536).
    Delete {
        at: u16,
        len: u8,
    },
    Insert {
        at: u16,
        token: usize,
    },
    /// Copy `len` bytes from `from` to `at`.
    Duplicate {
        from: u16,
        at: u16,
        len: u16,
    },
    /// Replace the `k`-th quoted value.
    Value {
        k: u16,
        token: usize,
    },
    /// Flip one byte (may break UTF-8: read lossily).
    Flip {
        at: u16,
        bits: u8,
    },
    Truncate {
        at: u16,
    },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let t = 0..TOKENS.len();
    prop_oneof![
        (any::<u16>(), any::<u8>()).prop_map(|(at, len)| Mutation::Delete { at, len }),
        (any::<u16>(), t.clone()).prop_map(|(at, token)| Mutation::Insert { at, token }),
        (any::<u16>(), any::<u16>(), 0u16..400)
            .prop_map(|(from, at, len)| { Mutation::Duplicate { from, at, len } }),
        (any::<u16>(), t.clone()).prop_map(|(k, token)| Mutation::Value { k, token }),
        (any::<u16>(), t).prop_map(|(k, token)| Mutation::Value { k, token }),
        (any::<u16>(), 1u8..=255).prop_map(|(at, bits)| Mutation::Flip { at, bits }),
        any::<u16>().prop_map(|at| Mutation::Truncate { at }),
    ]
}

fn place(frac: u16, len: usize) -> usize {
    (frac as usize * len) / 65536
}

fn apply(text: &str, muts: &[Mutation]) -> String {
    let mut b = text.as_bytes().to_vec();
    for m in muts {
        let n = b.len();
        match *m {
            Mutation::Delete { at, len } => {
                let i = place(at, n);
                let j = (i + len as usize).min(n);
                b.drain(i..j);
            }
            Mutation::Insert { at, token } => {
                let i = place(at, n);
                b.splice(i..i, TOKENS[token].bytes());
            }
            Mutation::Duplicate { from, at, len } => {
                let i = place(from, n);
                let j = (i + len as usize).min(n);
                let piece = b[i..j].to_vec();
                let k = place(at, n);
                b.splice(k..k, piece);
            }
            Mutation::Value { k, token } => {
                let quotes: Vec<usize> = b
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| **c == b'"')
                    .map(|(i, _)| i)
                    .collect();
                let pairs = quotes.len() / 2;
                if pairs > 0 {
                    let p = k as usize % pairs;
                    let (s, e) = (quotes[2 * p] + 1, quotes[2 * p + 1]);
                    b.splice(s..e, TOKENS[token].bytes());
                }
            }
            Mutation::Flip { at, bits } => {
                if n > 0 {
                    let i = place(at, n).min(n - 1);
                    b[i] ^= bits;
                }
            }
            Mutation::Truncate { at } => b.truncate(place(at, n)),
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

fn corpus() -> Vec<(PathBuf, String)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut out: Vec<(PathBuf, String)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "scene"))
        // The 200k-particle scene costs 50× a small one per input and adds no syntax.
        .filter(|p| !p.to_string_lossy().contains("200k"))
        .map(|p| {
            let t = std::fs::read_to_string(&p).unwrap();
            (p, t)
        })
        .collect();
    out.sort();
    assert!(out.len() >= 5, "{} scenes", out.len());
    out
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// What `check` does after parsing, on an accepted scene.
fn check_stages(path: &Path, scene: softsub::scene::SceneDesc) -> Result<(), TestCaseError> {
    for f in &scene.fluids {
        for p in &f.positions {
            prop_assert!(
                p.iter().all(|x| x.is_finite()),
                "non-finite position accepted"
            );
        }
    }
    prop_assert!(scene.frames_per_second.is_finite() && scene.frames_per_second <= 6000.0);
    OutputLayout::new(
        path,
        &scene.name,
        scene.frames_per_second,
        None,
        OutputFormats::default(),
    )
    .map_err(|e| TestCaseError::fail(format!("parser accepted a name the output refuses: {e}")))?;
    if scene.fluid_particle_count() > 200_000 {
        return Ok(()); // building a world that large adds time, not coverage
    }
    if let Ok(world) = World::from_scene(scene, WorldOptions::default()) {
        let options = SolverOptions::default();
        let _ = softsub::backend::memory::memory_estimate(&world, &options);
        let _ = softsub::backend::memory::check_memory(&world, &options);
        let _ = softsub::analysis::stability::assess_with(&world, options.integrator);
    }
    Ok(())
}

#[test]
fn mutated_scenes_never_panic() {
    let corpus = corpus();
    let seconds = env_u64("SOFTSUB_FUZZ_SECONDS", 60);
    let cases = env_u64("SOFTSUB_FUZZ_CASES", 1_000_000);
    let start = Instant::now();
    let deadline = start + Duration::from_secs(seconds);
    let ran = AtomicU64::new(0);
    let accepted = AtomicU64::new(0);
    let strategy = (0..corpus.len(), proptest::collection::vec(mutation(), 1..5));
    // Batches of fresh runners (each seeded anew), so the deadline ends the run
    // without generating the remaining cases.
    let mut result = Ok(());
    while result.is_ok() && Instant::now() < deadline && ran.load(Ordering::Relaxed) < cases {
        let batch = (cases - ran.load(Ordering::Relaxed)).min(2000) as u32;
        let mut runner = TestRunner::new(Config {
            cases: batch,
            failure_persistence: None,
            max_shrink_iters: 2000,
            ..Config::default()
        });
        result = runner.run(&strategy, |(k, muts)| {
            if Instant::now() > deadline {
                return Ok(());
            }
            let (path, text) = &corpus[k];
            let mutated = apply(text, &muts);
            ran.fetch_add(1, Ordering::Relaxed);
            match parse_scene_str(&mutated, path) {
                Ok(scene) => {
                    accepted.fetch_add(1, Ordering::Relaxed);
                    check_stages(path, scene)
                }
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(
                        e.location().is_some_and(|l| l.line >= 1 && l.column >= 1),
                        "unlocated error: {msg}"
                    );
                    prop_assert!(
                        msg.len() < 2000,
                        "a {}-byte message: {:.600}",
                        msg.len(),
                        msg
                    );
                    Ok(())
                }
            }
        });
    }
    let ran = ran.load(Ordering::Relaxed);
    println!(
        "fuzz: {ran} mutated scenes through the parser and check ({} accepted) in {:.0} s",
        accepted.load(Ordering::Relaxed),
        start.elapsed().as_secs_f64()
    );
    if let Err(e) = result {
        panic!("{e}");
    }
    assert!(ran >= 100, "only {ran} inputs ran");
}

#[test]
fn the_mutations_do_mutate() {
    let t = "<Scene Name=\"a\" Frames=\"2\"/>";
    assert_eq!(
        apply(t, &[Mutation::Value { k: 1, token: 30 }]),
        "<Scene Name=\"a\" Frames=\"0\"/>"
    );
    assert_eq!(
        apply(t, &[Mutation::Truncate { at: 32768 }]).len(),
        t.len() / 2
    );
    assert_eq!(
        apply(t, &[Mutation::Insert { at: 0, token: 0 }]),
        format!("<{t}")
    );
}

/// A case the fuzzer found: an error message over 2 kB (kept as a regression test).
#[test]
fn found_long_message() {
    let corpus = corpus();
    let (path, text) = &corpus[0];
    let m = apply(
        text,
        &[
            Mutation::Duplicate {
                from: 20761,
                at: 33734,
                len: 343,
            },
            Mutation::Duplicate {
                from: 40873,
                at: 60108,
                len: 183,
            },
        ],
    );
    if let Err(e) = parse_scene_str(&m, path) {
        let msg = e.to_string();
        assert!(msg.len() < 2000, "{} bytes: {msg}", msg.len());
    }
}
