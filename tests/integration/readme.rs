//! The manuals stay true: `scenes/README.md`'s element tree and parameter table are the
//! ones the code declares, its annotated scene loads and `check` says what the page
//! quotes, every shipped scene is in its table, and the scenes the README names exist
//! and load.

use clap::{CommandFactory, Parser};
use softsub::cli::Cli;
use std::path::Path;
use std::process::Command;

fn read(rel: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The text between `<!-- BEGIN what -->` and `<!-- END what -->` in `doc`.
fn generated<'a>(doc: &'a str, what: &str) -> &'a str {
    let begin = format!("<!-- BEGIN {what} -->\n");
    let end = format!("<!-- END {what} -->");
    let start = doc
        .find(&begin)
        .unwrap_or_else(|| panic!("scenes/README.md has no `{begin}`"))
        + begin.len();
    let stop = doc[start..]
        .find(&end)
        .unwrap_or_else(|| panic!("scenes/README.md has no `{end}`"));
    &doc[start..start + stop]
}

#[test]
fn scene_manual_tree_and_table_are_the_declarations() {
    let manual = read("scenes/README.md");
    assert_eq!(
        generated(&manual, "softsub params tree"),
        softsub::scene::params::markdown_tree(),
        "scenes/README.md's element tree is out of date: replace it with `softsub params`'s"
    );
    assert_eq!(
        generated(&manual, "softsub params table"),
        softsub::scene::params::markdown_table(),
        "scenes/README.md's parameter table is out of date: replace it with `softsub params`'s"
    );
}

#[test]
fn scene_manual_example_loads_and_check_says_what_the_page_quotes() {
    let manual = read("scenes/README.md");
    let start = manual.find("```xml\n").expect("an annotated ```xml scene") + 7;
    let example = &manual[start..start + manual[start..].find("```").unwrap()];
    let dir = std::env::temp_dir().join(format!("softsub-manual-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("manual.scene");
    std::fs::write(&scene, example).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .arg("check")
        .arg(&scene)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the manual's scene does not check:\n{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The block quoted right after "`softsub check` on it says".
    let quote_at = manual
        .find("`softsub check` on it says")
        .expect("the quoted check output");
    let quote_start = quote_at + manual[quote_at..].find("```\n").unwrap() + 4;
    let quote = &manual[quote_start..quote_start + manual[quote_start..].find("```").unwrap()];
    for line in quote.lines() {
        assert!(
            stdout.lines().any(|l| l == line),
            "the manual quotes `check` as saying\n{line}\nbut it says\n{stdout}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn scene_manual_lists_every_shipped_scene() {
    let manual = read("scenes/README.md");
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        if name.ends_with(".scene") {
            assert!(
                manual.contains(&format!("`{name}`")),
                "scenes/README.md's table of shipped scenes does not name `{name}`"
            );
        }
    }
}

#[test]
fn every_shipped_scene_loads_and_builds_a_world() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes");
    let mut count = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "scene") {
            let scene = softsub::scene::load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(
                text.contains("<!--"),
                "{}: every shipped scene says what it shows",
                path.display()
            );
            softsub::world::World::from_scene(scene, Default::default())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            count += 1;
        }
    }
    assert!(count >= 5, "only {count} scenes shipped");
}

