//! `asmkb demo`: the main job on the bundled examples. Each pipeline stage adds its
//! step here, so the demo always shows the whole engine end to end. With `--json`, the
//! same steps as one JSON object per example (see [`run`]).

use std::path::Path;

use serde_json::{Value, json};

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

/// Where the demo's steps go: lines of text on standard output, or the fields of the
/// example's JSON object.
struct Out {
    json: bool,
    fields: serde_json::Map<String, Value>,
}

impl Out {
    fn line(&self, text: impl std::fmt::Display) {
        if !self.json {
            println!("{text}");
        }
    }

    fn text(&self, text: impl std::fmt::Display) {
        if !self.json {
            print!("{text}");
        }
    }

    fn set(&mut self, key: &str, v: Value) {
        self.fields.insert(key.to_string(), v);
    }
}

/// The demo with these rules and limits (the defaults unless given). With `json`, an
/// array of one object per example (see the `--json` flag's help for its keys).
pub fn run(kb: &KbArgs, rules: &RuleArgs, json: bool) -> Result<(), Failure> {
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
    let mut all = Vec::new();
    for (file, query, what) in examples {
        let path = home.join("examples").join(file);
        let mut out = Out {
            json,
            fields: serde_json::Map::new(),
        };
        out.line(format_args!("== {} ==", path.display()));
        out.set("file", json!(path.display().to_string()));
        knowledge(kb, rules, &path, (query, what), &mut out)?;
        let paper = file == "paper-example.yaml";
        mission_order(kb, rules, &path, paper, &mut out)?;
        execution(kb, rules, &path, paper, &mut out)?;
        out.line("");
        all.push(Value::Object(out.fields));
    }
    if json {
        return super::json_to_stdout(&all);
    }
    Ok(())
}

/// Load, check, query; the skills the rules infer, and why for one of them.
fn knowledge(
    kb: &KbArgs,
    rules: &RuleArgs,
    path: &Path,
    (query, what): (&str, &str),
    out: &mut Out,
) -> Result<(), Failure> {
    let r = reason(kb, rules, Some(path))?;
    let mut summary = r.kb.summary().map_err(internal)?;
    summary.rules = r.program.rule_count();
    summary.derived = r.model.stats().derived_facts;
    out.text(summary_text(&summary));
    out.set("summary", super::summary_json(&summary));
    out.line(format_args!("-- {what}:"));
    let answer = r.kb.query(query).map_err(internal)?;
    if out.json {
        let results =
            r.kb.format_answer(&answer, QueryFormat::Json)
                .map_err(internal)?;
        let results: Value = serde_json::from_str(&results).map_err(internal)?;
        out.set(
            "query",
            json!({"what": what, "sparql": query, "results": results}),
        );
    } else {
        out.text(
            r.kb.format_answer(&answer, QueryFormat::Table)
                .map_err(internal)?,
        );
    }
    let Some(info) = r.kb.mission() else {
        return Ok(());
    };
    let skill = Pred::iri(&vocab::asm("applicableSkill"));
    let facts = r.model.facts(&skill);
    out.line("-- applicable skills (rules/skills.dl):");
    let mut by_attachment = serde_json::Map::new();
    for (shown, id) in info.attachments.iter().enumerate() {
        let a = Term::iri(&format!("{}{id}", info.namespace));
        let skills: Vec<String> = facts
            .iter()
            .filter(|row| row[0] == a)
            .map(|row| row[1].display(r.model.prefixes()).to_string())
            .collect();
        if shown < 8 {
            out.line(format_args!("   {id}: {}", skills.join(", ")));
        }
        by_attachment.insert(id.clone(), json!(skills));
    }
    if info.attachments.len() > 8 {
        out.line(format_args!(
            "   ... and {} more attachments",
            info.attachments.len() - 8
        ));
    }
    out.set("skills", Value::Object(by_attachment));
    let mut why = Value::Null;
    if let Some(first) = info.attachments.iter().find(|a| a.as_str() == "a1") {
        let a = Term::iri(&format!("{}{first}", info.namespace));
        if let Some(p) = r
            .model
            .explain(&skill, &[a, Term::iri(&vocab::asm("screw"))])
        {
            out.line("-- why a1 is screwed (asmkb explain):");
            out.text(&p);
            why = json!(p.to_string());
        }
    }
    out.set("why_a1_is_screwed", why);
    Ok(())
}

