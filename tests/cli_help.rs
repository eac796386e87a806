//! Every subcommand's help: an about line, a description for every flag and every
//! value of an enumerated flag, and the shared flags in one layout: the command's own
//! first, then "Knowledge base", "Rules", "Planner and tree limits", each group only on
//! the commands that use it (the planner's limits on those that plan).

use asmkb::cli::{Cli, KB_HEADING, LIMITS_HEADING, RULES_HEADING};
use clap::CommandFactory;

mod common;
use common::asmkb;

/// The built command (help and version flags added, global flags propagated).
fn built() -> clap::Command {
    let mut cmd = Cli::command();
    cmd.build();
    cmd
}

/// Each command and subcommand, with its path (`asmkb bt`).
fn walk(cmd: &clap::Command, path: String, out: &mut Vec<(String, clap::Command)>) {
    out.push((path.clone(), cmd.clone()));
    for sub in cmd.get_subcommands() {
        walk(sub, format!("{path} {}", sub.get_name()), out);
    }
}

fn all_commands() -> Vec<(String, clap::Command)> {
    let mut out = Vec::new();
    walk(&built(), "asmkb".into(), &mut out);
    out
}

fn text(s: Option<&clap::builder::StyledStr>) -> String {
    s.map(|s| s.to_string()).unwrap_or_default()
}

#[test]
fn every_command_and_flag_has_help_text() {
    let mut missing = Vec::new();
    for (path, cmd) in all_commands() {
        let about = text(cmd.get_about()) + &text(cmd.get_long_about());
        if about.trim().is_empty() {
            missing.push(format!("{path}: no about line"));
        }
        for arg in cmd.get_arguments() {
            let help = text(arg.get_help()) + &text(arg.get_long_help());
            if help.trim().is_empty() {
                missing.push(format!("{path} {}: no help text", arg.get_id()));
            }
            for v in arg.get_possible_values() {
                if !v.is_hide_set() && text(v.get_help()).trim().is_empty() {
                    missing.push(format!(
                        "{path} {} value `{}`: no help text",
                        arg.get_id(),
                        v.get_name()
                    ));
                }
            }
        }
    }
    assert!(missing.is_empty(), "{}", missing.join("\n"));
}

/// The flags each group holds.
const KB_FLAGS: &[&str] = &[
    "home",
    "kb",
    "no-kb",
    "max-file-size",
    "kb-endpoint",
    "kb-graph",
    "update-endpoint",
];
const RULE_FLAGS: &[&str] = &["rules", "max-facts", "timeout"];
const HTN_FLAGS: &[&str] = &["max-expansions", "max-plan-depth", "plan-timeout"];
const TREE_FLAGS: &[&str] = &["max-tree-nodes"];

/// What each subcommand runs: (name, loads a KB, runs the rules, plans tasks, builds
/// or reads a tree).
const USES: &[(&str, bool, bool, bool, bool)] = &[
    ("check", true, true, false, false),
    ("query", true, true, false, false),
    ("infer", true, true, false, false),
    ("skills", true, true, false, false),
    ("explain", true, true, false, false),
    ("geometry", true, true, false, false),
    ("mates", true, true, false, false),
    ("stats", true, true, false, false),
    // `kb push` names its store with flags of its own
    ("kb", false, false, false, false),
    // `plan --tasks` runs the task planner; no tree is built
    ("plan", true, true, true, false),
    ("bt", true, true, true, true),
    ("run", true, true, true, true),
    ("eval", true, true, true, true),
    ("serve", true, true, true, true),
    ("bench", true, true, true, true),
    ("demo", true, true, true, true),
    ("generate", false, false, false, false),
    ("bench-report", false, false, false, false),
    ("completions", false, false, false, false),
    ("man", false, false, false, false),
];

fn long_names(cmd: &clap::Command) -> Vec<String> {
    cmd.get_arguments()
        .filter_map(|a| a.get_long().map(str::to_string))
        .collect()
}