/// The README's example commands: the lines of its code blocks that start with
/// `softsub` or `cargo run --release --` (a trailing `\\` joins the next line), and its
/// inline `` `softsub …` ``. A synopsis (`softsub run SCENE [--frames N] …`) has
/// placeholders; an example names real files.
fn readme_commands() -> (Vec<String>, Vec<String>) {
    let readme = read("README.md");
    let mut block_lines = Vec::new();
    let mut in_block = false;
    let mut pending = String::new();
    for line in readme.lines() {
        if line.starts_with("```") {
            in_block = !in_block;
            continue;
        }
        if !in_block {
            continue;
        }
        let trimmed = line.trim();
        if !pending.is_empty() {
            pending.push(' ');
            pending.push_str(trimmed.trim_end_matches('\\').trim());
            if !trimmed.ends_with('\\') {
                block_lines.push(std::mem::take(&mut pending));
            }
            continue;
        }
        let command = trimmed
            .strip_prefix("cargo run --release -- ")
            .map(|rest| format!("softsub {rest}"))
            .or_else(|| trimmed.starts_with("softsub ").then(|| trimmed.to_string()));
        if let Some(c) = command {
            if c.ends_with('\\') {
                pending = c.trim_end_matches('\\').trim().to_string();
            } else {
                block_lines.push(c);
            }
        } else if trimmed.starts_with('[') {
            // A synopsis's continuation line: its options belong to the line above.
            if let Some(last) = block_lines.last_mut() {
                last.push(' ');
                last.push_str(trimmed);
            }
        }
    }
    let mut inline = Vec::new();
    for piece in readme.split('`').skip(1).step_by(2) {
        if piece.starts_with("softsub ") && !piece.contains('\n') {
            inline.push(piece.to_string());
        }
    }
    let (mut examples, mut synopses) = (Vec::new(), Vec::new());
    for c in block_lines.into_iter().chain(inline) {
        // A comment after the command, as a shell drops it.
        let c = match c.find(" # ") {
            Some(at) => c[..at].trim_end().to_string(),
            None => c,
        };
        // `softsub render` alone names a command (a synopsis without options).
        let mention = c.split_whitespace().count() == 2;
        let placeholder = mention
            || c.split_whitespace().any(|w| {
                w.starts_with('[') || w.contains('…') || w.contains('|') || {
                    let letters: String = w.chars().filter(|ch| ch.is_alphabetic()).collect();
                    !letters.is_empty() && letters.chars().all(|ch| ch.is_ascii_uppercase())
                }
            });
        if placeholder {
            synopses.push(c);
        } else {
            examples.push(c);
        }
    }
    (examples, synopses)
}

#[test]
fn every_readme_example_parses_and_names_files_that_exist() {
    let (examples, _) = readme_commands();
    assert!(
        examples.len() >= 12,
        "only {} examples found: {examples:#?}",
        examples.len()
    );
    for example in &examples {
        let words = shlex::split(example).unwrap_or_else(|| {
            panic!("README example `{example}` does not split as a shell would")
        });
        if let Err(e) = Cli::try_parse_from(&words) {
            panic!("README example `{example}` is refused by the command line:\n{e}");
        }
        for w in &words {
            if w.starts_with("scenes/") && w.ends_with(".scene") {
                let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(w);
                assert!(
                    path.is_file(),
                    "README example `{example}` names {w}, which is not shipped"
                );
            }
        }
    }
}

#[test]
fn every_option_a_readme_synopsis_names_exists() {
    let (_, synopses) = readme_commands();
    let cli = Cli::command();
    let mut checked = 0;
    for synopsis in &synopses {
        let mut words = synopsis.split_whitespace().skip(1);
        let Some(name) = words.next() else { continue };
        let Some(sub) = cli.find_subcommand(name) else {
            panic!("README synopsis `{synopsis}` names no subcommand `{name}`");
        };
        // Options after a bare `--` are another command's (wedge passes them to run).
        let own = synopsis.split(" -- ").next().unwrap_or(synopsis);
        for w in own.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-')) {
            if let Some(long) = w.strip_prefix("--").filter(|l| !l.is_empty()) {
                let known = sub
                    .get_arguments()
                    .chain(cli.get_arguments())
                    .any(|a| a.get_long() == Some(long));
                assert!(
                    known,
                    "README synopsis `{synopsis}`: `{name}` has no option --{long}"
                );
                checked += 1;
            }
        }
    }
    assert!(
        checked >= 30,
        "only {checked} options checked in {synopses:#?}"
    );
}
