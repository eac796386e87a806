#![cfg(unix)]
//! Every snippet of README.md and docs/*.md marked as runnable is run, and the output
//! it shows is compared with what asmkb prints.
//!
//! The marker is a word of the fence's info string:
//!
//! - ```` ```turtle asmkb-check ````: a Turtle file, loaded with `asmkb check --kb FILE`
//!   (it must load without an error: every prefix declared, the shapes met);
//! - ```` ```sh asmkb-run ````: shell commands, run by `sh` with `asmkb` the built
//!   binary, from a fresh folder in which `examples/` and `tests/` are the
//!   repository's (so paths are as in the repository, and files a command writes go
//!   to the temporary folder). A block whose lines start with `$ ` shows output: each
//!   `$ ` line is a command and the lines below it, up to the next, what it prints
//!   (stdout, then stderr); a shown line `...` ends the comparison, and a shown line
//!   ending in `...` matches any line it begins. In a block without `$ `, every line
//!   is a command (a trailing `\` continues it) that must exit 0, or N when its comment
//!   says `exit N`.
//!
//! Blocks without a marker (fragments of Turtle, YAML shapes, cargo commands) are
//! not run.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::home;

struct Block {
    at: String,
    marker: &'static str,
    lines: Vec<String>,
}

fn blocks(file: &Path) -> Vec<Block> {
    let text = std::fs::read_to_string(file).unwrap();
    let shown = file
        .strip_prefix(home())
        .unwrap_or(file)
        .display()
        .to_string();
    let mut out = Vec::new();
    let mut open: Option<(usize, &'static str, Vec<String>)> = None;
    for (i, line) in text.lines().enumerate() {
        if let Some(info) = line.trim_start().strip_prefix("```") {
            match open.take() {
                Some((start, marker, lines)) => {
                    if !marker.is_empty() {
                        out.push(Block {
                            at: format!("{shown}:{}", start + 1),
                            marker,
                            lines,
                        });
                    }
                }
                None => {
                    let words: Vec<&str> = info.split_whitespace().collect();
                    let marker = if words.contains(&"asmkb-check") {
                        "asmkb-check"
                    } else if words.contains(&"asmkb-run") {
                        "asmkb-run"
                    } else {
                        ""
                    };
                    open = Some((i, marker, Vec::new()));
                }
            }
        } else if let Some((_, _, lines)) = open.as_mut() {
            lines.push(line.to_string());
        }
    }
    assert!(open.is_none(), "{shown}: a fence is not closed");
    out
}

fn documents() -> Vec<PathBuf> {
    let mut files = vec![home().join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(home().join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    files
}

/// A fresh folder with `examples/` and `tests/` linked to the repository's, and a
/// `bin/asmkb` link to the built binary.
fn workdir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for d in ["examples", "tests"] {
        std::os::unix::fs::symlink(home().join(d), dir.path().join(d)).unwrap();
    }
    std::fs::create_dir(dir.path().join("bin")).unwrap();
    std::os::unix::fs::symlink(
        env!("CARGO_BIN_EXE_asmkb"),
        dir.path().join("bin").join("asmkb"),
    )
    .unwrap();
    dir
}

struct Ran {
    code: Option<i32>,
    output: String,
    stderr: String,
}

fn sh(dir: &Path, command: &str) -> Ran {
    let path = format!(
        "{}:{}",
        dir.join("bin").display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let o = Command::new("sh")
        .arg("-c")
        .arg(command)
        .current_dir(dir)
        .env("PATH", path)
        .env("ASMKB_HOME", home())
        .output()
        .expect("run sh");
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    Ran {
        code: o.status.code(),
        output: format!("{}{stderr}", String::from_utf8_lossy(&o.stdout)),
        stderr,
    }
}

/// The commands of a block: lines joined where they end in `\`.
fn commands(lines: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for l in lines {
        if let Some(head) = l.strip_suffix('\\') {
            cur.push_str(head);
            cur.push(' ');
        } else {
            cur.push_str(l);
            if !cur.trim().is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            cur.clear();
        }
    }
    out
}

/// The exit code a command's comment announces (`# ... exit 1`), else 0.
fn expected_code(command: &str) -> i32 {
    command
        .rsplit_once('#')
        .and_then(|(_, c)| c.split("exit ").nth(1))
        .and_then(|c| c.split(|ch: char| !ch.is_ascii_digit()).next())
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

fn compare(at: &str, command: &str, shown: &[String], got: &str) {
    let got: Vec<&str> = got.lines().collect();
    for (i, want) in shown.iter().enumerate() {
        if want.trim() == "..." {
            return;
        }
        let line = got.get(i).copied().unwrap_or("<no line>");
        let ok = match want.strip_suffix("...") {
            Some(head) => line.starts_with(head),
            None => line == want,
        };
        assert!(
            ok,
            "{at}: `{command}` line {}:\n  shown: {want}\n  got:   {line}\nwhole output:\n{}",
            i + 1,
            got.join("\n")
        );
    }
    assert_eq!(
        got.len(),
        shown.len(),
        "{at}: `{command}` prints more than shown:\n{}",
        got.join("\n")
    );
}

fn run_block(b: &Block) {
    let dir = workdir();
    if b.marker == "asmkb-check" {
        let ttl = dir.path().join("snippet.ttl");
        std::fs::write(&ttl, b.lines.join("\n") + "\n").unwrap();
        let r = sh(dir.path(), "asmkb check --kb snippet.ttl");
        assert_eq!(
            r.code,
            Some(0),
            "{}: the snippet fails:\n{}",
            b.at,
            r.output
        );
        assert!(!r.output.contains("error"), "{}: {}", b.at, r.output);
        return;
    }
    if b.lines.iter().any(|l| l.starts_with("$ ")) {
        // commands with their output
        let mut i = 0;
        while i < b.lines.len() {
            let Some(first) = b.lines[i].strip_prefix("$ ") else {
                panic!("{}: output before the first `$ ` line", b.at);
            };
            let mut cmd_lines = vec![first.to_string()];
            i += 1;
            while cmd_lines.last().unwrap().ends_with('\\') && i < b.lines.len() {
                cmd_lines.push(b.lines[i].clone());
                i += 1;
            }
            let command = commands(&cmd_lines).join(" ");
            let mut shown = Vec::new();
            while i < b.lines.len() && !b.lines[i].starts_with("$ ") {
                shown.push(b.lines[i].clone());
                i += 1;
            }
            let r = sh(dir.path(), &command);
            assert!(!r.stderr.contains("panicked"), "{}: {}", b.at, r.stderr);
            compare(&b.at, &command, &shown, &r.output);
        }
    } else {
        for command in commands(&b.lines) {
            let r = sh(dir.path(), &command);
            assert!(!r.stderr.contains("panicked"), "{}: {}", b.at, r.stderr);
            assert_eq!(
                r.code,
                Some(expected_code(&command)),
                "{}: `{command}`:\n{}",
                b.at,
                r.output
            );
        }
    }
}

#[test]
fn every_marked_snippet_runs_as_shown() {
    let all: Vec<Block> = documents().iter().flat_map(|f| blocks(f)).collect();
    let checks = all.iter().filter(|b| b.marker == "asmkb-check").count();
    let runs = all.iter().filter(|b| b.marker == "asmkb-run").count();
    // README's tour is marked: its Turtle and at least its command blocks
    assert!(
        checks >= 1 && runs >= 8,
        "{checks} Turtle, {runs} shell blocks"
    );
    for b in &all {
        run_block(b);
    }
}

#[test]
fn the_checker_catches_a_wrong_output_and_a_failing_snippet() {
    let dir = workdir();
    let r = sh(dir.path(), "asmkb check examples/paper-example.yaml");
    assert_eq!(r.code, Some(0));
    let wrong = ["ok: 1 triple".to_string()];
    let caught = std::panic::catch_unwind(|| compare("t", "c", &wrong, &r.output));
    assert!(caught.is_err(), "a wrong shown output passed");
    let elided = ["ok: ...".to_string(), "...".to_string()];
    compare("t", "c", &elided, &r.output);
    // the README's former snippet, without its owl: and rdfs: prefixes
    let b = Block {
        at: "t".into(),
        marker: "asmkb-check",
        lines: vec![
            "@prefix asm: <https://w3id.org/asmkb/ontology#> .".into(),
            "<http://example.org/p> a owl:Class ; rdfs:subClassOf asm:Pin .".into(),
        ],
    };
    assert!(std::panic::catch_unwind(|| run_block(&b)).is_err());
    assert_eq!(
        expected_code("asmkb run x --inject jammed   # safe stop, exit 1"),
        1
    );
    assert_eq!(expected_code("asmkb run x"), 0);
}
