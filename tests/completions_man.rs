//! `asmkb completions SHELL` and `asmkb man`: generated from the same clap definitions as
//! `--help`, so every subcommand is in them.

use asmkb::cli::Cli;
use clap::CommandFactory;

mod common;
use common::asmkb_bare as asmkb;

fn subcommands() -> Vec<String> {
    Cli::command()
        .get_subcommands()
        .map(|c| c.get_name().to_string())
        .collect()
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn the_bash_completion_script_knows_every_subcommand_and_their_flags() {
    let o = asmkb(&["completions", "bash"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let script = stdout(&o);
    assert!(script.contains("complete -F _asmkb"), "{script}");
    // the words offered after `asmkb `, and a case for each subcommand's own words
    let top = script
        .lines()
        .find(|l| l.trim_start().starts_with("opts=\"-h -V --help --version"))
        .expect("the top-level words");
    for name in subcommands() {
        assert!(
            top.split(['"', ' ']).any(|w| w == name),
            "`{name}` is not offered: {top}"
        );
        assert!(
            script.contains(&format!("asmkb,{name})")),
            "`{name}` has no case"
        );
    }
    // and a subcommand's own flags, e.g. `generate --shape` and its values
    assert!(script.contains("--shape"), "no --shape");
    assert!(
        script.contains("chain tree layered random"),
        "no --shape values"
    );
}

#[test]
fn every_shell_gets_a_script_and_an_unknown_one_is_a_usage_error() {
    for shell in ["zsh", "fish", "elvish", "powershell"] {
        let o = asmkb(&["completions", shell]);
        assert_eq!(o.status.code(), Some(0), "{shell}");
        assert!(stdout(&o).contains("plan"), "{shell}");
    }
    let o = asmkb(&["completions", "tcsh"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("possible values"));
}

#[test]
fn the_man_page_names_every_subcommand() {
    let o = asmkb(&["man"]);
    assert_eq!(o.status.code(), Some(0));
    let page = stdout(&o);
    assert!(
        page.starts_with(".ie") || page.contains(".TH asmkb 1"),
        "{page}"
    );
    assert!(page.contains(".TH asmkb 1"), "{page}");
    for name in subcommands().iter().filter(|n| *n != "help") {
        let roff = format!("asmkb\\-{}(1)", name.replace('-', "\\-"));
        assert!(page.contains(&roff), "`{name}` is not in the man page");
    }
}

#[test]
fn man_out_writes_one_page_per_subcommand() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("man1");
    let o = asmkb(&["man", "-o", out.to_str().expect("utf-8")]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let root = std::fs::read_to_string(out.join("asmkb.1")).expect("asmkb.1");
    assert!(root.contains(".TH asmkb 1"));
    for name in subcommands().iter().filter(|n| *n != "help") {
        let file = out.join(format!("asmkb-{name}.1"));
        let page =
            std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        assert!(page.contains(&format!(".TH asmkb-{name} 1")), "{name}");
        // the shared flags are documented where the command takes them
        if name == "bt" {
            assert!(
                page.contains("PLANNER AND TREE LIMITS")
                    || page.contains("Planner and tree limits")
            );
            assert!(page.contains("max\\-tree\\-nodes"), "{page}");
        }
    }
    // a file in the way is an I/O error with a hint, not a panic
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, "x").expect("write");
    let o = asmkb(&["man", "-o", blocker.to_str().expect("utf-8")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(err.contains("error[io]") && err.contains("hint:"), "{err}");
}

/// The script works in bash: `asmkb pl<TAB>` completes to `plan`, `--shape la<TAB>` to
/// `layered`.
#[test]
fn bash_completes_with_the_script() {
    let o = asmkb(&["completions", "bash"]);
    let dir = tempfile::tempdir().expect("temp dir");
    let script = dir.path().join("asmkb.bash");
    std::fs::write(&script, &o.stdout).expect("write");
    let probe = format!(
        "source '{}'\n\
         COMP_WORDS=(asmkb pl); COMP_CWORD=1; _asmkb asmkb pl asmkb; echo \"${{COMPREPLY[@]}}\"\n\
         COMP_WORDS=(asmkb generate --shape la); COMP_CWORD=3; _asmkb asmkb la --shape; echo \"${{COMPREPLY[@]}}\"\n",
        script.display()
    );
    let Ok(out) = std::process::Command::new("bash")
        .args(["--norc", "-c", &probe])
        .output()
    else {
        eprintln!("no bash here: the script's text is checked above");
        return;
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines,
        ["plan", "layered"],
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
