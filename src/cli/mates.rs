//! `asmkb mates`: the mates of a mission's attachments, why each was chosen, and why an
//! attachment has none.

use std::io::Write as _;
use std::path::Path;

use serde_json::{Value, json};

use super::reason::reason;
use super::{Failure, KbArgs, RuleArgs, diag_json};
use crate::kb::local_name;
use crate::rules::{Pred, Term};
use crate::vocab;

pub fn cmd_mates(kb: &KbArgs, rules: &RuleArgs, mission: &Path, json: bool) -> Result<(), Failure> {
    let r = reason(kb, rules, Some(mission))?;
    let Some(info) = r.kb.mission() else {
        return Err(Failure::Internal("no mission loaded".into()));
    };
    let type_p = Pred::iri(&vocab::asm("attachmentType"));
    let type_of = |a: &str| -> Option<String> {
        let s = Term::iri(&format!("{}{a}", info.namespace));
        let mut v: Vec<String> = r
            .model
            .facts(&type_p)
            .into_iter()
            .filter(|row| row[0] == s)
            .filter_map(|row| match &row[1] {
                Term::Iri(i) => Some(local_name(i).to_string()),
                _ => None,
            })
            .collect();
        v.sort();
        v.into_iter().next()
    };
    let errors = r.mate_diagnostics.iter().any(|d| d.is_error());
    if json {
        let atts: Vec<Value> = info
            .attachments
            .iter()
            .map(|a| {
                json!({
                    "id": a,
                    "type": type_of(a),
                    "mates": r.mates.of(a).iter().map(|m| m.to_json()).collect::<Vec<_>>(),
                })
            })
            .collect();
        let v = json!({
            "mission": info.name,
            "ok": !errors,
            "attachments": atts,
            "diagnostics": r.mate_diagnostics.iter().map(diag_json).collect::<Vec<_>>(),
        });
        super::json_to_stdout(&v)?;
    } else {
        let mut out = std::io::stdout().lock();
        for a in &info.attachments {
            let t = type_of(a).unwrap_or_else(|| "-".into());
            let ms = r.mates.of(a);
            let res = if ms.is_empty() {
                writeln!(out, "{a} ({t}): no mates")
            } else {
                let mut res = writeln!(out, "{a} ({t}):");
                for m in ms {
                    res = res.and_then(|_| writeln!(out, "  {m}: {}", m.why));
                }
                res
            };
            if res.is_err() {
                // a closed standard output (`| head`) ends the listing quietly
                return Ok(());
            }
        }
    }
    if errors {
        return Err(Failure::Invalid(r.mate_diagnostics.clone()));
    }
    if !r.mate_diagnostics.is_empty() {
        super::report(&r.mate_diagnostics);
    }
    Ok(())
}
