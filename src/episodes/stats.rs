//! The statistics of past episodes: per repair, contingency kind, part type and cell,
//! how often it was decided, how often it recovered, and the mean cost (actions) of
//! the episodes it was decided in. The query that computes them and the number of
//! trials from which they replace the prior (the ladder's cost order) are the KB's
//! (`kb/learning.ttl`: `asm:StatisticsQuery`, `asm:sparql`, `asm:minTrials`); they are
//! read once, at start, as a snapshot, from a store or an episodes file.

use std::collections::BTreeMap;

use serde_json::{Value, json};

use crate::diag::Diagnostic;
use crate::rules::{Model, Pred, Term};
use crate::vocab;

/// One row of the statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct RepairStat {
    /// The repair's IRI.
    pub repair: String,
    /// The contingency kind's IRI.
    pub kind: String,
    /// The part type's IRI, or `-` when the contingency named no part.
    pub part_type: String,
    pub cell: String,
    pub trials: u64,
    pub successes: u64,
    /// Mean actions of the episodes it was decided in.
    pub mean_actions: f64,
    /// Mean wall-clock seconds of those episodes (`None`: the query gives none).
    pub mean_seconds: Option<f64>,
}

/// The statistics snapshot a run decides with.
#[derive(Debug, Clone, Default)]
pub struct Learning {
    pub rows: Vec<RepairStat>,
    /// The cell this process runs as (`--cell`).
    pub cell: String,
    /// Where the rows were read (a file or an endpoint), for messages.
    pub source: String,
}

/// The KB's statistics query and threshold: (query text, `asm:minTrials`), from the
/// model's facts. `None` when the KB declares none.
pub fn declared_query(model: &Model) -> Option<(String, u64)> {
    let ty = Pred::iri(vocab::RDF_TYPE);
    let class = Term::iri(&vocab::asm("StatisticsQuery"));
    let subject = model
        .facts(&ty)
        .into_iter()
        .filter(|r| r[1] == class)
        .map(|r| r[0].clone())
        .min()?;
    let get = |p: &str| {
        model
            .facts(&Pred::iri(&vocab::asm(p)))
            .into_iter()
            .find(|r| r[0] == subject)
            .map(|mut r| r.remove(1))
    };
    let text = match get("sparql")? {
        Term::Str(s) => s.to_string(),
        _ => return None,
    };
    let min = match get("minTrials") {
        Some(Term::Int(n)) if n >= 0 => n as u64,
        _ => 20,
    };
    Some((text, min))
}

/// The rows of the statistics query's answer; a row missing a column, or whose counts
/// are not numbers, is an error naming `source`.
pub fn from_rows(
    rows: Vec<BTreeMap<String, String>>,
    source: &str,
) -> Result<Vec<RepairStat>, Diagnostic> {
    let bad = |what: String| {
        Diagnostic::error(
            "bad-statistics",
            format!("the statistics query over {source} answered {what}"),
        )
        .hint("the KB's asm:StatisticsQuery (kb/learning.ttl) must SELECT ?repair ?kind ?partType ?cell ?trials ?successes (and may add ?meanActions, ?meanSeconds)")
    };
    let mut out = Vec::new();
    for r in rows {
        let col = |k: &str| {
            r.get(k)
                .cloned()
                .ok_or_else(|| bad(format!("a row without ?{k}")))
        };
        let num = |k: &str| -> Result<u64, Diagnostic> {
            let v = col(k)?;
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .map(|x| x as u64)
                .ok_or_else(|| bad(format!("?{k} = `{}`, not a count", crate::diag::escape(&v))))
        };
        out.push(RepairStat {
            repair: col("repair")?,
            kind: col("kind")?,
            part_type: r.get("partType").cloned().unwrap_or_else(|| "-".into()),
            cell: col("cell")?,
            trials: num("trials")?,
            successes: num("successes")?,
            mean_actions: r
                .get("meanActions")
                .and_then(|v| v.parse::<f64>().ok())
                .unwrap_or(0.0),
            mean_seconds: r
                .get("meanSeconds")
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|x| x.is_finite()),
        });
    }
    out.sort_by(|a, b| {
        (&a.kind, &a.part_type, &a.cell, &a.repair).cmp(&(
            &b.kind,
            &b.part_type,
            &b.cell,
            &b.repair,
        ))
    });
    Ok(out)
}

fn short(iri: &str) -> String {
    vocab::compact(iri, None)
}

/// `asmkb stats`'s table.
pub fn to_text(rows: &[RepairStat], min_trials: u64) -> String {
    let mut s = format!(
        "{:<28} {:<24} {:<20} {:<16} {:>7} {:>9} {:>7} {:>12} {:>10}\n",
        "repair",
        "kind",
        "part type",
        "cell",
        "trials",
        "recovered",
        "rate",
        "mean actions",
        "mean ms"
    );
    for r in rows {
        let rate = if r.trials == 0 {
            0.0
        } else {
            r.successes as f64 / r.trials as f64
        };
        s += &format!(
            "{:<28} {:<24} {:<20} {:<16} {:>7} {:>9} {:>6.1}% {:>12.1} {:>10}{}\n",
            short(&r.repair),
            short(&r.kind),
            short(&r.part_type),
            r.cell,
            r.trials,
            r.successes,
            rate * 100.0,
            r.mean_actions,
            r.mean_seconds
                .map(|s| format!("{:.1}", s * 1000.0))
                .unwrap_or_else(|| "-".into()),
            if r.trials >= min_trials {
                ""
            } else {
                "  (below asm:minTrials: the prior decides)"
            }
        );
    }
    s += &format!(
        "{} row(s); statistics order repairs from {min_trials} trials (asm:minTrials)\n",
        rows.len()
    );
    s
}

/// `asmkb stats --json`.
pub fn to_json(rows: &[RepairStat], min_trials: u64, source: &str) -> Value {
    json!({
        "source": source,
        "min_trials": min_trials,
        "rows": rows.iter().map(|r| json!({
            "repair": r.repair,
            "kind": r.kind,
            "part_type": r.part_type,
            "cell": r.cell,
            "trials": r.trials,
            "successes": r.successes,
            "mean_actions": r.mean_actions,
            "mean_seconds": r.mean_seconds,
        })).collect::<Vec<_>>(),
    })
}
