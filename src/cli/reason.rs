//! Commands over the rule engine: `infer`, `skills`, `explain`.

use std::path::Path;

use serde_json::{Value, json};

use super::{Failure, KbArgs, MissionSource, Reasoned, RuleArgs, workspace};
use crate::diag::Diagnostic;
use crate::rules::{self, Limits, Model, Pred, Program, Term};
use crate::vocab;
use crate::workspace::{GeometryOutcome, RuleSettings, Workspace};

impl Default for RuleArgs {
    fn default() -> Self {
        RuleArgs {
            rules: Vec::new(),
            max_facts: Limits::default().max_facts,
            timeout: Limits::default().timeout.as_secs_f64(),
            plan: Default::default(),
        }
    }
}

impl RuleArgs {
    /// The flags as the workspace's settings; a timeout that is not a positive number of
    /// seconds is a usage error.
    pub fn settings(&self) -> Result<RuleSettings, Failure> {
        Ok(RuleSettings {
            rules: self.rules.clone(),
            limits: self.limits()?,
            plan: self.plan.limits()?,
        })
    }

    pub fn limits(&self) -> Result<Limits, Failure> {
        Ok(Limits {
            max_facts: self.max_facts,
            timeout: crate::workspace::seconds(self.timeout, "--timeout")?,
        })
    }
}

/// Parses the rules (shipped unless `--no-kb`, plus `--rules`); errors are diagnostics.
pub fn program(kb: &KbArgs, rules: &RuleArgs) -> Result<Program, Vec<Diagnostic>> {
    Workspace::new(
        kb.settings(),
        RuleSettings {
            rules: rules.rules.clone(),
            ..Default::default()
        },
    )
    .program()
}

/// The workspace's [`Workspace::reason`] for a mission file, its warnings printed.
pub fn reason(kb: &KbArgs, rules: &RuleArgs, mission: Option<&Path>) -> Result<Reasoned, Failure> {
    let r = workspace(kb, rules)?.reason(mission.map(MissionSource::File))?;
    super::report(&r.warnings);
    Ok(r)
}

/// [`Workspace::reason_with_geometry`]; the KB's warnings are printed, the
/// geometry's returned.
pub fn reason_with_geometry(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: Option<&Path>,
    strict_shapes: bool,
) -> Result<(Reasoned, GeometryOutcome), Failure> {
    let (r, g) = workspace(kb, rules)?
        .reason_with_geometry(mission.map(MissionSource::File), strict_shapes)?;
    super::report(&r.warnings);
    Ok((r, g))
}

/// `pred` as written on the command line: `path`, `asm:mustPrecede`, `<iri>`.
fn parse_pred(text: &str, prefixes: &rules::Prefixes) -> Result<Pred, Failure> {
    let t = text.trim();
    if let Some(iri) = t.strip_prefix('<').and_then(|s| s.strip_suffix('>')) {
        return Ok(Pred::iri(iri));
    }
    if let Some((p, local)) = t.split_once(':') {
        return match prefixes.get(p) {
            Some(ns) => Ok(Pred::iri(&format!("{ns}{local}"))),
            None => Err(Failure::Invalid(vec![
                Diagnostic::error("unknown-prefix", format!("unknown prefix `{p}:` in `{t}`"))
                    .hint(prefix_hint(p, prefixes)),
            ])),
        };
    }
    if t.is_empty()
        || !t
            .chars()
            .all(|c| c.is_alphanumeric() || c == '_' || c == '-')
    {
        return Err(Failure::Invalid(vec![
            Diagnostic::error("usage", format!("`{t}` is not a predicate name")).hint(
                "write a relation name such as `path` or a prefixed IRI such as `asm:mustPrecede`",
            ),
        ]));
    }
    Ok(Pred::name(t))
}

