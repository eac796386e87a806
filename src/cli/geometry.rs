//! `asmkb geometry`: the facts geometry grounding derives for a mission (features from
//! shapes, fit classes, casts and derived blocked-by relations) and where they disagree
//! with the declared relations.

use std::path::Path;

use serde_json::{Value, json};

use super::reason::reason_with_geometry;
use super::{Failure, KbArgs, RuleArgs, report};
use crate::kb::local_name;
use crate::rules::{Model, Pred, Term};
use crate::vocab;
use crate::workspace::GeometryOutcome;

/// (attachment id, fit class, insertion feasible) for the mission's attachments.
fn fits(model: &Model, ns: &str) -> Vec<(String, String, Option<bool>)> {
    let mut out = Vec::new();
    let feasible = model.facts(&Pred::iri(&vocab::asm("insertionFeasible")));
    for row in model.facts(&Pred::iri(&vocab::asm("fitClass"))) {
        let (Term::Iri(a), Term::Iri(c)) = (&row[0], &row[1]) else {
            continue;
        };
        let Some(id) = a.strip_prefix(ns) else {
            continue;
        };
        let f = feasible
            .iter()
            .find(|r| r[0] == row[0])
            .and_then(|r| match r[1] {
                Term::Bool(b) => Some(b),
                _ => None,
            });
        out.push((id.to_string(), local_name(c).to_string(), f));
    }
    out.sort();
    out
}

pub fn cmd_geometry(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    json: bool,
) -> Result<(), Failure> {
    let (reasoned, outcome) = reason_with_geometry(kb, rules, Some(mission), false)?;
    let (kbase, model) = (&reasoned.kb, &reasoned.model);
    let GeometryOutcome {
        features: ground,
        casts,
        warnings,
    } = outcome;
    let info = kbase.mission().expect("a mission is loaded");
    let ns = info.namespace.clone();
    let short = |iri: &str| vocab::compact(iri, Some(&ns));
    let fits = fits(model, &ns);
    let declared_pairs: Vec<(String, String)> = model
        .facts(&Pred::iri(&vocab::asm("blockedBy")))
        .into_iter()
        .filter_map(|r| match (&r[0], &r[1]) {
            (Term::Iri(a), Term::Iri(p)) => Some((
                a.strip_prefix(ns.as_str())?.to_string(),
                p.strip_prefix(ns.as_str())?.to_string(),
            )),
            _ => None,
        })
        .collect();
    let declared = |a: &str, p: &str| declared_pairs.iter().any(|(x, y)| x == a && y == p);
    if json {
        let v = json!({
            "mission": info.name,
            "features": ground.features.iter().map(|f| json!({
                "part_type": short(&f.part_type),
                "feature": short(&f.feature),
                "class": f.class,
                "diameter": f.diameter,
                "length": f.length,
                "computation": f.computation,
            })).collect::<Vec<Value>>(),
            "fits": fits.iter().map(|(a, c, f)| json!({
                "attachment": a, "fit_class": c, "insertion_feasible": f,
            })).collect::<Vec<Value>>(),
            "casts": casts.casts.iter().map(|c| json!({
                "attachment": c.attachment,
                "moving": c.moving,
                "direction": c.direction,
                "approach": if c.effective { "effective" } else { "alternative" },
                "blockers": c.blockers,
                "mates": c.mates,
                "computation": c.computation,
            })).collect::<Vec<Value>>(),
            "blocked_by": casts.blocks.iter().map(|b| json!({
                "attachment": b.attachment, "part": b.part, "moving": b.moving,
                "approach": b.direction, "declared": declared(&b.attachment, &b.part),
                "computation": b.computation,
            })).collect::<Vec<Value>>(),
            "ungrounded": casts.ungrounded,
            "diagnostics": warnings.iter().map(super::diag_json).collect::<Vec<Value>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        println!("geometry of mission {}", info.name);
        println!("features from shapes: {}", ground.features.len());
        for f in &ground.features {
            println!(
                "  {} {} {}: {}",
                short(&f.part_type),
                f.class,
                short(&f.feature),
                f.computation
            );
        }
        println!("fits: {}", fits.len());
        for (a, c, f) in &fits {
            let f = match f {
                Some(true) => "insertion feasible",
                Some(false) => "insertion not feasible",
                None => "",
            };
            println!("  {a}: {c} {f}");
        }
        println!("casts: {}", casts.casts.len());
        for c in &casts.casts {
            println!(
                "  {} ({} approach): {}",
                c.attachment,
                if c.effective {
                    "effective"
                } else {
                    "alternative"
                },
                c.computation
            );
        }
        println!("derived blocked-by: {}", casts.blocks.len());
        for b in &casts.blocks {
            println!(
                "  {} blocked-by {}{}",
                b.attachment,
                b.part,
                if declared(&b.attachment, &b.part) {
                    " (also declared)"
                } else {
                    ""
                }
            );
        }
        if !casts.ungrounded.is_empty() {
            println!(
                "not grounded (no shape or no placement): {}",
                casts.ungrounded.join(", ")
            );
        }
    }
    if !warnings.is_empty() && !json {
        report(&warnings);
    }
    if warnings.iter().any(|d| d.is_error()) {
        return Err(Failure::Reported(1));
    }
    Ok(())
}
