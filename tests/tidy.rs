//! The architecture's invariants (ARCHITECTURE.md, "Invariants"), checked on the
//! source: which module may import what. A rule broken here is a design change to
//! discuss, not a test to relax.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// One source file: its top-level module (`kb` for src/kb/load.rs, `workspace` for
/// src/workspace.rs) and its code with comments removed, line by line.
struct Source {
    path: PathBuf,
    module: String,
    code: Vec<(usize, String)>,
}

/// The code of `text` without comments (`//` to the end of the line outside string
/// literals, and `/* */` blocks), with 1-based line numbers.
fn code_lines(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut in_block = false;
    for (i, line) in text.lines().enumerate() {
        let mut kept = String::new();
        let mut chars = line.chars().peekable();
        let mut in_str = false;
        while let Some(c) = chars.next() {
            if in_block {
                if c == '*' && chars.peek() == Some(&'/') {
                    chars.next();
                    in_block = false;
                }
                continue;
            }
            if in_str {
                kept.push(c);
                if c == '\\' {
                    if let Some(n) = chars.next() {
                        kept.push(n);
                    }
                } else if c == '"' {
                    in_str = false;
                }
                continue;
            }
            match (c, chars.peek()) {
                ('/', Some('/')) => break,
                ('/', Some('*')) => {
                    chars.next();
                    in_block = true;
                }
                ('"', _) => {
                    in_str = true;
                    kept.push(c);
                }
                _ => kept.push(c),
            }
        }
        out.push((i + 1, kept));
    }
    out
}

fn module_of(src: &Path, path: &Path) -> String {
    let rel = path.strip_prefix(src).expect("under src");
    let first = rel.components().next().expect("a component");
    first
        .as_os_str()
        .to_string_lossy()
        .trim_end_matches(".rs")
        .to_string()
}

fn sources() -> Vec<Source> {
    let src = root().join("src");
    let mut stack = vec![src.clone()];
    let mut out = Vec::new();
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).expect("read src") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = std::fs::read_to_string(&p).expect("read a source file");
                out.push(Source {
                    module: module_of(&src, &p),
                    code: code_lines(&text),
                    path: p,
                });
            }
        }
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    assert!(out.len() > 20, "src/ holds the crate's files");
    out
}

/// The places where `sources` use one of `needles` from a module `allowed` rejects.
fn offenders(sources: &[Source], needles: &[&str], allowed: impl Fn(&str) -> bool) -> Vec<String> {
    let mut out = Vec::new();
    for s in sources.iter().filter(|s| !allowed(&s.module)) {
        for (n, line) in &s.code {
            if let Some(needle) = needles.iter().find(|k| line.contains(*k)) {
                out.push(format!(
                    "{}:{n}: module `{}` uses `{needle}`: {}",
                    s.path.display(),
                    s.module,
                    line.trim()
                ));
            }
        }
    }
    out
}

const OXIGRAPH: &[&str] = &[
    "oxigraph::",
    "oxttl::",
    "oxrdf::",
    "spargebra::",
    "sparesults::",
];

#[test]
fn only_kb_touches_oxigraph() {
    let bad = offenders(&sources(), OXIGRAPH, |m| m == "kb");
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn the_planners_the_tree_and_the_rules_know_nothing_of_the_kb() {
    let layers = [
        "bt",
        "htn",
        "mission_planner",
        "rules",
        "mission",
        "geometry",
    ];
    let mut needles = vec!["crate::kb", "super::kb", "asmkb::kb"];
    needles.extend_from_slice(OXIGRAPH);
    let bad = offenders(&sources(), &needles, |m| !layers.contains(&m));
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn nothing_but_main_and_the_cli_imports_the_cli_or_clap() {
    let bad = offenders(
        &sources(),
        &["crate::cli", "asmkb::cli", "clap::", "use clap"],
        |m| m == "cli" || m == "main",
    );
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn the_composition_root_and_the_stages_do_not_serve_http() {
    // the server is a face of the workspace, as the CLI is: HTTP stays in `serve`
    let bad = offenders(&sources(), &["tiny_http::"], |m| m == "serve");
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn only_the_store_requests_http() {
    // `--kb-endpoint` and `--record-to URL`: HTTP requests stay in `store`
    let bad = offenders(&sources(), &["ureq::"], |m| m == "store");
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn main_is_thin() {
    let main = std::fs::read_to_string(root().join("src/main.rs")).expect("main.rs");
    let code = code_lines(&main)
        .into_iter()
        .filter(|(_, l)| !l.trim().is_empty())
        .count();
    assert!(code <= 16, "src/main.rs has {code} lines of code");
}

#[test]
fn architecture_md_is_a_map_of_every_module() {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    assert!(
        text.len() < 12_000,
        "ARCHITECTURE.md has {} characters; it is a map (well under 12,000), lore goes to module docs or BENCHMARKS.md",
        text.len()
    );
    let lib = std::fs::read_to_string(root().join("src/lib.rs")).expect("lib.rs");
    let missing: Vec<&str> = lib
        .lines()
        .filter_map(|l| {
            l.trim()
                .strip_prefix("pub mod ")
                .or_else(|| l.trim().strip_prefix("mod "))
        })
        .map(|m| m.trim_end_matches(';'))
        .filter(|m| !text.contains(&format!("`{m}`")))
        .collect();
    assert!(
        missing.is_empty(),
        "modules missing from ARCHITECTURE.md's code map: {missing:?}"
    );
}

// The checker itself: a rule that could never fire would pass every tree.
#[test]
fn the_checker_sees_imports_and_ignores_comments_and_strings() {
    let src = Source {
        path: "src/bt/x.rs".into(),
        module: "bt".into(),
        code: code_lines(
            "// crate::kb in a comment\nlet s = \"crate::kb in a string // not a comment\";\nuse crate::kb::KnowledgeBase; // a real import\n/* crate::kb\n in a block */ let x = 1;",
        ),
    };
    let bad = offenders(std::slice::from_ref(&src), &["crate::kb"], |_| false);
    // the string literal's text and the import are code; the comments are not
    assert_eq!(bad.len(), 2, "{bad:?}");
    assert!(bad[1].contains(":3:"), "{bad:?}");
    assert!(offenders(std::slice::from_ref(&src), &["crate::kb"], |m| m == "bt").is_empty());
}