/// Every prefix a FACT may use (the predeclared ones and the loaded files'), or the
/// closest ones; `m:` needs a mission.
fn prefix_hint(p: &str, prefixes: &rules::Prefixes) -> String {
    let mut names: Vec<String> = prefixes.iter().map(|(n, _)| n.to_string()).collect();
    names.sort();
    names.dedup();
    let m = if prefixes.get("m").is_none() {
        " (m: with --mission)"
    } else {
        ""
    };
    let quoted = |v: &[&String]| {
        v.iter()
            .map(|n| format!("`{n}:`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match crate::mission::closest(p, &names).as_slice() {
        [] => format!(
            "declared prefixes: {}{m}",
            quoted(&names.iter().collect::<Vec<_>>())
        ),
        [one] => format!("did you mean `{one}:`?{m}"),
        many => format!("did you mean one of {}?{m}", quoted(many)),
    }
}

fn term_text(t: &Term, model: &Model) -> String {
    t.display(model.prefixes()).to_string()
}

pub fn cmd_infer(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: Option<&Path>,
    count: Option<String>,
    print: Option<String>,
    json: bool,
) -> Result<(), Failure> {
    let r = reason(kb, rules, mission)?;
    let stats = r.model.stats();
    let which = count.as_ref().or(print.as_ref());
    let pred = match which {
        Some(p) => Some(parse_pred(p, r.model.prefixes())?),
        None => None,
    };
    let facts = pred.as_ref().map(|p| r.model.facts(p)).unwrap_or_default();
    if json {
        let mut v = json!({
            "rules": r.program.rule_count(),
            "strata": r.program.strata(),
            "base_facts": stats.base_facts,
            "derived_facts": stats.derived_facts,
            "rounds": stats.rounds,
            "millis": stats.elapsed.as_secs_f64() * 1000.0,
        });
        if let (Some(p), Some(name)) = (&pred, which) {
            v["predicate"] = json!(name);
            v["count"] = json!(r.model.count(p));
            if print.is_some() {
                v["facts"] = Value::Array(
                    facts
                        .iter()
                        .map(|row| {
                            Value::Array(
                                row.iter().map(|t| json!(term_text(t, &r.model))).collect(),
                            )
                        })
                        .collect(),
                );
            }
        }
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return Ok(());
    }
    match (&pred, count.is_some()) {
        (Some(p), true) => println!("{}", r.model.count(p)),
        (Some(p), false) => {
            for row in &facts {
                println!("{}", rules::format_fact(p, row, r.model.prefixes()));
            }
        }
        (None, _) => println!(
            "{} in {}: {}, {} derived in {} ({:.1} ms)",
            crate::diag::count(r.program.rule_count(), "rule"),
            crate::diag::count_as(r.program.strata(), "stratum", "strata"),
            crate::diag::count(stats.base_facts, "base fact"),
            stats.derived_facts,
            crate::diag::count(stats.rounds, "round"),
            stats.elapsed.as_secs_f64() * 1000.0
        ),
    }
    Ok(())
}

/// Parses FACT as the command line wrote it (errors located in `<fact>`).
fn parse_cli_fact(fact: &str, model: &Model) -> Result<(Pred, Vec<Term>), Failure> {
    rules::parse_fact(fact, model.prefixes()).map_err(|e| {
        let mut d = Diagnostic::from(&e);
        if let Some(l) = &mut d.location {
            l.file = "<fact>".into();
        }
        Failure::Invalid(vec![d])
    })
}

/// `asmkb explain --why-not FACT`: exit 0 with why it does not hold; exit 1 (and its
/// proof) when it holds.
pub fn cmd_why_not(
    kb: &KbArgs,
    rules: &RuleArgs,
    fact: &str,
    mission: Option<&Path>,
    depth: usize,
    json: bool,
) -> Result<(), Failure> {
    let r = reason(kb, rules, mission)?;
    let (pred, args) = parse_cli_fact(fact, &r.model)?;
    match r.model.why_not(&pred, &args, depth) {
        Some(w) => {
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&w.to_json()).unwrap_or_default()
                );
            } else {
                print!("{w}");
            }
            Ok(())
        }
        None => {
            let proof = r.model.explain(&pred, &args);
            if json {
                let v = json!({
                    "fact": rules::format_fact(&pred, &args, r.model.prefixes()),
                    "holds": true,
                    "proof": proof.as_ref().map(|p| p.to_json()),
                });
                println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
            } else {
                println!(
                    "{} holds:",
                    rules::format_fact(&pred, &args, r.model.prefixes())
                );
                if let Some(p) = proof {
                    print!("{p}");
                }
            }
            Err(Failure::Reported(1))
        }
    }
}

pub fn cmd_explain(
    kb: &KbArgs,
    rules: &RuleArgs,
    fact: &str,
    mission: Option<&Path>,
    json: bool,
) -> Result<(), Failure> {
    let r = reason(kb, rules, mission)?;
    let (pred, args) = parse_cli_fact(fact, &r.model)?;
    match r.model.explain(&pred, &args) {
        Some(proof) => {
            if json {
                println!("{}", proof.to_json_string());
            } else {
                print!("{proof}");
            }
            Ok(())
        }
        None => Err(Failure::Invalid(vec![
            Diagnostic::error(
                "not-derived",
                format!("`{}` does not hold", rules::format_fact(&pred, &args, r.model.prefixes())),
            )
            .hint(
                "check the IRIs (m:a1 names attachment a1 of the --mission); `asmkb infer --print PRED` lists what holds",
            ),
        ])),
    }
}

fn asm_pred(local: &str) -> Pred {
    Pred::iri(&vocab::asm(local))
}

