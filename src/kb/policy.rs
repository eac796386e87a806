//! The behavior-tree synthesizer's repair policy, compiled from the KB: the rules
//! (`rules/repairs.dl`) decide which rung-1 repairs are precompiled where; the data of
//! `kb/execution.ttl` names the verification nodes, the perceived decision points and
//! the recovery actions. The BT layer receives a typed [`RepairPolicy`] and never sees RDF.

use std::collections::BTreeMap;

use super::local_name;
use crate::bt::{
    ActionTemplate, PrecompiledRepair, RepairKind, RepairPolicy, RepairScope, Verifier,
};
use crate::diag::Diagnostic;
use crate::logic::{parse_clause, parse_cnf};
use crate::rules::{Model, Pred, Term};
use crate::vocab;

fn iri(t: &Term) -> Option<&str> {
    match t {
        Term::Iri(i) => Some(i),
        _ => None,
    }
}

fn text(t: &Term) -> Option<&str> {
    match t {
        Term::Str(s) => Some(s),
        _ => None,
    }
}

fn objects(model: &Model, subject: &Term, p: &str) -> Vec<Term> {
    let mut v: Vec<Term> = model
        .facts(&Pred::iri(&vocab::asm(p)))
        .into_iter()
        .filter(|r| r[0] == *subject)
        .map(|mut r| r.remove(1))
        .collect();
    v.sort();
    v
}

/// Builds the policy; a malformed condition string is a located-by-subject error.
pub fn repair_policy(model: &Model) -> Result<RepairPolicy, Vec<Diagnostic>> {
    let is_skill = |scope: &Term| {
        model.contains(
            &Pred::iri(vocab::RDF_TYPE),
            &[scope.clone(), Term::iri(&vocab::asm("Skill"))],
        )
    };
    let mut repairs = Vec::new();
    let mut rows = model.facts(&Pred::name("precompiled"));
    rows.sort();
    for row in rows {
        let (Some(r), Some(scope_iri), Some(pattern)) = (iri(&row[0]), iri(&row[1]), text(&row[2]))
        else {
            continue;
        };
        let n = match &row[3] {
            Term::Int(n) if *n > 0 => *n as u32,
            _ => 1,
        };
        let kind = match pattern {
            "retry" => RepairKind::Retry { attempts: n },
            "move-camera-and-retry" => RepairKind::MoveCameraAndRetry { attempts: n },
            "detect-n-times" => RepairKind::DetectNTimes { n },
            "reset-driver-and-retry" => RepairKind::ResetDriverAndRetry { attempts: n },
            "retry-segment" => RepairKind::RetryPickUpSegment { attempts: n },
            other => {
                return Err(vec![Diagnostic::error(
                    "unknown-bt-pattern",
                    format!("repair `{}` has unknown asm:btPattern `{other}`", vocab::compact(r, None)),
                )
                .hint("use one of retry, move-camera-and-retry, detect-n-times, reset-driver-and-retry, retry-segment")]);
            }
        };
        let local = local_name(scope_iri).to_string();
        let scope = if is_skill(&row[1]) {
            RepairScope::Skill(local)
        } else {
            RepairScope::Primitive(local)
        };
        repairs.push(PrecompiledRepair {
            label: local_name(r).to_string(),
            scope,
            kind,
            when: BTreeMap::new(),
        });
    }

    let mut verifiers: Vec<Verifier> = model
        .facts(&Pred::iri(&vocab::asm("verifiedBy")))
        .into_iter()
        .filter_map(|r| Some(Verifier::new(local_name(iri(&r[0])?), text(&r[1])?)))
        .collect();
    verifiers.sort_by(|a, b| (&a.primitive, &a.condition).cmp(&(&b.primitive, &b.condition)));

    let perceived_type = Term::iri(&vocab::asm("PerceivedCondition"));
    let rdf_type = Pred::iri(vocab::RDF_TYPE);
    let mut perceived: Vec<String> = model
        .facts(&rdf_type)
        .into_iter()
        .filter(|r| r[1] == perceived_type)
        .flat_map(|r| objects(model, &r[0], "conditionName"))
        .filter_map(|t| text(&t).map(str::to_string))
        .collect();
    perceived.sort();

    let recovery_type = Term::iri(&vocab::asm("RecoveryAction"));
    let mut achievers = Vec::new();
    let mut errors = Vec::new();
    for r in model
        .facts(&rdf_type)
        .into_iter()
        .filter(|r| r[1] == recovery_type)
    {
        let subject = &r[0];
        let strings = |p: &str| -> Vec<String> {
            objects(model, subject, p)
                .iter()
                .filter_map(|t| text(t).map(str::to_string))
                .collect()
        };
        let name = strings("actionName").into_iter().next().unwrap_or_else(|| {
            iri(subject)
                .map(local_name)
                .unwrap_or("recovery")
                .to_string()
        });
        let bad = |e: crate::logic::ConditionError| {
            Diagnostic::error("bad-condition", e.to_string()).hint(format!(
                "fix the condition of recovery action `{name}` in the KB"
            ))
        };
        let pre = parse_cnf(strings("precondition").iter().map(String::as_str)).map_err(bad);
        let post = parse_cnf(strings("postcondition").iter().map(String::as_str)).map_err(bad);
        let lits = |p: &str| -> Result<Vec<crate::logic::Literal>, Diagnostic> {
            let mut out = Vec::new();
            for s in strings(p) {
                out.extend(parse_clause(&s).map_err(bad)?.0);
            }
            Ok(out)
        };
        match (pre, post, lits("addEffect"), lits("deleteEffect")) {
            (Ok(pre), Ok(post), Ok(add), Ok(del)) => achievers.push(ActionTemplate {
                name: name.clone(),
                params: strings("parameter"),
                pre,
                post,
                add,
                del,
            }),
            (a, b, c, d) => {
                errors.extend([a.err(), b.err(), c.err(), d.err()].into_iter().flatten())
            }
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    achievers.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(RepairPolicy {
        repairs,
        verifiers,
        perceived,
        achievers,
    })
}