#[test]
fn each_command_shows_the_shared_flags_it_uses_and_only_those() {
    let root = built();
    let listed: Vec<&str> = root
        .get_subcommands()
        .map(|c| c.get_name())
        .filter(|n| *n != "help")
        .collect();
    for name in &listed {
        assert!(
            USES.iter().any(|u| u.0 == *name),
            "`{name}` is not in the table of what each command runs: add it"
        );
    }
    for &(name, kb, rules, htn, tree) in USES {
        let cmd = root
            .find_subcommand(name)
            .unwrap_or_else(|| panic!("no subcommand `{name}`"));
        let have = long_names(cmd);
        for (group, on, heading) in [
            (KB_FLAGS, kb, KB_HEADING),
            (RULE_FLAGS, rules, RULES_HEADING),
            (HTN_FLAGS, htn, LIMITS_HEADING),
            (TREE_FLAGS, tree, LIMITS_HEADING),
        ] {
            for flag in group {
                // --home is global: every subcommand accepts it, under its heading
                let present = have.iter().any(|h| h == flag);
                if *flag != "home" {
                    assert_eq!(present, on, "`asmkb {name}` and --{flag}");
                }
                if present {
                    let arg = cmd
                        .get_arguments()
                        .find(|a| a.get_long() == Some(flag))
                        .expect("listed");
                    assert_eq!(
                        arg.get_help_heading(),
                        Some(heading),
                        "`asmkb {name} --{flag}` is not under \"{heading}\""
                    );
                }
            }
        }
        // the command's own flags carry no heading: they come first, under "Options"
        for arg in cmd.get_arguments() {
            let shared = [KB_FLAGS, RULE_FLAGS, HTN_FLAGS, TREE_FLAGS]
                .iter()
                .any(|g| arg.get_long().is_some_and(|l| g.contains(&l)));
            if !shared {
                assert_eq!(
                    arg.get_help_heading(),
                    None,
                    "`asmkb {name} {}` has a heading",
                    arg.get_id()
                );
            }
        }
    }
}

#[test]
fn the_help_of_every_command_has_its_sections_in_one_order() {
    let order = [
        "Arguments:",
        "Options:",
        &format!("{KB_HEADING}:"),
        &format!("{RULES_HEADING}:"),
        &format!("{LIMITS_HEADING}:"),
    ];
    let mut root = built();
    let names: Vec<String> = root
        .get_subcommands()
        .map(|c| c.get_name().to_string())
        .collect();
    for name in names {
        let help = root
            .find_subcommand_mut(&name)
            .expect("listed")
            .render_long_help()
            .to_string();
        let found: Vec<usize> = order
            .iter()
            .filter_map(|h| help.lines().position(|l| l == *h))
            .collect();
        let mut sorted = found.clone();
        sorted.sort_unstable();
        assert_eq!(found, sorted, "`asmkb {name} --help`:\n{help}");
        let has_flags = root
            .find_subcommand(&name)
            .expect("listed")
            .get_arguments()
            .any(|a| !a.is_positional());
        assert_eq!(
            help.contains("Options:"),
            has_flags,
            "`asmkb {name} --help`:\n{help}"
        );
    }
}

#[test]
fn the_binary_prints_the_same_help() {
    let o = asmkb(&["bt", "--help"]);
    assert_eq!(o.status.code(), Some(0));
    let out = String::from_utf8_lossy(&o.stdout);
    let at = |h: &str| {
        out.lines()
            .position(|l| l == h)
            .unwrap_or_else(|| panic!("no {h}\n{out}"))
    };
    assert!(at("Options:") < at("Knowledge base:"));
    assert!(at("Knowledge base:") < at("Rules:"));
    assert!(at("Rules:") < at("Planner and tree limits:"));
    let o = asmkb(&["check", "--help"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("Rules:") && !out.contains("--max-expansions"),
        "{out}"
    );
}