/// The mission planner: pi, and for the paper example its two contingencies.
fn mission_order(
    kb: &KbArgs,
    rules: &RuleArgs,
    path: &Path,
    contingencies: bool,
    out: &mut Out,
) -> Result<(), Failure> {
    let r = reason(kb, rules, Some(path))?;
    let problem = r.kb.plan_problem(&r.model)?;
    let pi = mission_planner::plan(&problem).map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
    out.line(format_args!(
        "-- mission order (asmkb plan): {} in {}",
        crate::diag::count(pi.steps.len(), "step"),
        crate::diag::count(pi.levels.len(), "level")
    ));
    let order = (pi.steps.len() <= 6).then(|| pi.to_text());
    if let Some(o) = &order {
        out.line(format_args!("   {o}"));
    }
    out.set(
        "mission_order",
        json!({"steps": pi.steps.len(), "levels": pi.levels.len(), "order": order}),
    );
    let mut classes = Vec::new();
    if contingencies {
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
            out.line(format_args!(
                "-- {what} (asmkb plan --done {done}): {class}"
            ));
            out.line(format_args!("   {}", plan.to_text()));
            classes
                .push(json!({"done": done, "what": what, "class": class, "order": plan.to_text()}));
        }
    }
    out.set("contingencies", json!(classes));
    Ok(())
}

/// The behavior tree, a nominal run, and (for the paper example) one injected fault
/// per level with its class, repair and outcome.
fn execution(
    kb: &KbArgs,
    rules: &RuleArgs,
    path: &Path,
    faults: bool,
    out: &mut Out,
) -> Result<(), Failure> {
    let p = super::pipeline(kb, rules, path, &[])?;
    let doc = crate::bt::synthesize(&p.task_plan, &p.policy)
        .map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
    rules.plan.check_tree(&doc, "the synthesized tree")?;
    out.line(format_args!(
        "-- task plan (asmkb plan --tasks): {}, validated; behavior tree (asmkb bt): {}, {}",
        crate::diag::count(p.task_plan.primitives.len(), "primitive"),
        crate::diag::count(doc.trees.len(), "tree"),
        crate::diag::count(doc.node_count(), "node")
    ));
    out.set(
        "task_plan",
        json!({"primitives": p.task_plan.primitives.len(), "valid": true}),
    );
    out.set(
        "tree",
        json!({"trees": doc.trees.len(), "nodes": doc.node_count()}),
    );
    let (report, _) = super::run_tree(&p.task_plan, &doc, &p.policy, 100_000)?;
    out.line(format_args!(
        "-- nominal run (asmkb run): {:?}, {}, {} done",
        report.status,
        crate::diag::count(report.actions, "action"),
        crate::diag::count(report.attachments_done.len(), "attachment")
    ));
    out.set(
        "nominal_run",
        json!({
            "status": format!("{:?}", report.status).to_uppercase(),
            "actions": report.actions,
            "attachments_done": report.attachments_done,
        }),
    );
    let mut runs = Vec::new();
    if faults {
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
            out.line(format_args!(
                "-- {what}: asmkb run --inject {spec}: {}",
                r.status
            ));
            let mut cs = Vec::new();
            for c in &r.contingencies {
                let d = &c.decision;
                out.line(format_args!(
                    "   {} ({:?}): {} level, {} order, {} axis -> {} ({})",
                    c.name,
                    c.symptom,
                    d.level,
                    d.order.as_deref().unwrap_or("-"),
                    d.axis.as_deref().unwrap_or("-"),
                    d.repair.as_deref().unwrap_or("none"),
                    c.outcome
                ));
                cs.push(json!({
                    "name": c.name,
                    "symptom": format!("{:?}", c.symptom),
                    "level": d.level,
                    "order": d.order,
                    "axis": d.axis,
                    "repair": d.repair,
                    "outcome": c.outcome.to_string(),
                }));
            }
            runs.push(
                json!({"inject": spec, "what": what, "status": r.status, "contingencies": cs}),
            );
        }
    }
    out.set("faults", json!(runs));
    Ok(())
}
