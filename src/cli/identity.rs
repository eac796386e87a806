//! A journaled run's identity (see [`crate::contingency::journal`]): the bytes of its
//! mission, of every KB and rule file it loads, and its options, each digested.

use std::path::{Path, PathBuf};

use super::{Failure, KbArgs, RuleArgs, resolve_home};
use crate::contingency::journal::Identity;

fn files_of(path: &Path, keep: &dyn Fn(&Path) -> bool, out: &mut Vec<PathBuf>) {
    if path.is_file() {
        out.push(path.to_path_buf());
        return;
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(path)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file() && keep(p))
        .collect();
    v.sort();
    out.extend(v);
}

/// The identity of `asmkb run MISSION` with these KB and rule arguments and `options`
/// (the options that change what the run does, rendered as text).
pub fn run_identity(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    options: String,
) -> Result<Identity, Failure> {
    let home = resolve_home(kb.home.as_deref());
    let mut inputs: Vec<(String, Vec<u8>)> = Vec::new();
    let read = |p: &Path| -> Result<Vec<u8>, Failure> {
        let shown = p.display().to_string();
        crate::kb::load::read_bounded(p, &shown, kb.max_file_size).map_err(|d| d.into())
    };
    inputs.push(("mission".into(), read(mission)?));
    let rdf = |p: &Path| crate::kb::load::rdf_format(p).is_some();
    let dl = |p: &Path| p.extension().is_some_and(|e| e == "dl");
    let mut kb_files = Vec::new();
    if !kb.no_kb {
        files_of(&home.join("ontology"), &rdf, &mut kb_files);
        files_of(&home.join("kb"), &rdf, &mut kb_files);
    }
    for k in &kb.kb {
        files_of(k, &rdf, &mut kb_files);
    }
    let mut rule_files = Vec::new();
    if !kb.no_kb {
        files_of(&home.join("rules"), &dl, &mut rule_files);
    }
    for r in &rules.rules {
        files_of(r, &dl, &mut rule_files);
    }
    for (what, files) in [("kb", kb_files), ("rules", rule_files)] {
        for f in files {
            let name = f.strip_prefix(&home).unwrap_or(&f).display().to_string();
            inputs.push((format!("{what}:{name}"), read(&f)?));
        }
    }
    let p = &rules.plan;
    inputs.push((
        "options".into(),
        format!(
            "{options} --max-facts {} --timeout {} --max-expansions {:?} --max-plan-depth {} --plan-timeout {:?} --max-tree-nodes {:?}",
            rules.max_facts, rules.timeout, p.htn.max_expansions, p.htn.max_plan_depth, p.htn.plan_timeout, p.max_tree_nodes
        )
        .into_bytes(),
    ));
    Ok(Identity::new(&inputs))
}