pub fn cmd_skills(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: Option<&Path>,
    part_type: Option<&str>,
    attachment: Option<&str>,
    explain: bool,
    json: bool,
) -> Result<(), Failure> {
    let r = reason(kb, rules, mission)?;
    let m = &r.model;
    let proof_of = |pred: &Pred, args: &[Term]| m.explain(pred, args);
    if let Some(name) = part_type {
        let types =
            r.kb.part_types()
                .map_err(|e| Failure::Internal(e.to_string()))?;
        let Some(t) = types
            .iter()
            .find(|t| t.name == name || t.label.as_deref() == Some(name))
        else {
            let names: Vec<String> = types.iter().map(|t| t.name.clone()).collect();
            return Err(Failure::Invalid(vec![match r.kb.part_type_problem(name) {
                Some((why, fix)) => Diagnostic::error(
                    "unknown-part-type",
                    format!("unknown part type `{name}`: {why}"),
                )
                .hint(fix),
                None => {
                    Diagnostic::error("unknown-part-type", format!("unknown part type `{name}`"))
                        .hint(crate::mission::suggest(name, &names, "known part types"))
                }
            }]));
        };
        let tt = Term::iri(&t.iri);
        let admits = asm_pred("admitsSkill");
        let mut skills: Vec<Term> = m
            .facts(&admits)
            .into_iter()
            .filter(|row| row[0] == tt)
            .map(|row| row[1].clone())
            .collect();
        skills.sort();
        skills.dedup();
        if json {
            let v = json!({
                "part_type": t.name,
                "iri": t.iri,
                "skills": skills.iter().map(|s| {
                    let mut o = json!({"skill": term_text(s, m)});
                    if explain {
                        o["proof"] = proof_of(&admits, &[tt.clone(), s.clone()]).map(|p| p.to_json()).unwrap_or(Value::Null);
                    }
                    o
                }).collect::<Vec<_>>(),
            });
            println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
            return Ok(());
        }
        println!(
            "{}: {}",
            t.name,
            if skills.is_empty() {
                "no skill applies".to_string()
            } else {
                skills
                    .iter()
                    .map(|s| term_text(s, m))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        );
        if explain {
            for s in &skills {
                if let Some(p) = proof_of(&admits, &[tt.clone(), s.clone()]) {
                    print!("{p}");
                }
            }
        }
        return Ok(());
    }
    let Some(info) = r.kb.mission().cloned() else {
        return Err(Failure::Internal("no mission loaded".into()));
    };
    let skill_p = asm_pred("applicableSkill");
    let type_p = asm_pred("attachmentType");
    // With --explain, why an attachment that got no type got none: why not each type
    // some rule's head could give it.
    let type_iris: Vec<Term> = if explain {
        r.kb.attachment_types()
            .map_err(|e| Failure::Internal(e.to_string()))?
            .into_iter()
            .map(|(iri, _)| Term::iri(&iri))
            .collect()
    } else {
        Vec::new()
    };
    let why_no_type = |a: &Term| -> Vec<rules::WhyNot> {
        type_iris
            .iter()
            .filter_map(|t| m.why_not(&type_p, &[a.clone(), t.clone()], SKILLS_WHY_NOT_DEPTH))
            .filter(|w| !w.attempts.is_empty())
            .collect()
    };
    // the rows the library gives (`Reasoned::attachment_skills`), as tuples
    let out: Vec<_> = r
        .attachment_skills(attachment)?
        .into_iter()
        .map(|x| (x.id, x.term, x.types, x.skills, x.arms))
        .collect();
    if json {
        let v = json!({
            "mission": info.name,
            "attachments": out.iter().map(|(id, a, types, skills, arms)| json!({
                "id": id,
                "type": types.first().map(|t| term_text(t, m)),
                "arm": arms.first().map(|t| term_text(t, m)),
                "skills": skills.iter().map(|s| {
                    let mut o = json!({"skill": term_text(s, m)});
                    if explain {
                        o["proof"] = proof_of(&skill_p, &[a.clone(), s.clone()]).map(|p| p.to_json()).unwrap_or(Value::Null);
                    }
                    o
                }).collect::<Vec<_>>(),
            })).map(|mut v: Value| {
                if explain && v["type"].is_null() {
                    let a = Term::iri(&format!("{}{}", info.namespace, v["id"].as_str().unwrap_or_default()));
                    v["why_no_type"] = Value::Array(why_no_type(&a).iter().map(|w| w.to_json()).collect());
                }
                v
            }).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return Ok(());
    }
    for (id, a, types, skills, arms) in &out {
        let list = |v: &[Term]| {
            if v.is_empty() {
                "-".to_string()
            } else {
                v.iter()
                    .map(|t| term_text(t, m))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        };
        println!(
            "{id}: type {}; skills {}; arm {}",
            list(types),
            list(skills),
            list(arms)
        );
        if explain {
            for s in skills {
                if let Some(p) = proof_of(&skill_p, &[a.clone(), s.clone()]) {
                    print!("{p}");
                }
            }
            if types.is_empty() {
                for w in why_no_type(a) {
                    print!("{w}");
                }
            }
        }
    }
    Ok(())
}

/// Levels of derived premises `skills --explain` shows for an attachment with no type.
const SKILLS_WHY_NOT_DEPTH: usize = 3;
