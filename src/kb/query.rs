//! SPARQL 1.1 over the union of all graphs, and the output formats of `asmkb query`.

use oxigraph::io::{RdfFormat, RdfSerializer};
use oxigraph::model::{Term, Triple};
use oxigraph::sparql::results::{QueryResultsFormat, QueryResultsSerializer};
use oxigraph::sparql::{QueryResults, SparqlEvaluator, Variable};
use oxigraph::store::Store;

use super::KbError;
use crate::diag::Location;
use crate::vocab;

/// A query's answer, materialized (answers are small next to the KB).
#[derive(Debug, Clone, PartialEq)]
pub enum QueryAnswer {
    Solutions {
        variables: Vec<String>,
        rows: Vec<Vec<Option<Term>>>,
    },
    Boolean(bool),
    Graph(Vec<Triple>),
}

/// How a query's answer is written (`asmkb query --format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueryFormat {
    /// Aligned columns with prefixed names, for people.
    Table,
    /// SPARQL 1.1 Query Results JSON (CONSTRUCT: N-Triples-like JSON array of triples).
    Json,
    /// SPARQL 1.1 Query Results CSV.
    Csv,
    /// SPARQL 1.1 Query Results TSV.
    Tsv,
}

pub(super) fn run(
    store: &Store,
    q: &str,
    mission_ns: Option<&str>,
) -> Result<QueryAnswer, KbError> {
    let mut ev = SparqlEvaluator::new();
    for (p, iri) in vocab::PREFIXES {
        ev = ev
            .with_prefix(*p, *iri)
            .map_err(|e| KbError::QueryEvaluation(e.to_string()))?;
    }
    if let Some(ns) = mission_ns {
        ev = ev
            .with_prefix("m", ns)
            .map_err(|e| KbError::QueryEvaluation(e.to_string()))?;
    }
    let mut prepared = ev
        .parse_query(q)
        .map_err(|e| syntax_error(&e.to_string()))?;
    prepared.dataset_mut().set_default_graph_as_union();
    let results = prepared
        .on_store(store)
        .execute()
        .map_err(|e| KbError::QueryEvaluation(e.to_string()))?;
    Ok(match results {
        QueryResults::Boolean(b) => QueryAnswer::Boolean(b),
        QueryResults::Solutions(sols) => {
            let variables: Vec<String> = sols
                .variables()
                .iter()
                .map(|v| v.as_str().to_string())
                .collect();
            let mut rows = Vec::new();
            for s in sols {
                let s = s.map_err(|e| KbError::QueryEvaluation(e.to_string()))?;
                rows.push(s.values().to_vec());
            }
            QueryAnswer::Solutions { variables, rows }
        }
        QueryResults::Graph(triples) => {
            let mut out = Vec::new();
            for t in triples {
                out.push(t.map_err(|e| KbError::QueryEvaluation(e.to_string()))?);
            }
            QueryAnswer::Graph(out)
        }
    })
}

/// peg errors print as `error at 1:8: expected one of ...`.
pub(super) fn syntax_error(msg: &str) -> KbError {
    let mut loc = Location::new("<query>", 0, 0);
    let mut message = msg.to_string();
    if let Some(rest) = msg.strip_prefix("error at ")
        && let Some((pos, tail)) = rest.split_once(": ")
        && let Some((l, c)) = pos.split_once(':')
        && let (Ok(l), Ok(c)) = (l.parse(), c.parse())
    {
        loc = Location::new("<query>", l, c);
        message = tail.to_string();
    }
    KbError::QuerySyntax { loc, message }
}

/// Renders a term with the predeclared prefixes, for people.
pub fn term_to_short(t: &Term, mission_ns: Option<&str>) -> String {
    match t {
        Term::NamedNode(n) => vocab::compact(n.as_str(), mission_ns),
        Term::BlankNode(b) => format!("_:{}", b.as_str()),
        Term::Literal(l) => {
            let dt = l.datatype().as_str();
            if l.language().is_some() {
                l.to_string()
            } else if dt == format!("{}string", vocab::XSD)
                || dt == format!("{}integer", vocab::XSD)
                || dt == format!("{}decimal", vocab::XSD)
                || dt == format!("{}boolean", vocab::XSD)
            {
                l.value().to_string()
            } else {
                format!("\"{}\"^^{}", l.value(), vocab::compact(dt, mission_ns))
            }
        }
        #[allow(unreachable_patterns)]
        other => other.to_string(),
    }
}

