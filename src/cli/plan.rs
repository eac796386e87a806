//! `asmkb plan`: the mission planner (order, levels, replanning from a contingent
//! state with a rule-based classification of the contingency).

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use super::{Failure, KbArgs, RuleArgs, reason};
use crate::diag::Diagnostic;
use crate::mission_planner::{self, MissionPlan};
use crate::rules::{Pred, Term};
use crate::vocab;

/// The settings of one `plan` run, resolved from the flags.
pub struct PlanSettings<'a> {
    pub mission: &'a Path,
    pub done: Vec<String>,
    pub json: bool,
    pub explain: bool,
    pub dot: bool,
    pub svg: Option<PathBuf>,
}

/// `--done a2,a0` or `--state FILE` (`{"done": ["a2", "a0"]}`).
pub fn done_list(done: Option<&str>, state: Option<&Path>) -> Result<Vec<String>, Failure> {
    let mut out: Vec<String> = done
        .map(|d| {
            d.split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(str::to_string)
                .collect()
        })
        .unwrap_or_default();
    if let Some(path) = state {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| {
            Diagnostic::error("io", format!("cannot read {shown}: {e}"))
                .hint("pass a JSON file such as {\"done\": [\"a2\"]}")
        })?;
        let v: Value = serde_json::from_str(&text).map_err(|e| {
            Diagnostic::error("state-json", format!("invalid JSON: {e}"))
                .at(crate::diag::Location::new(&shown, e.line(), e.column()))
                .hint("the state is {\"done\": [\"a2\", ...]}, attachments in the order they were done")
        })?;
        let Some(list) = v.get("done").and_then(Value::as_array) else {
            return Err(
                Diagnostic::error("state-json", "the state has no `done` list")
                    .at(crate::diag::Location::file_only(&shown))
                    .hint("write {\"done\": [\"a2\"]}")
                    .into(),
            );
        };
        for item in list {
            match item.as_str() {
                Some(s) => out.push(s.to_string()),
                None => {
                    return Err(Diagnostic::error(
                        "state-json",
                        format!("`{item}` is not an attachment id"),
                    )
                    .at(crate::diag::Location::file_only(&shown))
                    .hint("list attachment ids as strings")
                    .into());
                }
            }
        }
    }
    Ok(out)
}

pub fn cmd_plan(kb: &KbArgs, rules: &RuleArgs, s: &PlanSettings) -> Result<(), Failure> {
    let mut r = reason(kb, rules, Some(s.mission))?;
    r.require_mates()?;
    let problem = r.kb.plan_problem(&r.model)?;
    let done = crate::workspace::resolve_done(&problem, &s.done)?;
    let result = if done.is_empty() {
        mission_planner::plan(&problem)
    } else {
        mission_planner::replan(&problem, &done)
    };
    let plan = result.map_err(|e| Failure::Invalid(vec![Diagnostic::from(&e)]))?;

    // The class of a contingency comes from the rules, over the facts the planner found.
    let mut class: Option<(Value, Option<crate::rules::Proof>)> = None;
    if let Some(c) = &plan.contingency {
        let facts: Vec<(String, String, String)> = c
            .blocks
            .iter()
            .map(|b| (b.done.clone(), b.blocked.clone(), b.part.clone()))
            .collect();
        let record =
            r.kb.assert_contingency_record("mission-contingency", &facts)
                .map_err(|e| Failure::Internal(e.to_string()))?;
        let limits = rules.limits()?;
        r.model =
            r.kb.materialize(&r.program, &limits)
                .map_err(|e| Failure::Internal(e.to_string()))?;
        if let Some(m) = r.kb.mission() {
            r.model.prefixes_mut().insert("m", &m.namespace);
        }
        let rec = Term::iri(&record);
        let get = |p: &str| -> Option<String> {
            r.model
                .facts(&Pred::iri(&vocab::asm(p)))
                .into_iter()
                .find(|row| row[0] == rec)
                .and_then(|row| match &row[1] {
                    Term::Iri(i) => Some(crate::kb::local_name(i).to_string()),
                    _ => None,
                })
        };
        let order = get("classifiedOrder");
        let axis = get("classifiedAxis");
        let level = get("classifiedLevel");
        let short = |x: &Option<String>| {
            x.as_deref().map(|v| {
                v.trim_end_matches("Order")
                    .trim_end_matches("Level")
                    .to_string()
            })
        };
        let (order_s, axis_s, level_s) = (short(&order), axis.clone(), short(&level));
        if order_s.as_deref() != Some(c.order.name()) || axis_s.as_deref() != Some(c.axis.name()) {
            eprintln!(
                "warning: the planner's classification ({} order, {}) differs from the rules' ({:?}, {:?})",
                c.order.name(),
                c.axis.name(),
                order_s,
                axis_s
            );
        }
        let proof = order.as_ref().and_then(|o| {
            r.model.explain(
                &Pred::iri(&vocab::asm("classifiedOrder")),
                &[rec.clone(), Term::iri(&vocab::asm(o))],
            )
        });
        let mut v = c.to_json();
        v["level"] = json!(level_s.unwrap_or_else(|| "mission".into()));
        v["order"] = json!(order_s);
        v["axis"] = json!(axis_s);
        if s.explain {
            v["proof"] = proof.as_ref().map(|p| p.to_json()).unwrap_or(Value::Null);
        }
        class = Some((v, proof));
    }

    if let Some(path) = &s.svg {
        let svg = plan
            .to_svg()
            .map_err(|e| Failure::Invalid(vec![Diagnostic::from(&e)]))?;
        crate::cli::write_atomically(path, svg.as_bytes())?;
    }
    if s.dot {
        print!("{}", plan.to_dot());
        return Ok(());
    }
    if s.json {
        return super::json_to_stdout(&plan.json(class.as_ref().map(|(c, _)| c)));
    }
    print_text(&plan, class.as_ref(), s.explain)
}

fn print_text(
    plan: &MissionPlan,
    class: Option<&(Value, Option<crate::rules::Proof>)>,
    explain: bool,
) -> Result<(), Failure> {
    super::to_stdout(|w| {
        writeln!(w, "{}", plan.text())?;
        if let Some((c, proof)) = class {
            writeln!(
                w,
                "contingency: {} level, {} order, {} axis: {}",
                c["level"].as_str().unwrap_or("?"),
                c["order"].as_str().unwrap_or("?"),
                c["axis"].as_str().unwrap_or("?"),
                c["reason"].as_str().unwrap_or("")
            )?;
            if explain && let Some(p) = proof {
                write!(w, "{p}")?;
            }
        }
        write!(w, "levels: ")?;
        for (g, l) in plan.levels.iter().enumerate() {
            write!(w, "{}[", if g > 0 { " " } else { "" })?;
            for (k, i) in l.iter().enumerate() {
                write!(w, "{}{i}", if k > 0 { " " } else { "" })?;
            }
            write!(w, "]")?;
        }
        writeln!(w)
    })
}
