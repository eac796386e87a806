//! `asmkb demo`: the main job on the bundled examples. Each pipeline stage adds its
//! step here, so the demo always shows the whole engine end to end.

use std::path::Path;

use super::{Failure, KbArgs, RuleArgs, reason, resolve_home, summary_text};
use crate::kb::QueryFormat;
use crate::mission_planner;
use crate::rules::{Pred, Term};
use crate::vocab;

/// The two instructive queries of the demo (also used by the README's tour).
pub const PARTS_AND_TYPES: &str = "SELECT ?part ?type WHERE { ?part a asm:Part ; a ?type . \
     ?type rdfs:subClassOf+ asm:Part FILTER(STRSTARTS(STR(?type), STR(kb:))) } ORDER BY ?part";
pub const THREADED_HOLES: &str = "SELECT DISTINCT ?part ?type WHERE { ?part asm:inMission ?m ; a ?type . \
     ?type asm:hasFeature ?f . ?f a asm:ThreadedHole } ORDER BY ?part";

fn internal(e: impl std::fmt::Display) -> Failure {
    Failure::Internal(e.to_string())
}

/// The demo with these rules and limits (the defaults unless given).
pub fn run(kb: &KbArgs, rules: &RuleArgs) -> Result<(), Failure> {
    let home = resolve_home(kb.home.as_deref());
    let examples = [
        (
            "paper-example.yaml",
            PARTS_AND_TYPES,
            "parts and their types",
        ),
        (
            "wrs2020-belt-drive.yaml",
            THREADED_HOLES,
            "parts with a threaded hole",
        ),
    ];
    for (file, query, what) in examples {
        let path = home.join("examples").join(file);
        println!("== {} ==", path.display());
        knowledge(kb, rules, &path, query, what)?;
        let paper = file == "paper-example.yaml";
        mission_order(kb, rules, &path, paper)?;
        execution(kb, rules, &path, paper)?;
        println!();
    }
    Ok(())
}

/// Load, check, query; the skills the rules infer, and why for one of them.
fn knowledge(
    kb: &KbArgs,
    rules: &RuleArgs,
    path: &Path,
    query: &str,
    what: &str,
) -> Result<(), Failure> {
    let r = reason(kb, rules, Some(path))?;
    let mut summary = r.kb.summary().map_err(internal)?;
    summary.rules = r.program.rule_count();
    summary.derived = r.model.stats().derived_facts;
    print!("{}", summary_text(&summary));
    println!("-- {what}:");
    let answer = r.kb.query(query).map_err(internal)?;
    print!(
        "{}",
        r.kb.format_answer(&answer, QueryFormat::Table)
            .map_err(internal)?
    );
    let Some(info) = r.kb.mission() else {
        return Ok(());
    };
    let skill = Pred::iri(&vocab::asm("applicableSkill"));
    let facts = r.model.facts(&skill);
    println!("-- applicable skills (rules/skills.dl):");
    let mut shown = 0;
    for id in &info.attachments {
        let a = Term::iri(&format!("{}{id}", info.namespace));
        let skills: Vec<String> = facts
            .iter()
            .filter(|row| row[0] == a)
            .map(|row| row[1].display(r.model.prefixes()).to_string())
            .collect();
        if shown < 8 {
            println!("   {id}: {}", skills.join(", "));
        }
        shown += 1;
    }
    if shown > 8 {
        println!("   ... and {} more attachments", shown - 8);
    }
    if let Some(first) = info.attachments.iter().find(|a| a.as_str() == "a1") {
        let a = Term::iri(&format!("{}{first}", info.namespace));
        if let Some(p) = r
            .model
            .explain(&skill, &[a, Term::iri(&vocab::asm("screw"))])
        {
            println!("-- why a1 is screwed (asmkb explain):");
            print!("{p}");
        }
    }
    Ok(())
}

/// The mission planner: pi, and for the paper example its two contingencies.
fn mission_order(
    kb: &KbArgs,
    rules: &RuleArgs,
    path: &Path,
    contingencies: bool,
) -> Result<(), Failure> {
    let r = reason(kb, rules, Some(path))?;
    let problem = r.kb.plan_problem(&r.model)?;
    let pi = mission_planner::plan(&problem).map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
    println!(
        "-- mission order (asmkb plan): {} in {}",
        crate::diag::count(pi.steps.len(), "step"),
        crate::diag::count(pi.levels.len(), "level")
    );
    if pi.steps.len() <= 6 {
        println!("   {}", pi.to_text());
    }
    if !contingencies {
        return Ok(());
    }
    for (done, what) in [
        ("a2", "B screwed into D alone"),
        ("a0", "A glued onto C first"),
    ] {
        let i = problem
            .attachments
            .iter()
            .position(|a| a.id == done)
            .ok_or_else(|| internal(format!("the example has no {done}")))?;
        let plan = mission_planner::replan(&problem, &[i])
            .map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
        let class = plan
            .contingency
            .as_ref()
            .map(|c| {
                format!(
                    "{} level, {} order, {}",
                    c.level,
                    c.order.name(),
                    c.axis.name()
                )
            })
            .unwrap_or_else(|| "none".into());
        println!("-- {what} (asmkb plan --done {done}): {class}");
        println!("   {}", plan.to_text());
    }
    Ok(())
}

/// The behavior tree, a nominal run, and (for the paper example) one injected fault
/// per level with its class, repair and outcome.
fn execution(kb: &KbArgs, rules: &RuleArgs, path: &Path, faults: bool) -> Result<(), Failure> {
    let p = super::pipeline(kb, rules, path, &[])?;
    let doc = crate::bt::synthesize(&p.task_plan, &p.policy)
        .map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
    rules.plan.check_tree(&doc, "the synthesized tree")?;
    println!(
        "-- task plan (asmkb plan --tasks): {}, validated; behavior tree (asmkb bt): {}, {}",
        crate::diag::count(p.task_plan.primitives.len(), "primitive"),
        crate::diag::count(doc.trees.len(), "tree"),
        crate::diag::count(doc.node_count(), "node")
    );
    let (report, _) = super::run_tree(&p.task_plan, &doc, &p.policy, 100_000)?;
    println!(
        "-- nominal run (asmkb run): {:?}, {}, {} done",
        report.status,
        crate::diag::count(report.actions, "action"),
        crate::diag::count(report.attachments_done.len(), "attachment")
    );
    if !faults {
        return Ok(());
    }
    let mut decide = crate::kb::contingency::Reasoner::new(&p.reasoned.kb, &p.reasoned.model)?;
    for (spec, what) in [
        ("not-detected@pC", "skill level"),
        ("part-substituted:dowel", "task level"),
        ("out-of-order@a0", "mission level"),
    ] {
        let fault = crate::contingency::faults::FaultSpec::parse(spec).map_err(internal)?;
        let opts = crate::contingency::engine::RunOptions {
            faults: vec![fault],
            ..Default::default()
        };
        let rt = crate::contingency::setup::retyper(&super::workspace(kb, rules)?, path);
        let r = crate::contingency::engine::run_with_faults(&p, &opts, &mut decide, Some(rt))
            .map_err(internal)?;
        println!("-- {what}: asmkb run --inject {spec}: {}", r.status);
        for c in &r.contingencies {
            let d = &c.decision;
            println!(
                "   {} ({:?}): {} level, {} order, {} axis -> {} ({})",
                c.name,
                c.symptom,
                d.level,
                d.order.as_deref().unwrap_or("-"),
                d.axis.as_deref().unwrap_or("-"),
                d.repair.as_deref().unwrap_or("none"),
                c.outcome
            );
        }
    }
    Ok(())
}