pub(super) fn format(
    answer: &QueryAnswer,
    format: QueryFormat,
    mission_ns: Option<&str>,
) -> Result<String, KbError> {
    let out_err = |e: std::io::Error| KbError::Output(e.to_string());
    match (answer, format) {
        (QueryAnswer::Boolean(b), QueryFormat::Table) => Ok(format!("{b}\n")),
        (QueryAnswer::Boolean(b), f) => {
            let buf = QueryResultsSerializer::from_format(results_format(f))
                .serialize_boolean_to_writer(Vec::new(), *b)
                .map_err(out_err)?;
            Ok(String::from_utf8_lossy(&buf).into_owned())
        }
        (QueryAnswer::Solutions { variables, rows }, QueryFormat::Table) => {
            Ok(table(variables, rows, mission_ns))
        }
        (QueryAnswer::Solutions { variables, rows }, f) => {
            let vars: Vec<Variable> = variables.iter().map(Variable::new_unchecked).collect();
            let mut ser = QueryResultsSerializer::from_format(results_format(f))
                .serialize_solutions_to_writer(Vec::new(), vars.clone())
                .map_err(out_err)?;
            for row in rows {
                ser.serialize(
                    vars.iter()
                        .zip(row)
                        .filter_map(|(v, t)| t.as_ref().map(|t| (v.as_ref(), t.as_ref()))),
                )
                .map_err(out_err)?;
            }
            let buf = ser.finish().map_err(out_err)?;
            let mut s = String::from_utf8_lossy(&buf).into_owned();
            if !s.ends_with('\n') {
                s.push('\n');
            }
            Ok(s)
        }
        (QueryAnswer::Graph(triples), QueryFormat::Json) => {
            let arr: Vec<serde_json::Value> = triples
                .iter()
                .map(|t| {
                    serde_json::json!({
                        "subject": t.subject.to_string(),
                        "predicate": t.predicate.to_string(),
                        "object": t.object.to_string(),
                    })
                })
                .collect();
            Ok(format!("{}\n", serde_json::Value::Array(arr)))
        }
        (QueryAnswer::Graph(triples), _) => {
            let mut ser = RdfSerializer::from_format(RdfFormat::Turtle);
            for (p, iri) in vocab::PREFIXES {
                ser = ser
                    .with_prefix(*p, *iri)
                    .map_err(|e| KbError::Output(e.to_string()))?;
            }
            if let Some(ns) = mission_ns {
                ser = ser
                    .with_prefix("m", ns)
                    .map_err(|e| KbError::Output(e.to_string()))?;
            }
            let mut w = ser.for_writer(Vec::new());
            for t in triples {
                w.serialize_triple(t).map_err(out_err)?;
            }
            let buf = w.finish().map_err(out_err)?;
            Ok(String::from_utf8_lossy(&buf).into_owned())
        }
    }
}

pub(super) fn results_format(f: QueryFormat) -> QueryResultsFormat {
    match f {
        QueryFormat::Csv => QueryResultsFormat::Csv,
        QueryFormat::Tsv => QueryResultsFormat::Tsv,
        _ => QueryResultsFormat::Json,
    }
}

pub(super) fn table(variables: &[String], rows: &[Vec<Option<Term>>], ns: Option<&str>) -> String {
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            r.iter()
                .map(|t| t.as_ref().map(|t| term_to_short(t, ns)).unwrap_or_default())
                .collect()
        })
        .collect();
    let mut widths: Vec<usize> = variables.iter().map(|v| v.chars().count() + 1).collect();
    for r in &cells {
        for (i, c) in r.iter().enumerate() {
            widths[i] = widths[i].max(c.chars().count());
        }
    }
    let mut out = String::new();
    let line = |out: &mut String, vals: Vec<String>| {
        let padded: Vec<String> = vals
            .iter()
            .zip(&widths)
            .map(|(v, w)| format!("{v:<w$}", w = *w))
            .collect();
        out.push_str(padded.join("  ").trim_end());
        out.push('\n');
    };
    line(
        &mut out,
        variables.iter().map(|v| format!("?{v}")).collect(),
    );
    line(&mut out, widths.iter().map(|w| "-".repeat(*w)).collect());
    for r in cells {
        line(&mut out, r);
    }
    out.push_str(&format!(
        "({} row{})\n",
        rows.len(),
        if rows.len() == 1 { "" } else { "s" }
    ));
    out
}
